"""Ctrl-C and SIGTERM end a run with the same cleanup, even inside a solver library.

The ``mgdispatch`` command (never the library on its own) installs :func:`install`: SIGINT
raises KeyboardInterrupt as Python's default does, SIGTERM raises :class:`Terminated` (a
KeyboardInterrupt, so every ``except BaseException`` / ``finally`` cleanup runs), and both are
remembered.  A library that catches the KeyboardInterrupt itself (highspy cancels its solve and
returns, as if the solver had failed) would hide it, so code that calls such a library calls
:func:`raise_if_received` afterwards: the interruption then ends the run as it should.
"""
from __future__ import annotations

import signal


class Terminated(KeyboardInterrupt):
    """SIGTERM: a KeyboardInterrupt, so every cleanup runs as for Ctrl-C (exit 143, not 130)."""


_received: list[int] = []


def _handler(signum, frame):
    _received.append(signum)
    if signum == signal.SIGTERM:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM (e.g. during the cleanup) ends at once
        raise Terminated()
    raise KeyboardInterrupt()


def install() -> dict[int, object]:
    """Handle SIGINT and SIGTERM; return the handlers to :func:`restore` (none outside the main thread)."""
    previous: dict[int, object] = {}
    _received.clear()
    for signum in (signal.SIGINT, signal.SIGTERM):
        try:
            before = signal.signal(signum, _handler)
        except ValueError:  # handlers can only be set in the main thread
            break
        previous[signum] = signal.SIG_DFL if before is None else before  # None: a handler not set from Python
    return previous


def restore(previous: dict[int, object]) -> None:
    for signum, handler in previous.items():
        signal.signal(signum, handler)
    _received.clear()


def raise_if_received() -> None:
    """Raise the interruption a library swallowed (see the module docstring); nothing otherwise."""
    if _received:
        signum = _received[-1]
        _received.clear()
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

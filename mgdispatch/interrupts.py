"""Ctrl-C and SIGTERM end a run with the same cleanup, even inside a solver library.

The ``mgdispatch`` command (never the library on its own) installs :func:`install`: SIGINT
raises KeyboardInterrupt as Python's default does, SIGTERM raises :class:`Terminated` (a
KeyboardInterrupt, so every ``except BaseException`` / ``finally`` cleanup runs), and both are
remembered.  A library that catches the KeyboardInterrupt itself (highspy cancels its solve and
returns, as if the solver had failed) would hide it, and one that lands in a ``__del__`` (a
ZipFile being collected) is "ignored" by Python with a traceback on stderr, and one caught by a
broad ``except`` is logged with a traceback (Pyomo's SolverFactory): the unraisable-exception hook
installed here and silencing the log once a signal came keep those quiet, and :func:`raise_if_received`, called after every solve and at every
stage boundary (:mod:`mgdispatch.stages`), raises the interruption again, so it still ends the run.
"""
from __future__ import annotations

import contextlib
import gc
import logging
import signal
import sys
import threading


class Terminated(KeyboardInterrupt):
    """SIGTERM: a KeyboardInterrupt, so every cleanup runs as for Ctrl-C (exit 143, not 130)."""


_received: list[int] = []  # signals not raised again yet (raise_if_received)
_interrupted: list[int] = []  # every signal since install()
_holding: list[int] = []  # the depth of deferred() blocks the handler is inside
_held: list[int] = []  # signals that came inside them, raised when the outermost ends


def _handler(signum, frame):
    _received.append(signum)
    _interrupted.append(signum)
    if _holding:  # inside deferred(): raised when the block ends
        _held.append(signum)
        return
    # Libraries that catch the exception broadly log it with a traceback (Pyomo's SolverFactory does):
    # the run is ending, so from here on only mgdispatch's own words reach stderr.
    logging.disable(logging.CRITICAL)
    if len(_interrupted) > 1 and signum == signal.SIGINT:  # a second Ctrl-C must not break the cleanup
        return
    if signum == signal.SIGTERM:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM (e.g. during the cleanup) ends at once
        raise Terminated()
    raise KeyboardInterrupt()


def install() -> dict[object, object]:
    """Handle SIGINT and SIGTERM; return the handlers to :func:`restore` (none outside the main thread)."""
    previous: dict[object, object] = {}
    _received.clear()
    _interrupted.clear()
    for signum in (signal.SIGINT, signal.SIGTERM):
        try:
            before = signal.signal(signum, _handler)
        except ValueError:  # handlers can only be set in the main thread
            return previous
        previous[signum] = signal.SIG_DFL if before is None else before  # None: a handler not set from Python
    hook = sys.unraisablehook
    previous["unraisablehook"] = hook

    def quiet(unraisable):  # after a signal: the interruption landing in a __del__, and the objects it
        if _interrupted:    # left half-finished failing when collected (an openpyxl writer's closed file)
            return
        hook(unraisable)

    sys.unraisablehook = quiet
    return previous


def restore(previous: dict[object, object]) -> None:
    """Put back the handlers; after a signal, first collect what it left half-finished, quietly."""
    if _interrupted:
        try:
            gc.collect()
        except KeyboardInterrupt:  # raised once more in a destructor: the run is ending anyway
            pass
    for key, handler in previous.items():
        if key == "unraisablehook":
            sys.unraisablehook = handler
        else:
            signal.signal(key, handler)
    _received.clear()
    _interrupted.clear()
    _held.clear()
    logging.disable(logging.NOTSET)


def interruption() -> BaseException | None:
    """The interruption to raise for the signals received since :func:`install` (Terminated for a
    SIGTERM, else KeyboardInterrupt), or None when none came.  For an error a library made of one: a
    signal that lands while a C extension initializes turns into its ImportError."""
    if not _interrupted:
        return None
    return Terminated() if _interrupted[-1] == signal.SIGTERM else KeyboardInterrupt()


def raise_if_received() -> None:
    """Raise the interruption a library swallowed (see the module docstring); nothing otherwise."""
    if _received:
        signum = _received[-1]
        _received.clear()
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


@contextlib.contextmanager
def deferred():
    """Hold SIGINT and SIGTERM for the block (a few bookkeeping lines that must be done whole): a
    signal that comes in the block is delivered, and raised, when it ends.  Where signals cannot be
    blocked (not the main thread, no ``pthread_sigmask``) or are delivered to another thread, the
    handler of :func:`install` holds them until the block ends (without it installed the block runs
    unprotected there)."""
    mask = {signal.SIGINT, signal.SIGTERM}
    # a process-directed signal may be delivered to another thread, which this thread's mask does not
    # cover: the handler of install() (it runs on the main thread) holds it too, for the main thread's blocks
    hold = threading.current_thread() is threading.main_thread()
    if hold:
        _holding.append(1)
    try:
        try:
            old = signal.pthread_sigmask(signal.SIG_BLOCK, mask)
        except (AttributeError, ValueError, OSError):
            old = None
        try:
            yield
        finally:
            if old is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a signal blocked here is handled now
    finally:
        if hold:
            _holding.pop()
        if hold and not _holding and _held:  # the outermost block ends: raise what it held, also when the
            signum = _held[-1]               # block itself raised (the signal wins, as it would have)
            _held.clear()
            _received.clear()
            logging.disable(logging.CRITICAL)  # as the handler does when it raises
            if signum == signal.SIGTERM:
                signal.signal(signal.SIGTERM, signal.SIG_DFL)  # as the handler: a second SIGTERM ends at once
                raise Terminated()
            raise KeyboardInterrupt()  # noqa: B012 - raising in finally is the point

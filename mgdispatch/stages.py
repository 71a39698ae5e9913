"""The one stage mechanism: every stage of the pipeline is timed and announced through here.

A function that takes a while accepts a :class:`Stages` object and runs each of its stages as
``with stages("build", detail) as st: ...`` (``st.detail = ...`` adds to the line that ends it).
:class:`Stages` records the seconds of each stage in ``timings_s`` and tells its
:class:`Progress`, which writes one line per event (or nothing: the library never prints; the
CLI passes a Progress on stderr, disabled under ``--quiet``).  The stages are the pipeline's::

    read, validate, build, solve, extract, simulate, plot, write

``timings_s`` is the one timing schema of solve, the studies, the report and the bench: a flat
``{key: seconds}`` where the key is the stage, prefixed by its subject when a run has several
(``opf_build``, ``case0_solve``, ``case1_simulate``; see :meth:`Stages.sub`).

Output, one line per event, so it reads the same in a terminal and in a CI log::

    [1/7] read        data_xlsx/shipboard18.xlsx
    [1/7] read        done in 0.10 s
"""
from __future__ import annotations

import logging
import sys
import time
from contextlib import contextmanager
from typing import Iterator, TextIO

from . import interrupts

#: The stages of the pipeline, in order.
STAGES = ("read", "validate", "build", "solve", "extract", "simulate", "plot", "write")


class Progress:
    """Stage lines on ``stream`` (default: stderr at the time of each write).

    ``enabled=False`` silences it (``--quiet``).  ``events`` keeps every (event, stage,
    seconds, detail) tuple, also when disabled, so callers and tests can inspect them.
    """

    def __init__(self, stream: TextIO | None = None, enabled: bool = True, stages: tuple[str, ...] = STAGES):
        self._stream = stream
        self.enabled = enabled
        self.stages = tuple(stages)
        self.events: list[tuple[str, str, float | None, str]] = []

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def _tag(self, stage: str) -> str:
        n = len(self.stages)
        i = self.stages.index(stage) + 1 if stage in self.stages else 0
        return f"[{i}/{n}] {stage:<10}" if i else f"[-/{n}] {stage:<10}"

    def _write(self, line: str) -> None:
        if not self.enabled:
            return
        s = self.stream
        s.write(line + "\n")
        s.flush()

    def start(self, stage: str, detail: str = "") -> None:
        """A stage begins."""
        self.events.append(("start", stage, None, detail))
        self._write(f"{self._tag(stage)}  {detail}".rstrip())

    def done(self, stage: str, seconds: float | None = None, detail: str = "") -> None:
        """A stage ended after ``seconds`` (None when not measured)."""
        self.events.append(("done", stage, seconds, detail))
        took = "done" if seconds is None else f"done in {seconds:.2f} s"
        self._write(f"{self._tag(stage)}  {took}" + (f" ({detail})" if detail else ""))

    def failed(self, stage: str, detail: str = "") -> None:
        """A stage ended with an error (the caller raises it)."""
        self.events.append(("failed", stage, None, detail))
        self._write(f"{self._tag(stage)}  failed" + (f": {detail}" if detail else ""))


def silent() -> Progress:
    """A progress object that records its events and prints nothing (the library default)."""
    return Progress(enabled=False)


class Stage:
    """The handle of a running stage: set ``detail`` to show it on the line that ends the stage."""

    def __init__(self) -> None:
        self.detail = ""
        self.seconds: float | None = None


class Stages:
    """Times stages into ``timings_s`` and announces them on ``progress`` (default: silent).

    ``prefix`` is put before every key written (``"case0_"``); :meth:`sub` gives a view with
    another prefix that writes into the same ``timings_s`` and the same progress."""

    def __init__(self, progress: Progress | None = None, prefix: str = "",
                 timings_s: dict[str, float] | None = None):
        self.progress = progress if progress is not None else silent()
        self.prefix = prefix
        self.timings_s: dict[str, float] = {} if timings_s is None else timings_s

    def sub(self, subject: str) -> "Stages":
        """The stages of one subject of a run (``opf``, ``case0`` ...): keys ``<subject>_<stage>``."""
        return Stages(self.progress, f"{self.prefix}{subject}_", self.timings_s)

    @contextmanager
    def __call__(self, name: str, detail: str = "") -> Iterator[Stage]:
        interrupts.raise_if_received()  # one a library swallowed in the stage before
        st = Stage()
        self.progress.start(name, detail)
        t0 = time.perf_counter()
        try:
            yield st
            interrupts.raise_if_received()
        except BaseException:
            self.progress.failed(name)
            raise
        st.seconds = time.perf_counter() - t0
        self.timings_s[self.prefix + name] = st.seconds
        self.progress.done(name, st.seconds, st.detail)


@contextmanager
def quiet_log() -> Iterator[None]:
    """The package's log at ERROR, restored after (also as a decorator): the warnings of LPs a check solves
    on the side are not the user's LP's, and a bench's would interleave with its table."""
    log = logging.getLogger("mgdispatch")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)

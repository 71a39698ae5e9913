"""Set-up of a local Dask worker process of ``mgdispatch sweep`` (LocalCluster ``preload``).

Ctrl-C in a terminal reaches every process of the group.  The worker processes ignore it: the
command's own process ends the sweep, writes what has finished and closes the cluster, so a worker
need not (and would only print its own KeyboardInterrupt traceback).
"""
from __future__ import annotations

import signal


def dask_setup(worker) -> None:  # noqa: ARG001 - Dask's preload hook
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the process's main thread: Dask ran the hook elsewhere; nothing to do
        pass

"""The local worker server: the process a sweep's local workers fork from.

Workers fork from a server, not from the sweep's own process (multi-threaded: the progress
bar). The server starts with the libraries' threads held to one (``SINGLE_THREADED``) and
imports what a run needs once (about 0.6 s: a run imports no scipy.signal, see
``analysis/angle.py``), so every worker starts in milliseconds. It exits when the sweep's
process does (its pipe to it closes), and its workers with it. Standard library only:
``gyro sweep`` starts the server before it imports its own command line (:func:`start`), so
that the server's imports run on another core meanwhile.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator
from contextlib import contextmanager

# One run per process at a time: the parallelism is the processes, so the libraries' own
# threads are held to one, as Dask's workers do (also for the same round-off everywhere).
SINGLE_THREADED = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
# The server is started as `python -c ...`, which would put the current folder first on its
# sys.path (Python 3.11's forkserver ignores the parent's): run from a source checkout, it
# would import the uncompiled source tree instead of the installed package.
SERVER_ENVIRONMENT = {**SINGLE_THREADED, "PYTHONSAFEPATH": "1"}
PRELOAD = ["gyrocli.batch.execute", "gyrocli.pipeline.simulate", "gyrocli.storage.runfile"]


@contextmanager
def environ(values: dict[str, str]) -> Iterator[None]:
    """``os.environ`` updated with ``values`` inside the block, restored after."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def context():
    """The multiprocessing context of the local workers: the forkserver where there is one."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        return ctx
    return multiprocessing.get_context("spawn")


def start() -> None:
    """Start the server now, if this platform has one and it is not running (else nothing)."""
    if context().get_start_method() == "forkserver":
        from multiprocessing import forkserver

        with environ(SERVER_ENVIRONMENT):
            forkserver.ensure_running()

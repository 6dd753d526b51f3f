"""Running a sweep's tasks: one run anywhere (:func:`execute`), on local processes or on Dask.

Every task is plain data (the resolved scenario and its run file), so the same task gives
bit-identical metrics on a local process pool (one single-threaded process per core) or on
Dask workers (one thread each).

The local pool keeps its promises when things go wrong:

- a worker dies with its sweep: on Linux each worker asks the kernel for SIGKILL when its
  parent (the forkserver, which itself exits when the sweep does) dies
  (``prctl(PR_SET_PDEATHSIG)``); elsewhere a thread in the worker watches the sweep's
  process. A worker never renames a finished run file into place once the sweep is gone;
- a worker killed mid-sweep (SIGKILL, out of memory) breaks the pool: a new pool runs every
  run that had not finished, up to ``MAX_POOL_RESTARTS`` times; runs still left after that
  are recorded ``"not-run"`` (``gyro sweep --resume`` does them), never ``"error"``.
"""

from __future__ import annotations

import gc
import math
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from typing import Any

from ..scenario import ScenarioError, build_scenario
from .server import SERVER_ENVIRONMENT, context, environ

MAX_POOL_RESTARTS = 3
NOT_RUN = "not-run"
PR_SET_PDEATHSIG = 1

Runner = Callable[[list[dict]], Iterator[dict]]


class SweepGone(RuntimeError):
    """The sweep that started this worker has exited: its run file is not written."""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def execute(task: dict) -> dict:
    """Run one sweep task: validate its scenario, simulate, write its file.

    Top-level and on plain data, so any executor can send it (pickled) to any process.

    Parameters
    ----------
    task : dict
        ``index``, ``scenario`` (resolved mapping, its ``seed`` set), ``path`` (the run
        file, absolute) and optionally ``parent`` (the sweep's pid: the file is not renamed
        into place once that process has exited).

    Returns
    -------
    dict
        ``index``, ``status`` (``"ok"``, ``"diverged"`` or ``"error"``), ``metrics`` (as
        ``gyro run --json`` without ``output``; None on error), ``error`` (None or one line)
        and ``task_seconds`` (validation, simulation and file).
    """
    from ..pipeline.simulate import run

    t0 = time.perf_counter()
    try:
        out = _written(task, run(build_scenario(task["scenario"], task["path"])))
    except SweepGone:
        os._exit(1)
    except Exception as exc:  # noqa: BLE001 - one broken run is recorded, not fatal
        out = _error(exc)
    return {"index": task["index"], **out, "task_seconds": time.perf_counter() - t0}


def execute_batch(tasks: list[dict]) -> list[dict]:
    """Run sweep tasks together, in one process: those of one structure are simulated in
    lockstep (:func:`run_together`), then each run's file is written. Each record is what
    :func:`execute` gives for the task alone, bit for bit (``task_seconds`` is the run's
    share of the batch's time).

    A task whose scenario is refused at validation is recorded as an error and the others go
    on; if a run refuses its scenario later (a consumer's ScenarioError), every task of the
    batch runs alone, so that the error is that run's own.
    """
    if len(tasks) == 1:
        return [execute(tasks[0])]
    t0 = time.perf_counter()
    outs: dict[int, dict] = {}
    ready = []
    for task in tasks:
        try:
            ready.append((task, build_scenario(task["scenario"], task["path"])))
        except Exception as exc:  # noqa: BLE001 - one broken run is recorded, not fatal
            outs[task["index"]] = _error(exc)
    try:
        results = run_together([sc for _, sc in ready])
    except Exception:  # noqa: BLE001 - found out run by run below
        return [execute(task) for task in tasks]
    for (task, _), result in zip(ready, results):
        try:
            outs[task["index"]] = _written(task, result)
        except SweepGone:
            os._exit(1)
        except Exception as exc:  # noqa: BLE001 - one broken run is recorded, not fatal
            outs[task["index"]] = _error(exc)
    share = (time.perf_counter() - t0) / len(tasks)
    return [{"index": task["index"], **outs[task["index"]], "task_seconds": share} for task in tasks]


def run_together(scenarios: list) -> list:
    """Simulate scenarios, those of one structure together (``chunks.drive_together``: each
    kernel call steps them side by side), and return what ``simulate.run`` returns for each,
    bit for bit (``wall_seconds`` and ``kernel_seconds`` are each run's share of its group's).

    Runs of another control method, or of a structure of their own, run as ``simulate.run``
    does. A consumer that cannot score its scenario raises ScenarioError.
    """
    from ..pipeline.chunks import Kernel, RunContext, drive_together, lockstep_key, start
    from ..pipeline.simulate import KIND_RUNNERS, consumers_for, gather, run

    results: list = [None] * len(scenarios)
    groups: dict[tuple, list[int]] = {}
    started = {}
    for i, sc in enumerate(scenarios):
        if sc.controller.kind in KIND_RUNNERS:
            results[i] = run(sc)
            continue
        context = RunContext(sc, Kernel(sc, None))
        consumers = consumers_for(sc)
        start(context, consumers)
        started[i] = (context, consumers)
        groups.setdefault(lockstep_key(context), []).append(i)
    for members in groups.values():
        wall0 = time.perf_counter()
        contexts, consumers = zip(*(started[i] for i in members))
        ends = drive_together(contexts, consumers)
        done = [gather(c, list(cons), end) for c, cons, end in zip(contexts, consumers, ends)]
        share = (time.perf_counter() - wall0) / len(members)
        for i, result in zip(members, done):
            result.metrics["wall_seconds"] = share
            results[i] = result
    return results


def batches(tasks: list[dict], size: int, workers: int) -> list[list[dict]]:
    """Consecutive tasks in groups of at most ``size`` (a sweep lists a point's seeds side by
    side, so a group is mostly of one structure), and at least two groups per worker: every
    worker gets some, and a sweep stopped halfway has finished groups to keep."""
    size = max(1, min(size, math.ceil(len(tasks) / (2 * max(workers, 1)))))
    return [tasks[i : i + size] for i in range(0, len(tasks), size)]


def _written(task: dict, result) -> dict:
    """Write a task's run file; its record's status, metrics and error."""
    from ..storage.runfile import write_run

    parent = task.get("parent")
    write_run(task["path"], result, commit_check=None if parent is None else lambda: _check_parent(parent))
    return {"status": result.status, "metrics": result.metrics, "error": None}


def _error(exc: Exception) -> dict:
    return {"status": "error", "metrics": None, "error": _one_line(f"{type(exc).__name__}: {exc}")}


def _check_parent(pid: int) -> None:
    from ..storage.atomic import pid_alive

    if not pid_alive(pid):
        raise SweepGone(f"the sweep (pid {pid}) has exited")


def _worker_init(parent: int) -> None:
    """In each worker: leave Ctrl-C to the parent, die with the sweep, and keep the
    libraries' objects out of the garbage collector's passes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # What the server imported (numpy, h5py, pydantic: ~10^5 objects) lives as long
    # as the worker; without this, every full collection walks all of it again.
    gc.freeze()
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watcher below still ends the worker
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="gyrocli-parent").start()


def _watch_parent(parent: int, every_s: float = 0.5) -> None:
    from ..storage.atomic import pid_alive

    while pid_alive(parent):
        time.sleep(every_s)
    os._exit(1)


def process_pool(tasks: list[dict], workers: int, batch: int = 1) -> Iterator[dict]:
    """Run tasks on local worker processes, ``batch`` at a time per worker
    (:func:`execute_batch`), yielding each result as its batch finishes.

    A pool broken by a dead worker is replaced and the unfinished tasks rerun (at most
    ``MAX_POOL_RESTARTS`` times); what is left is yielded as ``"not-run"``.
    """
    pending = [{**task, "parent": os.getpid()} for task in tasks]
    for attempt in range(MAX_POOL_RESTARTS + 1):
        broken: list[dict] = []
        yield from _one_pool(pending, workers, batch, broken)
        if not broken:
            return
        pending = broken
        if attempt == MAX_POOL_RESTARTS:
            for task in pending:
                yield _lost(task["index"], "a worker process died; run gyro sweep --resume", NOT_RUN)


def _one_pool(tasks: list[dict], workers: int, batch: int, broken: list[dict]) -> Iterator[dict]:
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    with environ(SERVER_ENVIRONMENT):  # inherited by the server or the processes started here
        pool = ProcessPoolExecutor(
            max_workers=min(workers, len(tasks)),
            mp_context=context(),
            initializer=_worker_init,
            initargs=(os.getpid(),),
        )
        try:
            futures = {pool.submit(execute_batch, group): group for group in batches(tasks, batch, workers)}
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    try:
        for fut in as_completed(futures):
            try:
                done = fut.result()
            except BrokenProcessPool:
                broken.extend(futures[fut])  # never started, or its worker was killed: rerun
                continue
            except Exception as exc:  # noqa: BLE001 - the tasks could not be sent or returned
                done = [_lost(task["index"], f"{type(exc).__name__}: {exc}") for task in futures[fut]]
            yield from done
    except BaseException:
        # Ctrl-C, SIGTERM (or the consumer gave up): stop now rather than after the runs in
        # flight; their temporary files are never complete and are removed by the caller.
        _stop(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _stop(pool) -> None:
    procs = list(getattr(pool, "_processes", {}).values())
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=2.0)
        if proc.is_alive():
            proc.kill()


@contextmanager
def dask_runner(scheduler: Any, workers: int, n_tasks: int, batch: int = 1) -> Iterator[Runner]:
    """Connect to (or start) a Dask cluster; yield a runner of tasks on it.

    Raises
    ------
    ScenarioError
        No dask.distributed, or the scheduler cannot be reached (before anything is written).
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ScenarioError("--scheduler: needs dask.distributed (pip install 'gyrocli[sweep]')") from None
    with ExitStack() as stack:
        if not isinstance(scheduler, str):
            client = scheduler  # the caller's Client: used, not closed
        elif scheduler == "local":
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=max(1, min(workers, n_tasks)),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",  # a free port: None is :8787, maybe taken
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            try:
                client = stack.enter_context(Client(scheduler, timeout="10s"))
            except (OSError, ValueError, TypeError) as exc:
                raise ScenarioError(
                    f"--scheduler: cannot connect to {scheduler} ({type(exc).__name__}: {exc})"
                ) from None
        yield lambda tasks: _dask(client, tasks, batch, workers)


def _dask(client, tasks: list[dict], batch: int, workers: int) -> Iterator[dict]:
    from distributed import as_completed

    token = uuid.uuid4().hex[:12]
    groups = batches(tasks, batch, workers)
    # Explicit, unique keys: identical tasks must never be merged as one pure result.
    futures = [
        client.submit(execute_batch, group, key=f"gyrocli-runs-{token}-{group[0]['index']}", pure=False)
        for group in groups
    ]
    members = {fut.key: group for fut, group in zip(futures, groups)}
    try:
        for fut in as_completed(futures):
            try:
                done = fut.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker and the like
                done = [_lost(task["index"], f"{type(exc).__name__}: {exc}") for task in members[fut.key]]
            fut.release()
            yield from done
    except BaseException:
        client.cancel(futures)  # interrupted: the runs not done yet are dropped
        raise


@contextmanager
def runner(scheduler: Any, workers: int, n_tasks: int, batch: int = 1) -> Iterator[Runner]:
    """The executor of a sweep, started (a Dask cluster connected) before any output exists.

    Parameters
    ----------
    scheduler : str, distributed.Client or None
        None for local processes, ``"local"``, an address, or a Client.
    workers : int
        Local worker processes (or the LocalCluster's).
    n_tasks : int
        How many tasks will run (no more workers than tasks are started).
    batch : int
        Runs per task sent to a worker, simulated together (:func:`execute_batch`).

    Yields
    ------
    callable
        ``run(tasks)``: an iterator over the results as they finish.
    """
    if scheduler is None:
        yield lambda tasks: process_pool(tasks, workers, batch)
    else:
        with dask_runner(scheduler, workers, n_tasks, batch) as run:
            yield run


def _lost(index: int, error: str, status: str = "error") -> dict:
    return {
        "index": index,
        "status": status,
        "metrics": None,
        "error": _one_line(error),
        "task_seconds": math.nan,
    }


def executor_name(scheduler: Any) -> str:
    """How a sweep runs.

    Parameters
    ----------
    scheduler : str, distributed.Client or None
        As for :func:`~gyrocli.batch.sweep.run_sweep`.

    Returns
    -------
    str
        ``processes``, ``dask:local`` or ``dask:ADDRESS``.
    """
    if isinstance(scheduler, str):
        return f"dask:{scheduler}"
    if scheduler is not None:
        return f"dask:{getattr(scheduler, 'scheduler_info', dict)().get('address', 'client')}"
    return "processes"

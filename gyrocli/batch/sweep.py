"""Sweeps: parameter grids and Monte Carlo seeds over one scenario, run in parallel.

This module runs a sweep end to end (:func:`run_sweep`); its parts live beside it:

- :mod:`gyrocli.batch.spec`: the sweep file, its grid, seeds and random draws, expanded
  into runs (:func:`load_sweep`);
- :mod:`gyrocli.batch.execute`: one run, or a batch of runs in lockstep, in any process
  (:func:`execute`, :func:`execute_batch`), the local process pool and Dask;
- :mod:`gyrocli.batch.results`: run records, aggregates per grid point, the summary files
  and the completeness mark (the folder layout is described there).

The names of all three stay importable from here.

What a sweep promises: nothing is written before the executor is up (a scheduler that
cannot be reached leaves no folder behind); every file is written atomically; a finished
run is kept whatever happens next, and ``resume=True`` redoes exactly the runs whose file
is missing, partial, of another scenario, or whose metrics fail their checksum; a summary is
marked complete only once every run is recorded.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..storage.atomic import OutputError, check_folder, clean_stale_temps, make_folder, write_json
from ..storage.provenance import provenance
from .execute import (
    NOT_RUN,
    execute,
    execute_batch,
    executor_name,
    process_pool,
    run_together,
    runner,
)
from .results import (
    AGGREGATES_CSV,
    AGGREGATES_JSON,
    COMPLETE,
    MANIFEST,
    STATS,
    SUMMARY_CSV,
    SUMMARY_H5,
    aggregate,
    check_complete,
    counts,
    manifest,
    metric_stats,
    read_sweep_summary,
    record,
    succeeded,
    summary_columns,
    sweep_json,
    write_aggregates,
    write_complete,
    write_summary,
)
from .server import SINGLE_THREADED
from .spec import (
    DRAW_STREAM,
    MAX_SEED,
    RUNS_DIR,
    NormalDraw,
    RunSpec,
    Sweep,
    SweepSpec,
    UniformDraw,
    check_name,
    derive_seeds,
    draw_stream,
    grid_points,
    load_sweep,
)

# Runs per worker task, simulated together (bit for bit as alone): a Monte Carlo's seeds share
# their rate profile's arrays and the task's round trip; 1.03-1.29x the runs/s of one at a
# time on the reference machine, never slower (docs/performance.md).
DEFAULT_BATCH = 8

__all__ = [
    "AGGREGATES_CSV",
    "AGGREGATES_JSON",
    "COMPLETE",
    "DEFAULT_BATCH",
    "DRAW_STREAM",
    "MANIFEST",
    "MAX_SEED",
    "NOT_RUN",
    "RUNS_DIR",
    "SINGLE_THREADED",
    "STATS",
    "SUMMARY_CSV",
    "SUMMARY_H5",
    "NormalDraw",
    "RunSpec",
    "Sweep",
    "SweepResult",
    "SweepSpec",
    "UniformDraw",
    "aggregate",
    "check_complete",
    "check_name",
    "derive_seeds",
    "draw_stream",
    "execute",
    "execute_batch",
    "executor_name",
    "grid_points",
    "load_sweep",
    "manifest",
    "metric_stats",
    "process_pool",
    "read_sweep_summary",
    "run_sweep",
    "run_together",
    "summary_columns",
    "sweep_json",
]


@dataclass
class SweepResult:
    """What a sweep produced.

    Attributes
    ----------
    runs : list of dict
        One record per run, in run order: ``run``, ``point``, ``seed``, ``overrides``,
        ``status`` (``ok``, ``diverged``, ``error`` or ``not-run``), ``metrics`` (the keys
        of ``gyro run --json``), ``file``, ``error``, ``task_seconds``, ``resumed``.
    points : list of dict
        The aggregates per grid point (see :func:`aggregate`).
    summary : dict
        Counts, timing, executor, provenance and ``points``.
    """

    runs: list[dict]
    points: list[dict]
    summary: dict = field(default_factory=dict)


def _plan(sweep: Sweep, out: Path, resume: bool) -> tuple[list[dict], list[dict]]:
    """The records of runs reused by ``resume`` and the tasks still to run (reads only)."""
    from ..storage.runfile import read_metrics, resume_problem

    reused, todo = [], []
    for rs in sweep.runs:
        path = (out / rs.file).resolve()
        if resume and resume_problem(path, rs.sha256()) is None:
            metrics = read_metrics(path)
            reused.append(record(rs, out, metrics["status"], metrics, None, math.nan, resumed=True))
        else:
            todo.append({"index": rs.index, "scenario": rs.scenario, "path": str(path)})
    return reused, todo


def _prepare(out: Path, sweep: Sweep) -> None:
    """Create the folder, drop what a killed run left and the old completeness mark, write the manifest."""
    try:
        make_folder(out / RUNS_DIR)
        for folder in (out, out / RUNS_DIR):
            clean_stale_temps(folder)
        (out / COMPLETE).unlink(missing_ok=True)  # from here on the folder is unfinished
        write_json(out / MANIFEST, manifest(sweep))
    except OSError as exc:
        raise OutputError(f"{out}: cannot write ({exc.strerror or exc})") from None


def _drop_temps(todo: list[dict]) -> None:
    for task in todo:  # runs stopped mid-write: their temporary files are never complete
        path = Path(task["path"])
        for stale in path.parent.glob(f".{path.name}.tmp-*"):
            stale.unlink(missing_ok=True)


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    workers: int | None = None,
    scheduler: Any = None,
    resume: bool = False,
    on_result: Callable[[dict, int, int], None] | None = None,
    batch: int = DEFAULT_BATCH,
) -> SweepResult:
    """Run every run of a sweep that is not done yet and write the summary and aggregates.

    Parameters
    ----------
    sweep : Sweep
        From :func:`load_sweep`.
    out : str or Path
        The output folder (created once the executor is up).
    workers : int, optional
        Worker processes (default ``os.cpu_count()``), each single-threaded
        (``SINGLE_THREADED``). With ``scheduler="local"``, the LocalCluster's workers;
        unused with an address or a Client.
    scheduler : str or distributed.Client, optional
        None for local processes, ``"local"`` for a Dask LocalCluster, a Dask scheduler
        address (``tcp://host:8786``), or a connected ``distributed.Client`` (for instance
        on a dask-jobqueue cluster; left open). Remote workers must see ``out`` at the same
        path and have gyrocli installed.
    resume : bool
        Skip runs whose file is complete, holds the same resolved scenario and whose
        metrics match their checksum.
    on_result : callable, optional
        Called as ``on_result(record, done, total)`` after each run (resumed ones first).
    batch : int
        Runs sent to a worker at a time (consecutive ones, fewer when there are few runs per
        worker): those of one structure are simulated in lockstep, one kernel call stepping
        them side by side. Every run's metrics are the same bits whatever the batch
        (``execute.execute_batch``); 1 runs each alone.

    Returns
    -------
    SweepResult

    Raises
    ------
    ScenarioError
        The output cannot be written or the scheduler cannot be reached (nothing written).

    Notes
    -----
    Each run file is written atomically, so an interrupted sweep (Ctrl-C, SIGTERM, a killed
    worker) keeps every finished run and leaves no file that looks complete but is not;
    ``resume=True`` then redoes only the rest. The summary, aggregates and the completeness
    mark are written once every run is recorded.
    """
    t_start = time.perf_counter()
    workers = workers or os.cpu_count() or 1
    out = check_folder(Path(out))
    reused, todo = _plan(sweep, out, resume)
    records: list[dict | None] = [None] * len(sweep.runs)
    total, done = len(sweep.runs), 0
    with ExitStack() as stack:
        run = stack.enter_context(runner(scheduler, workers, len(todo), batch)) if todo else None
        _prepare(out, sweep)
        for rec in reused:
            records[rec["run"]] = rec
            done += 1
            if on_result is not None:
                on_result(rec, done, total)
        t_exec = time.perf_counter()
        try:
            for res in run(todo) if run is not None else ():
                rs = sweep.runs[res["index"]]
                rec = record(rs, out, res["status"], res["metrics"], res["error"], res["task_seconds"])
                records[rs.index] = rec
                done += 1
                if on_result is not None:
                    on_result(rec, done, total)
        except BaseException:
            _drop_temps(todo)
            raise
    t_end = time.perf_counter()
    clean_stale_temps(out / RUNS_DIR)  # left by a worker killed mid-write
    final = [r for r in records if r is not None]
    points = aggregate(sweep, final)
    write_summary(out, sweep, final)
    write_aggregates(out, points)
    write_complete(out, sweep, len(final))
    return SweepResult(
        final,
        points,
        _summary(sweep, out, final, points, scheduler, workers, len(todo), (t_start, t_exec, t_end)),
    )


def _summary(sweep, out, final, points, scheduler, workers, executed, times) -> dict:
    t_start, t_exec, t_end = times
    n = counts(final)
    finished = n["ok"] + n["diverged"]
    n_success = sum(succeeded(r) for r in final)
    return {
        "name": sweep.name,
        "sweep": str(sweep.path),
        "base": str(sweep.base),
        "out": str(out),
        "set": sweep.spec.set_,
        "runs": len(final),
        "ok": n["ok"],
        "diverged": n["diverged"],
        "errors": n["error"],
        "not_run": n["not-run"],
        "resumed": len(final) - executed,
        "success_rate": n_success / finished if finished else None,
        "executor": executor_name(scheduler),
        "workers": workers if scheduler in (None, "local") else None,
        "wall_seconds": t_end - t_start,
        "runs_per_second": executed / (t_end - t_exec) if executed else None,
        "provenance": provenance(),
        "points": points,
    }

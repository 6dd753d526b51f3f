"""``gyro sweep`` and ``gyro compare``.

``gyro sweep SWEEP.yaml [-o DIR] [--set k=v] [--seeds N] [--traces] [--workers N]
[--scheduler ADDRESS|local] [--resume] [--allow-diverged] [--json]`` runs a grid and/or
Monte Carlo (see :mod:`gyrocli.batch.sweep`). Exit status: 0 every run ok; 3 a run diverged
(0 with ``--allow-diverged``); 1 a run failed with an error or was not run; 2 bad input;
130 interrupted by Ctrl-C (SIGINT), 143 stopped by SIGTERM (finished runs are kept: rerun
with ``--resume``).

``gyro compare A B [--rtol R] [--atol A] [--metrics m1,m2] [--stat median] [--json]``
compares run files, sweep folders, metrics JSON files or datasheets (see :mod:`gyrocli.batch.compare`);
exit 0 when every compared metric is within tolerance, 1 when one is not (or is on one
side only), 2 for bad input or nothing to compare.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from .common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    AllowDivergedOption,
    AllowLargeOption,
    ResumeOption,
    SchedulerOption,
    Terminated,
    WorkersOption,
    sigterm_as_interrupt,
)

EXIT_RUN_FAILED = 1
# The last paragraph of each --help (\b: click keeps the lines as written).
SWEEP_EXAMPLES = """\b
Examples:
  gyro sweep configs/sweep_paper_mc.yaml -o runs/mc
  gyro sweep configs/sweep_paper_mc.yaml --seeds 4 -s observer.kind=ekf
  gyro sweep configs/sweep_paper_mc.yaml -o runs/mc --resume
  gyro sweep configs/sweep_sampled.yaml --allow-diverged"""
COMPARE_EXAMPLES = """\b
Examples:
  gyro compare tests/baselines/paper.json runs/paper.h5
  gyro compare runs/mc runs/mc-new --stat p95 --json
  gyro compare runs/a.h5 runs/b.h5 --metrics "angle_error_*,param_rel_error.*"
"""


def register(app: typer.Typer) -> None:
    """Add the sweep and compare commands to the typer app.

    Parameters
    ----------
    app : typer.Typer
        The ``gyro`` application.
    """
    app.command("sweep", epilog=SWEEP_EXAMPLES)(sweep)
    app.command("compare", epilog=COMPARE_EXAMPLES)(compare)


SetOption = Annotated[
    list[str],
    typer.Option(
        "--set",
        "-s",
        metavar="KEY=VALUE",
        help="Fix a key for this sweep: dotted.key=value (YAML); pins a grid key. A mapping merges "
        "into the block: plant.orbit={semi_major: 2e-6} keeps the orbit's other keys.",
    ),
]


def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="Sweep YAML file.", metavar="SWEEP.yaml")],
    out: Annotated[
        Path | None, typer.Option("-o", "--out", help="Output folder (default runs/SWEEP-NAME).")
    ] = None,
    overrides: SetOption = [],  # noqa: B006 - typer reads the default, never mutates it
    seeds: Annotated[
        int | None, typer.Option("--seeds", min=1, help="Number of seeds, replacing the file's.")
    ] = None,
    traces: Annotated[
        bool | None,
        typer.Option("--traces/--no-traces", help="Store every run's traces (default: the file's; off)."),
    ] = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    resume: ResumeOption = False,
    allow_diverged: AllowDivergedOption = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print runs and summary as one JSON object on stdout.")
    ] = False,
    allow_large: AllowLargeOption = False,
) -> None:
    """Run a sweep: a grid and/or Monte Carlo over seeds, one HDF5 file per run.

    Exit status: 0 every run ok; 3 a run diverged (0 with --allow-diverged);
    1 a run failed or was not run; 2 bad input;
    130 interrupted (Ctrl-C), 143 stopped (SIGTERM): finished runs are kept, --resume does the rest.
    """
    from ..batch.sweep import load_sweep
    from ..scenario import ScenarioError, split_override
    from .common import fail

    try:
        pairs = dict(split_override(item) for item in overrides)
        sw = load_sweep(sweep_file, pairs, seeds, traces, allow_large=allow_large)
    except ScenarioError as exc:
        fail(str(exc))
    if scheduler is not None and scheduler != "local":
        if "://" not in scheduler:
            fail(f"--scheduler: expected 'local' or an address like tcp://host:8786, got {scheduler!r}")
        if workers is not None:
            fail("--workers: a remote scheduler's cluster sets its own workers")
    out = out if out is not None else Path("runs") / sw.name
    result = _run(sw, out, workers, scheduler, resume)
    _finish(result, out, as_json, allow_diverged)


def _run(sw, out: Path, workers, scheduler, resume: bool):
    """Run the sweep with a progress bar in a terminal; bad input and stops end the command."""
    from ..batch.sweep import run_sweep
    from ..scenario import ScenarioError
    from .common import err_console, fail

    bar = _progress(err_console, len(sw.runs), sw.name)
    try:
        with sigterm_as_interrupt():
            if bar is None:
                return run_sweep(sw, out, workers, scheduler, resume)
            with bar:
                task = bar.add_task(sw.name, total=len(sw.runs), diverged=0, failed=0)

                def tick(rec: dict, done: int, total: int) -> None:
                    fields = bar.tasks[0].fields
                    bar.update(
                        task,
                        completed=done,
                        diverged=fields["diverged"] + (rec["status"] == "diverged"),
                        failed=fields["failed"] + (rec["status"] in ("error", "not-run")),
                    )

                return run_sweep(sw, out, workers, scheduler, resume, on_result=tick)
    except ScenarioError as exc:
        fail(str(exc))
    except KeyboardInterrupt as exc:
        how = "stopped (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        typer.echo(f"{how}: finished runs are kept in {out}; rerun with --resume to do the rest", err=True)
        raise typer.Exit(EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED) from None


def _finish(result, out: Path, as_json: bool, allow_diverged: bool) -> None:
    """Print the result, then exit with the sweep's status (see the command's help)."""
    from ..batch.sweep import sweep_json

    s = result.summary
    if as_json:
        sys.stdout.write(json.dumps(sweep_json(result)) + "\n")
    else:
        _print_points(result.points)
        rate = f", {s['runs_per_second']:.3g} runs/s" if s["runs_per_second"] else ""
        not_run = f", {s['not_run']} not run" if s["not_run"] else ""
        typer.echo(
            f"{s['runs']} runs ({s['ok']} ok, {s['diverged']} diverged, "
            f"{s['errors']} errors{not_run}, {s['resumed']} resumed) in {s['wall_seconds']:.1f} s"
            f"{rate} on {s['executor']}; wrote {out}"
        )
    failed = [r for r in result.runs if r["status"] in ("error", "not-run")]
    if failed:
        typer.echo(
            f"error: {len(failed)} run(s) failed or not run, e.g. run {failed[0]['run']} "
            f"(seed {failed[0]['seed']}): {failed[0]['error']}",
            err=True,
        )
        raise typer.Exit(EXIT_RUN_FAILED)
    if s["diverged"] and not allow_diverged:
        typer.echo(
            f"error: {s['diverged']} of {s['runs']} runs diverged (exit {EXIT_DIVERGED}; "
            "--allow-diverged accepts them)",
            err=True,
        )
        raise typer.Exit(EXIT_DIVERGED)


def _progress(console, total: int, name: str):
    """A rich progress bar over runs with an ETA, on stderr when it is a terminal."""
    if not console.is_terminal:
        return None
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[diverged]} diverged, {task.fields[failed]} failed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


def _print_points(points: list[dict]) -> None:
    from rich.table import Table

    from .common import stdout_console

    table = Table(title="per grid point: median \\[p5, p95] over the runs that did not diverge")
    keys = list(dict.fromkeys(k for p in points for k in p["overrides"]))
    for k in keys:
        table.add_column(k, justify="right")
    shown = ("angle_error_std_deg", "param_rel_error.m", "param_rel_error.kxx")
    for col in ("runs", "ok", "success", *shown):
        table.add_column(col, justify="right")
    for p in points:
        cells = [_fmt(p["overrides"].get(k)) for k in keys]
        cells += [str(p["runs"]), str(p["ok"]), _fmt(p["success_rate"])]
        for name in shown:
            st = _stat(p["metrics"], name)
            cells.append(
                "-" if st.get("median") is None else f"{st['median']:.3g} [{st['p5']:.3g}, {st['p95']:.3g}]"
            )
        table.add_row(*cells)
    stdout_console().print(table)


def _stat(metrics: dict, dotted: str) -> dict:
    return metrics.get(dotted, {})


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (dict, list)):
        return json.dumps(value, separators=(",", ":"))
    return str(value)


def compare(
    a: Annotated[str, typer.Argument(help="Run file, sweep folder, metrics JSON or datasheet.", metavar="A")],
    b: Annotated[str, typer.Argument(help="Run file, sweep folder, metrics JSON or datasheet.", metavar="B")],
    rtol: Annotated[
        float | None,
        typer.Option("--rtol", min=0, help="Relative tolerance (default: a baseline's own, else 1e-6)."),
    ] = None,
    atol: Annotated[
        float | None,
        typer.Option("--atol", min=0, help="Absolute tolerance (default: a baseline's own, else 0)."),
    ] = None,
    metrics: Annotated[
        str | None,
        typer.Option(
            "--metrics", help="Comma-separated metrics, prefixes or globs (default: all but timing)."
        ),
    ] = None,
    stat: Annotated[
        str, typer.Option("--stat", help="Statistic compared for sweeps: median, mean, std, p5, p95.")
    ] = "median",
    as_json: Annotated[
        bool, typer.Option("--json", help="Print rows, failures and tolerances as one JSON object.")
    ] = False,
) -> None:
    """Compare metrics of two runs, sweeps or baselines; exit 1 if any is beyond tolerance.

    Exit status: 0 every compared value within tolerance;
    1 a value beyond it, or a metric on one side only (leave it out with --metrics);
    2 bad input, an unfinished sweep folder, or nothing to compare.
    """
    from ..batch.compare import compare_paths, comparison_json, render
    from ..scenario import ScenarioError
    from .common import fail, stdout_console

    names = None
    if metrics is not None:
        names = [m.strip() for m in metrics.split(",") if m.strip()]
        if not names:
            fail("--metrics: give at least one metric name")
    try:
        result = compare_paths(a, b, rtol, atol, names, stat)
    except ScenarioError as exc:
        fail(str(exc))
    if as_json:
        sys.stdout.write(json.dumps(comparison_json(result, a, b), allow_nan=False) + "\n")
    else:
        render(result, a, b, console=stdout_console())
    if result.failures:
        raise typer.Exit(1)

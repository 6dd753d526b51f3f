"""``gyro characterize``: a test plan in the manner of IEEE Std 1431 on a scenario's gyroscope.

``gyro characterize SCENARIO [--plan PLAN.yaml] [-o DIR] [--workers N | --scheduler ADDR]
[--resume] [--allow-diverged] [--json]`` runs the plan's series (see
:mod:`gyrocli.bench`) through the sweep machinery and writes ``DIR/datasheet.json``,
``datasheet.md``, ``datasheet.html`` and ``DIR/figures/``. Exit status: 0 every run of the
plan finished ok (the rate-limit probes may diverge: that is what they look for); 3 a run
outside the rate limit diverged (0 with ``--allow-diverged``); 1 a run failed; 2 bad input;
130 / 143 interrupted or stopped (finished runs are kept: rerun with ``--resume``).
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
    ScenarioSetOption,
    SchedulerOption,
    Terminated,
    WorkersOption,
    sigterm_as_interrupt,
)

EXIT_RUN_FAILED = 1


def register(app: typer.Typer) -> None:
    """Add the characterize command to the typer app."""
    app.command("characterize")(characterize)


def characterize(
    scenario: Annotated[
        Path, typer.Argument(help="Scenario YAML: the gyroscope to test.", metavar="SCENARIO.yaml")
    ],
    plan: Annotated[
        Path | None,
        typer.Option(
            "--plan", "-p", help="Test plan YAML (default: the full plan, configs/plan_ieee1431.yaml)."
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("-o", "--out", help="Output folder (default runs/SCENARIO-NAME-datasheet).")
    ] = None,
    overrides: ScenarioSetOption = [],  # noqa: B006 - typer reads the default, never mutates it
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    resume: ResumeOption = False,
    allow_diverged: AllowDivergedOption = False,
    allow_large: AllowLargeOption = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the datasheet as JSON on stdout.")] = False,
) -> None:
    """Characterize a gyroscope: its datasheet, by IEEE Std 1431-2004's tests.

    Scale factor, drift, rate limit, bandwidth, noise and turn-on, measured on
    the scenario's gyroscope: plant, noise, observer, controller, angle flow.
    The plan replaces only the rate after the start-up, the duration, windows.

    Exit status: 0 every test run ok; 3 a test run diverged (0 with
    --allow-diverged); 1 a run failed; 2 bad input (nothing written);
    130 / 143 interrupted: finished runs are kept, --resume does the rest.

    \b
    Examples:
      gyro characterize configs/paper.yaml --plan configs/plan_quick.yaml
      gyro characterize configs/whole_angle.yaml -o runs/wa --scheduler local
      gyro compare runs/paper-datasheet runs/wa
    """
    from ..bench.plan import load_plan
    from ..scenario import ScenarioError, split_override
    from .common import fail

    if scheduler is not None and scheduler != "local" and "://" not in scheduler:
        fail(f"--scheduler: expected 'local' or an address like tcp://host:8786, got {scheduler!r}")
    if not scenario.is_file():
        fail(f"{scenario}: no such scenario file")
    try:
        test_plan = load_plan(plan)
        pairs = dict(split_override(item) for item in overrides)
    except ScenarioError as exc:
        fail(str(exc))
    out = out if out is not None else Path("runs") / f"{scenario.stem}-datasheet"
    ch = _run(scenario, test_plan, out, pairs, workers, scheduler, resume, allow_large)
    doc = _write(ch, out)
    _finish(doc, out, as_json, allow_diverged)


def _run(scenario, plan, out, pairs, workers, scheduler, resume, allow_large):
    from ..bench.characterize import characterize as run_plan
    from ..scenario import ScenarioError
    from .common import err_console, fail

    def progress(stage: str, done: int, total: int) -> None:
        if err_console.is_terminal:
            err_console.print(f"\r{stage}: {done}/{total} runs", end="")
            if done == total:
                err_console.print()

    try:
        with sigterm_as_interrupt():
            return run_plan(scenario, plan, out, pairs, workers, scheduler, resume, allow_large, progress)
    except ScenarioError as exc:
        fail(str(exc))
    except KeyboardInterrupt as exc:
        how = "stopped (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        typer.echo(f"{how}: finished runs are kept in {out}; rerun with --resume to do the rest", err=True)
        raise typer.Exit(EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED) from None


def _write(ch, out: Path) -> dict:
    """datasheet.json, .md, .html and the figures, each file atomically."""
    from ..bench import datasheet as D
    from ..report.datasheet_page import render
    from ..storage.atomic import make_folder, write_bytes, write_text

    doc = D.document(ch)
    page, pngs = render(doc)
    make_folder(out / "figures")
    doc["figures"] = [f"figures/{name}.png" for name in pngs]
    for name, png in pngs.items():
        write_bytes(out / "figures" / f"{name}.png", png)
    D.write(out, doc)
    write_text(out / D.HTML_NAME, page)
    return doc


def _finish(doc: dict, out: Path, as_json: bool, allow_diverged: bool) -> None:
    if as_json:
        sys.stdout.write(json.dumps(doc) + "\n")
    else:
        _print_table(doc)
        typer.echo(f"wrote {out}/datasheet.json, datasheet.md, datasheet.html")
    if doc["errors"]:
        typer.echo(f"error: {len(doc['errors'])} test run(s) failed, e.g. {doc['errors'][0]}", err=True)
        raise typer.Exit(EXIT_RUN_FAILED)
    if doc["diverged"] and not allow_diverged:
        typer.echo(
            f"error: {len(doc['diverged'])} test run(s) diverged ({', '.join(doc['diverged'][:4])}); "
            f"marked in the datasheet (exit {EXIT_DIVERGED}; --allow-diverged for 0)",
            err=True,
        )
        raise typer.Exit(EXIT_DIVERGED)


def _print_table(doc: dict) -> None:
    from rich.table import Table

    from .common import stdout_console

    table = Table(title=f"Datasheet: {doc['scenario_name']}")
    for col in ("parameter", "value", "unit", "test"):
        table.add_column(col, justify="right" if col == "value" else "left")
    for r in doc["rows"]:
        table.add_row(
            r["parameter"], "n/a" if r["value"] is None else f"{r['value']:.6g}", r["unit"], r["test"]
        )
    stdout_console().print(table)

"""``gyro validate`` and ``gyro run``: one scenario, checked or simulated.

The run table shows the paper's figures in a ``paper`` column only when the scenario is the
paper's reference case unchanged (``configs/paper.yaml``, whatever its name, seed, output or
extra analyses); beside another scenario the column says so in its header. Rows of features
that are off (the start-up fit, the park, the change detector, divergence) are left out of
the table; the JSON keeps them, as null.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..analysis.metrics import flatten
from ..scenario import ScenarioError, load_scenario, scenario_yaml, split_override
from ..scenario.budget import check_budget, run_cost
from ..scenario.presets import is_paper_case
from .common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    ScenarioSetOption,
    Terminated,
    err_console,
    fail,
    sigterm_as_interrupt,
    stdout_console,
)


def register(app: typer.Typer) -> None:
    """Add the validate and run commands to the typer app."""
    app.command()(validate)
    app.command()(run)


def _load(scenario: Path, overrides: list[str], seed: int | None, allow_large: bool):
    pairs = dict(split_override(item) for item in overrides)
    if seed is not None:
        pairs["seed"] = seed
    sc, base = load_scenario(scenario, pairs)
    check_budget(run_cost(sc), str(scenario), allow_large)
    return sc, base


def _check_writable(out: Path) -> None:
    """Refuse, before the simulation, an output that cannot be written (one line, exit 2)."""
    from ..storage.atomic import check_output, clean_stale_temps

    try:
        target = check_output(out)
    except ScenarioError as exc:
        fail(str(exc))
    clean_stale_temps(target.parent if str(target.parent) else Path("."))  # a killed run's leftovers


AllowLarge = Annotated[
    bool,
    typer.Option(
        "--allow-large", help="Run even if the estimated memory (4 GB) or time (1 h) is beyond the limit."
    ),
]


def validate(
    scenario: Annotated[Path, typer.Argument(help="Scenario YAML file.")],
    overrides: ScenarioSetOption = [],  # noqa: B006 - typer reads the default, never mutates it
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the resolved scenario as one JSON object.")
    ] = False,
    allow_large: AllowLarge = False,
) -> None:
    """Validate a scenario and print it resolved (every default filled in), as YAML or JSON.

    Exit 0 when the scenario is valid, 2 when it is not (one line naming
    the key or file).

    \b
    Examples:
      gyro validate configs/paper.yaml
      gyro validate configs/paper.yaml --json -s observer.kind=ekf
    """
    try:
        sc, _ = _load(scenario, overrides, None, allow_large)
    except ScenarioError as exc:
        fail(str(exc))
    if as_json:
        sys.stdout.write(json.dumps(sc.model_dump(mode="json")) + "\n")
    else:
        typer.echo(scenario_yaml(sc), nl=False)


def _simulate(sc, show: bool, steps: int):
    """Run the scenario, with a progress bar on long runs in a terminal."""
    from ..pipeline.simulate import run as simulate_run

    if not show:
        return simulate_run(sc)
    from rich.progress import BarColumn, Progress, TimeRemainingColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        "[progress.percentage]{task.percentage:>3.0f}%",
        TimeRemainingColumn(),
        console=err_console,
        transient=True,
    ) as bar:
        task = bar.add_task(f"simulating {steps:,} steps", total=1.0)
        return simulate_run(sc, progress=lambda f: bar.update(task, completed=f))


def run(
    scenario: Annotated[Path, typer.Argument(help="Scenario YAML file.")],
    out: Annotated[
        Path | None, typer.Option("-o", "--out", help="Output HDF5 (default runs/NAME.h5).")
    ] = None,
    seed: Annotated[
        int | None, typer.Option("--seed", metavar="N", help="Noise seed (overrides the scenario's).")
    ] = None,
    overrides: ScenarioSetOption = [],  # noqa: B006
    as_json: Annotated[bool, typer.Option("--json", help="Print the metrics as one JSON object.")] = False,
    allow_large: AllowLarge = False,
) -> None:
    """Run one scenario: HDF5 traces and the paper's metrics (docs/metrics.md).

    Exit 0 when the run is ok, 2 for bad input (nothing written), 3 when
    the simulation diverged (the file is still written, marked diverged).

    \b
    Examples:
      gyro run configs/paper.yaml
      gyro run configs/paper.yaml --json --seed 7 -o runs/s7.h5
      gyro run configs/paper.yaml -s noise.sigma=4e-5 -s observer.kind=ekf
    """

    try:
        sc, _ = _load(scenario, overrides, seed, allow_large)
    except ScenarioError as exc:
        fail(str(exc))
    if out is None:
        from ..storage.atomic import make_folder

        try:
            make_folder("runs")
        except ScenarioError as exc:
            fail(str(exc))
        out = Path("runs") / f"{scenario.stem}.h5"
    _check_writable(out)

    steps = int(round(sc.simulation.duration * sc.simulation.sample_rate))
    show = not as_json and steps > 1_000_000 and err_console.is_terminal
    try:
        with sigterm_as_interrupt():  # SIGTERM like Ctrl-C: the half-written temp file removed
            result = _simulate_and_write(sc, show, steps, out)
    except KeyboardInterrupt as exc:
        how = "stopped (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        typer.echo(f"{how}: nothing written to {out}", err=True)
        raise typer.Exit(EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED) from None
    result.metrics["output"] = str(out)
    if as_json:
        sys.stdout.write(json.dumps(result.metrics) + "\n")
    else:
        print_metrics(
            result.metrics,
            sc.reference.metrics,
            title=f"{sc.name}: {result.status}",
            paper_header=_paper_header(sc),
            hidden=_rows_off(sc, result.metrics),
        )
        typer.echo(LAG_FOOTNOTE)
        typer.echo(f"wrote {out}")
    if result.status != "ok":
        typer.echo(
            f"error: simulation diverged at t = {result.metrics['diverged_at_s']:.6g} s "
            f"(file {out} marked diverged)",
            err=True,
        )
        raise typer.Exit(EXIT_DIVERGED)


# Keys that say nothing about the reference case: a copy of it under another name, seed or
# output file, or with an extra analysis on, is still the paper's case.
LAG_FOOTNOTE = (
    "* angle_error_std_deg is scored against the true angle one filter lag (lag_s) earlier, as the paper\n"
    "  does; the uncompensated std against the true angle at the same instant. The uncompensated one can\n"
    "  be the smaller when the run's own error moves with the rate and cancels part of the lag term\n"
    "  (docs/metrics.md). angle_error_max_deg is the error's worst excursion about its own mean over\n"
    "  the window: the angle's zero (angle_offset_deg) is taken out, as the std takes it out."
)


def _paper_header(sc) -> str:
    if not sc.reference.metrics:
        return ""
    return "paper" if is_paper_case(sc) else "paper's case (different scenario)"


def _rows_off(sc, metrics: dict) -> set[str]:
    """The table rows of features this run does not use (their JSON values are null)."""
    off = set()
    if sc.observer.startup_fit_s <= 0:
        off |= {"startup_fit_rms_um_s", "startup_fit_taken"}
    if not sc.controller.park.enabled or metrics.get("park_turn_deg") is None:
        off.add("park_turn_deg")
    if not sc.observer.change_detection.enabled:
        off |= {"resets", "first_reset_s"}
    if metrics.get("diverged_at_s") is None:
        off.add("diverged_at_s")
    return off


def _simulate_and_write(sc, show: bool, steps: int, out: Path):
    """Run the scenario and write its file; bad input only the run can see is one line, exit 2."""
    from ..storage.runfile import write_run

    try:
        result = _simulate(sc, show, steps)
    except ScenarioError as exc:
        fail(str(exc))
    try:
        write_run(out, result)
    except ScenarioError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"{out}: cannot write ({exc.strerror or exc})")
    return result


def print_metrics(
    metrics: dict,
    reference: dict,
    title: str = "",
    paper_header: str = "paper",
    hidden: set[str] = frozenset(),
) -> None:
    """A rich table of our metrics, with the paper's figure beside each where it has one.

    paper_header names the column of reference figures ("" leaves it out); the keys in
    hidden are left out of the table.
    """
    ref = flatten(reference) if paper_header else {}
    table = Table(title=title)
    table.add_column("metric")
    table.add_column("gyrocli", justify="right")
    if ref:
        table.add_column(paper_header, justify="right")
    for key, value in flatten(metrics).items():
        if key == "output" or key in hidden:
            continue
        cells = [key, _fmt(value)]
        if ref:
            cells.append(_fmt(ref.get(key)) if key in ref else "")
        table.add_row(*cells)
    stdout_console().print(table)


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)

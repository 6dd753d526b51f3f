"""``characterize``: the plan run on a scenario's gyroscope, and the datasheet's figures.

The output folder holds what was run and what came of it::

    DIR/scenario.yaml          the scenario as characterized (rate replaced by the plan's)
    DIR/plan.yaml              the plan, every default filled in
    DIR/series.yaml            the plan's runs as one sweep file (gyro sweep can rerun it)
    DIR/series/                that sweep's folder: runs/*.h5, summary.csv, complete.json
    DIR/rate_limit/round-K/    the rate limit's bisection rounds, each a sweep
    DIR/datasheet.json|md|html and DIR/figures/

Every run goes through :func:`gyrocli.batch.sweep.run_sweep`, so local processes, Dask and
``resume`` work as in ``gyro sweep``.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..batch.spec import load_sweep
from ..batch.sweep import run_sweep
from ..scenario import ScenarioError, load_scenario
from ..storage.atomic import make_folder, write_text
from . import rate_limit as RL
from . import series as S
from .plan import Plan

Progress = Callable[[str, int, int], None]


@dataclass
class Characterization:
    """The results of every series, the runs behind them, and what failed."""

    scenario: dict  # as characterized: the rate replaced, every default filled in
    plan: Plan
    startup_s: float
    results: dict[str, dict] = field(default_factory=dict)
    diverged: list[str] = field(default_factory=list)  # outside the rate-limit bisection
    errors: list[str] = field(default_factory=list)
    executor: str = ""  # where the runs ran ("processes", "dask:ADDRESS", ...)
    runs: int = 0  # runs done or resumed, the bisection's included

    @property
    def scenario_name(self) -> str:
        return str(self.scenario.get("name", "scenario"))

    @property
    def scenario_yaml(self) -> str:
        return yaml.safe_dump(self.scenario, sort_keys=False)


def startup_period(plan: Plan, scenario) -> float:
    """When the plan's rate begins: the plan's ``startup_s``, else the scenario's ``rate.start_s``."""
    return plan.startup_s if plan.startup_s is not None else float(scenario.rate.start_s)


def base_scenario(scenario_path: Path, plan: Plan, overrides: dict | None = None) -> tuple[dict, float]:
    """The scenario (with ``overrides``, dotted keys as ``gyro run --set``) as characterized:
    its rate zero until the start-up ends (the plan sets the rest per run), the published
    reference figures dropped (they are of another rate)."""
    sc, _ = load_scenario(scenario_path, overrides)
    t0 = startup_period(plan, sc)
    raw = sc.model_dump(mode="json")
    raw["rate"] = S.rate_block(t0)
    raw.pop("reference", None)
    return raw, t0


def _write_inputs(out: Path, ch: Characterization) -> None:
    """The scenario and the plan as run: every sweep of the plan takes ``scenario.yaml`` as its base."""
    make_folder(out)
    write_text(out / "scenario.yaml", ch.scenario_yaml)
    write_text(out / "plan.yaml", yaml.safe_dump(ch.plan.model_dump(mode="json"), sort_keys=False))


def _write_sweep(path: Path, name: str, base: str, runs: list[S.Probe]) -> Path:
    write_text(path, yaml.safe_dump(S.sweep_document(name, base, runs), sort_keys=False))
    return path


def _records(result, sweep, out: Path, runs: list[S.Probe]) -> list[S.Record]:
    by_name = {p.name: p for p in runs}
    recs = []
    for rec in result.runs:
        probe = by_name[sweep.runs[rec["run"]].overrides["case"]]
        recs.append(S.Record(probe, rec["status"], rec["metrics"] or {}, out / rec["file"], rec.get("error")))
    return recs


def characterize(
    scenario_path: str | Path,
    plan: Plan,
    out: str | Path,
    overrides: dict | None = None,
    workers: int | None = None,
    scheduler: Any = None,
    resume: bool = False,
    allow_large: bool = False,
    on_progress: Progress | None = None,
) -> Characterization:
    """Run the plan on the scenario's gyroscope; every series' figures (see :mod:`.series`).

    Raises
    ------
    ScenarioError
        Bad scenario or plan, an output that cannot be written, a scheduler that cannot be
        reached (one line).
    """
    out = Path(out)
    raw, t0 = base_scenario(Path(scenario_path), plan, overrides)
    fs = float(raw["simulation"]["sample_rate"])
    # The exact split of the angle error by cause is the paper's observer family's (it reruns
    # the scenario with the true parameters in the controller).
    attribute = raw["controller"]["kind"] == "adaptive" and raw["observer"]["kind"] == "lyapunov"
    runs = S.probes(plan, t0, fs, attribute)
    ch = Characterization(raw, plan, t0)
    with _removed_on_bad_input(out):
        _write_inputs(out, ch)
        if runs:
            sweep = load_sweep(
                _write_sweep(out / "series.yaml", "series", "scenario.yaml", runs), allow_large=allow_large
            )
            result = run_sweep(
                sweep, out / "series", workers, scheduler, resume, _tick(on_progress, "test series")
            )
            records = _records(result, sweep, out / "series", runs)
            ch.executor, ch.runs = result.summary["executor"], len(result.runs)
            _read_series(ch, records)
    if plan.rate_limit.enabled:
        ch.results["rate_limit"] = _rate_limit(
            ch, out, (workers, scheduler, resume, allow_large), on_progress
        )
    return ch


def _read_series(ch: Characterization, records: list[S.Record]) -> None:
    for r in records:
        if r.status == "diverged":
            ch.diverged.append(r.probe.name)
        elif r.status != "ok":
            ch.errors.append(f"{r.probe.name}: {r.error or r.status}")
    group = {name: [r for r in records if r.probe.series == name] for name in S.SERIES}
    if group["scale_factor"]:
        ch.results["scale_factor"] = S.scale_factor_result(group["scale_factor"])
    if group["drift"]:
        ch.results["drift"] = S.drift_result(group["drift"], ch.scenario["plant"])
    if group["transfer"]:
        ch.results["transfer"] = S.transfer_result(group["transfer"])
    if group["noise"]:
        (zero,) = group["noise"]
        if ch.plan.noise.enabled:
            ch.results["noise"] = S.noise_result(zero, float(ch.scenario["angle"]["cutoff_hz"]))
        if ch.plan.turn_on.enabled:
            ch.results["turn_on"] = S.turn_on_result(zero, ch.plan)


@contextmanager
def _removed_on_bad_input(out: Path):
    """A folder this call creates is removed again if the plan's sweep refuses to start (too
    large, a scheduler that cannot be reached): bad input leaves nothing behind."""
    created = not out.exists()
    try:
        yield
    except ScenarioError:
        if created and out.is_dir() and not any(out.glob("series/runs/*.h5")):
            shutil.rmtree(out, ignore_errors=True)
        raise


def _tick(on_progress: Progress | None, stage: str):
    if on_progress is None:
        return None
    return lambda rec, done, total: on_progress(stage, done, total)


def _rate_limit(ch: Characterization, out: Path, how: tuple, on_progress: Progress | None) -> dict:
    """The bisection, a sweep per round in ``DIR/rate_limit/round-K``."""
    workers, scheduler, resume, allow_large = how
    plan, t0 = ch.plan, ch.startup_s
    test = plan.rate_limit
    brackets = {"+": RL.Bracket({}), "-": RL.Bracket({})}
    tried: list[dict] = []
    folder = out / "rate_limit"
    make_folder(folder)
    for k in range(test.rounds):
        todo = {
            sign: [r for r in b.candidates(test, k == 0) if r not in b.results]
            for sign, b in brackets.items()
        }
        runs = [
            S.constant_rate_probe(
                "rate_limit", f"{sign}{r:g}", r if sign == "+" else -r, t0, plan.settle_s, test.window_s, None
            )
            for sign, rates in todo.items()
            for r in rates
        ]
        if not runs:
            break
        sweep_file = _write_sweep(folder / f"round-{k + 1}.yaml", f"round-{k + 1}", "../scenario.yaml", runs)
        sweep = load_sweep(sweep_file, allow_large=allow_large)
        tick = _tick(on_progress, f"rate limit, round {k + 1}")
        result = run_sweep(sweep, folder / f"round-{k + 1}", workers, scheduler, resume, tick)
        ch.executor, ch.runs = result.summary["executor"], ch.runs + len(result.runs)
        for rec in result.runs:
            name = sweep.runs[rec["run"]].overrides["case"]
            sign, rate = name[0], float(name[1:])
            ok = RL.held(rec["status"], rec["metrics"], test.error_bound_deg)
            brackets[sign].results[rate] = ok
            err = (rec["metrics"] or {}).get("angle_error_max_deg")
            tried.append(
                {
                    "round": k + 1,
                    "rate_dps": rate if sign == "+" else -rate,
                    "status": rec["status"],
                    "angle_error_max_deg": err if err is None or math.isfinite(err) else None,
                    "held": ok,
                }
            )
    return RL.summary(brackets, tried, test)

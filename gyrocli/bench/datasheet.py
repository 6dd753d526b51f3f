"""The datasheet: one table in the order of IEEE Std 1431's specification format, as JSON and
Markdown (the HTML page with its figures is :mod:`gyrocli.report.datasheet_page`).

Each row is a parameter, its value and unit, the test it comes from and the conditions.
``datasheet.json`` also holds ``metrics``, the rows' values by key, so ``gyro compare`` reads
two datasheets as it reads two runs; and everything behind the rows (``series``), the
scenario and the plan, and the gyrocli version and commit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..batch.compare import DATASHEET_JSON as JSON_NAME
from ..batch.compare import DATASHEET_KIND
from ..storage.atomic import write_json, write_text
from ..storage.provenance import provenance
from .characterize import Characterization
from .plan import Plan

MD_NAME, HTML_NAME = "datasheet.md", "datasheet.html"


@dataclass(frozen=True)
class Row:
    """One line of the datasheet."""

    section: str  # the IEEE 1431 heading it is under
    key: str  # its name in ``metrics`` (and for gyro compare)
    parameter: str
    value: float | None
    unit: str
    test: str
    conditions: str

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _get(d: dict, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict) or d.get(k) is None:
            return None
        d = d[k]
    return d


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _rates(values: list[float]) -> str:
    return ", ".join(f"+-{v:g}" for v in sorted(values)) + " deg/s"


def _range_note(signs) -> str:
    """What a limit outside the plan's range means: held at the top, or lost at the bottom."""
    signs = list(signs)
    if any(s["below_range"] for s in signs):
        return "; lost already at the lowest rate tried: the limit is below the range"
    if any(s["above_range"] for s in signs):
        return "; held up to the highest rate tried: the limit is at least this"
    note = f"; lost at {min(s['lost_dps'] for s in signs):g} deg/s"
    again = sorted(r for s in signs for r in s.get("held_above_loss_dps", []))
    return note + (f", held again at {again[0]:g} deg/s (a band of rates lost)" if again else "")


def _conditions(series: str, p: Plan, result: dict, key: str) -> str:
    """How a series was run, in a line (the datasheet's conditions column)."""
    if "per_sign" not in result and series == "rate_limit" or len(result) == 1 and "failed" in result:
        return "every run of the series failed: " + ", ".join(f["run"] for f in result.get("failed", []))
    if series == "rate_limit":
        t = p.rate_limit
        return (
            f"scan of {t.scan_points} rates over {t.low_dps:g}-{t.high_dps:g} deg/s, then bisection, "
            f"{t.rounds} rounds in all; held: run ok and angle error within {t.error_bound_deg:g} deg"
            + _range_note(result["per_sign"].values())
        )
    if series == "scale_factor":
        return f"constant rates {_rates(p.scale_factor.rates_dps)}, >= {p.scale_factor.turns:g} turn each"
    if key == "drift_2theta_dph" and result.get("causes"):
        top = result["causes"][0]
        return (
            f"constant rates {_rates(p.drift.rates_dps)}, {p.drift.turns:g} turns each; largest share by the "
            f"error's exact split: {top['term'].replace('_', ' ')} ({top['a2_dph']:.3g} deg/h)"
        )
    if key.startswith("drift_2theta_damping"):
        return "averaged equations on the true damping: 1/2 (1/tau_1 - 1/tau_2) sin 2(theta - theta_tau)"
    if series == "drift":
        return (
            f"constant rates {_rates(p.drift.rates_dps)}, {p.drift.turns:g} turns each (every pattern angle)"
        )
    if series == "noise":
        return f"zero rate, {p.noise.duration_s:g} s record, overlapping Allan deviation of the output angle"
    if series == "transfer":
        f = p.transfer.frequencies_hz
        return (
            f"sinusoidal rates {min(f):g}-{max(f):g} Hz, table angle {p.transfer.angle_amplitude_deg:g} deg"
        )
    if key == "turn_on_parameters_s":
        return (
            f"from power-on at zero rate until every estimate stays within {p.turn_on.parameter_tolerance:g} "
            "(relative); absent where the method estimates no parameters"
        )
    return (
        f"from power-on at zero rate until the angle error, averaged over {p.turn_on.average_s:g} s, "
        f"stays within {p.turn_on.angle_accuracy_deg:g} deg of its settled value (start-up fit and "
        "calibration included)"
    )


# (section, key, parameter, series, field of the series' result, unit, scale to the unit)
# fmt: off
SPECS = (
    ("Input rate limits", "input_rate_limit_dps", "Input rate limit (both signs)", "rate_limit", "limit_dps",
     "deg/s", 1),
    ("Input rate limits", "input_rate_limit_positive_dps", "Input rate limit, positive", "rate_limit", "+",
     "deg/s", 1),
    ("Input rate limits", "input_rate_limit_negative_dps", "Input rate limit, negative", "rate_limit", "-",
     "deg/s", 1),
    ("Scale factor", "scale_factor", "Scale factor (output / table angle)", "scale_factor", "scale_factor",
     "1", 1),
    ("Scale factor", "scale_factor_error_ppm", "Scale factor error", "scale_factor", "scale_factor_error_ppm",
     "ppm", 1),
    ("Scale factor", "scale_factor_nonlinearity_ppm_fs", "Scale factor nonlinearity", "scale_factor",
     "nonlinearity_ppm_fs", "ppm of full scale", 1),
    ("Scale factor", "scale_factor_asymmetry_ppm", "Scale factor asymmetry", "scale_factor", "asymmetry_ppm",
     "ppm", 1),
    ("Drift rate", "drift_bias_dph", "Bias B0 (mean over the pattern angle)", "drift", "b0_dph", "deg/h", 1),
    ("Drift rate", "drift_2theta_dph", "Angle-dependent drift, 2 theta amplitude", "drift", "a2_dph",
     "deg/h", 1),
    ("Drift rate", "drift_2theta_phase_deg", "Angle-dependent drift, 2 theta axis", "drift", "th2_deg",
     "deg", 1),
    ("Drift rate", "drift_4theta_dph", "Angle-dependent drift, 4 theta amplitude", "drift", "a4_dph",
     "deg/h", 1),
    ("Drift rate", "drift_4theta_phase_deg", "Angle-dependent drift, 4 theta axis", "drift", "th4_deg",
     "deg", 1),
    ("Drift rate", "drift_2theta_damping_dph", "2 theta drift of the damping anisotropy, uncompensated",
     "drift", "uncompensated_damping.a2_dph", "deg/h", 1),
    ("Drift rate", "drift_2theta_damping_phase_deg", "2 theta axis of the damping anisotropy", "drift",
     "uncompensated_damping.th2_deg", "deg", 1),
    ("Drift rate", "bias_zero_rate_dph", "Bias at zero rate", "noise", "bias_dph", "deg/h", 1),
    ("Random drift", "angle_random_walk_dpsh", "Angle random walk (ARW)", "noise", "angle_random_walk_dpsh",
     "deg/sqrt(h)", 1),
    ("Random drift", "bias_instability_dph", "Bias instability", "noise", "bias_instability_dph", "deg/h", 1),
    ("Random drift", "rate_random_walk_dphsh", "Rate random walk", "noise", "rate_random_walk_dphsh",
     "deg/h/sqrt(h)", 1),
    ("Random drift", "angle_white_noise_deg", "Angle white noise", "noise", "angle_white_noise_deg",
     "deg", 1),
    ("Dynamics", "bandwidth_hz", "Bandwidth (-3 dB)", "transfer", "bandwidth_hz", "Hz", 1),
    ("Dynamics", "group_delay_ms", "Group delay at low frequency", "transfer", "group_delay_s", "ms", 1e3),
    ("Turn-on", "turn_on_parameters_s", "Turn-on: every parameter converged", "turn_on",
     "parameter_convergence_s", "s", 1),
    ("Turn-on", "turn_on_angle_s", "Turn-on: angle settled", "turn_on", "angle_settling_s", "s", 1),
)
# fmt: on


def _value(result: dict, field: str) -> Any:
    if field in ("+", "-"):
        return result["per_sign"][field]["held_dps"]
    return _get(result, *field.split("."))


def rows(ch: Characterization) -> list[Row]:
    """The datasheet's rows, in IEEE 1431's order: input range, scale factor, drift, random
    drift, dynamics, turn-on; the series the plan left out have none."""
    out = []
    for section, key, parameter, series, name, unit, scale in SPECS:
        if series not in ch.results:
            continue
        result = ch.results[series]
        value = _finite(_value(result, name))
        value = None if value is None else value * scale
        out.append(
            Row(
                section,
                key,
                parameter,
                value,
                unit,
                series.replace("_", " "),
                _conditions(series, ch.plan, result, key),
            )
        )
    return out


def document(ch: Characterization, figures: list[str] | None = None) -> dict:
    """The datasheet as one JSON-ready object."""
    table = rows(ch)
    return {
        "kind": DATASHEET_KIND,
        "scenario_name": ch.scenario_name,
        "plan": ch.plan.model_dump(mode="json"),
        "startup_s": ch.startup_s,
        "rows": [row.to_dict() for row in table],
        "metrics": {row.key: row.value for row in table},
        "series": ch.results,
        "diverged": ch.diverged,
        "errors": ch.errors,
        "figures": figures or [],
        "executor": ch.executor,
        "runs": ch.runs,
        "scenario_yaml": ch.scenario_yaml,
        "provenance": provenance(),
    }


def _cell(value: float | None) -> str:
    if value is None:
        return "n/a"
    return f"{value:.6g}"


def markdown(doc: dict) -> str:
    """The datasheet as a Markdown page: the table, then what it was measured on."""
    prov = doc["provenance"]
    lines = [
        f"# Datasheet: {doc['scenario_name']}",
        "",
        f"Test plan `{doc['plan']['name']}` in the manner of IEEE Std 1431-2004; start-up "
        f"{doc['startup_s']:g} s before every test's rate. gyrocli {prov.get('gyrocli_version', '?')}, "
        f"commit {prov.get('git_commit', '?')}.",
        "",
    ]
    section = None
    for row in doc["rows"]:
        if row["section"] != section:
            section = row["section"]
            lines += [
                "",
                f"## {section}",
                "",
                "| parameter | value | unit | test | conditions |",
                "|---|---|---|---|---|",
            ]
        cells = (row["parameter"], _cell(row["value"]), row["unit"], row["test"], row["conditions"])
        lines.append("| " + " | ".join(cells) + " |")
    if doc["diverged"] or doc["errors"]:
        lines += ["", "## Runs that did not finish", ""]
        lines += [f"- diverged: {name}" for name in doc["diverged"]] + [
            f"- error: {e}" for e in doc["errors"]
        ]
    if doc["figures"]:
        lines += ["", "## Figures", ""] + [f"![{Path(f).stem}]({f})" for f in doc["figures"]]
    lines += ["", "## Scenario", "", "```yaml", doc["scenario_yaml"].rstrip(), "```", ""]
    return "\n".join(lines)


def write(out: Path, doc: dict) -> list[Path]:
    """``datasheet.json`` and ``datasheet.md`` in ``out``, each written atomically."""
    return [write_json(out / JSON_NAME, doc), write_text(out / MD_NAME, markdown(doc))]

"""Compare the metrics of two results: run files, sweep folders or metrics JSON files.

Each side becomes a list of points, each a grid-point label (the grid values; empty for a
single run) and a flat mapping of metric values:

- a run file (``.h5``): its metrics, flattened (``param_rel_error.m``);
- a sweep folder (or its ``aggregates.json``, or the output of ``gyro sweep --json``): per
  grid point, the chosen statistic of every metric (the median by default) and the
  ``success_rate``;
- a metrics JSON: the output of ``gyro run --json``, or a baseline
  ``{"metrics": {...}, "rtol": ..., "atol": ...}`` as in ``tests/baselines/``;
- a datasheet of ``gyro characterize`` (its folder or its ``datasheet.json``): its rows'
  values by key (``scale_factor_error_ppm``, ``bandwidth_hz``, ...);
- a sweep folder counts only when finished (its completeness mark matches ``sweep.json``
  and its summary files): an unfinished one is an error, never stale numbers.

Points are matched by their grid values. A number matches when
``|a - b| <= atol + rtol * max(|a|, |b|)``; anything else (a status, a flag, a missing
value) must be equal. Timing metrics are ignored unless ``metrics`` names them.

Nothing is ever passed by default: two sides with no metric in common are an error (not
"all 0 values within tolerance"), and a metric present on one side only fails unless
``metrics`` leaves it out (a baseline pins the metrics it lists: one the baseline lacks is
reported, not failed; one it lists and the run lacks fails).
"""

from __future__ import annotations

import fnmatch
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py

from ..analysis.metrics import flatten
from ..scenario import ScenarioError

TIMING = ("wall_seconds", "kernel_seconds")
DATASHEET_JSON, DATASHEET_KIND = "datasheet.json", "gyrocli-datasheet"  # as gyrocli.bench.datasheet writes
NOT_METRICS = ("output",)
DEFAULT_RTOL, DEFAULT_ATOL = 1e-6, 0.0
SWEEP_STATS = ("median", "mean", "std", "p5", "p95")


@dataclass
class Side:
    """One side of a comparison.

    Attributes
    ----------
    path : Path
        Where it was read from.
    kind : str
        ``"run"``, ``"sweep"``, ``"metrics"`` or ``"datasheet"``.
    points : list of (dict, dict)
        Per point its grid values and its flat metric values.
    rtol, atol : float or None
        Tolerances stored with a baseline, if any.
    stat : str or None
        The statistic of a sweep's points.
    pins : bool
        A baseline (``{"metrics": {...}}``): the metrics it lists are the ones compared; a
        metric only on the other side is reported, not failed.
    """

    path: Path
    kind: str
    points: list[tuple[dict, dict]]
    rtol: float | None = None
    atol: float | None = None
    stat: str | None = None
    pins: bool = False


@dataclass
class Row:
    """One compared metric at one point."""

    point: dict
    metric: str
    a: Any
    b: Any
    ok: bool

    @property
    def diff(self) -> float | None:
        """``b - a`` for two numbers, else None."""
        if _is_number(self.a) and _is_number(self.b):
            return self.b - self.a
        return None

    @property
    def rel(self) -> float | None:
        """``|b - a| / max(|a|, |b|)`` for two numbers, else None."""
        d = self.diff
        if d is None:
            return None
        scale = max(abs(self.a), abs(self.b))
        return abs(d) / scale if scale > 0 else 0.0


@dataclass
class Comparison:
    """The rows of a comparison, the metrics found on one side only, and the tolerances."""

    rows: list[Row]
    rtol: float
    atol: float
    only_a: list[str] = field(default_factory=list)
    only_b: list[str] = field(default_factory=list)
    stat: str | None = None

    @property
    def failures(self) -> list[Row]:
        """Rows beyond tolerance."""
        return [r for r in self.rows if not r.ok]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def within(a: Any, b: Any, rtol: float, atol: float) -> bool:
    """Whether two metric values match.

    Parameters
    ----------
    a, b : number, str, bool or None
        The two values.
    rtol, atol : float
        Relative and absolute tolerance for numbers.

    Returns
    -------
    bool
        Numbers: ``|a - b| <= atol + rtol * max(|a|, |b|)`` (two NaN match); otherwise
        equality (None matches only None).
    """
    if _is_number(a) and _is_number(b):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        if a == b:  # also 0 vs 0 and inf vs inf, where the tolerance term can be NaN
            return True
        return abs(a - b) <= atol + rtol * max(abs(a), abs(b))
    return a == b


def _metrics_side(path: Path, kind: str, metrics: dict, data: dict | None = None) -> Side:
    if not isinstance(metrics, dict):
        raise ScenarioError(f"{path}: 'metrics' must be a mapping of metric values")
    tol = {}
    for key in ("rtol", "atol"):
        value = (data or {}).get(key)
        if value is not None and (not _is_number(value) or value < 0):
            raise ScenarioError(f"{path}: {key}: must be a non-negative number")
        tol[key] = value
    flat = {k: v for k, v in flatten(metrics).items() if k not in NOT_METRICS}
    return Side(path, kind, [({}, flat)], **tol, pins=data is not None and "metrics" in data)


def _sweep_side(path: Path, points: Any, stat: str) -> Side:
    if not isinstance(points, list) or not all(isinstance(p, dict) for p in points):
        raise ScenarioError(f"{path}: 'points' must be a list of grid points")
    out = []
    for p in points:
        try:
            values = {"success_rate": p.get("success_rate")}
            values.update({name: stats.get(stat) for name, stats in p["metrics"].items()})
            out.append((dict(p.get("overrides") or {}), values))
        except (KeyError, AttributeError, TypeError):
            raise ScenarioError(
                f"{path}: not a gyrocli sweep aggregate (a point without 'metrics')"
            ) from None
    return Side(path, "sweep", out, stat=stat)


def load_side(path: str | Path, stat: str = "median") -> Side:
    """Read one side of a comparison.

    Parameters
    ----------
    path : str or Path
        A run file, a sweep folder, ``aggregates.json``, ``gyro sweep --json`` output, or a
        metrics JSON (``gyro run --json`` output or a baseline).
    stat : str
        The statistic compared for sweeps: one of ``SWEEP_STATS``.

    Returns
    -------
    Side

    Raises
    ------
    ScenarioError
        Unreadable or unrecognised input (one line).
    """
    from ..storage.runfile import read_metrics
    from .results import AGGREGATES_JSON, MANIFEST, check_complete

    if stat not in SWEEP_STATS:
        raise ScenarioError(f"--stat: {stat!r} is not one of {', '.join(SWEEP_STATS)}")
    path = Path(path)
    if path.is_dir() and (path / DATASHEET_JSON).is_file():
        path = path / DATASHEET_JSON
    elif path.is_dir():
        if not (path / MANIFEST).is_file():
            raise ScenarioError(f"{path}: not a sweep folder (no {MANIFEST})")
        check_complete(path)
        path = path / AGGREGATES_JSON
    elif path.name == AGGREGATES_JSON and (path.parent / MANIFEST).is_file():
        check_complete(path.parent)  # the aggregates of an unfinished sweep are not its result
    if not path.is_file():
        raise ScenarioError(f"{path}: no such file or folder")
    if h5py.is_hdf5(path):
        return _metrics_side(path, "run", read_metrics(path, verify=True))  # a damaged file is no result
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ScenarioError(f"{path}: neither a run file nor JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: a metrics JSON must be an object")
    if data.get("kind") == DATASHEET_KIND:
        return _metrics_side(path, "datasheet", data.get("metrics"))
    if "points" in data:
        return _sweep_side(path, data["points"], stat)
    if isinstance(data.get("summary"), dict) and "points" in data["summary"]:
        return _sweep_side(path, data["summary"]["points"], stat)
    if "metrics" in data:
        return _metrics_side(path, "metrics", data["metrics"], data)
    return _metrics_side(path, "metrics", data)


def _key(point: dict) -> str:
    return json.dumps(point, sort_keys=True)


def _select(names: list[str], patterns: list[str] | None) -> list[str]:
    if patterns is None:
        return [n for n in names if n not in TIMING]
    chosen: dict[str, None] = {}
    for pat in patterns:
        hits = [n for n in names if n == pat or n.startswith(pat + ".") or fnmatch.fnmatchcase(n, pat)]
        if not hits:
            raise ScenarioError(f"--metrics: no metric {pat!r} on either side")
        chosen.update(dict.fromkeys(hits))
    return list(chosen)


def compare(
    a: Side, b: Side, rtol: float | None = None, atol: float | None = None, metrics: list[str] | None = None
) -> Comparison:
    """Compare two sides point by point.

    Parameters
    ----------
    a, b : Side
        From :func:`load_side`; their grid points must be the same.
    rtol, atol : float, optional
        Tolerances; default those stored with a baseline side, else ``DEFAULT_RTOL`` and
        ``DEFAULT_ATOL``.
    metrics : list of str, optional
        Metric names, prefixes (``param_rel_error``) or globs to compare. Default: every
        metric but timing. A compared metric present on one side only fails (narrow
        ``metrics`` to leave it out).

    Returns
    -------
    Comparison

    Raises
    ------
    ScenarioError
        The two sides have different grid points, no metric in common (nothing to
        compare is an error, never a pass), a pattern matches nothing, or a tolerance is
        not finite.
    """
    rtol = _pick(rtol, a.rtol, b.rtol, DEFAULT_RTOL)
    atol = _pick(atol, a.atol, b.atol, DEFAULT_ATOL)
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not math.isfinite(value):  # an infinite tolerance passes any value: no check at all
            raise ScenarioError(f"{name}: {value:g} is not a finite tolerance")
    pa = {_key(p): (p, v) for p, v in a.points}
    pb = {_key(p): (p, v) for p, v in b.points}
    if pa.keys() != pb.keys():
        missing = next(iter((pa.keys() - pb.keys()) or (pb.keys() - pa.keys())))
        raise ScenarioError(
            f"{a.path} and {b.path} have different grid points (e.g. {missing} is on one side only)"
        )
    names_a = list(dict.fromkeys(k for _, v in a.points for k in v))
    names_b = list(dict.fromkeys(k for _, v in b.points for k in v))
    both = [n for n in names_a if n in names_b and n not in TIMING]
    if not both:
        raise ScenarioError(
            f"nothing to compare: {a.path} and {b.path} have no metric in common "
            f"({len(names_a)} and {len(names_b)} metrics)"
        )
    # A baseline pins what it lists; otherwise every metric of either side is compared, so
    # one on one side only fails unless --metrics leaves it out.
    pinned = [names for side, names in ((a, names_a), (b, names_b)) if side.pins]
    everything = pinned[0] if pinned else list(dict.fromkeys(names_a + names_b))
    chosen = _select(everything if metrics is None else list(dict.fromkeys(names_a + names_b)), metrics)
    rows = []
    missing = object()
    for key, (point, va) in pa.items():
        vb = pb[key][1]
        for name in chosen:
            x, y = va.get(name, missing), vb.get(name, missing)
            ok = x is not missing and y is not missing and within(x, y, rtol, atol)
            rows.append(Row(point, name, None if x is missing else x, None if y is missing else y, ok))
    only_a = [n for n in names_a if n not in names_b and n not in TIMING]
    only_b = [n for n in names_b if n not in names_a and n not in TIMING]
    return Comparison(rows, rtol, atol, only_a, only_b, a.stat or b.stat)


def _pick(given: float | None, *fallbacks: float | None) -> float:
    for value in (given, *fallbacks):
        if value is not None:
            return float(value)
    raise AssertionError("unreachable: the last fallback is a number")


def compare_paths(
    a: str | Path,
    b: str | Path,
    rtol: float | None = None,
    atol: float | None = None,
    metrics: list[str] | None = None,
    stat: str = "median",
) -> Comparison:
    """Load two paths and compare them (what ``gyro compare`` does).

    Parameters
    ----------
    a, b : str or Path
        See :func:`load_side`.
    rtol, atol : float, optional
        See :func:`compare`.
    metrics : list of str, optional
        See :func:`compare`.
    stat : str
        Statistic compared for sweeps.

    Returns
    -------
    Comparison
    """
    return compare(load_side(a, stat), load_side(b, stat), rtol, atol, metrics)


def _json_value(value: Any) -> Any:
    """A metric value for strict JSON: a non-finite float becomes its text (``"nan"``)."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def comparison_json(cmp: Comparison, a: str, b: str) -> dict:
    """The ``gyro compare --json`` object.

    Parameters
    ----------
    cmp : Comparison
    a, b : str
        The two sides as given.

    Returns
    -------
    dict
        ``a``, ``b``, ``rtol``, ``atol``, ``stat``, ``compared`` (count), ``ok`` (no failure),
        ``rows`` (per compared value: ``point``, ``metric``, ``a``, ``b``, ``diff``, ``rel``,
        ``ok``), ``failures`` (the failing rows' ``point`` and ``metric``) and ``only_a`` /
        ``only_b`` (metrics on one side only). Non-finite numbers are written as text.
    """
    rows = [
        {
            "point": r.point,
            "metric": r.metric,
            **{k: _json_value(getattr(r, k)) for k in ("a", "b", "diff", "rel")},
            "ok": r.ok,
        }
        for r in cmp.rows
    ]
    return {
        "a": str(a),
        "b": str(b),
        "rtol": cmp.rtol,
        "atol": cmp.atol,
        "stat": cmp.stat,
        "compared": len(cmp.rows),
        "ok": not cmp.failures,
        "rows": rows,
        "failures": [{"point": r.point, "metric": r.metric} for r in cmp.failures],
        "only_a": cmp.only_a,
        "only_b": cmp.only_b,
    }


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def render(cmp: Comparison, a: str, b: str, console=None) -> None:
    """Print a comparison as a rich table, then one line of verdict.

    Parameters
    ----------
    cmp : Comparison
    a, b : str
        Labels of the two sides.
    console : rich.console.Console, optional
        Default: stdout.
    """
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    suffix = f" ({cmp.stat})" if cmp.stat else ""
    console.print(f"A: {a}\nB: {b}", markup=False, highlight=False)
    groups: dict[str, list[Row]] = {}
    for r in cmp.rows:
        groups.setdefault(_key(r.point), []).append(r)
    for rows in groups.values():
        point = rows[0].point
        title = ", ".join(f"{k}={_fmt(v)}" for k, v in point.items()) if point else None
        table = Table(title=title)
        table.add_column("metric", overflow="fold")
        for name in (f"A{suffix}", f"B{suffix}", "B - A", "rel"):
            table.add_column(name, justify="right")
        table.add_column("")
        for r in rows:
            table.add_row(
                r.metric,
                _fmt(r.a),
                _fmt(r.b),
                _fmt(r.diff),
                _fmt(r.rel),
                "ok" if r.ok else "FAIL",
                style=None if r.ok else "bold red",
            )
        console.print(table)
    compared = {r.metric for r in cmp.rows}
    for label, names in (("A", cmp.only_a), ("B", cmp.only_b)):
        failed = [n for n in names if n in compared]
        skipped = [n for n in names if n not in compared]
        if failed:
            console.print(f"only in {label} (FAIL; leave out with --metrics): {', '.join(failed)}")
        if skipped:
            console.print(f"only in {label} (not compared): {', '.join(skipped)}")
    n, bad = len(cmp.rows), len(cmp.failures)
    tol = f"rtol={cmp.rtol:g}, atol={cmp.atol:g}"
    if bad:
        console.print(f"{bad} of {n} compared values beyond tolerance ({tol})")
    else:
        console.print(f"all {n} compared values within tolerance ({tol})")

"""The test series as runs (``probes``), and the runs read back into the datasheet's figures.

Every run of the plan is a case of one sweep (``sweep_document``): the scenario as given,
with the rate replaced after the start-up period by a sinusoid with offset (a constant
rate is the sinusoid of zero amplitude), its own duration, windows and trace decimation.
The readers (``scale_factor_result`` ... ``turn_on_result``) take the run files of a series
and return the plain dicts the datasheet is made of, through ``analysis.bench``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis import bench as A
from ..analysis.attribution import TERMS as ATTRIBUTION_TERMS
from ..storage.runfile import read_run
from .plan import Plan

SECONDS_PER_HOUR = 3600.0
SERIES = ("scale_factor", "drift", "transfer", "noise")
ANGLE_SIGNALS = ("angle_measured", "angle_true", "phi")
REFERENCE_S = 0.5  # s: the settled angle error is its mean over the window's first half second


@dataclass(frozen=True)
class Probe:
    """One run of the plan: a case of the plan's sweep."""

    series: str  # scale_factor, drift, transfer, noise
    name: str  # the sweep case's name
    value: float  # the rate (deg/s) or the frequency (Hz) the run is at
    rate: dict  # the scenario's rate block
    duration_s: float
    window: tuple[float, float]
    decimate: int | None  # store every n-th sample of the angle traces; None: metrics only
    extra: dict = field(default_factory=dict)  # other dotted overrides

    def overrides(self) -> dict:
        """The case's dotted overrides of the scenario."""
        window = [round(self.window[0], 9), round(self.window[1], 9)]
        return {
            "rate": self.rate,
            "simulation.duration": round(self.duration_s, 9),
            "metrics.angle_window": window,
            "metrics.param_window": window,
            **(
                {"output.traces": True, "output.signals": ["angle"], "output.decimate": self.decimate}
                if self.decimate
                else {"output.traces": False}
            ),
            **self.extra,
        }


def rate_block(
    start_s: float, offset_dps: float = 0.0, amplitude_dps: float = 0.0, f_hz: float = 0.0
) -> dict:
    """The rate from ``start_s`` on: ``offset + amplitude sin(2 pi f (t - start))``, zero before."""
    return {
        "kind": "sine",
        "start_s": start_s,
        "offset_dps": offset_dps,
        "amplitude_dps": amplitude_dps,
        "frequency_hz": f_hz,
    }


def _signed(rates: list[float]) -> list[float]:
    return [sign * r for r in sorted(rates) for sign in (1.0, -1.0)]


def constant_rate_probe(
    series: str, name: str, rate: float, t0: float, settle: float, window: float, decimate: int | None
) -> Probe:
    start = t0 + settle
    return Probe(series, name, rate, rate_block(t0, rate), start + window, (start, start + window), decimate)


def probes(plan: Plan, t0: float, fs: float, attribute: bool = False) -> list[Probe]:
    """Every run of the plan's sweep at sample rate ``fs`` (the rate limit's rounds are sweeps
    of their own). ``attribute``: the drift runs split their angle error by cause
    (``metrics.attribution``, the paper's observer family only)."""
    out: list[Probe] = []
    sf, dr, tf, nz = plan.scale_factor, plan.drift, plan.transfer, plan.noise
    if sf.enabled:
        for r in _signed(sf.rates_dps):
            window = max(sf.turns * 360.0 / abs(r), sf.min_window_s)
            out.append(
                constant_rate_probe("scale_factor", f"sf{r:+g}", r, t0, plan.settle_s, window, sf.decimate)
            )
    if dr.enabled:
        for r in _signed(dr.rates_dps):
            window = dr.turns * 360.0 / abs(r)
            probe = constant_rate_probe("drift", f"drift{r:+g}", r, t0, plan.settle_s, window, dr.decimate)
            if attribute:
                probe.extra["metrics.attribution"] = True
            out.append(probe)
    if tf.enabled:
        for f in sorted(tf.frequencies_hz):
            out.append(_transfer_probe(plan, t0, f, fs))
    if nz.enabled or plan.turn_on.enabled:
        extra = {
            "metrics.allan": True,
            "metrics.allan_rate_hz": nz.allan_rate_hz,
            "metrics.convergence_tol": plan.turn_on.parameter_tolerance,
        }
        start = t0 + plan.settle_s
        out.append(
            Probe(
                "noise",
                "zero_rate",
                0.0,
                rate_block(t0),
                start + nz.duration_s,
                (start, start + nz.duration_s),
                plan.turn_on.decimate,
                extra,
            )
        )
    return out


def _transfer_probe(plan: Plan, t0: float, f: float, fs: float) -> Probe:
    tf = plan.transfer
    amplitude = min(2 * math.pi * f * tf.angle_amplitude_deg, tf.max_rate_dps)
    window = max(tf.cycles / f, tf.min_window_s)
    # The input settles for a few periods too, so the filter's transient has died out.
    start = t0 + max(plan.settle_s, 3.0 / f)
    every = decimation(fs, f, tf.samples_per_period)
    return Probe(
        "transfer",
        f"tf{f:g}Hz",
        f,
        rate_block(t0, 0.0, amplitude, f),
        start + window,
        (start, start + window),
        every,
    )


def decimation(fs: float, f: float, per_period: int) -> int:
    """The largest decimation that keeps ``per_period`` samples in a period at ``f``."""
    return max(1, int(fs / (f * per_period)))


def sweep_document(name: str, base: str, runs: list[Probe]) -> dict:
    """The sweep file of the probes: one case each, the scenario's own seed."""
    return {"name": name, "base": base, "cases": {p.name: p.overrides() for p in runs}}


# --------------------------------------------------------------------------------------
# Reading the runs back
# --------------------------------------------------------------------------------------


@dataclass
class Record:
    """One finished probe: its status, metrics, and its angle traces over the window."""

    probe: Probe
    status: str
    metrics: dict
    file: Path | None
    error: str | None = None

    def window_traces(self, whole: bool = False, signals: tuple[str, ...] = ANGLE_SIGNALS) -> dict:
        """time and the angle signals (deg) over the probe's window (or the whole run)."""
        run = read_run(self.file, signals)
        t = run.time
        keep = (
            slice(None)
            if whole
            else (t >= self.probe.window[0] - 1e-12) & (t <= self.probe.window[1] + 1e-12)
        )
        return {"time": t[keep], **{k: run.traces[k][keep] for k in signals}, "extras": run.extras}

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def failures(records: list[Record]) -> list[dict]:
    return [{"run": r.probe.name, "status": r.status} for r in records if not r.ok]


def scale_factor_result(records: list[Record]) -> dict:
    """Scale factor, its error, nonlinearity and asymmetry from the constant-rate runs."""
    ok = [r for r in records if r.ok]
    if len(ok) < 2:
        return {"failed": failures(records)}
    table, output = [], []
    for r in ok:
        tr = r.window_traces()
        table.append(A.output_rate(tr["time"], tr["angle_true"]))
        output.append(A.output_rate(tr["time"], tr["angle_measured"]))
    fit = A.scale_factor(np.array(table), np.array(output)).to_dict()
    return fit | {"rates_dps": table, "output_rates_dps": output, "failed": failures(records)}


def damping_drift(plant: dict) -> dict:
    """The 2 theta drift the plant's damping anisotropy gives uncompensated, by the averaged
    equations: 1/2 (1/tau_1 - 1/tau_2) sin 2 (theta - theta_tau), tau = 2 m / d along the
    principal axes of the damping matrix, theta_tau the axis of tau_1 (the less damped)."""
    d = np.array([[plant["dxx"], plant["dxy"]], [plant["dxy"], plant["dyy"]]]) / plant["m"]
    values, vectors = np.linalg.eigh(d)  # ascending: values[0] is the less damped axis
    axis = math.degrees(math.atan2(vectors[1, 0], vectors[0, 0])) % 180.0
    amplitude = 0.5 * (values[1] - values[0]) / 2.0  # 1/2 (1/tau_1 - 1/tau_2), 1/tau = d/(2m)
    # sin 2(th - axis) = cos 2(th - axis - 45 deg): the fit's phase convention
    return {
        "a2_dph": math.degrees(amplitude) * SECONDS_PER_HOUR,
        "th2_deg": (axis + 45.0 + 90.0) % 180.0 - 90.0,
    }


def drift_result(records: list[Record], plant: dict | None = None) -> dict:
    """Bias and the pattern-angle harmonics of the drift from the slow constant-rate runs;
    beside them, what the plant's damping anisotropy would give uncompensated."""
    ok = [r for r in records if r.ok]
    if not ok:
        return {"failed": failures(records)}
    runs, curves = [], []
    for r in ok:
        tr = r.window_traces()
        error = tr["angle_measured"] - tr["angle_true"]
        runs.append((tr["time"], error, tr["angle_true"], tr["phi"]))
        curves.append(
            {"rate_dps": r.probe.value, "pattern_deg": tr["phi"], "error_deg": error, "time": tr["time"]}
        )
    fit = A.drift_harmonics(runs)
    grid = np.linspace(0.0, 180.0, 181)
    points = _drift_points(curves)
    causes = drift_causes(ok) if ok[0].probe.extra.get("metrics.attribution") else None
    return fit.to_dict() | {
        "causes": causes,
        "curve_pattern_deg": grid.tolist(),
        "curve_dph": A.drift_curve(fit, grid).tolist(),
        "points": points,
        "rates_dps": [r.probe.value for r in ok],
        "uncompensated_damping": damping_drift(plant) if plant else None,
        "failed": failures(records),
    }


def drift_causes(records: list[Record]) -> list[dict]:
    """The drift fit of each part of the angle error's exact split (``metrics.attribution``:
    parameter errors, state-estimate errors, excitation, readout, filter, rest), largest 2 theta
    term first: which cause turns the pattern, and how much of each harmonic it carries."""
    signals = (*ANGLE_SIGNALS, *(f"angle_error_{term}" for term in ATTRIBUTION_TERMS))
    traces = [r.window_traces(signals=signals) for r in records]
    out = []
    for term in ATTRIBUTION_TERMS:
        runs = []
        for tr in traces:
            part = tr[f"angle_error_{term}"]
            keep = np.isfinite(part)  # the split starts where the angle window opens
            runs.append((tr["time"][keep], part[keep], tr["angle_true"][keep], tr["phi"][keep]))
        if all(r[0].size >= 3 for r in runs):
            fit = A.drift_harmonics(runs)
            out.append(
                {
                    "term": term,
                    "b0_dph": fit.b0_dph,
                    "a2_dph": fit.a2_dph,
                    "th2_deg": fit.th2_deg,
                    "a4_dph": fit.a4_dph,
                }
            )
    return sorted(out, key=lambda c: -c["a2_dph"])


def _drift_points(curves: list[dict], per_run: int = 90) -> list[dict]:
    """The measured drift (deg/h) against the pattern angle, as local slopes of the error over
    short stretches of each run: the dots the fitted curve is drawn through."""
    points = []
    for c in curves:
        t, e, th = c["time"], c["error_deg"], c["pattern_deg"]
        edges = np.linspace(0, t.size, per_run + 1).astype(int)
        for a, b in zip(edges[:-1], edges[1:]):
            if b - a >= 4:
                slope = np.polyfit(t[a:b], e[a:b], 1)[0]
                points.append(
                    {
                        "pattern_deg": float(np.mod(np.mean(th[a:b]), 180.0)),
                        "drift_dph": float(slope * SECONDS_PER_HOUR),
                        "rate_dps": c["rate_dps"],
                    }
                )
    return points


def transfer_result(records: list[Record]) -> dict:
    """Gain and phase of the output angle against the table angle at each frequency."""
    rows = []
    for r in sorted((r for r in records if r.ok), key=lambda r: r.probe.value):
        tr = r.window_traces()
        gain, phase = A.sine_transfer(tr["time"], tr["angle_true"], tr["angle_measured"], r.probe.value)
        rows.append({"frequency_hz": r.probe.value, "gain": gain, "phase_deg": phase})
    if len(rows) < 2:
        return {"failed": failures(records)}
    f = np.array([row["frequency_hz"] for row in rows])
    gain = np.array([row["gain"] for row in rows])
    # Unwrapped across the grid, so the lag grows past -180 deg as it does (the grid must step
    # the phase by less than half a turn between frequencies).
    phase = np.degrees(np.unwrap(np.radians([row["phase_deg"] for row in rows])))
    for row, ph in zip(rows, phase):
        row["phase_deg"] = float(ph)
    return {
        "points": rows,
        "gain_low": float(gain[0]),
        "bandwidth_hz": A.bandwidth_3db(f, gain),
        "group_delay_s": A.group_delay_low(f, phase),
        "failed": failures(records),
    }


def noise_result(record: Record, filter_hz: float) -> dict:
    """Angle random walk, bias instability and the zero-rate bias from the long zero-rate run.

    Taus shorter than two periods of the output filter's cutoff (``filter_hz``) are left out
    of the noise terms: there the Allan deviation shows the filter (a rising slope that is no
    rate random walk), not the gyroscope."""
    if not record.ok:
        return {"failed": failures([record])}
    tr = record.window_traces()
    bias = A.output_rate(tr["time"], tr["angle_measured"] - tr["angle_true"])
    curves = tr["extras"].get("allan", {})
    out = {"bias_dph": bias * SECONDS_PER_HOUR, "record_s": record.probe.window[1] - record.probe.window[0]}
    if "angle" in curves:
        tau, adev = np.asarray(curves["angle"]["tau_s"]), np.asarray(curves["angle"]["adev"])
        gyro = tau >= 2.0 / filter_hz
        out |= {"tau_s": tau.tolist(), "adev_dps": adev.tolist(), "min_tau_s": 2.0 / filter_hz}
        if gyro.sum() >= 3:
            out |= {
                f"fit_{k}" if k in ("tau_s", "slopes") else k: v
                for k, v in A.allan_noise(tau[gyro], adev[gyro]).to_dict().items()
            }
    return out | {"failed": []}


def turn_on_result(record: Record, plan: Plan) -> dict:
    """Times from power-on (t = 0) to parameter convergence and to the stated angle accuracy.

    The angle counts as settled from the last time before the scored window that its error,
    averaged over ``turn_on.average_s``, is farther than the accuracy from its settled
    value: its mean over the first ``REFERENCE_S`` of the window. A reference that near is
    taken so that the bias (reported on its own row) does not count as a turn-on transient.
    """
    if not record.ok:
        return {"failed": failures([record])}
    tr = record.window_traces(whole=True)
    t, error = tr["time"], tr["angle_measured"] - tr["angle_true"]
    start = record.probe.window[0]
    settled = float(np.mean(error[(t >= start) & (t < start + REFERENCE_S)]))
    smooth = running_mean(t, error, plan.turn_on.average_s)
    before = t < start
    far = before & (np.abs(smooth - settled) > plan.turn_on.angle_accuracy_deg)
    return {
        "parameter_convergence_s": record.metrics.get("convergence_time_s"),
        "parameter_tolerance": plan.turn_on.parameter_tolerance,
        "angle_settling_s": float(t[np.flatnonzero(far)[-1] + 1]) if far.any() else 0.0,
        "angle_accuracy_deg": plan.turn_on.angle_accuracy_deg,
        "failed": [],
    }


def running_mean(t: np.ndarray, x: np.ndarray, window_s: float) -> np.ndarray:
    """Mean of ``x`` over the ``window_s`` ending at each sample (shorter at the start)."""
    n = max(1, int(round(window_s / (t[1] - t[0])))) if t.size > 1 else 1
    c = np.concatenate([[0.0], np.cumsum(x)])
    k = np.arange(1, x.size + 1)
    lo = np.maximum(k - n, 0)
    return (c[k] - c[lo]) / (k - lo)

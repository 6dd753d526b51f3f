"""The consumers of a run's chunks (``chunks.Consumer``): the angle readout and what scores it.

Each one keeps its own state across chunks and returns its part of the result at the end:

- ``CarouselTurn``: the virtual carousel's commanded turn, which the readout adds back;
- ``AngleReadout``: eq. 11 on the estimates, unwrapped, low-passed: the measured angle;
- ``AngleErrors``: the angle error's window statistics (lag-compensated, uncompensated, the
  rate gyro's, across a parameter event) and ``angle_offset_deg``;
- ``ZeroPhaseReference``: the same error with the offline zero-phase filter (a reference);
- ``EstimateErrors``: rate, parameter and state estimation errors, convergence;
- ``Resets``: the change detector's resets;
- ``AllanErrors``: the Allan series of the angle and rate errors;
- ``AttributionSplit``: the exact attribution of the angle error (``analysis.attribution``).

The trace writer is in ``traces``, the start-up fit's hand-over in ``startup_fit``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

from ..analysis.allan import AllanSeries, allan_summary
from ..analysis.angle import (
    CausalFilter,
    LagLine,
    UnwrappedOrbitAngle,
    bandpass,
    dc_group_delay,
    group_delay_at,
    lowpass,
    wrap_half_turn_deg,
    zero_phase,
    zero_phase_padding,
)
from ..analysis.attribution import TERMS as ATTRIBUTION_TERMS
from ..analysis.attribution import Attribution
from ..analysis.metrics import (
    EXTREMES,
    PARAM_NAMES,
    POWER,
    SPREAD,
    STATE_NAMES,
    WindowStats,
    add_computed,
    finite_or_none,
)
from ..kernel import layout as L
from ..scenario import ScenarioError
from .chunks import Chunk, Part, Readout, RunContext, RunEnd, decimated, running_integral

ZERO_PHASE_MAX_SAMPLES = 10_000_000  # keep the offline reference within ~80 MB
# The estimate of each physical parameter is (its theta / m) * m: the trace column of theta.
THETA_COLUMN = {k: f"th_{k}_m" for k in PARAM_NAMES if k != "m"}


class CarouselTurn:
    """The turn the virtual carousel was commanded to give so far (``chunk.commanded``).

    The carousel turns the orbit on command, at -wc like a rate wc would: the readout adds
    the commanded turn back. Its force acts on the estimated velocity and mass, so the orbit
    turns by somewhat more or less while they converge: the angle keeps that as a constant
    offset, and its zero is in effect set when the carousel stops.
    """

    def start(self, context: RunContext) -> None:
        self.dt, self.angle = context.dt, 0.0

    def add(self, chunk: Chunk) -> None:
        if self.angle or chunk.turning.any():
            chunk.commanded, self.angle = running_integral(self.angle, chunk.turning * self.dt)

    def finish(self, end: RunEnd) -> Part:
        return Part()


class AngleReadout:
    """The measured rotation: eq. 11 on the estimates, unwrapped, low-passed, negated
    (``chunk.readout``); with ``angle.flow: bandpass`` the estimates are band-passed first."""

    def start(self, context: RunContext) -> None:
        sc, fs = context.scenario, context.fs
        self.dt, self.w0 = context.dt, 2 * math.pi * sc.controller.w0_hz
        self.sos = lowpass(sc.angle.order, sc.angle.cutoff_hz, fs)
        self.lag = dc_group_delay(self.sos, fs)
        self.band = None
        if sc.angle.flow == "bandpass":
            band = bandpass(sc.angle.bandpass_order, sc.controller.w0_hz, sc.angle.bandpass_half_width_hz, fs)
            self.band = [CausalFilter(band) for _ in range(4)]
            # The band-pass delays the orbit's envelope by its group delay at w0: so does the angle.
            self.lag += group_delay_at(band, sc.controller.w0_hz, fs)
        self.delay = int(round(self.lag * fs)) if sc.angle.lag_compensation else 0
        self.orbit, self.lpf = UnwrappedOrbitAngle(), CausalFilter(self.sos)
        self.lag_line = LagLine(self.delay)
        self.rate_angle = 0.0  # the integral of the estimated rate so far (rad)

    def add(self, chunk: Chunk) -> None:
        states = chunk.estimate if self.band is None else [f(u) for f, u in zip(self.band, chunk.estimate)]
        phi = self.orbit(*states, self.w0 if chunk.carrier is None else chunk.carrier)
        if chunk.commanded is not None:
            phi = phi + chunk.commanded
        measured = self.lpf(phi)
        np.negative(measured, out=measured)  # in place: -LPF(phi)
        rate_angle = None  # a kernel without a rate estimate (the direct-angle methods) has no rate gyro
        if chunk.omega_estimate is not None:
            rate_angle, self.rate_angle = running_integral(self.rate_angle, chunk.omega_estimate * self.dt)
        # Lag compensation: the measured angle at sample k is scored against the truth at
        # k - delay (the filter's group delay), so that error belongs to sample k - delay.
        first, earlier = self.lag_line(chunk.truth)
        chunk.readout = Readout(phi, measured, self.delay, first, earlier, rate_angle)

    def finish(self, end: RunEnd) -> Part:
        return Part({"lag_s": self.lag})


class AngleErrors:
    """The angle error's statistics over ``metrics.angle_window`` (deg)."""

    def start(self, context: RunContext) -> None:
        sc, fs = context.scenario, context.fs
        self.lagged = context.window("angle_window", {SPREAD, EXTREMES})
        self.uncompensated = context.window("angle_window", {SPREAD})
        self.rate_gyro = context.window("angle_window", {EXTREMES})
        self.rate_read = False  # the rate gyro is scored only for a kernel that estimates the rate
        self.event_time = min((ev.time_s for ev in sc.plant.events), default=None)
        self.scored = [self.lagged]  # every statistic of the lag-compensated error
        if self.event_time is not None:
            # Angle bias across the first parameter event: mean error before and after it.
            t_ev, t_end = self.event_time, sc.simulation.duration
            self.before = WindowStats(max(0.0, t_ev - 0.1), t_ev, fs, keep=set())  # means only
            self.after = WindowStats(min(t_ev + 0.1, t_end), t_end, fs, keep=set())
            self.scored += [self.before, self.after]

    def add(self, chunk: Chunk) -> None:
        # Each error is computed only over the samples its windows hold.
        r, k0, n = chunk.readout, chunk.k0, chunk.n
        if n > r.first:  # a run may stop (diverge) before the first lag has passed
            lagged = r.measured[r.first :]
            start = k0 + r.first - r.delay
            add_computed(self.scored, start, n - r.first, lambda s: _deg(lagged[s], r.earlier[s]))
        add_computed([self.uncompensated], k0, n, lambda s: _deg(r.measured[s], chunk.truth[s]))
        if r.rate_angle is not None:
            self.rate_read = True
            add_computed([self.rate_gyro], k0, n, lambda s: _deg(r.rate_angle[s], chunk.truth[s]))

    @property
    def unwrapped_mean_deg(self) -> float:
        """The lag-compensated error's mean as it is, half turns included (0 without samples):
        the offset of the stored measured angle, which is unwrapped too."""
        return self.lagged.mean if self.lagged.n else 0.0

    def finish(self, end: RunEnd) -> Part:
        a = self.lagged
        metrics = {
            "angle_error_std_deg": finite_or_none(a.std),
            "angle_error_std_uncompensated_deg": finite_or_none(self.uncompensated.std),
            "angle_error_max_deg": finite_or_none(a.max_abs_about_mean),
            # Eq. 11's angle is defined modulo 180 deg: the unwrapped mean carries the
            # unwrapping's starting branch and the estimate's start-up turn in half turns.
            "angle_offset_deg": finite_or_none(wrap_half_turn_deg(a.mean) if a.n else math.nan),
        }
        if self.rate_read:
            metrics["rate_integration_error_max_deg"] = finite_or_none(self.rate_gyro.max_abs_about_first)
        if self.event_time is not None:
            # The lag-compensated error's mean 0-0.1 s after the event minus its mean before it.
            both = self.after.n and self.before.n
            bias = self.after.mean - self.before.mean if both else math.nan
            metrics["event_angle_bias_deg"] = finite_or_none(bias)
        return Part(metrics)


class ZeroPhaseReference:
    """The angle error's std with the offline zero-phase filter in place of the causal one:
    what a sensor could not do, for reference. Kept for runs of up to 10 M samples."""

    def __init__(self, readout: AngleReadout) -> None:
        self.readout = readout

    def start(self, context: RunContext) -> None:
        self.keep = context.n_total <= ZERO_PHASE_MAX_SAMPLES
        self.stats = context.window("angle_window", {SPREAD})
        padlen = zero_phase_padding(self.readout.sos)
        if self.keep and context.n_total <= padlen:
            sc = context.scenario
            raise ScenarioError(
                f"simulation.duration: {sc.simulation.duration:g} s is {context.n_total} samples, too "
                f"short for the angle filter (angle.order: {sc.angle.order} needs more than {padlen})"
            )
        self.phi: list[np.ndarray] = []
        self.truth: list[np.ndarray] = []

    def add(self, chunk: Chunk) -> None:
        if self.keep:
            self.phi.append(chunk.readout.phi)
            self.truth.append(chunk.truth)

    def finish(self, end: RunEnd) -> Part:
        std = math.nan
        if self.keep and self.phi and end.ok:
            # The whole run is filtered forward; only the window is scored, so the backward
            # pass stops at its start.
            phi = np.concatenate(self.phi)
            w = self.stats.slice(0, phi.size)
            measured = np.degrees(np.negative(zero_phase(self.readout.sos, phi, w.start)[: w.stop - w.start]))
            measured -= np.degrees(np.concatenate(self.truth)[w])
            self.stats.add(w.start, measured)
            std = self.stats.std
        return Part({"angle_error_std_zero_phase_deg": finite_or_none(std)})


def _relative(estimate: np.ndarray, true: float) -> np.ndarray:
    """Relative error; a parameter that is truly 0 (kxy = 0, say) gets its absolute error."""
    if true == 0:
        return estimate
    rel = estimate / true
    rel -= 1.0  # in place: estimate / true - 1.0, one array fewer at 200 kHz
    return rel


def _parameter_error(theta: np.ndarray | None, m_hat: np.ndarray, true: float, s: slice) -> np.ndarray:
    """The relative error at samples ``s`` of a parameter's estimate ``theta m_hat`` (the
    mass's: ``m_hat``), ``theta`` its column of theta = parameter / m."""
    return _relative(m_hat[s] if theta is None else theta[s] * m_hat[s], true)


def _deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.degrees(a - b)``, in one buffer."""
    d = np.subtract(a, b)
    return np.degrees(d, out=d)


class EstimateErrors:
    """The observer's errors: the rate and the parameters over ``metrics.param_window``, the
    states over ``metrics.state_window``, and when the converging parameters last left their
    tolerance (``metrics.convergence_params``, ``metrics.convergence_tol``)."""

    def start(self, context: RunContext) -> None:
        m = context.scenario.metrics
        self.dt = context.dt
        self.omega = context.window("param_window", {SPREAD})
        self.params = {k: context.window("param_window", {POWER}) for k in PARAM_NAMES}
        self.states = [context.window("state_window", {SPREAD}) for _ in STATE_NAMES]
        self.converging, self.tol = set(m.convergence_params), m.convergence_tol
        self.last_unconverged = -1  # the last sample at which a parameter was out of tolerance

    def add(self, chunk: Chunk) -> None:
        k0, n, true = chunk.k0, chunk.n, chunk.true_parameters
        w = self.omega.slice(k0, n)
        self.omega.add(k0 + w.start, np.degrees(chunk.omega_estimate[w] - chunk.omega_true[w]))
        # Parameter errors: every parameter inside the window, the converging ones everywhere
        # (the convergence check reads them at every sample).
        m_hat = chunk.mass_estimate
        for k in PARAM_NAMES:
            theta = chunk.signal(THETA_COLUMN[k]) if k != "m" else None
            error = functools.partial(_parameter_error, theta, m_hat, true[k])
            if k in self.converging:
                rel = error(slice(None))
                self.params[k].add(k0, rel)
                self._check_tolerance(k0, rel)
            else:  # only the window is needed: compute only that part
                add_computed([self.params[k]], k0, n, error)
        w = self.states[0].slice(k0, n)
        for stats, est, true_state in zip(self.states, chunk.estimate, chunk.plant):
            stats.add(k0 + w.start, (est[w] - true_state[w]) * 1e6)

    def _check_tolerance(self, k0: int, rel: np.ndarray) -> None:
        """Move ``last_unconverged`` to the chunk's last sample out of tolerance (NaN is out)."""
        within = np.abs(rel) <= self.tol
        if not within.all():
            last = within.size - 1 - int(np.argmin(within[::-1]))
            self.last_unconverged = max(self.last_unconverged, k0 + last)

    def finish(self, end: RunEnd) -> Part:
        converged = end.ok and self.last_unconverged < end.steps - 1
        conv_time = (self.last_unconverged + 1) * self.dt
        return Part(
            {
                "omega_error_std_dps": finite_or_none(self.omega.std),
                "param_rel_error": {k: finite_or_none(self.params[k].rms) for k in PARAM_NAMES},
                "state_error_std": {name: finite_or_none(s.std) for name, s in zip(STATE_NAMES, self.states)},
                "converged": bool(converged),
                "convergence_time_s": finite_or_none(conv_time) if converged else None,
            }
        )


class Resets:
    """The change detector's resets (``observer.change_detection``): how many, and when the
    first came (the detection delay)."""

    def start(self, context: RunContext) -> None:
        self.kernel, self.times = context.kernel, []

    def add(self, chunk: Chunk) -> None:
        if chunk.reset_at is not None:
            self.times.append(chunk.reset_at)

    def finish(self, end: RunEnd) -> Part:
        first = self.times[0] if self.times else None
        return Part({"resets": int(self.kernel.state[L.S_NRESET]), "first_reset_s": first})


class AllanErrors:
    """The Allan deviation of the angle error and of the rate error (``metrics.allan``)."""

    def start(self, context: RunContext) -> None:
        m = context.scenario.metrics
        context.window("angle_window")
        self.series = AllanSeries(m.angle_window, context.fs, m.allan_rate_hz)

        self.rate_read = False

    def add(self, chunk: Chunk) -> None:
        err = chunk.readout.measured - chunk.truth
        if chunk.omega_estimate is None:  # no rate estimate: a placeholder, its curve dropped
            rate_err = np.zeros(chunk.n)
        else:
            self.rate_read, rate_err = True, chunk.omega_estimate - chunk.omega_true
        self.series.add(chunk.k0, err, rate_err)

    def finish(self, end: RunEnd) -> Part:
        curves = self.series.deviations()
        if not self.rate_read:
            curves.pop("rate", None)
        return Part(metrics={"allan": allan_summary(curves)}, extras={"allan": curves})


class AttributionSplit:
    """The exact attribution of the angle error (``metrics.attribution``): its terms' std,
    drift and share over the angle window, the paper's ideal-compensation run beside them,
    and (with traces) each term's series."""

    def __init__(self, readout: AngleReadout, ideal: Callable[[], dict]) -> None:
        self.readout, self.ideal = readout, ideal

    def start(self, context: RunContext) -> None:
        sc, r = context.scenario, self.readout
        window = context.window("angle_window")
        use_true, sampled = sc.controller.use_true_parameters, sc.simulation.mode == "sampled"
        self.split = Attribution(r.sos, r.w0, context.dt, r.delay, (window.i0, window.i1), use_true, sampled)
        self.decimate = sc.output.decimate if sc.output.traces else 0
        self.kept: list[np.ndarray] = []

    def add(self, chunk: Chunk) -> None:
        r = chunk.readout
        args = (chunk.truth, r.first, r.earlier, r.measured, chunk.true_parameters, chunk.turning)
        rows = self.split.add(chunk.k0, chunk.trace, *args, chunk.commanded)
        if self.decimate:
            self.kept.append(np.degrees(rows[:, decimated(chunk.k0, chunk.n, self.decimate)]).T)

    def finish(self, end: RunEnd) -> Part:
        part = Part()
        if end.ok:
            part.metrics["attribution"] = {**self.split.result(), **self.ideal()}
        if self.kept:
            part.traces = _split_traces(np.concatenate(self.kept).T, math.degrees(self.split.offset()))
        return part


def _split_traces(rows: np.ndarray, offset_deg: float) -> dict[str, np.ndarray]:
    """The attribution's series (deg): ``angle_error`` and ``angle_error_<term>``, with the
    arbitrary initial inclination (the total's window mean) taken out of the total and of
    ``rest``, as the stored measured angle has its offset removed."""
    out = {"angle_error": rows[0] - offset_deg}
    for i, name in enumerate(ATTRIBUTION_TERMS):
        out[f"angle_error_{name}"] = rows[i + 1] - (offset_deg if name == "rest" else 0.0)
    return out

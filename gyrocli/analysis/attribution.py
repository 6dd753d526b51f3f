"""Exact attribution of the angle error to what turns the orbit (``metrics.attribution``).

The controller makes the loop x'' + w0^2 x = 2 Omega J x' + a, where the acceleration a is
whatever the control leaves over. The control is eq. 5 on the estimates, so a splits
exactly, by linearity, into

- ``parameters``: eq. 5 with the estimated parameters minus eq. 5 with the true ones, both on
  the state estimate (zero with ``controller.use_true_parameters``);
- ``position_estimate``: the true compensation (K - m w0^2) acting on the position estimate's
  error;
- ``velocity_estimate``: the true damping acting on the velocity estimate's error;
- ``excitation``: the rest of the applied control: beta, and in sampled mode the hold, the
  delay, the prediction and the converters;
- ``carousel``: the virtual carousel's force (``controller.carousel``, ``controller.park``),
  less the turn it was commanded to give, which the measured angle takes out.

Each part turns the orbit at the rate its acceleration gives through eq. 11 (``turn_rate``,
exact for the instantaneous orbit), and the integral of that rate is its share of the
orbit's rotation. The angle error the metrics score (lag-compensated, low-passed) is then

    readout + filter + parameters + position_estimate + velocity_estimate + excitation + rest

- ``readout``: eq. 11 on the estimates minus eq. 11 on the true states, low-passed;
- ``filter``: what the low-pass and the lag compensation leave of the true angle;
- ``rest``: the remainder, which the test suite keeps small in continuous mode. It holds the
  Coriolis force's departure from an exact -Omega, the plant terms the paper leaves out,
  and the rectangle rule of the integrals.

Each term is reported as its std over the angle window, its drift (least-squares slope)
and its share of the error's variance, cov(term, error) / var(error). The shares add up to 1
exactly, however the terms correlate. They do correlate: a parameter error biases the
position estimate as well. That is why a quadrature split against a run with the true
parameters (the paper's section 6 experiment, also reported) is not an attribution.
"""

from __future__ import annotations

import math

import numpy as np

from ..kernel import layout as L
from .angle import CausalFilter, UnwrappedOrbitAngle

# The trace rows the split reads (``layout.TRACE_COLUMNS``), all among the first ``USED``.
_ROW = {name: i for i, name in enumerate(L.TRACE_COLUMNS)}
PLANT, ESTIMATE = slice(_ROW["x"], _ROW["vy"] + 1), slice(_ROW["xh"], _ROW["vyh"] + 1)
THETA = slice(_ROW["th_omega"], _ROW["th_inv_m"] + 1)
INV_M, UX, UY, VXH, VYH = (_ROW[k] for k in ("th_inv_m", "ux", "uy", "vxh", "vyh"))
USED = UY + 1
# (position, velocity) row pairs of the true and the estimated state.
STATE_PAIRS = tuple((_ROW[p], _ROW[v]) for p, v in (("x", "vx"), ("y", "vy"), ("xh", "vxh"), ("yh", "vyh")))

PARTS = ("parameters", "position_estimate", "velocity_estimate", "excitation", "carousel")
TERMS = ("readout", "filter", *PARTS, "rest")


def turn_rate(x, y, vx, vy, ax, ay, w0: float):
    """Rate (rad/s) at which an acceleration (ax, ay) turns the orbit's eq. 11 inclination.

    With x'' = -w0^2 x + a, the quadratic forms R = w0^2 (x^2 - y^2) + vx^2 - vy^2 and
    S = 2 (w0^2 x y + vx vy) change only through a: R' = 2 (vx ax - vy ay) and
    S' = 2 (vy ax + vx ay). The inclination is atan2(S, R) / 2.
    """
    w2 = w0 * w0
    r = w2 * (x * x - y * y) + vx * vx - vy * vy
    s = 2.0 * (w2 * x * y + vx * vy)
    dr = 2.0 * (vx * ax - vy * ay)
    ds = 2.0 * (vy * ax + vx * ay)
    return (r * ds - s * dr) / (2.0 * (r * r + s * s))


def _feedback(k, d, m, w0sq, x, y, vx, vy):
    """Eq. 5's bracket with stiffness k (xx, yy, xy), damping d (xx, yy, xy), mass m."""
    fx = d[0] * vx + d[2] * vy + k[0] * x + k[2] * y - m * w0sq * x
    fy = d[2] * vx + d[1] * vy + k[2] * x + k[1] * y - m * w0sq * y
    return fx, fy


class _Cross:
    """Std of each row, its covariance with the first row and its trend, over a window.

    Each row is shifted by its first value in the window, so that an arbitrary offset (the
    orbit's initial inclination sits in ``rest``) costs no precision.
    """

    def __init__(self, rows: int, i0: int, i1: int) -> None:
        self.i0, self.i1 = i0, i1
        self.shift: np.ndarray | None = None
        self.n = 0
        self.s, self.ss, self.se, self.st = (np.zeros(rows) for _ in range(4))
        self.t, self.tt = 0.0, 0.0  # sums of the sample index (from the window's start)

    def add(self, k0: int, rows: np.ndarray) -> None:
        """Add the columns that are samples k0 .. k0 + n - 1."""
        lo, hi = max(self.i0 - k0, 0), min(self.i1 - k0 + 1, rows.shape[1])
        if hi <= lo:
            return
        z = rows[:, lo:hi]
        if self.shift is None:
            self.shift = z[:, 0].copy()
        z = z - self.shift[:, None]
        self.n += z.shape[1]
        self.s += z.sum(axis=1)
        self.ss += (z * z).sum(axis=1)
        self.se += (z * z[0]).sum(axis=1)
        tau = np.arange(k0 + lo - self.i0, k0 + hi - self.i0, dtype=float)
        self.st += z @ tau
        self.t += tau.sum()
        self.tt += tau @ tau

    def result(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(std of each row, cov(row, first row) / var(first row), least-squares slope of
        each row per sample)."""
        mean = self.s / self.n
        var = np.maximum(self.ss / self.n - mean * mean, 0.0)
        cov = self.se / self.n - mean * mean[0]
        share = cov / var[0] if var[0] > 0 else np.full(mean.size, math.nan)
        mean_t = self.t / self.n
        var_t = self.tt / self.n - mean_t * mean_t
        slope = (self.st / self.n - mean * mean_t) / var_t if var_t > 0 else np.full(mean.size, math.nan)
        return np.sqrt(var), share, slope


class Attribution:
    """The split, streamed chunk by chunk beside the run's own angle error.

    The error is scored as the run scores it: the measured angle at sample k against the
    true angle at k - delay (the low-pass's group delay), filed under sample k - delay.
    """

    def __init__(
        self,
        sos: np.ndarray,
        w0: float,
        dt: float,
        delay: int,
        window: tuple[int, int],
        use_true: bool,
        sampled: bool,
    ) -> None:
        self.w0, self.dt, self.delay, self.use_true, self.sampled = w0, dt, delay, use_true, sampled
        self.true_angle = UnwrappedOrbitAngle()  # eq. 11 on the true states, as the readout's
        self.filters = {name: CausalFilter(sos) for name in ("true", "truth", *PARTS)}
        self.carry = np.zeros(len(PARTS))  # each part's turn of the orbit so far (rad)
        self.prev: np.ndarray | None = None  # the last sample of the previous chunk
        self.prev_wc = np.zeros(1)  # and the carousel's rate then
        self.half_turns: int | None = None  # eq. 11 has period pi: the readout's offset
        self.stats = _Cross(1 + len(TERMS), *window)

    def _forces(self, tr: np.ndarray, wc: np.ndarray, true: dict) -> tuple[dict, tuple]:
        """Each part's force at the samples of ``tr`` (the carousel's at its rate ``wc``), and
        the control law on the estimate."""
        x, y, vx, vy = tr[PLANT]
        xh, yh, vxh, vyh = tr[ESTIMATE]
        th = tr[THETA]
        m = true["m"]
        k = (true["kxx"], true["kyy"], true["kxy"])
        d = (true["dxx"], true["dyy"], true["dxy"])
        w0sq = self.w0 * self.w0
        on_estimate = _feedback(k, d, m, w0sq, xh, yh, vxh, vyh)
        if self.use_true:
            law = on_estimate
        else:
            mh = 1.0 / th[7]
            law = tuple(mh * f for f in _feedback(th[1:4], th[4:7], 1.0, w0sq, xh, yh, vxh, vyh))
        zero = (0.0, 0.0, 0.0)
        carousel = self._carousel(tr, wc, m)
        return {
            "parameters": (law[0] - on_estimate[0], law[1] - on_estimate[1]),
            "position_estimate": _feedback(k, zero, m, w0sq, xh - x, yh - y, 0.0, 0.0),
            "velocity_estimate": _feedback(zero, d, 0.0, 0.0, 0.0, 0.0, vxh - vx, vyh - vy),
            "excitation": (tr[UX] - law[0] - carousel[0], tr[UY] - law[1] - carousel[1]),
            "carousel": carousel,
        }, law

    def _carousel(self, tr: np.ndarray, wc: np.ndarray, m: float) -> tuple:
        """The carousel's force at rate ``wc`` on the samples of ``tr``: 2 mh wc J v-hat, mh
        the controller's mass (docs/kernel.md)."""
        mh = m if self.use_true else 1.0 / tr[INV_M]
        return 2.0 * mh * wc * tr[VYH], -2.0 * mh * wc * tr[VXH]

    def _midpoints(self, ext: np.ndarray) -> np.ndarray:
        """The rows of ``ext`` half-way between its columns: states turned by w0 dt / 2 as a
        free oscillator, forward from the left and back from the right, averaged; the rest
        (estimated parameters, control) averaged."""
        c, s = math.cos(0.5 * self.w0 * self.dt), math.sin(0.5 * self.w0 * self.dt)
        a, b = ext[:, :-1], ext[:, 1:]
        mid = 0.5 * (a + b)
        for p, v in STATE_PAIRS:
            mid[p] = 0.5 * (a[p] * c + a[v] * s / self.w0 + b[p] * c - b[v] * s / self.w0)
            mid[v] = 0.5 * (a[v] * c - a[p] * s * self.w0 + b[v] * c + b[p] * s * self.w0)
        return mid

    def add(
        self,
        k0: int,
        tr: np.ndarray,
        truth: np.ndarray,
        start: int,
        earlier: np.ndarray,
        measured: np.ndarray,
        true: dict,
        wc: np.ndarray,
        commanded: np.ndarray | None,
    ) -> np.ndarray:
        """One chunk: its full-rate trace rows (one signal per row), the true angle at each
        sample (rad), the truth ``delay`` samples earlier for samples ``start`` on (the run's
        lag line, ``angle.LagLine``), the measured angle (rad), the true parameters
        meanwhile, the carousel's rate at each sample (rad/s) and the turn it was commanded so
        far (rad, or None: 0).

        Returns the total and each term (rad) at each sample of the chunk, as functions of
        the measurement's time: row 0 is the measured angle at k minus the truth at
        k - delay, NaN where there is no truth that early.
        """
        n = tr.shape[1]
        # Simpson's rule over each sample, from the previous chunk's last sample on.
        wc = np.asarray(wc[:n], dtype=float)
        ext = tr[:USED] if self.prev is None else np.concatenate([self.prev, tr[:USED]], axis=1)
        ext_wc = wc if self.prev is None else np.r_[self.prev_wc, wc]
        mid = self._midpoints(ext)
        forces, law = self._forces(ext, ext_wc, true)
        # Within a sample the kernel holds the carousel's rate of the sample's start: the
        # carousel's force at the sample's end is the end's state with the start's rate.
        forces_mid, law_mid = self._forces(mid, ext_wc[:-1], true)
        m = true["m"]
        car_end = self._carousel(ext[:, 1:], ext_wc[:-1], m)
        series = {}
        for j, name in enumerate(PARTS):
            fx, fy = forces[name]
            left, right = (fx[:-1], fy[:-1]), (fx[1:], fy[1:])
            centre = forces_mid[name]
            if name == "carousel":
                right = car_end
            elif name == "excitation":
                if self.sampled:
                    # The DAC holds sample k's control until k + 1, while the law moves on.
                    cm = forces_mid["carousel"]
                    u = ext[UX, :-1], ext[UY, :-1]
                    centre = (u[0] - law_mid[0] - cm[0], u[1] - law_mid[1] - cm[1])
                    right = (u[0] - law[0][1:] - car_end[0], u[1] - law[1][1:] - car_end[1])
                else:  # beta, smooth over a sample
                    centre = (0.5 * (left[0] + right[0]), 0.5 * (left[1] + right[1]))
            rates = [
                turn_rate(*z[PLANT], f[0] / m, f[1] / m, self.w0)
                for z, f in ((ext[:, :-1], left), (mid, centre), (ext[:, 1:], right))
            ]
            steps = (rates[0] + 4.0 * rates[1] + rates[2]) * (self.dt / 6.0)
            if self.prev is None:  # the run's first sample: nothing turned before it
                steps = np.r_[0.0, steps]
            turned = self.carry[j] + np.cumsum(steps)  # at the start of each sample, as the trace
            self.carry[j] = turned[-1]
            if name == "carousel" and commanded is not None:
                turned = turned + commanded[:n]  # the measured angle takes the command out
            series[name] = -self.filters[name](turned)  # the measured angle is minus phi
        self.prev, self.prev_wc = tr[:USED, -1:].copy(), wc[-1:].copy()
        x, y, vx, vy = tr[PLANT]
        phi_true = self.true_angle(x, y, vx, vy, self.w0)
        # The readout: eq. 11 on the estimates against on the true states, low-passed; the
        # measured angle has the commanded turn taken out, so it is put back here.
        raw = phi_true if commanded is None else phi_true + commanded[:n]
        readout = measured + self.filters["true"](raw)
        if self.half_turns is None:  # the two inclinations were unwrapped from their own start
            self.half_turns = round(float(readout[0]) / math.pi)
        series["readout"] = readout - self.half_turns * math.pi
        series["filter"] = self.filters["truth"](truth)

        # Sample k against the truth at k - delay (``earlier``, from sample ``start`` on).
        total = measured[start:] - earlier
        series = {name: v[start:] for name, v in series.items()}
        series["filter"] = series["filter"] - earlier
        series["rest"] = total - sum(series.values())
        rows = np.full((1 + len(TERMS), n), np.nan)
        rows[:, start:] = np.stack([total] + [series[name] for name in TERMS])
        self.stats.add(k0 + start - self.delay, rows[:, start:])
        return rows

    def offset(self) -> float:
        """The total's mean over the window (rad): the orbit's arbitrary initial inclination,
        which sits in the total and in ``rest``."""
        return float(self.stats.s[0] / self.stats.n + self.stats.shift[0]) if self.stats.n else 0.0

    def result(self) -> dict:
        """Over the angle window: the total's std (deg) and drift (its least-squares slope,
        deg/s), and the same with the variance share for each term."""
        if self.stats.n == 0:
            return {}
        std, share, slope = self.stats.result()
        drift = np.degrees(slope) / self.dt
        return {
            "total_std_deg": float(np.degrees(std[0])),
            "total_drift_dps": float(drift[0]),
            "parts": {
                name: {
                    "std_deg": float(np.degrees(std[i + 1])),
                    "share": float(share[i + 1]),
                    "drift_dps": float(drift[i + 1]),
                }
                for i, name in enumerate(TERMS)
            },
        }

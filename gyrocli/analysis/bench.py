"""Estimators of a gyroscope datasheet's quantities from test-bench records, in the manner of
IEEE Std 1431-2004 (Coriolis vibratory gyros) and IEEE Std 952 (Allan-variance noise terms).

Each function takes the records of one test series (arrays the caller has read from the run
files) and returns the quantity the datasheet lists: the output rate of a constant-rate run,
the scale factor with its error, nonlinearity and asymmetry, the drift as a function of the
pattern angle (bias and the 2th/4th harmonics), the frequency response (gain, phase, -3 dB
bandwidth, group delay), the Allan-deviation noise terms and the settling (turn-on) time.
Pure numpy; angles in deg, rates in deg/s, times in s unless a name says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

# Bias instability from the Allan floor: sigma_min = sqrt(2 ln 2 / pi) B (IEEE Std 952, C.1).
BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
# Columns of the shared drift terms, in the order of the design matrix.
DRIFT_TERMS = ("b0", "c2", "s2", "c4", "s4")


class _Record:
    """A frozen result that serialises to a plain dict of floats (JSON-ready)."""

    def to_dict(self) -> dict:
        return asdict(self)


def _line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope and intercept of y against x (x centred, for conditioning)."""
    x0 = x.mean()
    xc = x - x0
    slope = float(xc @ (y - y.mean()) / (xc @ xc))
    return slope, float(y.mean() - slope * x0)


def _distinct(x: np.ndarray, name: str, least: int = 2) -> None:
    if np.unique(x).size < least:
        raise ValueError(f"{name}: needs at least {least} distinct values")


def output_rate(t, angle_deg) -> float:
    """Output rate (deg/s) of a constant-rate run: the least-squares slope of the output angle
    against time (IEEE 1431's output averaged over the run, for a rate-integrating gyro)."""
    t, angle = np.asarray(t, float), np.asarray(angle_deg, float)
    _distinct(t, "output_rate: t")
    return _line_fit(t, angle)[0]


@dataclass(frozen=True)
class ScaleFactor(_Record):
    scale_factor: float
    scale_factor_error_ppm: float
    bias_dps: float
    nonlinearity_ppm_fs: float
    asymmetry_ppm: float | None
    rates_dps: list[float]
    errors_ppm: list[float | None]


def _sign_slope(rates: np.ndarray, outputs: np.ndarray, bias: float) -> float | None:
    """Scale factor of one sign's runs: their own line's slope, or output/input after the bias
    when the sign has a single rate; None when it has none."""
    if rates.size == 0:
        return None
    if np.unique(rates).size == 1:
        return float(np.mean((outputs - bias) / rates))
    return _line_fit(rates, outputs)[0]


def scale_factor(rates_dps, output_rates_dps) -> ScaleFactor:
    """Scale factor K and bias b of the least-squares line output = K input + b over constant-rate
    runs (IEEE 1431 scale factor and bias), with the scale-factor error (K - 1) in ppm, the
    nonlinearity (largest residual from the line, ppm of the full-scale input rate), the
    asymmetry (K+ - K-) / K in ppm of the positive and negative runs' own slopes, and each run's
    error output/input - 1 in ppm (None for a zero-rate run)."""
    rates, outputs = np.asarray(rates_dps, float), np.asarray(output_rates_dps, float)
    if rates.shape != outputs.shape or rates.ndim != 1:
        raise ValueError("scale_factor: rates_dps and output_rates_dps must be 1-D of equal length")
    _distinct(rates, "scale_factor: rates_dps")
    k, b = _line_fit(rates, outputs)
    residual = outputs - (k * rates + b)
    k_pos = _sign_slope(rates[rates > 0], outputs[rates > 0], b)
    k_neg = _sign_slope(rates[rates < 0], outputs[rates < 0], b)
    asym = None if k_pos is None or k_neg is None else (k_pos - k_neg) / k * 1e6
    with np.errstate(divide="ignore", invalid="ignore"):
        errors = (outputs / rates - 1.0) * 1e6
    return ScaleFactor(
        scale_factor=k,
        scale_factor_error_ppm=(k - 1.0) * 1e6,
        bias_dps=b,
        nonlinearity_ppm_fs=float(np.abs(residual).max() / np.abs(rates).max() * 1e6),
        asymmetry_ppm=asym,
        rates_dps=rates.tolist(),
        errors_ppm=[float(e) if r != 0 else None for r, e in zip(rates, errors)],
    )


@dataclass(frozen=True)
class DriftFit(_Record):
    """Drift rate against the pattern angle th: b0 + c2 cos 2th + s2 sin 2th + c4 cos 4th +
    s4 sin 4th (deg/h), the amplitudes a2, a4 (deg/h) and phases th2, th4 (deg) with
    c2 cos 2th + s2 sin 2th = a2 cos 2(th - th2); k_ppm the scale-factor term (None when it was
    dropped as collinear with time); sigma the 1-sigma standard errors (same units)."""

    b0_dph: float
    c2_dph: float
    s2_dph: float
    c4_dph: float
    s4_dph: float
    a2_dph: float
    th2_deg: float
    a4_dph: float
    th4_deg: float
    k_ppm: float | None
    scale_factor_term: bool
    offsets_deg: list[float]
    residual_rms_deg: float
    sigma: dict[str, float | None]


def _integrated_drift_columns(t: np.ndarray, pattern_deg: np.ndarray) -> np.ndarray:
    """(n, 5) cumulative trapezoid integrals from t[0] of 1, cos 2th, sin 2th, cos 4th, sin 4th."""
    th = np.radians(pattern_deg)
    f = np.stack([np.ones_like(th), np.cos(2 * th), np.sin(2 * th), np.cos(4 * th), np.sin(4 * th)], 1)
    steps = 0.5 * (f[1:] + f[:-1]) * np.diff(t)[:, None]
    return np.vstack([np.zeros((1, 5)), np.cumsum(steps, axis=0)])


def _drift_design(runs) -> tuple[np.ndarray, np.ndarray]:
    """Design matrix [run offsets | table angle | integrated drift terms] and the stacked errors."""
    blocks, errors = [], []
    for i, (t, err, table, pattern) in enumerate(runs):
        t, err, table = (np.asarray(a, float) for a in (t, err, table))
        offsets = np.zeros((t.size, len(runs)))
        offsets[:, i] = 1.0
        drift = _integrated_drift_columns(t, np.asarray(pattern, float))
        blocks.append(np.hstack([offsets, table[:, None], drift]))
        errors.append(err)
    return np.vstack(blocks), np.concatenate(errors)


def _full_rank(a: np.ndarray) -> bool:
    """Whether the columns are independent (tested on unit-norm columns, so the tolerance is
    relative: exact collinearity leaves a singular value at rounding level)."""
    scale = np.linalg.norm(a, axis=0)
    return bool(np.all(scale > 0)) and int(np.linalg.matrix_rank(a / scale, tol=1e-8)) == a.shape[1]


def _lstsq_with_sigma(a: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Coefficients, their 1-sigma errors (sigma^2 (A'A)^-1 with the residual variance) and the
    residual rms; columns are scaled for the conditioning."""
    scale = np.linalg.norm(a, axis=0)
    u, s, vt = np.linalg.svd(a / scale, full_matrices=False)
    coef = vt.T @ ((u.T @ y) / s) / scale
    residual = y - a @ coef
    dof = max(y.size - a.shape[1], 1)
    cov = (vt.T / s**2) @ vt * (residual @ residual / dof) / np.outer(scale, scale)
    return coef, cov, float(np.sqrt(np.mean(residual**2)))


def _harmonic(c: float, s: float, order: int, cov: np.ndarray) -> tuple[float, float, float]:
    """Amplitude, phase (deg) with c cos(n th) + s sin(n th) = a cos n(th - th_n), and the
    amplitude's 1-sigma error by linear propagation of the (c, s) covariance."""
    a = math.hypot(c, s)
    grad = np.array([c, s]) / a if a > 0 else np.zeros(2)
    return a, math.degrees(math.atan2(s, c)) / order, float(np.sqrt(grad @ cov @ grad))


def drift_harmonics(runs) -> DriftFit:
    """Drift rate against the pattern angle (IEEE 1431 annex B, whole-angle mode) from runs of
    (t, error_deg, table_deg, pattern_deg) with error = output - table angle. Least squares of
    error(t) = e0_run + k table(t) + int_0^t [b0 + c2 cos 2th + s2 sin 2th + c4 cos 4th +
    s4 sin 4th] dt over all runs (offsets per run, k and the drift terms shared; integrals by
    cumulative trapezoid). k is dropped when the table angle is collinear with the others (a
    single constant-rate run: table = rate t); the pattern must visit enough orientations to
    separate the harmonics. Records of a few thousand samples per run (decimated) suffice."""
    runs = list(runs)
    if not runs or any(np.asarray(r[0]).size < 3 for r in runs):
        raise ValueError("drift_harmonics: needs at least one run of 3 or more samples")
    a, y = _drift_design(runs)
    n_off = len(runs)
    with_k = _full_rank(a)
    if not with_k:
        a = np.delete(a, n_off, axis=1)
        if not _full_rank(a):
            raise ValueError("drift_harmonics: the pattern angle does not visit enough orientations")
    coef, cov, rms = _lstsq_with_sigma(a, y)
    sig = np.sqrt(np.diag(cov))
    d = n_off + int(with_k)  # first drift column
    b0, c2, s2, c4, s4 = coef[d:] * 3600.0
    cov_h = cov[d:, d:] * 3600.0**2
    a2, th2, a2_sig = _harmonic(c2, s2, 2, cov_h[1:3, 1:3])
    a4, th4, a4_sig = _harmonic(c4, s4, 4, cov_h[3:5, 3:5])
    sigma = {f"{n}_dph": float(v) for n, v in zip(DRIFT_TERMS, sig[d:] * 3600.0)}
    sigma |= {"a2_dph": a2_sig, "a4_dph": a4_sig, "k_ppm": float(sig[n_off] * 1e6) if with_k else None}
    return DriftFit(
        b0_dph=float(b0),
        c2_dph=float(c2),
        s2_dph=float(s2),
        c4_dph=float(c4),
        s4_dph=float(s4),
        a2_dph=a2,
        th2_deg=th2,
        a4_dph=a4,
        th4_deg=th4,
        k_ppm=float(coef[n_off] * 1e6) if with_k else None,
        scale_factor_term=with_k,
        offsets_deg=[float(v) for v in coef[:n_off]],
        residual_rms_deg=rms,
        sigma=sigma,
    )


def drift_curve(fit: DriftFit, th_deg) -> np.ndarray:
    """The fitted drift rate (deg/h) at the pattern angles th_deg (deg), for the figure."""
    th = np.radians(np.asarray(th_deg, float))
    return (
        fit.b0_dph
        + fit.c2_dph * np.cos(2 * th)
        + fit.s2_dph * np.sin(2 * th)
        + fit.c4_dph * np.cos(4 * th)
        + fit.s4_dph * np.sin(4 * th)
    )


def _phasor(t: np.ndarray, x: np.ndarray, omega: float) -> complex:
    """Complex amplitude a - i b of the fit a cos wt + b sin wt + c + d t (x = Re[P e^{iwt}])."""
    basis = np.stack([np.cos(omega * t), np.sin(omega * t), np.ones_like(t), t - t.mean()], 1)
    coef = np.linalg.lstsq(basis, x, rcond=None)[0]
    return complex(coef[0], -coef[1])


def sine_transfer(t, input_deg, output_deg, f_hz: float) -> tuple[float, float]:
    """Gain and phase (deg, negative for a lag) of the output against the input at f_hz (IEEE
    1431 frequency response): the ratio of their complex amplitudes at f, each fitted by least
    squares with an offset and a linear trend."""
    t, x_in = np.asarray(t, float), np.asarray(input_deg, float)
    omega = 2.0 * math.pi * f_hz
    p_in = _phasor(t, x_in, omega) if f_hz > 0 else 0j
    if abs(p_in) <= 1e-12 * np.abs(x_in).max(initial=0.0):
        raise ValueError("sine_transfer: needs f_hz > 0 and an input with a component at f_hz")
    ratio = _phasor(t, np.asarray(output_deg, float), omega) / p_in
    return abs(ratio), math.degrees(math.atan2(ratio.imag, ratio.real))


def _by_frequency(f_hz, y) -> tuple[np.ndarray, np.ndarray]:
    f, y = np.asarray(f_hz, float), np.asarray(y, float)
    if f.shape != y.shape or f.ndim != 1 or f.size < 2 or np.any(f <= 0):
        raise ValueError("needs 1-D arrays of equal length, at least 2 positive frequencies")
    order = np.argsort(f)
    return f[order], y[order]


def bandwidth_3db(f_hz, gain) -> float | None:
    """-3 dB bandwidth (Hz, IEEE 1431 bandwidth): the first frequency where the gain falls below
    1/sqrt(2) of its value at the lowest frequency, by linear interpolation of the gain in dB
    against log f; None if it never does on the grid."""
    f, g = _by_frequency(f_hz, gain)
    if g[0] <= 0:
        raise ValueError("bandwidth_3db: the low-frequency gain must be positive")
    db = 20.0 * np.log10(np.maximum(g / g[0], 1e-300))
    below = np.flatnonzero(db < -10.0 * math.log10(2.0))
    if below.size == 0:
        return None
    i = below[0]
    lf = np.log10(f[i - 1 : i + 1])
    return float(10 ** np.interp(-10.0 * math.log10(2.0), db[i - 1 : i + 1][::-1], lf[::-1]))


def group_delay_low(f_hz, phase_deg, n: int = 3) -> float:
    """Low-frequency group delay (s), -d phase / d omega, from the least-squares line through
    the lowest n frequencies' (unwrapped) phase against omega."""
    f, phase = _by_frequency(f_hz, phase_deg)
    n = min(n, f.size)
    if n < 2:
        raise ValueError("group_delay_low: needs n >= 2")
    _distinct(f[:n], "group_delay_low: the lowest frequencies")
    unwrapped = np.unwrap(np.radians(phase))
    return -_line_fit(2.0 * math.pi * f[:n], unwrapped[:n])[0]


@dataclass(frozen=True)
class NoiseTerms(_Record):
    """IEEE Std 952 noise terms of a rate's Allan deviation (None where the region is absent):
    angle random walk (deg/sqrt(h)), bias instability (deg/h) at the Allan floor's tau (with
    bias_instability_at_edge when the floor is the curve's last point, so only an upper
    bound), angle white noise (deg), rate random walk (deg/h/sqrt(h)) and the local slopes."""

    angle_random_walk_dpsh: float | None
    bias_instability_dph: float
    bias_instability_tau_s: float
    bias_instability_at_edge: bool
    angle_white_noise_deg: float | None
    rate_random_walk_dphsh: float | None
    tau_s: list[float]
    slopes: list[float]


def _slope_region_coefficient(tau, adev, slopes, slope: float) -> float | None:
    """The coefficient c of adev = c tau^slope fitted (in log) on the taus whose local log-log
    slope is within 1/4 of it, in stretches of 2 or more neighbours (a lone point is the
    scatter of the few-average long taus, not a region); None if there are none."""
    near = np.abs(slopes - slope) <= 0.25
    padded = np.concatenate([[False], near, [False]])
    sel = near & (padded[:-2] | padded[2:])
    if not sel.any():
        return None
    return float(np.exp(np.mean(np.log(adev[sel]) - slope * np.log(tau[sel]))))


def allan_noise(tau_s, adev_dps) -> NoiseTerms:
    """Noise terms (IEEE Std 952 / 1431) from an overlapping Allan deviation of the rate
    (deg/s): angle random walk N from the slope -1/2 region (adev = N / sqrt(tau)), bias
    instability B = min adev / sqrt(2 ln 2 / pi), angle white noise Q from the slope -1 region
    (adev = sqrt(3) Q / tau), rate random walk K from the slope +1/2 region (adev =
    K sqrt(tau / 3)); local slopes d log adev / d log tau."""
    tau, adev = np.asarray(tau_s, float), np.asarray(adev_dps, float)
    keep = np.isfinite(adev) & (adev > 0) & (tau > 0)
    tau, adev = tau[keep], adev[keep]
    if tau.size < 3:
        raise ValueError("allan_noise: needs at least 3 points with a positive deviation")
    slopes = np.gradient(np.log(adev), np.log(tau))
    arw = _slope_region_coefficient(tau, adev, slopes, -0.5)
    q = _slope_region_coefficient(tau, adev, slopes, -1.0)
    rrw = _slope_region_coefficient(tau, adev, slopes, 0.5)
    i = int(np.argmin(adev))
    return NoiseTerms(
        angle_random_walk_dpsh=None if arw is None else arw * 60.0,
        bias_instability_dph=float(adev[i] / BIAS_INSTABILITY_FACTOR * 3600.0),
        bias_instability_tau_s=float(tau[i]),
        bias_instability_at_edge=i in (0, tau.size - 1),
        angle_white_noise_deg=None if q is None else q / math.sqrt(3.0),
        rate_random_walk_dphsh=None if rrw is None else rrw * math.sqrt(3.0) * 3600.0 * 60.0,
        tau_s=tau.tolist(),
        slopes=slopes.tolist(),
    )


def settling_time(t, value, bound: float) -> float | None:
    """Settling time (s, IEEE 1431 turn-on time to a stated accuracy): the first time after which
    |value| stays within bound to the end of the record; None if the last sample is outside
    (or not finite)."""
    t, value = np.asarray(t, float), np.asarray(value, float)
    if t.size == 0 or t.shape != value.shape:
        raise ValueError("settling_time: t and value must be non-empty and of equal length")
    outside = np.flatnonzero(~(np.abs(value) <= bound))
    if outside.size == 0:
        return float(t[0])
    return None if outside[-1] == t.size - 1 else float(t[outside[-1] + 1])


def settling_time_all(t, values_2d, bound) -> float | None:
    """The latest settling time of several parameters, values_2d (n_params, len(t)), to one
    bound or one per parameter; None if any never settles."""
    values = np.atleast_2d(np.asarray(values_2d, float))
    bounds = np.broadcast_to(np.asarray(bound, float), (values.shape[0],))
    times = [settling_time(t, v, b) for v, b in zip(values, bounds)]
    return None if any(x is None for x in times) else max(times)

"""The test-bench estimators (analysis/bench.py) against synthetic records with known answers:
analytic integrals of the drift model, an analytic Butterworth and a pure delay, white rate and
white angle noise of known density through allantools, exponential settling."""

from __future__ import annotations

import json
import math

import allantools
import numpy as np
import pytest
from scipy import signal

from gyrocli.analysis import bench

RATES = np.array([-1000.0, -300, -100, -30, -10, 10, 30, 100, 300, 1000])


def test_output_rate_recovers_slope_under_noise():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 10.0, 10001)
    angle = 2.0 + 37.5 * t + rng.normal(0.0, 0.01, t.size)
    # Standard error of the slope is 0.01 / (sqrt(n) std t) ~ 3e-5 deg/s.
    assert bench.output_rate(t, angle) == pytest.approx(37.5, abs=2e-4)


def test_output_rate_needs_two_times():
    with pytest.raises(ValueError, match="output_rate"):
        bench.output_rate([1.0, 1.0], [0.0, 1.0])


def test_scale_factor_recovers_line_and_run_errors():
    k, b = 1.0 + 50e-6, 0.002
    out = k * RATES + b
    sf = bench.scale_factor(RATES, out)
    assert sf.scale_factor == pytest.approx(k, abs=1e-12)
    assert sf.scale_factor_error_ppm == pytest.approx(50.0, abs=1e-6)
    assert sf.bias_dps == pytest.approx(b, abs=1e-12)
    assert sf.nonlinearity_ppm_fs == pytest.approx(0.0, abs=1e-6)
    expected = (k - 1.0) * 1e6 + b / RATES * 1e6
    np.testing.assert_allclose(sf.errors_ppm, expected, atol=1e-6)
    json.dumps(sf.to_dict())


def test_scale_factor_under_noise():
    rng = np.random.default_rng(1)
    out = (1.0 - 120e-6) * RATES - 0.01 + rng.normal(0.0, 1e-4, RATES.size)
    sf = bench.scale_factor(RATES, out)
    assert sf.scale_factor_error_ppm == pytest.approx(-120.0, abs=0.5)
    assert sf.bias_dps == pytest.approx(-0.01, abs=1e-4)


def test_scale_factor_nonlinearity_is_largest_residual_of_full_scale():
    out = RATES + 1e-9 * RATES**3
    coef = np.polyfit(RATES, out, 1)
    residual = out - np.polyval(coef, RATES)
    sf = bench.scale_factor(RATES, out)
    assert sf.nonlinearity_ppm_fs == pytest.approx(np.abs(residual).max() / 1000.0 * 1e6, rel=1e-6)
    assert sf.nonlinearity_ppm_fs > 100.0  # 1e-9 * 1000^3 = 1 deg/s at full scale, spread by the line


def test_scale_factor_asymmetry_of_sign_slopes():
    k_pos, k_neg = 1.0 + 30e-6, 1.0 - 10e-6
    out = np.where(RATES > 0, k_pos, k_neg) * RATES + 0.003
    sf = bench.scale_factor(RATES, out)
    k_all = np.polyfit(RATES, out, 1)[0]
    assert sf.asymmetry_ppm == pytest.approx((k_pos - k_neg) / k_all * 1e6, rel=1e-6)
    assert sf.asymmetry_ppm == pytest.approx(40.0, abs=0.01)


def test_scale_factor_single_rate_per_sign_uses_output_over_input():
    rates = np.array([-100.0, 0.0, 100.0, 300.0])
    out = np.where(rates > 0, 1.0 + 20e-6, 1.0 - 10e-6) * rates + 0.5
    k_all, b_all = np.polyfit(rates, out, 1)
    k_neg = (out[0] - b_all) / rates[0]  # the single negative rate, after the fitted bias
    k_pos = np.polyfit(rates[2:], out[2:], 1)[0]
    sf = bench.scale_factor(rates, out)
    assert sf.asymmetry_ppm == pytest.approx((k_pos - k_neg) / k_all * 1e6, rel=1e-6)
    assert sf.errors_ppm[1] is None  # the zero-rate run has no output/input


def test_scale_factor_degenerate_inputs():
    with pytest.raises(ValueError, match="distinct"):
        bench.scale_factor([10.0, 10.0], [10.0, 10.0])
    one_sign = bench.scale_factor([10.0, 100.0], [10.0, 100.0])
    assert one_sign.asymmetry_ppm is None


TRUE_DRIFT = {"b0_dph": 3.0, "c2_dph": 10.0, "s2_dph": -4.0, "c4_dph": 1.0, "s4_dph": 0.5}


def _drift_run(rate_dps, k, e0, noise, rng, truth=TRUE_DRIFT, duration=100.0, fs=100.0, th0=20.0):
    """A run whose pattern turns at -0.8 x the table rate: the error is the drift's analytic
    integral (deg), k times the table angle, an offset and white noise."""
    t = np.arange(0.0, duration + 0.5 / fs, 1.0 / fs)
    table = rate_dps * t
    w = math.radians(-0.8 * rate_dps)
    th = math.radians(th0) + w * t
    d = {n: v / 3600.0 for n, v in truth.items()}
    integral = (
        d["b0_dph"] * t
        + d["c2_dph"] * (np.sin(2 * th) - np.sin(2 * th[0])) / (2 * w)
        - d["s2_dph"] * (np.cos(2 * th) - np.cos(2 * th[0])) / (2 * w)
        + d["c4_dph"] * (np.sin(4 * th) - np.sin(4 * th[0])) / (4 * w)
        - d["s4_dph"] * (np.cos(4 * th) - np.cos(4 * th[0])) / (4 * w)
    )
    error = e0 + k * table + integral + rng.normal(0.0, noise, t.size)
    return t, error, table, np.degrees(th)


def test_drift_harmonics_recovers_terms_from_both_signs():
    rng = np.random.default_rng(2)
    k = 200e-6
    runs = [_drift_run(5.0, k, 0.1, 1e-4, rng), _drift_run(-5.0, k, -0.2, 1e-4, rng)]
    fit = bench.drift_harmonics(runs)
    assert fit.scale_factor_term
    for name, truth in TRUE_DRIFT.items():
        est, sig = getattr(fit, name), fit.sigma[name]
        assert est == pytest.approx(truth, abs=0.05), name
        assert abs(est - truth) < 5 * sig + 1e-3, name  # the stated errors are honest
    assert fit.k_ppm == pytest.approx(200.0, abs=0.5)
    np.testing.assert_allclose(fit.offsets_deg, [0.1, -0.2], atol=1e-4)
    assert fit.a2_dph == pytest.approx(math.hypot(10.0, -4.0), abs=0.05)
    assert fit.th2_deg == pytest.approx(math.degrees(math.atan2(-4.0, 10.0)) / 2, abs=0.5)
    assert fit.a4_dph == pytest.approx(math.hypot(1.0, 0.5), abs=0.05)
    assert fit.th4_deg == pytest.approx(math.degrees(math.atan2(0.5, 1.0)) / 4, abs=1.0)
    assert fit.residual_rms_deg == pytest.approx(1e-4, rel=0.05)
    th = np.linspace(0.0, 180.0, 37)
    r = np.radians(th)
    expected = 3.0 + 10 * np.cos(2 * r) - 4 * np.sin(2 * r) + np.cos(4 * r) + 0.5 * np.sin(4 * r)
    np.testing.assert_allclose(bench.drift_curve(fit, th), expected, atol=0.1)
    json.dumps(fit.to_dict())


def test_drift_harmonics_noise_free_recovery_is_limited_by_the_trapezoid_only():
    rng = np.random.default_rng(3)
    zero = dict.fromkeys(TRUE_DRIFT, 0.0)
    runs = [_drift_run(r, 0.0, 0.05, 0.0, rng, truth=zero) for r in (2.0, -7.0)]
    fit = bench.drift_harmonics(runs)
    for name in TRUE_DRIFT:
        assert abs(getattr(fit, name)) < 1e-6, name
    assert abs(fit.k_ppm) < 1e-6
    # Sampled at 10 Hz with the pattern at 8 deg/s, the trapezoid's relative error on the 2th
    # integrals is (2 w dt)^2 / 12 ~ 1e-4; a rectangle rule would be off by w dt ~ 1e-2.
    coarse = [_drift_run(r, 50e-6, 0.0, 0.0, rng, fs=10.0) for r in (10.0, -10.0)]
    fit = bench.drift_harmonics(coarse)
    for name, truth in TRUE_DRIFT.items():
        assert getattr(fit, name) == pytest.approx(truth, abs=0.01), name


def test_drift_harmonics_single_constant_rate_run_drops_scale_factor_term():
    rng = np.random.default_rng(4)
    k = 100e-6
    fit = bench.drift_harmonics([_drift_run(5.0, k, 0.0, 1e-5, rng)])
    assert not fit.scale_factor_term and fit.k_ppm is None and fit.sigma["k_ppm"] is None
    # With table = rate t the scale-factor term is indistinguishable from a bias: B0 absorbs it.
    assert fit.b0_dph == pytest.approx(3.0 + k * 5.0 * 3600.0, abs=0.02)
    assert fit.c2_dph == pytest.approx(10.0, abs=0.02)


def test_drift_harmonics_still_pattern_is_degenerate():
    t = np.linspace(0.0, 10.0, 101)
    with pytest.raises(ValueError, match="orientations"):
        bench.drift_harmonics([(t, 1e-3 * t, 0 * t, np.full_like(t, 30.0))])
    with pytest.raises(ValueError):
        bench.drift_harmonics([])


def _butterworth_response(t, f_hz, fc_hz):
    """Steady part of the analog 2nd-order Butterworth's response to sin 2 pi f t (lsim)."""
    b, a = signal.butter(2, 2 * math.pi * fc_hz, analog=True)
    u = np.sin(2 * math.pi * f_hz * t)
    _, y, _ = signal.lsim((b, a), u, t)
    keep = t > 0.5 * t[-1]  # the transient has decayed (time constant ~ 1 / (pi fc))
    return t[keep], u[keep], y[keep], (b, a)


@pytest.mark.parametrize("f_hz", [2.0, 30.0, 100.0, 250.0])
def test_sine_transfer_matches_butterworth(f_hz):
    fc = 100.0
    t = np.arange(0.0, 1.0, 1e-5)
    tt, u, y, (b, a) = _butterworth_response(t, f_hz, fc)
    gain, phase = bench.sine_transfer(tt, u, y, f_hz)
    _, h = signal.freqs(b, a, [2 * math.pi * f_hz])
    assert gain == pytest.approx(abs(h[0]), rel=0.01)
    assert phase == pytest.approx(math.degrees(np.angle(h[0])), abs=0.5)
    assert phase < 0  # a lag


def test_sine_transfer_pure_delay_with_noise_and_trend():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 4.0, 1e-3)
    f, tau = 5.0, 2e-3
    u = 3.0 * np.sin(2 * math.pi * f * t)
    y = 3.0 * np.sin(2 * math.pi * f * (t - tau)) + 0.4 + 0.05 * t + rng.normal(0, 0.01, t.size)
    gain, phase = bench.sine_transfer(t, u, y, f)
    assert gain == pytest.approx(1.0, abs=1e-3)
    assert phase == pytest.approx(-360.0 * f * tau, abs=0.05)


def test_sine_transfer_degenerate_input():
    t = np.linspace(0.0, 1.0, 100)
    with pytest.raises(ValueError, match="sine_transfer"):
        bench.sine_transfer(t, np.zeros_like(t), t, 5.0)
    with pytest.raises(ValueError, match="sine_transfer"):
        bench.sine_transfer(t, np.sin(t), t, 0.0)


def test_bandwidth_and_group_delay_of_butterworth():
    fc = 100.0
    f = np.geomspace(1.0, 1000.0, 25)
    b, a = signal.butter(2, 2 * math.pi * fc, analog=True)
    _, h = signal.freqs(b, a, 2 * math.pi * f)
    shuffled = np.random.default_rng(6).permutation(f.size)  # order does not matter
    bw = bench.bandwidth_3db(f[shuffled], np.abs(h)[shuffled])
    assert bw == pytest.approx(fc, rel=0.02)
    # Low-frequency phase of the 2nd-order Butterworth is -sqrt(2) w / wc: delay sqrt(2) / wc.
    low = np.array([0.5, 1.0, 1.5])
    _, hl = signal.freqs(b, a, 2 * math.pi * low)
    delay = bench.group_delay_low(low, np.degrees(np.angle(hl)))
    assert delay == pytest.approx(math.sqrt(2) / (2 * math.pi * fc), rel=0.01)


def test_group_delay_of_pure_delay_unwraps_phase():
    f = np.array([100.0, 200.0, 300.0, 400.0])
    tau = 4e-3  # phases beyond -180 deg: wrapped into (-180, 180]
    phase = np.degrees(np.angle(np.exp(-2j * math.pi * f * tau)))
    assert bench.group_delay_low(f, phase, n=4) == pytest.approx(tau, rel=1e-9)


def test_bandwidth_and_group_delay_degenerate():
    assert bench.bandwidth_3db([1.0, 10.0, 100.0], [1.0, 0.99, 0.9]) is None
    with pytest.raises(ValueError):
        bench.bandwidth_3db([1.0], [1.0])
    with pytest.raises(ValueError):
        bench.group_delay_low([1.0, 1.0], [0.0, -1.0])


def test_allan_noise_white_rate_noise_gives_arw():
    rng = np.random.default_rng(7)
    fs, density = 100.0, 0.01  # deg/sqrt(s): ARW 0.6 deg/sqrt(h)
    rate = rng.normal(0.0, density * math.sqrt(fs), 200_000)
    tau, adev, _, _ = allantools.oadev(rate, rate=fs, data_type="freq", taus="octave")
    noise = bench.allan_noise(tau, adev)
    assert noise.angle_random_walk_dpsh == pytest.approx(0.6, rel=0.1)
    assert noise.angle_white_noise_deg is None
    assert noise.bias_instability_at_edge  # white noise has no floor within the record
    well_averaged = np.asarray(noise.tau_s) <= 200.0  # a tenth of the 2000 s record
    assert np.all(np.abs(np.asarray(noise.slopes)[well_averaged] + 0.5) <= 0.25)
    json.dumps(noise.to_dict())


def test_allan_noise_white_angle_noise_gives_slope_minus_one():
    rng = np.random.default_rng(8)
    fs, sigma = 100.0, 1e-3  # deg of white angle noise
    angle = rng.normal(0.0, sigma, 200_000)
    tau, adev, _, _ = allantools.oadev(angle, rate=fs, data_type="phase", taus="octave")
    noise = bench.allan_noise(tau, adev)
    assert noise.angle_white_noise_deg == pytest.approx(sigma, rel=0.1)
    assert noise.angle_random_walk_dpsh is None
    np.testing.assert_allclose(noise.slopes, -1.0, atol=0.1)


def test_allan_noise_floor_of_arw_plus_rate_random_walk():
    n, k = 0.01, 1e-5  # deg/sqrt(s), deg/s^1.5
    tau = np.geomspace(0.01, 1e5, 200)
    adev = np.sqrt(n**2 / tau + k**2 * tau / 3)
    noise = bench.allan_noise(tau, adev)
    assert noise.angle_random_walk_dpsh == pytest.approx(n * 60, rel=0.1)
    assert noise.rate_random_walk_dphsh == pytest.approx(k * 3600 * 60, rel=0.1)
    assert not noise.bias_instability_at_edge
    # adev^2 = N^2 / tau + K^2 tau / 3 is least at tau = sqrt(3) N / K, where adev^2 = 2 N K / sqrt(3).
    assert noise.bias_instability_tau_s == pytest.approx(math.sqrt(3) * n / k, rel=0.05)
    floor = math.sqrt(2 * n * k / math.sqrt(3))
    assert noise.bias_instability_dph == pytest.approx(floor / 0.6643 * 3600, rel=1e-3)


def test_allan_noise_degenerate():
    with pytest.raises(ValueError, match="allan_noise"):
        bench.allan_noise([1.0, 2.0, 4.0], [0.1, np.nan, 0.0])


def test_settling_time_of_exponential_decay():
    rng = np.random.default_rng(9)
    t = np.arange(0.0, 10.0, 1e-4)
    value = -0.5 * np.exp(-t / 0.3) + rng.uniform(-2e-4, 2e-4, t.size)
    # |value| stays within 1e-3 once the decay is below 1e-3 -/+ the noise's 2e-4 bound.
    early, late = 0.3 * math.log(0.5 / 8e-4), 0.3 * math.log(0.5 / 1.2e-3)
    assert late <= bench.settling_time(t, value, 1e-3) <= early


def test_settling_time_edges():
    t = np.arange(6.0)
    assert bench.settling_time(t, [5, 0, 0, 5, 0, 0], 1.0) == 4.0  # the last excursion counts
    assert bench.settling_time(t, [0, 0, 0, 0, 0, 0], 1.0) == 0.0
    assert bench.settling_time(t, [0, 0, 0, 0, 0, 5], 1.0) is None
    assert bench.settling_time(t, [0, 0, np.nan, 0, 0, 0], 1.0) == 3.0  # not finite is outside
    with pytest.raises(ValueError, match="settling_time"):
        bench.settling_time([], [], 1.0)


def test_settling_time_all_is_the_latest():
    t = np.arange(0.0, 5.0, 1e-4)
    values = np.stack([np.exp(-t / 0.2), -np.exp(-t / 0.5)])
    assert bench.settling_time_all(t, values, 0.01) == pytest.approx(0.5 * math.log(100), abs=2e-4)
    per_param = bench.settling_time_all(t, values, [0.001, 0.1])
    assert per_param == pytest.approx(max(0.2 * math.log(1000), 0.5 * math.log(10)), abs=2e-4)
    assert bench.settling_time_all(t, np.vstack([values, np.ones_like(t)]), 0.01) is None

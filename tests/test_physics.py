"""Independent checks of the numbers: analytic solutions, not the code's own output."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import short_scenario
from reference_readout import Unwrapper

from gyrocli.analysis.angle import CausalFilter, dc_group_delay, lowpass, orbit_angle
from gyrocli.kernel import _core
from gyrocli.kernel import layout as L
from gyrocli.kernel.inputs import kernel_inputs
from gyrocli.pipeline.simulate import run


def ideal(**extra):
    """Perfect estimates, no noise, no adaptation: the compensated gyroscope of eq. 6."""
    base = {
        "noise.sigma": 0.0,
        "observer.initial_error": 0.0,
        "observer.adapt": [],
        "observer.initial_state": "true",
        "observer.gain_law": "constant",
    }
    return short_scenario(**{**base, **extra})


@pytest.mark.parametrize("rate_dps", [100.0, -300.0])
def test_orbit_precesses_at_minus_omega(rate_dps):
    # x'' + w0^2 x = 2 Omega y' (and y) has the exact solution z = e^{-i Omega t}(...): the
    # ellipse turns at -Omega (Friedland & Hutton). beta off so the orbit is a clean ellipse.
    sc = ideal(
        **{
            "rate": {"kind": "constant", "value_dps": rate_dps},
            "observer.initial_omega_dps": rate_dps,
            "excitation.x.amplitude_n": 0.0,
            "excitation.y.amplitude_n": 0.0,
        }
    )
    res = run(sc)
    t, phi = res.time, res.traces["phi"]
    slope = np.polyfit(t, phi, 1)[0]
    assert slope == pytest.approx(-rate_dps, rel=1e-4)
    # Within each orbit eq. 11 wobbles by about Omega/w0 (the orbit runs at sqrt(w0^2 + Omega^2)).
    w0 = 2 * math.pi * sc.controller.w0_hz
    assert np.max(np.abs(phi - phi[0] + rate_dps * t)) < 1.5 * math.degrees(abs(math.radians(rate_dps)) / w0)


def test_perfect_estimates_track_exactly():
    res = run(ideal(rate={"kind": "constant", "value_dps": 0.0}))
    tr = res.traces
    assert np.max(np.abs(tr["xh"] - tr["x"])) < 1e-15
    assert np.max(np.abs(tr["vxh"] - tr["vx"])) < 1e-11


def test_zero_state_zero_input_stays_zero():
    sc = ideal()
    p, state, gamma = kernel_inputs(sc)
    state[0:8] = 0.0
    n = 500
    exo = np.zeros((2 * n * sc.simulation.substeps + 1, 3))
    trace = np.empty((n, L.NT))
    status, steps, _ = _core.simulate(p, exo, np.zeros((n, 2)), state, gamma, trace, 1)
    assert (status, steps) == (0, n)
    assert not np.any(trace[:, 0:8]) and not np.any(state[0:8]) and not np.any(state[16:52])


def test_eq11_recovers_the_inclination_of_an_ellipse():
    # eq. 7: an ellipse of axes a, b inclined by phi, at any orbital angle theta.
    w0, a, b = 2 * math.pi * 3200, 1e-6, 0.3e-6
    theta = np.linspace(0, 2 * math.pi, 50)
    for phi in (-1.2, -0.3, 0.0, 0.4, 1.5):
        c, s = math.cos(phi), math.sin(phi)
        x = a * np.cos(theta) * c - b * np.sin(theta) * s
        y = a * np.cos(theta) * s + b * np.sin(theta) * c
        vx = w0 * (-a * np.sin(theta) * c - b * np.cos(theta) * s)
        vy = w0 * (-a * np.sin(theta) * s + b * np.cos(theta) * c)
        np.testing.assert_allclose(orbit_angle(x, y, vx, vy, w0), phi, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_eq11_in_three_buffers_has_the_bits_of_the_expression_written_out(seed):
    rng = np.random.default_rng(seed)
    w0 = 2 * math.pi * 3200
    x, y = rng.normal(0.0, 1e-6, (2, 4000))
    vx, vy = rng.normal(0.0, w0 * 1e-6, (2, 4000))
    w2 = w0 * w0
    ref = 0.5 * np.arctan2(2.0 * (w2 * x * y + vx * vy), w2 * (x * x - y * y) + (vx * vx - vy * vy))
    np.testing.assert_array_equal(orbit_angle(x, y, vx, vy, w0), ref)
    # One state (the start-up fit's), a scalar in and out.
    one = orbit_angle(x[7], y[7], vx[7], vy[7], w0)
    assert np.ndim(one) == 0 and one == ref[7]


@pytest.mark.parametrize("order", [2, 5, 8])
def test_butterworth_dc_gain_and_group_delay(order):
    fs, fc = 200e3, 200.0
    sos = lowpass(order, fc, fs)
    y = CausalFilter(sos)(np.ones(20000))
    assert y[-1] == pytest.approx(1.0, abs=1e-9)
    # Analog Butterworth: tau(0) = 1 / (wc sin(pi / 2n)); the bilinear map barely moves it.
    analytic = 1.0 / (2 * math.pi * fc * math.sin(math.pi / (2 * order)))
    assert dc_group_delay(sos, fs) == pytest.approx(analytic, rel=1e-3)


def test_unwrap_across_chunks_equals_one_pass():
    rng = np.random.default_rng(0)
    phi = np.cumsum(rng.normal(0, 0.4, 5000))
    wrapped = 0.5 * np.arctan2(np.sin(2 * phi), np.cos(2 * phi))
    one = Unwrapper()(wrapped)
    u = Unwrapper()
    parts = np.concatenate([u(c) for c in np.array_split(wrapped, 7)])
    np.testing.assert_array_equal(one, parts)
    np.testing.assert_allclose(one - one[0], phi - phi[0], atol=1e-9)


def test_chunked_run_equals_one_run():
    whole = run(short_scenario(**{"simulation.chunk_steps": 100_000}))
    parts = run(short_scenario(**{"simulation.chunk_steps": 1234}))
    for name, value in whole.traces.items():
        # Running integrals and the window-mean offset are summed chunk by chunk: round-off.
        if name in ("angle_measured", "angle_true", "angle_rate_integrated"):
            np.testing.assert_allclose(value, parts.traces[name], rtol=0, atol=1e-12)
        else:
            np.testing.assert_array_equal(value, parts.traces[name], err_msg=name)
    np.testing.assert_array_equal(whole.final_state, parts.final_state)
    np.testing.assert_array_equal(whole.final_gamma, parts.final_gamma)
    for key in ("angle_error_std_deg", "omega_error_std_dps", "angle_error_max_deg"):
        assert whole.metrics[key] == pytest.approx(parts.metrics[key], rel=1e-9)


def test_same_seed_same_bits_other_seed_differs():
    a, b = run(short_scenario(seed=3)), run(short_scenario(seed=3))
    c = run(short_scenario(seed=4))
    np.testing.assert_array_equal(a.traces["zx"], b.traces["zx"])
    np.testing.assert_array_equal(a.final_state, b.final_state)
    assert not np.array_equal(a.traces["zx"], c.traces["zx"])


def test_noise_has_the_requested_sigma():
    res = run(short_scenario(**{"noise.sigma": 3e-5}))
    noise = res.traces["zx"] - res.traces["vx"]
    assert np.std(noise) == pytest.approx(3e-5, rel=0.02)


def test_divergence_is_reported_with_its_step():
    res = run(short_scenario(**{"simulation.runaway_m": 5e-7}))
    assert res.status == "diverged"
    assert 0 < res.steps < 10_000
    assert res.metrics["diverged_at_s"] == pytest.approx(res.steps / 200e3)
    assert res.time.size == res.steps


def test_divergence_before_the_filter_lag_has_passed():
    # Diverging within the first lag (515 samples) must still give a result, not a crash.
    res = run(short_scenario(**{"simulation.runaway_m": 1.0000001e-6}))
    assert res.status == "diverged" and res.steps < 515
    assert res.metrics["angle_error_std_deg"] is None


@pytest.mark.parametrize(
    ("c", "split"), [(2.0, 0.0), (0.0, 2.0e4), (2.0, 2.0e4)], ids=["cross-damping", "stiffness-split", "both"]
)
def test_residual_imperfections_turn_the_orbit_as_the_averaged_equations_say(c, split):
    # docs/observability.md rests on this first-order (averaging) result: in the closed loop
    # x'' + w0^2 x = -dK x - dD x', an orbit x = a cos, y = b sin turns (eq. 11) at
    #   D = -(c/2)(a^2 + b^2)/(a^2 - b^2) + (k2 - k1) a b / (2 w0 (a^2 - b^2))
    # for a cross damping c (dD = [[0, c], [c, 0]]) and a stiffness split k2 - k1
    # (dK = diag(k1, k2)): exactly as a rate -D would. Checked on scipy's integrator.
    from scipy.integrate import solve_ivp

    w0, a, b, t_end = 2 * math.pi * 3200.0, 1.0, 0.4, 0.02
    k1, k2 = -split / 2, split / 2
    stiff = np.array([[w0**2 + k1, 0.0], [0.0, w0**2 + k2]])
    damp = np.array([[0.0, c], [c, 0.0]])

    def f(_t, s):
        return np.r_[s[2:], -stiff @ s[:2] - damp @ s[2:]]

    t = np.linspace(0.0, t_end, 2001)
    sol = solve_ivp(f, (0.0, t_end), [a, 0.0, 0.0, b * w0], method="DOP853", t_eval=t, rtol=1e-10, atol=1e-12)
    x, y, vx, vy = sol.y
    num, den = 2 * (w0**2 * x * y + vx * vy), w0**2 * (x * x - y * y) + vx**2 - vy**2
    theta = 0.5 * np.unwrap(np.arctan2(num, den))
    slope = np.polyfit(t, theta, 1)[0]
    expected = -(c / 2) * (a * a + b * b) / (a * a - b * b) + (k2 - k1) * a * b / (2 * w0 * (a * a - b * b))
    assert slope == pytest.approx(expected, rel=0.02)  # measured within 0.1 %


@pytest.mark.parametrize("force", ["cross-damping", "stiffness", "coriolis"])
def test_turn_rate_integrates_to_the_change_of_the_eq11_angle(force):
    # metrics.attribution integrates each force's turn_rate; the sum must be the orbit's
    # actual turn. Reference: scipy's integrator with the force, and eq. 11 on its solution.
    from scipy.integrate import simpson, solve_ivp

    from gyrocli.analysis.attribution import turn_rate

    w0, omega = 2 * math.pi * 3200.0, 3.0

    def accel(s):
        x, y, vx, vy = s
        if force == "cross-damping":
            return -20.0 * vy, -20.0 * vx
        if force == "stiffness":
            return -3.0e6 * y, -3.0e6 * x - 5.0e6 * y
        return 2 * omega * vy, -2 * omega * vx

    def f(_t, s):
        ax, ay = accel(s)
        return np.r_[s[2:], -(w0**2) * s[0] + ax, -(w0**2) * s[1] + ay]

    t = np.linspace(0.0, 0.01, 40001)
    sol = solve_ivp(
        f, (0.0, t[-1]), [1.0, 0.1, 0.0, 0.3 * w0], method="DOP853", t_eval=t, rtol=1e-11, atol=1e-13
    )
    x, y, vx, vy = sol.y
    theta = 0.5 * np.unwrap(
        np.arctan2(2 * (w0**2 * x * y + vx * vy), w0**2 * (x * x - y * y) + vx**2 - vy**2)
    )
    turned = simpson(turn_rate(x, y, vx, vy, *accel(sol.y), w0), x=t)
    assert abs(theta[-1] - theta[0]) > 1e-3  # the force does turn the orbit
    assert turned == pytest.approx(theta[-1] - theta[0], rel=1e-5)
    if force == "coriolis":  # and a rate turns it at -Omega, on average
        assert turned / t[-1] == pytest.approx(-omega, rel=0.02)

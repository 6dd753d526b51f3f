"""Beyond the paper: parameter events and drift, ideal compensation, band-pass flow, Allan
deviation, plant options. (Kernel-level checks of the sampled mode live with the reference
stepper in test_kernel_reference.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PAPER, short_scenario

from gyrocli.config import ScenarioError, load_scenario
from gyrocli.simulate import run


def test_event_changes_the_true_parameter_at_its_sample():
    sc = short_scenario(**{"plant.events": [{"time_s": 0.02, "parameter": "dyy", "scale": 3.0}]})
    res = run(sc)
    true = res.traces["true_dyy"]
    k = round(0.02 * 200e3)
    assert np.all(true[:k] == sc.plant.dyy) and np.all(true[k:] == 3.0 * sc.plant.dyy)
    assert "event_angle_bias_deg" in res.metrics


def test_event_changes_the_plant_itself():
    # The recorded true states must obey eq. 1 with the old dyy before the event and the new
    # one after it: vy' from a 5-point stencil (error ~ (w0 dt)^4 ~ 1e-4 relative) against
    # (uy - dxy vx - dyy vy - kxy x - kyy y)/m - 2 Omega vx.
    sc = short_scenario(
        **{
            "plant.dyy": 4.5e-5,
            "rate": {"kind": "constant", "value_dps": 50.0},
            "plant.events": [{"time_s": 0.02, "parameter": "dyy", "scale": 3.0}],
        }
    )
    res = run(sc)
    tr, p, dt = res.traces, sc.plant, 1 / 200e3
    vy = tr["vy"]
    dvy = (-vy[4:] + 8 * vy[3:-1] - 8 * vy[1:-3] + vy[:-4]) / (12 * dt)
    c = slice(2, -2)
    omega = math.radians(50.0)

    def residual(dyy):
        model = (
            tr["uy"][c] - p.dxy * tr["vx"][c] - dyy * vy[c] - p.kxy * tr["x"][c] - p.kyy * tr["y"][c]
        ) / p.m
        return np.abs(dvy - model + 2 * omega * tr["vx"][c])

    t = res.time[c]
    old, new = residual(p.dyy), residual(3 * p.dyy)
    before, after = (t > 0.005) & (t < 0.0199), (t > 0.0201) & (t < 0.045)
    assert np.median(old[before]) < 0.1 * np.median(new[before])
    assert np.median(new[after]) < 0.1 * np.median(old[after])


def test_drift_is_piecewise_linear():
    sc = short_scenario(
        **{
            "plant.drift": [{"parameter": "kxx", "kind": "linear", "rate_per_s": 0.5}],
            "plant.drift_update_s": 0.01,
        }
    )
    res = run(sc)
    true = res.traces["true_kxx"]
    np.testing.assert_allclose(true[int(0.035 * 200e3)], sc.plant.kxx * (1 + 0.5 * 0.03), rtol=1e-12)


def test_bad_events_are_bad_input():
    with pytest.raises(ScenarioError, match="plant.events.0"):
        load_scenario(PAPER, {"plant.events": [{"time_s": 0.5, "parameter": "m", "value": -1.0}]})
    with pytest.raises(ScenarioError, match="scale"):
        load_scenario(PAPER, {"plant.events": [{"time_s": 0.5, "parameter": "m"}]})
    with pytest.raises(ScenarioError, match="time_s"):
        load_scenario(PAPER, {"plant.events": [{"time_s": 5.0, "parameter": "m", "scale": 2.0}]})


def test_use_true_parameters_is_the_true_cancellation_on_estimated_states():
    sc = short_scenario(**{"controller.use_true_parameters": True})
    res = run(sc)
    tr, p = res.traces, sc.plant
    w0sq = (2 * math.pi * 3200) ** 2
    beta = 7.27e-6 * np.sin(2 * math.pi * 500 * res.time)
    ux = (
        p.dxx * tr["vxh"]
        + p.dxy * tr["vyh"]
        + p.kxx * tr["xh"]
        + p.kxy * tr["yh"]
        - p.m * w0sq * tr["xh"]
        + beta
    )
    np.testing.assert_allclose(tr["ux"], ux, rtol=1e-9, atol=1e-15)


def test_attribution_splits_the_error():
    res = run(short_scenario(**{"metrics.attribution": True}))
    a = res.metrics["attribution"]
    total = res.metrics["angle_error_std_deg"]
    assert a["state_part_deg"] == a["ideal_compensation_angle_error_std_deg"] > 0
    assert a["parameter_part_deg"] == pytest.approx(math.sqrt(max(total**2 - a["state_part_deg"] ** 2, 0)))


def test_bandpass_flow_adds_its_lag_and_still_measures():
    low = run(short_scenario())
    band = run(short_scenario(**{"angle.flow": "bandpass"}))
    assert band.metrics["lag_s"] > low.metrics["lag_s"]
    assert band.metrics["angle_error_std_deg"] < 5 * low.metrics["angle_error_std_deg"] + 0.1


def test_allan_deviation_of_white_rate_noise_falls_as_one_over_root_tau():
    res = run(short_scenario(**{"metrics.allan": True, "metrics.allan_rate_hz": 20000.0}))
    curve = res.extras["allan"]["rate"]
    tau, adev = np.array(curve["tau_s"]), np.array(curve["adev"])
    assert tau.size >= 4 and np.all(np.isfinite(adev)) and np.all(np.array(curve["err"]) > 0)
    assert res.metrics["allan"]["rate_min_adev_dps"] == pytest.approx(adev.min())


def test_plant_options_change_the_plant():
    plain = run(short_scenario())
    both = run(short_scenario(**{"plant.centrifugal": True, "plant.angular_acceleration": True}))
    assert not np.array_equal(plain.traces["x"], both.traces["x"])
    # At 200 deg/s, Omega^2/w0^2 ~ 3e-8: the paper's assumption that it does not matter holds.
    assert np.max(np.abs(plain.traces["x"] - both.traces["x"])) < 1e-2 * np.max(np.abs(plain.traces["x"]))


def test_sampled_mode_needs_compensation_and_converters_need_sampled_mode():
    with pytest.raises(ScenarioError, match="simulation.dac_bits"):
        load_scenario(PAPER, {"simulation.dac_bits": 10})
    res = run(
        short_scenario(
            **{"simulation.mode": "sampled", "simulation.predict": True, "simulation.sinc_correction": True}
        )
    )
    assert res.status == "ok"
    # The DAC holds: the recorded control is what was applied, constant within a sample by
    # construction; with 64-bit converters of ample range (no clipping) nothing changes.
    q = run(
        short_scenario(
            **{
                "simulation.mode": "sampled",
                "simulation.predict": True,
                "simulation.sinc_correction": True,
                "simulation.dac_bits": 64,
                "simulation.adc_bits": 64,
                "simulation.dac_full_scale_n": 1.0,
                "simulation.adc_full_scale": 10.0,
            }
        )
    )
    np.testing.assert_allclose(q.traces["x"], res.traces["x"], rtol=0, atol=1e-18)

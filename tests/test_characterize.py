"""The virtual test bench against physics: the datasheet's figures of gyroscopes whose answers
are known without the code.

- the paper's method holding the true parameters, no noise, no mismatch: scale factor 1 (the
  pattern of a point-mass gyroscope turns by exactly the table angle) and no angle-dependent
  drift;
- whole-angle control of a plant whose only imperfection is a damping anisotropy, its
  compensation off: the averaged equations give the drift 1/2 (1/tau_x - 1/tau_y) sin 2 theta,
  tau = 2 m / d the amplitude decay times;
- the angle chain alone: the transfer function equals the configured Butterworth's (scipy's
  design, evaluated at each frequency).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from gyrocli.bench.characterize import characterize
from gyrocli.bench.datasheet import document
from gyrocli.bench.plan import Plan, load_plan

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
OFF = {"enabled": False}
ALL_OFF = {name: OFF for name in ("scale_factor", "drift", "rate_limit", "transfer", "noise", "turn_on")}
# The paper's method with the truth in the controller and observer, the rate the one thing
# it estimates, no noise; two RK4 substeps per sample (see the scale-factor tests).
PERFECT = {
    "controller.use_true_parameters": True,
    "observer.initial_error": 0.0,
    "observer.adapt": ["omega"],
    "noise.sigma": 0.0,
    "simulation.substeps": 2,
}
W0 = 2 * math.pi * 3200.0  # rad/s, the designated frequency
SAMPLE_RATE = 200e3


def plan(**series) -> Plan:
    return Plan.model_validate({"name": "test", **ALL_OFF, **series})


def test_full_plan_file_spells_out_the_defaults():
    assert load_plan(CONFIGS / "plan_ieee1431.yaml") == Plan()


def test_quick_plan_runs_every_series():
    quick = load_plan(CONFIGS / "plan_quick.yaml")
    assert all(getattr(quick, name).enabled for name in ALL_OFF)


@pytest.fixture(scope="module")
def perfect(tmp_path_factory):
    p = plan(
        settle_s=0.5,
        scale_factor={"rates_dps": [300.0, 1000.0], "turns": 1.0},
        drift={"rates_dps": [300.0], "turns": 1.0},
    )
    out = tmp_path_factory.mktemp("perfect")
    return characterize(CONFIGS / "paper.yaml", p, out, PERFECT, workers=2)


def rk4_scale_factor_error(substeps: int) -> float:
    """RK4's error in the precession of an isotropic oscillator: its two circular modes at
    w +- Omega are each slowed by (lambda h)^4 / 120 of their phase, so the pattern turns at
    Omega (1 - (w h)^4 / 24), h the step."""
    h = 1.0 / (SAMPLE_RATE * substeps)
    return -((W0 * h) ** 4) / 24


def test_scale_factor_is_one_with_the_true_parameters(perfect):
    sf = perfect.results["scale_factor"]
    assert not perfect.diverged and not perfect.errors
    assert abs(sf["scale_factor"] - 1.0) < 1e-6
    assert max(abs(e) for e in sf["errors_ppm"]) < 1.0  # every run, not only the fit
    assert sf["scale_factor"] - 1.0 == pytest.approx(rk4_scale_factor_error(2), rel=0.05)


def test_scale_factor_error_of_one_substep_is_rk4s(tmp_path):
    p = plan(settle_s=0.5, scale_factor={"rates_dps": [1000.0], "turns": 1.0})
    ch = characterize(CONFIGS / "paper.yaml", p, tmp_path, {**PERFECT, "simulation.substeps": 1}, workers=2)
    predicted = rk4_scale_factor_error(1)  # -4.26 ppm at 200 kHz
    for err in ch.results["scale_factor"]["errors_ppm"]:
        assert err * 1e-6 == pytest.approx(predicted, rel=0.02)


def test_no_angle_dependent_drift_with_the_true_parameters(perfect):
    d = perfect.results["drift"]
    # Integration error only: against the ~5e4 deg/h a 5 % damping anisotropy gives (below).
    assert abs(d["b0_dph"]) < 1.0
    assert d["a2_dph"] < 1.0 and d["a4_dph"] < 1.0


def test_damping_anisotropy_gives_the_averaged_2theta_drift(tmp_path):
    m, d = 1.8e-7, 3.6e-6
    dyy = 1.05 * d
    overrides = {
        "plant.kyy": 63.96,
        "plant.kxy": 0.0,
        "plant.dxy": 0.0,
        "plant.dyy": dyy,
        "noise.sigma": 0.0,
        "noise.position_sigma": 0.0,
        "controller.whole_angle.damping_compensation": "none",
        "controller.whole_angle.stiffness_trim": "none",
    }
    p = plan(drift={"rates_dps": [300.0], "turns": 1.0})
    ch = characterize(CONFIGS / "whole_angle.yaml", p, tmp_path, overrides, workers=2)
    fit = ch.results["drift"]
    tau_x, tau_y = 2 * m / d, 2 * m / dyy
    expected = 0.5 * abs(1 / tau_x - 1 / tau_y)  # rad/s
    assert fit["a2_dph"] == pytest.approx(math.degrees(expected) * 3600, rel=0.05)
    # The damping axes are x and y: the 2 theta term is sin 2 theta, its phase +-45 deg.
    assert abs(abs(((fit["th2_deg"] + 90) % 180) - 90) - 45) < 3
    assert fit["a4_dph"] < 0.05 * fit["a2_dph"]


@pytest.fixture(scope="module")
def butterworth():
    sos = signal.butter(5, 200.0, fs=SAMPLE_RATE, output="sos")
    _, h = signal.sosfreqz(sos, worN=np.array(FREQS), fs=SAMPLE_RATE)
    # Butterworth: -3 dB at the cutoff (the digital design's, within 0.2 % here).
    _, h_c = signal.sosfreqz(sos, worN=np.array([200.0]), fs=SAMPLE_RATE)
    assert abs(h_c[0]) == pytest.approx(1 / math.sqrt(2), rel=2e-3)
    # Its delay through the three lowest frequencies, as the datasheet measures it.
    delay = -np.polyfit(2 * np.pi * np.array(FREQS[:3]), np.unwrap(np.angle(h[:3])), 1)[0]
    return np.abs(h), delay


FREQS = [20.0, 50.0, 100.0, 150.0, 180.0, 190.0, 200.0, 210.0, 220.0, 250.0]
TRANSFER = {"frequencies_hz": FREQS, "cycles": 10.0, "min_window_s": 0.1}


def test_transfer_function_of_the_angle_chain_is_the_butterworth(tmp_path, butterworth):
    """Whole-angle control reads position and velocity: noise-free, its readings are the true
    states, so between the pattern and the output there is only eq. 11 and the filter."""
    quiet = {"noise.sigma": 0.0, "noise.position_sigma": 0.0}
    ch = characterize(
        CONFIGS / "whole_angle.yaml", plan(settle_s=0.5, transfer=TRANSFER), tmp_path, quiet, workers=2
    )
    t = ch.results["transfer"]
    gain, delay = butterworth
    np.testing.assert_allclose([pt["gain"] for pt in t["points"]], gain, rtol=0.01)
    assert t["bandwidth_hz"] == pytest.approx(200.0, rel=0.02)
    assert t["group_delay_s"] == pytest.approx(delay, rel=0.01)


def test_transfer_function_of_the_paper_method_adds_the_observers_lag(tmp_path, butterworth):
    """The paper's method reads the angle from its observer's estimates: the same gain, and a
    delay longer than the filter's by about the observer's time constants 1/l31, 1/l42."""
    p = plan(settle_s=0.5, transfer=TRANSFER)
    ch = characterize(CONFIGS / "paper.yaml", p, tmp_path, {**PERFECT, "simulation.substeps": 1}, workers=2)
    t = ch.results["transfer"]
    gain, delay = butterworth
    np.testing.assert_allclose([pt["gain"] for pt in t["points"]], gain, rtol=0.01)
    assert t["bandwidth_hz"] == pytest.approx(200.0, rel=0.02)
    assert delay < t["group_delay_s"] < delay + 1 / 5.0e3


def test_datasheet_rows_follow_the_ieee_order(perfect):
    doc = document(perfect)
    sections = [r["section"] for r in doc["rows"]]
    order = ["Input rate limits", "Scale factor", "Drift rate", "Random drift", "Dynamics", "Turn-on"]
    seen = [s for i, s in enumerate(sections) if s not in sections[:i]]
    assert seen == [s for s in order if s in seen]
    assert doc["metrics"]["scale_factor"] == perfect.results["scale_factor"]["scale_factor"]
    json.dumps(doc)  # plain JSON, no numpy scalars


# --------------------------------------------------------------------------------------
# The command: files, compare, bad input
# --------------------------------------------------------------------------------------

TINY = {
    "name": "tiny",
    "settle_s": 0.02,
    "scale_factor": {"rates_dps": [3000.0, 10000.0], "min_window_s": 0.05, "decimate": 20},
    "drift": {"rates_dps": [3000.0], "decimate": 20},
    "rate_limit": {"low_dps": 100.0, "high_dps": 1.0e5, "rounds": 2, "probes": 1, "window_s": 0.02},
    "transfer": {"frequencies_hz": [50.0, 200.0], "cycles": 3.0, "min_window_s": 0.02},
    "noise": {"duration_s": 0.3},
    "turn_on": {"decimate": 20},
}


@pytest.fixture(scope="module")
def tiny_plan(tmp_path_factory) -> Path:
    import yaml

    path = tmp_path_factory.mktemp("plan") / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


def characterize_tiny(plan_file: Path, out: Path, *extra):
    """``gyro characterize`` of the paper's scenario with the tiny plan."""
    return gyro("characterize", CONFIGS / "paper.yaml", "--plan", plan_file, "-o", out, *extra)


def gyro(*args: str):
    from typer.testing import CliRunner

    from gyrocli.cli.main import app

    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def tiny_sheet(tiny_plan, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sheet") / "paper"
    res = characterize_tiny(tiny_plan, out, "-j", "2")
    assert res.exit_code == 0, res.output
    return out


def test_characterize_writes_the_three_datasheet_files(tiny_sheet):
    doc = json.loads((tiny_sheet / "datasheet.json").read_text())
    assert doc["kind"] == "gyrocli-datasheet"
    assert {r["section"] for r in doc["rows"]} >= {"Input rate limits", "Scale factor", "Dynamics", "Turn-on"}
    md = (tiny_sheet / "datasheet.md").read_text()
    assert "| Scale factor error |" in md
    page = (tiny_sheet / "datasheet.html").read_text()
    assert page.count("data:image/png;base64,") == 4  # self-contained: the four figures inline
    assert sorted(p.name for p in (tiny_sheet / "figures").iterdir()) == sorted(
        f"{n}.png" for n in ("ds_scale_factor", "ds_drift", "ds_bode", "ds_allan")
    )
    assert (tiny_sheet / "series" / "complete.json").is_file()  # the runs are a finished sweep
    assert doc["provenance"]["gyrocli_version"]


def test_resume_reuses_every_run(tiny_sheet, tiny_plan):
    before = json.loads((tiny_sheet / "datasheet.json").read_text())
    runs = sorted(tiny_sheet.glob("**/runs/*.h5"))
    stamps = [p.stat().st_mtime_ns for p in runs]
    res = characterize_tiny(tiny_plan, tiny_sheet, "--resume", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["metrics"] == before["metrics"]
    assert [p.stat().st_mtime_ns for p in runs] == stamps  # not one run redone


def test_compare_reads_two_datasheets(tiny_sheet, tiny_plan, tmp_path):
    same = gyro("compare", tiny_sheet, tiny_sheet / "datasheet.json")
    assert same.exit_code == 0, same.output
    other = tmp_path / "noisy"
    res = characterize_tiny(tiny_plan, other, "-s", "noise.sigma=4e-5")
    assert res.exit_code == 0, res.output
    diff = gyro("compare", tiny_sheet, other, "--json")
    assert diff.exit_code == 1
    failed = {row["metric"] for row in json.loads(diff.stdout)["rows"] if not row["ok"]}
    assert "angle_random_walk_dpsh" in failed or "bias_zero_rate_dph" in failed


@pytest.mark.parametrize(
    "plan_text, expected",
    [
        ("scale_factor: {rates_dps: [10, 0]}\n", "scale_factor.rates_dps"),
        ("drift: {turns: -1}\n", "drift.turns"),
        ("rate_limit: {low_dps: 100, high_dps: 10}\n", "rate_limit"),
        ("noise: {duraton_s: 3}\n", "duraton_s"),
    ],
)
def test_bad_plan_is_one_line_and_writes_nothing(tmp_path, plan_text, expected):
    plan_file = tmp_path / "bad.yaml"
    plan_file.write_text(plan_text)
    out = tmp_path / "out"
    res = characterize_tiny(plan_file, out)
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and str(plan_file) in lines[0] and expected in lines[0], res.output
    assert not out.exists()


def test_bad_scenario_override_writes_nothing(tmp_path, tiny_plan):
    out = tmp_path / "out"
    res = characterize_tiny(tiny_plan, out, "-s", "plant.m=-1")
    assert res.exit_code == 2 and "plant.m" in res.output and len(res.output.strip().splitlines()) == 1
    assert not out.exists()


def test_unreachable_scheduler_leaves_no_folder(tmp_path, tiny_plan):
    out = tmp_path / "out"
    res = characterize_tiny(tiny_plan, out, "--scheduler", "tcp://127.0.0.1:1")
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert not out.exists()


def test_bisection_brackets_a_known_limit():
    from gyrocli.bench import rate_limit as RL
    from gyrocli.bench.plan import RateLimitTest

    test = RateLimitTest(low_dps=10.0, high_dps=1.0e5, rounds=6, probes=2)
    limit = 1234.0
    b = RL.Bracket({})
    for k in range(test.rounds):
        for r in b.candidates(test, k == 0):
            b.results[r] = r <= limit
    assert b.held <= limit < b.lost
    assert b.lost / b.held < 1.01  # a half-decade scan, then five rounds of two probes: 0.5 %


def test_a_band_of_lost_rates_is_caught_by_the_scan():
    from gyrocli.bench import rate_limit as RL
    from gyrocli.bench.plan import RateLimitTest

    test = RateLimitTest(low_dps=10.0, high_dps=1.0e5, rounds=4, probes=2)
    b = RL.Bracket({})
    for k in range(test.rounds):
        for r in b.candidates(test, k == 0):
            b.results[r] = not 1234.0 < r < 5000.0  # held again above the band
    assert b.held <= 1234.0 < b.lost
    summary = RL.summary({"+": b, "-": b}, [], test)
    assert summary["limit_dps"] == b.held and summary["per_sign"]["+"]["held_above_loss_dps"]
    above = RL.Bracket({r: True for r in (10.0, 1.0e5)})
    assert above.lost is None and above.candidates(test, False) == []


def test_a_dask_scheduler_gives_the_same_datasheet(tiny_sheet, tiny_plan, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        out = tmp_path / "dask"
        res = characterize_tiny(tiny_plan, out, "--scheduler", cluster.scheduler_address)
    assert res.exit_code == 0, res.output
    dask = json.loads((out / "datasheet.json").read_text())
    local = json.loads((tiny_sheet / "datasheet.json").read_text())
    assert dask["metrics"] == local["metrics"]  # bit for bit: each run's noise is its own seed's
    assert dask["executor"] == f"dask:{cluster.scheduler_address}" and dask["runs"] == local["runs"]


def test_drift_causes_come_from_the_exact_split(tmp_path):
    """The paper's method splits its angle error exactly by cause; with the true parameters in
    the controller the parameter term is zero, so it carries no drift, while other terms do;
    the causes are listed largest 2 theta term first."""
    p = plan(settle_s=0.05, drift={"rates_dps": [3000.0], "turns": 2.0, "decimate": 20})
    ch = characterize(
        CONFIGS / "paper.yaml", p, tmp_path, {"controller.use_true_parameters": True}, workers=2
    )
    causes = {c["term"]: c for c in ch.results["drift"]["causes"]}
    assert causes["parameters"]["a2_dph"] == 0.0 and causes["parameters"]["b0_dph"] == 0.0
    assert max(c["a2_dph"] for c in causes.values()) > 0.0
    a2 = [c["a2_dph"] for c in ch.results["drift"]["causes"]]
    assert a2 == sorted(a2, reverse=True)

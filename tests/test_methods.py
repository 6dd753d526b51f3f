"""The direct-angle methods (controller.kind): kernel against its NumPy twin, physics against the
averaged equations, and the run end to end (outputs, divergence, bad input)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_methods as ref

from gyrocli.kernel import _methods
from gyrocli.kernel import methods_inputs as M
from gyrocli.scenario import build_scenario

W = 2 * math.pi * 3300.0  # carrier of the test plants (rad/s)
MASS = 1.8e-7


def scenario(kind: str = "whole_angle", **controller):
    raw = {"noise": {"measurement": "both"}, "controller": {"kind": kind, **controller}}
    return build_scenario(raw, "test")


def plant(dk: float = 0.0, th_k: float = 0.0, d1: float = 20.0, d2: float = 20.0, th_d: float = 0.0) -> dict:
    """SI plant at the carrier W: stiffness split dk (1/s^2 per unit mass) along th_k, damping
    rates d1 along th_d and d2 across it (1/s)."""

    def rotated(a: float, b: float, th: float) -> np.ndarray:
        c, s = math.cos(th), math.sin(th)
        r = np.array([[c, -s], [s, c]])
        return r @ np.diag([a, b]) @ r.T

    k = rotated(W**2 + dk / 2, W**2 - dk / 2, th_k) * MASS
    d = rotated(d1, d2, th_d) * MASS
    return {
        "m": MASS,
        "kxx": k[0, 0],
        "kyy": k[1, 1],
        "kxy": k[0, 1],
        "dxx": d[0, 0],
        "dyy": d[1, 1],
        "dxy": d[0, 1],
    }


def isotropic_knowledge() -> M.Knowledge:
    return M.Knowledge(np.eye(2) * W**2, np.zeros((2, 2)))


class Settings:
    """The kernel's two records, read and written by field name: the true plant and the
    integration settings (the paper kernel's Params record) and the controller's (MethodParams)."""

    def __init__(self, sc, true_plant, known, loops_on: bool = True) -> None:
        self.plant = M.plant_record(sc, true_plant)
        self.params = M.method_params(sc, known, loops_on)

    def _record(self, name: str):
        return self.params[0] if name in self.params.dtype.names else self.plant

    def __getitem__(self, name: str):
        return self._record(name)[name]

    def __setitem__(self, name: str, value) -> None:
        self._record(name)[name] = value

    def as_dict(self) -> dict:
        """For the NumPy twin."""
        return ref.settings(self.plant, self.params[0])


def record(sc, true_plant, known, **fields) -> Settings:
    p = Settings(sc, true_plant, known)
    for name, value in fields.items():
        p[name] = value
    return p


def line(angle: float, amplitude: float = 1e-6, minor: float = 0.0) -> np.ndarray:
    """A state at the vertex of an ellipse at the carrier W, major axis along angle."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([amplitude * c, amplitude * s, -minor * W * s, minor * W * c, 0, 0, 0, 0, 0, 0])


def run_kernel(p, state, n, omega=0.0, noise=None):
    exo = np.zeros((2 * n * int(p["sub"]) + 1, 3))
    exo[:, 0] = omega
    noise = np.zeros((n, 4)) if noise is None else noise
    trace = np.empty((n, M.NT))
    status, done, _ = _methods.simulate(p.plant, p.params, exo, noise, state, trace)
    assert status == M.STATUS_OK and done == n
    return trace


def pattern_angle(trace, w=W) -> np.ndarray:
    x, y, vx, vy = trace[:, 0], trace[:, 1], trace[:, 2], trace[:, 3]
    r = x * x - y * y + (vx * vx - vy * vy) / w**2
    s = 2 * x * y + 2 * vx * vy / w**2
    return np.unwrap(0.5 * np.arctan2(s, r), period=np.pi)


@pytest.mark.parametrize("kind", ["whole_angle", "energy_mode_tuning"])
def test_kernel_matches_numpy_twin(kind):
    """Paper's plant, calibrated-like knowledge a little off, noise on, a rate: 3000 steps to round-off."""
    sc = scenario(kind)
    true = sc.plant.base()
    exact = M.Knowledge.of_plant(true)
    known = M.Knowledge(exact.stiffness * (1 + 1e-4), exact.damping * np.array([[1.02, 0.9], [0.9, 0.97]]))
    p = Settings(sc, true, known)
    state = M.initial_state(sc)
    M.start_trim(state, known)
    n = 3000
    rng = np.random.default_rng(3)
    noise = rng.standard_normal((n, 4)) * np.array([1e-9, 1e-9, 2e-5, 2e-5])
    exo = np.zeros((2 * n + 1, 3))
    exo[:, 0] = np.radians(200.0) * np.sin(2 * np.pi * 10 * np.arange(2 * n + 1) * 2.5e-6 + 0.3)
    trace = np.empty((n, M.NT))
    kstate = state.copy()
    status, done, _ = _methods.simulate(p.plant, p.params, exo, noise, kstate, trace)
    assert status == M.STATUS_OK and done == n
    twin_trace, twin_state = ref.simulate(p.as_dict(), exo, noise, state)
    np.testing.assert_allclose(
        kstate[:4], twin_state[:4], rtol=0, atol=1e-12 * np.abs(twin_state[:4]).max() * 1e3
    )
    scale = np.abs(twin_trace).max(axis=0) + 1e-300
    assert np.max(np.abs(trace - twin_trace) / scale) < 1e-9


def test_method_kernel_shares_the_contracts_plant_fields():
    """methods.h repeats nothing of contract.h: the true plant and the integration settings are
    read from a Params record (filled as the paper's run fills it), the controller's record holds
    only the methods' own fields, and the true proof mass leads the state and the trace row."""
    from gyrocli.kernel import layout as L
    from gyrocli.kernel.inputs import kernel_inputs

    assert not set(_methods.PARAMS_DTYPE.names) & set(L.PARAMS_DTYPE.names)
    sc = scenario()
    paper = kernel_inputs(sc)[0]
    mine = M.plant_record(sc, sc.plant.base())
    for name in (
        "m",
        "kxx",
        "kyy",
        "kxy",
        "dxx",
        "dyy",
        "dxy",
        "centrifugal",
        "angacc",
        "dt",
        "sub",
        "runaway",
    ):
        assert mine[name] == paper[name]
    assert M.TRACE_COLUMNS[:4] == L.TRACE_COLUMNS[:4] == ("x", "y", "vx", "vy")
    assert M.S_PLANT == L.S_PLANT


def test_calibration_phase_matches_twin():
    """Open loop (loops_on = 0): the excitation is the only force, in kernel and twin alike."""
    sc = scenario()
    true = sc.plant.base()
    p = Settings(sc, true, M.Knowledge.of_plant(true), loops_on=False)
    n = 1000
    exo = np.zeros((2 * n + 1, 3))
    exo[:, 1] = 7.27e-6 * np.sin(2 * np.pi * 500 * np.arange(2 * n + 1) * 2.5e-6)
    exo[:, 2] = exo[:, 1]
    state = M.initial_state(sc)
    trace = np.empty((n, M.NT))
    kstate = state.copy()
    _methods.simulate(p.plant, p.params, exo, np.zeros((n, 4)), kstate, trace)
    twin_trace, twin_state = ref.simulate(p.as_dict(), exo, np.zeros((n, 4)), state)
    np.testing.assert_allclose(trace, twin_trace, rtol=1e-10, atol=1e-22)


def pattern_rate(theta: np.ndarray, dt: float, w: float = W) -> float:
    """The pattern's mean rate: a least-squares line through the angle with the carrier's 2w and
    4w ripple fitted beside it (a plain line fit picks up the ripple over a window that is not a
    whole number of its periods: +1.7e-7 of the gain at 100 deg/s over 0.2 s)."""
    t = np.arange(theta.size) * dt
    columns = [np.ones_like(t), t]
    for harmonic in (2, 4):
        columns += [np.cos(harmonic * w * t), np.sin(harmonic * w * t)]
    return float(np.linalg.lstsq(np.stack(columns, 1), theta, rcond=None)[0][1])


def perfect_plant(kind: str, sub: int = 2, **fields):
    """Isotropic plant (damping 20 1/s), no noise, the method knowing it: the kernel's settings."""
    d = 20.0
    known = M.Knowledge(np.eye(2) * W**2, np.eye(2) * d)
    return record(scenario(kind), plant(d1=d, d2=d), known, sub=sub, **fields)


def derived_gain_error(p) -> float:
    """gain - 1 the averaged equations give for a perfect plant: RK4's own and the quadrature
    loop's reading of the case-frame Q ripple (reference_methods.ripple_gain_error)."""
    r = p
    d = float(r["dxx"] / r["m"])
    if r["weighted"]:  # E2 settles at E0 (1 - d / g_E); the weighted energy cancels the damping
        eps, d_net = 1.0 - d / float(r["ke"]), 0.0
    else:  # E2 at E0; the amplitude force along the antinode gives back half of -d Q
        eps, d_net = 1.0, d / 2.0
    h = float(r["dt"]) / int(r["sub"])
    return ref.rk4_gain_error(W, h) + ref.ripple_gain_error(float(r["kq"]), float(r["kqi"]), W, eps, d_net)


def test_free_isotropic_resonator_turns_at_minus_omega_to_1e_6():
    """Loops off, no damping: the pattern turns at -Omega, off only by RK4's own -(w h)^4 / 24."""
    sc = scenario()
    omega = math.radians(300.0)
    for sub in (1, 2):
        p = record(sc, plant(d1=0.0, d2=0.0), isotropic_knowledge(), sub=sub, loops_on=0)
        p["w"] = W
        dt = float(p["dt"])
        gain = pattern_rate(pattern_angle(run_kernel(p, line(0.3), 40_000, omega)), dt) / -omega
        assert abs(gain - 1.0 - ref.rk4_gain_error(W, dt / sub)) < 5e-8
        if sub == 2:
            assert abs(gain - 1.0) < 1e-6


@pytest.mark.parametrize("rate_dps", [100.0, 1000.0])
@pytest.mark.parametrize("kind", ["whole_angle", "energy_mode_tuning"])
def test_perfect_plant_loops_reach_their_set_points(kind, rate_dps):
    """Isotropic plant, no noise, an initial ellipse the quadrature loop must close: E2 at its set
    point (the weighted energy control's E2 = E0 (1 - d / g_E)) and Q at 0 on average."""
    p = perfect_plant(kind)
    omega = math.radians(rate_dps)
    state = line(0.3, minor=0.2e-6)
    run_kernel(p, state, 40_000, omega)  # 0.2 s to settle
    trace = run_kernel(p, state, 40_000, omega)
    e0 = float(p["e0"])
    set_point = e0 * (1 - 20.0 / float(p["ke"])) if kind == "energy_mode_tuning" else e0
    assert abs(trace[-1, 8] / set_point - 1.0) < (5e-5 if kind == "energy_mode_tuning" else 1e-5)
    # The case-frame Q of a line turning at -Omega ripples at twice the carrier by Omega / w about
    # a mean the integral holds at 0 (the mode tuning's kicked estimates, below, leave ~Omega / w).
    assert abs(trace[-4000:, 9].mean()) / e0 < (1e-6 if kind == "whole_angle" else 2.0 * omega / W)
    assert abs(trace[-4000:, 9]).max() / e0 < (2.0 if kind == "whole_angle" else 4.0) * omega / W
    if kind == "energy_mode_tuning":
        # The initial ellipse kicks the mode tuning's estimates by ~1e3-1e4 1/s^2; the quadrature
        # integral absorbs the mismatch signal they adapt on, so they decay only at about
        # gamma Omega / (2 w kqi) (0.4 1/s at 1000 deg/s) and pull the pattern meanwhile.
        gain = pattern_rate(pattern_angle(trace), float(p["dt"])) / -omega
        assert abs(gain - 1.0) < 2e-5


GAIN_CASES = {
    "whole_angle": ("whole_angle", {}),
    "whole_angle-kq400-kqi1e5": ("whole_angle", {"kq": 400.0, "kqi": 1e5}),
    "whole_angle-kq100-no-integral": ("whole_angle", {"kq": 100.0, "kqi": 0.0}),
    "whole_angle-kq1000-kqi2e5": ("whole_angle", {"kq": 1000.0, "kqi": 2e5}),
    "energy_mode_tuning-no-adaptation": ("energy_mode_tuning", {"gamma": 0.0}),
    "energy_mode_tuning-no-adaptation-kq400": ("energy_mode_tuning", {"gamma": 0.0, "kq": 400.0}),
    "energy_mode_tuning-no-adaptation-ge500": ("energy_mode_tuning", {"gamma": 0.0, "ke": 500.0}),
    "energy_mode_tuning": ("energy_mode_tuning", {}),
}


@pytest.mark.parametrize("rate_dps", [100.0, 1000.0])
@pytest.mark.parametrize("kind, fields", GAIN_CASES.values(), ids=GAIN_CASES.keys())
def test_perfect_plant_gain_is_the_derived_figure(kind, fields, rate_dps):
    """Isotropic plant, no noise, the loops on: the pattern turns at -Omega with the gain the
    averaged equations give (RK4's -(w h)^4 / 24 and the quadrature loop's reading of the
    case-frame Q ripple), the same at every rate and from -9e-5 to +4e-6 over the gains: at the
    default gains -3.8e-6 for whole_angle and -3.1e-6 for energy_mode_tuning at two sub-steps."""
    p = perfect_plant(kind, **fields)
    omega = math.radians(rate_dps)
    state = line(0.3)  # a line: no start-up transient to kick the mode tuning's estimates
    run_kernel(p, state, 20_000, omega)  # 0.1 s to settle
    trace = run_kernel(p, state, 20_000, omega)
    gain = pattern_rate(pattern_angle(trace), float(p["dt"])) / -omega
    # The adaptation, started from a line, still moves its estimates by ~1e2 1/s^2: 2e-7 of gain.
    tolerance = 3e-7 if kind == "energy_mode_tuning" and not fields else 5e-8
    assert abs(gain - 1.0 - derived_gain_error(p)) < tolerance
    assert abs(derived_gain_error(p)) > 10 * tolerance  # the figure is resolved, not noise


def test_perfect_plant_gain_against_the_numpy_twin():
    """The NumPy twin, run from the kernel's settled state, turns the pattern at the same gain."""
    p = perfect_plant("whole_angle")
    omega = math.radians(1000.0)
    state = line(0.3)
    run_kernel(p, state, 20_000, omega)
    n = 2000
    exo = np.zeros((2 * n * int(p["sub"]) + 1, 3))
    exo[:, 0] = omega
    twin_trace, _ = ref.simulate(p.as_dict(), exo, np.zeros((n, 4)), state.copy())
    trace = run_kernel(p, state, n, omega)
    dt = float(p["dt"])
    kernel_gain = pattern_rate(pattern_angle(trace), dt) / -omega
    twin_gain = pattern_rate(pattern_angle(twin_trace), dt) / -omega
    assert abs(kernel_gain - twin_gain) < 1e-9
    assert abs(twin_gain - 1.0 - derived_gain_error(p)) < 5e-8


def test_quadrature_integral_tuned_to_the_ripple_gives_gain_1_to_1e_6():
    """With kqi = kq^2 / 2 + kq d_net (a loop damped at 1/sqrt(2)), the integral's and the
    proportional gain's readings of the ripple cancel: the loops add under 3e-8 to the gain."""
    kq, d = 200.0, 20.0
    p = perfect_plant("whole_angle", sub=4, kqi=kq**2 / 2 + kq * d / 2)
    omega = math.radians(1000.0)
    state = line(0.3, minor=0.2e-6)
    run_kernel(p, state, 40_000, omega)
    trace = run_kernel(p, state, 20_000, omega)
    gain = pattern_rate(pattern_angle(trace), float(p["dt"])) / -omega
    rk4 = ref.rk4_gain_error(W, float(p["dt"]) / 4)
    assert abs(derived_gain_error(p) - rk4) < 1e-12
    assert abs(gain - 1.0) < 1e-6
    assert abs(gain - 1.0 - rk4) < 3e-8


def test_damping_anisotropy_drifts_at_the_averaged_rate():
    """Compensation off: the pattern drifts at 1/2 (1/tau1 - 1/tau2) sin 2 (th - th_tau), the
    1/tau the amplitude decay rates (half the damping rates d/m), within 2 %."""
    sc = scenario(whole_angle={"damping_compensation": "none", "stiffness_trim": "given"})
    d1, d2, th_tau = 18.0, 30.0, math.radians(20.0)
    p = record(sc, plant(d1=d1, d2=d2, th_d=th_tau), isotropic_knowledge())
    p["w"] = W
    assert p["f11"] == 0 and p["f12"] == 0 and p["f22"] == 0
    state = line(th_tau + math.radians(45.0))
    dt = float(p["dt"])
    trace = run_kernel(p, state, 4000)  # 20 ms: the pattern turns by ~2.5 deg
    theta = pattern_angle(trace)
    measured = (theta[-1] - theta[0]) / (theta.size * dt)
    middle = 0.5 * (theta[-1] + theta[0])
    predicted = 0.5 * (d1 / 2 - d2 / 2) * math.sin(2 * (middle - th_tau))
    assert measured < 0  # toward the less damped axis (d1, at th_tau)
    assert abs(measured / predicted - 1.0) < 0.02


def test_damping_compensation_given_cancels_the_drift():
    sc = scenario(whole_angle={"damping_compensation": "given", "stiffness_trim": "given"})
    true = plant(d1=18.0, d2=30.0, th_d=math.radians(20.0))
    known = M.Knowledge.of_plant(true)
    p = record(sc, true, known)
    state = line(math.radians(65.0))
    trace = run_kernel(p, state, 4000)
    theta = pattern_angle(trace, float(p["w"]))
    uncompensated = 0.25 * (30.0 - 18.0) * 0.02  # rad over the 20 ms, at the largest rate
    assert abs(theta[-1] - theta[0]) < 2e-3 * uncompensated


def test_stiffness_mismatch_quadrature_loop_holds_q_and_cuts_the_drift():
    """A 2 Hz split, no trim: the quadrature loop holds Q near 0, and over 0.1 s the angle drifts
    less than with the loop off by the ratio the averaged equations predict (within 5 %); with
    its integral the drift stops."""
    sc = scenario(whole_angle={"stiffness_trim": "none", "damping_compensation": "none"})
    dk = 2 * W * (2 * math.pi * 2.0)  # w1^2 - w2^2 for a 2 Hz split
    true = plant(dk=dk, th_k=math.radians(10.0))
    n, drift, q_late = 20_000, {}, {}
    for label, kq, kqi in (("proportional", 200.0, 0.0), ("off", 0.0, 0.0), ("pi", 200.0, 1e4)):
        p = record(sc, true, isotropic_knowledge(), kq=kq, kqi=kqi)
        p["w"] = W
        state = line(math.radians(32.5))
        slow0 = np.array([*ref.slow_variables(state[:2], state[2:4], W), 0, 0, 0, 0, 0, 0])
        theta = pattern_angle(run_kernel(p, state, n // 2))
        late = run_kernel(p, state, n // 2)
        theta = np.concatenate([theta, pattern_angle(late)])
        theta = np.unwrap(theta, period=np.pi)
        averaged = ref.averaged_angle(p.as_dict(), slow0, 0.0, n * float(p["dt"]))
        drift[label] = (theta[-1] - theta[0], averaged[-1] - averaged[0])
        q_late[label] = abs(late[:, 9]).max() / float(p["e0"])
    sim_ratio = drift["proportional"][0] / drift["off"][0]
    avg_ratio = drift["proportional"][1] / drift["off"][1]
    assert 0 < sim_ratio < 0.2
    assert abs(sim_ratio / avg_ratio - 1.0) < 0.05
    assert q_late["proportional"] < 0.1 * q_late["off"]
    assert q_late["pi"] < 0.01 and abs(drift["pi"][0]) < 0.05 * abs(drift["off"][0])


# --- the run end to end ------------------------------------------------------------------------

SHORT = {
    "noise": {"measurement": "both"},
    "rate": {"kind": "constant", "value_dps": 100.0, "start_s": 0.06},
    "simulation": {"duration": 0.12},
    "metrics": {"angle_window": [0.08, 0.12], "param_window": [0.08, 0.12], "state_window": [0.005, 0.01]},
    "output": {"decimate": 5},
}


def short(kind: str, **controller):
    raw = {**SHORT, "controller": {"kind": kind, "direct_angle": {"calibration_s": 0.03}, **controller}}
    return build_scenario(raw, "test")


@pytest.mark.parametrize("kind", ["whole_angle", "energy_mode_tuning"])
def test_run_writes_traces_and_metrics_and_reads_back(kind, tmp_path):
    from gyrocli.pipeline.simulate import run
    from gyrocli.storage.runfile import read_run, write_run

    result = run(short(kind), seed=4)
    assert result.status == "ok" and result.metrics["converged"]
    assert result.metrics["calibration_refined"] and result.metrics["calibration_s"] == pytest.approx(0.03)
    # Parameter errors only of what the method holds: whole-angle none of the mass or the rate.
    errors = result.metrics["param_rel_error"]
    assert "m" not in errors and "omega_error_std_dps" not in result.metrics
    expected = {"kxx", "kyy", "kxy", "dxx", "dyy", "dxy"} - (
        {"dxy"} if kind == "energy_mode_tuning" else set()
    )
    assert set(errors) == expected and all(v < 0.1 for v in errors.values())
    path = write_run(tmp_path / "r.h5", result, seed=4)
    back = read_run(path)
    for name in ("e2", "q", "zx_pos", "zx", "angle_measured", "angle_true", "k1_hat"):
        assert back.traces[name].shape == back.time.shape
    assert "x_hat" not in back.traces and "omega_hat" not in back.traces
    assert back.metrics == json_roundtrip(result.metrics)


def json_roundtrip(metrics):
    import json

    return json.loads(json.dumps(metrics))


def test_same_seed_same_bits_and_velocity_noise_shared_with_the_paper_method():
    from gyrocli.pipeline.methods import ReadingNoise
    from gyrocli.pipeline.signals import draw_noise, noise_stream

    a = short("whole_angle")
    from gyrocli.pipeline.simulate import run

    assert run(a, seed=3).metrics["angle_error_std_deg"] == run(a, seed=3).metrics["angle_error_std_deg"]
    both = ReadingNoise(a, 3).draw(1000)
    paper = draw_noise(noise_stream(3), a.noise.sigma, 1000)
    np.testing.assert_array_equal(both[:, 2:4], paper)  # same velocity noise whatever is read
    assert abs(np.std(both[:, 0:2]) / a.noise.position_sigma - 1) < 0.05


def test_diverged_run_is_reported_and_exits_3(tmp_path):
    """Weighted energy gain below the mean damping rate: E2 decays, the run stops as diverged."""
    from typer.testing import CliRunner

    from gyrocli.cli.main import app

    cfg = tmp_path / "emt.yaml"
    import yaml

    raw = {**SHORT, "simulation": {"duration": 0.8}}
    raw["metrics"] = {"angle_window": [0.1, 0.5], "param_window": [0.1, 0.5], "state_window": [0.005, 0.01]}
    raw["controller"] = {"kind": "energy_mode_tuning", "energy_mode_tuning": {"energy_gain_per_s": 1.0}}
    raw["rate"] = {"kind": "constant", "value_dps": 10.0}
    cfg.write_text(yaml.safe_dump(raw))
    r = CliRunner().invoke(app, ["run", str(cfg), "-o", str(tmp_path / "d.h5"), "--json"])
    assert r.exit_code == 3
    from gyrocli.storage.runfile import read_metrics

    m = read_metrics(tmp_path / "d.h5")
    assert m["status"] == "diverged" and m["diverged_reason"] == "amplitude lost" and not m["converged"]


def test_direct_method_without_position_readings_is_refused(tmp_path):
    from typer.testing import CliRunner

    from gyrocli.cli.main import app

    cfg = tmp_path / "wa.yaml"
    cfg.write_text("controller: {kind: whole_angle}\n")
    r = CliRunner().invoke(app, ["run", str(cfg), "-o", str(tmp_path / "x.h5")])
    assert r.exit_code == 2
    assert "noise.measurement" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "x.h5").exists()


def test_report_of_a_method_run_draws_its_loops(tmp_path):
    from gyrocli.pipeline.simulate import run
    from gyrocli.report.pages import report
    from gyrocli.storage.runfile import write_run

    path = write_run(tmp_path / "r.h5", run(short("energy_mode_tuning"), seed=1))
    rep = report(path, tmp_path / "rep", "both")
    names = {p.name for p in rep.files}
    assert {
        "methods_loops.png",
        "methods_angle.png",
        "methods_orbit.png",
        "summary.md",
        "report.html",
    } <= names
    assert "energy_mode_tuning" in (tmp_path / "rep" / "summary.md").read_text()


def test_ideal_is_the_paper_run_on_true_parameters():
    from gyrocli.pipeline.simulate import run

    raw = {**SHORT, "noise": {"measurement": "velocity"}, "rate": {"kind": "constant", "value_dps": 50.0}}
    ideal = run(build_scenario({**raw, "controller": {"kind": "ideal"}}, "t"), seed=2)
    by_hand = run(
        build_scenario(
            {**raw, "controller": {"use_true_parameters": True}, "observer": {"initial_error": 0.0}}, "t"
        ),
        seed=2,
    )
    assert ideal.metrics["method"] == "ideal"
    assert ideal.metrics["angle_error_std_deg"] == by_hand.metrics["angle_error_std_deg"]
    assert ideal.scenario.controller.kind == "ideal"


def test_paper_method_reading_both_channels_is_bit_identical():
    """noise.measurement: both leaves the paper's method as it was: it reads the velocity only,
    with the same noise stream (so its baselines cannot move)."""
    from gyrocli.pipeline.simulate import run

    raw = {**SHORT, "noise": {"measurement": "velocity"}}
    velocity = run(build_scenario(raw, "t"), seed=5)
    both = run(build_scenario({**raw, "noise": {"measurement": "both"}}, "t"), seed=5)
    drop = ("kernel_seconds", "wall_seconds")
    assert {k: v for k, v in both.metrics.items() if k not in drop} == {
        k: v for k, v in velocity.metrics.items() if k not in drop
    }
    np.testing.assert_array_equal(both.traces["vxh"], velocity.traces["vxh"])


def test_sweep_cases_cross_the_grid(tmp_path):
    """A sweep's named cases (sets of overrides) are crossed with its grid, case slowest, and
    each run's overrides name its case."""
    from pathlib import Path

    from gyrocli.batch.sweep import load_sweep

    base = Path(__file__).resolve().parent.parent / "configs" / "paper.yaml"
    spec = tmp_path / "s.yaml"
    spec.write_text(
        f"base: {base}\nset: {{noise.measurement: both}}\n"
        "cases:\n  quiet: {noise.sigma: 1.0e-5}\n"
        "  loud: {noise.sigma: 4.0e-5, noise.position_sigma: 2.0e-9}\n"
        "grid:\n  controller.kind: [adaptive, whole_angle]\nseeds: 2\n"
    )
    sweep = load_sweep(spec)
    assert [p["case"] for p in sweep.points] == ["quiet", "quiet", "loud", "loud"]
    assert [p["controller.kind"] for p in sweep.points] == ["adaptive", "whole_angle"] * 2
    assert len(sweep.runs) == 8
    loud = [r for r in sweep.runs if r.overrides["case"] == "loud"]
    assert all(r.scenario["noise"]["sigma"] == 4.0e-5 for r in loud)
    assert all(r.scenario["noise"]["position_sigma"] == 2.0e-9 for r in loud)
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"base: {base}\ncases:\n  x: {{noise.nonsense: 1}}\n")
    with pytest.raises(Exception, match="noise.nonsense"):
        load_sweep(bad)


def test_sweep_success_figure_takes_rates_of_exactly_one():
    """Success rates of exactly 1 and 0 (the Wilson edge then misses p by 1e-16 at 21 and 11
    runs) must still draw."""
    from gyrocli.report.sweep_figures import fig_sweep_success

    k, n = np.array([21.0, 0.0]), np.array([21.0, 11.0])
    fig = fig_sweep_success("case", [("all", np.arange(2.0), k, n)], ["paper", "noise_2x"])
    assert fig.axes


def test_method_run_is_scored_by_the_paper_runs_consumers():
    """A direct method's run goes through the paper's chunk loop and consumers: the zero-phase
    reference and the angle error's Allan series apply; what needs a rate estimate (the rate
    gyro's angle, the rate's Allan series) is absent, not zero; the true parameters that change
    are traced."""
    from gyrocli.pipeline.simulate import run

    raw = {**SHORT, "controller": {"kind": "whole_angle", "direct_angle": {"calibration_s": 0.03}}}
    raw["metrics"] = {**SHORT["metrics"], "allan": True}
    raw["plant"] = {"events": [{"time_s": 0.09, "parameter": "dxx", "scale": 1.1}]}
    result = run(build_scenario(raw, "test"), seed=4)
    m = result.metrics
    assert result.status == "ok" and m["method"] == "whole_angle"
    assert "rate_integration_error_max_deg" not in m and "angle_rate_integrated" not in result.traces
    assert 0.2 < m["angle_error_std_zero_phase_deg"] / m["angle_error_std_deg"] < 5.0
    assert "angle_min_adev_dps" in m["allan"] and not any(k.startswith("rate") for k in m["allan"])
    assert "angle" in result.extras["allan"] and "rate" not in result.extras["allan"]
    true_dxx = result.traces["true_dxx"]
    assert true_dxx.shape == result.time.shape
    dxx = build_scenario(raw, "test").plant.dxx
    np.testing.assert_allclose(true_dxx[result.time >= 0.09], 1.1 * dxx)
    np.testing.assert_allclose(true_dxx[result.time < 0.09], dxx)

"""A scenario turned into the kernel's inputs: the parameter record, initial state and Gamma.

The parameter record is filled by field name; the fields and the state's layout are defined
in ``contract.h`` and named in :mod:`gyrocli.kernel.layout` (tables in docs/kernel.md).
"""

from __future__ import annotations

import math

import numpy as np

from ..scenario import PARAMETERS, Scenario, ScenarioError
from . import layout as L


def true_theta(scenario: Scenario) -> np.ndarray:
    """True values of the estimated vector [Omega, k/m ..., 1/m] (Omega left at 0)."""
    p = scenario.plant
    return np.array(
        [0.0, p.kxx / p.m, p.kyy / p.m, p.kxy / p.m, p.dxx / p.m, p.dyy / p.m, p.dxy / p.m, 1.0 / p.m]
    )


def initial_theta(scenario: Scenario) -> np.ndarray:
    """Initial estimates, as the observer holds them (the paper's X: k/m, d/m, 1/m).

    Each estimated entry is off by the relative error of the parameter it carries: kxx ->
    kxx/m, ..., m -> 1/m. One number for all puts every entry that far off, as the paper's
    "initial guesses 20 % off" (its Fig. 7 starts all eight at 1.2). Scaling the physical
    parameters instead would leave every ratio k/m and d/m exact.
    """
    err = scenario.observer.initial_error
    rel = {k: (err.get(k, 0.0) if isinstance(err, dict) else err) for k in PARAMETERS}
    true = true_theta(scenario)
    carried = ("kxx", "kyy", "kxy", "dxx", "dyy", "dxy", "m")  # theta[1..7]
    th = true.copy()
    th[0] = math.radians(scenario.observer.initial_omega_dps)
    for j, name in enumerate(carried, start=1):
        th[j] = true[j] * (1.0 + rel[name])
    return th


def plant_fields(p: np.ndarray, scenario: Scenario, plant: dict[str, float] | None = None) -> None:
    """Fill a record's true plant (``plant``, SI; the scenario's by default) and its integration
    settings: the fields the paper's kernel and the direct methods' kernel (methods.h) share."""
    pl, sim = scenario.plant, scenario.simulation
    for name in PARAMETERS:  # m, kxx, kyy, kxy, dxx, dyy, dxy: the record's plant fields
        p[name] = getattr(pl, name) if plant is None else plant[name]
    p["centrifugal"] = pl.centrifugal
    p["angacc"] = pl.angular_acceleration
    p["dt"] = 1.0 / sim.sample_rate
    p["sub"] = sim.substeps
    p["runaway"] = sim.runaway_m


def kernel_inputs(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's parameter record p (``layout.PARAMS_DTYPE``), initial state and Gamma."""
    pl, ob, sim = scenario.plant, scenario.observer, scenario.simulation
    w0 = 2 * math.pi * scenario.controller.w0_hz
    position = scenario.noise.measurement == "position"
    p = L.new_params()
    plant_fields(p, scenario)
    p["w0sq"] = w0 * w0
    p["g1x"] = p["g1y"] = ob.position_gain if position else 0.0
    p["g2x"], p["g2y"] = ob.l31, ob.l42
    p["meas_pos"] = position
    th0 = initial_theta(scenario)
    scale = np.abs(th0)
    scale[0] = ob.omega_scale
    scale[scale == 0] = 1.0  # a parameter estimated as exactly 0 (kxy = 0) still needs a scale
    p["s"] = scale
    p["mask"] = [name in ob.adapt for name in L.THETA_NAMES]
    p["q"] = [ob.process_noise.get(name, 0.0) for name in L.THETA_NAMES]
    if ob.update == "paper" and not position:
        # With the paper's direction psi*e, d(Gamma^-1)/dt = Z^T diag(l31, l42) Z keeps the
        # Lyapunov function decreasing (docs/kernel.md).
        p["wx"], p["wy"] = ob.l31, ob.l42
    else:
        # With the filtered direction Gamma is a Kalman covariance: W = 1/(sigma^2 dt).
        # A quieter sensor must not make the law more aggressive than it was tuned for:
        # the assumed noise never drops below observer.min_assumed_sigma.
        sigma = ob.assumed_sigma or assumed_noise(scenario)
        p["wx"] = p["wy"] = 1.0 / (sigma * sigma / sim.sample_rate)
    p["gain_ls"] = ob.gain_law == "least_squares"
    p["filtered"] = ob.update != "paper" or position
    p["aug"] = ob.update == "augmented"
    p["qdecay"] = ob.process_noise_decay_s
    p["controller_kind"] = L.CONTROLLER_LYAPUNOV
    p["use_true"] = scenario.controller.use_true_parameters
    car = scenario.controller.carousel
    p["carousel"] = math.radians(car.rate_dps)
    p["carousel_end"], p["carousel_fade"] = car.until_s, car.fade_s
    p["sampled"] = sim.mode == "sampled"
    p["delay"] = sim.delay_samples
    p["predict"] = sim.predict
    p["sinc"] = sim.sinc_correction
    # An n-bit converter over +-FS has a step of 2 FS / 2^n.
    if sim.dac_bits:
        p["dac_lsb"], p["dac_fs"] = 2 * sim.dac_full_scale_n / 2.0**sim.dac_bits, sim.dac_full_scale_n
    if sim.adc_bits:
        p["adc_lsb"], p["adc_fs"] = 2 * sim.adc_full_scale / 2.0**sim.adc_bits, sim.adc_full_scale

    o = pl.orbit
    c, s = math.cos(math.radians(o.inclination_deg)), math.sin(math.radians(o.inclination_deg))
    # Ellipse at w0 with axes a (along the inclination) and b, at its semi-major vertex.
    x0 = np.array([o.semi_major * c, o.semi_major * s, -o.semi_minor * w0 * s, o.semi_minor * w0 * c])
    state = np.zeros(L.NS)
    state[L.S_PLANT] = x0
    obs = state[L.S_OBS]  # xh, yh, vxh, vyh
    if ob.initial_state == "true":
        obs[:] = x0
    elif ob.initial_state == "measured":
        # What is measured is known at t = 0; the rest starts at zero.
        obs[2:4] = x0[2:4] if not position else 0.0
        obs[0:2] = x0[0:2] if position else 0.0
    state[L.S_THETA] = th0
    g0 = ob.gamma0
    diag = [g0.get(name, 1.0e4) if isinstance(g0, dict) else g0 for name in L.THETA_NAMES]
    gamma = np.diag(np.asarray(diag, dtype=float)).ravel().copy()
    set_change_detection(p, scenario, np.asarray(diag, dtype=float))
    return p, state, gamma


def check_finite(p: np.ndarray, state: np.ndarray, gamma: np.ndarray) -> None:
    """Refuse inputs that overflowed: each scenario number is finite, but a product of two
    (``observer.initial_error: 1e300`` times kxx/m) may not be, and the kernel would only
    report it as a divergence at the first step.

    Raises
    ------
    ScenarioError
        Naming the record fields (``layout.PARAMS_DTYPE``) or the parts of the state that
        are not finite.
    """
    fields = [n for n in p.dtype.names if p.dtype[n].base.kind == "f" and not np.isfinite(p[n]).all()]
    bad = []
    if not np.isfinite(state[L.S_THETA]).all():
        bad.append("the initial estimates (plant and observer.initial_error)")
    if not (np.isfinite(state[L.S_PLANT]).all() and np.isfinite(state[L.S_OBS]).all()):
        bad.append("the initial state (plant.orbit and controller.w0_hz)")
    if not np.isfinite(gamma).all():
        bad.append("the initial gain or covariance (observer.gamma0 or observer.ekf)")
    if bad or fields:
        parts = bad + ([f"kernel fields {', '.join(fields)}"] if fields else [])
        raise ScenarioError(
            f"scenario: a value is too large for the simulation: {'; '.join(parts)} overflow to inf or NaN"
        )


def assumed_noise(scenario: Scenario) -> float:
    """The reading's noise std per sample the least-squares weight, the change detector and
    the start-up fit assume: noise.sigma, never below observer.min_assumed_sigma (a noise
    density too, with noise.reference_rate_hz), so that a noiseless run is not judged by
    round-off.
    """
    sim = scenario.simulation
    floor = scenario.observer.min_assumed_sigma
    if scenario.noise.reference_rate_hz is not None:
        floor *= math.sqrt(sim.sample_rate / scenario.noise.reference_rate_hz)
    return max(scenario.noise.per_sample(sim.sample_rate), floor)


def set_change_detection(p: np.ndarray, scenario: Scenario, initial_diagonal: np.ndarray) -> None:
    """Fill the change detector's fields of p; a reset adds inflation x initial_diagonal (8)."""
    cd, sim = scenario.observer.change_detection, scenario.simulation
    for name in ("det_gain", "det_thresh", "det_hold", "det_invvar", "reset"):
        p[name] = 0.0
    if not cd.enabled:
        return
    # The noise power the innovation is compared with.
    sigma = assumed_noise(scenario)
    p["det_gain"] = min(1.0, 1.0 / (cd.window_s * sim.sample_rate))
    p["det_thresh"] = cd.threshold
    p["det_hold"] = cd.holdoff_s
    p["det_invvar"] = 1.0 / (2.0 * sigma * sigma)
    p["reset"] = cd.inflation * initial_diagonal

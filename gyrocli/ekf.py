"""The extended Kalman filter observer (observer.kind: ekf): settings and kernel inputs.

The filter runs in the compiled kernel (``gyrocli._core.simulate_ekf``, specified in
``docs/kernel.md``, section "EKF observer"). Its state is the paper's observer vector (eq. 2),
by default with the rate's derivative as a 13th entry:

    [x, y, vx, vy, Omega, kxx/m, kyy/m, kxy/m, dxx/m, dyy/m, dxy/m, 1/m (, Omega')]

held in scaled coordinates (each entry divided by a scale of its size: the entries span 1e-6 m
to 5e8 s^-2, and a covariance in SI units would be numerically meaningless). This module turns
the settings, given in physical units, into the kernel's arrays.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from . import _layout as L

if TYPE_CHECKING:  # config imports this module: the type only, not at run time
    from .config import Scenario

NonNegative = Annotated[float, Field(ge=0)]
ParamName = Literal["kxx_m", "kyy_m", "kxy_m", "dxx_m", "dyy_m", "dxy_m", "inv_m"]
PerParam = NonNegative | dict[ParamName, NonNegative]
PARAM_KEYS = L.THETA_NAMES[1:]
# Without observer.ekf.r the filter assumes this many times noise.sigma (see the field).
R_FACTOR = 4.0


class EkfSettings(BaseModel):
    """Settings of the EKF observer (``observer.ekf``); the defaults are tuned on the paper's case.

    Standard deviations and process-noise densities are in physical units, those of the seven
    parameters (kxx/m ... 1/m) relative to their initial estimates.
    """

    model_config = ConfigDict(extra="forbid", validate_default=True)

    rate_derivative: bool = Field(
        True, description="model the rate's derivative as a 13th state (Omega an integrated "
        "random walk, which follows a 10 Hz rate without lag); false: Omega a plain random walk")
    p0_position: NonNegative = Field(1.0e-6, description="initial std of the position estimates (m)")
    p0_velocity: NonNegative | None = Field(
        None, description="initial std of the velocity estimates (m/s); none: w0 * p0_position")
    p0_omega: NonNegative = Field(
        0.2, description="initial std of the rate estimate about observer.initial_omega_dps (rad/s)")
    p0_omega_dot: NonNegative = Field(
        2.0, description="initial std of the rate-derivative estimate (rad/s^2)")
    p0_params: PerParam = Field(
        0.25, description="initial std of kxx/m ... 1/m relative to the initial estimate: one "
        "number or per name (kxx_m, kyy_m, kxy_m, dxx_m, dyy_m, dxy_m, inv_m)")
    q_position: NonNegative = Field(0.0, description="process noise on x, y (m^2/s)")
    q_velocity: NonNegative = Field(0.0, description="process noise on vx, vy ((m/s)^2/s)")
    q_omega: NonNegative = Field(
        0.0, description="process noise on the rate ((rad/s)^2/s): its random walk; needed "
        "(about 1e3) when rate_derivative is false")
    q_omega_dot: NonNegative = Field(
        5.0e7, description="process noise on the rate's derivative, 13-state filter ((rad/s^2)^2/s)")
    q_params: PerParam = Field(
        0.0, description="process noise on kxx/m ... 1/m, relative variance per second (1/s): one "
        "number or per name")
    r: Annotated[float, Field(gt=0)] | None = Field(
        None, description="measurement-noise std the filter assumes (m/s, or m); none: "
        f"{R_FACTOR:g} x noise.sigma (a filter that trusts each reading less than its noise "
        "would allow passes the start-up transient with smaller steps and settles closer to "
        "the truth)")
    fading_memory_s: Annotated[float, Field(gt=0)] | None = Field(
        None, description="fading memory at the start (s): the predicted covariance is "
        "multiplied by the fading factor exp(dt / fading_memory_s) each sample, discounting "
        "information older than this; none: no fading")
    fading_memory_end_s: Annotated[float, Field(gt=0)] | None = Field(
        None, description="fading memory once the start has faded (s); none: no fading")
    fading_decay_s: NonNegative = Field(
        0.0, description="time constant of the change from fading_memory_s to "
        "fading_memory_end_s (s); 0: fading_memory_s throughout")
    omega_dot_scale: Annotated[float, Field(gt=0)] = Field(
        100.0, description="scale of the rate's derivative in the scaled coordinates (rad/s^2)")


def _per_param(spec: float | dict[str, float]) -> np.ndarray:
    """One number, or a mapping by name (missing names 0), as the 7 values kxx/m ... 1/m."""
    if isinstance(spec, dict):
        return np.array([spec.get(k, 0.0) for k in PARAM_KEYS], dtype=float)
    return np.full(len(PARAM_KEYS), float(spec))


def _fading_factor(memory_s: float | None, dt: float) -> float:
    """The fading factor per sample of a memory time (1: no fading)."""
    return 1.0 if memory_s is None else math.exp(dt / memory_s)


def ekf_kernel_inputs(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The EKF kernel's parameter vector, initial state and initial covariance.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario. Only ``observer.ekf`` is read of the observer's own settings,
        besides ``initial_error``, ``initial_omega_dps``, ``initial_state``, ``omega_scale``
        and ``adapt``, which both observers share.

    Returns
    -------
    p : numpy.ndarray
        ``NPE`` entries: the shared block of :func:`gyrocli.simulate.kernel_inputs` (plant,
        controller, mode, converters), then the EKF block (``_layout.E_*``).
    state : numpy.ndarray
        ``NS`` entries: the shared initial state; the Lyapunov filters' entries and the rate
        derivative (``S_OMDOT``) are zero.
    cov : numpy.ndarray
        ``n * n`` entries, row-major: the initial covariance in scaled coordinates, diagonal
        (``n`` = 13 with ``rate_derivative``, else 12).

    Notes
    -----
    The scales are the orbit's semi-major axis for x, y, ``w0`` times it for vx, vy,
    ``observer.omega_scale`` for the rate, the magnitude of each initial estimate for the
    parameters and ``omega_dot_scale``. Estimates left out of ``observer.adapt`` get no initial
    variance and no process noise, so the filter never moves them.
    """
    # simulate imports config, which imports this module
    from .simulate import kernel_inputs, set_change_detection

    sc, st = scenario, scenario.observer.ekf
    p_shared, state, _ = kernel_inputs(sc)
    w0 = 2 * math.pi * sc.controller.w0_hz
    dt = 1.0 / sc.simulation.sample_rate
    n = 13 if st.rate_derivative else 12

    p = np.zeros(L.NPE)
    p[: L.NP] = p_shared
    p[L.E_N] = n
    a = sc.plant.orbit.semi_major
    theta_scale = p_shared[L.P_S:L.P_S + 8]  # observer.omega_scale, then |initial theta|
    scale = np.r_[a, a, w0 * a, w0 * a, theta_scale, st.omega_dot_scale]
    p[L.E_S:L.E_S + 13] = scale

    adapt = np.array([name in sc.observer.adapt for name in L.THETA_NAMES], dtype=float)
    p0_vel = st.p0_velocity if st.p0_velocity is not None else w0 * st.p0_position
    std = np.r_[st.p0_position, st.p0_position, p0_vel, p0_vel, st.p0_omega,
                _per_param(st.p0_params) * theta_scale[1:], st.p0_omega_dot]
    q = np.r_[st.q_position, st.q_position, st.q_velocity, st.q_velocity, st.q_omega,
              _per_param(st.q_params) * theta_scale[1:] ** 2, st.q_omega_dot]
    mask = np.r_[1.0, 1.0, 1.0, 1.0, adapt, adapt[0]]  # Omega' adapts with Omega
    std, q = std * mask, q * mask
    p[L.E_Q:L.E_Q + 13] = q / scale**2
    per_sample = sc.noise.per_sample(sc.simulation.sample_rate)
    sigma = st.r if st.r is not None else R_FACTOR * max(per_sample, 1e-12)
    p[L.E_R] = p[L.E_R + 1] = sigma * sigma
    p[L.E_ALPHA] = _fading_factor(st.fading_memory_s, dt)
    p[L.E_ALPHA_END] = _fading_factor(st.fading_memory_end_s, dt)
    p[L.E_FADE_TAU] = st.fading_decay_s

    state[L.S_EPS] = 0.0
    state[L.S_AUG] = 0.0
    state[L.S_OMDOT] = 0.0
    cov = np.diag((std / scale)[:n] ** 2).ravel()
    set_change_detection(p, sc, (std / scale)[4:12] ** 2)
    return p, state, cov

"""Plain-NumPy reference implementation of the simulation kernel.

This module is a slow, line-by-line transcription of ``docs/kernel.md``. It is written
independently of ``gyrocli/_core.pyx`` so that the tests can check the compiled kernel
against it to round-off. Clarity beats speed here: every equation of the spec has its own
small helper and the variable names follow the spec.

The 53-entry state is handled as named views (plant, observer, theta, eps, xi, clock) of one
flat array so that the RK4 combination ``X + h/2 * k1`` etc. is done on the whole vector at
once, exactly as a classical RK4 on the full state. The clock's derivative is 0 inside RK4; it
is advanced by ``dt`` once per sample, after the sub-steps.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def _load_layout():
    """Return ``gyrocli._layout``, loading the file by path if the package is not importable.

    The package ``__init__`` may need the compiled kernel, which does not exist before the
    build; ``_layout.py`` itself is pure Python and is all the reference needs.
    """
    try:
        from gyrocli import _layout
    except ImportError:
        path = Path(__file__).resolve().parents[1] / "gyrocli" / "_layout.py"
        spec = importlib.util.spec_from_file_location("_gyrocli_layout", path)
        _layout = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(_layout)
    return _layout


lay = _load_layout()

__all__ = [
    "Params",
    "augmented_error",
    "augmented_input",
    "controller",
    "filter_outputs",
    "filter_rhs",
    "gamma_update",
    "innovation",
    "measurement",
    "observer_rhs",
    "plant_rhs",
    "process_noise",
    "reference_simulate",
    "regressors",
    "rhs",
    "rk4_substep",
    "trace_row",
    "update_direction",
]

NTHETA = 8
# The layout docs/kernel.md describes. A gyrocli/_layout.py with other sizes is a kernel the
# spec (and so this transcription) does not describe yet: refuse it rather than guess.
SPEC_NS, SPEC_NP = 53, 46
NCHECK = 48  # states the divergence check looks at (docs/kernel.md, "One sample k", step 4)


@dataclass(frozen=True)
class Params:
    """The flat parameter vector ``p`` unpacked into named fields.

    Attributes
    ----------
    m, kxx, kyy, kxy, dxx, dyy, dxy : float
        True plant (SI).
    w0sq : float
        Controller's ``w0**2`` (rad^2/s^2).
    g1 : numpy.ndarray
        ``[g1x, g1y]``, observer correction of the position rows.
    g2 : numpy.ndarray
        ``[g2x, g2y]``, observer correction of the velocity rows.
    meas_pos : bool
        True to measure position, False to measure velocity.
    s, mask, q : numpy.ndarray
        Scales, adaptation masks and process noise, each of length 8.
    w : numpy.ndarray
        ``[WX, WY]`` least-squares weights.
    gain_ls, filtered : bool
        Gain-law and update-direction switches.
    aug : bool
        True to adapt on the augmented error, False on the innovation itself.
    qdecay : float
        Time constant (s) of the fading of ``Q_1 .. Q_7``; 0 for no fading.
    dt : float
        Sample period.
    sub : int
        RK4 sub-steps per sample.
    runaway : float
        Divergence threshold on ``|x|, |y|, |xh|, |yh|``.
    """

    m: float
    kxx: float
    kyy: float
    kxy: float
    dxx: float
    dyy: float
    dxy: float
    w0sq: float
    g1: np.ndarray
    g2: np.ndarray
    meas_pos: bool
    s: np.ndarray
    mask: np.ndarray
    q: np.ndarray
    w: np.ndarray
    gain_ls: bool
    filtered: bool
    aug: bool
    qdecay: float
    dt: float
    sub: int
    runaway: float

    @classmethod
    def from_array(cls, p: np.ndarray) -> Params:
        """Unpack the flat parameter vector.

        Parameters
        ----------
        p : numpy.ndarray
            Flat parameter vector, indexed by the ``P_*`` constants of ``gyrocli._layout``.

        Returns
        -------
        Params
            The named parameters.
        """
        p = np.asarray(p, dtype=np.float64)
        return cls(
            m=float(p[lay.P_M]),
            kxx=float(p[lay.P_KXX]),
            kyy=float(p[lay.P_KYY]),
            kxy=float(p[lay.P_KXY]),
            dxx=float(p[lay.P_DXX]),
            dyy=float(p[lay.P_DYY]),
            dxy=float(p[lay.P_DXY]),
            w0sq=float(p[lay.P_W0SQ]),
            g1=np.array([p[lay.P_G1X], p[lay.P_G1Y]]),
            g2=np.array([p[lay.P_G2X], p[lay.P_G2Y]]),
            meas_pos=bool(p[lay.P_MEAS_POS] != 0.0),
            s=p[lay.P_S:lay.P_S + NTHETA].copy(),
            mask=p[lay.P_MASK:lay.P_MASK + NTHETA].copy(),
            q=p[lay.P_Q:lay.P_Q + NTHETA].copy(),
            w=np.array([p[lay.P_WX], p[lay.P_WY]]),
            gain_ls=bool(p[lay.P_GAIN_LS] != 0.0),
            filtered=bool(p[lay.P_FILTERED] != 0.0),
            aug=bool(p[lay.P_AUG] != 0.0),
            qdecay=float(p[lay.P_QDECAY]),
            dt=float(p[lay.P_DT]),
            # Stored as a float in ``p``; round rather than truncate so 2.0 - 1 ulp is 2.
            sub=round(float(p[lay.P_SUB])),
            runaway=float(p[lay.P_RUNAWAY]),
        )


# ---------------------------------------------------------------------------------------------
# Right-hand side, one helper per block of docs/kernel.md
# ---------------------------------------------------------------------------------------------


def controller(th: np.ndarray, obs: np.ndarray, w0sq: float, bx: float, by: float) -> np.ndarray:
    """Control force of eq. 5, built from the estimates only.

    Parameters
    ----------
    th : numpy.ndarray
        Parameter estimates ``th[0..7]``.
    obs : numpy.ndarray
        Observer state ``[xh, yh, vxh, vyh]``.
    w0sq : float
        Square of the reference frequency.
    bx, by : float
        External force beta, added outside the bracket.

    Returns
    -------
    numpy.ndarray
        ``[ux, uy]`` (N).
    """
    xh, yh, vxh, vyh = obs
    mh = 1.0 / th[7]
    ux = mh * (th[4] * vxh + th[6] * vyh + th[1] * xh + th[3] * yh - w0sq * xh) + bx
    uy = mh * (th[6] * vxh + th[5] * vyh + th[3] * xh + th[2] * yh - w0sq * yh) + by
    return np.array([ux, uy])


def plant_rhs(plant: np.ndarray, u: np.ndarray, omega: float, par: Params) -> np.ndarray:
    """Time derivative of the true proof mass (eq. 1).

    Parameters
    ----------
    plant : numpy.ndarray
        ``[x, y, vx, vy]``.
    u : numpy.ndarray
        ``[ux, uy]`` from :func:`controller`.
    omega : float
        True angular rate (rad/s).
    par : Params
        True plant parameters.

    Returns
    -------
    numpy.ndarray
        ``[x', y', vx', vy']``.
    """
    x, y, vx, vy = plant
    ax = (u[0] - par.dxx * vx - par.dxy * vy - par.kxx * x - par.kxy * y) / par.m + 2.0 * omega * vy
    ay = (u[1] - par.dxy * vx - par.dyy * vy - par.kxy * x - par.kyy * y) / par.m - 2.0 * omega * vx
    return np.array([vx, vy, ax, ay])


def innovation(plant: np.ndarray, obs: np.ndarray, noise: np.ndarray, meas_pos: bool) -> np.ndarray:
    """Measurement minus its estimate.

    Parameters
    ----------
    plant : numpy.ndarray
        ``[x, y, vx, vy]``.
    obs : numpy.ndarray
        ``[xh, yh, vxh, vyh]``.
    noise : numpy.ndarray
        ``[nx, ny]`` of the current sample.
    meas_pos : bool
        Measure position (True) or velocity (False).

    Returns
    -------
    numpy.ndarray
        ``[ex, ey]``.
    """
    measured = measurement(plant, noise, meas_pos)
    estimated = obs[0:2] if meas_pos else obs[2:4]
    return measured - estimated


def measurement(plant: np.ndarray, noise: np.ndarray, meas_pos: bool) -> np.ndarray:
    """Measured quantity including noise (the ``zx, zy`` trace columns).

    Parameters
    ----------
    plant : numpy.ndarray
        ``[x, y, vx, vy]``.
    noise : numpy.ndarray
        ``[nx, ny]`` of the current sample.
    meas_pos : bool
        Measure position (True) or velocity (False).

    Returns
    -------
    numpy.ndarray
        ``[zx, zy]``.
    """
    true_part = plant[0:2] if meas_pos else plant[2:4]
    return true_part + noise


def observer_rhs(
    obs: np.ndarray, th: np.ndarray, u: np.ndarray, e: np.ndarray, par: Params
) -> np.ndarray:
    """Time derivative of the observer (eq. 3-4 plus the position-row correction g1).

    Parameters
    ----------
    obs : numpy.ndarray
        ``[xh, yh, vxh, vyh]``.
    th : numpy.ndarray
        Parameter estimates.
    u : numpy.ndarray
        ``[ux, uy]``.
    e : numpy.ndarray
        Innovation ``[ex, ey]``.
    par : Params
        Observer gains.

    Returns
    -------
    numpy.ndarray
        ``[xh', yh', vxh', vyh']``.
    """
    xh, yh, vxh, vyh = obs
    dxh = vxh + par.g1[0] * e[0]
    dyh = vyh + par.g1[1] * e[1]
    dvxh = (-th[1] * xh - th[3] * yh - th[4] * vxh - th[6] * vyh + 2.0 * th[0] * vyh
            + th[7] * u[0] + par.g2[0] * e[0])
    dvyh = (-th[3] * xh - th[2] * yh - th[6] * vxh - th[5] * vyh - 2.0 * th[0] * vxh
            + th[7] * u[1] + par.g2[1] * e[1])
    return np.array([dxh, dyh, dvxh, dvyh])


def regressors(obs: np.ndarray, u: np.ndarray, par: Params) -> np.ndarray:
    """Scaled, masked regressors psi.

    Parameters
    ----------
    obs : numpy.ndarray
        ``[xh, yh, vxh, vyh]``.
    u : numpy.ndarray
        ``[ux, uy]``.
    par : Params
        Supplies the scales and masks.

    Returns
    -------
    numpy.ndarray
        Shape (2, 8): row 0 is ``psix``, row 1 is ``psiy``.
    """
    xh, yh, vxh, vyh = obs
    phix = [2.0 * vyh, -xh, 0.0, -yh, -vxh, 0.0, -vyh, u[0]]
    phiy = [-2.0 * vxh, 0.0, -yh, -xh, 0.0, -vyh, -vxh, u[1]]
    phi = np.array([phix, phiy])
    return phi * (par.s * par.mask)


def filter_outputs(eps: np.ndarray, meas_pos: bool) -> np.ndarray:
    """Outputs Z of the regressor filters.

    Parameters
    ----------
    eps : numpy.ndarray
        Shape (8, 4), row j is ``[epx_j, epy_j, evx_j, evy_j]``.
    meas_pos : bool
        Position mode reads the position entries, velocity mode the velocity ones.

    Returns
    -------
    numpy.ndarray
        Shape (2, 8): ``Z = [[outx_0 .. outx_7], [outy_0 .. outy_7]]``.
    """
    cols = (0, 1) if meas_pos else (2, 3)
    return np.array([eps[:, cols[0]], eps[:, cols[1]]])


def filter_rhs(
    eps: np.ndarray, th: np.ndarray, psi: np.ndarray, par: Params
) -> np.ndarray:
    """Time derivative of filters that copy the observer's error dynamics.

    Used for the eight regressor filters (``eps``, driven by ``psi``) and for the
    augmented-error filter (``xi``, one row, driven by ``[fx, fy]``).

    Parameters
    ----------
    eps : numpy.ndarray
        Shape (n, 4), row j is ``[epx_j, epy_j, evx_j, evy_j]``.
    th : numpy.ndarray
        Parameter estimates.
    psi : numpy.ndarray
        Shape (2, n), the inputs: row 0 drives the ``evx`` rows, row 1 the ``evy`` rows.
    par : Params
        Observer gains and measurement mode.

    Returns
    -------
    numpy.ndarray
        Shape (n, 4), the derivative of ``eps``.
    """
    z = filter_outputs(eps, par.meas_pos)
    outx, outy = z[0], z[1]
    epx, epy, evx, evy = eps[:, 0], eps[:, 1], eps[:, 2], eps[:, 3]
    d = np.empty_like(eps)
    d[:, 0] = evx - par.g1[0] * outx
    d[:, 1] = evy - par.g1[1] * outy
    d[:, 2] = (-th[1] * epx - th[3] * epy - th[4] * evx - th[6] * evy + 2.0 * th[0] * evy
               - par.g2[0] * outx + psi[0])
    d[:, 3] = (-th[3] * epx - th[2] * epy - th[6] * evx - th[5] * evy - 2.0 * th[0] * evx
               - par.g2[1] * outy + psi[1])
    return d


def augmented_input(psi: np.ndarray, th: np.ndarray, par: Params) -> np.ndarray:
    """Input ``[fx, fy] = psi^T q_hat`` of the augmented-error filter, ``q_hat_j = th_j / s_j``.

    Parameters
    ----------
    psi : numpy.ndarray
        Shape (2, 8), scaled and masked regressors.
    th : numpy.ndarray
        Parameter estimates.
    par : Params
        Supplies the scales.

    Returns
    -------
    numpy.ndarray
        ``[fx, fy]``.
    """
    q_hat = th / par.s
    return np.array([np.sum(psi[0] * q_hat), np.sum(psi[1] * q_hat)])


def augmented_error(
    e: np.ndarray, xi_out: np.ndarray, z: np.ndarray, th: np.ndarray, par: Params
) -> np.ndarray:
    """Augmented error ``e + xi_out - Z q_hat`` (the swapping lemma).

    Parameters
    ----------
    e : numpy.ndarray
        Raw innovation ``[ex, ey]``.
    xi_out : numpy.ndarray
        ``[xi_outx, xi_outy]``, output of the augmented-error filter.
    z : numpy.ndarray
        Shape (2, 8), outputs of the regressor filters.
    th : numpy.ndarray
        Parameter estimates.
    par : Params
        Supplies the scales.

    Returns
    -------
    numpy.ndarray
        ``[ex, ey]`` as the update direction sees them.
    """
    q_hat = th / par.s
    return np.array([e[0] + xi_out[0] - np.sum(z[0] * q_hat),
                     e[1] + xi_out[1] - np.sum(z[1] * q_hat)])


def update_direction(psi: np.ndarray, z: np.ndarray, e: np.ndarray, par: Params) -> np.ndarray:
    """Vector r that Gamma multiplies in the parameter update.

    Parameters
    ----------
    psi : numpy.ndarray
        Shape (2, 8), scaled regressors.
    z : numpy.ndarray
        Shape (2, 8), filter outputs.
    e : numpy.ndarray
        Innovation ``[ex, ey]``, augmented if ``P_AUG`` is set.
    par : Params
        Selects the paper's direction or the filtered one.

    Returns
    -------
    numpy.ndarray
        ``r``, length 8.
    """
    if par.filtered:
        return z[0] * par.w[0] * e[0] + z[1] * par.w[1] * e[1]
    return psi[0] * e[0] + psi[1] * e[1]


def rhs(
    state: np.ndarray,
    omega: float,
    beta: np.ndarray,
    noise: np.ndarray,
    gamma: np.ndarray,
    par: Params,
) -> np.ndarray:
    """Full right-hand side f(X, Omega, bx, by, nx, ny; Gamma).

    Parameters
    ----------
    state : numpy.ndarray
        The 53-entry state X.
    omega : float
        True angular rate.
    beta : numpy.ndarray
        ``[bx, by]`` external force.
    noise : numpy.ndarray
        ``[nx, ny]`` measurement noise, held over the sample.
    gamma : numpy.ndarray
        Shape (8, 8) gain matrix, held over the sample.
    par : Params
        Parameters.

    Returns
    -------
    numpy.ndarray
        dX/dt, length 53 (the clock's entry is 0).
    """
    plant, obs, th = state[lay.S_PLANT], state[lay.S_OBS], state[lay.S_THETA]
    eps = state[lay.S_EPS].reshape(NTHETA, 4)
    xi = state[lay.S_AUG].reshape(1, 4)

    u = controller(th, obs, par.w0sq, beta[0], beta[1])
    e = innovation(plant, obs, noise, par.meas_pos)
    psi = regressors(obs, u, par)
    z = filter_outputs(eps, par.meas_pos)
    f_aug = augmented_input(psi, th, par)
    xi_out = filter_outputs(xi, par.meas_pos)[:, 0]
    # The observer sees the raw innovation; only the update direction the augmented one.
    e_upd = augmented_error(e, xi_out, z, th, par) if par.aug else e
    r = update_direction(psi, z, e_upd, par)

    d = np.empty(lay.NS)
    d[lay.S_PLANT] = plant_rhs(plant, u, omega, par)
    d[lay.S_OBS] = observer_rhs(obs, th, u, e, par)
    d[lay.S_THETA] = par.s * par.mask * (gamma @ r)
    d[lay.S_EPS] = filter_rhs(eps, th, psi, par).ravel()
    d[lay.S_AUG] = filter_rhs(xi, th, f_aug.reshape(2, 1), par).ravel()
    d[lay.S_CLOCK] = 0.0
    return d


def rk4_substep(
    state: np.ndarray,
    exo3: np.ndarray,
    noise: np.ndarray,
    gamma: np.ndarray,
    h: float,
    par: Params,
) -> np.ndarray:
    """One classical RK4 sub-step.

    Parameters
    ----------
    state : numpy.ndarray
        The 53-entry state at the start of the sub-step.
    exo3 : numpy.ndarray
        Shape (3, 3): the exo rows at the start, middle and end of the sub-step.
    noise : numpy.ndarray
        ``[nx, ny]``.
    gamma : numpy.ndarray
        Shape (8, 8).
    h : float
        Sub-step length.
    par : Params
        Parameters.

    Returns
    -------
    numpy.ndarray
        The state at the end of the sub-step (a new array).
    """
    def f(x: np.ndarray, row: np.ndarray) -> np.ndarray:
        return rhs(x, row[0], row[1:3], noise, gamma, par)

    k1 = f(state, exo3[0])
    k2 = f(state + 0.5 * h * k1, exo3[1])
    k3 = f(state + 0.5 * h * k2, exo3[1])
    k4 = f(state + h * k3, exo3[2])
    return state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def process_noise(clock: float, par: Params) -> np.ndarray:
    """Diagonal ``Q_0, fade*Q_1, ..., fade*Q_7`` added to Gamma per second at time ``clock``.

    Parameters
    ----------
    clock : float
        The state's clock at the start of the sample (s).
    par : Params
        Process noise and its fading time constant.

    Returns
    -------
    numpy.ndarray
        Length 8.
    """
    fade = math.exp(-clock / par.qdecay) if par.qdecay > 0.0 else 1.0
    q = par.q.copy()
    q[1:] *= fade
    return q


def gamma_update(gamma: np.ndarray, z: np.ndarray, clock: float, par: Params) -> np.ndarray:
    """Least-squares (Kalman form) update of Gamma over one sample.

    Parameters
    ----------
    gamma : numpy.ndarray
        Shape (8, 8), symmetric.
    z : numpy.ndarray
        Shape (2, 8), filter outputs at the start of the sample.
    clock : float
        The state's clock at the start of the sample; sets the fading of the process noise.
    par : Params
        Weights, process noise and sample period.

    Returns
    -------
    numpy.ndarray
        The updated, exactly symmetric Gamma (a new array).
    """
    g = gamma @ z.T                                   # 8 x 2
    m = np.diag(1.0 / (par.w * par.dt)) + z @ gamma @ z.T   # 2 x 2
    new = gamma - g @ np.linalg.inv(m) @ g.T + par.dt * np.diag(process_noise(clock, par))
    # Keep the upper triangle and mirror it, as the spec does, so Gamma is exactly symmetric
    # however the products above were rounded.
    upper = np.triu(new)
    return upper + np.triu(new, 1).T


def trace_row(state: np.ndarray, exo_row: np.ndarray, noise: np.ndarray, par: Params) -> np.ndarray:
    """The 20 trace columns at the start of a sample.

    Parameters
    ----------
    state : numpy.ndarray
        The 53-entry state at the start of the sample.
    exo_row : numpy.ndarray
        Exo row ``2*k*sub`` (the start of the sample).
    noise : numpy.ndarray
        ``[nx, ny]`` of the sample.
    par : Params
        Parameters.

    Returns
    -------
    numpy.ndarray
        Length 20, in the order of ``TRACE_COLUMNS``.
    """
    plant, obs, th = state[lay.S_PLANT], state[lay.S_OBS], state[lay.S_THETA]
    u = controller(th, obs, par.w0sq, exo_row[1], exo_row[2])
    z = measurement(plant, noise, par.meas_pos)
    return np.concatenate([plant, obs, th, u, z])


def _diverged(state: np.ndarray, gamma: np.ndarray, par: Params) -> int:
    """Status after a sample (step 4 of the spec).

    Non-finite is tested first: a NaN position compares False against the runaway limit, so
    the order matters only for which code a NaN run reports. The spec names "the 48 states"
    (0-47); xi and the clock (48-52) are not part of the check.
    """
    if not (np.all(np.isfinite(state[:NCHECK])) and np.all(np.isfinite(np.diag(gamma)))):
        return lay.STATUS_NONFINITE
    positions = np.abs(np.array([state[0], state[1], state[4], state[5]]))
    if np.any(positions > par.runaway):
        return lay.STATUS_RUNAWAY
    return lay.STATUS_OK


def reference_simulate(
    p: np.ndarray,
    exo: np.ndarray,
    noise: np.ndarray,
    state: np.ndarray,
    gamma: np.ndarray,
    decimate: int = 1,
) -> tuple[int, int, np.ndarray]:
    """Run ``n = noise.shape[0]`` samples, exactly as the kernel does.

    Parameters
    ----------
    p : numpy.ndarray
        Flat parameter vector (``gyrocli._layout`` indices).
    exo : numpy.ndarray
        Shape (2*n*sub + 1, 3): ``[Omega, beta_x, beta_y]`` at every half sub-step.
    noise : numpy.ndarray
        Shape (n, 2): measurement noise per sample.
    state : numpy.ndarray
        Shape (53,); updated in place.
    gamma : numpy.ndarray
        Shape (64,), row-major 8 x 8; updated in place.
    decimate : int, optional
        Record one trace row every ``decimate`` samples.

    Returns
    -------
    status : int
        ``STATUS_OK`` (0), ``STATUS_NONFINITE`` (1) or ``STATUS_RUNAWAY`` (2).
    steps_done : int
        Number of samples integrated (``k + 1`` for a failure at sample k).
    trace : numpy.ndarray
        Shape (ceil(n/decimate), 20). Rows not reached before a failure are NaN.
    """
    if (lay.NS, lay.NP) != (SPEC_NS, SPEC_NP):
        raise RuntimeError(
            f"gyrocli/_layout.py has NS={lay.NS}, NP={lay.NP}; docs/kernel.md (and this "
            f"reference) describe NS={SPEC_NS}, NP={SPEC_NP}")
    par = Params.from_array(p)
    exo = np.asarray(exo, dtype=np.float64)
    noise = np.asarray(noise, dtype=np.float64)
    n = noise.shape[0]
    if state.shape != (lay.NS,) or gamma.shape != (lay.NG,):
        raise ValueError(f"state must have {lay.NS} entries and gamma {lay.NG}")
    if exo.shape != (2 * n * par.sub + 1, 3):
        raise ValueError(f"exo must have shape {(2 * n * par.sub + 1, 3)}, got {exo.shape}")
    if decimate < 1:
        raise ValueError("decimate must be >= 1")

    h = par.dt / par.sub
    x = state.astype(np.float64, copy=True)
    g = gamma.reshape(NTHETA, NTHETA).astype(np.float64, copy=True)
    trace = np.full((math.ceil(n / decimate), lay.NT), np.nan)
    status, steps_done = lay.STATUS_OK, n

    for k in range(n):
        nk = noise[k]
        if k % decimate == 0:
            trace[k // decimate] = trace_row(x, exo[2 * k * par.sub], nk, par)
        if par.gain_ls:
            z0 = filter_outputs(x[lay.S_EPS].reshape(NTHETA, 4), par.meas_pos)
            g = gamma_update(g, z0, x[lay.S_CLOCK], par)
        for i in range(par.sub):
            row = 2 * (k * par.sub + i)
            x = rk4_substep(x, exo[row:row + 3], nk, g, h, par)
        x[lay.S_CLOCK] += par.dt  # step 3: once per sample, outside RK4
        status = _diverged(x, g, par)
        if status != lay.STATUS_OK:
            steps_done = k + 1
            break

    # State continuation: the caller's arrays carry the run on to the next call.
    state[:] = x
    gamma[:] = g.ravel()
    return status, steps_done, trace

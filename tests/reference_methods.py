"""Plain-NumPy twin of the direct-angle methods' kernel (``gyrocli/kernel/_methods.pyx``), and
their averaged equations computed by quadrature.

Written from docs/methods.md, not from the kernel: vectors and matrices, the antinode from
atan2, a dict of settings. ``simulate`` takes the kernel's arguments (its two settings records
as one dict, exo, noise, state) and returns the trace and the final state, to be compared to
round-off.
``averaged_rates`` gives the slow variables' derivatives (E2, Q, R, S, the loops' integrators and
the mode-tuning estimates) averaged over one carrier cycle with the slow variables held: the
first-order averaged equations of the whole-angle literature, without hand algebra.
``rk4_gain_error`` and ``ripple_gain_error`` are the scale-factor errors derived by hand (second
order: they vanish in the first-order averaged equations) that the perfect-plant tests assert.
"""

from __future__ import annotations

import numpy as np

J = np.array([[0.0, 1.0], [-1.0, 0.0]])  # the Coriolis term 2 Omega J q' = 2 Omega (y', -x')


def settings(*records) -> dict:
    """The kernel's settings records (the true plant's and the controller's) as one plain dict of
    floats (array fields, which the direct methods do not read, left out)."""
    return {name: float(r[name]) for r in records for name in r.dtype.names if not r.dtype[name].shape}


def sym(a: float, b: float, c: float) -> np.ndarray:
    return np.array([[a, b], [b, c]])


def slow_variables(q: np.ndarray, v: np.ndarray, w: float) -> tuple[float, float, float, float]:
    """E2, Q, R, S of a state (position q, velocity v) at the carrier w."""
    e2 = q @ q + v @ v / w**2
    quad = 2.0 * (q[0] * v[1] - q[1] * v[0]) / w
    r = q[0] ** 2 - q[1] ** 2 + (v[0] ** 2 - v[1] ** 2) / w**2
    s = 2.0 * q[0] * q[1] + 2.0 * v[0] * v[1] / w**2
    return e2, quad, r, s


def law(p: dict, q: np.ndarray, v: np.ndarray, loops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The control acceleration for the read state, and d/dt of the loops' states
    [int_e, int_q, k1, k2, e_filtered, q_filtered]; the loops act on the low-passed errors."""
    e2, quad, r, s = slow_variables(q, v, p["w"])
    instant = np.array([e2 / p["e0"] - 1.0, quad / p["e0"]])
    if p["wf"] > 0:
        (err_e, err_q), filtered = loops[4:6], p["wf"] * (instant - loops[4:6])
    else:
        (err_e, err_q), filtered = instant, np.zeros(2)
    th = 0.5 * np.arctan2(s, r)
    na, nn = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    if p["adapt_trim"]:
        trim = np.array([[loops[2], loops[3]], [loops[3], -loops[2]]])
    else:
        trim = sym(p["t11"], p["t12"], p["t22"])
    acc = trim @ q + sym(p["f11"], p["f12"], p["f22"]) @ v
    if p["weighted"]:
        acc = acc - p["ke"] * err_e * (sym(p["w11"], p["w12"], p["w22"]) @ v)
    else:
        acc = acc - (p["ke"] * err_e + p["kei"] * loops[0]) * (na @ v) * na
    acc = acc - p["w"] * (p["kq"] * err_q + p["kqi"] * loops[1]) * (na @ q) * nn
    rho = np.hypot(r, s)
    c2, s2 = (r / rho, s / rho) if rho > 0 else (1.0, 0.0)
    adapt = p["gamma"] * err_q * np.array([s2, -c2]) if p["adapt_trim"] else np.zeros(2)
    return acc, np.array([err_e, err_q, adapt[0], adapt[1], *filtered])


def derivative(
    p: dict, x: np.ndarray, om: float, omdot: float, beta: np.ndarray, noise: np.ndarray
) -> np.ndarray:
    q, v = x[0:2], x[2:4]
    if p["loops_on"]:
        acc, dloops = law(p, q + noise[0:2], v + noise[2:4], x[4:10])
        force = p["mass"] * acc
    else:
        force, dloops = beta, np.zeros(6)
    k = sym(p["kxx"], p["kxy"], p["kyy"])
    d = sym(p["dxx"], p["dxy"], p["dyy"])
    a = (force - k @ q - d @ v) / p["m"] + 2.0 * om * (J @ v)
    if p["centrifugal"]:
        a = a + om**2 * q
    if p["angacc"]:
        a = a + omdot * (J @ q)
    return np.concatenate([v, a, dloops])


def simulate(p: dict, exo: np.ndarray, noise: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step as the kernel does (RK4, noise held per sample) on the settings ``p`` (:func:`settings`);
    returns (trace (n, 20), state)."""
    sub = int(p["sub"])
    h = p["dt"] / sub
    x = np.array(state, dtype=float)
    n = noise.shape[0]
    trace = np.empty((n, 20))
    for k in range(n):
        z = x[0:4] + noise[k]
        e = exo[2 * k * sub]
        trace[k, 0:4], trace[k, 4:8] = x[0:4], z
        trace[k, 8:12] = slow_variables(z[0:2], z[2:4], p["w"])
        trace[k, 12:18] = x[4:10]
        trace[k, 18:20] = p["mass"] * law(p, z[0:2], z[2:4], x[4:10])[0] if p["loops_on"] else e[1:3]
        for j in range(sub):
            e0, e1, e2 = exo[2 * (k * sub + j)], exo[2 * (k * sub + j) + 1], exo[2 * (k * sub + j) + 2]
            slopes = (
                (-3 * e0[0] + 4 * e1[0] - e2[0]) / h,
                (e2[0] - e0[0]) / h,
                (e0[0] - 4 * e1[0] + 3 * e2[0]) / h,
            )
            k1 = derivative(p, x, e0[0], slopes[0], e0[1:3], noise[k])
            k2 = derivative(p, x + 0.5 * h * k1, e1[0], slopes[1], e1[1:3], noise[k])
            k3 = derivative(p, x + 0.5 * h * k2, e1[0], slopes[1], e1[1:3], noise[k])
            k4 = derivative(p, x + h * k3, e2[0], slopes[2], e2[1:3], noise[k])
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return trace, x


def orbit_of(slow: np.ndarray, w: float, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (2, len(psi)) of the orbit with slow variables E2, Q, R, S."""
    e2, quad, r, s = slow
    rho = np.hypot(r, s)
    a = np.sqrt(0.5 * (e2 + rho))
    qm = np.sign(quad) * np.sqrt(max(0.5 * (e2 - rho), 0.0))
    th = 0.5 * np.arctan2(s, r)
    c, sn = np.cos(th), np.sin(th)
    pos = np.array([a * c * np.cos(psi) - qm * sn * np.sin(psi), a * sn * np.cos(psi) + qm * c * np.sin(psi)])
    vel = w * np.array(
        [-a * c * np.sin(psi) - qm * sn * np.cos(psi), -a * sn * np.sin(psi) + qm * c * np.cos(psi)]
    )
    return pos, vel


def averaged_rates(p: dict, slow: np.ndarray, omega: float, points: int = 64) -> np.ndarray:
    """d/dt of [E2, Q, R, S, int_e, int_q, k1, k2, e_filtered, q_filtered] averaged over a carrier cycle.

    Every force but the isotropic stiffness w^2 enters as F: E2' = 2 q'.F / w^2,
    Q' = 2 (x Fy - y Fx) / w, R' = 2 (x' Fx - y' Fy) / w^2, S' = 2 (Fx y' + x' Fy) / w^2 (exact);
    then the mean over the carrier phase with the slow variables held.
    """
    w = p["w"]
    psi = 2 * np.pi * np.arange(points) / points
    pos, vel = orbit_of(slow[0:4], w, psi)
    k = sym(p["kxx"], p["kxy"], p["kyy"]) / p["m"] - w**2 * np.eye(2)
    d = sym(p["dxx"], p["dxy"], p["dyy"]) / p["m"]
    out = np.zeros(10)
    for i in range(points):
        q, v = pos[:, i], vel[:, i]
        acc, dloops = law(p, q, v, slow[4:10]) if p["loops_on"] else (np.zeros(2), np.zeros(6))
        f = acc - k @ q - d @ v + 2.0 * omega * (J @ v)
        out[0] += 2 * (v @ f) / w**2
        out[1] += 2 * (q[0] * f[1] - q[1] * f[0]) / w
        out[2] += 2 * (v[0] * f[0] - v[1] * f[1]) / w**2
        out[3] += 2 * (f[0] * v[1] + v[0] * f[1]) / w**2
        out[4:10] += dloops
    return out / points


def averaged_angle(p: dict, slow0: np.ndarray, omega: float, t_end: float, dt: float = 2e-4) -> np.ndarray:
    """theta = 1/2 atan2(S, R) along the averaged equations (RK4), unwrapped, at steps of dt."""
    y = np.array(slow0, dtype=float)
    angles = [0.5 * np.arctan2(y[3], y[2])]
    for _ in range(int(round(t_end / dt))):
        k1 = averaged_rates(p, y, omega)
        k2 = averaged_rates(p, y + 0.5 * dt * k1, omega)
        k3 = averaged_rates(p, y + 0.5 * dt * k2, omega)
        k4 = averaged_rates(p, y + dt * k3, omega)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        angles.append(0.5 * np.arctan2(y[3], y[2]))
    return np.unwrap(np.array(angles), period=np.pi)


def rk4_gain_error(w: float, h: float) -> float:
    """Classical RK4's own scale-factor error on a turning isotropic resonator: -(w h)^4 / 24.

    RK4 advances a mode e^(i lam t) by the phase lam h (1 - (lam h)^4 / 120) per step; the
    pattern turns at minus half the difference of the two circular modes' frequencies, lam = w +- Omega,
    so the difference gets d/d lam of lam^5 h^4 / 120 = (w h)^4 / 24 of 2 Omega.
    """
    return -((w * h) ** 4) / 24.0


def ripple_gain_error(kq: float, kqi: float, w: float, eps: float, d_net: float) -> float:
    """The scale-factor error of a quadrature loop that reads the case-frame Q at every instant.

    Derived by second-order averaging (docs/methods.md, "Gain on a perfect plant"). With
    C = R + i S = (a^2 - q^2) e^(2 i th) and z = x + i y, C' = 2 z' F / w^2 exactly, so
    th' = [q cos(psi) F_a - a sin(psi) F_n] / (w (a^2 - q^2)) for the forces F_a, F_n along the
    antinode and the node. The quadrature force F_n = -w h a cos(psi), h = kq Q / E0 + kqi int Q / E0,
    adds th' = <h sin 2 psi> / 2: only the part of h in sin 2 psi turns the pattern. The
    Coriolis force makes the case-frame Q ripple: Q' = -2 Omega (r^2)' / w, so Q holds
    -Omega a^2 cos(2 psi) / w (pure cos 2 psi, harmless by itself); then
      - the integral turns it into -eps Omega sin(2 psi) / (2 w^2): th' = -eps kqi Omega / (8 w^2);
      - the quadrature force's own ripple (Q' = -a^2 h (1 + cos 2 psi), h's mean balancing its
        ripple) and the net decay of Q by damping and amplitude control (Q' = -d_net Q) give Q a
        sin 2 psi part, which kq reads: th' = (eps^2 kq^2 / 16 + eps kq d_net / 8) Omega / w^2.
    ``eps`` = a^2 / E0 (1 for whole_angle; 1 - d / g_E for the weighted energy control);
    ``d_net``: d / 2 for whole_angle on an isotropic damping d (the amplitude force along the
    antinode gives back half of the damping's -d Q), 0 for the weighted energy control (it
    cancels the damping). Returns gain - 1, the gain being the pattern's rate over -Omega.
    """
    return (eps * kqi / 8.0 - eps**2 * kq**2 / 16.0 - eps * kq * d_net / 8.0) / w**2

# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False
"""Compiled closed loop of the direct-angle control methods beside the paper's
(``controller.kind``: ``whole_angle``, ``energy_mode_tuning``); the laws are in ``docs/methods.md``.

An entry point of its own, so the paper's kernel (``_core.pyx``) and its speed are untouched.
Its contract is ``methods.h`` (in the format of ``contract.h``, which it includes): the true plant
and the integration settings are the paper kernel's ``Params`` fields (one record of
``_core.PARAMS_DTYPE``, filled by ``kernel/inputs.plant_fields``); the controller's settings
record ``MethodParams``, the state ``MethodState`` and the trace row ``MethodTraceRow`` are its
own; Python fills a ``PARAMS_DTYPE`` record by field name (``gyrocli/kernel/methods_inputs.py``).
The plain-NumPy twin is ``tests/reference_methods.py``.

Design:
a) the plant is eq. 1 (true parameters); the controller reads position and velocity, each with
   white noise held over a sample, and acts continuously (as the paper's continuous case);
b) the controller works per unit mass (the methods assume the mass known): u = m a;
c) it reads the averaged variables E2, Q, R, S of the measured state at every instant (the
   averaged-variable form of whole-angle control: no PLL, the carrier phase is implicit);
d) ``loops_on = 0`` is the calibration phase: open loop, the excitation beta the only force.
"""

import numpy as np

from libc.math cimport fabs, isfinite, sqrt
from posix.time cimport clock_gettime, timespec, CLOCK_MONOTONIC

# Params and the status codes of contract.h, then MethodParams, MethodState, MethodTraceRow and
# METHOD_LOST of methods.h, declared for Cython at build time.
include "contract.pxi"
include "methods.pxi"


# The numpy dtypes of the structs: Python fills a PARAMS_DTYPE record by field name and names
# the state's and the trace's columns from STATE_DTYPE and TRACE_DTYPE.
cdef MethodParams _params_example
cdef MethodState _state_example
cdef MethodTraceRow _trace_example
PARAMS_DTYPE = np.asarray(<MethodParams[:1]>(&_params_example)).dtype
STATE_DTYPE = np.asarray(<MethodState[:1]>(&_state_example)).dtype
TRACE_DTYPE = np.asarray(<MethodTraceRow[:1]>(&_trace_example)).dtype


cdef inline void averaged(const MethodParams* P, const double* z, double* e2, double* q,
                          double* r, double* s) noexcept nogil:
    # E2 = a^2 + q^2, Q = 2 a q, R = (a^2 - q^2) cos 2th, S = (a^2 - q^2) sin 2th.
    cdef double iw2 = 1.0 / (P.w * P.w)
    e2[0] = z[0] * z[0] + z[1] * z[1] + (z[2] * z[2] + z[3] * z[3]) * iw2
    q[0] = 2.0 * (z[0] * z[3] - z[1] * z[2]) / P.w
    r[0] = z[0] * z[0] - z[1] * z[1] + (z[2] * z[2] - z[3] * z[3]) * iw2
    s[0] = 2.0 * z[0] * z[1] + 2.0 * z[2] * z[3] * iw2


cdef inline void acceleration(const MethodParams* P, const double* X, const double* z,
                              double* ax, double* ay, double* dX) noexcept nogil:
    # The control law (per unit mass) on the measured state z; dX gets the loops' derivatives
    # (entries 4-9). The loops act on their errors low-passed (the demodulated E2 and Q): read
    # instantly, a case-frame orbit's E2 and Q ripple at twice the carrier by ~Omega / w.
    cdef double e2, q, r, s, rho, c2, s2, c, sn, va, pa, g, h, ee, eq, k1, k2
    averaged(P, z, &e2, &q, &r, &s)
    rho = sqrt(r * r + s * s)
    if rho > 0.0:
        c2 = r / rho
        s2 = s / rho
    else:
        c2 = 1.0
        s2 = 0.0
    # Antinode n_a = (c, sn) from cos 2th, sin 2th; its sign does not matter (the laws are
    # quadratic in n_a, and n_n turns with it).
    c = sqrt(0.5 * (1.0 + c2))
    sn = sqrt(0.5 * (1.0 - c2))
    if s2 < 0.0:
        sn = -sn
    va = c * z[2] + sn * z[3]   # n_a . q'
    pa = c * z[0] + sn * z[1]   # n_a . q
    if P.adapt_trim:
        k1 = X[6]
        k2 = X[7]
        ax[0] = k1 * z[0] + k2 * z[1]
        ay[0] = k2 * z[0] - k1 * z[1]
    else:
        ax[0] = P.t11 * z[0] + P.t12 * z[1]
        ay[0] = P.t12 * z[0] + P.t22 * z[1]
    ax[0] = ax[0] + P.f11 * z[2] + P.f12 * z[3]
    ay[0] = ay[0] + P.f12 * z[2] + P.f22 * z[3]
    # Amplitude: the energy error normalised by its set point.
    if P.wf > 0.0:
        dX[8] = P.wf * (e2 / P.e0 - 1.0 - X[8])
        dX[9] = P.wf * (q / P.e0 - X[9])
        ee = X[8]
        eq = X[9]
    else:  # no filter: the instantaneous values
        dX[8] = 0.0
        dX[9] = 0.0
        ee = e2 / P.e0 - 1.0
        eq = q / P.e0
    dX[4] = ee
    dX[5] = eq
    if P.weighted:
        g = -P.ke * ee
        ax[0] = ax[0] + g * (P.w11 * z[2] + P.w12 * z[3])
        ay[0] = ay[0] + g * (P.w12 * z[2] + P.w22 * z[3])
    else:
        g = -(P.ke * ee + P.kei * X[4])
        ax[0] = ax[0] + g * va * c
        ay[0] = ay[0] + g * va * sn
    # Quadrature: a force along the node n_n = (-sn, c), in phase with the position along the
    # antinode, averages to Q' = -kq Q for a^2 = E0.
    h = -P.w * (P.kq * eq + P.kqi * X[5])
    ax[0] = ax[0] - h * pa * sn
    ay[0] = ay[0] + h * pa * c
    # Mode tuning: Q' = (a^2 / w)(k1_err sin 2th - k2_err cos 2th), so this makes
    # V = Q^2 / 2 + a^2 / (2 w gamma) |k_err|^2 non-increasing.
    if P.adapt_trim:
        dX[6] = P.gamma * eq * s2
        dX[7] = -P.gamma * eq * c2
    else:
        dX[6] = 0.0
        dX[7] = 0.0


cdef inline void rhs(const Params* T, const MethodParams* P, const double* X, double om, double omdot,
                     double bx, double by, const double* noise, double* dX) noexcept nogil:
    cdef double z[4]
    cdef double ux, uy, ax, ay
    cdef int i
    for i in range(4):
        z[i] = X[i] + noise[i]
    if P.loops_on:
        acceleration(P, X, z, &ax, &ay, dX)
        ux = P.mass * ax
        uy = P.mass * ay
    else:
        ux = bx
        uy = by
        for i in range(4, METHOD_NX):
            dX[i] = 0.0
    dX[0] = X[2]
    dX[1] = X[3]
    dX[2] = (ux - T.dxx * X[2] - T.dxy * X[3] - T.kxx * X[0] - T.kxy * X[1]) / T.m + 2.0 * om * X[3]
    dX[3] = (uy - T.dxy * X[2] - T.dyy * X[3] - T.kxy * X[0] - T.kyy * X[1]) / T.m - 2.0 * om * X[2]
    if T.centrifugal:
        dX[2] = dX[2] + om * om * X[0]
        dX[3] = dX[3] + om * om * X[1]
    if T.angacc:
        dX[2] = dX[2] + omdot * X[1]
        dX[3] = dX[3] - omdot * X[0]


cdef inline void rk4(const Params* T, const MethodParams* P, double* X, const double* e0, const double* e1,
                     const double* e2, const double* noise) noexcept nogil:
    # One classical RK4 sub-step; the rate's derivative from the parabola through its three
    # instants, as the paper's kernel does.
    cdef double k1[METHOD_NX]
    cdef double k2[METHOD_NX]
    cdef double k3[METHOD_NX]
    cdef double k4[METHOD_NX]
    cdef double tmp[METHOD_NX]
    cdef double h = T.dt / T.sub
    cdef double d0 = (-3.0 * e0[0] + 4.0 * e1[0] - e2[0]) / h
    cdef double d1 = (e2[0] - e0[0]) / h
    cdef double d2 = (e0[0] - 4.0 * e1[0] + 3.0 * e2[0]) / h
    cdef int i
    rhs(T, P, X, e0[0], d0, e0[1], e0[2], noise, k1)
    for i in range(METHOD_NX):
        tmp[i] = X[i] + 0.5 * h * k1[i]
    rhs(T, P, tmp, e1[0], d1, e1[1], e1[2], noise, k2)
    for i in range(METHOD_NX):
        tmp[i] = X[i] + 0.5 * h * k2[i]
    rhs(T, P, tmp, e1[0], d1, e1[1], e1[2], noise, k3)
    for i in range(METHOD_NX):
        tmp[i] = X[i] + h * k3[i]
    rhs(T, P, tmp, e2[0], d2, e2[1], e2[2], noise, k4)
    for i in range(METHOD_NX):
        X[i] = X[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


cdef inline void record(const MethodParams* P, const double* X, const double* noise,
                        double bx, double by, double[:, :] trace, Py_ssize_t row) noexcept nogil:
    cdef double z[4]
    cdef double dX[METHOD_NX]
    cdef double e2, q, r, s, ax = 0.0, ay = 0.0
    cdef int i
    for i in range(4):
        z[i] = X[i] + noise[i]
        trace[row, i] = X[i]
        trace[row, 4 + i] = z[i]
    averaged(P, z, &e2, &q, &r, &s)
    trace[row, 8] = e2
    trace[row, 9] = q
    trace[row, 10] = r
    trace[row, 11] = s
    trace[row, 12] = X[4]
    trace[row, 13] = X[5]
    trace[row, 14] = X[6]
    trace[row, 15] = X[7]
    trace[row, 16] = X[8]
    trace[row, 17] = X[9]
    if P.loops_on:
        acceleration(P, X, z, &ax, &ay, dX)
        trace[row, 18] = P.mass * ax
        trace[row, 19] = P.mass * ay
    else:
        trace[row, 18] = bx
        trace[row, 19] = by


cdef inline int check(const Params* T, const MethodParams* P, const double* X) noexcept nogil:
    cdef double z[4]
    cdef double e2, q, r, s
    cdef int i
    for i in range(METHOD_NX):
        if not isfinite(X[i]):
            return STATUS_NONFINITE
    if fabs(X[0]) > T.runaway or fabs(X[1]) > T.runaway:
        return STATUS_RUNAWAY
    if P.loops_on:
        for i in range(4):
            z[i] = X[i]
        averaged(P, z, &e2, &q, &r, &s)
        if e2 < P.lost * P.e0:
            return METHOD_LOST
    return STATUS_OK


cdef inline double now() noexcept nogil:
    cdef timespec ts
    clock_gettime(CLOCK_MONOTONIC, &ts)
    return ts.tv_sec + 1e-9 * ts.tv_nsec


cdef Params read_plant(object plant) except *:
    # One Params record (a 0-d or one-element array of _core.PARAMS_DTYPE): the true plant and
    # the integration settings; the paper's observer and controller fields are not read.
    cdef const Params[::1] view
    try:
        view = np.asarray(plant).reshape(-1)
    except ValueError as exc:
        raise ValueError(f"plant must be one Params record (_core.PARAMS_DTYPE): {exc}") from None
    if view.shape[0] != 1:
        raise ValueError(f"plant must be one Params record, got {view.shape[0]}")
    return view[0]


def simulate(object plant, const MethodParams[::1] params, const double[:, ::1] exo,
             const double[:, ::1] noise, double[::1] state, double[:, :] trace):
    """Advance the closed loop by ``noise.shape[0]`` samples.

    ``plant``: one record of the paper kernel's ``_core.PARAMS_DTYPE``, of which the true plant
    and the integration settings are read (``methods_inputs.plant_record``). ``params``: one
    record of ``PARAMS_DTYPE``, the controller's. ``exo`` (2 n sub + 1, 3): Omega, beta_x, beta_y
    at the sub-step and half-sub-step instants (as the paper's kernel takes it). ``noise``
    (n, 4): the noise of x, y, vx, vy readings, held over each sample. ``state`` (10) is
    updated in place, so consecutive calls continue a run. ``trace`` (n, 20) or empty: the
    columns of ``methods_inputs.TRACE_COLUMNS`` at each sample's start.
    Returns ``(status, steps_done, kernel_seconds)``.
    """
    cdef Params T = read_plant(plant)
    if params.shape[0] != 1:
        raise ValueError("params must hold exactly one record")
    cdef MethodParams P = params[0]
    cdef Py_ssize_t n = noise.shape[0], k, i
    if T.sub < 1:
        raise ValueError("sub-steps must be >= 1")
    if exo.shape[0] != 2 * n * T.sub + 1 or exo.shape[1] != 3 or noise.shape[1] != 4:
        raise ValueError(f"exo must be ({2 * n * T.sub + 1}, 3) and noise ({n}, 4)")
    if state.shape[0] != METHOD_NX:
        raise ValueError(f"state must have {METHOD_NX} entries")
    cdef bint keep = trace.shape[0] > 0
    if keep and (trace.shape[0] != n or trace.shape[1] != METHOD_NT):
        raise ValueError(f"trace must be ({n}, {METHOD_NT}) or empty")
    cdef double X[METHOD_NX]
    cdef double t_start, t_end
    cdef int status = STATUS_OK, s
    cdef Py_ssize_t steps = 0
    cdef const double* e
    for i in range(METHOD_NX):
        X[i] = state[i]
    with nogil:
        t_start = now()
        for k in range(n):
            if keep:
                e = &exo[2 * k * T.sub, 0]
                record(&P, X, &noise[k, 0], e[1], e[2], trace, k)
            for s in range(T.sub):
                e = &exo[2 * (k * T.sub + s), 0]
                rk4(&T, &P, X, e, e + 3, e + 6, &noise[k, 0])
            steps = k + 1
            status = check(&T, &P, X)
            if status != STATUS_OK:
                break
        t_end = now()
    for i in range(METHOD_NX):
        state[i] = X[i]
    return status, steps, t_end - t_start

# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""The angle readout's per-sample loops, compiled (built without FMA contraction, so each
product and sum rounds as numpy's do):

- ``orbit_angle_unwrapped``: eq. 11 and its unwrapping in one pass, the bits of
  ``angle.orbit_angle`` then the numpy unwrapper of ``tests/reference_readout.py`` (which
  take a dozen array passes) where numpy's arctan2 is libm's;
- ``sosfilt``: second-order sections, ``scipy.signal.sosfilt`` for one signal bit for bit
  (direct form II transposed), so that a run needs no scipy.signal (``filters.py``).
"""

import numpy as np

from libc.math cimport M_PI, atan2, fabs, rint
from libc.stdint cimport INT64_MIN, int64_t, uint64_t

cdef enum:
    MAX_SECTIONS = 16  # the angle filter has at most 6, the band-pass 8


def sosfilt(const double[:, ::1] sos, const double[::1] x, const double[:, ::1] zi):
    """Filter ``x`` by the sections ``sos`` (sections, 6) from the state ``zi``
    (sections, 2); returns the output and the final state, both new arrays."""
    cdef Py_ssize_t n_sections = sos.shape[0], n = x.shape[0], k, s
    if sos.shape[1] != 6 or zi.shape[0] != n_sections or zi.shape[1] != 2:
        raise ValueError(f"sosfilt: sos is {sos.shape[0]}x{sos.shape[1]} and zi {zi.shape[0]}x{zi.shape[1]}")
    if not 0 < n_sections <= MAX_SECTIONS:
        raise ValueError(f"sosfilt: {n_sections} sections, at most {MAX_SECTIONS}")
    y_out = np.empty(n)
    zf_out = np.array(zi, dtype=np.float64)
    cdef double[::1] y = y_out
    cdef double[:, ::1] zf = zf_out
    cdef double b0[MAX_SECTIONS]
    cdef double b1[MAX_SECTIONS]
    cdef double b2[MAX_SECTIONS]
    cdef double a1[MAX_SECTIONS]
    cdef double a2[MAX_SECTIONS]
    cdef double z0[MAX_SECTIONS]
    cdef double z1[MAX_SECTIONS]
    cdef double u, v
    for s in range(n_sections):
        if sos[s, 3] != 1.0:
            raise ValueError("sosfilt: each section's a[0] must be 1")
        b0[s], b1[s], b2[s], a1[s], a2[s] = sos[s, 0], sos[s, 1], sos[s, 2], sos[s, 4], sos[s, 5]
        z0[s], z1[s] = zf[s, 0], zf[s, 1]
    with nogil:
        for k in range(n):
            u = x[k]
            for s in range(n_sections):
                v = b0[s] * u + z0[s]
                z0[s] = b1[s] * u - a1[s] * v + z1[s]
                z1[s] = b2[s] * u - a2[s] * v
                u = v
            y[k] = u
    for s in range(n_sections):
        zf[s, 0], zf[s, 1] = z0[s], z1[s]
    return y_out, zf_out


def orbit_angle_unwrapped(const double[::1] x, const double[::1] y, const double[::1] vx,
                          const double[::1] vy, const double[::1] carrier, double w0,
                          bint started, double last_raw, int64_t turns):
    """Eq. 11 on (x, y, vx, vy), unwrapped, in one pass: what ``orbit_angle`` then the numpy
    ``Unwrapper`` (``tests/reference_readout.py``) give, bit for bit, for float64 inputs where
    numpy's ``arctan2`` is libm's ``atan2`` (x86-64 without AVX-512; with it, numpy takes SVML's, which rounds otherwise:
    this pass keeps libm's everywhere). Each operation is done in their order; a step of
    pi/4 or more (or NaN) counts ``rint(step / pi)`` half turns, converted to an integer as
    numpy does on x86-64 (NaN and what int64 cannot hold become INT64_MIN), the count
    wrapping as numpy's int64 does.

    ``carrier`` (rad/s, one per sample) replaces the constant ``w0`` when it is not empty.
    ``started``, ``last_raw`` and ``turns`` carry the unwrapping across chunks: whether a
    sample came before, the last wrapped angle and the half turns counted so far.
    Returns the unwrapped angle (rad), the last wrapped angle and the count.
    """
    cdef Py_ssize_t n = x.shape[0], k
    cdef bint per_sample = carrier.shape[0] != 0
    if y.shape[0] != n or vx.shape[0] != n or vy.shape[0] != n or (per_sample and carrier.shape[0] != n):
        raise ValueError("orbit_angle_unwrapped: the states (and the carrier) must have one length")
    phi_out = np.empty(n)
    cdef double[::1] phi = phi_out
    cdef double w2 = w0 * w0, den, num, raw, step, q
    cdef uint64_t count = <uint64_t>turns  # numpy's int64 wraps: unsigned arithmetic does too
    cdef int64_t jump
    if n == 0:
        return phi_out, last_raw, turns
    with nogil:
        for k in range(n):
            if per_sample:
                w2 = carrier[k] * carrier[k]
            den = (x[k] * x[k] - y[k] * y[k]) * w2 + (vx[k] * vx[k] - vy[k] * vy[k])
            num = (x[k] * w2 * y[k] + vx[k] * vy[k]) * 2.0
            raw = atan2(num, den) * 0.5
            if k == 0 and not started:
                last_raw = raw  # the first sample's step is 0 (NaN if it is NaN), as numpy's
            step = raw - last_raw
            if not fabs(step) < 0.25 * M_PI:
                q = rint(step / M_PI)
                # x86-64's conversion (numpy's astype): NaN and what int64 cannot hold give
                # INT64_MIN (only NaN can reach here: a finite step is within +-pi).
                jump = <int64_t>q if -9223372036854775808.0 <= q < 9223372036854775808.0 else INT64_MIN
                count -= <uint64_t>jump
            phi[k] = raw + M_PI * <double><int64_t>count
            last_raw = raw
    return phi_out, last_raw, <int64_t>count

# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""The readout's second-order sections, compiled: ``scipy.signal.sosfilt`` for one signal,
bit for bit (direct form II transposed, each product and sum in scipy's order; built
without FMA contraction), so that a run does not import scipy.signal (``filters.py``)."""

import numpy as np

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

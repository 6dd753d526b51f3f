"""The readout's Butterworth low-pass without scipy.signal: its design as second-order
sections, its steady state and its response at a frequency.

Every run needs these before its first sample, and ``import scipy.signal`` takes 1.5-2 s
(scipy 1.17, most of it scipy.stats and numpy.f2py, which a run never uses): in a sweep,
that import was most of the time before the first run could start. The steps here are the
textbook ones, done with the same numpy operations in the same order as scipy.signal does
them, so the coefficients carry the same bits as ``scipy.signal.butter(order, cutoff_hz,
fs=fs, output="sos")``, ``sosfilt_zi`` and ``sosfreqz`` (``tests/test_filters.py``
compares them bit for bit, scipy.signal being the reference there):

- the analog prototype's poles on the unit circle, scaled to the pre-warped corner, mapped
  by the bilinear transform; the N zeros at infinity go to z = -1;
- sections: the pole nearest the unit circle goes last, with its conjugate (or the nearest
  real pole) and the nearest zeros; an odd order is padded with a pole and a zero at 0.
  The gain goes into the first section;
- the steady state of each section at a unit input solves (I - A^T) zi = b[1:] - a[1:] b0,
  scaled by the DC gain of the sections before it.

The band-pass (``angle.flow: bandpass``) is designed by scipy.signal itself (``angle.py``).
"""

from __future__ import annotations

import math

import numpy as np

# A pole is real when its imaginary part is within this of its modulus (scipy's tolerance).
REAL_TOLERANCE = 100 * np.finfo(float).eps


def butter_lowpass(order: int, cutoff_hz: float, fs: float) -> np.ndarray:
    """Digital Butterworth low-pass of ``order`` with its -3 dB corner at ``cutoff_hz``,
    sampled at ``fs``, as an (sections, 6) array of second-order sections [b, a]."""
    wn = np.asarray(cutoff_hz, dtype=np.float64) / (fs / 2)
    if not 0 < wn < 1:
        raise ValueError(f"butter_lowpass: the corner must lie in (0, fs/2), got {cutoff_hz} Hz at fs={fs}")
    # The analog prototype: N poles evenly spaced on the left unit half circle.
    m = np.arange(-order + 1, order, 2, dtype=np.float64)
    prototype = -np.exp(1j * np.pi * m / (2 * order))
    # Pre-warped corner (rad/s of the normalised design, fs = 2), the poles scaled to it.
    warped = float(4.0 * np.tan(np.pi * wn / 2.0))
    analog = warped * prototype
    gain = 1.0 * warped**order
    # Bilinear transform: poles inside the unit circle, the zeros at infinity to z = -1.
    poles = (4.0 + analog) / (4.0 - analog)
    gain = gain * np.real(np.prod(4.0 - np.zeros(0)) / np.prod(4.0 - analog))
    zeros = -np.ones(order)
    return _paired_sections(zeros, poles, gain)


def _paired_sections(zeros: np.ndarray, poles: np.ndarray, gain: float) -> np.ndarray:
    """Second-order sections of a digital filter with real zeros and poles in conjugate
    pairs (plus real ones), paired nearest first from the pole closest to the unit circle."""
    if poles.size % 2:
        poles, zeros = np.concatenate((poles, [0.0])), np.concatenate((zeros, [0.0]))
    sos = np.zeros((poles.size // 2, 6))
    zeros, poles = np.sort(zeros), _upper_then_real(poles)
    for si in range(sos.shape[0] - 1, -1, -1):
        i = int(np.argmin(np.abs(1 - np.abs(poles))))
        p1, poles = poles[i], np.delete(poles, i)
        if np.isreal(p1):
            real = np.flatnonzero(np.isreal(poles))
            j = real[np.argmin(np.abs(1 - np.abs(poles[real])))]
            p2, poles = poles[j], np.delete(poles, j)
        else:
            p2 = p1.conj()
        pair = []
        for _ in range(2):  # the two zeros nearest p1 (they are all real)
            j = int(np.argsort(np.abs(zeros - p1))[0])
            pair.append(zeros[j])
            zeros = np.delete(zeros, j)
        sos[si, :3] = 1.0 * np.poly(pair)
        sos[si, 3:] = np.poly([p1, p2])
    sos[0, :3] *= gain
    return sos


def _upper_then_real(poles: np.ndarray) -> np.ndarray:
    """One pole of each conjugate pair (averaged with its mate), by real part, then the
    real poles, ascending."""
    poles = poles[np.lexsort((np.abs(poles.imag), poles.real))]
    is_real = np.abs(poles.imag) <= REAL_TOLERANCE * np.abs(poles)
    real = poles[is_real].real
    pairs = poles[~is_real]
    if not pairs.size:  # all real (order 1): kept real, as the pairing then is
        return real
    upper, lower = pairs[pairs.imag > 0], pairs[pairs.imag < 0]
    if upper.size != lower.size:
        raise ValueError("butter_lowpass: a complex pole without its conjugate")
    return np.concatenate(((upper + lower.conj()) / 2, real))


def steady_state(sos: np.ndarray) -> np.ndarray:
    """The sections' state (sections, 2) in steady state at a unit input, each section's
    scaled by the DC gain of those before it (``scipy.signal.sosfilt_zi``)."""
    zi = np.empty((len(sos), 2))
    scale = 1.0
    for s, (b, a) in enumerate(zip(sos[:, :3], sos[:, 3:])):
        if a[0] != 1.0:
            raise ValueError("steady_state: each section's a[0] must be 1")
        # Direct form II transposed: zi = A^T zi + (b[1:] - a[1:] b0), A the companion of a.
        companion_t = np.array([[-a[1] / 1.0, 1.0], [-a[2] / 1.0, 0.0]])
        zi[s] = scale * np.linalg.solve(np.eye(2) - companion_t, b[1:] - a[1:] * b[0])
        scale *= np.sum(b) / np.sum(a)
    return zi


def response(sos: np.ndarray, f_hz: list[float], fs: float) -> np.ndarray:
    """The filter's complex response at the frequencies ``f_hz`` (``scipy.signal.sosfreqz``)."""
    w = 2 * math.pi * np.atleast_1d(np.asarray(f_hz, dtype=np.float64)) / fs
    z_inv = np.exp(-1j * w)
    h = 1.0
    for row in sos:
        # In place from the second section on: numpy's in-place complex product can round
        # differently from the out-of-place one (it takes another loop), and scipy's is in place.
        h *= _horner(row[:3], z_inv) / _horner(row[3:], z_inv)
    return h


def _horner(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """c[0] + c[1] x + c[2] x^2, by Horner's rule from the highest power."""
    out = np.broadcast_to(np.asarray(c[-1], dtype=np.complex128), x.shape)
    for coefficient in c[-2::-1]:
        out = coefficient + out * x
    return out

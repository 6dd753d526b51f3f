"""The readout's Butterworth filters without scipy.signal: their design as second-order
sections, their steady state and their response at given frequencies.

Every run needs these before its first sample, and ``import scipy.signal`` takes 1.5-2 s
(scipy 1.17, most of it scipy.stats and numpy.f2py, which a run never uses): in a sweep,
that import was most of the time before the first run could start. The steps are the
textbook ones, each done with the numpy operation scipy.signal uses for it, in its order, so
the results carry the same bits as ``scipy.signal.butter(..., fs=fs, output="sos")``
(low-pass and band-pass), ``sosfilt_zi`` and ``sosfreqz`` (``tests/test_readout.py``
compares them bit for bit, scipy.signal being the reference there):

- the analog prototype's poles on the unit circle, moved to the pre-warped corner (or band),
  mapped by the bilinear transform; the zeros at infinity go to z = -1 (and, for a band-pass,
  those at the origin to z = +1);
- sections: the pole nearest the unit circle goes last, with its conjugate (or, if it is
  real, the real pole nearest the unit circle) and the two zeros nearest it; an odd count is
  padded with a pole and a zero at 0. The gain goes into the first section;
- the steady state of each section at a unit input solves (I - A^T) zi = b[1:] - a[1:] b0,
  scaled by the DC gain of the sections before it (the sections' a[0] must be 1, as the
  designs' are; scipy would normalise).
"""

from __future__ import annotations

import math
import operator

import numpy as np

# A pole is real when its imaginary part is within this of its modulus (scipy's tolerance).
REAL_TOLERANCE = 100 * np.finfo(float).eps


def butter_lowpass(order: int, cutoff_hz: float, fs: float) -> np.ndarray:
    """Digital Butterworth low-pass of ``order`` with its -3 dB corner at ``cutoff_hz``,
    sampled at ``fs``, as an (sections, 6) array of second-order sections [b, a]."""
    warped, prototype = _prewarped(order, [cutoff_hz], fs), _prototype(order)
    wo = float(warped[0])
    analog, gain = wo * prototype, 1.0 * wo**order
    return _bilinear_sections(np.zeros(0), analog, gain)


def butter_bandpass(order: int, low_hz: float, high_hz: float, fs: float) -> np.ndarray:
    """Digital Butterworth band-pass of ``order`` (2 x order poles) between its -3 dB edges
    ``low_hz`` and ``high_hz``, sampled at ``fs``, as second-order sections."""
    if not low_hz < high_hz:
        raise ValueError(f"butter_bandpass: the lower edge {low_hz} Hz must lie below the upper {high_hz} Hz")
    warped, prototype = _prewarped(order, [low_hz, high_hz], fs), _prototype(order)
    bw, wo = float(warped[1] - warped[0]), float(np.sqrt(warped[0] * warped[1]))
    # The low-pass prototype shifted from baseband to +-wo; its zeros at infinity half to 0.
    poles = prototype * bw / 2
    poles = np.concatenate((poles + np.sqrt(poles**2 - wo**2), poles - np.sqrt(poles**2 - wo**2)))
    zeros = np.zeros(order, dtype=complex)
    return _bilinear_sections(zeros, poles, 1.0 * bw**order)


def _prewarped(order: int, edges_hz: list[float], fs: float) -> np.ndarray:
    """The edges (rad/s) of the analog design that the bilinear map (fs = 2) takes to them."""
    if operator.index(order) < 1:
        raise ValueError(f"Butterworth: the order must be at least 1, got {order}")
    # One corner is a 0-d array, two a 1-d one, as scipy has them (numpy may take another
    # loop for another shape).
    edges = [float(f) for f in edges_hz]
    wn = np.asarray(edges[0] if len(edges) == 1 else edges, dtype=np.float64) / (fs / 2)
    if not np.all((wn > 0) & (wn < 1)):
        raise ValueError(f"Butterworth: the edges must lie in (0, fs/2), got {edges} Hz at fs={fs}")
    return np.atleast_1d(4.0 * np.tan(np.pi * wn / 2.0))


def _prototype(order: int) -> np.ndarray:
    """The analog prototype's poles: ``order`` evenly spaced on the left unit half circle."""
    m = np.arange(-order + 1, order, 2, dtype=np.float64)
    return -np.exp(1j * np.pi * m / (2 * order))


def _bilinear_sections(zeros: np.ndarray, poles: np.ndarray, gain: float) -> np.ndarray:
    """The analog design's digital twin by the bilinear map (fs = 2), as sections: the
    poles and zeros mapped, the zeros at infinity to z = -1, the gain compensated."""
    degree = poles.size - zeros.size
    gain = gain * np.real(np.prod(4.0 - zeros) / np.prod(4.0 - poles))
    poles = (4.0 + poles) / (4.0 - poles)
    zeros = np.concatenate(((4.0 + zeros) / (4.0 - zeros), -np.ones(degree)))
    return _paired_sections(zeros.real, poles, gain)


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
        if np.isreal(p1):  # its mate: the real pole nearest the unit circle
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
    """One pole of each conjugate pair (averaged with its mate), by real part (those with
    nearly the same real part by |imag|), then the real poles, ascending."""
    poles = poles[np.lexsort((np.abs(poles.imag), poles.real))]
    is_real = np.abs(poles.imag) <= REAL_TOLERANCE * np.abs(poles)
    real = poles[is_real].real
    pairs = poles[~is_real]
    if not pairs.size:  # all real (order 1): kept real, as the pairing then is
        return real
    upper, lower = pairs[pairs.imag > 0], pairs[pairs.imag < 0]
    if upper.size != lower.size:
        raise ValueError("Butterworth: a complex pole without its conjugate")
    # Runs of real parts equal to round-off are ordered by |imag| in both halves.
    same = np.diff(upper.real) <= REAL_TOLERANCE * np.abs(upper[:-1])
    edges = np.diff(np.concatenate(([0], same, [0])))
    for start, stop in zip(np.flatnonzero(edges > 0), np.flatnonzero(edges < 0) + 1):
        for half in (upper[start:stop], lower[start:stop]):
            half[...] = half[np.lexsort([np.abs(half.imag)])]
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
        companion_t = np.array([[-a[1], 1.0], [-a[2], 0.0]])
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

"""The precession angle of the orbit (eq. 11) and its filters.

All pieces work on chunks with explicit carried state, so a 100 s run is processed with
bounded memory and gives the same numbers as one pass.

The Butterworth filters are designed by ``filters`` and run by the compiled ``_readout``,
with the bits scipy.signal gives, and eq. 11 with its unwrapping is one compiled pass: a run
imports no scipy.signal, which takes 1.5-2 s (scipy 1.17), most of what a sweep's workers
spent before their first run. ``orbit_angle`` is eq. 11 in numpy (the start-up fit's, on one
state); ``tests/reference_readout.py`` has the numpy unwrapper the compiled pass is tested
against.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import _readout, filters


def orbit_angle(x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray, w0: float) -> np.ndarray:
    """Inclination of the ellipse through (x, y, vx, vy) at frequency w0, eq. 11 (rad, wrapped).

    ``0.5 atan2(2 (w0^2 x y + vx vy), w0^2 (x^2 - y^2) + (vx^2 - vy^2))``, each operation in
    that order (the same bits as the expression written out), in three buffers rather than a
    temporary per operation: at 200 kHz these are the readout's largest arrays.
    """
    scalar = np.ndim(x) == 0  # one state (the start-up fit's)
    x, y, vx, vy = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, vx, vy))
    w2 = w0 * w0
    den, scratch, tmp = np.multiply(x, x), np.multiply(y, y), np.empty(x.shape)
    den -= scratch
    den *= w2
    np.multiply(vx, vx, out=scratch)
    scratch -= np.multiply(vy, vy, out=tmp)
    den += scratch
    num = np.multiply(x, w2, out=scratch)
    num *= y
    num += np.multiply(vx, vy, out=tmp)
    num *= 2.0
    phi = np.arctan2(num, den, out=num)
    phi *= 0.5
    return phi[0] if scalar else phi


class UnwrappedOrbitAngle:
    """Eq. 11 on a run's states, unwrapped across chunks (rad), in one compiled pass over
    each chunk (``_readout``).

    The unwrapped angle is the raw one plus an integer number of half turns, counted in
    integers, so the result is bit-identical however the states are cut into chunks. It has
    the bits of ``orbit_angle`` then the numpy unwrapper of ``tests/reference_readout.py``,
    for float64 states and ``w0`` where numpy's arctan2 is libm's (x86-64 without AVX-512;
    this pass takes libm's atan2 on every CPU)."""

    NO_CARRIER = np.zeros(0)

    def __init__(self) -> None:
        self.started, self.last_raw, self.turns = False, 0.0, 0

    def __call__(self, x, y, vx, vy, w0: float | np.ndarray) -> np.ndarray:
        """The angle at each sample; ``w0`` (rad/s) a constant or one value per sample."""
        per_sample = np.ndim(w0) != 0
        carrier = np.ascontiguousarray(w0, dtype=float) if per_sample else self.NO_CARRIER
        states = (np.ascontiguousarray(a, dtype=float) for a in (x, y, vx, vy))
        phi, self.last_raw, self.turns = _readout.orbit_angle_unwrapped(
            *states, carrier, 0.0 if per_sample else float(w0), self.started, self.last_raw, self.turns
        )
        self.started = self.started or phi.size > 0
        return phi


def wrap_half_turn_deg(angle_deg: float) -> float:
    """An angle of eq. 11 (defined modulo 180 deg) on its branch in (-90, 90] deg.

    Eq. 11 gives the inclination of an ellipse, which is the same orbit after half a turn:
    an unwrapped angle carries an arbitrary number of half turns (where the unwrapping
    started, the start-up turn of the estimate), which this takes out.
    """
    return angle_deg - 180.0 * math.ceil((angle_deg - 90.0) / 180.0)


class LagLine:
    """The true angle ``delay`` samples back, across chunks (the lag compensation).

    Called with a chunk's true angles, it returns ``first``, the first sample of the chunk
    that has a truth ``delay`` samples earlier (0 once the run is ``delay`` samples old), and
    those earlier truths for samples ``first`` on.
    """

    def __init__(self, delay: int) -> None:
        self.delay = delay
        self.tail = np.zeros(0)

    def __call__(self, truth: np.ndarray) -> tuple[int, np.ndarray]:
        if not self.delay:
            return 0, truth
        full = np.concatenate([self.tail, truth])
        first = max(0, self.delay - self.tail.size)
        lo = first + self.tail.size - self.delay
        earlier = full[lo : lo + max(truth.size - first, 0)]
        self.tail = full[-self.delay :]
        return first, earlier


@functools.lru_cache(maxsize=32)
def lowpass(order: int, cutoff_hz: float, fs: float) -> np.ndarray:
    """Digital Butterworth low-pass as second-order sections (cached: sweeps reuse it), the
    bits of ``scipy.signal.butter(order, cutoff_hz, fs=fs, output="sos")``."""
    return filters.butter_lowpass(order, cutoff_hz, fs)


def dc_group_delay(sos: np.ndarray, fs: float) -> float:
    """Group delay of the filter at DC (s): the lag the paper shifts the output by.

    Near DC the phase is -2 pi f tau, so tau is read off the phase at a frequency far
    below the corner (group_delay itself is singular at exactly 0 Hz for these filters).
    Cached by the design's values: every run of a sweep asks it of the same filter.
    """
    return _dc_group_delay(sos.tobytes(), len(sos), fs)


@functools.lru_cache(maxsize=32)
def _dc_group_delay(sos: bytes, sections: int, fs: float) -> float:
    f = 1e-4 * fs / 2
    h = filters.response(np.frombuffer(sos).reshape(sections, 6), [f], fs)
    return float(-np.angle(h[0]) / (2 * np.pi * f))


def steady_state(sos: np.ndarray) -> np.ndarray:
    """``scipy.signal.sosfilt_zi(sos)``, read-only, cached by the design's values: the
    filter's state in steady state at a unit input, which every run starts its filters from."""
    return _steady_state(sos.tobytes(), len(sos))


@functools.lru_cache(maxsize=32)
def _steady_state(sos: bytes, sections: int) -> np.ndarray:
    zi = filters.steady_state(np.frombuffer(sos).reshape(sections, 6))
    zi.setflags(write=False)
    return zi


@functools.lru_cache(maxsize=32)
def bandpass(order: int, center_hz: float, half_width_hz: float, fs: float) -> np.ndarray:
    """Butterworth band-pass around the drive frequency (the paper's Fig. 13 flow), the
    bits of ``scipy.signal.butter(order, [lo, hi], btype="bandpass", fs=fs, output="sos")``."""
    return filters.butter_bandpass(order, center_hz - half_width_hz, center_hz + half_width_hz, fs)


def group_delay_at(sos: np.ndarray, f_hz: float, fs: float) -> float:
    """Group delay of the filter at f (s), from the slope of its unwrapped phase."""
    df = 1e-3 * f_hz
    h = filters.response(sos, [f_hz - df, f_hz + df], fs)
    dphi = np.angle(h[1] / h[0])
    return float(-dphi / (2 * np.pi * 2 * df))


def sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.sosfilt(sos, x, zi=zi)`` for one signal, bit for bit (``_readout``,
    compiled), for any real input: the output and the final state."""
    return _readout.sosfilt(*(np.ascontiguousarray(a, dtype=float) for a in (sos, x, zi)))


class CausalFilter:
    """sosfilt with its state carried across chunks, started at rest on the first sample."""

    def __init__(self, sos: np.ndarray) -> None:
        # A copy: the design is cached and shared, never handed out to mutate.
        self.sos = np.array(sos, dtype=float, order="C")
        self.zi: np.ndarray | None = None

    def __call__(self, u: np.ndarray) -> np.ndarray:
        if u.size == 0:
            return u
        if self.zi is None:
            # Start in steady state at the first value, as a sensor switched on would settle
            # (a band-pass has no DC gain, so this is a start at rest for it).
            self.zi = steady_state(self.sos) * u[0]
        y, self.zi = sosfilt(self.sos, u, self.zi)
        return y


def zero_phase_padding(sos: np.ndarray) -> int:
    """The samples scipy's ``sosfiltfilt`` pads a signal with at each end (its default)."""
    return 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))


def zero_phase(sos: np.ndarray, u: np.ndarray, start: int = 0) -> np.ndarray:
    """Offline, zero-phase version of the same filter (a reference, not a sensor), from sample
    ``start`` on: ``scipy.signal.sosfiltfilt(sos, u)[start:]``, bit for bit, its steps
    written out (odd extension, forward pass from rest at the first value, backward pass from
    rest at the last) so that the backward pass stops at ``start``: a recursive filter's
    output at a sample depends only on what it has seen, and what is scored starts there.
    """
    edge = zero_phase_padding(sos)
    if u.size <= edge:
        raise ValueError(f"zero_phase: {u.size} samples, the filter needs more than {edge}")
    ext = np.concatenate((2 * u[0] - u[edge:0:-1], u, 2 * u[-1] - u[-2 : -(edge + 2) : -1]))
    zi = steady_state(np.asarray(sos, dtype=float))
    forward, _ = sosfilt(sos, ext, zi * ext[0])
    # Backward from the extension's end down to sample ``start`` (at ``start + edge`` in ext).
    backward, _ = sosfilt(sos, forward[: start + edge - 1 : -1], zi * forward[-1])
    return backward[edge:][::-1]

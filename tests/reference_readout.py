"""The numpy unwrapper of eq. 11's angle: the reference ``angle.UnwrappedOrbitAngle`` (one
compiled pass) is tested against, after ``angle.orbit_angle``; the readout's before that
pass."""

from __future__ import annotations

import numpy as np

# Beyond this many jumps in a chunk the unwrapper counts half turns sample by sample.
MAX_SEGMENTS = 64


class Unwrapper:
    """Unwraps an angle of period pi across chunks.

    The unwrapped angle is the raw one plus an integer number of half turns, counted in
    integers, so the result is bit-identical however the signal is cut into chunks.
    """

    def __init__(self) -> None:
        self.last_raw: float | None = None
        self.turns = 0

    def __call__(self, phi: np.ndarray) -> np.ndarray:
        if phi.size == 0:
            return phi
        prev = phi[0] if self.last_raw is None else self.last_raw
        steps = np.diff(phi, prepend=prev)
        # Only a step of pi/4 or more can be a jump (rint(step / pi) != 0 needs pi/2; NaN is
        # kept, as the count it gives): a chunk has a few, so the count
        # is piecewise constant and added segment by segment, the same bits as adding
        # pi * count sample by sample.
        at = np.flatnonzero(~(np.abs(steps) < 0.25 * np.pi))
        jumps = np.rint(steps[at] / np.pi).astype(np.int64)
        at, jumps = at[jumps != 0], jumps[jumps != 0]
        self.last_raw = float(phi[-1])
        if at.size > MAX_SEGMENTS:  # an orbit on the branch cut: the count sample by sample
            counted = np.zeros(phi.size, dtype=np.int64)
            counted[at] = jumps
            turns = self.turns - np.cumsum(counted)
            self.turns = int(turns[-1])
            return phi + np.pi * turns
        counts = self.turns - np.cumsum(jumps)
        out = np.empty_like(phi)
        for a, b, count in zip([0, *at], [*at, phi.size], [self.turns, *counts]):
            np.add(phi[a:b], np.pi * count, out=out[a:b])
        self.turns = int(counts[-1]) if counts.size else self.turns
        return out

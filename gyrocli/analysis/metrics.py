"""Streaming statistics over time windows, and the names of the reported metrics."""

from __future__ import annotations

import math
from collections.abc import Callable
from collections.abc import Set as AbstractSet

import numpy as np

PARAM_NAMES = ("m", "kxx", "kyy", "kxy", "dxx", "dyy", "dxy")
STATE_NAMES = ("x_um", "y_um", "vx_um_s", "vy_um_s")
# The order a run reports its metrics in (``gyro run`` prints them so); others follow these.
METRIC_ORDER = (
    "status",
    "angle_error_std_deg",
    "angle_error_std_uncompensated_deg",
    "angle_error_std_zero_phase_deg",
    "angle_error_max_deg",
    "angle_offset_deg",
    "rate_integration_error_max_deg",
    "omega_error_std_dps",
    "param_rel_error",
    "state_error_std",
    "converged",
    "convergence_time_s",
    "startup_fit_rms_um_s",
    "startup_fit_taken",
    "park_turn_deg",
    "resets",
    "first_reset_s",
    "lag_s",
    "steps",
    "diverged_at_s",
    "kernel_seconds",
    "wall_seconds",
)


# What a WindowStats accumulates beyond the count and the mean (``WindowStats.keep``).
SPREAD, POWER, EXTREMES = "spread", "power", "extremes"
EVERYTHING = frozenset((SPREAD, POWER, EXTREMES))


class WindowStats:
    """Count, mean, variance, sum of squares, min and max of the samples whose time falls in
    [t0, t1].

    Sample k is at time k/fs, so a window is a range of sample indices and a chunk is
    selected by slicing. Chunks are merged with Chan's parallel update, so the result does
    not depend on how a run was cut into chunks (to round-off).

    ``keep`` says what is accumulated beyond the count and the mean: ``"spread"`` (the
    variance: ``std``), ``"power"`` (the sum of squares: ``rms``), ``"extremes"`` (min, max
    and the first sample: ``max_abs_about_mean``, ``max_abs_about_first``). Each is a pass or
    two over the window at the full sample rate, so a consumer keeps only what it reports;
    asking for one not kept is an error.
    """

    def __init__(self, t0: float, t1: float, fs: float, keep: AbstractSet[str] = EVERYTHING) -> None:
        self.t0, self.t1 = t0, t1
        self.keep = frozenset(keep)
        if not self.keep <= EVERYTHING:
            raise ValueError(f"keep: unknown {sorted(self.keep - EVERYTHING)}")
        # A relative guard so that a window edge on a sample instant includes that sample.
        self.i0 = math.ceil(t0 * fs * (1 - 1e-12))
        self.i1 = math.floor(t1 * fs * (1 + 1e-12))
        self.n = 0
        self.mean = 0.0
        self.m2 = 0.0
        self.sumsq = 0.0
        self.min = math.inf
        self.max = -math.inf
        self.first: float | None = None

    def add(self, k0: int, v: np.ndarray) -> None:
        """Add samples k0 .. k0 + len(v) - 1."""
        lo, hi = max(self.i0 - k0, 0), min(self.i1 - k0 + 1, v.size)
        if hi <= lo:
            return
        x = v[lo:hi]
        # A diverging run's samples overflow the squares: its statistics are inf, without warnings.
        with np.errstate(over="ignore", invalid="ignore"):
            self._add(x)

    def _add(self, x: np.ndarray) -> None:
        if self.first is None:
            self.first = float(x[0])
        n_b = x.size
        mean_b = float(x.mean())
        n = self.n + n_b
        delta = mean_b - self.mean
        self.mean += delta * n_b / n
        if SPREAD in self.keep:
            d = x - mean_b
            # Pairwise summation, not BLAS dot: the result must not depend on the thread count.
            m2_b = float(np.multiply(d, d, out=d).sum())
            self.m2 += m2_b + delta * delta * self.n * n_b / n
        self.n = n
        if POWER in self.keep:
            self.sumsq += float(np.square(x).sum())
        if EXTREMES in self.keep:
            self.min = min(self.min, float(x.min()))
            self.max = max(self.max, float(x.max()))

    def _kept(self, what: str) -> None:
        if what not in self.keep:
            raise ValueError(f"WindowStats: {what!r} was not kept (keep: {sorted(self.keep)})")

    def slice(self, k0: int, n: int) -> slice:
        """The part of a chunk of n samples starting at k0 that falls in the window."""
        return slice(max(self.i0 - k0, 0), max(min(self.i1 - k0 + 1, n), 0))

    @property
    def std(self) -> float:
        self._kept(SPREAD)
        return math.sqrt(self.m2 / self.n) if self.n else math.nan

    @property
    def rms(self) -> float:
        self._kept(POWER)
        return math.sqrt(self.sumsq / self.n) if self.n else math.nan

    @property
    def max_abs_about_mean(self) -> float:
        self._kept(EXTREMES)
        return max(self.max - self.mean, self.mean - self.min) if self.n else math.nan

    @property
    def max_abs_about_first(self) -> float:
        self._kept(EXTREMES)
        if not self.n or self.first is None:
            return math.nan
        return max(abs(self.max - self.first), abs(self.min - self.first))


def add_computed(stats: list[WindowStats], k0: int, n: int, values: Callable[[slice], np.ndarray]) -> None:
    """Add samples k0 .. k0 + n - 1 to several statistics, computing only the samples that
    fall in one of their windows (``values(s)``: the chunk's samples ``s``, a slice of
    range(n)): a window of half a run costs half the arithmetic, none outside it."""
    parts = [s for s in (w.slice(k0, n) for w in stats) if s.start < s.stop]
    if not parts:
        return
    span = slice(min(s.start for s in parts), max(s.stop for s in parts))
    v = values(span)
    for w in stats:
        w.add(k0 + span.start, v)


def finite_or_none(value: float) -> float | None:
    """JSON has no NaN: a metric that could not be computed is null."""
    return None if value is None or not math.isfinite(value) else float(value)


def flatten(metrics: dict, prefix: str = "") -> dict[str, float | int | str | None]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (for HDF5 attributes and comparisons)."""
    out: dict = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out

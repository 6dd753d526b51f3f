"""Streaming statistics over time windows, and the names of the reported metrics."""

from __future__ import annotations

import math

import numpy as np

PARAM_NAMES = ("m", "kxx", "kyy", "kxy", "dxx", "dyy", "dxy")
STATE_NAMES = ("x_um", "y_um", "vx_um_s", "vy_um_s")


class WindowStats:
    """Count, mean, variance, min and max of the samples whose time falls in [t0, t1].

    Chunks are merged with Chan's parallel update, so the result does not depend on how a
    run was cut into chunks (to round-off).
    """

    def __init__(self, t0: float, t1: float) -> None:
        self.t0, self.t1 = t0, t1
        self.n = 0
        self.mean = 0.0
        self.m2 = 0.0
        self.sumsq = 0.0
        self.min = math.inf
        self.max = -math.inf
        self.first: float | None = None

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        sel = (t >= self.t0) & (t <= self.t1)
        if not sel.any():
            return
        x = v[sel]
        if self.first is None:
            self.first = float(x[0])
        n_b = x.size
        mean_b = float(x.mean())
        m2_b = float(((x - mean_b) ** 2).sum())
        n = self.n + n_b
        delta = mean_b - self.mean
        self.mean += delta * n_b / n
        self.m2 += m2_b + delta * delta * self.n * n_b / n
        self.n = n
        self.sumsq += float((x * x).sum())
        self.min = min(self.min, float(x.min()))
        self.max = max(self.max, float(x.max()))

    @property
    def std(self) -> float:
        return math.sqrt(self.m2 / self.n) if self.n else math.nan

    @property
    def rms(self) -> float:
        return math.sqrt(self.sumsq / self.n) if self.n else math.nan

    @property
    def max_abs_about_mean(self) -> float:
        return max(self.max - self.mean, self.mean - self.min) if self.n else math.nan

    @property
    def max_abs_about_first(self) -> float:
        if not self.n or self.first is None:
            return math.nan
        return max(abs(self.max - self.first), abs(self.min - self.first))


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

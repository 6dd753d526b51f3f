"""Exogenous signals, sampled ahead of the kernel: rate profile, excitation, noise.

The kernel sees only arrays, so every profile shape (a table from a file included) costs it
nothing. Times are built from integer indices so that a run done in chunks evaluates the
signals at bit-identical instants.
"""

from __future__ import annotations

import numpy as np

from ..scenario import (
    RateChirp,
    RateConstant,
    RatePaper,
    RateSine,
    RateStep,
    RateTable,
    Scenario,
    ScenarioError,
)
from ..scenario.rate_table import load_rate_table


def half_step_times(scenario: Scenario, k0: int, n: int) -> np.ndarray:
    """Instants t0 + j h/2, j = 0 .. 2 n sub, of samples k0 .. k0+n (s)."""
    sub = scenario.simulation.substeps
    half = 0.5 / (scenario.simulation.sample_rate * sub)
    j = np.arange(2 * k0 * sub, 2 * (k0 + n) * sub + 1, dtype=np.float64)
    return j * half


def rate(scenario: Scenario, t: np.ndarray) -> np.ndarray:
    """True angular rate Omega(t) (rad/s); zero before ``rate.start_s``."""
    r = scenario.rate
    out = np.zeros_like(t)
    # Times are sorted: only the part after the start is evaluated at all.
    i0 = int(np.searchsorted(t, r.start_s, side="left")) if r.start_s > 0 else 0
    t = t[i0:]
    if t.size == 0:
        return out
    if isinstance(r, (RatePaper, RateSine)):
        offset = getattr(r, "offset_dps", 0.0)
        dps = offset + r.amplitude_dps * np.sin(2 * np.pi * r.frequency_hz * t)
    elif isinstance(r, (RateConstant, RateStep)):
        dps = np.full_like(t, r.value_dps)
    elif isinstance(r, RateChirp):
        ts = t - r.start_s
        span = max(scenario.simulation.duration - r.start_s, 1e-12)
        # Linear chirp: phase is the integral of the instantaneous frequency.
        phase = 2 * np.pi * (r.f0_hz * ts + 0.5 * (r.f1_hz - r.f0_hz) / span * ts**2)
        dps = r.amplitude_dps * np.sin(phase)
    elif isinstance(r, RateTable):
        tt, vv = load_rate_table(r.file)
        dps = np.interp(t, tt, vv)
    else:  # pragma: no cover - the discriminated union admits nothing else
        raise ScenarioError(f"rate.kind: unknown {r.kind!r}")
    out[i0:] = np.deg2rad(dps)
    return out


def excitation(scenario: Scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """beta_x(t), beta_y(t) (N)."""
    x, y = scenario.excitation.x, scenario.excitation.y
    bx = _tone(x.amplitude_n, x.frequency_hz, x.phase_deg, t)
    # The paper drives both axes with the same tone: compute it once.
    by = (
        bx
        if (x.amplitude_n, x.frequency_hz, x.phase_deg) == (y.amplitude_n, y.frequency_hz, y.phase_deg)
        else _tone(y.amplitude_n, y.frequency_hz, y.phase_deg, t)
    )
    return bx, by


def _tone(amplitude: float, frequency: float, phase_deg: float, t: np.ndarray) -> np.ndarray:
    if amplitude == 0.0:
        return np.zeros_like(t)
    # In place: these arrays are the largest temporaries of a run.
    out = np.multiply(t, 2 * np.pi * frequency)
    out += np.deg2rad(phase_deg)
    np.sin(out, out=out)
    out *= amplitude
    return out


def exogenous(scenario: Scenario, k0: int, n: int) -> np.ndarray:
    """The kernel's ``exo`` array for samples k0 .. k0+n: columns Omega, beta_x, beta_y."""
    t = half_step_times(scenario, k0, n)
    exo = np.empty((t.size, 3))
    exo[:, 0] = rate(scenario, t)
    exo[:, 1], exo[:, 2] = excitation(scenario, t)
    return exo


def noise_stream(seed: int | np.random.SeedSequence) -> np.random.Generator:
    """The run's own noise generator; a SeedSequence keeps sweep runs independent."""
    return np.random.default_rng(seed)


def draw_noise(rng: np.random.Generator, sigma: float, n: int, out: np.ndarray | None = None) -> np.ndarray:
    """Measurement noise of n samples, two axes, held per sample by the kernel (drawn into
    ``out``, a C-ordered (n, 2) array, if given: the same numbers)."""
    noise = rng.standard_normal((n, 2)) if out is None else rng.standard_normal(out=out)
    noise *= sigma
    return noise

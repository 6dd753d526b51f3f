"""What the lockstep tests of both observer families share (``test_batch.py``,
``test_ekf_batch.py``): a short run's kernel inputs, the run stepped alone and in a batch, and
the comparisons, all bit for bit."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from conftest import short_scenario

from gyrocli.kernel import _core
from gyrocli.kernel import layout as L
from gyrocli.pipeline.signals import draw_noise, exogenous, noise_stream

N = 1500  # samples per kernel call
TIMING = ("wall_seconds", "kernel_seconds")


class Lockstep:
    """One observer family's kernel: ``inputs(sc)`` gives (record, state, carried), the third
    Gamma or the EKF's covariance; ``step`` and ``batch_step`` name the ``_core`` functions
    that advance one run and a batch (looked up at each call)."""

    def __init__(self, base: dict, inputs: Callable, step: str, batch_step: str) -> None:
        self.base, self.inputs, self.step, self.batch_step = base, inputs, step, batch_step

    def one_run(self, overrides: dict, seed: int) -> tuple:
        """A run's kernel inputs: record, state, carried, exo, noise."""
        overrides = dict(overrides)
        carousel = overrides.pop("carousel", None)
        sc = short_scenario(**self.base, **overrides)
        p, state, carried = self.inputs(sc)
        if carousel is not None:  # the kernel's carousel in any mode (the scenario allows it continuous only)
            p["carousel"], p["carousel_end"], p["carousel_fade"] = carousel
        exo = exogenous(sc, 0, N)
        noise = draw_noise(noise_stream(seed), sc.noise.per_sample(sc.simulation.sample_rate), N)
        return p, state, carried, exo, noise

    def alone(self, run: tuple) -> tuple:
        p, state, carried, exo, noise = (np.array(a, copy=True) for a in run)
        trace = np.empty((N, L.NT), order="F")
        status, steps, _ = getattr(_core, self.step)(p, exo, noise, state, carried, trace, 1)
        return status, steps, state, carried, trace[:steps]

    def batch(self, runs: list[tuple], block: int) -> list[tuple]:
        p = np.empty(len(runs), dtype=_core.PARAMS_DTYPE)
        for b, run in enumerate(runs):
            p[b] = run[0]
        state, carried, exo, noise = (np.stack([run[i] for run in runs]) for i in range(1, 5))
        trace = np.empty((len(runs), L.NT, N)).transpose(0, 2, 1)
        status, steps, _ = getattr(_core, self.batch_step)(p, exo, noise, state, carried, trace, 1, block)
        return [(status[b], steps[b], state[b], carried[b], trace[b, : steps[b]]) for b in range(len(runs))]


def assert_same(got: tuple, want: tuple) -> None:
    assert (int(got[0]), int(got[1])) == (want[0], want[1])
    for a, b in zip(got[2:], want[2:]):
        assert np.array_equal(a, b, equal_nan=True)


def same_result(got, want) -> None:
    """Two RunResults equal bit for bit, timing aside."""
    assert got.status == want.status and got.steps == want.steps
    assert {k: v for k, v in got.metrics.items() if k not in TIMING} == {
        k: v for k, v in want.metrics.items() if k not in TIMING
    }
    assert got.traces.keys() == want.traces.keys()
    for key in want.traces:
        assert np.array_equal(got.traces[key], want.traces[key], equal_nan=True), key
    assert np.array_equal(got.final_state, want.final_state, equal_nan=True)
    assert np.array_equal(got.final_gamma, want.final_gamma, equal_nan=True)


def flat(record: dict) -> tuple:
    """A sweep record without its timing and output folder."""
    metrics = {k: v for k, v in record["metrics"].items() if k not in (*TIMING, "output")}
    return record["run"], record["seed"], record["status"], record["error"], metrics

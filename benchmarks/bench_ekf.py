"""Time the EKF kernel (``gyrocli.kernel._core.simulate_ekf``) on the paper's case.

Usage::

    python benchmarks/bench_ekf.py [--steps N] [--repeats R] [--ref-steps N]
                                   [--batch-steps N] [--rounds R]

Runs ``configs/paper.yaml`` with ``observer.kind: ekf`` (its default settings) for ``--steps``
samples, once without a trace and once recording every sample, for the 13-state filter (the
default) and the 12-state one, best of ``--repeats`` by the kernel's own clock; the
Lyapunov kernel (``_core.simulate``) on the same samples for comparison; and the plain-NumPy
reference (``tests/reference_ekf.py``) on ``--ref-steps`` samples. The target is at most
1000 ns per step.

Then the runs in lockstep (``_core.simulate_ekf_batch``): blocks of 1, 2, 4 and 8 runs of the
paper's case (seeds 1 .. 8, no trace) for ``--batch-steps`` samples, timed by the thread's CPU
time (the kernel runs in the calling thread), best of ``--rounds`` rounds in which every width
runs once, the widths' order turning from round to round: a machine whose speed drifts over
minutes (a shared VM) slows every width alike. Printed: ns per run-sample, runs of 1 s (the
paper's length) per second per core, and the speedup against a block of one, which is one run
at a time (``simulate_ekf``). The target is at least 2x.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.yaml"
REFERENCE = ROOT / "tests" / "reference_ekf.py"


def load_reference():
    """Import ``tests/reference_ekf.py`` by path (``tests`` is not a package)."""
    spec = importlib.util.spec_from_file_location("reference_ekf", REFERENCE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def inputs(n, overrides):
    """EKF and Lyapunov kernel inputs for the first ``n`` samples of the paper's case.

    Parameters
    ----------
    n : int
        Samples.
    overrides : dict
        Dotted scenario overrides on top of ``observer.kind: ekf``.

    Returns
    -------
    ekf, lyapunov : tuple
        ``(p, exo, noise, state, cov)`` and ``(p, exo, noise, state, gamma)``.
    """
    from gyrocli.kernel.ekf_inputs import ekf_kernel_inputs
    from gyrocli.kernel.inputs import kernel_inputs
    from gyrocli.pipeline import signals
    from gyrocli.scenario import load_scenario

    sc = load_scenario(PAPER, {"observer.kind": "ekf", **overrides})[0]
    exo = signals.exogenous(sc, 0, n)
    noise = signals.draw_noise(np.random.default_rng(sc.seed), sc.noise.sigma, n)
    p, state, cov = ekf_kernel_inputs(sc)
    pl, statel, gamma = kernel_inputs(sc)
    return (p, exo, noise, state, cov), (pl, exo, noise, statel, gamma)


def best_of(fn, args, record, repeats, nt):
    """Best kernel time over ``repeats`` runs on fresh copies; returns (seconds, status, steps)."""
    p, exo, noise, state0, carried0 = args
    best = math.inf
    for _ in range(repeats):
        trace = np.empty((noise.shape[0] if record else 0, nt), order="F")
        status, steps, seconds = fn(p, exo, noise, state0.copy(), carried0.copy(), trace, 1)
        best = min(best, seconds)
    return best, status, steps


WIDTHS = (1, 2, 4, 8)


def batch_inputs(n, count):
    """Inputs of ``count`` EKF runs of the paper's case (seeds 1 .. count) for ``n`` samples,
    stacked for ``_core.simulate_ekf_batch``: (p, exo, noise, state, cov)."""
    from gyrocli.kernel import _core
    from gyrocli.kernel.ekf_inputs import ekf_kernel_inputs
    from gyrocli.pipeline import signals
    from gyrocli.scenario import load_scenario

    sc = load_scenario(PAPER, {"observer.kind": "ekf"})[0]
    p1, state, cov = ekf_kernel_inputs(sc)
    p = np.empty(count, dtype=_core.PARAMS_DTYPE)
    p[:] = p1
    exo = signals.exogenous(sc, 0, n)
    per_sample = sc.noise.per_sample(sc.simulation.sample_rate)
    seeds = range(1, count + 1)
    noise = np.stack([signals.draw_noise(signals.noise_stream(s), per_sample, n) for s in seeds])
    exo = np.broadcast_to(exo, (count, *exo.shape))  # one rate profile, read in place
    return p, exo, noise, np.tile(state, (count, 1)), np.tile(cov, (count, 1))


def time_blocks(n, rounds, nt):
    """Best thread CPU time per run-sample (ns) of each block width, over interleaved rounds.

    Returns
    -------
    dict
        ``{width: ns per run-sample}``.
    """
    from gyrocli.kernel import _core

    p, exo, noise, state0, cov0 = batch_inputs(n, max(WIDTHS))
    best = dict.fromkeys(WIDTHS, math.inf)
    for r in range(rounds):
        for w in WIDTHS[r % len(WIDTHS) :] + WIDTHS[: r % len(WIDTHS)]:
            state, cov, trace = state0[:w].copy(), cov0[:w].copy(), np.empty((w, 0, nt))
            t0 = time.thread_time()
            status, steps, _ = _core.simulate_ekf_batch(p[:w], exo[:w], noise[:w], state, cov, trace, 1, w)
            seconds = time.thread_time() - t0
            if not (np.all(status == 0) and np.all(steps == n)):
                raise RuntimeError(f"a run of the block of {w} stopped: status {status}, steps {steps}")
            best[w] = min(best[w], 1e9 * seconds / (w * n))
    return best


def main(argv=None):
    """Run the benchmark and print the table.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200_000, help="samples per kernel run")
    ap.add_argument("--repeats", type=int, default=5, help="best of this many runs")
    ap.add_argument("--ref-steps", type=int, default=300, help="samples for the NumPy reference")
    ap.add_argument("--batch-steps", type=int, default=20_000, help="samples per run of the lockstep blocks")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds of the lockstep blocks")
    args = ap.parse_args(argv)

    from gyrocli.kernel import _core
    from gyrocli.kernel import layout as L

    rows = []
    for label, overrides in (("EKF 13-state", {}), ("EKF 12-state", {"observer.ekf.rate_derivative": False})):
        ekf, lyap = inputs(args.steps, overrides)
        for record in (False, True):
            secs, status, steps = best_of(_core.simulate_ekf, ekf, record, args.repeats, L.NT)
            rows.append((f"{label}, {'full trace' if record else 'no trace'}", secs, status, steps))
    for record in (False, True):
        secs, status, steps = best_of(_core.simulate, lyap, record, args.repeats, L.NT)
        rows.append((f"Lyapunov, {'full trace' if record else 'no trace'}", secs, status, steps))

    ref = load_reference()
    p, exo, noise, state, cov = inputs(args.ref_steps, {})[0]
    t0 = time.perf_counter()
    status, steps, _ = ref.reference_simulate_ekf(p, exo, noise, state.copy(), cov.copy())
    rows.append(("NumPy reference", time.perf_counter() - t0, status, steps))

    print(
        f"paper case, {args.steps} samples, best of {args.repeats} (reference: one run of {args.ref_steps})"
    )
    print(f"{'implementation':<28} {'ns/step':>10} {'status':>7} {'steps':>8}")
    for label, secs, status, steps in rows:
        print(f"{label:<28} {1e9 * secs / steps:10.1f} {status:7d} {steps:8d}")
    ekf_ns = 1e9 * rows[0][1] / rows[0][3]
    print(
        f"EKF 13-state, no trace: {ekf_ns:.0f} ns/step "
        f"({'within' if ekf_ns <= 1000 else 'above'} the 1000 ns target)"
    )

    per_run = time_blocks(args.batch_steps, args.rounds, L.NT)
    samples_per_run = 200_000  # the paper's case: 1 s at 200 kHz
    print()
    print(
        f"EKF in lockstep (simulate_ekf_batch), paper case, {args.batch_steps} samples a run, "
        f"thread CPU time, best of {args.rounds} interleaved rounds"
    )
    print(f"{'block':>5} {'ns/run-sample':>14} {'runs/s/core (1 s)':>18} {'speedup':>8}")
    for w, ns in per_run.items():
        print(f"{w:5d} {ns:14.1f} {1e9 / (ns * samples_per_run):18.2f} {per_run[1] / ns:7.2f}x")
    top = max(per_run, key=lambda w: per_run[1] / per_run[w])
    print(
        f"best: blocks of {top}, {per_run[1] / per_run[top]:.2f}x one run at a time "
        f"({'meets' if per_run[1] / per_run[top] >= 2 else 'below'} the 2x target)"
    )


if __name__ == "__main__":
    main()

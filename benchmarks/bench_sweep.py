"""Sweep throughput, its overheads and the kernel's speed on the paper's case (1 s, 200 k steps, traces off).

    python benchmarks/bench_sweep.py [--runs 24] [--rounds 3] [--batches 1,2,4,8,16] [--skip-dask]
    python benchmarks/bench_sweep.py --kernel-only

0. The machine: CPU model, clock and SIMD width from ``/proc/cpuinfo``, the load average before
   and after (the machine may be shared: figures taken under load are marked so).
1. The kernel per core, batch sizes 1, 2, 4, 8, 16 (``_core.simulate_batch``, a Monte Carlo
   over seeds of the paper's case, ``--kernel-samples`` samples, best of ``--rounds`` by this
   thread's CPU time, so time the scheduler gives other processes is not counted): ns per run
   and sample, what that makes in runs/s per core for the 1 s run, and the arithmetic rate,
   GFLOP/s, against the core's peak. The floating-point operations of a sample are counted
   from the step (``gyrocli/kernel/lanes_step.h``, :func:`flops_per_sample`); the peak is the
   clock times the doubles per vector times two vector pipes times two for FMA (Zen 2/3,
   Skylake and later have two FMA pipes per core), from the CPU's flags; beside it the peak
   of what the kernel may issue, without FMA (bit-identity forbids contraction), AVX2 at most.
2. Per-run overhead beyond the kernel, in ms per run beside the kernel's own: first in this
   process by thread CPU time (:func:`pipeline_report`: what a sweep's task does for 16 seeds,
   validation, kernel inputs, signals, noise, readout, window statistics, zero-phase reference,
   the metrics-only file, each part timed in the same runs, one run at a time and in each
   batch size, interleaved), then from the 1-worker sweeps' records (:func:`overhead`, one run
   per task and the largest batch): each run is :func:`gyrocli.batch.execute.execute` (or its
   share of ``execute_batch``) in a worker process; the overhead is its time minus the
   kernel's own ``kernel_seconds``, relative to the kernel.
3. Throughput of local processes, 1 and 2 workers, in ``run_sweep``'s default batches of 8
   runs a task, over ``--runs`` seeds. "steady" counts the runs after the first wave over the
   time they took (no pool start-up); "end to end" includes start-up. Scaling efficiency =
   rate(2) / (2 rate(1)). Then 1 worker with the runs sent ``--batches`` at a time
   (``run_sweep(batch=...)``: simulated in lockstep), end to end, against one at a time.
4. Dask LocalCluster (2 worker processes, 1 thread each): start-up, throughput, and the
   overhead per run against the process pool, ``workers * (1/rate_dask - 1/rate_pool)``.

All executors and batch sizes must give bit-identical metrics (timing aside); the script
counts differences.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from gyrocli.analysis.metrics import flatten
from gyrocli.batch.sweep import DEFAULT_BATCH, load_sweep, run_sweep
from gyrocli.kernel import _core
from gyrocli.kernel import layout as L
from gyrocli.kernel.inputs import kernel_inputs
from gyrocli.pipeline.signals import draw_noise, exogenous, noise_stream
from gyrocli.scenario import load_scenario, scenario_yaml

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "configs" / "paper.yaml"
TIMING = ("wall_seconds", "kernel_seconds", "output")


# 10 ms runs (2000 steps): what is left of a run's time is mostly the executor's own cost.
TINY = {
    "simulation.duration": 0.01,
    "rate.start_s": 0.002,
    "metrics.angle_window": [0.005, 0.01],
    "metrics.param_window": [0.005, 0.01],
    "metrics.state_window": [0.005, 0.01],
}


def flops_per_sample(sub: int = 1) -> int:
    """Floating-point operations (add, subtract, multiply, divide; negations, copies and
    comparisons not counted) of one sample of the paper's case, counted from ``lanes_step.h``:
    continuous control, velocity measured, the filtered regressor on the augmented error,
    least-squares gain, no carousel, no detector."""
    stage = (
        21
        + 2  # eq. 5 on the estimates (1/m-hat, two rows of 10), plus beta
        + 24  # the plant, eq. 1: two rows of 12
        + 4
        + 32  # the innovation; the observer, eqs. 3-4 (2 + 2 + 14 + 14)
        + 18  # the regressors, scaled and masked
        + 9 * 30  # nine copies of the error dynamics: eight regressor filters, the augmented error
        + 8 * 9  # q_hat_j = th_j / s_j and the sums psi^T q_hat, Z q_hat
        + 4
        + 8 * 5  # the augmented error; r = Z^T W e
        + 2 * 64
        + 8  # th' = S Gamma r
    )
    combine = 13 * L.S_CLOCK  # RK4's three stage points (2 each) and its final sum (7), per entry
    omega_dot = 12  # Omega' at the three instants
    gamma_update = 532  # Gamma Z^T (256), M, its inverse, the fading (60), M^-1 G^T (48), the update (168)
    return sub * (4 * stage + combine + omega_dot) + gamma_update + 3  # + reading, clock


def cpu() -> dict:
    """Model, clock (GHz), doubles per vector, FMA and the estimated peak (GFLOP/s per core)."""
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""

    def field(name: str) -> str:
        m = re.search(rf"^{name}\s*:\s*(.*)$", text, re.M)
        return m.group(1) if m else ""

    flags = set(field("flags").split())
    ghz = float(field("cpu MHz") or 0.0) / 1e3
    width = 8 if "avx512f" in flags else 4 if "avx2" in flags else 2
    fma = 2 if "fma" in flags else 1
    return {
        "model": field("model name") or "unknown",
        "ghz": ghz,
        "width": width,
        "fma": fma == 2,
        "peak": ghz * width * 2 * fma,  # two vector pipes per core
        # What the kernel's code can issue: no FMA (bit-identity forbids contraction), and the
        # AVX2 build where the CPU has it, else the baseline x86-64 build's SSE2.
        "kernel_peak": ghz * min(width, 4) * 2,
        "baseline_peak": ghz * 2 * 2,
    }


def load_note() -> str:
    one, five, _ = os.getloadavg()
    cores = os.cpu_count() or 1
    note = f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {cores} cores"
    return note + (" - the machine was busy: figures are pessimistic" if one > 0.5 * cores else "")


def kernel_inputs_of(batch: int, n: int) -> tuple:
    """``batch`` seeds of the paper's case, the first n samples, as simulate_batch takes them."""
    sc = load_scenario(PAPER)[0]
    p, state, gamma = kernel_inputs(sc)
    records = np.empty(batch, dtype=_core.PARAMS_DTYPE)
    records[:] = p
    exo = np.broadcast_to(exogenous(sc, 0, n), (batch, 2 * n * sc.simulation.substeps + 1, 3))
    sigma = sc.noise.per_sample(sc.simulation.sample_rate)
    noise = np.stack([draw_noise(noise_stream(seed), sigma, n) for seed in range(batch)])
    return records, exo, noise, np.tile(state, (batch, 1)), np.tile(gamma, (batch, 1))


def time_kernel(batch: int, n: int, rounds: int, block: int) -> float:
    """Best thread-CPU seconds per run and sample of simulate_batch, recording the full trace
    as the pipeline does."""
    best = float("inf")
    for _ in range(rounds):
        records, exo, noise, state, gamma = kernel_inputs_of(batch, n)
        trace = np.empty((batch, L.NT, n)).transpose(0, 2, 1)
        t0 = time.thread_time()
        status, _, _ = _core.simulate_batch(records, exo, noise, state, gamma, trace, 1, block)
        best = min(best, (time.thread_time() - t0) / (batch * n))
        assert not status.any(), "the paper's case diverged"
    return best


def kernel_report(batches: list[int], n: int, rounds: int) -> None:
    info = cpu()
    flops = flops_per_sample()
    sim = load_scenario(PAPER)[0].simulation
    samples = int(round(sim.duration * sim.sample_rate))
    print(
        f"CPU: {info['model']}, {info['ghz']:.2f} GHz, {info['width']} doubles per vector"
        f"{', FMA' if info['fma'] else ''}: peak {info['peak']:.1f} GFLOP/s per core "
        f"; without FMA, which bit-identity forbids: {info['kernel_peak']:.1f} (AVX2), "
        f"{info['baseline_peak']:.1f} (baseline x86-64, SSE2); {load_note()}"
    )
    print(f"kernel, paper's case, {flops} flop per sample (counted from the step), {n} samples:")
    widths = [w for w in (1, 2, 4, 8) if w <= max(batches)]
    for batch in batches:
        cells = []
        for block in widths:
            if block > batch:
                continue
            s = time_kernel(batch, n, rounds, block)
            gflops = flops / s / 1e9
            cells.append(
                f"block {block}: {s * 1e9:5.0f} ns = {1 / (s * samples):5.2f} runs/s/core, "
                f"{gflops:4.2f} GFLOP/s ({gflops / info['peak']:.0%} of peak, "
                f"{gflops / info['kernel_peak']:.0%} without FMA)"
            )
        print(f"  batch {batch:2d} | " + " | ".join(cells))
    print(f"  (the default block is {_core.DEFAULT_BLOCK}; {load_note()})")


# The parts of a run beyond the kernel, each timed by wrapping these callables (module path,
# class if any, attribute): what ``execute`` does around the kernel for one task of a sweep.
PARTS = {
    "kernel": [("gyrocli.kernel._core", "simulate"), ("gyrocli.kernel._core", "simulate_batch")],
    "validation": [("gyrocli.batch.execute", "build_scenario")],
    "kernel inputs": [("gyrocli.pipeline.chunks:Kernel", "__init__")],
    "signals at RK4 half-steps": [("gyrocli.pipeline.chunks", "exogenous")],
    "true angle": [
        ("gyrocli.pipeline.chunks:ChunkSignals", "truth"),
        ("gyrocli.pipeline.chunks", "sampled_truth"),
    ],
    "noise": [("gyrocli.pipeline.chunks", "draw_noise")],
    "readout (eq. 11, unwrap, causal filter)": [("gyrocli.pipeline.consumers:AngleReadout", "add")],
    "angle error windows": [("gyrocli.pipeline.consumers:AngleErrors", "add")],
    "zero-phase reference": [("gyrocli.pipeline.consumers:ZeroPhaseReference", "finish")],
    "estimate errors, convergence": [("gyrocli.pipeline.consumers:EstimateErrors", "add")],
    "metrics-only run file": [("gyrocli.storage.runfile", "write_run")],
}


class PartClock:
    """Thread CPU time spent in each part (``PARTS``), exclusive of the parts it calls, while
    the callables are wrapped (``with PartClock() as clock``)."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PARTS, 0.0)
        self._inner: list[float] = []
        self._saved: list[tuple] = []

    def __enter__(self) -> PartClock:
        for label, targets in PARTS.items():
            for where, name in targets:
                module, _, cls = where.partition(":")
                owner = importlib.import_module(module)
                owner = getattr(owner, cls, None) if cls else owner
                original = getattr(owner, name, None)
                if original is None:  # a part the code measured does not have (an older version)
                    continue
                self._saved.append((owner, name, original))
                setattr(owner, name, self._timed(label, original))
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, original in reversed(self._saved):
            setattr(owner, name, original)

    def _timed(self, label: str, f):
        def timed(*args, **kwargs):
            t0 = time.thread_time()
            self._inner.append(0.0)
            try:
                return f(*args, **kwargs)
            finally:
                spent = time.thread_time() - t0
                self.seconds[label] += spent - self._inner.pop()
                if self._inner:
                    self._inner[-1] += spent

        return timed


def paper_tasks(folder: Path, runs: int) -> list[dict]:
    """``runs`` seeds of the paper's case, traces off, as a sweep sends them to ``execute``."""
    doc = yaml.safe_load(scenario_yaml(load_scenario(PAPER, {"output.traces": False})[0]))
    return [
        {"index": i, "scenario": {**doc, "seed": i + 1}, "path": str(folder / f"{i}.h5")} for i in range(runs)
    ]


def time_parts(tasks: list[dict], batch: int) -> dict[str, float]:
    """CPU seconds per run of each part and in all (``total``), ``tasks`` done ``batch`` at a
    time (1: ``execute`` for each; more: ``execute_batch`` for each group, in lockstep)."""
    from gyrocli.batch.execute import execute, execute_batch

    with PartClock() as clock:
        t0 = time.thread_time()
        if batch == 1:
            for task in tasks:
                execute(task)
        else:
            for i in range(0, len(tasks), batch):
                execute_batch(tasks[i : i + batch])
        total = time.thread_time() - t0
    return {**{k: v / len(tasks) for k, v in clock.seconds.items()}, "total": total / len(tasks)}


def pipeline_report(runs: int, rounds: int, batches: list[int]) -> None:
    """CPU ms per run in this process of what a sweep's task does (validate the scenario,
    kernel inputs, signals, noise, the consumers, the metrics-only HDF5 file) for the paper's
    case with traces off, one run at a time (``execute``) and in batches (``execute_batch``):
    the kernel's own time beside each part of the rest, timed in the same runs
    (``PartClock``), the modes interleaved in each round, each figure the best of ``rounds``."""
    modes = [1, *(b for b in batches if 1 < b <= runs)]
    best: dict[int, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tasks = paper_tasks(Path(tmp), runs)
        time_parts(tasks[:1], 1)  # imports, caches
        for _ in range(rounds):
            for batch in modes:
                got = time_parts(tasks, batch)
                best[batch] = {k: min(v, best.get(batch, got)[k]) for k, v in got.items()}
    names = {b: "alone" if b == 1 else f"batch {b}" for b in modes}
    print(f"pipeline in one process, paper case traces off, CPU ms per run ({runs} runs, best of {rounds}):")
    print(f"  {'':40s}" + "".join(f"{names[b]:>9s}" for b in modes))
    for row in [*PARTS, "rest (glue, arrays)", "beyond the kernel", "total"]:
        cells = []
        for b in modes:
            t = best[b]
            beyond = t["total"] - t["kernel"]
            rest = beyond - sum(t[k] for k in PARTS if k != "kernel")
            cells.append({"rest (glue, arrays)": rest, "beyond the kernel": beyond}.get(row, t.get(row)))
        print(f"  {row:40s}" + "".join(f"{c * 1e3:9.1f}" for c in cells))
    ratio = "; ".join(f"{names[b]} {(t['total'] - t['kernel']) / t['kernel']:.0%}" for b, t in best.items())
    print(f"  beyond the kernel / the kernel: {ratio} (target <= 30 %); {load_note()}")


def sweep_file(folder: Path, runs: int, name: str = "bench", overrides: dict | None = None) -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"base": str(PAPER), "set": overrides or {}, "seeds": runs, "seed": 1}))
    return path


def overhead(runs: list[dict], label: str) -> None:
    """Per-run overhead from a sweep's own records (worker processes, one BLAS thread, wall
    clock): the kernel's ``kernel_seconds``, the rest of ``simulate.run`` (``wall_seconds``;
    in a batch each run's share) and validation + file (``task_seconds``)."""
    kernel = statistics.median(r["metrics"]["kernel_seconds"] for r in runs)
    wall = statistics.median(r["metrics"]["wall_seconds"] for r in runs)
    task = statistics.median(r["task_seconds"] for r in runs)
    print(
        f"per run from the sweep's records ({label}, median of {len(runs)}): kernel "
        f"{kernel * 1e3:.1f} ms, beyond it {(task - kernel) * 1e3:.1f} ms = {(task - kernel) / kernel:.0%} "
        f"of the kernel (the rest of simulate.run {(wall - kernel) * 1e3:.1f} ms, validation + "
        f"file {(task - wall) * 1e3:.1f} ms)"
    )


def timed(sw, out: Path, **kw) -> tuple[float, float, list]:
    stamps: list[float] = []
    t0 = time.perf_counter()
    res = run_sweep(sw, out, on_result=lambda rec, i, n: stamps.append(time.perf_counter()), **kw)
    total = time.perf_counter() - t0
    workers = kw.get("workers", 1)
    steady = (len(stamps) - workers) / max(stamps[-1] - stamps[workers - 1], 1e-9)
    return len(stamps) / total, steady, res.runs


def differences(a: list[dict], b: list[dict]) -> int:
    fa = [flatten_stable(r["metrics"]) for r in a]
    fb = [flatten_stable(r["metrics"]) for r in b]
    return sum(x[k] != y[k] for x, y in zip(fa, fb) for k in x)


def flatten_stable(metrics: dict) -> dict:
    return {k: v for k, v in flatten(metrics).items() if k not in TIMING}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24, help="runs per throughput measurement")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds; best kept")
    ap.add_argument("--batches", default="1,2,4,8,16", help="batch sizes, comma-separated")
    ap.add_argument("--kernel-samples", type=int, default=20_000, help="samples per kernel timing")
    ap.add_argument("--kernel-only", action="store_true", help="only part 1")
    ap.add_argument("--skip-dask", action="store_true")
    opts = ap.parse_args()
    batches = [int(b) for b in opts.batches.split(",")]
    kernel_report(batches, opts.kernel_samples, opts.rounds)
    if opts.kernel_only:
        return
    pipeline_report(16, opts.rounds, batches)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sw = load_sweep(sweep_file(tmp, opts.runs))
        tiny = load_sweep(sweep_file(tmp, 200, "tiny", TINY))
        best: dict[str, tuple[float, float, list]] = {}

        def keep(label: str, result: tuple[float, float, list], end_to_end: bool = False) -> None:
            k = 0 if end_to_end else 1
            if label not in best or result[k] > best[label][k]:
                best[label] = result

        cluster = client = None
        start = stop = 0.0
        if not opts.skip_dask:
            from distributed import Client, LocalCluster

            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
            client = Client(cluster)
            start = time.perf_counter() - t0
        try:
            # Rounds interleave the executors; the best of each is kept, so that a burst of
            # load from elsewhere on the machine does not decide the comparison.
            for k in range(opts.rounds):
                keep("w1", timed(sw, tmp / f"w1-{k}", workers=1))
                keep("w2", timed(sw, tmp / f"w2-{k}", workers=2))
                for b in batches:
                    keep(f"b{b}", timed(sw, tmp / f"b{b}-{k}", workers=1, batch=b), end_to_end=True)
                keep("tiny-w2", timed(tiny, tmp / f"tiny-w2-{k}", workers=2))
                if client is not None:
                    keep("dask", timed(sw, tmp / f"dask-{k}", workers=2, scheduler=client))
                    keep("tiny-dask", timed(tiny, tmp / f"tiny-dask-{k}", workers=2, scheduler=client))
        finally:
            if cluster is not None:
                t0 = time.perf_counter()
                client.close()
                cluster.close()
                stop = time.perf_counter() - t0

        e1, s1, r1 = best["w1"]
        e2, s2, r2 = best["w2"]
        for b in batches:
            overhead(best[f"b{b}"][2], f"1 worker, batches of {b}" if b > 1 else "1 worker, one run per task")
        print(
            f"processes (run_sweep's default batch of {DEFAULT_BATCH}), {opts.runs} runs, best of "
            f"{opts.rounds}: 1 worker {s1:.2f} runs/s "
            f"steady ({e1:.2f} end to end); 2 workers {s2:.2f} runs/s steady ({e2:.2f} end "
            "to end)"
        )
        print(
            f"  scaling efficiency 2 vs 1 worker: {s2 / (2 * s1):.0%} steady, {e2 / (2 * e1):.0%} end to end"
        )
        same = {"2 processes": differences(r1, r2)}
        for b in batches:
            if b > 1:
                eb, _, rb = best[f"b{b}"]
                same[f"batches of {b}"] = differences(r1, rb)
                rel = eb / e1
                print(f"  1 worker, batches of {b:2d}: {eb:.2f} runs/s end to end ({rel:.2f}x one at a time)")
        if "dask" in best:
            ed, sd, rd = best["dask"]
            same["Dask"] = differences(r1, rd)
            extra = 2 * (1 / sd - 1 / s2)
            print(
                f"Dask LocalCluster (2 workers): start {start:.2f} s, stop {stop:.2f} s, "
                f"{sd:.2f} runs/s steady ({ed:.2f} incl. submission)"
            )
            print(
                f"  overhead per run against the process pool: {extra * 1e3:+.1f} ms "
                f"of worker time; start-up + stop amortised over {opts.runs} runs: "
                f"{(start + stop) / opts.runs * 1e3:.0f} ms"
            )
            tp, td = best["tiny-w2"][1], best["tiny-dask"][1]
            print(
                f"  200 runs of 10 ms: process pool {tp:.1f} runs/s, Dask {td:.1f} runs/s: "
                f"Dask costs {2 * (1 / td - 1 / tp) * 1e3:+.1f} ms of worker time per run"
            )
        for label, n in same.items():
            print(f"metrics of {label} vs 1 worker: " + ("bit-identical" if not n else f"{n} values differ"))
        print(load_note())


if __name__ == "__main__":
    main()

"""Sweep throughput and overheads on the paper's case (1 s, 200 k steps, traces off).

    python benchmarks/bench_sweep.py [--runs 24] [--repeat 5] [--skip-dask]

1. Per-run overhead beyond the kernel, in this process: each run is :func:`gyrocli.sweep.execute`
   (validate the scenario, simulate, write the metrics-only HDF5 file); the overhead is its
   time minus the kernel's own ``kernel_seconds``, relative to the kernel.
2. Throughput of local processes, 1 and 2 workers: ``run_sweep`` over ``--runs`` seeds.
   "steady" counts the runs after the first wave over the time they took (no pool start-up);
   "end to end" includes start-up. Scaling efficiency = rate(2) / (2 rate(1)).
3. Dask LocalCluster (2 worker processes, 1 thread each): start-up, throughput, and the
   overhead per run against the process pool, ``workers * (1/rate_dask - 1/rate_pool)``.

All executors must give bit-identical metrics (timing aside); the script checks it.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import yaml

from gyrocli.metrics import flatten
from gyrocli.sweep import execute, load_sweep, run_sweep

ROOT = Path(__file__).resolve().parent.parent
TIMING = ("wall_seconds", "kernel_seconds", "output")


def sweep_file(folder: Path, runs: int) -> Path:
    path = folder / "bench.yaml"
    path.write_text(yaml.safe_dump({"base": str(ROOT / "configs" / "paper.yaml"),
                                    "seeds": runs, "seed": 1}))
    return path


def overhead(sw, folder: Path, repeat: int) -> None:
    task = {"index": 0, "scenario": sw.runs[0].scenario, "path": str(folder / "one.h5")}
    execute(task)  # warm-up: imports, filter design caches
    rows = []
    for _ in range(repeat):
        res = execute(task)
        m = res["metrics"]
        rows.append((m["kernel_seconds"], m["wall_seconds"], res["task_seconds"]))
    kernel, wall, total = (statistics.median(c) for c in zip(*rows))
    print(f"per run (median of {repeat}): kernel {kernel * 1e3:.1f} ms, simulate.run "
          f"{wall * 1e3:.1f} ms, execute (validate + run + write) {total * 1e3:.1f} ms")
    print(f"  overhead beyond the kernel: {(total - kernel) * 1e3:.1f} ms = "
          f"{(total - kernel) / kernel:.0%} of the kernel (inside run: "
          f"{(wall - kernel) / kernel:.0%}; validation + file: {(total - wall) / kernel:.0%})")


def timed(sw, out: Path, **kw) -> tuple[float, float, list]:
    stamps: list[float] = []
    t0 = time.perf_counter()
    res = run_sweep(sw, out, on_result=lambda rec, i, n: stamps.append(time.perf_counter()),
                    **kw)
    total = time.perf_counter() - t0
    workers = kw.get("workers", 1)
    steady = (len(stamps) - workers) / (stamps[-1] - stamps[workers - 1])
    return len(stamps) / total, steady, [flatten_stable(r["metrics"]) for r in res.runs]


def flatten_stable(metrics: dict) -> dict:
    return {k: v for k, v in flatten(metrics).items() if k not in TIMING}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24, help="runs per throughput measurement")
    ap.add_argument("--repeat", type=int, default=5, help="repeats of the overhead measurement")
    ap.add_argument("--skip-dask", action="store_true")
    opts = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sw = load_sweep(sweep_file(tmp, opts.runs))
        overhead(sw, tmp, opts.repeat)

        e1, s1, m1 = timed(sw, tmp / "w1", workers=1)
        e2, s2, m2 = timed(sw, tmp / "w2", workers=2)
        assert m1 == m2, "1 and 2 workers differ"
        print(f"processes, {opts.runs} runs: 1 worker {s1:.2f} runs/s steady ({e1:.2f} end to "
              f"end); 2 workers {s2:.2f} runs/s steady ({e2:.2f} end to end)")
        print(f"  scaling efficiency 2 vs 1 worker: {s2 / (2 * s1):.0%} steady, "
              f"{e2 / (2 * e1):.0%} end to end")

        if not opts.skip_dask:
            from distributed import Client, LocalCluster

            t0 = time.perf_counter()
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster, Client(cluster) as client:
                start = time.perf_counter() - t0
                ed, sd, md = timed(sw, tmp / "dask", workers=2, scheduler=client)
            stop = time.perf_counter() - t0 - start
            assert md == m1, "Dask differs from the process pool"
            extra = 2 * (1 / sd - 1 / s2)
            print(f"Dask LocalCluster (2 workers): start {start:.2f} s, stop {stop:.2f} s, "
                  f"{sd:.2f} runs/s steady ({ed:.2f} incl. submission)")
            print(f"  overhead per run against the process pool: {extra * 1e3:+.1f} ms "
                  f"of worker time; start-up + stop amortised over {opts.runs} runs: "
                  f"{(start + stop) / opts.runs * 1e3:.0f} ms")
        print("metrics bit-identical across executors: yes")


if __name__ == "__main__":
    main()

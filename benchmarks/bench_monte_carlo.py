"""A Monte Carlo of the paper's case as a user runs it: wall time per run of ``gyro sweep``.

    python benchmarks/bench_monte_carlo.py [--seeds 64] [--rounds 3] [--workers 1,2]
                                           [--before /path/to/other-venv/bin/gyro]

Times ``gyro sweep`` of ``configs/paper.yaml`` with ``output.traces: false`` over ``--seeds``
seeds (1 s runs, 200 k samples each), end to end as a process (start-up, scheduling, the
per-run files and the summary included), for each worker count, and prints the wall time per
run and the runs/s. With ``--before`` (the ``gyro`` of another install, e.g. a checkout of
an earlier commit in its own venv) both installs run the same sweep in alternating order,
round by round (this machine's speed drifts by up to 2x over minutes: only interleaved
figures compare), and the script prints the speed-up per round and of the medians, and checks
that both installs' summaries are equal bit for bit (``gyro compare --rtol 0``). Scaling
efficiency is rate(2 workers) / (2 rate(1 worker)). The load average before and after is
printed: figures taken while other work ran are pessimistic.

Each sweep's time is also split in two, an estimate from its records (``summary.csv``): the
workers' time per run (the mean ``task_seconds`` of the runs that finished: validation,
simulation and file, in the worker; each worker's warm-up in its first batch included) and
the rest, the "fixed part": the wall time minus the runs' share of it (seeds x that /
workers), taken round by round. The rest is what the workers did not spend on runs: the
start-up (the worker server's imports), scheduling, a worker idle at the end, and the
sweep's own bookkeeping and summary (which grow slowly with the runs). If that rest is
nearly fixed, a sweep of thousands of runs is paced by the workers' time per run, and the
scaling of that time (per run on 1 worker over per run on 2) is the scaling it sees; a
64-run sweep pays the rest too.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "configs" / "paper.yaml"


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


def sweep_seconds(gyro: str, sweep: Path, out: Path, workers: int) -> tuple[float, float]:
    """The sweep's wall time and its runs' mean time in a worker (s)."""
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    done = subprocess.run(
        [gyro, "sweep", str(sweep), "-o", str(out), "--workers", str(workers)],
        capture_output=True,
        text=True,
    )
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        sys.exit(f"{gyro} sweep failed ({done.returncode}): {done.stderr.strip()[-300:]}")
    with open(out / "summary.csv", newline="") as f:
        finished = [row for row in csv.DictReader(f) if row["status"] in ("ok", "diverged")]
    tasks = [float(row["task_seconds"]) for row in finished]
    return seconds, statistics.fmean(tasks) if tasks else math.nan


def same_summaries(gyro: str, a: Path, b: Path) -> bool:
    done = subprocess.run([gyro, "compare", str(a), str(b), "--rtol", "0"], capture_output=True, text=True)
    return done.returncode == 0


def verdict(same: bool) -> str:
    return "bit-identical" if same else "DIFFER"


def report(times: dict, tasks: dict, installs: dict, workers: list[int], seeds: int, folder: Path) -> None:
    print("medians:")
    for (name, w), t in times.items():
        m, task = statistics.median(t), statistics.median(tasks[(name, w)])
        rest = statistics.median(wall - seeds * per_run / w for wall, per_run in zip(t, tasks[(name, w)]))
        print(
            f"  {name:6s} {w} worker(s): {m / seeds * 1e3:.0f} ms per run, {seeds / m:.2f} runs/s; "
            f"in a worker {task * 1e3:.0f} ms per run, fixed part {rest:.1f} s"
        )
    if 1 in workers and 2 in workers:
        for name in installs:
            eff = statistics.median(times[(name, 1)]) / (2 * statistics.median(times[(name, 2)]))
            print(f"  {name}: 2 workers vs 1, scaling efficiency {eff:.0%}")
            per_run = statistics.median(tasks[(name, 1)]) / statistics.median(tasks[(name, 2)])
            print(f"  {name}: 2 workers vs 1, scaling of the workers' time per run {per_run:.0%}")
    here = installs["this"]
    if "before" in installs:
        for w in workers:
            per_round = ", ".join(f"{b / a:.2f}" for a, b in zip(times[("this", w)], times[("before", w)]))
            speedup = statistics.median(times[("before", w)]) / statistics.median(times[("this", w)])
            print(f"  speed-up this/before, {w} worker(s): {speedup:.2f}x, medians (rounds {per_round})")
            task = statistics.median(tasks[("before", w)]) / statistics.median(tasks[("this", w)])
            print(f"  speed-up this/before of the workers' time per run, {w} worker(s): {task:.2f}x")
            same = same_summaries(here, folder / f"this-{w}", folder / f"before-{w}")
            print(f"  summaries of this and before, {w} worker(s): {verdict(same)}")
    if len(workers) > 1:
        same = same_summaries(here, folder / f"this-{workers[0]}", folder / f"this-{workers[-1]}")
        print(f"  summaries, {workers[0]} vs {workers[-1]} workers: {verdict(same)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workers", default="1,2", help="worker counts, comma-separated")
    ap.add_argument("--before", help="the gyro executable of the install to compare with")
    args = ap.parse_args()
    installs = {"this": str(Path(sys.executable).with_name("gyro"))}
    if args.before:
        installs["before"] = args.before
    workers = [int(w) for w in args.workers.split(",")]
    print(f"gyro sweep of configs/paper.yaml, traces off, {args.seeds} seeds; {load()}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sweep = folder / "mc.yaml"
        sweep.write_text(f"base: {PAPER}\nset: {{output.traces: false}}\nseeds: {args.seeds}\nseed: 1\n")
        times: dict[tuple[str, int], list[float]] = {}
        tasks: dict[tuple[str, int], list[float]] = {}
        for r in range(args.rounds):
            order = list(installs) if r % 2 == 0 else list(installs)[::-1]
            for w in workers:
                for name in order:
                    s, task = sweep_seconds(installs[name], sweep, folder / f"{name}-{w}", w)
                    times.setdefault((name, w), []).append(s)
                    tasks.setdefault((name, w), []).append(task)
                    per_run = s / args.seeds * 1e3
                    print(
                        f"  round {r + 1}, {name}, {w} worker(s): {s:.1f} s = {per_run:.0f} ms per run "
                        f"(in a worker {task * 1e3:.0f} ms per run)"
                    )
        report(times, tasks, installs, workers, args.seeds, folder)
    print(f"after: {load()}")


if __name__ == "__main__":
    main()

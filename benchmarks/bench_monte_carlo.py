"""A Monte Carlo of the paper's case as a user runs it: wall time per run of ``gyro sweep``.

    python benchmarks/bench_monte_carlo.py [--seeds 64] [--small 32] [--rounds 3] [--workers 1,2]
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

Each round also times a sweep of ``--small`` seeds (0: not; the default 32 gives 1 or 2
workers the same batches of 8 runs as 64 does), so that a sweep's time splits into what it
costs whatever its size and what each run adds: per run at steady state = (T(seeds) -
T(small)) / (seeds - small), fixed = T(seeds) - seeds x that (start-up: imports, the worker
server; the summary at the end).
A sweep of thousands of runs costs its steady-state rate; one of 64 pays the fixed part too.
"""

from __future__ import annotations

import argparse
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


def sweep_seconds(gyro: str, sweep: Path, out: Path, workers: int) -> float:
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
    return seconds


def same_summaries(gyro: str, a: Path, b: Path) -> bool:
    done = subprocess.run([gyro, "compare", str(a), str(b), "--rtol", "0"], capture_output=True, text=True)
    return done.returncode == 0


def verdict(same: bool) -> str:
    return "bit-identical" if same else "DIFFER"


def steady(times: dict, name: str, w: int, seeds: int, small: int) -> tuple[float, float]:
    """Per run at steady state and the fixed part (s), from the medians of both sweep sizes."""
    big, little = statistics.median(times[(name, w)]), statistics.median(times[(name, w, "small")])
    per_run = (big - little) / (seeds - small)
    return per_run, big - seeds * per_run


def report(times: dict, installs: dict, workers: list[int], seeds: int, folder: Path, small: int) -> None:
    print("medians:")
    for key, t in times.items():
        if len(key) == 2:
            name, w = key
            m = statistics.median(t)
            print(f"  {name:6s} {w} worker(s): {m / seeds * 1e3:.0f} ms per run, {seeds / m:.2f} runs/s")
    if small:
        for name in installs:
            for w in workers:
                per_run, fixed = steady(times, name, w, seeds, small)
                print(
                    f"  {name:6s} {w} worker(s), steady state: {per_run * 1e3:.0f} ms per run, "
                    f"{1 / per_run:.2f} runs/s; fixed part {fixed:.1f} s"
                )
    if 1 in workers and 2 in workers:
        for name in installs:
            eff = statistics.median(times[(name, 1)]) / (2 * statistics.median(times[(name, 2)]))
            print(f"  {name}: 2 workers vs 1, scaling efficiency {eff:.0%}")
            if small:
                one, two = steady(times, name, 1, seeds, small)[0], steady(times, name, 2, seeds, small)[0]
                print(f"  {name}: 2 workers vs 1 at steady state, scaling efficiency {one / (2 * two):.0%}")
    here = installs["this"]
    if "before" in installs:
        for w in workers:
            per_round = ", ".join(f"{b / a:.2f}" for a, b in zip(times[("this", w)], times[("before", w)]))
            speedup = statistics.median(times[("before", w)]) / statistics.median(times[("this", w)])
            print(f"  speed-up this/before, {w} worker(s): {speedup:.2f}x, medians (rounds {per_round})")
            if small:
                before, this = (steady(times, name, w, seeds, small)[0] for name in ("before", "this"))
                ratio = before / this
                print(f"  speed-up this/before at steady state, {w} worker(s): {ratio:.2f}x")
            same = same_summaries(here, folder / f"this-{w}", folder / f"before-{w}")
            print(f"  summaries of this and before, {w} worker(s): {verdict(same)}")
    if len(workers) > 1:
        same = same_summaries(here, folder / f"this-{workers[0]}", folder / f"this-{workers[-1]}")
        print(f"  summaries, {workers[0]} vs {workers[-1]} workers: {verdict(same)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--small", type=int, default=32, help="seeds of the small sweep (0: none)")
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
        little = folder / "mc-small.yaml"
        little.write_text(f"base: {PAPER}\nset: {{output.traces: false}}\nseeds: {args.small}\nseed: 1\n")
        times: dict[tuple[str, int], list[float]] = {}
        for r in range(args.rounds):
            order = list(installs) if r % 2 == 0 else list(installs)[::-1]
            for w in workers:
                for name in order:
                    s = sweep_seconds(installs[name], sweep, folder / f"{name}-{w}", w)
                    times.setdefault((name, w), []).append(s)
                    per_run = s / args.seeds * 1e3
                    print(f"  round {r + 1}, {name}, {w} worker(s): {s:.1f} s = {per_run:.0f} ms per run")
                    if args.small:
                        s = sweep_seconds(installs[name], little, folder / f"{name}-{w}-small", w)
                        times.setdefault((name, w, "small"), []).append(s)
                        print(f"  round {r + 1}, {name}, {w} worker(s), {args.small} seeds: {s:.1f} s")
        report(times, installs, workers, args.seeds, folder, args.small)
    print(f"after: {load()}")


if __name__ == "__main__":
    main()

"""Time the paper's case on the compiled kernel of two gyrocli installs, interleaved.

Usage::

    python benchmarks/compare_installs.py --old /path/to/old-venv/bin/python \
        [--new /path/to/new-venv/bin/python] [--rounds 7] [--scenario configs/paper.yaml]

Each install runs in a worker process of its own (its interpreter, started with ``-P`` in a
temporary folder, so that no source tree shadows the installed package). Both workers build the
same inputs once, with their own code, from the same scenario file (``kernel_inputs``, the
rate and excitation, the noise of the scenario's seed), then time ``_core.simulate`` over the
whole run with a trace recorded at every sample, as ``gyro run`` steps it. The rounds alternate
which install goes first (old-new, new-old, ...), and each run is timed by the thread's CPU
time (``time.thread_time``), which another process on a shared machine inflates less than the
wall clock (it still shares the caches and the core's clock); the kernel's own wall clock is
printed beside it. Printed: each install's median and minimum, the ratios of the minima (the
least disturbed runs) and of the medians, and the median and range of the per-round ratios
new/old. Both workers' final states are printed too, and their largest relative difference:
0 means the same arithmetic was timed.

Standard library only on this side; each worker needs only its install's numpy and gyrocli.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

WORKER = r"""
import json, sys, time
import numpy as np
import gyrocli
from gyrocli.kernel import _core
from gyrocli.kernel import layout as L
from gyrocli.kernel.inputs import kernel_inputs
from gyrocli.pipeline.signals import draw_noise, exogenous, noise_stream
from gyrocli.scenario import load_scenario

sc, _ = load_scenario(sys.argv[1], {})
fs = sc.simulation.sample_rate
n = int(round(sc.simulation.duration * fs))
p, state0, gamma0 = kernel_inputs(sc)
exo = exogenous(sc, 0, n)
noise = draw_noise(noise_stream(sc.seed), sc.noise.per_sample(fs), n)
trace = np.empty((n, L.NT), order="F")
print(json.dumps({"package": gyrocli.__file__, "kernel": _core.__file__, "samples": n}), flush=True)
for line in sys.stdin:
    state, gamma = state0.copy(), gamma0.copy()
    t0 = time.thread_time()
    status, done, seconds = _core.simulate(p, exo, noise, state, gamma, trace, 1)
    cpu = time.thread_time() - t0
    print(json.dumps({"cpu": cpu, "wall": seconds, "status": int(status), "done": int(done),
                      "final": [float(v) for v in state[:4]]}), flush=True)
"""


class Worker:
    """One install's worker process: started once, asked for one timed run per line."""

    def __init__(self, label: str, python: str, scenario: Path, folder: str) -> None:
        self.label = label
        cmd = [python, "-P", "-c", WORKER, str(scenario)]
        pipe = subprocess.PIPE
        self.proc = subprocess.Popen(cmd, cwd=folder, stdin=pipe, stdout=pipe, text=True)
        self.info = self._read()
        self.times: list[float] = []
        self.walls: list[float] = []
        self.final: list[float] | None = None

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"{self.label}: the worker stopped (see its error above)")
        return json.loads(line)

    def run(self) -> float:
        self.proc.stdin.write("run\n")
        self.proc.stdin.flush()
        out = self._read()
        if out["status"] != 0 or out["done"] != self.info["samples"]:
            stop = f"sample {out['done']} (status {out['status']})"
            raise SystemExit(f"{self.label}: the run stopped at {stop}")
        self.times.append(out["cpu"])
        self.walls.append(out["wall"])
        self.final = out["final"]
        return out["cpu"]

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", required=True, help="the python of the install to compare against")
    ap.add_argument("--new", default=sys.executable, help="the python of the install under test")
    ap.add_argument("--rounds", type=int, default=7, help="timed runs per install, interleaved")
    ap.add_argument("--scenario", type=Path, default=ROOT / "configs" / "paper.yaml")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        old = Worker("old", args.old, args.scenario.resolve(), folder)
        new = Worker("new", args.new, args.scenario.resolve(), folder)
        for w in (old, new):
            print(f"{w.label}: {w.info['kernel']} ({w.info['samples']} samples)")
        ratios = []
        for r in range(args.rounds):
            order = (old, new) if r % 2 == 0 else (new, old)
            times = {w.label: w.run() for w in order}
            ratios.append(times["new"] / times["old"])
            old_s, new_s = times["old"], times["new"]
            print(f"round {r + 1}: old {old_s:.4f} s, new {new_s:.4f} s, new/old {ratios[-1]:.4f}")
        for w in (old, new):
            w.close()
    for w in (old, new):
        print(
            f"{w.label}: thread CPU median {statistics.median(w.times):.4f} s, min {min(w.times):.4f} s; "
            f"kernel wall clock median {statistics.median(w.walls):.4f} s"
        )
    # Another process can only slow a run down: the minima are the least disturbed figures.
    print(
        f"new/old: ratio of minima {min(new.times) / min(old.times):.4f}, "
        f"of medians {statistics.median(new.times) / statistics.median(old.times):.4f}, "
        f"per-round median {statistics.median(ratios):.4f} [{min(ratios):.4f}, {max(ratios):.4f}]"
    )
    # The same arithmetic gives the same final state; a changed kernel differs (by how much).
    gap = max(abs(a - b) / max(abs(a), abs(b), 1e-300) for a, b in zip(old.final, new.final))
    print(f"final x, y, vx, vy: old {old.final}, new {new.final}; largest relative difference {gap:.2e}")


if __name__ == "__main__":
    main()

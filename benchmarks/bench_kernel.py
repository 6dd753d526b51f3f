"""Time the compiled kernel against plain C and the NumPy reference stepper.

Usage::

    python benchmarks/bench_kernel.py [--steps N] [--ref-steps N] [--sub S] [--case NAME]

Three implementations of the same sample step (``docs/kernel.md``) run the paper's case:

* ``gyrocli._core.simulate`` on ``--steps`` samples, once with no trace and once recording
  every sample (best of ``--repeats``, by the kernel's own clock and by the wall clock);
* ``benchmarks/step_ref.c``, compiled here with ``gcc -O3`` into a temporary directory and
  run on the same number of samples (best of ``--repeats``);
* ``tests/reference_stepper.py`` on ``--ref-steps`` samples (it takes ~0.2 ms a sample).

The paper's estimates start 20 % off, and with them the loop outgrows the 1 mm runaway limit
after ~3200 samples, far short of a benchmark's length. So the estimates start ``--offset``
(default 5 %) off instead: the arithmetic per sample is the same, and the run completes.

Only NumPy and the standard library are used.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
C_SOURCE = ROOT / "benchmarks" / "step_ref.c"
REFERENCE = ROOT / "tests" / "reference_stepper.py"

# name -> (gain_ls, filtered, meas_pos); the same names step_ref.c takes with -c.
CASES = {
    "paper": (0, 0, 0),
    "ls": (1, 0, 0),
    "ls-filtered": (1, 1, 0),
    "position": (1, 1, 1),
}


def load_reference():
    """Import ``tests/reference_stepper.py`` by path (``tests`` is not a package)."""
    spec = importlib.util.spec_from_file_location("reference_stepper", REFERENCE)
    module = importlib.util.module_from_spec(spec)
    # Registered before executing: dataclasses look their module up in sys.modules.
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def make_case(lay, n, sub, case, offset, seed=2011):
    """Paper's inputs for ``n`` samples, as in tests/test_kernel_reference.py.

    Parameters
    ----------
    lay : module
        ``gyrocli._layout``.
    n, sub : int
        Samples and RK4 sub-steps per sample.
    case : str
        Key of ``CASES``.
    offset : float
        Initial estimates are ``offset`` times the true values (Omega's estimate is 0).
    seed : int, optional
        Seed of the Gaussian measurement noise.

    Returns
    -------
    p, exo, noise, state, gamma : numpy.ndarray
        Fresh arrays in the kernel's layout.
    """
    gain_ls, filtered, meas_pos = CASES[case]
    m, kxx, kyy, kxy, dxx, dyy, dxy = 1.8e-7, 63.96, 95.92, 12.78, 3.6e-6, 4.5e-6, 3.6e-7
    w0, dt = 2.0 * math.pi * 3200.0, 5e-6
    truth = np.array([0.0, kxx / m, kyy / m, kxy / m, dxx / m, dyy / m, dxy / m, 1.0 / m])

    p = np.zeros(lay.NP)
    p[[lay.P_M, lay.P_KXX, lay.P_KYY, lay.P_KXY, lay.P_DXX, lay.P_DYY, lay.P_DXY]] = (
        m, kxx, kyy, kxy, dxx, dyy, dxy)
    p[lay.P_W0SQ] = w0**2
    gains = (2e4, 2e4, 1e8, 1e8) if meas_pos else (0.0, 0.0, 1e4, 1e4)
    p[[lay.P_G1X, lay.P_G1Y, lay.P_G2X, lay.P_G2Y]] = gains
    p[lay.P_MEAS_POS] = meas_pos
    p[lay.P_S:lay.P_S + 8] = np.r_[1000.0, truth[1:]]
    p[lay.P_MASK:lay.P_MASK + 8] = 1.0
    p[lay.P_Q] = 1e-2
    p[lay.P_WX] = p[lay.P_WY] = 1e4
    p[lay.P_GAIN_LS] = gain_ls
    p[lay.P_FILTERED] = filtered
    p[lay.P_DT] = dt
    p[lay.P_SUB] = sub
    p[lay.P_RUNAWAY] = 1e-3

    t = np.arange(2 * n * sub + 1) * (dt / sub / 2.0)
    exo = np.empty((t.size, 3))
    exo[:, 0] = math.radians(200.0) * np.sin(2.0 * math.pi * 10.0 * t)
    exo[:, 1] = exo[:, 2] = 7.27e-6 * np.sin(2.0 * math.pi * 500.0 * t)
    noise_sd = 1e-9 if meas_pos else 20e-6
    noise = noise_sd * np.random.default_rng(seed).standard_normal((n, 2))

    state = np.zeros(lay.NS)
    state[0:4] = (1e-6, 0.0, 0.0, 0.3e-6 * w0)
    state[4:8] = (0.0, 0.0, state[2], state[3])
    state[lay.S_THETA] = offset * truth
    gamma = (1e-3 * np.eye(8)).ravel()
    return p, exo, noise, state, gamma


def time_kernel(core, lay, inputs, record, repeats):
    """Best-of-``repeats`` run of the kernel; returns (kernel s, wall s, status, steps)."""
    p, exo, noise, state0, gamma0 = inputs
    rows = noise.shape[0] if record else 0
    best_kernel = best_wall = math.inf
    for _ in range(repeats):
        state, gamma = state0.copy(), gamma0.copy()
        trace = np.empty((rows, lay.NT))
        t0 = time.perf_counter()
        status, steps, seconds = core.simulate(p, exo, noise, state, gamma, trace, 1)
        wall = time.perf_counter() - t0
        best_kernel, best_wall = min(best_kernel, seconds), min(best_wall, wall)
    return best_kernel, best_wall, status, steps


def time_reference(ref, inputs):
    """One run of the NumPy reference; returns (wall s, status, steps)."""
    p, exo, noise, state, gamma = (a.copy() for a in inputs)
    t0 = time.perf_counter()
    status, steps, _ = ref.reference_simulate(p, exo, noise, state, gamma)
    return time.perf_counter() - t0, status, steps


def time_c(steps, sub, case, offset, repeats):
    """Compile step_ref.c with gcc -O3 and return best (ns/step, status, steps), or a reason."""
    gcc = shutil.which("gcc")
    if gcc is None:
        return "gcc not found"
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "step_ref"
        # Plain -O3, the flags meson.build gives the kernel, so the comparison is like for like.
        subprocess.run([gcc, "-O3", "-std=c11", "-o", str(exe), str(C_SOURCE), "-lm"],
                       check=True)
        best = None
        for _ in range(repeats):
            out = subprocess.run(
                [str(exe), "-n", str(steps), "-s", str(sub), "-c", case, "-e", repr(offset)],
                check=True, capture_output=True, text=True).stdout
            fields = dict(re.findall(r"(\w+)=(\S+)", out))
            run = (float(fields["ns_per_step"]), int(fields["status"]), int(fields["steps"]))
            if best is None or run[0] < best[0]:
                best = run
    return best


def main(argv=None):
    """Run the benchmark and print the table.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200_000, help="samples for kernel and C")
    ap.add_argument("--ref-steps", type=int, default=2000, help="samples for NumPy reference")
    ap.add_argument("--sub", type=int, default=1, help="RK4 sub-steps per sample")
    ap.add_argument("--case", choices=list(CASES), default="ls-filtered")
    ap.add_argument("--offset", type=float, default=1.05,
                    help="initial estimates / true values (paper: 1.2, diverges early)")
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = ap.parse_args(argv)

    ref = load_reference()
    lay = ref.lay
    rows = []  # (label, ns/step, wall ns/step or None, status, steps)

    try:
        import gyrocli._core as core
    except ImportError as exc:
        print(f"kernel not importable ({exc}); build/install gyrocli first", file=sys.stderr)
        core = None
    if core is not None:
        inputs = make_case(lay, args.steps, args.sub, args.case, args.offset)
        for label, record in (("kernel, no trace", False), ("kernel, full trace", True)):
            k, w, status, steps = time_kernel(core, lay, inputs, record, args.repeats)
            rows.append((label, 1e9 * k / steps, 1e9 * w / steps, status, steps))

    c = time_c(args.steps, args.sub, args.case, args.offset, args.repeats)
    if isinstance(c, str):
        print(f"C baseline skipped: {c}", file=sys.stderr)
    else:
        rows.append(("C, gcc -O3", c[0], None, c[1], c[2]))

    inputs = make_case(lay, args.ref_steps, args.sub, args.case, args.offset)
    w, status, steps = time_reference(ref, inputs)
    rows.append(("NumPy reference", 1e9 * w / steps, None, status, steps))

    print(f"case {args.case}, sub {args.sub}, estimates x{args.offset} at start, "
          f"best of {args.repeats} (reference: one run)")
    print(f"{'implementation':<20} {'ns/step':>12} {'wall ns/step':>13} {'status':>7} "
          f"{'steps':>8}")
    for label, ns, wall, status, steps in rows:
        wall_s = f"{wall:13.1f}" if wall is not None else f"{'':13}"
        print(f"{label:<20} {ns:12.1f} {wall_s} {status:7d} {steps:8d}")
        if steps < (args.ref_steps if label.startswith("NumPy") else args.steps):
            print(f"  warning: {label} stopped early (status {status}); lower --offset",
                  file=sys.stderr)

    by = {label: ns for label, ns, *_ in rows}
    if "C, gcc -O3" in by:
        for label in ("kernel, no trace", "kernel, full trace"):
            if label in by:
                print(f"{label} / C: {by[label] / by['C, gcc -O3']:.2f}")
    if "kernel, no trace" in by:
        print(f"NumPy reference / kernel, no trace: "
              f"{by['NumPy reference'] / by['kernel, no trace']:.0f}")


if __name__ == "__main__":
    main()

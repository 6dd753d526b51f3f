"""The vectorised step gives the same bits on baseline x86-64 and with AVX2.

The kernel's blocks of 4 and 8 runs are compiled twice (``gyrocli/kernel/lanes.h``: GCC's
``target_clones``), and the loader picks one by the CPU's features, so one machine only ever
runs one of them through the module. Here a small C driver includes ``lanes.h`` and is built
twice, with the AVX2 clone picked where the CPU has it and with clones disabled (the
baseline code: SSE2), and the two must step the same inputs to the same bits: every block
width and every structure flag, a thousand sub-steps, the least-squares update of Gamma and
the divergence check included.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

KERNEL = Path(__file__).resolve().parent.parent / "gyrocli" / "kernel"

DRIVER = r"""
#include <stdio.h>
#include <string.h>
#include "lanes.h"

/* A deterministic pseudo-random number in [lo, hi) (no libc rand: the same on every build). */
static unsigned long long seed = 88172645463325252ULL;
static double uniform(double lo, double hi)
{
    seed ^= seed << 13;
    seed ^= seed >> 7;
    seed ^= seed << 17;
    return lo + (hi - lo) * (double)(seed >> 11) / 9007199254740992.0;
}

#define W 8
static double Q[NQ * W], X[NS * W], G[NTHETA * NTHETA * W], I[3 * I_ROWS * W], N[2 * W];
static double wc[W], fade[W], work[5 * NS * W];
static int status[W];

static void fill(int w)
{
    int i, b;
    for (i = 0; i < NQ * w; i++) Q[i] = uniform(0.5, 1.5);
    for (b = 0; b < w; b++) Q[Q_RUNAWAY * w + b] = 10.0;
    for (i = 0; i < NS * w; i++) X[i] = uniform(-1.0, 1.0);
    for (i = 0; i < NTHETA * NTHETA * w; i++) G[i] = uniform(-0.01, 0.01);
    for (i = 0; i < NTHETA; i++)
        for (b = 0; b < w; b++) G[9 * i * w + b] = uniform(0.5, 1.0);
    for (i = 0; i < 3 * I_ROWS * w; i++) I[i] = uniform(-1.0, 1.0);
    for (i = 0; i < 2 * w; i++) N[i] = uniform(-0.1, 0.1);
    for (b = 0; b < w; b++) {
        wc[b] = b % 2 ? uniform(-1.0, 1.0) : 0.0;  /* the carousel turning in half the lanes */
        fade[b] = uniform(0.0, 1.0);
    }
}

static void dump(int w)
{
    int i;
    for (i = 0; i < NS * w; i++) printf("%a\n", X[i]);
    for (i = 0; i < NTHETA * NTHETA * w; i++) printf("%a\n", G[i]);
    for (i = 0; i < w; i++) printf("%d\n", status[i]);
}

#define STEP(w)                                                   \
    for (k = 0; k < 1000; k++) {                                  \
        if (U.gain_ls && k % 10 == 0) lanes_gamma_##w(&U, Q, X, fade, G); \
        lanes_rk4_##w(&U, Q, X, wc, I, N, G, work);               \
        lanes_check_##w(Q, X, G, status);                         \
    }

int main(void)
{
    int flags, k;
    for (flags = 0; flags < 64; flags += 7) {
        Uniform U;
        memset(&U, 0, sizeof U);
        U.meas_pos = flags & 1;
        U.centrifugal = (flags >> 1) & 1;
        U.angacc = (flags >> 2) & 1;
        U.gain_ls = (flags >> 3) & 1;
        U.filtered = (flags >> 4) & 1;
        U.aug = (flags >> 5) & 1;
        U.use_true = flags % 3 == 0;
        U.sampled = flags % 5 == 0;
        U.sub = 1;
        U.dt = 1e-3;
        U.h = 1e-3;
        fill(1); STEP(1) dump(1);
        fill(2); STEP(2) dump(2);
        fill(4); STEP(4) dump(4);
        fill(8); STEP(8) dump(8);
    }
    return 0;
}
"""


def build_and_run(tmp_path: Path, name: str, defines: list[str]) -> list[str]:
    source = tmp_path / "driver.c"
    source.write_text(DRIVER)
    exe = tmp_path / name
    # The kernel's own floating-point flags (meson.build).
    cmd = ["gcc", "-O3", "-ffp-contract=off", "-fno-trapping-math", "-Wno-psabi", "-std=c11", *defines]
    subprocess.run([*cmd, f"-I{KERNEL}", str(source), "-o", str(exe), "-lm"], check=True)
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_avx2_and_baseline_give_the_same_bits(tmp_path: Path) -> None:
    picked = build_and_run(tmp_path, "picked", [])
    baseline = build_and_run(tmp_path, "baseline", ["-DLANES_NO_CLONES"])
    assert len(picked) == len(baseline) > 10_000
    values = np.array([float.fromhex(v) for v in picked if "x" in v])
    assert np.isfinite(values).mean() > 0.5  # the inputs stayed mostly finite: a real comparison
    assert picked == baseline

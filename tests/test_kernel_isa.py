"""The vectorised steps (the paper's observer, the EKF) give the same bits on baseline x86-64
and with AVX2.

The kernel's blocks of 4 and 8 runs are compiled twice (``gyrocli/kernel/lanes.h``: GCC's
``target_clones``), and the loader picks one by the CPU's features, so one machine only ever
runs one of them through the module. Here a small C driver of ``lanes.h`` (and one of
``ekf_lanes.h``) is built twice, with the AVX2 clone picked where the CPU has it and with
clones disabled (the baseline code: SSE2), and the two must step the same inputs to the same
bits: every block width and structure flag, many sub-steps, the updates of Gamma (or the
EKF's update and propagation) and the divergence check included. An FMA-contracted build
differs in about 40 % of the values, so the comparison can fail.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

KERNEL = Path(__file__).resolve().parent.parent / "gyrocli" / "kernel"

# What both drivers start with: the standard headers and a pseudo-random source.
PRELUDE = r"""
#include <stdio.h>
#include <string.h>

/* A deterministic pseudo-random number in [lo, hi) (no libc rand: the same on every build). */
static unsigned long long seed = 88172645463325252ULL;
static double uniform(double lo, double hi)
{
    seed ^= seed << 13;
    seed ^= seed >> 7;
    seed ^= seed << 17;
    return lo + (hi - lo) * (double)(seed >> 11) / 9007199254740992.0;
}
"""

# A C driver of lanes.h: every block width, the structure flags, a thousand sub-steps with the
# update of Gamma and the check, from pseudo-random inputs.
DRIVER = r"""
#include "lanes.h"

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


# A C driver of ekf_lanes.h: every block width, both filter orders, both measurements, sampled
# and continuous, 500 samples of update, propagation, RK4 and check from pseudo-random inputs.
EKF_DRIVER = r"""
#include "ekf_lanes.h"

#define W 8
static double Q[NQ * W], EQ[NEQ * W], X[NS * W], C[NE * NE * W], I[3 * I_ROWS * W];
static double zx[W], zy[W], ux[W], uy[W], alpha[W], wc[W];
static int status[W];

static void fill(int w)
{
    int i, j, b;
    for (i = 0; i < NQ * w; i++) Q[i] = uniform(0.5, 1.5);
    for (i = 0; i < NEQ * w; i++) EQ[i] = uniform(0.5, 1.5);
    for (i = 0; i < NS * w; i++) X[i] = uniform(-1.0, 1.0);
    for (i = 0; i < NE; i++)
        for (j = 0; j < NE; j++)
            for (b = 0; b < w; b++) C[(NE * i + j) * w + b] = i == j ? uniform(0.5, 1.0) : 0.0;
    for (i = 0; i < 3 * I_ROWS * w; i++) I[i] = uniform(-1.0, 1.0);
    for (b = 0; b < w; b++) {
        Q[Q_RUNAWAY * w + b] = 10.0;
        zx[b] = uniform(-1.0, 1.0);
        zy[b] = uniform(-1.0, 1.0);
        ux[b] = uniform(-1.0, 1.0);
        uy[b] = uniform(-1.0, 1.0);
        alpha[b] = uniform(1.0, 1.01);
        wc[b] = b % 2 ? uniform(-1.0, 1.0) : 0.0;
    }
}

static void run(const Uniform* U, int n, int w)
{
    int i, k;
    fill(w);
    for (k = 0; k < 500; k++) {
        ekf_update(w, U, n, EQ, X, zx, zy, C);
        ekf_propagate(w, U, n, EQ, X, ux, uy, alpha, C);
        ekf_rk4(w, U, n, Q, X, wc, I);
        ekf_check(w, n, Q, X, C, status);
    }
    for (i = 0; i < NS * w; i++) printf("%a\n", X[i]);
    for (i = 0; i < NE * NE * w; i++) printf("%a\n", C[i]);
    for (i = 0; i < w; i++) printf("%d\n", status[i]);
}

int main(void)
{
    int flags;
    for (flags = 0; flags < 16; flags++) {
        Uniform U;
        memset(&U, 0, sizeof U);
        U.meas_pos = flags & 1;
        U.sampled = (flags >> 1) & 1;
        U.use_true = (flags >> 2) & 1;
        U.centrifugal = U.angacc = 1;
        U.sub = 1;
        U.dt = 1e-3;
        U.h = 1e-3;
        run(&U, flags & 8 ? 12 : NE, 1);
        run(&U, flags & 8 ? 12 : NE, 2);
        run(&U, flags & 8 ? 12 : NE, 4);
        run(&U, flags & 8 ? 12 : NE, 8);
    }
    return 0;
}
"""


def build_and_run(tmp_path: Path, driver: str, name: str, defines: list[str]) -> list[str]:
    source = tmp_path / f"{name}.c"
    source.write_text(PRELUDE + driver)
    exe = tmp_path / name
    # The kernel's own floating-point flags (meson.build).
    cmd = ["gcc", "-O3", "-ffp-contract=off", "-fno-trapping-math", "-Wno-psabi", "-std=c11", *defines]
    subprocess.run([*cmd, f"-I{KERNEL}", str(source), "-o", str(exe), "-lm"], check=True)
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
@pytest.mark.parametrize(("driver", "values"), [(DRIVER, 10_000), (EKF_DRIVER, 50_000)], ids=["paper", "ekf"])
def test_avx2_and_baseline_give_the_same_bits(tmp_path: Path, driver: str, values: int) -> None:
    picked = build_and_run(tmp_path, driver, "picked", [])
    baseline = build_and_run(tmp_path, driver, "baseline", ["-DLANES_NO_CLONES"])
    assert len(picked) == len(baseline) > values
    numbers = np.array([float.fromhex(v) for v in picked if "x" in v])
    assert np.isfinite(numbers).mean() > 0.5  # the inputs stayed mostly finite: a real comparison
    assert picked == baseline

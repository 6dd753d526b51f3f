/* lanes.h: the RK4 step of the paper's closed loop for a block of runs side by side.
 *
 * The hot part of _core.pyx's lockstep kernel (docs/kernel.md, "Batches"): the right-hand
 * side of the plant, observer, regressor filters and parameter law (lanes_rk4_W: one RK4
 * sub-step), and the least-squares update of Gamma (lanes_gamma_W: once per sample), for a
 * block of W runs, W = 1, 2, 4 or 8. A block's arrays are laid out [entry][run]: entry i of
 * run b at [i * W + b]. Here an entry of a block is one value of a GCC vector type of W
 * doubles, so each statement below is one vector operation over the block's runs and the
 * block's values stay in registers through a whole stage (written as loops over the runs,
 * each statement stored its lanes and the next reloaded them). W = 1 is the single run, the
 * same source.
 *
 * Bit for bit: a vector operation does, lane by lane, the IEEE operation the scalar code
 * does; no operation combines two lanes, and the statements keep the scalar order of
 * evaluation (left to right, as the comments' equations read). The build forbids FMA
 * contraction and reassociation (meson.build), whatever instruction set a function is
 * compiled for, so a run gives the same bits alone, in any block, and on any CPU.
 *
 * CPU dispatch: the functions of blocks of 4 and 8 are compiled twice, for baseline x86-64
 * (SSE2: a vector of 4 is two instructions) and for AVX2 (one), and the dynamic loader picks
 * one by the CPU's features when the module is imported (GCC's target_clones, as glibc picks
 * memcpy): the wheel installs and runs on any x86-64.
 *
 * The step itself is lanes_step.h, included below once per width.
 */
#ifndef GYROCLI_LANES_COMMON_H
#define GYROCLI_LANES_COMMON_H

#include <math.h>
#include "contract.h"

/* What every run of a batch shares (its structure): the flags, the sample period, the
 * sub-steps. simulate_batch refuses a batch whose runs differ in it. */
typedef struct {
    int meas_pos;
    int centrifugal;
    int angacc;
    int gain_ls;
    int filtered;
    int aug;
    int use_true;
    int sampled;
    int delay;
    int predict;
    int sinc;
    int sub;
    double dt;
    double h;  /* the RK4 sub-step, dt / sub */
} Uniform;

/* Rows of the per-run parameters: row r of run b is Q[r * W + b]. */
enum {
    Q_M = 0,
    Q_KXX = 1,
    Q_KYY = 2,
    Q_KXY = 3,
    Q_DXX = 4,
    Q_DYY = 5,
    Q_DXY = 6,
    Q_G1X = 7,
    Q_G1Y = 8,
    Q_G2X = 9,
    Q_G2Y = 10,
    Q_W0SQ = 11,
    Q_W0 = 12,            /* sqrt(w0sq) */
    Q_WX = 13,
    Q_WY = 14,
    Q_QDECAY = 15,
    Q_CAROUSEL = 16,
    Q_CAROUSEL_END = 17,
    Q_CAROUSEL_FADE = 18,
    Q_RUNAWAY = 19,
    Q_DAC_LSB = 20,
    Q_DAC_FS = 21,
    Q_ADC_LSB = 22,
    Q_ADC_FS = 23,
    Q_DET_GAIN = 24,
    Q_DET_THRESH = 25,
    Q_DET_HOLD = 26,
    Q_DET_INVVAR = 27,
    Q_S = 28,             /* NTHETA rows: s_j */
    Q_SM = 36,            /* s_j * mask_j: what multiplies a regressor */
    Q_RESET = 44,         /* reset_j * mask_j: a reset re-opens only the adapted estimates */
    Q_Q = 52,             /* q_j */
    NQ = 60
};

/* The inputs of a sub-step's three instants (start, middle, end), 4 rows each:
 * Omega, Omega', bx, by. */
enum { I_OM = 0, I_OMDOT = 1, I_BX = 2, I_BY = 3, I_ROWS = 4 };

#define LANES_CAT_(a, b) a##b
#define LANES_CAT(a, b) LANES_CAT_(a, b)

/* LANES_NO_CLONES: the baseline code only (tests/test_kernel_isa.py compares the two). */
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__)) && !defined(__clang__) \
    && !defined(LANES_NO_CLONES)
#define LANES_WIDE __attribute__((target_clones("avx2", "default")))
#else
#define LANES_WIDE
#endif

/* The step functions of each block width: lanes_rk4_1, lanes_gamma_1, ..., lanes_rk4_8. */
#define LW 1
#define LANES_ATTR
#include "lanes_step.h"
#define LW 2
#define LANES_ATTR
#include "lanes_step.h"
#define LW 4
#define LANES_ATTR LANES_WIDE
#include "lanes_step.h"
#define LW 8
#define LANES_ATTR LANES_WIDE
#include "lanes_step.h"

#endif /* GYROCLI_LANES_COMMON_H */

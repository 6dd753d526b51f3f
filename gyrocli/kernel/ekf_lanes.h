/* ekf_lanes.h: the extended Kalman filter observer's step for a block of runs side by side.
 *
 * The hot part of _core.pyx's EKF batch (simulate_ekf_batch; docs/kernel.md, "EKF observer"):
 * the measurement update of the mean and the covariance (ekf_update_W), the covariance's
 * propagation over a sample (ekf_propagate_W), one RK4 sub-step of the plant and the filter's
 * mean (ekf_rk4_W) and the divergence check (ekf_check_W), for a block of W runs, W = 1, 2, 4
 * or 8, laid out [entry][run] as the Lyapunov step's blocks (lanes.h): entry i of run b at
 * [i * W + b], one GCC vector of W doubles an entry. The 13 x 13 covariance, the bulk of the
 * work, is vectorised across the runs, never within a run: every run's arithmetic is its
 * scalar arithmetic in the same order, so a run gives the same bits alone, in any block and
 * on any CPU (the build forbids FMA contraction and reassociation: meson.build). W = 1 is the
 * single run, the same source.
 *
 * The plant and the control are lanes_step.h's (lanes_plant_W, lanes_control_W); the CPU
 * dispatch of blocks of 4 and 8 (baseline x86-64 and AVX2, picked by the loader) is lanes.h's.
 * The step itself is ekf_lanes_step.h, included below once per width; ekf_update (and the
 * others) call the step of a width known at compile time.
 */
#ifndef GYROCLI_EKF_LANES_H
#define GYROCLI_EKF_LANES_H

#include "lanes.h"

/* Rows of the EKF's own per-run parameters (beside lanes.h's Q rows): row r of run b is
 * EQ[r * W + b]. From the Params record's ekf_* block, in the filter's scaled units. */
enum {
    EQ_S = 0,              /* NE rows: the scales s_i (filter state i is X[4 + i] / s_i) */
    EQ_QDT = NE,           /* NE rows: the process noise per sample, ekf_q_i dt (0 past n) */
    EQ_R0 = 2 * NE,        /* the measurement-noise variances per sample, scaled */
    EQ_R1 = 2 * NE + 1,
    EQ_ALPHA0 = 2 * NE + 2, /* the fading factor at t = 0, at t >> tau, and tau (s) */
    EQ_ALPHA1 = 2 * NE + 3,
    EQ_FADE_TAU = 2 * NE + 4,
    NEQ = 2 * NE + 5
};

/* The entries of the state RK4 integrates: plant x, y, vx, vy, mean xh, yh, vxh, vyh,
 * Omega-hat; the other estimates are constant between samples. */
enum { EKF_NY = 9 };

#define LW 1
#define LANES_ATTR
#include "ekf_lanes_step.h"
#define LW 2
#define LANES_ATTR
#include "ekf_lanes_step.h"
#define LW 4
#define LANES_ATTR LANES_WIDE
#include "ekf_lanes_step.h"
#define LW 8
#define LANES_ATTR LANES_WIDE
#include "ekf_lanes_step.h"

/* The step functions of a block of w runs (w a constant where they are called, so the switch
 * folds away). */
static inline void ekf_update(int w, const Uniform* U, int n, const double* EQ, double* X,
                              const double* zx, const double* zy, double* C)
{
    switch (w) {
    case 1: ekf_update_1(U, n, EQ, X, zx, zy, C); break;
    case 2: ekf_update_2(U, n, EQ, X, zx, zy, C); break;
    case 4: ekf_update_4(U, n, EQ, X, zx, zy, C); break;
    default: ekf_update_8(U, n, EQ, X, zx, zy, C); break;
    }
}

static inline void ekf_propagate(int w, const Uniform* U, int n, const double* EQ,
                                 const double* X, const double* ux, const double* uy,
                                 const double* alpha, double* C)
{
    switch (w) {
    case 1: ekf_propagate_1(U, n, EQ, X, ux, uy, alpha, C); break;
    case 2: ekf_propagate_2(U, n, EQ, X, ux, uy, alpha, C); break;
    case 4: ekf_propagate_4(U, n, EQ, X, ux, uy, alpha, C); break;
    default: ekf_propagate_8(U, n, EQ, X, ux, uy, alpha, C); break;
    }
}

static inline void ekf_rk4(int w, const Uniform* U, int n, const double* Q, double* X,
                           const double* wc, const double* I)
{
    switch (w) {
    case 1: ekf_rk4_1(U, n, Q, X, wc, I); break;
    case 2: ekf_rk4_2(U, n, Q, X, wc, I); break;
    case 4: ekf_rk4_4(U, n, Q, X, wc, I); break;
    default: ekf_rk4_8(U, n, Q, X, wc, I); break;
    }
}

static inline void ekf_check(int w, int n, const double* Q, const double* X, const double* C,
                             int* status)
{
    switch (w) {
    case 1: ekf_check_1(n, Q, X, C, status); break;
    case 2: ekf_check_2(n, Q, X, C, status); break;
    case 4: ekf_check_4(n, Q, X, C, status); break;
    default: ekf_check_8(n, Q, X, C, status); break;
    }
}

#endif /* GYROCLI_EKF_LANES_H */

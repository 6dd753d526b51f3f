/* lanes_step.h: one block width's step functions; see lanes.h, which includes this file once
 * per width with LW (the width) and LANES_ATTR (its CPU dispatch) defined. No include guard
 * on purpose. The equations are docs/kernel.md's; the expressions keep _core.pyx's one-run
 * order of evaluation, term by term, so that every width gives the one-run bits. */

#define V LANES_CAT(lanes_vec, LW)
#define M LANES_CAT(lanes_mask, LW)
#define FN(name) LANES_CAT(name, LW)
#define ALWAYS static inline __attribute__((always_inline))

#if LW == 1
/* The single run: plain doubles (GCC handles a vector of one double less well). */
typedef double V;

/* a where the carousel turns (wc != 0), b elsewhere. */
ALWAYS V FN(lanes_turning_)(V wc, V a, V b) { return wc != 0.0 ? a : b; }
#else
/* A block's entry: W doubles, one per run. Aligned like a double, so that any double array
 * holds a block (the loads are unaligned ones, as fast when the data happen to be aligned). */
typedef double V __attribute__((vector_size(8 * LW), aligned(8)));
typedef long long M __attribute__((vector_size(8 * LW), aligned(8)));

/* a where the carousel turns (wc != 0), b elsewhere, lane by lane: the bits of a or of b. */
ALWAYS V FN(lanes_turning_)(V wc, V a, V b)
{
    const V zero = {0};
    M keep = wc != zero;
    return (V)(((M)a & keep) | ((M)b & ~keep));
}
#endif

/* The observer's error dynamics driven by (fx, fy): one regressor filter, or the augmented
 * error's. out = its innovation, entries r0, r0 + 1 of eps (0: position measured, 2: velocity). */
ALWAYS void FN(lanes_filter_)(const V* restrict q, const V* restrict th, const V* restrict eps,
                              int r0, V fx, V fy, V* restrict deps, V* outx, V* outy)
{
    V ox = eps[r0], oy = eps[r0 + 1];
    *outx = ox;
    *outy = oy;
    deps[0] = eps[2] - q[Q_G1X] * ox;
    deps[1] = eps[3] - q[Q_G1Y] * oy;
    deps[2] = (-th[1] * eps[0] - th[3] * eps[1] - th[4] * eps[2] - th[6] * eps[3]
               + 2.0 * th[0] * eps[3] - q[Q_G2X] * ox + fx);
    deps[3] = (-th[3] * eps[0] - th[2] * eps[1] - th[6] * eps[2] - th[5] * eps[3]
               - 2.0 * th[0] * eps[2] - q[Q_G2Y] * oy + fy);
}

/* The control of every run at a stage: the DAC's held u (sampled), or eq. 5 now plus beta,
 * with the virtual carousel's Coriolis force 2 m wc v while it runs (a choice, not a formula:
 * the bits of u where wc = 0 are those without the carousel). X is a full state (the
 * estimates, the held control); I = [Omega, Omega', bx, by] at the stage. Shared with the
 * EKF's step (ekf_lanes_step.h). */
ALWAYS void FN(lanes_control_)(const Uniform* U, const V* restrict q, const V* restrict X,
                               const V* restrict wc, const V* restrict I, V* ux, V* uy)
{
    const V* th = X + S_THETA;
    V mh;
    if (U->sampled) {
        *ux = X[S_UHELD];
        *uy = X[S_UHELD + 1];
        return;
    }
    if (U->use_true) {
        *ux = (q[Q_DXX] * X[6] + q[Q_DXY] * X[7] + q[Q_KXX] * X[4] + q[Q_KXY] * X[5]
               - q[Q_M] * q[Q_W0SQ] * X[4]);
        *uy = (q[Q_DXY] * X[6] + q[Q_DYY] * X[7] + q[Q_KXY] * X[4] + q[Q_KYY] * X[5]
               - q[Q_M] * q[Q_W0SQ] * X[5]);
        mh = q[Q_M];
    } else {
        mh = 1.0 / th[7];
        *ux = mh * (th[4] * X[6] + th[6] * X[7] + th[1] * X[4] + th[3] * X[5]
                    - q[Q_W0SQ] * X[4]);
        *uy = mh * (th[6] * X[6] + th[5] * X[7] + th[3] * X[4] + th[2] * X[5]
                    - q[Q_W0SQ] * X[5]);
    }
    *ux = FN(lanes_turning_)(*wc, *ux + 2.0 * mh * *wc * X[7], *ux) + I[I_BX];
    *uy = FN(lanes_turning_)(*wc, *uy + 2.0 * mh * *wc * -X[6], *uy) + I[I_BY];
}

/* The true plant in the rotating frame (eq. 1) driven by (ux, uy), with the terms the paper
 * leaves out as the flags ask: dX[0 .. 3]. Shared with the EKF's step. */
ALWAYS void FN(lanes_plant_)(const Uniform* U, const V* restrict q, const V* restrict X,
                             const V* restrict I, V ux, V uy, V* restrict dX)
{
    dX[0] = X[2];
    dX[1] = X[3];
    dX[2] = (ux - q[Q_DXX] * X[2] - q[Q_DXY] * X[3] - q[Q_KXX] * X[0] - q[Q_KXY] * X[1])
            / q[Q_M] + 2.0 * I[I_OM] * X[3];
    dX[3] = (uy - q[Q_DXY] * X[2] - q[Q_DYY] * X[3] - q[Q_KXY] * X[0] - q[Q_KYY] * X[1])
            / q[Q_M] - 2.0 * I[I_OM] * X[2];
    if (U->centrifugal) {
        dX[2] = dX[2] + I[I_OM] * I[I_OM] * X[0];
        dX[3] = dX[3] + I[I_OM] * I[I_OM] * X[1];
    }
    if (U->angacc) {
        dX[2] = dX[2] + I[I_OMDOT] * X[1];
        dX[3] = dX[3] - I[I_OMDOT] * X[0];
    }
}

/* f(X) of every run of the block. I = [Omega, Omega', bx, by] at the stage, N = the held noise
 * (or, sampled, the innovation of the sample instant), wc = the carousel's rate this sample.
 * Branches on the batch's flags are uniform over the block. */
ALWAYS void FN(lanes_rhs_)(const Uniform* U, const V* restrict q, const V* restrict X,
                           const V* restrict wc, const V* restrict I, const V* restrict N,
                           const V* restrict G, V* restrict dX)
{
    const V* th = X + S_THETA;
    const int r0 = U->meas_pos ? 0 : 2;
    V ux, uy, ex, ey, fx, fy, zqx, zqy, outx, outy, qh;
    V phix[8], phiy[8], zx[8], zy[8], r[8], gr[8];
    const V zero = {0};
    int i, j;

    FN(lanes_control_)(U, q, X, wc, I, &ux, &uy);
    FN(lanes_plant_)(U, q, X, I, ux, uy, dX);

    /* Innovation: measured minus estimated velocity (or position), noise held per sample. */
    if (U->sampled) {
        ex = N[0];
        ey = N[1];
    } else {
        ex = X[r0] + N[0] - X[4 + r0];
        ey = X[r0 + 1] + N[1] - X[5 + r0];
    }

    /* Observer (eqs. 3-4). */
    dX[4] = X[6] + q[Q_G1X] * ex;
    dX[5] = X[7] + q[Q_G1Y] * ey;
    dX[6] = (-th[1] * X[4] - th[3] * X[5] - th[4] * X[6] - th[6] * X[7] + 2.0 * th[0] * X[7]
             + th[7] * ux + q[Q_G2X] * ex);
    dX[7] = (-th[3] * X[4] - th[2] * X[5] - th[6] * X[6] - th[5] * X[7] - 2.0 * th[0] * X[6]
             + th[7] * uy + q[Q_G2Y] * ey);

    /* Regressors: the rows of Ls2, dots restored, scaled and masked. */
    phix[0] = 2.0 * X[7];
    phiy[0] = -2.0 * X[6];
    phix[1] = -X[4];
    phiy[1] = zero;
    phix[2] = zero;
    phiy[2] = -X[5];
    phix[3] = -X[5];
    phiy[3] = -X[4];
    phix[4] = -X[6];
    phiy[4] = zero;
    phix[5] = zero;
    phiy[5] = -X[7];
    phix[6] = -X[7];
    phiy[6] = -X[6];
    phix[7] = ux;
    phiy[7] = uy;
    fx = zero;
    fy = zero;
    zqx = zero;
    zqy = zero;

    /* Regressor filters: copies of the observer's error dynamics, one per parameter
     * (Z = H[psi]); psi^T q_hat and Z q_hat on the way, for the augmented error, with
     * q_hat_j = th_j / s_j formed once. */
    for (j = 0; j < 8; j++) {
        phix[j] = phix[j] * q[Q_SM + j];
        phiy[j] = phiy[j] * q[Q_SM + j];
        FN(lanes_filter_)(q, th, X + S_EPS + 4 * j, r0, phix[j], phiy[j], dX + S_EPS + 4 * j,
                          &zx[j], &zy[j]);
        qh = th[j] / q[Q_S + j];
        fx = fx + phix[j] * qh;
        fy = fy + phiy[j] * qh;
        zqx = zqx + zx[j] * qh;
        zqy = zqy + zy[j] * qh;
    }
    /* The same filter driven by psi^T q_hat: e + H[psi^T q_hat] - H[psi]^T q_hat equals
     * H[psi]^T q_err exactly, without assuming the estimates move slowly (swapping lemma). */
    FN(lanes_filter_)(q, th, X + S_AUG, r0, fx, fy, dX + S_AUG, &outx, &outy);
    if (U->aug) {
        ex = ex + outx - zqx;
        ey = ey + outy - zqy;
    }
    if (U->filtered) {
        for (j = 0; j < 8; j++)
            r[j] = zx[j] * q[Q_WX] * ex + zy[j] * q[Q_WY] * ey;
    } else {
        for (j = 0; j < 8; j++)
            r[j] = phix[j] * ex + phiy[j] * ey;
    }
    /* dX from S_CLOCK on is left unwritten: the clock, the held control and the detector
     * change once per sample, outside the integrator, which combines entries below S_CLOCK. */

    /* Parameter update th' = S Gamma r (masked rows stay put); each row's sum over j in order. */
    for (i = 0; i < 8; i++)
        gr[i] = zero;
    for (j = 0; j < 8; j++)
        for (i = 0; i < 8; i++)
            gr[i] = gr[i] + G[8 * i + j] * r[j];
    for (i = 0; i < 8; i++)
        dX[S_THETA + i] = q[Q_SM + i] * gr[i];
}

/* One classical RK4 sub-step of every run of the block. I holds the three instants' inputs
 * (I_ROWS rows each); work holds 5 NS entries (the four stages and the stage's state). */
LANES_ATTR void FN(lanes_rk4_)(const Uniform* U, const double* Qd, double* Xd, const double* wcd,
                               const double* Id, const double* Nd, const double* Gd,
                               double* workd)
{
    const V* restrict q = (const V*)Qd;
    V* restrict X = (V*)Xd;
    const V* wc = (const V*)wcd;
    const V* I = (const V*)Id;
    const V* N = (const V*)Nd;
    const V* restrict G = (const V*)Gd;
    V* restrict k1 = (V*)workd;
    V* restrict k2 = k1 + NS;
    V* restrict k3 = k2 + NS;
    V* restrict k4 = k3 + NS;
    V* restrict tmp = k4 + NS;
    const double h = U->h;
    int m;
    /* Entries from S_CLOCK on (clock, held control, delay line, detector) have a zero
     * derivative inside RK4: copied once, not combined four times. */
    for (m = S_CLOCK; m < NS; m++)
        tmp[m] = X[m];
    FN(lanes_rhs_)(U, q, X, wc, I, N, G, k1);
    for (m = 0; m < S_CLOCK; m++)
        tmp[m] = X[m] + 0.5 * h * k1[m];
    FN(lanes_rhs_)(U, q, tmp, wc, I + I_ROWS, N, G, k2);
    for (m = 0; m < S_CLOCK; m++)
        tmp[m] = X[m] + 0.5 * h * k2[m];
    FN(lanes_rhs_)(U, q, tmp, wc, I + I_ROWS, N, G, k3);
    for (m = 0; m < S_CLOCK; m++)
        tmp[m] = X[m] + h * k3[m];
    FN(lanes_rhs_)(U, q, tmp, wc, I + 2 * I_ROWS, N, G, k4);
    for (m = 0; m < S_CLOCK; m++)
        X[m] = X[m] + h / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m]);
}

/* The least-squares (Kalman) form of the gain, once per sample: Gamma - G M^-1 G^T + dt Q on
 * the upper triangle, mirrored. fade holds each run's decay of the process noise (the caller
 * computes it: exp from libm one value at a time). */
LANES_ATTR void FN(lanes_gamma_)(const Uniform* U, const double* Qd, const double* Xd,
                                 const double* faded, double* Gd)
{
    const V* restrict q = (const V*)Qd;
    const V* restrict X = (const V*)Xd;
    const V fade = *(const V*)faded;
    V* restrict G = (V*)Gd;
    const int r0 = U->meas_pos ? 0 : 2;
    V zx[8], zy[8], gx[8], gy[8], u[8], v[8];
    V a, bb, c, det, ia, ib, ic;
    const V zero = {0};
    int i, j;
    for (j = 0; j < 8; j++) {
        zx[j] = X[S_EPS + 4 * j + r0];
        zy[j] = X[S_EPS + 4 * j + r0 + 1];
    }
    /* G = Gamma Z^T, each entry summed over j in order. */
    for (i = 0; i < 8; i++) {
        gx[i] = zero;
        gy[i] = zero;
    }
    for (j = 0; j < 8; j++)
        for (i = 0; i < 8; i++) {
            gx[i] = gx[i] + G[8 * i + j] * zx[j];
            gy[i] = gy[i] + G[8 * i + j] * zy[j];
        }
    a = 1.0 / (q[Q_WX] * U->dt);
    c = 1.0 / (q[Q_WY] * U->dt);
    bb = zero;
    for (j = 0; j < 8; j++) {
        a = a + zx[j] * gx[j];
        bb = bb + zx[j] * gy[j];
        c = c + zy[j] * gy[j];
    }
    det = a * c - bb * bb;
    ia = c / det;
    ib = -bb / det;
    ic = a / det;
    /* M^-1 G^T, once per column: the correction of (i, j) is gx_i u_j + gy_i v_j. */
    for (j = 0; j < 8; j++) {
        u[j] = ia * gx[j] + ib * gy[j];
        v[j] = ib * gx[j] + ic * gy[j];
    }
    for (i = 0; i < 8; i++) {
        for (j = i; j < 8; j++)
            G[8 * i + j] = G[8 * i + j] - (gx[i] * u[j] + gy[i] * v[j]);
        /* Omega keeps its own process noise; the constant parameters' fades. */
        if (i > 0)
            G[9 * i] = G[9 * i] + U->dt * q[Q_Q + i] * fade;
        else
            G[0] = G[0] + U->dt * q[Q_Q] * 1.0;
        for (j = i + 1; j < 8; j++)
            G[8 * j + i] = G[8 * i + j];
    }
}

/* The sum of n entries of a block, stride apart, each times 0: NaN in a lane exactly when one
 * of its entries is not finite (x * 0 is NaN exactly then, and a sum with a NaN is NaN, in any
 * order). Four sums, so that none waits long for another. */
ALWAYS V FN(lanes_nan_sum_)(const V* restrict X, int n, int stride)
{
    const V zero = {0};
    V bad0 = zero, bad1 = zero, bad2 = zero, bad3 = zero;
    int i;
    for (i = 0; i + 3 < n; i += 4) {
        bad0 = bad0 + X[i * stride] * 0.0;
        bad1 = bad1 + X[(i + 1) * stride] * 0.0;
        bad2 = bad2 + X[(i + 2) * stride] * 0.0;
        bad3 = bad3 + X[(i + 3) * stride] * 0.0;
    }
    for (; i < n; i++)
        bad0 = bad0 + X[i * stride] * 0.0;
    return (bad0 + bad1) + (bad2 + bad3);
}

/* Each run's status after a sample (contract.h's STATUS_*), from the NaN sum of what must be
 * finite: NONFINITE, else RUNAWAY when the plant's or the estimated position leaves the
 * runaway bound lim, else OK. Shared with the EKF's check. */
ALWAYS void FN(lanes_verdict_)(V nan, const double* Xd, const double* lim, int* status)
{
    const double* sum = (const double*)&nan;
    int b;
    for (b = 0; b < LW; b++) {
        if (sum[b] != sum[b])
            status[b] = STATUS_NONFINITE;
        else if (fabs(Xd[b]) > lim[b] || fabs(Xd[LW + b]) > lim[b]
                 || fabs(Xd[4 * LW + b]) > lim[b] || fabs(Xd[5 * LW + b]) > lim[b])
            status[b] = STATUS_RUNAWAY;
        else
            status[b] = STATUS_OK;
    }
}

/* Each run's status after a sample: its state and Gamma's diagonal finite, its positions
 * within the runaway bound. */
LANES_ATTR void FN(lanes_check_)(const double* Qd, const double* Xd, const double* Gd,
                                 int* status)
{
    V nan = FN(lanes_nan_sum_)((const V*)Xd, NS, 1) + FN(lanes_nan_sum_)((const V*)Gd, 8, 9);
    FN(lanes_verdict_)(nan, Xd, Qd + Q_RUNAWAY * LW, status);
}

#undef V
#undef M
#undef FN
#undef ALWAYS
#undef LW
#undef LANES_ATTR

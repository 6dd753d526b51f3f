/* ekf_lanes_step.h: one block width's EKF step functions; see ekf_lanes.h, which includes this
 * file once per width with LW (the width) and LANES_ATTR (its CPU dispatch) defined. No include
 * guard on purpose. The equations are docs/kernel.md's ("EKF observer"); the expressions keep
 * the one-run order of evaluation, term by term, so that every width gives the one-run bits.
 * n, the filter order (12 or 13), and the measured entries are the batch's, uniform over it. */

#define V LANES_CAT(lanes_vec, LW)
#define FN(name) LANES_CAT(name, LW)
#define ALWAYS static inline __attribute__((always_inline))
/* The work arrays on the stack: aligned to a cache line, as the block's workspace is, so that
 * no entry of a block of 4 or 8 straddles two lines. */
#define LINE __attribute__((aligned(64)))

/* Measurement update at a sample: H picks filter states h0, h0 + 1 (scaled units), so
 * S = C[h, h] + R and K = C[:, h] S^-1; Joseph form (I - KH) C (I - KH)^T + K R K^T on the
 * upper triangle, mirrored, so C stays symmetric and positive semi-definite to round-off.
 * zx, zy: each run's reading. */
LANES_ATTR void FN(ekf_update_)(const Uniform* U, int n, const double* EQd, double* Xd,
                                const double* zxd, const double* zyd, double* Cd)
{
    const V* restrict eq = (const V*)EQd;
    V* restrict X = (V*)Xd;
    V* restrict C = (V*)Cd;
    const V* s = eq + EQ_S;
    const int a = U->meas_pos ? 0 : 2, b = a + 1;
    V ka[NE] LINE, kb[NE] LINE, T[NE * NE] LINE;
    V s00, s01, s11, det, i00, i01, i11, ra, rb;
    int i, j;
    ra = (*(const V*)zxd - X[4 + a]) / s[a];
    rb = (*(const V*)zyd - X[4 + b]) / s[b];
    s00 = C[NE * a + a] + eq[EQ_R0];
    s01 = C[NE * a + b];
    s11 = C[NE * b + b] + eq[EQ_R1];
    det = s00 * s11 - s01 * s01;
    i00 = s11 / det;
    i01 = -s01 / det;
    i11 = s00 / det;
    for (i = 0; i < n; i++) {
        ka[i] = C[NE * i + a] * i00 + C[NE * i + b] * i01;
        kb[i] = C[NE * i + a] * i01 + C[NE * i + b] * i11;
        X[4 + i] = X[4 + i] + s[i] * (ka[i] * ra + kb[i] * rb);
    }
    /* T = (I - KH) C, then C = T (I - KH)^T + K R K^T. */
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            T[NE * i + j] = C[NE * i + j] - ka[i] * C[NE * a + j] - kb[i] * C[NE * b + j];
    for (i = 0; i < n; i++)
        for (j = i; j < n; j++) {
            V v = (T[NE * i + j] - T[NE * i + a] * ka[j] - T[NE * i + b] * kb[j]
                   + eq[EQ_R0] * ka[i] * ka[j] + eq[EQ_R1] * kb[i] * kb[j]);
            C[NE * i + j] = v;
            C[NE * j + i] = v;
        }
}

/* C <- alpha Phi C Phi^T + Q dt over one sample, Phi = I + F dt + F^2 dt^2 / 2 with the
 * Jacobian F of the filter's model at the mean and the control (ux, uy) of the sample instant
 * (in scaled coordinates, Fs = S^-1 F S). Only the rows of x, y, vx, vy (and Omega, in the
 * 13-state filter) of F are nonzero, so Phi differs from I in rows 0-3 (M below) and at
 * (4, 12): Phi C Phi^T changes only in rows and columns 0-4. alpha: each run's fading factor
 * (the caller computes it: exp from libm one value at a time). */
LANES_ATTR void FN(ekf_propagate_)(const Uniform* U, int n, const double* EQd, const double* Xd,
                                   const double* uxd, const double* uyd, const double* alphad,
                                   double* Cd)
{
    const V* restrict eq = (const V*)EQd;
    const V* restrict X = (const V*)Xd;
    V* restrict C = (V*)Cd;
    const V* s = eq + EQ_S;
    const V* th = X + S_THETA;
    const V ux = *(const V*)uxd, uy = *(const V*)uyd, alpha = *(const V*)alphad;
    const double dt = U->dt, hdt2 = 0.5 * U->dt * U->dt;
    const V zero = {0};
    V f2[NE] LINE, f3[NE] LINE, M[4 * NE] LINE, T[5 * NE] LINE;
    V c02 = s[2] / s[0], c13 = s[3] / s[1], f412, g2, g3;
    int i, j, k;
    for (j = 0; j < NE; j++) {
        f2[j] = zero;
        f3[j] = zero;
    }
    /* Rows vx', vy' of Fs (the regressors of eq. 3 and the state coupling). */
    f2[0] = -th[1] * s[0] / s[2];
    f2[1] = -th[3] * s[1] / s[2];
    f2[2] = -th[4];
    f2[3] = (2.0 * th[0] - th[6]) * s[3] / s[2];
    f2[4] = 2.0 * X[7] * s[4] / s[2];
    f2[5] = -X[4] * s[5] / s[2];
    f2[7] = -X[5] * s[7] / s[2];
    f2[8] = -X[6] * s[8] / s[2];
    f2[10] = -X[7] * s[10] / s[2];
    f2[11] = ux * s[11] / s[2];
    f3[0] = -th[3] * s[0] / s[3];
    f3[1] = -th[2] * s[1] / s[3];
    f3[2] = -(th[6] + 2.0 * th[0]) * s[2] / s[3];
    f3[3] = -th[5];
    f3[4] = -2.0 * X[6] * s[4] / s[3];
    f3[6] = -X[5] * s[6] / s[3];
    f3[7] = -X[4] * s[7] / s[3];
    f3[9] = -X[7] * s[9] / s[3];
    f3[10] = -X[6] * s[10] / s[3];
    f3[11] = uy * s[11] / s[3];
    f412 = n == NE ? s[12] / s[4] : zero; /* row Omega of Fs: f412 e12 */
    /* M = rows 0-3 of Phi. Rows 0, 1 of Fs are c02 e2, c13 e3, so rows 0, 1 of Fs^2 are
     * c02 f2, c13 f3; rows 2, 3 of Fs^2 combine f2, f3 and rows 0, 1, 4 of Fs. */
    for (j = 0; j < NE; j++) {
        M[j] = hdt2 * c02 * f2[j];
        M[NE + j] = hdt2 * c13 * f3[j];
        g2 = f2[2] * f2[j] + f2[3] * f3[j];
        g3 = f3[2] * f2[j] + f3[3] * f3[j];
        M[2 * NE + j] = dt * f2[j] + hdt2 * g2;
        M[3 * NE + j] = dt * f3[j] + hdt2 * g3;
    }
    M[0] = M[0] + 1.0;
    M[2] = M[2] + dt * c02;
    M[NE + 1] = M[NE + 1] + 1.0;
    M[NE + 3] = M[NE + 3] + dt * c13;
    M[2 * NE + 2] = M[2 * NE + 2] + (1.0 + hdt2 * f2[0] * c02);
    M[2 * NE + 3] = M[2 * NE + 3] + hdt2 * f2[1] * c13;
    M[2 * NE + 12] = M[2 * NE + 12] + hdt2 * f2[4] * f412;
    M[3 * NE + 2] = M[3 * NE + 2] + hdt2 * f3[0] * c02;
    M[3 * NE + 3] = M[3 * NE + 3] + (1.0 + hdt2 * f3[1] * c13);
    M[3 * NE + 12] = M[3 * NE + 12] + hdt2 * f3[4] * f412;
    /* T = rows 0-4 of Phi C (row 4 of Phi is e4 + dt f412 e12). Column 12 is read below
     * (times f412 = 0) in the 12-state filter too: zero there. Each entry is its sum over k
     * in order; the four rows' sums of a column advance together (four independent chains,
     * each C[k, j] loaded once). */
    for (i = 0; i < 5; i++)
        T[NE * i + 12] = zero;
    for (j = 0; j < n; j++) {
        V a0 = zero, a1 = zero, a2 = zero, a3 = zero;
        for (k = 0; k < n; k++) {
            const V c = C[NE * k + j];
            a0 = a0 + M[k] * c;
            a1 = a1 + M[NE + k] * c;
            a2 = a2 + M[2 * NE + k] * c;
            a3 = a3 + M[3 * NE + k] * c;
        }
        T[j] = a0;
        T[NE + j] = a1;
        T[2 * NE + j] = a2;
        T[3 * NE + j] = a3;
    }
    for (j = 0; j < n; j++)
        T[4 * NE + j] = C[4 * NE + j] + dt * f412 * C[12 * NE + j];
    /* Rows 0-4 of Phi C Phi^T = T Phi^T on the upper triangle; the rest of C is unchanged.
     * Row i's four sums against rows 0-3 of Phi advance together; those left of the diagonal
     * are not stored. */
    for (i = 0; i < 5; i++) {
        V a0 = zero, a1 = zero, a2 = zero, a3 = zero;
        for (k = 0; k < n; k++) {
            const V t = T[NE * i + k];
            a0 = a0 + t * M[k];
            a1 = a1 + t * M[NE + k];
            a2 = a2 + t * M[2 * NE + k];
            a3 = a3 + t * M[3 * NE + k];
        }
        if (i == 0)
            C[0] = a0;
        if (i <= 1)
            C[NE * i + 1] = a1;
        if (i <= 2)
            C[NE * i + 2] = a2;
        if (i <= 3)
            C[NE * i + 3] = a3;
        C[NE * i + 4] = T[NE * i + 4] + dt * f412 * T[NE * i + 12];
        for (j = 5; j < n; j++)
            C[NE * i + j] = T[NE * i + j];
    }
    /* Fading memory (alpha >= 1 discounts old information) and the process noise; mirrored,
     * so C stays exactly symmetric. */
    for (i = 0; i < n; i++) {
        for (j = i; j < n; j++)
            C[NE * i + j] = alpha * C[NE * i + j];
        C[NE * i + i] = C[NE * i + i] + eq[EQ_QDT + i];
        for (j = i + 1; j < n; j++)
            C[NE * j + i] = C[NE * i + j];
    }
}

/* Derivatives of Y = [plant x, y, vx, vy, mean x, y, vx, vy, Omega]: the true plant (eq. 1)
 * and the filter's model of it (eq. 3 without the innovation terms), with the control of
 * eq. 5 on the mean; Omega-hat moves with Omega'-hat (13 states). X is a full-layout state
 * (the control reads the estimates and the held u there). */
ALWAYS void FN(ekf_rhs_)(const Uniform* U, int n, const V* restrict q, const V* restrict X,
                         const V* restrict wc, const V* restrict I, V* restrict dY)
{
    const V* th = X + S_THETA;
    const V zero = {0};
    V ux, uy;
    FN(lanes_control_)(U, q, X, wc, I, &ux, &uy);
    FN(lanes_plant_)(U, q, X, I, ux, uy, dY);
    dY[4] = X[6];
    dY[5] = X[7];
    dY[6] = (-th[1] * X[4] - th[3] * X[5] - th[4] * X[6] - th[6] * X[7]
             + 2.0 * th[0] * X[7] + th[7] * ux);
    dY[7] = (-th[3] * X[4] - th[2] * X[5] - th[6] * X[6] - th[5] * X[7]
             - 2.0 * th[0] * X[6] + th[7] * uy);
    dY[8] = n == NE ? X[S_OMDOT] : zero;
}

/* One classical RK4 sub-step of the EKF_NY integrated entries of every run (plant, mean,
 * Omega-hat). I holds the three instants' inputs (I_ROWS rows each: Omega, Omega', bx, by). */
LANES_ATTR void FN(ekf_rk4_)(const Uniform* U, int n, const double* Qd, double* Xd,
                             const double* wcd, const double* Id)
{
    const V* restrict q = (const V*)Qd;
    V* restrict X = (V*)Xd;
    const V* wc = (const V*)wcd;
    const V* I = (const V*)Id;
    const double h = U->h;
    V k1[EKF_NY] LINE, k2[EKF_NY] LINE, k3[EKF_NY] LINE, k4[EKF_NY] LINE, tmp[NS] LINE;
    int m;
    /* The stage's state: what the right-hand side reads besides the integrated entries (the
     * other estimates, Omega'-hat, the held control) as they stand this sample. */
    for (m = EKF_NY; m <= S_OMDOT; m++)
        tmp[m] = X[m];
    tmp[S_UHELD] = X[S_UHELD];
    tmp[S_UHELD + 1] = X[S_UHELD + 1];
    for (m = 0; m < EKF_NY; m++)
        tmp[m] = X[m];
    FN(ekf_rhs_)(U, n, q, tmp, wc, I, k1);
    for (m = 0; m < EKF_NY; m++)
        tmp[m] = X[m] + 0.5 * h * k1[m];
    FN(ekf_rhs_)(U, n, q, tmp, wc, I + I_ROWS, k2);
    for (m = 0; m < EKF_NY; m++)
        tmp[m] = X[m] + 0.5 * h * k2[m];
    FN(ekf_rhs_)(U, n, q, tmp, wc, I + I_ROWS, k3);
    for (m = 0; m < EKF_NY; m++)
        tmp[m] = X[m] + h * k3[m];
    FN(ekf_rhs_)(U, n, q, tmp, wc, I + 2 * I_ROWS, k4);
    for (m = 0; m < EKF_NY; m++)
        X[m] = X[m] + h / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m]);
}

/* Each run's status after a sample (contract.h's STATUS_*): its state and C's diagonal
 * finite, its positions within the runaway bound (lanes_step.h's verdict). */
LANES_ATTR void FN(ekf_check_)(int n, const double* Qd, const double* Xd, const double* Cd,
                               int* status)
{
    V nan = FN(lanes_nan_sum_)((const V*)Xd, NS, 1) + FN(lanes_nan_sum_)((const V*)Cd, n, NE + 1);
    FN(lanes_verdict_)(nan, Xd, Qd + Q_RUNAWAY * LW, status);
}

#undef V
#undef FN
#undef ALWAYS
#undef LINE
#undef LW
#undef LANES_ATTR

# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False
"""Compiled closed loop: plant (eq. 1), Lyapunov observer (eqs. 3-4), controller (eq. 5).

The equations and the gain law are specified in ``docs/kernel.md``; the plain-NumPy twin in
``tests/reference_stepper.py`` is checked against this file. The layout of the parameter
record, the state and the trace is ``contract.h``, the one definition every side shares.
Nothing here allocates or touches Python objects inside the step loop.
"""

from libc.math cimport cos, exp, floor, sin, sqrt
from libc.stdlib cimport free
from posix.stdlib cimport posix_memalign
from posix.time cimport clock_gettime, timespec, CLOCK_MONOTONIC

# Params, State, TraceRow and the constants of contract.h, declared for Cython at build time.
include "contract.pxi"

import numpy as np

# The numpy dtypes of the contract's structs (as scikit-learn's _tree.pyx derives NODE_DTYPE):
# the Python side fills a PARAMS_DTYPE record by field name, and reads the state's and the
# trace's indices from the byte offsets of STATE_DTYPE and TRACE_DTYPE.
cdef Params _params_example
cdef State _state_example
cdef TraceRow _trace_example
PARAMS_DTYPE = np.asarray(<Params[:1]>(&_params_example)).dtype
STATE_DTYPE = np.asarray(<State[:1]>(&_state_example)).dtype
TRACE_DTYPE = np.asarray(<TraceRow[:1]>(&_trace_example)).dtype


# =============================================================================================
# The paper's observer and controller, run in lockstep over a batch of runs (docs/kernel.md,
# "Batches"). Runs of a batch share their structure: the flags, the sample period and the
# sub-steps (Uniform, read from the first run; simulate_batch refuses a batch that differs).
# Everything else (the plant, the gains, the noise, the seeds) is per run. The state, the gain
# matrix and the per-run parameters are laid out run-innermost, [entry][run], in blocks of
# 1, 2, 4 or 8 runs (the lane types below). The RK4 step and the update of Gamma are C
# (lanes.h): an entry of a block is one GCC vector of W doubles, so one statement steps the
# block's runs at once and a stage's values stay in registers; the blocks of 4 and 8 are built
# for baseline x86-64 and for AVX2, the loader picking one by the CPU's features. What happens
# once per sample (the reading, the sampled controller, the trace, the detector) is here, run
# by run. A single run is a block of one, through the same code. Each run's arithmetic is the
# scalar arithmetic, in the same order: no operation combines two runs, and the build forbids
# FMA contraction and reassociation (meson.build), so a run gives the same bits alone, in any
# batch, and on either instruction set (tests/test_batch.py, tests/test_kernel_isa.py).
# =============================================================================================

cdef extern from "lanes.h" nogil:
    # What every run of a batch shares (its structure); the rows of the per-run parameters
    # (row r of run b is Q[r * w + b], w the block's width); the stage inputs' rows. Defined in
    # lanes.h, which holds the vectorised step (lanes_step.h).
    ctypedef struct Uniform:
        int meas_pos
        int centrifugal
        int angacc
        int gain_ls
        int filtered
        int aug
        int use_true
        int sampled
        int delay
        int predict
        int sinc
        int sub
        double dt
        double h
    enum:
        Q_M, Q_KXX, Q_KYY, Q_KXY, Q_DXX, Q_DYY, Q_DXY, Q_G1X, Q_G1Y, Q_G2X, Q_G2Y, Q_W0SQ, Q_W0
        Q_WX, Q_WY, Q_QDECAY, Q_CAROUSEL, Q_CAROUSEL_END, Q_CAROUSEL_FADE, Q_RUNAWAY
        Q_DAC_LSB, Q_DAC_FS, Q_ADC_LSB, Q_ADC_FS, Q_DET_GAIN, Q_DET_THRESH, Q_DET_HOLD
        Q_DET_INVVAR, Q_S, Q_SM, Q_RESET, Q_Q, NQ, I_ROWS
    # One RK4 sub-step of a block of 1, 2, 4 or 8 runs, and the once-per-sample update of
    # Gamma (work: the four stages and the stage's state, 5 NS entries).
    void lanes_rk4_1(const Uniform* U, const double* Q, double* X, const double* wc,
                     const double* I, const double* N, const double* G, double* work)
    void lanes_rk4_2(const Uniform* U, const double* Q, double* X, const double* wc,
                     const double* I, const double* N, const double* G, double* work)
    void lanes_rk4_4(const Uniform* U, const double* Q, double* X, const double* wc,
                     const double* I, const double* N, const double* G, double* work)
    void lanes_rk4_8(const Uniform* U, const double* Q, double* X, const double* wc,
                     const double* I, const double* N, const double* G, double* work)
    # Each run's status after a sample (STATUS_*), into status[0 .. W - 1].
    void lanes_check_1(const double* Q, const double* X, const double* G, int* status)
    void lanes_check_2(const double* Q, const double* X, const double* G, int* status)
    void lanes_check_4(const double* Q, const double* X, const double* G, int* status)
    void lanes_check_8(const double* Q, const double* X, const double* G, int* status)
    void lanes_gamma_1(const Uniform* U, const double* Q, const double* X, const double* fade,
                       double* G)
    void lanes_gamma_2(const Uniform* U, const double* Q, const double* X, const double* fade,
                       double* G)
    void lanes_gamma_4(const Uniform* U, const double* Q, const double* X, const double* fade,
                       double* G)
    void lanes_gamma_8(const Uniform* U, const double* Q, const double* X, const double* fade,
                       double* G)


cdef Uniform uniform_of(const Params* p) noexcept nogil:
    cdef Uniform U
    U.meas_pos = p.meas_pos
    U.centrifugal = p.centrifugal
    U.angacc = p.angacc
    U.gain_ls = p.gain_ls
    U.filtered = p.filtered
    U.aug = p.aug
    U.use_true = p.use_true
    U.sampled = p.sampled
    U.delay = p.delay
    U.predict = p.predict
    U.sinc = p.sinc
    U.sub = p.sub
    U.dt = p.dt
    U.h = p.dt / p.sub
    return U


cdef bint same_structure(const Uniform* a, const Uniform* b) noexcept nogil:
    return (a.meas_pos == b.meas_pos and a.centrifugal == b.centrifugal and a.angacc == b.angacc
            and a.gain_ls == b.gain_ls and a.filtered == b.filtered and a.aug == b.aug
            and a.use_true == b.use_true and a.sampled == b.sampled and a.delay == b.delay
            and a.predict == b.predict and a.sinc == b.sinc and a.sub == b.sub and a.dt == b.dt)


cdef void fill_lane(const Params* p, double* q, int w) noexcept nogil:
    # One run's column of the per-run parameters (q points at its first row, rows w apart).
    cdef int j
    q[Q_M * w] = p.m
    q[Q_KXX * w] = p.kxx
    q[Q_KYY * w] = p.kyy
    q[Q_KXY * w] = p.kxy
    q[Q_DXX * w] = p.dxx
    q[Q_DYY * w] = p.dyy
    q[Q_DXY * w] = p.dxy
    q[Q_G1X * w] = p.g1x
    q[Q_G1Y * w] = p.g1y
    q[Q_G2X * w] = p.g2x
    q[Q_G2Y * w] = p.g2y
    q[Q_W0SQ * w] = p.w0sq
    q[Q_W0 * w] = sqrt(p.w0sq)
    q[Q_WX * w] = p.wx
    q[Q_WY * w] = p.wy
    q[Q_QDECAY * w] = p.qdecay
    q[Q_CAROUSEL * w] = p.carousel
    q[Q_CAROUSEL_END * w] = p.carousel_end
    q[Q_CAROUSEL_FADE * w] = p.carousel_fade
    q[Q_RUNAWAY * w] = p.runaway
    q[Q_DAC_LSB * w] = p.dac_lsb
    q[Q_DAC_FS * w] = p.dac_fs
    q[Q_ADC_LSB * w] = p.adc_lsb
    q[Q_ADC_FS * w] = p.adc_fs
    q[Q_DET_GAIN * w] = p.det_gain
    q[Q_DET_THRESH * w] = p.det_thresh
    q[Q_DET_HOLD * w] = p.det_hold
    q[Q_DET_INVVAR * w] = p.det_invvar
    for j in range(NTHETA):
        q[(Q_S + j) * w] = p.s[j]
        q[(Q_SM + j) * w] = p.s[j] * p.mask[j]
        q[(Q_RESET + j) * w] = p.reset[j] * p.mask[j]
        q[(Q_Q + j) * w] = p.q[j]


cdef const Params[::1] read_records(object p, bint one) except *:
    # Params records: a PARAMS_DTYPE array (one record when ``one``).
    cdef const Params[::1] view
    cdef Py_ssize_t b
    try:
        view = np.asarray(p).reshape(-1)
    except ValueError as exc:
        raise ValueError(f"p must be Params records (a PARAMS_DTYPE array): {exc}") from None
    if view.shape[0] < 1 or (one and view.shape[0] != 1):
        raise ValueError(f"p must be one Params record, got {view.shape[0]}")
    for b in range(view.shape[0]):
        if view[b].controller_kind != CONTROLLER_LYAPUNOV:
            raise ValueError(f"unknown controller_kind {view[b].controller_kind}")
    return view


# ---------------------------------------------------------------------------------------------
# One run's step functions. X (the state) and q (the per-run parameters) point at the run's
# first entry, entries w apart: a run of a block of width w; the EKF passes w = 1.
# ---------------------------------------------------------------------------------------------

cdef inline double carousel_rate(const double* q, int w, double t) noexcept nogil:
    # The virtual carousel's rate at time t: constant, then a cosine fade to 0 at the end.
    cdef double left
    if q[Q_CAROUSEL * w] == 0.0 or t >= q[Q_CAROUSEL_END * w]:
        return 0.0
    left = q[Q_CAROUSEL_END * w] - t
    if left >= q[Q_CAROUSEL_FADE * w]:
        return q[Q_CAROUSEL * w]
    return q[Q_CAROUSEL * w] * 0.5 * (1.0 - cos(3.141592653589793 * left / q[Q_CAROUSEL_FADE * w]))


cdef inline bint change_detected(const Uniform* U, const double* q, double* X, int w,
                                 double zx, double zy) noexcept nogil:
    # A sudden change of the plant (the paper's damping jump) leaves the innovation well above
    # the noise for milliseconds, while the estimates, their gain long faded, cannot follow.
    # Average the innovation power, normalised by the noise's, over a short window; when it
    # stands above the threshold, outside the hold-off, the caller re-opens the gain.
    cdef double ex, ey
    if q[Q_DET_GAIN * w] <= 0.0:
        return False
    ex = zx - (X[4 * w] if U.meas_pos else X[6 * w])
    ey = zy - (X[5 * w] if U.meas_pos else X[7 * w])
    X[S_DET * w] = X[S_DET * w] + q[Q_DET_GAIN * w] * (
        (ex * ex + ey * ey) * q[Q_DET_INVVAR * w] - X[S_DET * w])
    if X[S_DET * w] > q[Q_DET_THRESH * w] and X[S_CLOCK * w] - X[S_TRESET * w] > q[Q_DET_HOLD * w]:
        X[S_TRESET * w] = X[S_CLOCK * w]
        X[S_NRESET * w] = X[S_NRESET * w] + 1.0
        return True
    return False


cdef inline double feedback_estimated(const double* q, const double* th, int w, double xh,
                                      double yh, double vxh, double vyh, double* fx,
                                      double* fy) noexcept nogil:
    # eq. 5 without beta: cancel the estimated stiffness and damping, impose w0, on the
    # estimated state. Returns the mass it assumes.
    cdef double mh = 1.0 / th[7 * w]
    fx[0] = mh * (th[4 * w] * vxh + th[6 * w] * vyh + th[w] * xh + th[3 * w] * yh
                  - q[Q_W0SQ * w] * xh)
    fy[0] = mh * (th[6 * w] * vxh + th[5 * w] * vyh + th[3 * w] * xh + th[2 * w] * yh
                  - q[Q_W0SQ * w] * yh)
    return mh


cdef inline double feedback_true(const double* q, int w, double xh, double yh, double vxh,
                                 double vyh, double* fx, double* fy) noexcept nogil:
    # The same with the TRUE parameters (ideal compensation), on the estimated state.
    fx[0] = (q[Q_DXX * w] * vxh + q[Q_DXY * w] * vyh + q[Q_KXX * w] * xh + q[Q_KXY * w] * yh
             - q[Q_M * w] * q[Q_W0SQ * w] * xh)
    fy[0] = (q[Q_DXY * w] * vxh + q[Q_DYY * w] * vyh + q[Q_KXY * w] * xh + q[Q_KYY * w] * yh
             - q[Q_M * w] * q[Q_W0SQ * w] * yh)
    return q[Q_M * w]


cdef inline double coriolis(double f, double mh, double wc, double v) noexcept nogil:
    # f plus the virtual carousel's Coriolis force 2 m wc v while it runs (wc != 0), written
    # as a choice, not a branch, so that a block's loop over its runs stays vectorisable.
    return f + 2.0 * mh * wc * v if wc != 0.0 else f


cdef inline void feedback(const Uniform* U, const double* q, const double* th, int w,
                          double xh, double yh, double vxh, double vyh, double wc,
                          double* fx, double* fy) noexcept nogil:
    # eq. 5 without beta, on the estimates (or the true parameters), with the carousel's force.
    cdef double mh
    if U.use_true:
        mh = feedback_true(q, w, xh, yh, vxh, vyh, fx, fy)
    else:
        mh = feedback_estimated(q, th, w, xh, yh, vxh, vyh, fx, fy)
    fx[0] = coriolis(fx[0], mh, wc, vyh)
    fy[0] = coriolis(fy[0], mh, wc, -vxh)


cdef inline void control(const Uniform* U, const double* q, const double* X, int w, double wc,
                         double bx, double by, double* ux, double* uy) noexcept nogil:
    # Continuous mode: eq. 5 now; sampled mode: what the DAC holds (beta included).
    if U.sampled:
        ux[0] = X[S_UHELD * w]
        uy[0] = X[(S_UHELD + 1) * w]
    else:
        feedback(U, q, X + S_THETA * w, w, X[4 * w], X[5 * w], X[6 * w], X[7 * w], wc, ux, uy)
        ux[0] = ux[0] + bx
        uy[0] = uy[0] + by


cdef inline double quantize(double v, double lsb, double fs) noexcept nogil:
    # A converter of step lsb and range +-fs; lsb = 0 is an ideal one.
    if lsb <= 0.0:
        return v
    if v > fs:
        v = fs
    elif v < -fs:
        v = -fs
    return lsb * floor(v / lsb + 0.5)


cdef inline void read_sensor(const Uniform* U, const double* q, const double* X, int w,
                             double nx, double ny, double* zx, double* zy) noexcept nogil:
    # What the sensor reads at a sample instant (noise held over the sample); in sampled mode
    # the ADC converts and holds it.
    zx[0] = (X[0] if U.meas_pos else X[2 * w]) + nx
    zy[0] = (X[w] if U.meas_pos else X[3 * w]) + ny
    if U.sampled:
        zx[0] = quantize(zx[0], q[Q_ADC_LSB * w], q[Q_ADC_FS * w])
        zy[0] = quantize(zy[0], q[Q_ADC_LSB * w], q[Q_ADC_FS * w])


cdef inline void sample_control(const Uniform* U, const double* q, double* X, int w, double wc,
                                double bx, double by) noexcept nogil:
    # Sampled mode, at a sample instant: compute u, convert it, push it through the delay line.
    cdef double tau, c, s, xh, yh, vxh, vyh, fx, fy, gain, w0 = q[Q_W0 * w]
    cdef int i
    xh = X[4 * w]
    yh = X[5 * w]
    vxh = X[6 * w]
    vyh = X[7 * w]
    if U.predict:
        # The held u acts on average (delay + 1/2) samples late: rotate the estimate that far
        # along the compensated orbit (x'' + w0^2 x = 0) before using it.
        tau = (U.delay + 0.5) * U.dt
        c = cos(w0 * tau)
        s = sin(w0 * tau)
        xh = X[4 * w] * c + X[6 * w] / w0 * s
        vxh = -X[4 * w] * w0 * s + X[6 * w] * c
        yh = X[5 * w] * c + X[7 * w] / w0 * s
        vyh = -X[5 * w] * w0 * s + X[7 * w] * c
    feedback(U, q, X + S_THETA * w, w, xh, yh, vxh, vyh, wc, &fx, &fy)
    if U.sinc:
        # A zero-order hold passes w0 with gain sinc(w0 dt / 2): give it back.
        gain = 0.5 * w0 * U.dt
        gain = sin(gain) / gain
        fx = fx / gain
        fy = fy / gain
    fx = quantize(fx + bx, q[Q_DAC_LSB * w], q[Q_DAC_FS * w])
    fy = quantize(fy + by, q[Q_DAC_LSB * w], q[Q_DAC_FS * w])
    if U.delay == 0:
        X[S_UHELD * w] = fx
        X[(S_UHELD + 1) * w] = fy
        return
    X[S_UHELD * w] = X[S_UBUF * w]
    X[(S_UHELD + 1) * w] = X[(S_UBUF + 1) * w]
    for i in range(U.delay - 1):
        X[(S_UBUF + 2 * i) * w] = X[(S_UBUF + 2 * i + 2) * w]
        X[(S_UBUF + 2 * i + 1) * w] = X[(S_UBUF + 2 * i + 3) * w]
    X[(S_UBUF + 2 * (U.delay - 1)) * w] = fx
    X[(S_UBUF + 2 * (U.delay - 1) + 1) * w] = fy


cdef inline void plant_core(const double* q, const double* X, int w, double om, double ux,
                            double uy, double* dX) noexcept nogil:
    # The true plant in the rotating frame (eq. 1).
    dX[0] = X[2 * w]
    dX[w] = X[3 * w]
    dX[2 * w] = (ux - q[Q_DXX * w] * X[2 * w] - q[Q_DXY * w] * X[3 * w] - q[Q_KXX * w] * X[0]
                 - q[Q_KXY * w] * X[w]) / q[Q_M * w] + 2.0 * om * X[3 * w]
    dX[3 * w] = (uy - q[Q_DXY * w] * X[2 * w] - q[Q_DYY * w] * X[3 * w] - q[Q_KXY * w] * X[0]
                 - q[Q_KYY * w] * X[w]) / q[Q_M * w] - 2.0 * om * X[2 * w]


cdef inline void plant_centrifugal(const double* X, int w, double om, double* dX) noexcept nogil:
    dX[2 * w] = dX[2 * w] + om * om * X[0]
    dX[3 * w] = dX[3 * w] + om * om * X[w]


cdef inline void plant_angacc(const double* X, int w, double omdot, double* dX) noexcept nogil:
    dX[2 * w] = dX[2 * w] + omdot * X[w]
    dX[3 * w] = dX[3 * w] - omdot * X[0]


cdef inline void plant(const Uniform* U, const double* q, const double* X, int w, double om,
                       double omdot, double ux, double uy, double* dX) noexcept nogil:
    # eq. 1 with the terms the paper leaves out, as the flags ask.
    plant_core(q, X, w, om, ux, uy, dX)
    if U.centrifugal:
        plant_centrifugal(X, w, om, dX)
    if U.angacc:
        plant_angacc(X, w, omdot, dX)


# ---------------------------------------------------------------------------------------------
# Blocks: the runs of a block side by side, their RK4 step in lanes.h (one vector of W doubles
# an entry); here, what happens once per sample, run by run.
# ---------------------------------------------------------------------------------------------

ctypedef struct lane1:
    double v[1]

ctypedef struct lane2:
    double v[2]

ctypedef struct lane4:
    double v[4]

ctypedef struct lane8:
    double v[8]

# The width of a block, as a type: run_block is compiled once per width and calls the step of
# that width (lanes.h). Inside, a block's arrays are flat: entry i of run b at [i * W + b].
ctypedef fused lanes:
    lane1
    lane2
    lane4
    lane8

cdef enum:
    MAXW = 8  # the widest block
    # A block's workspace, per run: state, Gamma, RK4 stages and stage state, parameters, and
    # the stage inputs (3 I_ROWS), the held noise (2), the carousel's rate and Gamma's fade.
    BLOCK_ENTRIES = 6 * NS + NTHETA * NTHETA + NQ + 3 * I_ROWS + 4


cdef struct Batch:
    # A batch's inputs and outputs, run by run (pointers at run 0; strides in doubles).
    const Params* par
    const double* exo
    Py_ssize_t exo_run, exo_row
    const double* noise
    Py_ssize_t noise_run, noise_row
    double* state
    double* gamma
    double* trace          # NULL: no trace
    Py_ssize_t trace_run, trace_row, trace_col
    Py_ssize_t n
    int decimate
    int* status
    Py_ssize_t* steps


cdef void run_block(lanes* block, const Uniform* U, const Batch* B, Py_ssize_t b0) noexcept nogil:
    # Runs b0 .. b0 + W - 1 of the batch, in lockstep over its samples. block is the
    # workspace (BLOCK_ENTRIES entries of W runs); a run that diverges is frozen (its state and
    # status kept as of that sample) while the others go on.
    cdef int W = sizeof(lanes) // sizeof(double)
    cdef double* X = &block[0].v[0]
    cdef double* G = X + NS * W
    cdef double* work = G + NTHETA * NTHETA * W  # the RK4 stages and the stage's state
    cdef double* Q = work + 5 * NS * W
    cdef double* I = Q + NQ * W
    cdef double* N = I + 3 * I_ROWS * W
    cdef double* wc = N + 2 * W
    cdef double* fade = wc + W
    cdef const double* exo[MAXW]
    cdef const double* noise[MAXW]
    cdef const double* e
    cdef double* x
    cdef double* q
    cdef double* row
    cdef double zx, zy, ux, uy
    cdef bint live[MAXW]
    cdef bint recorded
    cdef int st[MAXW]
    cdef int b, i, s, nlive = W, sub = U.sub
    cdef Py_ssize_t k, rb
    for b in range(W):
        rb = b0 + b
        fill_lane(&B.par[rb], Q + b, W)
        exo[b] = B.exo + rb * B.exo_run
        noise[b] = B.noise + rb * B.noise_run
        live[b] = True
        B.status[rb] = STATUS_OK
        B.steps[rb] = 0
        for i in range(NS):
            X[i * W + b] = B.state[rb * NS + i]
        for i in range(NTHETA * NTHETA):
            G[i * W + b] = B.gamma[rb * NTHETA * NTHETA + i]

    for k in range(B.n):
        # What happens once per sample, run by run: the reading, the sampled controller, the
        # trace row, the change detector.
        recorded = B.trace != NULL and k % B.decimate == 0
        for b in range(W):
            x = X + b
            q = Q + b
            e = exo[b] + 2 * k * sub * B.exo_row
            wc[b] = carousel_rate(q, W, x[S_CLOCK * W])
            read_sensor(U, q, x, W, noise[b][k * B.noise_row], noise[b][k * B.noise_row + 1], &zx, &zy)
            if U.sampled:
                # A digital observer compares the reading with its estimate at the same
                # instant, and the DAC gets this sample's u.
                N[b] = zx - (x[4 * W] if U.meas_pos else x[6 * W])
                N[W + b] = zy - (x[5 * W] if U.meas_pos else x[7 * W])
                sample_control(U, q, x, W, wc[b], e[1], e[2])
            else:
                N[b] = noise[b][k * B.noise_row]
                N[W + b] = noise[b][k * B.noise_row + 1]
            if recorded and live[b]:
                row = B.trace + (b0 + b) * B.trace_run + (k // B.decimate) * B.trace_row
                for i in range(T_UX):
                    row[i * B.trace_col] = x[i * W]  # the state's first T_UX entries (contract.h)
                control(U, q, x, W, wc[b], e[1], e[2], &ux, &uy)
                row[T_UX * B.trace_col] = ux
                row[T_UY * B.trace_col] = uy
                row[T_ZX * B.trace_col] = zx
                row[T_ZY * B.trace_col] = zy
            if change_detected(U, q, x, W, zx, zy):
                for i in range(8):
                    G[9 * i * W + b] = G[9 * i * W + b] + Q[(Q_RESET + i) * W + b]
        if U.gain_ls:
            # Early information is gathered with 20 %-wrong estimates and is biased; process
            # noise on the constant parameters forgets it, and fades so the estimates settle
            # (Omega keeps its own). The fading restarts at a detected change (S_TRESET).
            for b in range(W):
                if Q[Q_QDECAY * W + b] > 0:
                    fade[b] = exp(-(X[S_CLOCK * W + b] - X[S_TRESET * W + b]) / Q[Q_QDECAY * W + b])
                else:
                    fade[b] = 1.0
            if lanes is lane1:
                lanes_gamma_1(U, Q, X, fade, G)
            elif lanes is lane2:
                lanes_gamma_2(U, Q, X, fade, G)
            elif lanes is lane4:
                lanes_gamma_4(U, Q, X, fade, G)
            else:
                lanes_gamma_8(U, Q, X, fade, G)
        for s in range(sub):
            # The stages' inputs: Omega, Omega' (from the parabola through the three instants,
            # exact for a quadratic), bx, by at the sub-step's start, middle and end.
            for b in range(W):
                e = exo[b] + 2 * (k * sub + s) * B.exo_row
                for i in range(3):
                    I[4 * i * W + b] = e[i * B.exo_row]
                    I[(4 * i + 2) * W + b] = e[i * B.exo_row + 1]
                    I[(4 * i + 3) * W + b] = e[i * B.exo_row + 2]
                I[W + b] = (-3.0 * I[b] + 4.0 * I[4 * W + b] - I[8 * W + b]) / U.h
                I[5 * W + b] = (I[8 * W + b] - I[b]) / U.h
                I[9 * W + b] = (I[b] - 4.0 * I[4 * W + b] + 3.0 * I[8 * W + b]) / U.h
            if lanes is lane1:
                lanes_rk4_1(U, Q, X, wc, I, N, G, work)
            elif lanes is lane2:
                lanes_rk4_2(U, Q, X, wc, I, N, G, work)
            elif lanes is lane4:
                lanes_rk4_4(U, Q, X, wc, I, N, G, work)
            else:
                lanes_rk4_8(U, Q, X, wc, I, N, G, work)
        for b in range(W):
            X[S_CLOCK * W + b] = X[S_CLOCK * W + b] + U.dt
        if lanes is lane1:
            lanes_check_1(Q, X, G, st)
        elif lanes is lane2:
            lanes_check_2(Q, X, G, st)
        elif lanes is lane4:
            lanes_check_4(Q, X, G, st)
        else:
            lanes_check_8(Q, X, G, st)
        for b in range(W):
            if not live[b]:
                continue
            rb = b0 + b
            B.steps[rb] = k + 1
            if st[b] != STATUS_OK:
                B.status[rb] = st[b]
                live[b] = False
                nlive -= 1
                save_run(X + b, G + b, W, B.state + rb * NS, B.gamma + rb * NTHETA * NTHETA)
        if nlive == 0:
            break
    for b in range(W):
        if live[b]:
            rb = b0 + b
            save_run(X + b, G + b, W, B.state + rb * NS, B.gamma + rb * NTHETA * NTHETA)


cdef inline void save_run(const double* X, const double* G, int w, double* state,
                          double* gamma) noexcept nogil:
    cdef int i
    for i in range(NS):
        state[i] = X[i * w]
    for i in range(NTHETA * NTHETA):
        gamma[i] = G[i * w]


cdef double* workspace(Py_ssize_t entries) except NULL:
    # A block's workspace of ``entries`` entries of MAXW doubles, aligned to a cache line so
    # that no entry of a block of 4 or 8 straddles two (the caller frees it).
    cdef double* ws = NULL
    if posix_memalign(<void**>&ws, 64, entries * MAXW * sizeof(double)) != 0:
        raise MemoryError()
    return ws


cdef inline int block_width(Py_ssize_t left, int block) noexcept nogil:
    # The next block of a batch: 8, 4, 2 or 1 runs, no wider than ``block`` nor than the runs
    # left, so that every run is stepped in a block of a width known at compile time.
    if left >= 8 and block >= 8:
        return 8
    if left >= 4 and block >= 4:
        return 4
    if left >= 2 and block >= 2:
        return 2
    return 1


cdef int check_batch(const Params[::1] par, const double[:, :, :] exo, const double[:, :, :] noise,
                     double[:, ::1] state, double[:, ::1] gamma, double[:, :, :] trace, str name,
                     Py_ssize_t entries, bint ekf, int block) except -1:
    # The shapes and the shared structure of a batch (simulate_batch; simulate_ekf_batch with
    # ``ekf``, whose runs share the filter order too): gamma is ``name``, ``entries`` a run.
    cdef Py_ssize_t nb = par.shape[0], b
    cdef Uniform U = uniform_of(&par[0])
    cdef Uniform Ub
    if (exo.shape[0] != nb or noise.shape[0] != nb or state.shape[0] != nb or gamma.shape[0] != nb
            or trace.shape[0] != nb):
        raise ValueError(f"exo, noise, state, {name} and trace must hold {nb} runs")
    if state.shape[1] != NS or gamma.shape[1] != entries:
        raise ValueError(f"state must have {NS} entries and {name} {entries}")
    if exo.strides[2] != sizeof(double) or noise.strides[2] != sizeof(double):
        raise ValueError("the rows of exo and noise must be contiguous")
    for b in range(nb):
        Ub = uniform_of(&par[b])
        if not same_structure(&U, &Ub) or (ekf and par[b].ekf_n != par[0].ekf_n):
            what = "flags, dt, sub, ekf_n" if ekf else "flags, dt, sub"
            raise ValueError(f"run {b} of the batch differs in structure ({what}) from run 0")
    if block not in (1, 2, 4, 8):
        raise ValueError(f"block must be 1, 2, 4 or 8, got {block}")
    return 0


cdef Batch batch_of(const Params[::1] par, const double[:, :, :] exo, const double[:, :, :] noise,
                    double[:, ::1] state, double[:, ::1] gamma, double[:, :, :] trace, bint record,
                    int decimate, int[::1] status, Py_ssize_t[::1] steps):
    # A batch's pointers and strides, from its arrays (checked by the caller); gamma is the
    # EKF's covariances for simulate_ekf_batch.
    cdef Batch B
    B.par = &par[0]
    B.exo = &exo[0, 0, 0]
    B.exo_run = exo.strides[0] // sizeof(double)
    B.exo_row = exo.strides[1] // sizeof(double)
    B.noise = &noise[0, 0, 0]
    B.noise_run = noise.strides[0] // sizeof(double)
    B.noise_row = noise.strides[1] // sizeof(double)
    B.state = &state[0, 0]
    B.gamma = &gamma[0, 0]
    B.trace = &trace[0, 0, 0] if record else NULL
    B.trace_run = trace.strides[0] // sizeof(double)
    B.trace_row = trace.strides[1] // sizeof(double)
    B.trace_col = trace.strides[2] // sizeof(double)
    B.n = noise.shape[1]
    B.decimate = decimate
    B.status = &status[0]
    B.steps = &steps[0]
    return B


cdef bint check_inputs(int sub, const double[:, :] exo, const double[:, :] noise,
                       double[:, :] trace, int decimate) except -1:
    # The shapes every entry point needs, of one run; returns whether a trace is recorded.
    cdef Py_ssize_t n = noise.shape[0]
    if sub < 1 or decimate < 1:
        raise ValueError("sub-steps and decimation must be >= 1")
    if exo.shape[0] != 2 * n * sub + 1 or exo.shape[1] != 3 or noise.shape[1] != 2:
        raise ValueError(f"exo must be ({2 * n * sub + 1}, 3) and noise ({n}, 2)")
    if trace.shape[0] > 0 and (trace.shape[0] != (n + decimate - 1) // decimate
                               or trace.shape[1] != NT):
        raise ValueError(f"trace must be ({(n + decimate - 1) // decimate}, {NT}) or empty")
    return trace.shape[0] > 0


cdef inline double now() noexcept nogil:
    cdef timespec ts
    clock_gettime(CLOCK_MONOTONIC, &ts)
    return ts.tv_sec + 1e-9 * ts.tv_nsec


# The widest block simulate_batch uses unless told: on the reference machine blocks of 4 (one
# AVX2 register an entry) step a run about 3x faster than one at a time, blocks of 8 (two
# registers an entry, and more than the registers hold) only 1.2-1.5x (docs/performance.md;
# measure yours with python benchmarks/bench_sweep.py --kernel-only).
DEFAULT_BLOCK = 4


def simulate_batch(p, const double[:, :, :] exo, const double[:, :, :] noise,
                   double[:, ::1] state, double[:, ::1] gamma, double[:, :, :] trace, int decimate,
                   int block=DEFAULT_BLOCK):
    """Advance a batch of runs of one structure by ``noise.shape[1]`` samples, in lockstep.

    Run b is what :func:`simulate` does with ``p[b]``, ``exo[b]``, ``noise[b]``, ``state[b]``,
    ``gamma[b]`` and ``trace[b]``, bit for bit (``docs/kernel.md``, "Batches"). The runs must
    share their flags, sample period and sub-steps (ValueError otherwise). ``trace`` is
    ``(B, rows, NT)`` with any strides, or ``(B, 0, NT)``; ``exo`` and ``noise`` need
    contiguous rows only, so runs of one rate profile can share one ``exo`` broadcast over the
    batch (``np.broadcast_to``). A run that diverges stops alone:
    its state is kept as of that sample, the others go on. ``block`` is the widest block of
    runs stepped side by side (1, 2, 4 or 8); the width changes no result, only the speed.
    Returns ``(status, steps, kernel_seconds)``: two arrays of B entries and the batch's
    kernel time.
    """
    cdef const Params[::1] par = read_records(p, False)
    cdef Py_ssize_t nb = par.shape[0]
    cdef Uniform U = uniform_of(&par[0])
    check_batch(par, exo, noise, state, gamma, trace, "gamma", NTHETA * NTHETA, False, block)
    cdef bint record = check_inputs(U.sub, exo[0], noise[0], trace[0], decimate)
    status = np.zeros(nb, dtype=np.intc)
    steps = np.zeros(nb, dtype=np.intp)
    cdef int[::1] status_v = status
    cdef Py_ssize_t[::1] steps_v = steps
    cdef Batch B = batch_of(par, exo, noise, state, gamma, trace, record, decimate, status_v, steps_v)
    cdef double* ws = workspace(BLOCK_ENTRIES)
    cdef double t_start, t_end
    cdef Py_ssize_t b0 = 0
    cdef int w
    with nogil:
        t_start = now()
        while b0 < nb:
            w = block_width(nb - b0, block)
            if w == 8:
                run_block(<lane8*>ws, &U, &B, b0)
            elif w == 4:
                run_block(<lane4*>ws, &U, &B, b0)
            elif w == 2:
                run_block(<lane2*>ws, &U, &B, b0)
            else:
                run_block(<lane1*>ws, &U, &B, b0)
            b0 += w
        t_end = now()
    free(ws)
    return status, steps, t_end - t_start


def simulate(p, const double[:, ::1] exo, const double[:, ::1] noise,
             double[::1] state, double[::1] gamma, double[:, :] trace, int decimate):
    """Advance the closed loop by ``noise.shape[0]`` samples; see ``docs/kernel.md``.

    ``p`` is one ``PARAMS_DTYPE`` record (``gyrocli.kernel.inputs.kernel_inputs``). ``state``
    (``NS``) and ``gamma`` (64) are updated in place, so consecutive calls continue a run.
    ``trace`` may have any strides: a Fortran-ordered array gives each signal contiguous.
    Returns ``(status, steps_done, kernel_seconds)``. A batch of one of
    :func:`simulate_batch`: the same code.
    """
    records = np.asarray(p).reshape(-1)
    read_records(records, True)
    if state.shape[0] != NS or gamma.shape[0] != NTHETA * NTHETA:
        raise ValueError(f"state must have {NS} entries and gamma {NTHETA * NTHETA}")
    status, steps, seconds = simulate_batch(
        records, np.asarray(exo)[None], np.asarray(noise)[None], np.asarray(state)[None],
        np.asarray(gamma)[None], np.asarray(trace)[None], decimate)
    return int(status[0]), int(steps[0]), seconds


# =============================================================================================
# Extended Kalman filter observer (observer.kind: ekf). Specified in docs/kernel.md, section
# "EKF observer"; the plain-NumPy twin is tests/reference_ekf.py. Runs of one structure (the
# Lyapunov batch's, and the filter order) advance in lockstep, in blocks of 1, 2, 4 or 8 laid
# out [entry][run] as above: the measurement update, the covariance's propagation, the RK4
# sub-steps and the check are ekf_lanes.h's vector code; what happens once per sample run by
# run (the reading, the detector, the sampled controller, the trace row) are the one-run step
# functions above (control/feedback of eq. 5, sample_control, quantize), at the block's
# stride. A single run is a block of one, through the same code.
# =============================================================================================

cdef extern from "ekf_lanes.h" nogil:
    # Rows of the EKF's per-run parameters (row r of run b is EQ[r * w + b]); the step of a
    # block of w runs (w = 1, 2, 4 or 8), n the filter order.
    enum:
        EQ_S, EQ_QDT, EQ_R0, EQ_R1, EQ_ALPHA0, EQ_ALPHA1, EQ_FADE_TAU, NEQ
    void ekf_update(int w, const Uniform* U, int n, const double* EQ, double* X,
                    const double* zx, const double* zy, double* C)
    void ekf_propagate(int w, const Uniform* U, int n, const double* EQ, const double* X,
                       const double* ux, const double* uy, const double* alpha, double* C)
    void ekf_rk4(int w, const Uniform* U, int n, const double* Q, double* X, const double* wc,
                 const double* I)
    void ekf_check(int w, int n, const double* Q, const double* X, const double* C, int* status)


cdef enum:
    # A block's workspace, per run: state, covariance (NE x NE), parameters (Lyapunov's and
    # the EKF's), the stage inputs (3 I_ROWS), and the reading, control, carousel rate and
    # fading factor of the sample (6).
    EKF_BLOCK_ENTRIES = NS + NE * NE + NQ + NEQ + 3 * I_ROWS + 6


cdef void fill_ekf_lane(const Params* p, double* eq, int w) noexcept nogil:
    # One run's column of the EKF's per-run parameters, from the record's ekf_* block: the
    # scales, the process noise per sample, the measurement noise scaled, the fading.
    cdef int i, h0 = 0 if p.meas_pos != 0 else 2
    for i in range(NE):
        eq[(EQ_S + i) * w] = p.ekf_s[i]
        eq[(EQ_QDT + i) * w] = p.ekf_q[i] * p.dt if i < p.ekf_n else 0.0
    eq[EQ_R0 * w] = p.ekf_r[0] / (p.ekf_s[h0] * p.ekf_s[h0])
    eq[EQ_R1 * w] = p.ekf_r[1] / (p.ekf_s[h0 + 1] * p.ekf_s[h0 + 1])
    eq[EQ_ALPHA0 * w] = p.ekf_alpha
    eq[EQ_ALPHA1 * w] = p.ekf_alpha_end
    eq[EQ_FADE_TAU * w] = p.ekf_fade_tau


cdef inline double fading_factor(const double* eq, const double* X, int w) noexcept nogil:
    # The fading factor of this sample: from alpha0 to alpha1 with the time constant tau,
    # counted from the last reset.
    if eq[EQ_FADE_TAU * w] > 0.0:
        return eq[EQ_ALPHA1 * w] + (eq[EQ_ALPHA0 * w] - eq[EQ_ALPHA1 * w]) * exp(
            -(X[S_CLOCK * w] - X[S_TRESET * w]) / eq[EQ_FADE_TAU * w])
    return eq[EQ_ALPHA0 * w]


cdef void ekf_load_run(const Batch* B, Py_ssize_t rb, int n, double* X, double* C,
                       int w) noexcept nogil:
    # Run rb's state and covariance (n x n, row-major) into its column of a block.
    cdef int i, j
    for i in range(NS):
        X[i * w] = B.state[rb * NS + i]
    for i in range(NE * NE):
        C[i * w] = 0.0
    for i in range(n):
        for j in range(n):
            C[(NE * i + j) * w] = B.gamma[rb * n * n + n * i + j]


cdef void ekf_save_run(const Batch* B, Py_ssize_t rb, int n, const double* X, const double* C,
                       int w) noexcept nogil:
    cdef int i, j
    for i in range(NS):
        B.state[rb * NS + i] = X[i * w]
    for i in range(n):
        for j in range(n):
            B.gamma[rb * n * n + n * i + j] = C[(NE * i + j) * w]


cdef void ekf_run_block(lanes* block, const Uniform* U, int n, const Batch* B,
                        Py_ssize_t b0) noexcept nogil:
    # Runs b0 .. b0 + W - 1 of the batch, in lockstep over its samples (the steps of
    # docs/kernel.md, "EKF observer", "One sample k"). block is the workspace
    # (EKF_BLOCK_ENTRIES entries of W runs); a run that diverges is frozen (its state,
    # covariance and status kept as of that sample) while the others go on.
    cdef int W = sizeof(lanes) // sizeof(double)
    cdef double* X = &block[0].v[0]
    cdef double* C = X + NS * W
    cdef double* Q = C + NE * NE * W
    cdef double* EQ = Q + NQ * W
    cdef double* I = EQ + NEQ * W
    cdef double* zx = I + 3 * I_ROWS * W
    cdef double* zy = zx + W
    cdef double* ux = zy + W
    cdef double* uy = ux + W
    cdef double* wc = uy + W
    cdef double* alpha = wc + W
    cdef const double* exo[MAXW]
    cdef const double* noise[MAXW]
    cdef const double* e
    cdef double* x
    cdef double* q
    cdef double* row
    cdef bint live[MAXW]
    cdef int st[MAXW]
    cdef int b, i, s, nlive = W, sub = U.sub
    cdef Py_ssize_t k, rb
    for b in range(W):
        rb = b0 + b
        fill_lane(&B.par[rb], Q + b, W)
        fill_ekf_lane(&B.par[rb], EQ + b, W)
        exo[b] = B.exo + rb * B.exo_run
        noise[b] = B.noise + rb * B.noise_run
        live[b] = True
        B.status[rb] = STATUS_OK
        B.steps[rb] = 0
        ekf_load_run(B, rb, n, X + b, C + b, W)

    for k in range(B.n):
        # 0. The reading of this sample instant (after the ADC in sampled mode), the carousel's
        # rate (constant over the sample); a detected change re-opens the Omega and parameter
        # block of the covariance.
        for b in range(W):
            x = X + b
            q = Q + b
            wc[b] = carousel_rate(q, W, x[S_CLOCK * W])
            read_sensor(U, q, x, W, noise[b][k * B.noise_row], noise[b][k * B.noise_row + 1],
                        &zx[b], &zy[b])
            if change_detected(U, q, x, W, zx[b], zy[b]):
                for i in range(8):
                    C[(NE + 1) * (4 + i) * W + b] = (C[(NE + 1) * (4 + i) * W + b]
                                                     + Q[(Q_RESET + i) * W + b])
        # 1. Measurement update of the mean and the covariance.
        ekf_update(W, U, n, EQ, X, zx, zy, C)
        for b in range(W):
            x = X + b
            q = Q + b
            e = exo[b] + 2 * k * sub * B.exo_row
            # 2. Sampled mode: the DAC gets the control computed from the updated estimate.
            if U.sampled:
                sample_control(U, q, x, W, wc[b], e[1], e[2])
            control(U, q, x, W, wc[b], e[1], e[2], &ux[b], &uy[b])
            if B.trace != NULL and k % B.decimate == 0 and live[b]:
                row = B.trace + (b0 + b) * B.trace_run + (k // B.decimate) * B.trace_row
                for i in range(T_UX):
                    row[i * B.trace_col] = x[i * W]  # the state's first T_UX entries (contract.h)
                row[T_UX * B.trace_col] = ux[b]
                row[T_UY * B.trace_col] = uy[b]
                row[T_ZX * B.trace_col] = zx[b]
                row[T_ZY * B.trace_col] = zy[b]
            alpha[b] = fading_factor(EQ + b, x, W)
        # 3. Covariance to the next sample, Jacobian at the updated mean.
        ekf_propagate(W, U, n, EQ, X, ux, uy, alpha, C)
        # 4. Plant and mean together, continuous control from the mean (or the DAC's u); the
        # stages' inputs as the Lyapunov kernel's: Omega, Omega' (from the parabola through
        # the three instants), bx, by at the sub-step's start, middle and end.
        for s in range(sub):
            for b in range(W):
                e = exo[b] + 2 * (k * sub + s) * B.exo_row
                for i in range(3):
                    I[I_ROWS * i * W + b] = e[i * B.exo_row]
                    I[(I_ROWS * i + 2) * W + b] = e[i * B.exo_row + 1]
                    I[(I_ROWS * i + 3) * W + b] = e[i * B.exo_row + 2]
                I[W + b] = (-3.0 * I[b] + 4.0 * I[I_ROWS * W + b] - I[2 * I_ROWS * W + b]) / U.h
                I[(I_ROWS + 1) * W + b] = (I[2 * I_ROWS * W + b] - I[b]) / U.h
                I[(2 * I_ROWS + 1) * W + b] = (I[b] - 4.0 * I[I_ROWS * W + b]
                                               + 3.0 * I[2 * I_ROWS * W + b]) / U.h
            ekf_rk4(W, U, n, Q, X, wc, I)
        for b in range(W):
            X[S_CLOCK * W + b] = X[S_CLOCK * W + b] + U.dt
        # 5. The divergence check.
        ekf_check(W, n, Q, X, C, st)
        for b in range(W):
            if not live[b]:
                continue
            rb = b0 + b
            B.steps[rb] = k + 1
            if st[b] != STATUS_OK:
                B.status[rb] = st[b]
                live[b] = False
                nlive -= 1
                ekf_save_run(B, rb, n, X + b, C + b, W)
        if nlive == 0:
            break
    for b in range(W):
        if live[b]:
            ekf_save_run(B, b0 + b, n, X + b, C + b, W)


def simulate_ekf_batch(p, const double[:, :, :] exo, const double[:, :, :] noise,
                       double[:, ::1] state, double[:, ::1] cov, double[:, :, :] trace,
                       int decimate, int block=DEFAULT_BLOCK):
    """Advance a batch of runs with the EKF observer by ``noise.shape[1]`` samples, in lockstep.

    Run b is what :func:`simulate_ekf` does with ``p[b]``, ``exo[b]``, ``noise[b]``,
    ``state[b]``, ``cov[b]`` and ``trace[b]``, bit for bit (``docs/kernel.md``, "EKF
    observer"). The arrays are those of :func:`simulate_batch`, ``cov`` ``(B, n * n)`` in place
    of Gamma. The runs must share their flags, sample period, sub-steps and filter order
    ``ekf_n`` (ValueError otherwise). A run that diverges stops alone: its state and
    covariance are kept as of that sample, the others go on. ``block`` is the widest block of
    runs stepped side by side (1, 2, 4 or 8); it changes no result, only the speed. Returns
    ``(status, steps, kernel_seconds)``: two arrays of B entries and the batch's kernel time.
    """
    cdef const Params[::1] par = read_records(p, False)
    cdef Py_ssize_t nb = par.shape[0]
    cdef Uniform U = uniform_of(&par[0])
    cdef int order = par[0].ekf_n
    if order != 12 and order != NE:
        raise ValueError(f"the filter order ekf_n must be 12 or 13, got {order}")
    check_batch(par, exo, noise, state, cov, trace, "cov", order * order, True, block)
    cdef bint record = check_inputs(U.sub, exo[0], noise[0], trace[0], decimate)
    status = np.zeros(nb, dtype=np.intc)
    steps = np.zeros(nb, dtype=np.intp)
    cdef int[::1] status_v = status
    cdef Py_ssize_t[::1] steps_v = steps
    cdef Batch B = batch_of(par, exo, noise, state, cov, trace, record, decimate, status_v, steps_v)
    cdef double* ws = workspace(EKF_BLOCK_ENTRIES)
    cdef double t_start, t_end
    cdef Py_ssize_t b0 = 0
    cdef int w
    with nogil:
        t_start = now()
        while b0 < nb:
            w = block_width(nb - b0, block)
            if w == 8:
                ekf_run_block(<lane8*>ws, &U, order, &B, b0)
            elif w == 4:
                ekf_run_block(<lane4*>ws, &U, order, &B, b0)
            elif w == 2:
                ekf_run_block(<lane2*>ws, &U, order, &B, b0)
            else:
                ekf_run_block(<lane1*>ws, &U, order, &B, b0)
            b0 += w
        t_end = now()
    free(ws)
    return status, steps, t_end - t_start


def simulate_ekf(p, const double[:, ::1] exo, const double[:, ::1] noise,
                 double[::1] state, double[::1] cov, double[:, :] trace, int decimate):
    """Advance the closed loop with the EKF observer by ``noise.shape[0]`` samples.

    The same contract as :func:`simulate` (``docs/kernel.md``, section "EKF observer"), but
    the EKF reads the ``ekf_*`` block of ``p`` too, and ``cov`` is the filter covariance,
    ``n x n`` row-major in scaled coordinates (``n = p["ekf_n"]``, 12 or 13), in place of Gamma.
    ``state`` and ``cov`` are updated in place. Returns ``(status, steps_done,
    kernel_seconds)``. A batch of one of :func:`simulate_ekf_batch`: the same code.
    """
    records = np.asarray(p).reshape(-1)
    cdef const Params[::1] par = read_records(records, True)
    cdef int order = par[0].ekf_n
    if order != 12 and order != NE:
        raise ValueError(f"the filter order ekf_n must be 12 or 13, got {order}")
    if state.shape[0] != NS or cov.shape[0] != order * order:
        raise ValueError(f"state must have {NS} entries and cov {order * order}")
    status, steps, seconds = simulate_ekf_batch(
        records, np.asarray(exo)[None], np.asarray(noise)[None], np.asarray(state)[None],
        np.asarray(cov)[None], np.asarray(trace)[None], decimate)
    return int(status[0]), int(steps[0]), seconds


# =============================================================================================
# Start-up fit (observer.startup_fit_s; gyrocli/pipeline/startup_fit.py): the plant of eq. 1 driven by
# a known control, integrated with its sensitivities to the 12 unknowns (initial state, seven
# parameters, a constant rate) by classical RK4, the control at the stages given.
# =============================================================================================

cdef inline void fit_rhs(const double* q, const double* Z, double ux, double uy,
                         double* D) noexcept nogil:
    # Z is 4 x 13 row-major: column 0 the state, 1..12 the sensitivities.
    cdef double kxx = q[4], kyy = q[5], kxy = q[6], dxx = q[7], dyy = q[8], dxy = q[9]
    cdef double inv_m = q[10], om = q[11]
    cdef double x, y, vx, vy
    cdef int j
    for j in range(13):
        D[j] = Z[26 + j]
        D[13 + j] = Z[39 + j]
        D[26 + j] = -kxx * Z[j] - kxy * Z[13 + j] - dxx * Z[26 + j] + (2.0 * om - dxy) * Z[39 + j]
        D[39 + j] = -kxy * Z[j] - kyy * Z[13 + j] - (dxy + 2.0 * om) * Z[26 + j] - dyy * Z[39 + j]
    x = Z[0]
    y = Z[13]
    vx = Z[26]
    vy = Z[39]
    D[26] += inv_m * ux
    D[39] += inv_m * uy
    # The regressors: d(acceleration)/d(unknown) at the state, into columns 5..12.
    D[26 + 5] -= x
    D[26 + 7] -= y
    D[26 + 8] -= vx
    D[26 + 10] -= vy
    D[26 + 11] += ux
    D[26 + 12] += 2.0 * vy
    D[39 + 6] -= y
    D[39 + 7] -= x
    D[39 + 9] -= vy
    D[39 + 10] -= vx
    D[39 + 11] += uy
    D[39 + 12] -= 2.0 * vx


def fit_sensitivities(const double[::1] q, const double[:, ::1] u, const double[:, ::1] umid,
                      double dt, double[:, ::1] v, double[:, :, ::1] sv):
    """Velocities ``v`` (n, 2) and their sensitivities ``sv`` (n, 2, 12) of the fit's model.

    ``q``: x0 (4), kxx/m, kyy/m, kxy/m, dxx/m, dyy/m, dxy/m, 1/m, Omega. ``u`` (n + 1, 2): the
    control at the samples; ``umid`` (n, 2): at the half-samples.
    """
    cdef Py_ssize_t n = v.shape[0], k
    if q.shape[0] != 12 or u.shape[0] != n + 1 or umid.shape[0] != n or sv.shape[0] != n:
        raise ValueError("fit_sensitivities: inconsistent shapes")
    cdef double Z[52]
    cdef double T[52]
    cdef double k1[52]
    cdef double k2[52]
    cdef double k3[52]
    cdef double k4[52]
    cdef int i, j
    for i in range(52):
        Z[i] = 0.0
    for i in range(4):
        Z[13 * i] = q[i]
        Z[13 * i + 1 + i] = 1.0
    with nogil:
        for k in range(n):
            v[k, 0] = Z[26]
            v[k, 1] = Z[39]
            for j in range(12):
                sv[k, 0, j] = Z[27 + j]
                sv[k, 1, j] = Z[40 + j]
            fit_rhs(&q[0], Z, u[k, 0], u[k, 1], k1)
            for i in range(52):
                T[i] = Z[i] + 0.5 * dt * k1[i]
            fit_rhs(&q[0], T, umid[k, 0], umid[k, 1], k2)
            for i in range(52):
                T[i] = Z[i] + 0.5 * dt * k2[i]
            fit_rhs(&q[0], T, umid[k, 0], umid[k, 1], k3)
            for i in range(52):
                T[i] = Z[i] + dt * k3[i]
            fit_rhs(&q[0], T, u[k + 1, 0], u[k + 1, 1], k4)
            for i in range(52):
                Z[i] = Z[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

/*
 * methods.h -- the contract of the direct-angle methods' kernel (_methods.pyx), written once.
 *
 * controller.kind whole_angle and energy_mode_tuning run on an entry point of their own: they
 * have no observer, read position and velocity, and carry the loops' states. What they share
 * with the paper's kernel is taken from its contract (contract.h), not written again: the true
 * plant and the integration settings are the fields of a Params record (its "Plant" section and
 * dt, sub, runaway), filled by the same code (gyrocli/kernel/inputs.py, plant_fields), and the
 * status codes are its STATUS_*. What is theirs alone is defined here, in the format of
 * contract.h (one field per line, "int" or "double", a description comment; flags are int): the
 * controller's settings (MethodParams), the state (MethodState) and the trace row
 * (MethodTraceRow), read by Cython through the declarations contract.py generates from this
 * file at build time (methods.pxi). gyrocli/kernel/methods_inputs.py fills a MethodParams record
 * by field name and names the state's and the trace's columns from the dtypes _methods.pyx
 * derives from these structs. The laws are in docs/methods.md.
 */
#ifndef GYROCLI_KERNEL_METHODS_H
#define GYROCLI_KERNEL_METHODS_H

#include "contract.h"

/* The status code the direct methods add to the paper kernel's STATUS_*. */
enum { METHOD_LOST = 3 };
_Static_assert(METHOD_LOST > STATUS_RUNAWAY, "METHOD_LOST follows the contract's status codes");

typedef struct {
    /* -- Controller (per unit mass: u = mass a) -- */
    int loops_on;          /* 0: calibration phase, open loop, the excitation beta the only force */
    double mass;           /* the mass the controller assumes (kg) */
    double w;              /* carrier frequency of the averaged variables E2, Q, R, S (rad/s) */
    double e0;             /* amplitude set point E0 = a0^2 (m^2) */
    double t11;            /* fixed stiffness trim T q added to the acceleration (1/s^2) */
    double t12;            /* ... */
    double t22;            /* ... */
    double f11;            /* damping feed-forward F q' added to the acceleration (1/s) */
    double f12;            /* ... */
    double f22;            /* ... */
    int weighted;          /* 1: energy force -ke (E2/E0 - 1) W q' (weighted energy control); */
                           /* 0: PI amplitude loop along the antinode */
    double w11;            /* weighting matrix W = D_hat / d_bar (dimensionless) */
    double w12;            /* ... */
    double w22;            /* ... */
    double ke;             /* amplitude loop's proportional gain on E2/E0 - 1 (1/s) */
    double kei;            /* amplitude loop's integral gain (1/s^2) */
    double kq;             /* quadrature loop's proportional gain on Q/E0 (1/s) */
    double kqi;            /* quadrature loop's integral gain (1/s^2) */
    int adapt_trim;        /* 1: the trim is [[k1, k2], [k2, -k1]] q with k1, k2 adapted on Q */
    double gamma;          /* mode-tuning adaptation gain (1/s^3) */
    double lost;           /* E2 below lost * E0 with the loops on stops the run: orbit lost */
    double wf;             /* corner of a first-order low-pass on the loops' errors (rad/s); */
                           /* 0: none, the instantaneous values */
} MethodParams;

typedef struct {
    /* -- Integrated by RK4 -- */
    double plant[4];       /* x, y, vx, vy: the true proof mass (eq. 1) */
    double int_e;          /* integral of the amplitude error E2/E0 - 1 (s) */
    double int_q;          /* integral of the quadrature error Q/E0 (s) */
    double k1;             /* mode tuning: estimate of (kxx - kyy) / 2m (1/s^2) */
    double k2;             /* mode tuning: estimate of kxy / m (1/s^2) */
    double e_filtered;     /* amplitude error through the loop filter */
    double q_filtered;     /* quadrature error through the loop filter */
} MethodState;

typedef struct {
    /* -- State and readings at the sample instant -- */
    double x;              /* true position x (m) */
    double y;              /* true position y (m) */
    double vx;             /* true velocity x (m/s) */
    double vy;             /* true velocity y (m/s) */
    double zx_pos;         /* position reading x (m) */
    double zy_pos;         /* position reading y (m) */
    double zx;             /* velocity reading x (m/s) */
    double zy;             /* velocity reading y (m/s) */
    /* -- The averaged variables of the readings -- */
    double e2;             /* E2 (m^2) */
    double q;              /* Q (m^2) */
    double r;              /* R (m^2) */
    double s;              /* S (m^2) */
    /* -- The loops' states and the control -- */
    double int_e;          /* integral of the amplitude error (s) */
    double int_q;          /* integral of the quadrature error (s) */
    double k1_hat;         /* mode tuning's k1 (1/s^2) */
    double k2_hat;         /* mode tuning's k2 (1/s^2) */
    double e_filtered;     /* filtered amplitude error */
    double q_filtered;     /* filtered quadrature error */
    double ux;             /* control force x (N) */
    double uy;             /* control force y (N) */
} MethodTraceRow;

enum {
    METHOD_NX = sizeof(MethodState) / sizeof(double),
    METHOD_NT = sizeof(MethodTraceRow) / sizeof(double)
};

/* The true proof mass leads the state and the trace row as in the paper's kernel (contract.h). */
_Static_assert(offsetof(MethodState, plant) == offsetof(State, plant), "state: plant first");
_Static_assert(offsetof(MethodTraceRow, x) == offsetof(TraceRow, x), "trace: x, y, vx, vy first");
_Static_assert(offsetof(MethodTraceRow, vy) == offsetof(TraceRow, vy), "trace: x, y, vx, vy first");

#endif

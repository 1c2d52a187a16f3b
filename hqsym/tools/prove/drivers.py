"""The C that Frama-C analyses beside the generated code: the EVA drivers of every entry point (one
file for the runtime's entries, one for the Crazyflie adapter's tick) and the models of the libm
functions EVA has no builtin for.

The drivers are written in hqsym's names and renamed to the design's prefix; their bounds are the
runtime header's (:func:`driver_source`, :func:`driver_bounds`), their parameter boxes
:mod:`hqsym.tools.prove.entries`'.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict

from hqsym.codegen import rename
from hqsym.designs.design import Design
from hqsym.tools.prove.entries import Bounds, _param_box, retuned_box

# ------------------------------------------------------------------------------------------------
# the drivers (hqsym's names; renamed to the design's prefix)

_DRIVER = r"""/* hqsym prove: the Frama-C EVA drivers of one design (prove/drivers.py writes
 * them; the bounds are the runtime header's). Build with -DHQSYM_FLOAT32 for float32. */
#include <__fc_builtin.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "hqsym_runtime.h"

#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
#define RANGE(lo, hi) Frama_C_float_interval((float)(lo), (float)(hi))
#define POS_MIN 0x1p-149f         /* the smallest positive float */
#define BELOW_ONE 0x1.fffffep-1f  /* the largest float below 1 */
#define TIMER_MAX 0x1p24f         /* t + dt with 0 < dt <= 1 stops growing at 2^24 */
#define FIN_MAX 0x1p62f
#define JUMP_TEST hqsym_jump_test_f32
#define PARAMS_VALID hqsym_params_valid_f32
#define CONTROL_LAW hqsym_control_law_f32
#define CONTROL_LAW_N_OUT HQSYM_CONTROL_LAW_F32_N_OUT
#else
#include "hqsym_generated.h"
#define RANGE(lo, hi) Frama_C_double_interval((double)(lo), (double)(hi))
#define POS_MIN 0x1p-1074
#define BELOW_ONE 0x1.fffffffffffffp-1
#define TIMER_MAX 0x1p53
#define FIN_MAX 0x1p510
#define JUMP_TEST hqsym_jump_test
#define PARAMS_VALID hqsym_params_valid
#define CONTROL_LAW hqsym_control_law
#define CONTROL_LAW_N_OUT HQSYM_CONTROL_LAW_N_OUT
#endif

typedef hqsym_real real;

/* the documented bounds: hqsym prove copied them from the runtime header */
#define B_POSITION @position@
#define B_VELOCITY @velocity@
#define B_ACCELERATION @acceleration@
#define B_JERK @jerk@
#define B_RATE @rate@
#define B_QUAT (1.0 + @quat_norm_tol@)
#define B_DT @dt_max@
#define B_STATE @max_state@
#define B_PARAM @max_param@
#define B_HOLD @max_hold_time@
#define B_UNIT (1.0 + 1e-6) /* a normalised quaternion's components, with rounding */
/* the bound an interval analysis proves for a normalised component q_i / |q| of an accepted q
 * (|q_i| <= B_QUAT, |q| >= 1 - tol: it does not relate q_i to |q|), with rounding: what update
 * stores in the lifting memory, so the invariant below is one EVA can check */
#define B_QPREV (B_QUAT / (1.0 - @quat_norm_tol@) + 1e-6)

#define N_PARAM_FIELDS @n_param_fields@
#define PARAM_FIELDS(p) @param_fields@
#define N_INPUT_FIELDS @n_input_fields@
#define INPUT_FIELDS(sp, ms, dt) @input_fields@

static real prv_within(double b) { return RANGE(-b, b); }

/* any bit pattern: any finite value, NaN or +-Inf */
static real prv_any_real(void) {
    real x;
    Frama_C_make_unknown((char *)&x, sizeof(x));
    return x;
}

static void prv_any_bytes(void *p, size_t n) { Frama_C_make_unknown((char *)p, n); }

static real prv_infinity(int s) { return s == 1 ? (real)INFINITY : (real)-INFINITY; }

/* any finite value whose square is finite (EVA squares an interval around 0 without relating
 * the two factors: beyond this, the sum of squares of a quaternion with one infinite component
 * could be +Inf - Inf for it, and it could not decide the rejection) */
static real prv_finite(void) { return RANGE(-FIN_MAX, FIN_MAX); }

static void prv_within3(real *x, double b) {
    int i;
    for (i = 0; i < 3; ++i) {
        x[i] = prv_within(b);
    }
}

static void prv_within4(real *q, double b) {
    int i;
    for (i = 0; i < 4; ++i) {
        q[i] = prv_within(b);
    }
}

/* a box that holds every setpoint, measurement and dt update accepts */
static void prv_accepted_inputs(hqsym_setpoint_t *sp, hqsym_measurement_t *ms, real *dt) {
    prv_within3(sp->pd, B_POSITION);
    prv_within3(sp->vd, B_VELOCITY);
    prv_within3(sp->ad, B_ACCELERATION);
    prv_within3(sp->jd, B_JERK);
    prv_within3(sp->wd, B_RATE);
    prv_within4(sp->qd, B_QUAT);
    prv_within3(ms->p, B_POSITION);
    prv_within3(ms->v, B_VELOCITY);
    prv_within4(ms->q, B_QUAT);
    *dt = RANGE(POS_MIN, B_DT);
}

/* every state update can reach from init: it commits z and b1 clipped to their boxes (the
 * state bound when a box is off), h = +-1 and the normalised lifting memory; reset and set_params
 * keep that; a rejected call changes the monitor only (its timers add dt <= DT_MAX) */
static void prv_reachable_state(hqsym_controller_t *c) {
    const real zb = c->params.z_max > 0 ? c->params.z_max : (real)B_STATE;
    const real bb = c->params.b1_max > 0 ? c->params.b1_max : (real)B_STATE;
    int i;
    for (i = 0; i < 3; ++i) {
        c->state.z[i] = RANGE(-zb, zb);
        c->state.b1[i] = RANGE(-bb, bb);
    }
    c->state.h = Frama_C_nondet(0, 1) ? (real)1.0 : (real)-1.0;
    c->state.has_prev = Frama_C_nondet(0, 1);
    prv_within4(c->state.q_prev, B_QPREV);
    prv_within4(c->state.qd_prev, B_QPREV);
    c->monitor.n_updates = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.n_accepted = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.n_rejected = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.n_jumps = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.rejection_streak = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.hold_timer = RANGE(0, TIMER_MAX);
    c->monitor.stale_timer = RANGE(0, TIMER_MAX);
    c->monitor.last_T = prv_within(1e30); /* a finite command, only copied */
    prv_within3(c->monitor.last_omega, 1e30);
    c->monitor.last_dt = RANGE(0, B_DT);
}

/* the boxes prv_reachable_state assumes for z and b1 (and h within [-1, 1]), checked after
 * update: the inductive step (from any state inside the boxes, with any accepted input, update
 * lands inside them again). h = +-1 itself is not an interval fact (EVA joins {-1, 1} into
 * [-1, 1]): update only negates it or keeps it, set_logic validates it (docs/runtime.md) */
static void prv_check_boxes(const hqsym_controller_t *c) {
    const real zb = c->params.z_max > 0 ? c->params.z_max : (real)B_STATE;
    const real bb = c->params.b1_max > 0 ? c->params.b1_max : (real)B_STATE;
    int i;
    for (i = 0; i < 3; ++i) {
        /*@ check inductive_z: -zb <= c->state.z[i] <= zb; */
        /*@ check inductive_b1: -bb <= c->state.b1[i] <= bb; */
    }
    /*@ check inductive_h: -1.0 <= c->state.h <= 1.0; */
}

/* all of prv_reachable_state's state: the boxes and the lifting memory */
static void prv_check_reachable(const hqsym_controller_t *c) {
    int i;
    prv_check_boxes(c);
    for (i = 0; i < 4; ++i) {
        /*@ check inductive_q_prev: -B_QPREV <= c->state.q_prev[i] <= B_QPREV; */
        /*@ check inductive_qd_prev: -B_QPREV <= c->state.qd_prev[i] <= B_QPREV; */
    }
}

/* ---- finite entries: -warn-special-float non-finite ---- */

void prove_update(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    real dt;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_reachable_state(&ctl);
    prv_accepted_inputs(&sp, &ms, &dt);
    (void)hqsym_update(&ctl, &sp, &ms, dt, &out);
    prv_check_boxes(&ctl);
}

/* two real consecutive updates from init, with the defaults and any accepted inputs: no state is
 * assumed (the base case of the invariant, and its step checked twice) */
void prove_update_two_steps(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    real dt;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_check_reachable(&ctl);
    prv_accepted_inputs(&sp, &ms, &dt);
    (void)hqsym_update(&ctl, &sp, &ms, dt, &out);
    prv_check_reachable(&ctl);
    prv_accepted_inputs(&sp, &ms, &dt);
    (void)hqsym_update(&ctl, &sp, &ms, dt, &out);
    prv_check_reachable(&ctl);
}

/* update with the parameters prm holds (their law box set by the caller), every option over its
 * range, once init accepts them */
static void prv_update_with(hqsym_params_t *prm) {
    hqsym_controller_t ctl;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    real dt;
    prm->thrust_max = RANGE(0, B_PARAM);
    prm->rate_max = RANGE(0, B_PARAM);
    prm->stale_time = RANGE(0, B_HOLD);
    prm->hold_time = RANGE(0, B_HOLD);
    prm->fallback_thrust_ratio = RANGE(0, 2);
    if (hqsym_init(&ctl, prm) != HQSYM_OK) {
        return;
    }
    prv_reachable_state(&ctl);
    prv_accepted_inputs(&sp, &ms, &dt);
    (void)hqsym_update(&ctl, &sp, &ms, dt, &out);
    /* no box check here: with the parameters intervals, z <= z_max relates two intervals,
     * which a non-relational domain cannot show; prove_update checks it at the defaults */
}

void prove_update_params(void) {
    hqsym_params_t prm;
    hqsym_params_default(&prm);
@param_box@
    prv_update_with(&prm);
}

void prove_update_retuned(void) {
    hqsym_params_t prm;
    hqsym_params_default(&prm);
@retuned_box@
    prv_update_with(&prm);
}

void prove_jump_test(void) {
    hqsym_params_t prm;
    hqsym_controller_t ctl;
    real ref[HQSYM_N_REF], meas[HQSYM_N_MEAS], state[HQSYM_N_STATE];
    real h_eta1 = 0, jump = 0;
    const real *arg[4];
    real *res[2];
    int i;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_reachable_state(&ctl);
    prv_within3(ref + HQSYM_REF_PD, B_POSITION);
    prv_within3(ref + HQSYM_REF_VD, B_VELOCITY);
    prv_within3(ref + HQSYM_REF_AD, B_ACCELERATION);
    prv_within3(ref + HQSYM_REF_JD, B_JERK);
    prv_within3(ref + HQSYM_REF_WD, B_RATE);
    prv_within4(ref + HQSYM_REF_QD, B_UNIT);
    prv_within3(meas + HQSYM_MEAS_P, B_POSITION);
    prv_within3(meas + HQSYM_MEAS_V, B_VELOCITY);
    prv_within4(meas + HQSYM_MEAS_Q, B_UNIT);
    for (i = 0; i < 3; ++i) {
        state[HQSYM_STATE_Z + i] = ctl.state.z[i];
        state[HQSYM_STATE_B1 + i] = ctl.state.b1[i];
    }
    state[HQSYM_STATE_H] = ctl.state.h;
    arg[0] = ref;
    arg[1] = meas;
    arg[2] = state;
    arg[3] = ctl.law_params;
    res[0] = &h_eta1;
    res[1] = &jump;
    (void)JUMP_TEST(arg, res);
}

/* ---- ub entries: -warn-special-float none (NaN and Inf propagate; any input bits) ---- */

void prove_init(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_status_t st;
    int i, s;
    prv_any_bytes(&prm, sizeof(prm));
    (void)hqsym_init(&ctl, &prm);
    (void)hqsym_init(NULL, &prm);
    (void)hqsym_init(&ctl, NULL);
    /*@ loop unroll @n_param_fields@; */
    for (i = 0; i < N_PARAM_FIELDS; ++i) {
        /*@ loop unroll 2; */
        for (s = 1; s < 3; ++s) {
            real *const fields[N_PARAM_FIELDS] = {PARAM_FIELDS(prm)};
            prv_any_bytes(&prm, sizeof(prm));
            *fields[i] = prv_infinity(s);
            st = hqsym_init(&ctl, &prm);
            /*@ check rejects_infinite_parameter: st == HQSYM_ERR_PARAM; */
        }
    }
}

void prove_set_params(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_status_t st;
    int i, s;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_reachable_state(&ctl);
    prv_any_bytes(&prm, sizeof(prm));
    (void)hqsym_set_params(&ctl, &prm);
    (void)hqsym_set_params(NULL, &prm);
    (void)hqsym_set_params(&ctl, NULL);
    /*@ loop unroll @n_param_fields@; */
    for (i = 0; i < N_PARAM_FIELDS; ++i) {
        /*@ loop unroll 2; */
        for (s = 1; s < 3; ++s) {
            real *const fields[N_PARAM_FIELDS] = {PARAM_FIELDS(prm)};
            prv_any_bytes(&prm, sizeof(prm));
            *fields[i] = prv_infinity(s);
            st = hqsym_set_params(&ctl, &prm);
            /*@ check rejects_infinite_parameter: st == HQSYM_ERR_PARAM; */
        }
    }
}

void prove_params_valid(void) {
    real vec[HQSYM_N_LAW_PARAMS];
    real valid = 0, rule = 0;
    const real *arg[1];
    real *res[2];
    arg[0] = vec;
    res[0] = &valid;
    res[1] = &rule;
    prv_any_bytes(vec, sizeof(vec));
    (void)PARAMS_VALID(arg, res);
}

void prove_update_any(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    hqsym_status_t st;
    int i, s;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    /* every +-Inf input field is rejected, whatever finite values the other fields hold (below
     * FIN_MAX) and whatever bits the state holds (EVA abstracts NaN's bits as both signs'
     * patterns, which hold negative finite values' too: with NaN in the other fields it cannot
     * decide the rejection) */
    prv_any_bytes(&ctl.state, sizeof(ctl.state));
    /*@ loop unroll @n_input_fields@; */
    for (i = 0; i < N_INPUT_FIELDS; ++i) {
        /*@ loop unroll 2; */
        for (s = 1; s < 3; ++s) {
            real dt;
            real *const fields[N_INPUT_FIELDS] = {INPUT_FIELDS(sp, ms, dt)};
            int k;
            /*@ loop unroll @n_input_fields@; */
            for (k = 0; k < N_INPUT_FIELDS; ++k) {
                *fields[k] = prv_finite();
            }
            *fields[i] = prv_infinity(s);
            st = hqsym_update(&ctl, &sp, &ms, dt, &out);
            /*@ check rejects_infinite_input: st != HQSYM_OK; */
        }
    }
    /* any input, state and monitor bits (a caller's write), initialised or not */
    prv_any_bytes(&ctl.monitor, sizeof(ctl.monitor));
    ctl.monitor.last_status = (hqsym_status_t)Frama_C_interval(0, HQSYM_N_STATUS - 1);
    if (Frama_C_nondet(0, 1)) {
        ctl.magic = 0u;
    }
    prv_any_bytes(&sp, sizeof(sp));
    prv_any_bytes(&ms, sizeof(ms));
    (void)hqsym_update(&ctl, Frama_C_nondet_ptr(&sp, NULL), Frama_C_nondet_ptr(&ms, NULL),
                       prv_any_real(), &out);
    (void)hqsym_update(NULL, &sp, &ms, prv_any_real(), &out);
    (void)hqsym_update(&ctl, &sp, &ms, prv_any_real(), NULL);
}

void prove_set_logic(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_status_t st;
    int s;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_any_bytes(&ctl.state, sizeof(ctl.state));
    /*@ loop unroll 2; */
    for (s = 1; s < 3; ++s) {
        st = hqsym_set_logic(&ctl, prv_infinity(s));
        /*@ check rejects_infinite_h: st == HQSYM_ERR_STATE; */
    }
    if (Frama_C_nondet(0, 1)) {
        ctl.magic = 0u;
    }
    (void)hqsym_set_logic(&ctl, prv_any_real());
    (void)hqsym_set_logic(NULL, prv_any_real());
    (void)hqsym_reset(Frama_C_nondet_ptr(&ctl, NULL));
}

/* the generated law's CasADi entry (libm's tanh, as CasADi calls it), any input bits */
static void prv_control_law(const real *ref, const real *meas, const real *state,
                            const real *params) {
    real outs[CONTROL_LAW_N_OUT][3];
    const real *arg[4];
    real *res[CONTROL_LAW_N_OUT];
    int i;
    arg[0] = ref;
    arg[1] = meas;
    arg[2] = state;
    arg[3] = params;
    for (i = 0; i < CONTROL_LAW_N_OUT; ++i) {
        res[i] = outs[i];
    }
    (void)CONTROL_LAW(arg, res);
}

void prove_law_eval(void) {
    real ref[3 * HQSYM_N_REF], meas[3 * HQSYM_N_MEAS], state[3 * HQSYM_N_STATE];
    real params[HQSYM_N_LAW_PARAMS], out[3 * HQSYM_N_LAW_OUT];
    prv_any_bytes(ref, sizeof(ref));
    prv_any_bytes(meas, sizeof(meas));
    prv_any_bytes(state, sizeof(state));
    prv_any_bytes(params, sizeof(params));
    (void)hqsym_law_eval(ref, meas, state, params, out);
    (void)hqsym_law_eval(Frama_C_nondet_ptr(ref, NULL), meas, state, params,
                         Frama_C_nondet_ptr(out, NULL));
    (void)hqsym_law_eval_batch(Frama_C_unsigned_int_interval(0u, 3u), ref, meas, state, params,
                               out);
    (void)hqsym_law_eval_batch(3u, ref, meas, Frama_C_nondet_ptr(state, NULL), params, out);
    prv_control_law(ref, meas, state, params);
}

/* the small public functions: every status value and any other int, the sizes, the defaults */
void prove_api(void) {
    uint32_t sizes[7];
    hqsym_params_t prm;
    const char *text = hqsym_status_str((hqsym_status_t)Frama_C_interval(0, HQSYM_N_STATUS));
    volatile char first = text[0]; /* the string is readable */
    text = hqsym_status_str((hqsym_status_t)Frama_C_interval(-2147483647 - 1, 2147483647));
    first = text[0];
    (void)first;
    (void)hqsym_abi_version();
    (void)hqsym_real_size();
    hqsym_struct_sizes(sizes);
    hqsym_struct_sizes(NULL);
    hqsym_params_default(&prm);
}
"""

_EXTRA_DRIVER = r"""/* hqsym prove: the EVA drivers of the generated functions outside the
 * controller (the diagnostics, the plant step; written by hqsym/tools/prove/drivers.py).
 * Build with -DHQSYM_FLOAT32 for float32. */
#include <__fc_builtin.h>
#include <stddef.h>

#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
typedef float real;
#define DIAGNOSTICS hqsym_diagnostics_f32
#define DG(n) HQSYM_DIAGNOSTICS_F32_##n
#define PS(n) HQSYM_PLANT_STEP_F32_##n
#define PLANT_STEP hqsym_plant_step_f32
#else
#include "hqsym_generated.h"
typedef double real;
#define DIAGNOSTICS hqsym_diagnostics
#define DG(n) HQSYM_DIAGNOSTICS_##n
#define PS(n) HQSYM_PLANT_STEP_##n
#define PLANT_STEP hqsym_plant_step
#endif

static void prv_any_bytes(void *p, size_t n) { Frama_C_make_unknown((char *)p, n); }

void prove_diagnostics(void) {
    real ref[DG(IN_REF_SIZE)], meas[DG(IN_MEAS_SIZE)];
    real state[DG(IN_STATE_SIZE)], params[DG(IN_PARAMS_SIZE)];
    real q0[DG(OUT_Q0_SIZE)], mu[DG(OUT_MU_SIZE)];
    real w01[DG(OUT_OMEGA01_SIZE)], dvr[DG(OUT_DVR_SIZE)];
    real w1[DG(OUT_OMEGA1_STAR_SIZE)], mun[DG(OUT_MU_NORM_SIZE)];
    real opc[DG(OUT_ONE_PLUS_C_SIZE)];
    const real *arg[DG(N_IN)];
    real *res[DG(N_OUT)];
    prv_any_bytes(ref, sizeof(ref));
    prv_any_bytes(meas, sizeof(meas));
    prv_any_bytes(state, sizeof(state));
    prv_any_bytes(params, sizeof(params));
    arg[0] = ref;
    arg[1] = meas;
    arg[2] = state;
    arg[3] = params;
    res[0] = q0;
    res[1] = mu;
    res[2] = w01;
    res[3] = dvr;
    res[4] = w1;
    res[5] = mun;
    res[6] = opc;
    (void)DIAGNOSTICS(arg, res);
}

void prove_plant_step(void) {
    real x[PS(IN_X_SIZE)], u[PS(IN_U_SIZE)];
    real b[PS(IN_B_SIZE)], params[PS(IN_PARAMS_SIZE)];
    real dt[PS(IN_DT_SIZE)], next[PS(OUT_X_NEXT_SIZE)];
    const real *arg[PS(N_IN)];
    real *res[PS(N_OUT)];
    prv_any_bytes(x, sizeof(x));
    prv_any_bytes(u, sizeof(u));
    prv_any_bytes(b, sizeof(b));
    prv_any_bytes(params, sizeof(params));
    prv_any_bytes(dt, sizeof(dt));
    arg[0] = x;
    arg[1] = u;
    arg[2] = b;
    arg[3] = params;
    arg[4] = dt;
    res[0] = next;
    (void)PLANT_STEP(arg, res);
}
"""

_CF_DRIVER = r"""/* hqsym prove: the EVA driver of the Crazyflie adapter's tick (float32; written by
 * hqsym/tools/prove/drivers.py). */
#include <__fc_builtin.h>
#include <stddef.h>
#include <stdint.h>

#include "hqsym_crazyflie.h"

static void prv_any(void *p, size_t n) { Frama_C_make_unknown((char *)p, n); }

static stab_mode_t prv_mode(void) {
    return Frama_C_nondet(0, 1) ? modeDisable : Frama_C_nondet(0, 1) ? modeAbs : modeVelocity;
}

/* any setpoint the firmware's commander can pass: any bits in every number, a valid mode */
static void prv_setpoint(setpoint_t *sp) {
    prv_any(sp, sizeof(*sp));
    sp->velocity_body = Frama_C_nondet(0, 1) != 0;
    sp->mode.x = prv_mode();
    sp->mode.y = prv_mode();
    sp->mode.z = prv_mode();
    sp->mode.roll = prv_mode();
    sp->mode.pitch = prv_mode();
    sp->mode.yaw = prv_mode();
    sp->mode.quat = prv_mode();
}

void prove_cf_update(void) {
    static hqsym_cf_t cf;
    control_t control;
    setpoint_t sp;
    sensorData_t sensors;
    state_t state;
    int k;
    hqsym_cf_defaults(&cf);
    (void)hqsym_cf_init(&cf);
    /*@ loop unroll 2; */
    for (k = 0; k < 2; ++k) {
        if (Frama_C_nondet(0, 1)) { /* a PARAM write of any values since the last tick */
            prv_any(&cf.staged, sizeof(cf.staged));
            hqsym_cf_params_written(&cf);
        }
        prv_setpoint(&sp);
        prv_any(&sensors, sizeof(sensors));
        prv_any(&state, sizeof(state));
        hqsym_cf_update(&cf, &control, &sp, &sensors, &state,
                        Frama_C_unsigned_int_interval(0u, 0xffffffffu));
    }
    hqsym_cf_update(Frama_C_nondet_ptr(&cf, NULL), Frama_C_nondet_ptr(&control, NULL), &sp,
                    &sensors, Frama_C_nondet_ptr(&state, NULL), 0u);
    prv_any(&cf.staged, sizeof(cf.staged));
    (void)hqsym_cf_init(&cf);
    (void)hqsym_cf_check(Frama_C_nondet_ptr(&cf.staged, NULL));
    (void)hqsym_cf_test(Frama_C_nondet_ptr(&cf, NULL));
    /* the PARAM table: every index (and beyond), every name, an unknown one, NULL */
    {
        const char *name = hqsym_cf_param_name(Frama_C_unsigned_int_interval(0u, 0xffffffffu));
        float *slot = hqsym_cf_param(Frama_C_nondet_ptr(&cf, NULL), name);
        if (slot != NULL) {
            *slot = 0.0f;
        }
        (void)hqsym_cf_param(&cf, "noSuchParameter");
        (void)hqsym_cf_param_count();
    }
    /* the staging and apply callbacks, then the tick that decides them */
    cf.staging = (uint8_t)Frama_C_interval(0, 255);
    cf.apply = (uint8_t)Frama_C_interval(0, 255);
    hqsym_cf_staging_written(Frama_C_nondet_ptr(&cf, NULL));
    hqsym_cf_apply_written(Frama_C_nondet_ptr(&cf, NULL));
    (void)hqsym_cf_apply_staged(Frama_C_nondet_ptr(&cf, NULL));
}
"""

_LIBM_MODEL = r"""/* hqsym prove: models of the libm functions the generated C calls that EVA has no
 * builtin for (sqrt, sqrtf, sin, cos, atan2f, ... are EVA builtins). Each returns a superset
 * of what an IEEE-754 libm returns (the assumption docs/runtime.md states). */
#include <__fc_builtin.h>
#include <math.h>

/* exact: |x| with +0 for +-0, NaN for NaN */
double fabs(double x) { return x < 0.0 ? -x : x == 0.0 ? 0.0 : x; }
float fabsf(float x) { return x < 0.0f ? -x : x == 0.0f ? 0.0f : x; }

/* tanh: within [-1, 1] with the sign of x (+-0 and NaN returned as they are) */
double tanh(double x) {
    if (x > 0.0) {
        return Frama_C_double_interval(0.0, 1.0);
    }
    if (x < 0.0) {
        return Frama_C_double_interval(-1.0, -0.0);
    }
    return x;
}
float tanhf(float x) {
    if (x > 0.0f) {
        return Frama_C_float_interval(0.0f, 1.0f);
    }
    if (x < 0.0f) {
        return Frama_C_float_interval(-1.0f, -0.0f);
    }
    return x;
}

/* expm1: >= -1 with the sign of x; finite below the overflow threshold, +Inf above it */
double expm1(double x) {
    if (x > 0x1.62e42fefa39efp+9) {
        return x * 0x1p1023; /* overflows to +Inf: the real result is not representable */
    }
    if (x > 0.0) {
        return Frama_C_double_interval(0.0, 0x1.fffffffffffffp+1023);
    }
    if (x < 0.0) {
        return Frama_C_double_interval(-1.0, -0.0);
    }
    return x;
}
float expm1f(float x) {
    if (x > 0x1.62e42ep+6f) {
        return x * 0x1p127f;
    }
    if (x > 0.0f) {
        return Frama_C_float_interval(0.0f, 0x1.fffffep+127f);
    }
    if (x < 0.0f) {
        return Frama_C_float_interval(-1.0f, -0.0f);
    }
    return x;
}
"""


def _c_literal(x: float) -> str:
    """``x`` as a C double literal that reads back exactly."""
    return repr(float(x)) if math.isfinite(x) else "0.0"


def driver_source(design: Design, bounds: Bounds) -> str:
    """The C of every runtime entry's driver for ``design`` (renamed to its prefix), its bounds
    copied from ``bounds`` (the runtime header's, :func:`runtime_bounds`)."""
    from hqsym.symbolic.params import OPTION_NAMES

    fields = [*design.param_names, *OPTION_NAMES]
    inputs = [f"&(sp).{n}[{i}]" for n, k in (("pd", 3), ("vd", 3), ("ad", 3), ("jd", 3),
                                             ("qd", 4), ("wd", 3)) for i in range(k)]  # fmt: skip
    inputs += [f"&(ms).{n}[{i}]" for n, k in (("p", 3), ("v", 3), ("q", 4)) for i in range(k)]
    inputs.append("&(dt)")

    def ranges(box: list[tuple[str, float, float | None]]) -> str:
        return "\n".join(f"    prm.{name} = RANGE({_c_literal(lo)}, "
                         f"{'BELOW_ONE' if hi is None else _c_literal(hi)});"
                         for name, lo, hi in box)  # fmt: skip

    values: dict[str, str] = {k: _c_literal(v) for k, v in asdict(bounds).items()}
    values.update({
        "n_param_fields": str(len(fields)),
        "param_fields": ", ".join(f"&(p).{n}" for n in fields),
        "n_input_fields": str(len(inputs)),
        "input_fields": ", ".join(inputs),
        "param_box": ranges(_param_box(design)),
        "retuned_box": ranges(retuned_box(design)),
    })  # fmt: skip
    text = _DRIVER
    for key, value in values.items():
        text = text.replace(f"@{key}@", value)
    leftover = re.findall(r"@[a-z_]+@", text)
    if leftover:
        raise AssertionError(f"driver template: {leftover[0]} not replaced")
    return rename(text, design.prefix)


def driver_bounds(source: str) -> dict[str, float]:
    """The ``B_*`` bounds a driver source (:func:`driver_source`) defines, by :class:`Bounds`
    field (what a test compares with the runtime header)."""
    names = {"position": "B_POSITION", "velocity": "B_VELOCITY", "acceleration": "B_ACCELERATION",
             "jerk": "B_JERK", "rate": "B_RATE", "dt_max": "B_DT", "max_state": "B_STATE",
             "max_param": "B_PARAM", "max_hold_time": "B_HOLD"}  # fmt: skip
    out: dict[str, float] = {}
    for key, define in names.items():
        m = re.search(rf"^#define {define} (\S+)$", source, re.MULTILINE)
        if m:
            out[key] = float(m.group(1))
    m = re.search(r"^#define B_QUAT \(1\.0 \+ (\S+)\)$", source, re.MULTILINE)
    if m:
        out["quat_norm_tol"] = float(m.group(1))
    return out


def libm_model_source() -> str:
    """The C models of the libm functions EVA has no builtin for (the libm assumption)."""
    return _LIBM_MODEL


def extra_driver_source(design: Design) -> str:
    """The C of the diagnostics' and the plant step's drivers (``diagnostics``, ``plant_step``),
    renamed to ``design``'s prefix."""
    return rename(_EXTRA_DRIVER, design.prefix)


def cf_driver_source(design: Design) -> str:
    """The C of the Crazyflie adapter's tick driver (``cf_update``), renamed to ``design``'s
    prefix."""
    return rename(_CF_DRIVER, design.prefix)

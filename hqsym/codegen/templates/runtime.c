/*
 * hqsym runtime: validation, lifting, the hybrid jump, Euler integration and the fault monitor
 * around the generated control law. See hqsym_runtime.h for the contract.
 * The Python reference of this exact step is hqsym/step.py (kept line for line in sync).
 */
#include "hqsym_runtime.h"

#include <math.h>
#include <string.h>

#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
#define HQ_LAW hqsym_control_law_f32
#define HQ_PARAMS_VALID hqsym_params_valid_f32
#define HQ_R(x) x##f
#define HQ_SQRT sqrtf
#define HQ_FABS fabsf
#else
#include "hqsym_generated.h"
#define HQ_LAW hqsym_control_law
#define HQ_PARAMS_VALID hqsym_params_valid
#define HQ_R(x) x
#define HQ_SQRT sqrt
#define HQ_FABS fabs
#endif

#if HQSYM_N_REF != 19 || HQSYM_N_MEAS != 10 || HQSYM_N_STATE != 7
#error "generated layout does not match the runtime (regenerate with hqsym generate)"
#endif

#define HQ_MAGIC 0x48515359u /* "HQSY" */

typedef hqsym_real real;

/* 1 when x is finite, by its IEEE-754 bit pattern (exponent not all ones): unlike isfinite() and
 * NaN comparisons, -ffast-math / -ffinite-math-only cannot fold this away. */
#ifdef HQSYM_FLOAT32
static int finite1(real x) {
    uint32_t u;
    memcpy(&u, &x, sizeof(u));
    return (u & 0x7f800000u) != 0x7f800000u;
}
#else
static int finite1(real x) {
    uint64_t u;
    memcpy(&u, &x, sizeof(u));
    return (u & 0x7ff0000000000000u) != 0x7ff0000000000000u;
}
#endif

static int finite_all(const real *x, int n) {
    int i;
    for (i = 0; i < n; ++i) {
        if (!finite1(x[i])) {
            return 0;
        }
    }
    return 1;
}

/* finite and |x_i| <= bound (the comparison runs on finite values only) */
static int bounded_all(const real *x, int n, real bound) {
    int i;
    for (i = 0; i < n; ++i) {
        if (!finite1(x[i]) || HQ_FABS(x[i]) > bound) {
            return 0;
        }
    }
    return 1;
}

static real norm4(const real *q) {
    return HQ_SQRT(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
}

/* 1 when |q| is within HQSYM_QUAT_NORM_TOL of 1; writes q / |q| into out */
static int unit_quaternion(const real *q, real *out) {
    real n;
    int i;
    if (!finite_all(q, 4)) {
        return 0;
    }
    n = norm4(q);
    if (!(HQ_FABS(n - HQ_R(1.0)) <= (real)HQSYM_QUAT_NORM_TOL)) {
        return 0;
    }
    for (i = 0; i < 4; ++i) {
        out[i] = q[i] / n;
    }
    return 1;
}

/* notes section 7: keep the sign consistent with the previous accepted quaternion */
static void lift(real *q, const real *q_prev) {
    real d = q_prev[0] * q[0] + q_prev[1] * q[1] + q_prev[2] * q[2] + q_prev[3] * q[3];
    int i;
    if (d < 0) {
        for (i = 0; i < 4; ++i) {
            q[i] = -q[i];
        }
    }
}

/* |x| <= lim when lim > 0 (x finite) */
static real clamp(real x, real lim, uint32_t *hit, uint32_t bit) {
    if (lim > 0) {
        if (x > lim) {
            *hit |= bit;
            return lim;
        }
        if (x < -lim) {
            *hit |= bit;
            return -lim;
        }
    }
    return x;
}

/* the design's defaults, generated from its Python defaults (hqsym.design.Design) */
void hqsym_params_default(hqsym_params_t *params) {
    if (params == NULL) {
        return;
    }
    memset(params, 0, sizeof(*params));
@PARAM_DEFAULTS@
}

/* params -> the generated functions' params vector */
static void law_vector(const hqsym_params_t *params, real *vec) {
@LAW_PARAMS_COPY@
}

/* lo <= x <= hi and x finite (by its bits) */
static int in_range(real x, real lo, real hi) { return finite1(x) && x >= lo && x <= hi; }

static int params_valid(const hqsym_params_t *p) {
    real vec[HQSYM_N_LAW_PARAMS];
    real valid = 0;
    real rule = 0;
    const real *arg[1];
    real *res[2];
    law_vector(p, vec);
    if (!finite_all(vec, HQSYM_N_LAW_PARAMS)) { /* before the generated comparisons */
        return 0;
    }
    arg[0] = vec;
    res[0] = &valid;
    res[1] = &rule;
    /* the design's rules: generated from the symbolic rule Python evaluates too */
    (void)HQ_PARAMS_VALID(arg, res);
    if (!(valid == HQ_R(1.0))) {
        return 0;
    }
    /* runtime options */
    if (!in_range(p->thrust_max, 0, (real)HQSYM_MAX_PARAM) ||
        !in_range(p->rate_max, 0, (real)HQSYM_MAX_PARAM) ||
        !in_range(p->hold_time, 0, (real)HQSYM_MAX_HOLD_TIME) ||
        !in_range(p->fallback_thrust_ratio, 0, 2)) {
        return 0;
    }
    return 1;
}

hqsym_status_t hqsym_init(hqsym_controller_t *self, const hqsym_params_t *params) {
    if (self == NULL || params == NULL) {
        return HQSYM_ERR_NULL;
    }
    memset(self, 0, sizeof(*self));
    if (!params_valid(params)) {
        return HQSYM_ERR_PARAM;
    }
    self->params = *params;
    law_vector(params, self->law_params);
    self->magic = HQ_MAGIC;
    return hqsym_reset(self);
}

hqsym_status_t hqsym_reset(hqsym_controller_t *self) {
    if (self == NULL) {
        return HQSYM_ERR_NULL;
    }
    if (self->magic != HQ_MAGIC) {
        return HQSYM_ERR_NOT_INITIALIZED;
    }
    memset(&self->state, 0, sizeof(self->state));
    memset(&self->monitor, 0, sizeof(self->monitor));
    self->state.h = HQ_R(1.0);
    return HQSYM_OK;
}

hqsym_status_t hqsym_set_logic(hqsym_controller_t *self, hqsym_real h) {
    if (self == NULL) {
        return HQSYM_ERR_NULL;
    }
    if (self->magic != HQ_MAGIC) {
        return HQSYM_ERR_NOT_INITIALIZED;
    }
    if (!finite1(h) || !(h == HQ_R(1.0) || h == HQ_R(-1.0))) {
        return HQSYM_ERR_STATE;
    }
    self->state.h = h;
    return HQSYM_OK;
}

/* out13 = T, omega[3], zdot[3], b1dot[3], eta1, mu_norm, one_plus_c */
static void eval_law(const real *ref, const real *meas, const real *state, const real *params,
                     real *out13) {
    const real *arg[4];
    real *res[7];
    arg[0] = ref;
    arg[1] = meas;
    arg[2] = state;
    arg[3] = params;
    res[0] = out13 + 0;
    res[1] = out13 + 1;
    res[2] = out13 + 4;
    res[3] = out13 + 7;
    res[4] = out13 + 10;
    res[5] = out13 + 11;
    res[6] = out13 + 12;
    (void)HQ_LAW(arg, res);
}

hqsym_status_t hqsym_law_eval(const hqsym_real ref[19], const hqsym_real meas[10],
                              const hqsym_real state[7],
                              const hqsym_real params[HQSYM_N_LAW_PARAMS], hqsym_real out[13]) {
    if (ref == NULL || meas == NULL || state == NULL || params == NULL || out == NULL) {
        return HQSYM_ERR_NULL;
    }
    eval_law(ref, meas, state, params, out);
    return HQSYM_OK;
}

static hqsym_status_t validate(const hqsym_controller_t *self, const hqsym_setpoint_t *sp,
                               const hqsym_measurement_t *ms, real dt, real *ref, real *meas) {
    const hqsym_state_t *st = &self->state;
    if (!finite1(dt) || !(dt > 0) || dt > (real)HQSYM_DT_MAX) {
        return HQSYM_ERR_DT;
    }
    if (!bounded_all(sp->pd, 3, (real)HQSYM_MAX_POSITION) ||
        !bounded_all(sp->vd, 3, (real)HQSYM_MAX_VELOCITY) ||
        !bounded_all(sp->ad, 3, (real)HQSYM_MAX_ACCELERATION) ||
        !bounded_all(sp->jd, 3, (real)HQSYM_MAX_JERK) ||
        !bounded_all(sp->wd, 3, (real)HQSYM_MAX_RATE)) {
        return HQSYM_ERR_SETPOINT;
    }
    if (!unit_quaternion(sp->qd, ref + HQSYM_REF_QD)) {
        return HQSYM_ERR_SETPOINT_QUAT;
    }
    if (!bounded_all(ms->p, 3, (real)HQSYM_MAX_POSITION) ||
        !bounded_all(ms->v, 3, (real)HQSYM_MAX_VELOCITY)) {
        return HQSYM_ERR_MEASUREMENT;
    }
    if (!unit_quaternion(ms->q, meas + HQSYM_MEAS_Q)) {
        return HQSYM_ERR_MEASUREMENT_QUAT;
    }
    if (!finite1(st->h) || !(st->h == HQ_R(1.0) || st->h == HQ_R(-1.0)) ||
        !bounded_all(st->z, 3, (real)HQSYM_MAX_STATE) ||
        !bounded_all(st->b1, 3, (real)HQSYM_MAX_STATE) ||
        (st->has_prev != 0 && st->has_prev != 1) ||
        (st->has_prev == 1 && (!finite_all(st->q_prev, 4) || !finite_all(st->qd_prev, 4)))) {
        return HQSYM_ERR_STATE;
    }
    memcpy(ref + HQSYM_REF_PD, sp->pd, sizeof(sp->pd));
    memcpy(ref + HQSYM_REF_VD, sp->vd, sizeof(sp->vd));
    memcpy(ref + HQSYM_REF_AD, sp->ad, sizeof(sp->ad));
    memcpy(ref + HQSYM_REF_JD, sp->jd, sizeof(sp->jd));
    memcpy(ref + HQSYM_REF_WD, sp->wd, sizeof(sp->wd));
    memcpy(meas + HQSYM_MEAS_P, ms->p, sizeof(ms->p));
    memcpy(meas + HQSYM_MEAS_V, ms->v, sizeof(ms->v));
    if (st->has_prev) {
        lift(ref + HQSYM_REF_QD, st->qd_prev);
        lift(meas + HQSYM_MEAS_Q, st->q_prev);
    }
    return HQSYM_OK;
}

/* the singular set first (the other outputs are NaN there), then any other non-finite output;
 * each comparison runs on a value already known finite by its bits */
static hqsym_status_t law_guards(const real *out13) {
    if (!finite1(out13[11])) {
        return HQSYM_ERR_NUMERIC;
    }
    if (!(out13[11] > (real)HQSYM_MU_MIN)) {
        return HQSYM_ERR_SINGULAR;
    }
    if (!finite1(out13[12])) {
        return HQSYM_ERR_NUMERIC;
    }
    if (!(out13[12] > (real)HQSYM_ONE_PLUS_C_MIN)) {
        return HQSYM_ERR_SINGULAR;
    }
    if (!finite_all(out13, 13)) {
        return HQSYM_ERR_NUMERIC;
    }
    return HQSYM_OK;
}

/* The documented safe output of a rejected call (see hqsym_fallback_t). */
static void safe_output(hqsym_controller_t *self, const hqsym_measurement_t *ms, real dt,
                        hqsym_output_t *out) {
    hqsym_monitor_t *mon = &self->monitor;
    const hqsym_params_t *p = &self->params;
    real q[4];
    memset(out, 0, sizeof(*out));
    if (mon->n_accepted > 0 && mon->hold_timer < p->hold_time) {
        out->fallback = HQSYM_FALLBACK_HOLD;
        out->T = mon->last_T;
        memcpy(out->omega, mon->last_omega, sizeof(out->omega));
    } else {
        out->fallback = HQSYM_FALLBACK_LEVEL;
        out->T = p->fallback_thrust_ratio * p->m * p->g;
        if (ms != NULL && unit_quaternion(ms->q, q)) {
            /* b = R(q)^T e3 (world down in body axes); omega = kq e3 x b levels the body */
            const real bx = HQ_R(2.0) * (q[1] * q[3] - q[0] * q[2]);
            const real by = HQ_R(2.0) * (q[2] * q[3] + q[0] * q[1]);
            out->omega[0] = -p->kq * by;
            out->omega[1] = p->kq * bx;
            out->omega[2] = 0;
        }
    }
    /* time advances while holding; an invalid dt counts as the last accepted period */
    mon->hold_timer += (finite1(dt) && dt > 0 && dt <= (real)HQSYM_DT_MAX) ? dt : mon->last_dt;
    /* a corrupted h is not repeated: the output reports 0 (no valid logic value) */
    out->h = (finite1(self->state.h) && (self->state.h == HQ_R(1.0) || self->state.h == HQ_R(-1.0)))
                 ? self->state.h
                 : 0;
    out->jump_count = mon->n_jumps;
}

static hqsym_status_t reject(hqsym_controller_t *self, const hqsym_measurement_t *ms, real dt,
                             hqsym_output_t *out, hqsym_status_t status) {
    hqsym_monitor_t *mon = &self->monitor;
    mon->n_rejected++;
    mon->rejection_streak++;
    mon->n_status[status]++;
    mon->last_status = status;
    safe_output(self, ms, dt, out);
    out->status = status;
    return status;
}

hqsym_status_t hqsym_update(hqsym_controller_t *self, const hqsym_setpoint_t *setpoint,
                            const hqsym_measurement_t *measurement, hqsym_real dt,
                            hqsym_output_t *out) {
    real ref[HQSYM_N_REF];
    real meas[HQSYM_N_MEAS];
    real state[HQSYM_N_STATE];
    real law[13];
    real z_next[3];
    real b1_next[3];
    real z_box;
    real b1_box;
    hqsym_state_t *st;
    hqsym_status_t status;
    uint32_t limited = 0;
    uint32_t jumped = 0;
    int i;

    if (self == NULL || out == NULL) {
        return HQSYM_ERR_NULL;
    }
    if (self->magic != HQ_MAGIC) {
        memset(out, 0, sizeof(*out));
        out->status = HQSYM_ERR_NOT_INITIALIZED;
        return HQSYM_ERR_NOT_INITIALIZED;
    }
    self->monitor.n_updates++;
    if (setpoint == NULL || measurement == NULL) {
        return reject(self, measurement, dt, out, HQSYM_ERR_NULL);
    }
    st = &self->state;
    /* 1. validate and normalise; 2. lift */
    status = validate(self, setpoint, measurement, dt, ref, meas);
    if (status != HQSYM_OK) {
        return reject(self, measurement, dt, out, status);
    }
    /* 3. evaluate the law; jump when h eta1 <= -delta (10d), then evaluate again */
    memcpy(state + HQSYM_STATE_Z, st->z, sizeof(st->z));
    state[HQSYM_STATE_H] = st->h;
    memcpy(state + HQSYM_STATE_B1, st->b1, sizeof(st->b1));
    eval_law(ref, meas, state, self->law_params, law);
    status = law_guards(law);
    if (status != HQSYM_OK) {
        return reject(self, measurement, dt, out, status);
    }
    if (state[HQSYM_STATE_H] * law[10] <= -self->params.delta) {
        state[HQSYM_STATE_H] = -state[HQSYM_STATE_H]; /* (10c): h <- -h, nothing else */
        jumped = 1;
        eval_law(ref, meas, state, self->law_params, law);
        status = law_guards(law);
        if (status != HQSYM_OK) {
            return reject(self, measurement, dt, out, status);
        }
    }
    /* 5. forward Euler over dt (computed before committing anything), clipped to the boxes the
     * law projects onto; HQSYM_MAX_STATE when a box is off, so the committed state always passes
     * validation (no self-inflicted HQSYM_ERR_STATE) */
    z_box = self->params.z_max > 0 ? self->params.z_max : (real)HQSYM_MAX_STATE;
    b1_box = self->params.b1_max > 0 ? self->params.b1_max : (real)HQSYM_MAX_STATE;
    for (i = 0; i < 3; ++i) {
        z_next[i] = st->z[i] + dt * law[4 + i];
        b1_next[i] = st->b1[i] + dt * law[7 + i];
    }
    if (!finite_all(z_next, 3) || !finite_all(b1_next, 3)) {
        return reject(self, measurement, dt, out, HQSYM_ERR_NUMERIC);
    }
    for (i = 0; i < 3; ++i) {
        z_next[i] = clamp(z_next[i], z_box, &limited, HQSYM_LIMITED_Z);
        b1_next[i] = clamp(b1_next[i], b1_box, &limited, HQSYM_LIMITED_B1);
    }
    /* accepted: commit the state */
    memcpy(st->z, z_next, sizeof(z_next));
    memcpy(st->b1, b1_next, sizeof(b1_next));
    st->h = state[HQSYM_STATE_H];
    memcpy(st->q_prev, meas + HQSYM_MEAS_Q, sizeof(st->q_prev));
    memcpy(st->qd_prev, ref + HQSYM_REF_QD, sizeof(st->qd_prev));
    st->has_prev = 1;
    /* 4. outputs (limits clip the command only, never the state) */
    memset(out, 0, sizeof(*out));
    out->T = law[0];
    if (self->params.thrust_max > 0 && out->T > self->params.thrust_max) {
        out->T = self->params.thrust_max;
        limited |= HQSYM_LIMITED_THRUST;
    }
    for (i = 0; i < 3; ++i) {
        out->omega[i] = clamp(law[1 + i], self->params.rate_max, &limited, HQSYM_LIMITED_RATE);
        out->zdot[i] = law[4 + i];
        out->b1dot[i] = law[7 + i];
    }
    out->eta1 = law[10];
    out->h = st->h;
    out->jumped = jumped;
    out->limited = limited;
    out->fallback = HQSYM_FALLBACK_NONE;
    out->status = HQSYM_OK;
    /* fault monitor */
    self->monitor.n_accepted++;
    self->monitor.n_jumps += jumped;
    self->monitor.rejection_streak = 0;
    self->monitor.n_status[HQSYM_OK]++;
    self->monitor.last_status = HQSYM_OK;
    self->monitor.hold_timer = 0;
    self->monitor.last_T = out->T;
    memcpy(self->monitor.last_omega, out->omega, sizeof(out->omega));
    self->monitor.last_dt = dt;
    out->jump_count = self->monitor.n_jumps;
    return HQSYM_OK;
}

const char *hqsym_status_str(hqsym_status_t status) {
    switch (status) {
    case HQSYM_OK:
        return "ok";
    case HQSYM_ERR_NULL:
        return "NULL pointer argument";
    case HQSYM_ERR_PARAM:
        return "invalid parameter";
    case HQSYM_ERR_NOT_INITIALIZED:
        return "controller not initialised";
    case HQSYM_ERR_DT:
        return "dt not finite, <= 0 or > HQSYM_DT_MAX";
    case HQSYM_ERR_SETPOINT:
        return "setpoint not finite or beyond its bounds";
    case HQSYM_ERR_SETPOINT_QUAT:
        return "setpoint quaternion not unit";
    case HQSYM_ERR_MEASUREMENT:
        return "measurement not finite or beyond its bounds";
    case HQSYM_ERR_MEASUREMENT_QUAT:
        return "measured quaternion not unit";
    case HQSYM_ERR_STATE:
        return "controller state corrupted";
    case HQSYM_ERR_SINGULAR:
        return "law singular: |mu| = 0 or c = -1 (Assumptions 4-5 violated)";
    case HQSYM_ERR_NUMERIC:
        return "non-finite law output or state";
    case HQSYM_N_STATUS:
        break;
    }
    return "unknown status";
}

int hqsym_abi_version(void) { return HQSYM_ABI_VERSION; }

int hqsym_real_size(void) { return (int)sizeof(hqsym_real); }

void hqsym_struct_sizes(uint32_t sizes[7]) {
    if (sizes == NULL) {
        return;
    }
    sizes[0] = (uint32_t)sizeof(hqsym_params_t);
    sizes[1] = (uint32_t)sizeof(hqsym_setpoint_t);
    sizes[2] = (uint32_t)sizeof(hqsym_measurement_t);
    sizes[3] = (uint32_t)sizeof(hqsym_state_t);
    sizes[4] = (uint32_t)sizeof(hqsym_monitor_t);
    sizes[5] = (uint32_t)sizeof(hqsym_controller_t);
    sizes[6] = (uint32_t)sizeof(hqsym_output_t);
}

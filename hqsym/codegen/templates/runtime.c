/*
 * hqsym runtime: validation, lifting, the hybrid jump, Euler integration and the fault monitor
 * around the generated control law. See hqsym_runtime.h for the contract.
 * The Python reference of this exact step is hqsym/step.py (kept line for line in sync).
 */
#include "hqsym_runtime.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
#define HQ_LAW hqsym_control_law_flat_f32
#define HQ_LAW_TABLE hqsym_control_law_f32
#define HQ_LAW_TABLE_N_OUT HQSYM_CONTROL_LAW_F32_N_OUT
#define HQ_LAW_N_OUT HQSYM_CONTROL_LAW_F32_FLAT_N_OUT
#define HQ_PARAMS_VALID hqsym_params_valid_f32
#define HQ_R(x) x##f
#define HQ_SQRT sqrtf
#define HQ_FABS fabsf
#else
#include "hqsym_generated.h"
#define HQ_LAW hqsym_control_law_flat
#define HQ_LAW_TABLE hqsym_control_law
#define HQ_LAW_TABLE_N_OUT HQSYM_CONTROL_LAW_N_OUT
#define HQ_LAW_N_OUT HQSYM_CONTROL_LAW_FLAT_N_OUT
#define HQ_PARAMS_VALID hqsym_params_valid
#define HQ_R(x) x
#define HQ_SQRT sqrt
#define HQ_FABS fabs
#endif

#if HQSYM_N_REF != 19 || HQSYM_N_MEAS != 10 || HQSYM_N_STATE != 7 || HQSYM_N_LAW != 16 || \
    HQ_LAW_N_OUT != HQSYM_N_LAW || HQ_LAW_TABLE_N_OUT != 8
#error "generated layout does not match the runtime (regenerate with hqsym generate)"
#endif

#define HQ_MAGIC 0x48515359u /* "HQSY" */

/* the small helpers of the update path: inlined (gcc and clang keep some of them out of line at
 * -O3 otherwise, for a call and its spills on every update); out of line when the build asks for
 * no inlining (-fno-inline, -O0: hqsym bench's per-function breakdown) */
#if defined(__GNUC__) && !defined(__NO_INLINE__)
#define HQ_INLINE inline __attribute__((always_inline))
#else
#define HQ_INLINE inline
#endif

typedef hqsym_real real;

/* Finiteness and bounds by the IEEE-754 bit pattern: |x| <= bound <=> (bits of x without the
 * sign) <= (bits of bound) as unsigned integers, for a finite bound >= 0, and NaN and +-Inf (all
 * exponent bits set) compare above every finite bound. One integer compare per value, and
 * -ffast-math / -ffinite-math-only cannot fold it away as they fold isfinite() and NaN tests. */
#ifdef HQSYM_FLOAT32
typedef uint32_t bits_t;
#define HQ_INF_BITS 0x7f800000u
#else
typedef uint64_t bits_t;
#define HQ_INF_BITS 0x7ff0000000000000u
#endif

/* the bits of |x| shifted left by one (the sign shifted out): compared with those of a bound,
 * one shift and one compare per value (on ARM the shift is part of the compare) */
static HQ_INLINE bits_t abs_bits(real x) {
    bits_t u;
    (void)memcpy(&u, &x, sizeof(u));
    return (bits_t)(u << 1);
}

static HQ_INLINE int finite1(real x) { return abs_bits(x) < (bits_t)(HQ_INF_BITS << 1); }

static int finite_all(const real *x, int n) {
    int i;
    bits_t worst = 0;
    for (i = 0; i < n; ++i) {
        const bits_t a = abs_bits(x[i]);
        worst = (a > worst) ? a : worst;
    }
    return worst < (bits_t)(HQ_INF_BITS << 1);
}

/* finite and |x_i| <= bound for the three entries of x (b2 = abs_bits(bound), bound finite,
 * >= 0); with dst, x is also copied there (each value loaded once, for its bits and the copy) */
static HQ_INLINE int bounded3(real *dst, const real *x, bits_t b2) {
    if (dst != NULL) {
        dst[0] = x[0];
        dst[1] = x[1];
        dst[2] = x[2];
    }
    return (abs_bits(x[0]) <= b2) && (abs_bits(x[1]) <= b2) && (abs_bits(x[2]) <= b2);
}

/* |q| within HQSYM_QUAT_NORM_TOL of 1 <=> HQ_QUAT_LO <= |q| <= HQ_QUAT_HI: the smallest and
 * largest `real` in [1 - tol, 1 + tol], tol = (real)HQSYM_QUAT_NORM_TOL (generated) */
@QUAT_BOUNDS@

/* finite sum of squares: NaN or Inf in q makes it NaN or Inf (a square is never -Inf) */
static HQ_INLINE real norm2_4(const real *q) {
    return (q[0] * q[0]) + (q[1] * q[1]) + (q[2] * q[2]) + (q[3] * q[3]);
}

/* 1 when q is finite and |q| is within HQSYM_QUAT_NORM_TOL of 1 (2 when beyond
 * HQSYM_QUAT_NORM_WARN); writes q / |q| into out (one square root, one division) */
static HQ_INLINE int unit_quaternion(const real *q, real *out) {
    const real n2 = norm2_4(q);
    real n;
    real inv;
    if (!finite1(n2)) { /* a non-finite entry, or |q| far beyond the tolerance */
        return 0;
    }
    n = HQ_SQRT(n2);
    /* |n - 1| <= tol as two compares, so an analyser narrows n (1 / n below cannot overflow).
     * Equal to the fabs form for every n: n - 1 is exact for n in [0.5, 2] (Sterbenz), where
     * the bounds are the smallest real >= 1 - tol and the largest <= 1 + tol (computed exactly
     * by the generator, tol as the real it is compared as); outside, both reject; NaN fails
     * both compares */
    if (!((n >= HQ_QUAT_LO) && (n <= HQ_QUAT_HI))) {
        return 0;
    }
    inv = HQ_R(1.0) / n;
    out[0] = q[0] * inv; /* unrolled: compilers at -O2 keep this loop */
    out[1] = q[1] * inv;
    out[2] = q[2] * inv;
    out[3] = q[3] * inv;
    return HQ_FABS(n - HQ_R(1.0)) <= (real)HQSYM_QUAT_NORM_WARN ? 1 : 2;
}

/* notes section 7: keep the sign consistent with the previous accepted quaternion */
static HQ_INLINE void lift(real *q, const real *q_prev) {
    real d = (q_prev[0] * q[0]) + (q_prev[1] * q[1]) + (q_prev[2] * q[2]) + (q_prev[3] * q[3]);
    int i;
    if (d < HQ_R(0.0)) {
        for (i = 0; i < 4; ++i) {
            q[i] = -q[i];
        }
    }
}

/* |x| <= lim when lim > 0 (x finite) */
static real clamp(real x, real lim, uint32_t *hit, uint32_t bit) {
    if (lim > HQ_R(0.0)) {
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

/* |x| <= box (box > 0): two compares, so an interval analysis narrows x to [-box, box] on the
 * way out (fabs(x) > box would not); equal to the one-compare form for every input, NaN and
 * infinities included (a NaN passes through: update never commits one) */
static HQ_INLINE real clip(real x, real box, uint32_t *hit, uint32_t bit) {
    real y = x;
    if (x > box) {
        *hit |= bit;
        y = box;
    } else if (x < -box) {
        *hit |= bit;
        y = -box;
    } else {
        /* inside the box (or NaN): x as it is */
    }
    return y;
}

/* the state struct begins with the generated state layout: z[3], h, b1[3] */
typedef char hq_state_layout_check[(offsetof(hqsym_state_t, h) == 3 * sizeof(real) &&
                                    offsetof(hqsym_state_t, b1) == 4 * sizeof(real) &&
                                    HQSYM_STATE_Z == 0 && HQSYM_STATE_H == 3 &&
                                    HQSYM_STATE_B1 == 4)
                                       ? 1
                                       : -1];

/* the projection onto |x| <= box of the symbolic law (hqsym.controller.project_box): the
 * outward flow is removed on and beyond the boundary; box = 0 is off */
static HQ_INLINE real project(real x, real xdot, real box) {
    return ((box > HQ_R(0.0)) && (HQ_FABS(x) >= box) && ((x * xdot) > HQ_R(0.0))) ? HQ_R(0.0) : xdot;
}

/* the design's defaults, generated from its Python defaults (hqsym.design.Design) */
void hqsym_params_default(hqsym_params_t *params) {
    if (params == NULL) {
        return;
    }
    (void)memset(params, 0, sizeof(*params));
@PARAM_DEFAULTS@
}

/* params -> the generated functions' params vector */
static void law_vector(const hqsym_params_t *params, real *vec) {
@LAW_PARAMS_COPY@
}

/* lo <= x <= hi and x finite (by its bits) */
static int in_range(real x, real lo, real hi) {
    return (finite1(x) != 0) && (x >= lo) && (x <= hi);
}

static int params_valid(const hqsym_params_t *p) {
    real vec[HQSYM_N_LAW_PARAMS];
    real valid = HQ_R(0.0);
    real rule = HQ_R(0.0);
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
        !in_range(p->stale_time, 0, (real)HQSYM_MAX_HOLD_TIME) ||
        !in_range(p->hold_time, 0, (real)HQSYM_MAX_HOLD_TIME) ||
        !in_range(p->fallback_thrust_ratio, 0, 2)) {
        return 0;
    }
    return 1;
}

hqsym_status_t hqsym_init(hqsym_controller_t *self, const hqsym_params_t *params) {
    if ((self == NULL) || (params == NULL)) {
        return HQSYM_ERR_NULL;
    }
    (void)memset(self, 0, sizeof(*self));
    if (!params_valid(params)) {
        return HQSYM_ERR_PARAM;
    }
    self->params = *params;
    law_vector(params, self->law_params);
    self->magic = HQ_MAGIC;
    return hqsym_reset(self);
}

hqsym_status_t hqsym_set_params(hqsym_controller_t *self, const hqsym_params_t *params) {
    real z_box;
    real b1_box;
    uint32_t unused = 0;
    int i;
    if ((self == NULL) || (params == NULL)) {
        return HQSYM_ERR_NULL;
    }
    if (self->magic != HQ_MAGIC) {
        return HQSYM_ERR_NOT_INITIALIZED;
    }
    if (!params_valid(params)) {
        return HQSYM_ERR_PARAM; /* nothing changed */
    }
    self->params = *params;
    law_vector(params, self->law_params);
    /* the state is kept; only a box that shrank below it clips it (as the next step would) */
    z_box = (params->z_max > HQ_R(0.0)) ? params->z_max : (real)HQSYM_MAX_STATE;
    b1_box = (params->b1_max > HQ_R(0.0)) ? params->b1_max : (real)HQSYM_MAX_STATE;
    for (i = 0; i < 3; ++i) {
        if (finite1(self->state.z[i]) != 0) {
            self->state.z[i] = clip(self->state.z[i], z_box, &unused, 0u);
        }
        if (finite1(self->state.b1[i]) != 0) {
            self->state.b1[i] = clip(self->state.b1[i], b1_box, &unused, 0u);
        }
    }
    return HQSYM_OK;
}

hqsym_status_t hqsym_reset(hqsym_controller_t *self) {
    if (self == NULL) {
        return HQSYM_ERR_NULL;
    }
    if (self->magic != HQ_MAGIC) {
        return HQSYM_ERR_NOT_INITIALIZED;
    }
    (void)memset(&self->state, 0, sizeof(self->state));
    (void)memset(&self->monitor, 0, sizeof(self->monitor));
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
    if (!finite1(h) || !((h == HQ_R(1.0)) || (h == HQ_R(-1.0)))) {
        return HQSYM_ERR_STATE;
    }
    self->state.h = h;
    return HQSYM_OK;
}

/* one evaluation of the generated law: out[HQSYM_N_LAW] in the layout of hqsym_layout.h (T,
 * omega_a, omega_h, zdot, b1dot_h, eta1, mu_norm, one_plus_c) */
static void eval_law(const real *ref, const real *meas, const real *state, const real *params,
                     real *out) {
    (void)HQ_LAW(ref, meas, state, params, out); /* the flat entry: out in the LAW layout */
}

/* the law at logic value h from one evaluation: omega = omega_a + h omega_h and
 * b1' = project(b1, h b1dot_h, b1_max) (the law is affine in h; hqsym.controller) */
static void at_h(const real *law, real h, const real *b1, real b1_max, real omega[3],
                 real b1dot[3]) {
    int i;
    for (i = 0; i < 3; ++i) {
        omega[i] = law[HQSYM_LAW_OMEGA_A + i] + (h * law[HQSYM_LAW_OMEGA_H + i]);
        b1dot[i] = project(b1[i], h * law[HQSYM_LAW_B1DOT_H + i], b1_max);
    }
}

hqsym_status_t hqsym_law_eval(const hqsym_real ref[19], const hqsym_real meas[10],
                              const hqsym_real state[7],
                              const hqsym_real params[HQSYM_N_LAW_PARAMS],
                              hqsym_real out[HQSYM_N_LAW_OUT]) {
    real law[HQSYM_N_LAW];
    const real *arg[4];
    real *res[8];
    if ((ref == NULL) || (meas == NULL) || (state == NULL) || (params == NULL) || (out == NULL)) {
        return HQSYM_ERR_NULL;
    }
    /* the pointer-table entry: in double it evaluates tanh with libm, as CasADi does, so this
     * stateless law is bit-identical to the symbolic model's evaluation (the flat entry that
     * update calls uses hqsym's inline tanh, within 1 ulp: docs/runtime.md) */
    arg[0] = ref;
    arg[1] = meas;
    arg[2] = state;
    arg[3] = params;
    res[0] = &law[HQSYM_LAW_T];
    res[1] = &law[HQSYM_LAW_OMEGA_A];
    res[2] = &law[HQSYM_LAW_OMEGA_H];
    res[3] = &law[HQSYM_LAW_ZDOT];
    res[4] = &law[HQSYM_LAW_B1DOT_H];
    res[5] = &law[HQSYM_LAW_ETA1];
    res[6] = &law[HQSYM_LAW_MU_NORM];
    res[7] = &law[HQSYM_LAW_ONE_PLUS_C];
    (void)HQ_LAW_TABLE(arg, res);
    out[0] = law[HQSYM_LAW_T];
    at_h(law, state[HQSYM_STATE_H], &state[HQSYM_STATE_B1], params[HQSYM_P_b1_max], &out[1],
         &out[7]);
    (void)memcpy(&out[4], &law[HQSYM_LAW_ZDOT], 3u * sizeof(real));
    out[10] = law[HQSYM_LAW_ETA1];
    out[11] = law[HQSYM_LAW_MU_NORM];
    out[12] = law[HQSYM_LAW_ONE_PLUS_C];
    return HQSYM_OK;
}

hqsym_status_t hqsym_law_eval_batch(uint32_t n, const hqsym_real *ref, const hqsym_real *meas,
                                    const hqsym_real *state,
                                    const hqsym_real params[HQSYM_N_LAW_PARAMS],
                                    hqsym_real *out) {
    uint32_t i;
    if ((ref == NULL) || (meas == NULL) || (state == NULL) || (params == NULL) || (out == NULL)) {
        return HQSYM_ERR_NULL;
    }
    for (i = 0; i < n; ++i) {
        (void)hqsym_law_eval(&ref[(size_t)i * (size_t)HQSYM_N_REF], &meas[(size_t)i * (size_t)HQSYM_N_MEAS],
                             &state[(size_t)i * (size_t)HQSYM_N_STATE], params,
                             &out[(size_t)i * (size_t)HQSYM_N_LAW_OUT]);
    }
    return HQSYM_OK;
}

/* validate and normalise into the generated layouts (ref, meas), then lift. Every bound is one
 * compare of the value's bits (mag2): the first failing check decides the status, in the order
 * of docs/runtime.md */
static hqsym_status_t validate(const hqsym_controller_t *self, const hqsym_setpoint_t *sp,
                               const hqsym_measurement_t *ms, real dt, real *ref, real *meas,
                               uint32_t *limited) {
    const hqsym_state_t *st = &self->state;
    const bits_t vel = abs_bits((real)HQSYM_MAX_VELOCITY);
    const bits_t pos = abs_bits((real)HQSYM_MAX_POSITION);
    int unit;
    /* 0 < dt <= HQSYM_DT_MAX: the bit compare also rejects NaN and Inf */
    if (!(abs_bits(dt) <= abs_bits((real)HQSYM_DT_MAX)) || !(dt > HQ_R(0.0))) {
        return HQSYM_ERR_DT;
    }
    /* checked and copied into the generated layouts: pd vd ad jd (qd) wd, p v (q) */
    if (!bounded3(&ref[HQSYM_REF_PD], sp->pd, pos) ||
        !bounded3(&ref[HQSYM_REF_VD], sp->vd, vel) ||
        !bounded3(&ref[HQSYM_REF_AD], sp->ad, abs_bits((real)HQSYM_MAX_ACCELERATION)) ||
        !bounded3(&ref[HQSYM_REF_JD], sp->jd, abs_bits((real)HQSYM_MAX_JERK)) ||
        !bounded3(&ref[HQSYM_REF_WD], sp->wd, abs_bits((real)HQSYM_MAX_RATE))) {
        return HQSYM_ERR_SETPOINT;
    }
    unit = unit_quaternion(sp->qd, &ref[HQSYM_REF_QD]);
    if (!unit) {
        return HQSYM_ERR_SETPOINT_QUAT;
    }
    *limited |= (unit == 2) ? HQSYM_LIMITED_QUAT : 0u;
    if (!bounded3(&meas[HQSYM_MEAS_P], ms->p, pos) || !bounded3(&meas[HQSYM_MEAS_V], ms->v, vel)) {
        return HQSYM_ERR_MEASUREMENT;
    }
    unit = unit_quaternion(ms->q, &meas[HQSYM_MEAS_Q]);
    if (!unit) {
        return HQSYM_ERR_MEASUREMENT_QUAT;
    }
    *limited |= (unit == 2) ? HQSYM_LIMITED_QUAT : 0u;
    /* h exactly +1 or -1: |h| has the bits of 1 (NaN and Inf do not); z and b1 are read in place
     * by the law (the state struct begins with its layout) */
    if (abs_bits(st->h) != abs_bits(HQ_R(1.0)) ||
        !bounded3(NULL, st->z, abs_bits((real)HQSYM_MAX_STATE)) ||
        !bounded3(NULL, st->b1, abs_bits((real)HQSYM_MAX_STATE)) || (uint32_t)st->has_prev > 1u ||
        ((st->has_prev == 1) && !finite1(norm2_4(st->q_prev) + norm2_4(st->qd_prev)))) {
        return HQSYM_ERR_STATE;
    }
    if (st->has_prev != 0) {
        lift(&ref[HQSYM_REF_QD], st->qd_prev);
        lift(&meas[HQSYM_MEAS_Q], st->q_prev);
    }
    return HQSYM_OK;
}

/* the singular set first (the other outputs are NaN there), then any other non-finite output;
 * each comparison runs on a value already known finite by its bits */
static hqsym_status_t law_guards(const real *law) {
    {
        /* NaN or Inf in any output makes the sum NaN or Inf (+Inf and -Inf give NaN); the
         * outputs are far below the largest finite value (the input bounds keep every
         * intermediate finite in float32), so a sum of finite outputs cannot overflow. The
         * common case: all finite, then only the singular set is left to test */
        const real sum = law[0] + law[1] + law[2] + law[3] + law[4] + law[5] + law[6] + law[7] +
                         law[8] + law[9] + law[10] + law[11] + law[12] + law[13] + law[14] +
                         law[15]; /* one chain: nothing for a vectoriser to shuffle */
        if (finite1(sum) != 0) {
            /* |mu| > HQSYM_MU_MIN here: below it the generated law returns every output 0 (its
             * first guard, before it divides by |mu|), and 1 + c = 0 rejects */
            return (law[HQSYM_LAW_ONE_PLUS_C] > (real)HQSYM_ONE_PLUS_C_MIN) ? HQSYM_OK
                                                                            : HQSYM_ERR_SINGULAR;
        }
    }
    if (!finite1(law[HQSYM_LAW_MU_NORM])) {
        return HQSYM_ERR_NUMERIC;
    }
    if (!(law[HQSYM_LAW_MU_NORM] > (real)HQSYM_MU_MIN)) {
        return HQSYM_ERR_SINGULAR;
    }
    if (!finite1(law[HQSYM_LAW_ONE_PLUS_C])) {
        return HQSYM_ERR_NUMERIC;
    }
    if (!(law[HQSYM_LAW_ONE_PLUS_C] > (real)HQSYM_ONE_PLUS_C_MIN)) {
        return HQSYM_ERR_SINGULAR;
    }
    return HQSYM_ERR_NUMERIC; /* the guards are finite and fine: another output is not */
}

/* The documented safe output of a rejected call (see hqsym_fallback_t). */
static void safe_output(hqsym_controller_t *self, const hqsym_measurement_t *ms, real dt,
                        hqsym_output_t *out) {
    hqsym_monitor_t *mon = &self->monitor;
    const hqsym_params_t *p = &self->params;
    real q[4];
    (void)memset(out, 0, sizeof(*out));
    if ((mon->n_accepted > 0u) && (mon->hold_timer < p->hold_time)) {
        out->fallback = HQSYM_FALLBACK_HOLD;
        out->T = mon->last_T;
        (void)memcpy(out->omega, mon->last_omega, sizeof(out->omega));
    } else {
        out->fallback = HQSYM_FALLBACK_LEVEL;
        out->T = p->fallback_thrust_ratio * p->m * p->g;
        if ((ms != NULL) && (unit_quaternion(ms->q, q) != 0)) {
            /* b = R(q)^T e3 (world down in body axes); omega = kq e3 x b levels the body. Its
             * magnitude s = sin(tilt) vanishes upside down, so beyond 90 deg the magnitude is
             * 2 - s along the same axis (continuous at 90 deg, 2 kq at 180 deg), and about
             * body x when the axis is undefined (exactly inverted) */
            const real bx = HQ_R(2.0) * ((q[1] * q[3]) - (q[0] * q[2]));
            const real by = HQ_R(2.0) * ((q[2] * q[3]) + (q[0] * q[1]));
            const real bz = (q[0] * q[0]) - (q[1] * q[1]) - (q[2] * q[2]) + (q[3] * q[3]);
            const real s = HQ_SQRT((bx * bx) + (by * by));
            if (!(bz < HQ_R(0.0))) {
                out->omega[0] = -p->kq * by;
                out->omega[1] = p->kq * bx;
            } else if (s > (real)1e-6) {
                const real gain = p->kq * (HQ_R(2.0) - s) / s;
                out->omega[0] = -gain * by;
                out->omega[1] = gain * bx;
            } else {
                out->omega[0] = HQ_R(2.0) * p->kq;
                out->omega[1] = 0;
            }
            out->omega[2] = 0;
        }
    }
    /* time advances while holding; an invalid dt counts as the last accepted period */
    mon->hold_timer += ((finite1(dt) != 0) && (dt > HQ_R(0.0)) && (dt <= (real)HQSYM_DT_MAX)) ? dt : mon->last_dt;
    /* a corrupted h is not repeated: the output reports 0 (no valid logic value) */
    out->h = ((finite1(self->state.h) != 0) &&
              ((self->state.h == HQ_R(1.0)) || (self->state.h == HQ_R(-1.0))))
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
    real law[HQSYM_N_LAW];
    real omega[3];
    real b1dot[3];
    real z_next[3];
    real b1_next[3];
    real z_box;
    real b1_box;
    real h;
    hqsym_state_t *st;
    hqsym_monitor_t *mon;
    const hqsym_params_t *p;
    hqsym_status_t status;
    uint32_t limited = 0;
    uint32_t jumped = 0;

    if ((self == NULL) || (out == NULL)) {
        return HQSYM_ERR_NULL;
    }
    if (self->magic != HQ_MAGIC) {
        (void)memset(out, 0, sizeof(*out));
        out->status = HQSYM_ERR_NOT_INITIALIZED;
        return HQSYM_ERR_NOT_INITIALIZED;
    }
    self->monitor.n_updates++;
    if ((setpoint == NULL) || (measurement == NULL)) {
        return reject(self, measurement, dt, out, HQSYM_ERR_NULL);
    }
    st = &self->state;
    p = &self->params;
    /* 1. validate and normalise; 2. lift */
    status = validate(self, setpoint, measurement, dt, ref, meas, &limited);
    if (status != HQSYM_OK) {
        return reject(self, measurement, dt, out, status);
    }
    /* a stuck sensor: the same measurement, bit for bit, for stale_time (0: off, not tracked) */
    if (p->stale_time > 0) {
        if (memcmp(self->monitor.last_meas, measurement, sizeof(self->monitor.last_meas)) == 0) {
            self->monitor.stale_timer += dt;
        } else {
            (void)memcpy(self->monitor.last_meas, measurement, sizeof(self->monitor.last_meas));
            self->monitor.stale_timer = 0;
        }
        if (self->monitor.stale_timer >= p->stale_time) {
            return reject(self, measurement, dt, out, HQSYM_ERR_STALE);
        }
    }
    /* 3. evaluate the law once; jump when h eta1 <= -delta (10d): (10c) h <- -h, nothing else,
     * and the law at -h follows from the same evaluation (it is affine in h) */
    eval_law(ref, meas, st->z, self->law_params, law); /* z, h, b1: the generated layout */
    status = law_guards(law);
    if (status != HQSYM_OK) {
        return reject(self, measurement, dt, out, status);
    }
    h = st->h;
    if ((h * law[HQSYM_LAW_ETA1]) <= -p->delta) {
        h = -h;
        jumped = 1;
    }
    /* the law at h (at_h), and 5. forward Euler over dt (computed before committing anything) */
    b1dot[0] = project(st->b1[0], h * law[HQSYM_LAW_B1DOT_H], p->b1_max);
    b1dot[1] = project(st->b1[1], h * law[HQSYM_LAW_B1DOT_H + 1], p->b1_max);
    b1dot[2] = project(st->b1[2], h * law[HQSYM_LAW_B1DOT_H + 2], p->b1_max);
    z_next[0] = st->z[0] + (dt * law[HQSYM_LAW_ZDOT]);
    z_next[1] = st->z[1] + (dt * law[HQSYM_LAW_ZDOT + 1]);
    z_next[2] = st->z[2] + (dt * law[HQSYM_LAW_ZDOT + 2]);
    b1_next[0] = st->b1[0] + (dt * b1dot[0]);
    b1_next[1] = st->b1[1] + (dt * b1dot[1]);
    b1_next[2] = st->b1[2] + (dt * b1dot[2]);
    if (!finite1(z_next[0] + z_next[1] + z_next[2] + b1_next[0] + b1_next[1] + b1_next[2])) {
        return reject(self, measurement, dt, out, HQSYM_ERR_NUMERIC);
    }
    /* accepted: commit the state, clipped to the boxes the law projects onto (HQSYM_MAX_STATE
     * when a box is off, so the committed state always passes validation: no self-inflicted
     * HQSYM_ERR_STATE) */
    z_box = (p->z_max > HQ_R(0.0)) ? p->z_max : (real)HQSYM_MAX_STATE;
    b1_box = (p->b1_max > HQ_R(0.0)) ? p->b1_max : (real)HQSYM_MAX_STATE;
    st->z[0] = clip(z_next[0], z_box, &limited, HQSYM_LIMITED_Z);
    st->z[1] = clip(z_next[1], z_box, &limited, HQSYM_LIMITED_Z);
    st->z[2] = clip(z_next[2], z_box, &limited, HQSYM_LIMITED_Z);
    st->b1[0] = clip(b1_next[0], b1_box, &limited, HQSYM_LIMITED_B1);
    st->b1[1] = clip(b1_next[1], b1_box, &limited, HQSYM_LIMITED_B1);
    st->b1[2] = clip(b1_next[2], b1_box, &limited, HQSYM_LIMITED_B1);
    st->h = h;
    (void)memcpy(st->q_prev, &meas[HQSYM_MEAS_Q], sizeof(st->q_prev));
    (void)memcpy(st->qd_prev, &ref[HQSYM_REF_QD], sizeof(st->qd_prev));
    st->has_prev = 1;
    /* 4. outputs (limits clip the command only, never the state) */
    out->T = law[HQSYM_LAW_T];
    if ((p->thrust_max > HQ_R(0.0)) && (out->T > p->thrust_max)) {
        out->T = p->thrust_max;
        limited |= HQSYM_LIMITED_THRUST;
    }
    omega[0] = law[HQSYM_LAW_OMEGA_A] + (h * law[HQSYM_LAW_OMEGA_H]);
    omega[1] = law[HQSYM_LAW_OMEGA_A + 1] + (h * law[HQSYM_LAW_OMEGA_H + 1]);
    omega[2] = law[HQSYM_LAW_OMEGA_A + 2] + (h * law[HQSYM_LAW_OMEGA_H + 2]);
    if (p->rate_max > 0) {
        omega[0] = clamp(omega[0], p->rate_max, &limited, HQSYM_LIMITED_RATE);
        omega[1] = clamp(omega[1], p->rate_max, &limited, HQSYM_LIMITED_RATE);
        omega[2] = clamp(omega[2], p->rate_max, &limited, HQSYM_LIMITED_RATE);
    }
    mon = &self->monitor;
    (void)memcpy(out->omega, omega, sizeof(out->omega));
    (void)memcpy(mon->last_omega, omega, sizeof(mon->last_omega));
    (void)memcpy(out->zdot, &law[HQSYM_LAW_ZDOT], sizeof(out->zdot));
    (void)memcpy(out->b1dot, b1dot, sizeof(out->b1dot));
    out->eta1 = law[HQSYM_LAW_ETA1];
    out->h = h;
    out->jumped = jumped;
    out->limited = limited;
    out->fallback = HQSYM_FALLBACK_NONE;
    out->status = HQSYM_OK;
    /* fault monitor */
    mon->n_accepted++;
    mon->n_jumps += jumped;
    mon->rejection_streak = 0;
    mon->n_status[HQSYM_OK]++;
    mon->last_status = HQSYM_OK;
    mon->hold_timer = 0;
    mon->last_T = out->T;
    mon->last_dt = dt;
    out->jump_count = mon->n_jumps;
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
    case HQSYM_ERR_STALE:
        return "measurement repeated bit for bit for stale_time (stuck sensor)";
    case HQSYM_N_STATUS:
    default:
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

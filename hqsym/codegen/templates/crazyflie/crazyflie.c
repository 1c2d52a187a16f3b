/*
 * hqsym on the Crazyflie: parameter staging, setpoint and state conversion, the 500 Hz schedule,
 * the body-rate loop. See hqsym_crazyflie.h for the contract. Licence: MIT.
 */
#include "hqsym_crazyflie.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#define CF_PI 3.14159265358979f
#define DEG2RAD (CF_PI / 180.0f)

/* finite by the bit pattern (independent of -ffast-math) */
static int finite_f(float x) {
    uint32_t u;
    (void)memcpy(&u, &x, sizeof(u));
    return (u & 0x7f800000u) != 0x7f800000u;
}

/* lo <= x <= hi, x finite (the comparisons run on a finite value) */
static int in_range_f(float x, float lo, float hi) {
    return (finite_f(x) != 0) && (x >= lo) && (x <= hi);
}

/* v_hq = M v_cf, M = diag(1, -1, -1) */
static void to_hq(float x, float y, float z, hqsym_real out[3]) {
    out[0] = x;
    out[1] = -y;
    out[2] = -z;
}

/* q_cf {x, y, z, w} -> q_hq [w, x, -y, -z] */
static void quat_to_hq(const quaternion_t *q, hqsym_real out[4]) {
    out[0] = q->w;
    out[1] = q->x;
    out[2] = -q->y;
    out[3] = -q->z;
}

/* yaw about the firmware's z (up) -> hqsym's qd */
static void yaw_to_hq(float yaw, hqsym_real out[4]) {
    out[0] = cosf(0.5f * yaw);
    out[1] = 0.0f;
    out[2] = 0.0f;
    out[3] = -sinf(0.5f * yaw);
}

static float yaw_of(const quaternion_t *q) {
    return atan2f(2.0f * ((q->w * q->z) + (q->x * q->y)),
                  1.0f - (2.0f * ((q->y * q->y) + (q->z * q->z))));
}

/* ---------------------------------------------------------------- parameters ---------- */

/* the PARAM entries, by name: offsets into hqsym_cf_config_t (the same list as the PARAM group
 * of controller_@PREFIX@.c; both are rendered from one list) */
typedef struct {
    const char *name;
    size_t offset;
} param_entry_t;

static const param_entry_t PARAMS[] = {
@PARAM_TABLE@
};

#define N_PARAMS ((uint32_t)(sizeof(PARAMS) / sizeof(PARAMS[0])))

uint32_t hqsym_cf_param_count(void) { return N_PARAMS; }

const char *hqsym_cf_param_name(uint32_t i) { return i < N_PARAMS ? PARAMS[i].name : NULL; }

float *hqsym_cf_param(hqsym_cf_t *self, const char *name) {
    uint32_t i;
    if ((self == NULL) || (name == NULL)) {
        return NULL;
    }
    for (i = 0; i < N_PARAMS; ++i) {
        if (strcmp(name, PARAMS[i].name) == 0) {
            return (float *)(void *)((char *)&self->staged + PARAMS[i].offset);
        }
    }
    return NULL;
}

static int cf_params_valid(const hqsym_cf_params_t *p) {
    int i;
    for (i = 0; i < 3; ++i) {
        if (!in_range_f(p->J[i], HQSYM_CF_J_MIN, HQSYM_CF_J_MAX) ||
            !in_range_f(p->kw[i], 0.0f, HQSYM_CF_KW_MAX) || !(p->kw[i] > 0.0f) ||
            !in_range_f(p->tau_max[i], 0.0f, HQSYM_CF_TAU_LIMIT) || !(p->tau_max[i] > 0.0f)) {
            return 0;
        }
    }
    if (!in_range_f(p->motor_tau, 0.0f, HQSYM_CF_MOTOR_TAU_MAX) ||
        !in_range_f(p->lead_ratio, HQSYM_CF_LEAD_RATIO_MIN, 1.0f)) {
        return 0;
    }
    /* a rigid body's principal moments: none above the sum of the other two */
    if ((p->J[0] > (p->J[1] + p->J[2])) || (p->J[1] > (p->J[0] + p->J[2])) ||
        (p->J[2] > (p->J[0] + p->J[1]))) {
        return 0;
    }
    return (p->h0 == 1.0f) || (p->h0 == -1.0f);
}

hqsym_status_t hqsym_cf_check(const hqsym_cf_config_t *config) {
    hqsym_controller_t probe;
    if (config == NULL) {
        return HQSYM_ERR_NULL;
    }
    if (!cf_params_valid(&config->cf)) {
        return HQSYM_ERR_PARAM;
    }
    return hqsym_init(&probe, &config->law); /* the design's rules; probe is discarded */
}

void hqsym_cf_defaults(hqsym_cf_t *self) {
    hqsym_cf_config_t *c;
    if (self == NULL) {
        return;
    }
    (void)memset(self, 0, sizeof(*self));
    c = &self->staged;
    hqsym_params_default(&c->law);
@LAW_DEFAULTS@
    c->cf.J[0] = HQSYM_CF_JXX;
    c->cf.J[1] = HQSYM_CF_JYY;
    c->cf.J[2] = HQSYM_CF_JZZ;
@KW_DEFAULTS@
    c->cf.tau_max[0] = HQSYM_CF_TAU_MAX_XY;
    c->cf.tau_max[1] = HQSYM_CF_TAU_MAX_XY;
    c->cf.tau_max[2] = HQSYM_CF_TAU_MAX_Z;
    c->cf.h0 = 1.0f;
@LEAD_DEFAULTS@
    self->applied = *c;
    self->h = 1.0f;
}

static hqsym_status_t start(hqsym_cf_t *self) {
    hqsym_status_t st = hqsym_reset(&self->ctl);
    if (st == HQSYM_OK) {
        st = hqsym_set_logic(&self->ctl, self->applied.cf.h0);
    }
    self->h = self->applied.cf.h0;
    self->jumps = 0;
    self->hold_latched = 0;
    (void)memset(self->tau_lp, 0, sizeof(self->tau_lp));
    return st;
}

hqsym_status_t hqsym_cf_init(hqsym_cf_t *self) {
    hqsym_cf_config_t c;
    hqsym_status_t rule;
    hqsym_status_t st;
    if (self == NULL) {
        return HQSYM_ERR_NULL;
    }
    self->pending = 0;
    self->has_tick = 0;
    self->kind = HQSYM_CF_IDLE;
    /* the staged set is a decision: applied when it keeps every rule, else reverted (counted,
     * logged) and the controller starts on the last applied set (or the defaults), so a switch
     * to this controller never leaves the vehicle without one */
    c = self->staged;
    rule = hqsym_cf_check(&c);
    if (rule == HQSYM_OK) {
        if (memcmp(&c, &self->applied, sizeof(c)) != 0) {
            self->applied = c;
            self->n_param_sets++;
        }
    } else {
        self->staged = self->applied;
        self->n_param_rejected++;
    }
    st = hqsym_init(&self->ctl, &self->applied.law);
    if (st == HQSYM_OK) {
        st = start(self);
    }
    self->param_status = (uint8_t)((rule != HQSYM_OK) ? rule : st);
    return (rule != HQSYM_OK) ? rule : st;
}

bool hqsym_cf_test(const hqsym_cf_t *self) {
    return (self != NULL) && (self->ctl.magic != 0u);
}

void hqsym_cf_params_written(hqsym_cf_t *self) {
    if ((self != NULL) && (self->staging == 0U)) {
        self->pending = 1;
    }
}

void hqsym_cf_staging_written(hqsym_cf_t *self) {
    if ((self != NULL) && (self->staging == 0U)) {
        self->pending = 1; /* staging off: what was staged is decided on the next tick */
    }
}

void hqsym_cf_apply_written(hqsym_cf_t *self) {
    if ((self != NULL) && (self->apply != 0U)) {
        self->apply = 0;
        self->pending = 1; /* the whole staged set, decided on the next tick */
    }
}

hqsym_status_t hqsym_cf_apply_staged(hqsym_cf_t *self) {
    hqsym_cf_config_t c;
    hqsym_status_t st;
    if (self == NULL) {
        return HQSYM_ERR_NULL;
    }
    self->pending = 0; /* before the copy: a write during it sets the flag again */
    c = self->staged;
    if (memcmp(&c, &self->applied, sizeof(c)) == 0) {
        /* nothing to decide (a late callback of a write already decided, or reverted): the
         * log keeps the status of the last decision */
        return (hqsym_status_t)self->param_status;
    }
    st = cf_params_valid(&c.cf) ? hqsym_set_params(&self->ctl, &c.law) : HQSYM_ERR_PARAM;
    if (st == HQSYM_OK) {
        self->applied = c;
        self->n_param_sets++;
    } else {
        self->staged = self->applied; /* revert the write */
        self->n_param_rejected++;
    }
    self->param_status = (uint8_t)st;
    return st;
}

/* ---------------------------------------------------------------- the tick ------------ */

static hqsym_cf_kind_t kind_of(const setpoint_t *sp) {
    if (sp->mode.z == modeDisable) {
        return HQSYM_CF_IDLE;
    }
    if ((sp->mode.x == modeAbs) && (sp->mode.y == modeAbs) && (sp->mode.z == modeAbs)) {
        return (sp->mode.quat == modeAbs) ? HQSYM_CF_FULL_STATE : HQSYM_CF_POSITION;
    }
    return HQSYM_CF_HOLD;
}

/* the runtime's position bound [m], as the HOLD latch's */
#define HOLD_P_MAX ((float)HQSYM_MAX_POSITION)

/* HOLD: latch the position and yaw of the first estimate of the mode within the runtime's
 * bounds (finite, |p_i| <= HQSYM_MAX_POSITION); until then, every tick tries again */
static void latch_hold(hqsym_cf_t *self, const state_t *state, int entering) {
    const quaternion_t *q = &state->attitudeQuaternion;
    float yaw;
    if (entering != 0) {
        self->hold_latched = 0;
    } else if (self->hold_latched != 0U) {
        return;
    } else {
        /* not latched yet: latch below */
    }
    yaw = yaw_of(q);
    /* only an estimate the runtime would accept: within its position bound, finite attitude */
    if (in_range_f(state->position.x, -HOLD_P_MAX, HOLD_P_MAX) &&
        in_range_f(state->position.y, -HOLD_P_MAX, HOLD_P_MAX) &&
        in_range_f(state->position.z, -HOLD_P_MAX, HOLD_P_MAX) && finite_f(yaw) &&
        finite_f(q->w) && finite_f(q->x) && finite_f(q->y) && finite_f(q->z)) {
        self->hold_p[0] = state->position.x;
        self->hold_p[1] = state->position.y;
        self->hold_p[2] = state->position.z;
        self->hold_yaw = yaw;
        if (!entering) {
            self->n_hold_relatch++;
        }
        self->hold_latched = 1;
    }
}

static void make_setpoint(const hqsym_cf_t *self, hqsym_cf_kind_t kind, const setpoint_t *sp,
                          hqsym_setpoint_t *out) {
    if (kind == HQSYM_CF_HOLD) { /* the other kinds write every field below */
        (void)memset(out, 0, sizeof(*out));
        if (self->hold_latched != 0U) {
            to_hq(self->hold_p[0], self->hold_p[1], self->hold_p[2], out->pd);
            yaw_to_hq(self->hold_yaw, out->qd);
        } else { /* nothing latched yet: a setpoint hqsym rejects (HQSYM_ERR_SETPOINT) */
            out->pd[0] = NAN;
            out->qd[0] = 1.0f;
        }
        return;
    }
    to_hq(sp->position.x, sp->position.y, sp->position.z, out->pd);
    to_hq(sp->velocity.x, sp->velocity.y, sp->velocity.z, out->vd);
    to_hq(sp->acceleration.x, sp->acceleration.y, sp->acceleration.z, out->ad);
    to_hq(sp->jerk.x, sp->jerk.y, sp->jerk.z, out->jd);
    if (kind == HQSYM_CF_FULL_STATE) {
        quat_to_hq(&sp->attitudeQuaternion, out->qd);
        to_hq(sp->attitudeRate.roll * DEG2RAD, sp->attitudeRate.pitch * DEG2RAD,
              sp->attitudeRate.yaw * DEG2RAD, out->wd);
    } else {
        yaw_to_hq(sp->attitude.yaw * DEG2RAD, out->qd);
        to_hq(0.0f, 0.0f, sp->attitudeRate.yaw * DEG2RAD, out->wd);
    }
}

/* What gyro_to_hq made of a reading. */
typedef enum { GYRO_OK = 0, GYRO_SATURATED = 1, GYRO_FAULT = 2 } gyro_reading_t;

/* the gyro [deg/s], firmware frame -> hqsym's [rad/s]. A component at or beyond the sensor's
 * range is a saturated measurement (the body spins at least that fast; the BMI088 driver clips
 * the raw value, then subtracts its calibration bias, so a saturated reading can lie a little
 * beyond the range): it is clamped to +-HQSYM_CF_GYRO_RANGE and used (GYRO_SATURATED). Only a
 * non-finite component is a fault (GYRO_FAULT; w is then zero and not to be used). w is written
 * on every path. */
static gyro_reading_t gyro_to_hq(const sensorData_t *sensors, hqsym_real w[3]) {
    float g[3] = {sensors->gyro.x, sensors->gyro.y, sensors->gyro.z};
    gyro_reading_t what = GYRO_OK;
    int i;
    for (i = 0; i < 3; ++i) {
        if (finite_f(g[i]) == 0) {
            w[0] = 0.0f;
            w[1] = 0.0f;
            w[2] = 0.0f;
            return GYRO_FAULT;
        }
        if (g[i] >= HQSYM_CF_GYRO_RANGE) {
            g[i] = HQSYM_CF_GYRO_RANGE;
            what = GYRO_SATURATED;
        } else if (g[i] <= -HQSYM_CF_GYRO_RANGE) {
            g[i] = -HQSYM_CF_GYRO_RANGE;
            what = GYRO_SATURATED;
        } else {
            /* within the range */
        }
    }
    to_hq(g[0] * DEG2RAD, g[1] * DEG2RAD, g[2] * DEG2RAD, w);
    return what;
}

/* clip x to +-lim; flags the torque fault when it clips */
static hqsym_real clip_torque(hqsym_cf_t *self, hqsym_real x, float lim) {
    if (x > lim) {
        self->faults |= HQSYM_CF_FAULT_TORQUE;
        return lim;
    }
    if (x < -lim) {
        self->faults |= HQSYM_CF_FAULT_TORQUE;
        return -lim;
    }
    return x;
}

/* body-rate loop: tau = J kw (omega_cmd - omega) + omega x J omega (hqsym's body frame), each
 * axis clipped to +-tau_max; then, when motor_tau > 0 and lead_ratio < 1, the lead that cancels
 * the motors' first-order lag: C(s) = (motor_tau s + 1) / (lead_ratio motor_tau s + 1), written
 * as tau + (1/lead_ratio - 1) (tau - lp), lp the first-order low-pass of tau with time constant
 * lead_ratio motor_tau (backward Euler over dt [s]), and clipped again; written in the firmware's
 * frame */
static void rate_loop(hqsym_cf_t *self, const hqsym_real w[3], hqsym_real dt) {
    const hqsym_cf_params_t *p = &self->applied.cf;
    const float *J = p->J;
    const hqsym_real Jw[3] = {J[0] * w[0], J[1] * w[1], J[2] * w[2]};
    const hqsym_real gyro[3] = {(w[1] * Jw[2]) - (w[2] * Jw[1]), (w[2] * Jw[0]) - (w[0] * Jw[2]),
                                (w[0] * Jw[1]) - (w[1] * Jw[0])};
    const hqsym_real tc = p->lead_ratio * p->motor_tau; /* [s] */
    hqsym_real a = 1.0f; /* no lead: lp follows des at once */
    hqsym_real boost = 0.0f;
    hqsym_real tau[3];
    int i;
    if ((p->motor_tau > 0.0f) && (p->lead_ratio < 1.0f)) {
        a = dt / (tc + dt);
        boost = (1.0f / p->lead_ratio) - 1.0f;
    }
    for (i = 0; i < 3; ++i) {
        const hqsym_real des =
            clip_torque(self, (J[i] * p->kw[i] * (self->out.omega[i] - w[i])) + gyro[i],
                        p->tau_max[i]);
        self->tau_lp[i] += a * (des - self->tau_lp[i]);
        tau[i] = clip_torque(self, des + (boost * (des - self->tau_lp[i])), p->tau_max[i]);
    }
    self->torque[0] = tau[0];
    self->torque[1] = -tau[1];
    self->torque[2] = -tau[2];
}

void hqsym_cf_update(hqsym_cf_t *self, control_t *control, const setpoint_t *setpoint,
                     const sensorData_t *sensors, const state_t *state, stabilizerStep_t tick) {
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_real w[3];
    hqsym_real dt;
    hqsym_cf_kind_t kind;
    gyro_reading_t gyro;

    if ((self == NULL) || (control == NULL) || (setpoint == NULL) || (sensors == NULL) || (state == NULL)) {
        return;
    }
    control->controlMode = controlModeForceTorque;
    if (!RATE_DO_EXECUTE(RATE_500_HZ, tick)) {
        return; /* the stabilizer holds the last command between 500 Hz ticks */
    }
    dt = (self->has_tick != 0U)
             ? ((hqsym_real)(uint32_t)(tick - self->last_tick) / (hqsym_real)RATE_MAIN_LOOP)
             : (1.0f / (hqsym_real)RATE_500_HZ);
    self->last_tick = tick;
    self->has_tick = 1;
    self->faults = 0;
    if (self->pending != 0U) {
        (void)hqsym_cf_apply_staged(self);
    }

    kind = kind_of(setpoint);
    if (kind == HQSYM_CF_IDLE) {
        if (self->kind != HQSYM_CF_IDLE) {
            (void)start(self);
        }
        self->kind = (uint8_t)kind;
        self->thrust = 0.0f;
        (void)memset(self->torque, 0, sizeof(self->torque));
        control->thrustSi = 0.0f;
        control->torqueX = 0.0f;
        control->torqueY = 0.0f;
        control->torqueZ = 0.0f;
        return;
    }
    if (kind == HQSYM_CF_HOLD) {
        latch_hold(self, state, self->kind != HQSYM_CF_HOLD);
        if (!self->hold_latched) {
            self->faults |= HQSYM_CF_FAULT_HOLD_LATCH;
        }
    }
    self->kind = (uint8_t)kind;
    make_setpoint(self, kind, setpoint, &sp);
    to_hq(state->position.x, state->position.y, state->position.z, ms.p);
    to_hq(state->velocity.x, state->velocity.y, state->velocity.z, ms.v);
    quat_to_hq(&state->attitudeQuaternion, ms.q);

    self->status = (uint8_t)hqsym_update(&self->ctl, &sp, &ms, dt, &self->out);
    self->fallback = (uint8_t)self->out.fallback;
    self->thrust = self->out.T;
    self->eta1 = self->out.eta1;
    if (self->out.h != 0.0f) {
        self->h = self->out.h;
    }
    self->jumps = self->out.jump_count;

    gyro = gyro_to_hq(sensors, w);
    if (gyro != GYRO_FAULT) {
        self->gyro_fault_streak = 0;
        if (gyro == GYRO_SATURATED) {
            self->faults |= HQSYM_CF_FAULT_GYRO_SATURATED;
            self->n_gyro_saturated++;
        }
        rate_loop(self, w, dt); /* at the clamp too: it is what slows the spin */
    } else {
        self->faults |= HQSYM_CF_FAULT_GYRO;
        self->n_gyro_faults++;
        self->gyro_fault_streak++;
        (void)memset(self->torque, 0, sizeof(self->torque)); /* no rate loop without a gyro: coast */
    }
    control->thrustSi = self->thrust;
    control->torqueX = self->torque[0];
    control->torqueY = self->torque[1];
    control->torqueZ = self->torque[2];
}

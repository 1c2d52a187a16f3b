/*
 * hqsym on the Crazyflie: setpoint and state conversion, the 500 Hz schedule, the body-rate loop.
 * See hqsym_crazyflie.h for the contract. Licence: MIT (NOTICE.md).
 */
#include "hqsym_crazyflie.h"

#include <math.h>
#include <string.h>

#define CF_PI 3.14159265358979f
#define DEG2RAD (CF_PI / 180.0f)

/* finite by the bit pattern (independent of -ffast-math) */
static int finite_f(float x) {
    uint32_t u;
    memcpy(&u, &x, sizeof(u));
    return (u & 0x7f800000u) != 0x7f800000u;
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
    return atan2f(2.0f * (q->w * q->z + q->x * q->y), 1.0f - 2.0f * (q->y * q->y + q->z * q->z));
}

static int cf_params_valid(const hqsym_cf_params_t *p) {
    int i;
    for (i = 0; i < 3; ++i) {
        if (!finite_f(p->J[i]) || !(p->J[i] > 0.0f) || p->J[i] > 1.0f || !finite_f(p->kw[i]) ||
            p->kw[i] < 0.0f || p->kw[i] > 1.0e4f) {
            return 0;
        }
    }
    return p->h0 == 1.0f || p->h0 == -1.0f;
}

void hqsym_cf_defaults(hqsym_cf_t *self) {
    int i;
    if (self == NULL) {
        return;
    }
    memset(self, 0, sizeof(*self));
    hqsym_params_default(&self->params);
    self->params.m = HQSYM_CF_MASS;
    self->params.stale_time = 0.1f; /* a frozen estimator: 50 identical states at 500 Hz */
    self->cf.J[0] = HQSYM_CF_JXX;
    self->cf.J[1] = HQSYM_CF_JYY;
    self->cf.J[2] = HQSYM_CF_JZZ;
    for (i = 0; i < 3; ++i) {
        self->cf.kw[i] = HQSYM_CF_KW;
    }
    self->cf.h0 = 1.0f;
    self->h = 1.0f;
}

static hqsym_status_t start(hqsym_cf_t *self) {
    hqsym_status_t st = hqsym_reset(&self->ctl);
    if (st == HQSYM_OK) {
        st = hqsym_set_logic(&self->ctl, self->cf.h0);
    }
    self->h = self->cf.h0;
    self->jumps = 0;
    return st;
}

hqsym_status_t hqsym_cf_init(hqsym_cf_t *self) {
    hqsym_status_t st;
    if (self == NULL) {
        return HQSYM_ERR_NULL;
    }
    if (!cf_params_valid(&self->cf)) {
        self->param_status = (uint8_t)HQSYM_ERR_PARAM;
        return HQSYM_ERR_PARAM;
    }
    st = hqsym_init(&self->ctl, &self->params);
    if (st == HQSYM_OK) {
        self->applied = self->params;
        st = start(self);
    }
    self->param_status = (uint8_t)st;
    self->has_tick = 0;
    self->kind = HQSYM_CF_IDLE;
    return st;
}

bool hqsym_cf_test(const hqsym_cf_t *self) {
    return self != NULL && self->param_status == HQSYM_OK && self->ctl.magic != 0u;
}

/* Parameters written at run time (PARAM): re-initialise with them and keep the state; a write
 * that breaks a rule is reverted (param_status = HQSYM_ERR_PARAM). */
static void apply_params(hqsym_cf_t *self) {
    hqsym_state_t saved;
    if (memcmp(&self->params, &self->applied, sizeof(self->params)) == 0) {
        return;
    }
    saved = self->ctl.state;
    if (hqsym_init(&self->ctl, &self->params) == HQSYM_OK) {
        self->applied = self->params;
        self->param_status = (uint8_t)HQSYM_OK;
    } else {
        self->params = self->applied;
        (void)hqsym_init(&self->ctl, &self->applied);
        self->param_status = (uint8_t)HQSYM_ERR_PARAM;
    }
    self->ctl.state = saved;
}

static hqsym_cf_kind_t kind_of(const setpoint_t *sp) {
    if (sp->mode.z == modeDisable) {
        return HQSYM_CF_IDLE;
    }
    if (sp->mode.x == modeAbs && sp->mode.y == modeAbs && sp->mode.z == modeAbs) {
        return sp->mode.quat == modeAbs ? HQSYM_CF_FULL_STATE : HQSYM_CF_POSITION;
    }
    return HQSYM_CF_HOLD;
}

static void make_setpoint(hqsym_cf_t *self, hqsym_cf_kind_t kind, const setpoint_t *sp,
                          hqsym_setpoint_t *out) {
    memset(out, 0, sizeof(*out));
    if (kind == HQSYM_CF_HOLD) {
        to_hq(self->hold_p[0], self->hold_p[1], self->hold_p[2], out->pd);
        yaw_to_hq(self->hold_yaw, out->qd);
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

void hqsym_cf_update(hqsym_cf_t *self, control_t *control, const setpoint_t *setpoint,
                     const sensorData_t *sensors, const state_t *state, stabilizerStep_t tick) {
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_real w[3];
    hqsym_real dt;
    hqsym_cf_kind_t kind;
    int i;

    if (self == NULL || control == NULL || setpoint == NULL || sensors == NULL || state == NULL) {
        return;
    }
    control->controlMode = controlModeForceTorque;
    if (!RATE_DO_EXECUTE(RATE_500_HZ, tick)) {
        return; /* the stabilizer holds the last command between 500 Hz ticks */
    }
    dt = self->has_tick ? (hqsym_real)(uint32_t)(tick - self->last_tick) / (hqsym_real)RATE_MAIN_LOOP
                        : 1.0f / (hqsym_real)RATE_500_HZ;
    self->last_tick = tick;
    self->has_tick = 1;
    apply_params(self);

    kind = kind_of(setpoint);
    if (kind == HQSYM_CF_IDLE) {
        if (self->kind != HQSYM_CF_IDLE) {
            (void)start(self);
        }
        self->kind = (uint8_t)kind;
        self->thrust = 0.0f;
        memset(self->torque, 0, sizeof(self->torque));
        control->thrustSi = 0.0f;
        control->torqueX = control->torqueY = control->torqueZ = 0.0f;
        return;
    }
    if (kind == HQSYM_CF_HOLD && self->kind != HQSYM_CF_HOLD) {
        self->hold_p[0] = state->position.x;
        self->hold_p[1] = state->position.y;
        self->hold_p[2] = state->position.z;
        self->hold_yaw = yaw_of(&state->attitudeQuaternion);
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

    /* body-rate loop: tau = J kw (omega_cmd - omega) + omega x J omega (hqsym's body frame) */
    to_hq(sensors->gyro.x * DEG2RAD, sensors->gyro.y * DEG2RAD, sensors->gyro.z * DEG2RAD, w);
    if (finite_f(w[0]) && finite_f(w[1]) && finite_f(w[2])) {
        const float *J = self->cf.J;
        hqsym_real tau[3];
        const hqsym_real Jw[3] = {J[0] * w[0], J[1] * w[1], J[2] * w[2]};
        const hqsym_real gyro[3] = {w[1] * Jw[2] - w[2] * Jw[1], w[2] * Jw[0] - w[0] * Jw[2],
                                    w[0] * Jw[1] - w[1] * Jw[0]};
        for (i = 0; i < 3; ++i) {
            tau[i] = J[i] * self->cf.kw[i] * (self->out.omega[i] - w[i]) + gyro[i];
        }
        self->torque[0] = tau[0];
        self->torque[1] = -tau[1];
        self->torque[2] = -tau[2];
    } else {
        memset(self->torque, 0, sizeof(self->torque)); /* no rate feedback without a gyro */
    }
    control->thrustSi = self->thrust;
    control->torqueX = self->torque[0];
    control->torqueY = self->torque[1];
    control->torqueZ = self->torque[2];
}

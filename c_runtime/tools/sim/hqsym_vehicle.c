/* A quadrotor with real actuators: see hqsym_vehicle.h. */
#include "hqsym_vehicle.h"

#include <math.h>
#include <string.h>

#define PWM_FULL 65535

void hqsym_vehicle_mix(const hqsym_vehicle_t *v, float thrust, const float torque[3],
                       int32_t uncapped[4]) {
    /* power_distribution_quadrotor.c, powerDistributionForceTorque, operation for operation
     * (float32): roll, pitch, thrust and yaw parts, then per motor */
    const float roll = v->arm_part * torque[0];
    const float pitch = v->arm_part * torque[1];
    const float part = 0.25f * thrust;
    const float yaw = 0.25f * torque[2] / v->thrust_to_torque_f;
    int i;
    for (i = 0; i < 4; ++i) {
        float f = part + v->roll_sign[i] * roll;
        f = f + v->pitch_sign[i] * pitch;
        f = f + v->yaw_sign[i] * yaw;
        if (!(f >= 0.0f)) { /* the firmware's cut at 0 (and a NaN, which it does not expect) */
            f = 0.0f;
        }
        f = f / v->thrust_max * (float)PWM_FULL;
        /* the int32 conversion of the firmware, defined for every float here */
        uncapped[i] = f >= 2147483520.0f ? INT32_MAX : (int32_t)f;
    }
}

float hqsym_vehicle_compensate(const hqsym_vehicle_t *v, float command) {
    /* motors.c, motorsCompensateBatteryVoltage: invert the cubic voltage-to-thrust fit
     * (Cardano), then the PWM ratio at the supply voltage */
    const float *c = v->poly;
    float thrust, p, q, r, rp, qrp, volts;
    if (v->thrust_model != HQSYM_THRUST_CUBIC) {
        return command;
    }
    if (v->battery_voltage < 2.0f) {
        return 0.0f;
    }
    thrust = (command / 65535.0f) * v->thrust_max;
    if (thrust < v->thrust_min) {
        return 0.0f;
    }
    p = -c[2] / (3 * c[3]);
    q = p * p * p + (c[2] * c[1] - 3 * c[3] * (c[0] - thrust)) / (6 * c[3] * c[3]);
    r = c[1] / (3 * c[3]);
    rp = r - p * p;
    qrp = sqrtf(q * q + rp * rp * rp);
    volts = cbrtf(q + qrp) + cbrtf(q - qrp) + p;
    return (float)PWM_FULL * (volts / v->battery_voltage);
}

int hqsym_vehicle_cap(const int32_t compensated[4], uint16_t pwm[4]) {
    /* power_distribution_quadrotor.c, powerDistributionCap (idle thrust 0) */
    int32_t highest = 0, reduction = 0;
    int i;
    for (i = 0; i < 4; ++i) {
        if (compensated[i] > highest) {
            highest = compensated[i];
        }
    }
    if (highest > PWM_FULL) {
        reduction = highest - PWM_FULL;
    }
    for (i = 0; i < 4; ++i) {
        const int32_t t = compensated[i] - reduction;
        pwm[i] = (uint16_t)(t < 0 ? 0 : t);
    }
    return reduction > 0;
}

double hqsym_vehicle_thrust(const hqsym_vehicle_t *v, uint16_t pwm) {
    double f;
    if (v->thrust_model == HQSYM_THRUST_CUBIC) {
        const double volts = (double)v->battery_voltage * (double)pwm / PWM_FULL;
        f = v->poly[0] + volts * (v->poly[1] + volts * (v->poly[2] + volts * (double)v->poly[3]));
    } else {
        f = (double)v->thrust_max * (double)pwm / PWM_FULL;
    }
    return f > 0 ? f : 0.0; /* a stopped propeller: no negative thrust */
}

int hqsym_vehicle_motors_from_commands(const hqsym_vehicle_t *v, const int32_t uncapped[4],
                                       double f_set[4]) {
    int32_t comp[4];
    uint16_t pwm[4];
    int i, capped;
    for (i = 0; i < 4; ++i) {
        /* the stabilizer stores the float compensation in the int32 command list */
        const float c = hqsym_vehicle_compensate(v, (float)uncapped[i]);
        comp[i] = !(c >= 0.0f) ? 0 : c >= 2147483520.0f ? INT32_MAX : (int32_t)c;
    }
    capped = hqsym_vehicle_cap(comp, pwm);
    for (i = 0; i < 4; ++i) {
        f_set[i] = hqsym_vehicle_thrust(v, pwm[i]);
    }
    return capped;
}

int hqsym_vehicle_motors(const hqsym_vehicle_t *v, float thrust, const float torque[3],
                         double f_set[4]) {
    int32_t cmd[4];
    int i, saturated;
    hqsym_vehicle_mix(v, thrust, torque, cmd);
    saturated = hqsym_vehicle_motors_from_commands(v, cmd, f_set);
    for (i = 0; i < 4; ++i) {
        const float f = (float)cmd[i] / (float)PWM_FULL * v->thrust_max;
        if (cmd[i] <= 0 || (v->thrust_model == HQSYM_THRUST_CUBIC && f < v->thrust_min)) {
            saturated = 1; /* cut at zero: the mixer asked for less than the motor gives */
        }
    }
    return saturated;
}

void hqsym_vehicle_wrench(const hqsym_vehicle_t *v, const double f[4], double *thrust,
                          double torque[3]) {
    int i;
    *thrust = 0;
    torque[0] = torque[1] = torque[2] = 0;
    for (i = 0; i < 4; ++i) {
        const double fi = v->motor_scale[i] * f[i]; /* what the body feels */
        *thrust += fi;
        /* motor i sits at x = -pitch_sign a, y = roll_sign a: tau = r x (0, 0, f) + drag */
        torque[0] += v->roll_sign[i] * v->arm * fi;
        torque[1] += v->pitch_sign[i] * v->arm * fi;
        torque[2] += v->yaw_sign[i] * v->thrust_to_torque * fi;
    }
}

#define N_STATE ((int)(sizeof(hqsym_body_t) / sizeof(double)))

static void deriv(const hqsym_vehicle_t *v, const hqsym_body_t *s, const double f_set[4],
                  const double acc[3], hqsym_body_t *d) {
    const double w = s->q[0], x = s->q[1], y = s->q[2], z = s->q[3];
    const double *J = v->J;
    double T, tau[3], Jw[3];
    int i;
    hqsym_vehicle_wrench(v, s->f, &T, tau);
    /* third column of R(q): the body z axis in the world */
    d->v[0] = 2 * (x * z + w * y) * T / v->mass + acc[0];
    d->v[1] = 2 * (y * z - w * x) * T / v->mass + acc[1];
    d->v[2] = (1 - 2 * (x * x + y * y)) * T / v->mass + acc[2] - v->gravity;
    for (i = 0; i < 3; ++i) {
        d->p[i] = s->v[i];
        Jw[i] = J[i] * s->w[i];
    }
    d->q[0] = -0.5 * (x * s->w[0] + y * s->w[1] + z * s->w[2]);
    d->q[1] = 0.5 * (w * s->w[0] + y * s->w[2] - z * s->w[1]);
    d->q[2] = 0.5 * (w * s->w[1] + z * s->w[0] - x * s->w[2]);
    d->q[3] = 0.5 * (w * s->w[2] + x * s->w[1] - y * s->w[0]);
    d->w[0] = (tau[0] - (s->w[1] * Jw[2] - s->w[2] * Jw[1])) / J[0];
    d->w[1] = (tau[1] - (s->w[2] * Jw[0] - s->w[0] * Jw[2])) / J[1];
    d->w[2] = (tau[2] - (s->w[0] * Jw[1] - s->w[1] * Jw[0])) / J[2];
    for (i = 0; i < 4; ++i) {
        d->f[i] = v->motor_tau > 0 ? (f_set[i] - s->f[i]) / v->motor_tau : 0.0;
    }
}

static void axpy(hqsym_body_t *out, const hqsym_body_t *x, double a, const hqsym_body_t *d) {
    const double *xs = (const double *)x, *ds = (const double *)d;
    double *os = (double *)out;
    int i;
    for (i = 0; i < N_STATE; ++i) {
        os[i] = xs[i] + a * ds[i];
    }
}

void hqsym_vehicle_step(const hqsym_vehicle_t *v, hqsym_body_t *s, const double f_set[4],
                        const double acc[3], double dt) {
    hqsym_body_t k1, k2, k3, k4, t;
    double *ss = (double *)s;
    const double *a = (const double *)&k1, *b = (const double *)&k2, *c = (const double *)&k3,
                 *e = (const double *)&k4;
    double n;
    int i;
    if (!(v->motor_tau > 0)) { /* no lag: the motors are at their set-point */
        memcpy(s->f, f_set, sizeof(s->f));
    }
    deriv(v, s, f_set, acc, &k1);
    axpy(&t, s, dt / 2, &k1);
    deriv(v, &t, f_set, acc, &k2);
    axpy(&t, s, dt / 2, &k2);
    deriv(v, &t, f_set, acc, &k3);
    axpy(&t, s, dt, &k3);
    deriv(v, &t, f_set, acc, &k4);
    for (i = 0; i < N_STATE; ++i) {
        ss[i] += dt / 6 * (a[i] + 2 * b[i] + 2 * c[i] + e[i]);
    }
    n = sqrt(s->q[0] * s->q[0] + s->q[1] * s->q[1] + s->q[2] * s->q[2] + s->q[3] * s->q[3]);
    for (i = 0; i < 4; ++i) {
        s->q[i] /= n;
    }
}

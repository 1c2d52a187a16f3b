/*
 * Host SITL of the Crazyflie adapter, driven like the firmware's stabilizer loop: 1 kHz ticks,
 * controllerOutOfTree(control, setpoint, sensors, state, tick) on every tick (the adapter runs
 * hqsym at 500 Hz), a drag-free rigid-body quadrotor of the Crazyflie 2.x class in the firmware's
 * frames (world z up, body FLU), with the force and torque applied as commanded. The true mass
 * is 4 % above the controller's, the inertia is controller_lee.c's.
 *
 *   cf_sitl circle RADIUS YAW0_DEG H0 DURATION   the paper's circle at 20 deg/s, yaw = phase,
 *                                                 started at rest YAW0_DEG off in yaw
 *   cf_sitl hover ROLL0_DEG DURATION              hover at (0, 0, 1) from ROLL0_DEG of roll
 *   cf_sitl faults DURATION                       hover; NaN position setpoint for 2 <= t < 2.5,
 *                                                 a zero quaternion setpoint for 4 <= t < 4.5,
 *                                                 PARAM writes at 6 s (kp = -1: rejected) and
 *                                                 6.5 s (kp = 2.5: applied), position-only
 *                                                 setpoints from 7 s, mode.z disabled from 9 s
 *
 * Prints CSV every 10 ms: t, x, y, z, xd, yd, zd, err, yaw_rel_deg (vehicle yaw minus reference
 * yaw, unwrapped), status, fallback, kind, h, jumps, thrust, param_status, kp, z_z (hqsym's
 * frame), and exits 0.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "controller.h"
#include "hqsym_crazyflie.h"

#define PI 3.14159265358979323846
#define G 9.81

typedef struct {
    double p[3], v[3], q[4], w[3]; /* q scalar first (w, x, y, z), firmware frames */
} body_t;

typedef struct {
    double m, J[3], T, tau[3];
} plant_t;

static void rot(const double q[4], double R[3][3]) {
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    R[0][0] = 1 - 2 * (y * y + z * z);
    R[0][1] = 2 * (x * y - w * z);
    R[0][2] = 2 * (x * z + w * y);
    R[1][0] = 2 * (x * y + w * z);
    R[1][1] = 1 - 2 * (x * x + z * z);
    R[1][2] = 2 * (y * z - w * x);
    R[2][0] = 2 * (x * z - w * y);
    R[2][1] = 2 * (y * z + w * x);
    R[2][2] = 1 - 2 * (x * x + y * y);
}

static void deriv(const plant_t *P, const body_t *s, body_t *d) {
    double R[3][3], Jw[3];
    int i;
    rot(s->q, R);
    for (i = 0; i < 3; ++i) {
        d->p[i] = s->v[i];
        d->v[i] = R[i][2] * P->T / P->m - (i == 2 ? G : 0.0);
        Jw[i] = P->J[i] * s->w[i];
    }
    d->q[0] = -0.5 * (s->q[1] * s->w[0] + s->q[2] * s->w[1] + s->q[3] * s->w[2]);
    d->q[1] = 0.5 * (s->q[0] * s->w[0] + s->q[2] * s->w[2] - s->q[3] * s->w[1]);
    d->q[2] = 0.5 * (s->q[0] * s->w[1] + s->q[3] * s->w[0] - s->q[1] * s->w[2]);
    d->q[3] = 0.5 * (s->q[0] * s->w[2] + s->q[1] * s->w[1] - s->q[2] * s->w[0]);
    d->w[0] = (P->tau[0] - (s->w[1] * Jw[2] - s->w[2] * Jw[1])) / P->J[0];
    d->w[1] = (P->tau[1] - (s->w[2] * Jw[0] - s->w[0] * Jw[2])) / P->J[1];
    d->w[2] = (P->tau[2] - (s->w[0] * Jw[1] - s->w[1] * Jw[0])) / P->J[2];
}

static void axpy(body_t *out, const body_t *x, double a, const body_t *d) {
    const double *xs = (const double *)x, *ds = (const double *)d;
    double *os = (double *)out;
    size_t i;
    for (i = 0; i < sizeof(body_t) / sizeof(double); ++i) {
        os[i] = xs[i] + a * ds[i];
    }
}

static void rk4(const plant_t *P, body_t *s, double h) {
    body_t k1, k2, k3, k4, t;
    double *ss = (double *)s, *a = (double *)&k1, *b = (double *)&k2, *c = (double *)&k3,
           *e = (double *)&k4, n;
    size_t i;
    deriv(P, s, &k1);
    axpy(&t, s, h / 2, &k1);
    deriv(P, &t, &k2);
    axpy(&t, s, h / 2, &k2);
    deriv(P, &t, &k3);
    axpy(&t, s, h, &k3);
    deriv(P, &t, &k4);
    for (i = 0; i < sizeof(body_t) / sizeof(double); ++i) {
        ss[i] += h / 6 * (a[i] + 2 * b[i] + 2 * c[i] + e[i]);
    }
    n = sqrt(s->q[0] * s->q[0] + s->q[1] * s->q[1] + s->q[2] * s->q[2] + s->q[3] * s->q[3]);
    for (i = 0; i < 4; ++i) {
        s->q[i] /= n;
    }
}

static void set3(struct vec3_s *v, double x, double y, double z) {
    v->x = (float)x;
    v->y = (float)y;
    v->z = (float)z;
}

int main(int argc, char **argv) {
    const char *scenario = argc > 1 ? argv[1] : "";
    double radius = 1.0, yaw0 = 0.0, roll0 = 0.0, duration = 20.0, h0 = 1.0;
    const double rate = 20.0 * PI / 180.0, dt = 0.001;
    const double center[3] = {0.0, 0.0, 1.0};
    plant_t P;
    body_t s;
    control_t control;
    setpoint_t sp;
    sensorData_t sensors;
    state_t state;
    hqsym_cf_t *cf;
    double yaw_prev = 0.0, yaw_unwrapped = 0.0;
    uint32_t tick, n_ticks;
    int circle = 0, faults = 0;

    if (strcmp(scenario, "circle") == 0 && argc == 6) {
        circle = 1;
        radius = atof(argv[2]);
        yaw0 = atof(argv[3]) * PI / 180.0;
        h0 = atof(argv[4]);
        duration = atof(argv[5]);
    } else if (strcmp(scenario, "hover") == 0 && argc == 4) {
        roll0 = atof(argv[2]) * PI / 180.0;
        duration = atof(argv[3]);
    } else if (strcmp(scenario, "faults") == 0 && argc == 3) {
        faults = 1;
        duration = atof(argv[2]);
    } else {
        fprintf(stderr, "usage: cf_sitl circle R YAW0_DEG H0 DURATION | hover ROLL0_DEG DURATION "
                        "| faults DURATION\n");
        return 2;
    }
    memset(&P, 0, sizeof(P));
    P.m = 1.04 * HQSYM_CF_MASS;
    P.J[0] = HQSYM_CF_JXX;
    P.J[1] = HQSYM_CF_JYY;
    P.J[2] = HQSYM_CF_JZZ;
    memset(&s, 0, sizeof(s));
    memset(&control, 0, sizeof(control));
    memset(&sensors, 0, sizeof(sensors));
    memset(&state, 0, sizeof(state));
    /* initial state: at the reference position at rest, rotated by yaw0 (about z) and roll0
     * (about x) from the reference attitude (yaw = phase = 0 at t = 0) */
    s.p[0] = center[0] + (circle ? radius : 0.0);
    s.p[1] = center[1];
    s.p[2] = center[2];
    {
        const double cy = cos(yaw0 / 2), sy = sin(yaw0 / 2), cr = cos(roll0 / 2),
                     sr = sin(roll0 / 2);
        s.q[0] = cy * cr; /* q = yaw(yaw0) * roll(roll0) */
        s.q[1] = cy * sr;
        s.q[2] = sy * sr;
        s.q[3] = sy * cr;
    }
    cf = hqsym_cf_instance();
    cf->cf.h0 = (float)h0;
    controllerOutOfTreeInit();
    if (!controllerOutOfTreeTest()) {
        fprintf(stderr, "controllerOutOfTreeTest failed (param status %d)\n", cf->param_status);
        return 1;
    }
    printf("t,x,y,z,xd,yd,zd,err,yaw_rel_deg,status,fallback,kind,h,jumps,thrust,param_status,"
           "kp,z_z\n");
    n_ticks = (uint32_t)(duration / dt + 0.5);
    for (tick = 0; tick <= n_ticks; ++tick) {
        const double t = tick * dt, th = rate * t;
        double pd[3], yaw_ref, yaw, d, err;
        int i;
        memset(&sp, 0, sizeof(sp));
        sp.mode.x = sp.mode.y = sp.mode.z = modeAbs;
        if (circle) {
            const double w = rate, c = cos(th), sn = sin(th);
            pd[0] = center[0] + radius * c;
            pd[1] = center[1] + radius * sn;
            pd[2] = center[2];
            set3(&sp.velocity, -radius * w * sn, radius * w * c, 0.0);
            set3(&sp.acceleration, -radius * w * w * c, -radius * w * w * sn, 0.0);
            set3(&sp.jerk, radius * w * w * w * sn, -radius * w * w * w * c, 0.0);
            yaw_ref = th;
            sp.mode.quat = modeAbs;
            sp.attitudeQuaternion.x = 0.0f;
            sp.attitudeQuaternion.y = 0.0f;
            sp.attitudeQuaternion.z = (float)sin(th / 2);
            sp.attitudeQuaternion.w = (float)cos(th / 2);
            sp.attitudeRate.yaw = (float)(w * 180.0 / PI);
        } else {
            pd[0] = center[0];
            pd[1] = center[1];
            pd[2] = center[2];
            yaw_ref = 0.0;
            sp.mode.quat = modeAbs;
            sp.attitudeQuaternion.w = 1.0f;
            if (faults && t >= 2.0 && t < 2.5) {
                pd[0] = NAN;
            }
            if (faults && t >= 4.0 && t < 4.5) {
                sp.attitudeQuaternion.w = 0.0f; /* a zero quaternion */
            }
            if (faults && tick == 6000) {
                cf->params.kp = -1.0f; /* a PARAM write that breaks a rule */
            }
            if (faults && tick == 6500) {
                cf->params.kp = 2.5f;
            }
            if (faults && t >= 7.0) {
                sp.mode.quat = modeDisable; /* a position setpoint: yaw from attitude.yaw */
                sp.attitude.yaw = 0.0f;
            }
            if (faults && t >= 9.0) {
                sp.mode.x = sp.mode.y = sp.mode.z = modeDisable; /* stopped */
            }
        }
        set3(&sp.position, pd[0], pd[1], pd[2]);
        /* the estimator's state: the true state, in the firmware's conventions */
        set3(&state.position, s.p[0], s.p[1], s.p[2]);
        set3(&state.velocity, s.v[0], s.v[1], s.v[2]);
        state.attitudeQuaternion.w = (float)s.q[0];
        state.attitudeQuaternion.x = (float)s.q[1];
        state.attitudeQuaternion.y = (float)s.q[2];
        state.attitudeQuaternion.z = (float)s.q[3];
        sensors.gyro.x = (float)(s.w[0] * 180.0 / PI);
        sensors.gyro.y = (float)(s.w[1] * 180.0 / PI);
        sensors.gyro.z = (float)(s.w[2] * 180.0 / PI);

        controllerOutOfTree(&control, &sp, &sensors, &state, tick);
        if (control.controlMode != controlModeForceTorque) {
            fprintf(stderr, "control mode %d\n", (int)control.controlMode);
            return 1;
        }
        yaw = atan2(2 * (s.q[0] * s.q[3] + s.q[1] * s.q[2]),
                    1 - 2 * (s.q[2] * s.q[2] + s.q[3] * s.q[3])) - yaw_ref;
        if (tick == 0) {
            yaw_unwrapped = atan2(sin(yaw), cos(yaw));
        } else {
            d = yaw - yaw_prev;
            yaw_unwrapped += atan2(sin(d), cos(d));
        }
        yaw_prev = yaw;
        if (tick % 10 == 0) {
            err = 0.0;
            for (i = 0; i < 3; ++i) {
                const double ref = isfinite(pd[i]) ? pd[i] : center[i];
                err += (s.p[i] - ref) * (s.p[i] - ref);
            }
            printf("%.3f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6e,%.3f,%d,%d,%d,%.0f,%u,%.6f,%d,%g,%.6e\n",
                   t, s.p[0], s.p[1], s.p[2], pd[0], pd[1], pd[2], sqrt(err),
                   yaw_unwrapped * 180.0 / PI, cf->status, cf->fallback, cf->kind, cf->h,
                   (unsigned)cf->jumps, control.thrustSi, cf->param_status,
                   (double)cf->applied.kp, (double)cf->ctl.state.z[2]);
        }
        /* the force and torque as commanded, held for the tick */
        P.T = control.thrustSi;
        P.tau[0] = control.torqueX;
        P.tau[1] = control.torqueY;
        P.tau[2] = control.torqueZ;
        rk4(&P, &s, dt);
    }
    return 0;
}

/*
 * Host SITL of the Crazyflie adapter, driven like the firmware's stabilizer loop: 1 kHz ticks,
 * controllerOutOfTree(control, setpoint, sensors, state, tick) on every tick (the adapter runs
 * the controller at 500 Hz), a drag-free rigid-body quadrotor of the Crazyflie 2.x class in the
 * firmware's frames (world z up, body FLU), with the force and torque applied as commanded. The
 * true mass is 4 % above the controller's, the inertia is the adapter's default.
 *
 *   <prefix>_cf_sitl circle RADIUS YAW0_DEG H0 DURATION [EVENT...]
 *        the paper's circle at 20 deg/s, yaw = phase, started at rest YAW0_DEG off in yaw
 *   <prefix>_cf_sitl hover ROLL0_DEG DURATION [EVENT...]
 *        hover at (0, 0, 1) from ROLL0_DEG of roll
 *   <prefix>_cf_sitl faults DURATION
 *        hover; NaN position setpoint for 2 <= t < 2.5, a zero quaternion setpoint for
 *        4 <= t < 4.5, PARAM writes of the first gain (not mass, g) at 6 s (-1: rejected) and 6.5 s
 *        (its default x 1.25: applied), position-only setpoints from 7 s, mode.z disabled from 9 s
 *
 * EVENT (times in s; T0-T1 is the interval T0 <= t < T1):
 *   param@T:NAME=VALUE   a PARAM write at T, as the param task does it (the staged value, then
 *                        the callback); VALUE may be nan, inf, -inf
 *   nanpos@T0-T1         the estimate's position is NaN
 *   nanquat@T0-T1        the estimate's quaternion is NaN
 *   frozen@T0-T1         the estimate (position, velocity, quaternion) is frozen at its T0 value
 *   hold@T0-T1           the setpoint is in velocity mode (the adapter's HOLD)
 *   gyro@T0-T1:VALUE     the gyro's x reading is VALUE [deg/s] (nan, 3000, ...)
 *   watch:NAME           the CSV's column "watch" is the applied value of parameter NAME
 *
 * Prints CSV every 10 ms: t, x, y, z, xd, yd, zd, err, yaw_rel_deg (vehicle yaw minus reference
 * yaw, unwrapped), status, fallback, kind, h, jumps, thrust, tx, ty, tz (the adapter's command,
 * firmware frame), param_status, watch, z_z (the controller's z, its frame), faults,
 * hold_latched, relatch, gyro_faults, gyro_saturated, rejected, stale (the controller's rejected and STALE calls),
 * param_rejects, param_sets, bad_ticks (ticks so far with a non-finite command), max_torque (the
 * largest |torque| component so far [N m]); exits 0, or 2 on bad arguments.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "controller.h"
#include "hqsym_crazyflie.h"
#include "stabilizer_types.h"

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

typedef enum { E_PARAM, E_NANPOS, E_NANQUAT, E_FROZEN, E_HOLD, E_GYRO } event_kind_t;

typedef struct {
    event_kind_t kind;
    uint32_t t0, t1; /* ticks: t0 <= tick < t1 (a param write: at t0) */
    char name[40];
    float value;
} event_t;

#define MAX_EVENTS 256

static int parse_float(const char *text, float *out) {
    char *end = NULL;
    double v;
    if (strcmp(text, "nan") == 0) {
        *out = NAN;
        return 1;
    }
    if (strcmp(text, "inf") == 0 || strcmp(text, "-inf") == 0) {
        *out = text[0] == '-' ? -INFINITY : INFINITY;
        return 1;
    }
    v = strtod(text, &end);
    if (end == text || *end != '\0') {
        return 0;
    }
    *out = (float)v;
    return 1;
}

static uint32_t ticks_of(double t) { return t <= 0 ? 0u : (uint32_t)(t * 1000.0 + 0.5); }

/* "KIND@T0-T1[:VALUE]" or "param@T:NAME=VALUE" */
static int parse_event(const char *arg, event_t *e) {
    static const char *const kinds[] = {"param", "nanpos", "nanquat", "frozen", "hold", "gyro"};
    const char *at = strchr(arg, '@');
    char rest[80];
    double t0 = 0, t1 = 0;
    size_t k;
    int n = 0;
    if (at == NULL || strlen(at + 1) >= sizeof(rest)) {
        return 0;
    }
    memset(e, 0, sizeof(*e));
    for (k = 0; k < sizeof(kinds) / sizeof(kinds[0]); ++k) {
        if (strncmp(arg, kinds[k], (size_t)(at - arg)) == 0 && strlen(kinds[k]) == (size_t)(at - arg)) {
            break;
        }
    }
    if (k == sizeof(kinds) / sizeof(kinds[0])) {
        return 0;
    }
    e->kind = (event_kind_t)k;
    strcpy(rest, at + 1);
    if (e->kind == E_PARAM) {
        char *colon = strchr(rest, ':'), *eq;
        if (colon == NULL || sscanf(rest, "%lf%n", &t0, &n) != 1 || rest + n != colon) {
            return 0;
        }
        eq = strchr(colon + 1, '=');
        if (eq == NULL || (size_t)(eq - colon - 1) >= sizeof(e->name)) {
            return 0;
        }
        memcpy(e->name, colon + 1, (size_t)(eq - colon - 1));
        e->t0 = ticks_of(t0);
        return parse_float(eq + 1, &e->value);
    }
    if (sscanf(rest, "%lf-%lf%n", &t0, &t1, &n) != 2) {
        return 0;
    }
    e->t0 = ticks_of(t0);
    e->t1 = ticks_of(t1);
    if (e->kind == E_GYRO) {
        return rest[n] == ':' && parse_float(rest + n + 1, &e->value);
    }
    return rest[n] == '\0';
}

static int active(const event_t *e, uint32_t tick) { return tick >= e->t0 && tick < e->t1; }

/* the applied value of the parameter that hqsym_cf_param names (its staged twin) */
static float applied_value(hqsym_cf_t *cf, const char *name) {
    const float *staged = hqsym_cf_param(cf, name);
    if (staged == NULL) {
        return NAN;
    }
    return *(const float *)(const void *)((const char *)&cf->applied +
                                          ((const char *)staged - (const char *)&cf->staged));
}

static int usage(void) {
    fprintf(stderr, "usage: hqsym_cf_sitl circle R YAW0_DEG H0 DURATION [EVENT...] | hover "
                    "ROLL0_DEG DURATION [EVENT...] | faults DURATION\n");
    return 2;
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
    state_t state, frozen_state;
    hqsym_cf_t *cf;
    event_t events[MAX_EVENTS];
    const char *watch = NULL, *first_param;
    float first_default = 0.0f;
    double yaw_prev = 0.0, yaw_unwrapped = 0.0, max_torque = 0.0;
    uint32_t tick, n_ticks, bad_ticks = 0;
    int circle = 0, faults = 0, n_events = 0, first_event = 0, i, frozen_valid = 0;

    if (strcmp(scenario, "circle") == 0 && argc >= 6) {
        circle = 1;
        radius = atof(argv[2]);
        yaw0 = atof(argv[3]) * PI / 180.0;
        h0 = atof(argv[4]);
        duration = atof(argv[5]);
        first_event = 6;
    } else if (strcmp(scenario, "hover") == 0 && argc >= 4) {
        roll0 = atof(argv[2]) * PI / 180.0;
        duration = atof(argv[3]);
        first_event = 4;
    } else if (strcmp(scenario, "faults") == 0 && argc == 3) {
        faults = 1;
        duration = atof(argv[2]);
        first_event = 3;
    } else {
        return usage();
    }
    if (!(duration > 0.0 && duration <= 3600.0)) {
        return usage();
    }
    cf = hqsym_cf_instance();
    for (i = first_event; i < argc; ++i) {
        if (strncmp(argv[i], "watch:", 6) == 0 && hqsym_cf_param(cf, argv[i] + 6) != NULL) {
            watch = argv[i] + 6;
            continue;
        }
        if (n_events == MAX_EVENTS || !parse_event(argv[i], &events[n_events]) ||
            (events[n_events].kind == E_PARAM && hqsym_cf_param(cf, events[n_events].name) == NULL)) {
            fprintf(stderr, "hqsym_cf_sitl: bad event %s\n", argv[i]);
            return 2;
        }
        ++n_events;
    }
    first_param = hqsym_cf_param_name(0); /* the first gain: not the mass or gravity */
    for (i = 0; hqsym_cf_param_name((uint32_t)i) != NULL; ++i) {
        const char *name = hqsym_cf_param_name((uint32_t)i);
        if (strcmp(name, "mass") != 0 && strcmp(name, "g") != 0) {
            first_param = name;
            break;
        }
    }
    if (watch == NULL) {
        watch = first_param;
    }
    first_default = *hqsym_cf_param(cf, first_param);
    memset(&P, 0, sizeof(P));
    P.m = 1.04 * HQSYM_CF_MASS;
    P.J[0] = HQSYM_CF_JXX;
    P.J[1] = HQSYM_CF_JYY;
    P.J[2] = HQSYM_CF_JZZ;
    memset(&s, 0, sizeof(s));
    memset(&control, 0, sizeof(control));
    memset(&sensors, 0, sizeof(sensors));
    memset(&state, 0, sizeof(state));
    memset(&frozen_state, 0, sizeof(frozen_state));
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
    *hqsym_cf_param(cf, "h0") = (float)h0;
    controllerOutOfTreeInit();
    if (!controllerOutOfTreeTest()) {
        fprintf(stderr, "controllerOutOfTreeTest failed (param status %d)\n", cf->param_status);
        return 1;
    }
    printf("t,x,y,z,xd,yd,zd,err,yaw_rel_deg,status,fallback,kind,h,jumps,thrust,tx,ty,tz,"
           "param_status,watch,z_z,faults,hold_latched,relatch,gyro_faults,gyro_saturated,"
           "rejected,stale,"
           "param_rejects,param_sets,bad_ticks,max_torque\n");
    n_ticks = (uint32_t)(duration / dt + 0.5);
    for (tick = 0; tick <= n_ticks; ++tick) {
        const double t = tick * dt, th = rate * t;
        double pd[3], yaw_ref, yaw, d, err;
        int e;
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
                *hqsym_cf_param(cf, first_param) = -1.0f; /* a PARAM write that breaks a rule */
                hqsym_cf_params_written(cf);
            }
            if (faults && tick == 6500) {
                *hqsym_cf_param(cf, first_param) = 1.25f * first_default;
                hqsym_cf_params_written(cf);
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
        for (e = 0; e < n_events; ++e) {
            const event_t *ev = &events[e];
            if (ev->kind == E_PARAM) {
                if (tick == ev->t0) {
                    *hqsym_cf_param(cf, ev->name) = ev->value; /* the param task's write */
                    hqsym_cf_params_written(cf);               /* then its callback */
                }
                continue;
            }
            if (!active(ev, tick)) {
                if (ev->kind == E_FROZEN && tick >= ev->t1) {
                    frozen_valid = 0;
                }
                continue;
            }
            switch (ev->kind) {
            case E_NANPOS:
                state.position.x = state.position.y = state.position.z = NAN;
                break;
            case E_NANQUAT:
                state.attitudeQuaternion.w = state.attitudeQuaternion.x = NAN;
                break;
            case E_FROZEN:
                if (!frozen_valid) {
                    frozen_state = state;
                    frozen_valid = 1;
                }
                state = frozen_state;
                break;
            case E_HOLD:
                sp.mode.x = sp.mode.y = sp.mode.z = modeVelocity;
                sp.mode.quat = modeDisable;
                break;
            case E_GYRO:
                sensors.gyro.x = ev->value;
                break;
            default:
                break;
            }
        }

        controllerOutOfTree(&control, &sp, &sensors, &state, tick);
        if (control.controlMode != controlModeForceTorque) {
            fprintf(stderr, "control mode %d\n", (int)control.controlMode);
            return 1;
        }
        if (!isfinite(control.thrustSi) || !isfinite(control.torqueX) ||
            !isfinite(control.torqueY) || !isfinite(control.torqueZ)) {
            ++bad_ticks;
        } else {
            const double m = fmax(fabs(control.torqueX), fmax(fabs(control.torqueY),
                                                              fabs(control.torqueZ)));
            max_torque = fmax(max_torque, m);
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
            printf("%.3f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6e,%.3f,%d,%d,%d,%.0f,%u,%.6f,%.6e,%.6e,"
                   "%.6e,%d,%.9g,%.6e,%d,%d,%u,%u,%u,%u,%u,%u,%u,%u,%.6e\n",
                   t, s.p[0], s.p[1], s.p[2], pd[0], pd[1], pd[2], sqrt(err),
                   yaw_unwrapped * 180.0 / PI, cf->status, cf->fallback, cf->kind, cf->h,
                   (unsigned)cf->jumps, control.thrustSi, control.torqueX, control.torqueY,
                   control.torqueZ, cf->param_status, (double)applied_value(cf, watch),
                   (double)cf->ctl.state.z[2], cf->faults, cf->hold_latched,
                   (unsigned)cf->n_hold_relatch, (unsigned)cf->n_gyro_faults,
                   (unsigned)cf->n_gyro_saturated,
                   (unsigned)cf->ctl.monitor.n_rejected,
                   (unsigned)cf->ctl.monitor.n_status[HQSYM_ERR_STALE],
                   (unsigned)cf->n_param_rejected, (unsigned)cf->n_param_sets,
                   (unsigned)bad_ticks, max_torque);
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

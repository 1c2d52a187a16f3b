/*
 * Host recorder of the Crazyflie replay (`hqsym embedded`): flies the paper's circle (radius 1 m
 * about (0, 0, 1) m at 20 deg/s, yaw = phase; full-state setpoints with attitudeQuaternion,
 * attitudeRate, velocity, acceleration and jerk) with hqsym's Crazyflie adapter in the loop, as
 * the firmware's stabilizer flies it (1 kHz ticks, controllerOutOfTree on every tick; the
 * adapter computes on RATE_DO_EXECUTE(RATE_500_HZ, tick)), on a drag-free rigid body of the
 * Crazyflie class in the firmware's frames (world z up, body FLU; true mass 4 % above the
 * controller's, the adapter's inertia; the force and torque applied as commanded, held for the
 * tick, RK4 over 1 ms), started at rest at the circle's t = 0 point YAW0_DEG off in yaw. The
 * firmware's Lee controller runs open loop beside it on the same ticks (its command is not
 * flown). Licence: MIT; linked with the firmware's GPL-3.0 Lee object, the executable is covered
 * by the GPL-3.0 (it is built, never distributed).
 *
 *   cf_record TICKS [YAW0_DEG]
 *
 * Prints, for every tick, "T" and the HQSYM_CF_TICK_WORDS words of cf_ticks.h (what the
 * stabilizer handed the controllers), and on each computing tick the two commands, as the hex
 * bits of the floats:
 *   A <tick> <adapter status> <controlMode> <thrustSi> <torqueX> <torqueY> <torqueZ>
 *   F <tick> 0 <controlMode> <thrustSi> <torqueX> <torqueY> <torqueZ>   (the firmware's Lee)
 * Exit status 0, 1 when the adapter's controllerOutOfTreeTest fails, 2 on bad arguments.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* controller_lee.h needs math3d.h's struct vec; math3d.h type-puns and calls fabsf on an int
 * in a helper */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wstrict-aliasing"
#pragma GCC diagnostic ignored "-Wabsolute-value"
#include "math3d.h"
#pragma GCC diagnostic pop
#include "cf_ticks.h"
#include "controller.h"
#include "controller_lee.h"
#include "hqsym_crazyflie.h"

#define PI 3.14159265358979323846
#define G 9.81
#define RAD2DEG (180.0 / PI)
#define RADIUS 1.0
#define RATE (20.0 * PI / 180.0)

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

/* the circle's full-state setpoint at tick */
static void circle_setpoint(uint32_t tick, setpoint_t *sp) {
    const double t = tick * 0.001, th = RATE * t, c = cos(th), s = sin(th), w = RATE;
    memset(sp, 0, sizeof(*sp));
    sp->timestamp = tick;
    sp->mode.x = sp->mode.y = sp->mode.z = modeAbs;
    sp->mode.quat = modeAbs;
    set3(&sp->position, RADIUS * c, RADIUS * s, 1.0);
    set3(&sp->velocity, -RADIUS * w * s, RADIUS * w * c, 0.0);
    set3(&sp->acceleration, -RADIUS * w * w * c, -RADIUS * w * w * s, 0.0);
    set3(&sp->jerk, RADIUS * w * w * w * s, -RADIUS * w * w * w * c, 0.0);
    sp->attitudeQuaternion.z = (float)sin(th / 2);
    sp->attitudeQuaternion.w = (float)cos(th / 2);
    sp->attitude.yaw = (float)(th * RAD2DEG);
    sp->attitudeRate.yaw = (float)(w * RAD2DEG);
}

/* the estimator's state_t and the gyro from the true state (an ideal estimator); the Euler
 * angles as the Kalman estimator externalizes them (degrees, legacy pitch sign) */
static void estimate(const body_t *s, uint32_t tick, state_t *st, sensorData_t *sn) {
    const double w = s->q[0], x = s->q[1], y = s->q[2], z = s->q[3];
    double sp = -2 * (x * z - w * y);
    memset(st, 0, sizeof(*st));
    memset(sn, 0, sizeof(*sn));
    st->position.timestamp = st->velocity.timestamp = st->attitude.timestamp = tick;
    set3(&st->position, s->p[0], s->p[1], s->p[2]);
    set3(&st->velocity, s->v[0], s->v[1], s->v[2]);
    st->attitudeQuaternion.x = (float)x;
    st->attitudeQuaternion.y = (float)y;
    st->attitudeQuaternion.z = (float)z;
    st->attitudeQuaternion.w = (float)w;
    sp = sp > 1 ? 1 : sp < -1 ? -1 : sp;
    st->attitude.roll = (float)(atan2(2 * (y * z + w * x), w * w - x * x - y * y + z * z) * RAD2DEG);
    st->attitude.pitch = (float)(-asin(sp) * RAD2DEG);
    st->attitude.yaw = (float)(atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z) * RAD2DEG);
    sn->gyro.x = (float)(s->w[0] * RAD2DEG);
    sn->gyro.y = (float)(s->w[1] * RAD2DEG);
    sn->gyro.z = (float)(s->w[2] * RAD2DEG);
}

static uint32_t fbits(float x) { return hqsym_cf_tick_bits(x); }

static void print_control(char tag, uint32_t tick, uint32_t status, const control_t *c) {
    printf("%c %08x %08x %08x %08x %08x %08x %08x\n", tag, (unsigned)tick, (unsigned)status,
           (unsigned)c->controlMode, (unsigned)fbits(c->thrustSi), (unsigned)fbits(c->torqueX),
           (unsigned)fbits(c->torqueY), (unsigned)fbits(c->torqueZ));
}

int main(int argc, char **argv) {
    static controllerLee_t lee;
    control_t control, lee_control;
    setpoint_t sp;
    state_t state;
    sensorData_t sensors;
    plant_t P;
    body_t s;
    hqsym_cf_t *cf;
    double yaw0 = 0.0;
    long n_ticks;
    uint32_t tick;
    char *end = NULL;
    int k;

    if (argc < 2 || argc > 3) {
        fprintf(stderr, "usage: cf_record TICKS [YAW0_DEG]\n");
        return 2;
    }
    n_ticks = strtol(argv[1], &end, 10);
    if (*end != '\0' || n_ticks < 1 || n_ticks > 1000000) {
        fprintf(stderr, "cf_record: TICKS must be 1 to 1000000\n");
        return 2;
    }
    if (argc == 3) {
        yaw0 = strtod(argv[2], &end) * PI / 180.0;
        if (*end != '\0' || !isfinite(yaw0)) {
            fprintf(stderr, "cf_record: YAW0_DEG must be a number\n");
            return 2;
        }
    }
    cf = hqsym_cf_instance();
    controllerOutOfTreeInit();
    if (!controllerOutOfTreeTest()) {
        fprintf(stderr, "cf_record: controllerOutOfTreeTest failed (param status %d)\n",
                cf->param_status);
        return 1;
    }
    controllerLeeInit(&lee);
    memset(&P, 0, sizeof(P));
    P.m = 1.04 * HQSYM_CF_MASS;
    P.J[0] = HQSYM_CF_JXX;
    P.J[1] = HQSYM_CF_JYY;
    P.J[2] = HQSYM_CF_JZZ;
    memset(&s, 0, sizeof(s));
    s.p[0] = RADIUS;
    s.p[2] = 1.0;
    s.q[0] = cos(yaw0 / 2);
    s.q[3] = sin(yaw0 / 2);
    memset(&control, 0, sizeof(control));
    memset(&lee_control, 0, sizeof(lee_control));
    for (tick = 0; tick < (uint32_t)n_ticks; ++tick) {
        uint32_t words[HQSYM_CF_TICK_WORDS];
        circle_setpoint(tick, &sp);
        estimate(&s, tick, &state, &sensors);
        hqsym_cf_tick_encode(tick, &sp, &state, &sensors, words);
        printf("T");
        for (k = 0; k < HQSYM_CF_TICK_WORDS; ++k) {
            printf(" %08x", (unsigned)words[k]);
        }
        printf("\n");
        controllerOutOfTree(&control, &sp, &sensors, &state, tick);
        controllerLee(&lee, &lee_control, &sp, &sensors, &state, tick);
        if (RATE_DO_EXECUTE(RATE_500_HZ, tick)) {
            print_control('A', tick, cf->status, &control);
            print_control('F', tick, 0u, &lee_control);
        }
        P.T = control.thrustSi; /* the adapter's command, held for the tick */
        P.tau[0] = control.torqueX;
        P.tau[1] = control.torqueY;
        P.tau[2] = control.torqueZ;
        rk4(&P, &s, 0.001);
    }
    return 0;
}

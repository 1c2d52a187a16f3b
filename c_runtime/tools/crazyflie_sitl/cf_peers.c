/*
 * Host SITL of the peers study: hqsym's out-of-tree controller or one of the firmware's own
 * controllers (Lee, Mellinger, Brescianini, PID, compiled from CRAZYFLIE_FIRMWARE_DIR), flown
 * as the firmware's stabilizer flies them, on hqsym's quadrotor with real actuators
 * (c_runtime/tools/sim/hqsym_vehicle.c). Licence: MIT
 * (c_runtime/integrations/crazyflie/NOTICE.md); linked with the firmware's
 * GPL-3.0 objects, the executable is covered by the GPL-3.0 (it is built, never distributed).
 *
 * Every 1 kHz tick, as stabilizer.c does:
 *   1. the commander's setpoint: the reference encoded into a full-state packet and decoded as
 *      the firmware decodes it (cf_fullstate.c);
 *   2. the estimator's state_t and sensorData_t from the true state (world z up, body FLU):
 *      position, velocity, attitudeQuaternion {x, y, z, w}, the Kalman estimator's Euler angles
 *      in degrees with its legacy pitch sign (state.attitude.pitch = -pitch), state.acc (world,
 *      in G, z without gravity), the accelerometer (body, in G: the thrust alone, the body is
 *      drag-free) and the gyro in deg/s, clipped to the vehicle's gyro range;
 *   3. controller(&control, &setpoint, &sensors, &state, tick) (the controllers run their own
 *      RATE_DO_EXECUTE schedules; control_t is held between their updates);
 *   4. the firmware's powerDistribution(&control, &uncapped) (controlModeLegacy from PID and
 *      Mellinger, controlModeForceTorque from the others), then hqsym_vehicle_motors_from_commands
 *      (the battery compensation of motors.c, the cap, the motor thrust model); the firmware's own
 *      powerDistributionCap runs beside it on the same compensated commands and every tick where
 *      it would give another thrust is counted (cap_mismatch, 0 in every run so far);
 *   5. hqsym_vehicle_step: the rigid body and the motors' first-order lag, by RK4 over 1 ms.
 *
 *   cf_peers fly CONTROLLER SCENARIO VEHICLE [--yaw-offset DEG] [--duration S] [--csv FILE]
 *                [--param NAME=VALUE]...
 *       CONTROLLER: hqsym | lee | mellinger | brescianini | pid
 *       SCENARIO (world z up, hover point (0, 0, 1) m):
 *         recover-120, recover-170  hover setpoint; start there at rest, rolled 120 / 170 deg
 *                                   about body x, yaw 0 (10 s)
 *         step                      hover setpoint; start at rest, level, at (-0.5, 0, 1) (10 s)
 *         circle-yaw-flip           circle of radius 1 m about (0, 0, 1) at 20 deg/s, yaw = phase;
 *                                   start at rest at its t = 0 point, --yaw-offset deg off in
 *                                   yaw (20 s)
 *       VEHICLE: a text file, one hqsym_vehicle_t field a line, "name value..." (every field of
 *         hqsym.vehicle.Vehicle.c_fields(), each once) and "gyro_range DEG_PER_S"
 *       --param NAME=VALUE (hqsym only): a PARAM write of group hqsym before init (mass kp kv L
 *         kV0 kz kq kb1 k K delta zMax b1Max bMax thrustMax rateMax holdTime staleTime fbThrust
 *         Jxx Jyy Jzz kwx kwy kwz h0)
 *     Prints one line "summary key=value ..." (final_err, max_err, t_within_5cm (nan: never),
 *     alt_lost, max_rate_dps, nan_ticks, final_yaw_err_deg, capped_ticks, gyro_clipped_ticks,
 *     tumble_s (when the firmware supervisor's tumble check would have fired; nan: never; it is
 *     not acted on), cap_mismatch); --csv writes every 10 ms t,x,y,z,err,tilt_deg,yaw_err_deg,
 *     rate_dps,thrust.
 *   cf_peers encode PX PY PZ VX VY VZ AX AY AZ QX QY QZ QW WX WY WZ
 *     The packet's fields, its payload bytes and the setpoint the firmware decodes from it.
 *   cf_peers mix VEHICLE < lines "T TAU_X TAU_Y TAU_Z"
 *     For each line, the firmware's powerDistribution (controlModeForceTorque) and hqsym's
 *     hqsym_vehicle_mix: "fw1 fw2 fw3 fw4 hq1 hq2 hq3 hq4" (int32 motor commands).
 * Exit status 0, or 2 with a one-line message on stderr for a bad argument.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* the firmware's interface headers; math3d.h type-puns and calls fabsf on an int in a helper */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wstrict-aliasing"
#pragma GCC diagnostic ignored "-Wabsolute-value"
#include "math3d.h"
#pragma GCC diagnostic pop
#include "controller.h"
#include "controller_brescianini.h"
#include "controller_lee.h"
#include "controller_mellinger.h"
#include "controller_pid.h"
#include "power_distribution.h"

#include "cf_fullstate.h"
#include "hqsym_crazyflie.h"
#include "hqsym_vehicle.h"

/* defined in controller_lee.c, declared by its header only for the firmware build (CRAZYFLIE_FW) */
bool controllerLeeTest(controllerLee_t *self);

#define PI 3.14159265358979323846
#define DT 0.001 /* the stabilizer's 1 kHz */
#define RAD2DEG (180.0 / PI)
#define CIRCLE_RATE (20.0 * PI / 180.0)
#define WITHIN 0.05 /* m */

/* ---------------------------------------------------------------- usage errors -------- */

static int fail(const char *what, const char *detail) {
    fprintf(stderr, "cf_peers: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    return 2;
}

static int number(const char *text, double *out) {
    char *end;
    double v;
    if (text == NULL || *text == '\0') {
        return 0;
    }
    v = strtod(text, &end);
    if (*end != '\0' || !isfinite(v)) {
        return 0;
    }
    *out = v;
    return 1;
}

/* ---------------------------------------------------------------- the vehicle file ---- */

typedef enum { F_DOUBLE, F_FLOAT, F_INT32 } field_kind_t;

typedef struct {
    const char *name;
    field_kind_t kind;
    int count;
    size_t offset;
} field_t;

#define FIELD(name, kind, count) {#name, kind, count, offsetof(hqsym_vehicle_t, name)}
static const field_t FIELDS[] = {
    FIELD(mass, F_DOUBLE, 1),        FIELD(J, F_DOUBLE, 3),
    FIELD(gravity, F_DOUBLE, 1),     FIELD(arm_part, F_FLOAT, 1),
    FIELD(thrust_to_torque_f, F_FLOAT, 1), FIELD(roll_sign, F_FLOAT, 4),
    FIELD(pitch_sign, F_FLOAT, 4),   FIELD(yaw_sign, F_FLOAT, 4),
    FIELD(arm, F_DOUBLE, 1),         FIELD(thrust_to_torque, F_DOUBLE, 1),
    FIELD(thrust_model, F_INT32, 1), FIELD(thrust_max, F_FLOAT, 1),
    FIELD(thrust_min, F_FLOAT, 1),   FIELD(poly, F_FLOAT, 4),
    FIELD(battery_voltage, F_FLOAT, 1), FIELD(motor_tau, F_DOUBLE, 1),
    FIELD(motor_scale, F_DOUBLE, 4),
};
#define N_FIELDS ((int)(sizeof(FIELDS) / sizeof(FIELDS[0])))

/* Reads VEHICLE into *veh and *gyro_range [deg/s]; 0 and a message in err on failure. */
static int read_vehicle(const char *path, hqsym_vehicle_t *veh, double *gyro_range, char *err,
                        size_t err_len) {
    FILE *f = fopen(path, "r");
    char line[512];
    int seen[N_FIELDS + 1];
    int lineno = 0, i;
    memset(seen, 0, sizeof(seen));
    memset(veh, 0, sizeof(*veh));
    if (f == NULL) {
        snprintf(err, err_len, "%s: cannot open it", path);
        return 0;
    }
    while (fgets(line, sizeof(line), f) != NULL) {
        char *tok = strtok(line, " \t\r\n");
        int idx = -1, n = 0;
        ++lineno;
        if (tok == NULL || tok[0] == '#') {
            continue;
        }
        for (i = 0; i < N_FIELDS; ++i) {
            if (strcmp(tok, FIELDS[i].name) == 0) {
                idx = i;
            }
        }
        if (idx < 0 && strcmp(tok, "gyro_range") == 0) {
            idx = N_FIELDS;
        }
        if (idx < 0 || seen[idx]) {
            snprintf(err, err_len, "%s line %d: %s field %s", path, lineno,
                     idx < 0 ? "unknown" : "duplicate", tok);
            fclose(f);
            return 0;
        }
        seen[idx] = 1;
        while ((tok = strtok(NULL, " \t\r\n")) != NULL) {
            double v;
            const int want = idx == N_FIELDS ? 1 : FIELDS[idx].count;
            if (n >= want || !number(tok, &v)) {
                n = -1;
                break;
            }
            if (idx == N_FIELDS) {
                *gyro_range = v;
            } else {
                char *base = (char *)veh + FIELDS[idx].offset;
                if (FIELDS[idx].kind == F_DOUBLE) {
                    ((double *)base)[n] = v;
                } else if (FIELDS[idx].kind == F_FLOAT) {
                    ((float *)base)[n] = (float)v;
                } else {
                    ((int32_t *)base)[n] = (int32_t)v;
                }
            }
            ++n;
        }
        if (n != (idx == N_FIELDS ? 1 : FIELDS[idx].count)) {
            snprintf(err, err_len, "%s line %d: field %s needs %d finite numbers", path, lineno,
                     idx == N_FIELDS ? "gyro_range" : FIELDS[idx].name,
                     idx == N_FIELDS ? 1 : FIELDS[idx].count);
            fclose(f);
            return 0;
        }
    }
    fclose(f);
    for (i = 0; i <= N_FIELDS; ++i) {
        if (!seen[i]) {
            snprintf(err, err_len, "%s: field %s missing", path,
                     i == N_FIELDS ? "gyro_range" : FIELDS[i].name);
            return 0;
        }
    }
    if (!(veh->mass > 0) || !(veh->J[0] > 0) || !(veh->J[1] > 0) || !(veh->J[2] > 0) ||
        !(veh->thrust_max > 0) || veh->motor_tau < 0 || !(*gyro_range > 0)) {
        snprintf(err, err_len, "%s: mass, J, thrust_max and gyro_range must be > 0, motor_tau >= 0",
                 path);
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------- the controllers ----- */

typedef enum { C_HQSYM, C_LEE, C_MELLINGER, C_BRESCIANINI, C_PID, C_COUNT } ctl_kind_t;
static const char *const CTL_NAMES[C_COUNT] = {"hqsym", "lee", "mellinger", "brescianini", "pid"};

/* the firmware's Lee and Mellinger take a self pointer; its controller.c flies one static
 * instance of each (controllerLeeFirmware*, controllerMellingerFirmware*, CRAZYFLIE_FW only) */
static controllerLee_t g_lee;
static controllerMellinger_t g_mellinger;

/* controllerInit(type) then controllerTest(), as stabilizerInit and stabilizerTest call them */
static bool ctl_init(ctl_kind_t kind) {
    switch (kind) {
    case C_HQSYM:
        controllerOutOfTreeInit();
        return controllerOutOfTreeTest();
    case C_LEE:
        controllerLeeInit(&g_lee);
        return controllerLeeTest(&g_lee);
    case C_MELLINGER:
        controllerMellingerInit(&g_mellinger);
        return controllerMellingerTest(&g_mellinger);
    case C_BRESCIANINI:
        controllerBrescianiniInit();
        return controllerBrescianiniTest();
    case C_PID:
        controllerPidInit();
        return controllerPidTest();
    default:
        return false;
    }
}

static void ctl_update(ctl_kind_t kind, control_t *control, const setpoint_t *sp,
                       const sensorData_t *sensors, const state_t *state, stabilizerStep_t tick) {
    switch (kind) {
    case C_HQSYM:
        controllerOutOfTree(control, sp, sensors, state, tick);
        break;
    case C_LEE:
        controllerLee(&g_lee, control, sp, sensors, state, tick);
        break;
    case C_MELLINGER:
        controllerMellinger(&g_mellinger, control, sp, sensors, state, tick);
        break;
    case C_BRESCIANINI:
        controllerBrescianini(control, sp, sensors, state, tick);
        break;
    case C_PID:
        controllerPid(control, sp, sensors, state, tick);
        break;
    default:
        break;
    }
}

/* hqsym's PARAM group (controller_hqsym.c), written before init: the staged values */
static int set_param(hqsym_cf_t *cf, const char *name, double value) {
    float *ptr = hqsym_cf_param(cf, name);
    if (ptr == NULL) {
        return 0;
    }
    *ptr = (float)value;
    return 1;
}

/* ---------------------------------------------------------------- scenarios ----------- */

typedef enum { S_RECOVER_120, S_RECOVER_170, S_STEP, S_CIRCLE, S_COUNT } scenario_t;
static const char *const SCENARIO_NAMES[S_COUNT] = {"recover-120", "recover-170", "step",
                                                    "circle-yaw-flip"};
static const double SCENARIO_DURATION[S_COUNT] = {10.0, 10.0, 10.0, 20.0};

typedef struct {
    double p[3], v[3], a[3], q[4] /* {x, y, z, w} */, w[3] /* body [rad/s] */, yaw;
} reference_t;

static void reference(scenario_t sc, double t, reference_t *r) {
    memset(r, 0, sizeof(*r));
    r->p[2] = 1.0;
    r->q[3] = 1.0;
    if (sc == S_CIRCLE) {
        const double th = CIRCLE_RATE * t, w = CIRCLE_RATE, c = cos(th), s = sin(th);
        r->p[0] = c;
        r->p[1] = s;
        r->v[0] = -w * s;
        r->v[1] = w * c;
        r->a[0] = -w * w * c;
        r->a[1] = -w * w * s;
        r->q[2] = sin(th / 2);
        r->q[3] = cos(th / 2);
        r->w[2] = w;
        r->yaw = th;
    }
}

static void initial_state(scenario_t sc, double yaw_offset, const hqsym_vehicle_t *veh,
                          hqsym_body_t *s) {
    const double roll = sc == S_RECOVER_120 ? 120.0 * PI / 180.0
                        : sc == S_RECOVER_170 ? 170.0 * PI / 180.0
                                              : 0.0;
    const double yaw = yaw_offset * PI / 180.0;
    int i;
    memset(s, 0, sizeof(*s));
    s->p[0] = sc == S_STEP ? -0.5 : sc == S_CIRCLE ? 1.0 : 0.0;
    s->p[2] = 1.0;
    /* q = yaw(yaw) * roll(roll), scalar first */
    s->q[0] = cos(yaw / 2) * cos(roll / 2);
    s->q[1] = cos(yaw / 2) * sin(roll / 2);
    s->q[2] = sin(yaw / 2) * sin(roll / 2);
    s->q[3] = sin(yaw / 2) * cos(roll / 2);
    for (i = 0; i < 4; ++i) { /* the motors at the true hover thrust, as if it had been hovering */
        s->f[i] = veh->mass * veh->gravity / 4.0;
    }
}

/* ---------------------------------------------------------------- the estimator ------- */

static void rotation(const double q[4], double R[3][3]) {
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

static double clip(double x, double lim, int *clipped) {
    if (x > lim || x < -lim) {
        *clipped = 1;
        return x > 0 ? lim : -lim;
    }
    return x;
}

/* state_t and sensorData_t as the Kalman estimator and the IMU report them, from the true state
 * (an ideal estimator: no noise, no delay, no filtering) */
static int estimate(const hqsym_vehicle_t *veh, double gyro_range, const hqsym_body_t *s,
                    uint32_t tick, state_t *st, sensorData_t *sn) {
    const double w = s->q[0], x = s->q[1], y = s->q[2], z = s->q[3];
    double R[3][3], T, tau[3], acc_b[3], sp;
    int i, clipped = 0;
    memset(st, 0, sizeof(*st));
    memset(sn, 0, sizeof(*sn));
    st->position.timestamp = st->velocity.timestamp = st->acc.timestamp = tick;
    st->position.x = (float)s->p[0];
    st->position.y = (float)s->p[1];
    st->position.z = (float)s->p[2];
    st->velocity.x = (float)s->v[0];
    st->velocity.y = (float)s->v[1];
    st->velocity.z = (float)s->v[2];
    st->attitudeQuaternion.x = (float)x;
    st->attitudeQuaternion.y = (float)y;
    st->attitudeQuaternion.z = (float)z;
    st->attitudeQuaternion.w = (float)w;
    /* kalmanCoreExternalizeState: Euler angles, "adjusted for the legacy CF2 body coordinate
     * system" (pitch inverted) */
    sp = -2 * (x * z - w * y);
    sp = sp > 1 ? 1 : sp < -1 ? -1 : sp;
    st->attitude.timestamp = tick;
    st->attitude.roll = (float)(atan2(2 * (y * z + w * x), w * w - x * x - y * y + z * z) * RAD2DEG);
    st->attitude.pitch = (float)(-asin(sp) * RAD2DEG);
    st->attitude.yaw = (float)(atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z) * RAD2DEG);
    /* accelerometer [G], body: the specific force of a drag-free body is the thrust alone */
    hqsym_vehicle_wrench(veh, s->f, &T, tau);
    acc_b[0] = acc_b[1] = 0.0;
    acc_b[2] = T / (veh->mass * veh->gravity);
    sn->acc.x = (float)acc_b[0];
    sn->acc.y = (float)acc_b[1];
    sn->acc.z = (float)acc_b[2];
    /* state.acc: the accelerometer in the world frame, in G, z without gravity (Kalman) */
    rotation(s->q, R);
    st->acc.x = (float)(R[0][0] * acc_b[0] + R[0][1] * acc_b[1] + R[0][2] * acc_b[2]);
    st->acc.y = (float)(R[1][0] * acc_b[0] + R[1][1] * acc_b[1] + R[1][2] * acc_b[2]);
    st->acc.z = (float)(R[2][0] * acc_b[0] + R[2][1] * acc_b[1] + R[2][2] * acc_b[2] - 1.0);
    for (i = 0; i < 3; ++i) {
        sn->gyro.axis[i] = (float)clip(s->w[i] * RAD2DEG, gyro_range, &clipped);
    }
    return clipped;
}

/* the firmware supervisor's tumble check (supervisor.c, isTumbledCheck) at its 25 Hz, on the
 * accelerometer: tilted (acc.z < 0.5 G) for over 1 s, or upside down (acc.z < -0.2 G) for over
 * 0.1 s, the clock restarted while free falling (|acc| < 0.1 G on every axis) */
typedef struct {
    uint32_t start;
    int active;
} tumble_t;

static int tumbled(tumble_t *tb, const sensorData_t *sn, uint32_t tick) {
    const float *a = sn->acc.axis;
    if (!RATE_DO_EXECUTE(RATE_SUPERVISOR, tick)) {
        return 0;
    }
    if (fabsf(a[0]) < 0.1f && fabsf(a[1]) < 0.1f && fabsf(a[2]) < 0.1f) {
        tb->active = 0;
    }
    if (a[2] < 0.5f) {
        if (!tb->active) {
            tb->active = 1;
            tb->start = tick;
        }
        return (a[2] < -0.2f && tick - tb->start > 100u) || tick - tb->start > 1000u;
    }
    tb->active = 0;
    return 0;
}

/* ---------------------------------------------------------------- fly ----------------- */

static int finite_control(const control_t *c) {
    if (c->controlMode == controlModeLegacy) {
        return isfinite(c->thrust);
    }
    if (c->controlMode == controlModeForceTorque) {
        return isfinite(c->thrustSi) && isfinite(c->torqueX) && isfinite(c->torqueY) &&
               isfinite(c->torqueZ);
    }
    return isfinite(c->normalizedForces[0]) && isfinite(c->normalizedForces[1]) &&
           isfinite(c->normalizedForces[2]) && isfinite(c->normalizedForces[3]);
}

static int finite_body(const hqsym_body_t *s) {
    const double *d = (const double *)s;
    size_t i;
    for (i = 0; i < sizeof(*s) / sizeof(double); ++i) {
        if (!isfinite(d[i])) {
            return 0;
        }
    }
    return 1;
}

static double wrap_deg(double a) {
    return atan2(sin(a), cos(a)) * RAD2DEG;
}

static int fly(int argc, char **argv) {
    ctl_kind_t kind = C_COUNT;
    scenario_t sc = S_COUNT;
    hqsym_vehicle_t veh;
    hqsym_body_t s;
    double gyro_range = 0.0, yaw_offset = 0.0, duration = -1.0;
    const char *csv_path = NULL;
    FILE *csv = NULL;
    char err[600];
    static control_t control; /* the stabilizer's: held between the controllers' updates */
    setpoint_t sp;
    sensorData_t sensors;
    state_t state;
    tumble_t tb = {0, 0};
    hqsym_cf_t *cf = hqsym_cf_instance();
    double max_err = 0.0, final_err = NAN, alt_lost = 0.0, max_rate = 0.0, final_yaw = NAN;
    double tumble_s = NAN;
    long last_bad = -1, nan_ticks = 0, capped_ticks = 0, clipped_ticks = 0, cap_mismatch = 0;
    uint32_t tick, n_ticks;
    int i;

    if (argc < 5) {
        return fail("usage", "cf_peers fly CONTROLLER SCENARIO VEHICLE [options]");
    }
    for (i = 0; i < C_COUNT; ++i) {
        if (strcmp(argv[2], CTL_NAMES[i]) == 0) {
            kind = (ctl_kind_t)i;
        }
    }
    for (i = 0; i < S_COUNT; ++i) {
        if (strcmp(argv[3], SCENARIO_NAMES[i]) == 0) {
            sc = (scenario_t)i;
        }
    }
    if (kind == C_COUNT) {
        return fail("unknown controller (hqsym, lee, mellinger, brescianini, pid)", argv[2]);
    }
    if (sc == S_COUNT) {
        return fail("unknown scenario (recover-120, recover-170, step, circle-yaw-flip)", argv[3]);
    }
    if (!read_vehicle(argv[4], &veh, &gyro_range, err, sizeof(err))) {
        return fail("vehicle", err);
    }
    for (i = 5; i < argc; ++i) {
        const char *opt = argv[i], *val = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(opt, "--yaw-offset") == 0 && number(val, &yaw_offset)) {
            ++i;
        } else if (strcmp(opt, "--duration") == 0 && number(val, &duration) && duration > 0 &&
                   duration <= 600) {
            ++i;
        } else if (strcmp(opt, "--csv") == 0 && val != NULL) {
            csv_path = val;
            ++i;
        } else if (strcmp(opt, "--param") == 0 && val != NULL && kind == C_HQSYM) {
            char name[64];
            const char *eq = strchr(val, '=');
            double v;
            if (eq == NULL || eq - val >= (long)sizeof(name) || !number(eq + 1, &v)) {
                return fail("--param needs NAME=VALUE", val);
            }
            memcpy(name, val, (size_t)(eq - val));
            name[eq - val] = '\0';
            if (!set_param(cf, name, v)) {
                return fail("--param: no such parameter in group hqsym", name);
            }
            ++i;
        } else {
            return fail("bad option or value (--param is for hqsym only)", opt);
        }
    }
    if (duration < 0) {
        duration = SCENARIO_DURATION[sc];
    }
    if (!ctl_init(kind)) {
        snprintf(err, sizeof(err), "%s (hqsym param status %d)", CTL_NAMES[kind],
                 kind == C_HQSYM ? cf->param_status : 0);
        return fail("controllerTest failed", err);
    }
    powerDistributionInit();
    if (!powerDistributionTest()) {
        return fail("powerDistributionTest failed", NULL);
    }
    if (csv_path != NULL) {
        csv = fopen(csv_path, "w");
        if (csv == NULL) {
            return fail("--csv: cannot write", csv_path);
        }
        fprintf(csv, "t,x,y,z,err,tilt_deg,yaw_err_deg,rate_dps,thrust\n");
    }
    initial_state(sc, yaw_offset, &veh, &s);
    memset(&control, 0, sizeof(control));
    n_ticks = (uint32_t)(duration / DT + 0.5);
    for (tick = 0; tick <= n_ticks; ++tick) {
        const double t = tick * DT;
        reference_t ref;
        hqsym_cf_fullstate_t pk;
        uint8_t payload[HQSYM_CF_FULLSTATE_BYTES];
        motors_thrust_uncapped_t uncapped, compensated;
        motors_thrust_pwm_t pwm;
        double f_set[4], e2 = 0.0, err_now, rate, T, tau[3], yaw_err;
        const double zero[3] = {0.0, 0.0, 0.0};
        int bad = 0;

        /* 1. the commander */
        reference(sc, t, &ref);
        (void)hqsym_cf_fullstate_encode(ref.p, ref.v, ref.a, ref.q, ref.w, &pk);
        hqsym_cf_fullstate_pack(&pk, payload);
        hqsym_cf_fullstate_decode(payload, &sp);
        sp.timestamp = tick;
        /* 2. the estimator */
        clipped_ticks += estimate(&veh, gyro_range, &s, tick, &state, &sensors);
        if (isnan(tumble_s) && tumbled(&tb, &sensors, tick)) {
            tumble_s = t;
        }
        /* 3. the controller */
        ctl_update(kind, &control, &sp, &sensors, &state, tick);
        bad = !finite_control(&control) || !finite_body(&s);
        /* 4. the motor chain */
        memset(&uncapped, 0, sizeof(uncapped));
        powerDistribution(&control, &uncapped);
        capped_ticks += hqsym_vehicle_motors_from_commands(&veh, uncapped.list, f_set);
        for (i = 0; i < 4; ++i) { /* the firmware's own cap, on the same compensated commands */
            const float c = hqsym_vehicle_compensate(&veh, (float)uncapped.list[i]);
            compensated.list[i] = c >= 2147483520.0f ? INT32_MAX : (int32_t)c;
        }
        (void)powerDistributionCap(&compensated, &pwm);
        for (i = 0; i < 4; ++i) {
            if (hqsym_vehicle_thrust(&veh, pwm.list[i]) != f_set[i]) {
                ++cap_mismatch;
                break;
            }
        }
        /* metrics, on the true state against the exact reference */
        for (i = 0; i < 3; ++i) {
            e2 += (s.p[i] - ref.p[i]) * (s.p[i] - ref.p[i]);
        }
        err_now = sqrt(e2);
        rate = sqrt(s.w[0] * s.w[0] + s.w[1] * s.w[1] + s.w[2] * s.w[2]) * RAD2DEG;
        yaw_err = wrap_deg(atan2(2 * (s.q[0] * s.q[3] + s.q[1] * s.q[2]),
                                 1 - 2 * (s.q[2] * s.q[2] + s.q[3] * s.q[3])) -
                           ref.yaw);
        if (bad || !isfinite(err_now)) {
            ++nan_ticks;
            last_bad = (long)tick;
        } else {
            max_err = err_now > max_err ? err_now : max_err;
            max_rate = rate > max_rate ? rate : max_rate;
            alt_lost = ref.p[2] - s.p[2] > alt_lost ? ref.p[2] - s.p[2] : alt_lost;
            if (err_now >= WITHIN) {
                last_bad = (long)tick;
            }
        }
        final_err = err_now;
        final_yaw = yaw_err;
        if (csv != NULL && tick % 10 == 0) {
            const double tilt =
                acos(fmin(1.0, fmax(-1.0, 1 - 2 * (s.q[1] * s.q[1] + s.q[2] * s.q[2])))) * RAD2DEG;
            hqsym_vehicle_wrench(&veh, s.f, &T, tau);
            fprintf(csv, "%.3f,%.6f,%.6f,%.6f,%.6e,%.3f,%.3f,%.2f,%.6f\n", t, s.p[0], s.p[1],
                    s.p[2], err_now, tilt, yaw_err, rate, T);
        }
        /* 5. the body and its motors over the tick */
        hqsym_vehicle_step(&veh, &s, f_set, zero, DT);
    }
    if (csv != NULL) {
        fclose(csv);
    }
    printf("summary controller=%s scenario=%s yaw_offset=%g motor_tau=%g duration=%g "
           "final_err=%.9g max_err=%.9g t_within_5cm=%.3f alt_lost=%.9g max_rate_dps=%.6g "
           "nan_ticks=%ld final_yaw_err_deg=%.6g capped_ticks=%ld gyro_clipped_ticks=%ld "
           "tumble_s=%.3f cap_mismatch=%ld\n",
           CTL_NAMES[kind], SCENARIO_NAMES[sc], yaw_offset, veh.motor_tau, duration, final_err,
           max_err, last_bad == (long)n_ticks ? NAN : (last_bad + 1) * DT, alt_lost, max_rate,
           nan_ticks, final_yaw, capped_ticks, clipped_ticks, tumble_s, cap_mismatch);
    return 0;
}

/* ---------------------------------------------------------------- encode, mix --------- */

static int encode(int argc, char **argv) {
    double v[16];
    hqsym_cf_fullstate_t pk;
    uint8_t payload[HQSYM_CF_FULLSTATE_BYTES];
    setpoint_t sp;
    int i, bad;
    if (argc != 18) {
        return fail("usage", "cf_peers encode PX PY PZ VX VY VZ AX AY AZ QX QY QZ QW WX WY WZ");
    }
    for (i = 0; i < 16; ++i) {
        if (!number(argv[i + 2], &v[i])) {
            return fail("not a finite number", argv[i + 2]);
        }
    }
    bad = hqsym_cf_fullstate_encode(v, v + 3, v + 6, v + 9, v + 13, &pk);
    hqsym_cf_fullstate_pack(&pk, payload);
    hqsym_cf_fullstate_decode(payload, &sp);
    printf("fields %d %d %d %d %d %d %d %d %d %lu %d %d %d\n", pk.x, pk.y, pk.z, pk.vx, pk.vy,
           pk.vz, pk.ax, pk.ay, pk.az, (unsigned long)pk.quat, pk.rate_roll, pk.rate_pitch,
           pk.rate_yaw);
    printf("saturated %d\n", bad);
    printf("payload");
    for (i = 0; i < HQSYM_CF_FULLSTATE_BYTES; ++i) {
        printf(" %02x", payload[i]);
    }
    printf("\n");
    printf("position %.9g %.9g %.9g\n", sp.position.x, sp.position.y, sp.position.z);
    printf("velocity %.9g %.9g %.9g\n", sp.velocity.x, sp.velocity.y, sp.velocity.z);
    printf("acceleration %.9g %.9g %.9g\n", sp.acceleration.x, sp.acceleration.y,
           sp.acceleration.z);
    printf("jerk %.9g %.9g %.9g\n", sp.jerk.x, sp.jerk.y, sp.jerk.z);
    printf("quaternion %.9g %.9g %.9g %.9g\n", sp.attitudeQuaternion.x, sp.attitudeQuaternion.y,
           sp.attitudeQuaternion.z, sp.attitudeQuaternion.w);
    printf("rate %.9g %.9g %.9g\n", sp.attitudeRate.roll, sp.attitudeRate.pitch,
           sp.attitudeRate.yaw);
    printf("mode %d %d %d %d %d %d %d\n", sp.mode.x, sp.mode.y, sp.mode.z, sp.mode.roll,
           sp.mode.pitch, sp.mode.yaw, sp.mode.quat);
    return 0;
}

static int mix(int argc, char **argv) {
    hqsym_vehicle_t veh;
    double gyro_range = 0.0;
    char err[600], line[512];
    long lineno = 0;
    if (argc != 3) {
        return fail("usage", "cf_peers mix VEHICLE < lines T TAU_X TAU_Y TAU_Z");
    }
    if (!read_vehicle(argv[2], &veh, &gyro_range, err, sizeof(err))) {
        return fail("vehicle", err);
    }
    while (fgets(line, sizeof(line), stdin) != NULL) {
        float in[4];
        control_t control;
        motors_thrust_uncapped_t fw;
        int32_t hq[4];
        ++lineno;
        if (sscanf(line, "%f %f %f %f", &in[0], &in[1], &in[2], &in[3]) != 4) {
            snprintf(err, sizeof(err), "stdin line %ld: needs T TAU_X TAU_Y TAU_Z", lineno);
            return fail("mix", err);
        }
        memset(&control, 0, sizeof(control));
        control.controlMode = controlModeForceTorque;
        control.thrustSi = in[0];
        control.torqueX = in[1];
        control.torqueY = in[2];
        control.torqueZ = in[3];
        powerDistribution(&control, &fw);
        hqsym_vehicle_mix(&veh, in[0], in + 1, hq);
        printf("%ld %ld %ld %ld %ld %ld %ld %ld\n", (long)fw.list[0], (long)fw.list[1],
               (long)fw.list[2], (long)fw.list[3], (long)hq[0], (long)hq[1], (long)hq[2],
               (long)hq[3]);
    }
    return 0;
}

int main(int argc, char **argv) {
    const char *cmd = argc > 1 ? argv[1] : "";
    if (strcmp(cmd, "fly") == 0) {
        return fly(argc, argv);
    }
    if (strcmp(cmd, "encode") == 0) {
        return encode(argc, argv);
    }
    if (strcmp(cmd, "mix") == 0) {
        return mix(argc, argv);
    }
    return fail("usage", "cf_peers fly | encode | mix (see the comment of cf_peers.c)");
}

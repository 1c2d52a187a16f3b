/*
 * Host SITL of the peers study: hqsym's out-of-tree controller or one of the firmware's own
 * controllers (Lee, Mellinger, Brescianini, PID, compiled from CRAZYFLIE_FIRMWARE_DIR), flown
 * as the firmware's stabilizer flies them, on its sensors, its Kalman filter and its supervisor
 * (compiled from the firmware too), on hqsym's quadrotor with real actuators
 * (c_runtime/tools/sim/hqsym_vehicle.c). Licence: MIT
 * (c_runtime/integrations/crazyflie/NOTICE.md); linked with the firmware's
 * GPL-3.0 objects, the executable is covered by the GPL-3.0 (it is built, never distributed).
 *
 * Every 1 kHz tick, as stabilizer.c does:
 *   1. the commander's setpoint: the reference encoded into a full-state packet and decoded as
 *      the firmware decodes it (cf_fullstate.c);
 *   2. the sensors (cf_imu.c: the BMI088 as its driver delivers it: gyro = true rate + bias +
 *      noise, clipped to the vehicle's gyro_range, minus the calibrated bias; accelerometer =
 *      the specific force in the body, thrust and disturbance push, in G, clipped to 24 G; the
 *      firmware's lpf2p at 80 / 30 Hz behind --imu bmi088) and the estimator's state_t: the
 *      true state (--estimator true: position, velocity, attitudeQuaternion {x, y, z, w}, the
 *      Kalman estimator's Euler angles in degrees with its legacy pitch sign, state.acc in the
 *      world in G without gravity), or the firmware's extended Kalman filter (--estimator
 *      kalman, cf_kalman.c: the state its last round externalised), through the estimate delay;
 *   3. the firmware's supervisor (supervisor.c and its state machine, compiled from the
 *      firmware with the host stubs of cf_fw_host.c): supervisorUpdate on the sensors and the
 *      setpoint; whether it would cut the motors is recorded, not acted on;
 *   4. controller(&control, &setpoint, &sensors, &state, tick) (the controllers run their own
 *      RATE_DO_EXECUTE schedules; control_t is held between their updates);
 *   5. the firmware's powerDistribution(&control, &uncapped) (controlModeLegacy from PID and
 *      Mellinger, controlModeForceTorque from the others), then hqsym_vehicle_motors_from_commands
 *      (the battery compensation of motors.c, the cap, the motor thrust model); the firmware's own
 *      powerDistributionCap runs beside it on the same compensated commands and every tick where
 *      it would give another thrust is counted (cap_mismatch, 0 in every run so far); its PWM is
 *      what the supervisor's motorsGetRatio reads at the next tick;
 *   6. --estimator kalman: the Kalman task's round on this tick's IMU and, every 10 ms, a
 *      motion-capture position (true position + Gaussian noise of --mocap-noise per axis);
 *   7. hqsym_vehicle_step: the rigid body and the motors' first-order lag, by RK4 over 1 ms,
 *      with the disturbance acceleration (wind + gust at the tick's start, held over it).
 *
 *   cf_peers fly CONTROLLER SCENARIO VEHICLE [--yaw-offset DEG] [--duration S] [--csv FILE]
 *                [--param NAME=VALUE]... [--estimator true|kalman] [--kalman-start true|level]
 *                [--imu raw|bmi088] [--estimate-delay S] [--gyro-noise RAD_PER_S]
 *                [--gyro-bias BX,BY,BZ] [--mocap-noise M] [--wind AX,AY,AZ]
 *                [--gust AX,AY,AZ,T0,DURATION] [--seed N]
 *       CONTROLLER: hqsym | lee | mellinger | brescianini | pid
 *       SCENARIO (world z up, hover point (0, 0, 1) m):
 *         recover-120, recover-170  hover setpoint; start there at rest, rolled 120 / 170 deg
 *                                   about body x, yaw 0 (10 s)
 *         step                      hover setpoint; start at rest, level, at (-0.5, 0, 1) (10 s)
 *         circle-yaw-flip           circle of radius 1 m about (0, 0, 1) at 20 deg/s, yaw = phase;
 *                                   start at rest at its t = 0 point, --yaw-offset deg off in
 *                                   yaw (20 s)
 *         spin-x, spin-y, spin-z    hover setpoint; start there, level, at rest but spinning at
 *                                   2500 deg/s about that body axis (10 s)
 *       VEHICLE: a text file, one hqsym_vehicle_t field a line, "name value..." (every field of
 *         hqsym.vehicle.Vehicle.c_fields(), each once) and "gyro_range DEG_PER_S"
 *       --param NAME=VALUE (hqsym only): a PARAM write of group hqsym before init (mass kp kv L
 *         kV0 kz kq kb1 k K delta zMax b1Max bMax thrustMax rateMax holdTime staleTime fbThrust
 *         Jxx Jyy Jzz kwx kwy kwz h0)
 *       --estimator (default true), --kalman-start: the filter's initial attitude, the true one
 *         (default; a filter converged before t = 0) or level at the true yaw (kalmanCoreInit,
 *         the firmware's own start); --imu (default raw: no filter, the SITL before this model);
 *         --estimate-delay [s], a whole number of ticks, at most 0.1 (default 0); --gyro-noise
 *         std per sample [rad/s] (0); --gyro-bias [deg/s] (0,0,0); --mocap-noise [m] (0.001);
 *         --wind [m/s^2], a constant world acceleration (firmware frame, z up) (0,0,0); --gust
 *         a 1 - cos gust: peak acceleration [m/s^2], start [s], duration [s]; --seed the noise
 *         streams' seed (0): a run is deterministic for a seed.
 *     Prints one line "summary key=value ..." (final_err, max_err, t_within_5cm (nan: never),
 *     alt_lost, max_rate_dps, nan_ticks, final_yaw_err_deg, capped_ticks, gyro_clipped_ticks
 *     (ticks where the gyro clipped), gyro_fault_ticks and gyro_saturated_ticks (the adapter's
 *     n_gyro_faults and n_gyro_saturated: non-finite readings, and readings clamped to the range
 *     and used; -1 for the firmware's controllers), tumble_s (when the firmware supervisor's tumble check first
 *     fired; nan: never), supervisor_cut_s and supervisor_cut (when the supervisor would first
 *     have stopped the motors, and why: tumbled, locked or reset (its landing timeout: no thrust
 *     for 2 s then 3 s landed); nan and none: never), cap_mismatch, est_att_err_max_deg (the
 *     largest angle between the attitude the controller saw and the truth),
 *     est_att_std_at_max_deg (the filter's sqrt(P_D0 + P_D1 + P_D2) at that tick; nan for the
 *     true estimator), est_att_err_final_deg, est_pos_err_max_m, kalman_resets (the firmware's
 *     out-of-bounds resets), onset_s (the gust's start, else 0), onset_max_err and
 *     onset_recover_s (the largest error from the onset on, and the time from the onset until
 *     the error stays within 5 cm; nan: never), late_rate_rms_dps (the RMS body rate over the
 *     last second: a limit cycle at the end shows here)); --csv writes every 10 ms t,x,y,z,err,tilt_deg,
 *     yaw_err_deg,rate_dps,thrust,est_x,est_y,est_z,est_att_err_deg,gyro_x,gyro_y,gyro_z (the
 *     estimate and sensorData.gyro [deg/s] the controller saw).
 *   cf_peers encode PX PY PZ VX VY VZ AX AY AZ QX QY QZ QW WX WY WZ
 *     The packet's fields, its payload bytes and the setpoint the firmware decodes from it.
 *   cf_peers mix VEHICLE < lines "T TAU_X TAU_Y TAU_Z"
 *     For each line, the firmware's powerDistribution (controlModeForceTorque) and hqsym's
 *     hqsym_vehicle_mix: "fw1 fw2 fw3 fw4 hq1 hq2 hq3 hq4" (int32 motor commands).
 *   cf_peers imu RANGE BX BY BZ < lines "WX WY WZ"
 *     The gyro model without noise, one line a 1 kHz sample of true rate [deg/s] ("nan"
 *     allowed): "raw_x raw_y raw_z lpf_x lpf_y lpf_z clipped", the readings before the
 *     firmware's lpf2p and after it (the filter starts at rest on the first line).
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

#include "supervisor.h"

#include "cf_fullstate.h"
#include "cf_fw_host.h"
#include "cf_imu.h"
#include "cf_kalman.h"
#include "hqsym_crazyflie.h"
#include "hqsym_vehicle.h"

/* defined in controller_lee.c, declared by its header only for the firmware build (CRAZYFLIE_FW) */
bool controllerLeeTest(controllerLee_t *self);

#define PI_D 3.14159265358979323846
#define DT 0.001 /* the stabilizer's 1 kHz */
#define RAD2DEG (180.0 / PI_D)
#define CIRCLE_RATE (20.0 * PI_D / 180.0)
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

typedef enum {
    S_RECOVER_120,
    S_RECOVER_170,
    S_STEP,
    S_CIRCLE,
    S_SPIN_X,
    S_SPIN_Y,
    S_SPIN_Z,
    S_COUNT
} scenario_t;
static const char *const SCENARIO_NAMES[S_COUNT] = {
    "recover-120", "recover-170", "step", "circle-yaw-flip", "spin-x", "spin-y", "spin-z"};
static const double SCENARIO_DURATION[S_COUNT] = {10.0, 10.0, 10.0, 20.0, 10.0, 10.0, 10.0};
#define SPIN_RATE (2500.0 * PI_D / 180.0) /* the spin scenarios' initial body rate [rad/s] */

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
    const double roll = sc == S_RECOVER_120 ? 120.0 * PI_D / 180.0
                        : sc == S_RECOVER_170 ? 170.0 * PI_D / 180.0
                                              : 0.0;
    const double yaw = yaw_offset * PI_D / 180.0;
    int i;
    memset(s, 0, sizeof(*s));
    s->p[0] = sc == S_STEP ? -0.5 : sc == S_CIRCLE ? 1.0 : 0.0;
    s->p[2] = 1.0;
    /* q = yaw(yaw) * roll(roll), scalar first */
    s->q[0] = cos(yaw / 2) * cos(roll / 2);
    s->q[1] = cos(yaw / 2) * sin(roll / 2);
    s->q[2] = sin(yaw / 2) * sin(roll / 2);
    s->q[3] = sin(yaw / 2) * cos(roll / 2);
    if (sc == S_SPIN_X || sc == S_SPIN_Y || sc == S_SPIN_Z) {
        s->w[sc - S_SPIN_X] = SPIN_RATE;
    }
    for (i = 0; i < 4; ++i) { /* the motors at the true hover thrust, as if it had been hovering */
        s->f[i] = veh->mass * veh->gravity / 4.0;
    }
}

/* ---------------------------------------------------------------- the estimate -------- */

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

/* the specific force in the body [m/s^2]: what an accelerometer at the centre of mass feels,
 * every force but gravity over the mass: the thrust along body z, and the disturbance dist
 * [m/s^2] (world: a wind's or gust's push on the body) rotated into the body */
static void specific_force(const hqsym_vehicle_t *veh, const hqsym_body_t *s, const double dist[3],
                           double f[3]) {
    double R[3][3], T, tau[3];
    int i;
    hqsym_vehicle_wrench(veh, s->f, &T, tau);
    rotation(s->q, R);
    for (i = 0; i < 3; ++i) {
        f[i] = R[0][i] * dist[0] + R[1][i] * dist[1] + R[2][i] * dist[2];
    }
    f[2] += T / veh->mass;
}

/* state_t as the Kalman estimator reports it, from the true state: the ideal estimator (no
 * noise, no delay, no filtering). acc_b: the true specific force in the body [G]. */
static void true_estimate(const hqsym_body_t *s, const double acc_b[3], uint32_t tick,
                          state_t *st) {
    const double w = s->q[0], x = s->q[1], y = s->q[2], z = s->q[3];
    double R[3][3], sp;
    memset(st, 0, sizeof(*st));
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
    /* state.acc: the accelerometer in the world frame, in G, z without gravity (Kalman) */
    rotation(s->q, R);
    st->acc.x = (float)(R[0][0] * acc_b[0] + R[0][1] * acc_b[1] + R[0][2] * acc_b[2]);
    st->acc.y = (float)(R[1][0] * acc_b[0] + R[1][1] * acc_b[1] + R[1][2] * acc_b[2]);
    st->acc.z = (float)(R[2][0] * acc_b[0] + R[2][1] * acc_b[1] + R[2][2] * acc_b[2] - 1.0);
}

/* the angle between the true attitude q (w, x, y, z) and an estimate's quaternion [deg] */
static double attitude_error_deg(const double q[4], const quaternion_t *e) {
    const double d = fabs(q[0] * e->w + q[1] * e->x + q[2] * e->y + q[3] * e->z);
    const double n = sqrt((double)e->w * e->w + (double)e->x * e->x + (double)e->y * e->y +
                          (double)e->z * e->z);
    return n > 0 ? 2.0 * acos(fmin(1.0, d / n)) * RAD2DEG : NAN;
}

/* The estimate delay: the state_t the controllers see is the one of `delay` ticks ago; a fixed
 * ring, filled with the first state (as if it had been held before t = 0). */
#define MAX_DELAY_TICKS 100 /* 100 ms */
typedef struct {
    state_t slot[MAX_DELAY_TICKS + 1];
    uint32_t delay, n;
} delay_line_t;

static const state_t *delay_push(delay_line_t *d, const state_t *now) {
    uint32_t i;
    if (d->n == 0) {
        for (i = 0; i <= MAX_DELAY_TICKS; ++i) {
            d->slot[i] = *now;
        }
    }
    d->slot[d->n % (MAX_DELAY_TICKS + 1)] = *now;
    i = d->n >= d->delay ? d->n - d->delay : 0;
    ++d->n;
    return &d->slot[i % (MAX_DELAY_TICKS + 1)];
}

/* ---------------------------------------------------------------- the supervisor ------ */

/* The firmware's supervisor (supervisor.c, its state machine), updated every tick as
 * stabilizer.c updates it (it runs at RATE_SUPERVISOR, 25 Hz, on the stabilizer step), on its
 * own clock: SUP_PREROLL ticks of a hover before t = 0 take it from "not initialised" through
 * its pre-flight checks and auto-arming to "flying" (the SITL starts in flight); then its step
 * and its FreeRTOS tick are SUP_PREROLL + the SITL's tick. What it decides is recorded, never
 * acted on: the motors keep the controller's commands. */
#define SUP_PREROLL 1000u

static int supervisor_preroll(const setpoint_t *sp, const uint16_t pwm[4]) {
    sensorData_t hover;
    setpoint_t s = *sp;
    uint32_t step;
    memset(&hover, 0, sizeof(hover));
    hover.acc.z = 1.0f;
    cf_host_set_motor_ratios(pwm);
    for (step = 1; step < SUP_PREROLL; ++step) {
        cf_host_set_tick(step);
        s.timestamp = step;
        supervisorUpdate(&hover, &s, step);
    }
    return supervisorIsFlying() && supervisorAreMotorsAllowedToRun();
}

/* the hover PWM: the firmware's mixer, compensation and cap on thrust m g, no torque */
static void hover_pwm(const hqsym_vehicle_t *veh, uint16_t pwm[4]) {
    control_t c;
    motors_thrust_uncapped_t u, comp;
    motors_thrust_pwm_t out;
    int i;
    memset(&c, 0, sizeof(c));
    c.controlMode = controlModeForceTorque;
    c.thrustSi = (float)(veh->mass * veh->gravity);
    powerDistribution(&c, &u);
    for (i = 0; i < 4; ++i) {
        const float v = hqsym_vehicle_compensate(veh, (float)u.list[i]);
        comp.list[i] = v >= 2147483520.0f ? INT32_MAX : (int32_t)v;
    }
    (void)powerDistributionCap(&comp, &out);
    for (i = 0; i < 4; ++i) {
        pwm[i] = out.list[i];
    }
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

/* exactly n comma-separated finite numbers */
static int numbers(const char *text, int n, double *out) {
    char buf[256], *tok, *save = NULL;
    int k = 0;
    if (text == NULL || strlen(text) >= sizeof(buf)) {
        return 0;
    }
    strcpy(buf, text);
    if (buf[0] == ',' || buf[strlen(buf) - 1] == ',' || strstr(buf, ",,") != NULL) {
        return 0;
    }
    for (tok = strtok_r(buf, ",", &save); tok != NULL; tok = strtok_r(NULL, ",", &save)) {
        if (k >= n || !number(tok, &out[k])) {
            return 0;
        }
        ++k;
    }
    return k == n;
}

static int unsigned_number(const char *text, uint64_t *out) {
    char *end;
    unsigned long long v;
    if (text == NULL || *text < '0' || *text > '9') {
        return 0;
    }
    v = strtoull(text, &end, 10);
    if (*end != '\0') {
        return 0;
    }
    *out = (uint64_t)v;
    return 1;
}

typedef struct {
    double yaw_offset, duration /* [s], < 0: the scenario's */;
    const char *csv_path;
    int kalman;          /* --estimator kalman */
    int kalman_start_true; /* --kalman-start true */
    int imu_bmi088;      /* --imu bmi088: the driver's low-pass filters (raw: none) */
    uint32_t delay_ticks; /* --estimate-delay / 1 ms */
    double gyro_noise;   /* [rad/s] std per sample */
    double gyro_bias[3]; /* [deg/s] */
    double mocap_noise;  /* [m] std per axis */
    double wind[3];      /* [m/s^2] world */
    double gust[5];      /* peak [m/s^2] x 3, start [s], duration [s] */
    int has_gust;
    uint64_t seed;
} options_t;

static int parse_options(int argc, char **argv, ctl_kind_t kind, hqsym_cf_t *cf, options_t *o) {
    int i;
    memset(o, 0, sizeof(*o));
    o->duration = -1.0;
    o->kalman_start_true = 1;
    o->mocap_noise = 0.001;
    for (i = 5; i < argc; ++i) {
        const char *opt = argv[i], *val = i + 1 < argc ? argv[i + 1] : NULL;
        double v;
        if (strcmp(opt, "--yaw-offset") == 0 && number(val, &o->yaw_offset)) {
            ++i;
        } else if (strcmp(opt, "--duration") == 0 && number(val, &o->duration) &&
                   o->duration > 0 && o->duration <= 600) {
            ++i;
        } else if (strcmp(opt, "--csv") == 0 && val != NULL) {
            o->csv_path = val;
            ++i;
        } else if (strcmp(opt, "--estimator") == 0 && val != NULL &&
                   (strcmp(val, "true") == 0 || strcmp(val, "kalman") == 0)) {
            o->kalman = strcmp(val, "kalman") == 0;
            ++i;
        } else if (strcmp(opt, "--kalman-start") == 0 && val != NULL &&
                   (strcmp(val, "true") == 0 || strcmp(val, "level") == 0)) {
            o->kalman_start_true = strcmp(val, "true") == 0;
            ++i;
        } else if (strcmp(opt, "--imu") == 0 && val != NULL &&
                   (strcmp(val, "bmi088") == 0 || strcmp(val, "raw") == 0)) {
            o->imu_bmi088 = strcmp(val, "bmi088") == 0;
            ++i;
        } else if (strcmp(opt, "--estimate-delay") == 0) {
            const double ticks = number(val, &v) ? v / DT : -1.0;
            if (!(ticks >= 0 && ticks <= MAX_DELAY_TICKS + 1e-6) ||
                fabs(ticks - floor(ticks + 0.5)) > 1e-6) {
                return fail("--estimate-delay S: a whole number of 1 ms ticks in [0, 0.1]",
                            val ? val : "(missing)");
            }
            o->delay_ticks = (uint32_t)floor(ticks + 0.5);
            ++i;
        } else if (strcmp(opt, "--gyro-noise") == 0 && number(val, &o->gyro_noise) &&
                   o->gyro_noise >= 0) {
            ++i;
        } else if (strcmp(opt, "--gyro-bias") == 0 && numbers(val, 3, o->gyro_bias)) {
            ++i;
        } else if (strcmp(opt, "--mocap-noise") == 0 && number(val, &o->mocap_noise) &&
                   o->mocap_noise >= 0) {
            ++i;
        } else if (strcmp(opt, "--wind") == 0 && numbers(val, 3, o->wind)) {
            ++i;
        } else if (strcmp(opt, "--gust") == 0 && numbers(val, 5, o->gust) && o->gust[3] >= 0 &&
                   o->gust[4] > 0) {
            o->has_gust = 1;
            ++i;
        } else if (strcmp(opt, "--seed") == 0 && unsigned_number(val, &o->seed)) {
            ++i;
        } else if (strcmp(opt, "--param") == 0 && val != NULL && kind == C_HQSYM) {
            char name[64];
            const char *eq = strchr(val, '=');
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
            return fail("bad option or value (see the comment of cf_peers.c; --param is for "
                        "hqsym only)",
                        opt);
        }
    }
    return 0;
}

/* the disturbance acceleration at t [m/s^2] (world): the wind, plus the 1 - cos gust
 * a(t) = peak (1 - cos(2 pi (t - t0) / T)) / 2 over [t0, t0 + T] */
static void disturbance(const options_t *o, double t, double a[3]) {
    double k = 0.0;
    int i;
    if (o->has_gust && t >= o->gust[3] && t <= o->gust[3] + o->gust[4]) {
        k = 0.5 * (1.0 - cos(2.0 * PI_D * (t - o->gust[3]) / o->gust[4]));
    }
    for (i = 0; i < 3; ++i) {
        a[i] = o->wind[i] + k * o->gust[i];
    }
}

/* the state name for the summary: "tumbled", "locked" or "reset" (landing timeout, disarm) */
static const char *cut_reason(void) {
    return supervisorIsTumbled() ? "tumbled" : supervisorIsLocked() ? "locked" : "reset";
}

static int fly(int argc, char **argv) {
    ctl_kind_t kind = C_COUNT;
    scenario_t sc = S_COUNT;
    options_t o;
    hqsym_vehicle_t veh;
    hqsym_body_t s;
    double gyro_range = 0.0;
    FILE *csv = NULL;
    char err[600];
    static control_t control; /* the stabilizer's: held between the controllers' updates */
    static delay_line_t delay_line;
    static cf_kalman_t kf;
    cf_imu_t imu;
    cf_rng_t mocap_rng;
    setpoint_t sp;
    sensorData_t sensors;
    state_t now_state;
    const state_t *state;
    uint16_t pwm_now[4];
    hqsym_cf_t *cf = hqsym_cf_instance();
    double max_err = 0.0, final_err = NAN, alt_lost = 0.0, max_rate = 0.0, final_yaw = NAN;
    double tumble_s = NAN, cut_s = NAN, onset = 0.0, onset_max_err = 0.0;
    double est_att_max = 0.0, est_att_std_at_max = NAN, est_att_final = NAN, est_pos_max = 0.0;
    const char *cut_why = "none";
    long last_bad = -1, nan_ticks = 0, capped_ticks = 0, clipped_ticks = 0, cap_mismatch = 0;
    long last_out_after_onset = -1, late_n = 0;
    double late_rate2 = 0.0; /* sum of |w|^2 [(deg/s)^2] over the last second */
    uint32_t tick, n_ticks;
    int i, rc;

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
        return fail("unknown scenario (recover-120, recover-170, step, circle-yaw-flip, spin-x, "
                    "spin-y, spin-z)",
                    argv[3]);
    }
    if (!read_vehicle(argv[4], &veh, &gyro_range, err, sizeof(err))) {
        return fail("vehicle", err);
    }
    rc = parse_options(argc, argv, kind, cf, &o);
    if (rc != 0) {
        return rc;
    }
    if (o.duration < 0) {
        o.duration = SCENARIO_DURATION[sc];
    }
    if (o.has_gust) {
        onset = o.gust[3];
    }
    if (!ctl_init(kind)) {
        snprintf(err, sizeof(err), "%s (hqsym param status %d)", CTL_NAMES[kind],
                 kind == C_HQSYM ? cf->param_status : 0);
        return fail("controllerTest failed", err);
    }
    if (kind == C_HQSYM && cf->param_status != 0) { /* init kept the defaults: say so */
        snprintf(err, sizeof(err), "paramStatus %d: the adapter reverted them and flies its "
                 "defaults", cf->param_status);
        return fail("the --param writes break a rule", err);
    }
    powerDistributionInit();
    if (!powerDistributionTest()) {
        return fail("powerDistributionTest failed", NULL);
    }
    if (o.csv_path != NULL) {
        csv = fopen(o.csv_path, "w");
        if (csv == NULL) {
            return fail("--csv: cannot write", o.csv_path);
        }
        fprintf(csv, "t,x,y,z,err,tilt_deg,yaw_err_deg,rate_dps,thrust,est_x,est_y,est_z,"
                     "est_att_err_deg,gyro_x,gyro_y,gyro_z\n");
    }
    initial_state(sc, o.yaw_offset, &veh, &s);
    memset(&control, 0, sizeof(control));
    memset(&delay_line, 0, sizeof(delay_line));
    delay_line.delay = o.delay_ticks;
    cf_imu_init(&imu, gyro_range, o.gyro_bias, o.gyro_noise, o.imu_bmi088, o.seed);
    cf_rng_seed(&mocap_rng, o.seed, 2u);
    hover_pwm(&veh, pwm_now);
    {
        reference_t ref;
        hqsym_cf_fullstate_t pk;
        uint8_t payload[HQSYM_CF_FULLSTATE_BYTES];
        reference(sc, 0.0, &ref);
        (void)hqsym_cf_fullstate_encode(ref.p, ref.v, ref.a, ref.q, ref.w, &pk);
        hqsym_cf_fullstate_pack(&pk, payload);
        hqsym_cf_fullstate_decode(payload, &sp);
        if (!supervisor_preroll(&sp, pwm_now)) {
            return fail("the firmware's supervisor did not reach its flying state in the "
                        "pre-roll",
                        NULL);
        }
    }
    n_ticks = (uint32_t)(o.duration / DT + 0.5);
    for (tick = 0; tick <= n_ticks; ++tick) {
        const double t = tick * DT;
        const uint32_t sup_tick = SUP_PREROLL + tick;
        reference_t ref;
        hqsym_cf_fullstate_t pk;
        uint8_t payload[HQSYM_CF_FULLSTATE_BYTES];
        motors_thrust_uncapped_t uncapped, compensated;
        motors_thrust_pwm_t pwm;
        setpoint_t sp_sup;
        double f_set[4], e2 = 0.0, err_now, rate, T, tau[3], yaw_err, dist[3], f_b[3], acc_b[3];
        double gyro_raw[3], est_att, est_pos2 = 0.0;
        float gyro[3], acc[3];
        int bad = 0;

        /* 1. the commander */
        reference(sc, t, &ref);
        (void)hqsym_cf_fullstate_encode(ref.p, ref.v, ref.a, ref.q, ref.w, &pk);
        hqsym_cf_fullstate_pack(&pk, payload);
        hqsym_cf_fullstate_decode(payload, &sp);
        sp.timestamp = tick;
        /* 2. the IMU (the sensors task, 1 kHz) and the estimator's state */
        disturbance(&o, t, dist);
        specific_force(&veh, &s, dist, f_b);
        for (i = 0; i < 3; ++i) {
            acc_b[i] = f_b[i] / veh.gravity;
        }
        clipped_ticks += cf_imu_sample(&imu, s.w, f_b, veh.gravity, gyro, acc, gyro_raw);
        memset(&sensors, 0, sizeof(sensors));
        for (i = 0; i < 3; ++i) {
            sensors.gyro.axis[i] = gyro[i];
            sensors.acc.axis[i] = acc[i];
        }
        if (o.kalman) {
            if (tick == 0) {
                const double yaw0 = atan2(2 * (s.q[0] * s.q[3] + s.q[1] * s.q[2]),
                                          1 - 2 * (s.q[2] * s.q[2] + s.q[3] * s.q[3]));
                cf_kalman_init(&kf, s.p, s.q, yaw0, o.kalman_start_true, acc, 0u);
            }
            now_state = kf.external; /* estimatorKalman: the last round's state */
        } else {
            true_estimate(&s, acc_b, tick, &now_state);
        }
        state = delay_push(&delay_line, &now_state);
        /* 3. the supervisor (recorded, not acted on) */
        cf_host_set_tick(sup_tick);
        sp_sup = sp;
        sp_sup.timestamp = sup_tick;
        supervisorUpdate(&sensors, &sp_sup, sup_tick);
        if (isnan(tumble_s) && supervisorIsTumbled()) {
            tumble_s = t;
        }
        if (isnan(cut_s) && !supervisorAreMotorsAllowedToRun()) {
            cut_s = t;
            cut_why = cut_reason();
        }
        /* 4. the controller */
        ctl_update(kind, &control, &sp, &sensors, state, tick);
        bad = !finite_control(&control) || !finite_body(&s);
        /* 5. the motor chain */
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
        for (i = 0; i < 4; ++i) {
            pwm_now[i] = pwm.list[i];
        }
        cf_host_set_motor_ratios(pwm_now); /* motorsSetRatio: what the supervisor sees next */
        /* 6. the Kalman task's round, on this tick's IMU and, at 100 Hz, the motion capture */
        if (o.kalman) {
            float mocap[3];
            const int has_mocap = tick % 10 == 0;
            for (i = 0; i < 3; ++i) { /* draw every tick, so the sequence ignores the rate */
                mocap[i] = (float)(s.p[i] + o.mocap_noise * cf_rng_normal(&mocap_rng));
            }
            cf_kalman_round(&kf, tick, supervisorIsFlying(), gyro, acc,
                            has_mocap ? mocap : NULL);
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
        /* the estimate the controller saw against the truth of this tick */
        est_att = attitude_error_deg(s.q, &state->attitudeQuaternion);
        est_pos2 = (state->position.x - s.p[0]) * (state->position.x - s.p[0]) +
                   (state->position.y - s.p[1]) * (state->position.y - s.p[1]) +
                   (state->position.z - s.p[2]) * (state->position.z - s.p[2]);
        if (bad || !isfinite(err_now)) {
            ++nan_ticks;
            last_bad = (long)tick;
            last_out_after_onset = (long)tick;
        } else {
            max_err = err_now > max_err ? err_now : max_err;
            max_rate = rate > max_rate ? rate : max_rate;
            alt_lost = ref.p[2] - s.p[2] > alt_lost ? ref.p[2] - s.p[2] : alt_lost;
            if (err_now >= WITHIN) {
                last_bad = (long)tick;
            }
            if (t >= onset - 1e-9) {
                onset_max_err = err_now > onset_max_err ? err_now : onset_max_err;
                if (err_now >= WITHIN) {
                    last_out_after_onset = (long)tick;
                }
            }
            if (tick + 1000u > n_ticks) {
                late_rate2 += rate * rate;
                ++late_n;
            }
            if (est_att > est_att_max) {
                est_att_max = est_att;
                est_att_std_at_max = o.kalman ? cf_kalman_att_std(&kf) * RAD2DEG : NAN;
            }
            est_pos_max = fmax(est_pos_max, sqrt(est_pos2));
        }
        final_err = err_now;
        final_yaw = yaw_err;
        est_att_final = est_att;
        if (csv != NULL && tick % 10 == 0) {
            const double tilt =
                acos(fmin(1.0, fmax(-1.0, 1 - 2 * (s.q[1] * s.q[1] + s.q[2] * s.q[2])))) * RAD2DEG;
            hqsym_vehicle_wrench(&veh, s.f, &T, tau);
            fprintf(csv, "%.3f,%.6f,%.6f,%.6f,%.6e,%.3f,%.3f,%.2f,%.6f,%.6f,%.6f,%.6f,%.4f,%.3f,"
                         "%.3f,%.3f\n",
                    t, s.p[0], s.p[1], s.p[2], err_now, tilt, yaw_err, rate, T,
                    state->position.x, state->position.y, state->position.z, est_att,
                    sensors.gyro.x, sensors.gyro.y, sensors.gyro.z);
        }
        /* 7. the body and its motors over the tick, pushed by the disturbance */
        hqsym_vehicle_step(&veh, &s, f_set, dist, DT);
    }
    if (csv != NULL) {
        fclose(csv);
    }
    printf("summary controller=%s scenario=%s yaw_offset=%g motor_tau=%g duration=%g "
           "estimator=%s kalman_start=%s imu=%s estimate_delay_s=%.3f "
           "final_err=%.9g max_err=%.9g t_within_5cm=%.3f alt_lost=%.9g max_rate_dps=%.6g "
           "nan_ticks=%ld final_yaw_err_deg=%.6g capped_ticks=%ld gyro_clipped_ticks=%ld "
           "gyro_fault_ticks=%ld gyro_saturated_ticks=%ld tumble_s=%.3f supervisor_cut_s=%.3f supervisor_cut=%s "
           "cap_mismatch=%ld est_att_err_max_deg=%.6g est_att_std_at_max_deg=%.6g "
           "est_att_err_final_deg=%.6g est_pos_err_max_m=%.6g kalman_resets=%ld onset_s=%.3f "
           "onset_max_err=%.9g onset_recover_s=%.3f late_rate_rms_dps=%.6g\n",
           CTL_NAMES[kind], SCENARIO_NAMES[sc], o.yaw_offset, veh.motor_tau, o.duration,
           o.kalman ? "kalman" : "true", o.kalman_start_true ? "true" : "level",
           o.imu_bmi088 ? "bmi088" : "raw", o.delay_ticks * DT, final_err, max_err,
           last_bad == (long)n_ticks ? NAN : (last_bad + 1) * DT, alt_lost, max_rate, nan_ticks,
           final_yaw, capped_ticks, clipped_ticks,
           kind == C_HQSYM ? (long)cf->n_gyro_faults : -1L,
           kind == C_HQSYM ? (long)cf->n_gyro_saturated : -1L, tumble_s, cut_s, cut_why,
           cap_mismatch, est_att_max, est_att_std_at_max, est_att_final, est_pos_max,
           o.kalman ? kf.resets : 0L, onset, onset_max_err,
           last_out_after_onset == (long)n_ticks
               ? NAN
               : (last_out_after_onset < 0 ? 0.0 : (last_out_after_onset + 1) * DT - onset),
           late_n > 0 ? sqrt(late_rate2 / late_n) : NAN);
    return 0;
}

/* cf_peers imu RANGE BX BY BZ: the gyro model on lines "WX WY WZ" [deg/s] of true body rate
 * (no noise; one line per 1 kHz sample; "nan" allowed): "raw_x raw_y raw_z lpf_x lpf_y lpf_z
 * clipped", the readings before the firmware's filter and sensorData.gyro after it. */
static int imu_cmd(int argc, char **argv) {
    double range, bias[3], w[3], f[3] = {0.0, 0.0, 9.81}, raw[3];
    float gyro[3], acc[3];
    char line[512];
    long lineno = 0;
    cf_imu_t imu;
    int i;
    if (argc != 6) {
        return fail("usage", "cf_peers imu RANGE BX BY BZ < lines WX WY WZ (deg/s)");
    }
    if (!number(argv[2], &range) || !(range > 0) || !number(argv[3], &bias[0]) ||
        !number(argv[4], &bias[1]) || !number(argv[5], &bias[2])) {
        return fail("imu: RANGE > 0 and BX BY BZ finite [deg/s]", NULL);
    }
    cf_imu_init(&imu, range, bias, 0.0, 1, 0u);
    while (fgets(line, sizeof(line), stdin) != NULL) {
        int clipped;
        ++lineno;
        if (sscanf(line, "%lf %lf %lf", &w[0], &w[1], &w[2]) != 3) {
            snprintf(line, sizeof(line), "stdin line %ld: needs WX WY WZ", lineno);
            return fail("imu", line);
        }
        for (i = 0; i < 3; ++i) {
            w[i] /= RAD2DEG;
        }
        clipped = cf_imu_sample(&imu, w, f, 9.81, gyro, acc, raw);
        printf("%.9g %.9g %.9g %.9g %.9g %.9g %d\n", raw[0], raw[1], raw[2], gyro[0], gyro[1],
               gyro[2], clipped);
    }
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
    if (strcmp(cmd, "imu") == 0) {
        return imu_cmd(argc, argv);
    }
    return fail("usage", "cf_peers fly | encode | mix | imu (see the comment of cf_peers.c)");
}

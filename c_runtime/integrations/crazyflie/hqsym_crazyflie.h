/*
 * hqsym on the Crazyflie: the adapter between the firmware's controller interface and hqsym's
 * runtime (float32). Licence: MIT, like hqsym (see NOTICE.md): compatible with the firmware's
 * GPL-3.0, which then covers the combined firmware.
 *
 * Frames. The firmware: world z up (x forward, y left), body FLU, quaternions {x, y, z, w}, gyro
 * and setpoint attitude rates in deg/s. hqsym: world e3 DOWN, body FRD (thrust along -body z),
 * scalar-first quaternions, rad/s. The two are related by the rotation M = diag(1, -1, -1)
 * (180 deg about x) on both sides: v_hq = M v_cf for every vector (positions, velocities, ...,
 * body rates, torques) and q_hq = [w, x, -y, -z] for q_cf = {x, y, z, w}.
 *
 * Each stabilizer tick (1 kHz) calls hqsym_cf_update; on 500 Hz ticks (RATE_DO_EXECUTE) it:
 *   1. converts the setpoint (see hqsym_cf_kind_t for what each kind of setpoint does),
 *      state_t (position, velocity, attitudeQuaternion) and the gyro into hqsym's frames;
 *   2. runs hqsym_update with dt from the stabilizer step: (tick - last tick) / 1000 s;
 *   3. writes controlModeForceTorque: thrustSi = T [N] and the torque of a body-rate loop that
 *      tracks hqsym's omega: tau = J kw (omega_cmd - omega) + omega x J omega [N m].
 * On the other ticks the control output is left as it is (the stabilizer holds it).
 * A rejected hqsym call (NaN, a zero quaternion, ...) gives hqsym's documented fallback (hold the
 * last command for hold_time, then level at fallback_thrust_ratio m g); status and fallback are
 * logged. No malloc; everything lives in the caller's hqsym_cf_t.
 */
#ifndef HQSYM_CRAZYFLIE_H
#define HQSYM_CRAZYFLIE_H

#include <stdbool.h>
#include <stdint.h>

#include "hqsym_runtime.h"
#include "stabilizer_types.h"

#ifndef HQSYM_FLOAT32
#error "the Crazyflie adapter uses hqsym's float32 runtime: build it with -DHQSYM_FLOAT32"
#endif

/** Crazyflie 2.x mass [kg] and inertia [kg m^2]: the firmware's controller_lee.c values. */
#define HQSYM_CF_MASS 0.029f
#define HQSYM_CF_JXX 16.571710e-6f
#define HQSYM_CF_JYY 16.655602e-6f
#define HQSYM_CF_JZZ 29.261652e-6f
/** Default body-rate loop gain [1/s] (per axis). */
#define HQSYM_CF_KW 200.0f

/** What the last 500 Hz tick did with the setpoint (logged as hqsym.kind). */
typedef enum {
    HQSYM_CF_IDLE = 0,       /**< mode.z disabled (no setpoint, landed, stopped): zero thrust and
                                  torque, controller reset (no windup on the ground) */
    HQSYM_CF_FULL_STATE = 1, /**< x, y, z and quat absolute: position, velocity, acceleration,
                                  jerk, attitudeQuaternion and attitudeRate as given */
    HQSYM_CF_POSITION = 2,   /**< x, y, z absolute, no quaternion (high-level commander,
                                  position packets, hover): qd = yaw of attitude.yaw, wd = (0, 0,
                                  attitudeRate.yaw), velocity, acceleration, jerk as given (the
                                  commanders zero what they do not set) */
    HQSYM_CF_HOLD = 3        /**< anything else (velocity or attitude modes): not a position
                                  reference; holds the position and yaw latched on entry */
} hqsym_cf_kind_t;

/** The adapter's own parameters (PARAM group hqsym, beside the law's). */
typedef struct {
    float J[3];  /**< inertia diagonal [kg m^2] */
    float kw[3]; /**< body-rate loop gains [1/s] */
    float h0;    /**< logic variable after init and reset, +1 or -1 [-] */
} hqsym_cf_params_t;

/** Everything the adapter owns. */
typedef struct {
    hqsym_controller_t ctl;   /**< hqsym's controller */
    hqsym_params_t params;    /**< the law's parameters (mass m = HQSYM_CF_MASS); edit, then the
                                   next update re-initialises with them, keeping the state */
    hqsym_params_t applied;   /**< the parameters in use */
    hqsym_cf_params_t cf;     /**< the adapter's parameters */
    uint32_t last_tick;       /**< stabilizer step of the last 500 Hz update */
    uint8_t has_tick;         /**< 1 after the first 500 Hz update */
    uint8_t kind;             /**< hqsym_cf_kind_t of the last update */
    uint8_t status;           /**< hqsym_status_t of the last update */
    uint8_t fallback;         /**< hqsym_fallback_t of the last update */
    uint8_t param_status;     /**< hqsym_status_t of the last re-initialisation (2: rejected, the
                                   previous parameters stay in use) */
    float hold_p[3];          /**< HOLD: latched position [m] (firmware frame) */
    float hold_yaw;           /**< HOLD: latched yaw [rad] */
    hqsym_output_t out;       /**< hqsym's last output */
    float torque[3];          /**< last torque command [N m] (firmware frame) */
    float thrust;             /**< last thrust command [N] */
    float h;                  /**< logic variable after the last update [-] */
    float eta1;               /**< eta1 of the last update [-] */
    uint32_t jumps;           /**< jumps of h since init */
} hqsym_cf_t;

/** Defaults: hqsym's parameters with m = HQSYM_CF_MASS and stale_time = 0.1 s (a frozen
 * estimator is rejected after 50 identical states), J and kw as above, h0 = +1. */
void hqsym_cf_defaults(hqsym_cf_t *self);

/** Validate the parameters and reset; returns hqsym's status (HQSYM_OK on success). */
hqsym_status_t hqsym_cf_init(hqsym_cf_t *self);

/** The firmware's controllerTest: true when the last init succeeded. */
bool hqsym_cf_test(const hqsym_cf_t *self);

/** One stabilizer tick (see the file comment). */
void hqsym_cf_update(hqsym_cf_t *self, control_t *control, const setpoint_t *setpoint,
                     const sensorData_t *sensors, const state_t *state, stabilizerStep_t tick);

/** The instance behind the firmware's out-of-tree entry points (controller_hqsym.c): the
 * firmware's controller interface passes no self pointer, so the entry points own one static
 * instance, as the firmware's own controllers do; this accessor is for tests and tools. */
hqsym_cf_t *hqsym_cf_instance(void);

#endif /* HQSYM_CRAZYFLIE_H */

/*
 * hqsym on the Crazyflie: the adapter between the firmware's controller interface and hqsym's
 * runtime (float32), rendered for the design (prefix, law parameters, defaults). Licence: MIT,
 * like hqsym: compatible with the firmware's GPL-3.0, which then covers the combined firmware.
 *
 * Frames. The firmware: world z up (x forward, y left), body FLU, quaternions {x, y, z, w}, gyro
 * and setpoint attitude rates in deg/s. hqsym: world e3 DOWN, body FRD (thrust along -body z),
 * scalar-first quaternions, rad/s. The two are related by the rotation M = diag(1, -1, -1)
 * (180 deg about x) on both sides: v_hq = M v_cf for every vector (positions, velocities, ...,
 * body rates, torques) and q_hq = [w, x, -y, -z] for q_cf = {x, y, z, w}.
 *
 * Each stabilizer tick (1 kHz) calls hqsym_cf_update; on 500 Hz ticks (RATE_DO_EXECUTE) it:
 *   1. applies parameters staged by PARAM writes, if any (see "Parameters" below);
 *   2. converts the setpoint (see hqsym_cf_kind_t for what each kind of setpoint does),
 *      state_t (position, velocity, attitudeQuaternion) and the gyro into hqsym's frames;
 *   3. runs hqsym_update with dt from the stabilizer step: (tick - last tick) / 1000 s;
 *   4. writes controlModeForceTorque: thrustSi = T [N] and the torque of a body-rate loop that
 *      tracks hqsym's omega: tau = J kw (omega_cmd - omega) + omega x J omega [N m], each axis
 *      clipped to +-tau_max (what the vehicle's motors can produce), then through a lead
 *      (motor_tau s + 1) / (lead_ratio motor_tau s + 1) that cancels the motors' lag when
 *      motorTau > 0 and leadRatio < 1 (clipped again).
 * On the other ticks the control output is left as it is (the stabilizer holds it).
 *
 * Faults (each one logged; none reaches the law's state):
 *   - a rejected hqsym call (NaN, a zero quaternion, a frozen estimate, ...) gives hqsym's
 *     documented fallback: hold the last command for hold_time, then level at
 *     fallback_thrust_ratio m g (status, fallback);
 *   - HOLD (a velocity or attitude mode) latches the position and yaw of the first finite
 *     estimate; while the estimate is not finite it is not latched (holdLatched = 0: the update
 *     is rejected and falls back), and the next finite estimate is latched (holdRelatch counts);
 *   - a gyro reading at or beyond +-gyro_range [deg/s] is a saturated measurement (the body
 *     spins at least that fast; the BMI088 driver clips, then subtracts its calibration bias, so
 *     a saturated reading may lie a little beyond the range): it is clamped to the range and the
 *     rate loop acts on it, which is what slows the spin (gyroSaturated counts the ticks;
 *     faults bit HQSYM_CF_FAULT_GYRO_SATURATED);
 *   - a gyro reading that is not finite (a sensor or bus fault) disables the rate loop for that
 *     tick: the torque is zero (the body coasts on its angular momentum rather than being driven
 *     by a false rate), the thrust is the law's, and the law's state advances as usual (the fault
 *     is in the rate loop, not in the estimate); gyroFaults counts the ticks;
 *   - a PARAM write that breaks a rule is never applied (paramStatus 2, the staged value is
 *     reverted to the one in use).
 *
 * Parameters. The PARAM entries point at the staged copy (self->staged); their callback only
 * calls hqsym_cf_params_written, which sets a flag (with PARAM staging = 1 it does not: the
 * writes wait for apply = 1, so values valid only together, such as the inertia triple, are
 * decided as one set). The stabilizer's next 500 Hz tick validates
 * the staged values (the design's rules through hqsym_set_params, and the adapter's own rules)
 * and applies them, keeping the controller's state (z, h, b1, the lifting memory, the stale and
 * hold timers, the counters); a rejected set leaves self->applied and the controller untouched.
 * The live parameters (self->applied, self->ctl.params) never hold a rejected value.
 *
 * No malloc; everything lives in the caller's hqsym_cf_t.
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

@CF_DEFINES@

/** What the last 500 Hz tick did with the setpoint (logged as @PREFIX@.kind). */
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
                                  reference; holds the position and yaw of the first finite
                                  estimate in the mode */
} hqsym_cf_kind_t;

/** The adapter's own parameters (PARAM group @PREFIX@, beside the law's). */
typedef struct {
    float J[3];       /**< inertia diagonal [kg m^2]: each in [HQSYM_CF_J_MIN, HQSYM_CF_J_MAX]
                           and no moment above the sum of the other two (a rigid body) */
    float kw[3];      /**< body-rate loop gains [1/s]: each in (0, HQSYM_CF_KW_MAX] */
    float tau_max[3]; /**< per-axis torque bound [N m]: each in (0, HQSYM_CF_TAU_LIMIT] */
    float h0;         /**< logic variable after init and reset, +1 or -1 [-] */
    float motor_tau;  /**< the motors' first-order lag the rate loop's lead cancels [s]: in
                           [0, HQSYM_CF_MOTOR_TAU_MAX]; 0: no lead */
    float lead_ratio; /**< the lead's pole over its zero [-]: in [HQSYM_CF_LEAD_RATIO_MIN, 1];
                           1: no lead (its high-frequency gain is 1 / lead_ratio) */
} hqsym_cf_params_t;

/** Every value a PARAM write can change: the law's parameters and runtime options, and the
 * adapter's. */
typedef struct {
    hqsym_params_t law;   /**< the law's parameters and hqsym's runtime options */
    hqsym_cf_params_t cf; /**< the adapter's parameters */
} hqsym_cf_config_t;

/** Bits of hqsym_cf_t.faults (the current tick's adapter faults, logged as @PREFIX@.faults). */
#define HQSYM_CF_FAULT_GYRO 1u        /**< the gyro reading was not finite: no rate loop */
#define HQSYM_CF_FAULT_HOLD_LATCH 2u  /**< HOLD without a latched position (estimate not finite) */
#define HQSYM_CF_FAULT_TORQUE 4u      /**< a torque axis was clipped at tau_max */
#define HQSYM_CF_FAULT_GYRO_SATURATED 8u /**< a gyro axis read at or beyond the range: clamped
                                              to it and used */

/** Everything the adapter owns. */
typedef struct {
    hqsym_controller_t ctl;     /**< hqsym's controller */
    hqsym_cf_config_t staged;   /**< what PARAM writes (validated on the next 500 Hz tick) */
    hqsym_cf_config_t applied;  /**< the parameters in use (never a rejected value) */
    volatile uint8_t pending;   /**< 1 after a PARAM write, until the next 500 Hz tick */
    uint8_t staging;            /**< PARAM staging: 1 holds PARAM writes in the staged copy
                                     until apply is written (several values that are valid only
                                     together, the inertia triple); 0 (default) decides each
                                     write on the next tick */
    uint8_t apply;              /**< PARAM apply: writing 1 commits the staged set (the next
                                     500 Hz tick decides it whole); reads back 0 */
    uint8_t has_tick;           /**< 1 after the first 500 Hz update */
    uint8_t kind;               /**< hqsym_cf_kind_t of the last update */
    uint8_t status;             /**< hqsym_status_t of the last update */
    uint8_t fallback;           /**< hqsym_fallback_t of the last update */
    uint8_t param_status;       /**< hqsym_status_t of the last parameter set (2: rejected, the
                                     previous parameters stay in use) */
    uint8_t hold_latched;       /**< HOLD: 1 once a finite estimate was latched */
    uint8_t faults;             /**< HQSYM_CF_FAULT_* bits of the last update */
    uint32_t last_tick;         /**< stabilizer step of the last 500 Hz update */
    float hold_p[3];            /**< HOLD: latched position [m] (firmware frame) */
    float hold_yaw;             /**< HOLD: latched yaw [rad] */
    hqsym_output_t out;         /**< hqsym's last output */
    float torque[3];            /**< last torque command [N m] (firmware frame) */
    float tau_lp[3];            /**< the rate loop's lead: low-pass of the desired torque [N m]
                                     (hqsym's body frame; zero after init and reset) */
    float thrust;               /**< last thrust command [N] */
    float h;                    /**< logic variable after the last update [-] */
    float eta1;                 /**< eta1 of the last update [-] */
    uint32_t jumps;             /**< jumps of h since init */
    uint32_t n_param_sets;      /**< parameter sets applied since init */
    uint32_t n_param_rejected;  /**< parameter sets rejected since init */
    uint32_t n_hold_relatch;    /**< HOLD latches made after a non-finite estimate */
    uint32_t n_gyro_faults;     /**< 500 Hz ticks with a non-finite gyro reading */
    uint32_t n_gyro_saturated;  /**< 500 Hz ticks with a saturated (clamped) gyro reading */
    uint32_t gyro_fault_streak; /**< consecutive ticks with a non-finite gyro reading */
} hqsym_cf_t;

/** Defaults into both the staged and the applied configuration: the design's parameters with
 * m = HQSYM_CF_MASS and stale_time = 0.1 s (a frozen estimator is rejected after 50 identical
 * states), J, kw and tau_max as above, h0 = +1. */
void hqsym_cf_defaults(hqsym_cf_t *self);

/** The firmware's controllerInit (also on every switch to this controller, in flight too):
 * decides the staged configuration (applied when it keeps every rule; else reverted to the last
 * applied one, counted in n_param_rejected and logged as paramStatus 2) and resets the
 * controller on the set in use. Returns HQSYM_OK, or HQSYM_ERR_PARAM when the staged set was
 * rejected: the controller then runs on the last applied set and hqsym_cf_test stays true.
 * On a switch the controller starts from rest: z = 0, b1 = 0, h = h0 (PARAM), the fault
 * monitor and the HOLD latch cleared; its first command is m |mu| from the current estimate
 * (at hover m g: no step beyond the previous controller's integral). */
hqsym_status_t hqsym_cf_init(hqsym_cf_t *self);

/** The firmware's controllerTest: true when the controller is initialised (init always starts
 * it on a valid set: the staged one, or the last applied one when the staged one is rejected). */
bool hqsym_cf_test(const hqsym_cf_t *self);

/** What the PARAM callback of a value calls: the staged configuration changed (any task; sets a
 * flag, unless staging is on: then nothing happens until apply). */
void hqsym_cf_params_written(hqsym_cf_t *self);

/** The callback of PARAM staging: turned off, what was staged is decided on the next tick. */
void hqsym_cf_staging_written(hqsym_cf_t *self);

/** The callback of PARAM apply: 1 commits the staged set (decided whole on the next tick) and
 * apply reads 0 again. */
void hqsym_cf_apply_written(hqsym_cf_t *self);

/** Validate a configuration without applying it: HQSYM_OK, or HQSYM_ERR_PARAM. */
hqsym_status_t hqsym_cf_check(const hqsym_cf_config_t *config);

/** Validate the staged configuration and apply it, keeping the controller (the 500 Hz tick calls
 * it after a PARAM write); a rejected one reverts the staged values. Returns the status it logs
 * as paramStatus. */
hqsym_status_t hqsym_cf_apply_staged(hqsym_cf_t *self);

/** A staged value by its PARAM name (NULL for an unknown name): for tools and tests that write
 * parameters as the param task does (then call hqsym_cf_params_written). */
float *hqsym_cf_param(hqsym_cf_t *self, const char *name);

/** Number of PARAM entries, and the name of entry i (NULL beyond the end). */
uint32_t hqsym_cf_param_count(void);
const char *hqsym_cf_param_name(uint32_t i);

/** One stabilizer tick (see the file comment). */
void hqsym_cf_update(hqsym_cf_t *self, control_t *control, const setpoint_t *setpoint,
                     const sensorData_t *sensors, const state_t *state, stabilizerStep_t tick);

/** The instance behind the firmware's out-of-tree entry points (controller_@PREFIX@.c): the
 * firmware's controller interface passes no self pointer, so the entry points own one static
 * instance, as the firmware's own controllers do; this accessor is for tests and tools. */
hqsym_cf_t *hqsym_cf_instance(void);

#endif /* HQSYM_CRAZYFLIE_H */

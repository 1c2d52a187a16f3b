/*
 * A quadrotor with real actuators (host tool, double precision; not part of the firmware
 * library): rigid body, the firmware's motor chain (mixer, battery compensation, cap) and a
 * first-order lag per motor. In the Crazyflie firmware's frames: world z up, body FLU
 * (x forward, y left, z up), scalar-first quaternions, motors numbered as the firmware numbers
 * them (X layout: M1 front right, M2 back right, M3 back left, M4 front left).
 *
 * The chain, as the firmware's stabilizer runs it each tick:
 *   1. mixer (power_distribution_quadrotor.c, controlModeForceTorque): per-motor force
 *      f_i = T/4 + r_i tau_x / (4 a) + p_i tau_y / (4 a) + d_i tau_z / (4 c) [N] in float32
 *      (the firmware's operations in its order),
 *      negatives set to 0, a = arm / sqrt 2, c = thrust_to_torque; then the command
 *      (int32) (f_i / thrust_max * 65535);
 *   2. battery compensation (motors.c, motorsCompensateBatteryVoltage), cubic model only: the
 *      PWM ratio that gives the commanded force at the battery's voltage (0 below thrust_min);
 *   3. cap (powerDistributionCap): every motor lowered by the excess of the largest over 65535;
 *   4. the motor: thrust = poly(battery_voltage * pwm / 65535) (cubic) or
 *      thrust_max * pwm / 65535 (linear), at least 0, reached through the lag motor_tau;
 *   5. the body feels motor_scale[i] times each motor's thrust (a weak motor, a sagging battery:
 *      what the firmware's model does not know).
 * No malloc, no global state.
 */
#ifndef HQSYM_VEHICLE_H
#define HQSYM_VEHICLE_H

#include <stdint.h>

#define HQSYM_THRUST_LINEAR 0 /**< thrust = thrust_max * pwm / 65535 */
#define HQSYM_THRUST_CUBIC 1  /**< thrust = poly(v_motor), battery-compensated command */

/** A vehicle (every field is set by the caller; hqsym.vehicle.Vehicle fills it). */
typedef struct {
    double mass;            /**< true mass [kg] */
    double J[3];            /**< principal inertia, body axes [kg m^2] */
    double gravity;         /**< [m/s^2], along -z of the world */
    float arm_part;         /**< 0.25f / (0.707106781f * arm_length) in float32 [1/m] (the
                                 mixer's roll and pitch parts) */
    float thrust_to_torque_f; /**< thrust_to_torque in float32 [m] (the mixer's yaw part) */
    float roll_sign[4];     /**< sign of tau_x in each motor's force (-1 or +1) */
    float pitch_sign[4];    /**< sign of tau_y in each motor's force */
    float yaw_sign[4];      /**< sign of tau_z in each motor's force (the rotor direction) */
    double arm;             /**< arm_length / sqrt 2 [m]: each motor's |x| and |y| */
    double thrust_to_torque; /**< reaction torque per unit thrust [m] */
    int32_t thrust_model;   /**< HQSYM_THRUST_LINEAR or HQSYM_THRUST_CUBIC */
    float thrust_max;       /**< full scale of the command, per motor [N] (THRUST_MAX) */
    float thrust_min;       /**< cubic: below it the compensation cuts the motor [N] (THRUST_MIN) */
    float poly[4];          /**< cubic: thrust [N] = poly[0] + poly[1] V + poly[2] V^2 + poly[3] V^3 */
    float battery_voltage;  /**< cubic: supply voltage [V] */
    double motor_tau;       /**< first-order lag of each motor's thrust [s] (0: none) */
    double motor_scale[4];  /**< thrust each motor delivers per newton of its model [-]: one
                                 motor's effectiveness times the battery's thrust scale (1: the
                                 model; a worn propeller 0.8, a sagging battery 0.85) */
} hqsym_vehicle_t;

/** State of the body and its motors. */
typedef struct {
    double p[3]; /**< position, world [m] */
    double v[3]; /**< velocity, world [m/s] */
    double q[4]; /**< attitude (w, x, y, z), body to world [-] */
    double w[3]; /**< body rate, body axes [rad/s] */
    double f[4]; /**< thrust of each motor [N] */
} hqsym_body_t;

/** Step 1: the firmware's force-torque mixer; thrust [N], torque [N m] body FLU. */
void hqsym_vehicle_mix(const hqsym_vehicle_t *v, float thrust, const float torque[3],
                       int32_t uncapped[4]);

/** Step 2: the battery compensation of one motor's command (the identity for the linear
 * model), as motors.c computes it. */
float hqsym_vehicle_compensate(const hqsym_vehicle_t *v, float command);

/** Step 3: the cap; returns 1 when the commands were lowered. */
int hqsym_vehicle_cap(const int32_t compensated[4], uint16_t pwm[4]);

/** Step 4: the thrust [N] a motor settles at for a PWM ratio. */
double hqsym_vehicle_thrust(const hqsym_vehicle_t *v, uint16_t pwm);

/** Steps 1-4 from a force-torque command: the thrust each motor settles at [N]; returns 1 when
 * a motor saturated (a force cut at 0 or below thrust_min, or the cap). */
int hqsym_vehicle_motors(const hqsym_vehicle_t *v, float thrust, const float torque[3],
                         double f_set[4]);

/** Steps 2-4 from the mixer's int32 commands (the firmware's own powerDistribution output);
 * returns 1 when the cap lowered them. */
int hqsym_vehicle_motors_from_commands(const hqsym_vehicle_t *v, const int32_t uncapped[4],
                                       double f_set[4]);

/** One RK4 step of dt [s]: rigid body, the motors' lag towards f_set [N], and a constant
 * acceleration acc [m/s^2] (world) beside gravity; the quaternion is renormalised. */
void hqsym_vehicle_step(const hqsym_vehicle_t *v, hqsym_body_t *s, const double f_set[4],
                        const double acc[3], double dt);

/** Collective thrust [N] and body torque [N m] of the motors' thrusts f [N]. */
void hqsym_vehicle_wrench(const hqsym_vehicle_t *v, const double f[4], double *thrust,
                          double torque[3]);

#endif

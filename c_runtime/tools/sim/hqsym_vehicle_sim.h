/* The closed loop on a vehicle with real actuators (see hqsym_vehicle_sim.c). */
#ifndef HQSYM_VEHICLE_SIM_H
#define HQSYM_VEHICLE_SIM_H

#include "hqsym_runtime.h"
#include "hqsym_vehicle.h"

/** Columns of a log row (one per controller tick, the state the command was computed from, in
 * hqsym's frames): t [s], p[3], v[3], q[4], T [N], omega[3] [rad/s], eta1, h, jump_count,
 * status, fallback, z[3], b1[3] (after the update) -- the layout of HQSYM_SIM_LOG_WIDTH --,
 * then the body rate w[3] [rad/s], the motors' thrusts f[4] [N], 1 when a motor saturated on
 * this tick, the torque command tau[3] [N m] (body FRD), the gyro reading the rate loop acted on
 * w_gyro[3] [rad/s] (body FRD; NaN when not finite) and the measurement the controller was given
 * p[3], v[3], q[4] (after noise, the estimate delay and the faults). */
#define HQSYM_VEHICLE_LOG_WIDTH 50

/** Longest estimate delay, in controller ticks (the ring buffer of past measurements). */
#define HQSYM_VEHICLE_MAX_DELAY 128

/** Sensor faults, per controller tick (bits). */
#define HQSYM_FAULT_NAN_POSITION 1 /**< the position estimate is NaN */
#define HQSYM_FAULT_FROZEN 2       /**< the estimate repeats the previous tick's, bit for bit */

/** The loop around the vehicle. */
typedef struct {
    int32_t n_sim;      /**< stabilizer ticks to run */
    int32_t every;      /**< stabilizer ticks per controller tick */
    double dt;          /**< stabilizer tick [s] */
    double J_ctl[3];    /**< the rate loop's inertia (the controller's estimate) [kg m^2] */
    double kw[3];       /**< rate loop gain per body axis [1/s]: tau_i = J_i kw_i (omega_i - w_i)
                             + (w x J w)_i */
    double lead_motor_tau; /**< the adapter's lead on the motors' lag (motorTau) [s]; 0: none */
    double lead_ratio;  /**< the lead's pole over its zero (leadRatio) [-], in (0, 1]; 1: none */
    double gyro_range;  /**< the gyro clips each axis there [rad/s] */
    double tau_max[3];  /**< per-axis torque bound of the rate loop [N m] (the Crazyflie
                             adapter's tauMax: what the motors can produce); 0 = none */
    double b[3];        /**< constant acceleration disturbance, hqsym's world frame [m/s^2] (used
                             when no per-tick disturbance is given) */
    double gyro_bias[3]; /**< the gyro's bias [rad/s] (body FRD): the raw reading is w + bias +
                              noise, clipped at +-gyro_range, then the calibration's bias (this
                              same value) subtracted, as the Crazyflie's BMI088 driver does */
    int32_t delay;      /**< estimate delay [controller ticks], 0..HQSYM_VEHICLE_MAX_DELAY: the
                             controller is given the measurement of `delay` ticks before (the
                             first one until there is one that old) */
} hqsym_vehicle_loop_t;

/** Fly ctl on veh: the controller every `every` ticks with setpoints[k][19] (hqsym's layout) and
 * the measurement of the true state plus meas_noise[k][10] (or NULL; the quaternion is
 * renormalised), delayed by loop->delay ticks, then faults[k] (or NULL); its thrust and the
 * body-rate loop's torque (on the gyro reading: the true rate plus gyro_noise[k][3] [rad/s] (or
 * NULL) and the bias, clipped, the bias subtracted; a reading that is not finite leaves the
 * torque at 0) through the mixer and the motors (hqsym_vehicle.h), held between controller
 * ticks. The world disturbance is disturbance[tick][3] [m/s^2] per stabilizer tick (or NULL:
 * loop->b). x0[13] = p, v, q, w in hqsym's frames (world e3 down, body FRD); the motors start
 * at hover thrust. Returns the number of log rows, or -1 on bad arguments. No malloc. */
int hqsym_vehicle_run(hqsym_controller_t *ctl, const hqsym_vehicle_t *veh,
                      const hqsym_vehicle_loop_t *loop, const hqsym_real *setpoints,
                      const double *meas_noise, const uint8_t *faults, const double *gyro_noise,
                      const double *disturbance, const double x0[13], double *log);

#endif

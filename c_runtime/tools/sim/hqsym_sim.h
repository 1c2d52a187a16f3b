/* Batch closed-loop simulation (see hqsym_sim.c). */
#ifndef HQSYM_SIM_H
#define HQSYM_SIM_H

#include "hqsym_runtime.h"
#include "lee.h"

/** Columns of a log row: t [s], x[10] = p, v, q, u[4] = T [N], omega [rad/s], eta1, h,
 * jump_count, status, fallback, z[3], b1[3] (after the update). One row per controller tick; the
 * state x is the one the command was computed from. */
#define HQSYM_SIM_LOG_WIDTH 26

#define HQSYM_SENSOR_QUATERNION 0
#define HQSYM_SENSOR_RANDOM_SIGN 1
#define HQSYM_SENSOR_ROTATION_MATRIX 2

/** Run n_sim simulation ticks of dt_sim [s]; the controller (ctl, or the Lee baseline when lee is
 * not NULL; ctl must still be given: its law_params hold m and g for the plant) runs every
 * `every` ticks with setpoints[k][19]; meas_noise[k][10] (or NULL) is added to the measurement,
 * whose quaternion is renormalised, then sign-flipped by q_sign[k] (sensor 1) or replaced by
 * Shepperd's quaternion of its rotation matrix (sensor 2); kicks[tick][4] (or NULL) pre-multiplies
 * the vehicle's attitude. Returns the number of log rows, or -1 on bad arguments. */
int hqsym_sim_run(hqsym_controller_t *ctl, const hqsym_lee_params_t *lee, int32_t n_sim,
                  int32_t every, hqsym_real dt_sim, const hqsym_real *setpoints,
                  const hqsym_real *meas_noise, int32_t sensor, const hqsym_real *q_sign,
                  const hqsym_real *kicks, const hqsym_real b[3], const hqsym_real x0[10],
                  hqsym_real *log);

#endif

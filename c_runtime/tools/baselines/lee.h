/*
 * Baseline: the Lee-Leok-McClamroch geometric SE(3) tracking controller, as the Crazyflie firmware's
 * controller_lee.c does it (desired rates from the jerk, attitude error 1/2 vee(Rd^T R - R^T Rd)),
 * in the paper's frames (e3 down, thrust along -R e3) and on hqsym's setpoint and measurement
 * structs, so both controllers can be run and timed side by side. Not hybrid, not global: from near
 * 180 deg it unwinds or stalls, and noise near 180 deg makes it chatter (the comparison of issue 4).
 *
 * Two outputs: the rate-command variant (omega = R^T Rd omega_d - kR e_R) for rate-input models and
 * the firmware's torque output (M = -kR e_R - kw e_w + w x J w) for rigid-body models.
 */
#ifndef HQSYM_LEE_H
#define HQSYM_LEE_H

#include "hqsym_runtime.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    hqsym_real m;     /**< mass [kg] */
    hqsym_real g;     /**< gravity [m/s^2] */
    hqsym_real kx;    /**< position gain [N/m] */
    hqsym_real kv;    /**< velocity gain [N s/m] */
    hqsym_real kR;    /**< attitude gain: [1/s] (rate variant) or [N m] (torque variant) */
    hqsym_real kw;    /**< rate gain [N m s] (torque variant) */
    hqsym_real J[3];  /**< principal inertia [kg m^2] (torque variant) */
} hqsym_lee_params_t;

typedef struct {
    hqsym_real T;         /**< thrust [N] (>= 0) */
    hqsym_real omega[3];  /**< body-rate command [rad/s] (rate variant) */
    hqsym_real torque[3]; /**< body torque [N m] (torque variant) */
    hqsym_real eR[3];     /**< attitude error 1/2 vee(Rd^T R - R^T Rd) [-] */
} hqsym_lee_output_t;

/** m = 0.080 kg, g = 9.81, kx = 3 m, kv = 5 m (the hybrid law's kp, kv scaled by m), kR = 3,
 * kw = 0.0006 N m s, J = Crazyflie-like diag(1.4e-5, 1.4e-5, 2.2e-5) kg m^2. */
void hqsym_lee_params_default(hqsym_lee_params_t *p);

/** Rate-command variant. Returns HQSYM_ERR_NULL, HQSYM_ERR_SINGULAR (zero desired force or heading
 * parallel to it) or HQSYM_OK; inputs are not validated beyond that (a baseline, not a runtime). */
hqsym_status_t hqsym_lee_update_rate(const hqsym_lee_params_t *p, const hqsym_setpoint_t *sp,
                                     const hqsym_measurement_t *ms, hqsym_lee_output_t *out);

/** Torque variant; w_meas [rad/s] is the measured body rate. */
hqsym_status_t hqsym_lee_update_torque(const hqsym_lee_params_t *p, const hqsym_setpoint_t *sp,
                                       const hqsym_measurement_t *ms, const hqsym_real w_meas[3],
                                       hqsym_lee_output_t *out);

#ifdef __cplusplus
}
#endif

#endif

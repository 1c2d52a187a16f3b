/*
 * The Crazyflie firmware's out-of-tree controller entry points (CONFIG_CONTROLLER_OOT) on hqsym,
 * with the PARAM group "hqsym" (gains, options, mass, inertia, rate loop) and the LOG group
 * "hqsym" (h, eta1, jumps, status, fallback, kind, thrust, torques). Licence: MIT (NOTICE.md).
 *
 * The firmware passes no self pointer to a controller, so this file owns the one instance (as
 * controller_lee.c does); hqsym_cf_instance() returns it.
 */
#include "controller.h"
#include "hqsym_crazyflie.h"
#include "log.h"
#include "param.h"

static hqsym_cf_t g_hqsym;
static uint8_t g_hqsym_defaults_loaded = 0;

hqsym_cf_t *hqsym_cf_instance(void) {
    if (!g_hqsym_defaults_loaded) {
        hqsym_cf_defaults(&g_hqsym);
        g_hqsym_defaults_loaded = 1;
    }
    return &g_hqsym;
}

void controllerOutOfTreeInit(void) { (void)hqsym_cf_init(hqsym_cf_instance()); }

bool controllerOutOfTreeTest(void) { return hqsym_cf_test(hqsym_cf_instance()); }

void controllerOutOfTree(control_t *control, const setpoint_t *setpoint,
                         const sensorData_t *sensors, const state_t *state,
                         const stabilizerStep_t stabilizerStep) {
    hqsym_cf_update(hqsym_cf_instance(), control, setpoint, sensors, state, stabilizerStep);
}

/* Parameters: written by the param task; the next 500 Hz tick re-initialises with them and keeps
 * the state, or reverts a write that breaks a rule (hqsym.paramStatus = 2). */
PARAM_GROUP_START(hqsym)
PARAM_ADD(PARAM_FLOAT, mass, &g_hqsym.params.m)
PARAM_ADD(PARAM_FLOAT, kp, &g_hqsym.params.kp)
PARAM_ADD(PARAM_FLOAT, kv, &g_hqsym.params.kv)
PARAM_ADD(PARAM_FLOAT, L, &g_hqsym.params.L)
PARAM_ADD(PARAM_FLOAT, kV0, &g_hqsym.params.kV0)
PARAM_ADD(PARAM_FLOAT, kz, &g_hqsym.params.kz)
PARAM_ADD(PARAM_FLOAT, kq, &g_hqsym.params.kq)
PARAM_ADD(PARAM_FLOAT, kb1, &g_hqsym.params.kb1)
PARAM_ADD(PARAM_FLOAT, k, &g_hqsym.params.k)
PARAM_ADD(PARAM_FLOAT, K, &g_hqsym.params.K)
PARAM_ADD(PARAM_FLOAT, delta, &g_hqsym.params.delta)
PARAM_ADD(PARAM_FLOAT, zMax, &g_hqsym.params.z_max)
PARAM_ADD(PARAM_FLOAT, b1Max, &g_hqsym.params.b1_max)
PARAM_ADD(PARAM_FLOAT, bMax, &g_hqsym.params.b_max)
PARAM_ADD(PARAM_FLOAT, thrustMax, &g_hqsym.params.thrust_max)
PARAM_ADD(PARAM_FLOAT, rateMax, &g_hqsym.params.rate_max)
PARAM_ADD(PARAM_FLOAT, holdTime, &g_hqsym.params.hold_time)
PARAM_ADD(PARAM_FLOAT, staleTime, &g_hqsym.params.stale_time)
PARAM_ADD(PARAM_FLOAT, fbThrust, &g_hqsym.params.fallback_thrust_ratio)
PARAM_ADD(PARAM_FLOAT, Jxx, &g_hqsym.cf.J[0])
PARAM_ADD(PARAM_FLOAT, Jyy, &g_hqsym.cf.J[1])
PARAM_ADD(PARAM_FLOAT, Jzz, &g_hqsym.cf.J[2])
PARAM_ADD(PARAM_FLOAT, kwx, &g_hqsym.cf.kw[0])
PARAM_ADD(PARAM_FLOAT, kwy, &g_hqsym.cf.kw[1])
PARAM_ADD(PARAM_FLOAT, kwz, &g_hqsym.cf.kw[2])
PARAM_ADD(PARAM_FLOAT, h0, &g_hqsym.cf.h0)
PARAM_GROUP_STOP(hqsym)

LOG_GROUP_START(hqsym)
LOG_ADD(LOG_FLOAT, h, &g_hqsym.h)
LOG_ADD(LOG_FLOAT, eta1, &g_hqsym.eta1)
LOG_ADD(LOG_UINT32, jumps, &g_hqsym.jumps)
LOG_ADD(LOG_UINT8, status, &g_hqsym.status)
LOG_ADD(LOG_UINT8, fallback, &g_hqsym.fallback)
LOG_ADD(LOG_UINT8, kind, &g_hqsym.kind)
LOG_ADD(LOG_UINT8, paramStatus, &g_hqsym.param_status)
LOG_ADD(LOG_FLOAT, thrust, &g_hqsym.thrust)
LOG_ADD(LOG_FLOAT, torqueX, &g_hqsym.torque[0])
LOG_ADD(LOG_FLOAT, torqueY, &g_hqsym.torque[1])
LOG_ADD(LOG_FLOAT, torqueZ, &g_hqsym.torque[2])
LOG_GROUP_STOP(hqsym)

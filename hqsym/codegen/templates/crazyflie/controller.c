/*
 * The Crazyflie firmware's out-of-tree controller entry points (CONFIG_CONTROLLER_OOT) on hqsym,
 * with the PARAM group "@PREFIX@" (every law parameter, hqsym's runtime options and the adapter's
 * own parameters) and the LOG group "@PREFIX@". Licence: MIT.
 *
 * The firmware passes no self pointer to a controller, so this file owns the one instance (as
 * controller_lee.c does); hqsym_cf_instance() returns it.
 */
#include "controller.h"
#include "hqsym_crazyflie.h"
#include "log.h"
#include "param.h"

static hqsym_cf_t hqsym_cf_self;
static uint8_t hqsym_cf_loaded = 0;

hqsym_cf_t *hqsym_cf_instance(void) {
    if (!hqsym_cf_loaded) {
        hqsym_cf_defaults(&hqsym_cf_self);
        hqsym_cf_loaded = 1;
    }
    return &hqsym_cf_self;
}

void controllerOutOfTreeInit(void) { (void)hqsym_cf_init(hqsym_cf_instance()); }

bool controllerOutOfTreeTest(void) { return hqsym_cf_test(hqsym_cf_instance()); }

void controllerOutOfTree(control_t *control, const setpoint_t *setpoint,
                         const sensorData_t *sensors, const state_t *state,
                         const stabilizerStep_t stabilizerStep) {
    hqsym_cf_update(hqsym_cf_instance(), control, setpoint, sensors, state, stabilizerStep);
}

/* The param task writes the staged copy, then calls this; the next 500 Hz tick validates and
 * applies it (or reverts it: @PREFIX@.paramStatus = 2). */
static void hqsym_param_written(void) { hqsym_cf_params_written(&hqsym_cf_self); }

/* PARAM staging and apply: hold several writes and commit them as one set */
static void hqsym_staging_written(void) { hqsym_cf_staging_written(&hqsym_cf_self); }

static void hqsym_apply_written(void) { hqsym_cf_apply_written(&hqsym_cf_self); }

PARAM_GROUP_START(@PREFIX@)
@PARAM_ENTRIES@
PARAM_ADD_WITH_CALLBACK(PARAM_UINT8, staging, &hqsym_cf_self.staging, &hqsym_staging_written)
PARAM_ADD_WITH_CALLBACK(PARAM_UINT8, apply, &hqsym_cf_self.apply, &hqsym_apply_written)
PARAM_GROUP_STOP(@PREFIX@)

LOG_GROUP_START(@PREFIX@)
LOG_ADD(LOG_FLOAT, h, &hqsym_cf_self.h)
LOG_ADD(LOG_FLOAT, eta1, &hqsym_cf_self.eta1)
LOG_ADD(LOG_UINT32, jumps, &hqsym_cf_self.jumps)
LOG_ADD(LOG_UINT8, status, &hqsym_cf_self.status)
LOG_ADD(LOG_UINT8, fallback, &hqsym_cf_self.fallback)
LOG_ADD(LOG_UINT8, kind, &hqsym_cf_self.kind)
LOG_ADD(LOG_UINT8, faults, &hqsym_cf_self.faults)
LOG_ADD(LOG_UINT8, holdLatched, &hqsym_cf_self.hold_latched)
LOG_ADD(LOG_UINT32, holdRelatch, &hqsym_cf_self.n_hold_relatch)
LOG_ADD(LOG_UINT32, gyroFaults, &hqsym_cf_self.n_gyro_faults)
LOG_ADD(LOG_UINT32, gyroSaturated, &hqsym_cf_self.n_gyro_saturated)
LOG_ADD(LOG_UINT8, paramStatus, &hqsym_cf_self.param_status)
LOG_ADD(LOG_UINT32, paramRejects, &hqsym_cf_self.n_param_rejected)
LOG_ADD(LOG_UINT32, paramSets, &hqsym_cf_self.n_param_sets)
LOG_ADD(LOG_FLOAT, thrust, &hqsym_cf_self.thrust)
LOG_ADD(LOG_FLOAT, torqueX, &hqsym_cf_self.torque[0])
LOG_ADD(LOG_FLOAT, torqueY, &hqsym_cf_self.torque[1])
LOG_ADD(LOG_FLOAT, torqueZ, &hqsym_cf_self.torque[2])
LOG_GROUP_STOP(@PREFIX@)

/* Host stand-ins for the firmware's supervisor and Kalman core (cf_fw_host.h). Licence: MIT
 * (c_runtime/integrations/crazyflie/NOTICE.md). */
#include "cf_fw_host.h"

#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>

/* the firmware's declarations, so every stand-in has its exact signature; CMSIS's core header
 * casts integers to pointers (register addresses), math3d.h type-puns */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wint-to-pointer-cast"
#pragma GCC diagnostic ignored "-Wpointer-to-int-cast"
#pragma GCC diagnostic ignored "-Wunused-parameter"
#pragma GCC diagnostic ignored "-Wstrict-aliasing"
#pragma GCC diagnostic ignored "-Wabsolute-value"
#include "FreeRTOS.h"
#include "task.h"
#include "cfassert.h"
#include "planner.h"
#include "crtp_commander_high_level.h"
#include "crtp_supervisor.h"
#include "deck_supervisor.h"
#include "motors.h"
#pragma GCC diagnostic pop

static uint32_t g_tick;
static uint16_t g_ratio[NBR_OF_MOTORS];

void cf_host_set_tick(uint32_t tick) {
    g_tick = tick;
}

void cf_host_set_motor_ratios(const uint16_t ratio[4]) {
    int i;
    for (i = 0; i < NBR_OF_MOTORS; ++i) {
        g_ratio[i] = ratio[i];
    }
}

TickType_t xTaskGetTickCount(void) {
    return (TickType_t)g_tick;
}

uint16_t motorsGetRatio(uint32_t id) {
    return id < NBR_OF_MOTORS ? g_ratio[id] : 0;
}

bool crtpSupervisorIsEmergencyStopRequested(void) {
    return false;
}

uint32_t crtpSupervisorGetEmergencyStopWatchdogNotificationTick(void) {
    return 0;
}

bool deckSupervisorHasFault(void) {
    return false;
}

enum trajectory_state crtpCommanderHighLevelGetPlannerState(void) {
    return TRAJECTORY_STATE_DISABLED;
}

bool crtpCommanderHighLevelIsTrajectoryFinished(void) {
    return false;
}

void assertFail(char *exp, char *file, int line) {
    fprintf(stderr, "cf_peers: firmware ASSERT failed: %s (%s:%d)\n", exp, file, line);
    exit(3);
}

/*
 * Host stand-ins for what the firmware's supervisor (supervisor.c, supervisor_state_machine.c)
 * and Kalman core call outside themselves, for the peers SITL. Licence: MIT
 * (c_runtime/integrations/crazyflie/NOTICE.md). Every one is what the firmware returns in the
 * SITL's situation: the FreeRTOS tick count is the SITL's tick (configTICK_RATE_HZ = 1000, so
 * M2T is the identity), the motors' ratios are the PWM the SITL last set (motorsSetRatio after
 * powerDistributionCap), no emergency stop was requested and its watchdog never notified
 * (crtp_supervisor.c: 0), no deck fault, the high-level commander disabled (the setpoints are
 * full-state packets), and a firmware ASSERT stops the run with one line on stderr (exit 3).
 */
#ifndef CF_FW_HOST_H
#define CF_FW_HOST_H

#include <stdint.h>

/** The tick xTaskGetTickCount returns from now on. */
void cf_host_set_tick(uint32_t tick);
/** The PWM ratios motorsGetRatio returns from now on (M1..M4). */
void cf_host_set_motor_ratios(const uint16_t ratio[4]);

#endif

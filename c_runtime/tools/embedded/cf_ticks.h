/*
 * One recorded stabilizer tick of the Crazyflie replay (`hqsym embedded`): what the stabilizer
 * hands a controller, as HQSYM_CF_TICK_WORDS 32-bit words (floats as their bit patterns), so
 * the host recorder (cf_record.c) and the M4F replay image (cf_replay.c) share one layout:
 *
 *   0       the stabilizer step (tick, 1 kHz)
 *   1       setpoint.mode: x | y << 4 | z << 8 | roll << 12 | pitch << 16 | yaw << 20 |
 *           quat << 24 (stab_mode_t each)
 *   2       setpoint.thrust
 *   3..14   setpoint.position, velocity, acceleration, jerk (x, y, z each)
 *   15..18  setpoint.attitudeQuaternion {x, y, z, w}
 *   19..24  setpoint.attitude, attitudeRate (roll, pitch, yaw each) [deg, deg/s]
 *   25..30  state.position, velocity
 *   31..34  state.attitudeQuaternion {x, y, z, w}
 *   35..37  state.attitude (roll, pitch, yaw) [deg]
 *   38..40  sensors.gyro (x, y, z) [deg/s]
 *
 * Everything else of setpoint_t, state_t and sensorData_t is zero; the timestamps are the tick.
 * Licence: MIT.
 */
#ifndef HQSYM_CF_TICKS_H
#define HQSYM_CF_TICKS_H

#include <stdint.h>
#include <string.h>

#include "stabilizer_types.h"

#define HQSYM_CF_TICK_WORDS 41

static inline uint32_t hqsym_cf_tick_bits(float x) {
    uint32_t u;
    memcpy(&u, &x, sizeof(u));
    return u;
}

static inline float hqsym_cf_tick_value(uint32_t u) {
    float x;
    memcpy(&x, &u, sizeof(x));
    return x;
}

static inline void hqsym_cf_tick_put3(uint32_t *w, float x, float y, float z) {
    w[0] = hqsym_cf_tick_bits(x);
    w[1] = hqsym_cf_tick_bits(y);
    w[2] = hqsym_cf_tick_bits(z);
}

/* the words of one tick */
static inline void hqsym_cf_tick_encode(uint32_t tick, const setpoint_t *sp, const state_t *st,
                                        const sensorData_t *sn, uint32_t w[HQSYM_CF_TICK_WORDS]) {
    const setpoint_mode_t *m = &sp->mode;
    w[0] = tick;
    w[1] = (uint32_t)m->x | (uint32_t)m->y << 4 | (uint32_t)m->z << 8 | (uint32_t)m->roll << 12 |
           (uint32_t)m->pitch << 16 | (uint32_t)m->yaw << 20 | (uint32_t)m->quat << 24;
    w[2] = hqsym_cf_tick_bits(sp->thrust);
    hqsym_cf_tick_put3(w + 3, sp->position.x, sp->position.y, sp->position.z);
    hqsym_cf_tick_put3(w + 6, sp->velocity.x, sp->velocity.y, sp->velocity.z);
    hqsym_cf_tick_put3(w + 9, sp->acceleration.x, sp->acceleration.y, sp->acceleration.z);
    hqsym_cf_tick_put3(w + 12, sp->jerk.x, sp->jerk.y, sp->jerk.z);
    hqsym_cf_tick_put3(w + 15, sp->attitudeQuaternion.x, sp->attitudeQuaternion.y,
                       sp->attitudeQuaternion.z);
    w[18] = hqsym_cf_tick_bits(sp->attitudeQuaternion.w);
    hqsym_cf_tick_put3(w + 19, sp->attitude.roll, sp->attitude.pitch, sp->attitude.yaw);
    hqsym_cf_tick_put3(w + 22, sp->attitudeRate.roll, sp->attitudeRate.pitch,
                       sp->attitudeRate.yaw);
    hqsym_cf_tick_put3(w + 25, st->position.x, st->position.y, st->position.z);
    hqsym_cf_tick_put3(w + 28, st->velocity.x, st->velocity.y, st->velocity.z);
    hqsym_cf_tick_put3(w + 31, st->attitudeQuaternion.x, st->attitudeQuaternion.y,
                       st->attitudeQuaternion.z);
    w[34] = hqsym_cf_tick_bits(st->attitudeQuaternion.w);
    hqsym_cf_tick_put3(w + 35, st->attitude.roll, st->attitude.pitch, st->attitude.yaw);
    hqsym_cf_tick_put3(w + 38, sn->gyro.x, sn->gyro.y, sn->gyro.z);
}

/* setpoint_t, state_t and sensorData_t from the words of one tick; returns the tick */
static inline uint32_t hqsym_cf_tick_decode(const uint32_t w[HQSYM_CF_TICK_WORDS],
                                            setpoint_t *sp, state_t *st, sensorData_t *sn) {
    const uint32_t tick = w[0];
    memset(sp, 0, sizeof(*sp));
    memset(st, 0, sizeof(*st));
    memset(sn, 0, sizeof(*sn));
    sp->timestamp = tick;
    sp->mode.x = (stab_mode_t)(w[1] & 0xFu);
    sp->mode.y = (stab_mode_t)((w[1] >> 4) & 0xFu);
    sp->mode.z = (stab_mode_t)((w[1] >> 8) & 0xFu);
    sp->mode.roll = (stab_mode_t)((w[1] >> 12) & 0xFu);
    sp->mode.pitch = (stab_mode_t)((w[1] >> 16) & 0xFu);
    sp->mode.yaw = (stab_mode_t)((w[1] >> 20) & 0xFu);
    sp->mode.quat = (stab_mode_t)((w[1] >> 24) & 0xFu);
    sp->thrust = hqsym_cf_tick_value(w[2]);
    sp->position.x = hqsym_cf_tick_value(w[3]);
    sp->position.y = hqsym_cf_tick_value(w[4]);
    sp->position.z = hqsym_cf_tick_value(w[5]);
    sp->velocity.x = hqsym_cf_tick_value(w[6]);
    sp->velocity.y = hqsym_cf_tick_value(w[7]);
    sp->velocity.z = hqsym_cf_tick_value(w[8]);
    sp->acceleration.x = hqsym_cf_tick_value(w[9]);
    sp->acceleration.y = hqsym_cf_tick_value(w[10]);
    sp->acceleration.z = hqsym_cf_tick_value(w[11]);
    sp->jerk.x = hqsym_cf_tick_value(w[12]);
    sp->jerk.y = hqsym_cf_tick_value(w[13]);
    sp->jerk.z = hqsym_cf_tick_value(w[14]);
    sp->attitudeQuaternion.x = hqsym_cf_tick_value(w[15]);
    sp->attitudeQuaternion.y = hqsym_cf_tick_value(w[16]);
    sp->attitudeQuaternion.z = hqsym_cf_tick_value(w[17]);
    sp->attitudeQuaternion.w = hqsym_cf_tick_value(w[18]);
    sp->attitude.roll = hqsym_cf_tick_value(w[19]);
    sp->attitude.pitch = hqsym_cf_tick_value(w[20]);
    sp->attitude.yaw = hqsym_cf_tick_value(w[21]);
    sp->attitudeRate.roll = hqsym_cf_tick_value(w[22]);
    sp->attitudeRate.pitch = hqsym_cf_tick_value(w[23]);
    sp->attitudeRate.yaw = hqsym_cf_tick_value(w[24]);
    st->position.timestamp = st->velocity.timestamp = st->attitude.timestamp = tick;
    st->position.x = hqsym_cf_tick_value(w[25]);
    st->position.y = hqsym_cf_tick_value(w[26]);
    st->position.z = hqsym_cf_tick_value(w[27]);
    st->velocity.x = hqsym_cf_tick_value(w[28]);
    st->velocity.y = hqsym_cf_tick_value(w[29]);
    st->velocity.z = hqsym_cf_tick_value(w[30]);
    st->attitudeQuaternion.x = hqsym_cf_tick_value(w[31]);
    st->attitudeQuaternion.y = hqsym_cf_tick_value(w[32]);
    st->attitudeQuaternion.z = hqsym_cf_tick_value(w[33]);
    st->attitudeQuaternion.w = hqsym_cf_tick_value(w[34]);
    st->attitude.roll = hqsym_cf_tick_value(w[35]);
    st->attitude.pitch = hqsym_cf_tick_value(w[36]);
    st->attitude.yaw = hqsym_cf_tick_value(w[37]);
    sn->gyro.x = hqsym_cf_tick_value(w[38]);
    sn->gyro.y = hqsym_cf_tick_value(w[39]);
    sn->gyro.z = hqsym_cf_tick_value(w[40]);
    return tick;
}

#endif /* HQSYM_CF_TICKS_H */

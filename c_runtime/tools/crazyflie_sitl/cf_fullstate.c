/* The full-state setpoint packet: see cf_fullstate.h.
 * Licence: MIT (c_runtime/integrations/crazyflie/NOTICE.md). */
#include "cf_fullstate.h"

#include <math.h>
#include <string.h>

#include "quatcompress.h" /* the firmware's quatdecompress (MIT, J. A. Preiss), from its checkout */

#define SQRT1_2 0.70710678118654752440
#define MAG_MAX 511 /* 9 bits */

static int16_t to_int16(double value, int *bad) {
    double r;
    if (!isfinite(value)) {
        ++*bad;
        return 0;
    }
    r = round(value * 1000.0);
    if (r > 32767.0 || r < -32768.0) {
        ++*bad;
        return r > 0 ? INT16_MAX : INT16_MIN;
    }
    return (int16_t)r;
}

uint32_t hqsym_cf_quat_compress(const double q_xyzw[4]) {
    double q[4], n = 0.0;
    uint32_t comp;
    int i, largest = 0;
    for (i = 0; i < 4; ++i) {
        n += q_xyzw[i] * q_xyzw[i];
    }
    n = sqrt(n);
    if (!(n > 0.0) || !isfinite(n)) {
        return 3u << 30; /* the identity: w = 1, the rest 0 */
    }
    for (i = 0; i < 4; ++i) {
        q[i] = q_xyzw[i] / n;
        if (fabs(q[i]) > fabs(q[largest])) {
            largest = i;
        }
    }
    if (q[largest] < 0.0) { /* -q is the same rotation: the decoder takes the largest positive */
        for (i = 0; i < 4; ++i) {
            q[i] = -q[i];
        }
    }
    comp = (uint32_t)largest;
    for (i = 0; i < 4; ++i) {
        if (i != largest) {
            long mag = lround(MAG_MAX * fabs(q[i]) / SQRT1_2);
            if (mag > MAG_MAX) {
                mag = MAG_MAX;
            }
            comp = (comp << 10) | ((uint32_t)(q[i] < 0.0) << 9) | (uint32_t)mag;
        }
    }
    return comp;
}

int hqsym_cf_fullstate_encode(const double p[3], const double v[3], const double a[3],
                              const double q_xyzw[4], const double rates[3],
                              hqsym_cf_fullstate_t *out) {
    int bad = 0;
    out->x = to_int16(p[0], &bad);
    out->y = to_int16(p[1], &bad);
    out->z = to_int16(p[2], &bad);
    out->vx = to_int16(v[0], &bad);
    out->vy = to_int16(v[1], &bad);
    out->vz = to_int16(v[2], &bad);
    out->ax = to_int16(a[0], &bad);
    out->ay = to_int16(a[1], &bad);
    out->az = to_int16(a[2], &bad);
    out->quat = hqsym_cf_quat_compress(q_xyzw);
    out->rate_roll = to_int16(rates[0], &bad);
    out->rate_pitch = to_int16(rates[1], &bad);
    out->rate_yaw = to_int16(rates[2], &bad);
    return bad;
}

static void put16(uint8_t *b, int16_t v) {
    const uint16_t u = (uint16_t)v;
    b[0] = (uint8_t)(u & 0xffu);
    b[1] = (uint8_t)(u >> 8);
}

static int16_t get16(const uint8_t *b) {
    return (int16_t)(uint16_t)((uint16_t)b[0] | (uint16_t)((uint16_t)b[1] << 8));
}

void hqsym_cf_fullstate_pack(const hqsym_cf_fullstate_t *pk,
                             uint8_t bytes[HQSYM_CF_FULLSTATE_BYTES]) {
    const int16_t head[9] = {pk->x, pk->y, pk->z, pk->vx, pk->vy, pk->vz, pk->ax, pk->ay, pk->az};
    const int16_t tail[3] = {pk->rate_roll, pk->rate_pitch, pk->rate_yaw};
    int i;
    for (i = 0; i < 9; ++i) {
        put16(bytes + 2 * i, head[i]);
    }
    for (i = 0; i < 4; ++i) {
        bytes[18 + i] = (uint8_t)((pk->quat >> (8 * i)) & 0xffu);
    }
    for (i = 0; i < 3; ++i) {
        put16(bytes + 22 + 2 * i, tail[i]);
    }
}

void hqsym_cf_fullstate_decode(const uint8_t bytes[HQSYM_CF_FULLSTATE_BYTES], setpoint_t *sp) {
    /* fullStateDecoder, operation for operation (float32) */
    const float millirad2deg = 180.0f / ((float)M_PI * 1000.0f);
    uint32_t quat = 0;
    float q[4];
    int i;
    memset(sp, 0, sizeof(*sp));
    sp->mode.x = modeAbs;
    sp->position.x = get16(bytes + 0) / 1000.0f;
    sp->velocity.x = get16(bytes + 6) / 1000.0f;
    sp->acceleration.x = get16(bytes + 12) / 1000.0f;
    sp->jerk.x = 0.0f;
    sp->mode.y = modeAbs;
    sp->position.y = get16(bytes + 2) / 1000.0f;
    sp->velocity.y = get16(bytes + 8) / 1000.0f;
    sp->acceleration.y = get16(bytes + 14) / 1000.0f;
    sp->jerk.y = 0.0f;
    sp->mode.z = modeAbs;
    sp->position.z = get16(bytes + 4) / 1000.0f;
    sp->velocity.z = get16(bytes + 10) / 1000.0f;
    sp->acceleration.z = get16(bytes + 16) / 1000.0f;
    sp->jerk.z = 0.0f;
    sp->attitudeRate.roll = millirad2deg * get16(bytes + 22);
    sp->attitudeRate.pitch = millirad2deg * get16(bytes + 24);
    sp->attitudeRate.yaw = millirad2deg * get16(bytes + 26);
    for (i = 0; i < 4; ++i) {
        quat |= (uint32_t)bytes[18 + i] << (8 * i);
    }
    /* the firmware decompresses into &attitudeQuaternion.q0, i.e. {x, y, z, w} in order */
    quatdecompress(quat, q);
    sp->attitudeQuaternion.x = q[0];
    sp->attitudeQuaternion.y = q[1];
    sp->attitudeQuaternion.z = q[2];
    sp->attitudeQuaternion.w = q[3];
    sp->mode.quat = modeAbs;
    sp->mode.roll = modeDisable;
    sp->mode.pitch = modeDisable;
    sp->mode.yaw = modeDisable;
}

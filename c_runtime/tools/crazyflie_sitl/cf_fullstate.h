/*
 * The commander's full-state setpoint packet, the one place hqsym encodes it: what a ground
 * station sends (int16 position [mm], velocity [mm/s], acceleration [mm/s^2], a 32-bit compressed
 * quaternion, int16 body rates [mrad/s]) and what the firmware's commander makes of it
 * (fullStateDecoder of src/modules/src/crtp_commander_generic.c, reproduced here, not compiled:
 * it needs the CRTP stack). Host tool for the SITL;
 * licence MIT (c_runtime/integrations/crazyflie/NOTICE.md).
 *
 * Encoding: each value is multiplied by 1000 and rounded to the nearest integer (halves away from
 * zero), then saturated to the int16 range; the quaternion {x, y, z, w} is normalised and
 * compressed as quatcompress.h's decoder expects it: bits 31-30 the index of the component of
 * largest magnitude (made positive by negating the quaternion if needed, the same rotation),
 * then for each other component in index order 10 bits: a sign bit and a 9-bit magnitude
 * round(511 |q_i| / sqrt(1/2)). The payload is the firmware's packed little-endian struct
 * (28 bytes after the CRTP type byte).
 */
#ifndef HQSYM_CF_FULLSTATE_H
#define HQSYM_CF_FULLSTATE_H

#include <stdint.h>

#include "stabilizer_types.h"

/** Payload bytes of a full-state packet (struct fullStatePacket_s, packed). */
#define HQSYM_CF_FULLSTATE_BYTES 28

/** The fields of a full-state packet. */
typedef struct {
    int16_t x, y, z;                         /**< position [mm] */
    int16_t vx, vy, vz;                      /**< velocity [mm/s] */
    int16_t ax, ay, az;                      /**< acceleration [mm/s^2] */
    uint32_t quat;                           /**< compressed attitude (quatcompress.h) */
    int16_t rate_roll, rate_pitch, rate_yaw; /**< body rates [mrad/s] */
} hqsym_cf_fullstate_t;

/** The compressed form of the attitude q = {x, y, z, w} (any non-zero norm; see the file
 * comment). A zero or non-finite quaternion gives the identity's code. */
uint32_t hqsym_cf_quat_compress(const double q_xyzw[4]);

/** Encode a setpoint: p [m], v [m/s], a [m/s^2], q {x, y, z, w}, rates [rad/s] (body), all in
 * the firmware's frames. Returns the number of fields that were saturated or not finite (those
 * are written as the nearest int16, or 0 when not finite). */
int hqsym_cf_fullstate_encode(const double p[3], const double v[3], const double a[3],
                              const double q_xyzw[4], const double rates[3],
                              hqsym_cf_fullstate_t *out);

/** The packet's payload as sent: the packed struct, little-endian. */
void hqsym_cf_fullstate_pack(const hqsym_cf_fullstate_t *pk,
                             uint8_t bytes[HQSYM_CF_FULLSTATE_BYTES]);

/** The firmware's commander on a received payload: the setpoint cleared to zero (as
 * crtp_commander_generic.c does before every decoder), then fullStateDecoder: modes x, y, z and
 * quat absolute, roll, pitch and yaw disabled, position/velocity/acceleration in SI units, jerk 0,
 * the quaternion through the firmware's own quatdecompress (quatcompress.h), rates in deg/s. */
void hqsym_cf_fullstate_decode(const uint8_t bytes[HQSYM_CF_FULLSTATE_BYTES], setpoint_t *sp);

#endif /* HQSYM_CF_FULLSTATE_H */

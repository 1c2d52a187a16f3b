/* Rotation matrix of a unit quaternion (scalar first), R(q) = I + 2 eta S(eps) + 2 S(eps)^2:
 * the small helper the baselines and the batch simulator share (header-only). */
#ifndef HQSYM_ROTATION_H
#define HQSYM_ROTATION_H

#include "hqsym_runtime.h"

/** R[i][j] of the unit quaternion q = [w, x, y, z] (maps body to world). */
static inline void hqsym_quat_rot(const hqsym_real q[4], hqsym_real R[3][3]) {
    const hqsym_real w = q[0], x = q[1], y = q[2], z = q[3];
    R[0][0] = 1 - 2 * (y * y + z * z);
    R[0][1] = 2 * (x * y - w * z);
    R[0][2] = 2 * (x * z + w * y);
    R[1][0] = 2 * (x * y + w * z);
    R[1][1] = 1 - 2 * (x * x + z * z);
    R[1][2] = 2 * (y * z - w * x);
    R[2][0] = 2 * (x * z - w * y);
    R[2][1] = 2 * (y * z + w * x);
    R[2][2] = 1 - 2 * (x * x + y * y);
}

#endif

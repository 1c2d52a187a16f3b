/*
 * The firmware's extended Kalman filter (src/modules/src/kalman_core/, compiled from
 * CRAZYFLIE_FIRMWARE_DIR) driven as src/modules/src/estimator/estimator_kalman.c drives it, for
 * the peers SITL. Licence: MIT (c_runtime/integrations/crazyflie/NOTICE.md); the firmware's
 * objects it calls are GPL-3.0.
 *
 * One round per 1 kHz tick, as kalmanTask runs once per stabilizer tick (nowMs = the tick):
 *   reset (estimatorKalmanInit) when the last round left the state out of bounds
 *   (kalmanSupervisorIsStateWithinBounds: |position| > 100 m or |body velocity| > 10 m/s);
 *   predict (kalmanCorePredict) on the sub-sampled IMU when nowMs >= the next prediction, every
 *   1000 / PREDICT_RATE = 10 ms; kalmanCoreAddProcessNoise every round; the queued measurements
 *   (this tick's gyro [deg/s] and accelerometer [G] into the sub-samplers, which convert them to
 *   rad/s and m/s^2, and the motion-capture position, kalmanCoreUpdateWithPosition with the
 *   firmware's default extPosStdDev = 0.01 m); kalmanCoreFinalize; the bounds check;
 *   kalmanCoreExternalizeState into the state the stabilizer copies at its next tick.
 * Parameters: kalmanCoreDefaultParams (the firmware's defaults: attitude reversion 0.001, no
 * deck turns it off), with initialX/Y/Z and initialYaw set to the true start, as a
 * motion-capture user sets them. The start: kalmanCoreInit (level, at initialYaw: the firmware's
 * own), or, for start_true, the true attitude written into its q and R afterwards (a filter
 * that had converged before t = 0; its initialQuaternion, which the reversion pulls towards when
 * not flying, stays the level one). The initial covariance is the firmware's in both.
 * No malloc.
 */
#ifndef CF_KALMAN_H
#define CF_KALMAN_H

#include <stdbool.h>
#include <stdint.h>

/* the firmware's headers: cf_math.h casts a pointer to uint32_t in an alignment assert */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpointer-to-int-cast"
#include "axis3fSubSampler.h"
#include "kalman_core.h"
#pragma GCC diagnostic pop
#include "stabilizer_types.h"

#define CF_KALMAN_MOCAP_STD 0.01f /* crtp_localization_service.c: extPosStdDev [m] */

typedef struct {
    kalmanCoreData_t core;
    kalmanCoreParams_t params;
    Axis3fSubSampler_t acc_sub, gyro_sub;
    Axis3f acc_latest, gyro_latest;
    uint32_t next_prediction_ms;
    bool reset_pending;
    long resets;       /**< estimatorKalmanInit calls after the first (out of bounds) */
    state_t external;  /**< taskEstimatorState: what the stabilizer copies */
} cf_kalman_t;

/** Initialise at now_ms with the true start p [m] (world), q (w, x, y, z) and its yaw [rad];
 * start_true: the filter's attitude is q, else level at that yaw. acc [G] (body) is the
 * accelerometer of the start, for the first externalised state.acc. */
void cf_kalman_init(cf_kalman_t *k, const double p[3], const double q[4], double yaw,
                    int start_true, const float acc[3], uint32_t now_ms);

/** One round of kalmanTask at now_ms: flying (supervisorIsFlying), this tick's gyro [deg/s] and
 * acc [G], and a motion-capture position [m] when one arrived (NULL otherwise). */
void cf_kalman_round(cf_kalman_t *k, uint32_t now_ms, bool flying, const float gyro[3],
                     const float acc[3], const float *mocap);

/** The filter's own attitude standard deviation [rad]: sqrt of the trace of the attitude-error
 * covariance (P of D0, D1, D2), comparable to the angle between the estimate and the truth. */
double cf_kalman_att_std(const cf_kalman_t *k);

#endif

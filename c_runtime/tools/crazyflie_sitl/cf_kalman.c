/* The firmware's Kalman filter driven as estimator_kalman.c drives it (cf_kalman.h). Licence:
 * MIT (c_runtime/integrations/crazyflie/NOTICE.md). */
#include "cf_kalman.h"

#include <math.h>
#include <string.h>

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpointer-to-int-cast"
#include "kalman_supervisor.h"
#include "mm_position.h"
#pragma GCC diagnostic pop
#include "physicalConstants.h"

#define PREDICT_RATE_HZ 100u /* estimator_kalman.c: PREDICT_RATE = RATE_100_HZ */
#define PREDICTION_INTERVAL_MS (1000u / PREDICT_RATE_HZ)

/* estimatorKalmanInit: the sub-samplers (to m/s^2 and rad/s) and kalmanCoreInit */
static void kalman_init(cf_kalman_t *k, uint32_t now_ms) {
    axis3fSubSamplerInit(&k->acc_sub, GRAVITY_MAGNITUDE);
    axis3fSubSamplerInit(&k->gyro_sub, DEG_TO_RAD);
    kalmanCoreInit(&k->core, &k->params, now_ms);
}

void cf_kalman_init(cf_kalman_t *k, const double p[3], const double q[4], double yaw,
                    int start_true, const float acc[3], uint32_t now_ms) {
    memset(k, 0, sizeof(*k));
    kalmanCoreDefaultParams(&k->params);
    k->params.initialX = (float)p[0];
    k->params.initialY = (float)p[1];
    k->params.initialZ = (float)p[2];
    k->params.initialYaw = (float)yaw;
    kalman_init(k, now_ms);
    if (start_true) {
        const float w = (float)q[0], x = (float)q[1], y = (float)q[2], z = (float)q[3];
        k->core.q[0] = w;
        k->core.q[1] = x;
        k->core.q[2] = y;
        k->core.q[3] = z;
        /* body to world, as kalmanCoreFinalize writes R from q */
        k->core.R[0][0] = w * w + x * x - y * y - z * z;
        k->core.R[0][1] = 2 * x * y - 2 * w * z;
        k->core.R[0][2] = 2 * x * z + 2 * w * y;
        k->core.R[1][0] = 2 * x * y + 2 * w * z;
        k->core.R[1][1] = w * w - x * x + y * y - z * z;
        k->core.R[1][2] = 2 * y * z - 2 * w * x;
        k->core.R[2][0] = 2 * x * z - 2 * w * y;
        k->core.R[2][1] = 2 * y * z + 2 * w * x;
        k->core.R[2][2] = w * w - x * x - y * y + z * z;
    }
    k->next_prediction_ms = now_ms;
    k->acc_latest.x = acc[0];
    k->acc_latest.y = acc[1];
    k->acc_latest.z = acc[2];
    kalmanCoreExternalizeState(&k->core, &k->external, &k->acc_latest);
}

void cf_kalman_round(cf_kalman_t *k, uint32_t now_ms, bool flying, const float gyro[3],
                     const float acc[3], const float *mocap) {
    Axis3f g, a;
    if (k->reset_pending) {
        kalman_init(k, now_ms);
        k->reset_pending = false;
        ++k->resets;
    }
    if (now_ms >= k->next_prediction_ms) {
        axis3fSubSamplerFinalize(&k->acc_sub);
        axis3fSubSamplerFinalize(&k->gyro_sub);
        kalmanCorePredict(&k->core, &k->params, &k->acc_sub.subSample, &k->gyro_sub.subSample,
                          now_ms, flying);
        k->next_prediction_ms = now_ms + PREDICTION_INTERVAL_MS;
    }
    kalmanCoreAddProcessNoise(&k->core, &k->params, now_ms);
    /* updateQueuedMeasurements, in the order the sensors task and the radio enqueue them */
    g.x = gyro[0];
    g.y = gyro[1];
    g.z = gyro[2];
    a.x = acc[0];
    a.y = acc[1];
    a.z = acc[2];
    axis3fSubSamplerAccumulate(&k->gyro_sub, &g);
    k->gyro_latest = g;
    axis3fSubSamplerAccumulate(&k->acc_sub, &a);
    k->acc_latest = a;
    if (mocap != NULL) {
        positionMeasurement_t m;
        memset(&m, 0, sizeof(m));
        m.x = mocap[0];
        m.y = mocap[1];
        m.z = mocap[2];
        m.stdDev = CF_KALMAN_MOCAP_STD;
        m.source = MeasurementSourceLocationService;
        kalmanCoreUpdateWithPosition(&k->core, &m);
    }
    (void)kalmanCoreFinalize(&k->core);
    if (!kalmanSupervisorIsStateWithinBounds(&k->core)) {
        k->reset_pending = true;
    }
    kalmanCoreExternalizeState(&k->core, &k->external, &k->acc_latest);
}

double cf_kalman_att_std(const cf_kalman_t *k) {
    const double v = (double)k->core.P[KC_STATE_D0][KC_STATE_D0] +
                     (double)k->core.P[KC_STATE_D1][KC_STATE_D1] +
                     (double)k->core.P[KC_STATE_D2][KC_STATE_D2];
    return sqrt(v);
}

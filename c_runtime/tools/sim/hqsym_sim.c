/*
 * Batch closed-loop simulation in C (the loop of hqsym/sim.py without Python in it): the vehicle
 * model (2) by the generated RK4 step at the simulation rate, the controller (hybrid runtime or
 * the Lee baseline) every `every` ticks with sample-and-hold, attitude kicks, a constant
 * disturbance, and a sensor (additive noise, renormalised quaternion, optional sign flips or
 * quaternion-from-rotation-matrix by Shepperd's method). Not part of the firmware library.
 */
#include "hqsym_sim.h"

#include "rotation.h"

#include <math.h>
#include <string.h>

#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
#define SIM_PLANT hqsym_plant_step_f32
#define S_SQRT sqrtf
#else
#include "hqsym_generated.h"
#define SIM_PLANT hqsym_plant_step
#define S_SQRT sqrt
#endif

typedef hqsym_real real;

static void qmul(const real *a, const real *b, real *c) {
    c[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    c[1] = a[0] * b[1] + b[0] * a[1] + a[2] * b[3] - a[3] * b[2];
    c[2] = a[0] * b[2] + b[0] * a[2] + a[3] * b[1] - a[1] * b[3];
    c[3] = a[0] * b[3] + b[0] * a[3] + a[1] * b[2] - a[2] * b[1];
}

/* the quaternion a rotation-matrix sensor reports: Shepperd's branch of R(q) */
static void shepperd_of(const real *q, real *out) {
    real R[3][3], piv[4], s, n;
    int k = 0, i;
    hqsym_quat_rot(q, R);
    piv[0] = R[0][0] + R[1][1] + R[2][2];
    piv[1] = R[0][0];
    piv[2] = R[1][1];
    piv[3] = R[2][2];
    for (i = 1; i < 4; ++i) {
        if (piv[i] > piv[k]) {
            k = i;
        }
    }
    if (k == 0) {
        s = 2 * S_SQRT(1 + piv[0]);
        out[0] = s / 4;
        out[1] = (R[2][1] - R[1][2]) / s;
        out[2] = (R[0][2] - R[2][0]) / s;
        out[3] = (R[1][0] - R[0][1]) / s;
    } else if (k == 1) {
        s = 2 * S_SQRT(1 + R[0][0] - R[1][1] - R[2][2]);
        out[0] = (R[2][1] - R[1][2]) / s;
        out[1] = s / 4;
        out[2] = (R[0][1] + R[1][0]) / s;
        out[3] = (R[0][2] + R[2][0]) / s;
    } else if (k == 2) {
        s = 2 * S_SQRT(1 - R[0][0] + R[1][1] - R[2][2]);
        out[0] = (R[0][2] - R[2][0]) / s;
        out[1] = (R[0][1] + R[1][0]) / s;
        out[2] = s / 4;
        out[3] = (R[1][2] + R[2][1]) / s;
    } else {
        s = 2 * S_SQRT(1 - R[0][0] - R[1][1] + R[2][2]);
        out[0] = (R[1][0] - R[0][1]) / s;
        out[1] = (R[0][2] + R[2][0]) / s;
        out[2] = (R[1][2] + R[2][1]) / s;
        out[3] = s / 4;
    }
    n = S_SQRT(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3]);
    for (i = 0; i < 4; ++i) {
        out[i] /= n;
    }
}

int hqsym_sim_run(hqsym_controller_t *ctl, const hqsym_lee_params_t *lee, int32_t n_sim,
                  int32_t every, hqsym_real dt_sim, const hqsym_real *setpoints,
                  const hqsym_real *meas_noise, int32_t sensor, const hqsym_real *q_sign,
                  const hqsym_real *kicks, const hqsym_real b[3], const hqsym_real x0[10],
                  hqsym_real *log) {
    real x[10], xn[10], u[4] = {0, 0, 0, 0}, dt_ctl;
    const real *arg[5];
    real *res[1];
    int32_t tick, k = 0;
    int i;
    if ((ctl == NULL && lee == NULL) || setpoints == NULL || b == NULL || x0 == NULL ||
        log == NULL || n_sim <= 0 || every <= 0 || !(dt_sim > 0)) {
        return -1;
    }
    dt_ctl = dt_sim * (real)every;
    memcpy(x, x0, sizeof(x));
    for (tick = 0; tick < n_sim; ++tick) {
        if (kicks != NULL) {
            const real *kq = kicks + 4 * (size_t)tick;
            if (kq[0] != 1) {
                real q[4];
                qmul(kq, x + 6, q);
                memcpy(x + 6, q, sizeof(q));
            }
        }
        if (tick % every == 0) {
            hqsym_setpoint_t sp;
            hqsym_measurement_t ms;
            real *row = log + (size_t)k * HQSYM_SIM_LOG_WIDTH;
            real n = 0;
            memcpy(&sp, setpoints + (size_t)k * 19, sizeof(sp));
            memcpy(&ms, x, sizeof(ms));
            if (meas_noise != NULL) {
                for (i = 0; i < 10; ++i) {
                    ((real *)&ms)[i] += meas_noise[(size_t)k * 10 + (size_t)i];
                }
            }
            for (i = 0; i < 4; ++i) {
                n += ms.q[i] * ms.q[i];
            }
            n = S_SQRT(n);
            for (i = 0; i < 4; ++i) {
                ms.q[i] /= n; /* an estimator reports a unit quaternion */
            }
            if (sensor == HQSYM_SENSOR_ROTATION_MATRIX) {
                real q[4];
                shepperd_of(ms.q, q);
                memcpy(ms.q, q, sizeof(q));
            } else if (sensor == HQSYM_SENSOR_RANDOM_SIGN && q_sign != NULL) {
                for (i = 0; i < 4; ++i) {
                    ms.q[i] *= q_sign[k];
                }
            }
            row[0] = (real)tick * dt_sim;
            memcpy(row + 1, x, sizeof(x));
            if (lee != NULL) {
                hqsym_lee_output_t lo;
                int st = (int)hqsym_lee_update_rate(lee, &sp, &ms, &lo);
                u[0] = lo.T;
                memcpy(u + 1, lo.omega, 3 * sizeof(real));
                row[15] = 0;
                row[16] = 1;
                row[17] = 0;
                row[18] = (real)st;
                row[19] = 0;
                memset(row + 20, 0, 6 * sizeof(real));
            } else {
                hqsym_output_t out;
                int st = (int)hqsym_update(ctl, &sp, &ms, dt_ctl, &out);
                u[0] = out.T;
                memcpy(u + 1, out.omega, 3 * sizeof(real));
                row[15] = out.eta1;
                row[16] = out.h;
                row[17] = (real)out.jump_count;
                row[18] = (real)st;
                row[19] = (real)out.fallback;
                memcpy(row + 20, ctl->state.z, 3 * sizeof(real));
                memcpy(row + 23, ctl->state.b1, 3 * sizeof(real));
            }
            memcpy(row + 11, u, sizeof(u));
            ++k;
        }
        arg[0] = x;
        arg[1] = u;
        arg[2] = b;
        arg[3] = ctl != NULL ? ctl->law_params : NULL;
        arg[4] = &dt_sim;
        res[0] = xn;
        if (arg[3] == NULL) {
            return -1;
        }
        (void)SIM_PLANT(arg, res);
        memcpy(x, xn, sizeof(x));
    }
    return k;
}

/* The consumer example: hover from 10 cm off and 30 deg of yaw, the controller at 500 Hz on a
 * rate-model plant (p' = v, v' = -R(q) e3 T/m + g e3, q' = q (0, omega) / 2; e3 down). Prints
 * the final errors; exits 0 when every call returned HQSYM_OK and the error fell below 1 cm. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hqsym_runtime.h"

typedef hqsym_real real;

static void step_plant(real p[3], real v[3], real q[4], real T, const real w[3], real m, real g,
                       real dt) {
    /* third column of R(q), scalar-first q: the body z axis in world coordinates */
    const real r13 = 2 * (q[1] * q[3] + q[0] * q[2]);
    const real r23 = 2 * (q[2] * q[3] - q[0] * q[1]);
    const real r33 = 1 - 2 * (q[1] * q[1] + q[2] * q[2]);
    real dq[4], n;
    int i;
    v[0] += dt * (-r13 * T / m);
    v[1] += dt * (-r23 * T / m);
    v[2] += dt * (-r33 * T / m + g);
    for (i = 0; i < 3; ++i) {
        p[i] += dt * v[i];
    }
    dq[0] = -(q[1] * w[0] + q[2] * w[1] + q[3] * w[2]) / 2;
    dq[1] = (q[0] * w[0] + q[2] * w[2] - q[3] * w[1]) / 2;
    dq[2] = (q[0] * w[1] + q[3] * w[0] - q[1] * w[2]) / 2;
    dq[3] = (q[0] * w[2] + q[1] * w[1] - q[2] * w[0]) / 2;
    n = 0;
    for (i = 0; i < 4; ++i) {
        q[i] += dt * dq[i];
        n += q[i] * q[i];
    }
    n = (real)sqrt((double)n);
    for (i = 0; i < 4; ++i) {
        q[i] /= n;
    }
}

int main(void) {
    static hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    const real dt = (real)0.002;
    const real half_yaw = (real)(0.5 * 30.0 * 3.14159265358979 / 180.0);
    double err;
    int k;

    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        fprintf(stderr, "init failed\n");
        return 1;
    }
    memset(&sp, 0, sizeof(sp));
    memset(&ms, 0, sizeof(ms));
    sp.qd[0] = 1;
    ms.p[0] = (real)0.1;
    ms.q[0] = (real)cos((double)half_yaw);
    ms.q[3] = (real)sin((double)half_yaw);
    for (k = 0; k < 5000; ++k) { /* 10 s */
        hqsym_status_t st = hqsym_update(&ctl, &sp, &ms, dt, &out);
        if (st != HQSYM_OK) {
            fprintf(stderr, "update %d: %s\n", k, hqsym_status_str(st));
            return 1;
        }
        step_plant(ms.p, ms.v, ms.q, out.T, out.omega, prm.m, prm.g, dt);
    }
    err = sqrt((double)(ms.p[0] * ms.p[0] + ms.p[1] * ms.p[1] + ms.p[2] * ms.p[2]));
    printf("abi %d, real %d bytes: |p0| = %.2e m after 10 s, eta1 = %.6f, T = %.4f N\n",
           hqsym_abi_version(), hqsym_real_size(), err, (double)out.eta1, (double)out.T);
    return err < 0.01 ? 0 : 1;
}

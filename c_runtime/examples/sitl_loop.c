/*
 * Firmware-style software-in-the-loop example: a 1 kHz main tick runs the plant model, and the
 * controller runs every second tick (500 Hz, the Crazyflie RATE_DO_EXECUTE pattern) with
 * sample-and-hold of its command. Scenario: the paper's experiment (docs/studies.md): circle of
 * radius 1 m at 20 deg/s with yaw equal to the phase, start at pd(0) at rest, level, yaw 179 deg
 * away from the reference, z = b1 = 0.
 *
 *   usage: hqsym_sitl_loop [h0 (+1|-1)] [duration s] [bx by bz (m/s^2)]   > run.csv
 *
 * CSV columns: t, p[3], v[3], q[4], pd[3], T, omega[3], eta1, h, jumps, status
 * (rows at every controller tick, before the command is applied).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "hqsym_runtime.h"
#include "paper_circle.h"

#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
#define PLANT_STEP hqsym_plant_step_f32
#else
#include "hqsym_generated.h"
#define PLANT_STEP hqsym_plant_step
#endif

#define MAIN_RATE_HZ 1000
#define RATE_500_HZ 500
/* Crazyflie: run a task at RATE_HZ out of the MAIN_RATE_HZ tick */
#define RATE_DO_EXECUTE(RATE_HZ, TICK) ((TICK) % (MAIN_RATE_HZ / (RATE_HZ)) == 0)

static const double kPi = 3.14159265358979323846;

int main(int argc, char **argv) {
    const double h0 = argc > 1 ? atof(argv[1]) : 1.0;
    const double duration = argc > 2 ? atof(argv[2]) : 30.0;
    hqsym_real b[3] = {0, 0, 0};
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    hqsym_real x[10];
    hqsym_real u[4] = {0, 0, 0, 0};
    hqsym_real dt_sim = (hqsym_real)(1.0 / MAIN_RATE_HZ);
    hqsym_real dt_ctl = (hqsym_real)(1.0 / RATE_500_HZ);
    hqsym_real xn[10];
    const hqsym_real *arg[5];
    hqsym_real *res[1];
    const double yaw0 = 179.0 * kPi / 180.0;
    long tick;
    long n_ticks;
    int i;

    if (argc > 5) {
        for (i = 0; i < 3; ++i) {
            b[i] = (hqsym_real)atof(argv[3 + i]);
        }
    }
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK || hqsym_set_logic(&ctl, (hqsym_real)h0) != HQSYM_OK) {
        fprintf(stderr, "hqsym_sitl_loop: invalid parameters or h0 (must be +1 or -1)\n");
        return 2;
    }
    /* initial state: p = pd(0), v = 0, level, yaw = psi_d(0) + 179 deg */
    hqsym_paper_circle(0.0, &sp);
    for (i = 0; i < 3; ++i) {
        x[i] = sp.pd[i];
        x[3 + i] = 0;
    }
    x[6] = (hqsym_real)cos(yaw0 / 2);
    x[7] = 0;
    x[8] = 0;
    x[9] = (hqsym_real)sin(yaw0 / 2);

    printf("t,p_x,p_y,p_z,v_x,v_y,v_z,q_w,q_x,q_y,q_z,pd_x,pd_y,pd_z,T,omega_x,omega_y,omega_z,"
           "eta1,h,jumps,status\n");
    n_ticks = (long)(duration * MAIN_RATE_HZ + 0.5);
    for (tick = 0; tick < n_ticks; ++tick) {
        const double t = (double)tick / MAIN_RATE_HZ;
        if (RATE_DO_EXECUTE(RATE_500_HZ, tick)) {
            hqsym_status_t st;
            hqsym_paper_circle(t, &sp);
            for (i = 0; i < 3; ++i) {
                ms.p[i] = x[i];
                ms.v[i] = x[3 + i];
            }
            for (i = 0; i < 4; ++i) {
                ms.q[i] = x[6 + i];
            }
            st = hqsym_update(&ctl, &sp, &ms, dt_ctl, &out);
            u[0] = out.T;
            u[1] = out.omega[0];
            u[2] = out.omega[1];
            u[3] = out.omega[2];
            printf("%.17g", t);
            for (i = 0; i < 10; ++i) {
                printf(",%.17g", (double)x[i]);
            }
            for (i = 0; i < 3; ++i) {
                printf(",%.17g", (double)sp.pd[i]);
            }
            printf(",%.17g,%.17g,%.17g,%.17g,%.17g,%g,%u,%d\n", (double)u[0], (double)u[1],
                   (double)u[2], (double)u[3], (double)out.eta1, (double)out.h, out.jump_count,
                   (int)st);
        }
        /* plant: one RK4 step of (2) at the main rate with the held command */
        arg[0] = x;
        arg[1] = u;
        arg[2] = b;
        arg[3] = ctl.law_params;
        arg[4] = &dt_sim;
        res[0] = xn;
        (void)PLANT_STEP(arg, res);
        for (i = 0; i < 10; ++i) {
            x[i] = xn[i];
        }
    }
    return 0;
}

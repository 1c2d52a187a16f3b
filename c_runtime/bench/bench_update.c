/*
 * Host micro-benchmark: nanoseconds per call of hqsym_update, of the generated law alone, and of the
 * Lee geometric baseline (rate and torque variants), on the same 512 inputs (the paper's circle with
 * deterministic pseudo-random position, velocity and attitude errors). Each figure is the best of
 * several repetitions (the machine is shared). Build with -DHQSYM_FLOAT32 for the float32 figures.
 *
 *   output lines: <name> <ns per call>
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "hqsym_runtime.h"
#include "lee.h"
#include "paper_circle.h"

#define N_STATES 512
#define REPS 7

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static uint32_t lcg(uint32_t *s) {
    *s = *s * 1664525u + 1013904223u;
    return *s;
}

static double uniform(uint32_t *s) { return (double)(lcg(s) >> 8) / 16777216.0 * 2.0 - 1.0; }

static hqsym_setpoint_t sps[N_STATES];
static hqsym_measurement_t mss[N_STATES];
static hqsym_real ws[N_STATES][3];
static volatile double sink;

static void make_inputs(void) {
    const double w = 0.3490658503988659;
    uint32_t seed = 12345u;
    int k, i;
    for (k = 0; k < N_STATES; ++k) {
        const double t = 0.01 * k;
        double q[4], n = 0, yaw = w * t + 0.5 * uniform(&seed);
        hqsym_setpoint_t *sp = &sps[k];
        hqsym_measurement_t *ms = &mss[k];
        hqsym_paper_circle(t, sp);
        for (i = 0; i < 3; ++i) {
            ms->p[i] = (hqsym_real)(sp->pd[i] + 0.5 * uniform(&seed));
            ms->v[i] = (hqsym_real)(sp->vd[i] + 0.3 * uniform(&seed));
            ws[k][i] = (hqsym_real)(0.5 * uniform(&seed));
        }
        q[0] = cos(yaw / 2) + 0.1 * uniform(&seed);
        q[1] = 0.1 * uniform(&seed);
        q[2] = 0.1 * uniform(&seed);
        q[3] = sin(yaw / 2);
        for (i = 0; i < 4; ++i) {
            n += q[i] * q[i];
        }
        for (i = 0; i < 4; ++i) {
            ms->q[i] = (hqsym_real)(q[i] / sqrt(n));
        }
    }
}

typedef double (*bench_fn)(void);

static hqsym_controller_t ctl;
static hqsym_lee_params_t lee;

static double run_update(void) {
    hqsym_output_t out;
    double acc = 0;
    int k;
    for (k = 0; k < N_STATES; ++k) {
        (void)hqsym_update(&ctl, &sps[k], &mss[k], (hqsym_real)0.002, &out);
        acc += (double)out.T;
    }
    return acc;
}

static double run_law(void) {
    hqsym_real ref[19], meas[10], state[7] = {0, 0, 0, 1, 0, 0, 0}, out[13];
    double acc = 0;
    int k, i;
    for (k = 0; k < N_STATES; ++k) {
        for (i = 0; i < 19; ++i) {
            ref[i] = ((const hqsym_real *)&sps[k])[i];
        }
        for (i = 0; i < 10; ++i) {
            meas[i] = ((const hqsym_real *)&mss[k])[i];
        }
        (void)hqsym_law_eval(ref, meas, state, ctl.law_params, out);
        acc += (double)out[0];
    }
    return acc;
}

static double run_lee_rate(void) {
    hqsym_lee_output_t out;
    double acc = 0;
    int k;
    for (k = 0; k < N_STATES; ++k) {
        (void)hqsym_lee_update_rate(&lee, &sps[k], &mss[k], &out);
        acc += (double)out.T;
    }
    return acc;
}

static double run_lee_torque(void) {
    hqsym_lee_output_t out;
    double acc = 0;
    int k;
    for (k = 0; k < N_STATES; ++k) {
        (void)hqsym_lee_update_torque(&lee, &sps[k], &mss[k], ws[k], &out);
        acc += (double)out.T;
    }
    return acc;
}

static double best_ns(bench_fn fn, int iters) {
    double best = 1e30;
    int r, it;
    for (r = 0; r < REPS; ++r) {
        const double t0 = now_ns();
        for (it = 0; it < iters; ++it) {
            sink = fn();
        }
        const double dt = (now_ns() - t0) / ((double)iters * N_STATES);
        if (dt < best) {
            best = dt;
        }
    }
    return best;
}

int main(int argc, char **argv) {
    const int iters = argc > 1 ? atoi(argv[1]) : 40;
    hqsym_params_t prm;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return 2;
    }
    hqsym_lee_params_default(&lee);
    make_inputs();
    (void)run_update(); /* warm-up */
    printf("hqsym_update %.2f\n", best_ns(run_update, iters));
    printf("control_law %.2f\n", best_ns(run_law, iters));
    printf("lee_rate %.2f\n", best_ns(run_lee_rate, iters));
    printf("lee_torque %.2f\n", best_ns(run_lee_torque, iters));
    printf("real_bytes %d\n", (int)sizeof(hqsym_real));
    return 0;
}

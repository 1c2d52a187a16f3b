/*
 * Host micro-benchmark (hqsym bench): hqsym_update, the generated law alone, the Lee geometric
 * baseline (rate and torque variants) and a rejected update, each over the same 512 inputs (the
 * paper's circle with deterministic pseudo-random position, velocity and attitude errors; the
 * generated law alone, one evaluation as hqsym_update makes it, with in-flight states: z != 0,
 * both h, b1 != 0). Build with -DHQSYM_FLOAT32 for float32.
 *
 *   bench_update time ROUNDS   interleaved rounds (update, law, lee_rate, lee_torque, rejected,
 *                              update, ...): lines "<round> <impl> <ns per call>"
 *   bench_update ir IMPL REPS  REPS blocks of IMPL only, each in bench_measured_<IMPL> (for
 *                              valgrind --tool=callgrind --toggle-collect=bench_measured_<IMPL>)
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "hqsym_runtime.h"
#include "lee.h"
#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
#define HQSYM_LAW_ENTRY hqsym_control_law_flat_f32
#else
#include "hqsym_generated.h"
#define HQSYM_LAW_ENTRY hqsym_control_law_flat
#endif
#include "paper_circle.h"

#define N_STATES 512
#define N_IMPL 5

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
static hqsym_measurement_t bad[N_STATES]; /* the same with a NaN velocity: rejected */
static hqsym_real states[N_STATES][7];    /* in-flight law states: z, h, b1 */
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
        bad[k] = *ms;
        bad[k].v[1] = (hqsym_real)(0.0 / (0.0 + (double)(k < 0))); /* NaN, not foldable */
        for (i = 0; i < 3; ++i) {
            states[k][i] = (hqsym_real)(0.3 * uniform(&seed));
            states[k][4 + i] = (hqsym_real)(0.2 * uniform(&seed));
        }
        states[k][3] = (k % 2) ? (hqsym_real)-1.0 : (hqsym_real)1.0;
    }
}

static hqsym_controller_t ctl;
static hqsym_lee_params_t lee;

#define NOINLINE __attribute__((noinline))

NOINLINE double bench_measured_update(void);
NOINLINE double bench_measured_update(void) {
    hqsym_output_t out;
    double acc = 0;
    int k;
    for (k = 0; k < N_STATES; ++k) {
        (void)hqsym_update(&ctl, &sps[k], &mss[k], (hqsym_real)0.002, &out);
        acc += (double)out.T;
    }
    return acc;
}

NOINLINE double bench_measured_rejected(void);
NOINLINE double bench_measured_rejected(void) {
    hqsym_output_t out;
    double acc = 0;
    int k;
    for (k = 0; k < N_STATES; ++k) {
        (void)hqsym_update(&ctl, &sps[k], &bad[k], (hqsym_real)0.002, &out);
        acc += (double)out.T;
    }
    return acc;
}

/* the generated law alone (one evaluation through the flat entry, as hqsym_update makes it) */
NOINLINE double bench_measured_law(void);
NOINLINE double bench_measured_law(void) {
    hqsym_real out[HQSYM_N_LAW];
    double acc = 0;
    int k;
    for (k = 0; k < N_STATES; ++k) {
        (void)HQSYM_LAW_ENTRY((const hqsym_real *)&sps[k], (const hqsym_real *)&mss[k],
                              states[k], ctl.law_params, out);
        acc += (double)out[0];
    }
    return acc;
}

NOINLINE double bench_measured_lee_rate(void);
NOINLINE double bench_measured_lee_rate(void) {
    hqsym_lee_output_t out;
    double acc = 0;
    int k;
    for (k = 0; k < N_STATES; ++k) {
        (void)hqsym_lee_update_rate(&lee, &sps[k], &mss[k], &out);
        acc += (double)out.T;
    }
    return acc;
}

NOINLINE double bench_measured_lee_torque(void);
NOINLINE double bench_measured_lee_torque(void) {
    hqsym_lee_output_t out;
    double acc = 0;
    int k;
    for (k = 0; k < N_STATES; ++k) {
        (void)hqsym_lee_update_torque(&lee, &sps[k], &mss[k], ws[k], &out);
        acc += (double)out.T;
    }
    return acc;
}

typedef double (*bench_fn)(void);
static const char *NAMES[N_IMPL] = {"update", "law", "lee_rate", "lee_torque", "rejected"};
static const bench_fn FNS[N_IMPL] = {bench_measured_update, bench_measured_law,
                                     bench_measured_lee_rate, bench_measured_lee_torque,
                                     bench_measured_rejected};

int main(int argc, char **argv) {
    hqsym_params_t prm;
    int r, i, reps;
    if (argc != 3 && argc != 4) {
        fprintf(stderr, "usage: bench_update time ROUNDS | ir IMPL REPS\n");
        return 2;
    }
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return 2;
    }
    hqsym_lee_params_default(&lee);
    make_inputs();
    if (argv[1][0] == 'i' && argc == 4) {
        reps = atoi(argv[3]);
        for (i = 0; i < N_IMPL; ++i) {
            if (strcmp(argv[2], NAMES[i]) == 0) {
                for (r = 0; r < reps; ++r) {
                    sink = FNS[i]();
                }
                printf("calls %d\n", reps * N_STATES);
                return 0;
            }
        }
        return 2;
    }
    reps = atoi(argv[2]);
    for (i = 0; i < N_IMPL; ++i) {
        sink = FNS[i](); /* warm-up */
    }
    for (r = 0; r < reps; ++r) {
        for (i = 0; i < N_IMPL; ++i) {
            const double t0 = now_ns();
            sink = FNS[i]();
            printf("%d %s %.3f\n", r, NAMES[i], (now_ns() - t0) / N_STATES);
        }
    }
    printf("real_bytes %d\n", (int)sizeof(hqsym_real));
    return 0;
}

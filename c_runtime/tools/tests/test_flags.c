/*
 * The runtime's guarantees under the caller's floating-point flags (built by tests/test_flags.py
 * with -O2 -ffast-math, double and float32): NaN and +-Inf in every input field, every parameter
 * and h are rejected, with the controller state bit-for-bit unchanged and the output finite.
 *
 * With -DHQSYM_TEST_STANDIN_LAW the generated law is replaced by test_standin_law.c, which
 * returns a non-finite value in the output that hqsym_test_standin_bad selects: the checks on the
 * law's outputs must catch each one.
 *
 * NaN and Inf are built from their bit patterns at run time, so the compiler cannot fold them.
 * Prints "N passed, M failed" and exits non-zero on any failure.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "hqsym_runtime.h"
#include "test_bits.h"

static int n_pass = 0;
static int n_fail = 0;

#define CHECK(cond, what)                                                                  \
    do {                                                                                   \
        if (cond) {                                                                        \
            ++n_pass;                                                                      \
        } else {                                                                           \
            ++n_fail;                                                                      \
            fprintf(stderr, "%s:%d: CHECK failed: %s (%s)\n", __FILE__, __LINE__, #cond,   \
                    what);                                                                 \
        }                                                                                  \
    } while (0)

/* the test's own bit-level view (independent of the runtime's helper) */
static int bits_finite(hqsym_real x) {
#ifdef HQSYM_FLOAT32
    uint32_t u;
    memcpy(&u, &x, sizeof(u));
    return (u & 0x7f800000u) != 0x7f800000u;
#else
    uint64_t u;
    memcpy(&u, &x, sizeof(u));
    return (u & 0x7ff0000000000000u) != 0x7ff0000000000000u;
#endif
}

#define from_bits test_from_bits

static const char *BAD_NAMES[3] = {"NaN", "+Inf", "-Inf"};

/* a call the compiler cannot see through: isfinite() as a flight stack would write it */
int naive_isfinite(volatile hqsym_real *x);
int naive_isfinite(volatile hqsym_real *x) { return isfinite(*x) ? 1 : 0; }

static int output_finite(const hqsym_output_t *o) {
    int i;
    if (!bits_finite(o->T) || !bits_finite(o->eta1) || !bits_finite(o->h)) {
        return 0;
    }
    for (i = 0; i < 3; ++i) {
        if (!bits_finite(o->omega[i]) || !bits_finite(o->zdot[i]) || !bits_finite(o->b1dot[i])) {
            return 0;
        }
    }
    return 1;
}

static void inputs(hqsym_setpoint_t *sp, hqsym_measurement_t *ms) {
    memset(sp, 0, sizeof(*sp));
    memset(ms, 0, sizeof(*ms));
    sp->qd[0] = 1;
    sp->pd[2] = (hqsym_real)-1.0;
    ms->p[0] = (hqsym_real)0.2;
    ms->v[1] = (hqsym_real)0.1;
    ms->q[0] = 1;
}

#ifdef HQSYM_TEST_STANDIN_LAW
extern int hqsym_test_standin_bad; /* test_standin_law.c: which output is non-finite (-1: none) */
#endif

int main(void) {
    static hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    hqsym_state_t before;
#ifndef HQSYM_TEST_STANDIN_LAW
    hqsym_real *fields[2 * 19 + 10];
    int n_fields = 0;
    int i;
#endif
    int b, f;
    char what[96];

    {
        volatile hqsym_real nan_value = from_bits(0);
        printf("naive isfinite(NaN) under these flags: %d\n", naive_isfinite(&nan_value));
    }
    hqsym_params_default(&prm);
    CHECK(hqsym_init(&ctl, &prm) == HQSYM_OK, "init");
    inputs(&sp, &ms);
#ifdef HQSYM_TEST_STANDIN_LAW
    hqsym_test_standin_bad = -1;
#endif
    CHECK(hqsym_update(&ctl, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_OK, "first update");
    CHECK(hqsym_update(&ctl, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_OK, "second update");

#ifdef HQSYM_TEST_STANDIN_LAW
    /* every output of the law non-finite in turn: rejected, state unchanged */
    for (f = 0; f < HQSYM_N_LAW; ++f) {
        for (b = 0; b < 3; ++b) {
            hqsym_status_t st;
            hqsym_test_standin_bad = 3 * f + b;
            memcpy(&before, &ctl.state, sizeof(before));
            st = hqsym_update(&ctl, &sp, &ms, (hqsym_real)0.002, &out);
            snprintf(what, sizeof(what), "law output %d = %s", f, BAD_NAMES[b]);
            CHECK(st == HQSYM_ERR_NUMERIC || st == HQSYM_ERR_SINGULAR, what);
            CHECK(memcmp(&before, &ctl.state, sizeof(before)) == 0, what);
            CHECK(output_finite(&out), what);
        }
    }
    hqsym_test_standin_bad = -1;
    CHECK(hqsym_update(&ctl, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_OK, "recovers");
#else
    /* every input field */
    for (i = 0; i < 3; ++i) {
        fields[n_fields++] = &sp.pd[i];
        fields[n_fields++] = &sp.vd[i];
        fields[n_fields++] = &sp.ad[i];
        fields[n_fields++] = &sp.jd[i];
        fields[n_fields++] = &sp.wd[i];
        fields[n_fields++] = &ms.p[i];
        fields[n_fields++] = &ms.v[i];
    }
    for (i = 0; i < 4; ++i) {
        fields[n_fields++] = &sp.qd[i];
        fields[n_fields++] = &ms.q[i];
    }
    for (f = 0; f < n_fields; ++f) {
        for (b = 0; b < 3; ++b) {
            hqsym_real saved = *fields[f];
            hqsym_status_t st;
            *fields[f] = from_bits(b);
            memcpy(&before, &ctl.state, sizeof(before));
            st = hqsym_update(&ctl, &sp, &ms, (hqsym_real)0.002, &out);
            snprintf(what, sizeof(what), "input field %d = %s", f, BAD_NAMES[b]);
            CHECK(st != HQSYM_OK, what);
            CHECK(memcmp(&before, &ctl.state, sizeof(before)) == 0, what);
            CHECK(output_finite(&out), what);
            *fields[f] = saved;
        }
    }
    /* dt */
    for (b = 0; b < 3; ++b) {
        memcpy(&before, &ctl.state, sizeof(before));
        snprintf(what, sizeof(what), "dt = %s", BAD_NAMES[b]);
        CHECK(hqsym_update(&ctl, &sp, &ms, from_bits(b), &out) == HQSYM_ERR_DT, what);
        CHECK(memcmp(&before, &ctl.state, sizeof(before)) == 0, what);
        CHECK(output_finite(&out), what);
    }
    /* h, through set_logic and as a corrupted state */
    for (b = 0; b < 3; ++b) {
        hqsym_real h = ctl.state.h;
        snprintf(what, sizeof(what), "h = %s", BAD_NAMES[b]);
        CHECK(hqsym_set_logic(&ctl, from_bits(b)) == HQSYM_ERR_STATE, what);
        CHECK(ctl.state.h == h, what);
        ctl.state.h = from_bits(b);
        CHECK(hqsym_update(&ctl, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_ERR_STATE, what);
        CHECK(output_finite(&out), what);
        ctl.state.h = h;
    }
    /* every parameter (law parameters and runtime options) */
    {
        hqsym_real *p = (hqsym_real *)&prm;
        int n_params = (int)(sizeof(prm) / sizeof(hqsym_real));
        for (f = 0; f < n_params; ++f) {
            for (b = 0; b < 3; ++b) {
                static hqsym_controller_t fresh;
                hqsym_params_default(&prm);
                p[f] = from_bits(b);
                snprintf(what, sizeof(what), "parameter %d = %s", f, BAD_NAMES[b]);
                CHECK(hqsym_init(&fresh, &prm) == HQSYM_ERR_PARAM, what);
            }
        }
    }
    CHECK(hqsym_update(&ctl, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_OK, "recovers");
#endif
    printf("%d passed, %d failed\n", n_pass, n_fail);
    return n_fail == 0 ? 0 : 1;
}

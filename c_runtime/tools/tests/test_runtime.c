/*
 * C-level tests of the runtime, meant to run under -fsanitize=address,undefined: every status
 * path of init and update, state unchanged bit-for-bit after each rejection, outputs finite.
 * Prints "N passed, M failed" and exits non-zero on any failure.
 *
 * Written with the paper's names; c_runtime/CMakeLists.txt also builds it for a user's design
 * (HQSYM_GENERATED_DIR=DIR), renamed to the design's prefix and with TEST_ANY_DESIGN defined:
 * then the checks that rest on the paper's law or defaults use the design's own.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hqsym_runtime.h"

static int n_pass = 0;
static int n_fail = 0;

#define CHECK(cond)                                                                        \
    do {                                                                                   \
        if (cond) {                                                                        \
            ++n_pass;                                                                      \
        } else {                                                                           \
            ++n_fail;                                                                      \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);       \
        }                                                                                  \
    } while (0)

static void hover_setpoint(hqsym_setpoint_t *sp) {
    memset(sp, 0, sizeof(*sp));
    sp->qd[0] = 1;
}

static void hover_measurement(hqsym_measurement_t *ms) {
    memset(ms, 0, sizeof(*ms));
    ms->p[0] = (hqsym_real)0.1;
    ms->q[0] = 1;
}

static int output_finite(const hqsym_output_t *o) {
    int i;
    if (!isfinite(o->T) || !isfinite(o->eta1) || !isfinite(o->h)) {
        return 0;
    }
    for (i = 0; i < 3; ++i) {
        if (!isfinite(o->omega[i]) || !isfinite(o->zdot[i]) || !isfinite(o->b1dot[i])) {
            return 0;
        }
    }
    return 1;
}

static void test_init(void) {
    hqsym_controller_t c;
    hqsym_params_t p;
    hqsym_params_default(&p);
    CHECK(hqsym_init(NULL, &p) == HQSYM_ERR_NULL);
    CHECK(hqsym_init(&c, NULL) == HQSYM_ERR_NULL);
    CHECK(hqsym_init(&c, &p) == HQSYM_OK);
    CHECK(c.state.h == 1);
    p.delta = 1;
    CHECK(hqsym_init(&c, &p) == HQSYM_ERR_PARAM);
    hqsym_params_default(&p);
    p.kq = (hqsym_real)NAN;
    CHECK(hqsym_init(&c, &p) == HQSYM_ERR_PARAM);
    hqsym_params_default(&p);
    p.m = 0;
    CHECK(hqsym_init(&c, &p) == HQSYM_ERR_PARAM);
    hqsym_params_default(&p);
#ifndef TEST_ANY_DESIGN /* the bound of the paper's law; a design's own ubar0_sup may differ */
    p.L = 5; /* sqrt(3) (L + K) > g: Assumption 4 */
    CHECK(hqsym_init(&c, &p) == HQSYM_ERR_PARAM);
#endif
    hqsym_params_default(&p);
    p.thrust_max = -1;
    CHECK(hqsym_init(&c, &p) == HQSYM_ERR_PARAM);
    CHECK(hqsym_reset(&c) == HQSYM_ERR_NOT_INITIALIZED);
    CHECK(hqsym_set_logic(&c, 1) == HQSYM_ERR_NOT_INITIALIZED);
    hqsym_params_default(&p);
    CHECK(hqsym_init(&c, &p) == HQSYM_OK);
    CHECK(hqsym_set_logic(&c, 0) == HQSYM_ERR_STATE);
    CHECK(hqsym_set_logic(&c, -1) == HQSYM_OK && c.state.h == -1);
}

/* one rejected update: expected status, state bit-for-bit unchanged, safe output finite */
static void expect_reject(hqsym_controller_t *c, const hqsym_setpoint_t *sp,
                          const hqsym_measurement_t *ms, hqsym_real dt, hqsym_status_t want) {
    hqsym_state_t before = c->state;
    hqsym_output_t out;
    uint32_t rejected = c->monitor.n_rejected;
    hqsym_status_t st = hqsym_update(c, sp, ms, dt, &out);
    CHECK(st == want);
    CHECK(out.status == want);
    CHECK(memcmp(&before, &c->state, sizeof(before)) == 0);
    CHECK(c->monitor.n_rejected == rejected + 1);
    CHECK(out.fallback != HQSYM_FALLBACK_NONE);
    CHECK(output_finite(&out));
}

static void test_update_paths(void) {
    hqsym_controller_t c;
    hqsym_params_t p;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    hqsym_setpoint_t bad_sp;
    hqsym_measurement_t bad_ms;
    const hqsym_real bad_values[3] = {(hqsym_real)NAN, (hqsym_real)INFINITY, (hqsym_real)-1e30};
    int i;
    int j;
    int k;

    hqsym_params_default(&p);
    CHECK(hqsym_init(&c, &p) == HQSYM_OK);
    hover_setpoint(&sp);
    hover_measurement(&ms);
    /* before any accepted call the fallback is the level command */
    expect_reject(&c, &sp, &ms, 0, HQSYM_ERR_DT);
    CHECK(hqsym_update(&c, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_OK);
    CHECK(output_finite(&out) && out.fallback == HQSYM_FALLBACK_NONE && out.T > 0);
    expect_reject(&c, &sp, &ms, -1, HQSYM_ERR_DT);
    expect_reject(&c, &sp, &ms, (hqsym_real)NAN, HQSYM_ERR_DT);
    expect_reject(&c, &sp, &ms, 2, HQSYM_ERR_DT);
    expect_reject(&c, NULL, &ms, (hqsym_real)0.002, HQSYM_ERR_NULL);
    expect_reject(&c, &sp, NULL, (hqsym_real)0.002, HQSYM_ERR_NULL);
    /* every setpoint and measurement field, every bad value */
    for (k = 0; k < 3; ++k) {
        for (i = 0; i < (int)(sizeof(sp) / sizeof(hqsym_real)); ++i) {
            bad_sp = sp;
            ((hqsym_real *)&bad_sp)[i] = bad_values[k];
            j = i >= 12 && i < 16; /* qd[0..3] */
            expect_reject(&c, &bad_sp, &ms, (hqsym_real)0.002,
                          j ? HQSYM_ERR_SETPOINT_QUAT : HQSYM_ERR_SETPOINT);
        }
        for (i = 0; i < (int)(sizeof(ms) / sizeof(hqsym_real)); ++i) {
            bad_ms = ms;
            ((hqsym_real *)&bad_ms)[i] = bad_values[k];
            j = i >= 6; /* q[0..3] */
            expect_reject(&c, &sp, &bad_ms, (hqsym_real)0.002,
                          j ? HQSYM_ERR_MEASUREMENT_QUAT : HQSYM_ERR_MEASUREMENT);
        }
    }
    bad_ms = ms;
    memset(bad_ms.q, 0, sizeof(bad_ms.q));
    expect_reject(&c, &sp, &bad_ms, (hqsym_real)0.002, HQSYM_ERR_MEASUREMENT_QUAT);
    bad_sp = sp;
    memset(bad_sp.qd, 0, sizeof(bad_sp.qd));
    expect_reject(&c, &bad_sp, &ms, (hqsym_real)0.002, HQSYM_ERR_SETPOINT_QUAT);
    /* singular set: commanded free fall (ad = g e3) and thrust reversal (ad = 2 g e3) */
    bad_sp = sp;
    bad_sp.ad[2] = p.g;
    hover_measurement(&bad_ms);
    bad_ms.p[0] = 0;
    expect_reject(&c, &bad_sp, &bad_ms, (hqsym_real)0.002, HQSYM_ERR_SINGULAR);
    bad_sp.ad[2] = 2 * p.g;
    expect_reject(&c, &bad_sp, &bad_ms, (hqsym_real)0.002, HQSYM_ERR_SINGULAR);
    /* corrupted state */
    c.state.h = 0;
    expect_reject(&c, &sp, &ms, (hqsym_real)0.002, HQSYM_ERR_STATE);
    c.state.h = 1;
    c.state.z[1] = (hqsym_real)NAN;
    expect_reject(&c, &sp, &ms, (hqsym_real)0.002, HQSYM_ERR_STATE);
    c.state.z[1] = 0;
    /* recovery right after */
    CHECK(hqsym_update(&c, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_OK);
    CHECK(c.monitor.rejection_streak == 0 && c.monitor.hold_timer == 0);
    /* hold the last command, then level */
    bad_ms = ms;
    bad_ms.v[0] = (hqsym_real)NAN;
    CHECK(hqsym_update(&c, &sp, &bad_ms, (hqsym_real)0.05, &out) == HQSYM_ERR_MEASUREMENT);
    CHECK(out.fallback == HQSYM_FALLBACK_HOLD && out.T == c.monitor.last_T);
    CHECK(hqsym_update(&c, &sp, &bad_ms, (hqsym_real)0.05, &out) == HQSYM_ERR_MEASUREMENT);
    CHECK(out.fallback == HQSYM_FALLBACK_HOLD);
    CHECK(hqsym_update(&c, &sp, &bad_ms, (hqsym_real)0.05, &out) == HQSYM_ERR_MEASUREMENT);
    CHECK(out.fallback == HQSYM_FALLBACK_LEVEL);
#ifdef TEST_ANY_DESIGN /* 0.9 m g with the design's own default m and g */
    CHECK(fabs((double)out.T - 0.9 * (double)p.m * (double)p.g) < 1e-6);
#else
    CHECK(fabs((double)out.T - 0.9 * 0.080 * 9.81) < 1e-6);
#endif
    CHECK(c.monitor.rejection_streak == 3);
    /* not initialised */
    memset(&c, 0, sizeof(c));
    CHECK(hqsym_update(&c, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_ERR_NOT_INITIALIZED);
    CHECK(hqsym_update(NULL, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_ERR_NULL);
}

static void test_limits_and_jump(void) {
    hqsym_controller_t c;
    hqsym_params_t p;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    hqsym_params_default(&p);
    p.rate_max = (hqsym_real)0.1;
    p.thrust_max = (hqsym_real)0.5;
    CHECK(hqsym_init(&c, &p) == HQSYM_OK);
    hover_setpoint(&sp);
    hover_measurement(&ms);
    /* upside down about x with h = +1: eta1 = 0 ... rotate so that h eta1 = -0.9 */
    ms.q[0] = (hqsym_real)-0.9;
    ms.q[3] = (hqsym_real)sqrt(1 - 0.81);
    CHECK(hqsym_update(&c, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_OK);
    CHECK(out.jumped == 1 && out.h == -1 && out.jump_count == 1);
    CHECK(out.limited & HQSYM_LIMITED_THRUST);
    CHECK(out.limited & HQSYM_LIMITED_RATE);
    CHECK(out.T == p.thrust_max && fabs((double)out.omega[2]) <= (double)p.rate_max);
    CHECK(hqsym_status_str(HQSYM_ERR_SINGULAR)[0] != '\0');
    CHECK(hqsym_abi_version() == HQSYM_ABI_VERSION);
}

int main(void) {
    test_init();
    test_update_paths();
    test_limits_and_jump();
    printf("%d passed, %d failed\n", n_pass, n_fail);
    return n_fail == 0 ? 0 : 1;
}

/*
 * libFuzzer harness over hqsym_init and hqsym_update (build: clang -fsanitize=fuzzer,address,
 * undefined; see tests/test_fuzz.py and .ci/run). The input bytes drive:
 *
 *   byte 0      mode: bit 0 raw parameter bytes follow, bit 1 start with h = -1
 *   [params]    sizeof(hqsym_params_t) raw bytes when mode bit 0 is set
 *   records     1 tag byte, then either raw bytes of (setpoint, measurement, dt) (tag bit 0) or
 *               int16 offsets applied to a valid circle-tracking baseline (so the fuzzer explores
 *               the valid region and its edges); tag bit 1 overwrites the controller state with
 *               raw bytes first (a caller corrupting the state).
 *
 * Invariants (violations abort): every status is documented and equals out.status; NUMERIC never
 * happens (the input bounds are meant to rule it out); outputs and the state are finite; a
 * rejected call leaves the state bit-for-bit unchanged; an accepted call leaves h = +-1 and the
 * clamps respected; the monitor's counters add up.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hqsym_runtime.h"

#define REQUIRE(cond)                                                                      \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            fprintf(stderr, "fuzz_update.c:%d: invariant violated: %s\n", __LINE__, #cond);  \
            abort();                                                                       \
        }                                                                                  \
    } while (0)

typedef hqsym_real real;

static int finite_n(const real *x, int n) {
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

static void baseline(double t, hqsym_setpoint_t *sp, hqsym_measurement_t *ms, real *dt) {
    const double w = 0.349;
    memset(sp, 0, sizeof(*sp));
    memset(ms, 0, sizeof(*ms));
    sp->pd[0] = (real)cos(w * t);
    sp->pd[1] = (real)sin(w * t);
    sp->vd[0] = (real)(-w * sin(w * t));
    sp->vd[1] = (real)(w * cos(w * t));
    sp->ad[0] = (real)(-w * w * cos(w * t));
    sp->ad[1] = (real)(-w * w * sin(w * t));
    sp->qd[0] = (real)cos(w * t / 2);
    sp->qd[3] = (real)sin(w * t / 2);
    sp->wd[2] = (real)w;
    ms->p[0] = sp->pd[0];
    ms->p[1] = sp->pd[1];
    ms->q[0] = 1;
    *dt = (real)0.002;
}

static void check_output(const hqsym_controller_t *c, const hqsym_output_t *o, hqsym_status_t st,
                         const hqsym_state_t *before) {
    const hqsym_state_t *s = &c->state;
    REQUIRE((int)st >= 0 && st < HQSYM_N_STATUS);
    REQUIRE(st != HQSYM_ERR_NUMERIC);
    REQUIRE(o->status == st);
    REQUIRE(isfinite(o->T) && finite_n(o->omega, 3) && isfinite(o->eta1) && isfinite(o->h));
    REQUIRE(finite_n(o->zdot, 3) && finite_n(o->b1dot, 3));
    if (st != HQSYM_OK) {
        REQUIRE(memcmp(before, s, sizeof(*s)) == 0);
        REQUIRE(o->fallback == HQSYM_FALLBACK_HOLD || o->fallback == HQSYM_FALLBACK_LEVEL ||
                st == HQSYM_ERR_NOT_INITIALIZED);
    } else {
        int i;
        REQUIRE(s->h == 1 || s->h == -1);
        REQUIRE(finite_n(s->z, 3) && finite_n(s->b1, 3) && s->has_prev == 1);
        for (i = 0; i < 3; ++i) {
            REQUIRE(c->params.z_max == 0 || fabs((double)s->z[i]) <= (double)c->params.z_max);
            REQUIRE(c->params.b1_max == 0 || fabs((double)s->b1[i]) <= (double)c->params.b1_max);
        }
        REQUIRE(o->fallback == HQSYM_FALLBACK_NONE && o->T >= 0);
    }
    if (c->magic != 0) {
        REQUIRE(c->monitor.n_accepted + c->monitor.n_rejected == c->monitor.n_updates);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    hqsym_params_t p;
    hqsym_controller_t c;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    hqsym_state_t before;
    hqsym_status_t st;
    real dt;
    uint8_t mode;
    int step = 0;
    const size_t raw_record = sizeof(sp) + sizeof(ms) + sizeof(real);
    const size_t n_fields = raw_record / sizeof(real);

    if (size < 1) {
        return 0;
    }
    mode = data[0];
    data++;
    size--;
    hqsym_params_default(&p);
    if ((mode & 1) && size >= sizeof(p)) {
        memcpy(&p, data, sizeof(p));
        data += sizeof(p);
        size -= sizeof(p);
    }
    st = hqsym_init(&c, &p);
    REQUIRE(st == HQSYM_OK || st == HQSYM_ERR_PARAM);
    if (st == HQSYM_OK && (mode & 2)) {
        REQUIRE(hqsym_set_logic(&c, -1) == HQSYM_OK);
    }
    while (size >= 1) {
        const uint8_t tag = data[0];
        data++;
        size--;
        if ((tag & 2) && size >= sizeof(hqsym_state_t)) {
            memcpy(&c.state, data, sizeof(hqsym_state_t));
            data += sizeof(hqsym_state_t);
            size -= sizeof(hqsym_state_t);
        }
        if (tag & 1) {
            real buf[64];
            if (size < raw_record) {
                break;
            }
            memcpy(buf, data, raw_record);
            memcpy(&sp, buf, sizeof(sp));
            memcpy(&ms, (const uint8_t *)buf + sizeof(sp), sizeof(ms));
            dt = buf[n_fields - 1];
            data += raw_record;
            size -= raw_record;
        } else {
            size_t k;
            real *fields[64];
            baseline(0.002 * step, &sp, &ms, &dt);
            for (k = 0; k < 19; ++k) {
                fields[k] = (real *)&sp + k;
            }
            for (k = 0; k < 10; ++k) {
                fields[19 + k] = (real *)&ms + k;
            }
            fields[29] = &dt;
            /* up to 4 (field, int16 offset, scale) edits */
            for (k = 0; k < 4 && size >= 4; ++k) {
                const uint8_t which = (uint8_t)(data[0] % 30);
                const int16_t off = (int16_t)((uint16_t)data[1] | ((uint16_t)data[2] << 8));
                const int exponent = (int)(data[3] % 16) - 8; /* scale 1e-8 .. 1e7 */
                *fields[which] += (real)((double)off * pow(10.0, exponent));
                data += 4;
                size -= 4;
            }
        }
        before = c.state;
        st = hqsym_update(&c, &sp, &ms, dt, &out);
        check_output(&c, &out, st, &before);
        ++step;
    }
    return 0;
}

/*
 * Batch evaluation of the generated diagnostics (q0, mu, omega01, D_v0 R(q0), ...) for
 * `hqsym eval`: one foreign call for a whole chunk of rows instead of one per row. Host tool,
 * compiled into the runtime's shared library beside the simulation; not part of the firmware
 * library.
 */
#include "hqsym_eval_batch.h"

#include <stddef.h>

#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
#define EVAL_DIAGNOSTICS hqsym_diagnostics_f32
#else
#include "hqsym_generated.h"
#define EVAL_DIAGNOSTICS hqsym_diagnostics
#endif

/* offsets of the generated function's seven outputs in a row of HQSYM_N_DIAG_OUT values */
static const unsigned diag_at[7] = {0, 4, 7, 10, 37, 40, 41};

hqsym_status_t hqsym_diagnostics_batch(uint32_t n, const hqsym_real *ref, const hqsym_real *meas,
                                       const hqsym_real *state,
                                       const hqsym_real params[HQSYM_N_LAW_PARAMS],
                                       hqsym_real *out) {
    uint32_t i;
    unsigned j;
    if (ref == NULL || meas == NULL || state == NULL || params == NULL || out == NULL) {
        return HQSYM_ERR_NULL;
    }
    for (i = 0; i < n; ++i) {
        const hqsym_real *arg[4];
        hqsym_real *res[7];
        hqsym_real *row = out + (size_t)i * HQSYM_N_DIAG_OUT;
        arg[0] = ref + (size_t)i * HQSYM_N_REF;
        arg[1] = meas + (size_t)i * HQSYM_N_MEAS;
        arg[2] = state + (size_t)i * HQSYM_N_STATE;
        arg[3] = params;
        for (j = 0; j < 7; ++j) {
            res[j] = row + diag_at[j];
        }
        (void)EVAL_DIAGNOSTICS(arg, res);
    }
    return HQSYM_OK;
}

/* x - x is 0 for a finite x, NaN for an infinity or a NaN (IEEE arithmetic: no fast-math) */
#define EVAL_FINITE(x) ((x) - (x) == (hqsym_real)0)

hqsym_status_t hqsym_eval_columns(uint32_t n, const hqsym_real *const *in,
                                  const hqsym_real params[HQSYM_N_LAW_PARAMS], hqsym_real *out,
                                  int diagnostics, hqsym_real mu_min, hqsym_real one_plus_c_min,
                                  uint32_t *first_bad) {
    uint32_t i;
    unsigned j;
    if (in == NULL || params == NULL || out == NULL || first_bad == NULL) {
        return HQSYM_ERR_NULL;
    }
    *first_bad = n;
    for (j = 0; j < HQSYM_N_EVAL_IN; ++j) {
        if (in[j] == NULL) {
            return HQSYM_ERR_NULL;
        }
    }
    for (i = 0; i < n; ++i) {
        hqsym_real row[HQSYM_N_EVAL_IN];
        hqsym_real law[HQSYM_N_LAW_OUT];
        int ok;
        for (j = 0; j < HQSYM_N_EVAL_IN; ++j) {
            row[j] = in[j][i];
        }
        (void)hqsym_law_eval(row, row + HQSYM_N_REF, row + HQSYM_N_REF + HQSYM_N_MEAS, params,
                             law);
        /* law[11] = |mu|, law[12] = 1 + c (hqsym_law_eval's layout); a NaN fails both */
        ok = (law[11] > mu_min) && (law[12] > one_plus_c_min);
        for (j = 0; j < HQSYM_N_LAW_OUT; ++j) {
            out[(size_t)j * n + i] = law[j];
            ok = ok && EVAL_FINITE(law[j]);
        }
        if (diagnostics) {
            const hqsym_real *arg[4];
            hqsym_real *res[7];
            hqsym_real diag[HQSYM_N_DIAG_OUT];
            arg[0] = row;
            arg[1] = row + HQSYM_N_REF;
            arg[2] = row + HQSYM_N_REF + HQSYM_N_MEAS;
            arg[3] = params;
            for (j = 0; j < 7; ++j) {
                res[j] = diag + diag_at[j];
            }
            (void)EVAL_DIAGNOSTICS(arg, res);
            for (j = 0; j < HQSYM_N_DIAG_OUT; ++j) {
                out[(size_t)(HQSYM_N_LAW_OUT + j) * n + i] = diag[j];
                ok = ok && (j >= HQSYM_N_DIAG_OUT - 2u || EVAL_FINITE(diag[j]));
            }
        }
        if (!ok && *first_bad == n) {
            *first_bad = i;
        }
    }
    return HQSYM_OK;
}

/* Batch evaluation of the generated diagnostics for `hqsym eval` (see hqsym_eval_batch.c). */
#ifndef HQSYM_EVAL_BATCH_H
#define HQSYM_EVAL_BATCH_H

#include "hqsym_runtime.h"

/** Values per row of hqsym_diagnostics_batch: q0[4], mu[3] [m/s^2], omega01[3] [rad/s],
 * D_v0 R(q0)[27] (9x3, column-major), omega1_star[3] [rad/s], |mu| [m/s^2], 1 + c [-]. */
#define HQSYM_N_DIAG_OUT 42

/** The generated diagnostics of each of n independent rows: ref[n][19], meas[n][10],
 * state[n][7] in the generated layouts (quaternions already unit), the design's law parameter
 * vector params[HQSYM_N_LAW_PARAMS]; out[n][HQSYM_N_DIAG_OUT]. Returns HQSYM_ERR_NULL for a NULL
 * pointer, else HQSYM_OK. Host tool, not part of the firmware library. */
hqsym_status_t hqsym_diagnostics_batch(uint32_t n, const hqsym_real *ref, const hqsym_real *meas,
                                       const hqsym_real *state,
                                       const hqsym_real params[HQSYM_N_LAW_PARAMS],
                                       hqsym_real *out);

/** Columns in and out of hqsym_eval_columns: the 36 inputs (ref 19, meas 10, state 7, in the
 * generated layouts), the 13 outputs of hqsym_law_eval then the HQSYM_N_DIAG_OUT diagnostics. */
#define HQSYM_N_EVAL_IN (HQSYM_N_REF + HQSYM_N_MEAS + HQSYM_N_STATE)
#define HQSYM_N_EVAL_OUT (HQSYM_N_LAW_OUT + HQSYM_N_DIAG_OUT)

/** hqsym_law_eval and, when diagnostics is non-zero, the generated diagnostics of each of n
 * independent rows held as columns (as a table file holds them: no transposition on either
 * side): row i's inputs are in[k][i], k < HQSYM_N_EVAL_IN (quaternions already unit); its
 * outputs go to out[j * n + i], j < HQSYM_N_LAW_OUT (then, with diagnostics, j <
 * HQSYM_N_EVAL_OUT). *first_bad is the first row where the law is undefined (|mu| <= mu_min or
 * 1 + c <= one_plus_c_min) or an output is not finite (the law's 13, the diagnostics' first 40),
 * n when there is none. Returns HQSYM_ERR_NULL for a NULL pointer, else HQSYM_OK. Host tool. */
hqsym_status_t hqsym_eval_columns(uint32_t n, const hqsym_real *const *in,
                                  const hqsym_real params[HQSYM_N_LAW_PARAMS], hqsym_real *out,
                                  int diagnostics, hqsym_real mu_min, hqsym_real one_plus_c_min,
                                  uint32_t *first_bad);

#endif

/*
 * A stand-in for the generated law (tests/test_flags.py): the runtime calls the flat entry
 * hqsym_control_law_flat[_f32]; this one calls the real one (compiled with
 * -Dhqsym_control_law_flat[_f32]=hqsym_real_law) and then writes a non-finite value into the
 * output hqsym_test_standin_bad selects: index 3 * f + b, f the flat output index (HQSYM_LAW_*
 * layout: T, omega_a[3], omega_h[3], zdot[3], b1dot_h[3], eta1, mu_norm, one_plus_c) and b 0 NaN,
 * 1 +Inf, 2 -Inf; -1: none.
 */
#include "test_bits.h"

#ifdef HQSYM_FLOAT32
typedef float real;
#define STANDIN hqsym_control_law_flat_f32
#else
typedef double real;
#define STANDIN hqsym_control_law_flat
#endif

int hqsym_real_law(const real *ref, const real *meas, const real *state, const real *params,
                   real *out);
int STANDIN(const real *ref, const real *meas, const real *state, const real *params, real *out);

int hqsym_test_standin_bad = -1;

int STANDIN(const real *ref, const real *meas, const real *state, const real *params,
            real *out) {
    int status = hqsym_real_law(ref, meas, state, params, out);
    if (hqsym_test_standin_bad >= 0) {
        out[hqsym_test_standin_bad / 3] = test_from_bits(hqsym_test_standin_bad % 3);
    }
    return status;
}

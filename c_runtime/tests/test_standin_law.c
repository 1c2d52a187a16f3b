/*
 * A stand-in for the generated law (tests/test_flags.py): calls the real one (compiled with
 * -Dhqsym_control_law[_f32]=hqsym_real_law) and then writes a non-finite value into the output
 * hqsym_test_standin_bad selects: output index 3 * f + b, f the flat index in T, omega[3],
 * zdot[3], b1dot[3], eta1, mu_norm, one_plus_c and b 0 NaN, 1 +Inf, 2 -Inf; -1: none.
 */
#include "test_bits.h"

#ifdef HQSYM_FLOAT32
typedef float real;
#define STANDIN hqsym_control_law_f32
#else
typedef double real;
#define STANDIN hqsym_control_law
#endif

int hqsym_real_law(const real *const *arg, real *const *res);
int STANDIN(const real *const *arg, real *const *res);

int hqsym_test_standin_bad = -1;

#define from_bits test_from_bits

int STANDIN(const real *const *arg, real *const *res) {
    static const int first[7] = {0, 1, 4, 7, 10, 11, 12}; /* flat index of each output */
    int status = hqsym_real_law(arg, res);
    if (hqsym_test_standin_bad >= 0) {
        int f = hqsym_test_standin_bad / 3;
        int k = 6;
        while (first[k] > f) {
            --k;
        }
        res[k][f - first[k]] = from_bits(hqsym_test_standin_bad % 3);
    }
    return status;
}

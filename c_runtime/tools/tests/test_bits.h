/* NaN, +Inf and -Inf from their bit patterns at run time (the compiler cannot fold them, whatever
 * the floating-point flags), for the flag tests (test_flags.c, test_standin_law.c). */
#ifndef HQSYM_TEST_BITS_H
#define HQSYM_TEST_BITS_H

#include <stdint.h>
#include <string.h>

#ifdef HQSYM_FLOAT32
typedef float test_real;
#else
typedef double test_real;
#endif

/* which: 0 NaN, 1 +Inf, 2 -Inf */
static test_real test_from_bits(int which) {
    test_real x;
#ifdef HQSYM_FLOAT32
    static const uint32_t pat[3] = {0x7fc00000u, 0x7f800000u, 0xff800000u};
#else
    static const uint64_t pat[3] = {0x7ff8000000000000u, 0x7ff0000000000000u,
                                    0xfff0000000000000u};
#endif
    memcpy(&x, &pat[which], sizeof(x));
    return x;
}

#endif /* HQSYM_TEST_BITS_H */

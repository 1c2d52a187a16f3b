/* ARM semihosting (QEMU: -semihosting-config enable=on,target=native). */
#ifndef HQSYM_SEMIHOST_H
#define HQSYM_SEMIHOST_H

#include <stdint.h>

static inline int semihost_call(int op, const void *arg) {
    register int r0 __asm("r0") = op;
    register const void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* SYS_WRITE0: a NUL-terminated string to the debug console (QEMU's stdout) */
static inline void semihost_puts(const char *s) { semihost_call(0x04, s); }

/* SYS_EXIT: ADP_Stopped_ApplicationExit (QEMU exit status 0) or RunTimeErrorUnknown (status 1) */
__attribute__((noreturn)) static inline void semihost_exit(int ok) {
    semihost_call(0x18, (const void *)(uintptr_t)(ok ? 0x20026u : 0x20023u));
    for (;;) {
    }
}

#endif

/*
 * Minimal Cortex-M4F startup for the QEMU test image: vector table, FPU enable through CPACR before
 * any float instruction, .data/.bss initialisation, stack painting, semihosting output and exit.
 * Platform code: compiled without -pedantic (a vector table mixes a data address with functions).
 */
#include <stdint.h>

#include "semihost.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _sstack, _estack;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);

#define STACK_PAINT 0xC0FFEE00u

__attribute__((section(".isr_vector"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(&_estack), Reset_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, 0, 0, 0, 0, Default_Handler,
    Default_Handler, 0, Default_Handler, Default_Handler,
};

void Default_Handler(void) { semihost_exit(0); }

/* newlib with -nostartfiles expects these */
void _init(void) {}
void _fini(void) {}

__attribute__((naked, noreturn)) void Reset_Handler(void) {
    __asm volatile(
        /* CPACR (0xE000ED88): full access to CP10 and CP11, i.e. the FPU */
        "ldr r0, =0xE000ED88\n"
        "ldr r1, [r0]\n"
        "orr r1, r1, #(0xF << 20)\n"
        "str r1, [r0]\n"
        "dsb\n"
        "isb\n"
        "b reset_c\n");
}

uint32_t stack_painted_words(void) {
    const uint32_t *p = &_sstack;
    uint32_t n = 0;
    while (p < &_estack && *p == STACK_PAINT) {
        ++p;
        ++n;
    }
    return n;
}

uint32_t stack_size_bytes(void) { return (uint32_t)((&_estack - &_sstack) * 4); }

__attribute__((noreturn, used)) void reset_c(void) {
    uint32_t *src = &_sidata;
    uint32_t *dst = &_sdata;
    volatile uint32_t *sp;
    /* leave the top 256 bytes alone: this function's own frame lives there */
    volatile uint32_t *const paint_end = (volatile uint32_t *)((uintptr_t)&_estack - 256u);
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; ++dst) {
        *dst = 0;
    }
    /* paint the stack below the current frame (we are near _estack) */
    for (sp = &_sstack; sp < paint_end; ++sp) {
        *sp = STACK_PAINT;
    }
    semihost_exit(main() == 0);
}

/*
 * Bare-metal Crazyflie replay image (QEMU mps2-an386, Cortex-M4F, `hqsym embedded`): hqsym's
 * Crazyflie adapter (controllerOutOfTree, generated/crazyflie) and the firmware's own Lee
 * controller (controllerLee, from CRAZYFLIE_FIRMWARE_DIR), both compiled with the firmware's
 * M4F flags, fed the same recorded stabilizer ticks ("hqsym_cf_ticks.h", written by
 * `hqsym embedded` from the host recorder cf_record.c; layout in cf_ticks.h) exactly as the
 * stabilizer calls them: every 1 kHz tick, each controller computing on its own
 * RATE_DO_EXECUTE(RATE_500_HZ, tick) schedule, control_t held between its updates. The adapter
 * replays every tick first, then Lee (each from its init). Prints through semihosting:
 *
 *   E <empty>                                       (the markers alone, nothing between)
 *   A <tick> <adapter status> <controlMode> <thrustSi> <torqueX> <torqueY> <torqueZ> <systick>
 *   a <tick> <systick>                              (an adapter call on a tick that computes nothing)
 *   F <tick> 0 <controlMode> <thrustSi> <torqueX> <torqueY> <torqueZ> <systick>
 *   f <tick> <systick>                              (the same for Lee)
 *   DONE
 *
 * (hex; floats as their bits). hqsym_marker_begin/end bracket every call (in a function of its
 * own, so that they bracket the same code in every image), and the empty pair first: an instruction trace (-singlestep -d exec,nochain) counts each call between them, and
 * each marker reads SysTick's current value, so <systick> (SysTick counts down from 2^24 - 1 on
 * the processor clock) is the time between the two reads: under QEMU's -icount, where every
 * instruction advances the virtual clock by the same step, it counts the instructions of the
 * call. Built with -DHQSYM_CF_REPLAY_LEE=0 it replays the adapter alone (no firmware object).
 * Licence: MIT; linked with the firmware's GPL-3.0 objects, the image is covered by the GPL-3.0
 * (it is built, never distributed). */
#include <stdint.h>
#include <string.h>

/* controller_lee.h needs math3d.h's struct vec; math3d.h type-puns and calls fabsf on an int
 * in a helper */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wstrict-aliasing"
#pragma GCC diagnostic ignored "-Wabsolute-value"
#include "math3d.h"
#pragma GCC diagnostic pop
#include "cf_ticks.h"
#include "controller.h"
#include "controller_lee.h"
#include "hqsym_cf_ticks.h"
#include "hqsym_crazyflie.h"
#include "semihost.h"

#ifndef HQSYM_CF_REPLAY_LEE
#define HQSYM_CF_REPLAY_LEE 1
#endif

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static volatile uint32_t g_systick_begin, g_systick_end;

__attribute__((noinline, used)) void hqsym_marker_begin(void) { g_systick_begin = SYST_CVR; }
__attribute__((noinline, used)) void hqsym_marker_end(void) { g_systick_end = SYST_CVR; }

/* SysTick ticks between the last two marker reads (it counts down, modulo 2^24) */
static uint32_t systick_delta(void) { return (g_systick_begin - g_systick_end) & 0x00FFFFFFu; }

static void put_hex(char *buf, uint32_t v) {
    static const char digits[] = "0123456789abcdef";
    int i;
    for (i = 0; i < 8; ++i) {
        buf[i] = digits[(v >> (28 - 4 * i)) & 0xFu];
    }
}

static void emit(char tag, const uint32_t *words, int n) {
    char line[2 + 8 * 9 + 2];
    int pos = 0, i;
    line[pos++] = tag;
    for (i = 0; i < n; ++i) {
        line[pos++] = ' ';
        put_hex(line + pos, words[i]);
        pos += 8;
    }
    line[pos++] = '\n';
    line[pos] = '\0';
    semihost_puts(line);
}

/* after a call: the command on a computing tick, the SysTick delta on every tick */
static void report(char tag, uint32_t tick, uint32_t status, const control_t *c) {
    const uint32_t delta = systick_delta();
    if (RATE_DO_EXECUTE(RATE_500_HZ, tick)) {
        const uint32_t words[8] = {tick,
                                   status,
                                   (uint32_t)c->controlMode,
                                   hqsym_cf_tick_bits(c->thrustSi),
                                   hqsym_cf_tick_bits(c->torqueX),
                                   hqsym_cf_tick_bits(c->torqueY),
                                   hqsym_cf_tick_bits(c->torqueZ),
                                   delta};
        emit(tag, words, 8);
    } else {
        const uint32_t words[2] = {tick, delta};
        emit((char)(tag - 'A' + 'a'), words, 2);
    }
}

/* the stabilizer's (held between updates), static: out of the stack, and at fixed addresses so
 * that each call below is the same code whatever the table */
#if HQSYM_CF_REPLAY_LEE
static controllerLee_t g_lee;
#endif
static control_t g_control;
static setpoint_t g_setpoint;
static state_t g_state;
static sensorData_t g_sensors;
static uint32_t g_tick;

/* each call between the markers, in a function of its own: what the markers bracket is the
 * call statement alone (arguments, call, return), the same code in every image */
__attribute__((noinline)) static void call_empty(void) {
    hqsym_marker_begin();
    hqsym_marker_end();
}

__attribute__((noinline)) static void call_adapter(void) {
    hqsym_marker_begin();
    controllerOutOfTree(&g_control, &g_setpoint, &g_sensors, &g_state, g_tick);
    hqsym_marker_end();
}

#if HQSYM_CF_REPLAY_LEE
__attribute__((noinline)) static void call_lee(void) {
    hqsym_marker_begin();
    controllerLee(&g_lee, &g_control, &g_setpoint, &g_sensors, &g_state, g_tick);
    hqsym_marker_end();
}
#endif

int main(void) {
    uint32_t i, empty;

    SYST_RVR = 0x00FFFFFFu; /* SysTick: free running on the processor clock */
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* ENABLE | CLKSOURCE, no interrupt */
    call_empty();
    empty = systick_delta();
    emit('E', &empty, 1);
    controllerOutOfTreeInit();
    if (!controllerOutOfTreeTest()) {
        semihost_puts("INIT FAILED\n");
        return 1;
    }
    memset(&g_control, 0, sizeof(g_control));
    for (i = 0; i < HQSYM_CF_N_TICKS; ++i) {
        g_tick = hqsym_cf_tick_decode(hqsym_cf_ticks[i], &g_setpoint, &g_state, &g_sensors);
        call_adapter();
        report('A', g_tick, hqsym_cf_instance()->status, &g_control);
    }
#if HQSYM_CF_REPLAY_LEE
    controllerLeeInit(&g_lee);
    memset(&g_control, 0, sizeof(g_control));
    for (i = 0; i < HQSYM_CF_N_TICKS; ++i) {
        g_tick = hqsym_cf_tick_decode(hqsym_cf_ticks[i], &g_setpoint, &g_state, &g_sensors);
        call_lee();
        report('F', g_tick, 0u, &g_control);
    }
#endif
    semihost_puts("DONE\n");
    return 0;
}

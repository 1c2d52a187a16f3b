/*
 * Bare-metal test image (QEMU mps2-an386, Cortex-M4F): runs hqsym_update (float32) over the test
 * vectors in "hqsym_vectors.h" (written by `hqsym embedded` from the symbolic model) and prints
 * every output exactly, as the hex bits of the floats, through semihosting:
 *
 *   V <index> <status> <T> <omega_x> <omega_y> <omega_z> <eta1> <h> <jump_count> <fallback>
 *   L <index> <status> <T> <omega_x> <omega_y> <omega_z>   (the Lee rate step on the same vector)
 *   STACK <bytes used> <bytes reserved>
 *   DONE
 *
 * Each vector row: op (0 update, 1 reset with h = +1, 2 reset with h = -1), setpoint[19],
 * measurement[10], dt; all float32 bit patterns. hqsym_marker_begin/end bracket every update so
 * an instruction trace can count the instructions of each call (the hqsym updates first, then
 * the Lee steps: the project's Lee baseline compiled float32 for the same target, for the
 * side-by-side ratio).
 */
#include <stdint.h>
#include <string.h>

#include "hqsym_runtime.h"
#include "hqsym_vectors.h"
#include "lee.h"
#include "semihost.h"

uint32_t stack_painted_words(void);
uint32_t stack_size_bytes(void);

__attribute__((noinline, used)) void hqsym_marker_begin(void) { __asm volatile(""); }
__attribute__((noinline, used)) void hqsym_marker_end(void) { __asm volatile(""); }

static void put_hex(char *buf, uint32_t v) {
    static const char digits[] = "0123456789abcdef";
    int i;
    for (i = 0; i < 8; ++i) {
        buf[i] = digits[(v >> (28 - 4 * i)) & 0xFu];
    }
}

static uint32_t bits(float x) {
    uint32_t u;
    memcpy(&u, &x, sizeof(u));
    return u;
}

static float value(uint32_t u) {
    float x;
    memcpy(&x, &u, sizeof(x));
    return x;
}

/* the setpoint (row[1..19]) and measurement (row[20..29]) of a vector row */
static void load_row(const uint32_t *row, hqsym_setpoint_t *sp, hqsym_measurement_t *ms) {
    int k;
    for (k = 0; k < 19; ++k) {
        ((float *)sp)[k] = value(row[1 + k]);
    }
    for (k = 0; k < 10; ++k) {
        ((float *)ms)[k] = value(row[20 + k]);
    }
}

static void emit(uint32_t tag_char, const uint32_t *words, int n) {
    char line[8 + 9 * 12 + 2];
    int pos = 0;
    int i;
    line[pos++] = (char)tag_char;
    for (i = 0; i < n; ++i) {
        line[pos++] = ' ';
        put_hex(line + pos, words[i]);
        pos += 8;
    }
    line[pos++] = '\n';
    line[pos] = '\0';
    semihost_puts(line);
}

int main(void) {
    static hqsym_controller_t ctl; /* static: keeps it out of the stack measurement */
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    uint32_t i;

    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        semihost_puts("INIT FAILED\n");
        return 1;
    }
    for (i = 0; i < HQSYM_N_VECTORS; ++i) {
        const uint32_t *row = hqsym_vectors[i];
        uint32_t words[10];
        hqsym_status_t st;
        if (row[0] != 0) {
            (void)hqsym_reset(&ctl);
            (void)hqsym_set_logic(&ctl, row[0] == 2 ? -1.0f : 1.0f);
        }
        load_row(row, &sp, &ms);
        hqsym_marker_begin();
        st = hqsym_update(&ctl, &sp, &ms, value(row[30]), &out);
        hqsym_marker_end();
        words[0] = i;
        words[1] = (uint32_t)st;
        words[2] = bits(out.T);
        words[3] = bits(out.omega[0]);
        words[4] = bits(out.omega[1]);
        words[5] = bits(out.omega[2]);
        words[6] = bits(out.eta1);
        words[7] = bits(out.h);
        words[8] = out.jump_count;
        words[9] = (uint32_t)out.fallback;
        emit('V', words, 10);
    }
    {
        hqsym_lee_params_t lee;
        hqsym_lee_output_t lout;
        hqsym_lee_params_default(&lee);
        lee.m = prm.m;
        lee.g = prm.g;
        lee.kx = prm.kp * prm.m;
        lee.kv = prm.kv * prm.m;
        lee.kR = prm.kq;
        for (i = 0; i < HQSYM_N_VECTORS; ++i) {
            const uint32_t *row = hqsym_vectors[i];
            uint32_t words[6];
            hqsym_status_t st;
            load_row(row, &sp, &ms);
            hqsym_marker_begin();
            st = hqsym_lee_update_rate(&lee, &sp, &ms, &lout);
            hqsym_marker_end();
            words[0] = i;
            words[1] = (uint32_t)st;
            words[2] = bits(lout.T);
            words[3] = bits(lout.omega[0]);
            words[4] = bits(lout.omega[1]);
            words[5] = bits(lout.omega[2]);
            emit('L', words, 6);
        }
    }
    {
        uint32_t words[2];
        words[0] = stack_size_bytes() - 4 * stack_painted_words();
        words[1] = stack_size_bytes();
        emit('S', words, 2);
    }
    semihost_puts("DONE\n");
    return 0;
}

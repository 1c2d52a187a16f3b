/*
 * libFuzzer over the eval CSV parser and formatter (c_runtime/evalio/csvio.c), with ASan and
 * UBSan. The input is read two ways:
 *  - as CSV data lines of three cells (the middle one ignored): every value the parser accepts
 *    must survive the formatter, i.e. its text must read back (by the parser and by strtod) to
 *    the same bits;
 *  - its first eight bytes as a double's bit pattern: the formatter's text must read back to
 *    the same bits (or be "nan", "inf", "-inf").
 * Any difference aborts, and so does any memory or undefined-behaviour error.
 */
#include "csvio.h"

#include <stdlib.h>
#include <string.h>

static void round_trip(double x) {
    char text[HQSYM_CSV_MAX_CHARS + 2];
    int32_t col = 0;
    uint32_t rows = 0;
    double back = 0, by_strtod;
    uint64_t a, b, c;
    int n = hqsym_csv_repr(x, text);
    if (n < 1 || n > HQSYM_CSV_MAX_CHARS || (size_t)n != strlen(text)) {
        abort();
    }
    memcpy(&a, &x, sizeof a);
    if (((a >> 52) & 0x7ffu) == 0x7ffu) {
        if (strcmp(text, "nan") != 0 && strcmp(text, "inf") != 0 && strcmp(text, "-inf") != 0) {
            abort();
        }
        return;
    }
    if (hqsym_csv_parse(text, (size_t)n, 1, &col, 1, 1, &back, &rows) != HQSYM_CSV_OK ||
        rows != 1) {
        abort();
    }
    by_strtod = strtod(text, NULL);
    memcpy(&b, &back, sizeof b);
    memcpy(&c, &by_strtod, sizeof c);
    if (a != b || a != c) {
        abort();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    const int32_t cols[3] = {0, -1, 1};
    uint32_t max_rows = 1, rows = 0, i;
    size_t k;
    double *out;
    int st;
    if (size >= 8) {
        double x;
        memcpy(&x, data, sizeof x);
        round_trip(x);
    }
    for (k = 0; k < size; ++k) {
        max_rows += data[k] == '\n';
    }
    out = malloc(sizeof(double) * 2 * max_rows);
    if (out == NULL) {
        return 0;
    }
    st = hqsym_csv_parse((const char *)data, size, 3, cols, 2, max_rows, out, &rows);
    if (st != HQSYM_CSV_OK && st != HQSYM_CSV_UNUSUAL) {
        abort();
    }
    if (st == HQSYM_CSV_OK) {
        if (rows > max_rows) {
            abort();
        }
        for (i = 0; i < 2 * rows; ++i) {
            round_trip(out[i]);
        }
    }
    free(out);
    return 0;
}

/*
 * CSV numbers in and out for `hqsym eval` (host tool, not part of the firmware library).
 *
 * hqsym_csv_parse reads the data lines of an eval input file into a row-major array of doubles,
 * for the common case only: it returns HQSYM_CSV_UNUSUAL for anything it does not accept (a
 * quote, a byte outside printable ASCII, a cell count that differs from the header's, a cell that
 * is not a plain decimal number, a non-finite value), and the caller then parses the same text
 * with its exact, slower parser, which names the row and column of the first error. The grammar
 * of an input cell is Python's float() restricted to plain decimals: optional blanks (space,
 * tab), [+-]? (digits [. digits?] | . digits) ([eE] [+-]? digits)?, optional blanks. Values are
 * correctly rounded (exact integer arithmetic, else strtod), so they equal Python's float() of
 * the same cell bit for bit.
 *
 * hqsym_csv_format writes doubles as Python's repr() writes them: the shortest decimal string
 * that reads back to the same double (the nearest one if several are that short, then the even
 * one), positional for decimal exponents -5 < x < 16 and "1.5e-05" style beyond. The digits are
 * found with exact integer arithmetic (no floating point), so the output does not depend on the
 * compiler's floating-point flags.
 */
#ifndef HQSYM_CSVIO_H
#define HQSYM_CSVIO_H

#include <stddef.h>
#include <stdint.h>

#define HQSYM_CSV_OK 0
/** The text holds something only the exact parser handles or reports (see above). */
#define HQSYM_CSV_UNUSUAL 1
/** A NULL pointer, or an output buffer too small (nothing written beyond it). */
#define HQSYM_CSV_ERR_ARG 2

/** Longest text of one value: "-2.2250738585072014e-308" is 24 characters. */
#define HQSYM_CSV_MAX_CHARS 24

/** Parse the data lines buf[0..len) (no header; lines end in "\n" or "\r\n", the last one may
 * not). Blank lines (only blanks and commas) are skipped. Every other line must have ncells
 * cells; cell i goes to column col_of_cell[i] of out (a row-major (max_rows, ncols) array), or
 * is skipped when col_of_cell[i] < 0 (it must still be printable ASCII). *rows receives the
 * number of data lines. Returns HQSYM_CSV_OK, HQSYM_CSV_UNUSUAL, or HQSYM_CSV_ERR_ARG (NULL
 * pointers, a column index >= ncols, more than max_rows data lines). */
int hqsym_csv_parse(const char *buf, size_t len, uint32_t ncells, const int32_t *col_of_cell,
                    uint32_t ncols, uint32_t max_rows, double *out, uint32_t *rows);

/** Write n rows of k values (row-major data) as CSV lines, each ending in "\n": a value of a
 * column whose flag[j] is 1 as "1" when it is non-zero, else "0"; any other as repr() writes it.
 * out has cap bytes; n * (k * (HQSYM_CSV_MAX_CHARS + 1) + 1) always suffice. *written receives
 * the number of bytes. Returns HQSYM_CSV_OK or HQSYM_CSV_ERR_ARG. */
int hqsym_csv_format(uint32_t n, uint32_t k, const double *data, const uint8_t *flag, char *out,
                     size_t cap, size_t *written);

/** One value as repr() writes it, NUL-terminated, into out[HQSYM_CSV_MAX_CHARS + 1]; returns
 * the number of characters. */
int hqsym_csv_repr(double x, char *out);

#endif

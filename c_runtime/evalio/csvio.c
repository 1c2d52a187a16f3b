/*
 * CSV numbers in and out for `hqsym eval` (see csvio.h). Host tool, C99.
 *
 * Shortest round-trip digits, by exact integer arithmetic. A positive double is v = m 2^e; the
 * decimals that read back to v are those in the rounding interval [L, H] around it (closed when
 * m is even: ties round to even), L = v - 2^(e-1) (v - 2^(e-2) at a power of two, where the gap
 * below is half the gap above) and H = v + 2^(e-1). With a power of ten 10^q a little below the
 * spacing 2^e, floor(L / 10^q), floor(v / 10^q) and floor(H / 10^q) fit in 64 bits and the
 * interval is at least 7.5 units of 10^q wide. The answer is then the largest k such that a
 * multiple of 10^(q+k) lies in the interval, and of those multiples the one nearest v (ties to
 * an even last digit). The three floors, and whether each division was exact (and how v's
 * remainder compares with one half), come from 128- and 192-bit words for spacings 2^-123 to 2
 * (|v| from about 1e-21 to 1e16), and beyond from a small multi-precision integer: 2^e / 10^q is
 * a product of powers of 5 and 2 that needs up to about 1,100 bits at the ends of the range.
 *
 * Parsing: plain decimals with up to 15 significant digits and a decimal exponent within 22 by
 * one exact IEEE operation (Clinger), up to 19 digits by an estimate corrected with exact integer
 * comparisons, anything else by strtod (only with "." as the locale's decimal point).
 */
#include "csvio.h"

#include <float.h>
#include <locale.h>
#include <stdlib.h>
#include <string.h>

#if defined(__FAST_MATH__)
#error "csvio.c: the parser's exact operations need IEEE double arithmetic; build without -ffast-math"
#endif

/* 10^0 .. 10^19 */
static const uint64_t pow10_u64[20] = {1ull,
                                        10ull,
                                        100ull,
                                        1000ull,
                                        10000ull,
                                        100000ull,
                                        1000000ull,
                                        10000000ull,
                                        100000000ull,
                                        1000000000ull,
                                        10000000000ull,
                                        100000000000ull,
                                        1000000000000ull,
                                        10000000000000ull,
                                        100000000000000ull,
                                        1000000000000000ull,
                                        10000000000000000ull,
                                        100000000000000000ull,
                                        1000000000000000000ull,
                                        10000000000000000000ull};

/* ---- a little multi-precision unsigned integer: 32-bit limbs, least significant first ---- */

#define NLIMB 40 /* 1,280 bits: (4m + 2) 10^325 needs 1,135 */

typedef struct {
    uint32_t d[NLIMB];
    int n; /* limbs in use; d[n - 1] != 0 unless n == 0 */
} big;

/* how the bits dropped by a division compare with half the divisor */
enum { REM_ZERO, REM_BELOW, REM_HALF, REM_ABOVE };

static void big_set(big *b, uint64_t x) {
    b->d[0] = (uint32_t)x;
    b->d[1] = (uint32_t)(x >> 32);
    b->n = b->d[1] ? 2 : (b->d[0] ? 1 : 0);
}

static void big_mul_small(big *b, uint32_t f) {
    uint64_t carry = 0;
    int i;
    for (i = 0; i < b->n; ++i) {
        uint64_t t = (uint64_t)b->d[i] * f + carry;
        b->d[i] = (uint32_t)t;
        carry = t >> 32;
    }
    if (carry) {
        b->d[b->n++] = (uint32_t)carry;
    }
}

static void big_mul_pow10(big *b, int p) {
    for (; p >= 9; p -= 9) {
        big_mul_small(b, (uint32_t)pow10_u64[9]);
    }
    if (p > 0) {
        big_mul_small(b, (uint32_t)pow10_u64[p]);
    }
}

static void big_shl(big *b, int s) {
    int limbs = s / 32, bits = s % 32, i;
    if (b->n == 0) {
        return;
    }
    if (bits) {
        uint32_t carry = 0;
        for (i = 0; i < b->n; ++i) {
            uint32_t next = b->d[i] >> (32 - bits);
            b->d[i] = (b->d[i] << bits) | carry;
            carry = next;
        }
        if (carry) {
            b->d[b->n++] = carry;
        }
    }
    if (limbs) {
        for (i = b->n - 1; i >= 0; --i) {
            b->d[i + limbs] = b->d[i];
        }
        for (i = 0; i < limbs; ++i) {
            b->d[i] = 0;
        }
        b->n += limbs;
    }
}

/* b >>= s; returns how the dropped bits compare with 2^(s-1) */
static int big_shr(big *b, int s) {
    int limbs = s / 32, bits = s % 32, i, top, rest = 0, cls;
    /* the top dropped bit is bit s - 1; "rest" is whether any bit below it is set */
    int tl = (s - 1) / 32, tb = (s - 1) % 32;
    top = tl < b->n ? (int)((b->d[tl] >> tb) & 1u) : 0;
    for (i = 0; i < tl && i < b->n && !rest; ++i) {
        rest = b->d[i] != 0;
    }
    if (!rest && tl < b->n && tb > 0) {
        rest = (b->d[tl] & ((1u << tb) - 1u)) != 0;
    }
    cls = top ? (rest ? REM_ABOVE : REM_HALF) : (rest ? REM_BELOW : REM_ZERO);
    if (limbs >= b->n) {
        b->n = 0;
        return cls;
    }
    for (i = 0; i + limbs < b->n; ++i) {
        b->d[i] = b->d[i + limbs];
    }
    b->n -= limbs;
    if (bits) {
        for (i = 0; i < b->n; ++i) {
            uint32_t hi = i + 1 < b->n ? b->d[i + 1] : 0u;
            b->d[i] = (b->d[i] >> bits) | (hi << (32 - bits));
        }
    }
    while (b->n > 0 && b->d[b->n - 1] == 0) {
        b->n--;
    }
    return cls;
}

/* b /= dv; returns the remainder */
static uint32_t big_div_small(big *b, uint32_t dv) {
    uint64_t rem = 0;
    int i;
    for (i = b->n - 1; i >= 0; --i) {
        uint64_t cur = (rem << 32) | b->d[i];
        b->d[i] = (uint32_t)(cur / dv);
        rem = cur % dv;
    }
    while (b->n > 0 && b->d[b->n - 1] == 0) {
        b->n--;
    }
    return (uint32_t)rem;
}

/* b /= 10^p; returns how the remainder compares with 10^p / 2. The first divisions drop the
 * least significant part of the remainder, so the last one decides and the others break a tie */
static int big_div_pow10(big *b, int p) {
    int lower = 0;
    uint32_t dv = 1, r = 0;
    while (p > 0) {
        int step = p > 9 ? 9 : p;
        lower |= r != 0;
        dv = (uint32_t)pow10_u64[step];
        r = big_div_small(b, dv);
        p -= step;
    }
    if (r == 0) {
        return lower ? REM_BELOW : REM_ZERO;
    }
    if (2u * (uint64_t)r < dv) {
        return REM_BELOW;
    }
    if (2u * (uint64_t)r == dv) {
        return lower ? REM_ABOVE : REM_HALF;
    }
    return REM_ABOVE;
}

/* floor(num 2^e2 / 10^q), which fits in 64 bits; *cls: how the dropped part compares with 1/2 */
static uint64_t scaled(uint64_t num, int e2, int q, int *cls) {
    big b;
    big_set(&b, num);
    *cls = REM_ZERO;
    if (q < 0) {
        big_mul_pow10(&b, -q);
    }
    if (e2 > 0) {
        big_shl(&b, e2);
    }
    if (q > 0) {
        *cls = big_div_pow10(&b, q);
    }
    if (e2 < 0) {
        int c = big_shr(&b, -e2);
        /* after a division (q > 0 never meets e2 < 0 here) the shift alone decides */
        *cls = c;
    }
    return b.n == 0 ? 0u : (b.n == 1 ? b.d[0] : ((uint64_t)b.d[1] << 32) | b.d[0]);
}

/* floor(e log10(2)) or one less, for |e| <= 1,100 (78913 / 2^18 is just below log10(2),
 * 78914 / 2^18 just above: the product never rounds up across an integer) */
static int floor_log10_pow2(int e) {
    if (e >= 0) {
        return (int)(((int64_t)e * 78913) >> 18);
    }
    return -(int)((((int64_t)-e * 78914) + 262143) >> 18);
}

/* the three floors of the rounding interval, in units of 10^q, and their REM_* classes */
typedef struct {
    uint64_t vm, vr, vp; /* floor(L), floor(v), floor(H) */
    int cm, cr, cp;
} interval;

#if defined(__SIZEOF_INT128__)
__extension__ typedef unsigned __int128 u128;

/* a 192-bit value as three 64-bit words, least significant first */
typedef struct {
    uint64_t w[3];
} u192;

static u192 mul_64x128(uint64_t a, u128 b) {
    u128 lo = (u128)a * (uint64_t)b, hi = (u128)a * (uint64_t)(b >> 64);
    u192 r;
    r.w[0] = (uint64_t)lo;
    hi += lo >> 64;
    r.w[1] = (uint64_t)hi;
    r.w[2] = (uint64_t)(hi >> 64);
    return r;
}

static u192 add192(u192 a, u192 b, int sub) {
    u192 r;
    int i;
    unsigned carry = 0;
    for (i = 0; i < 3; ++i) {
        uint64_t x = a.w[i], y = b.w[i];
        if (sub) {
            r.w[i] = x - y - carry;
            carry = x < y || (x == y && carry);
        } else {
            r.w[i] = x + y + carry;
            carry = r.w[i] < x || (r.w[i] == x && carry);
        }
    }
    return r;
}

/* floor(a / 2^s) for 0 < s < 192 when it fits in 64 bits; *cls as big_shr's */
static uint64_t shr192(u192 a, int s, int *cls) {
    int wl = (s - 1) / 64, wb = (s - 1) % 64, i, top, rest = 0;
    u128 hi;
    top = (int)((a.w[wl] >> wb) & 1u);
    for (i = 0; i < wl; ++i) {
        rest |= a.w[i] != 0;
    }
    rest |= wb > 0 && (a.w[wl] & ((1ull << wb) - 1u)) != 0;
    *cls = top ? (rest ? REM_ABOVE : REM_HALF) : (rest ? REM_BELOW : REM_ZERO);
    i = s / 64;
    hi = i < 2 ? ((u128)a.w[i + 1] << 64) | a.w[i] : a.w[2];
    return (uint64_t)(hi >> (s % 64));
}

/* the common case, 2^-123 <= the spacing 2^e <= 2 (|v| from about 1e-21 to 1e16): 10^-q fits
 * in 128 bits and the products in 192; returns 0 when v is outside it */
static int interval_fast(uint64_t m, int e, int q, int asym, interval *iv) {
    int p = -q, s = 2 - e;
    u128 pw;
    u192 v, d;
    if (e > 1 || p > 38 || s >= 190) {
        return 0;
    }
    pw = p > 19 ? (u128)pow10_u64[19] * pow10_u64[p - 19] : (u128)pow10_u64[p];
    v = mul_64x128(4 * m, pw);
    d = mul_64x128(2, pw);
    iv->vr = shr192(v, s, &iv->cr);
    iv->vp = shr192(add192(v, d, 0), s, &iv->cp);
    if (asym) {
        d = mul_64x128(1, pw);
    }
    iv->vm = shr192(add192(v, d, 1), s, &iv->cm);
    return 1;
}
#endif

static void interval_exact(uint64_t m, int e, int q, int asym, interval *iv) {
#if defined(__SIZEOF_INT128__)
    if (interval_fast(m, e, q, asym, iv)) {
        return;
    }
#endif
    iv->vr = scaled(4 * m, e - 2, q, &iv->cr);
    iv->vp = scaled(4 * m + 2, e - 2, q, &iv->cp);
    iv->vm = scaled(4 * m - (asym ? 1u : 2u), e - 2, q, &iv->cm);
}

static char *put_exp(char *p, int x) {
    *p++ = 'e';
    *p++ = x < 0 ? '-' : '+';
    if (x < 0) {
        x = -x;
    }
    if (x >= 100) {
        *p++ = (char)('0' + x / 100);
    }
    *p++ = (char)('0' + (x / 10) % 10);
    *p++ = (char)('0' + x % 10);
    return p;
}

/* the decimal digits of c > 0 written so that they end at end[-1] (eight digits at a time in
 * 32-bit arithmetic, two per step); returns the first one */
static char *put_digits(uint64_t c, char *end) {
    static const char pairs[] = "00010203040506070809101112131415161718192021222324252627282930"
                                "31323334353637383940414243444546474849505152535455565758596061"
                                "62636465666768697071727374757677787980818283848586878889909192"
                                "93949596979899";
    char *p = end;
    int i;
    while (c >= 100000000u) {
        uint32_t low = (uint32_t)(c % 100000000u);
        c /= 100000000u;
        for (i = 0; i < 4; ++i) {
            uint32_t two = low % 100u;
            low /= 100u;
            p -= 2;
            memcpy(p, pairs + 2 * two, 2);
        }
    }
    {
        uint32_t low = (uint32_t)c;
        while (low >= 100u) {
            uint32_t two = low % 100u;
            low /= 100u;
            p -= 2;
            memcpy(p, pairs + 2 * two, 2);
        }
        if (low >= 10u) {
            p -= 2;
            memcpy(p, pairs + 2 * low, 2);
        } else {
            *--p = (char)('0' + low);
        }
    }
    return p;
}

/* the tail below a digit d that is being dropped, given the tail below d (REM_* classes) */
static int drop_digit(unsigned d, int tail) {
    if (d > 5) {
        return REM_ABOVE;
    }
    if (d == 5) {
        return tail == REM_ZERO ? REM_HALF : REM_ABOVE;
    }
    return d == 0 && tail == REM_ZERO ? REM_ZERO : REM_BELOW;
}

int hqsym_csv_repr(double x, char *out) {
    uint64_t bits, m, c, lo, hi;
    uint32_t be;
    int neg, e, q, k = 0, ndig = 0, decpt, i, asym, incl;
    interval iv;
    char dig[24], *p = out;
    memcpy(&bits, &x, sizeof bits);
    neg = (int)(bits >> 63);
    be = (uint32_t)(bits >> 52) & 0x7ffu;
    m = bits & ((1ull << 52) - 1u);
    if (be == 0x7ffu) {
        strcpy(out, m ? "nan" : (neg ? "-inf" : "inf"));
        return (int)strlen(out);
    }
    if (neg) {
        *p++ = '-';
    }
    if (be == 0 && m == 0) {
        strcpy(p, "0.0");
        return (int)(p - out) + 3;
    }
    asym = m == 0 && be > 1; /* a power of two: the gap below is half the gap above */
    if (be == 0) {
        e = -1074;
    } else {
        m |= 1ull << 52;
        e = (int)be - 1075;
    }
    incl = (int)((m & 1u) == 0);
    q = floor_log10_pow2(e) - 1;
    interval_exact(m, e, q, asym, &iv);
    /* drop digits while a multiple of the next power of ten is inside the interval (there is
     * one at 10^0: the interval is at least 7.5 units wide). The hz, lz flags: every digit
     * dropped from H, L so far is 0 and so was the remainder; tail: how v's dropped part
     * compares with half a unit */
    {
        int hz = iv.cp == REM_ZERO, lz = iv.cm == REM_ZERO, tail = iv.cr;
        uint64_t h = iv.vp, l = iv.vm, v = iv.vr;
        for (;;) {
            uint64_t h1 = h / 10, l1 = l / 10;
            int hz1 = hz && h % 10 == 0, lz1 = lz && l % 10 == 0;
            uint64_t top = h1 - (uint64_t)(!incl && hz1);
            uint64_t bottom = l1 + (uint64_t)(incl ? !lz1 : 1);
            if (h1 == 0 || bottom > top) {
                break;
            }
            tail = drop_digit((unsigned)(v % 10), tail);
            v /= 10;
            h = h1;
            l = l1;
            hz = hz1;
            lz = lz1;
            k += 1;
        }
        hi = h - (uint64_t)(!incl && hz);
        lo = l + (uint64_t)(incl ? !lz : 1);
        c = v + (uint64_t)(tail == REM_ABOVE || (tail == REM_HALF && (v & 1u)));
        if (c > hi) {
            c = hi; /* the nearest multiple is outside: the one on v's other side is inside */
        }
        if (c < lo) {
            c = lo;
        }
    }
    {
        const char *d = put_digits(c, dig + sizeof dig);
        ndig = (int)(dig + sizeof dig - d);
        decpt = ndig + k + q; /* v = 0.d1 d2 ... dn 10^decpt */
        if (decpt <= -4 || decpt > 16) {
            *p++ = d[0];
            if (ndig > 1) {
                *p++ = '.';
                memcpy(p, d + 1, (size_t)ndig - 1);
                p += ndig - 1;
            }
            p = put_exp(p, decpt - 1);
        } else if (decpt <= 0) {
            memcpy(p, "0.000", (size_t)(2 - decpt));
            p += 2 - decpt;
            memcpy(p, d, (size_t)ndig);
            p += ndig;
        } else if (decpt >= ndig) {
            memcpy(p, d, (size_t)ndig);
            p += ndig;
            for (i = ndig; i < decpt; ++i) {
                *p++ = '0';
            }
            memcpy(p, ".0", 2);
            p += 2;
        } else {
            memcpy(p, d, (size_t)decpt);
            p += decpt;
            *p++ = '.';
            memcpy(p, d + decpt, (size_t)(ndig - decpt));
            p += ndig - decpt;
        }
    }
    *p = '\0';
    return (int)(p - out);
}

int hqsym_csv_format(uint32_t n, uint32_t k, const double *data, const uint8_t *flag, char *out,
                     size_t cap, size_t *written) {
    size_t at = 0, need = (size_t)k * (HQSYM_CSV_MAX_CHARS + 1) + 1;
    uint32_t r, j;
    if (written == NULL || (n > 0 && (data == NULL || flag == NULL || out == NULL))) {
        return HQSYM_CSV_ERR_ARG;
    }
    *written = 0;
    for (r = 0; r < n; ++r) {
        if (cap - at < need) {
            return HQSYM_CSV_ERR_ARG;
        }
        for (j = 0; j < k; ++j) {
            double x = data[(size_t)r * k + j];
            if (flag[j]) {
                out[at++] = x != 0 ? '1' : '0';
            } else {
                at += (size_t)hqsym_csv_repr(x, out + at);
            }
            out[at++] = j + 1 < k ? ',' : '\n';
        }
        if (k == 0) {
            out[at++] = '\n';
        }
    }
    *written = at;
    return HQSYM_CSV_OK;
}

/* ---- parsing ---- */

static int blank(char c) { return c == ' ' || c == '\t'; }
static int digit(char c) { return c >= '0' && c <= '9'; }

/* the eight bytes at s as a word, the first byte least significant */
static uint64_t load8(const char *s) {
    uint64_t v;
#if defined(__BYTE_ORDER__) && defined(__ORDER_LITTLE_ENDIAN__) && \
    __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    memcpy(&v, s, sizeof v);
#else
    int i;
    v = 0;
    for (i = 7; i >= 0; --i) {
        v = (v << 8) | (unsigned char)s[i];
    }
#endif
    return v;
}

/* whether the eight bytes at s are all decimal digits: each byte has high nibble 3 and low
 * nibble at most 9 (adding 6 keeps the high nibble at 3) */
static int eight_digits(const char *s) {
    uint64_t v = load8(s);
    return (v & 0xF0F0F0F0F0F0F0F0ull) == 0x3030303030303030ull &&
           ((v + 0x0606060606060606ull) & 0xF0F0F0F0F0F0F0F0ull) == 0x3030303030303030ull;
}

/* the value of eight decimal digits at s, first digit most significant: adjacent lanes are
 * combined by one multiplication each, digits into pairs (x 10 + 1), pairs into fours
 * (x 100 + 1), fours into the eight (x 10000 + 1) */
static uint64_t eight_digits_value(const char *s) {
    uint64_t v = load8(s) & 0x0F0F0F0F0F0F0F0Full;
    v = (v * 2561u) >> 8;
    v = ((v & 0x00FF00FF00FF00FFull) * 6553601u) >> 16;
    return ((v & 0x0000FFFF0000FFFFull) * 42949672960001ull) >> 32;
}

/* printable ASCII or tab, no quote: what the exact parser would read the same way */
static int plain_text(const char *s, size_t n) {
    size_t i;
    for (i = 0; i < n; ++i) {
        unsigned char ch = (unsigned char)s[i];
        if (ch == '"' || ch > 0x7e || (ch < 0x20 && ch != '\t')) {
            return 0;
        }
    }
    return 1;
}

#define CELL_MAX 64 /* longer numbers go to the exact parser */

#if FLT_EVAL_METHOD == 0
/* exact powers of ten as doubles (10^22 is the last one) */
static const double exact_pow10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                       1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                       1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
#endif

#if defined(__SIZEOF_INT128__) && FLT_EVAL_METHOD == 0
/* 5^0 .. 5^22 (5^22 < 2^52) */
static const uint64_t pow5[23] = {1ull,
                                  5ull,
                                  25ull,
                                  125ull,
                                  625ull,
                                  3125ull,
                                  15625ull,
                                  78125ull,
                                  390625ull,
                                  1953125ull,
                                  9765625ull,
                                  48828125ull,
                                  244140625ull,
                                  1220703125ull,
                                  6103515625ull,
                                  30517578125ull,
                                  152587890625ull,
                                  762939453125ull,
                                  3814697265625ull,
                                  19073486328125ull,
                                  95367431640625ull,
                                  476837158203125ull,
                                  2384185791015625ull};

static u192 u192_of(u128 x) {
    u192 r;
    r.w[0] = (uint64_t)x;
    r.w[1] = (uint64_t)(x >> 64);
    r.w[2] = 0;
    return r;
}

/* a << s for 0 <= s < 64 + 64 when the result fits in 192 bits */
static u192 shl192(u192 a, int s) {
    u192 r = a;
    if (s >= 64) {
        r.w[2] = r.w[1];
        r.w[1] = r.w[0];
        r.w[0] = 0;
        s -= 64;
    }
    if (s > 0) {
        r.w[2] = (r.w[2] << s) | (r.w[1] >> (64 - s));
        r.w[1] = (r.w[1] << s) | (r.w[0] >> (64 - s));
        r.w[0] <<= s;
    }
    return r;
}

static int cmp192(u192 a, u192 b) {
    int i;
    for (i = 2; i >= 0; --i) {
        if (a.w[i] != b.w[i]) {
            return a.w[i] < b.w[i] ? -1 : 1;
        }
    }
    return 0;
}

/* sign of M 10^E - K 2^t, exactly (-22 <= E <= 22, M < 2^64, K < 2^56), or 2 when a shift
 * would pass 127 bits (never for the doubles near M 10^E that exact_decimal asks about: both
 * sides stay below 2^118) */
static int cmp_decimal(uint64_t M, int E, uint64_t K, int t) {
    /* E >= 0: M 5^E 2^E vs K 2^t; E < 0: M vs K 5^-E 2^(t - E) */
    u192 a = u192_of(E >= 0 ? (u128)M * pow5[E] : (u128)M);
    u192 b = u192_of(E >= 0 ? (u128)K : (u128)K * pow5[-E]);
    int s = t - E;
    if (s > 127 || s < -127) {
        return 2;
    }
    if (s >= 0) {
        b = shl192(b, s);
    } else {
        a = shl192(a, -s);
    }
    return cmp192(a, b);
}

/* *x = M 10^E correctly rounded to nearest, ties to even, for 0 < M < 2^64 and |E| <= 22: an
 * estimate within an ulp or two (one IEEE operation on (double)M), moved to its neighbour while
 * M 10^E lies beyond the halfway point to it (exact integer comparisons). Returns 0 if it did
 * not settle (the caller then uses strtod). */
static int exact_decimal(uint64_t M, int E, double *x) {
    double y = E >= 0 ? (double)M * exact_pow10[E] : (double)M / exact_pow10[-E];
    int step;
    for (step = 0; step < 8; ++step) {
        uint64_t bits, frac, m;
        int e, up, lo;
        memcpy(&bits, &y, sizeof bits);
        frac = bits & ((1ull << 52) - 1u);
        m = frac | (1ull << 52);
        e = (int)((bits >> 52) & 0x7ffu) - 1075; /* y = m 2^e, normal: 1e-22 <= M 10^E < 2^138 */
        up = cmp_decimal(M, E, 2 * m + 1, e - 1);
        if (up == 2) {
            return 0;
        }
        if (up > 0 || (up == 0 && (m & 1u))) {
            bits += 1;
        } else {
            /* the halfway point below: a quarter of the gap lower at a power of two */
            lo = frac == 0 ? cmp_decimal(M, E, 4 * m - 1, e - 2)
                           : cmp_decimal(M, E, 2 * m - 1, e - 1);
            if (lo == 2) {
                return 0;
            }
            if (lo < 0 || (lo == 0 && (m & 1u))) {
                bits -= 1;
            } else {
                *x = y;
                return 1;
            }
        }
        memcpy(&y, &bits, sizeof y);
    }
    return 0;
}
#define HAVE_EXACT_DECIMAL 1
#endif

/* One input cell s[0..n): optional blanks, [+-]? (d+ [. d*] | . d+) ([eE] [+-]? d+)?, optional
 * blanks, to a finite double correctly rounded; 0 if it is not of that form or not finite. At
 * most 15 significant digits and a decimal exponent within 22 (the usual case for logged data)
 * convert with one exact operation (Clinger: both operands are exact doubles, so the IEEE
 * product or quotient is the correctly rounded value); anything else through strtod. */
static int parse_cell(const char *s, size_t n, double *x) {
    size_t i = 0, start, sig = 0;
    uint64_t mant = 0;
    int neg = 0, any = 0, exp10 = 0, eneg = 0, ev = 0;
    while (n > 0 && blank(*s)) {
        ++s;
        --n;
    }
    while (n > 0 && blank(s[n - 1])) {
        --n;
    }
    if (i < n && (s[i] == '+' || s[i] == '-')) {
        neg = s[i] == '-';
        ++i;
    }
    /* integer digits (leading zeros skipped); at most 19 significant digits are kept in mant,
     * and sig counts them all (more than 19: strtod reads the cell) */
    start = i;
    while (i < n && s[i] == '0') {
        ++i;
    }
    for (; i < n && digit(s[i]); ++i, ++sig) {
        if (sig < 19) {
            mant = mant * 10u + (uint64_t)(s[i] - '0');
        } else {
            ++exp10;
        }
    }
    any = i > start;
    if (i < n && s[i] == '.') {
        start = ++i;
        if (sig == 0) {
            for (; i < n && s[i] == '0'; ++i) {
                --exp10;
            }
        }
        /* eight digits at a time while they fit in the 19 kept */
        while (sig + 8 <= 19 && n - i >= 8 && eight_digits(s + i)) {
            mant = mant * 100000000u + eight_digits_value(s + i);
            i += 8;
            sig += 8;
            exp10 -= 8;
        }
        for (; i < n && digit(s[i]); ++i, ++sig) {
            if (sig < 19) {
                mant = mant * 10u + (uint64_t)(s[i] - '0');
                --exp10;
            }
        }
        any |= i > start;
    }
    if (!any) {
        return 0;
    }
    if (i < n && (s[i] == 'e' || s[i] == 'E')) {
        size_t ed = 0;
        ++i;
        if (i < n && (s[i] == '+' || s[i] == '-')) {
            eneg = s[i] == '-';
            ++i;
        }
        for (; i < n && digit(s[i]); ++i, ++ed) {
            if (ev < 100000) {
                ev = ev * 10 + (s[i] - '0');
            }
        }
        if (ed == 0) {
            return 0;
        }
    }
    if (i != n) {
        return 0;
    }
    exp10 += eneg ? -ev : ev;
#if FLT_EVAL_METHOD == 0
    if (sig <= 15 && exp10 >= -22 && exp10 <= 22) {
        double m = (double)mant; /* exact: mant < 10^15 < 2^53 */
        *x = exp10 >= 0 ? m * exact_pow10[exp10] : m / exact_pow10[-exp10];
        if (neg) {
            *x = -*x;
        }
        return 1;
    }
#endif
#if defined(HAVE_EXACT_DECIMAL)
    if (sig <= 19 && mant != 0 && exp10 >= -22 && exp10 <= 22 && exact_decimal(mant, exp10, x)) {
        if (neg) {
            *x = -*x;
        }
        return 1;
    }
#endif
    if (n > CELL_MAX) {
        return 0;
    }
    {
        char tmp[CELL_MAX + 1], *end;
        uint64_t bits;
        memcpy(tmp, s, n);
        tmp[n] = '\0';
        *x = strtod(tmp, &end);
        memcpy(&bits, x, sizeof bits);
        /* every character read, and finite (a bit compare: no flag can fold it away) */
        return end == tmp + n && ((bits >> 52) & 0x7ffu) != 0x7ffu;
    }
}

int hqsym_csv_parse(const char *buf, size_t len, uint32_t ncells, const int32_t *col_of_cell,
                    uint32_t ncols, uint32_t max_rows, double *out, uint32_t *rows) {
    size_t pos = 0;
    uint32_t i, row = 0;
    const struct lconv *lc = localeconv();
    if (rows == NULL || (len > 0 && buf == NULL) || col_of_cell == NULL || ncells == 0) {
        return HQSYM_CSV_ERR_ARG;
    }
    *rows = 0;
    for (i = 0; i < ncells; ++i) {
        if (col_of_cell[i] >= (int32_t)ncols) {
            return HQSYM_CSV_ERR_ARG;
        }
    }
    if (lc == NULL || strcmp(lc->decimal_point, ".") != 0) {
        return HQSYM_CSV_UNUSUAL; /* strtod would read another decimal point */
    }
    while (pos < len) {
        const char *nl = memchr(buf + pos, '\n', len - pos);
        size_t end = nl ? (size_t)(nl - buf) : len, next = nl ? end + 1 : len, j, start;
        uint32_t cell = 0;
        if (end > pos && buf[end - 1] == '\r') {
            --end;
        }
        for (j = pos; j < end && (blank(buf[j]) || buf[j] == ','); ++j) {
        }
        if (j < end) { /* not a blank line */
            if (row >= max_rows || out == NULL) {
                return HQSYM_CSV_ERR_ARG;
            }
            for (start = pos;; ++cell) {
                const char *comma = memchr(buf + start, ',', end - start);
                size_t stop = comma ? (size_t)(comma - buf) : end;
                if (cell >= ncells) {
                    return HQSYM_CSV_UNUSUAL;
                }
                /* an input cell's grammar admits only digits, signs, '.', 'e', 'E' and blanks;
                 * any other cell must be printable ASCII without quotes */
                if (col_of_cell[cell] >= 0) {
                    if (!parse_cell(buf + start, stop - start,
                                    out + (size_t)row * ncols + (size_t)col_of_cell[cell])) {
                        return HQSYM_CSV_UNUSUAL;
                    }
                } else if (!plain_text(buf + start, stop - start)) {
                    return HQSYM_CSV_UNUSUAL;
                }
                if (!comma) {
                    break;
                }
                start = stop + 1;
            }
            if (cell + 1 != ncells) {
                return HQSYM_CSV_UNUSUAL;
            }
            ++row;
        }
        pos = next;
    }
    *rows = row;
    return HQSYM_CSV_OK;
}

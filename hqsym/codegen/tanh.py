"""The generated law's ``tanh``: inline C without libm, within 1 ulp of the correctly rounded value.

glibc computes ``tanh`` through ``expm1`` (about 90 instructions a call on x86-64, 130 with
newlib's ``tanhf`` on the Cortex-M4F), and a call in the middle of the straight-line law makes
the compiler spill every live floating-point register around it. The generated functions
(except the parameter rules, which must agree with Python's ``check_params`` bit for bit) call
``hq_tanh`` instead: a ``static inline`` function emitted into each file that uses it, in the
file's precision. For ``a = |x|``:

* ``a < 2^-27`` (``2^-12`` in float32): ``x`` itself (``tanh`` rounds to it; ``-0`` stays ``-0``);
* ``a < 9/16``: ``x + x s P(s) / Q(s)``, ``s = x^2``, with ``P/Q`` the Pade approximant of
  ``(tanh x - x) / x^3`` in ``s`` (degrees [3/3] in double, [1/2] in float32);
* ``a < A`` (``A = 305/16`` in double, ``145/16`` in float32): with ``c = j/8`` the nearest
  (``j >= 5``) and ``y = a - c`` (exact: Sterbenz), ``|y| <= 1/16``,
  ``tanh(c + y) = T + (1 - T^2) tanh(y) / (1 + T tanh(y))``, ``T = tanh(c)`` tabulated in two
  parts (``T_hi + T_lo``, a table of ``T_hi, T_lo, 1 - T^2`` per ``j``) and ``tanh(y)`` by its
  Taylor series (through ``y^11`` in double, ``y^5`` in float32);
* beyond: ``+-1`` (``tanh`` rounds to 1 there: ``2 exp(-2a) < u / 2``); NaN stays NaN.

The branches test ``x`` itself (``-9/16 < x < 9/16``, ``x >= A``, ``x <= -A``, then ``x == x``),
not ``a``, so that an interval analysis (Frama-C's EVA, ``hqsym prove``) bounds ``x`` in each; what
it cannot relate (that ``a >= 9/16`` once the first test failed, and ``|y| <= 1/16``) the table
branch states as two clamps that never act (:data:`CLAMPS`). The proof rests on no hypothesis
about ``hq_tanh``, where it took three ACSL ``admit`` per precision before; the result is the
same for every input, bit for bit (every float32, and 4.8e9 doubles, were compared with the
former function).

Everything is computed here exactly (``fractions``, ``decimal``): the Taylor coefficients from
``tanh' = 1 - tanh^2``, the Pade approximants from them, the table to 60 digits, then rounded
once to the precision (written as hexadecimal literals, so the C compiler reads them exactly).
The error analysis is in docs/runtime.md; ``tests/test_tanh.py`` checks it densely in double
(against ``decimal``) and exhaustively over every float32 (against double).
"""

from __future__ import annotations

import decimal
from fractions import Fraction
from functools import lru_cache
from typing import Any

__all__ = ["CLAMPS", "TANH_NAME", "tanh_source", "tanh_parameters"]

TANH_NAME = "hq_tanh"
"""The static function the generated functions call instead of libm's ``tanh``."""

CLAMPS: tuple[tuple[str, str, str], ...] = (
    ("a", "a0", "a >= 9/16"),
    ("y", "y0", "|y| <= 1/16"),
)
"""The clamps of the table branch that never act: ``(clamped value, value before, the bound it
states)``. For every ``x`` that reaches them the value already lies within the bound (``|x| >=
9/16`` there, and ``j`` is the nearest cell: the module's docstring), so the function equals the
unclamped one bit for bit (``hqsym.tools.prove.tanh_check`` runs every float32 through it); the
clamp states the bound in C, where an interval analysis sees it, instead of an ACSL ``admit``."""

_SMALL = Fraction(9, 16)  # the Pade branch below it
_TINY = {"double": Fraction(1, 2**27), "float": Fraction(1, 2**12)}  # x itself below it
_STEP = 8  # table spacing 1/8: |y| <= 1/16
_J0 = 5  # the first table centre, 5/8 (covers [9/16, 11/16))
_LARGE = {"double": Fraction(305, 16), "float": Fraction(145, 16)}
_PADE = {"double": (3, 3), "float": (1, 2)}
_TAYLOR = {"double": 5, "float": 2}  # coefficients of tanh(y) after y: y^3 ... y^(2n+1)


@lru_cache(maxsize=1)
def _tanh_series(n: int = 40) -> tuple[Fraction, ...]:
    """Taylor coefficients a_k of tanh (a_0 = 0, a_1 = 1, ...) from (k+1) a_{k+1} = [k = 0] -
    sum_{i+j=k} a_i a_j (tanh' = 1 - tanh^2), exact."""
    a = [Fraction(0)] * (n + 1)
    for k in range(n):
        conv = sum((a[i] * a[k - i] for i in range(k + 1)), Fraction(0))
        a[k + 1] = ((1 if k == 0 else 0) - conv) / (k + 1)
    return tuple(a)


def _g_series(n: int) -> list[Fraction]:
    """Coefficients of g(s) = (tanh x - x) / x^3 in s = x^2."""
    a = _tanh_series(2 * n + 6)
    return [a[2 * k + 3] for k in range(n)]


def _solve(m: list[list[Fraction]], b: list[Fraction]) -> list[Fraction]:
    """Gaussian elimination in exact arithmetic (the small Pade systems)."""
    n = len(b)
    aug = [row[:] + [b[i]] for i, row in enumerate(m)]
    for c in range(n):
        p = next(r for r in range(c, n) if aug[r][c] != 0)
        aug[c], aug[p] = aug[p], aug[c]
        for r in range(n):
            if r != c and aug[r][c] != 0:
                f = aug[r][c] / aug[c][c]
                aug[r] = [x - f * y for x, y in zip(aug[r], aug[c], strict=True)]
    return [aug[i][n] / aug[i][i] for i in range(n)]


def _pade(m: int, n: int) -> tuple[list[Fraction], list[Fraction]]:
    """Pade approximant [m/n] of g: P (degree m), Q (degree n, Q(0) = 1), exact."""
    g = _g_series(m + n + 1)

    def coef(k: int) -> Fraction:
        return g[k] if k >= 0 else Fraction(0)

    # Q g - P = O(s^(m+n+1)): the coefficients m+1 .. m+n give Q's
    q = _solve([[coef(m + i - j) for j in range(1, n + 1)] for i in range(1, n + 1)],
               [-coef(m + i) for i in range(1, n + 1)])  # fmt: skip
    qq = [Fraction(1), *q]
    p = [
        sum((qq[j] * coef(k - j) for j in range(min(k, n) + 1)), Fraction(0)) for k in range(m + 1)
    ]
    return p, qq


def _tanh_decimal(c: Fraction, digits: int = 60) -> decimal.Decimal:
    """tanh(c) for c >= 1/2 to ``digits`` digits (no cancellation there)."""
    with decimal.localcontext() as ctx:
        ctx.prec = digits + 10
        e = (decimal.Decimal(c.numerator) / decimal.Decimal(c.denominator) * 2).exp()
        return (e - 1) / (e + 1)


def _round(x: Fraction, real: str) -> float:
    """``x`` rounded to nearest-even in ``real`` (double or float), as a Python float."""
    if real == "double":
        return float(x)
    if x == 0:
        return 0.0
    sign, x = (-1 if x < 0 else 1), abs(x)
    e = x.numerator.bit_length() - x.denominator.bit_length()
    if Fraction(2) ** e > x:
        e -= 1
    e = max(e, -126)  # subnormals share the smallest exponent
    scaled = x * Fraction(2) ** (23 - e)
    m = scaled.numerator // scaled.denominator
    rest = scaled - m
    if rest > Fraction(1, 2) or (rest == Fraction(1, 2) and m % 2 == 1):
        m += 1
    return sign * float(Fraction(m) * Fraction(2) ** (e - 23))


def _lit(v: float, real: str) -> str:
    """An exact C literal: hexadecimal, with ``f`` in float."""
    if v == 0:
        return "0.0f" if real == "float" else "0.0"
    text = v.hex()  # [-]0x1.<13 hex digits>p<exp>
    mant, exp = text.split("p")
    mant = mant.rstrip("0").rstrip(".")
    return f"{mant}p{exp}" + ("f" if real == "float" else "")


def tanh_parameters(real: str) -> dict[str, Any]:
    """Every constant of the ``real`` variant, rounded as the C source has them: ``p``, ``q``
    (Pade), ``c`` (Taylor of tanh(y), from y^3), ``table`` (T_hi, T_lo, 1 - T^2 per j from
    ``j0``), ``small``, ``large``, ``step``, ``j0``, ``tiny`` (for the tests and the error
    analysis)."""
    if real not in _PADE:
        raise ValueError(f"real: 'double' or 'float', not {real!r}")
    p, q = _pade(*_PADE[real])
    a = _tanh_series(2 * _TAYLOR[real] + 2)
    taylor = [a[2 * k + 3] for k in range(_TAYLOR[real])]
    large = _LARGE[real]
    j_max = int(large * _STEP - Fraction(1, 2))  # a < large: round(8a) <= j_max
    table = []
    for j in range(_J0, j_max + 1):
        t = Fraction(_tanh_decimal(Fraction(j, _STEP)))
        hi = _round(t, real)
        lo = _round(t - Fraction(hi), real)
        table.append((hi, lo, _round(1 - t * t, real)))
    return {
        "p": [_round(x, real) for x in p],
        "q": [_round(x, real) for x in q],
        "c": [_round(x, real) for x in taylor],
        "table": table,
        "small": float(_SMALL),
        "tiny": float(_TINY[real]),
        "large": float(large),
        "step": _STEP,
        "j0": _J0,
    }


def _horner(var: str, coefs: list[str]) -> str:
    """c0 + var * (c1 + var * (...)) as C text."""
    text = coefs[-1]
    for c in reversed(coefs[:-1]):
        text = f"{c} + ({var} * ({text}))"
    return text


@lru_cache(maxsize=4)
def tanh_source(real: str) -> str:
    """The C source of ``hq_tanh`` for ``real`` ('double' or 'float'): a table and a
    ``static inline`` function (C99; every literal exact, none of the other precision)."""
    prm = tanh_parameters(real)

    def L(v: float) -> str:
        return _lit(float(v), real)

    one, half = L(1.0), L(0.5)
    p = [L(v) for v in prm["p"]]
    q = [L(v) for v in prm["q"][1:]]
    c = [L(v) for v in prm["c"]]
    table: list[tuple[float, float, float]] = prm["table"]
    fabs = "fabsf" if real == "float" else "fabs"
    small, tiny = L(prm["small"]), L(prm["tiny"])
    rows = ",\n".join(f"      {{{L(hi)}, {L(lo)}, {L(s)}}}" for hi, lo, s in table)
    n = len(table)
    big = L(prm["large"])
    pade = f"({_horner('s', p)}) / ({one} + (s * ({_horner('s', q)})))"
    series = _horner("y2", c)
    large = _LARGE[real]
    note = (f"[{_PADE[real][0]}/{_PADE[real][1]}] Pade in s = x^2; below {large.numerator}/"
            f"{large.denominator}, about the nearest c = j/8 (y = |x| - c exact, |y| <= 1/16): "
            "T + (1 - T^2) t / (1 + T t), T = tanh c in two parts, t = tanh y by its Taylor "
            f"series to y^{2 * len(c) + 1}; beyond, +-1")  # fmt: skip
    return (
        "/* tanh without libm (hqsym/codegen/tanh.py), within 1 ulp of the correctly rounded "
        "value\n"
        f" * (docs/runtime.md): x itself below 2^{-27 if real == 'double' else -12}; below 9/16, "
        f"{note}; NaN stays NaN */\n"
        f"static inline {real} {TANH_NAME}({real} x) {{\n"
        f"  static const {real} hq_tanh_tab[{n}][3] = {{ /* T_hi, T_lo, 1 - T^2 at c = j/8, "
        f"j >= {prm['j0']} */\n{rows}\n  }};\n"
        f"  if ((x > -{small}) && (x < {small})) {{\n"
        "    /* |x| < 9/16 (NaN fails both compares): tested on x itself, so that an interval\n"
        "     * analysis bounds x (and x * x) here */\n"
        f"    const {real} s = x * x;\n"
        f"    if ((x > -{tiny}) && (x < {tiny})) {{\n"
        "      return x; /* tanh x rounds to x; and -0 stays -0 */\n"
        "    }\n"
        f"    return x + ((x * s) * ({pade}));\n"
        "  }\n"
        f"  if (x >= {big}) {{\n"
        f"    return {one}; /* tanh x rounds to 1 */\n"
        "  }\n"
        f"  if (x <= -{big}) {{\n"
        f"    return -{one};\n"
        "  }\n"
        "  if (x == x) {\n"
        f"    /* here 9/16 <= |x| < {large.numerator}/{large.denominator}; x == x holds for every "
        "x but NaN, and it tells an\n"
        "     * interval analysis that x is not NaN, which it does not infer from the compares\n"
        "     * above. The two clamps below never act: a >= 9/16 (the first test failed) and\n"
        "     * |y| <= 1/16 (j is the nearest cell) for every x that reaches them "
        "(docs/runtime.md,\n"
        "     * the tanh bound; tanh_check runs every float32 through both); they state in C what\n"
        "     * an interval analysis cannot relate (the failed test to a, j to a) */\n"
        f"    const {real} a0 = {fabs}(x);\n"
        f"    const {real} a = (a0 < {small}) ? {small} : a0;\n"
        f"    const {real} u = (a * {L(8.0)}) + {half};\n"
        "    const int j = (int)u;\n"
        f"    const {real} y0 = a - (({real})j * {L(0.125)});\n"
        f"    const {real} y = (y0 < {L(-0.0625)}) ? {L(-0.0625)} : ((y0 > {L(0.0625)}) ? "
        f"{L(0.0625)} : y0);\n"
        f"    const {real} y2 = y * y;\n"
        f"    const {real} t = y + ((y * y2) * ({series}));\n"
        f"    const {real}* e = hq_tanh_tab[j - {prm['j0']}];\n"
        f"    const {real} r = e[0] + (e[1] + ((e[2] * t) / ({one} + (e[0] * t))));\n"
        f"    return (x < {L(0.0)}) ? -r : r;\n"
        "  }\n"
        f"  return x * {L(0.0)}; /* NaN, the only x left: stays NaN (x + x's bits: x quietened); "
        "a\n   * bounded value to an interval analysis, which does not see that x == x failed */\n"
        "}\n"
    )

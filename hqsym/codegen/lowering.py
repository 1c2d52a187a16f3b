"""Lowering CasADi's C to real single precision.

``casadi_real=float`` alone is not enough: CasADi still emits ``sqrt``, ``tanh``, ``exp`` (double
libm calls, with float->double promotion around them) and literals like ``2.`` or
``5.0000000000000000e-01`` (double constants that promote whole expressions). This module maps every
libm call to its ``f`` variant and suffixes every floating literal with ``f``. The tests compile the
result with ``-Wdouble-promotion -Werror`` and check the object's symbols for double helpers.
"""

from __future__ import annotations

import re

__all__ = ["HELPERS", "LIBM_FUNCTIONS", "lower_to_float32"]

LIBM_FUNCTIONS: tuple[str, ...] = (
    "sqrt",
    "tanh",
    "exp",
    "expm1",
    "log",
    "log1p",
    "fabs",
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "asinh",
    "acosh",
    "atanh",
    "pow",
    "fmin",
    "fmax",
    "floor",
    "ceil",
    "fmod",
    "erf",
    "copysign",
    "hypot",
)
"""The C99 ``<math.h>`` functions CasADi can emit; each has an ``f``-suffixed float variant."""

_CALL = re.compile(r"\b(" + "|".join(LIBM_FUNCTIONS) + r")\(")
# a decimal floating literal not already suffixed and not part of an identifier: 2.  0.5  1.e-3
# 5.0000000000000000e-01  1e10 (exponent without a dot is floating too)
_LITERAL = re.compile(r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")

HELPERS: dict[str, dict[str, str]] = {
    real: {
        "sq": f"static {real} casadi_sq({real} x) {{ return x * x; }}\n",
        "sign": f"static {real} casadi_sign({real} x) {{ return x < 0 ? -1 : x > 0 ? 1 : x; }}\n",
        "fabs": f"static {real} casadi_fabs({real} x) {{ return fabs(x); }}\n",
        "fmin": f"static {real} casadi_fmin({real} x, {real} y) {{ return fmin(x, y); }}\n",
        "fmax": f"static {real} casadi_fmax({real} x, {real} y) {{ return fmax(x, y); }}\n",
    }
    for real in ("casadi_real",)
}
"""Static versions of the CasADi helper functions (``casadi_real`` is substituted afterwards)."""
HELPERS["double"] = HELPERS["casadi_real"]
HELPERS["float"] = HELPERS["casadi_real"]


def lower_to_float32(src: str) -> str:
    """Map libm calls to their float variants and make every floating literal a float literal."""
    src = _CALL.sub(lambda m: m.group(1) + "f(", src)
    return _LITERAL.sub(lambda m: m.group(1) + "f", src)

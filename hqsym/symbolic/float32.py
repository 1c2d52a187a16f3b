"""CasADi SX functions evaluated in IEEE single precision, operation by operation.

The float32 C variant evaluates each generated function in ``float`` arithmetic: every constant
is a ``float`` literal, every operation rounds to ``float``. :func:`evaluate_float32` replays a
function's algorithm (its instructions, in CasADi's order) the same way with numpy ``float32``
scalars, so Python can decide what the float32 C decides, e.g. whether a parameter set passes
``<prefix>_params_valid_f32`` (``Design.check_params(..., precision="float32")``). Elementary
functions (``tanh``, ``sqrt``, ...) use numpy's float32 versions, which may differ from the C
library's by an ulp; the comparisons and the rounding of the inputs, which decide the rules at
their boundaries, are exact.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["Float32Error", "evaluate_float32", "to_float32"]

F32 = np.float32
_TINY = float(np.finfo(np.float32).tiny)


class Float32Error(ValueError):
    """A value that float32 cannot hold (overflow, or a non-zero value that rounds to zero or to
    a subnormal), or an operation the evaluator does not know."""


def to_float32(name: str, value: float) -> np.float32:
    """``value`` rounded to float32; :class:`Float32Error` naming ``name`` when it overflows or
    when a non-zero value becomes zero or subnormal."""
    with np.errstate(over="ignore", under="ignore"):
        out: np.float32 = np.float32(value)
    if np.isfinite(value) and not np.isfinite(out):
        raise Float32Error(f"{name} = {value!r} overflows float32 (largest 3.4028235e+38)")
    if value != 0 and abs(float(out)) < _TINY:
        raise Float32Error(f"{name} = {value!r} is below float32's smallest normal number "
                           f"(1.1754944e-38): it would be {float(out)!r}")  # fmt: skip
    return out


_ONE: np.float32 = np.float32(1.0)
_ZERO: np.float32 = np.float32(0.0)


def _b(x: bool | np.bool_) -> np.float32:
    return _ONE if x else _ZERO


def _libm() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("m")
    try:
        return ctypes.CDLL(name) if name else None
    except OSError:
        return None


_LIBM = _libm()


def _c_float(name: str, fallback: Callable[..., Any], arity: int = 1) -> Callable[..., Any]:
    """The C library's float function ``name`` (e.g. ``tanhf``), else ``fallback``."""
    fn = getattr(_LIBM, name, None) if _LIBM is not None else None
    if fn is None:
        return fallback
    fn.restype = ctypes.c_float
    fn.argtypes = [ctypes.c_float] * arity
    return lambda *a: np.float32(fn(*(float(x) for x in a)))


_UNARY: dict[int, Callable[[np.float32], np.float32]] = {
    ca.OP_NEG: lambda a: -a,
    ca.OP_EXP: _c_float("expf", np.exp),
    ca.OP_LOG: _c_float("logf", np.log),
    ca.OP_SQ: lambda a: a * a,
    ca.OP_TWICE: lambda a: a + a,
    ca.OP_SQRT: np.sqrt,
    ca.OP_SIN: _c_float("sinf", np.sin),
    ca.OP_COS: _c_float("cosf", np.cos),
    ca.OP_TAN: _c_float("tanf", np.tan),
    ca.OP_ASIN: _c_float("asinf", np.arcsin),
    ca.OP_ACOS: _c_float("acosf", np.arccos),
    ca.OP_ATAN: _c_float("atanf", np.arctan),
    ca.OP_TANH: _c_float("tanhf", np.tanh),
    ca.OP_SINH: _c_float("sinhf", np.sinh),
    ca.OP_COSH: _c_float("coshf", np.cosh),
    ca.OP_ATANH: _c_float("atanhf", np.arctanh),
    ca.OP_ASINH: _c_float("asinhf", np.arcsinh),
    ca.OP_ACOSH: _c_float("acoshf", np.arccosh),
    ca.OP_FABS: np.abs,
    ca.OP_SIGN: lambda a: F32(np.sign(a)),
    ca.OP_INV: lambda a: F32(1.0) / a,
    ca.OP_FLOOR: np.floor,
    ca.OP_CEIL: np.ceil,
    ca.OP_NOT: lambda a: _b(not a),
    ca.OP_ASSIGN: lambda a: a,
    ca.OP_EXPM1: _c_float("expm1f", np.expm1),
    ca.OP_LOG1P: _c_float("log1pf", np.log1p),
}
_BINARY: dict[int, Callable[[np.float32, np.float32], np.float32]] = {
    ca.OP_ADD: lambda a, b: a + b,
    ca.OP_SUB: lambda a, b: a - b,
    ca.OP_MUL: lambda a, b: a * b,
    ca.OP_DIV: lambda a, b: a / b,
    ca.OP_POW: _c_float("powf", np.power, 2),
    ca.OP_CONSTPOW: _c_float("powf", np.power, 2),
    ca.OP_FMIN: np.fmin,
    ca.OP_FMAX: np.fmax,
    ca.OP_ATAN2: _c_float("atan2f", np.arctan2, 2),
    ca.OP_LT: lambda a, b: _b(a < b),
    ca.OP_LE: lambda a, b: _b(a <= b),
    ca.OP_EQ: lambda a, b: _b(a == b),
    ca.OP_NE: lambda a, b: _b(a != b),
    ca.OP_AND: lambda a, b: _b(bool(a) and bool(b)),
    ca.OP_OR: lambda a, b: _b(bool(a) or bool(b)),
    ca.OP_IF_ELSE_ZERO: lambda c, x: x if c else F32(0.0),
    ca.OP_COPYSIGN: np.copysign,
    ca.OP_FMOD: np.fmod,
}


def evaluate_float32(F: ca.Function, inputs: Sequence[Sequence[Any]]) -> list[np.ndarray]:
    """The outputs of the SX function ``F`` for ``inputs`` (dense, one sequence per input),
    every constant and every operation rounded to float32 as the float32 C evaluates them.
    Raises :class:`Float32Error` for an operation it does not know (never a guess)."""
    if not F.is_a("SXFunction"):
        raise Float32Error(f"{F.name()}: not an SX function")
    args = [np.asarray(x, dtype=np.float32).ravel() for x in inputs]
    w: dict[int, Any] = {}
    outs = [np.zeros(F.nnz_out(i), dtype=np.float32) for i in range(F.n_out())]
    with np.errstate(all="ignore"):
        for k in range(F.n_instructions()):
            op = F.instruction_id(k)
            i_in = F.instruction_input(k)
            i_out = F.instruction_output(k)
            if op == ca.OP_CONST:
                w[i_out[0]] = F32(F.instruction_constant(k))
            elif op == ca.OP_INPUT:
                w[i_out[0]] = args[i_in[0]][i_in[1]]
            elif op == ca.OP_OUTPUT:
                outs[i_out[0]][i_out[1]] = w[i_in[0]]
            elif op in _UNARY:
                w[i_out[0]] = F32(_UNARY[op](w[i_in[0]]))
            elif op in _BINARY:
                w[i_out[0]] = F32(_BINARY[op](w[i_in[0]], w[i_in[1]]))
            else:
                raise Float32Error(f"{F.name()}: operation {op} has no float32 evaluation")
    return outs

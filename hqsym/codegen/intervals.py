"""Forward interval bounds over the IR (:mod:`hqsym.symbolic.ir`), sound in double and float32.

:func:`analyse` gives every value of an IR an :class:`Interval` (a closed range that may touch the
infinities, and whether the value may be NaN) and a lower bound on its magnitude, from boxes on the
inputs (:func:`design_boxes`: the runtime's accepted inputs and the design's parameter rules).

Soundness. Every endpoint is rounded outward: an operation's real result is widened by more than
one float32 rounding (``2^-22`` relative plus ``2^-149`` absolute, then one double ``nextafter``),
libm's functions by ``2^-20`` relative (a few ulps of either precision: glibc's ``tanh``, hqsym's
inline ``hq_tanh``, ``sqrt``), and a constant covers both its double value and its float32
rounding (what :func:`hqsym.codegen.passes.lower_float32` makes of it). So the bounds hold for the
IR evaluated in double and for its float32 lowering, operation by operation.

What intervals cannot see, a structural refinement adds:

* ``mul(x, x)`` is ``sq(x)`` (>= 0), and a sum of squares is >= 0 (interval addition keeps that);
* the **magnitude** ``|v| >= m`` is carried beside the interval, so that a value known to be away
  from 0 with either sign (``copysign(fmax(|d|, t), d)``, what
  :func:`hqsym.codegen.passes.guards.apply_guards` makes of a signed denominator) still bounds its
  quotients: ``|n / d| <= max|n| / m``; ``twice``, ``neg``, ``fabs``, ``sq``, ``sqrt``, ``mul``
  and ``div`` carry it on;
* ``x / sqrt(s)`` with ``s`` a sum of squares one of which is ``x^2`` lies in ``[-1, 1]``;
* :func:`square_terms`: a sum of squares, or its ``sqrt``, is 0 exactly where every square's
  argument is 0 (its zero set, reported with each guard);
* ``if_else_zero(le(0, x), x)`` is ``>= 0`` (the test before a guarded ``sqrt``).

``assume`` narrows chosen values (a guard's "else the law rejects"): value ``k`` is intersected
with ``assume[k]`` and, for a magnitude, raised to ``magnitude[k]`` before its users read it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hqsym.symbolic.ir import IR, Const, Input, IRError, Op

__all__ = [
    "Analysis",
    "FLT_MAX",
    "Interval",
    "TOP",
    "UNIT",
    "analyse",
    "design_boxes",
    "square_terms",
]

INF = math.inf
_REL = 2.0**-22
"""Relative widening of every rounded endpoint: more than one float32 rounding (2^-24)."""
_ABS = 2.0**-149
"""Absolute widening: the smallest float32 subnormal (an underflow's rounding)."""
_LIBM = 2.0**-20
"""Relative widening of a libm result (a few ulps in float32, far more in double)."""
UNIT = 1.0 + 2.0**-20
"""Bound on a component of a normalised quaternion (1 plus the rounding of the normalisation)."""


@dataclass(frozen=True)
class Interval:
    """``[lo, hi]`` (``-inf``/``inf`` allowed) and ``nan``: whether the value may be NaN."""

    lo: float
    hi: float
    nan: bool = False

    def __post_init__(self) -> None:
        if math.isnan(self.lo) or math.isnan(self.hi) or self.lo > self.hi:
            raise ValueError(f"not an interval: [{self.lo!r}, {self.hi!r}]")

    @property
    def finite(self) -> bool:
        """Both endpoints finite and no NaN."""
        return math.isfinite(self.lo) and math.isfinite(self.hi) and not self.nan

    @property
    def mag(self) -> float:
        """``max |x|`` over the interval."""
        return max(abs(self.lo), abs(self.hi))

    @property
    def mig(self) -> float:
        """``min |x|`` over the interval (0 when it contains 0)."""
        return 0.0 if self.lo <= 0.0 <= self.hi else min(abs(self.lo), abs(self.hi))

    def contains(self, x: float) -> bool:
        """Whether ``x`` lies in the interval (NaN: whether the value may be NaN)."""
        return self.nan if math.isnan(x) else self.lo <= x <= self.hi

    def hull(self, other: Interval) -> Interval:
        """The smallest interval holding both."""
        return Interval(min(self.lo, other.lo), max(self.hi, other.hi), self.nan or other.nan)

    def meet(self, other: Interval) -> Interval:
        """The intersection (``other`` is an assumption: an empty meet keeps ``other``)."""
        lo, hi = max(self.lo, other.lo), min(self.hi, other.hi)
        if lo > hi:
            return other
        return Interval(lo, hi, self.nan and other.nan)

    def __str__(self) -> str:
        return f"[{self.lo:.6g}, {self.hi:.6g}]" + (" or NaN" if self.nan else "")


TOP = Interval(-INF, INF, True)
"""Anything, NaN included."""


def _down(x: float) -> float:
    """A bound below ``x``, an endpoint computed in double, covering float32's rounding."""
    if math.isnan(x):
        return -INF
    if math.isinf(x):
        return x
    out = math.nextafter(x - abs(x) * _REL - _ABS, -INF)
    # rounding keeps the sign (round to nearest of a real >= 0 is >= 0, underflow included)
    return max(out, 0.0) if x >= 0.0 else out


def _up(x: float) -> float:
    """A bound above ``x`` (see :func:`_down`)."""
    return -_down(-x)


def _iv(lo: float, hi: float, nan: bool = False) -> Interval:
    """``[lo, hi]`` rounded outward (a NaN endpoint: anything)."""
    if math.isnan(lo) or math.isnan(hi):
        return TOP
    return Interval(_down(lo), _up(hi), nan)


def _exact(lo: float, hi: float, nan: bool = False) -> Interval:
    """``[lo, hi]`` as computed exactly (no rounding to cover)."""
    if math.isnan(lo) or math.isnan(hi):
        return TOP
    return Interval(lo, hi, nan)


def _call(fn: Callable[[float], float], x: float) -> float:
    """``fn(x)`` with Python's overflow and domain errors as the infinities / NaN of C."""
    try:
        return fn(x)
    except OverflowError:
        return math.copysign(INF, x) if fn not in (math.cosh, math.exp) else INF
    except ValueError:
        return math.nan


def _libm(lo: float, hi: float, nan: bool, clamp: tuple[float, float] | None = None) -> Interval:
    """A monotone libm result ``[lo, hi]`` widened by :data:`_LIBM`, clamped to its range."""
    if math.isnan(lo) or math.isnan(hi):
        return TOP
    a = lo - abs(lo) * _LIBM if math.isfinite(lo) else lo
    b = hi + abs(hi) * _LIBM if math.isfinite(hi) else hi
    out = _iv(a, b, nan)
    if clamp is not None:
        out = Interval(max(out.lo, clamp[0]), min(out.hi, clamp[1]), nan)
    return out


def _monotone(fn: Callable[[float], float], a: Interval,
              clamp: tuple[float, float] | None = None) -> Interval:  # fmt: skip
    """An increasing libm function over ``a`` (NaN in, NaN out)."""
    return _libm(_call(fn, a.lo), _call(fn, a.hi), a.nan, clamp)


def _mul_end(x: float, y: float) -> float:
    """An endpoint product; ``0 * inf`` is 0 (an endpoint 0 times an unbounded side: the bound
    of a product of reals, whose infinity is handled by the caller's NaN flag)."""
    if x == 0.0 or y == 0.0:
        return 0.0
    return x * y


def _mul(a: Interval, b: Interval) -> Interval:
    ps = [_mul_end(x, y) for x in (a.lo, a.hi) for y in (b.lo, b.hi)]
    nan = a.nan or b.nan
    # inf * 0: a factor that may be infinite (float overflow) times one that may be 0
    if (math.isinf(a.mag) and b.contains(0.0)) or (math.isinf(b.mag) and a.contains(0.0)):
        nan = True
    return _iv(min(ps), max(ps), nan)


def _sq(a: Interval) -> Interval:
    lo = a.mig * a.mig
    return _iv(lo, a.mag * a.mag, a.nan).meet(Interval(0.0, INF, True))


def _div(a: Interval, b: Interval, b_mig: float) -> Interval:
    """``a / b`` where ``|b| >= b_mig`` (a magnitude bound beyond ``b``'s interval)."""
    nan = a.nan or b.nan or (math.isinf(a.mag) and math.isinf(b.mag))
    if b.lo > 0.0 or b.hi < 0.0:
        qs = [a.lo / b.lo, a.lo / b.hi, a.hi / b.lo, a.hi / b.hi]
        qs = [0.0 if math.isnan(q) else q for q in qs]  # inf/inf: covered by the NaN flag
        return _iv(min(qs), max(qs), nan)
    if b_mig > 0.0:
        bound = a.mag / b_mig
        return _iv(-bound, bound, nan)
    return TOP


def _compare(a: Interval, b: Interval, op: str) -> Interval:
    """A comparison's 0/1 where the intervals decide it, else ``[0, 1]``."""
    never_nan = not (a.nan or b.nan)
    if op == "lt":
        yes, no = a.hi < b.lo, a.lo >= b.hi
    elif op == "le":
        yes, no = a.hi <= b.lo, a.lo > b.hi
    elif op == "eq":
        yes = a.lo == a.hi == b.lo == b.hi
        no = a.hi < b.lo or b.hi < a.lo
    else:  # ne
        yes = a.hi < b.lo or b.hi < a.lo
        no = a.lo == a.hi == b.lo == b.hi
    if op == "ne":  # NaN != x is true
        if yes:
            return Interval(1.0, 1.0)
        if no and never_nan:
            return Interval(0.0, 0.0)
        return Interval(0.0, 1.0)
    if yes and never_nan:
        return Interval(1.0, 1.0)
    if no:
        return Interval(0.0, 0.0)
    return Interval(0.0, 1.0)


def _truth(a: Interval) -> tuple[bool, bool]:
    """(may be true, may be false) of ``a`` as a C condition (NaN is true)."""
    return (a.nan or a.lo != 0.0 or a.hi != 0.0), a.contains(0.0)


def _pow(a: Interval, b: Interval) -> Interval:
    if b.lo == b.hi and b.lo == int(b.lo) and abs(b.lo) <= 64 and not b.nan:
        n = int(b.lo)
        if n == 0:
            return Interval(1.0, 1.0)
        if n > 0:
            if n % 2 == 0:
                return _iv(_call(lambda x: x**n, a.mig), _call(lambda x: x**n, a.mag), a.nan)
            return _iv(_call(lambda x: x**n, a.lo), _call(lambda x: x**n, a.hi), a.nan)
        if a.lo > 0.0 or a.hi < 0.0:
            inv = _div(Interval(1.0, 1.0), a, 0.0)
            return _pow(inv, Interval(-n, -n))
        return TOP
    if a.lo > 0.0 and b.finite:
        cs = [_power(x, y) for x in (a.lo, a.hi) for y in (b.lo, b.hi)]
        if any(math.isnan(c) for c in cs):
            return TOP
        return _libm(min(cs), max(cs), a.nan or b.nan)
    return TOP


def _atanh(x: float) -> float:
    """``atanh`` on ``[-1, 1]``, the infinities at the ends."""
    return -INF if x == -1.0 else (INF if x == 1.0 else math.atanh(x))


def _power(x: float, y: float) -> float:
    """``x ** y`` for ``x > 0`` (overflow: the infinity)."""
    try:
        return math.pow(x, y)
    except OverflowError:
        return INF


def _unary(op: str, a: Interval) -> Interval:
    """The bound of a one-operand operation (no structure)."""
    lo, hi, nan = a.lo, a.hi, a.nan
    inf_in = math.isinf(a.mag)
    if op == "neg":
        return _exact(-hi, -lo, nan)
    if op == "twice":
        return _iv(2.0 * lo, 2.0 * hi, nan)
    if op == "sq":
        return _sq(a)
    if op == "inv":
        return _div(Interval(1.0, 1.0), a, 0.0)
    if op == "fabs":
        return _exact(a.mig, a.mag, nan)
    if op == "sign":
        s_lo = -1.0 if lo < 0 else (0.0 if lo == 0 else 1.0)
        s_hi = 1.0 if hi > 0 else (0.0 if hi == 0 else -1.0)
        return _exact(s_lo, s_hi, nan)
    if op in ("floor", "ceil"):
        rnd = math.floor if op == "floor" else math.ceil
        return _exact(float(rnd(lo)) if math.isfinite(lo) else lo,
                      float(rnd(hi)) if math.isfinite(hi) else hi, nan)  # fmt: skip
    if op == "sqrt":
        if hi < 0.0:
            return Interval(0.0, 0.0, True)  # NaN only (the 0 keeps the interval non-empty)
        return _libm(math.sqrt(max(lo, 0.0)), math.sqrt(hi), nan or lo < 0.0, (0.0, INF))
    if op in ("exp", "expm1"):
        fn: Callable[[float], float] = math.exp if op == "exp" else math.expm1
        return _monotone(fn, a, (0.0 if op == "exp" else -1.0, INF))
    if op in ("log", "log1p"):
        edge = 0.0 if op == "log" else -1.0
        lfn: Callable[[float], float] = math.log if op == "log" else math.log1p
        bad = lo < edge
        if hi <= edge:
            return Interval(-INF, -INF, bad or nan) if hi == edge else Interval(0.0, 0.0, True)
        low = -INF if lo <= edge else _call(lfn, lo)
        return _libm(low, _call(lfn, hi), nan or bad)
    if op in ("sin", "cos"):
        return Interval(-1.0, 1.0, nan or inf_in)
    if op == "tan":
        return Interval(-INF, INF, nan or inf_in)
    if op in ("asin", "acos"):
        bad = lo < -1.0 or hi > 1.0
        c_lo, c_hi = max(lo, -1.0), min(hi, 1.0)
        if c_lo > c_hi:
            return Interval(0.0, 0.0, True)
        if op == "asin":
            return _libm(math.asin(c_lo), math.asin(c_hi), nan or bad, (-math.pi, math.pi))
        return _libm(math.acos(c_hi), math.acos(c_lo), nan or bad, (0.0, 4.0))
    if op == "atan":
        return _monotone(math.atan, a, (-2.0, 2.0))
    if op in ("sinh", "asinh"):
        return _monotone(math.sinh if op == "sinh" else math.asinh, a)
    if op in ("tanh", "hq_tanh", "erf"):
        return _monotone(math.tanh if op != "erf" else math.erf, a, (-1.0, 1.0))
    if op == "cosh":
        return _libm(_call(math.cosh, a.mig), _call(math.cosh, a.mag), nan, (1.0, INF))
    if op == "acosh":
        bad = lo < 1.0
        if hi < 1.0:
            return Interval(0.0, 0.0, True)
        return _libm(math.acosh(max(lo, 1.0)), _call(math.acosh, hi), nan or bad, (0.0, INF))
    if op == "atanh":
        bad = lo < -1.0 or hi > 1.0
        c_lo, c_hi = max(lo, -1.0), min(hi, 1.0)
        if c_lo > c_hi:
            return Interval(0.0, 0.0, True)
        return _libm(_atanh(c_lo), _atanh(c_hi), nan or bad)
    if op == "not":
        may_true, may_false = _truth(a)
        return _exact(0.0 if may_true else 1.0, 1.0 if may_false else 0.0)
    raise IRError(f"interval analysis: no rule for operation {op!r}")


def _binary(op: str, a: Interval, b: Interval, b_mig: float) -> Interval:
    """The bound of a two-operand operation (no structure)."""
    nan = a.nan or b.nan
    if op == "add":
        s_lo, s_hi = a.lo + b.lo, a.hi + b.hi
        inf_nan = (a.hi == INF and b.lo == -INF) or (a.lo == -INF and b.hi == INF)
        return _iv(s_lo if not math.isnan(s_lo) else -INF, s_hi if not math.isnan(s_hi) else INF,
                   nan or inf_nan)  # fmt: skip
    if op == "sub":
        return _binary("add", a, _unary("neg", b), 0.0)
    if op == "mul":
        return _mul(a, b)
    if op == "div":
        return _div(a, b, b_mig)
    if op in ("lt", "le", "eq", "ne"):
        return _compare(a, b, op)
    if op in ("and", "or"):
        ta, fa = _truth(a)
        tb, fb = _truth(b)
        may_true = (ta and tb) if op == "and" else (ta or tb)
        may_false = (fa or fb) if op == "and" else (fa and fb)
        return _exact(0.0 if may_false else 1.0, 1.0 if may_true else 0.0)
    if op == "if_else_zero":
        may_true, may_false = _truth(a)
        if not may_true:
            return Interval(0.0, 0.0)
        if not may_false:
            return b
        return b.hull(Interval(0.0, 0.0))
    if op in ("fmin", "fmax"):
        pick = min if op == "fmin" else max
        out = _exact(pick(a.lo, b.lo), pick(a.hi, b.hi), a.nan and b.nan)
        if a.nan:  # fmax(NaN, y) = y
            out = out.hull(Interval(b.lo, b.hi, b.nan))
        if b.nan:
            out = out.hull(Interval(a.lo, a.hi, a.nan))
        return out
    if op == "copysign":
        m = a.mag
        if b.lo > 0.0 and not b.nan:
            return _exact(a.mig, m, a.nan)
        if b.hi < 0.0 and not b.nan:
            return _exact(-m, -a.mig, a.nan)
        return _exact(-m, m, a.nan)
    if op in ("fmod", "remainder"):
        m = min(a.mag, b.mag)
        return _exact(-m, m, nan or b.contains(0.0) or math.isinf(a.mag))
    if op in ("pow", "constpow"):
        return _pow(a, b)
    if op == "hypot":
        return _libm(math.hypot(a.mig, b.mig), math.hypot(a.mag, b.mag), nan, (0.0, INF))
    if op == "atan2":
        return Interval(-3.2, 3.2, nan)
    if op in ("guard_gt", "guard_ge"):  # past the test: x > c (x >= c), never NaN
        lo = max(a.lo, b.lo)
        return Interval(lo, max(a.hi, lo))
    if op == "clamp":  # max(min(x, c), -c) (the printer's two ifs), NaN stays NaN
        y_lo, y_hi = min(a.lo, b.lo), min(a.hi, b.hi)
        return _exact(max(y_lo, -b.hi), max(y_hi, -b.lo), a.nan)
    raise IRError(f"interval analysis: no rule for operation {op!r}")


def _magnitude(op: str, args: tuple[int, ...], iv: Interval, mags: list[float],
               ivs: list[Interval]) -> float:  # fmt: skip
    """A lower bound on ``|value|`` beyond its interval's (carried through zero-free chains)."""
    m = iv.mig
    if op in ("neg", "fabs"):
        m = max(m, mags[args[0]])
    elif op == "twice":
        m = max(m, _down(2.0 * mags[args[0]]))
    elif op == "sq":
        m = max(m, _down(mags[args[0]] ** 2))
    elif op == "sqrt":
        m = max(m, _down(math.sqrt(mags[args[0]])))
    elif op == "mul":
        m = max(m, _down(mags[args[0]] * mags[args[1]]))
    elif op == "div":
        d = ivs[args[1]].mag
        if d > 0.0 and math.isfinite(d):
            m = max(m, _down(mags[args[0]] / d))
    elif op == "copysign":
        m = max(m, mags[args[0]])
    elif op == "fmax":
        a, b = ivs[args[0]], ivs[args[1]]
        for y in (a, b):  # fmax(x, y) >= y.lo > 0 (and fmax(NaN, y) = y)
            if y.lo > 0.0 and not y.nan:
                m = max(m, y.lo)
    return max(m, 0.0)


def _sum_terms(ir: IR, k: int, limit: int = 64) -> list[int] | None:
    """The values of a tree of ``add`` rooted at ``k`` (``None`` when larger than ``limit``)."""
    out: list[int] = []
    stack = [k]
    while stack:
        j = stack.pop()
        v = ir.values[j]
        if isinstance(v, Op) and v.op == "add":
            stack += [v.args[1], v.args[0]]
        else:
            out.append(j)
        if len(out) + len(stack) > limit:
            return None
    return out


def _square_of(ir: IR, k: int) -> int | None:
    """``x`` when value ``k`` is ``sq(x)`` or ``mul(x, x)``."""
    v = ir.values[k]
    if isinstance(v, Op) and (v.op == "sq" or (v.op == "mul" and v.args[0] == v.args[1])):
        return v.args[0]
    return None


def square_terms(ir: IR, k: int) -> tuple[int, ...] | None:
    """The arguments ``x_i`` when value ``k`` is a sum of squares ``sum x_i^2`` (a tree of
    ``add`` over ``sq``) or the ``sqrt`` of one: it is 0 exactly where every ``x_i`` is 0 (its
    zero set, which no interval shows); else ``None``."""
    v = ir.values[k]
    if isinstance(v, Op) and v.op == "sqrt":
        k = v.args[0]
    terms = _sum_terms(ir, k)
    if terms is None:
        return None
    xs = [_square_of(ir, t) for t in terms]
    if any(x is None for x in xs):
        return None
    return tuple(x for x in xs if x is not None)


def _strip_neg(ir: IR, k: int) -> int:
    v = ir.values[k]
    return v.args[0] if isinstance(v, Op) and v.op == "neg" else k


@dataclass
class Analysis:
    """The bounds of one IR: ``intervals[k]`` and ``magnitude[k]`` (``|value k| >=`` it) for
    every value, and the assumptions they were computed under."""

    ir: IR
    intervals: list[Interval]
    magnitude: list[float]
    assume: dict[int, Interval] = field(default_factory=dict)

    def safe_divisor(self, k: int, near_zero: float) -> bool:
        """Whether value ``k`` stays farther than ``near_zero`` from 0 and is never NaN."""
        iv = self.intervals[k]
        return not iv.nan and max(self.magnitude[k], iv.mig) > near_zero

    def output_intervals(self) -> dict[tuple[int, int], Interval]:
        """``(output, nz) -> interval`` of every output nonzero."""
        return {(o.index, o.nz): self.intervals[o.value] for o in self.ir.outputs}


FLT_MAX = 3.4028234663852886e38
"""The largest float32."""


def _overflow32(iv: Interval) -> Interval:
    """``iv`` in float32: an endpoint beyond :data:`FLT_MAX` is the infinity (overflow)."""
    lo = -INF if iv.lo < -FLT_MAX else iv.lo
    hi = INF if iv.hi > FLT_MAX else iv.hi
    return iv if (lo, hi) == (iv.lo, iv.hi) else Interval(lo, hi, iv.nan)


def analyse(ir: IR, boxes: Sequence[Sequence[Interval]],
            assume: Mapping[int, Interval] | None = None,
            magnitude: Mapping[int, float] | None = None,
            real: str = "double") -> Analysis:  # fmt: skip
    """The interval and magnitude bound of every value of ``ir`` (module doc) with input ``i``'s
    nonzero ``k`` in ``boxes[i][k]``; value ``j`` in ``assume[j]`` and ``|value j| >=
    magnitude[j]`` are taken as given (a guard's accepted side).

    The roundings covered are float32's (so the bounds hold in double and float32 alike) but for
    overflow: with ``real="double"`` a bound beyond the largest float32 stays finite (it holds for
    the double evaluation), with ``real="float"`` it becomes the infinity, and an infinity's
    NaNs (``inf - inf``, ``0 * inf``, ``inf / inf``) follow: the bounds of the float32 lowering."""
    if real not in ("double", "float"):
        raise IRError(f"{ir.name}: precision {real!r}: 'double' or 'float'")
    if len(boxes) != len(ir.inputs) or any(
        len(b) != sp.nnz for b, sp in zip(boxes, ir.inputs, strict=True)
    ):
        raise IRError(f"{ir.name}: boxes of sizes {[len(b) for b in boxes]}, inputs of "
                      f"{[sp.nnz for sp in ir.inputs]} nonzeros")  # fmt: skip
    assume = dict(assume or {})
    given_mag = dict(magnitude or {})
    ivs: list[Interval] = []
    mags: list[float] = []
    for k, v in enumerate(ir.values):
        if isinstance(v, Input):
            iv = boxes[v.index][v.nz]
            m = iv.mig
        elif isinstance(v, Const):
            c = v.value
            if math.isnan(c):
                iv, m = Interval(0.0, 0.0, True), 0.0
            else:
                f = float(np.float32(c)) if abs(c) <= 3.4028234663852886e38 else c
                iv = Interval(min(c, f), max(c, f))
                m = iv.mig
        else:
            iv, m = _op(ir, k, v, ivs, mags)
        if real == "float":
            iv = _overflow32(iv)
        if k in assume:
            iv = iv.meet(assume[k])
        if k in given_mag:
            m = max(m, given_mag[k])
        ivs.append(iv)
        mags.append(max(m, iv.mig))
    return Analysis(ir, ivs, mags, assume)


def _op(ir: IR, k: int, v: Op, ivs: list[Interval], mags: list[float]) -> tuple[Interval, float]:
    """One operation's interval and magnitude bound, with the structural refinements."""
    args = v.args
    op = v.op
    if op == "mul" and args[0] == args[1]:
        op, args = "sq", (args[0],)
    if op == "sub" and args[0] == args[1] and ivs[args[0]].finite:
        return Interval(0.0, 0.0), 0.0
    if len(args) == 1:
        iv = _unary(op, ivs[args[0]])
    else:
        iv = _binary(op, ivs[args[0]], ivs[args[1]], mags[args[1]])
    if op == "div":  # x / sqrt(sum of squares with x^2 among them) is in [-1, 1]
        den = ir.values[args[1]]
        if isinstance(den, Op) and den.op == "sqrt":
            terms = square_terms(ir, args[1])
            if terms is not None and _strip_neg(ir, args[0]) in {_strip_neg(ir, t) for t in terms}:
                iv = iv.meet(Interval(-UNIT, UNIT, True))
    if op == "if_else_zero":  # (0 <= x) ? x : 0 is >= 0
        cond = ir.values[args[0]]
        if (
            isinstance(cond, Op)
            and cond.op == "le"
            and cond.args[1] == args[1]
            and isinstance(z := ir.values[cond.args[0]], Const)
            and z.value == 0.0
        ):
            iv = Interval(max(iv.lo, 0.0), max(iv.hi, 0.0), False)
    return iv, _magnitude(op, args, iv, mags, ivs)


# ---- the boxes of the runtime's accepted inputs ----


def _box(lo: float, hi: float) -> Interval:
    """``[lo, hi]`` widened to the float32 roundings of its ends (the float32 runtime compares
    with ``(float)HQSYM_MIN_PARAM`` and the like)."""
    return Interval(min(lo, float(np.float32(lo))), max(hi, float(np.float32(hi))))


def design_boxes(design: Any, input_names: Sequence[str] = ("ref", "meas", "state", "params"),
                 unit: float = UNIT) -> list[list[Interval]]:  # fmt: skip
    """Boxes on the controller's inputs that the runtime accepts, for a
    :class:`hqsym.designs.design.Design`: ``pd``, ``p`` within ``HQSYM_MAX_POSITION``, ``vd``, ``v``
    within ``HQSYM_MAX_VELOCITY``, ``ad``, ``jd``, ``wd`` within theirs, the quaternions (normalised
    by the runtime) with components in ``[-unit, unit]``, ``z`` and ``b1`` within
    ``HQSYM_MAX_STATE`` (the runtime clips the state there), ``h`` in ``[-1, 1]``, and each
    parameter over its rule's interval (``param_bounds``; ``delta < 1``; a design's own
    parameters over ``[lower, upper]``). ``input_names`` picks and orders them (a function of
    ``params`` alone: ``("params",)``)."""
    from hqsym.symbolic import params as P
    from hqsym.symbolic.controller import MEAS_LAYOUT, STATE_LAYOUT
    from hqsym.symbolic.reference import REF_LAYOUT

    per_name = {
        "pd": P.MAX_POSITION, "p": P.MAX_POSITION, "vd": P.MAX_VELOCITY, "v": P.MAX_VELOCITY,
        "ad": P.MAX_ACCELERATION, "jd": P.MAX_JERK, "wd": P.MAX_RATE, "qd": unit, "q": unit,
        "z": P.MAX_STATE, "b1": P.MAX_STATE, "h": 1.0,
    }  # fmt: skip

    def layout(lay: tuple[tuple[str, int, str], ...]) -> list[Interval]:
        return [_box(-per_name[n], per_name[n]) for n, size, _ in lay for _ in range(size)]

    extra = {p.name: (p.lower, p.upper) for p in design.extra_parameters}
    prm: list[Interval] = []
    for name in design.param_names:
        lo, hi = extra[name] if name in extra else P.param_bounds(name)
        if name == "delta":
            hi = min(hi, 1.0)
        prm.append(_box(lo, hi))
    table = {"ref": layout(REF_LAYOUT), "meas": layout(MEAS_LAYOUT),
             "state": layout(STATE_LAYOUT), "params": prm}  # fmt: skip
    return [table[n] for n in input_names]

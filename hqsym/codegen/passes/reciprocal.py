"""Shared reciprocals: the divisions by one value as multiplications by its reciprocal (update's law
only).

A division is the slowest arithmetic operation there is (14 cycles on the Cortex-M4F, against 1
for a multiplication; 13-20 on x86-64, not pipelined on the M4F), and the paper's law divides 33
times by 8 values: the mass ``m`` (7 times), the gain ``K`` (6), ``|mu|`` and ``2|mu|`` (11),
``sqrt(|u_t/|mu||^2)`` (4), the constant 2 (4), ... :func:`share_reciprocals` rewrites, in this
order:

1. **exact**: ``x / c`` for a constant power of two ``c`` (whose reciprocal is a normal number) is
   ``x * (1/c)``: both are the one rounding of the same exact value, bit for bit;
2. **a shared reciprocal** (changes the rounding): for each value ``d`` that two or more divisions
   divide by (counting the divisions by ``twice(d) = 2d``), one ``r = 1/d`` right after ``d``; then
   ``x / d`` is ``x * r``, ``x / (2d)`` is ``x * h`` with ``h = r * 0.5`` (``0.5 r`` is
   ``fl(1/(2d))`` exactly: scaling by a power of two commutes with rounding) and, for a constant
   power of two ``c``, ``c / d`` is ``c * r`` (``twice(r)`` for 2), again exactly ``fl(c/d)``.

The error of 2, argued (``u`` the unit roundoff, ``2^-53`` in double, ``2^-24`` in float32): with
``q = x/d`` exact and ``ulp(q)`` the spacing of the floating-point numbers at ``q``,
``fl(1/d) = (1/d)(1 + e1)`` and ``fl(x fl(1/d)) = q (1 + e1)(1 + e2)``, ``|e1|, |e2| <= u``: so
``|x fl(1/d) - q| <= u |q| < ulp(q)`` and the product, rounded, is within 1.5 ulp of ``q``; the
division, correctly rounded, within 0.5 ulp. The two differ by less than 2 ulp, so by at most one
ulp: **each rewritten quotient is within 1 ulp of the quotient it replaces** (where ``1/d`` and the
quotients are normal numbers: ``|d|`` below ``2^1022`` in double, ``2^126`` in float32, and no
quotient subnormal). Through the law, a quotient's ulp becomes ``|df/dq| ulp(q)`` in an output:
the measured worst difference per output against the law without this pass, over the corpus of
``tests/test_reciprocal.py``, and the bound that test asserts, are in docs/runtime.md ("Shared
reciprocals").

Only the flat law entry the runtime's update calls runs this pass (``hqsym.codegen.body_ir``):
the pointer-table entries (``hqsym eval --backend c``) and the diagnostics keep every division, bit
for bit CasADi's.
"""

from __future__ import annotations

import math
from collections import Counter

from hqsym.symbolic.ir import IR, Const, Op, Value

__all__ = ["share_reciprocals"]


def _power_of_two(v: Value) -> bool:
    """A constant ``c = +-2^k`` whose reciprocal is a normal double and float (``x/c`` and
    ``x*(1/c)`` are then the same rounding of the same value)."""
    if not isinstance(v, Const) or not math.isfinite(v.value) or v.value == 0.0:
        return False
    m, e = math.frexp(abs(v.value))
    return m == 0.5 and -124 <= e - 1 <= 125


def _base(values: list[Value], d: int) -> tuple[int, bool]:
    """``(b, True)`` when value ``d`` is ``twice(b)``, else ``(d, False)``."""
    v = values[d]
    if isinstance(v, Op) and v.op == "twice" and not isinstance(values[v.args[0]], Const):
        return v.args[0], True
    return d, False


def share_reciprocals(ir: IR) -> IR:
    """``ir`` with the rewrites of the module doc: divisions by constant powers of two as
    multiplications (exact), and one reciprocal for every value two or more divisions divide by
    (each quotient within 1 ulp of the one it replaces)."""
    values = ir.values
    shared: Counter[int] = Counter()
    for v in values:
        if isinstance(v, Op) and v.op == "div" and not _power_of_two(values[v.args[1]]):
            base, _ = _base(values, v.args[1])
            if not isinstance(values[base], Const):
                shared[base] += 1
    bases = {b for b, n in shared.items() if n >= 2}
    out_values: list[Value] = []
    new_id: dict[int, int] = {}
    consts: dict[bytes, int] = {}
    recip: dict[int, int] = {}  # old base -> its reciprocal (new id)
    half: dict[int, int] = {}  # old base -> 0.5 * its reciprocal (new id)
    n_exact = n_shared = 0

    def const(x: float) -> int:
        c = Const(x)
        if c.key() not in consts:
            consts[c.key()] = len(out_values)
            out_values.append(c)
        return consts[c.key()]

    def add(v: Value) -> int:
        out_values.append(v)
        return len(out_values) - 1

    for k, v in enumerate(values):
        if isinstance(v, Const):
            new_id[k] = const(v.value)
            continue
        if isinstance(v, Op) and v.op == "div":
            x, d = v.args
            if _power_of_two(values[d]):
                c = values[d]
                assert isinstance(c, Const)
                new_id[k] = add(Op("mul", (new_id[x], const(1.0 / c.value))))
                n_exact += 1
                continue
            base, doubled = _base(values, d)
            if base in bases:
                r = recip[base]
                if doubled:
                    if base not in half:
                        half[base] = add(Op("mul", (r, const(0.5))))
                    r = half[base]
                xv = values[x]
                if isinstance(xv, Const) and xv.value == 2.0:
                    new_id[k] = add(Op("twice", (r,)))
                else:
                    new_id[k] = add(Op("mul", (new_id[x], r)))
                n_shared += 1
                continue
        new_id[k] = add(Op(v.op, tuple(new_id[a] for a in v.args)) if isinstance(v, Op) else v)
        if k in bases:
            recip[k] = add(Op("div", (const(1.0), new_id[k])))
    out = ir.copy()
    out.values = out_values
    out.outputs = [type(o)(o.index, o.nz, new_id[o.value]) for o in ir.outputs]
    if n_exact or n_shared:
        out.notes.append(
            f"reciprocals: {n_exact} division(s) by a power of two as multiplications (exact), "
            f"{n_shared} by {len(bases)} shared reciprocal(s) (each within 1 ulp)"
        )
    out.validate()
    return out

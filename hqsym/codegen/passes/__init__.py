"""Passes on the IR (:mod:`hqsym.symbolic.ir`): each takes an IR and returns a new one.

* :func:`lower_float32`: the IR computed in float32 (what ``generated/*_f32.c`` computes): every
  constant rounded to the nearest float32, the precision set to ``"float"`` so that
  :func:`hqsym.codegen.emit_c.emit_c` prints ``float``, ``f`` literals and ``f`` libm functions
  (what every generated float32 file computes);
* :func:`inline_tanh`: every ``tanh`` replaced by ``hq_tanh``, hqsym's inline tanh
  (:mod:`hqsym.codegen.tanh`), which the printer emits into the file.

``tests/test_ir.py`` checks both against the committed float32 files bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from hqsym.codegen.tanh import TANH_NAME
from hqsym.symbolic.ir import IR, Const, IRError, Op

__all__ = ["inline_tanh", "lower_float32"]


def lower_float32(ir: IR) -> IR:
    """``ir`` computed in float32: each constant the float32 nearest to it (round to nearest
    even, as C converts a double to a float). Raises :class:`~hqsym.symbolic.ir.IRError` for a
    finite constant beyond float32's range (it would become an infinity)."""
    if ir.real == "float":
        return ir.copy()
    out = ir.copy()
    changed = 0
    for k, v in enumerate(out.values):
        if isinstance(v, Const):
            with np.errstate(over="ignore"):
                f = float(np.float32(v.value))
            if math.isinf(f) and not math.isinf(v.value):
                raise IRError(f"{ir.name}: constant {v.value!r} (value %{k}) overflows float32")
            if f != v.value and not math.isnan(v.value):
                changed += 1
            out.values[k] = Const(f)
    out.real = "float"
    out.notes.append(f"float32: every operation in float, {changed} constant(s) rounded")
    return out


def inline_tanh(ir: IR) -> IR:
    """``ir`` with every ``tanh`` computed by ``hq_tanh`` (within 1 ulp of the correctly rounded
    value, not libm's bit for bit; the generated files use it in every function but the
    parameter rules: ``hqsym.codegen.functions._uses_hq_tanh``)."""
    out = ir.copy()
    n = 0
    for k, v in enumerate(out.values):
        if isinstance(v, Op) and v.op == "tanh":
            out.values[k] = Op(TANH_NAME, v.args)
            n += 1
    if n:
        out.notes.append(f"tanh: {n} call(s) to hqsym's inline {TANH_NAME}")
    return out

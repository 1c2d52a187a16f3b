"""Canonical form of an IR: the same graph under every CasADi 3.6-3.8 for the same expressions.

CasADi versions build different instruction lists for one design: 3.8 writes ``2*x`` and
``x+x`` as ``OP_TWICE``, 3.6 keeps a multiplication by the constant 2 and an addition; the
constants then sit at other places in the list. :func:`canonicalize` rewrites only what is exact,
so that the canonical IR computes every value bit for bit as the IR it came from:

* ``mul(2, x)``, ``mul(x, 2)`` and ``add(x, x)`` become ``twice(x)`` (``2x``, ``x + x`` and
  ``twice`` are one IEEE operation with one rounding of the same exact value; NaN stays NaN);
* equal operations on equal operands are one value (common subexpressions: the same IEEE
  operation on the same operands gives the same result);
* what no output reads is dropped (:func:`hqsym.symbolic.ir.eliminate_dead_code`);
* the values are renumbered in one order: the operations in their order, every load and
  constant right before its first reader (the outputs stored directly from a load or a constant
  last).

What stays different is a different graph, not a different spelling: CasADi 3.8 simplifies the
RK4 step of ``plant_step`` into ``2*(-(A/2)) - B/2`` where 3.6 builds ``B/2 + A``; equal except
where ``A/2`` rounds (a subnormal ``A``), so no exact rewrite unifies them
(``tests/test_ir_versions.py``; ``hqsym generate --check`` says so under the other version).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from hqsym.symbolic.ir import (
    IR,
    Const,
    Op,
    Value,
    dump,
    eliminate_dead_code,
    from_function,
    reordered,
)

__all__ = ["canonical_text", "canonicalize"]


def _is_two(v: Value) -> bool:
    return isinstance(v, Const) and v.value == 2.0


def _rewrite(values: list[Value], op: Op) -> Op:
    """``op`` in canonical spelling (module doc)."""
    if op.op == "mul":
        a, b = op.args
        if _is_two(values[a]):
            return Op("twice", (b,))
        if _is_two(values[b]):
            return Op("twice", (a,))
    if op.op == "add" and op.args[0] == op.args[1]:
        return Op("twice", (op.args[0],))
    return op


def canonicalize(ir: IR) -> IR:
    """``ir`` in canonical form (module doc): the same values, bit for bit."""
    values: list[Value] = []
    new_id: dict[int, int] = {}
    seen: dict[object, int] = {}
    rewritten = shared = 0
    for k, v in enumerate(ir.values):
        if isinstance(v, Op):
            op = Op(v.op, tuple(new_id[a] for a in v.args))
            canon = _rewrite(values, op)
            rewritten += canon != op
            v = canon
        key: object = (
            (v.op, v.args) if isinstance(v, Op) else (("c", v.key()) if isinstance(v, Const) else v)
        )
        if key in seen:
            new_id[k] = seen[key]
            shared += isinstance(v, Op)
            continue
        values.append(v)
        seen[key] = new_id[k] = len(values) - 1
    out = ir.copy()
    out.values = values
    out.outputs = [replace(o, value=new_id[o.value]) for o in ir.outputs]
    out = eliminate_dead_code(out)
    out.notes = list(ir.notes)
    out = _leaves_before_first_reader(out)
    if rewritten or shared:
        out.notes.append(f"canonical: {rewritten} operation(s) respelled as twice, "
                         f"{shared} shared")  # fmt: skip
    return out


def _leaves_before_first_reader(ir: IR) -> IR:
    """The operations in their order, each load and constant right before its first reader."""
    order: list[int] = []
    placed = [False] * len(ir.values)

    def place(k: int) -> None:
        if not placed[k]:
            placed[k] = True
            order.append(k)

    for k, v in enumerate(ir.values):
        if isinstance(v, Op):
            for a in v.args:
                if not isinstance(ir.values[a], Op):
                    place(a)
            place(k)
    for o in ir.outputs:
        place(o.value)
    return reordered(ir, order)


def canonical_text(F: Any) -> str:
    """The canonical IR of the ``casadi.Function`` ``F`` as text (:func:`hqsym.symbolic.ir.dump`
    without the passes' notes, which say what each version's graph needed): equal texts, equal
    computations. Design hashes and the generated folder's manifest are made of it."""
    ir = canonicalize(from_function(F))
    ir.notes = []
    return dump(ir)

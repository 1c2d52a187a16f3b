"""Cancelled factors: ``p * (... (x * (1/p)))`` as ``... x`` in update's law only.

The chain rule leaves products of a value and its reciprocal: the tanh saturations ``Sat_K(z) =
K tanh(z (1/K))`` (the integral's, eq. (6)) and ``Sat_L(s)`` (the position law's) differentiate
to ``K (tanh'(z/K) (zdot (1/K)))`` and ``L (tanh'(s/L) (sdot (1/L)))``. Exactly, ``K`` and
``1/K`` cancel; an interval analysis does not see it and bounds the product by ``K_max / K_min``
times the value (``1e10`` over the parameter rules' ``[1e-6, 1e4]``): the cause ``P`` of the
non-finite alarms of ``hqsym prove``'s float32 ``update_params`` (docs/runtime.md). The pass
removes each such pair from the product it is in, keeping the rest of the product's tree as it
was.

**What it rewrites.** For each ``mul`` (in the IR's order, on the already rewritten operands), its
**product tree**: the operands reached through ``mul``, ``neg`` and ``twice`` (exact scalings), and
through the dividend of a ``div``, whose divisor is a *denominator leaf*; every other operand is a
*numerator leaf* (``inv(p)`` has the one denominator leaf ``p``). A value ``p`` that is both a
numerator leaf and a denominator leaf of the same tree (the ``1/p`` of ``x * (1/p)`` is ``div(1,
p)``: dividend 1, divisor ``p``) cancels once per pair, when ``p`` is one of ``nonzero``: inputs (by
``(input, nonzero)``) that the runtime keeps finite and away from 0 (the caller passes the
parameters whose rule interval excludes 0: :func:`hqsym.codegen.nonzero_inputs`; ``K``, ``L``:
``[1e-6, 1e4]``). The tree is rebuilt without the two leaves: an operation left with one operand is
that operand (``L * y -> y``, ``x * (1/L) -> x``, ``x / L -> x``); the other operations keep their
operands and their order; an operation on a path to a removed leaf that other values also read is
copied, not changed.

**Where the values differ**, exactly (real arithmetic): nowhere for a finite ``p != 0``: the new
tree is the old one with a factor ``p (1/p) = 1`` removed. On the accepted inputs (the
parameters validated, ``p`` within its rule's interval) this holds for every cancelled ``p``.

**The rounding, argued** (``u`` the unit roundoff: ``2^-53`` double, ``2^-24`` float32): the old
root is ``P (1 + d_old)`` and the new root ``P (1 + d_new)`` with ``P`` the exact product of the
tree's (computed) leaves other than the pair, ``|d_old| <= gamma(n_old)``, ``|d_new| <=
gamma(n_new)``, ``n`` the rounded operations on the removed paths (every ``mul`` of the tree
and the ``div``; ``gamma(n) = n u / (1 - n u)``); the operations off those paths are shared. In
the paper's law the trees are ``L (t' (x (1/L)))`` (``n_old = 4``: ``1/L`` and three products;
``n_new = 1``) and ``L (t' (kv (1/L)))``: the new root is within ``(n_old + n_new) u``, 5 u,
relatively of the old one, **5 ulp** (an ulp of ``y`` is more than ``u |y|``), and more accurate
(3 roundings fewer against the exact product). Through the law that difference is amplified like
any rounding of that product: the per-output bound and the measured differences are in
docs/runtime.md ("Cancelled factors") and ``tests/test_cancel.py``.

Only the flat law entry the runtime's update calls runs this pass (``hqsym.codegen.body_ir``, both
precisions): the pointer-table entries (``hqsym eval --backend c``) and the diagnostics keep every
product, bit for bit CasADi's.
"""

from __future__ import annotations

from collections.abc import Collection

from hqsym.symbolic.ir import IR, Const, Input, Op, Value, eliminate_dead_code

__all__ = ["MAX_LEAVES", "cancel_factors"]

MAX_LEAVES = 32
"""A product tree is read up to this many leaves (the paper law's have fewer than 10): a larger
one is left as it is."""

_ONE = -1
"""The rebuilt value of a subtree that cancelled entirely (the factor 1)."""

Path = tuple[int, ...]
"""Operand positions from a tree's root to one of its nodes."""
Leaves = list[tuple[int, Path]]
"""Leaves of a product tree: each value with its path."""


def _leaves(values: list[Value], root: int) -> tuple[Leaves, Leaves]:
    """The numerator and denominator leaves of ``root``'s product tree (module doc), each with
    its path; empty lists when the tree has more than :data:`MAX_LEAVES` leaves."""
    num: Leaves = []
    den: Leaves = []
    stack: list[tuple[int, Path]] = [(root, ())]
    while stack:
        k, path = stack.pop()
        if len(num) + len(den) > MAX_LEAVES:
            return [], []
        v = values[k]
        if isinstance(v, Op) and v.op == "mul":
            stack += [(v.args[1], (*path, 1)), (v.args[0], (*path, 0))]
        elif isinstance(v, Op) and v.op in ("neg", "twice"):
            stack.append((v.args[0], (*path, 0)))
        elif isinstance(v, Op) and v.op == "div":
            stack.append((v.args[0], (*path, 0)))
            den.append((v.args[1], (*path, 1)))
        elif isinstance(v, Op) and v.op == "inv":
            den.append((v.args[0], (*path, 0)))
        else:
            num.append((k, path))
    return num, den


def _pairs(values: list[Value], root: int, nonzero: Collection[tuple[int, int]]) -> set[Path]:
    """The paths of the leaves that cancel in ``root``'s tree: for each value of ``nonzero`` that
    is both a numerator and a denominator leaf, as many pairs as it has of both."""
    num, den = _leaves(values, root)
    removed: set[Path] = set()
    for k in dict.fromkeys(k for k, _ in den):
        v = values[k]
        if not (isinstance(v, Input) and (v.index, v.nz) in nonzero):
            continue
        ups = [p for j, p in num if j == k]
        downs = [p for j, p in den if j == k]
        for a, b in zip(ups, downs, strict=False):
            removed |= {a, b}
    return removed


def cancel_factors(ir: IR, nonzero: Collection[tuple[int, int]]) -> IR:
    """``ir`` with each factor of ``nonzero`` (inputs by ``(input, nonzero)``, kept finite and
    away from 0 by the runtime) cancelled against its reciprocal or a division by it in every
    product tree that has both (module doc). The values it changes are each within a few ulps of
    the old ones (5 in the paper's law), closer to the exact product."""
    if not nonzero:
        return ir.copy()
    out_values: list[Value] = []
    new_id: dict[int, int] = {}
    consts: dict[bytes, int] = {}
    n_roots = n_pairs = 0

    def add(v: Value) -> int:
        if isinstance(v, Const):
            if v.key() not in consts:
                consts[v.key()] = len(out_values)
                out_values.append(v)
            return consts[v.key()]
        out_values.append(v)
        return len(out_values) - 1

    def rebuild(k: int, path: Path, removed: set[Path]) -> int:
        if path in removed:
            return _ONE
        if not any(p[: len(path)] == path for p in removed):
            return k
        v = out_values[k]
        assert isinstance(v, Op)
        args = [rebuild(a, (*path, i), removed) for i, a in enumerate(v.args)]
        if v.op == "mul":
            a, b = args
            return b if a == _ONE else a if b == _ONE else add(Op("mul", (a, b)))
        if v.op in ("neg", "twice"):
            (a,) = args
            if a == _ONE:
                return add(Const(-1.0 if v.op == "neg" else 2.0))
            return add(Op(v.op, (a,)))
        if v.op == "inv":
            (a,) = args
            return _ONE if a == _ONE else add(Op("inv", (a,)))
        assert v.op == "div"
        a, b = args
        if b == _ONE:
            one = isinstance(out_values[a], Const) and out_values[a].value == 1.0  # type: ignore[union-attr]
            return _ONE if a == _ONE or one else a
        return add(Op("div", (add(Const(1.0)) if a == _ONE else a, b)))

    for k, v in enumerate(ir.values):
        if not isinstance(v, Op):
            new_id[k] = add(v)
            continue
        root = add(Op(v.op, tuple(new_id[a] for a in v.args)))
        new_id[k] = root
        if v.op != "mul":
            continue
        removed = _pairs(out_values, root, nonzero)
        if removed:
            r = rebuild(root, (), removed)
            new_id[k] = add(Const(1.0)) if r == _ONE else r
            n_roots += 1
            n_pairs += len(removed) // 2
    out = ir.copy()
    out.values = out_values
    out.outputs = [type(o)(o.index, o.nz, new_id[o.value]) for o in ir.outputs]
    out.validate()
    out = eliminate_dead_code(out)
    out.notes = out.notes[: len(ir.notes)]
    if n_roots:
        out.notes.append(
            f"cancelled factors: {n_pairs} pair(s) p (1/p) in {n_roots} product(s) (each "
            "within a few ulps)"
        )
    return out

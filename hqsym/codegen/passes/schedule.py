"""Statement scheduling on the IR: the same values, in an order with short live ranges.

A C compiler mostly keeps the order of the statements when it allocates registers (GCC schedules
before allocation only on some targets), so a value computed early and used late holds a
register, or a stack slot, all the way. :func:`schedule` orders the operations depth first from
the outputs, in the IR's order of the outputs: each operation's operands first, the operand that
needs more registers (its Sethi-Ullman label; loads and constants need none: the printer writes
them into their readers) before the other, and every value right before its first reader. The
printer (:mod:`hqsym.codegen.emit_c`) then reuses a local as soon as its value dies.

Measured on the paper's law (``docs/benchmarks.md``): on the Cortex-M4F (32 single-precision
registers, three-operand instructions) 1,080 -> 1,003 instructions at ``-O2`` and 852 -> 732 at
the firmware's ``-Os``; on x86-64 about -30 of 1,320 at ``-O2`` and ``-O3`` (two-operand SSE2:
most of what is left are copies a shared value needs before an instruction overwrites it, and
spills of the ~55 values live at once, which no order of these operations removes).

Only the order changes, along the dependencies: every value is computed by the same IEEE
operation on the same operands, so the results are identical bit for bit
(``tests/test_ir.py``). Ties (operands of the same label) are broken by operand position, not by
value numbers, so the order depends on the graph and the outputs' order alone.
"""

from __future__ import annotations

from hqsym.symbolic.ir import IR, Op, reordered

__all__ = ["schedule", "sethi_ullman"]


def sethi_ullman(ir: IR) -> list[int]:
    """Each value's register need: 0 for a load or a constant, else the Sethi-Ullman label of
    its operations' operands (at least 1)."""
    need = [0] * len(ir.values)
    for k, v in enumerate(ir.values):  # operands come first
        if isinstance(v, Op):
            ls = sorted((need[a] for a in dict.fromkeys(v.args) if need[a]), reverse=True)
            need[k] = max([n + i for i, n in enumerate(ls)] + [1])
    return need


def schedule(ir: IR) -> IR:
    """``ir`` with its values in depth-first order from the outputs (module doc)."""
    need = sethi_ullman(ir)
    done = [False] * len(ir.values)
    order: list[int] = []

    def visit(root: int) -> None:
        stack = [(root, False)]
        while stack:
            k, expanded = stack.pop()
            if done[k]:
                continue
            if expanded:
                done[k] = True
                order.append(k)
                continue
            stack.append((k, True))
            v = ir.values[k]
            if isinstance(v, Op):
                # pushed in increasing need: the operand that needs the most is visited first
                for a in sorted(dict.fromkeys(v.args), key=lambda a: need[a]):
                    if not done[a]:
                        stack.append((a, False))

    for o in ir.outputs:
        visit(o.value)
    for k in range(len(ir.values)):  # values no output reads (none after dead-code removal)
        visit(k)
    out = reordered(ir, order)
    out.notes.append("scheduled: depth first from the outputs, Sethi-Ullman order of operands")
    return out

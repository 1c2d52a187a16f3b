"""Statement scheduling of a generated body: the same statements, in another order.

CasADi prints an SX function as one assignment per operation (``a12=(a03*a07);``), reusing a
small set of locals, in the order of its algorithm, with every load and constant a statement of
its own. A C compiler mostly keeps that order when it allocates registers (GCC schedules before
allocation only on some targets), so a value computed early and used late holds a register, or a
stack slot, all the way. :func:`schedule_body` parses the body into single assignment (every
operation a value, every ``out[k]=`` or ``res[i][k]=`` a store of one), orders the values depth
first from the stores, in CasADi's order of the stores, the operand that needs more registers
(its Sethi-Ullman label) before the other and every value right before its first use, writes
loads and constants into the statements that read them, and prints the body again with locals
reused as soon as they die. A bottom-up greedy list scheduler (``order="greedy"``: next the value
that opens the fewest live ranges) is there to compare.

Measured on the paper's law (``docs/benchmarks.md``): on the Cortex-M4F (32 single-precision
registers, three-operand instructions) 1,080 -> 1,003 instructions at ``-O2`` and 852 -> 732 at
the firmware's ``-Os``; on x86-64 about -30 of 1,320 at ``-O2`` and ``-O3`` (two-operand SSE2:
most of what is left are copies a shared value needs before an instruction overwrites it, about
190, and spills of the ~55 values live at once, which no order of these statements removes).

The statements are the same ones, apart from the names of the locals and the loads and
constants written in, each with the same operands: only their order changes, along the
dependencies, so every value is computed by the same IEEE operations on the same inputs and the
results are identical bit for bit (``tests/test_rewrites.py`` checks both: the same hash-consed
operations and stores, and equal outputs bit for bit). The generated entries require their
outputs not to overlap their inputs, which the order of loads and stores relies on.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

__all__ = ["Body", "is_leaf", "parse_body", "pressure", "render", "schedule_body"]

_STATEMENT = re.compile(r"^\s*(a\d+|out\[\d+\]|res\[\d+\]\[\d+\])=(.*);\s*$")
_LOCAL = re.compile(r"\ba(\d+)\b")
_DECL = re.compile(r"^\s*casadi_real a\d+(, a\d+)*;\s*$")
_LEAF = re.compile(r"^(\w+\[\d+\](\[\d+\])?|-?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?)$")
"""A load (``ref[3]``, ``arg[0][3]``) or a constant (``1.``, ``5.0000000000000000e-01``)."""

Order = list[tuple[str, int]]
"""Statements in order: ``("v", value id)`` and ``("s", store index)``."""


@dataclass
class Body:
    """A parsed body: the head (signature), its values and stores, the tail (``return 0;``)."""

    head: str
    exprs: list[str] = field(default_factory=list)
    """value k's right-hand side, its operands written ``{i}`` (the i-th of ``deps[k]``)"""
    deps: list[list[int]] = field(default_factory=list)
    stores: list[tuple[str, int]] = field(default_factory=list)
    """(target, value id) in CasADi's order"""
    order: Order = field(default_factory=list)
    """CasADi's order"""
    tail: str = "  return 0;\n}\n"


def parse_body(src: str) -> Body:
    """Parse a CasADi body (``static int name(...) {`` ... ``return 0;`` ``}``) into single
    assignment. Raises ``ValueError`` on a line it does not recognise."""
    lines = src.splitlines()
    if not lines or not lines[0].rstrip().endswith("{"):
        raise ValueError("a body starts with its signature line")
    body = Body(head=lines[0] + "\n")
    current: dict[str, int] = {}
    end = len(lines)
    while end > 0 and lines[end - 1].strip() in ("", "}"):
        end -= 1
    if end < 2 or lines[end - 1].strip() != "return 0;":
        raise ValueError("a body ends with 'return 0;'")
    for line in lines[1 : end - 1]:
        if not line.strip() or _DECL.match(line):
            continue
        m = _STATEMENT.match(line)
        if m is None:
            raise ValueError(f"unexpected statement in a generated body: {line.strip()!r}")
        target, rhs = m.groups()
        deps: list[int] = []
        for name in _LOCAL.findall(rhs):
            if f"a{name}" not in current:
                raise ValueError(f"a{name} read before it is written: {line.strip()!r}")
            deps.append(current[f"a{name}"])
        pieces = _LOCAL.split(rhs.replace("{", "{{").replace("}", "}}"))  # text, local, text...
        expr = "".join(t if i % 2 == 0 else "{" + str(i // 2) + "}" for i, t in enumerate(pieces))
        if target.startswith("a"):
            body.exprs.append(expr)
            body.deps.append(deps)
            current[target] = len(body.exprs) - 1
            body.order.append(("v", current[target]))
        else:
            if expr != "{0}" or len(deps) != 1:
                raise ValueError(f"a store of anything but a local: {line.strip()!r}")
            body.stores.append((target, deps[0]))
            body.order.append(("s", len(body.stores) - 1))
    return body


def is_leaf(body: Body, v: int) -> bool:
    """Value ``v`` is a load or a constant (written into its users by :func:`render`)."""
    return not body.deps[v] and _LEAF.match(body.exprs[v]) is not None


def _users(body: Body) -> list[list[int]]:
    users: list[list[int]] = [[] for _ in body.exprs]
    for v, deps in enumerate(body.deps):
        for d in set(deps):
            users[d].append(v)
    return users


def _dfs(body: Body) -> list[int]:
    """Top-down: the stores in CasADi's order, each value's operands first, the one needing
    more registers (Sethi-Ullman label) before the other; every value right before its first use."""
    n = len(body.exprs)
    need = [0] * n
    for v in range(n):  # CasADi's order is topological
        ls = sorted((need[d] for d in set(body.deps[v]) if body.deps[d]), reverse=True)
        need[v] = max([ls[i] + i for i in range(len(ls))] + [1])
    done = [False] * n
    seq: list[int] = []

    def visit(v: int) -> None:
        stack = [(v, False)]
        while stack:
            x, expanded = stack.pop()
            if done[x]:
                continue
            if expanded:
                done[x] = True
                seq.append(x)
                continue
            stack.append((x, True))
            for d in sorted(set(body.deps[x]), key=lambda d: need[d]):
                if not done[d]:
                    stack.append((d, False))

    for _, v in body.stores:
        visit(v)
    for v in range(n):  # values no store reads
        visit(v)
    return seq


def _greedy(body: Body) -> list[int]:
    """Bottom-up list scheduling from the stores: next (in reverse) the value that opens the
    fewest new live ranges and closes the most, the most recently readied first."""
    n = len(body.exprs)
    users = _users(body)
    remaining = [len(u) for u in users]
    live = [False] * n
    for _, v in body.stores:
        live[v] = True
    ready = [v for v in range(n) if remaining[v] == 0]
    stamp = [0] * n
    seq: list[int] = []
    while ready:
        best, key = -1, (0, 0, 0)
        for v in ready:
            opened = sum(1 for d in set(body.deps[v]) if not live[d] and body.deps[d])
            k = (opened - (1 if live[v] and body.deps[v] else 0), -stamp[v], -v)
            if best < 0 or k < key:
                best, key = v, k
        ready.remove(best)
        live[best] = False
        seq.append(best)
        for d in set(body.deps[best]):
            live[d] = True
            remaining[d] -= 1
            if remaining[d] == 0:
                ready.append(d)
                stamp[d] = len(seq)
    if len(seq) != n:
        raise ValueError("the body's dependencies have a cycle")
    return seq[::-1]


def _emit_order(body: Body, seq: list[int]) -> Order:
    """Values in ``seq`` order with every store right after its value."""
    stores_of: dict[int, list[int]] = {}
    for i, (_, v) in enumerate(body.stores):
        stores_of.setdefault(v, []).append(i)
    out: Order = []
    for v in seq:
        out.append(("v", v))
        out += [("s", i) for i in stores_of.get(v, [])]
    return out


def _reads(body: Body, kind: str, x: int) -> list[int]:
    return body.deps[x] if kind == "v" else [body.stores[x][1]]


def pressure(body: Body, order: Order, registers: int = 16) -> tuple[int, int]:
    """(most values live at once, the sum over the statements of the values live beyond
    ``registers``) of an order; loads and constants not counted (a compiler reloads them)."""
    last: dict[int, int] = {}
    for pos, (kind, x) in enumerate(order):
        for d in _reads(body, kind, x):
            last[d] = pos
    live = worst = excess = 0
    for pos, (kind, x) in enumerate(order):
        if kind == "v" and x in last and body.deps[x]:
            live += 1
        worst = max(worst, live)
        excess += max(0, live - registers)
        live -= len({d for d in _reads(body, kind, x) if last[d] == pos and body.deps[d]})
    return worst, excess


def render(body: Body, order: Order, inline_leaves: bool = False) -> str:
    """Print ``order`` with locals ``aNN`` declared up front and reused as soon as they die;
    ``inline_leaves`` writes loads and constants into the statements that read them."""
    leaf = [inline_leaves and is_leaf(body, v) for v in range(len(body.exprs))]
    text = {v: body.exprs[v] for v in range(len(body.exprs)) if leaf[v]}
    kept = [(k, x) for k, x in order if not (k == "v" and leaf[x])]
    if any(k == "s" and leaf[body.stores[x][1]] for k, x in kept):
        raise ValueError("a load or a constant stored directly: not a CasADi body")
    last: dict[int, int] = {}
    for pos, (kind, x) in enumerate(kept):
        for d in _reads(body, kind, x):
            last[d] = pos
    free: list[int] = []
    name: dict[int, int] = {}
    n_names = 0
    lines: list[str] = []
    for pos, (kind, x) in enumerate(kept):
        if kind == "s":
            target, v = body.stores[x]
            lines.append(f"  {target}=a{name[v]:02d};")
            if last[v] == pos:
                free.append(name[v])
            continue
        args = [text[d] if leaf[d] else f"a{name[d]:02d}" for d in body.deps[x]]
        free += [name[d] for d in set(body.deps[x]) if not leaf[d] and last[d] == pos]
        free.sort(reverse=True)
        if free:
            name[x] = free.pop()
        else:
            name[x], n_names = n_names, n_names + 1
        lines.append(f"  a{name[x]:02d}=" + body.exprs[x].format(*args) + ";")
    names = [f"a{i:02d}" for i in range(max(n_names, 1))]
    decls = [
        "  casadi_real " + ", ".join(names[i : i + 12]) + ";" for i in range(0, len(names), 12)
    ]
    return body.head + "\n".join(decls + lines) + "\n" + body.tail


def schedule_body(src: str, order: str = "dfs", inline_leaves: bool = True) -> str:
    """``src`` (a CasADi body) with its statements reordered (``order``: ``"dfs"``, the default,
    ``"greedy"`` or ``"casadi"``) and, with ``inline_leaves``, loads and constants written into
    the statements that read them (module doc)."""
    body = parse_body(src)
    if order == "casadi":
        return render(body, body.order, inline_leaves)
    seq = {"dfs": _dfs, "greedy": _greedy}[order](body)
    return render(body, _emit_order(body, seq), inline_leaves)

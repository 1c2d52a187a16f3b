"""Guards on the singular set, derived from the graph: :func:`find_guards` and :func:`apply_guards`.

A law is undefined where it divides by 0 or takes the square root of a negative number; the
runtime rejects a step there (``law_guards``: ``HQSYM_ERR_SINGULAR``, state unchanged). Which
values need a test is read off the IR with the interval analysis of
:mod:`hqsym.codegen.intervals` over the runtime's accepted inputs
(:func:`hqsym.codegen.intervals.design_boxes`), for any design:

* :func:`find_guards` walks the IR in order; at the first ``div`` / ``inv`` whose denominator may
  come within :data:`NEAR_ZERO` of 0 (or be NaN), or ``sqrt`` whose operand may be negative, it
  puts a :class:`Guard` on that operand (on the quantity it is 0 with: the radicand of a ``sqrt``,
  ``d`` of ``2 d``, unless the operand has a threshold of its own), assumes the guard's accepted
  side (``d > t``, ``|d| > t`` or ``x >= 0``) and analyses again, until no such operation is left.
  A value is guarded once, however many operations it protects (``|mu|`` protects 16 in the
  paper's control law), and what a guard implies downstream (``2 |mu| > 2 t``, ``sqrt(u2) >
  sqrt(t)``, ``d^2 > t^2``) needs no guard of its own. On the paper's law this finds exactly the
  two guards of the text pattern of ``hqsym.codegen._singular_guards``: ``|mu|`` (threshold
  ``HQSYM_MU_MIN``, the runtime's, as the law outputs it as ``mu_norm``) and ``|u_t/|mu||^2 = 2 (1
  + c)``, the sum of four squares (threshold :data:`DEFAULT_THRESHOLD`, today's ``U2_MIN``).
* :func:`apply_guards` inserts each guard as IR operations: the test (``t < d``, ``t < |d|`` or
  ``0 <= x``), a safe value that every user of the guarded value reads instead (``fmax(d, t)``,
  ``copysign(fmax(|d|, t), d)``, ``(0 <= x) ? x : 0``: the same bits wherever the test passes,
  away from 0 everywhere), every output ``ok ? out : 0`` and one more output, the flag (1 on the
  singular set). So the law's outputs are all 0 there, as ``hq_singular`` makes them today, and
  the runtime's ``law_guards`` rejects the step (``one_plus_c = 0``); elsewhere every output is the
  unguarded law's, bit for bit.

The guarded IR has no hazard left (``find_guards`` of it is empty), which the tests check.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hqsym.codegen.intervals import Analysis, Interval, analyse, square_terms
from hqsym.codegen.ir import IR, Const, IRError, Op, Output, Sparsity, Value

__all__ = [
    "DEFAULT_THRESHOLD",
    "FLAG_OUTPUT",
    "Guard",
    "MU_MIN",
    "NEAR_ZERO",
    "OUTPUT_THRESHOLDS",
    "apply_guards",
    "carry_thresholds",
    "find_guards",
    "hazards",
    "structural_keys",
]

_RUNTIME_H = Path(__file__).resolve().parents[1] / "templates" / "runtime.h"


def _runtime_define(name: str) -> float:
    m = re.search(rf"^#define {name} (\S+)$", _RUNTIME_H.read_text(encoding="utf-8"), re.MULTILINE)
    if m is None:
        raise RuntimeError(f"templates/runtime.h: no {name}")
    return float(m.group(1))


MU_MIN: float = _runtime_define("HQSYM_MU_MIN")
"""``HQSYM_MU_MIN`` of the runtime template: the threshold of a guard on the ``mu_norm`` output."""
DEFAULT_THRESHOLD: float = 1.0e-4
"""The threshold of every other guard on a denominator: ``d <= 1e-4`` (``|d|`` for one of either
sign) is singular. Today's ``U2_MIN`` (``|u_t/|mu||^2 = 2 (1 + c) <= 1e-4``, so ``1 + c <= 5e-5``,
below ``HQSYM_ONE_PLUS_C_MIN``: the runtime rejects there anyway)."""
OUTPUT_THRESHOLDS: Mapping[str, float] = {"mu_norm": MU_MIN}
"""Output name -> threshold of a guard on the value stored there: the runtime's own threshold for
that output (``law_guards`` rejects ``mu_norm <= HQSYM_MU_MIN``)."""
NEAR_ZERO: float = 2.0**-126
"""A denominator whose bound comes within this of 0 (the smallest normal float32) is guarded:
above it, a quotient of a numerator of magnitude below 4 cannot overflow float32."""
FLAG_OUTPUT = "singular"
"""The name of the output :func:`apply_guards` adds: 1 on the singular set, else 0."""

Kind = Literal["div", "sqrt"]


@dataclass(frozen=True)
class Guard:
    """One test the law makes before it divides or takes a square root.

    ``value`` is the IR value tested; ``kind`` ``"div"`` (a denominator: singular when ``value <=
    threshold``, or ``|value| <= threshold`` when ``signed``, or NaN) or ``"sqrt"`` (an operand:
    singular when ``value < 0`` or NaN); ``sites`` the operations of the unguarded IR it protects
    (its ``div``, ``inv`` and ``sqrt`` whose hazardous operand depends on ``value``);
    ``interval`` the bound of ``value`` before the guard; ``zero_set`` the arguments ``x_i`` when
    ``value`` is a sum of squares or its square root (0 exactly where every ``x_i`` is 0);
    ``outputs`` the output nonzeros that store ``value`` (``"mu_norm[0]"``)."""

    value: int
    kind: Kind
    threshold: float
    signed: bool
    sites: tuple[int, ...]
    interval: Interval
    zero_set: tuple[int, ...] | None
    outputs: tuple[str, ...]

    @property
    def condition(self) -> str:
        """The accepted side as C-like text on the IR value (``%69 > 0.001``); its negation
        (NaN included) is the singular set."""
        if self.kind == "sqrt":
            return f"0 <= %{self.value}"
        lhs = f"fabs(%{self.value})" if self.signed else f"%{self.value}"
        return f"{lhs} > {self.threshold!r}"

    def describe(self) -> str:
        """One line: the value, the test, what it protects and its zero set."""
        zs = "" if self.zero_set is None else (
            " (0 iff " + ", ".join(f"%{x}" for x in self.zero_set) + " are all 0)")  # fmt: skip
        out = f" = {', '.join(self.outputs)}" if self.outputs else ""
        return (f"%{self.value}{out}: singular unless {self.condition}; {self.kind} at "
                f"{len(self.sites)} operation(s), bound {self.interval}{zs}")  # fmt: skip


def _f32(x: float) -> float:
    return float(np.float32(x))


def hazards(an: Analysis, near_zero: float = NEAR_ZERO) -> list[tuple[int, int, Kind]]:
    """``(operation, operand, kind)`` of every ``div`` / ``inv`` whose denominator may come within
    ``near_zero`` of 0 or be NaN, and every ``sqrt`` whose operand may be negative or NaN, in the
    IR's order, under the bounds ``an``."""
    out: list[tuple[int, int, Kind]] = []
    for k, v in enumerate(an.ir.values):
        if not isinstance(v, Op):
            continue
        if v.op in ("div", "inv"):
            d = v.args[-1]
            if not an.safe_divisor(d, near_zero):
                out.append((k, d, "div"))
        elif v.op == "sqrt":
            iv = an.intervals[v.args[0]]
            if iv.lo < 0.0 or iv.nan:
                out.append((k, v.args[0], "sqrt"))
    return out


def _stored(ir: IR, k: int) -> tuple[str, ...]:
    return tuple(f"{ir.output_names[o.index]}[{o.nz}]" for o in ir.outputs if o.value == k)


def _threshold(ir: IR, k: int, default: float, by_output: Mapping[str, float]) -> float:
    """The threshold of a guard on value ``k``: the output's (``mu_norm``) when ``k`` is stored
    in one that has one (the smallest if several), else ``default``."""
    named = [by_output[ir.output_names[o.index]] for o in ir.outputs
             if o.value == k and ir.output_names[o.index] in by_output]  # fmt: skip
    return min(named) if named else default


_ZERO_PRESERVING = ("twice", "neg", "fabs", "sq", "sqrt")
"""One-operand operations that are 0 exactly where their operand is (``sqrt`` of one >= 0)."""


def _named(ir: IR, by_output: Mapping[str, float]) -> set[int]:
    """The values stored in an output of ``by_output``."""
    return {o.value for o in ir.outputs if ir.output_names[o.index] in by_output}


def _root(ir: IR, an: Analysis, k: int, own: set[int]) -> int:
    """Where to guard a denominator ``k``: down through :data:`_ZERO_PRESERVING` operations to
    the quantity they are 0 with (the radicand of ``sqrt(u2)``, ``d`` of ``2 d`` or ``d^2``), but
    not past a value with a threshold of its own (``own``: ``|mu|``, output as ``mu_norm``). So
    the guard does not depend on which of ``u2`` and ``sqrt(u2)`` the law divides by first."""
    while k not in own:
        v = ir.values[k]
        if not (isinstance(v, Op) and v.op in _ZERO_PRESERVING):
            break
        a = v.args[0]
        if v.op == "sqrt" and an.intervals[a].lo < 0.0:
            break
        k = a
    return k


def _depends(ir: IR, k: int) -> list[bool]:
    """Whether each value depends on value ``k`` (``k`` itself included)."""
    dep = [False] * len(ir.values)
    dep[k] = True
    for j in range(k + 1, len(ir.values)):
        v = ir.values[j]
        if isinstance(v, Op) and any(dep[a] for a in v.args):
            dep[j] = True
    return dep


def structural_keys(ir: IR, table: dict[tuple[object, ...], int] | None = None) -> list[int]:
    """A key per value, equal for two values exactly when they are the same expression: the same
    operation on operands of the same keys, the same input nonzero, or a constant of the same bits.
    Pass one ``table`` to compare the keys of two IRs (with the same inputs)."""
    table = {} if table is None else table
    keys: list[int] = []
    for v in ir.values:
        if isinstance(v, Op):
            t: tuple[object, ...] = ("op", v.op, *(keys[a] for a in v.args))
        elif isinstance(v, Const):
            t = ("const", v.key())
        else:
            t = ("input", v.index, v.nz)
        keys.append(table.setdefault(t, len(table)))
    return keys


def carry_thresholds(reference: IR, guards: Sequence[Guard], ir: IR) -> dict[int, float]:
    """``value of ir -> threshold`` for each value of ``ir`` that is the same expression as a
    guarded value of ``reference`` (``|mu|`` in ``jump_test``, guarded in ``control_law`` at
    ``HQSYM_MU_MIN`` because that law outputs it as ``mu_norm``): pass it as ``find_guards(ir,
    ..., value_thresholds=...)`` so that one quantity has one threshold in every function."""
    table: dict[tuple[object, ...], int] = {}
    ref_keys = structural_keys(reference, table)
    wanted = {ref_keys[g.value]: g.threshold for g in guards if g.kind == "div"}
    return {k: wanted[key] for k, key in enumerate(structural_keys(ir, table)) if key in wanted}


def find_guards(ir: IR, boxes: Sequence[Sequence[Interval]], *,
                threshold: float = DEFAULT_THRESHOLD,
                output_thresholds: Mapping[str, float] = OUTPUT_THRESHOLDS,
                value_thresholds: Mapping[int, float] | None = None,
                near_zero: float = NEAR_ZERO, max_guards: int = 64) -> list[Guard]:  # fmt: skip
    """The guards ``ir`` needs with input ``i``'s nonzero ``k`` in ``boxes[i][k]`` (module doc), in
    the IR's order. A guard on a denominator gets ``value_thresholds[value]`` if given, else the
    threshold of an output of ``output_thresholds`` that stores it, else ``threshold``; a square
    root's operand is tested against 0. Raises :class:`~hqsym.codegen.ir.IRError` past
    ``max_guards`` (an analysis that cannot converge)."""
    given = dict(value_thresholds or {})
    assume: dict[int, Interval] = {}
    mags: dict[int, float] = {}
    chosen: list[tuple[int, Kind, float, bool, Interval]] = []
    while True:
        an = analyse(ir, boxes, assume, mags)
        found = hazards(an, near_zero)
        if not found:
            break
        if len(chosen) >= max_guards:
            raise IRError(f"{ir.name}: more than {max_guards} guards; first left: value "
                          f"%{found[0][1]} at %{found[0][0]}")  # fmt: skip
        _, k, kind = found[0]
        if kind == "div":
            k = _root(ir, an, k, set(given) | _named(ir, output_thresholds))
        if any(c[0] == k for c in chosen):
            raise IRError(
                f"{ir.name}: value %{k} guarded and still hazardous (threshold "
                f"{[c[2] for c in chosen if c[0] == k][0]!r} below {near_zero!r}?)"
            )
        iv = an.intervals[k]
        if kind == "sqrt":
            t, signed = 0.0, False
            assume[k] = Interval(0.0, math.inf)
        else:
            t = given[k] if k in given else _threshold(ir, k, threshold, output_thresholds)
            t_low = min(t, _f32(t))  # the test in float32 compares with float32(t)
            signed = iv.lo < 0.0
            if signed:
                assume[k] = Interval(iv.lo, iv.hi)
                mags[k] = t_low
            else:
                assume[k] = Interval(t_low, math.inf)
        chosen.append((k, kind, t, signed, iv))
    base = analyse(ir, boxes)
    before = hazards(base, near_zero)
    guards = []
    for k, kind, t, signed, iv in chosen:
        dep = _depends(ir, k)
        sites = tuple(site for site, operand, _ in before if dep[operand])
        guards.append(Guard(k, kind, t, signed, sites, iv, square_terms(ir, k), _stored(ir, k)))
    return guards


def apply_guards(ir: IR, guards: Sequence[Guard], flag_name: str = FLAG_OUTPUT) -> IR:
    """``ir`` with the ``guards`` as operations (module doc): each guarded value's test and safe
    value right after it (its users read the safe value), every output ``ok ? out : 0`` with
    ``ok`` every test passing, and a last output ``flag_name`` (1x1): ``1`` when a test fails
    (NaN included), else ``0``. Wherever ``ok`` the outputs are ``ir``'s bit for bit."""
    by_value = {g.value: g for g in guards}
    if len(by_value) != len(guards):
        raise IRError(f"{ir.name}: two guards on one value")
    if flag_name in ir.output_names:
        raise IRError(f"{ir.name}: an output is already named {flag_name!r}")
    values: list[Value] = []
    remap: dict[int, int] = {}
    oks: list[int] = []

    def add(v: Value) -> int:
        values.append(v)
        return len(values) - 1

    for k, v in enumerate(ir.values):
        if isinstance(v, Op):
            v = Op(v.op, tuple(remap[a] for a in v.args))
        nk = add(v)
        remap[k] = nk
        g = by_value.get(k)
        if g is None:
            continue
        if g.kind == "sqrt":
            ok = add(Op("le", (add(Const(0.0)), nk)))
            safe = add(Op("if_else_zero", (ok, nk)))
        elif g.signed:
            t = add(Const(g.threshold))
            mag = add(Op("fabs", (nk,)))
            ok = add(Op("lt", (t, mag)))
            safe = add(Op("copysign", (add(Op("fmax", (mag, t))), nk)))
        else:
            t = add(Const(g.threshold))
            ok = add(Op("lt", (t, nk)))
            safe = add(Op("fmax", (nk, t)))
        oks.append(ok)
        remap[k] = safe
    if oks:
        ok_all = oks[0]
        for test in oks[1:]:
            ok_all = add(Op("and", (ok_all, test)))
        flag = add(Op("not", (ok_all,)))
    else:
        ok_all, flag = -1, add(Const(0.0))
    masked: dict[int, int] = {}
    outputs: list[Output] = []
    for o in ir.outputs:
        src = remap[o.value]
        if ok_all >= 0:
            if src not in masked:
                masked[src] = add(Op("if_else_zero", (ok_all, src)))
            src = masked[src]
        outputs.append(Output(o.index, o.nz, src))
    outputs.append(Output(len(ir.output_sparsity), 0, flag))
    out = ir.copy()
    out.values = values
    out.outputs = outputs
    out.output_sparsity = (*ir.output_sparsity, Sparsity(1, 1, (0, 1), (0,)))
    out.output_names = (*ir.output_names, flag_name)
    tests = "; ".join(g.condition for g in guards) or "none"
    out.notes.append(f"guards: {len(guards)} on the singular set ({tests}); outputs 0 and "
                     f"{flag_name} = 1 there")  # fmt: skip
    out.validate()
    return out

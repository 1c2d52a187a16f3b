"""Guards on the singular set, derived from the graph for any design: :func:`plan_guards`.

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
  sqrt(t)``, ``d^2 > t^2``) needs no guard of its own. The threshold: ``HQSYM_MU_MIN`` (the
  runtime's) for a value the law outputs as ``mu_norm``, and the same value in the other functions
  (:func:`carry_thresholds`); :data:`DEFAULT_THRESHOLD` (``1e-4``) for every other denominator,
  of either sign (``|d| > 1e-4`` when its bound contains negative values); ``0`` for the operand of
  a square root. On the paper's law this finds exactly two guards: ``|mu| > HQSYM_MU_MIN`` and
  ``|u_t/|mu||^2 = 2 (1 + c) > 1e-4`` (:data:`U2_MIN`), the sum of four squares.
* :func:`apply_guards` inserts each guard as an early return right after its value
  (``guard_gt(d, t)``, ``guard_gt(|d|, t)``, ``guard_ge(x, 0)``: the printer's ``if (!(d > t))
  { every output 0; return 1; }``, NaN failing), read by every operation that read the value,
  and the clamps of ``u_t/|mu|``'s components at :data:`UT_BOUND` and of ``q0``'s at
  :data:`Q0_BOUND` (never active on unit quaternions; they make the bounds visible to an interval
  analysis, docs/runtime.md levers C and U).
  Where no guard returns the outputs are the unguarded law's bit for bit; where one does they are
  all 0 (so ``one_plus_c = 0``, which the runtime rejects) and the return code is 1.
* :func:`plan_guards` decides which entry has which guards: the flat law (update's) and the jump
  test have every guard; the pointer-table entries of the functions that output ``mu_norm`` and
  ``one_plus_c`` (the law's evaluation entry, the diagnostics) leave out the two guards those
  outputs report (``|mu|`` and ``u2 = 2 (1 + c)``: the runtime's rules on them reject there), so
  they stay CasADi's evaluation on the paper's singular set, and keep every other guard (the
  guard outputs do not show ``d = 0`` of examples/designs/approach_pd.py). Which values are
  ``|mu|``, ``u2``, ``u_t/|mu|`` and ``q0`` the symbolic model says
  (``ControllerFunctions.singular_quantities``), matched by expression (:func:`structural_keys`).

The guarded IR has no hazard left (``find_guards`` of it is empty), which the tests check.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hqsym.codegen.intervals import Analysis, Interval, analyse, square_terms
from hqsym.symbolic.ir import IR, Const, IRError, Op, Output, Value

__all__ = [
    "DEFAULT_THRESHOLD",
    "GUARD_OPS",
    "Guard",
    "GuardPlan",
    "MU_MIN",
    "NEAR_ZERO",
    "OUTPUT_THRESHOLDS",
    "Q0_BOUND",
    "U2_MIN",
    "UT_BOUND",
    "apply_guards",
    "carry_thresholds",
    "find_guards",
    "hazards",
    "plan_guards",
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
sign) is singular."""
U2_MIN: float = DEFAULT_THRESHOLD
"""The threshold of the guard on ``|u_t/|mu||^2 = 2 (1 + c)``: implied by the runtime's rejection
(docs/runtime.md, "the singular set first"): ``1 + c <= U2_MIN / 2 = 5e-5`` (plus the rounding,
below 1e-6), below ``HQSYM_ONE_PLUS_C_MIN``."""
UT_BOUND: float = 4.0
"""The bound each component of ``u_t/|mu| = [1 + c, a x b]`` is clamped to: the law guarantees
``|.| <= 2`` (``|a| = |b| = 1``, plus the rounding), so the clamp is never active where the law
is evaluated on unit quaternions."""
Q0_BOUND: float = 2.0
"""The bound each component of ``q0 = u/|u|`` (the attitude extraction's unit quaternion, ``u =
(u_t/|mu|) qd``) is clamped to: ``|q0| = |qd| = 1`` (a quaternion product's norm is the product
of the norms; the runtime normalises ``qd``), so ``|q0_i| <= 1`` plus a few roundings and the
clamp is never active where the law is evaluated on unit quaternions. An interval analysis sees
``|u_i| / sqrt(u2)`` only, with ``sqrt(u2) > sqrt(U2_MIN) = 1e-2``: about 1.6e3 in the paper's law
(docs/runtime.md, lever U)."""
OUTPUT_THRESHOLDS: Mapping[str, float] = {"mu_norm": MU_MIN}
"""Output name -> threshold of a guard on the value stored there: the runtime's own threshold for
that output (``law_guards`` rejects ``mu_norm <= HQSYM_MU_MIN``)."""
NEAR_ZERO: float = 2.0**-126
"""A denominator whose bound comes within this of 0 (the smallest normal float32) is guarded:
above it, a quotient of a numerator of magnitude below 4 cannot overflow float32."""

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
    root's operand is tested against 0. Raises :class:`~hqsym.symbolic.ir.IRError` past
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


GUARD_OPS: Mapping[Kind, str] = {"div": "guard_gt", "sqrt": "guard_ge"}
"""The early-return operation of each kind of guard (:data:`hqsym.symbolic.ir.EXTRA_OPS`); a signed
denominator's is ``guard_gt`` of its ``fabs``."""


def apply_guards(ir: IR, guards: Sequence[Guard], clamps: Sequence[int | tuple[int, float]] = ()
                 ) -> IR:  # fmt: skip
    """``ir`` with each guard as an early return right after its value (module doc): ``guard_gt(d,
    t)``, ``guard_gt(|d|, t)`` (a signed denominator) or ``guard_ge(x, 0)`` (the operand of a square
    root), read by every operation that read the value (the outputs keep storing the value itself),
    and ``clamp(x, c)`` after each value of ``clamps`` (a value ``x``, clamped at ``c = UT_BOUND``,
    or a pair ``(x, c)``), read likewise. A signed guarded value ``d`` is tested as ``guard_gt(|d|,
    t)``, a quotient by it, ``x / d`` or ``1 / d``, computed as ``(x / |d|) * sign(d)`` and its
    other readers read ``|d| sign(d)``: the same bits where ``|d| > t`` (IEEE division is symmetric
    in the sign, a product by 1 or -1 is exact), with a divisor whose bound excludes 0, which a
    non-relational analysis (EVA's) cannot see of ``d`` itself after ``|d| > t`` (an interval with a
    hole). Where no guard returns and no clamp acts, every output is ``ir``'s bit for bit; where a
    guard returns, the printed function stores every output 0 and returns 1."""
    redirect: dict[int, tuple[str, float]] = {}
    for g in guards:
        if g.value in redirect:
            raise IRError(f"{ir.name}: two guards on value %{g.value}")
        redirect[g.value] = (GUARD_OPS[g.kind], g.threshold)
    bounds: list[float] = []
    for c in clamps:
        k, bound = (c, UT_BOUND) if isinstance(c, int) else c
        if k in redirect:
            raise IRError(f"{ir.name}: value %{k} both guarded and clamped")
        redirect[k] = ("clamp", bound)
        bounds.append(bound)
    values: list[Value] = []
    new_id: dict[int, int] = {}  # old value -> the value its readers read now
    stored: dict[int, int] = {}  # old value -> the value itself
    consts: dict[bytes, int] = {}
    signed = {g.value for g in guards if g.kind == "div" and g.signed}
    split: dict[int, tuple[int, int]] = {}  # signed guard -> (guard_gt(|d|, t), sign(d))

    def const(x: float) -> int:
        c = Const(x)
        if c.key() not in consts:
            consts[c.key()] = len(values)
            values.append(c)
        return consts[c.key()]

    for k, v in enumerate(ir.values):
        if isinstance(v, Const):
            consts.setdefault(v.key(), len(values))
        if isinstance(v, Op) and v.op in ("div", "inv") and v.args[-1] in split:
            # x / d as (x / |d|) * sign(d), |d| past its test: the same bits where |d| > t (the
            # guard returned otherwise), and a divisor whose interval excludes 0
            mag, sign = split[v.args[-1]]
            num = new_id[v.args[0]] if v.op == "div" else const(1.0)
            values.append(Op("div", (num, mag)))
            values.append(Op("mul", (len(values) - 1, sign)))
        else:
            values.append(Op(v.op, tuple(new_id[a] for a in v.args)) if isinstance(v, Op) else v)
        new_id[k] = stored[k] = len(values) - 1
        if k in redirect:
            op, bound = redirect[k]
            t = const(bound)
            if k in signed:  # the test on |d|, and d = |d| sign(d) (exact) for the other readers
                values.append(Op("fabs", (stored[k],)))
                values.append(Op(op, (len(values) - 1, t)))
                mag = len(values) - 1
                values.append(Op("sign", (stored[k],)))
                split[k] = (mag, len(values) - 1)
                values.append(Op("mul", split[k]))
            else:
                values.append(Op(op, (stored[k], t)))
            new_id[k] = len(values) - 1
    out = ir.copy()
    out.values = values
    out.outputs = [Output(o.index, o.nz, stored[o.value]) for o in ir.outputs]
    tests = "; ".join(g.condition for g in guards) or "none"
    at = ", ".join(f"{n} at {b!r}" for b, n in sorted(Counter(bounds).items(), reverse=True))
    out.notes.append(f"guards: {len(guards)} early return(s) on the singular set ({tests}), "
                     f"{len(clamps)} clamp(s){' (' + at + ')' if at else ''}")  # fmt: skip
    out.validate()
    return out


@dataclass(frozen=True)
class GuardPlan:
    """The guards and clamps of one generated function (:func:`plan_guards`).

    ``guards``: every guard :func:`find_guards` derives, in the IR's order; ``reported``: the
    values of those the function's guard outputs report (``mu_norm``, ``one_plus_c``: the
    runtime's rules on them reject the singular set themselves); ``clamps``: the values of the
    components of ``ut = u_t/|mu|`` (each within ``[-2, 2]``), clamped at :data:`UT_BOUND`, and
    ``unit``: those of ``q0 = u/|u|`` (a unit quaternion), clamped at :data:`Q0_BOUND`, in an
    entry that guards ``u2 = |ut|^2``; ``u2`` and ``mu_norm``: the values of ``u2`` and ``|mu|``
    in the function (``None`` where it has none), which name those guards in the stamps."""

    guards: tuple[Guard, ...]
    reported: frozenset[int]
    clamps: tuple[int, ...]
    u2: int | None
    mu_norm: int | None = None
    unit: tuple[int, ...] = ()

    def entry(self, evaluation: bool, unit: bool = True
              ) -> tuple[tuple[Guard, ...], tuple[tuple[int, float], ...]]:  # fmt: skip
        """The guards and clamps ``(value, bound)`` of one entry: an evaluation entry
        (``evaluation``: the pointer-table entry of a function with the guard outputs) leaves out
        the reported guards, every other entry has them all; the clamps go with the guard on
        ``u2`` (those of ``q0`` only with ``unit``)."""
        guards = tuple(g for g in self.guards if not (evaluation and g.value in self.reported))
        on_u2 = any(g.value == self.u2 for g in guards)
        q0 = self.unit if unit else ()
        clamps = (*((k, UT_BOUND) for k in self.clamps), *((k, Q0_BOUND) for k in q0))
        return guards, (clamps if on_u2 else ())


def plan_guards(irs: Mapping[str, IR], quantities: IR, boxes: Sequence[Sequence[Interval]],
                law: str = "control_law", guard_outputs: Sequence[str] = ("mu_norm", "one_plus_c"),
                ) -> dict[str, GuardPlan]:  # fmt: skip
    """The :class:`GuardPlan` of each function of ``irs`` (canonical IRs of the controller's
    functions, all of the inputs ``boxes`` bounds; ``irs[law]`` the control law). ``quantities``
    is the IR of ``ControllerFunctions.singular_quantities`` (outputs ``mu_norm``, ``u2``,
    ``ut``): a value of a function that is the same expression (:func:`structural_keys`) as one
    of them is that quantity. The law's guards come from :func:`find_guards` (``|mu|`` at
    ``HQSYM_MU_MIN`` since the law outputs it as ``mu_norm``), every other function's with the
    law's thresholds carried over (:func:`carry_thresholds`: one quantity, one threshold). A guard
    is reported in a function that has every one of ``guard_outputs`` when its value is ``|mu|``
    or ``u2`` (``u2 <= U2_MIN`` means ``1 + c <= U2_MIN / 2``, below ``HQSYM_ONE_PLUS_C_MIN``)."""
    table: dict[tuple[object, ...], int] = {}
    q_keys = structural_keys(quantities, table)
    named: dict[str, list[int]] = {}
    for o in sorted(quantities.outputs, key=lambda o: (o.index, o.nz)):
        named.setdefault(quantities.output_names[o.index], []).append(q_keys[o.value])
    cl_guards = find_guards(irs[law], boxes)
    plans: dict[str, GuardPlan] = {}
    for name, ir in irs.items():
        keys = structural_keys(ir, table)
        guards = cl_guards if name == law else find_guards(
            ir, boxes, value_thresholds=carry_thresholds(irs[law], cl_guards, ir))  # fmt: skip

        first: dict[int, int] = {}
        for k, key in enumerate(keys):
            first.setdefault(key, k)

        def values_of(quantity: str, first: dict[int, int] = first) -> list[int]:
            return [first[key] for key in named.get(quantity, []) if key in first]

        u2, mu = values_of("u2"), values_of("mu_norm")
        reports = all(n in ir.output_names for n in guard_outputs)
        reported = {g.value for g in guards if g.value in {*mu, *u2}}
        plans[name] = GuardPlan(tuple(guards), frozenset(reported if reports else ()),
                                tuple(values_of("ut")), u2[0] if u2 else None,
                                mu[0] if mu else None,
                                tuple(values_of("q0")))  # fmt: skip
    return plans

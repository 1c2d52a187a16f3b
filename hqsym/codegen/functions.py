"""The generated functions, one at a time: what each computes and the C text of each.

One :class:`FunctionSpec` per generated function (SymForce style: :func:`function_specs`, in the
order of :data:`GENERATED_FUNCTIONS`). Each function is read into hqsym's IR and put in canonical
form (:func:`function_ir`; :func:`operation_counts` and the manifest's :func:`_fingerprint` count
and hash that IR), its guards on the singular set are derived from the graph
(:func:`guard_plans`), and each body is the canonical IR through the passes (:func:`body_ir`:
the guards, float32, hqsym's inline tanh where :func:`_uses_hq_tanh` says, the flat law's shared
reciprocals, the schedule; :data:`SCHEDULE` and :data:`SHARE_RECIPROCALS` switch the last two, and
are read here, at each call) printed by :mod:`hqsym.codegen.emit_c` into the function's ``.c``
file (:func:`_c_source`). The jump test's summary says where its guards return
(:func:`singular_set`), so a user design's stamp names its own guards.
"""

from __future__ import annotations

import hashlib
import re
from collections import Counter
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from hqsym.codegen.emit_c import Convention, emit_function, literal
from hqsym.codegen.intervals import design_boxes
from hqsym.codegen.passes import inline_tanh, lower_float32
from hqsym.codegen.passes.cancel import cancel_factors
from hqsym.codegen.passes.guards import MU_MIN, GuardPlan, apply_guards, plan_guards
from hqsym.codegen.passes.reciprocal import share_reciprocals
from hqsym.codegen.passes.schedule import schedule
from hqsym.codegen.tanh import TANH_NAME, tanh_source
from hqsym.designs.design import Design, default_design
from hqsym.symbolic.canonical import canonicalize
from hqsym.symbolic.controller import (
    MEAS_LAYOUT,
    RUNTIME_LAW_OUTPUTS,
    STATE_LAYOUT,
    ControllerSpec,
)
from hqsym.symbolic.ir import EARLY_RETURN_OPS, IR, Op, dump, from_function, op_counts
from hqsym.symbolic.plant import PLANT_LAYOUT, plant_step_function
from hqsym.symbolic.reference import REF_LAYOUT

Layout = tuple[tuple[str, int, str], ...]
"""A vector's fields in order: (name, size, unit) each."""


VARIANTS: dict[str, tuple[str, str]] = {"double": ("double", ""), "float32": ("float", "_f32")}
"""precision -> (C real type, symbol suffix)."""
GENERATED_FUNCTIONS: tuple[str, ...] = (
    "control_law", "jump_test", "diagnostics", "plant_step", "params_valid")  # fmt: skip
"""Unprefixed names of the generated functions, in file order."""


def as_design(design: Design | ControllerSpec | None) -> Design:
    """A :class:`Design` from a design, a bare spec (paper's prefix and defaults) or ``None``."""
    if design is None:
        return default_design()
    if isinstance(design, ControllerSpec):
        return Design(spec=design)
    return design


def _params_layout(design: Design) -> Layout:
    units = design.units()
    return tuple((n, 1, units[n]) for n in design.param_names)


@dataclass(frozen=True)
class FunctionSpec:
    """One generated function: its name, what it computes, its CasADi builder and its layouts."""

    name: str
    summary: str
    build: Callable[[Design], ca.Function]
    inputs: tuple[tuple[str, Layout], ...]
    outputs: tuple[tuple[str, Layout], ...]


def _scalar(name: str, unit: str) -> tuple[str, Layout]:
    return name, ((name, 1, unit),)


def function_specs(
    design: Design | None = None, guards: Mapping[str, GuardPlan] | None = None
) -> tuple[FunctionSpec, ...]:
    """The generated functions of ``design``, in file order (names without the prefix).
    ``guards`` (:func:`guard_plans`) names the jump test's guards in its summary
    (:func:`singular_set`); without them the summary says only that it has guards."""
    d = as_design(design)
    params = ("params", _params_layout(d))
    ctl_in = (("ref", REF_LAYOUT), ("meas", MEAS_LAYOUT), ("state", STATE_LAYOUT), params)
    law_out = tuple((n, ((n, k, u),)) for n, k, u in RUNTIME_LAW_OUTPUTS)
    rules = "; ".join(f"{r.code}: {r.text}" for r in d.rules())
    specs = (
        FunctionSpec(
            "control_law",
            "the control law (11), split for one evaluation per tick: thrust, the body-rate "
            "command omega = omega_a + h omega_h, the flow of z, b1' = h b1dot_h before the "
            "projection onto |b1_i| <= b1_max, eta1; mu_norm and one_plus_c show the singular "
            "set |mu| = 0, c = -1. Derivatives: 4 forward directions of q0 (omega01 and D_v0 q0).",
            lambda x: x.functions().control_law,
            ctl_in,
            law_out,
        ),
        FunctionSpec(
            "jump_test",
            _jump_test_summary(None if guards is None else guards.get("jump_test"), d.prefix),
            lambda x: x.functions().jump_test,
            ctl_in,
            (_scalar("h_eta1", "-"), _scalar("jump", "-")),
        ),
        FunctionSpec(
            "diagnostics",
            "diagnostics: q0, mu, omega01, D_v0 R(q0) (9x3, 3 forward directions of vec R(q0)), "
            "omega1*, |mu|, 1 + c.",
            lambda x: x.functions().diagnostics,
            ctl_in,
            (
                ("q0", (("q0", 4, "-"),)),
                ("mu", (("mu", 3, "m/s^2"),)),
                ("omega01", (("omega01", 3, "rad/s"),)),
                ("DvR", (("DvR (column-major 9x3)", 27, "s/m"),)),
                ("omega1_star", (("omega1_star", 3, "rad/s"),)),
                _scalar("mu_norm", "m/s^2"),
                _scalar("one_plus_c", "-"),
            ),
        ),
        FunctionSpec(
            "plant_step",
            "one RK4 step of the vehicle model (2) with body-rate input held over dt, quaternion "
            "renormalised (software-in-the-loop plant).",
            lambda x: plant_step_function(x.param_names),
            (
                ("x", PLANT_LAYOUT),
                ("u", (("T", 1, "N"), ("omega", 3, "rad/s"))),
                ("b", (("b", 3, "m/s^2"),)),
                params,
                _scalar("dt", "s"),
            ),
            (("x_next", PLANT_LAYOUT),),
        ),
        FunctionSpec(
            "params_valid",
            "the design's parameter rules (the same symbolic function Python evaluates): valid = 1 "
            f"when all hold, else 0, and rule = the code of the first broken one ({rules}).",
            lambda x: x.rules_function(),
            (params,),
            (_scalar("valid", "-"), _scalar("rule", "-")),
        ),
    )
    assert tuple(f.name for f in specs) == GENERATED_FUNCTIONS
    return specs


MU_MIN_LITERAL = re.search(
    r"^#define HQSYM_MU_MIN (\S+)$",
    (Path(__file__).parent / "templates" / "runtime.h").read_text(encoding="utf-8"),
    re.MULTILINE,
)
"""``HQSYM_MU_MIN`` of the runtime template: the law's own early return uses the same number
(:data:`hqsym.codegen.passes.guards.MU_MIN`)."""
if MU_MIN_LITERAL is None or float(MU_MIN_LITERAL.group(1)) != MU_MIN:
    raise RuntimeError("templates/runtime.h: HQSYM_MU_MIN is not guards.MU_MIN")


def function_ir(F: ca.Function) -> IR:
    """The canonical IR of a generated function (:func:`hqsym.symbolic.canonical.
    canonicalize`): what every body is printed from, what the stamps count and hash."""
    return canonicalize(from_function(F))


def _fingerprint(ir: IR) -> str:
    """The sha256 of a canonical IR's text without its notes (what the manifest records)."""
    bare = ir.copy()
    bare.notes = []
    return hashlib.sha256(dump(bare).encode()).hexdigest()[:16]


def operation_counts(F: ca.Function) -> Counter[str]:
    """Arithmetic operations of a function's canonical IR by kind (loads, constants and stores
    not counted): the same under every CasADi the generator supports."""
    return op_counts(function_ir(F))


def _uses_hq_tanh(name: str, real: str, flat_body: bool) -> bool:
    """Whether a body calls hqsym's inline tanh (:mod:`hqsym.codegen.tanh`) or libm's: never the
    parameter rules (Python replays them with the C library's functions, bit for bit); in float32
    every other function; in double only the flat entry the runtime's update calls, so that the
    double evaluation entries (``hqsym eval``, ``hqsym_law_eval``, the diagnostics) stay
    bit-identical to CasADi's evaluation of the symbolic model, which calls libm."""
    if name in LIBM_TANH_FUNCTIONS:
        return False
    return real == "float" or flat_body


def body_ir(name: str, ir: IR, real: str, flat: bool, guards: GuardPlan | None = None,
            nonzero: Collection[tuple[int, int]] = ()) -> IR:  # fmt: skip
    """The IR a body is printed from: ``ir`` (canonical) with the guards and clamps of
    ``guards`` this entry has (:meth:`~hqsym.codegen.passes.guards.GuardPlan.entry`: the flat
    law and the jump test every guard, a pointer-table entry with the guard outputs all but
    the ones they report), lowered to float32 for ``real == "float"``, with hqsym's tanh where
    :func:`_uses_hq_tanh` says, for the flat law (``flat``) with shared reciprocals
    (:mod:`~hqsym.codegen.passes.reciprocal`, :data:`SHARE_RECIPROCALS`: within 1 ulp per
    quotient) and the factors of ``nonzero`` cancelled against their reciprocals
    (:mod:`~hqsym.codegen.passes.cancel`, :data:`CANCEL_FACTORS`; ``nonzero``: the inputs the
    runtime keeps away from 0, :func:`nonzero_inputs`): the two passes that change the
    rounding; and scheduled (:mod:`~hqsym.codegen.passes.schedule`)."""
    if guards is not None:
        entry_guards, clamps = guards.entry(evaluation=not flat, unit=CLAMP_Q0)
        if entry_guards or clamps:
            ir = apply_guards(ir, entry_guards, clamps)
    if real == "float":
        ir = lower_float32(ir)
    if _uses_hq_tanh(name, real, flat):
        ir = inline_tanh(ir)
    if flat and SHARE_RECIPROCALS:
        ir = share_reciprocals(ir)
    if flat and CANCEL_FACTORS and nonzero:
        ir = cancel_factors(ir, nonzero)
    return schedule(ir) if SCHEDULE else ir


def _flat_nonzero(design: Design, fs: FunctionSpec, ir: IR) -> frozenset[tuple[int, int]]:
    """:func:`nonzero_inputs` of a function of :data:`FLAT_FUNCTIONS` (the controller's inputs),
    empty for every other (no flat body, no pass)."""
    return nonzero_inputs(design, ir.input_names) if fs.name in FLAT_FUNCTIONS else frozenset()


def nonzero_inputs(
    design: Design, input_names: Sequence[str] = ("ref", "meas", "state", "params")
) -> frozenset[tuple[int, int]]:
    """The inputs ``(input, nonzero)`` of a function of ``input_names`` that the runtime keeps
    finite and away from 0 on every call it accepts: the parameters whose rule interval
    (:func:`~hqsym.codegen.intervals.design_boxes`, validated by init and set_params) excludes
    0 (the paper's gains, ``m``, ``g``, ``L``, ``K``, ...; not the boxes, which may be 0)."""
    boxes = design_boxes(design, input_names)
    return frozenset((i, nz) for i, box in enumerate(boxes) for nz, iv in enumerate(box)
                     if iv.finite and (iv.lo > 0.0 or iv.hi < 0.0))  # fmt: skip


def singular_set(plan: GuardPlan, prefix: str) -> str:
    """Where the guards of ``plan`` return (all of them, as in the jump test), in the IR's order,
    as the stamps write it ('' for none): ``|mu| <= <PREFIX>_MU_MIN`` for ``|mu|``, ``2 (1 + c)
    <= t`` for ``u2 = |u_t/|mu||^2``, and any other guard by its test on the value: ``|d| <= t``
    for a denominator ``d`` (``d <= t`` when it cannot be negative), ``x < 0`` for the operand
    ``x`` of a square root (``d1``, ``d2``, ... when there are several)."""
    others = {"div": [g.value for g in plan.guards if g.kind == "div"
                      and g.value not in (plan.mu_norm, plan.u2)],
              "sqrt": [g.value for g in plan.guards if g.kind == "sqrt"]}  # fmt: skip
    tests = []
    for g in plan.guards:
        if g.value == plan.mu_norm and g.kind == "div":
            bound = f"{prefix.upper()}_MU_MIN" if g.threshold == MU_MIN else f"{g.threshold:g}"
            tests.append(f"|mu| <= {bound}")
        elif g.value == plan.u2 and g.kind == "div":
            tests.append(f"2 (1 + c) <= {g.threshold:g}")
        else:
            same = others[g.kind]
            n = ("d" if g.kind == "div" else "x") + (str(same.index(g.value) + 1)
                                                      if len(same) > 1 else "")  # fmt: skip
            if g.kind == "sqrt":
                tests.append(f"{n} < 0 for the operand {n} of a square root")
            else:
                test = f"|{n}| <= {g.threshold:g}" if g.signed else f"{n} <= {g.threshold:g}"
                tests.append(f"{test} for a denominator {n} of the design's law")
    return ", or ".join(tests) if len(tests) <= 2 else ", ".join(tests[:-1]) + ", or " + tests[-1]


def _jump_test_summary(plan: GuardPlan | None, prefix: str) -> str:
    """The jump test's summary: what it computes and where its guards return
    (:func:`singular_set`; ``plan`` ``None``: not known yet)."""
    text = "the jump test (10b)/(10d): h eta1 and jump = (h eta1 <= -delta)."
    if plan is None:
        where = "the singular set of its guards, where update rejects the step,"
    elif not plan.guards:
        return text + " It has no guard: it returns 0."
    else:
        where = f"the singular set, where update rejects the step ({singular_set(plan, prefix)}),"
    return f"{text} On {where} it returns 1 with h_eta1 = 0 and jump = 0 (no jump); else 0."


_SINGULAR_HELPER = (
    "/* the singular set (docs/runtime.md): every output 0, so that update's law_guards "
    "rejects\n * with {up}_ERR_SINGULAR (1 + c = 0) */\n"
    "static int hq_singular({real}* out) {{\n  int i;\n"
    "  for (i = 0; i < {n_out}; ++i) {{\n    out[i] = {zero};\n  }}\n  return 1;\n}}\n"
)


@dataclass(frozen=True)
class _Source:
    """A generated function's file text and the number of locals of its pointer-table body."""

    text: str
    n_locals: int


def _c_source(fs: FunctionSpec, ir: IR, real: str, suffix: str, stamp: str,
              prefix: str, guards: GuardPlan | None = None,
              nonzero: Collection[tuple[int, int]] = ()) -> _Source:  # fmt: skip
    """The ``.c`` file of one generated function in one precision: the stamp, the pointer-table
    body, for :data:`FLAT_FUNCTIONS` the flat body (both with MISRA C:2012 rule 10.3's forms of
    comparisons) and the entries; ``guards``: the function's guards on the singular set
    (:func:`guard_plans`), ``None`` for none; ``nonzero``: the flat body's factors to cancel
    (:func:`nonzero_inputs`)."""
    sym = f"{prefix}_{fs.name}{suffix}"
    table = body_ir(fs.name, ir, real, flat=False, guards=guards)
    parts: list[str] = []
    bodies: list[IR] = [table]
    text, n_locals = emit_function(table, f"{sym}_body", storage="static ")
    parts.append(text)
    entries = (f"\nint {sym}(const {real}* const* arg, {real}* const* res) {{\n"
               f"  return {sym}_body(arg, res);\n}}\n")  # fmt: skip
    if fs.name in FLAT_FUNCTIONS:
        names = tuple(n for n, _ in fs.inputs)
        flat = body_ir(fs.name, ir, real, flat=True, guards=guards, nonzero=nonzero)
        bodies.append(flat)
        if any(isinstance(v, Op) and v.op in EARLY_RETURN_OPS for v in flat.values):
            n_out = sum(sp.nnz for sp in flat.output_sparsity)
            parts.append(_SINGULAR_HELPER.format(real=real, n_out=n_out, up=prefix.upper(),
                                                 zero=literal(0.0, flat.real)))  # fmt: skip
        parts.append(emit_function(flat, f"{sym}_flat_body", Convention(names),
                                   singular=["return hq_singular(out);"],
                                   storage="static ")[0])  # fmt: skip
        fsym = f"{prefix}_{fs.name}_flat{suffix}"
        params = ", ".join(f"const {real}* {n}" for n in names)
        entries = (
            f"\nint {fsym}({params}, {real}* out) {{\n"
            f"  return {sym}_flat_body({', '.join(names)}, out);\n}}\n"
        ) + entries
    helpers = ""
    if any(isinstance(v, Op) and v.op == TANH_NAME for b in bodies for v in b.values):
        helpers = tanh_source(real) + "\n"
    return _Source(
        stamp
        + f'\n#include "{_header_name(prefix, suffix)}"\n\n#include <math.h>\n\n'
        + helpers
        + "\n".join(parts)
        + entries,
        n_locals,
    )


GUARDED_FUNCTIONS: tuple[str, ...] = ("control_law", "jump_test", "diagnostics")
"""The generated functions of the controller's inputs, which get guards on the singular set
(:func:`guard_plans`)."""


def guard_plans(design: Design, built: dict[str, IR]) -> dict[str, GuardPlan]:
    """The guards and clamps of each of :data:`GUARDED_FUNCTIONS` (``built``: name -> canonical
    IR), derived from the graph (:func:`hqsym.codegen.passes.guards.plan_guards`) over the
    runtime's accepted inputs (:func:`hqsym.codegen.intervals.design_boxes`)."""
    quantities = function_ir(design.functions().singular_quantities)
    irs = {n: built[n] for n in GUARDED_FUNCTIONS}
    return plan_guards(irs, quantities, design_boxes(design))


FLAT_FUNCTIONS: tuple[str, ...] = ("control_law",)
"""Generated functions that also get ``<prefix>_<name>_flat[_f32](in..., out)``: one pointer per
input and the outputs concatenated (what the runtime calls: no pointer tables to fill, and fewer
live pointers in the body), with the law's guards on the singular set; ``<prefix>_<name>`` has a
body of its own (in double with libm's tanh: see :func:`_uses_hq_tanh`; no early return)."""


SCHEDULE = True
"""Reorder every generated body for short live ranges (:mod:`hqsym.codegen.passes.schedule`); the
tests turn it off to compare against CasADi's order."""

CLAMP_Q0 = True
"""Clamp the components of ``q0`` at :data:`~hqsym.codegen.passes.guards.Q0_BOUND` where
``u_t/|mu|``'s are clamped (the flat law, the jump test; never active on unit quaternions); the
tests turn it off to compare against the pipeline without them."""

CANCEL_FACTORS = True
"""Cancel each parameter against its reciprocal in the flat law's products
(:mod:`hqsym.codegen.passes.cancel`: ``L (t' (x (1/L))) -> t' x``); the tests turn it off to
measure the rewrite against the law without it."""

SHARE_RECIPROCALS = True
"""Divide the flat law (what the runtime's update calls) by shared reciprocals
(:mod:`hqsym.codegen.passes.reciprocal`); the tests turn it off to measure the rewrite against the
law without it."""

LIBM_TANH_FUNCTIONS: tuple[str, ...] = ("params_valid",)
"""Generated functions that always keep libm's ``tanh``: the parameter rules, which Python's
``Design.check_params`` replays with the C library's functions and must agree with bit for bit
(on a rule's boundary). See :func:`_uses_hq_tanh` for the others."""


def _header_name(prefix: str, suffix: str) -> str:
    """The header of one precision's declarations (:mod:`hqsym.codegen.headers`), which every
    function's ``.c`` file includes."""
    return f"{prefix}_generated{suffix}.h"

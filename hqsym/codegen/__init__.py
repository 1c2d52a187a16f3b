"""Code generation: a design's controller as stamped, reproducible C in the user's folder.

One :class:`FunctionSpec` per generated function (SymForce style). Each function is read into
hqsym's IR (:mod:`hqsym.symbolic.ir`: CasADi's instruction list in single assignment), put in
canonical form (:mod:`hqsym.symbolic.canonical`: the same graph under every CasADi 3.6-3.8
where the versions' graphs are the same computation), passed through the IR passes (:func:`body_ir`:
the guards on the singular set derived from the graph, float32, hqsym's inline tanh, the schedule
for short live ranges) and printed by :mod:`hqsym.codegen.emit_c`: every value computed by the same
IEEE operations on the same operands as CasADi's own C, bit for bit (but in update's flat law,
which also shares reciprocals and cancels factors: docs/runtime.md). Each is emitted in the design's
precisions, ``double`` and a really-single-precision ``float`` variant, with the design's names
(``<prefix>_control_law`` / ``<prefix>_control_law_f32``), and a "do not edit" stamp carrying the
hqsym version, the design hash, the design file (relative to the output folder, with its content
hash), the input/output and parameter layout with units and the operation count (of the canonical
IR). CasADi's runtime boilerplate is not emitted: each file has exactly one entry point. The law's
flat entry, which the runtime's update calls, evaluates ``tanh`` with hqsym's own inline function
(:mod:`hqsym.codegen.tanh`, within 1 ulp; see :func:`_uses_hq_tanh` for which functions keep
libm's).

Beside the generated functions the folder receives the runtime rendered with the design's names
and parameters (``<prefix>_runtime.h`` / ``.c``, from :mod:`hqsym.codegen.templates`), the
generated parameter rule ``<prefix>_params_valid``, a CMake manifest (``<prefix>_sources.cmake``)
and the folder's manifest (:data:`MANIFEST`: the CasADi version, each function's canonical-IR
fingerprint, each file's sha256), so the folder builds on its own.

``generate(out_dir, design)`` writes the files; ``check(out_dir, design)`` regenerates in memory
and returns a unified diff of anything stale (``hqsym generate --check``).
"""

from __future__ import annotations

import contextlib
import difflib
import hashlib
import json
import os
import re
import textwrap
from collections import Counter
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from hqsym import __version__
from hqsym.codegen.emit_c import Convention, emit_function, literal
from hqsym.codegen.intervals import design_boxes
from hqsym.codegen.passes import inline_tanh, lower_float32
from hqsym.codegen.passes.cancel import cancel_factors
from hqsym.codegen.passes.guards import (
    MU_MIN,
    Q0_BOUND,
    U2_MIN,
    UT_BOUND,
    GuardPlan,
    apply_guards,
    plan_guards,
)
from hqsym.codegen.passes.reciprocal import share_reciprocals
from hqsym.codegen.passes.schedule import schedule
from hqsym.codegen.tanh import TANH_NAME, tanh_source
from hqsym.designs.design import Design, DesignError, default_design
from hqsym.symbolic.canonical import canonicalize
from hqsym.symbolic.controller import (
    MEAS_LAYOUT,
    RUNTIME_LAW_OUTPUTS,
    STATE_LAYOUT,
    ControllerSpec,
)
from hqsym.symbolic.ir import EARLY_RETURN_OPS, IR, Op, dump, from_function, op_counts
from hqsym.symbolic.params import PARAM_DOCS
from hqsym.symbolic.plant import PLANT_LAYOUT, plant_step_function
from hqsym.symbolic.reference import REF_LAYOUT

__all__ = [
    "FunctionSpec",
    "GENERATED_FUNCTIONS",
    "GenerateError",
    "GeneratedFile",
    "MANIFEST",
    "MU_MIN",
    "MU_MIN_LITERAL",
    "Q0_BOUND",
    "U2_MIN",
    "UT_BOUND",
    "body_ir",
    "nonzero_inputs",
    "function_ir",
    "guard_plans",
    "as_design",
    "check",
    "folder_lock",
    "folder_problems",
    "function_specs",
    "generate",
    "operation_counts",
    "read_options",
    "rename",
    "render",
]

Layout = tuple[tuple[str, int, str], ...]

CASADI_VERSION: str = str(ca.CasadiMeta.version())
"""The CasADi version the code is generated with (any of pyproject.toml's range): the manifest
records it; the C does not depend on it where the canonical IR does not
(:mod:`hqsym.symbolic.canonical`)."""

VARIANTS: dict[str, tuple[str, str]] = {"double": ("double", ""), "float32": ("float", "_f32")}
"""precision -> (C real type, symbol suffix)."""
GENERATED_FUNCTIONS: tuple[str, ...] = (
    "control_law", "jump_test", "diagnostics", "plant_step", "params_valid")  # fmt: skip
"""Unprefixed names of the generated functions, in file order."""
TEMPLATES = Path(__file__).resolve().parent / "templates"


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


def function_specs(design: Design | None = None) -> tuple[FunctionSpec, ...]:
    """The generated functions of ``design``, in file order (names without the prefix)."""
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
            "the jump test (10b)/(10d): h eta1 and jump = (h eta1 <= -delta). On the singular "
            f"set, where update rejects the step (|mu| <= HQSYM_MU_MIN, or 2 (1 + c) <= "
            f"{float(U2_MIN):g}), "
            "it returns 1 with h_eta1 = 0 and jump = 0 (no jump); else 0.",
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


@dataclass(frozen=True)
class GeneratedFile:
    """A file of ``generated/``: relative name and text."""

    name: str
    text: str


def _layout_text(layout: Layout) -> str:
    return ", ".join(f"{n}[{k}] {u}" if k > 1 else f"{n} {u}" for n, k, u in layout)


@dataclass(frozen=True)
class _Context:
    """What every stamp of one rendering shares."""

    design: Design
    source_line: str
    regenerate: str

    @property
    def prefix(self) -> str:
        return self.design.prefix

    def head(self) -> list[str]:
        return [
            f"generated by hqsym {__version__} -- DO NOT EDIT.",
            self.regenerate,
            f"design: {self.design.describe()}",
            f"design hash: {self.design.digest()}",
            self.source_line,
        ]


def _context(design: Design, out_dir: Path | None, folder: str = "") -> _Context:
    """The stamp lines of a file in ``folder`` (relative to the output folder ``out_dir``; '' for
    its root): a user design's path and the regenerate command are relative to the file's own
    folder, so ``crazyflie/sitl/`` says ``--design ../../../x.py --out ../..``."""
    src = design.source
    if src is None:
        line = "source: hqsym's built-in design (hqsym.design.default_design)" + (
            "" if design.is_default else " with changes made in Python"
        )
        regen = "Regenerate with `hqsym generate` (check with `hqsym generate --check`)."
    else:
        # paths relative to the file's folder: no absolute path enters committed C
        root = out_dir if out_dir is not None else Path.cwd()
        here = root / folder
        rel = Path(os.path.relpath(src.path.resolve(), here.resolve())).as_posix()
        up = Path(os.path.relpath(root.resolve(), here.resolve())).as_posix()
        line = f"source: {rel} (relative to this folder; sha256 {src.sha256[:16]})"
        regen = (f"Regenerate with `hqsym generate --design {rel} --out {up}` from this folder "
                 "(check with --check).")  # fmt: skip
    return _Context(design, line, regen)


def _stamp(fs: FunctionSpec, ctx: _Context, real: str, ir: IR) -> str:
    ops = op_counts(ir)
    total = sum(ops.values())
    detail = ", ".join(f"{k} {v}" for k, v in sorted(ops.items(), key=lambda kv: (-kv[1], kv[0])))
    lines = [
        *ctx.head(),
        f"function: {ctx.prefix}_{fs.name} ({real}): {fs.summary}",
        f"operations: {total} ({detail})",
        "inputs (every arg[i] must point to its full vector):",
    ]
    for i, (name, layout) in enumerate(fs.inputs):
        lines.append(f"  arg[{i}] {name}[{ir.inputs[i].nnz}]: {_layout_text(layout)}")
    lines.append("outputs (every res[i] must point to its full vector):")
    for i, (name, layout) in enumerate(fs.outputs):
        lines.append(f"  res[{i}] {name}[{ir.output_sparsity[i].nnz}]: {_layout_text(layout)}")
    if any(name == "params" for name, _ in fs.inputs):
        units = ctx.design.units()
        lines.append(
            "params: "
            + ", ".join(f"[{i}] {n} {units[n]}" for i, n in enumerate(ctx.design.param_names))
        )
    return _comment(lines)


def _comment(lines: list[str]) -> str:
    """A C block comment, long lines wrapped at 100 columns with a hanging indent."""
    out = ["/*"]
    for ln in lines:
        indent = " " * (len(ln) - len(ln.lstrip()) + 2)
        out += textwrap.wrap(
            ln, 96, initial_indent=" * ", subsequent_indent=" * " + indent, break_on_hyphens=False
        ) or [" *"]
    return "\n".join(out) + "\n */\n"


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


_SINGULAR_HELPER = (
    "/* the singular set (docs/runtime.md): every output 0, so that update's law_guards "
    "rejects\n * with HQSYM_ERR_SINGULAR (1 + c = 0) */\n"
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
    body (MISRA C:2012 rule 10.3 forms of comparisons), for :data:`FLAT_FUNCTIONS` the flat body
    (C's own forms: +1 % instructions otherwise, in update's law) and the entries; ``guards``:
    the function's guards on the singular set (:func:`guard_plans`), ``None`` for none;
    ``nonzero``: the flat body's factors to cancel (:func:`nonzero_inputs`)."""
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
            parts.append(_SINGULAR_HELPER.format(real=real, n_out=n_out,
                                                 zero=literal(0.0, flat.real)))  # fmt: skip
        parts.append(emit_function(flat, f"{sym}_flat_body", Convention(names), misra=False,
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
    return f"{prefix}_generated{suffix}.h"


def _header(fns: list[tuple[FunctionSpec, IR]], n_locals: list[int], ctx: _Context, real: str,
            suffix: str) -> str:  # fmt: skip
    up_prefix = ctx.prefix.upper()
    guard = f"{up_prefix}_GENERATED{suffix.upper()}_H"
    out = [
        _comment(
            [
                *ctx.head(),
                f"Declarations of the {real} variant; every function returns 0. Inputs and "
                "outputs are dense column vectors; the layouts with units are in each .c file's "
                "stamp.",
            ]
        ).rstrip("\n"),
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f'#include "{ctx.prefix}_layout.h"',
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
    ]
    for (fs, ir), locals_ in zip(fns, n_locals, strict=True):
        name = f"{ctx.prefix}_{fs.name}{suffix}"
        up = name.upper()
        out.append(_comment([f"{name}: {fs.summary}"]).rstrip("\n"))
        out.append(f"#define {up}_N_IN {len(ir.inputs)}")
        out.append(f"#define {up}_N_OUT {len(ir.output_sparsity)}")
        for i, sp in enumerate(ir.inputs):
            out.append(f"#define {up}_IN_{fs.inputs[i][0].upper()}_SIZE {sp.nnz}")
        for i, sp in enumerate(ir.output_sparsity):
            out.append(f"#define {up}_OUT_{fs.outputs[i][0].upper()}_SIZE {sp.nnz}")
        out.append(f"#define {up}_SZ_W 0 /* no work vector: the body uses {locals_} locals */")
        out.append(f"#define {up}_OPERATIONS {sum(op_counts(ir).values())}")
        out.append(f"int {name}(const {real}* const* arg, {real}* const* res);")
        if fs.name in FLAT_FUNCTIONS:
            flat = f"{ctx.prefix}_{fs.name}_flat{suffix}"
            n_out = sum(sp.nnz for sp in ir.output_sparsity)
            args = ", ".join(f"const {real}* {n}" for n, _ in fs.inputs)
            tanh_note = (" with hqsym's inline tanh (within 1 ulp; the entry above calls "
                         "libm's, as CasADi)" if real == "double" else "")  # fmt: skip
            if SHARE_RECIPROCALS:
                tanh_note += (", dividing by shared reciprocals (each quotient within 1 ulp: "
                              "docs/runtime.md)")  # fmt: skip
            out.append(f"/* the same with one pointer per input and the outputs concatenated in "
                       f"out[{n_out}] (what the runtime's update calls){tanh_note} */")  # fmt: skip
            out.append(f"#define {up}_FLAT_N_OUT {n_out}")
            out.append(f"int {flat}({args}, {real}* out);")
        out.append("")
    out += ["#ifdef __cplusplus", "}", "#endif", "", f"#endif /* {guard} */", ""]
    return "\n".join(out)


def _layout_header(ctx: _Context) -> str:
    d = ctx.design
    up = ctx.prefix.upper()
    out = [
        _comment(
            [
                *ctx.head(),
                "Offsets into the vectors every generated function takes (units in brackets).",
            ]
        ).rstrip("\n"),  # fmt: skip
        f"#ifndef {up}_LAYOUT_H",
        f"#define {up}_LAYOUT_H",
        "",
        f'#define {up}_DESIGN_HASH "{d.digest()}"',
        f'#define {up}_SPEC_HASH "{d.spec.digest()}"',
        f'#define {up}_GENERATOR_VERSION "{__version__}"',
        "",
    ]
    groups: list[tuple[str, Layout]] = [
        ("REF", REF_LAYOUT),
        ("MEAS", MEAS_LAYOUT),
        ("STATE", STATE_LAYOUT),
        ("LAW", RUNTIME_LAW_OUTPUTS),
        ("P", _params_layout(d)),
    ]
    for group, layout in groups:
        i = 0
        for name, k, unit in layout:
            # parameter names keep their case: k and K are different gains
            key = name if group == "P" else name.upper()
            out.append(f"#define {up}_{group}_{key} {i} /* [{unit}] x{k} */")
            i += k
        out.append(f"#define {up}_N_{group} {i}")
        out.append("")
    out += [f"#endif /* {up}_LAYOUT_H */", ""]
    return "\n".join(out)


def rename(text: str, prefix: str) -> str:
    """C text written with hqsym's names (``hqsym_*``, ``HQSYM_*``), with ``prefix`` instead."""
    if prefix == "hqsym":
        return text
    text = re.sub(r"(\b|(?<=-D))hqsym_", prefix + "_", text)
    return re.sub(r"(\b|(?<=-D))HQSYM_", prefix.upper() + "_", text)


def _c_float(x: float) -> str:
    """A C literal for ``x`` that reads back exactly (``HQ_R`` adds the ``f`` in float32)."""
    text = repr(float(x))
    return text if any(c in text for c in ".en") else text + ".0"


RUNTIME_API: tuple[str, ...] = (
    "params_default", "init", "set_params", "reset", "set_logic", "update", "law_eval",
    "law_eval_batch", "status_str",
    "abi_version", "real_size", "struct_sizes",
)  # fmt: skip
"""The runtime's public functions: ``<prefix>_<name>``, and ``<prefix>_<name>_f32`` in the float32
build (the header maps the public name onto it, so mixing precisions fails to link)."""


def _runtime_files(ctx: _Context) -> list[GeneratedFile]:
    from hqsym.symbolic.params import OPTION_NAMES, RuntimeOptions

    d = ctx.design
    defaults = d.default_params()
    opts = RuntimeOptions()
    units = d.units()
    docs = dict(PARAM_DOCS)
    docs.update({p.name: p.doc or f"{p.name}, in [{p.lower!r}, {p.upper!r}]"
                 for p in d.extra_parameters})  # fmt: skip
    fields = "\n".join(f"    hqsym_real {n}; /**< {docs[n]} [{units[n]}] */" for n in d.param_names)
    doc = ", ".join(f"{n} = {getattr(defaults, n)!r}" for n in d.param_names)
    doc += "; " + ", ".join(f"{n} = {getattr(opts, n)!r}" for n in OPTION_NAMES)
    doc = "\n * ".join(textwrap.wrap(doc, 90))
    values = [(n, getattr(defaults, n)) for n in d.param_names]
    values += [(n, getattr(opts, n)) for n in OPTION_NAMES]
    assigns = "\n".join(f"    params->{n} = HQ_R({_c_float(v)});" for n, v in values)
    copy = "\n".join(f"    vec[HQSYM_P_{n}] = params->{n};" for n in d.param_names)
    stamp = _comment([*ctx.head(), "The runtime rendered with the design's names and parameters "
                      "(template: hqsym/codegen/templates)."])  # fmt: skip
    header = (TEMPLATES / "runtime.h").read_text(encoding="utf-8")
    header = header.replace("@LAW_PARAM_FIELDS@", fields).replace("@DEFAULTS_DOC@", doc)
    defines = "\n".join(f"#define hqsym_{n} hqsym_{n}_f32" for n in RUNTIME_API)
    header = header.replace("@PRECISION_DEFINES@", defines)
    source = (TEMPLATES / "runtime.c").read_text(encoding="utf-8")
    source = source.replace("@PARAM_DEFAULTS@", assigns).replace("@LAW_PARAMS_COPY@", copy)
    leftover = re.findall(r"@[A-Z_]+@", header + source)
    if leftover:
        raise RuntimeError(f"runtime template markers left unfilled: {leftover}")
    p = ctx.prefix
    return [
        GeneratedFile(f"{p}_runtime.h", stamp + rename(header, p)),
        GeneratedFile(f"{p}_runtime.c", stamp + rename(source, p)),
    ]


def _cmake_manifest(ctx: _Context, names: list[str]) -> str:
    d = ctx.design
    lines = [f"# {ln}" for ln in ctx.head()]
    lines += [
        "# Read by hqsym's c_runtime/CMakeLists.txt (hqsym_add_design) to build this folder.",
        f'set(HQSYM_DESIGN_PREFIX "{d.prefix}")',
        f'set(HQSYM_DESIGN_HASH "{d.digest()}")',
        f"set(HQSYM_DESIGN_PRECISIONS {' '.join(d.precisions)})",
    ]
    for precision in d.precisions:
        _, suffix = VARIANTS[precision]
        files = [f"{d.prefix}_runtime.c"] + [f"{d.prefix}_{n}{suffix}.c" for n in names]
        lines.append(f"set(HQSYM_DESIGN_SOURCES_{precision} {' '.join(files)})")
    return "\n".join(lines) + "\n"


MANIFEST = "hqsym-manifest.json"
"""The manifest of a generated folder: generator, design hash, the options the folder was
generated with and the sha256 of every file written (``--check`` reuses the options)."""

OPTIONS: tuple[str, ...] = ("crazyflie", "crazyflie_config")
"""The generation options a manifest records."""


def read_options(out_dir: str | Path) -> dict[str, Any]:
    """The options recorded in ``out_dir``'s manifest: ``crazyflie`` (bool) and
    ``crazyflie_config`` (the tuned configuration's path relative to ``out_dir``, or None); the
    defaults when there is no manifest hqsym wrote."""
    path = Path(out_dir) / MANIFEST
    opts: dict[str, Any] = {"crazyflie": False, "crazyflie_config": None}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        recorded = data.get("options", {}) if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return opts
    if isinstance(recorded, dict):
        opts["crazyflie"] = recorded.get("crazyflie") is True
        cfg = recorded.get("crazyflie_config")
        opts["crazyflie_config"] = cfg if isinstance(cfg, str) and cfg else None
    return opts


def _manifest(ctx: _Context, files: list[GeneratedFile], options: dict[str, Any],
              fingerprints: dict[str, str]) -> str:  # fmt: skip
    data = {
        "generator": f"hqsym {__version__}",
        "casadi": CASADI_VERSION,
        "functions": fingerprints,
        "note": "written by hqsym generate -- DO NOT EDIT",
        "prefix": ctx.prefix,
        "design_hash": ctx.design.digest(),
        "options": {k: options.get(k) for k in OPTIONS},
        "files": {f.name: hashlib.sha256(f.text.encode("utf-8")).hexdigest()
                  for f in sorted(files, key=lambda f: f.name)},
    }  # fmt: skip
    return json.dumps(data, indent=1, sort_keys=False) + "\n"


def render(
    design: Design | ControllerSpec | None = None,
    out_dir: str | Path | None = None,
    crazyflie: bool = False,
    crazyflie_config: str | Path | None = None,
) -> list[GeneratedFile]:
    """All generated files of ``design`` (default: the paper's), in memory. ``out_dir`` is where
    they will live: the stamps name the design file relative to it. ``crazyflie`` adds the
    Crazyflie adapter under ``crazyflie/`` (:mod:`hqsym.codegen.crazyflie`; it needs the float32
    variant, else :class:`~hqsym.codegen.crazyflie.CrazyflieError`), with its default gains from
    ``crazyflie_config`` (a tuned configuration; relative paths are relative to ``out_dir``; the
    paper's design defaults to its committed tuned configuration). The last file is the manifest
    (:data:`MANIFEST`)."""
    d = as_design(design)
    ctx = _context(d, Path(out_dir) if out_dir is not None else None)
    for precision in d.precisions:  # the defaults become <prefix>_params_default in each one
        try:
            d.check_params(d.default_params(), precision)
        except ValueError as exc:
            raise GenerateError(f"design {d.prefix!r}: its defaults fail in {precision}: "
                                f"{exc}") from None  # fmt: skip
    if crazyflie and "float32" not in d.precisions:
        from hqsym.codegen.crazyflie import render_crazyflie

        render_crazyflie(d, "", rename)  # raises CrazyflieError with the reason
    built = [(fs, function_ir(fs.build(d))) for fs in function_specs(d)]
    plans = guard_plans(d, {fs.name: ir for fs, ir in built})
    p = d.prefix
    files = [GeneratedFile(f"{p}_layout.h", _layout_header(ctx))]
    for precision in d.precisions:
        real, suffix = VARIANTS[precision]
        sources = [(fs, _c_source(fs, ir, real, suffix, _stamp(fs, ctx, real, ir), p,
                                  plans.get(fs.name), _flat_nonzero(d, fs, ir)))
                   for fs, ir in built]  # fmt: skip
        header = _header(built, [src.n_locals for _, src in sources], ctx, real, suffix)
        files.append(GeneratedFile(_header_name(p, suffix), header))
        files += [GeneratedFile(f"{p}_{fs.name}{suffix}.c", src.text) for fs, src in sources]
    files += _runtime_files(ctx)
    files.append(
        GeneratedFile(f"{p}_sources.cmake", _cmake_manifest(ctx, [f.name for f, _ in built]))
    )
    cfg_rel: str | None = None
    if crazyflie:
        from hqsym.codegen.crazyflie import render_crazyflie, tuned_config

        base = Path(out_dir) if out_dir is not None else Path.cwd()
        cfg_path = None
        if crazyflie_config is not None:
            cfg_path = Path(crazyflie_config)
            cfg_path = cfg_path if cfg_path.is_absolute() else base / cfg_path
            cfg_rel = _rel(cfg_path, base)
        cfg = tuned_config(d, cfg_path)
        what = ("The Crazyflie adapter rendered with the design's names, parameters and "
                "defaults (template: hqsym/codegen/templates/crazyflie).")  # fmt: skip
        digest = "-"
        if cfg is not None and cfg.is_file():
            digest = hashlib.sha256(cfg.read_bytes()).hexdigest()[:16]

        def adapter_stamp(folder: str) -> str:
            """The adapter's stamp for a file in ``folder`` (paths relative to it)."""
            gains = "default gains: the design's own"
            if cfg is not None:
                shown = ("hqsym/tuned/crazyflie.toml (hqsym's tuned configuration)"
                         if crazyflie_config is None else _rel(cfg, base / folder))  # fmt: skip
                gains = f"default gains: {shown}, sha256 {digest}"
            return _comment([*_context(d, base, folder).head(), what, gains])

        files += [GeneratedFile(n, t) for n, t in render_crazyflie(d, adapter_stamp, rename, cfg)]
    options = {"crazyflie": crazyflie, "crazyflie_config": cfg_rel}
    fingerprints = {fs.name: _fingerprint(ir) for fs, ir in built}
    files.append(GeneratedFile(MANIFEST, _manifest(ctx, files, options, fingerprints)))
    return files


def _rel(path: Path, base: Path) -> str:
    """``path`` relative to ``base`` (posix): no absolute path enters a generated file."""
    return Path(os.path.relpath(path.resolve(), base.resolve())).as_posix()


def _options(
    out_dir: Path, crazyflie: bool | None, crazyflie_config: str | Path | None
) -> dict[str, Any]:
    """The options to render with: those given, else those the folder's manifest records (a
    recorded configuration is relative to the folder)."""
    recorded = read_options(out_dir)
    on = recorded["crazyflie"] if crazyflie is None else crazyflie
    cfg: str | Path | None = crazyflie_config
    if cfg is None and crazyflie is None:
        cfg = recorded["crazyflie_config"]
    elif cfg is not None and not Path(cfg).is_absolute():
        cfg = os.path.relpath(Path(cfg).resolve(), out_dir.resolve())  # given from the cwd
    on = bool(on or cfg is not None)  # a tuned configuration implies the adapter
    return {"crazyflie": on, "crazyflie_config": cfg if on else None}


class GenerateError(DesignError):
    """The output folder cannot be written or checked as asked (a symlink, a folder where a file
    belongs, ...); the message names the path, in one line."""


def _safe_target(out: Path, name: str) -> Path:
    """``out/name``, refusing a symlink or a non-regular file at it or at any folder between
    ``out`` (included) and it: a generated file is never written through a link or outside
    ``out``."""
    rel = Path(name)
    if rel.is_absolute() or ".." in rel.parts:
        raise GenerateError(f"{name}: not a path inside the output folder")
    path = out
    for part in (None, *rel.parts):
        if part is not None:
            path = path / part
        if path.is_symlink():
            raise GenerateError(f"{path}: a symbolic link; hqsym generate writes only regular "
                                "files inside --out (remove the link)")  # fmt: skip
        if path.exists():
            want_dir = path != out / rel
            if want_dir and not path.is_dir():
                raise GenerateError(f"{path}: not a folder; remove it to regenerate")
            if not want_dir and not path.is_file():
                raise GenerateError(f"{path}: not a regular file; remove it to regenerate")
    return out / rel


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it over ``path``: a reader
    sees the old file or the new one, never a part."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def folder_lock(out_dir: str | Path, shared: bool = False) -> Iterator[None]:
    """Hold an advisory lock (``flock``) on the folder ``out_dir`` itself for the block: exclusive
    for ``generate`` (a second generate into the same folder waits until the first has written
    its whole set and its manifest), shared for ``check`` (it never reads a half-written set).
    The lock is on the folder, not on a file in it: nothing is left behind, and a read-only
    folder can still be checked. A no-op where ``fcntl`` does not exist (Windows)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    fd = os.open(out_dir, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def generate(
    out_dir: str | Path,
    design: Design | ControllerSpec | None = None,
    crazyflie: bool | None = None,
    crazyflie_config: str | Path | None = None,
) -> list[Path]:
    """Write every generated file of ``design`` into ``out_dir``; returns the paths written.
    ``crazyflie=None`` keeps the options the folder's manifest records (off for a new folder);
    ``crazyflie_config`` (relative to the current folder) sets the adapter's tuned gains.
    Files the previous manifest lists that this design no longer emits (another design's, or the
    ``crazyflie/`` adapter when it is switched off) are removed when they are unchanged, and so
    are the folders that leaves empty. Every file is written atomically; a symlink or a
    non-regular file in the way raises :class:`GenerateError` before anything is written.

    The whole of it (reading the recorded options, rendering, writing, removing) runs under
    :func:`folder_lock`: generates into one folder at once run one after the other, so the folder
    always ends as one run's complete set, consistent with that run's manifest."""
    out = Path(out_dir)
    _safe_target(out, MANIFEST)  # out itself: no link, no file where the folder belongs
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        files = render(design, out, **_options(out, crazyflie, crazyflie_config))
        targets = [_safe_target(out, f.name) for f in files]  # every check before any write
        old = _recorded_files(out)
        paths = []
        for f, path in zip(files, targets, strict=True):
            path.parent.mkdir(parents=True, exist_ok=True)
            _write_atomic(path, f.text.encode("utf-8"))
            paths.append(path)
        names = {f.name for f in files}
        for name, digest in old.items():
            path = out / name
            if name not in names and path.is_file() and not path.is_symlink():
                if hashlib.sha256(path.read_bytes()).hexdigest() == digest:
                    path.unlink()
                    _remove_empty_parents(out, path.parent)
        for path in _unlisted_adapter_files(out, as_design(design), names):
            path.unlink()
            _remove_empty_parents(out, path.parent)
    return paths


_STAMPED_BUILD_FILES = ("Makefile", "Kbuild", "app-config", ".gitignore")
"""The app folder's build files, stamped with '#' lines (:mod:`hqsym.codegen.crazyflie`)."""


def _unlisted_adapter_files(out: Path, design: Design, names: set[str]) -> list[Path]:
    """Files under ``out/crazyflie`` stamped by hqsym for ``design`` (its hash in the stamp: the
    adapter's C, the app folder's Makefile, Kbuild, app-config) that this run does not write and
    no manifest lists (left by an interrupted run, or by the race of two generates before
    :func:`folder_lock`): ``--check`` calls them stale, so ``generate`` removes them, whatever the
    options, and the folder ends consistent with its manifest."""
    cf = out / "crazyflie"
    if not cf.is_dir() or cf.is_symlink():
        return []
    mark = f"design hash: {design.digest()}".encode()
    found = []
    for path in sorted(cf.rglob("*")):
        if (
            (path.suffix in (".c", ".h", ".cmake") or path.name in _STAMPED_BUILD_FILES)
            and path.is_file()
            and not path.is_symlink()
            and path.relative_to(out).as_posix() not in names
            and not _copied_by_make_sources(out, path)
            and is_generated_file(path)
        ):
            with path.open("rb") as fh:
                if mark in fh.read(4000):
                    found.append(path)
    return found


def _remove_empty_parents(out: Path, folder: Path) -> None:
    """Remove ``folder`` and its parents up to (not including) ``out`` while they are empty."""
    while folder != out and out in folder.parents:
        try:
            folder.rmdir()
        except OSError:  # not empty (or not ours to remove): stop
            return
        folder = folder.parent


def folder_problems(
    out_dir: str | Path, design: Design | ControllerSpec | None = None
) -> list[str]:
    """What is wrong with a generated folder, by its manifest alone (no regeneration): a missing
    or foreign manifest, another design's hash, a listed file missing, truncated or changed (its
    sha256). Empty when every file is what ``generate`` wrote."""
    out = Path(out_dir)
    d = as_design(design)
    try:
        data = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return [f"{out / MANIFEST}: missing or unreadable"]
    if not isinstance(data, dict) or not isinstance(data.get("files"), dict):
        return [f"{out / MANIFEST}: not a manifest hqsym wrote"]
    problems = []
    if data.get("design_hash") != d.digest():
        problems.append(f"{out}: generated for design hash {data.get('design_hash')!r}, not "
                        f"{d.digest()!r}")  # fmt: skip
    for name, digest in sorted(_recorded_files(out).items()):
        path = out / name
        if path.is_symlink() or not path.is_file():
            problems.append(f"{path}: missing")
        elif hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            problems.append(f"{path}: changed since it was generated (sha256 mismatch)")
    return problems


def _recorded_files(out: Path) -> dict[str, str]:
    try:
        data = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
        files = data.get("files", {}) if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}
    return {str(k): str(v) for k, v in files.items() if isinstance(v, str)
            and ".." not in Path(str(k)).parts and not Path(str(k)).is_absolute()}  # fmt: skip


def is_generated_file(path: Path) -> bool:
    """A file that ``hqsym generate`` wrote (its stamp says so)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(400)
    except OSError:
        return False
    return b"-- DO NOT EDIT." in head and b"generated by hqsym" in head


def check(
    out_dir: str | Path,
    design: Design | ControllerSpec | None = None,
    crazyflie: bool | None = None,
    crazyflie_config: str | Path | None = None,
    notes: list[str] | None = None,
) -> str:
    """Regenerate in memory; return a unified diff against ``out_dir`` ('' when fresh).

    ``crazyflie=None`` reuses the option the folder's manifest records. Files in ``out_dir``
    (and its ``crazyflie/`` folder) that hqsym generated (stamped) but would not write now are
    reported as stale too, and so are ``.c``/``.h`` files carrying the design's prefix. Raises
    :class:`FileNotFoundError` when ``out_dir`` does not exist.

    Under another CasADi than the one the manifest records, a function whose canonical IR that
    CasADi builds otherwise (the manifest keeps each function's fingerprint) cannot be
    reproduced: its files, and the manifest's entries for them and for the version, are checked
    against the manifest's sha256 only, and ``notes`` (when given) receives the explanation:
    which functions, both fingerprints, and that their graphs differ
    (:mod:`hqsym.symbolic.canonical`).
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise FileNotFoundError(f"{out_dir}: no such folder (nothing generated there yet)")
    with folder_lock(out, shared=True):  # never against a generate half-way through
        return _check(out, str(out_dir), as_design(design), crazyflie, crazyflie_config,
                      notes if notes is not None else [])  # fmt: skip


def _check(
    out: Path,
    shown: str,
    d: Design,
    crazyflie: bool | None,
    crazyflie_config: str | Path | None,
    notes: list[str],
) -> str:
    """:func:`check`'s work, under the folder's lock (``shown``: the folder as the caller named
    it, for the diff's headers; ``notes``: :func:`check`'s)."""
    fresh = {f.name: f.text for f in render(d, out, **_options(out, crazyflie, crazyflie_config))}
    exempt = _other_casadi(out, fresh, d, notes)
    names = set(fresh)
    for p in [*out.iterdir(), *((out / "crazyflie").rglob("*") if (out / "crazyflie").is_dir()
                                else [])]:  # fmt: skip
        if (
            p.is_file()
            and p.suffix in (".c", ".h", ".cmake")
            and (p.name.startswith(d.prefix + "_") or is_generated_file(p))
            and not _copied_by_make_sources(out, p)
        ):
            names.add(p.relative_to(out).as_posix())
    names |= set(_recorded_files(out))
    diff: list[str] = []
    for name in sorted(names - exempt):
        path = out / name
        if path.is_symlink() or (path.exists() and not path.is_file()):
            raise GenerateError(f"{path}: not a regular file (a folder or a link where hqsym "
                                "generates a file); remove it and regenerate")  # fmt: skip
        old = path.read_text(encoding="utf-8", errors="replace") if path.exists() else ""
        new = fresh.get(name, "")
        if old != new:
            diff += difflib.unified_diff(
                old.splitlines(keepends=True),
                new.splitlines(keepends=True),
                fromfile=f"{shown}/{name} (committed)",
                tofile=f"{shown}/{name} (regenerated)",
            )
    return "".join(diff)


def _other_casadi(out: Path, fresh: dict[str, str], d: Design, notes: list[str]) -> set[str]:
    """The files :func:`check` cannot reproduce under this CasADi (its doc), which are unchanged
    since they were generated; the explanation appended to ``notes``."""
    try:
        recorded = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return set()
    if not isinstance(recorded, dict) or recorded.get("casadi") in (None, CASADI_VERSION):
        return set()
    new = json.loads(fresh[MANIFEST])
    found = recorded.get("functions")
    old_fps: dict[str, Any] = found if isinstance(found, dict) else {}
    differing = sorted(n for n, fp in new["functions"].items() if old_fps.get(n) not in (None, fp))
    if not differing:
        return set()
    digests = _recorded_files(out)
    exempt = set()
    for n in differing:
        for precision in d.precisions:
            name = f"{d.prefix}_{n}{VARIANTS[precision][1]}.c"
            path = out / name
            if (
                path.is_file()
                and not path.is_symlink()
                and hashlib.sha256(path.read_bytes()).hexdigest() == digests.get(name)
            ):
                exempt.add(name)  # fmt: skip
    marks = [m for n in differing for m in (n, n.upper())]
    for name, text in fresh.items():  # the headers: only the lines of those functions differ
        path = out / name
        if (
            name.endswith(".h")
            and path.is_file()
            and not path.is_symlink()
            and (hashlib.sha256(path.read_bytes()).hexdigest() == digests.get(name))
        ):
            old = path.read_text(encoding="utf-8").split("\n")
            lines = text.split("\n")
            changed = [a for a, b in zip(old, lines, strict=False) if a != b]
            if (
                len(old) == len(lines)
                and changed
                and all(any(m in a for m in marks) for a in changed)
            ):
                exempt.add(name)  # fmt: skip
    masked = dict(new)
    masked["casadi"] = recorded["casadi"]
    masked["functions"] = {**new["functions"], **{n: old_fps[n] for n in differing}}
    masked["files"] = {**new["files"], **{n: digests[n] for n in exempt if n in digests}}
    if json.dumps(masked, indent=1) + "\n" == (out / MANIFEST).read_text(encoding="utf-8"):
        exempt.add(MANIFEST)
    shown = ", ".join(f"{n} (canonical IR {new['functions'][n]} here, {old_fps[n]} recorded)"
                      for n in differing)  # fmt: skip
    notes.append(
        f"{out} was generated with CasADi {recorded['casadi']}; this is CasADi {CASADI_VERSION}, "
        f"which builds another graph for {shown}: not an exact rewrite of the recorded one "
        "(hqsym.symbolic.canonical), so their files cannot be reproduced here and are "
        "checked against the manifest's sha256 only (the headers but for those functions' "
        f"lines): {', '.join(sorted(exempt)) or 'none'} unchanged since generated. Every other "
        "file is regenerated and compared."
    )
    return exempt


def _copied_by_make_sources(out: Path, path: Path) -> bool:
    """A copy ``make sources`` put into an app folder's ``src/`` (ignored by its .gitignore)."""
    parts = path.relative_to(out).parts
    return (len(parts) >= 4 and parts[0] == "crazyflie" and parts[1].startswith("app_")
            and parts[2] == "src" and not path.name.endswith("_app.c")
            and "Kbuild" not in path.name)  # fmt: skip

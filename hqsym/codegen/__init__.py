"""Code generation: a design's controller as stamped, reproducible C in the user's folder.

One :class:`FunctionSpec` per generated function (SymForce style). Each is emitted in the design's
precisions, ``double`` and a really-single-precision ``float`` variant
(:mod:`hqsym.codegen.lowering`), with the design's names (``<prefix>_control_law`` /
``<prefix>_control_law_f32``), and a "do not edit" stamp carrying the hqsym and CasADi versions,
the design hash, the design file (relative to the output folder, with its content hash), the
input/output and parameter layout with units and the operation count. CasADi's runtime
boilerplate is not emitted: each file has exactly one entry point. Each body is CasADi's statements,
reordered with the loads and constants written in (:mod:`hqsym.codegen.schedule`: the same
operations, bit for bit); the law's flat entry, which the runtime's update calls, evaluates ``tanh``
with hqsym's own inline function (:mod:`hqsym.codegen.tanh`, within 1 ulp; see
:func:`_uses_hq_tanh` for which functions keep libm's).

Beside the generated functions the folder receives the runtime rendered with the design's names
and parameters (``<prefix>_runtime.h`` / ``.c``, from :mod:`hqsym.codegen.templates`), the
generated parameter rule ``<prefix>_params_valid`` and a CMake manifest
(``<prefix>_sources.cmake``), so the folder builds on its own.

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
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from hqsym import __version__
from hqsym.codegen.lowering import HELPERS, lower_to_float32
from hqsym.codegen.schedule import schedule_body
from hqsym.codegen.tanh import TANH_NAME, tanh_source
from hqsym.designs.design import Design, DesignError, default_design
from hqsym.symbolic.controller import (
    MEAS_LAYOUT,
    RUNTIME_LAW_OUTPUTS,
    STATE_LAYOUT,
    ControllerSpec,
)
from hqsym.symbolic.params import PARAM_DOCS
from hqsym.symbolic.plant import PLANT_LAYOUT, plant_step_function
from hqsym.symbolic.reference import REF_LAYOUT

__all__ = [
    "FunctionSpec",
    "GENERATED_FUNCTIONS",
    "GenerateError",
    "GeneratedFile",
    "MANIFEST",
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
"""The CasADi version the code is generated with (pinned in pyproject.toml)."""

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


_OP_NAMES: dict[int, str] = {
    getattr(ca, a): a[3:].lower() for a in dir(ca) if a.startswith("OP_") and a.isupper()
}


def operation_counts(F: ca.Function) -> Counter[str]:
    """Arithmetic operations of an SX function by kind (inputs, outputs, constants excluded)."""
    skip = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER}
    ops: Counter[str] = Counter()
    for k in range(F.n_instructions()):
        op = F.instruction_id(k)
        if op not in skip:
            ops[_OP_NAMES.get(op, str(op))] += 1
    return ops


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
            f"generated by hqsym {__version__} with CasADi {CASADI_VERSION} -- DO NOT EDIT.",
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


def _stamp(fs: FunctionSpec, ctx: _Context, real: str, F: ca.Function) -> str:
    ops = operation_counts(F)
    total = sum(ops.values())
    detail = ", ".join(f"{k} {v}" for k, v in sorted(ops.items(), key=lambda kv: (-kv[1], kv[0])))
    lines = [
        *ctx.head(),
        f"function: {ctx.prefix}_{fs.name} ({real}): {fs.summary}",
        f"operations: {total} ({detail})",
        "inputs (every arg[i] must point to its full vector):",
    ]
    for i, (name, layout) in enumerate(fs.inputs):
        lines.append(f"  arg[{i}] {name}[{F.numel_in(i)}]: {_layout_text(layout)}")
    lines.append("outputs (every res[i] must point to its full vector):")
    for i, (name, layout) in enumerate(fs.outputs):
        lines.append(f"  res[{i}] {name}[{F.numel_out(i)}]: {_layout_text(layout)}")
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


def _casadi_body(F: ca.Function) -> str:
    cg = ca.CodeGenerator("hqsym_tmp", {"casadi_int": "int32_t", "with_header": False})
    cg.add(F)
    src = cg.dump()
    start = src.index("static int casadi_f0(")
    end = src.index("\n}\n", start) + 3
    return src[start:end]


_NULL_READ = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
"""CasADi's read of an input that may be NULL (then 0); hqsym's entries require every input."""
_NULL_WRITE = re.compile(r"if \(res\[(\d+)\]!=0\) ")
"""CasADi's test before writing an output that may be NULL; hqsym's entries require every one."""

_BODY_SIGNATURE = re.compile(
    r"static int casadi_f0\(const casadi_real\*\* arg, casadi_real\*\* res, "
    r"casadi_int\* iw, casadi_real\* w, int mem\) \{"
)


MU_MIN_LITERAL = re.search(
    r"^#define HQSYM_MU_MIN (\S+)$",
    (Path(__file__).parent / "templates" / "runtime.h").read_text(encoding="utf-8"),
    re.MULTILINE,
)
"""``HQSYM_MU_MIN`` of the runtime template: the law's own early return uses the same literal."""
U2_MIN = "1.0e-4"
"""The early return of the flat law below ``|u_t/|mu||^2 = 2 (1 + c)`` = this (hqsym.controller's
``u2``): implied by the runtime's rejection (docs/runtime.md, "the singular set first"): ``1 + c <=
U2_MIN / 2 = 5e-5`` (plus the rounding, below 1e-6), below ``HQSYM_ONE_PLUS_C_MIN``."""
UT_BOUND = "4."
"""The bound each component of ``u_t/|mu| = [1 + c, a x b]`` is clamped to: the law guarantees
``|.| <= 2`` (``|a| = |b| = 1``, plus the rounding), so the clamp is never active where the law is
evaluated on unit quaternions; it makes the bound visible to an interval analysis."""
_SQRT_STMT = re.compile(r"^  (a\d+)=sqrt\((a\d+)\);$")
_ASSIGN = re.compile(r"^  (a\d+)=(.+);$")


def _reads(line: str, var: str) -> bool:
    """Whether the statement ``line`` reads ``var`` on its right-hand side."""
    lhs, eq, rhs = line.partition("=")
    return bool(eq) and re.search(rf"\b{var}\b", rhs) is not None


def _first_reader(lines: list[str], var: str, after: int = 0) -> int:
    """The first statement at or after ``after`` that reads ``var``."""
    for i in range(after, len(lines)):
        if _reads(lines[i], var):
            return i
    raise RuntimeError(f"{var} is never read")


def _definition(lines: list[str], var: str, before: int) -> int:
    """The last statement before line ``before`` that assigns ``var`` (-1 if none)."""
    for i in range(before - 1, -1, -1):
        if lines[i].startswith(f"  {var}="):
            return i
    return -1


def _square_terms(lines: list[str], var: str, before: int) -> list[tuple[str, int]] | None:
    """``(x, line)`` of each term ``casadi_sq(x)`` (``x`` a local) when the value of ``var`` at
    line ``before`` is a sum of such squares (a tree of ``+``), else ``None``."""
    i = _definition(lines, var, before)
    m = _ASSIGN.match(lines[i]) if i >= 0 else None
    if m is None:
        return None
    rhs = m.group(2)
    if sq := re.fullmatch(r"casadi_sq\((a\d+)\)", rhs):
        return [(sq.group(1), i)]
    if add := re.fullmatch(r"\((a\d+)\+(a\d+)\)", rhs):
        left, right = (_square_terms(lines, v, i) for v in add.groups())
        return None if left is None or right is None else left + right
    return None


def _singular_guards(body: str, name: str, singular: str, mu_store: str | None = None) -> str:
    """The law returns (``singular``: the statements that set its outputs and return) before it
    divides on the singular set, when it has the paper's form (hqsym.controller):

    * ``|mu| <= HQSYM_MU_MIN`` before the first use of ``|mu|`` (the local stored by the statement
      ``mu_store``, the law's ``mu_norm``; without it, the one ``sqrt`` of three squares that
      divides);
    * ``|u_t/|mu||^2 = 2 (1 + c) <= U2_MIN`` before the first use of that sum (the one ``sqrt``
      of four squares, each of a quotient by ``|mu|``);

    and each component of ``u_t/|mu|`` is clamped to ``[-UT_BOUND, UT_BOUND]`` where it is
    computed (never active: docs/runtime.md, lever C). Each guard is one compare, on a value the
    law computes anyway. The runtime's update rejects every step these return on (law_guards:
    ``HQSYM_ERR_SINGULAR``), so no status changes (tests/test_singular_guards.py)."""
    if MU_MIN_LITERAL is None:
        raise RuntimeError("templates/runtime.h: no HQSYM_MU_MIN")
    lines = body.split("\n")
    sqrts = [(i, m.group(1), m.group(2)) for i, ln in enumerate(lines)
             if (m := _SQRT_STMT.match(ln))]  # fmt: skip
    terms = {i: _square_terms(lines, arg, i) for i, _, arg in sqrts}
    mu_at: int | None = None
    mu: str | None = None
    if mu_store is not None:
        i_store = lines.index(mu_store)
        mu = mu_store.split("=")[1].rstrip(";")
        mu_at = _definition(lines, mu, i_store)
        if not _SQRT_STMT.match(lines[mu_at]):
            raise RuntimeError(f"{name}: mu_norm is not a sqrt")
    else:
        norms = [(i, lhs) for i, lhs, _ in sqrts if (t := terms[i]) is not None and len(t) == 3
                 and any(re.search(rf"/{lhs}\);$", ln) for ln in lines[i:])]  # fmt: skip
        if len(norms) == 1:
            mu_at, mu = norms[0]
    ret = singular + "\n  }"
    before: dict[int, str] = {}
    after: dict[int, str] = {}
    if mu is not None and mu_at is not None:
        first = _first_reader(lines, mu, mu_at + 1)
        before[first] = (f"  if (!({mu} > {MU_MIN_LITERAL.group(1)})) {{ "
                         "/* |mu| <= HQSYM_MU_MIN */\n" + ret)  # fmt: skip
    # |u_t/|mu||^2: the one sum of four squares under a sqrt, each of a quotient by |mu|
    fours = [(i, arg) for i, _, arg in sqrts if (t := terms[i]) is not None and len(t) == 4
             and mu is not None and all(re.match(rf"^  {x}=\(a\d+/{mu}\);$",
                                                 lines[_definition(lines, x, at)])
                                        for x, at in t)]  # fmt: skip
    if mu is not None and len(fours) == 1:
        i_sqrt, u2 = fours[0]
        at_u2 = _first_reader(lines, u2, _definition(lines, u2, i_sqrt) + 1)
        before[at_u2] = (
            f"  if (!({u2} > {U2_MIN})) {{ /* |u_t/|mu||^2 = 2 (1 + c): the runtime rejects "
            "(1 + c < HQSYM_ONE_PLUS_C_MIN) */\n" + ret
        )
        for x, at_sq in terms[i_sqrt] or []:
            d = _definition(lines, x, at_sq)
            after[d] = (f"  if ({x} > {UT_BOUND}) {{ /* never: u_t/|mu| is within [-2, 2] */\n"
                        f"    {x} = {UT_BOUND};\n  }}\n"
                        f"  if ({x} < -{UT_BOUND}) {{\n    {x} = -{UT_BOUND};\n  }}")  # fmt: skip
    out = []
    for i, ln in enumerate(lines):
        if i in before:
            out.append(before[i])
        out.append(ln)
        if i in after:
            out.append(after[i])
    return "\n".join(out)


_SINGULAR_HELPER = (
    "\n/* the singular set (docs/runtime.md): every output 0, so that update's law_guards "
    "rejects\n * with HQSYM_ERR_SINGULAR (1 + c = 0) */\n"
    "static int hq_singular(casadi_real* out) {{\n  int i;\n"
    "  for (i = 0; i < {n_out}; ++i) {{\n    out[i] = 0.;\n  }}\n  return 1;\n}}\n"
)


_DECLARATIONS = re.compile(r"^(\s*)casadi_real (a\d+(?:, a\d+)+);\n", re.MULTILINE)
_STATEMENT = re.compile(r"^(\s*a\d+=)\((.*)\);$", re.MULTILINE)
_INT_BRANCH = re.compile(r"(?<=[?:])(-?\d+)(?=:|$)")
_BOOLEAN_OP = re.compile(r"<=|>=|==|!=|&&|\|\||<|>|^!")


def _boolean_values(body: str) -> str:
    """MISRA C:2012 rule 10.3 in CasADi's statements, the same values: a comparison or a
    logical operation stored in a floating temporary is written ``((c) ? 1. : 0.)`` (C gives
    the int 0 or 1, converted), and an integer branch of ``c?x:0`` a floating literal."""

    def fix(m: re.Match[str]) -> str:
        lhs, expr = m.group(1), m.group(2)
        if "?" in expr:
            return f"{lhs}({_INT_BRANCH.sub(lambda b: b.group(1) + '.', expr)});"
        if _BOOLEAN_OP.search(expr):
            return f"{lhs}(({expr}) ? 1. : 0.);"
        return m.group(0)

    return _STATEMENT.sub(fix, body)


def _uses_hq_tanh(name: str, real: str, flat_body: bool) -> bool:
    """Whether a body calls hqsym's inline tanh (:mod:`hqsym.codegen.tanh`) or libm's: never the
    parameter rules (Python replays them with the C library's functions, bit for bit); in float32
    every other function; in double only the flat entry the runtime's update calls, so that the
    double evaluation entries (``hqsym eval``, ``hqsym_law_eval``, the diagnostics) stay
    bit-identical to CasADi's evaluation of the symbolic model, which calls libm."""
    if name in LIBM_TANH_FUNCTIONS:
        return False
    return real == "float" or flat_body


def _c_source(
    fs: FunctionSpec, F: ca.Function, real: str, suffix: str, stamp: str, prefix: str
) -> str:
    body = _casadi_body(F)
    if re.search(r"\b(w|iw)\[", body) or F.sz_iw() > 0:
        raise RuntimeError(f"{fs.name}: generated body uses a work vector; not supported")
    sym = f"{prefix}_{fs.name}{suffix}"
    body, n = _BODY_SIGNATURE.subn(
        f"static int {sym}_body(const casadi_real* const* arg, casadi_real* const* res) {{", body
    )
    if n != 1:
        raise RuntimeError(f"{fs.name}: unexpected CasADi body signature")
    # one test and branch less per input read and per output write
    body = _NULL_WRITE.sub("", _NULL_READ.sub(r"arg[\1][\2]", body))
    if SCHEDULE:  # the same statements, in an order with short live ranges (schedule.py)
        body = schedule_body(body)
    body = _DECLARATIONS.sub(  # one declaration a line (MISRA C:2012 rule 12.3)
        lambda m: "".join(f"{m.group(1)}casadi_real {v};\n" for v in m.group(2).split(", ")), body
    )
    has_tanh = re.search(r"\btanh\(", body) is not None
    flat = fs.name in FLAT_FUNCTIONS
    bodies: list[tuple[str, bool]] = []  # (text, calls hq_tanh)
    # the pointer-table entry always has a body of its own (the evaluation entries: libm's tanh in
    # double, where the flat one has hqsym's, and no early return on the singular set)
    if fs.name == "jump_test":  # on the singular set, where update rejects the step: no jump
        no_jump = "    res[0][0]=0.;\n    res[1][0]=0.;\n    return 1;"
        body = _singular_guards(body, fs.name, no_jump)
    # MISRA 10.3 (_boolean_values) but in update's flat law: +1 % instructions there
    bodies.append((_boolean_values(body), has_tanh and _uses_hq_tanh(fs.name, real, False)))
    if flat:  # one body, with a pointer per input and one output array: fewer live pointers
        offsets = np.cumsum([0] + [F.numel_out(i) for i in range(F.n_out())]).tolist()
        names = [n for n, _ in fs.inputs]
        fb = body.replace(
            f"static int {sym}_body(const casadi_real* const* arg, casadi_real* const* res) {{",
            f"static int {sym}_flat_body("
            + ", ".join(f"const casadi_real* {n}" for n in names)
            + ", casadi_real* out) {",
        )
        fb = re.sub(r"\barg\[(\d+)\]\[", lambda m: f"{names[int(m.group(1))]}[", fb)
        fb = re.sub(r"\bres\[(\d+)\]\[(\d+)\]",
                    lambda m: f"out[{offsets[int(m.group(1))] + int(m.group(2))}]",
                    fb)  # fmt: skip
        if re.search(r"\b(arg|res)\[", fb):
            raise RuntimeError(f"{fs.name}: a pointer-table access left in the flat body")
        names_out = [F.name_out(i) for i in range(F.n_out())]
        if "mu_norm" in names_out:
            store = re.findall(rf"^  out\[{offsets[names_out.index('mu_norm')]}\]=a\d+;$", fb,
                               re.MULTILINE)  # fmt: skip
            if len(store) != 1:
                raise RuntimeError(f"{fs.name}: mu_norm is not stored once in the flat body")
            guarded = _singular_guards(fb, fs.name, "    return hq_singular(out);", store[0])
            if guarded != fb:
                fb = _SINGULAR_HELPER.format(n_out=offsets[-1]) + guarded
        bodies.append((fb, has_tanh and _uses_hq_tanh(fs.name, real, True)))
    text = "".join(b for b, _ in bodies)
    helpers = sorted(set(re.findall(r"\bcasadi_(sq|sign|fabs|fmin|fmax)\(", text)))
    unknown = set(re.findall(r"\bcasadi_(\w+)\(", text)) - set(helpers)
    if unknown:
        raise RuntimeError(f"{fs.name}: CasADi helpers without a lowering: {sorted(unknown)}")
    helper_src = "".join(HELPERS[real][h] for h in helpers)
    out_bodies = []
    for b, fast in bodies:
        if fast:  # hqsym's tanh: no libm call (and no spills around one) in the law
            b = re.sub(r"\btanh\(", f"{TANH_NAME}(", b)
        if real == "float":
            b = lower_to_float32(b)
        out_bodies.append(b.replace("casadi_real", real))
    if real == "float":
        helper_src = lower_to_float32(helper_src)
    helper_src = helper_src.replace("casadi_real", real)
    if any(fast for _, fast in bodies):
        helper_src += tanh_source(real)
    if flat:
        fsym = f"{prefix}_{fs.name}_flat{suffix}"
        params = ", ".join(f"const {real}* {n}" for n in names)
        entries = (f"\nint {fsym}({params}, {real}* out) {{\n"
                   f"  return {sym}_flat_body({', '.join(names)}, out);\n}}\n")  # fmt: skip
        entries += (f"\nint {sym}(const {real}* const* arg, {real}* const* res) {{\n"
                    f"  return {sym}_body(arg, res);\n}}\n")  # fmt: skip
        includes = "\n#include <math.h>\n#include <string.h>\n\n"
    else:
        entries = (f"\nint {sym}(const {real}* const* arg, {real}* const* res) {{\n"
                   f"  return {sym}_body(arg, res);\n}}\n")  # fmt: skip
        includes = "\n#include <math.h>\n\n"
    return (
        stamp
        + f'\n#include "{_header_name(prefix, suffix)}"\n'
        + includes
        + helper_src
        + ("\n" if helper_src else "")
        + "\n".join(out_bodies)
        + entries
    )


FLAT_FUNCTIONS: tuple[str, ...] = ("control_law",)
"""Generated functions that also get ``<prefix>_<name>_flat[_f32](in..., out)``: one pointer per
input and the outputs concatenated (what the runtime calls: no pointer tables to fill, and fewer
live pointers in the body); ``<prefix>_<name>`` copies from it into ``res`` (in double it has a
body of its own, with libm's tanh: see :func:`_uses_hq_tanh`)."""


SCHEDULE = True
"""Reorder every generated body for short live ranges (:mod:`hqsym.codegen.schedule`); the tests
turn it off to compare against CasADi's order."""

LIBM_TANH_FUNCTIONS: tuple[str, ...] = ("params_valid",)
"""Generated functions that always keep libm's ``tanh``: the parameter rules, which Python's
``Design.check_params`` replays with the C library's functions and must agree with bit for bit
(on a rule's boundary). See :func:`_uses_hq_tanh` for the others."""


def _header_name(prefix: str, suffix: str) -> str:
    return f"{prefix}_generated{suffix}.h"


def _header(fns: list[tuple[FunctionSpec, ca.Function]], ctx: _Context, real: str,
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
    for fs, F in fns:
        name = f"{ctx.prefix}_{fs.name}{suffix}"
        up = name.upper()
        out.append(_comment([f"{name}: {fs.summary}"]).rstrip("\n"))
        out.append(f"#define {up}_N_IN {F.n_in()}")
        out.append(f"#define {up}_N_OUT {F.n_out()}")
        for i in range(F.n_in()):
            out.append(f"#define {up}_IN_{fs.inputs[i][0].upper()}_SIZE {F.numel_in(i)}")
        for i in range(F.n_out()):
            out.append(f"#define {up}_OUT_{fs.outputs[i][0].upper()}_SIZE {F.numel_out(i)}")
        out.append(f"#define {up}_SZ_W 0 /* no work vector: the body uses {F.sz_w()} locals */")
        out.append(f"#define {up}_OPERATIONS {sum(operation_counts(F).values())}")
        out.append(f"int {name}(const {real}* const* arg, {real}* const* res);")
        if fs.name in FLAT_FUNCTIONS:
            flat = f"{ctx.prefix}_{fs.name}_flat{suffix}"
            n_out = sum(F.numel_out(i) for i in range(F.n_out()))
            args = ", ".join(f"const {real}* {n}" for n, _ in fs.inputs)
            tanh_note = (" with hqsym's inline tanh (within 1 ulp; the entry above calls "
                         "libm's, as CasADi)" if real == "double" else "")  # fmt: skip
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
        f'#define {up}_CASADI_VERSION "{CASADI_VERSION}"',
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


def _manifest(ctx: _Context, files: list[GeneratedFile], options: dict[str, Any]) -> str:
    data = {
        "generator": f"hqsym {__version__}",
        "casadi": CASADI_VERSION,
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
    built = [(fs, fs.build(d)) for fs in function_specs(d)]
    p = d.prefix
    files = [GeneratedFile(f"{p}_layout.h", _layout_header(ctx))]
    for precision in d.precisions:
        real, suffix = VARIANTS[precision]
        files.append(GeneratedFile(_header_name(p, suffix), _header(built, ctx, real, suffix)))
        for fs, F in built:
            stamp = _stamp(fs, ctx, real, F)
            files.append(
                GeneratedFile(
                    f"{p}_{fs.name}{suffix}.c", _c_source(fs, F, real, suffix, stamp, p)
                )  # fmt: skip
            )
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
    files.append(GeneratedFile(MANIFEST, _manifest(ctx, files, options)))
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
) -> str:
    """Regenerate in memory; return a unified diff against ``out_dir`` ('' when fresh).

    ``crazyflie=None`` reuses the option the folder's manifest records. Files in ``out_dir``
    (and its ``crazyflie/`` folder) that hqsym generated (stamped) but would not write now are
    reported as stale too, and so are ``.c``/``.h`` files carrying the design's prefix. Raises
    :class:`FileNotFoundError` when ``out_dir`` does not exist.
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise FileNotFoundError(f"{out_dir}: no such folder (nothing generated there yet)")
    with folder_lock(out, shared=True):  # never against a generate half-way through
        return _check(out, str(out_dir), as_design(design), crazyflie, crazyflie_config)


def _check(
    out: Path,
    shown: str,
    d: Design,
    crazyflie: bool | None,
    crazyflie_config: str | Path | None,
) -> str:
    """:func:`check`'s work, under the folder's lock (``shown``: the folder as the caller named
    it, for the diff's headers)."""
    fresh = {f.name: f.text for f in render(d, out, **_options(out, crazyflie, crazyflie_config))}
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
    for name in sorted(names):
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


def _copied_by_make_sources(out: Path, path: Path) -> bool:
    """A copy ``make sources`` put into an app folder's ``src/`` (ignored by its .gitignore)."""
    parts = path.relative_to(out).parts
    return (len(parts) >= 4 and parts[0] == "crazyflie" and parts[1].startswith("app_")
            and parts[2] == "src" and not path.name.endswith("_app.c")
            and "Kbuild" not in path.name)  # fmt: skip

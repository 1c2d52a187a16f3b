"""Code generation: the CasADi controller as committed, stamped, reproducible C.

One :class:`FunctionSpec` per generated function (SymForce style). Each is emitted in a ``double``
and a really-single-precision ``float`` variant (:mod:`hqsym.codegen.lowering`), with a stable
symbol name (``hqsym_control_law`` / ``hqsym_control_law_f32``), a "do not edit" stamp carrying the
hqsym and CasADi versions, the specification hash, the input/output and parameter layout with units
and the operation count. CasADi's runtime boilerplate (memory management, sparsity and name
queries, version symbols) is not emitted: each file has exactly one entry point.

``generate(out_dir)`` writes the files; ``check(out_dir)`` regenerates into a temporary folder and
returns a unified diff of anything stale (``hqsym generate --check``).
"""

from __future__ import annotations

import difflib
import re
import tempfile
import textwrap
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from hqsym import __version__
from hqsym.codegen.lowering import HELPERS, lower_to_float32
from hqsym.controller import (
    GUARD_OUTPUTS,
    LAW_OUTPUTS,
    MEAS_LAYOUT,
    STATE_LAYOUT,
    ControllerSpec,
    build_controller,
)
from hqsym.params import PARAM_NAMES, PARAM_UNITS
from hqsym.plant import PLANT_LAYOUT, plant_step_function
from hqsym.reference import REF_LAYOUT

__all__ = [
    "FunctionSpec",
    "GeneratedFile",
    "check",
    "function_specs",
    "generate",
    "operation_counts",
    "render",
]

Layout = tuple[tuple[str, int, str], ...]

CASADI_VERSION: str = str(ca.CasadiMeta.version())
"""The CasADi version the code is generated with (pinned in pyproject.toml)."""

PARAMS_LAYOUT: Layout = tuple((n, 1, PARAM_UNITS[n]) for n in PARAM_NAMES)
VARIANTS: tuple[tuple[str, str], ...] = (("double", ""), ("float", "_f32"))
"""(C real type, symbol suffix) of the two variants."""


@dataclass(frozen=True)
class FunctionSpec:
    """One generated function: its name, what it computes, its CasADi builder and its layouts."""

    name: str
    summary: str
    build: Callable[[ControllerSpec], ca.Function]
    inputs: tuple[tuple[str, Layout], ...]
    outputs: tuple[tuple[str, Layout], ...]


def _scalar(name: str, unit: str) -> tuple[str, Layout]:
    return name, ((name, 1, unit),)


_CONTROLLER_INPUTS: tuple[tuple[str, Layout], ...] = (
    ("ref", REF_LAYOUT),
    ("meas", MEAS_LAYOUT),
    ("state", STATE_LAYOUT),
    ("params", PARAMS_LAYOUT),
)


def function_specs() -> tuple[FunctionSpec, ...]:
    """The generated functions, in file order."""
    law_out = tuple((n, ((n, k, u),)) for n, k, u in LAW_OUTPUTS)
    guards = (_scalar("mu_norm", "m/s^2"), _scalar("one_plus_c", "-"))
    assert tuple(g for g, _ in guards) == GUARD_OUTPUTS
    return (
        FunctionSpec(
            "hqsym_control_law",
            "the control law (11) with its guards: thrust, body-rate command, flows of z and b1, "
            "eta1; mu_norm and one_plus_c show the singular set |mu| = 0, c = -1. Derivatives: "
            "4 forward directions of q0 (omega01 and D_v0 q0).",
            lambda s: build_controller(s).control_law,
            _CONTROLLER_INPUTS,
            law_out + guards,
        ),
        FunctionSpec(
            "hqsym_jump_test",
            "the jump test (10b)/(10d): h eta1 and jump = (h eta1 <= -delta).",
            lambda s: build_controller(s).jump_test,
            _CONTROLLER_INPUTS,
            (_scalar("h_eta1", "-"), _scalar("jump", "-")),
        ),
        FunctionSpec(
            "hqsym_diagnostics",
            "diagnostics: q0, mu, omega01, D_v0 R(q0) (9x3, 3 forward directions of vec R(q0)), "
            "omega1*, |mu|, 1 + c.",
            lambda s: build_controller(s).diagnostics,
            _CONTROLLER_INPUTS,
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
            "hqsym_plant_step",
            "one RK4 step of the vehicle model (2) with body-rate input held over dt, quaternion "
            "renormalised (software-in-the-loop plant).",
            lambda s: plant_step_function(),
            (
                ("x", PLANT_LAYOUT),
                ("u", (("T", 1, "N"), ("omega", 3, "rad/s"))),
                ("b", (("b", 3, "m/s^2"),)),
                ("params", PARAMS_LAYOUT),
                _scalar("dt", "s"),
            ),
            (("x_next", PLANT_LAYOUT),),
        ),
    )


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


def _stamp(fs: FunctionSpec, spec: ControllerSpec, real: str, F: ca.Function) -> str:
    ops = operation_counts(F)
    total = sum(ops.values())
    detail = ", ".join(f"{k} {v}" for k, v in sorted(ops.items(), key=lambda kv: (-kv[1], kv[0])))
    lines = [
        f"generated by hqsym {__version__} with CasADi {CASADI_VERSION} -- DO NOT EDIT.",
        "Regenerate with `hqsym generate` (check with `hqsym generate --check`).",
        f"spec: {spec.describe()}",
        f"spec hash: {spec.digest()}",
        f"function: {fs.name} ({real}): {fs.summary}",
        f"operations: {total} ({detail})",
        "inputs:",
    ]
    for i, (name, layout) in enumerate(fs.inputs):
        lines.append(f"  arg[{i}] {name}[{F.numel_in(i)}]: {_layout_text(layout)}")
    lines.append("outputs (any res[i] may be NULL to skip it):")
    for i, (name, layout) in enumerate(fs.outputs):
        lines.append(f"  res[{i}] {name}[{F.numel_out(i)}]: {_layout_text(layout)}")
    if any(name == "params" for name, _ in fs.inputs):
        lines.append(
            "params: " + ", ".join(f"[{i}] {n} {PARAM_UNITS[n]}" for i, n in enumerate(PARAM_NAMES))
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


_BODY_SIGNATURE = re.compile(
    r"static int casadi_f0\(const casadi_real\*\* arg, casadi_real\*\* res, "
    r"casadi_int\* iw, casadi_real\* w, int mem\) \{"
)


def _c_source(fs: FunctionSpec, F: ca.Function, real: str, suffix: str, stamp: str) -> str:
    body = _casadi_body(F)
    if re.search(r"\b(w|iw)\[", body) or F.sz_iw() > 0:
        raise RuntimeError(f"{fs.name}: generated body uses a work vector; not supported")
    sym = fs.name + suffix
    body, n = _BODY_SIGNATURE.subn(
        f"static int {sym}_body(const casadi_real* const* arg, casadi_real* const* res) {{", body
    )
    if n != 1:
        raise RuntimeError(f"{fs.name}: unexpected CasADi body signature")
    helpers = sorted(set(re.findall(r"\bcasadi_(sq|sign|fabs|fmin|fmax)\(", body)))
    unknown = set(re.findall(r"\bcasadi_(\w+)\(", body)) - set(helpers)
    if unknown:
        raise RuntimeError(f"{fs.name}: CasADi helpers without a lowering: {sorted(unknown)}")
    helper_src = "".join(HELPERS[real][h] for h in helpers)
    if real == "float":
        body = lower_to_float32(body)
        helper_src = lower_to_float32(helper_src)
    body = body.replace("casadi_real", real)
    helper_src = helper_src.replace("casadi_real", real)
    return (
        stamp
        + f'\n#include "{_header_name(suffix)}"\n\n#include <math.h>\n\n'
        + helper_src
        + ("\n" if helper_src else "")
        + body
        + f"\nint {sym}(const {real}* const* arg, {real}* const* res) {{\n"
        + f"  return {sym}_body(arg, res);\n}}\n"
    )


def _header_name(suffix: str) -> str:
    return f"hqsym_generated{suffix}.h"


def _header(
    fns: list[tuple[FunctionSpec, ca.Function]], spec: ControllerSpec, real: str, suffix: str
) -> str:
    guard = f"HQSYM_GENERATED{suffix.upper()}_H"
    out = [
        _comment(
            [
                f"generated by hqsym {__version__} with CasADi {CASADI_VERSION} -- DO NOT EDIT.",
                "Regenerate with `hqsym generate` (check with `hqsym generate --check`).",
                f"spec: {spec.describe()}",
                f"spec hash: {spec.digest()}",
                f"Declarations of the {real} variant; every function returns 0. Inputs and "
                "outputs are dense column vectors; the layouts with units are in each .c file's "
                "stamp.",
            ]
        ).rstrip("\n"),
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        '#include "hqsym_layout.h"',
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
    ]
    for fs, F in fns:
        up = (fs.name + suffix).upper()
        out.append(_comment([f"{fs.name}{suffix}: {fs.summary}"]).rstrip("\n"))
        out.append(f"#define {up}_N_IN {F.n_in()}")
        out.append(f"#define {up}_N_OUT {F.n_out()}")
        for i in range(F.n_in()):
            out.append(f"#define {up}_IN_{fs.inputs[i][0].upper()}_SIZE {F.numel_in(i)}")
        for i in range(F.n_out()):
            out.append(f"#define {up}_OUT_{fs.outputs[i][0].upper()}_SIZE {F.numel_out(i)}")
        out.append(f"#define {up}_SZ_W 0 /* no work vector: the body uses {F.sz_w()} locals */")
        out.append(f"#define {up}_OPERATIONS {sum(operation_counts(F).values())}")
        out.append(f"int {fs.name}{suffix}(const {real}* const* arg, {real}* const* res);")
        out.append("")
    out += ["#ifdef __cplusplus", "}", "#endif", "", f"#endif /* {guard} */", ""]
    return "\n".join(out)


def _layout_header(spec: ControllerSpec) -> str:
    out = [
        "/*",
        f" * generated by hqsym {__version__} with CasADi {CASADI_VERSION} -- DO NOT EDIT.",
        " * Regenerate with `hqsym generate` (check with `hqsym generate --check`).",
        " * Offsets into the vectors every generated function takes (units in brackets).",
        " */",
        "#ifndef HQSYM_LAYOUT_H",
        "#define HQSYM_LAYOUT_H",
        "",
        f'#define HQSYM_SPEC_HASH "{spec.digest()}"',
        f'#define HQSYM_GENERATOR_VERSION "{__version__}"',
        f'#define HQSYM_CASADI_VERSION "{CASADI_VERSION}"',
        "",
    ]
    groups: list[tuple[str, Layout]] = [
        ("REF", REF_LAYOUT),
        ("MEAS", MEAS_LAYOUT),
        ("STATE", STATE_LAYOUT),
        ("P", PARAMS_LAYOUT),
    ]
    for prefix, layout in groups:
        i = 0
        for name, k, unit in layout:
            # parameter names keep their case: k and K are different gains
            key = name if prefix == "P" else name.upper()
            out.append(f"#define HQSYM_{prefix}_{key} {i} /* [{unit}] x{k} */")
            i += k
        out.append(f"#define HQSYM_N_{prefix} {i}")
        out.append("")
    out += ["#endif /* HQSYM_LAYOUT_H */", ""]
    return "\n".join(out)


def render(spec: ControllerSpec | None = None) -> list[GeneratedFile]:
    """All generated files for ``spec`` (default :class:`ControllerSpec`), in memory."""
    spec = spec if spec is not None else ControllerSpec()
    built = [(fs, fs.build(spec)) for fs in function_specs()]
    files = [GeneratedFile("hqsym_layout.h", _layout_header(spec))]
    for real, suffix in VARIANTS:
        files.append(GeneratedFile(_header_name(suffix), _header(built, spec, real, suffix)))
        for fs, F in built:
            stamp = _stamp(fs, spec, real, F)
            files.append(
                GeneratedFile(f"{fs.name}{suffix}.c", _c_source(fs, F, real, suffix, stamp))
            )
    return files


def generate(out_dir: str | Path, spec: ControllerSpec | None = None) -> list[Path]:
    """Write every generated file into ``out_dir``; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for f in render(spec):
        path = out / f.name
        path.write_bytes(f.text.encode("utf-8"))
        paths.append(path)
    return paths


def check(out_dir: str | Path, spec: ControllerSpec | None = None) -> str:
    """Regenerate into a temporary folder; return a unified diff against ``out_dir`` ('' if fresh).

    Files in ``out_dir`` that the generator would not write are reported as stale too.
    """
    out = Path(out_dir)
    with tempfile.TemporaryDirectory() as tmp:
        fresh = {p.name: p.read_text(encoding="utf-8") for p in generate(tmp, spec)}
    names = set(fresh)
    if out.is_dir():
        names |= {p.name for p in out.iterdir() if p.suffix in (".c", ".h")}
    diff: list[str] = []
    for name in sorted(names):
        path = out / name
        old = path.read_text(encoding="utf-8") if path.exists() else ""
        new = fresh.get(name, "")
        if old != new:
            diff += difflib.unified_diff(
                old.splitlines(keepends=True),
                new.splitlines(keepends=True),
                fromfile=f"{out_dir}/{name} (committed)",
                tofile=f"{out_dir}/{name} (regenerated)",
            )
    return "".join(diff)

"""The generated headers: ``<prefix>_generated[_f32].h`` and ``<prefix>_layout.h``.

:func:`_header` declares one precision's generated functions (sizes, operation counts and, for
the flat entries, what they compute: it reads :data:`hqsym.codegen.functions.SHARE_RECIPROCALS`
at each call); :func:`_layout_header` writes the offsets into every vector the functions take,
with units, and the design's hashes.
"""

from __future__ import annotations

import hqsym.codegen.functions as functions
from hqsym import __version__
from hqsym.codegen.functions import FLAT_FUNCTIONS, FunctionSpec, Layout, _params_layout
from hqsym.codegen.stamps import _comment, _Context
from hqsym.symbolic.controller import MEAS_LAYOUT, RUNTIME_LAW_OUTPUTS, STATE_LAYOUT
from hqsym.symbolic.ir import IR, op_counts
from hqsym.symbolic.reference import REF_LAYOUT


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
            if functions.SHARE_RECIPROCALS:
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

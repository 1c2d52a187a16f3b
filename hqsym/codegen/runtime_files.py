"""The runtime rendered with a design's names and parameters, and the folder's CMake manifest.

:func:`_runtime_files` fills the templates of :data:`TEMPLATES` (``runtime.h`` / ``runtime.c``,
read at each call) with the design's parameters and defaults and :func:`rename` s hqsym's names
to the design's prefix (:data:`RUNTIME_API`: the runtime's public functions);
:func:`_cmake_manifest` writes ``<prefix>_sources.cmake``, what ``hqsym_add_design`` builds.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

from hqsym.codegen.emit_c import literal
from hqsym.codegen.exact import unit_band
from hqsym.codegen.functions import VARIANTS
from hqsym.codegen.stamps import GeneratedFile, _comment, _Context
from hqsym.symbolic.params import PARAM_DOCS

TEMPLATES = Path(__file__).resolve().parent / "templates"

REQUIRED_CFLAGS: tuple[str, ...] = ("-ffp-contract=off", "-fno-fast-math", "-fno-math-errno")
"""The flags the runtime's promises rest on, set on every hqsym build: the CMake targets
(``HQSYM_REQUIRED_FLAGS`` in ``c_runtime/cmake/hqsym_design.cmake``; a test holds them equal), the
Python bindings' builds, and the Crazyflie app's Kbuild (rendered from this tuple). The order
matters: ``-fno-fast-math`` resets ``-fno-math-errno`` (gcc then calls libm's ``sqrtf`` for its
errno instead of one ``vsqrt.f32``), so ``-fno-math-errno`` comes after it."""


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
    source = source.replace("@QUAT_BOUNDS@", _quat_bounds())
    leftover = re.findall(r"@[A-Z_]+@", header + source)
    if leftover:
        raise RuntimeError(f"runtime template markers left unfilled: {leftover}")
    p = ctx.prefix
    return [
        GeneratedFile(f"{p}_runtime.h", stamp + rename(header, p)),
        GeneratedFile(f"{p}_runtime.c", stamp + rename(source, p)),
    ]


def _quat_bounds() -> str:
    """``HQ_QUAT_LO`` / ``HQ_QUAT_HI`` for each precision: :func:`hqsym.codegen.exact.unit_band`
    of ``QUAT_NORM_TOL``, as literals that read back exactly."""
    from hqsym.symbolic.params import QUAT_NORM_TOL

    lo32, hi32 = unit_band(QUAT_NORM_TOL, "float")
    lo, hi = unit_band(QUAT_NORM_TOL, "double")
    return "\n".join([
        "#ifdef HQSYM_FLOAT32",
        f"#define HQ_QUAT_LO {literal(lo32, 'float')}",
        f"#define HQ_QUAT_HI {literal(hi32, 'float')}",
        "#else",
        f"#define HQ_QUAT_LO {literal(lo, 'double')}",
        f"#define HQ_QUAT_HI {literal(hi, 'double')}",
        "#endif",
    ])  # fmt: skip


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

"""The exhaustive check of ``hq_tanh``'s never-acting clamps in float32: every one of the 2^32 bit
patterns of ``x`` through the generated function, counting the inputs where a clamp acts.

``hq_tanh`` (:mod:`hqsym.codegen.tanh`) states the bounds an interval analysis cannot relate as C,
not as ACSL hypotheses: in its table branch ``a = max(|x|, 9/16)`` and ``y`` clamped to
``[-1/16, 1/16]`` (:data:`hqsym.codegen.tanh.CLAMPS`). The proof (``hqsym prove``) then rests on no
hypothesis; that the clamps never act, so that the function is the unclamped one bit for bit,
is what this check shows for float32 (the argument for double is in docs/runtime.md).

:func:`instrumented_source` takes ``hq_tanh`` from a generated file (the text EVA analyses) and adds
after each clamped value a counter of the inputs where it differs from the value before the clamp,
and one of the inputs whose table index is outside the table; :func:`run` compiles it
(``cc -O2 -ffp-contract=off -fno-fast-math``, the runtime's float semantics) and runs it over
every pattern. ``python -m hqsym.tools.prove.tanh_check [FILE]`` prints the counts (exit 1 when
one is not 0).
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

from hqsym.codegen.tanh import CLAMPS


def instrumented_source(generated: str) -> tuple[str, list[str]]:
    """``(C program, what each counter counts)``: ``hq_tanh`` of a generated float32 file with a
    counter after each clamp of :data:`~hqsym.codegen.tanh.CLAMPS` (the inputs where the clamp
    acts) and one for the table index, and a ``main`` that runs every bit pattern and prints one
    count per counter. :class:`ValueError` when the file has no float32 ``hq_tanh`` or a clamp
    is missing."""
    m = re.search(r"^static inline float hq_tanh\(float x\) \{\n.*?^\}\n", generated, re.S | re.M)
    if m is None:
        raise ValueError("no float32 hq_tanh in the file")
    body = m.group(0)
    rows = re.search(r"hq_tanh_tab\[(\d+)\]\[3\]", body)
    index = re.search(r"hq_tanh_tab\[(j - \d+)\]", body)
    if rows is None or index is None:
        raise ValueError("hq_tanh: no table or no table index")
    labels: list[str] = []
    for clamped, before, bound in CLAMPS:
        decl = re.search(rf"^(\s*)const float {clamped} = [^\n]*\b{before}\b[^\n]*;\n", body, re.M)
        if decl is None:
            raise ValueError(f"hq_tanh: no clamp of {before} into {clamped}")
        k = len(labels)
        labels.append(f"clamp {clamped} = {before} acts ({bound})")
        check = f"{decl.group(1)}if ({clamped} != {before}) {{ ++hq_fail[{k}]; }}\n"
        body = body[: decl.end()] + check + body[decl.end() :]
    k = len(labels)
    labels.append(f"table index {index.group(1)} outside [0, {rows.group(1)})")
    first = re.search(r"^(\s*)const float\* e = ", body, re.M)
    if first is None:
        raise ValueError("hq_tanh: no table read")
    check = (f"{first.group(1)}if (({index.group(1)}) < 0 || ({index.group(1)}) >= "
             f"{rows.group(1)}) {{ ++hq_fail[{k}]; return 0.0f; }}\n")  # fmt: skip
    body = body[: first.start()] + check + body[first.start() :]
    n = len(labels)
    program = (
        "#include <math.h>\n#include <stdint.h>\n#include <stdio.h>\n#include <string.h>\n"
        f"static unsigned long long hq_fail[{n}];\n{body}\n"
        "int main(void) {\n  volatile float sink = 0.0f;\n  uint64_t b;\n"
        "  for (b = 0; b <= 0xffffffffu; ++b) {\n    uint32_t u = (uint32_t)b;\n    float x;\n"
        "    memcpy(&x, &u, sizeof x);\n    sink = hq_tanh(x);\n  }\n  (void)sink;\n"
        f"  for (int i = 0; i < {n}; ++i) {{\n"
        '    printf("%d %llu\\n", i, hq_fail[i]);\n  }\n  return 0;\n}\n'
    )
    return program, labels


def run(generated_file: Path) -> list[tuple[str, int]]:
    """``(what is counted, inputs where it happens)`` over all 2^32 float patterns, for the
    ``hq_tanh`` of ``generated_file`` (a float32 generated file)."""
    program, labels = instrumented_source(generated_file.read_text(encoding="utf-8"))
    with tempfile.TemporaryDirectory(prefix="hqsym-tanh-") as tmp:
        src, exe = Path(tmp) / "tanh_check.c", Path(tmp) / "tanh_check"
        src.write_text(program, encoding="utf-8")
        subprocess.run(["cc", "-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", str(src),
                        "-o", str(exe), "-lm"], check=True)  # fmt: skip
        out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    counts = [int(line.split()[1]) for line in out.splitlines()]
    return list(zip(labels, counts, strict=True))


def main(argv: list[str] | None = None) -> int:
    """Print each counter's count of patterns; exit 1 when one is not 0."""
    args = sys.argv[1:] if argv is None else argv
    if args:
        path = Path(args[0])
    else:
        from hqsym.bindings.runtime import design_dir

        path = design_dir() / "hqsym_control_law_f32.c"
    rows = run(path)
    for label, n in rows:
        print(f"{n:>10} of 2^32 patterns: {label}")
    return 0 if all(n == 0 for _t, n in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The exhaustive check of ``hq_tanh``'s admitted bounds in float32: every one of the 2^32 bit
patterns of ``x`` through the generated function with each ``admit`` turned into a C test.

:func:`instrumented_source` takes ``hq_tanh`` from a generated file (the text EVA analyses) and
replaces each ``/*@ admit P; */`` by a counter of the inputs where ``P`` is false (ACSL's
``\\is_finite`` and chained comparisons ``a <= b < c`` rewritten to C); :func:`run` compiles it
(``cc -O2 -ffp-contract=off``, the runtime's float semantics) and runs it over every pattern.
``python -m hqsym.tools.prove.tanh_check [FILE]`` prints the counts (exit 1 when one is not 0).
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

_ADMIT = re.compile(r"/\*@ admit (.*?); \*/")


def _chain(conjunct: str) -> str:
    """An ACSL chained comparison ``e1 op e2 op e3`` as C ``(e1 op e2) && (e2 op e3)``."""
    parts = re.split(r"\s*(<=|<|>=|>)\s*", conjunct.strip())
    if len(parts) <= 3:
        return f"({conjunct.strip()})"
    terms = [f"({parts[i]} {parts[i + 1]} {parts[i + 2]})" for i in range(0, len(parts) - 2, 2)]
    return "(" + " && ".join(terms) + ")"


def admit_to_c(prop: str) -> str:
    """An admitted ACSL property of ``hq_tanh`` (conjunctions of ``\\is_finite(v)`` and chained
    comparisons) as a C expression."""
    conj = [c.strip() for c in prop.split("&&")]
    out = []
    for c in conj:
        m = re.fullmatch(r"\\is_finite\((\w+)\)", c)
        out.append(f"isfinite({m.group(1)})" if m else _chain(c))
    return " && ".join(out)


def instrumented_source(generated: str) -> tuple[str, list[str]]:
    """``(C program, admitted texts)``: ``hq_tanh`` of a generated float32 file with each admit a
    counted test, and a ``main`` that runs every bit pattern and prints one count per admit."""
    m = re.search(r"^static inline float hq_tanh\(float x\) \{\n.*?^\}\n", generated, re.S | re.M)
    if m is None:
        raise ValueError("no float32 hq_tanh in the file")
    body = m.group(0)
    texts = _ADMIT.findall(body)
    for i, prop in enumerate(texts):
        body = body.replace(f"/*@ admit {prop}; */",
                            f"if (!({admit_to_c(prop)})) {{ ++hq_fail[{i}]; }}", 1)  # fmt: skip
    program = (
        "#include <math.h>\n#include <stdint.h>\n#include <stdio.h>\n#include <string.h>\n"
        f"static unsigned long long hq_fail[{len(texts)}];\n{body}\n"
        "int main(void) {\n  volatile float sink = 0.0f;\n  uint64_t b;\n"
        "  for (b = 0; b <= 0xffffffffu; ++b) {\n    uint32_t u = (uint32_t)b;\n    float x;\n"
        "    memcpy(&x, &u, sizeof x);\n    sink = hq_tanh(x);\n  }\n  (void)sink;\n"
        f"  for (int i = 0; i < {len(texts)}; ++i) {{\n"
        '    printf("%d %llu\\n", i, hq_fail[i]);\n  }\n  return 0;\n}\n'
    )
    return program, texts


def run(generated_file: Path) -> list[tuple[str, int]]:
    """``(admitted text, inputs where it is false)`` over all 2^32 float patterns, for the
    ``hq_tanh`` of ``generated_file`` (a float32 generated file)."""
    program, texts = instrumented_source(generated_file.read_text(encoding="utf-8"))
    with tempfile.TemporaryDirectory(prefix="hqsym-tanh-") as tmp:
        src, exe = Path(tmp) / "tanh_check.c", Path(tmp) / "tanh_check"
        src.write_text(program, encoding="utf-8")
        subprocess.run(["cc", "-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", str(src),
                        "-o", str(exe), "-lm"], check=True)  # fmt: skip
        out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    counts = [int(line.split()[1]) for line in out.splitlines()]
    return list(zip(texts, counts, strict=True))


def main(argv: list[str] | None = None) -> int:
    """Print each admit's count of failing patterns; exit 1 when one is not 0."""
    args = sys.argv[1:] if argv is None else argv
    if args:
        path = Path(args[0])
    else:
        from hqsym.bindings.runtime import design_dir

        path = design_dir() / "hqsym_control_law_f32.c"
    rows = run(path)
    for text, n in rows:
        print(f"{n:>10} of 2^32 patterns break: admit {text};")
    return 0 if all(n == 0 for _t, n in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())

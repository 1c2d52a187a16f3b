"""Guarantees that survive the caller's compiler flags (issue 10, part 2).

* Under ``-ffast-math`` (and ``-ffinite-math-only``), NaN and +-Inf in every input field, every
  parameter, ``dt`` and ``h`` are rejected with the state bit-for-bit unchanged
  (``c_runtime/tests/test_flags.c``); the harness also shows that a plain ``isfinite()`` is folded
  away under the same flags, so the test has teeth.
* A stand-in law that returns NaN or Inf in each of its 16 outputs in turn: every call rejected.
* A translation unit that sees the other precision's header fails to link; both precisions link
  into one program side by side.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
TESTS = ROOT / "c_runtime" / "tests"
CC = shutil.which("gcc") or shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
VARIANTS = {"double": ([], ""), "float32": (["-DHQSYM_FLOAT32"], "_f32")}


def _cc(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    assert CC is not None
    return subprocess.run([CC, *map(str, args)], capture_output=True, text=True, cwd=cwd)


def _run(exe: Path) -> str:
    proc = subprocess.run([str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


@pytest.mark.parametrize("flags", [["-O2", "-ffast-math"], ["-O3", "-ffinite-math-only"]],
                         ids=["fast-math", "finite-math-only"])  # fmt: skip
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_non_finite_inputs_rejected_under_fast_math(
    tmp_path: Path, variant: str, flags: list[str]
) -> None:
    define, sfx = VARIANTS[variant]
    exe = tmp_path / "flags"
    proc = _cc(*STRICT, *flags, *define, f"-I{GEN}", TESTS / "test_flags.c",
               GEN / "hqsym_runtime.c", GEN / f"hqsym_control_law{sfx}.c",
               GEN / f"hqsym_params_valid{sfx}.c", "-lm", "-o", exe)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = _run(exe)
    # 19 setpoint and 10 measurement fields, dt, h and every parameter, each NaN, +Inf, -Inf
    passed = int(out.split(" passed")[0].split()[-1])
    assert out.strip().endswith(" 0 failed") and passed >= 300, out
    if "gcc" in Path(CC or "").name:
        # the hazard is real with these flags: a plain isfinite() says NaN is finite
        assert "naive isfinite(NaN) under these flags: 1" in out, out


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_non_finite_law_outputs_rejected_under_fast_math(tmp_path: Path, variant: str) -> None:
    """The stand-in law poisons each of the 16 outputs with NaN, +Inf and -Inf in turn."""
    define, sfx = VARIANTS[variant]
    flags = [*STRICT, "-O2", "-ffast-math", *define, "-DHQSYM_TEST_STANDIN_LAW", f"-I{GEN}"]
    real = tmp_path / "real_law.o"
    proc = _cc(*flags, "-c", GEN / f"hqsym_control_law{sfx}.c",
               f"-Dhqsym_control_law_flat{sfx}=hqsym_real_law", "-o", real)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    exe = tmp_path / "standin"
    proc = _cc(*flags, TESTS / "test_flags.c", TESTS / "test_standin_law.c", real,
               GEN / "hqsym_runtime.c", GEN / f"hqsym_params_valid{sfx}.c", "-lm",
               "-o", exe)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = _run(exe)
    assert "\n148 passed, 0 failed" in out, out  # 16 outputs x 3 values x 3 checks + 4


CALLER = """
#include <string.h>
#include "hqsym_runtime.h"
int {name}(void);
int {name}(void) {{
    static hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    memset(&sp, 0, sizeof(sp));
    memset(&ms, 0, sizeof(ms));
    sp.qd[0] = 1;
    ms.q[0] = 1;
    ms.p[0] = (hqsym_real)0.1;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) return 1;
    if (hqsym_real_size() != (int)sizeof(hqsym_real)) return 2;
    return hqsym_update(&ctl, &sp, &ms, (hqsym_real)0.002, &out) == HQSYM_OK ? 0 : 3;
}}
"""


def _objects(tmp_path: Path, variant: str) -> list[Path]:
    define, sfx = VARIANTS[variant]
    objs = []
    for src in (GEN / "hqsym_runtime.c", GEN / f"hqsym_control_law{sfx}.c",
                GEN / f"hqsym_params_valid{sfx}.c"):  # fmt: skip
        obj = tmp_path / f"{variant}_{src.stem}.o"
        proc = _cc(*STRICT, "-O2", *define, f"-I{GEN}", "-c", src, "-o", obj)
        assert proc.returncode == 0, proc.stderr
        objs.append(obj)
    return objs


def test_mixing_precisions_fails_to_link(tmp_path: Path) -> None:
    for header, library, missing in (("double", "float32", "hqsym_init"),
                                     ("float32", "double", "hqsym_init_f32")):  # fmt: skip
        caller = tmp_path / f"caller_{header}.c"
        caller.write_text(CALLER.format(name="run") + "int main(void) { return run(); }\n")
        proc = _cc(*STRICT, "-O2", *VARIANTS[header][0], f"-I{GEN}", caller,
                   *_objects(tmp_path, library), "-lm", "-o", tmp_path / "mixed")  # fmt: skip
        assert proc.returncode != 0, f"{header} header linked against the {library} library"
        assert f"undefined reference to `{missing}'" in proc.stderr, proc.stderr


def test_both_precisions_link_into_one_program(tmp_path: Path) -> None:
    a, b = tmp_path / "a.c", tmp_path / "b.c"
    a.write_text(CALLER.format(name="run_double"))
    b.write_text(CALLER.format(name="run_float32"))
    main = tmp_path / "main.c"
    main.write_text("int run_double(void);\nint run_float32(void);\n"
                    "int main(void) { return run_double() * 10 + run_float32(); }\n")  # fmt: skip
    objs = []
    for src, variant in ((a, "double"), (b, "float32")):
        obj = tmp_path / f"{src.stem}.o"
        proc = _cc(*STRICT, "-O2", *VARIANTS[variant][0], f"-I{GEN}", "-c", src, "-o", obj)
        assert proc.returncode == 0, proc.stderr
        objs.append(obj)
    exe = tmp_path / "both"
    proc = _cc(*STRICT, main, *objs, *_objects(tmp_path, "double"),
               *_objects(tmp_path, "float32"), "-lm", "-o", exe)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    subprocess.run([str(exe)], check=True)

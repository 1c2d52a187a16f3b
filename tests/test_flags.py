"""Guarantees that survive the caller's compiler flags (issue 10, part 2).

* Under ``-ffast-math`` (and ``-ffinite-math-only``), NaN and +-Inf in every input field, every
  parameter, ``dt`` and ``h`` are rejected with the state bit-for-bit unchanged
  (``c_runtime/tools/tests/test_flags.c``); the harness also shows that a plain ``isfinite()``
  is folded away under the same flags, so the test has teeth.
* A stand-in law that returns NaN or Inf in each of its 16 outputs in turn: every call rejected.
* Every check of docs/runtime.md's table, one input each (NaN, +-Inf and beyond-bound values in
  every field, bad ``dt``, quaternion norms, the stuck sensor, each corrupted state field, the
  singular set), under the same flags: the documented status, the state bit for bit unchanged.
* A translation unit that sees the other precision's header fails to link; both precisions link
  into one program side by side.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
TESTS = ROOT / "c_runtime" / "tools" / "tests"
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


# ---- every documented check, one input each, under the caller's fast-math flags ----

CHECKS_HARNESS = r"""
#include <stdio.h>
#include <string.h>
#include "hqsym_runtime.h"
/* each case: a fresh controller, 3 accepted steps, the state corruption (if any), the call;
 * prints "status unchanged" per case (unchanged: the state bytes equal those before the call) */
int main(int argc, char **argv) {
    double rec[40];
    FILE *in;
    if (argc != 2 || (in = fopen(argv[1], "rb")) == NULL) return 2;
    while (fread(rec, sizeof(double), 40, in) == 40) {
        static hqsym_controller_t ctl;
        hqsym_params_t prm;
        hqsym_setpoint_t sp, good_sp;
        hqsym_measurement_t ms, good_ms;
        hqsym_output_t out;
        hqsym_state_t before;
        hqsym_real *s = (hqsym_real *)(void *)&sp, *m = (hqsym_real *)(void *)&ms;
        int i, status;
        memset(&good_sp, 0, sizeof(good_sp));
        memset(&good_ms, 0, sizeof(good_ms));
        good_sp.qd[0] = 1;
        good_sp.pd[2] = (hqsym_real)-1.0;
        good_ms.p[0] = (hqsym_real)0.2;
        good_ms.q[0] = 1;
        hqsym_params_default(&prm);
        prm.stale_time = (hqsym_real)rec[37];
        if (hqsym_init(&ctl, &prm) != HQSYM_OK) return 3;
        for (i = 0; i < (rec[35] == 1 ? 0 : 3); ++i) { /* in flight: z, b1, lifting memory */
            good_ms.v[0] = (hqsym_real)(0.1 * i);
            if (hqsym_update(&ctl, &good_sp, &good_ms, (hqsym_real)0.002, &out) != HQSYM_OK)
                return 4;
        }
        for (i = 0; i < 19; ++i) s[i] = (hqsym_real)rec[1 + i];
        for (i = 0; i < 10; ++i) m[i] = (hqsym_real)rec[20 + i];
        if (rec[31] >= 0) { /* a state field: z, h, b1, q_prev, qd_prev, has_prev */
            const int k = (int)rec[32];
            const hqsym_real v = (hqsym_real)rec[33];
            switch ((int)rec[31]) {
            case 0: ctl.state.z[k] = v; break;
            case 1: ctl.state.h = v; break;
            case 2: ctl.state.b1[k] = v; break;
            case 3: ctl.state.q_prev[k] = v; break;
            case 4: ctl.state.qd_prev[k] = v; break;
            default: ctl.state.has_prev = (int32_t)rec[33]; break;
            }
        }
        for (i = 0; i < (int)rec[36]; ++i) /* repeats before the call (the stuck sensor) */
            (void)hqsym_update(&ctl, &sp, &ms, (hqsym_real)rec[30], &out);
        memcpy(&before, &ctl.state, sizeof(before));
        status = (int)hqsym_update(&ctl, rec[34] == 1 ? NULL : &sp, rec[34] == 2 ? NULL : &ms,
                                   (hqsym_real)rec[30], &out);
        printf("%d %d\n", status, memcmp(&before, &ctl.state, sizeof(before)) == 0);
    }
    return 0;
}
"""


def _check_cases() -> list[tuple[str, int, np.ndarray]]:
    """(what, expected status, record) for every check of docs/runtime.md's table."""
    import math

    sp0 = np.r_[0, 0, -1.0, np.zeros(9), 1.0, 0, 0, 0, np.zeros(3)]
    ms0 = np.r_[0.2, 0, 0, 0.0, 0, 0, 1.0, 0, 0, 0]
    cases: list[tuple[str, int, np.ndarray]] = []

    def case(what: str, status: int, sp=sp0, ms=ms0, dt=0.002, field=-1, idx=0, val=0.0,
             null=0, repeats=0, stale=0.0, fresh=0) -> None:  # fmt: skip
        r = np.zeros(40)
        r[1:20], r[20:30], r[30] = sp, ms, dt
        r[31:38] = field, idx, val, null, fresh, repeats, stale
        cases.append((what, status, r))

    case("setpoint NULL", 1, null=1)
    case("measurement NULL", 1, null=2)
    for dt in (math.nan, math.inf, 0.0, -0.0, -1e-3, 1.0001, 2.0):
        case(f"dt {dt!r}", 4, dt=dt)
    bounds = [1e5] * 3 + [1e3] * 6 + [1e4] * 3
    for k in list(range(12)) + [16, 17, 18]:
        b = bounds[k] if k < 12 else 1e3
        for v in (math.nan, math.inf, -math.inf, b * 1.001, -b * 1.001):
            sp = sp0.copy()
            sp[k] = v
            case(f"setpoint[{k}] = {v!r}", 5, sp=sp)
    for g in (0.0, 1.11, 0.89, 1e-30, 1e30):
        sp = sp0.copy()
        sp[12:16] *= g
        case(f"qd scaled by {g!r}", 6, sp=sp)
        ms = ms0.copy()
        ms[6:10] *= g
        case(f"q scaled by {g!r}", 8, ms=ms)
    for k, b in zip(range(6), [1e5] * 3 + [1e3] * 3, strict=True):
        for v in (math.nan, math.inf, -math.inf, b * 1.001, -b * 1.001):
            ms = ms0.copy()
            ms[k] = v
            case(f"measurement[{k}] = {v!r}", 7, ms=ms)
    case("a measurement stuck for stale_time", 12, repeats=60, stale=0.1)
    for field, idx, val in ((1, 0, 0.5), (1, 0, 0.0), (1, 0, math.nan), (1, 0, math.inf),
                            (0, 1, math.nan), (0, 2, 1.001e6), (2, 0, math.inf),
                            (2, 1, -1.001e6), (5, 0, 2), (5, 0, -1), (3, 2, math.nan),
                            (4, 0, math.inf)):  # fmt: skip
        case(f"state field {field}[{idx}] = {val!r}", 9, field=field, idx=idx, val=val)
    for az in (9.81, 2 * 9.81):
        sp = sp0.copy()
        sp[2], sp[8] = 0.0, az
        hover = np.r_[np.zeros(6), 1.0, 0, 0, 0]
        case(f"singular: ad_z = {az} (z = 0)", 10, sp=sp, ms=hover, fresh=1)
    return cases


@pytest.mark.parametrize("flags", [["-O2", "-ffast-math"], ["-O3", "-ffinite-math-only"]],
                         ids=["fast-math", "finite-math-only"])  # fmt: skip
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_check_rejects_its_input_under_fast_math(
    tmp_path: Path, variant: str, flags: list[str]
) -> None:
    """Each row of docs/runtime.md's table (NULL inputs, dt, every setpoint and measurement
    field NaN, +-Inf or beyond its bound, the quaternions' norm, the stuck sensor, every
    corrupted state field, the singular set), one input each, after three accepted steps: the
    documented status, and the state bit for bit as before the call; runtime and law built with
    the caller's flags."""
    define, sfx = VARIANTS[variant]
    src = tmp_path / "checks.c"
    src.write_text(CHECKS_HARNESS)
    exe = tmp_path / "checks"
    proc = _cc(*STRICT, *flags, *define, f"-I{GEN}", src, GEN / "hqsym_runtime.c",
               GEN / f"hqsym_control_law{sfx}.c", GEN / f"hqsym_params_valid{sfx}.c", "-lm",
               "-o", exe)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    cases = _check_cases()
    data = tmp_path / "cases.bin"
    data.write_bytes(np.array([r for _, _, r in cases]).astype("<f8").tobytes())
    lines = _run_with(exe, data).splitlines()
    assert len(lines) == len(cases)
    for (what, want, _), line in zip(cases, lines, strict=True):
        status, unchanged = map(int, line.split())
        assert (status, unchanged) == (want, 1), (what, status, unchanged)


def _run_with(exe: Path, arg: Path) -> str:
    proc = subprocess.run([str(exe), str(arg)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout

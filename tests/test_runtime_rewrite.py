"""The leaner runtime (Performance, second step) against the runtime it replaced, bit for bit.

``tests/data/runtime_before_perf2.c`` is the runtime template as it was before the rewrite (one
bit compare per value fused with the copy into the law's layouts, the helpers inlined, the loops
of the step unrolled, one finiteness sum over the law's outputs). Both are rendered with the
paper's design exactly as ``hqsym generate`` renders the template, linked with the same generated
law, and driven through the same ~3,000 calls per precision: valid steps along random
trajectories with jumps and clipping, every setpoint and measurement field made NaN, +-Inf, or
put on, just inside and just beyond its bound, quaternions scaled onto and across the norm
tolerance and the warning threshold, every bad ``dt``, every state field corrupted, NULL inputs,
the stuck-sensor timer, the thrust and rate limits, boxes that clip, resets and parameter sets.
After every call the status, the output struct and the whole controller (parameters, state,
monitor) are compared byte for byte.
"""

from __future__ import annotations

import math
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from hqsym import codegen
from hqsym.designs.design import default_design
from tests.conftest import random_law_inputs

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
OLD = Path(__file__).resolve().parent / "data" / "runtime_before_perf2.c"
CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-ffp-contract=off", "-fno-fast-math",
         "-fno-math-errno"]  # fmt: skip
N_REC = 40  # doubles per call record

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hqsym_runtime.h"
/* records of 40 doubles: op, setpoint[19], measurement[10], dt, aux[9] */
int main(int argc, char **argv) {
    static hqsym_controller_t ctl;
    hqsym_params_t prm;
    double rec[40];
    FILE *in;
    if (argc != 2 || (in = fopen(argv[1], "rb")) == NULL) return 2;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) return 3;
    while (fread(rec, sizeof(double), 40, in) == 40) {
        hqsym_setpoint_t sp;
        hqsym_measurement_t ms;
        hqsym_output_t out;
        hqsym_real *s = (hqsym_real *)(void *)&sp, *m = (hqsym_real *)(void *)&ms;
        int op = (int)rec[0], i;
        int32_t status = -1;
        for (i = 0; i < 19; ++i) s[i] = (hqsym_real)rec[1 + i];
        for (i = 0; i < 10; ++i) m[i] = (hqsym_real)rec[20 + i];
        memset(&out, 0, sizeof(out));
        if (op == 0) { /* update */
            status = (int32_t)hqsym_update(&ctl, &sp, &ms, (hqsym_real)rec[30], &out);
        } else if (op == 1) { /* update with a NULL setpoint (1) or measurement (2) */
            status = (int32_t)hqsym_update(&ctl, rec[31] == 1 ? NULL : &sp,
                                           rec[31] == 2 ? NULL : &ms, (hqsym_real)rec[30], &out);
        } else if (op == 2) { /* corrupt one state field */
            hqsym_state_t *st = &ctl.state;
            const int k = (int)rec[32];
            const hqsym_real v = (hqsym_real)rec[33];
            switch ((int)rec[31]) {
            case 0: st->z[k] = v; break;
            case 1: st->h = v; break;
            case 2: st->b1[k] = v; break;
            case 3: st->q_prev[k] = v; break;
            case 4: st->qd_prev[k] = v; break;
            default: st->has_prev = (int32_t)rec[33]; break;
            }
        } else if (op == 3) { /* parameters: limits, timers, boxes */
            hqsym_params_default(&prm);
            prm.thrust_max = (hqsym_real)rec[31];
            prm.rate_max = (hqsym_real)rec[32];
            prm.stale_time = (hqsym_real)rec[33];
            prm.z_max = (hqsym_real)rec[34];
            prm.b1_max = (hqsym_real)rec[35];
            status = (int32_t)hqsym_set_params(&ctl, &prm);
        } else if (op == 4) {
            status = (int32_t)hqsym_reset(&ctl);
        } else if (op == 5) {
            status = (int32_t)hqsym_set_logic(&ctl, (hqsym_real)rec[31]);
        }
        fwrite(&status, sizeof(status), 1, stdout);
        fwrite(&out, sizeof(out), 1, stdout);
        fwrite(&ctl, sizeof(ctl), 1, stdout);
    }
    return 0;
}
"""

BOUNDS = (
    [1e5] * 3 + [1e3] * 6 + [1e4] * 3 + [None] * 4 + [1e3] * 3 + [1e5] * 3 + [1e3] * 3 + [None] * 4
)
"""Per setpoint field (19) then measurement field (10): the bound, None for a quaternion."""


def _render(template: Path, out_dir: Path) -> Path:
    """``template`` rendered with the paper's design as ``hqsym generate`` renders runtime.c."""
    saved = codegen.runtime_files.TEMPLATES
    stage = out_dir / "templates"
    stage.mkdir(parents=True, exist_ok=True)
    shutil.copy(template, stage / "runtime.c")
    shutil.copy(saved / "runtime.h", stage / "runtime.h")
    try:
        codegen.runtime_files.TEMPLATES = stage
        d = default_design()
        files = codegen._runtime_files(codegen._context(d, GEN))
    finally:
        codegen.runtime_files.TEMPLATES = saved
    path = out_dir / "hqsym_runtime.c"
    path.write_text(next(f.text for f in files if f.name == "hqsym_runtime.c"))
    return path


def _cases(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    refs, meas, _ = random_law_inputs(rng, 400)
    meas[:, 0:3] = refs[:, 0:3] + rng.normal(size=(400, 3)) * 10.0 ** rng.uniform(-2, 1.5, (400, 1))
    recs: list[np.ndarray] = []

    def rec(op: float, sp: np.ndarray, ms: np.ndarray, dt: float, *aux: float) -> None:
        r = np.zeros(N_REC)
        r[0], r[1:20], r[20:30], r[30] = op, sp, ms, dt
        r[31 : 31 + len(aux)] = aux
        recs.append(r)

    specials = [math.nan, math.inf, -math.inf, 1e300, -0.0, 0.0]
    k = 0
    for round_ in range(4):
        if round_ == 1:  # limits that clip, the stuck-sensor timer, small boxes
            rec(3, refs[0], meas[0], 0.0, 5.0, 2.0, 0.01, 0.6, 0.55)
            for _ in range(8):  # a stuck sensor: rejected after stale_time, then held
                rec(0, refs[1], meas[1], 0.002)
            hover = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
            for az in (9.81, 2 * 9.81):  # free fall and thrust reversal right after a reset
                rec(4, hover, hover[:10], 0.0)
                sp = hover.copy()
                sp[8] = az
                rec(0, sp, np.r_[np.zeros(6), 1.0, 0, 0, 0], 0.002)
        if round_ == 2:
            rec(3, refs[0], meas[0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # boxes off
        if round_ == 3:
            rec(4, refs[0], meas[0], 0.0)
            rec(5, refs[0], meas[0], 0.0, -1.0)
        for _ in range(100):
            sp, ms = refs[k % 400].copy(), meas[k % 400].copy()
            k += 1
            dt = 0.002
            kind = rng.integers(0, 9)
            if kind == 1:  # a field non-finite or huge
                f = rng.integers(0, 29)
                (sp if f < 19 else ms)[f % 19 if f < 19 else f - 19] = specials[rng.integers(0, 6)]
            elif kind == 2:  # a field on, inside or beyond its bound (in the build's precision)
                f = int(rng.choice([j for j in range(29) if BOUNDS[j] is not None]))
                b = BOUNDS[f]
                assert b is not None
                v = float(rng.choice([b, np.nextafter(b, 0), np.nextafter(b, np.inf), b * 1.0001,
                                      b * 0.9999])) * float(rng.choice([1.0, -1.0]))  # fmt: skip
                (sp if f < 19 else ms)[f if f < 19 else f - 19] = v
            elif kind == 3:  # quaternion norms across the tolerance and the warning
                g = float(rng.choice([1.1, 0.9, 1.01, 0.99, 1.0999999, 1.1000001, 0.9000001,
                                      1.0100001, 0.0, 1e-30, 1e30, 1.05]))  # fmt: skip
                if rng.integers(0, 2):
                    sp[12:16] *= g
                else:
                    ms[6:10] *= g
            elif kind == 4:  # dt
                dt = float(rng.choice([0.0, -0.0, -1e-3, 1.0, float(np.nextafter(1.0, 2.0)),
                                       math.nan, math.inf, 1e-300, 0.5]))  # fmt: skip
            elif kind == 5:  # the state corrupted
                field = int(rng.integers(0, 6))
                idx = int(rng.integers(0, 4 if field in (3, 4) else 3))
                val = float(rng.choice([math.nan, math.inf, 1e6, float(np.nextafter(1e6, 2e6)),
                                        0.5, -1.0, 1.0, 0.0, 2.0, 1e200, 0.5999999, 0.6,
                                        -0.549, 0.6000001]))  # fmt: skip
                if field == 5:
                    val = float(rng.choice([0, 1, 2, -1]))
                rec(2, sp, ms, dt, field, idx, val)
            elif kind == 6:  # a repeated measurement (the stuck-sensor timer)
                ms = meas[(k - 2) % 400].copy()
                sp = refs[(k - 2) % 400].copy()
            elif kind == 7:  # NULL inputs
                rec(1, sp, ms, dt, float(rng.integers(1, 3)))
                continue
            elif kind == 8:  # far off: jumps, saturation, clipping
                ms[0:3] += rng.normal(size=3) * 300
                ms[6:10] = -ms[6:10] if rng.integers(0, 2) else ms[6:10]
            rec(0, sp, ms, dt)
            if kind == 5:  # and repair it (a valid state again) half of the time
                if rng.integers(0, 2):
                    rec(4, sp, ms, 0.0)
    return np.array(recs)


@pytest.mark.parametrize("variant", ["double", "float32"])
def test_leaner_runtime_is_the_runtime_it_replaced(tmp_path: Path, variant: str) -> None:
    define = ["-DHQSYM_FLOAT32"] if variant == "float32" else []
    sfx = "_f32" if variant == "float32" else ""
    harness = tmp_path / "harness.c"
    harness.write_text(HARNESS)
    cases = np.vstack([_cases(s) for s in range(8)])
    data = tmp_path / "cases.bin"
    data.write_bytes(cases.astype("<f8").tobytes())
    dumps, rendered = {}, {}
    current = codegen.runtime_files.TEMPLATES / "runtime.c"
    for name, template in (("before", OLD), ("now", current)):
        rt = _render(template, tmp_path / name)
        rendered[name] = rt.read_text()
        exe = tmp_path / f"run_{name}"
        assert CC is not None
        proc = subprocess.run([CC, *FLAGS, *define, f"-I{GEN}", str(harness), str(rt),
                               str(GEN / f"hqsym_control_law{sfx}.c"),
                               str(GEN / f"hqsym_params_valid{sfx}.c"), "-lm", "-o", str(exe)],
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        run = subprocess.run([str(exe), str(data)], capture_output=True, check=True, timeout=300)
        dumps[name] = run.stdout
    assert rendered["before"] != rendered["now"]  # each rendered from its own template
    before, now = dumps["before"], dumps["now"]
    assert len(before) == len(now) and len(before) % len(cases) == 0
    size = len(before) // len(cases)
    statuses = [struct.unpack_from("<i", before, i * size)[0] for i in range(len(cases))]
    # the cases reach every status update can return
    assert set(statuses) >= {-1, 0, 1, 4, 5, 6, 7, 8, 9, 10, 12}, sorted(set(statuses))
    if before != now:
        i = next(i for i in range(len(cases)) if before[i * size : (i + 1) * size]
                 != now[i * size : (i + 1) * size])  # fmt: skip
        raise AssertionError(
            f"call {i} differs (op {cases[i, 0]:.0f}, status before "
            f"{statuses[i]}, now {struct.unpack_from('<i', now, i * size)[0]})"
        )

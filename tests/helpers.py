"""Numeric wrappers around the CasADi controller used by several tests."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hqsym.controller import ControllerSpec, build_controller
from hqsym.evaluate import evaluate_mapped
from hqsym.params import Params
from hqsym.tools import firmware

SITL_CC = shutil.which("gcc") or shutil.which("cc")
"""The host compiler the firmware SITL is built with (None: none installed)."""
needs_firmware_sitl = pytest.mark.skipif(
    firmware.firmware_dir() is None or SITL_CC is None,
    reason="set CRAZYFLIE_FIRMWARE_DIR to a crazyflie-firmware checkout (its "
    "src/modules/interface/stabilizer_types.h) to fly the firmware's controllers",
)
"""Skip a test that builds or flies the peers SITL when the firmware or a compiler is missing."""


def law_rows(
    ref: np.ndarray,
    meas: np.ndarray,
    state: np.ndarray,
    params: Params,
    spec: ControllerSpec | None = None,
) -> dict[str, np.ndarray]:
    """Evaluate the full law (outputs and diagnostics) on rows, without the eval-time checks."""
    F = build_controller(spec).full
    return evaluate_mapped(
        F, np.atleast_2d(ref), np.atleast_2d(meas), np.atleast_2d(state), params.to_vector()
    )


def law_one(
    ref: np.ndarray,
    meas: np.ndarray,
    state: np.ndarray,
    params: Params,
    spec: ControllerSpec | None = None,
) -> dict[str, np.ndarray]:
    """Evaluate the full law on one input; values as flat arrays (DvR as a 9x3 matrix)."""
    res = {n: v[0] for n, v in law_rows(ref, meas, state, params, spec).items()}
    res["DvR"] = res["DvR"].reshape(3, 9).T
    return res


def normwise_rel(a: np.ndarray, b: np.ndarray) -> float:
    """||a - b|| / ||b|| (0 when both are zero)."""
    nb = float(np.linalg.norm(b))
    d = float(np.linalg.norm(np.asarray(a) - np.asarray(b)))
    return d / nb if nb > 0 else d


def one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], *words: str) -> str:
    """Run the CLI in-process: exit status 2, exactly one stderr line (no traceback) holding each
    of ``words``; returns that line."""
    from hqsym.cli import main

    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors exit through SystemExit
        rc = int(exc.code or 0)
    err = capsys.readouterr().err
    assert rc == 2, (argv, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def compile_shared(tmp: Path, name: str, source: str) -> ctypes.CDLL:
    """``source`` compiled as C99 at -O2 with the runtime's required flags, ``generated/`` on the
    include path, into a shared library ``tmp/<name>.so``, loaded."""
    from hqsym.bindings.runtime import REQUIRED_CFLAGS

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler: this test compiles generated C")
    gen = Path(__file__).resolve().parents[1] / "generated"
    path = tmp / f"{name}.c"
    path.write_text(source)
    so = path.with_suffix(".so")
    proc = subprocess.run([cc, "-std=c99", "-O2", "-fPIC", "-shared", *REQUIRED_CFLAGS,
                           f"-I{gen}", str(path), "-o", str(so), "-lm"],
                          capture_output=True, text=True, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return ctypes.CDLL(str(so))


def run_law(lib: Any, real: str, entry: str, rows: tuple[np.ndarray, ...]) -> np.ndarray:
    """The 16 outputs of the compiled paper law per row of ``rows`` (ref, meas, state, params),
    through its flat entry (``entry="flat"``) or its pointer-table one."""
    ctype, dtype = (ctypes.c_float, np.float32) if real == "float" else (ctypes.c_double, float)
    sfx = "_f32" if real == "float" else ""
    P = ctypes.POINTER(ctype)
    out = np.zeros((len(rows[0]), 16), dtype=dtype)
    offs = [0, 1, 4, 7, 10, 13, 14, 15]
    for i in range(len(rows[0])):
        args = [np.ascontiguousarray(x[i], dtype=dtype) for x in rows]
        o = out[i]
        if entry == "flat":
            getattr(lib, f"hqsym_control_law_flat{sfx}")(*[a.ctypes.data_as(P) for a in args],
                                                       o.ctypes.data_as(P))  # fmt: skip
        else:
            arr = (P * 4)(*[a.ctypes.data_as(P) for a in args])
            res = (P * 8)(*[ctypes.cast(o.ctypes.data + o.itemsize * k, P) for k in offs])
            getattr(lib, f"hqsym_control_law{sfx}")(arr, res)
    return out

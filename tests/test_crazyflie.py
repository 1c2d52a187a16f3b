"""The Crazyflie out-of-tree controller (issue 10, part 5), against the firmware's own headers.

The headers come from ``CRAZYFLIE_FIRMWARE_DIR`` (a crazyflie-firmware checkout; ``.ci/run`` points
it at the verbatim subset beside the checkout). Without it these tests skip, saying so.

* The adapter compiles with ``-Wall -Wextra -Werror`` for the host and for arm-none-eabi Cortex-M4F
  float32 with the firmware's flags (``-std=gnu11 -Os -fno-math-errno``), with no double-precision
  symbol, and carries the PARAM and LOG groups.
* A host SITL driven like the stabilizer loop (1 kHz ticks, the controller at 500 Hz), on a
  drag-free rigid body of the Crazyflie 2.x class with a 4 % mass error, in the firmware's frames:
  the paper's circle from +-178 deg of yaw with both h(0) (error < 5 cm after 20 s, opposite yaw
  turns), a hover from 170 deg of roll (< 5 cm after 30 s), and the fault cases.
"""

from __future__ import annotations

import csv
import io
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ADAPTER = ROOT / "c_runtime" / "integrations" / "crazyflie"
GEN = ROOT / "generated"


def firmware_dir() -> Path | None:
    """``$CRAZYFLIE_FIRMWARE_DIR`` when it holds the firmware's interface headers."""
    value = os.environ.get("CRAZYFLIE_FIRMWARE_DIR")
    if not value:
        return None
    path = Path(value)
    return path if (path / "src/modules/interface/stabilizer_types.h").is_file() else None


FW = firmware_dir()
CC = shutil.which("gcc")
pytestmark = pytest.mark.skipif(
    FW is None or CC is None,
    reason="set CRAZYFLIE_FIRMWARE_DIR to a crazyflie-firmware checkout (its "
    "src/modules/interface/stabilizer_types.h) to test the Crazyflie adapter",
)
FIRMWARE_FLAGS = ["-std=gnu11", "-Os", "-fno-math-errno", "-Wall", "-Wextra", "-Werror",
                  "-DHQSYM_FLOAT32", "-DCONFIG_CONTROLLER_OOT"]  # fmt: skip
M4 = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
DOUBLE = re.compile(r"^(__aeabi_d\w+|__aeabi_[fi]2d|sqrt|sin|cos|tan|atan2|exp|log|log1p|expm1|"
                    r"tanh|pow|fabs|floor|ceil|fmod|atanh)$")  # fmt: skip


def _includes() -> list[str]:
    assert FW is not None
    subdirs = ("src/modules/interface", "src/modules/interface/controller", "src/hal/interface",
               "src/utils/interface/lighthouse")  # fmt: skip
    return [f"-I{FW / d}" for d in subdirs] + [f"-I{GEN}", f"-I{ADAPTER}"]


SOURCES = [ADAPTER / "hqsym_crazyflie.c", ADAPTER / "controller_hqsym.c"]
RUNTIME = [GEN / "hqsym_runtime.c", GEN / "hqsym_control_law_f32.c",
           GEN / "hqsym_params_valid_f32.c"]  # fmt: skip


@pytest.mark.parametrize("target", ["host", "cortex-m4f"])
def test_adapter_compiles_with_the_firmwares_flags(tmp_path: Path, target: str) -> None:
    cc = CC if target == "host" else shutil.which("arm-none-eabi-gcc")
    if cc is None:
        pytest.skip("arm-none-eabi-gcc not installed (.ci/run installs it)")
    flags = FIRMWARE_FLAGS + (M4 if target != "host" else [])
    objs = []
    for src in SOURCES + RUNTIME:
        obj = tmp_path / f"{src.stem}.o"
        proc = subprocess.run([cc, *flags, *_includes(), "-c", str(src), "-o", str(obj)],
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert "warning" not in proc.stderr
        objs.append(obj)
    if target == "host":
        return
    undefined = set()
    for obj in objs:
        out = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True, text=True,
                             check=True).stdout  # fmt: skip
        undefined |= {ln.split()[-1] for ln in out.splitlines() if ln.strip()}
    assert not [s for s in undefined if DOUBLE.match(s)], sorted(undefined)
    assert {"hqsym_update_f32", "sqrtf"} & undefined  # the float32 build, float libm
    heads = subprocess.run(["arm-none-eabi-objdump", "-h", str(objs[1])], capture_output=True,
                           text=True, check=True).stdout  # fmt: skip
    assert ".param.hqsym" in heads and ".log.hqsym" in heads
    text = (ADAPTER / "controller_hqsym.c").read_text()
    for name in ("mass", "kp", "kq", "zMax", "Jxx", "Jzz", "kwx", "h0"):
        assert f"PARAM_ADD(PARAM_FLOAT, {name}," in text
    for name in ("h", "eta1", "jumps", "status", "fallback", "kind"):
        assert re.search(rf"LOG_ADD\(LOG_\w+, {name},", text), name


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("cf") / "cf_sitl"
    flags = [f for f in FIRMWARE_FLAGS if f != "-Os"] + ["-O2"]
    proc = subprocess.run([CC, *flags, *_includes(), str(ADAPTER / "sitl" / "cf_sitl.c"),
                           *map(str, SOURCES + RUNTIME), "-lm", "-o", str(exe)],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return exe


def _fly(exe: Path, *args: str) -> dict[str, np.ndarray]:
    proc = subprocess.run([str(exe), *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(io.StringIO(proc.stdout)))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.mark.parametrize("radius", ["0.5", "1.0"])
@pytest.mark.parametrize("yaw0", ["178", "-178"])
def test_circle_from_178_deg_with_both_h0(sitl: Path, radius: str, yaw0: str) -> None:
    turns = {}
    for h0 in ("1", "-1"):
        r = _fly(sitl, "circle", radius, yaw0, h0, "20")
        assert np.all(r["status"] == 0) and r["jumps"][-1] == 0
        assert r["err"][-1] < 0.05, (h0, r["err"][-1])
        # the yaw error settles at a multiple of 360 deg: which one is the turn h(0) chose
        turn = r["yaw_rel_deg"][-1] - r["yaw_rel_deg"][0]
        assert abs((r["yaw_rel_deg"][-1] + 180.0) % 360.0 - 180.0) < 1.0
        turns[h0] = turn
    assert turns["1"] * turns["-1"] < 0, turns  # opposite turns for h(0) = +1 and -1
    assert abs(turns["1"]) > 170 and abs(turns["-1"]) > 170


def test_hover_from_170_deg_of_roll(sitl: Path) -> None:
    r = _fly(sitl, "hover", "170", "30")
    assert np.all(r["status"] == 0)
    assert r["err"][-1] < 0.05, r["err"][-1]
    assert r["err"].max() > 1.0  # it did fall first: the recovery is real


def test_fault_setpoints_give_the_documented_fallback(sitl: Path) -> None:
    r = _fly(sitl, "faults", "10")
    t = r["t"]

    def during(a: float, b: float) -> np.ndarray:
        return (t >= a + 0.005) & (t < b - 0.005)

    nan_window, zero_q = during(2.0, 2.5), during(4.0, 4.5)
    assert np.all(r["status"][nan_window] == 5)  # HQSYM_ERR_SETPOINT, logged
    assert np.all(r["status"][zero_q] == 6)  # HQSYM_ERR_SETPOINT_QUAT
    for window, start in ((nan_window, 2.0), (zero_q, 4.0)):
        fb = r["fallback"][window]
        tw = t[window]
        assert np.all(fb[tw < start + 0.1] == 1)  # HOLD for hold_time = 0.1 s
        assert np.all(fb[tw > start + 0.12] == 2)  # then LEVEL
        level = r["thrust"][window][tw > start + 0.12]
        assert np.allclose(level, 0.9 * 0.029 * 9.81, rtol=1e-6)  # 0.9 m g
    ok = during(3.0, 4.0) | during(5.0, 9.0)
    assert np.all(r["status"][ok] == 0) and np.all(r["fallback"][ok] == 0)
    # PARAM writes: kp = -1 is reverted (param_status 2), kp = 2.5 applied with the state kept
    assert np.all(r["kp"][during(6.0, 6.5)] == 3.0) and np.all(
        r["param_status"][during(6.0, 6.5)] == 2
    )
    assert np.all(r["kp"][during(6.5, 9.0)] == 2.5) and np.all(
        r["param_status"][during(6.5, 9)] == 0
    )
    i = int(np.searchsorted(t, 6.5))
    assert abs(r["z_z"][i] - r["z_z"][i - 1]) < 0.01 and r["z_z"][i] != 0
    # position-only setpoints from 7 s (kind 2), then mode.z disabled (kind 0: zero thrust)
    assert (
        np.all(r["kind"][during(7.0, 9.0)] == 2) and r["err"][int(np.searchsorted(t, 8.99))] < 0.05
    )
    assert np.all(r["kind"][during(9.0, 10.0)] == 0) and np.all(r["thrust"][during(9.0, 10.0)] == 0)


def test_app_folder_builds_the_generated_float32_sources() -> None:
    """The app's Kbuild and `make sources` name exactly the design's float32 sources."""
    manifest = (GEN / "hqsym_sources.cmake").read_text()
    f32 = re.search(r"set\(HQSYM_DESIGN_SOURCES_float32 ([^)]*)\)", manifest)
    assert f32 is not None
    sources = f32.group(1).split()
    app = ADAPTER / "app_hqsym"
    kbuild = (app / "src" / "hqsym" / "Kbuild").read_text()
    runtime_objs = re.findall(r"obj-y \+= (\S+)\.o", kbuild)
    linked = [s for s in sources if not s.startswith(("hqsym_diagnostics", "hqsym_jump_test",
                                                      "hqsym_plant_step"))]  # fmt: skip
    assert sorted(runtime_objs) == sorted(Path(s).stem for s in linked)
    makefile = (app / "Makefile").read_text()
    for name in linked:
        assert name in makefile
    assert "CONFIG_CONTROLLER_OOT=y" in (app / "app-config").read_text()

"""The Crazyflie adapter rendered per design (``hqsym generate --crazyflie``), against the
firmware's own headers.

The headers come from ``CRAZYFLIE_FIRMWARE_DIR`` (a crazyflie-firmware checkout; ``.ci/run`` points
it at the verbatim subset beside the checkout). Without it the tests that compile skip, saying so.

* The paper's adapter (``generated/crazyflie``) compiles with ``-Wall -Wextra -Werror`` for the
  host and for the Cortex-M4F with the firmware's flags, with no double-precision symbol, and its
  PARAM group and name table are one list.
* The rendered host SITL (1 kHz ticks, the controller at 500 Hz, a rigid body with a 4 % mass
  error, in the firmware's frames) flies the circle from +-178 deg with both h(0) and the
  recovery from 170 deg, and the fault cases: each defect of the adapter before the staging
  (unchecked J/kw/h0 writes, a NaN estimate latched by HOLD, PARAM writes that reset the fault
  monitor) is a flight compared with the same flight without the fault.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hqsym.codegen.crazyflie import adapter_defines, law_defaults, param_entries
from hqsym.design import default_design
from hqsym.vehicle import preset

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
CF = GEN / "crazyflie"
KP = float(np.float32(law_defaults(default_design())["kp"]))
"""The adapter's default kp (the tuned configuration's, as float32)."""


def firmware_dir() -> Path | None:
    """``$CRAZYFLIE_FIRMWARE_DIR`` when it holds the firmware's interface headers."""
    value = os.environ.get("CRAZYFLIE_FIRMWARE_DIR")
    if not value:
        return None
    path = Path(value)
    return path if (path / "src/modules/interface/stabilizer_types.h").is_file() else None


FW = firmware_dir()
CC = shutil.which("gcc")
needs_fw = pytest.mark.skipif(
    FW is None or CC is None,
    reason="set CRAZYFLIE_FIRMWARE_DIR to a crazyflie-firmware checkout (its "
    "src/modules/interface/stabilizer_types.h) to test the Crazyflie adapter",
)
M4 = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
DOUBLE = re.compile(r"^(__aeabi_d\w+|__aeabi_[fi]2d|sqrt|sin|cos|tan|atan2|exp|log|log1p|expm1|"
                    r"tanh|pow|fabs|floor|ceil|fmod|atanh)$")  # fmt: skip


def firmware_flags(prefix: str) -> list[str]:
    """The firmware's compile flags (its Makefile) with what the app adds to its own files (its
    src/Kbuild)."""
    return ["-std=gnu11", "-Os", "-fno-math-errno", "-Wall", "-Wextra", "-Werror",
            f"-D{prefix.upper()}_FLOAT32", "-DCONFIG_CONTROLLER_OOT", "-fno-fast-math",
            "-ffp-contract=off"]  # fmt: skip


def includes(gen: Path) -> list[str]:
    assert FW is not None
    subdirs = ("src/modules/interface", "src/modules/interface/controller", "src/hal/interface",
               "src/utils/interface/lighthouse")  # fmt: skip
    return [f"-I{FW / d}" for d in subdirs] + [f"-I{gen}", f"-I{gen / 'crazyflie'}"]


def sources(gen: Path, prefix: str) -> list[Path]:
    """The adapter, its entry points and the float32 runtime of the folder ``gen``."""
    cf = gen / "crazyflie"
    return [cf / f"{prefix}_crazyflie.c", cf / f"controller_{prefix}.c",
            gen / f"{prefix}_runtime.c", gen / f"{prefix}_control_law_f32.c",
            gen / f"{prefix}_params_valid_f32.c"]  # fmt: skip


def compile_m4f(tmp: Path, gen: Path, prefix: str) -> list[Path]:
    """Compile every adapter source for the M4F with the firmware's flags and -Werror; assert no
    warning and no double-precision symbol; return the objects."""
    cc = shutil.which("arm-none-eabi-gcc")
    if cc is None:
        pytest.skip("arm-none-eabi-gcc not installed (.ci/run installs it)")
    objs = []
    for src in sources(gen, prefix):
        obj = tmp / f"{src.stem}.o"
        proc = subprocess.run([cc, *firmware_flags(prefix), *M4, *includes(gen), "-c", str(src),
                               "-o", str(obj)], capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert "warning" not in proc.stderr
        objs.append(obj)
    undefined = set()
    for obj in objs:
        out = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True, text=True,
                             check=True).stdout  # fmt: skip
        undefined |= {ln.split()[-1] for ln in out.splitlines() if ln.strip()}
    assert not [s for s in undefined if DOUBLE.match(s)], sorted(undefined)
    assert {f"{prefix}_update_f32", "sqrtf"} & undefined  # the float32 build, float libm
    heads = subprocess.run(["arm-none-eabi-objdump", "-h", str(objs[1])], capture_output=True,
                           text=True, check=True).stdout  # fmt: skip
    assert f".param.{prefix}" in heads and f".log.{prefix}" in heads
    return objs


def build_sitl(tmp: Path, gen: Path, prefix: str) -> Path:
    """The rendered SITL harness of the folder ``gen``, built for the host with -Werror."""
    assert CC is not None
    exe = tmp / f"{prefix}_cf_sitl"
    flags = [f for f in firmware_flags(prefix) if f != "-Os"] + ["-O2"]
    harness = gen / "crazyflie" / "sitl" / f"{prefix}_cf_sitl.c"
    proc = subprocess.run([CC, *flags, *includes(gen), str(harness),
                           *map(str, sources(gen, prefix)), "-lm", "-o", str(exe)],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return exe


def build_probe(tmp: Path, name: str, source: str) -> Path:
    """A C probe ``source`` linked with the paper's adapter and float32 runtime (host, the
    firmware's flags at -O2, -Werror); skips without the firmware."""
    if FW is None or CC is None:
        pytest.skip("set CRAZYFLIE_FIRMWARE_DIR to test the Crazyflie adapter")
    src, exe = tmp / f"{name}.c", tmp / name
    src.write_text(source)
    flags = [f for f in firmware_flags("hqsym") if f != "-Os"] + ["-O2"]
    proc = subprocess.run([CC, *flags, *includes(GEN), str(src), *map(str, sources(GEN, "hqsym")),
                           "-lm", "-o", str(exe)], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return exe


def fly(exe: Path, *args: str) -> dict[str, np.ndarray]:
    """Run the SITL; its CSV as columns."""
    proc = subprocess.run([str(exe), *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(io.StringIO(proc.stdout)))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def check_circles(exe: Path) -> None:
    """The circle from +-178 deg with both h(0): < 5 cm after 20 s, opposite yaw turns."""
    for yaw0 in ("178", "-178"):
        turns = {}
        for h0 in ("1", "-1"):
            r = fly(exe, "circle", "1.0", yaw0, h0, "20")
            assert np.all(r["status"] == 0) and r["jumps"][-1] == 0
            assert r["err"][-1] < 0.05, (yaw0, h0, r["err"][-1])
            # the yaw error settles at a multiple of 360 deg: which one is the turn h(0) chose
            assert abs((r["yaw_rel_deg"][-1] + 180.0) % 360.0 - 180.0) < 1.0
            turns[h0] = r["yaw_rel_deg"][-1] - r["yaw_rel_deg"][0]
        assert turns["1"] * turns["-1"] < 0, turns  # opposite turns for h(0) = +1 and -1
        assert abs(turns["1"]) > 170 and abs(turns["-1"]) > 170


def check_recovery(exe: Path) -> None:
    """From 170 deg of roll: it falls first, then holds within 5 cm after 30 s."""
    r = fly(exe, "hover", "170", "30")
    assert np.all(r["status"] == 0) and r["bad_ticks"][-1] == 0
    assert r["err"][-1] < 0.05, r["err"][-1]
    assert r["err"].max() > 0.1  # it did fall first: the recovery is real


# ---------------------------------------------------------------- the rendered adapter ---


def test_param_group_and_name_table_are_one_list() -> None:
    """Every law parameter, runtime option and adapter parameter is a PARAM entry on the staged
    copy with the callback, and the adapter's name table lists the same names in order."""
    entries = param_entries(default_design())
    controller = (CF / "controller_hqsym.c").read_text()
    entry = (r"PARAM_ADD_WITH_CALLBACK\(PARAM_FLOAT, (\w+), &hqsym_cf_self\.staged\."
             r"([\w.\[\]]+), &hqsym_param_written\)")  # fmt: skip
    group = re.findall(entry, controller)
    assert group == [(e.name, e.field) for e in entries]
    assert "PARAM_ADD(" not in controller  # no entry without the staging callback
    table = re.findall(r'\{"(\w+)", offsetof\(hqsym_cf_config_t, ([\w.\[\]]+)\)\}',
                       (CF / "hqsym_crazyflie.c").read_text())  # fmt: skip
    assert table == group
    names = [e.name for e in entries]
    for name in ("mass", "kp", "kq", "zMax", "bMax", "staleTime", "fbThrust", "Jxx", "kwz",
                 "tauMaxX", "h0"):  # fmt: skip
        assert name in names
    for name in ("h", "eta1", "jumps", "status", "fallback", "kind", "paramStatus", "faults",
                 "holdRelatch", "gyroFaults", "gyroSaturated"):  # fmt: skip
        assert re.search(rf"LOG_ADD\(LOG_\w+, {name},", controller), name


def test_torque_bounds_are_what_the_motors_can_produce() -> None:
    """tau_max per axis equals the largest torque over every motor-thrust vector in
    [0, f_max]^4 (a brute-force search on the vehicle's allocation), and the header says so."""
    v = preset("crazyflie")
    f = v.motor_thrust_limit
    grid = np.linspace(0.0, f, 5)
    motors = np.stack(np.meshgrid(grid, grid, grid, grid), -1).reshape(-1, 4)
    wrench = motors @ v.allocation().T  # (T, tau_x, tau_y, tau_z)
    d = adapter_defines()
    assert np.isclose(np.abs(wrench[:, 1]).max(), d["TAU_MAX_XY"], rtol=1e-6)
    assert np.isclose(np.abs(wrench[:, 2]).max(), d["TAU_MAX_XY"], rtol=1e-6)
    assert np.isclose(np.abs(wrench[:, 3]).max(), d["TAU_MAX_Z"], rtol=1e-6)
    header = (CF / "hqsym_crazyflie.h").read_text()
    assert f"#define HQSYM_CF_TAU_MAX_XY {d['TAU_MAX_XY']!r}f" in header
    assert f"#define HQSYM_CF_MASS {v.mass!r}f" in header


@needs_fw
@pytest.mark.parametrize("target", ["host", "cortex-m4f"])
def test_adapter_compiles_with_the_firmwares_flags(tmp_path: Path, target: str) -> None:
    if target == "cortex-m4f":
        compile_m4f(tmp_path, GEN, "hqsym")
        return
    assert CC is not None
    for src in sources(GEN, "hqsym"):
        proc = subprocess.run([CC, *firmware_flags("hqsym"), *includes(GEN), "-c", str(src),
                               "-o", str(tmp_path / f"{src.stem}.o")],
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if FW is None or CC is None:
        pytest.skip("set CRAZYFLIE_FIRMWARE_DIR to test the Crazyflie adapter")
    return build_sitl(tmp_path_factory.mktemp("cf"), GEN, "hqsym")


def test_circle_from_178_deg_with_both_h0(sitl: Path) -> None:
    check_circles(sitl)


def test_recovery_from_170_deg_of_roll(sitl: Path) -> None:
    check_recovery(sitl)


def test_fault_setpoints_give_the_documented_fallback(sitl: Path) -> None:
    r = fly(sitl, "faults", "10")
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
    # PARAM writes of kp: -1 is reverted (param_status 2), 1.25 kp applied with the state kept
    watch = r["watch"].astype(np.float32)  # printed with 9 digits: exact in float32
    assert np.all(watch[during(6.0, 6.5)] == np.float32(KP))
    assert np.all(r["param_status"][during(6.0, 6.5)] == 2)
    assert np.all(watch[during(6.5, 9.0)] == np.float32(1.25) * np.float32(KP))
    assert np.all(r["param_status"][during(6.5, 9)] == 0)
    i = int(np.searchsorted(t, 6.5))
    assert abs(r["z_z"][i] - r["z_z"][i - 1]) < 0.01 and r["z_z"][i] != 0
    # position-only setpoints from 7 s (kind 2), then mode.z disabled (kind 0: zero thrust)
    assert np.all(r["kind"][during(7.0, 9.0)] == 2)
    assert r["err"][int(np.searchsorted(t, 8.99))] < 0.05
    assert np.all(r["kind"][during(9.0, 10.0)] == 0) and np.all(r["thrust"][during(9.0, 10.0)] == 0)


# ---------------------------------------------------------------- defect 1: PARAM writes ---

FLIGHT = ("hover", "60", "4")  # a 60 deg roll to recover from: a rate kick in every axis
SAME = ("x", "y", "z", "status", "fallback", "h", "thrust", "tx", "ty", "tz", "z_z", "rejected")


@pytest.mark.parametrize(
    "name,value",
    [("Jxx", "nan"), ("Jyy", "-1e-5"), ("Jzz", "1e30"), ("Jxx", "1e-3"),  # 1e-3 > Jyy + Jzz
     ("kwx", "nan"), ("kwy", "-200"), ("kwz", "1e9"), ("kwx", "0"), ("tauMaxX", "inf"),
     ("h0", "0.5"), ("h0", "nan"), ("kp", "-1"), ("mass", "nan"), ("staleTime", "1e9")],
)  # fmt: skip
def test_a_rejected_param_write_never_reaches_the_controller(
    sitl: Path, name: str, value: str
) -> None:
    """The flight with the rejected write at 0.5 s is the flight without it, bit for bit in every
    logged command and state; paramStatus is 2 from the write on, the value in use never
    changes. (Before the staging: a NaN inertia made 10,001 commands NaN, a negative or huge one
    gave torques of 1e9 to 1e33.)"""
    base = fly(sitl, *FLIGHT, f"watch:{name}")
    hit = fly(sitl, *FLIGHT, f"param@0.5:{name}={value}", f"watch:{name}")
    for col in SAME:
        np.testing.assert_array_equal(hit[col], base[col], err_msg=col)
    np.testing.assert_array_equal(hit["watch"], base["watch"])
    after = hit["t"] >= 0.5  # the write lands on a 500 Hz tick: applied (or not) at once
    assert np.all(hit["param_status"][after] == 2) and np.all(hit["param_status"][~after] == 0)
    assert hit["param_rejects"][-1] == 1 and hit["param_sets"][-1] == 0
    assert hit["bad_ticks"][-1] == 0 and hit["max_torque"][-1] <= adapter_defines()["TAU_MAX_XY"]


def test_a_valid_param_write_is_applied_on_the_next_tick_with_the_state_kept(sitl: Path) -> None:
    r = fly(sitl, *FLIGHT, "param@0.5:kwx=150", "watch:kwx")
    base = fly(sitl, *FLIGHT, "watch:kwx")
    before = r["t"] < 0.5
    np.testing.assert_array_equal(r["x"][before], base["x"][before])
    from hqsym.codegen.crazyflie import rate_gain_defaults

    kwx = float(np.float32(rate_gain_defaults(default_design())[0]))  # the shipped default
    assert np.all(r["watch"][r["t"] >= 0.51] == 150.0)
    np.testing.assert_allclose(r["watch"][before], kwx, rtol=1e-6)  # printed with 9 digits
    assert r["param_sets"][-1] == 1 and r["param_rejects"][-1] == 0
    # the same recovery with a slightly softer roll loop: the error at 4 s within 5 % of it
    assert abs(r["err"][-1] - base["err"][-1]) < 0.05 * base["err"][-1]
    assert r["bad_ticks"][-1] == 0


# ---------------------------------------------------------------- defect 2: HOLD latch -----


@pytest.mark.parametrize("fault", ["nanpos", "nanquat"])
def test_hold_latches_only_a_finite_estimate(sitl: Path, fault: str) -> None:
    """HOLD entered on a tick whose estimate is NaN latches the next finite one: the vehicle
    holds where it was (before: every later call rejected, a 64 m descent in 10 s)."""
    r = fly(sitl, "hover", "0", "10", f"{fault}@2-2.004", "hold@2-9")
    t = r["t"]
    held = (t >= 2.1) & (t < 9.0)
    assert np.all(r["kind"][held] == 3) and np.all(r["status"][held] == 0)
    assert np.all(r["hold_latched"][held] == 1) and r["relatch"][-1] == 1
    # it holds where it was when HOLD began (within 2 cm, the integrator still settling)
    i = int(np.searchsorted(t, 2.0))
    assert np.abs(r["z"][held] - r["z"][i]).max() < 0.02
    assert np.abs(r["x"][held] - r["x"][i]).max() < 0.02
    assert r["bad_ticks"][-1] == 0


# ---------------------------------------------------------------- defect 3: the monitor ----


def test_param_writes_keep_the_fault_monitor(sitl: Path) -> None:
    """A frozen estimate is rejected as STALE whether or not a parameter is set every 40 ms, and
    the flight is the same flight (before: 0 rejections with the writes, 949 without). The
    writes alternate h0 between -1 and +1: a real set each time (a write of the value in use
    decides nothing), and h0 acts only at a reset, so the flight is unchanged."""
    writes = [f"param@{2.0 + 0.04 * k:.2f}:h0={1 if k % 2 else -1}" for k in range(50)]
    base = fly(sitl, "hover", "0", "6", "frozen@2-4")
    hit = fly(sitl, "hover", "0", "6", "frozen@2-4", *writes)
    assert base["stale"][-1] > 800  # 2 s frozen, rejected after stale_time = 0.1 s
    assert hit["stale"][-1] == base["stale"][-1]
    assert hit["param_sets"][-1] == 50
    for col in SAME:
        np.testing.assert_array_equal(hit[col], base[col], err_msg=col)
    # and the fallback held the last command first (the monitor kept n_accepted): HOLD, LEVEL
    fb = hit["fallback"][(hit["t"] > 2.1) & (hit["t"] < 4.0)]
    assert fb[0] == 1 and fb[-1] == 2


# ---------------------------------------------------------------- gyro faults -------------


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_a_non_finite_gyro_disables_the_rate_loop_for_its_ticks(sitl: Path, value: str) -> None:
    r = fly(sitl, "hover", "0", "4", f"gyro@2-2.1:{value}")
    win = (r["t"] >= 2.0) & (r["t"] < 2.1)
    assert r["gyro_faults"][-1] == 50  # 0.1 s of 500 Hz ticks
    assert r["gyro_saturated"][-1] == 0
    assert np.all(r["tx"][win] == 0) and np.all(r["ty"][win] == 0) and np.all(r["tz"][win] == 0)
    assert np.all(r["status"] == 0) and r["bad_ticks"][-1] == 0
    assert r["err"][-1] < 0.01


@pytest.mark.parametrize("value", ["3000", "-2000.5", "2000", "1e30"])
def test_a_saturated_gyro_is_clamped_and_the_rate_loop_keeps_acting(sitl: Path, value: str) -> None:
    """A reading at or beyond the range is a measurement (the body spins at least that fast):
    no fault, the rate loop acts on the clamped value, so the roll torque opposes the spin."""
    r = fly(sitl, "hover", "0", "6", f"gyro@2-2.1:{value}")
    win = (r["t"] >= 2.0) & (r["t"] < 2.1)
    assert r["gyro_faults"][-1] == 0 and r["bad_ticks"][-1] == 0
    # 50 injected ticks (0.1 s at 500 Hz); the loop's answer to the false reading spins the real
    # body past the range for a few ticks more, and those readings are clamped too
    assert r["gyro_saturated"][-1] >= 50
    # the x reading is +-2000 deg/s after the clamp: the loop drives against it, at tau_max
    sign = 1.0 if float(value) > 0 else -1.0
    tau = adapter_defines()["TAU_MAX_XY"]
    np.testing.assert_allclose(r["tx"][win], -sign * tau, rtol=1e-6)
    assert r["err"][-1] < 0.01


def test_torque_commands_stay_within_the_vehicles_bounds(sitl: Path) -> None:
    r = fly(sitl, "hover", "170", "3")
    assert r["max_torque"][-1] == pytest.approx(adapter_defines()["TAU_MAX_XY"], rel=1e-6)
    assert np.abs(r["tz"]).max() <= adapter_defines()["TAU_MAX_Z"] * (1 + 1e-6)


def test_bad_sitl_arguments_exit_2(sitl: Path) -> None:
    for args in (["circle"], ["hover", "0", "1", "param@1:nope=1"], ["hover", "0", "1", "x@1"],
                 ["hover", "0", "-1"]):  # fmt: skip
        proc = subprocess.run([str(sitl), *args], capture_output=True, text=True)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, args


# ---------------------------------------------------------------- the app folder ----------


def test_make_sources_needs_no_firmware_tree(tmp_path: Path) -> None:
    """`make sources` in a copy of the rendered folder copies exactly the float32 sources the
    app's Kbuild builds, with CRAZYFLIE_FIRMWARE_DIR unset."""
    if shutil.which("make") is None:
        pytest.skip("make not installed")
    gen = tmp_path / "gen"
    shutil.copytree(GEN, gen)
    env = {k: v for k, v in os.environ.items() if k != "CRAZYFLIE_FIRMWARE_DIR"}
    app = gen / "crazyflie" / "app_hqsym"
    proc = subprocess.run(["make", "-C", str(app), "sources"], capture_output=True, text=True,
                          env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    built = re.findall(r"obj-y \+= (\S+)\.o", (app / "src" / "hqsym" / "Kbuild").read_text())
    copied = sorted(p.name for p in (app / "src" / "hqsym").glob("*.c"))
    assert copied == sorted(f"{b}.c" for b in built)
    top = re.findall(r"obj-y \+= (\S+)\.o", (app / "src" / "Kbuild").read_text())
    for obj in top:
        assert (app / "src" / f"{obj}.c").is_file(), obj
    # the copies are not part of the generated folder: --check stays clean
    check = subprocess.run([sys.executable, "-m", "hqsym.cli", "generate", "--check", "--out",
                            str(gen)], capture_output=True, text=True)  # fmt: skip
    assert check.returncode == 0, check.stdout[-2000:] + check.stderr
    # a folder without the generated sources: one line, exit 2
    lonely = tmp_path / "lonely"
    shutil.copytree(app, lonely)
    proc = subprocess.run(["make", "-C", str(lonely), "sources"], capture_output=True, text=True,
                          env=env)  # fmt: skip
    assert proc.returncode != 0 and "does not hold the design's C" in proc.stderr


# ---------------------------------------------------------------- a user's design ---------

USER_DESIGN = '''
import math
import casadi as ca
from hqsym.controller import ControllerSpec
from hqsym.design import Design
from hqsym.params import Parameter
from hqsym.position_law import PositionLaw


class SoftPD(PositionLaw):
    """An algebraic-saturation PD with its own velocity weight (written outside hqsym)."""

    parameters = (Parameter("vel_weight", default=1.2, lower=0.5, upper=3.0, unit="-",
                            doc="extra weight of the velocity in s"),)

    def _s(self, p0, v0, P):
        return P.kp * p0 + P.vel_weight * P.kv * v0

    def ubar0(self, p0, v0, P):
        y = self._s(p0, v0, P) / P.L
        return -P.L * y / ca.sqrt(1 + y**2)

    def Vbar0(self, p0, v0, P):
        y = self._s(p0, v0, P) / P.L
        return ca.sum1(P.L**2 * (ca.sqrt(1 + y**2) - 1)) + P.kp / 2 * ca.dot(v0, v0)

    def ubar0_sup(self, P):
        return math.sqrt(3.0) * P.L


DESIGN = Design(spec=ControllerSpec(law=SoftPD()), prefix="soft"{extra})
'''


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hqsym.cli", *args], capture_output=True,
                          text=True, cwd=cwd)  # fmt: skip


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("user")
    (tmp / "soft.py").write_text(textwrap.dedent(USER_DESIGN.format(extra="")))
    proc = _cli("generate", "--design", "soft.py", "--out", "out", "--crazyflie", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    return tmp


def test_a_users_design_gets_its_adapter(user_folder: Path) -> None:
    out = user_folder / "out"
    cf = out / "crazyflie"
    for rel in (
        "soft_crazyflie.h",
        "soft_crazyflie.c",
        "controller_soft.c",
        "sitl/soft_cf_sitl.c",
        "app_soft/Makefile",
        "app_soft/Kbuild",
        "app_soft/app-config",
        "app_soft/src/Kbuild",
        "app_soft/src/soft_app.c",
        "app_soft/src/soft/Kbuild",
    ):
        assert (cf / rel).is_file(), rel
    text = (cf / "controller_soft.c").read_text()
    assert "PARAM_GROUP_START(soft)" in text and "LOG_GROUP_START(soft)" in text
    assert (
        "PARAM_ADD_WITH_CALLBACK(PARAM_FLOAT, velWeight, &soft_cf_self.staged.law.vel_weight,"
        in text
    )
    assert "hqsym_" not in text.split("*/", 1)[1]  # the design's names throughout
    # the manifest records the option: --check reuses it, and sees drift in the adapter
    assert _cli("generate", "--design", "soft.py", "--out", "out", "--check",
                cwd=user_folder).returncode == 0  # fmt: skip
    path = cf / "soft_crazyflie.c"
    good = path.read_text()
    path.write_text(good.replace("HQSYM", "XX").replace("self->pending = 1;", "(void)0;"))
    try:
        proc = _cli("generate", "--design", "soft.py", "--out", "out", "--check", cwd=user_folder)
        assert proc.returncode == 1 and "soft_crazyflie.c" in proc.stdout
    finally:
        path.write_text(good)


@needs_fw
def test_a_users_adapter_compiles_for_the_m4f_and_flies(user_folder: Path, tmp_path: Path) -> None:
    out = user_folder / "out"
    compile_m4f(tmp_path, out, "soft")
    exe = build_sitl(tmp_path, out, "soft")
    check_circles(exe)
    check_recovery(exe)
    # the design's own parameter is a PARAM entry: a valid write applies, a bad one reverts
    r = fly(exe, "hover", "0", "2", "param@0.5:velWeight=2", "watch:velWeight")
    assert np.all(r["watch"][r["t"] > 0.51] == 2.0) and r["param_sets"][-1] == 1
    r = fly(exe, "hover", "0", "2", "param@0.5:velWeight=9", "watch:velWeight")
    assert np.all(r["watch"].astype(np.float32) == np.float32(1.2)) and r["param_rejects"][-1] == 1


@needs_fw
@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
def test_cmake_builds_the_sitl_target_of_any_design(user_folder: Path, tmp_path: Path) -> None:
    assert FW is not None
    build = tmp_path / "build"
    cfg = subprocess.run(["cmake", "-S", str(ROOT / "c_runtime"), "-B", str(build),
                          f"-DHQSYM_GENERATED_DIR={user_folder / 'out'}",
                          f"-DCRAZYFLIE_FIRMWARE_DIR={FW}"],
                         capture_output=True, text=True)  # fmt: skip
    assert cfg.returncode == 0, cfg.stderr
    assert "Crazyflie adapter soft_crazyflie" in cfg.stdout
    proc = subprocess.run(["cmake", "--build", str(build), "--target", "soft_cf_sitl", "-j2"],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr
    r = fly(build / "soft_cf_sitl", "hover", "170", "30")
    assert r["err"][-1] < 0.05
    # a folder without the adapter: the configure log says why
    plain = tmp_path / "plain"
    assert _cli("generate", "--design", str(user_folder / "soft.py"), "--out",
                str(plain)).returncode == 0  # fmt: skip
    cfg = subprocess.run(["cmake", "-S", str(ROOT / "c_runtime"), "-B", str(tmp_path / "b2"),
                          f"-DHQSYM_GENERATED_DIR={plain}", f"-DCRAZYFLIE_FIRMWARE_DIR={FW}"],
                         capture_output=True, text=True)  # fmt: skip
    assert cfg.returncode == 0 and "no Crazyflie adapter target" in cfg.stdout
    assert "hqsym generate --crazyflie" in cfg.stdout


def test_a_design_without_float32_gets_one_line(tmp_path: Path) -> None:
    (tmp_path / "d.py").write_text(
        textwrap.dedent(USER_DESIGN.format(extra=', precisions=("double",)'))
    )
    proc = _cli("generate", "--design", "d.py", "--out", "out", "--crazyflie", cwd=tmp_path)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "float32" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "out").exists()


def test_the_adapter_defaults_are_the_tuned_ones_and_the_runtimes_stay_the_papers() -> None:
    """<prefix>_cf_defaults carries the gains of hqsym's tuned crazyflie configuration (one source:
    the committed TOML); <prefix>_params_default keeps the paper's."""
    from hqsym.codegen.crazyflie import TUNED
    from hqsym.config import load_config
    from hqsym.params import Params

    tuned = load_config(TUNED).params
    adapter = (CF / "hqsym_crazyflie.c").read_text()
    runtime = (GEN / "hqsym_runtime.c").read_text()
    paper = Params()
    for name in ("kp", "kv", "L", "K", "kq", "kz"):
        assert getattr(tuned, name) != getattr(paper, name), name
        assert f"c->law.{name} = {getattr(tuned, name)!r}f;" in adapter, name
        assert f"params->{name} = HQ_R({getattr(paper, name)!r});" in runtime, name


def test_a_tuned_configuration_becomes_the_adapters_defaults(tmp_path: Path) -> None:
    """--crazyflie-config: the configuration's gains (the design's own parameter included) are
    rendered into <prefix>_cf_defaults, the manifest records the file relative to the folder, and
    --check from another folder reuses it (and sees a change to it)."""
    (tmp_path / "soft.py").write_text(textwrap.dedent(USER_DESIGN.format(extra="")))
    envelope = "b_max = 2.5\nK = 2.75\nz_max = 8.25\n"  # the crazyflie's disturbance envelope
    (tmp_path / "tuned.toml").write_text("kp = 7.5\nvel_weight = 2.25\n" + envelope)
    proc = _cli("generate", "--design", "soft.py", "--out", "out", "--crazyflie-config",
                "tuned.toml", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "out" / "crazyflie" / "soft_crazyflie.c").read_text()
    assert "c->law.kp = 7.5f;" in text and "c->law.vel_weight = 2.25f;" in text
    assert "default gains: ../../tuned.toml" in text  # relative to crazyflie/, the file's folder
    import json

    manifest = json.loads((tmp_path / "out" / "hqsym-manifest.json").read_text())
    assert manifest["options"] == {"crazyflie": True, "crazyflie_config": "../tuned.toml"}
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    check = ("generate", "--design", "../soft.py", "--out", "../out", "--check")
    assert _cli(*check, cwd=elsewhere).returncode == 0
    (tmp_path / "tuned.toml").write_text("kp = 8.0\nvel_weight = 2.25\n" + envelope)
    proc = _cli(*check, cwd=elsewhere)
    assert proc.returncode == 1 and "c->law.kp = 8.0f;" in proc.stdout
    bad = _cli("generate", "--design", "soft.py", "--out", "o2", "--crazyflie-config", "nope.toml",
               cwd=tmp_path)  # fmt: skip
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    (tmp_path / "broken.toml").write_text("kp = -1\n")
    bad = _cli("generate", "--design", "soft.py", "--out", "o3", "--crazyflie-config",
               "broken.toml", cwd=tmp_path)  # fmt: skip
    assert bad.returncode == 2 and "kp" in bad.stderr and "Traceback" not in bad.stderr


def test_the_rate_loop_gains_of_a_configuration_become_the_adapters_defaults(
    tmp_path: Path,
) -> None:
    """``[rate_loop] kw`` of a --crazyflie-config renders kwx kwy kwz; without it the vehicle's
    rate gain (HQSYM_CF_KW) is every axis's, and the shipped adapter has the tuned file's."""
    from hqsym.codegen.crazyflie import TUNED, rate_gain_defaults
    from hqsym.config import load_config

    shipped = (CF / "hqsym_crazyflie.c").read_text()
    tuned = load_config(TUNED).rate_gain or (adapter_defines()["KW"],) * 3
    assert rate_gain_defaults(default_design()) == tuned
    for i, k in enumerate(tuned):
        assert f"c->cf.kw[{i}] = {float(np.float32(k))!r}f;" in shipped or (
            f"c->cf.kw[{i}] = {k!r}f;" in shipped
        ), i
    (tmp_path / "soft.py").write_text(textwrap.dedent(USER_DESIGN.format(extra="")))
    (tmp_path / "tuned.toml").write_text(  # b_max at the crazyflie's envelope, K and z_max to match
        "kp = 7.5\nb_max = 2.5\nK = 2.75\nz_max = 8.25\n[rate_loop]\nkw = [90.0, 91.0, 12.5]\n"
    )
    proc = _cli("generate", "--design", "soft.py", "--out", "out", "--crazyflie-config",
                "tuned.toml", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "out" / "crazyflie" / "soft_crazyflie.c").read_text()
    for line in ("c->cf.kw[0] = 90.0f;", "c->cf.kw[1] = 91.0f;", "c->cf.kw[2] = 12.5f;"):
        assert line in text, line


# ---------------------------------------------------------------- the rate loop's lead -----

LEAD_PROBE = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "controller.h"
#include "hqsym_crazyflie.h"
int main(int argc, char **argv) {
    hqsym_cf_t *cf = hqsym_cf_instance();
    control_t control;
    setpoint_t sp;
    sensorData_t sn;
    state_t st;
    uint32_t tick;
    if (argc != 3) {
        return 2;
    }
    memset(&sp, 0, sizeof(sp));
    memset(&st, 0, sizeof(st));
    memset(&sn, 0, sizeof(sn));
    *hqsym_cf_param(cf, "motorTau") = (float)atof(argv[1]);
    *hqsym_cf_param(cf, "leadRatio") = (float)atof(argv[2]);
    controllerOutOfTreeInit();
    if (!controllerOutOfTreeTest()) {
        printf("no controller\n");
        return 0;
    }
    if (cf->param_status != 0) { /* rejected at init: the defaults fly */
        printf("rejected %d %.9g %.9g\n", cf->param_status, cf->applied.cf.motor_tau,
               cf->applied.cf.lead_ratio);
        return 0;
    }
    sp.mode.x = sp.mode.y = sp.mode.z = modeAbs;
    sp.position.z = 1.0f;
    st.position.z = 1.0f;
    st.attitudeQuaternion.w = 1.0f;
    for (tick = 0; tick < 40; tick += 2) { /* 500 Hz ticks, a rate step the loop answers */
        sn.gyro.x = tick < 10 ? 0.0f : 30.0f;
        sn.gyro.y = tick < 10 ? 0.0f : -20.0f;
        sn.gyro.z = 10.0f;
        st.position.x = 0.001f * (float)tick; /* a moving estimate: not frozen */
        controllerOutOfTree(&control, &sp, &sn, &st, tick);
        printf("%.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", cf->out.omega[0], cf->out.omega[1],
               cf->out.omega[2], sn.gyro.x, sn.gyro.y, sn.gyro.z, control.torqueX,
               control.torqueY, control.torqueZ);
    }
    return 0;
}
"""


def test_the_adapters_lead_is_the_documented_filter(tmp_path: Path) -> None:
    """motorTau, leadRatio: the torque of each 500 Hz tick is des + (1/r - 1) (des - lp) with lp
    the backward-Euler low-pass of des (time constant r motorTau), des the clipped rate loop's
    torque, all recomputed here from the logged omega and gyro (float32: rtol 1e-4); (0, 1) is
    no lead; a motorTau beyond 0.2 s or a leadRatio below 0.1 is refused at init."""
    exe = build_probe(tmp_path, "lead", LEAD_PROBE)
    d = adapter_defines()
    J = np.array([d["JXX"], d["JYY"], d["JZZ"]])
    from hqsym.codegen.crazyflie import rate_gain_defaults

    kw = np.array(rate_gain_defaults(default_design()))
    lim = np.array([d["TAU_MAX_XY"], d["TAU_MAX_XY"], d["TAU_MAX_Z"]])
    flip = np.array([1.0, -1.0, -1.0])  # firmware frame <-> hqsym's
    for tau_m, ratio in ((0.035, 0.3), (0.0, 1.0), (0.05, 0.6)):
        out = subprocess.run([str(exe), repr(tau_m), repr(ratio)], capture_output=True,
                             text=True, check=True).stdout  # fmt: skip
        rows = np.array([[float(x) for x in ln.split()] for ln in out.splitlines()])
        lead = tau_m > 0 and ratio < 1
        a = 0.002 / (ratio * tau_m + 0.002) if lead else 1.0
        boost = 1.0 / ratio - 1.0 if lead else 0.0
        lp = np.zeros(3)
        for row in rows:
            omega, w = row[0:3], np.radians(row[3:6]) * flip
            des = np.clip(J * kw * (omega - w) + np.cross(w, J * w), -lim, lim)
            lp = lp + a * (des - lp)
            tau = np.clip(des + boost * (des - lp), -lim, lim) * flip
            np.testing.assert_allclose(row[6:9], tau, rtol=1e-4, atol=1e-9)
    from hqsym.codegen.crazyflie import lead_defaults

    tau0, ratio0 = (float(np.float32(x)) for x in lead_defaults(default_design()))
    for bad in (("0.3", "0.5"), ("0.03", "0.05"), ("nan", "0.5"), ("0.03", "1.5")):
        out = subprocess.run([str(exe), *bad], capture_output=True, text=True, check=True).stdout
        word, status, tau, ratio = out.split()  # HQSYM_ERR_PARAM: kept out, the defaults fly
        assert (word, status) == ("rejected", "2"), bad
        assert float(tau) == pytest.approx(tau0, rel=1e-7) and float(ratio) == pytest.approx(
            ratio0, rel=1e-7
        ), bad


# ---------------------------------------------------------------- the parameter lifecycle --

LIFECYCLE_PROBE = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "controller.h"
#include "hqsym_crazyflie.h"

static setpoint_t sp;
static sensorData_t sn;
static state_t st;
static control_t control;
static uint32_t tick;

static void ticks(int n) { /* n 500 Hz ticks of a hover at (0, 0, 1), a live estimate */
    int i;
    for (i = 0; i < n; ++i, tick += 2) {
        st.position.x = 1e-4f * (float)(tick % 7);
        controllerOutOfTree(&control, &sp, &sn, &st, tick);
    }
}

static void put(hqsym_cf_t *cf, const char *name, float v, int callback) {
    *hqsym_cf_param(cf, name) = v; /* the param task's write ... */
    if (callback) {
        hqsym_cf_params_written(cf); /* ... then its callback */
    }
}

static void report(const char *what, hqsym_cf_t *cf) {
    printf("%s test=%d status=%d rejects=%u sets=%u thrust=%.9g finite=%d jxx=%.9g sjxx=%.9g "
           "kp=%.9g latched=%d relatch=%u update=%d\n", what, (int)controllerOutOfTreeTest(),
           cf->param_status, (unsigned)cf->n_param_rejected, (unsigned)cf->n_param_sets,
           control.thrustSi, isfinite(control.thrustSi) && isfinite(control.torqueX),
           cf->applied.cf.J[0], cf->staged.cf.J[0], cf->applied.law.kp, cf->hold_latched,
           (unsigned)cf->n_hold_relatch, cf->status);
}

int main(int argc, char **argv) {
    hqsym_cf_t *cf = hqsym_cf_instance();
    const char *c = argc > 1 ? argv[1] : "";
    sp.mode.x = sp.mode.y = sp.mode.z = modeAbs;
    sp.position.z = 1.0f;
    st.position.z = 1.0f;
    st.attitudeQuaternion.w = 1.0f;
    controllerOutOfTreeInit();
    ticks(50);
    if (strcmp(c, "switch") == 0) { /* 1: a rule-breaking write staged, then a switch to us */
        put(cf, "Jxx", NAN, 0);      /* no tick processed it: another controller flies */
        controllerOutOfTreeInit();   /* stabilizer.controller changed: controllerInit */
        ticks(50);
        report("after-switch", cf);
        put(cf, "kp", 7.5f, 1);      /* a later valid write is applied */
        ticks(2);
        report("after-write", cf);
    } else if (strcmp(c, "hold") == 0) { /* 2: HOLD entered on a finite, out-of-bounds tick */
        sp.mode.x = sp.mode.y = modeVelocity;
        st.position.x = 1e30f;
        controllerOutOfTree(&control, &sp, &sn, &st, tick);
        tick += 2;
        report("entered", cf);
        st.position.x = 0.0f;
        controllerOutOfTree(&control, &sp, &sn, &st, tick);
        tick += 2;
        ticks(100);
        report("after", cf);
    } else if (strcmp(c, "late") == 0) { /* 3: a late callback after a rejected set */
        put(cf, "kp", 7.5f, 1);
        put(cf, "Jxx", NAN, 0);
        ticks(1);
        report("rejected", cf);
        hqsym_cf_params_written(cf); /* Jxx's callback, late */
        ticks(2);
        report("late-callback", cf);
    } else if (strcmp(c, "triple") == 0 || strcmp(c, "staged") == 0) { /* 4: J, one at a time */
        const float J[3] = {1.0e-4f, 1.0e-4f, 1.8e-4f}; /* valid only together */
        const char *names[3] = {"Jxx", "Jyy", "Jzz"};
        int i;
        if (c[0] == 's') {
            cf->staging = 1;
            hqsym_cf_staging_written(cf);
        }
        for (i = 0; i < 3; ++i) {
            put(cf, names[i], J[i], 1);
            ticks(5); /* radio packets, ticks between them */
        }
        report("written", cf);
        if (c[0] == 's') {
            cf->apply = 1;
            hqsym_cf_apply_written(cf);
            ticks(2);
            report("applied", cf);
            printf("J %.9g %.9g %.9g apply=%d\n", cf->applied.cf.J[0], cf->applied.cf.J[1],
                   cf->applied.cf.J[2], cf->apply);
        }
    } else {
        return 2;
    }
    return 0;
}
"""


def _states(exe: Path, case: str) -> dict[str, dict[str, str]]:
    out = subprocess.run([str(exe), case], capture_output=True, text=True, check=True).stdout
    rows: dict[str, dict[str, str]] = {}
    for line in out.splitlines():
        head, *pairs = line.split()
        rows[head] = dict(p.split("=", 1) for p in pairs if "=" in p)
        if head == "J":
            rows[head] = {"J": " ".join(pairs[:3]), **dict(p.split("=") for p in pairs[3:])}
    return rows


@pytest.fixture(scope="module")
def lifecycle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_probe(tmp_path_factory.mktemp("life"), "life", LIFECYCLE_PROBE)


def test_a_switch_with_a_rule_breaking_staged_set_keeps_a_controller(lifecycle: Path) -> None:
    """Defect 1: Jxx = NaN staged while another controller flies, then a switch to hqsym
    (controllerInit). Before: init failed, every tick 'not initialised', zero thrust, and no write
    could recover. Now: the staged value is reverted and counted, the controller starts on the
    last applied set and flies (finite thrust near m g), and a later valid write is applied."""
    r = _states(lifecycle, "switch")
    s = r["after-switch"]
    assert s["test"] == "1" and s["status"] == "2" and s["rejects"] == "1" and s["update"] == "0"
    # the switch starts from rest (z = 0, b1 = 0, h = h0): at hover its thrust is m g, no step
    assert s["finite"] == "1" and float(s["thrust"]) == pytest.approx(0.029 * 9.81, rel=2e-3)
    assert s["jxx"] == s["sjxx"] and math.isfinite(float(s["sjxx"]))  # reverted, applied kept
    w = r["after-write"]
    assert w["status"] == "0" and w["kp"] == "7.5" and w["sets"] == "1" and w["finite"] == "1"


def test_the_hold_latch_takes_only_an_estimate_within_the_bounds(lifecycle: Path) -> None:
    """Defect 2: a finite estimate of 1e30 m on the tick HOLD begins. Before: latched, every
    update rejected, the LEVEL fallback the whole HOLD. Now: not latched, the next estimate
    within the bounds is (holdRelatch 1), and the updates are accepted again."""
    r = _states(lifecycle, "hold")
    assert r["entered"]["latched"] == "0" and r["entered"]["update"] != "0"
    assert r["after"]["latched"] == "1" and r["after"]["relatch"] == "1"
    assert r["after"]["update"] == "0" and r["after"]["finite"] == "1"


def test_a_late_callback_never_logs_a_false_ok(lifecycle: Path) -> None:
    """Defect 3: kp written with its callback, Jxx = NaN stored before its own callback: the
    tick rejects and reverts both (paramStatus 2); Jxx's late callback then finds nothing to
    decide. Before: it re-applied the reverted copy, paramStatus 0 and paramSets + 1."""
    r = _states(lifecycle, "late")
    assert r["rejected"]["status"] == "2" and r["rejected"]["kp"] != "7.5"
    assert r["late-callback"]["status"] == "2" and r["late-callback"]["sets"] == "0"
    assert r["late-callback"]["rejects"] == "1"


def test_an_inertia_triple_is_set_as_one_with_staging_and_apply(lifecycle: Path) -> None:
    """Defect 4: Jxx, Jyy, Jzz written one packet at a time, ticks between: each step breaks
    the rigid-body rule of the set in use (3 rejects, nothing applied). With staging = 1 the
    three writes wait, apply = 1 commits them as one set: applied, no reject, apply reads 0."""
    one_by_one = _states(lifecycle, "triple")["written"]
    assert one_by_one["rejects"] == "3" and one_by_one["sets"] == "0"
    r = _states(lifecycle, "staged")
    assert r["written"]["rejects"] == "0" and r["written"]["sets"] == "0"  # held
    assert r["applied"]["status"] == "0" and r["applied"]["sets"] == "1"
    want = " ".join(f"{float(np.float32(x)):.9g}" for x in (1.0e-4, 1.0e-4, 1.8e-4))
    assert r["J"]["J"] == want and r["J"]["apply"] == "0"


def test_the_cflib_examples_names_are_in_the_generated_tables() -> None:
    """examples/crazyflie/retune_with_cflib.py: every ``hqsym.NAME`` it writes is a PARAM entry
    of the generated group, every one it logs a LOG entry, and the controller index is the
    firmware's ControllerTypeOot (no radio needed)."""
    text = (ROOT / "examples" / "crazyflie" / "retune_with_cflib.py").read_text()
    controller = (CF / "controller_hqsym.c").read_text()
    params = set(re.findall(r"PARAM_ADD\w*\(PARAM_\w+, (\w+),", controller))
    logs = set(re.findall(r"LOG_ADD\(LOG_\w+, (\w+),", controller))
    written = set(re.findall(r'set_value\("hqsym\.(\w+)"', text))
    written |= set(re.findall(r'"hqsym\.(J\w\w)"', text))
    logged = set(re.findall(r'"hqsym\.(\w+)"', text.split("LOG_VARIABLES = ", 1)[1].split(")")[0]))
    assert {"staging", "apply", "Jxx", "Jyy", "Jzz"} <= written and written <= params, written
    assert {"paramStatus", "paramSets", "paramRejects"} <= logged and logged <= logs, logged
    if FW is not None:
        enum = (FW / "src/modules/interface/controller/controller.h").read_text()
        body = enum[enum.index("typedef enum") : enum.index("} ControllerType;")]
        names = re.findall(r"^\s*(ControllerType\w+)", body, flags=re.M)
        want = int(re.search(r"CONTROLLER_OOT = (\d+)", text).group(1))  # type: ignore[union-attr]
        assert names.index("ControllerTypeOot") == want, names


def test_the_retune_recipe_carries_the_vehicle(tmp_path: Path) -> None:
    """`generate --crazyflie-config` with a heavier vehicle: the law's m is the configuration's
    (before: always the preset's 0.029), and the adapter's inertia, torque bounds, rate loop and
    mass constants are its [vehicle]'s, read back from the rendered C; a [vehicle] without motors
    is refused in one line."""
    from dataclasses import replace

    from hqsym.designs.vehicle import vehicle_toml

    heavy = replace(preset("crazyflie"), name="heavy", mass=0.5, inertia=(4.0e-4, 4.2e-4, 7.5e-4),
                    arm_length=0.1, thrust_max=0.6, rate_gain=(120.0, 121.0, 20.0))  # fmt: skip
    cfg = tmp_path / "heavy.toml"
    cfg.write_text("m = 0.5\nb_max = 2.5\nK = 2.75\nz_max = 8.25\n\n"
                   + "\n".join(vehicle_toml(heavy)) + "\n")  # fmt: skip
    (tmp_path / "soft.py").write_text(textwrap.dedent(USER_DESIGN.format(extra="")))
    proc = _cli("generate", "--design", "soft.py", "--out", "out", "--crazyflie-config",
                "heavy.toml", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    c = (tmp_path / "out" / "crazyflie" / "soft_crazyflie.c").read_text()
    h = (tmp_path / "out" / "crazyflie" / "soft_crazyflie.h").read_text()
    assert "c->law.m = 0.5f;" in c and "c->law.m = 0.029f;" not in c
    for i, k in enumerate(heavy.rate_gains):
        assert f"c->cf.kw[{i}] = {k!r}f;" in c, i

    def define(name: str) -> float:
        m = re.search(rf"#define SOFT_CF_{name} ([0-9.e+-]+)f", h)
        assert m is not None, name
        return float(m.group(1))

    assert define("MASS") == 0.5
    assert (define("JXX"), define("JYY"), define("JZZ")) == heavy.inertia
    assert define("TAU_MAX_XY") == pytest.approx(heavy.torque_limits[0], rel=1e-15)
    assert define("TAU_MAX_Z") == pytest.approx(heavy.torque_limits[2], rel=1e-15)
    ideal = tmp_path / "ideal.toml"
    ideal.write_text('b_max = 2.5\nK = 2.75\nz_max = 8.25\n[vehicle]\npreset = "paper"\n')
    proc = _cli("generate", "--design", "soft.py", "--out", "out2", "--crazyflie-config",
                "ideal.toml", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 2 and "ideal actuators" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


RACE_PROBE = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "controller.h"
#include "hqsym_crazyflie.h"

static uint64_t rng = 88172645463325252ull;
static uint32_t next(void) { /* xorshift64 */
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (uint32_t)(rng >> 11);
}

/* the largest thrust the law commands [N]: thrust_max when set, else m |mu| at its largest,
 * |mu| <= g + sqrt 3 (L + K + b1_max) (the saturations and the bias estimate's box) + margin */
static float thrust_bound(const hqsym_params_t *p, int fallback) {
    const float law = (p->thrust_max > 0.0f)
                          ? p->thrust_max
                          : p->m * (2.0f * p->g + 1.8f * (p->L + p->K + p->b1_max));
    /* the LEVEL fallback commands fallback_thrust_ratio m g (it does not apply thrust_max) */
    const float level = p->fallback_thrust_ratio * p->m * p->g;
    return 1.0001f * ((fallback != 0 && level > law) ? level : law);
}

int main(int argc, char **argv) {
    static const float values[] = {NAN, INFINITY, -1.0f, 0.0f, 1e-7f, 1e-4f, 1.8e-4f, 0.5f,
                                   1.0f, 7.5f, 30.0f, 1e4f, 1e30f, -1e30f};
    hqsym_cf_t *cf = hqsym_cf_instance();
    setpoint_t sp;
    sensorData_t sn;
    state_t st;
    control_t control;
    uint32_t tick = 0, n_params = hqsym_cf_param_count(), bad = 0, ticks = 0, k;
    const uint32_t n_events = 4000;
    if (argc != 2) {
        return 2;
    }
    rng += (uint64_t)strtoul(argv[1], NULL, 10) * 0x9E3779B97F4A7C15ull;
    memset(&sp, 0, sizeof(sp));
    memset(&st, 0, sizeof(st));
    memset(&sn, 0, sizeof(sn));
    memset(&control, 0, sizeof(control));
    sp.mode.x = sp.mode.y = sp.mode.z = modeAbs;
    sp.position.z = 1.0f;
    st.position.z = 1.0f;
    st.attitudeQuaternion.w = 1.0f;
    controllerOutOfTreeInit();
    for (k = 0; k < n_events; ++k) {
        const uint32_t r = next() % 100u;
        if (r < 25u) { /* a write, its callback now or never */
            const char *name = hqsym_cf_param_name(next() % n_params);
            *hqsym_cf_param(cf, name) = values[next() % (sizeof(values) / sizeof(values[0]))];
            if (next() % 2u) {
                hqsym_cf_params_written(cf);
            }
        } else if (r < 30u) { /* a late callback alone */
            hqsym_cf_params_written(cf);
        } else if (r < 33u) { /* a controller switch */
            controllerOutOfTreeInit();
        } else if (r < 36u) { /* staging on or off */
            cf->staging = (uint8_t)(next() % 2u);
            hqsym_cf_staging_written(cf);
        } else if (r < 39u) { /* apply */
            cf->apply = 1;
            hqsym_cf_apply_written(cf);
        } else if (r < 42u) { /* a setpoint mode change (HOLD, idle, position) */
            const uint32_t m = next() % 3u;
            sp.mode.x = sp.mode.y = m == 0u ? modeVelocity : modeAbs;
            sp.mode.z = m == 1u ? modeDisable : modeAbs;
        } else { /* a 1 kHz stabilizer tick, the estimate a bit off now and then */
            st.position.x = (next() % 10u == 0u) ? values[next() % 14u] : 0.01f * (float)(k % 9);
            const int computed = (tick % 2u) == 0u; /* a 500 Hz tick: a new command */
            controllerOutOfTree(&control, &sp, &sn, &st, tick);
            ++tick;
            ++ticks;
            if (!computed) { /* between them the stabilizer holds the last command */
                continue;
            }
            if (!controllerOutOfTreeTest() || !isfinite(control.thrustSi) ||
                !isfinite(control.torqueX) || !isfinite(control.torqueY) ||
                !isfinite(control.torqueZ) || control.thrustSi < 0.0f ||
                control.thrustSi > thrust_bound(&cf->applied.law, cf->fallback) ||
                fabsf(control.torqueX) > cf->applied.cf.tau_max[0] * 1.0001f ||
                fabsf(control.torqueY) > cf->applied.cf.tau_max[1] * 1.0001f ||
                fabsf(control.torqueZ) > cf->applied.cf.tau_max[2] * 1.0001f ||
                hqsym_cf_check(&cf->applied) != HQSYM_OK) {
                ++bad;
            }
        }
    }
    printf("ticks=%u bad=%u sets=%u rejects=%u status=%u\n", (unsigned)ticks, (unsigned)bad,
           (unsigned)cf->n_param_sets, (unsigned)cf->n_param_rejected, cf->param_status);
    return 0;
}
"""


def test_races_of_writes_callbacks_switches_and_ticks_never_lose_the_controller(
    tmp_path: Path,
) -> None:
    """A fault corpus of races: 20 seeds x 4,000 random events (writes of any PARAM with
    NaN/Inf/negative/huge/valid values, with or without their callback; late callbacks alone;
    controller switches; staging on/off; apply; setpoint mode changes; ticks with an estimate
    off the bounds now and then). After every tick: a controller (controllerTest), finite
    commands, thrust in [0, the law's largest] for the set in use (thrustMax when set, else
    m (g + sqrt 3 (L + K + b1Max)) with a margin; the LEVEL fallback's fbThrust m g, which
    thrustMax does not bound; a write of mass = 30 kg keeps the rules: the motors bound the
    thrust), each torque within the tau_max in use, and the set in use keeping every rule.
    Checked on the 500 Hz ticks, where a command is computed."""
    exe = build_probe(tmp_path, "race", RACE_PROBE)
    total = {"sets": 0, "rejects": 0, "ticks": 0}
    for seed in range(20):
        out = subprocess.run([str(exe), str(seed)], capture_output=True, text=True, check=True)
        row = dict(p.split("=") for p in out.stdout.split())
        assert row["bad"] == "0", (seed, row)
        for key in total:
            total[key] += int(row[key])
    # the corpus exercised both outcomes, many times
    assert total["ticks"] > 40_000 and total["sets"] > 100 and total["rejects"] > 1000, total

"""``hqsym study peers``: the Crazyflie firmware's own controllers beside hqsym's (hqsym.peers).

The firmware comes from ``CRAZYFLIE_FIRMWARE_DIR`` (``.ci/run`` points it at the verbatim subset
beside the checkout); without it the tests that need it skip, saying so.

* the full-state packet: hand-computed packets (int16 fields, compressed quaternion, payload bytes)
  against hqsym's encoder, the firmware's decoding of them, and the firmware's own
  ``quatdecompress`` (quatcompress.h, compiled in a tiny program) round-tripping the attitude
  within the quantisation;
* the mixer: hqsym's ``hqsym_vehicle_mix`` bit-identical to the firmware's compiled
  ``powerDistribution`` (controlModeForceTorque) on 3000 random commands, a third of them driving
  a motor negative, and ``Vehicle.mixer()`` within one quantisation step;
* the study: it builds and flies all 50 flights (about 5 s here, most of it the figures), and
  facts measured and explained in docs/studies.md hold;
* ``hqsym.firmware``: the checkout, the commit (README line or git), the flags; the CLI's one-line
  message without the firmware.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hqsym import firmware, peers
from hqsym.vehicle import preset

FW = firmware.firmware_dir()
CC = shutil.which("gcc") or shutil.which("cc")
needs_fw = pytest.mark.skipif(
    FW is None or CC is None,
    reason="set CRAZYFLIE_FIRMWARE_DIR to a crazyflie-firmware checkout (its "
    "src/modules/interface/stabilizer_types.h) to fly the firmware's controllers",
)
G = 9.81


@pytest.fixture(scope="module")
def sitl() -> Path:
    return peers.build_sitl()


# ------------------------------------------------------------------ the full-state packet

SQ = math.sqrt(0.5)
# (setpoint: p [m], v [m/s], a [m/s^2], q {x, y, z, w}, rates [rad/s]; the packet by hand:
#  int16 fields, the compressed quaternion, the number of saturated fields)
PACKETS: list[tuple[tuple[list[float], ...], list[int], int, int]] = [
    # hover at 1 m, level: z = 1000 mm; w is the largest (index 3 in bits 31-30), the rest 0
    (([0, 0, 1], [0, 0, 0], [0, 0, 0], [0, 0, 0, 1], [0, 0, 0]),
     [0, 0, 1000, 0, 0, 0, 0, 0, 0], 3 << 30, 0),
    # 0.1234 m/s -> 123.4 -> 123 mm/s; -0.6 mm/s -> -1; 9.81 m/s^2 -> 9810; yaw 60 deg:
    # q = (0, 0, 1/2, sqrt(3)/2), largest w, z: 511 * 0.5 / sqrt(1/2) = 361.33 -> 361;
    # rates 0.1, -0.2, 0.349066 rad/s -> 100, -200, 349 mrad/s
    (([0.5, -0.25, 1.0], [0.1234, 0, -0.0006], [-0.3948, 0.3948, 9.81],
      [0, 0, 0.5, math.sqrt(3) / 2], [0.1, -0.2, 0.349066]),
     [500, -250, 1000, 123, 0, -1, -395, 395, 9810], (3 << 30) | 361, 0),
    # rolled -170 deg: q = (sin(-85), 0, 0, cos(85)) = (-0.99619, 0, 0, 0.087156); largest x
    # (index 0) is negative, so -q is sent: w becomes -0.087156: sign bit, 511 * 0.087156 /
    # sqrt(1/2) = 62.98 -> 63; -1.2345678 m -> -1235 mm; 40 m/s saturates to 32767 and
    # -40 m/s to -32768 (2 saturated fields)
    (([-1.2345678, 2.5, 0], [40, -40, 0], [0, 0, 0],
      [math.sin(math.radians(-85)), 0, 0, math.cos(math.radians(85))], [0, 0, 0]),
     [-1235, 2500, 0, 32767, -32768, 0, 0, 0, 0], (1 << 9) | 63, 2),
    # q = (0.1, -0.2, 0.3, 0.9) / sqrt(0.95) = (0.10260, -0.20520, 0.30779, 0.92338): largest
    # w; magnitudes 511 |q_i| / sqrt(1/2) = 74.14, 148.29, 222.43 -> 74, 148 (negative), 222
    (([0, 0, 0], [0, 0, 0], [0, 0, 0], [0.1, -0.2, 0.3, 0.9], [0, 0, 0]),
     [0] * 9, (3 << 30) | (74 << 20) | (((1 << 9) | 148) << 10) | 222, 0),
]  # fmt: skip


def _encode(exe: Path, setpoint: tuple[list[float], ...]) -> dict[str, list[str]]:
    args = [repr(float(x)) for part in setpoint for x in part]
    proc = subprocess.run([str(exe), "encode", *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return {ln.split()[0]: ln.split()[1:] for ln in proc.stdout.splitlines()}


def _quatdecompress(tmp_path: Path, codes: list[int]) -> list[np.ndarray]:
    """The firmware's own quatdecompress (quatcompress.h) on each code."""
    src = tmp_path / "qd.c"
    src.write_text('#include <stdio.h>\n#include <stdlib.h>\n#include "quatcompress.h"\n'
                   "int main(int argc, char **argv) {\n  for (int i = 1; i < argc; ++i) {\n"
                   "    float q[4];\n    quatdecompress((uint32_t)strtoul(argv[i], 0, 10), q);\n"
                   '    printf("%.9g %.9g %.9g %.9g\\n", q[0], q[1], q[2], q[3]);\n  }\n'
                   "  return 0;\n}\n")  # fmt: skip
    exe = tmp_path / "qd"
    assert CC is not None
    subprocess.run([CC, "-std=gnu11", "-O2", *firmware.include_flags(), str(src), "-lm", "-o",
                    str(exe)], check=True)  # fmt: skip
    out = subprocess.run([str(exe), *map(str, codes)], capture_output=True, text=True, check=True)
    return [np.array([float(x) for x in ln.split()]) for ln in out.stdout.splitlines()]


@needs_fw
def test_full_state_packets_against_hand_computed_ones(sitl: Path, tmp_path: Path) -> None:
    f32 = np.float32
    decoded_by_firmware = _quatdecompress(tmp_path, [quat for _, _, quat, _ in PACKETS])
    step = SQ / 511  # one step of the 9-bit magnitudes
    for (setpoint, fields, quat, saturated), q_fw in zip(PACKETS, decoded_by_firmware, strict=True):
        p, v, a, q, w = setpoint
        rates = [round(1000 * x) for x in w]
        got = _encode(sitl, setpoint)
        assert [int(x) for x in got["fields"]] == [*fields, quat, *rates], setpoint
        assert int(got["saturated"][0]) == saturated
        # the payload: the firmware's packed little-endian struct fullStatePacket_s
        assert bytes.fromhex("".join(got["payload"])) == struct.pack("<9hI3h", *fields, quat,
                                                                     *rates)  # fmt: skip
        # the commander's decoding (float32 as fullStateDecoder computes it)
        for key, part in (("position", fields[0:3]), ("velocity", fields[3:6]),
                          ("acceleration", fields[6:9])):  # fmt: skip
            assert [f32(x) for x in got[key]] == [f32(n) / f32(1000) for n in part], key
        assert got["jerk"] == ["0", "0", "0"]
        millirad2deg = f32(180.0) / (f32(math.pi) * f32(1000.0))
        assert [f32(x) for x in got["rate"]] == [millirad2deg * f32(r) for r in rates]
        assert got["mode"] == ["1", "1", "1", "0", "0", "0", "1"]  # x y z abs, rpy off, quat abs
        # the SITL decodes with the firmware's quatdecompress: the same floats
        q_sitl = np.array([float(x) for x in got["quaternion"]])
        assert np.array_equal(q_sitl.astype(np.float32), q_fw.astype(np.float32))
        # round trip within the quantisation: the same rotation, each small component within
        # half a step (plus float32 rounding), the largest from the unit norm
        qn = np.array(q, dtype=float) / np.linalg.norm(q)
        qn = qn if qn[int(np.argmax(np.abs(qn)))] > 0 else -qn
        small = np.arange(4) != int(np.argmax(np.abs(qn)))
        assert np.all(np.abs(q_fw[small] - qn[small]) <= step / 2 + 1e-6), (q_fw, qn)
        angle = 2 * math.degrees(math.acos(min(1.0, abs(float(q_fw @ qn)))))
        assert angle < 0.25, angle


# ------------------------------------------------------------------ the mixer


@needs_fw
def test_mixer_is_the_firmwares_power_distribution(sitl: Path, tmp_path: Path) -> None:
    veh = peers.peers_vehicle(0.0)
    vfile = peers.write_vehicle(veh, tmp_path / "vehicle.txt")
    rng = np.random.default_rng(7)
    n = 3000
    cmd = np.column_stack([rng.uniform(-0.05, 0.6, n), rng.uniform(-0.01, 0.01, n),
                           rng.uniform(-0.01, 0.01, n),
                           rng.uniform(-0.002, 0.002, n)]).astype(np.float32)  # fmt: skip
    cmd[:4] = [[0, 0, 0, 0], [0.3, 0, 0, 0], [0.3, 0.02, 0, 0], [1.0, 0, 0, 0]]
    text = "\n".join(" ".join(f"{x:.9g}" for x in row) for row in cmd) + "\n"
    proc = subprocess.run([str(sitl), "mix", str(vfile)], input=text, capture_output=True,
                          text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = np.array([[int(x) for x in ln.split()] for ln in proc.stdout.splitlines()])
    fw, hq = out[:, :4], out[:, 4:]
    assert out.shape == (n, 8)
    step = veh.thrust_max / 65535.0  # N per command unit (THRUST_MAX / UINT16_MAX)
    assert np.array_equal(fw, hq)  # bit-identical commands, so equal in N to far below 1e-6
    assert np.max(np.abs(fw - hq) * step) <= 1e-6
    raw = cmd.astype(float) @ veh.mixer().T  # before the cut at 0 and the quantisation
    assert np.mean(np.any(raw < 0, axis=1)) > 0.3  # a third drive some motor negative
    # within one step (the firmware truncates to int32) plus the rounding of its float32
    # arithmetic (relative 6e-8 of forces below 0.3 N: < 2e-8 N)
    assert np.max(np.abs(np.maximum(raw, 0.0) - fw * step)) <= step + 2e-8


# ------------------------------------------------------------------ the study


@pytest.fixture(scope="module")
def study(sitl: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("peers")
    result = peers.peers_study(out)
    result["out"] = out
    return result


def _row(study: dict[str, Any], controller: str, scenario: str, lag: float,
         yaw: float = 0.0) -> dict[str, Any]:  # fmt: skip
    (row,) = [r for r in study["rows"] if (r["controller"], r["scenario"], r["motor_tau_s"],
                                           r["yaw_offset_deg"]) == (controller, scenario, lag,
                                                                    yaw)]  # fmt: skip
    return row


@needs_fw
def test_the_study_builds_flies_and_writes_everything(study: dict[str, Any]) -> None:
    out: Path = study["out"]
    assert len(study["rows"]) == 5 * 5 * 2
    commit = study["firmware_commit"]  # 2a18fc2... for the subset (its README's line)
    assert commit == firmware.firmware_commit() and len(commit) == 40
    with (out / "peers_table.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 50 and table[0]["controller"] == "hqsym"
    for name in study["figures"]:
        assert (out / name).stat().st_size > 10_000
    assert set(study["figures"]) == {"peers_recover_altitude.png", "peers_step_error.png",
                                     "peers_circle_error.png"}  # fmt: skip
    trace = np.genfromtxt(out / "peers_traces" / "hqsym_step_lag30ms.csv", delimiter=",",
                          names=True)  # fmt: skip
    assert np.allclose(np.diff(trace["t"]), 0.01) and trace["t"][-1] == 10.0
    assert "| hqsym | circle-yaw-flip +178 deg | 30 |" in (out / "peers_table.md").read_text()
    assert study["true_mass_kg"] == pytest.approx(1.04 * 0.029)


@needs_fw
def test_what_the_study_measured(study: dict[str, Any]) -> None:
    rows = study["rows"]
    # every flight finite, and hqsym's copy of the cap equals the firmware's on every tick
    assert all(r["nan_ticks"] == 0 and r["cap_mismatch"] == 0 for r in rows)
    for lag in peers.LAGS:
        # hqsym tracks the circle from +-178 deg of yaw to millimetres at 20 s, yaw included
        for yaw in (178.0, -178.0):
            r = _row(study, "hqsym", "circle-yaw-flip", lag, yaw)
            assert r["final_err_m"] < 0.005 and abs(r["final_yaw_err_deg"]) < 0.1, r
        # PID and Brescianini finish the 0.5 m step within 5 cm
        for c in ("pid", "brescianini"):
            r = _row(study, c, "step", lag)
            assert r["final_err_m"] < 0.05 and math.isfinite(r["t_within_5cm_s"]), r
        # Lee has no position integral (Kpos_I = 0): it hovers the 4 % mass error away at
        # e = g (1.04 - 1) / Kpos_P = 56.06 mm below the setpoint
        lee = _row(study, "lee", "step", lag)
        assert lee["final_err_m"] == pytest.approx(G * 0.04 / 7, abs=5e-4)
        # Brescianini neither (thrust from CF_MASS): e = g 0.04 tau_z^2 = 35.3 mm
        assert _row(study, "brescianini", "step", lag)["final_err_m"] == pytest.approx(
            G * 0.04 * 0.3**2, abs=5e-4)  # fmt: skip
        # ... and it takes its yaw from setpoint.attitude.yaw, which fullStateDecoder leaves at 0:
        # it flies the circle at yaw ~ +5 deg (the yaw-rate feed-forward against its yaw loop),
        # 35 deg off the reference's 400 deg at 20 s
        assert _row(study, "brescianini", "circle-yaw-flip", lag, 178.0)["final_yaw_err_deg"] == (
            pytest.approx(-35.0, abs=1.0))  # fmt: skip
        # Lee and Mellinger, rolled 120 or 170 deg, command negative collective thrust: every
        # motor is cut at 0, no torque acts (largest rate 0) and they free-fall for 10 s
        for c in ("lee", "mellinger"):
            for sc in ("recover-120", "recover-170"):
                r = _row(study, c, sc, lag)
                assert r["max_rate_dps"] == 0.0 and r["alt_lost_m"] > 0.5 * G * 10**2 * 0.99, r
        # PID and Brescianini turn over and come back within 5 cm, losing < 2 m of altitude
        for c in ("pid", "brescianini"):
            r = _row(study, c, "recover-170", lag)
            assert r["final_err_m"] < 0.05 and r["alt_lost_m"] < 2.0, r


@needs_fw
def test_the_shipped_crazyflie_defaults_meet_the_targets(study: dict[str, Any]) -> None:
    """The adapter with its shipped defaults (generated/crazyflie: the gains of hqsym's tuned
    crazyflie configuration), through the firmware's motor chain with a 4 % mass error, meets the
    targets of docs/firmware.md; no NaN and body rates within the gyro's 2000 deg/s everywhere."""
    targets = {  # (scenario, lag): (altitude lost [m], time to stay within 5 cm [s])
        ("recover-170", 0.0): (0.5, 3.0),
        ("recover-170", 0.03): (0.6, 3.5),
        ("recover-120", 0.0): (0.3, 2.5),
        ("step", 0.0): (math.inf, 2.2),
    }
    for (scenario, lag), (alt, within) in targets.items():
        r = _row(study, "hqsym", scenario, lag)
        assert r["alt_lost_m"] <= alt and r["t_within_5cm_s"] <= within, r
    for yaw in (178.0, -178.0):
        assert _row(study, "hqsym", "circle-yaw-flip", 0.0, yaw)["final_err_m"] <= 0.002
    for r in study["rows"]:
        if r["controller"] == "hqsym":
            assert r["nan_ticks"] == 0 and r["max_rate_dps"] <= 2000.0, r


@needs_fw
def test_hqsym_params_fly_through_param_writes(sitl: Path, tmp_path: Path) -> None:
    vfile = peers.write_vehicle(peers.peers_vehicle(0.03), tmp_path / "v.txt")
    flight = peers.Flight("hqsym", "recover-170", 0.0, 0.03)
    base = peers.fly(sitl, flight, vfile, duration=5.0)
    # the paper's saturation L = 1 m/s^2 instead of the tuned 4.5: a much longer fall
    paper_l = peers.fly(sitl, flight, vfile, hqsym_params={"L": 1.0}, duration=5.0)
    assert paper_l["alt_lost_m"] > 2.0 * base["alt_lost_m"]
    with pytest.raises(RuntimeError, match="controllerTest failed"):
        peers.fly(sitl, flight, vfile, hqsym_params={"kp": -1.0}, duration=0.1)
    with pytest.raises(ValueError, match="not in hqsym's PARAM group"):
        peers.fly(sitl, flight, vfile, hqsym_params={"z_max": 1.0}, duration=0.1)


# ------------------------------------------------------------------ hqsym.firmware, the CLI


def test_firmware_dir_commit_and_flags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(firmware.ENV_VAR, raising=False)
    assert firmware.firmware_dir() is None
    with pytest.raises(firmware.FirmwareError, match="is not set"):
        firmware.require_firmware_dir()
    monkeypatch.setenv(firmware.ENV_VAR, str(tmp_path))
    assert firmware.firmware_dir() is None
    with pytest.raises(firmware.FirmwareError, match="not a crazyflie-firmware checkout"):
        peers.peers_study(tmp_path / "out")
    marker = tmp_path / firmware.MARKER
    marker.parent.mkdir(parents=True)
    marker.write_text("/* */\n")
    assert firmware.firmware_dir() == tmp_path.resolve()
    assert firmware.firmware_commit() is None
    sha = "0123456789abcdef0123456789abcdef01234567"
    (tmp_path / "README.md").write_text(f"A subset of crazyflie-firmware at commit {sha}, ...\n")
    assert firmware.firmware_commit() == sha
    if shutil.which("git"):
        git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
        subprocess.run([*git, "init", "-q"], check=True)
        subprocess.run([*git, "add", "."], check=True)
        subprocess.run([*git, "commit", "-qm", "x"], check=True)
        head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()  # fmt: skip
        assert firmware.firmware_commit() == head  # a checkout: git, not the README
    host = firmware.firmware_flags("host")
    assert host[:4] == ["-O2", "-std=gnu11", "-DUNIT_TEST_MODE", "-fno-strict-aliasing"]
    assert host[4:6] == ["-include", str(tmp_path.resolve() / firmware.AUTOCONF)]
    m4f = firmware.firmware_flags("m4f")
    assert "-mfpu=fpv4-sp-d16" in m4f and "-DCRAZYFLIE_FW" in m4f and "-Os" in m4f
    assert len([f for f in host if f.startswith("-I")]) == len(firmware.INCLUDE_DIRS)


def test_cli_says_in_one_line_that_the_firmware_is_missing(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != firmware.ENV_VAR}
    cmd = [sys.executable, "-m", "hqsym.cli", "study", "peers", "--out", str(tmp_path / "o")]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "CRAZYFLIE_FIRMWARE_DIR is not set" in lines[0], proc.stderr


def test_vehicle_file_is_every_c_field(tmp_path: Path) -> None:
    veh = preset("crazyflie")
    text = peers.write_vehicle(veh, tmp_path / "v.txt").read_text()
    names = [ln.split()[0] for ln in text.splitlines() if not ln.startswith("#")]
    assert names == [*veh.c_fields(), "gyro_range"]

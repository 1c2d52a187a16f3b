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
import json
import math
import os
import shutil
import struct
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hqsym import firmware, peers
from hqsym.vehicle import preset
from tests.helpers import SITL_CC as CC
from tests.helpers import needs_firmware_sitl as needs_fw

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
        ("recover-170", 0.03): (0.8, 4.0),  # the lag rows of "Flight-worthy off the model"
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
    # the paper's attitude gain kq = 3 instead of the tuned one: a longer fall
    paper_kq = peers.fly(sitl, flight, vfile, hqsym_params={"kq": 3.0}, duration=5.0)
    assert paper_kq["alt_lost_m"] > 1.5 * base["alt_lost_m"]
    with pytest.raises(RuntimeError, match="--param writes break a rule"):
        peers.fly(sitl, flight, vfile, hqsym_params={"kp": -1.0}, duration=0.1)
    with pytest.raises(ValueError, match="not in hqsym's PARAM group"):
        peers.fly(sitl, flight, vfile, hqsym_params={"z_max": 1.0}, duration=0.1)


@needs_fw
def test_the_printed_table_is_the_studys_rows(study: dict[str, Any]) -> None:
    """``study peers`` prints a table (not the summary): a row per flight, the numbers those of
    the summary's rows."""
    lines = peers.format_table(study).splitlines()
    assert lines[0].split()[:2] == ["controller", "scenario"] and set(lines[1]) <= {"-", " "}
    body = lines[2:-1]
    assert len(body) == len(study["rows"]) == 50
    for line, row in zip(body, study["rows"], strict=True):
        cells = line.split()
        assert cells[0] == row["controller"] and int(cells[-1]) == row["nan_ticks"]
        assert int(cells[-2]) == round(row["max_rate_dps"])
    assert lines[-1].startswith("50 flights: hqsym's adapter")


@needs_fw
def test_the_figures_limits_keep_the_recoveries_and_the_smallest_errors(
    study: dict[str, Any],
) -> None:
    """On the study's own traces: the recovery panels span the flights that come back and name
    Lee and Mellinger, which free-fall 10 s alike (0.5 g t^2 = 490 m); the error panels' floor
    lies below hqsym's smallest error (tens of micrometres on the circle, where a fixed floor of
    1e-4 m clipped it)."""
    from hqsym.simulation.axis_limits import log_limits, recovery_limits

    traces = study["out"] / "peers_traces"

    def col(controller: str, label: str, name: str) -> np.ndarray:
        data = np.genfromtxt(traces / f"{controller}_{label}.csv", delimiter=",", names=True)
        return np.asarray(data[name], dtype=float)

    for label in ("recover-170_lag0ms", "recover-120_lag30ms"):
        z = {c: col(c, label, "z") for c in peers.CONTROLLERS}
        axis = recovery_limits(z, peers.HOVER_Z)
        assert set(axis.fallen) == {"lee", "mellinger"}
        assert all(v == pytest.approx(1.0 - 0.5 * G * 10**2, abs=5.0)
                   for v in axis.fallen.values())  # fmt: skip
        for c in ("hqsym", "pid", "brescianini"):
            assert axis.low < z[c].min() and z[c].max() < axis.high, c
        assert axis.high - axis.low < 3.0  # not the 28 m of a fixed -25 m axis
    err = {c: col(c, "circle-yaw-flip_yaw+178_lag0ms", "err") for c in peers.CONTROLLERS}
    lo, hi = log_limits(err.values(), marks=(0.05,))
    smallest = min(float(e[e > 0].min()) for e in err.values())
    assert lo < smallest < 1e-4 and hi > max(float(e.max()) for e in err.values())


BLEND = Path(__file__).resolve().parents[1] / "examples" / "designs" / "blended_pd.py"


@needs_fw
def test_a_users_design_flies_its_own_adapter_in_the_sitl(sitl: Path, tmp_path: Path) -> None:
    """``build_sitl(design=blend)`` flies examples/designs/blended_pd.py's rendered adapter. At
    blend = 0 its saturation is L tanh(s / L), the paper's law: with the paper's gains on both
    adapters (the same rate loop) every 10 ms of its step and circle flights are the paper
    design's within float32 rounding (<= 1e-6 m). blend = 1 (the design's own parameter, a PARAM
    write) flies another law: millimetres apart."""
    from hqsym.config import parse_config
    from hqsym.design import load_design

    blend = load_design(BLEND)
    exe = peers.build_sitl(design=blend)
    assert exe != sitl and exe.name.startswith("cf_peers_blend")
    vf = peers.write_vehicle(peers.peers_vehicle(0.0), tmp_path / "v.txt")
    gains = {**peers.config_params(parse_config({"m": peers.CONTROLLER_MASS})),
             "kwx": 200.0, "kwy": 200.0, "kwz": 200.0}  # fmt: skip

    def err(exe_: Path, flight: peers.Flight, params: dict[str, float], design: Any = None
            ) -> tuple[dict[str, Any], np.ndarray]:  # fmt: skip
        path = tmp_path / "t.csv"
        row = peers.fly(exe_, flight, vf, path, params, duration=6.0, design=design)
        return row, np.genfromtxt(path, delimiter=",", names=True)["err"]

    for flight in (peers.Flight("hqsym", "step"), peers.Flight("hqsym", "circle-yaw-flip", 178.0)):
        paper_row, paper = err(sitl, flight, gains)
        same_row, same = err(exe, flight, {**gains, "blend": 0.0}, blend)
        _, other = err(exe, flight, {**gains, "blend": 1.0}, blend)
        assert np.abs(same - paper).max() <= 1e-6, flight
        assert same_row["t_within_5cm_s"] == paper_row["t_within_5cm_s"]
        assert np.abs(other - paper).max() > 1e-3, flight
    with pytest.raises(ValueError, match="not in blend's PARAM group"):
        peers.fly(exe, peers.Flight("hqsym", "step"), vf, hqsym_params={"nope": 1.0},
                  duration=0.1, design=blend)  # fmt: skip


@needs_fw
def test_cli_study_peers_takes_a_design_and_prints_its_table(tmp_path: Path) -> None:
    """``hqsym study peers --design blended_pd.py``: the blend adapter (its own default gains)
    beside the firmware's controllers; a table on stdout, the summary naming the design, the
    traces by the design's prefix; ``study margins --design`` is refused in one line (exit 2)."""
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "hqsym.cli", "study", "peers", "--design",
                           str(BLEND), "--out", str(out)], capture_output=True,
                          text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 2 + 50 + 1 and lines[-1].startswith("50 flights: design blend's")
    assert not proc.stdout.lstrip().startswith("{")
    summary = json.loads((out / "peers_summary.json").read_text())
    assert summary["design"]["prefix"] == "blend"
    rows = [r for r in summary["rows"] if r["controller"] == "blend"]
    assert len(rows) == 10 and all(r["nan_ticks"] == 0 for r in rows)
    step = [r for r in rows if r["scenario"] == "step"]
    # the design's own defaults are the paper's gains (kp 2.5): the step ends within 1 cm, as
    # the paper design's adapter on the paper's gains does (docs/data/study_peers_paper_gains)
    assert all(r["final_err_m"] < 0.01 and r["t_within_5cm_s"] < 6.0 for r in step), step
    assert (out / "peers_traces" / "blend_step_lag0ms.csv").is_file()
    stderr = proc.stderr.splitlines()
    assert stderr[0].startswith("hqsym study: peers: rendering design 'blend'")
    assert stderr[-2].startswith("hqsym study: peers: figure 3/3 ")
    assert stderr[-1].startswith("hqsym study: peers: writing peers_summary.json")
    bad = subprocess.run([sys.executable, "-m", "hqsym.cli", "study", "margins", "--design",
                          str(BLEND), "--out", str(tmp_path / "m")], capture_output=True,
                         text=True)  # fmt: skip
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert "--design" in bad.stderr and "study peers" in bad.stderr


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


# ------------------------------------------------------------------ the sensor and estimator chain


def _imu(exe: Path, args: list[str], lines: list[str]) -> list[list[float]]:
    proc = subprocess.run([str(exe), "imu", *args], input="\n".join(lines) + "\n",
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return [[float(x) for x in ln.split()] for ln in proc.stdout.splitlines()]


def _lpf2p(cutoff: float, samples: list[float]) -> list[float]:
    """filter.c's lpf2pInit / lpf2pReset / lpf2pApply at 1000 Hz, in float32 as the firmware."""
    f = np.float32
    ohm = f(math.tan(f(math.pi) / (f(1000.0) / f(cutoff))))
    c = f(1) + f(2) * f(math.cos(f(math.pi) / f(4))) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    b1, b2 = f(2) * b0, b0
    a1 = f(2) * (ohm * ohm - f(1)) / c
    a2 = (f(1) - f(2) * f(math.cos(f(math.pi) / f(4))) * ohm + ohm * ohm) / c
    d1 = d2 = f(f(samples[0]) / (b0 + b1 + b2))  # lpf2pReset on the first sample
    out = []
    for x in samples:
        d0 = f(x) - d1 * a1 - d2 * a2
        if not math.isfinite(d0):
            d0 = f(x)
        out.append(float(d0 * b0 + d1 * b1 + d2 * b2))
        d1, d2 = d0, d1
    return out


@needs_fw
def test_gyro_model_readings_by_hand(sitl: Path) -> None:
    # range 2000 deg/s, biases -0.5, 3, 0 deg/s (the calibration removes them after the clip)
    rows = _imu(sitl, ["2000", "-0.5", "3", "0"], ["2500 100 0", "-2500 2500 1999.5",
                                                   "100 -1999 -2000.25"])  # fmt: skip
    raw = [r[:3] for r in rows]
    assert raw[0] == [2000.5, 100.0, 0.0]  # 2500 - 0.5 clips at 2000, then + 0.5; 103 - 3
    assert raw[1] == [-1999.5, 1997.0, 1999.5]  # -2500.5 -> -2000, + 0.5; 2503 -> 2000, - 3
    assert raw[2] == [100.0, -1999.0, -2000.0]  # 99.5 + 0.5; -1996 - 3; -2000.25 clips
    assert [r[6] for r in rows] == [1, 1, 1]
    assert _imu(sitl, ["2000", "0", "0", "0"], ["100 -5 0"])[0][6] == 0
    # the firmware's lpf2p (80 Hz at 1 kHz) behind it: starts at rest on the first sample, then
    # a 100 -> 500 deg/s step as filter.c computes it in float32 (~4 % Butterworth overshoot)
    seq = [100.0] * 5 + [500.0] * 40
    got = [r[3] for r in _imu(sitl, ["2000", "0", "0", "0"], [f"{w} 0 0" for w in seq])]
    want = _lpf2p(80.0, seq)
    assert np.allclose(got, want, rtol=0, atol=2e-3)
    assert got[:5] == pytest.approx([100.0] * 5, abs=1e-4) and max(got) > 515.0
    # the NaN path: a non-finite true rate reads NaN; the filter's guard (a non-finite delay
    # element is replaced by the sample) lets NaN out for exactly 3 samples, then it restarts
    # from the sample as its delay element (a transient back to 100, as filter.c computes it)
    seq = [100.0] * 3 + [math.nan] + [100.0] * 60
    rows = _imu(sitl, ["2000", "0", "0", "0"], [f"{w} 0 0" for w in seq])
    assert math.isnan(rows[3][0]) and not math.isnan(rows[4][0])
    assert [math.isnan(r[3]) for r in rows[:8]] == [False] * 3 + [True] * 3 + [False] * 2
    assert np.allclose([r[3] for r in rows], _lpf2p(80.0, seq), rtol=0, atol=2e-3,
                       equal_nan=True)  # fmt: skip
    assert rows[-1][3] == pytest.approx(100.0, abs=0.5)


KALMAN = peers.SitlOptions(estimator="kalman", kalman_start="true", imu="bmi088")


@needs_fw
def test_kalman_in_the_loop_recovers_170(sitl: Path, tmp_path: Path) -> None:
    """The firmware's EKF on 1 mm motion capture, BMI088 filters, no motor lag: hqsym and PID
    come back from 170 deg. Deterministic for the seed; hqsym within the issue's target on the
    estimate (<= 0.8 m lost, within 5 cm by 4 s, measured about 0.5 m / 2 s with the shipped
    gains), PID in a band about its measured 0.867 m, 5.38 s, 11.5 mm."""
    vfile = peers.write_vehicle(peers.peers_vehicle(0.0), tmp_path / "v.txt")
    hq = peers.fly(sitl, peers.Flight("hqsym", "recover-170"), vfile, options=KALMAN)
    pid = peers.fly(sitl, peers.Flight("pid", "recover-170"), vfile, options=KALMAN)
    for r, alt, within, final in ((hq, (0.25, 0.8), 4.0, 0.01), (pid, (0.7, 1.05), 7.0, 0.05)):
        assert r["estimator"] == "kalman" and r["nan_ticks"] == 0 and r["kalman_resets"] == 0, r
        assert alt[0] < r["alt_lost_m"] < alt[1] and r["t_within_5cm_s"] < within, r
        assert r["final_err_m"] < final and r["est_att_err_final_deg"] < 1.0, r
        assert r["supervisor_cut"] == "none" and math.isnan(r["supervisor_cut_s"]), r
        # the filter tracked the flip within tens of degrees and claims about 1 deg
        assert 1.0 < r["est_att_err_max_deg"] < 30.0 and 0.5 < r["est_att_std_at_max_deg"] < 2, r
    # deterministic for a seed; another seed with gyro noise flies another flight
    again = peers.fly(sitl, peers.Flight("hqsym", "recover-170"), vfile, options=KALMAN)
    assert repr(again) == repr(hq)  # every float to the last bit (NaN too)
    noisy = replace(KALMAN, gyro_noise=0.01, seed=7)
    a = peers.fly(sitl, peers.Flight("hqsym", "recover-170"), vfile, options=noisy)
    b = peers.fly(sitl, peers.Flight("hqsym", "recover-170"), vfile,
                  options=replace(noisy, seed=8))  # fmt: skip
    assert repr(a) != repr(b) and a["nan_ticks"] == 0 and a["final_err_m"] < 0.05
    # started level (the firmware's kalmanCoreInit) while rolled 170 deg, the filter never
    # finds the attitude: it leaves its bounds and resets over and over, and hqsym flies away
    level = peers.fly(sitl, peers.Flight("hqsym", "recover-170"), vfile,
                      options=replace(KALMAN, kalman_start="level"))  # fmt: skip
    assert level["kalman_resets"] > 100 and level["alt_lost_m"] > 100.0, level


@needs_fw
def test_estimate_delay_is_a_ring_of_past_states(sitl: Path, tmp_path: Path) -> None:
    vfile = peers.write_vehicle(peers.peers_vehicle(0.0), tmp_path / "v.txt")
    trace = tmp_path / "t.csv"
    opts = peers.SitlOptions(estimate_delay=0.05)
    row = peers.fly(sitl, peers.Flight("pid", "step"), vfile, trace, duration=2.0, options=opts)
    data = np.genfromtxt(trace, delimiter=",", names=True)
    # the controller saw at t the true position of t - 50 ms (5 rows of 10 ms), and before
    # 50 ms the first state (the ring starts full of it); float32 of the %.6f trace
    assert np.allclose(data["est_x"][5:], data["x"][:-5], rtol=0, atol=2e-6)
    assert np.allclose(data["est_x"][:5], data["x"][0], rtol=0, atol=2e-6)
    assert row["est_pos_err_max_m"] > 0.01 and row["nan_ticks"] == 0
    with pytest.raises(ValueError, match="whole number of ms"):
        peers.SitlOptions(estimate_delay=0.101)
    with pytest.raises(ValueError, match="whole number of ms"):
        peers.SitlOptions(estimate_delay=0.0005)


@needs_fw
def test_the_firmware_supervisor_cuts_what_it_should(sitl: Path, tmp_path: Path) -> None:
    vfile = peers.write_vehicle(peers.peers_vehicle(0.0), tmp_path / "v.txt")
    # a nominal hover: flying throughout, no tumble, no cut
    hover = peers.fly(sitl, peers.Flight("hqsym", "step"), vfile)
    assert hover["supervisor_cut"] == "none" and math.isnan(hover["supervisor_cut_s"])
    assert math.isnan(hover["tumble_s"])
    # Lee from 170 deg cuts every motor at 0 (test_what_the_study_measured): the supervisor sees
    # no thrust over idle after t = 0, so it is "not flying" at the first 25 Hz update 2 s
    # later (IS_FLYING_HYSTERESIS_THRESHOLD), "landed" then, and after LANDING_TIMEOUT_MS =
    # 3000 ms (the first update beyond it, 40 ms later) it resets: the motors stop at 5.04 s.
    # A free fall is not a tumble (|acc| < 0.1 G restarts the clock).
    lee = peers.fly(sitl, peers.Flight("lee", "recover-170"), vfile)
    assert lee["supervisor_cut"] == "reset" and lee["supervisor_cut_s"] == pytest.approx(5.04)
    assert math.isnan(lee["tumble_s"])
    # forced: a 25 m/s^2 downward push beats the full thrust (about 2 G), so the body-frame
    # accelerometer reads z < -0.2 G: the upside-down check fires after 0.1 s, at the first
    # 25 Hz update beyond it (0.12 s), and the supervisor's "crashed" state cuts the motors
    pushed = peers.fly(sitl, peers.Flight("pid", "step"), vfile,
                       options=peers.SitlOptions(wind=(0.0, 0.0, -25.0)))  # fmt: skip
    assert pushed["tumble_s"] == pytest.approx(0.12) and pushed["supervisor_cut"] == "tumbled"
    assert pushed["supervisor_cut_s"] == pytest.approx(0.12)


@needs_fw
def test_spin_and_gust_variations(sitl: Path, tmp_path: Path) -> None:
    vfile = peers.write_vehicle(peers.peers_vehicle(0.0), tmp_path / "v.txt")
    spin = peers.fly(sitl, peers.Flight("hqsym", "spin-x"), vfile)
    # 2500 deg/s at the start; the gyro clips at 2000 until the rate loop brakes below it
    assert spin["max_rate_dps"] == pytest.approx(2500.0) and spin["gyro_clipped_ticks"] > 0
    assert spin["nan_ticks"] == 0 and spin["final_err_m"] < 0.005
    gust = peers.fly(sitl, peers.Flight("hqsym", "step"), vfile,
                     options=peers.SitlOptions(gust=(3.0, 0.0, 0.0, 4.0, 0.5)))  # fmt: skip
    assert gust["onset_s"] == 4.0 and 0.01 < gust["onset_max_err_m"] < gust["max_err_m"]
    # back within 5 cm of the setpoint within 2 s of the gust (0: it never left the band)
    assert 0.0 <= gust["onset_recover_s"] < 2.0 and gust["final_err_m"] < 0.005


BAD_OPTIONS = [
    ["--estimator", "ukf"], ["--kalman-start", "upright"], ["--imu", "mpu9250"],
    ["--estimate-delay", "0.2"], ["--estimate-delay", "0.0005"], ["--estimate-delay", "-0.001"],
    ["--gyro-noise", "-1"], ["--gyro-bias", "1,2"], ["--gyro-bias", "1,,2"], ["--wind", "1,2,x"],
    ["--gust", "0,0,1,2,0"], ["--gust", "0,0,1,-1,1"], ["--seed", "-1"], ["--mocap-noise", "nan"],
    ["--wind"],
]  # fmt: skip


@needs_fw
@pytest.mark.parametrize("bad", BAD_OPTIONS, ids=lambda b: " ".join(b))
def test_bad_sitl_options_exit_2_in_one_line(sitl: Path, tmp_path: Path, bad: list[str]) -> None:
    vfile = peers.write_vehicle(peers.peers_vehicle(0.0), tmp_path / "v.txt")
    proc = subprocess.run([str(sitl), "fly", "hqsym", "step", str(vfile), *bad],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stderr.startswith("cf_peers: ")


@pytest.mark.parametrize("kwargs", [
    {"estimator": "ukf"}, {"kalman_start": "up"}, {"imu": "x"}, {"gyro_noise": -0.1},
    {"gyro_bias": (0.0, 1.0)}, {"wind": (0.0, math.nan, 0.0)}, {"gust": (1.0, 0, 0, 1.0, 0.0)},
    {"seed": -3}, {"seed": 1.5}, {"mocap_noise": True}, {"estimate_delay": 0.5},
])  # fmt: skip
def test_sitl_options_are_checked_in_one_line(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError) as info:
        peers.SitlOptions(**kwargs)
    assert "\n" not in str(info.value) and str(info.value).startswith("SitlOptions.")
    assert peers.SitlOptions().args()[:2] == ["--estimator", "true"]


def test_estimator_build_says_in_one_line_what_is_missing(tmp_path: Path) -> None:
    (tmp_path / firmware.MARKER).parent.mkdir(parents=True)
    (tmp_path / firmware.MARKER).write_text("/* */\n")
    with pytest.raises(firmware.FirmwareError) as info:
        peers.build_sitl(tmp_path)
    assert "kalman_core.c" in str(info.value) and "\n" not in str(info.value)


def _member(tmp: Path, **change: Any) -> Path:
    """A vehicle file: the peers vehicle (mass +4 %) with one change of the robustness family
    (the robustness study's :class:`~hqsym.simulation.robustness.Variation`)."""
    from hqsym.simulation.robustness import Variation

    v = Variation("member", "member", mass=change.get("mass", peers.MASS_RATIO),
                  lag=change.get("lag", 0.0), battery=change.get("batt", 1.0),
                  effectiveness=change.get("eff", (1.0, 1.0, 1.0, 1.0)),
                  inertia=change.get("inertia", 1.0))  # fmt: skip
    return peers.write_vehicle(v.vehicle(), tmp / f"member_{len(list(tmp.iterdir()))}.txt")


# (member, scenario): (altitude lost [m], time to stay within 5 cm [s], final error [m]), the
# targets of "Flight-worthy off the nominal model" the shipped defaults meet (the 50 ms lag
# included); the peak-rate row (<= 1,600 deg/s up to 40 ms) is the one they miss, see below
_OFF_NOMINAL: list[tuple[dict[str, Any], str, float, tuple[float, float, float]]] = [
    *((dict(lag=lag), "recover-170", 0.0, (0.8, 4.0, 0.05)) for lag in (0.02, 0.03, 0.04, 0.05)),
    *((dict(lag=lag), "step", 0.0, (0.5, 2.0, 0.05)) for lag in (0.02, 0.03, 0.04, 0.05)),
    *((dict(lag=lag), "circle-yaw-flip", yaw, (0.5, 4.5, 0.003))
      for lag in (0.02, 0.03, 0.04, 0.05) for yaw in (178.0, -178.0)),
    # a constant disturbance: the target is the steady error (<= 5 mm); the altitude lost from
    # 170 deg is bounded loosely (the integral has to learn the disturbance while flipping)
    *((dict(mass=m), sc, 0.0, (1.0, 4.5, 0.005)) for m in (1.25, 0.85)
      for sc in ("recover-170", "step")),
    (dict(batt=0.85), "recover-170", 0.0, (1.0, 4.5, 0.005)),
    (dict(batt=0.85), "step", 0.0, (1.0, 2.25, 0.005)),
    *((dict(inertia=s), "recover-170", 0.0, (0.75, 4.5, 0.0075)) for s in (0.7, 1.5)),
    (dict(eff=(0.8, 1.0, 1.0, 1.0)), "recover-170", 0.0, (0.75, 4.5, 0.0075)),
    (dict(eff=(0.8, 1.0, 1.0, 1.0)), "circle-yaw-flip", 178.0, (0.75, 4.5, 0.0075)),
]  # fmt: skip


@needs_fw
def test_the_shipped_defaults_hold_off_the_nominal_model(sitl: Path, tmp_path: Path) -> None:
    """The shipped adapter (no PARAM writes) on each member of the robustness family, one change
    at a time: no NaN, the supervisor never cuts, within the issue's targets. Simulation figures
    of a deterministic SITL, not timings."""
    rates = []
    for change, scenario, yaw, (lost, within, final) in _OFF_NOMINAL:
        f = peers.Flight("hqsym", scenario, yaw, change.get("lag", 0.0))
        r = peers.fly(sitl, f, _member(tmp_path, **change))
        where = f"{change} {scenario} {yaw:+g}: {r}"
        assert r["nan_ticks"] == 0 and r["supervisor_cut"] == "none", where
        assert r["alt_lost_m"] <= lost and r["t_within_5cm_s"] <= within, where
        assert r["final_err_m"] <= final, where
        if scenario == "recover-170" and change.get("lag", 0.0) <= 0.04:
            rates.append(r["max_rate_dps"])
    # the peak body rate stays within 80 % of the gyro's range up to 40 ms of lag (the rate
    # loop's lead on the motors' lag)
    assert max(rates) <= 1600.0, rates


@needs_fw
def test_the_shipped_defaults_on_the_firmwares_kalman_estimate(sitl: Path, tmp_path: Path) -> None:
    """On the firmware's EKF (BMI088 filters, 100 Hz motion capture with 1 mm noise, the filter
    started at the true attitude): recover from 170 deg <= 0.8 m / 4 s, the circle <= 1 cm at
    20 s, the step <= 2 s."""
    opts = peers.SitlOptions(estimator="kalman", imu="bmi088")
    vf = _member(tmp_path)
    cases = (("recover-170", 0.0, (0.8, 4.0, 0.05)), ("step", 0.0, (0.5, 2.0, 0.05)),
             ("circle-yaw-flip", 178.0, (0.5, 4.5, 0.01)),
             ("circle-yaw-flip", -178.0, (0.5, 4.5, 0.01)))  # fmt: skip
    for scenario, yaw, (lost, within, final) in cases:
        r = peers.fly(sitl, peers.Flight("hqsym", scenario, yaw, 0.0), vf, options=opts)
        where = f"{scenario} {yaw:+g}: {r}"
        assert r["nan_ticks"] == 0 and r["supervisor_cut"] == "none", where
        assert r["alt_lost_m"] <= lost and r["t_within_5cm_s"] <= within, where
        assert r["final_err_m"] <= final, where


@needs_fw
@pytest.mark.parametrize("scenario", ["spin-x", "spin-y", "spin-z"])
def test_a_2500_deg_s_spin_is_arrested_with_the_gyro_saturated(
    sitl: Path, tmp_path: Path, scenario: str
) -> None:
    """2,500 deg/s beyond the gyro's 2,000: the adapter clamps the readings and keeps its rate
    loop, so the spin is arrested and the position held within 3 s (nominal motors)."""
    r = peers.fly(sitl, peers.Flight("hqsym", scenario, 0.0, 0.0), _member(tmp_path))
    assert r["gyro_saturated_ticks"] > 0 and r["gyro_fault_ticks"] == 0, r
    assert r["nan_ticks"] == 0 and r["t_within_5cm_s"] <= 3.0 and r["final_err_m"] < 0.005, r


def test_config_params_are_the_adapters_param_names() -> None:
    """A configuration as PARAM writes: every name in the adapter's PARAM group (one list), the
    law's values, the [rate_loop] as kwx kwy kwz motorTau leadRatio; runtime options only where
    the file sets them (the adapter keeps its stale time otherwise)."""
    from hqsym.config import parse_config

    cfg = parse_config({"kp": 7.5, "hold_time": 0.2, "rate_loop": {
        "kw": [90.0, 91.0, 12.5], "motor_tau": 0.03, "lead_ratio": 0.4}})  # fmt: skip
    params = peers.config_params(cfg)
    assert set(params) <= set(peers.HQSYM_PARAMS)
    assert params["kp"] == 7.5 and params["mass"] == cfg.params.m and "g" not in params
    assert (params["kwx"], params["kwy"], params["kwz"]) == (90.0, 91.0, 12.5)
    assert (params["motorTau"], params["leadRatio"]) == (0.03, 0.4)
    assert params["holdTime"] == 0.2 and "staleTime" not in params


@needs_fw
def test_simulate_sitl_flies_the_adapter_in_the_firmware_sitl(tmp_path: Path) -> None:
    """`hqsym simulate SCENARIO --sitl`: the same flight as peers.fly with the same chain (its
    summary is that row), the tuned gains by default; options without --sitl are refused."""
    from hqsym.cli import main

    out = tmp_path / "out"
    argv = ["simulate", "recover-170", "--sitl", "--estimator", "kalman", "--imu", "bmi088",
            "--motor-lag", "0.03", "--out", str(out), "-q"]  # fmt: skip
    assert main(argv) == 0
    got = json.loads((out / "hqsym_recover-170_lag30ms_summary.json").read_text())
    exe = peers.build_sitl()
    vf = peers.write_vehicle(peers.peers_vehicle(0.03), tmp_path / "v.txt")
    want = peers.fly(exe, peers.Flight("hqsym", "recover-170", 0.0, 0.03), vf,
                     options=peers.SitlOptions(estimator="kalman", imu="bmi088"))  # fmt: skip
    for key in ("alt_lost_m", "final_err_m", "max_rate_dps", "est_att_err_max_deg"):
        assert got[key] == want[key], key
    assert got["config"].startswith("hqsym/tuned/crazyflie.toml")
    assert (out / "hqsym_recover-170_lag30ms.csv").stat().st_size > 1000
    for bad in (["simulate", "step", "--estimator", "kalman"], ["simulate", "paper", "--sitl"],
                ["simulate", "step", "--sitl", "--motor-lag", "-1"]):  # fmt: skip
        proc = subprocess.run([sys.executable, "-m", "hqsym.cli", *bad, "--out", str(out)],
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, bad

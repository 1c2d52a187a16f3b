"""The rotorpy adapter (issue 4): frames, quaternion order, yaw sign, and flight."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from hqsym import so3
from hqsym.adapters.rotorpy import F, HybridCTBR, enu_to_paper_quat

rotorpy = pytest.importorskip("rotorpy", reason="rotorpy is an optional extra (hqsym[rotorpy])")
from rotorpy.vehicles.crazyflie_params import quad_params  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from rotorpy_circle import fly  # noqa: E402


def test_frame_conversion_of_a_yawing_attitude() -> None:
    """R_paper = F R_enu F, and a yaw psi in ENU is a yaw -psi in the paper's frame."""
    for psi in (0.4, -1.3, 2.9):
        q_enu = np.array([0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2)])  # [x, y, z, w]
        R_enu = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0],
                          [0, 0, 1]])  # fmt: skip
        qp = enu_to_paper_quat(q_enu)
        np.testing.assert_allclose(so3.quat_rot(qp), F @ R_enu @ F, atol=1e-15)
        np.testing.assert_allclose(qp, so3.quat_from_yaw(-psi), atol=1e-15)
    ctl = HybridCTBR(quad_params)
    sp = ctl.setpoint({"x": np.array([1.0, 2.0, 3.0]), "yaw": 0.7, "yaw_dot": 0.2})
    np.testing.assert_allclose(sp[0:3], [1.0, -2.0, -3.0])
    np.testing.assert_allclose(sp[12:16], so3.quat_from_yaw(-0.7))
    np.testing.assert_allclose(sp[16:19], [0, 0, -0.2])
    assert ctl.params.m == quad_params["mass"]


def test_hover_command_is_the_weight_along_body_z() -> None:
    ctl = HybridCTBR(quad_params)
    state = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]),
             "w": np.zeros(3)}  # fmt: skip
    cmd = ctl.update(0.0, state, {"x": np.zeros(3), "yaw": 0.0, "yaw_dot": 0.0})
    assert cmd["cmd_thrust"] == pytest.approx(quad_params["mass"] * 9.81)
    np.testing.assert_allclose(cmd["cmd_w"], 0, atol=1e-12)


@pytest.mark.parametrize("yaw", ["const", "phase"])
def test_tracks_a_circle_in_rotorpy_from_180_degrees(yaw: str) -> None:
    """Both h(0): within 5 cm after 20 s, turning about half a turn in opposite senses."""
    turns = []
    for h0 in (1.0, -1.0):
        res = fly(h0=h0, yaw=yaw, duration=20.0)
        assert res["status"] == 0 and res["jumps"] == 0
        assert res["error"][-1] < 0.05, (h0, res["error"][-1])
        rel = res["yaw"] - (0.3 if yaw == "const" else np.radians(20) * res["t"])
        turns.append(math.degrees(rel[-1] - rel[0]))
    assert all(150 < abs(t) < 210 for t in turns), turns
    assert np.sign(turns[0]) == -np.sign(turns[1]), turns

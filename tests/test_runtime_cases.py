"""The closed-loop cases of docs/runtime.md's case table (issue 12, part 6), one test per row, on
both C builds and the Python mirror of the step."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hqsym import so3
from hqsym.runtime import CController
from hqsym.step import (
    LIMITED_QUAT,
    Fallback,
    ReferenceController,
    RuntimeOptions,
    Status,
)

SP = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
MS = np.r_[0.1, 0, 0, 0, 0, 0, 1.0, 0, 0, 0]
KINDS = ["c", "c-f32", "python"]


def _controller(kind: str, options: RuntimeOptions | None = None):  # type: ignore[no-untyped-def]
    if kind == "python":
        return ReferenceController(options=options)
    return CController(options=options, variant="float32" if kind == "c-f32" else "double")


@pytest.mark.parametrize("kind", KINDS)
def test_a_stuck_sensor_is_rejected_after_stale_time(kind: str) -> None:
    """A measurement repeated bit for bit: with stale_time = 0.1 s the 50th repeat at 2 ms is
    ERR_STALE (hold, then level); a measurement that moves never is; off by default."""
    ctl = _controller(kind, RuntimeOptions(stale_time=0.1))
    statuses = [ctl.update(SP, MS, 0.002).status for _ in range(120)]
    first = statuses.index(Status.ERR_STALE)
    assert all(s == Status.OK for s in statuses[:first]) and 49 <= first <= 51, first
    assert all(s == Status.ERR_STALE for s in statuses[first:])
    out = ctl.update(SP, MS, 0.002)
    assert out.fallback == Fallback.LEVEL  # held for hold_time = 0.1 s, then level
    moving = _controller(kind, RuntimeOptions(stale_time=0.1))
    for k in range(120):
        ms = MS.copy()
        ms[0] += 1e-6 * k
        assert moving.update(SP, ms, 0.002).status == Status.OK
    default = _controller(kind)
    assert all(default.update(SP, MS, 0.002).status == Status.OK for _ in range(1100))


@pytest.mark.parametrize("kind", KINDS)
def test_a_quaternion_slightly_off_unit_is_normalised_and_reported(kind: str) -> None:
    """|q| = 1.02 is accepted and normalised (the same command as the unit quaternion, to
    rounding) with HQSYM_LIMITED_QUAT; within 1 % nothing is reported; beyond 10 % rejected."""
    q = so3.quat_from_yaw(0.3)
    exact, off = _controller(kind), _controller(kind)
    a = exact.update(SP, np.r_[MS[:6], q], 0.002)
    b = off.update(SP, np.r_[MS[:6], 1.02 * q], 0.002)
    assert a.status == b.status == Status.OK and not a.limited & LIMITED_QUAT
    assert b.limited & LIMITED_QUAT
    tol = 1e-12 if kind != "c-f32" else 1e-5
    np.testing.assert_allclose(np.r_[b.T, b.omega], np.r_[a.T, a.omega], rtol=tol, atol=tol)
    assert not _controller(kind).update(SP, np.r_[MS[:6], 1.005 * q], 0.002).limited
    assert _controller(kind).update(SP, np.r_[MS[:6], 1.2 * q], 0.002).status == (
        Status.ERR_MEASUREMENT_QUAT
    )
    assert _controller(kind).update(np.r_[SP[:12], 0.85, 0, 0, 0, SP[16:]], MS, 0.002).status == (
        Status.ERR_SETPOINT_QUAT
    )


def _level_command(kind: str, q: np.ndarray) -> np.ndarray:
    """The LEVEL fallback's rate command at attitude q (a rejected setpoint, no command held)."""
    ctl = _controller(kind, RuntimeOptions(hold_time=0.0))
    out = ctl.update(np.r_[np.nan, SP[1:]], np.r_[MS[:6], q], 0.002)
    assert out.status == Status.ERR_SETPOINT and out.fallback == Fallback.LEVEL
    return out.omega


@pytest.mark.parametrize("kind", KINDS)
def test_the_level_fallback_turns_an_inverted_vehicle(kind: str) -> None:
    """The levelling command kq e3 x b vanished upside down; beyond 90 deg of tilt its magnitude
    now grows to 2 kq at 180 deg (about body x exactly inverted), and it always reduces the tilt.
    Below 90 deg it is the former kq (e3 x b)."""
    kq = 3.0
    tol = 1e-12 if kind != "c-f32" else 1e-5
    for deg in (10.0, 60.0, 89.0, 91.0, 120.0, 170.0, 179.0, 180.0):
        for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.6, 0.8, 0.0)):
            q = np.r_[math.cos(math.radians(deg) / 2), math.sin(math.radians(deg) / 2) *
                      np.asarray(axis)]  # fmt: skip
            w = _level_command(kind, q)
            b = so3.quat_rot(q).T @ np.array([0.0, 0.0, 1.0])
            s = math.hypot(b[0], b[1])
            assert w[2] == 0.0
            if deg < 90:
                np.testing.assert_allclose(w, kq * np.cross([0, 0, 1.0], b), atol=tol)
            else:
                assert np.linalg.norm(w) == pytest.approx(kq * (2 - s), rel=1e-5, abs=1e-5)
            # the tilt decreases under the command: b' = b x w (body frame), e3 . b grows (at
            # exactly 180 deg only to second order: there the command is 2 kq, not 0)
            if deg < 180:
                assert np.dot([0.0, 0.0, 1.0], np.cross(b, w)) > 0, (deg, axis)
    np.testing.assert_allclose(_level_command(kind, np.array([0.0, 1.0, 0.0, 0.0])),
                               [2 * kq, 0.0, 0.0], atol=tol)  # fmt: skip


def _tracking_inputs(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """n (setpoint, measurement) pairs of a vehicle off its hover point, tilted and yawing."""
    rows = []
    for k in range(n):
        q = so3.quat_mul(so3.quat_from_yaw(0.01 * k), so3.quat_from_axis_angle(
            np.array([1.0, 0.0, 0.0]), 0.4))  # fmt: skip
        rows.append((SP, np.r_[0.3 - 1e-3 * k, -0.2, 0.1, 0.05, 0.0, -0.02, q]))
    return rows


@pytest.mark.parametrize("kind", KINDS)
def test_set_params_keeps_the_controller_state_and_its_monitor(kind: str) -> None:
    """<prefix>_set_params: z, h, b1, the lifting memory and the monitor (stale and hold timers,
    counters) are bit-for-bit what they were; the next steps equal those of a controller that
    ran with the new gains from that state (the Python mirror, an independent implementation,
    to 1e-12 in double); a rejected set changes nothing."""
    ctl = _controller(kind, RuntimeOptions(stale_time=0.1))
    inputs = _tracking_inputs(80)
    for sp, ms in inputs[:40]:
        assert ctl.update(sp, ms, 0.002).status == Status.OK
    ctl.update(SP, MS, float("nan"))  # one rejected call: the monitor has something to keep
    state, monitor = ctl.state_bytes(), ctl.monitor
    assert np.any(ctl.state["z"] != 0) and monitor["n_rejected"] == 1
    new = ctl.params.replace(kp=2.0, kq=4.0)
    assert ctl.set_params(new) == Status.OK
    assert ctl.state_bytes() == state and ctl.monitor == monitor
    bad = ctl.params.replace(b_max=2.0)  # breaks b_max < K
    assert ctl.set_params(bad) == Status.ERR_PARAM
    assert ctl.state_bytes() == state and ctl.monitor == monitor and ctl.params.kp == 2.0
    if kind == "c":
        mirror = ReferenceController(options=RuntimeOptions(stale_time=0.1))
        for sp, ms in inputs[:40]:
            mirror.update(sp, ms, 0.002)
        mirror.update(SP, MS, float("nan"))
        assert mirror.set_params(new) == Status.OK
        for sp, ms in inputs[40:]:
            a, b = ctl.update(sp, ms, 0.002), mirror.update(sp, ms, 0.002)
            assert a.status == b.status == Status.OK
            np.testing.assert_allclose(a.omega, b.omega, rtol=1e-12, atol=1e-12)
            assert a.T == pytest.approx(b.T, rel=1e-12)
        np.testing.assert_allclose(ctl.state["z"], mirror.state["z"], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kind", KINDS)
def test_set_params_clips_the_state_into_boxes_that_shrank(kind: str) -> None:
    ctl = _controller(kind)
    ctl.update(SP, MS, 0.002)
    if kind == "python":
        ctl._st.z[:] = [2.5, -2.5, 0.1]
    else:
        ctl.set_state_field("z", [2.5, -2.5, 0.1])
    assert ctl.set_params(ctl.params.replace(z_max=1.0)) == Status.OK
    np.testing.assert_allclose(ctl.state["z"], [1.0, -1.0, 0.1], rtol=1e-7)


def test_set_params_before_init_is_not_initialized() -> None:
    import ctypes

    from hqsym.runtime import load_library

    lib = load_library("double")
    ctl, prm = lib.s["controller"](), lib.s["params"]()
    lib.c.params_default(ctypes.byref(prm))
    assert lib.c.set_params(ctypes.byref(ctl), ctypes.byref(prm)) == Status.ERR_NOT_INITIALIZED
    assert lib.c.set_params(None, ctypes.byref(prm)) == Status.ERR_NULL

"""Property tests over the compiled runtime (hypothesis, issue 6).

Valid inputs (within the documented bounds, meeting Assumptions 4 and 5) are never rejected:
with |ad| <= 3 m/s^2 and the default gains, |mu| >= g - sqrt(3)(L + K) - |ad| = 3.3 m/s^2 and, with
e3^T Rd e3 >= 0 and b_z >= 3.3 / |mu|, 1 + c = |a + b|^2 / 2 >= 0.013, far from the singular
thresholds. Invalid inputs always are, with the status of the first failing check, and the state
is bit-for-bit unchanged after any rejection.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hqsym import so3
from hqsym.runtime import CController
from hqsym.step import MAX_ACCELERATION, MAX_POSITION, MAX_VELOCITY, Status

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
finite = st.floats(allow_nan=False, allow_infinity=False)


def _vec(lim: float, n: int = 3) -> st.SearchStrategy[list[float]]:
    return st.lists(st.floats(-lim, lim), min_size=n, max_size=n)


@st.composite
def unit_quaternion(draw: st.DrawFn, tilt_max: float = math.pi) -> np.ndarray:
    axis = np.array(draw(_vec(1.0)))
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    angle = draw(st.floats(-tilt_max, tilt_max))
    q = so3.quat_from_axis_angle(axis / np.linalg.norm(axis), angle)
    sign = draw(st.sampled_from([-1.0, 1.0]))
    scale = draw(st.floats(0.92, 1.08))  # within HQSYM_QUAT_NORM_TOL (0.1)
    return np.asarray(sign * scale * q)


@st.composite
def valid_setpoint(draw: st.DrawFn) -> np.ndarray:
    # Assumption 5: e3^T Rd e3 >= 0, i.e. a tilt of at most 90 deg
    yaw = so3.quat_from_yaw(draw(st.floats(-math.pi, math.pi)))
    tilt_axis = np.array([1.0, draw(st.floats(-1, 1)), 0.0])
    tilt = so3.quat_from_axis_angle(tilt_axis / np.linalg.norm(tilt_axis),
                                    draw(st.floats(-math.pi / 2, math.pi / 2)))  # fmt: skip
    qd = so3.quat_mul(tilt, yaw)
    ad = np.array(draw(_vec(1.7)))  # |ad| <= 3: Assumption 4 with margin
    return np.r_[draw(_vec(1e4)), draw(_vec(50.0)), ad, draw(_vec(100.0)), qd, draw(_vec(10.0))]


@st.composite
def valid_measurement(draw: st.DrawFn) -> np.ndarray:
    return np.r_[draw(_vec(1e4)), draw(_vec(100.0)), draw(unit_quaternion())]


dts = st.floats(1e-5, 1.0)


@SETTINGS
@given(st.lists(st.tuples(valid_setpoint(), valid_measurement(), dts), min_size=1, max_size=8),
       st.sampled_from(["double", "float32"]), st.sampled_from([1.0, -1.0]))  # fmt: skip
def test_valid_inputs_are_never_rejected(steps, variant, h0) -> None:
    ctl = CController(variant=variant)
    assert ctl.set_logic(h0) == Status.OK
    for sp, ms, dt in steps:
        out = ctl.update(sp, ms, dt)
        assert out.status == Status.OK, (out.status, sp, ms, dt)
        assert np.all(np.isfinite(np.r_[out.T, out.omega, out.eta1])) and out.h in (1.0, -1.0)
    state = ctl.state
    assert np.all(np.isfinite(state["z"])) and np.all(np.isfinite(state["b1"]))


# (kind of corruption, where) -> expected status
SETPOINT_FIELDS = [(0, 3, MAX_POSITION), (3, 6, MAX_VELOCITY), (6, 9, MAX_ACCELERATION),
                   (9, 12, 1e4), (16, 19, 1e3)]  # fmt: skip
MEAS_FIELDS = [(0, 3, MAX_POSITION), (3, 6, MAX_VELOCITY)]


@st.composite
def invalid_case(draw: st.DrawFn):
    sp, ms, dt = draw(valid_setpoint()), draw(valid_measurement()), draw(dts)
    kind = draw(st.sampled_from(["dt", "setpoint", "qd", "meas", "q"]))
    bad = draw(st.sampled_from([math.nan, math.inf, -math.inf, "beyond"]))
    sp, ms = sp.copy(), ms.copy()
    if kind == "dt":
        dt = draw(st.sampled_from([0.0, -1e-3, math.nan, math.inf, 1.001, -math.inf]))
        return sp, ms, dt, Status.ERR_DT
    if kind in ("setpoint", "meas"):
        lo, hi, bound = draw(st.sampled_from(SETPOINT_FIELDS if kind == "setpoint"
                                             else MEAS_FIELDS))  # fmt: skip
        i = draw(st.integers(lo, hi - 1))
        value = bound * draw(st.floats(1.0 + 1e-6, 1e3)) if bad == "beyond" else bad
        value *= draw(st.sampled_from([-1.0, 1.0]))
        (sp if kind == "setpoint" else ms)[i] = value
        return sp, ms, dt, Status.ERR_SETPOINT if kind == "setpoint" else Status.ERR_MEASUREMENT
    arr, lo = (sp, 12) if kind == "qd" else (ms, 6)
    if bad == "beyond":  # norm off by more than the tolerance (zero included)
        arr[lo : lo + 4] *= draw(st.sampled_from([0.0, 0.5, 0.75, 1.3, 10.0]))
    else:
        arr[lo + draw(st.integers(0, 3))] = bad
    return sp, ms, dt, Status.ERR_SETPOINT_QUAT if kind == "qd" else Status.ERR_MEASUREMENT_QUAT


@SETTINGS
@given(st.tuples(valid_setpoint(), valid_measurement()), st.lists(invalid_case(), min_size=1,
       max_size=6), st.sampled_from(["double", "float32"]))  # fmt: skip
def test_invalid_inputs_are_always_rejected_and_state_kept(first, cases, variant) -> None:
    ctl = CController(variant=variant)
    assert ctl.update(first[0], first[1], 0.002).status == Status.OK
    for sp, ms, dt, want in cases:
        before = ctl.state_bytes()
        out = ctl.update(sp, ms, dt)
        assert out.status == want
        assert ctl.state_bytes() == before
        assert np.all(np.isfinite(np.r_[out.T, out.omega, out.eta1, out.h]))

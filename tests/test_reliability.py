"""Windup, parameter validation parity between Python and C, and recovery (issue 6)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hqsym.design import default_design
from hqsym.params import PARAM_NAMES, Params
from hqsym.runtime import CController
from hqsym.step import LIMITED_Z, ReferenceController, Status


def _windup_run(ctl, n: int, dt: float) -> list:
    """A vehicle held 1 m away from a hover setpoint (as a bias |b| >= K would hold it):
    the integral state winds up at kz kv Sat(s) = 1.5 m/s^3."""
    sp = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
    ms = np.r_[1.0, 0, 0, np.zeros(3), 1.0, 0, 0, 0]
    return [ctl.update(sp, ms, dt) for _ in range(n)]


@pytest.mark.parametrize("kind", ["c", "c-f32", "symbolic"])
def test_windup_stops_at_the_box(kind: str) -> None:
    """The law projects z' onto |z_i| <= z_max and the step clips: z ends exactly on the box, and
    once there the law's own zdot is 0 in the outward component."""
    params = Params(z_max=5.0)
    variant = "float32" if kind == "c-f32" else "double"
    ctl = (ReferenceController(params) if kind == "symbolic"
           else CController(params, variant=variant))  # fmt: skip
    outs = _windup_run(ctl, 40, 0.5)
    assert all(o.status == Status.OK for o in outs)
    z = ctl.state["z"]
    assert z[0] == 5.0
    assert outs[-1].zdot[0] == 0.0 and outs[0].zdot[0] > 0
    assert any(o.limited & LIMITED_Z for o in outs) and not outs[0].limited & LIMITED_Z
    # without the box the paper's z grows without bound (here: linearly)
    free = CController(Params(z_max=0.0))
    _windup_run(free, 40, 0.5)
    assert free.state["z"][0] > 25.0


def test_the_box_leaves_the_papers_circle_unchanged() -> None:
    """On the paper's experiment z never reaches the box: the flight with the default z_max = 3
    equals the flight with the box off, bit for bit."""
    from dataclasses import replace

    from hqsym.sim import paper_scenario, simulate

    for h0 in (1.0, -1.0):
        sc = paper_scenario(h0=h0, duration=30.0)
        boxed, free = simulate(sc, "c"), simulate(replace(sc, params=Params(z_max=0.0)), "c")
        assert np.abs(boxed["z"]).max() < sc.params.z_max
        for key in ("p", "q", "T", "omega", "z", "b1"):
            np.testing.assert_array_equal(boxed[key], free[key])


def test_no_self_inflicted_state_error_with_the_boxes_off() -> None:
    """The issue's reproducer: boxes off, huge gains, a fast vehicle. The Euler step would commit
    |z| > HQSYM_MAX_STATE; it clips there instead, so no call after the first reports ERR_STATE
    and the state stays bounded."""
    from hqsym.step import MAX_STATE

    params = Params(z_max=0.0, b1_max=0.0, kz=1e4, kp=1e4)
    for variant in ("double", "float32"):
        ctl = CController(params, variant=variant)
        sp = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
        ms = np.r_[np.zeros(3), 50.0, 0, 0, 1.0, 0, 0, 0]
        statuses = [ctl.update(sp, ms, 0.002).status for _ in range(200)]
        assert Status.ERR_STATE not in statuses, statuses[:5]
        assert statuses[0] == Status.OK
        st = ctl.state
        assert np.all(np.abs(st["z"]) <= MAX_STATE) and np.all(np.abs(st["b1"]) <= MAX_STATE)
        assert np.abs(st["z"]).max() == MAX_STATE  # it did reach the bound, and stayed there


_value = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(1e-7, 2e4),
    # 0.54930614433405...: atanh(0.5), where Sat_K(z_max) = b_max at the defaults
    st.sampled_from(
        [
            0.0,
            -1.0,
            1e-6,
            1e4,
            0.5,
            0.499999,
            0.999999,
            1.0,
            5.0,
            9.81,
            1e6,
            0.5493061443340547,
            0.5493061443340548,
            0.5493061443340549,
        ]
    ),
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(PARAM_NAMES), _value, max_size=4))
def test_python_and_c_accept_exactly_the_same_parameters(values: dict[str, float]) -> None:
    python_ok, c_ok = _accepted(values)
    assert python_ok == c_ok, values


def _accepted(values: dict[str, float]) -> tuple[bool, bool]:
    """Whether Python (the design's rules) and C (``hqsym_init``) accept ``values``."""
    try:
        default_design().check_params(Params(**values))
        python_ok = True
    except ValueError:
        python_ok = False
    try:
        CController(_unchecked(values))
        c_ok = True
    except ValueError:
        c_ok = False
    return python_ok, c_ok


def _unchecked(values: dict[str, float]) -> Params:
    """A Params object that skips Python's validation, to see what the C init says alone."""
    p = Params.__new__(Params)
    object.__setattr__(p, "extra", ())
    for name in PARAM_NAMES:
        object.__setattr__(p, name, float(values.get(name, getattr(Params(), name))))
    return p


def test_recovery_after_a_burst_of_garbage() -> None:
    ctl = CController()
    sp = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
    ms = np.r_[0.3, 0, 0, np.zeros(3), 1.0, 0, 0, 0]
    good = ctl.update(sp, ms, 0.002)
    garbage = ms.copy()
    garbage[6:10] = 0.0  # an uninitialised message
    for _ in range(200):
        assert ctl.update(sp, garbage, 0.002).status == Status.ERR_MEASUREMENT_QUAT
    assert ctl.monitor["rejection_streak"] == 200
    assert ctl.monitor["hold_timer"] == pytest.approx(0.4)
    again = ctl.update(sp, ms, 0.002)
    assert again.status == Status.OK and ctl.monitor["rejection_streak"] == 0
    assert again.T == pytest.approx(good.T, rel=1e-3)


def test_assumption4_boundary_of_the_issue_agrees_in_python_and_c() -> None:
    """The issue's boundary case, where the old hand-kept C rule (sqrt(3) (L + K)) and Python's
    (sqrt(3) L + sqrt(3) K) disagreed: both now evaluate the one generated rule. g is walked over
    the neighbouring doubles so that the boundary itself is crossed."""
    base = {"L": 0.8526951547551145, "K": 2.2698545704300996, "g": 5.408414773181026}
    g = base["g"]
    outcomes = set()
    for k in range(-4, 5):
        values = dict(base, g=float(np.nextafter(g, np.inf if k > 0 else -np.inf)) if k else g)
        for _ in range(abs(k) - 1):
            values["g"] = float(np.nextafter(values["g"], np.inf if k > 0 else -np.inf))
        python_ok, c_ok = _accepted(values)
        assert python_ok == c_ok, values
        outcomes.add(python_ok)
    assert outcomes == {True, False}  # the walk crossed the boundary

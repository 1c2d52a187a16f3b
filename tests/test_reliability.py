"""Windup, parameter validation parity between Python and C, and recovery (issue 6)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hqsym.params import PARAM_NAMES, Params, check_assumption4
from hqsym.position_law import SaturatedPD
from hqsym.runtime import CController
from hqsym.step import LIMITED_Z, ReferenceController, RuntimeOptions, Status


def _windup_run(ctl, n: int, dt: float) -> list:
    """A vehicle held 1 m away from a hover setpoint (as a bias |b| >= K would hold it):
    the integral state winds up at kz kv Sat(s) = 1.5 m/s^3."""
    sp = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
    ms = np.r_[1.0, 0, 0, np.zeros(3), 1.0, 0, 0, 0]
    return [ctl.update(sp, ms, dt) for _ in range(n)]


@pytest.mark.parametrize("kind", ["c", "c-f32", "symbolic"])
def test_windup_is_clamped_in_the_runtime_integrator(kind: str) -> None:
    opts = RuntimeOptions(z_max=5.0)
    variant = "float32" if kind == "c-f32" else "double"
    ctl = (ReferenceController(options=opts) if kind == "symbolic"
           else CController(options=opts, variant=variant))  # fmt: skip
    outs = _windup_run(ctl, 40, 0.5)
    assert all(o.status == Status.OK for o in outs)
    z = ctl.state["z"]
    assert z[0] == pytest.approx(5.0) and abs(z[0]) <= 5.0
    assert outs[-1].limited & LIMITED_Z and not outs[0].limited & LIMITED_Z
    # without the clamp the paper's z grows without bound (here: linearly)
    free = CController(options=RuntimeOptions(z_max=0.0))
    _windup_run(free, 40, 0.5)
    assert free.state["z"][0] > 25.0


def test_default_clamp_leaves_the_law_unchanged() -> None:
    """At z_max = 20 K the saturation is already K to double precision."""
    assert math.tanh(20.0) == 1.0
    ctl = CController()  # default z_max = 20
    outs = _windup_run(ctl, 40, 0.5)
    assert ctl.state["z"][0] == pytest.approx(20.0)
    free = CController(options=RuntimeOptions(z_max=0.0))
    outs_free = _windup_run(free, 40, 0.5)
    assert outs[-1].T == outs_free[-1].T and np.array_equal(outs[-1].omega, outs_free[-1].omega)


_value = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(1e-7, 2e4),
    st.sampled_from([0.0, -1.0, 1e-6, 1e4, 0.5, 0.999999, 1.0, 5.0, 9.81]),
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(PARAM_NAMES), _value, max_size=4))
def test_python_and_c_accept_exactly_the_same_parameters(values: dict[str, float]) -> None:
    try:
        params = Params(**values)
        check_assumption4(params, SaturatedPD())
        python_ok = True
    except ValueError:
        python_ok = False
    try:
        CController(_unchecked(values))
        c_ok = True
    except ValueError:
        c_ok = False
    assert python_ok == c_ok, values


def _unchecked(values: dict[str, float]) -> Params:
    """A Params object that skips Python's validation, to see what the C init says alone."""
    p = Params.__new__(Params)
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

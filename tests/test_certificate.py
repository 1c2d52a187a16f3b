"""The Lyapunov certificate of notes section 6 (issue 2, test 5)."""

from __future__ import annotations

import numpy as np
import pytest

from hqsym.certificate import certificate_function
from hqsym.controller import ControllerSpec, build_controller
from hqsym.evaluate import evaluate_mapped
from hqsym.params import Params
from hqsym.position_law import ALGEBRAIC, SaturatedPD
from tests.conftest import random_law_inputs

N = 1500
TOL = 1e-9  # AD is exact; the identity holds to ~1e-15 relative, 1e-9 leaves 6 decades of room


def _flow_states(rng: np.random.Generator, params: Params, n: int, spec=None):
    """Random flow-set states: uniform q on S^3, both h, |b_i| < K, b1 != b."""
    refs, meas, states = random_law_inputs(rng, n, b_scale=0.95 * params.K)
    # keep the flow set h eta1 >= -delta (10b): flip h where the draw landed in D only
    F = build_controller(spec).jump_test
    hq = evaluate_mapped(F, refs, meas, states, params.to_vector())["h_eta1"][:, 0]
    states[hq < -params.delta, 3] *= -1
    b = rng.uniform(-0.95 * params.K, 0.95 * params.K, size=(n, 3))
    assert np.all(np.abs(b - states[:, 4:7]) > 0)
    return refs, meas, states, b


def _identity_error(C, refs, meas, states, b, params) -> np.ndarray:
    out = evaluate_mapped(C, refs, meas, states, params.to_vector(), b)
    return np.abs(out["Vdot"][:, 0] - out["rhs"][:, 0]) / (1 + np.abs(out["rhs"][:, 0]))


@pytest.mark.parametrize(
    "spec",
    [
        ControllerSpec(),
        ControllerSpec(form="rotation"),
        ControllerSpec(law=SaturatedPD(ALGEBRAIC), integral_saturation=ALGEBRAIC),
    ],
    ids=["quaternion", "rotation", "algebraic-saturations"],
)
def test_flow_identity_holds(rng: np.random.Generator, params: Params, spec) -> None:
    refs, meas, states, b = _flow_states(rng, params, N, spec)
    F = build_controller(spec).flow_set
    assert np.all(evaluate_mapped(F, refs, meas, states, params.to_vector())["in_C"] == 1)
    assert set(states[:, 3]) == {-1.0, 1.0}
    err = _identity_error(certificate_function(spec), refs, meas, states, b, params)
    assert err.max() <= TOL


def test_identity_holds_for_other_gains(rng: np.random.Generator) -> None:
    params = Params(
        m=1.2, kp=1.5, kv=2.5, L=2.0, kV0=0.3, kz=1.1, kq=0.7, kb1=4.0, k=2.5, K=1.5, delta=0.2
    )
    refs, meas, states, b = _flow_states(rng, params, 300)
    assert _identity_error(certificate_function(), refs, meas, states, b, params).max() <= TOL


def test_wrong_law_breaks_the_identity(rng: np.random.Generator, params: Params) -> None:
    """Flip the sign of omega1* and halve b1dot: the identity must fail by far more than TOL."""

    def wrong(e):
        return e["omega"] + 2 * e["R0"].T @ e["omega1_star"], e["b1dot"] / 2

    refs, meas, states, b = _flow_states(rng, params, N)
    err = _identity_error(certificate_function(override=wrong), refs, meas, states, b, params)
    assert np.median(err) > 1e3 * TOL
    assert np.mean(err > TOL) > 0.95
    # each mutation alone is caught too
    for mutate in (
        lambda e: (e["omega"] + 2 * e["R0"].T @ e["omega1_star"], e["b1dot"]),
        lambda e: (e["omega"], e["b1dot"] / 2),
    ):
        err = _identity_error(certificate_function(override=mutate), refs, meas, states, b, params)
        assert np.median(err) > 1e3 * TOL


def test_every_jump_lowers_V_by_4k_eta1(rng: np.random.Generator, params: Params) -> None:
    refs, meas, states = random_law_inputs(rng, 2000)
    Fs = build_controller()
    pv = params.to_vector()
    jt = evaluate_mapped(Fs.jump_test, refs, meas, states, pv)
    in_D = jt["jump"][:, 0] == 1
    assert in_D.sum() > 200
    refs, meas, states = refs[in_D], meas[in_D], states[in_D]
    b = rng.uniform(-0.9, 0.9, size=(len(refs), 3))
    plus = evaluate_mapped(Fs.jump_map, states)["state_plus"]
    np.testing.assert_array_equal(plus[:, 3], -states[:, 3])
    np.testing.assert_array_equal(np.delete(plus, 3, axis=1), np.delete(states, 3, axis=1))
    V = evaluate_mapped(Fs.lyapunov, refs, meas, states, pv, b)["V"][:, 0]
    Vp = evaluate_mapped(Fs.lyapunov, refs, meas, plus, pv, b)["V"][:, 0]
    eta1 = evaluate_mapped(Fs.law, refs, meas, states, pv)["eta1"][:, 0]
    np.testing.assert_allclose(V - Vp, 4 * params.k * np.abs(eta1), rtol=0, atol=1e-12)
    assert np.all(V - Vp >= 4 * params.k * params.delta - 1e-12)
    # after the jump the state is in the flow set
    assert np.all(evaluate_mapped(Fs.flow_set, refs, meas, plus, pv)["in_C"] == 1)

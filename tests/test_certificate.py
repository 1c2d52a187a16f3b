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
    # strictly inside the box |z_i| < z_max, where the identity holds (the boundary: below)
    states[:, 0:3] = 0.99 * params.z_max * np.tanh(states[:, 0:3] / params.z_max)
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


def _boundary_states(rng: np.random.Generator, params: Params, n: int):
    """Flow-set states with some components of z and b1 exactly on their box or beyond it (up to
    3x), and a true bias within the declared bound b_max."""
    refs, meas, states, _ = _flow_states(rng, params, n)
    for cols, box in ((slice(0, 3), params.z_max), (slice(4, 7), params.b1_max)):
        x = states[:, cols]
        pick = rng.random(x.shape) < 0.5
        scale = np.where(rng.random(x.shape) < 0.5, 1.0, rng.uniform(1.0, 3.0, x.shape))
        x[pick] = (np.sign(rng.normal(size=x.shape)) * box * scale)[pick]
    b = rng.uniform(-params.b_max, params.b_max, size=(n, 3))
    return refs, meas, states, b


def test_projection_keeps_the_inequality_at_and_beyond_the_box(
    rng: np.random.Generator, params: Params
) -> None:
    """At and beyond the boxes dV/dt <= -kV0 kz W0 - k kq |eps1|^2, and the gap is exactly the
    dropped terms kV0 (Sat_K(z_i) - b_i) z_i' + (b1_i - b_i) b1_i' / kb1 of the unprojected flow
    (evaluated with the boxes off), so the inequality is no accident of the sample."""
    refs, meas, states, b = _boundary_states(rng, params, N)
    out = evaluate_mapped(certificate_function(), refs, meas, states, params.to_vector(), b)
    vdot, rhs = out["Vdot"][:, 0], out["rhs"][:, 0]
    scale = 1 + np.abs(rhs)
    assert np.all(vdot <= rhs + TOL * scale)
    law = build_controller().law
    proj = evaluate_mapped(law, refs, meas, states, params.to_vector())
    raw = evaluate_mapped(law, refs, meas, states, params.replace(z_max=0, b1_max=0).to_vector())
    dz, db1 = proj["zdot"] - raw["zdot"], proj["b1dot"] - raw["b1dot"]
    z, b1 = states[:, 0:3], states[:, 4:7]
    sat = params.K * np.tanh(z / params.K)
    gap = params.kV0 * np.sum((sat - b) * dz, axis=1) + np.sum((b1 - b) * db1, axis=1) / params.kb1
    assert np.all(gap <= 0)
    np.testing.assert_allclose(vdot - rhs, gap, rtol=0, atol=TOL * scale.max())
    # the sample exercises the projection: many rows drop a term, some a large one
    assert np.mean(gap < -1e-6) > 0.3 and np.any(dz != 0) and np.any(db1 != 0)


def test_projection_off_inside_and_with_box_zero(rng: np.random.Generator, params: Params) -> None:
    """Strictly inside the box, and everywhere with z_max = b1_max = 0, the law is the paper's:
    the projected outputs equal the unprojected ones bit for bit."""
    refs, meas, states, _ = _flow_states(rng, params, 500)
    law = build_controller().law
    on = evaluate_mapped(law, refs, meas, states, params.to_vector())
    off = evaluate_mapped(law, refs, meas, states, params.replace(z_max=0, b1_max=0).to_vector())
    for key in ("T", "omega", "zdot", "b1dot", "eta1"):
        np.testing.assert_array_equal(on[key], off[key])

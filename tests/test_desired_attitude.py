"""The desired attitude q0 of eq. (8) (issue 2, test 2)."""

from __future__ import annotations

import numpy as np
import pytest

from hqsym import so3
from hqsym.params import Params
from tests.conftest import edge_law_inputs, random_law_inputs
from tests.helpers import law_one


def _cost(R: np.ndarray, Rd: np.ndarray) -> float:
    return 0.5 * float(np.trace(np.eye(3) - R @ Rd.T))


def _cost_phi(phi, t0: float, t1: float, t2: float):
    """(3 - tr(Rot(b, phi) M)) / 2 by Rodrigues, with t0 = tr M, t1 = tr S(b)M, t2 = tr S(b)^2 M."""
    return 0.5 * (3 - (t0 + np.sin(phi) * t1 + (1 - np.cos(phi)) * t2))


def test_q0_satisfies_thrust_constraint(rng: np.random.Generator, params: Params) -> None:
    refs, meas, states = random_law_inputs(rng, 300)
    for r, m, s in zip(refs, meas, states, strict=True):
        out = law_one(r, m, s, params)
        R0 = so3.quat_rot(out["q0"])
        mu = out["mu"]
        np.testing.assert_allclose(R0 @ np.array([0, 0, 1.0]), -mu / np.linalg.norm(mu), atol=2e-15)
        assert abs(np.linalg.norm(out["q0"]) - 1) < 1e-15
        # T = m |mu| (11a); numpy's norm and CasADi's norm_2 may round one ulp apart
        assert out["T"][0] == pytest.approx(np.linalg.norm(mu) * params.m, rel=4e-16)


def test_q0_is_the_brute_force_optimum(rng: np.random.Generator, params: Params) -> None:
    """Every attitude with R e3 = b is Rot(b, phi) R_base; search phi on a grid, then refine."""
    refs, meas, states = random_law_inputs(rng, 300)
    phis = np.linspace(-np.pi, np.pi, 36001)
    for r, m, s in zip(refs, meas, states, strict=True):
        out = law_one(r, m, s, params)
        Rd = so3.quat_rot(r[12:16])
        b = -out["mu"] / np.linalg.norm(out["mu"])
        # a base attitude meeting the constraint, built independently of q0 (Shepperd of a frame)
        x = np.cross([0.3, 0.5, 0.7], b)
        x /= np.linalg.norm(x)
        R_base = np.column_stack([x, np.cross(b, x), b])
        # cost(phi) = (3 - tr(Rot(b, phi) M)) / 2 with M = R_base Rd^T, Rodrigues in closed form
        M = R_base @ Rd.T
        Sb = so3.S(b)
        t0, t1, t2 = np.trace(M), np.trace(Sb @ M), np.trace(Sb @ Sb @ M)
        costs = _cost_phi(phis, t0, t1, t2)
        k = int(np.argmin(costs))
        # golden-section refinement around the best grid point
        lo, hi = phis[max(k - 1, 0)], phis[min(k + 1, len(phis) - 1)]
        for _ in range(80):
            a1, a2 = hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo)
            if _cost_phi(a1, t0, t1, t2) < _cost_phi(a2, t0, t1, t2):
                hi = a2
            else:
                lo = a1
        best = float(_cost_phi(0.5 * (lo + hi), t0, t1, t2))
        R0 = so3.quat_rot(out["q0"])
        assert _cost(R0, Rd) <= best + 1e-12
        assert _cost(R0, Rd) <= min(costs) + 1e-12
        # and it is the same attitude as the brute-force one
        Rbest = so3.quat_rot(so3.quat_from_axis_angle(b, 0.5 * (lo + hi))) @ R_base
        assert np.max(np.abs(Rbest - R0)) < 1e-6


def test_paper_printed_form_agrees_away_from_alignment(
    rng: np.random.Generator, params: Params
) -> None:
    """The printed R(q0) (0/0 at alignment) equals the smooth form wherever it is defined."""
    refs, meas, states = random_law_inputs(rng, 100)
    for r, m, s in zip(refs, meas, states, strict=True):
        out = law_one(r, m, s, params)
        Rd = so3.quat_rot(r[12:16])
        mu_hat = out["mu"] / np.linalg.norm(out["mu"])
        gamma = -so3.S(Rd @ np.array([0, 0, 1.0])) @ mu_hat
        ghat = gamma / np.linalg.norm(gamma)
        c_term = 1 + np.array([0, 0, 1.0]) @ Rd.T @ mu_hat
        printed = (np.eye(3) + so3.S(gamma) + c_term * so3.S(ghat) @ so3.S(ghat)) @ Rd
        np.testing.assert_allclose(printed, so3.quat_rot(out["q0"]), atol=1e-12)


def test_values_and_derivatives_finite_at_alignment_and_huge_s(params: Params) -> None:
    refs, meas, states = edge_law_inputs()
    for r, m, s in zip(refs, meas, states, strict=True):
        out = law_one(r, m, s, params)
        for name, val in out.items():
            assert np.all(np.isfinite(val)), name
    # exact hover alignment: q0 = qd = identity, no feed-forward, thrust m g
    out = law_one(refs[0], meas[0], states[0], params)
    np.testing.assert_allclose(out["q0"], [1, 0, 0, 0], atol=0)
    assert out["T"][0] == params.m * params.g
    np.testing.assert_allclose(out["omega01"], 0, atol=1e-300)
    np.testing.assert_allclose(out["omega"], 0, atol=1e-300)
    # the v0-Jacobian at alignment: tilting by dv0 rotates about e3 x (-kv dv0) ...
    assert np.linalg.norm(out["DvR"]) > 0.1
    # |s| = 1e4: the law is saturated, thrust stays bounded by m (sqrt3 L + g)
    out = law_one(refs[2], meas[2], states[2], params)
    assert out["T"][0] < params.m * (np.sqrt(3) * params.L + params.g)

"""SO(3) identities (issue 2, test 1), on numpy and on CasADi SX."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from hqsym import so3
from tests.conftest import random_unit_quaternions


def test_vec_R_S_equals_minus_Gamma_R_w(rng: np.random.Generator) -> None:
    for q, w in zip(random_unit_quaternions(rng, 200), rng.normal(size=(200, 3)), strict=True):
        R = so3.quat_rot(q)
        lhs = so3.vec(R @ so3.S(w))
        rhs = -so3.Gamma(R) @ R @ w
        assert np.max(np.abs(lhs - rhs)) <= 1e-14 * (1 + np.linalg.norm(w))


def test_Gamma_T_Gamma_is_2I_and_rotation_is_orthonormal(rng: np.random.Generator) -> None:
    for q in random_unit_quaternions(rng, 200):
        R = so3.quat_rot(q)
        G = so3.Gamma(R)
        assert G.shape == (9, 3)
        np.testing.assert_allclose(G.T @ G, 2 * np.eye(3), atol=1e-14)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


def test_R_of_minus_q_equals_R_of_q_and_product_rule(rng: np.random.Generator) -> None:
    qs = random_unit_quaternions(rng, 200)
    for q1, q2 in zip(qs[:100], qs[100:], strict=True):
        np.testing.assert_array_equal(so3.quat_rot(q1), so3.quat_rot(-q1))
        # R(q1 q2) = R(q1) R(q2) and nu(R v) = q nu(v) q^-1
        np.testing.assert_allclose(
            so3.quat_rot(so3.quat_mul(q1, q2)), so3.quat_rot(q1) @ so3.quat_rot(q2), atol=1e-14
        )
        v = q2[1:]
        rotated = so3.quat_mul(so3.quat_mul(q1, so3.nu(v)), so3.quat_inv(q1))
        np.testing.assert_allclose(rotated, so3.nu(so3.quat_rot(q1) @ v), atol=1e-15)
        np.testing.assert_allclose(so3.quat_mul(q1, so3.quat_inv(q1)), [1, 0, 0, 0], atol=1e-15)


def test_S_vee_vec_conventions() -> None:
    x = np.array([1.0, 2.0, 3.0])
    y = np.array([-0.5, 0.25, 4.0])
    np.testing.assert_allclose(so3.S(x) @ y, np.cross(x, y))
    np.testing.assert_allclose(so3.vee(so3.S(x)), x)
    M = np.arange(9.0).reshape(3, 3)
    np.testing.assert_array_equal(so3.vec(M), [0, 3, 6, 1, 4, 7, 2, 5, 8])  # column-major


def test_shepperd_round_trip_including_near_180_degrees(rng: np.random.Generator) -> None:
    cases = list(random_unit_quaternions(rng, 500))
    for _ in range(200):  # rotations within 1e-6 rad of 180 deg about random axes
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.pi - rng.uniform(0, 1e-6) * rng.choice([0.0, 1.0])
        cases.append(so3.quat_from_axis_angle(axis, angle))
    for a in np.eye(3):  # exactly 180 deg about the axes
        cases.append(np.r_[0.0, a])
    for q in cases:
        q_back = so3.rotmat_to_quat(so3.quat_rot(q))
        q_back = so3.lift(q_back, q)
        assert np.max(np.abs(q_back - q)) <= 4e-16 * 8
        assert abs(np.linalg.norm(q_back) - 1) <= 1e-15


def test_shepperd_symbolic_matches_numpy(rng: np.random.Generator) -> None:
    R = ca.SX.sym("R", 3, 3)
    f = ca.Function("shepperd", [R], [so3.rotmat_to_quat(R)])
    for q in list(random_unit_quaternions(rng, 100)) + [np.r_[0.0, 0, 0, 1], np.r_[0, 1.0, 0, 0]]:
        M = so3.quat_rot(q)
        np.testing.assert_allclose(np.array(f(M)).ravel(), so3.rotmat_to_quat(M), atol=1e-15)


def test_lifting_keeps_sign_flipped_sequence_continuous(rng: np.random.Generator) -> None:
    # a smooth rotation through 3 full turns about a tilted axis, sampled with sign noise
    axis = np.array([0.3, -0.4, 0.866])
    axis /= np.linalg.norm(axis)
    angles = np.linspace(0, 6 * np.pi, 2000)
    truth = np.array([so3.quat_from_axis_angle(axis, a) for a in angles])
    raw = truth * rng.choice([-1.0, 1.0], size=(len(truth), 1))
    # a motion-capture-like source: the quaternion recovered from R, eta >= 0 style
    lifted = [raw[0]]
    for qr in raw[1:]:
        lifted.append(so3.lift(qr, lifted[-1]))
    lifted_arr = np.array(lifted)
    jumps = np.linalg.norm(np.diff(lifted_arr, axis=0), axis=1)
    assert jumps.max() < 0.01  # no sign jump (a flip would be a step of about 2)
    sign = np.sign(lifted_arr[0] @ truth[0])
    np.testing.assert_allclose(lifted_arr, sign * truth, atol=1e-15)
    # the same from rotation matrices through Shepperd
    lifted = [so3.rotmat_to_quat(so3.quat_rot(truth[0]))]
    for q in truth[1:]:
        lifted.append(so3.lift(so3.rotmat_to_quat(so3.quat_rot(q)), lifted[-1]))
    assert np.linalg.norm(np.diff(np.array(lifted), axis=0), axis=1).max() < 0.01


def test_lift_tie_keeps_raw_sign_and_symbolic_lift() -> None:
    q = np.array([0.0, 1.0, 0.0, 0.0])
    prev = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(so3.lift(q, prev), q)  # dot = 0: never a zero sign
    a, b = ca.SX.sym("a", 4), ca.SX.sym("b", 4)
    f = ca.Function("lift", [a, b], [so3.lift(a, b)])
    np.testing.assert_array_equal(np.array(f(-prev, prev)).ravel(), prev)
    np.testing.assert_array_equal(np.array(f(q, prev)).ravel(), q)


def test_symbolic_and_numeric_agree(rng: np.random.Generator) -> None:
    q_s, w_s = ca.SX.sym("q", 4), ca.SX.sym("w", 3)
    R = so3.quat_rot(q_s)
    f = ca.Function("f", [q_s, w_s], [so3.vec(R @ so3.S(w_s)), so3.Gamma(R), so3.vee(R)])
    for q, w in zip(random_unit_quaternions(rng, 20), rng.normal(size=(20, 3)), strict=True):
        out = [np.array(o) for o in f(q, w)]
        Rn = so3.quat_rot(q)
        np.testing.assert_allclose(out[0].ravel(), so3.vec(Rn @ so3.S(w)), atol=1e-15)
        np.testing.assert_allclose(out[1], so3.Gamma(Rn), atol=1e-15)
        np.testing.assert_allclose(out[2].ravel(), so3.vee(Rn), atol=1e-15)

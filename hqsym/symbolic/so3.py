"""Rotation algebra of the paper's Section II, usable on numpy arrays and CasADi SX.

Conventions (docs/equations.md):

* quaternions are scalar first, ``q = [eta, eps]``, and ``R(q)`` maps body to world;
* ``R(q) = I + 2 eta S(eps) + 2 S(eps)^2`` (Rodrigues formula);
* ``vec`` stacks columns (column-major, like CasADi's ``vec``);
* ``Gamma(R) = [S(R e1); S(R e2); S(R e3)]`` (9x3), so ``vec(R S(w)) = -Gamma(R) R w`` (eq. 1).

Every function accepts either numpy arrays (vectors of shape ``(n,)``, matrices ``(n, m)``; real or
complex, so complex-step differentiation works) or CasADi ``SX``/``MX``/``DM`` column vectors and
matrices, and returns the same kind it was given.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "Gamma",
    "S",
    "is_symbolic",
    "lift",
    "nu",
    "quat_from_axis_angle",
    "quat_from_yaw",
    "quat_inv",
    "quat_mul",
    "quat_normalize",
    "quat_rot",
    "quat_to_euler_zyx",
    "rotmat_to_quat",
    "vec",
    "vee",
]

Array = Any
"""A numpy array or a CasADi SX/MX/DM expression."""

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*xs: Array) -> bool:
    """True when any argument is a CasADi matrix (SX, MX or DM)."""
    return any(isinstance(x, _CASADI_TYPES) for x in xs)


def _col(items: list[Any], sym: bool) -> Array:
    return ca.vertcat(*items) if sym else np.array(items)


def _mat(rows: list[list[Any]], sym: bool) -> Array:
    if sym:
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows)


def _sqrt(x: Any) -> Any:
    return ca.sqrt(x) if isinstance(x, _CASADI_TYPES) else np.sqrt(x)


def _dot(a: Array, b: Array) -> Any:
    if is_symbolic(a, b):
        return ca.dot(a, b)
    return np.dot(a, b)


def S(x: Array) -> Array:
    """Skew-symmetric matrix with ``S(x) y = x cross y`` (Section II)."""
    sym = is_symbolic(x)
    return _mat(
        [[0 * x[0], -x[2], x[1]], [x[2], 0 * x[0], -x[0]], [-x[1], x[0], 0 * x[0]]],
        sym,
    )


def vee(M: Array) -> Array:
    """Inverse of :func:`S` on the skew-symmetric part: ``vee(S(x)) = x``.

    For a general matrix it returns the vector of its skew part ``(M - M^T)/2``.
    """
    sym = is_symbolic(M)
    return _col(
        [
            (M[2, 1] - M[1, 2]) / 2,
            (M[0, 2] - M[2, 0]) / 2,
            (M[1, 0] - M[0, 1]) / 2,
        ],
        sym,
    )


def vec(M: Array) -> Array:
    """Column-major vectorisation (stack the columns), as the paper's ``vec`` and CasADi's."""
    if is_symbolic(M):
        return ca.vec(M)
    return np.asarray(M).reshape(-1, order="F")


def nu(v: Array) -> Array:
    """Pure quaternion ``nu(v) = [0, v]``."""
    sym = is_symbolic(v)
    return _col([0 * v[0], v[0], v[1], v[2]], sym)


def quat_mul(q1: Array, q2: Array) -> Array:
    """Quaternion product ``q1 q2`` (Section II)."""
    sym = is_symbolic(q1, q2)
    w1, x1, y1, z1 = q1[0], q1[1], q1[2], q1[3]
    w2, x2, y2, z2 = q2[0], q2[1], q2[2], q2[3]
    return _col(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + w2 * x1 + y1 * z2 - z1 * y2,
            w1 * y2 + w2 * y1 + z1 * x2 - x1 * z2,
            w1 * z2 + w2 * z1 + x1 * y2 - y1 * x2,
        ],
        sym,
    )


def quat_inv(q: Array) -> Array:
    """Inverse of a unit quaternion, ``q^-1 = [eta, -eps]``."""
    sym = is_symbolic(q)
    return _col([q[0], -q[1], -q[2], -q[3]], sym)


def quat_rot(q: Array) -> Array:
    """Rotation matrix ``R(q) = I + 2 eta S(eps) + 2 S(eps)^2`` of a unit quaternion."""
    sym = is_symbolic(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return _mat(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        sym,
    )


def Gamma(R: Array) -> Array:
    """``Gamma(R) = [S(R e1); S(R e2); S(R e3)]`` (9x3); ``Gamma^T Gamma = 2 I``."""
    if is_symbolic(R):
        return ca.vertcat(S(R[:, 0]), S(R[:, 1]), S(R[:, 2]))
    R = np.asarray(R)
    return np.vstack([S(R[:, 0]), S(R[:, 1]), S(R[:, 2])])


def quat_normalize(q: Array) -> Array:
    """``q / |q|``. The caller guarantees ``q != 0`` (the runtimes validate that first)."""
    return q / _sqrt(_dot(q, q))


def lift(q_raw: Array, q_prev: Array) -> Array:
    """Lifting (docs/equations.md): ``q_raw`` if ``q_prev . q_raw >= 0``, else ``-q_raw``.

    A tie (``q_prev . q_raw == 0``) keeps ``q_raw``; the sign is never zero.
    """
    d = _dot(q_prev, q_raw)
    if is_symbolic(q_raw, q_prev):
        return ca.if_else(d >= 0, q_raw, -q_raw)
    return q_raw if d >= 0 else -q_raw


def _shepperd_branch(R: Array, k: int) -> list[Any]:
    """Shepperd's candidate ``k`` (pivot: 0 trace, 1..3 the diagonal entry ``R[k-1, k-1]``)."""
    r00, r11, r22 = R[0, 0], R[1, 1], R[2, 2]
    if k == 0:
        s = 2 * _sqrt(1 + r00 + r11 + r22)
        return [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    if k == 1:
        s = 2 * _sqrt(1 + r00 - r11 - r22)
        return [(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    if k == 2:
        s = 2 * _sqrt(1 - r00 + r11 - r22)
        return [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s]
    s = 2 * _sqrt(1 - r00 - r11 + r22)
    return [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4]


def rotmat_to_quat(R: Array) -> Array:
    """Unit quaternion of a rotation matrix by Shepperd's method (largest-pivot branch).

    Accurate to rounding everywhere, including rotations by (almost) 180 degrees. The sign of the
    result is the branch's natural one; lift it with :func:`lift` to make a sequence continuous.
    The numpy result is renormalised; the symbolic one selects the branch with ``if_else``.
    """
    pivots = [R[0, 0] + R[1, 1] + R[2, 2], R[0, 0], R[1, 1], R[2, 2]]
    if is_symbolic(R):
        out = ca.vertcat(*_shepperd_branch(R, 3))
        for k in (2, 1, 0):
            best = ca.logic_and(pivots[k] >= pivots[k + 1], pivots[k] >= pivots[3])
            if k == 0:
                best = ca.logic_and(best, pivots[0] >= pivots[2])
            elif k == 1:
                best = ca.logic_and(best, pivots[1] >= pivots[2])
            out = ca.if_else(best, ca.vertcat(*_shepperd_branch(R, k)), out)
        return out
    R = np.asarray(R, dtype=float)
    # only the chosen branch is evaluated (the others may take the sqrt of a negative number)
    q = np.array(_shepperd_branch(R, int(np.argmax(pivots))))
    return np.asarray(q / np.linalg.norm(q))


def quat_from_axis_angle(axis: Array, angle: Any) -> Array:
    """Unit quaternion of a rotation by ``angle`` [rad] about the unit vector ``axis``."""
    sym = is_symbolic(axis, angle)
    c = ca.cos(angle / 2) if sym else np.cos(angle / 2)
    s = ca.sin(angle / 2) if sym else np.sin(angle / 2)
    return _col([c, s * axis[0], s * axis[1], s * axis[2]], sym)


def quat_from_yaw(psi: Any) -> Array:
    """Yaw-only attitude ``[cos(psi/2), 0, 0, sin(psi/2)]`` (rotation about ``e3``)."""
    sym = is_symbolic(psi)
    if sym:
        return ca.vertcat(ca.cos(psi / 2), 0, 0, ca.sin(psi / 2))
    return np.array([np.cos(psi / 2), 0.0, 0.0, np.sin(psi / 2)])


def quat_to_euler_zyx(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw [rad] (intrinsic z-y-x) of a unit quaternion, or of each row of an
    ``(N, 4)`` array (vectorised); numpy only, for plots."""
    a = np.asarray(q, dtype=float)
    w, x, y, z = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    out: np.ndarray = np.stack([roll, pitch, yaw], axis=-1)
    return out

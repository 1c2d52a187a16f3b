"""An independent numpy implementation of the default control law (no CasADi, no hqsym.so3).

Written from the notes (sections 3-5), not from hqsym.controller: the gradient of Vbar0 is the
hand-derived ``kv Sat_L(s) + kp v0``, ``omega01 = vee(R0^T dR0/dt)`` and ``D_v0 R(q0)`` are taken
by complex-step differentiation of ``vec R(q0)`` (exact to rounding, no subtractive cancellation),
and ``b1'`` uses the paper's literal ``D_v0 R^T Gamma(R0) eps1``. Every function accepts complex
arrays, which is what the complex step needs.
"""

from __future__ import annotations

import numpy as np

CS_STEP = 1e-30
E3 = np.array([0.0, 0.0, 1.0])


def skew(x: np.ndarray) -> np.ndarray:
    return np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]], dtype=x.dtype)


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product, scalar first (paper Section II)."""
    eta = a[0] * b[0] - a[1:] @ b[1:]
    eps = a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])
    return np.concatenate([[eta], eps])


def qconj(q: np.ndarray) -> np.ndarray:
    return np.concatenate([[q[0]], -q[1:]])


def rot(q: np.ndarray) -> np.ndarray:
    """Rodrigues: R = I + 2 eta S(eps) + 2 S(eps)^2."""
    S = skew(q[1:])
    return np.eye(3) + 2 * q[0] * S + 2 * S @ S


def gamma(R: np.ndarray) -> np.ndarray:
    return np.vstack([skew(R[:, 0]), skew(R[:, 1]), skew(R[:, 2])])


def vecF(M: np.ndarray) -> np.ndarray:
    return M.reshape(-1, order="F")


def sat(x: np.ndarray, K: float) -> np.ndarray:
    return K * np.tanh(x / K)


def q0_of(
    qd: np.ndarray, p0: np.ndarray, v0: np.ndarray, z: np.ndarray, ad: np.ndarray, P: dict
) -> tuple[np.ndarray, np.ndarray]:
    """Desired attitude q0 (eq. 8, smooth form of notes section 4) and mu (eq. 7)."""
    s = P["kp"] * p0 + P["kv"] * v0
    u0 = -sat(s, P["L"]) - sat(z, P["K"])
    mu = u0 - P["g"] * E3 + ad
    nmu = np.sqrt(mu @ mu)  # no conj: analytic for the complex step
    a = rot(qd)[:, 2]
    b = -mu / nmu
    c = a @ b
    qt = np.concatenate([[np.sqrt((1 + c) / 2)], np.cross(a, b) / np.sqrt(2 * (1 + c))])
    return qmul(qt, qd), mu


def project(x: np.ndarray, xdot: np.ndarray, box: float) -> np.ndarray:
    """Drop the components of ``xdot`` that leave ``|x_i| <= box`` (``box = 0``: off)."""
    out = xdot.copy()
    if box > 0:
        out[(np.abs(x) >= box) & (x * xdot > 0)] = 0.0
    return out


def law(ref: np.ndarray, meas: np.ndarray, state: np.ndarray, P: dict) -> dict[str, np.ndarray]:
    """The control law of notes section 5 on real inputs; derivatives by complex step."""
    pd, vd, ad, jd, qd, wd = ref[0:3], ref[3:6], ref[6:9], ref[9:12], ref[12:16], ref[16:19]
    p, v, q = meas[0:3], meas[3:6], meas[6:10]
    z, h, b1 = state[0:3], float(state[3]), state[4:7]
    p0, v0 = p - pd, v - vd
    q0, mu = q0_of(qd, p0, v0, z, ad, P)
    T = P["m"] * np.linalg.norm(mu)
    s = P["kp"] * p0 + P["kv"] * v0
    grad_v0 = P["kv"] * sat(s, P["L"]) + P["kp"] * v0  # hand-derived gradient of Vbar0
    zdot = project(z, P["kz"] * grad_v0, P["z_max"])  # the projected flow
    # vector field of notes section 5 (measured q, estimate b1)
    v0dot = -rot(q)[:, 2] * T / P["m"] + P["g"] * E3 + b1 - ad
    qd_dot = 0.5 * qmul(qd, np.concatenate([[0.0], wd]))
    tangent = (qd_dot, v0, v0dot, zdot, jd)
    base = (qd, p0, v0, z, ad)

    def vecR0(args: tuple[np.ndarray, ...]) -> np.ndarray:
        return vecF(rot(q0_of(*args, P)[0]))

    step = tuple(x + 1j * CS_STEP * dx for x, dx in zip(base, tangent, strict=True))
    dR = np.imag(vecR0(step)) / CS_STEP
    R0 = rot(q0)
    dRm = dR.reshape(3, 3, order="F")
    A = R0.T @ dRm
    omega01 = 0.5 * np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])
    DvR = np.zeros((9, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        args = (qd, p0, v0 + 1j * CS_STEP * e, z, ad)
        DvR[:, j] = np.imag(vecR0(args)) / CS_STEP
    q1 = qmul(q, qconj(q0))
    eta1, eps1 = q1[0], q1[1:]
    Smu = skew(mu)
    omega1s = (2 * P["kz"] * P["kV0"] / (P["k"] * h)) * (eta1 * Smu - Smu @ skew(eps1)) @ grad_v0
    omega = omega01 + R0.T @ (-omega1s - P["kq"] * h * eps1)
    b1dot = project(b1, 0.5 * P["kb1"] * P["k"] * h * DvR.T @ gamma(R0) @ eps1, P["b1_max"])
    return {
        "T": np.array([T]),
        "omega": omega,
        "zdot": zdot,
        "b1dot": b1dot,
        "eta1": np.array([eta1]),
        "q0": q0,
        "mu": mu,
        "omega01": omega01,
        "DvR": vecF(DvR),
    }

"""The vehicle model (2) with body rates as input, and its RK4 step (used by the simulators and
code-generated for software-in-the-loop C builds).

State ``x[10] = [p, v, q]`` (m, m/s, unit quaternion), input ``u[4] = [T, omega]`` (N, rad/s),
constant disturbance ``b[3]`` [m/s^2]; the model reads ``m`` and ``g`` from the parameter vector.
"""

from __future__ import annotations

import casadi as ca

from hqsym.symbolic import so3
from hqsym.symbolic.params import PARAM_NAMES, SymbolicParams

__all__ = [
    "PLANT_LAYOUT",
    "RIGID_LAYOUT",
    "plant_rhs",
    "plant_step_function",
    "rigid_step_function",
]

PLANT_LAYOUT: tuple[tuple[str, int, str], ...] = (("p", 3, "m"), ("v", 3, "m/s"), ("q", 4, "-"))
"""Layout of the plant state (identical to the controller's measurement vector)."""


def plant_rhs(x: ca.SX, u: ca.SX, b: ca.SX, P: SymbolicParams) -> ca.SX:
    """Right-hand side of (2): ``p' = v``, ``v' = -R(q) e3 T/m + g e3 + b``, ``q' = q nu(w)/2``."""
    v, q = x[3:6], x[6:10]
    T, omega = u[0], u[1:4]
    e3 = ca.DM([0, 0, 1])
    vdot = -so3.quat_rot(q)[:, 2] * T / P.m + P.g * e3 + b
    qdot = so3.quat_mul(q, so3.nu(omega)) / 2
    return ca.vertcat(v, vdot, qdot)


def plant_step_function(names: tuple[str, ...] = PARAM_NAMES) -> ca.Function:
    """``hqsym_plant_step(x, u, b, params, dt) -> x_next``: one classical RK4 step of (2) with
    ``u`` and ``b`` held constant over ``dt`` [s], then the quaternion renormalised. ``params``
    is a design's whole runtime vector (``names``); the plant reads ``m`` only."""
    x = ca.SX.sym("x", 10)
    u = ca.SX.sym("u", 4)
    b = ca.SX.sym("b", 3)
    p = ca.SX.sym("params", len(names))
    dt = ca.SX.sym("dt")
    P = SymbolicParams(p, names)
    k1 = plant_rhs(x, u, b, P)
    k2 = plant_rhs(x + dt / 2 * k1, u, b, P)
    k3 = plant_rhs(x + dt / 2 * k2, u, b, P)
    k4 = plant_rhs(x + dt * k3, u, b, P)
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    q = xn[6:10]
    xn = ca.vertcat(xn[0:6], q / ca.norm_2(q))
    return ca.Function(
        "hqsym_plant_step", [x, u, b, p, dt], [xn], ["x", "u", "b", "params", "dt"], ["x_next"]
    )


RIGID_LAYOUT: tuple[tuple[str, int, str], ...] = (*PLANT_LAYOUT, ("w", 3, "rad/s"))
"""State of the rigid-body model: ``[p, v, q, w]`` (13), ``w`` the body rate."""


def rigid_step_function(mode: str = "rate", names: tuple[str, ...] = PARAM_NAMES) -> ca.Function:
    """One RK4 step of the rigid-body model: (2) for ``p, v, q`` with ``q' = q nu(w)/2`` and
    ``J w' = tau - w x J w`` for the body rate.

    ``mode = "rate"``: ``u = [T, omega_cmd]`` and a body-rate loop inside the step,
    ``tau = J k_w (omega_cmd - w) + w x J w`` (rotorpy's ``cmd_ctbr`` loop), so the rate-command
    assumption holds only up to the loop's bandwidth ``k_w`` [1/s]; ``mode = "torque"``:
    ``u = [T, tau]`` [N, N m]. ``hqsym_rigid_step(x, u, b, params, J, k_w, dt) -> x_next``.
    """
    if mode not in ("rate", "torque"):
        raise ValueError(f"mode = {mode!r}: 'rate' or 'torque'")
    x = ca.SX.sym("x", 13)
    u = ca.SX.sym("u", 4)
    b = ca.SX.sym("b", 3)
    p = ca.SX.sym("params", len(names))
    J = ca.SX.sym("J", 3)
    kw = ca.SX.sym("k_w")
    dt = ca.SX.sym("dt")
    P = SymbolicParams(p, names)

    def rhs(s: ca.SX) -> ca.SX:
        w = s[10:13]
        Jw = J * w
        tau = J * kw * (u[1:4] - w) + ca.cross(w, Jw) if mode == "rate" else u[1:4]
        wdot = (tau - ca.cross(w, Jw)) / J
        kin = plant_rhs(s[0:10], ca.vertcat(u[0], w), b, P)
        return ca.vertcat(kin, wdot)

    k1 = rhs(x)
    k2 = rhs(x + dt / 2 * k1)
    k3 = rhs(x + dt / 2 * k2)
    k4 = rhs(x + dt * k3)
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    q = xn[6:10]
    xn = ca.vertcat(xn[0:6], q / ca.norm_2(q), xn[10:13])
    return ca.Function(
        f"hqsym_rigid_step_{mode}", [x, u, b, p, J, kw, dt], [xn],
        ["x", "u", "b", "params", "J", "k_w", "dt"], ["x_next"],
    )  # fmt: skip

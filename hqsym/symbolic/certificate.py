"""The checkable certificate of docs/equations.md: the flow identity of the Lyapunov function.

Along the true closed loop (plant (2) with the true constant disturbance ``b``, the reference moving
as Assumption 1 says, ``h`` constant), at every flow point

    dV/dt = -kV0 kz W0(p0, v0) - k kq |eps1|^2        (exactly),

and every jump lowers ``V`` by ``4 k |eta1|``. A sign or factor error anywhere in ``omega01``,
``omega1*``, ``b1'`` or ``D_v0 R(q0)`` breaks the identity, so checking it on random states is the
strongest single test of the derivation, and a user who plugs in a new position law runs it before
flying (``certificate_function(spec)``).
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca

from hqsym.symbolic import so3
from hqsym.symbolic.controller import (
    IN_NAMES,
    ControllerSpec,
    _inputs,
    build_controller,
    law_expressions,
)
from hqsym.symbolic.params import SymbolicParams

__all__ = ["LawOverride", "certificate_function", "closed_loop_field"]

LawOverride = Callable[[dict[str, ca.SX]], tuple[ca.SX, ca.SX]]
"""Maps the law's expressions to the ``(omega, b1dot)`` actually applied (for negative tests)."""


def _field(
    spec: ControllerSpec,
    e: dict[str, ca.SX],
    omega: ca.SX,
    b1dot: ca.SX,
    ref: ca.SX,
    meas: ca.SX,
    params: ca.SX,
    b: ca.SX,
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``(ref', meas', state')`` along the true closed loop: the plant (2) with bias ``b``, the
    reference as Assumption 1 says (``jd'``, ``wd'`` do not enter ``V``: zero), ``h`` constant."""
    P = SymbolicParams(params, spec.param_names)
    vd, ad, jd, qd, wd = ref[3:6], ref[6:9], ref[9:12], ref[12:16], ref[16:19]
    v, q = meas[3:6], meas[6:10]
    e3 = ca.DM([0, 0, 1])
    ref_dot = ca.vertcat(
        vd, ad, jd, ca.DM.zeros(3), so3.quat_mul(qd, so3.nu(wd)) / 2, ca.DM.zeros(3)
    )
    vdot = -so3.quat_rot(q)[:, 2] * e["T"] / P.m + P.g * e3 + b
    meas_dot = ca.vertcat(v, vdot, so3.quat_mul(q, so3.nu(omega)) / 2)
    state_dot = ca.vertcat(e["zdot"], 0, b1dot)
    return ref_dot, meas_dot, state_dot


def closed_loop_field(spec: ControllerSpec | None = None) -> ca.Function:
    """``(ref, meas, state, params, b) -> (ref_dot, meas_dot, state_dot)``: the closed-loop vector
    field (no derivative of ``V`` in it), for finite-difference checks along the flow."""
    spec = spec if spec is not None else ControllerSpec()
    ref, meas, state, params = _inputs(len(spec.param_names))
    b = ca.SX.sym("b", 3)
    e = law_expressions(spec, ref, meas, state, params)
    outs = _field(spec, e, e["omega"], e["b1dot"], ref, meas, params, b)
    return ca.Function(
        "hqsym_closed_loop_field",
        [ref, meas, state, params, b],
        list(outs),
        [*IN_NAMES, "b"],
        ["ref_dot", "meas_dot", "state_dot"],
    )


def certificate_function(
    spec: ControllerSpec | None = None, override: LawOverride | None = None
) -> ca.Function:
    """``(ref, meas, state, params, b) -> (Vdot, rhs, V)``.

    ``Vdot`` is the forward-AD time derivative of ``V`` along the closed loop; ``rhs`` is
    ``-kV0 kz W0 - k kq |eps1|^2``. ``override`` replaces the applied ``(omega, b1dot)``, to show
    that a wrong law breaks the identity.
    """
    spec = spec if spec is not None else ControllerSpec()
    F = build_controller(spec)
    ref, meas, state, params = _inputs(len(spec.param_names))
    b = ca.SX.sym("b", 3)
    P = SymbolicParams(params, spec.param_names)
    e = law_expressions(spec, ref, meas, state, params)
    omega, b1dot = (e["omega"], e["b1dot"]) if override is None else override(e)
    V = F.lyapunov(ref, meas, state, params, b)

    ref_dot, meas_dot, state_dot = _field(spec, e, omega, b1dot, ref, meas, params, b)
    X = ca.vertcat(ref, meas, state)
    Xdot = ca.vertcat(ref_dot, meas_dot, state_dot)
    Vdot = ca.jtimes(V, X, Xdot)
    rhs = -P.kV0 * P.kz * e["W0"] - P.k * P.kq * ca.dot(e["eps1"], e["eps1"])
    return ca.Function(
        "hqsym_certificate",
        [ref, meas, state, params, b],
        [Vdot, rhs, V],
        [*IN_NAMES, "b"],
        ["Vdot", "rhs", "V"],
    )

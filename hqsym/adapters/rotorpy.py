"""rotorpy adapter: the hybrid controller behind rotorpy's ``update(t, state, flat_output)``
contract, for its ``cmd_ctbr`` abstraction (collective thrust and body rates).

rotorpy is z-up (ENU), thrust along +body z, quaternions ``[x, y, z, w]``; the paper is ``e3``
down. With ``F = diag(1, -1, -1)`` (docs/equations.md): ``p_paper = F p`` (and ``v``, ``a``, jerk),
``R_paper = F R F``, ``q_paper = [w, x, -y, -z]``, ``omega_paper = F omega``, and the yaw changes
sign: ``psi_paper = -psi``, ``wd = [0, 0, -psi']``. The adapter keeps the hybrid state (``z``,
``h``, ``b1``, lifting memory) between calls; the compiled runtime does the work.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hqsym.bindings.runtime import CController, Variant
from hqsym.bindings.step import RuntimeOptions, Status
from hqsym.symbolic.params import Params
from hqsym.symbolic.reference import yaw_attitude

__all__ = ["F", "HybridCTBR", "enu_to_paper_quat", "paper_to_enu_rates"]

F = np.diag([1.0, -1.0, -1.0])
"""The fixed rotation between rotorpy's ENU world (z up) and the paper's (e3 down)."""


def enu_to_paper_quat(q_xyzw: np.ndarray) -> np.ndarray:
    """rotorpy's ``[x, y, z, w]`` attitude as the paper's scalar-first quaternion."""
    x, y, z, w = (float(c) for c in q_xyzw)
    return np.array([w, x, -y, -z])


def paper_to_enu_rates(omega: np.ndarray) -> np.ndarray:
    """Body rates from the paper's body frame to rotorpy's."""
    return np.asarray(F @ omega)


class HybridCTBR:
    """A rotorpy controller (``cmd_ctbr``) running the hybrid tracker.

    ``quad_params``: rotorpy's vehicle dict (the mass is taken from it); ``params``: the other
    gains (paper defaults); ``h0``: initial logic variable; ``dt_default`` [s]: the period assumed
    at the first call (afterwards the time between calls).
    """

    def __init__(
        self,
        quad_params: dict[str, Any],
        params: Params | None = None,
        h0: float = 1.0,
        variant: Variant = "double",
        options: RuntimeOptions | None = None,
        dt_default: float = 0.002,
    ) -> None:
        base = params if params is not None else Params()
        self.params = base.replace(m=float(quad_params["mass"]))
        self.controller = CController(self.params, options, variant)
        if self.controller.set_logic(h0) != Status.OK:
            raise ValueError(f"h0 = {h0!r}: must be +1 or -1")
        self._t_prev: float | None = None
        self._dt_default = dt_default
        self.last: Any = None

    def setpoint(self, flat_output: dict[str, Any]) -> np.ndarray:
        """The paper-frame setpoint ``[pd, vd, ad, jd, qd, wd]`` of a rotorpy flat output."""
        pd = F @ np.asarray(flat_output["x"], dtype=float)
        vd = F @ np.asarray(flat_output.get("x_dot", np.zeros(3)), dtype=float)
        ad = F @ np.asarray(flat_output.get("x_ddot", np.zeros(3)), dtype=float)
        jd = F @ np.asarray(flat_output.get("x_dddot", np.zeros(3)), dtype=float)
        qd, wd = yaw_attitude(-float(flat_output.get("yaw", 0.0)),
                              -float(flat_output.get("yaw_dot", 0.0)))  # fmt: skip
        return np.concatenate([pd, vd, ad, jd, qd, wd])

    def update(
        self, t: float, state: dict[str, Any], flat_output: dict[str, Any]
    ) -> dict[str, Any]:
        """rotorpy's controller contract; returns the full command dict (``cmd_thrust`` [N],
        ``cmd_w`` [rad/s] used by ``cmd_ctbr``)."""
        dt = self._dt_default if self._t_prev is None else float(t) - self._t_prev
        if not (math.isfinite(dt) and dt > 0):
            dt = self._dt_default
        self._t_prev = float(t)
        meas = np.concatenate([F @ np.asarray(state["x"], dtype=float),
                               F @ np.asarray(state["v"], dtype=float),
                               enu_to_paper_quat(state["q"])])  # fmt: skip
        out = self.controller.update(self.setpoint(flat_output), meas, dt)
        self.last = out
        cmd_w = paper_to_enu_rates(out.omega)
        return {
            "cmd_motor_speeds": np.zeros(4),
            "cmd_motor_thrusts": np.zeros(4),
            "cmd_thrust": float(out.T),
            "cmd_moment": np.zeros(3),
            "cmd_q": np.array([0.0, 0.0, 0.0, 1.0]),
            "cmd_w": cmd_w,
            "cmd_v": np.zeros(3),
        }

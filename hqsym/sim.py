"""Closed-loop simulation: the vehicle model (2) at a simulation rate, the controller
sample-and-hold at its own rate (the C example's firmware loop, in Python).

The controller in the loop is chosen by one argument: ``"symbolic"`` (the Python reference step on
the CasADi law), ``"c"`` or ``"c-f32"`` (the compiled runtime). Results are a dict of arrays, one
row per controller tick, logged before the new command is applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hqsym import so3
from hqsym.fastcall import FastFunction
from hqsym.params import Params
from hqsym.plant import plant_step_function
from hqsym.reference import Circle, ReferenceSource
from hqsym.step import ReferenceController, RuntimeOptions

__all__ = [
    "Kick",
    "Scenario",
    "first_time_below",
    "make_controller",
    "paper_scenario",
    "position_error",
    "simulate",
]


@dataclass(frozen=True)
class Kick:
    """A rotation of the vehicle by ``angle`` [rad] about the world-frame ``axis``, spread evenly
    over the simulation ticks in ``[t, t + duration)`` (``duration = 0``: at once). A fast spin of
    more than 240 deg drives ``h eta1`` continuously below ``-delta`` and so forces a jump; a single
    instantaneous kick cannot, because lifting picks the nearer quaternion."""

    t: float
    axis: tuple[float, float, float]
    angle: float
    duration: float = 0.0

    def rotation_at(self, t: float, dt: float) -> np.ndarray | None:
        """The quaternion to apply at the simulation tick starting at ``t`` (None: no rotation)."""
        if self.duration <= 0:
            hit = self.t <= t < self.t + dt - 1e-12
            step = self.angle
        else:
            hit = self.t <= t < self.t + self.duration - 1e-12
            step = self.angle * dt / self.duration
        if not hit:
            return None
        axis = np.asarray(self.axis, dtype=float)
        return np.asarray(so3.quat_from_axis_angle(axis / np.linalg.norm(axis), step))


@dataclass(frozen=True)
class Scenario:
    """Everything a run depends on. ``yaw_offset`` [rad] rotates the initial attitude about e3
    away from ``qd(0)``; the vehicle starts at ``pd(0) + p_offset`` with ``v = vd(0) * 0``."""

    reference: ReferenceSource = field(default_factory=Circle)
    params: Params = field(default_factory=Params)
    options: RuntimeOptions = field(default_factory=RuntimeOptions)
    h0: float = 1.0
    duration: float = 30.0
    sim_rate: int = 1000
    ctrl_rate: int = 500
    b: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_offset: float = math.radians(179.0)
    p_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kicks: tuple[Kick, ...] = ()

    def __post_init__(self) -> None:
        if self.sim_rate <= 0 or self.ctrl_rate <= 0 or self.sim_rate % self.ctrl_rate:
            raise ValueError(
                f"sim_rate = {self.sim_rate}, ctrl_rate = {self.ctrl_rate}: rates must be "
                "positive and the simulation rate a multiple of the controller rate"
            )
        if self.h0 not in (1.0, -1.0):
            raise ValueError(f"h0 = {self.h0!r}: must be +1 or -1")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration = {self.duration!r}: must be finite and > 0")


def paper_scenario(h0: float = 1.0, duration: float = 30.0, **kw: Any) -> Scenario:
    """The pinned experiment of notes section 8 (circle 1 m at 20 deg/s, yaw 179 deg off)."""
    return Scenario(reference=Circle(), h0=h0, duration=duration, **kw)


def make_controller(kind: str, params: Params, options: RuntimeOptions) -> Any:
    """``"symbolic"`` -> :class:`~hqsym.step.ReferenceController`; ``"c"`` / ``"c-f32"`` ->
    :class:`~hqsym.runtime.CController` (double / float32); ``"lee"`` -> the Lee geometric
    baseline (rate variant) with the same position and attitude gains."""
    if kind == "symbolic":
        return ReferenceController(params, options)
    if kind in ("c", "c-f32"):
        from hqsym.runtime import CController

        return CController(params, options, "float32" if kind == "c-f32" else "double")
    if kind == "lee":
        from hqsym.runtime import CLee

        return CLee(m=params.m, g=params.g, kx=params.kp * params.m, kv=params.kv * params.m,
                    kR=params.kq)  # fmt: skip
    raise ValueError(f"unknown controller {kind!r}; expected 'symbolic', 'c', 'c-f32' or 'lee'")


def _initial_state(sc: Scenario) -> np.ndarray:
    r0 = sc.reference.at(0.0)
    q = so3.quat_mul(so3.quat_from_yaw(sc.yaw_offset), r0.qd)
    return np.concatenate([r0.pd + np.asarray(sc.p_offset, dtype=float), np.zeros(3), q])


def simulate(sc: Scenario, controller: str | Any = "symbolic") -> dict[str, np.ndarray]:
    """Run ``sc`` with ``controller`` (a name for :func:`make_controller` or an object with
    ``update(setpoint, measurement, dt)``); returns arrays keyed ``t, p, v, q, pd, vd, qd, T,
    omega, eta1, h, jumps, status, fallback`` (one row per controller tick)."""
    ctl = (
        make_controller(controller, sc.params, sc.options)
        if isinstance(controller, str)
        else (controller)
    )
    if ctl.set_logic(sc.h0) != 0:
        raise ValueError(f"h0 = {sc.h0!r} rejected by the controller")
    plant = FastFunction(plant_step_function())
    pvec = sc.params.to_vector()
    b = np.asarray(sc.b, dtype=float)
    x = _initial_state(sc)
    u = np.zeros(4)
    dt_sim, dt_ctl = 1.0 / sc.sim_rate, 1.0 / sc.ctrl_rate
    every = sc.sim_rate // sc.ctrl_rate
    n = int(round(sc.duration * sc.sim_rate))
    log: dict[str, list[Any]] = {k: [] for k in (
        "t", "p", "v", "q", "pd", "vd", "qd", "T", "omega", "eta1", "h", "jumps", "status",
        "fallback")}  # fmt: skip
    for tick in range(n):
        t = tick / sc.sim_rate
        for kick in sc.kicks:
            rot = kick.rotation_at(t, dt_sim)
            if rot is not None:
                x[6:10] = so3.quat_mul(rot, x[6:10])
        if tick % every == 0:
            r = sc.reference.at(t)
            out = ctl.update(r.vector(), x, dt_ctl)
            u = np.r_[out.T, out.omega]
            for key, val in (("t", t), ("p", x[0:3]), ("v", x[3:6]), ("q", x[6:10]),
                             ("pd", r.pd), ("vd", r.vd), ("qd", r.qd), ("T", out.T),
                             ("omega", out.omega), ("eta1", out.eta1), ("h", out.h),
                             ("jumps", out.jump_count), ("status", int(out.status)),
                             ("fallback", int(out.fallback))):  # fmt: skip
                log[key].append(np.array(val, dtype=float).copy())
        x = plant(x, u, b, pvec, dt_sim)[0].copy()
    return {k: np.asarray(v, dtype=float) for k, v in log.items()}


def position_error(res: dict[str, np.ndarray]) -> np.ndarray:
    """``|p - pd|`` [m] per logged tick."""
    return np.asarray(np.linalg.norm(res["p"] - res["pd"], axis=1))


def first_time_below(res: dict[str, np.ndarray], values: np.ndarray, level: float) -> float:
    """First logged time after which ``values`` stays below ``level`` (``nan`` if never)."""
    above = np.nonzero(values >= level)[0]
    if len(above) == 0:
        return float(res["t"][0])
    if above[-1] + 1 >= len(values):
        return math.nan
    return float(res["t"][above[-1] + 1])

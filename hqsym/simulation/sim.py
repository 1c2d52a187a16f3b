"""Closed-loop simulation: the vehicle model (2) at a simulation rate, the controller
sample-and-hold at its own rate (the C example's firmware loop, in Python).

The controller in the loop is chosen by one argument: ``"symbolic"`` (the Python reference step on
the CasADi law), ``"c"`` or ``"c-f32"`` (the compiled runtime). Results are a dict of arrays, one
row per controller tick, logged before the new command is applied.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from hqsym.bindings import tableio
from hqsym.bindings.step import ReferenceController, RuntimeOptions
from hqsym.bindings.tableio import TableFormat
from hqsym.designs.design import Design, default_design
from hqsym.designs.vehicle import Vehicle
from hqsym.symbolic import so3
from hqsym.symbolic.fastcall import FastFunction
from hqsym.symbolic.params import Params
from hqsym.symbolic.plant import plant_step_function
from hqsym.symbolic.reference import Circle, ReferenceSource

__all__ = [
    "Fault",
    "Gust",
    "MAX_ESTIMATE_DELAY",
    "Kick",
    "Scenario",
    "first_time_below",
    "make_controller",
    "paper_scenario",
    "angle_travelled",
    "position_error",
    "save_results",
    "true_attitude_error",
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


FaultKind = Literal["nan-position", "frozen"]
_FAULT_BITS = {"nan-position": 1, "frozen": 2}  # HQSYM_FAULT_* of hqsym_vehicle_sim.h


@dataclass(frozen=True)
class Fault:
    """A sensor fault on the controller ticks in ``[start, start + duration)`` [s]:
    ``nan-position`` (the position estimate is NaN) or ``frozen`` (the estimate repeats the last
    one before the fault, bit for bit, as a stalled estimator does)."""

    kind: FaultKind
    start: float
    duration: float

    def __post_init__(self) -> None:
        if self.kind not in _FAULT_BITS:
            raise ValueError(f"fault kind = {self.kind!r}: one of {sorted(_FAULT_BITS)}")
        for name in ("start", "duration"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (math.isfinite(value) and 0 <= value <= MAX_DURATION)
            ):
                raise ValueError(f"fault {name} = {value!r}: must lie in [0, {MAX_DURATION:g}] s")


@dataclass(frozen=True)
class Gust:
    """A 1-cosine gust: the world acceleration ``peak / 2 (1 - cos(2 pi (t - start) /
    duration))`` [m/s^2] (hqsym's world frame, e3 down) on ``[start, start + duration)`` [s], 0
    elsewhere: it rises smoothly from 0 to ``peak`` at the middle and falls back to 0."""

    peak: tuple[float, float, float]
    """the largest acceleration, per world axis [m/s^2]"""
    start: float
    duration: float

    def __post_init__(self) -> None:
        if len(self.peak) != 3 or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            and abs(x) <= 1e3 for x in self.peak
        ):  # fmt: skip
            raise ValueError(f"gust peak = {self.peak!r}: three finite numbers in [-1e3, 1e3]")
        for name in ("start", "duration"):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not (math.isfinite(value) and 0 <= value <= MAX_DURATION)):  # fmt: skip
                raise ValueError(f"gust {name} = {value!r}: must lie in [0, {MAX_DURATION:g}] s")

    def at(self, t: np.ndarray) -> np.ndarray:
        """The acceleration at the times ``t`` [s], ``(len(t), 3)``."""
        t = np.asarray(t, dtype=float)
        if self.duration <= 0:
            return np.zeros((len(t), 3))
        phase = (t - self.start) / self.duration
        shape = np.where((phase >= 0) & (phase < 1), 0.5 * (1 - np.cos(2 * math.pi * phase)), 0.0)
        return np.asarray(shape[:, None] * np.asarray(self.peak, dtype=float)[None, :])


MAX_ESTIMATE_DELAY = 0.1
"""Longest estimate delay of a vehicle flight [s] (and at most 128 controller ticks,
``HQSYM_VEHICLE_MAX_DELAY``)."""


Sensor = Literal["quaternion", "random_sign", "rotation_matrix"]
_SENSOR_CODE = {"quaternion": 0, "random_sign": 1, "rotation_matrix": 2}


MAX_DURATION = 600.0
"""Longest simulated run [s]: the log keeps every simulation step (600 s at 1 kHz: 125 MB)."""


@dataclass(frozen=True)
class Scenario:
    """Everything a run depends on. ``yaw_offset`` [rad] rotates the initial attitude about e3
    away from ``qd(0)``; the vehicle starts at ``pd(0) + p_offset`` at rest. ``noise`` is the
    standard deviation of the measurement noise on ``(p [m], v [m/s], q [-] per component)``
    (seeded by ``seed``); the sensor renormalises the noisy quaternion and then reports it as is,
    with a random sign, or as the quaternion of its rotation matrix (Shepperd)."""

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
    noise: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seed: int = 0
    sensor: Sensor = "quaternion"
    q0: tuple[float, float, float, float] | None = None
    """initial attitude (overrides ``yaw_offset``)"""
    v0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    model: Literal["rate", "rigid"] = "rate"
    """``rate``: model (2), body rates are the input; ``rigid``: rigid-body rotational dynamics
    (inertia ``J``) behind a body-rate loop of gain ``k_w`` (or driven by torque)"""
    J: tuple[float, float, float] = (1.4e-5, 1.4e-5, 2.2e-5)
    """principal inertia [kg m^2] of the rigid model (Crazyflie-like)"""
    k_w: float = 200.0
    """body-rate loop gain [1/s] of the rigid model (rotorpy's Crazyflie value)"""
    design: Design | None = None
    """the controller design (default: the paper's); ``params`` must carry its names"""
    vehicle: Vehicle | None = None
    """the vehicle (:mod:`hqsym.vehicle`): one with ``actuators = "motors"`` is flown as a rigid
    body behind its body-rate loop, mixer and motors (``hqsym_vehicle_run``), at its stabilizer
    and controller rates (``sim_rate`` and ``ctrl_rate`` then follow the vehicle); ``None`` or an
    ideal vehicle: ``model`` as before"""
    w0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """initial body rate [rad/s] (body FRD; motor vehicles)"""
    faults: tuple[Fault, ...] = ()
    """sensor faults (motor vehicles)"""
    gusts: tuple[Gust, ...] = ()
    """1-cosine gusts beside the constant ``b`` (motor vehicles)"""
    estimate_delay: float = 0.0
    """the controller is given the measurement this long before [s], rounded to controller
    ticks, at most :data:`MAX_ESTIMATE_DELAY` (motor vehicles)"""
    gyro_noise: float = 0.0
    """standard deviation of the gyro's noise per axis and controller tick [rad/s] (seeded by
    ``seed``, its own stream; motor vehicles)"""
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """the gyro's bias per body axis (FRD) [rad/s]: calibrated out, it shows only where the
    reading clips (motor vehicles)"""

    def __post_init__(self) -> None:
        if self.vehicle is not None and self.vehicle.actuators == "motors":
            object.__setattr__(self, "sim_rate", self.vehicle.stabilizer_rate)
            object.__setattr__(self, "ctrl_rate", self.vehicle.controller_rate)
        if self.sim_rate <= 0 or self.ctrl_rate <= 0 or self.sim_rate % self.ctrl_rate:
            raise ValueError(
                f"sim_rate = {self.sim_rate}, ctrl_rate = {self.ctrl_rate}: rates must be "
                "positive and the simulation rate a multiple of the controller rate"
            )
        if self.h0 not in (1.0, -1.0):
            raise ValueError(f"h0 = {self.h0!r}: must be +1 or -1")
        if isinstance(self.duration, bool) or not isinstance(self.duration, (int, float)):
            raise ValueError(f"duration = {self.duration!r}: must be a number of seconds")
        if not (math.isfinite(self.duration) and 1.0 / self.ctrl_rate <= self.duration
                <= MAX_DURATION):  # fmt: skip
            raise ValueError(
                f"duration = {self.duration!r}: must lie in [{1.0 / self.ctrl_rate:g}, "
                f"{MAX_DURATION:g}] s (at least one control period; the log holds every "
                f"simulation step in memory)"
            )
        if self.sim_rate > 100_000:
            raise ValueError(f"sim_rate = {self.sim_rate}: at most 100 kHz")
        for name in ("b", "p_offset", "v0", "J", "noise", "w0", "gyro_bias"):
            value = getattr(self, name)
            if len(value) != 3 or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                for x in value
            ):
                raise ValueError(f"{name} = {value!r}: must be three finite numbers")
        if self.q0 is not None and (
            len(self.q0) != 4
            or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in self.q0)
            or not sum(x * x for x in self.q0) > 0
        ):
            raise ValueError(f"q0 = {self.q0!r}: must be 4 finite numbers, not all 0 "
                             "(normalised at the start)")  # fmt: skip
        if any(x <= 0 for x in self.J) or not (math.isfinite(self.k_w) and self.k_w > 0):
            raise ValueError(f"J = {self.J!r}, k_w = {self.k_w!r}: must be > 0")
        if self.sensor not in _SENSOR_CODE:
            raise ValueError(f"sensor = {self.sensor!r}: one of {sorted(_SENSOR_CODE)}")
        if any(not (math.isfinite(x) and x >= 0) for x in self.noise):
            raise ValueError(f"noise = {self.noise!r}: must be finite and >= 0")
        if self.model not in ("rate", "rigid"):
            raise ValueError(f"model = {self.model!r}: 'rate' or 'rigid'")
        for name, value, hi in (("estimate_delay", self.estimate_delay, MAX_ESTIMATE_DELAY),
                                ("gyro_noise", self.gyro_noise, 1e3)):  # fmt: skip
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not (math.isfinite(value) and 0 <= value <= hi)):  # fmt: skip
                raise ValueError(f"{name} = {value!r}: must lie in [0, {hi:g}]")
        if self.estimate_delay_ticks > 128:
            raise ValueError(f"estimate_delay = {self.estimate_delay!r} s: "
                             f"{self.estimate_delay_ticks} ticks at {self.ctrl_rate} Hz, at most "
                             "128")  # fmt: skip
        plant_only = self.gusts or self.estimate_delay or self.gyro_noise or any(self.gyro_bias)
        if plant_only and (self.vehicle is None or self.vehicle.actuators != "motors"):
            raise ValueError("gusts, an estimate delay and the gyro's noise and bias need a "
                             "vehicle with motors")  # fmt: skip

    @property
    def estimate_delay_ticks(self) -> int:
        """The estimate delay in controller ticks (rounded to the nearest, halves up)."""
        return int(math.floor(self.estimate_delay * self.ctrl_rate + 0.5))

    def describe(self) -> dict[str, Any]:
        """A JSON-able description (saved beside results)."""
        return {
            "reference": {"kind": self.reference.kind, **{k: v for k, v in vars(
                self.reference).items() if isinstance(v, (int, float, str))}},
            "params": self.params.as_dict(),
            "design": (self.design or default_design()).describe(),
            "design_hash": (self.design or default_design()).digest(),
            "options": vars(self.options),
            **{k: getattr(self, k) for k in ("h0", "duration", "sim_rate", "ctrl_rate", "b",
                                             "yaw_offset", "p_offset", "noise", "seed",
                                             "sensor", "q0", "v0")},
            "kicks": [vars(k) for k in self.kicks],
            "vehicle": self.vehicle.describe() if self.vehicle is not None else None,
            "w0": self.w0,
            "faults": [vars(f) for f in self.faults],
            "gusts": [vars(g) for g in self.gusts],
            "estimate_delay": self.estimate_delay,
            "gyro_noise": self.gyro_noise,
            "gyro_bias": self.gyro_bias,
        }  # fmt: skip


def paper_scenario(h0: float = 1.0, duration: float = 30.0, **kw: Any) -> Scenario:
    """The pinned experiment of docs/studies.md (circle 1 m at 20 deg/s, yaw 179 deg off)."""
    return Scenario(reference=Circle(), h0=h0, duration=duration, **kw)


def make_controller(
    kind: str, params: Params, options: RuntimeOptions, design: Design | None = None
) -> Any:
    """``"symbolic"`` -> :class:`~hqsym.step.ReferenceController`; ``"c"`` / ``"c-f32"`` ->
    :class:`~hqsym.runtime.CController` (double / float32); ``"lee"`` -> the Lee geometric
    baseline (rate variant) with the same position and attitude gains."""
    if kind == "symbolic":
        return ReferenceController(params, options, spec=(design or default_design()).spec)
    if kind in ("c", "c-f32"):
        from hqsym.bindings.runtime import CController

        return CController(params, options, "float32" if kind == "c-f32" else "double", design)
    if kind == "lee":
        from hqsym.bindings.runtime import CLee

        return CLee(design=design, m=params.m, g=params.g, kx=params.kp * params.m,
                    kv=params.kv * params.m, kR=params.kq)  # fmt: skip
    raise ValueError(f"unknown controller {kind!r}; expected 'symbolic', 'c', 'c-f32' or 'lee'")


def _initial_state(sc: Scenario) -> np.ndarray:
    r0 = sc.reference.at(0.0)
    if sc.q0 is not None:
        q = np.asarray(sc.q0, dtype=float)
        q = q / np.linalg.norm(q)
    else:
        q = so3.quat_mul(so3.quat_from_yaw(sc.yaw_offset), r0.qd)
    p = r0.pd + np.asarray(sc.p_offset, dtype=float)
    return np.concatenate([p, r0.vd * 0 + np.asarray(sc.v0, dtype=float), q])


@dataclass(frozen=True)
class _Inputs:
    n_sim: int
    every: int
    setpoints: np.ndarray
    noise: np.ndarray
    q_sign: np.ndarray
    kicks: np.ndarray


def _inputs(sc: Scenario) -> _Inputs:
    """Everything outside the loop, precomputed once so every controller sees the same inputs."""
    every = sc.sim_rate // sc.ctrl_rate
    n_sim = int(round(sc.duration * sc.sim_rate))
    n_ctl = (n_sim + every - 1) // every
    setpoints = sc.reference.vectors(np.arange(n_ctl) * every / sc.sim_rate)
    rng = np.random.default_rng(sc.seed)
    sig = np.repeat(np.asarray(sc.noise, dtype=float), [3, 3, 4])
    noise = rng.normal(size=(n_ctl, 10)) * sig
    q_sign = rng.choice([-1.0, 1.0], size=n_ctl)
    q_sign[0] = 1.0  # the first sample fixes the branch h refers to; later signs are random
    kicks = np.tile([1.0, 0.0, 0.0, 0.0], (n_sim, 1))
    dt = 1.0 / sc.sim_rate
    for kick in sc.kicks:
        first = max(0, int(math.floor(kick.t * sc.sim_rate)) - 1)
        last = min(n_sim, int(math.ceil((kick.t + kick.duration) * sc.sim_rate)) + 2)
        for tick in range(first, last):
            rot = kick.rotation_at(tick / sc.sim_rate, dt)
            if rot is not None:
                kicks[tick] = so3.quat_mul(rot, kicks[tick])
    return _Inputs(n_sim, every, setpoints, noise, q_sign, kicks)


def _sense(x: np.ndarray, noise: np.ndarray, sign: float, sensor: Sensor) -> np.ndarray:
    ms: np.ndarray = x + noise
    ms[6:10] /= math.sqrt(float(ms[6:10] @ ms[6:10]))
    if sensor == "rotation_matrix":
        ms[6:10] = so3.rotmat_to_quat(so3.quat_rot(ms[6:10]))
    elif sensor == "random_sign":
        ms[6:10] *= sign
    return ms


_LOG_KEYS = ("t", "p", "v", "q", "T", "omega", "eta1", "h", "jumps", "status", "fallback")


def _from_log(log: np.ndarray, inp: _Inputs) -> dict[str, np.ndarray]:
    sp = inp.setpoints
    return {
        "t": log[:, 0], "p": log[:, 1:4], "v": log[:, 4:7], "q": log[:, 7:11], "T": log[:, 11],
        "omega": log[:, 12:15], "eta1": log[:, 15], "h": log[:, 16], "jumps": log[:, 17],
        "status": log[:, 18], "fallback": log[:, 19], "z": log[:, 20:23], "b1": log[:, 23:26],
        "pd": sp[:, 0:3], "vd": sp[:, 3:6], "qd": sp[:, 12:16], "ref": sp,
    }  # fmt: skip


def simulate(sc: Scenario, controller: str | Any = "symbolic") -> dict[str, np.ndarray]:
    """Run ``sc`` with ``controller``: ``"symbolic"`` (Python loop, reference step), ``"c"``,
    ``"c-f32"`` or ``"lee"`` (the whole loop in C, ``hqsym_sim_run``, on the rate model), or any
    object with ``set_logic`` and ``update(setpoint, measurement, dt)`` (Python loop). With
    ``sc.model = "rigid"`` the Python loop runs the rigid-body model behind its rate loop, and
    ``"lee-torque"`` is the Lee controller's torque output on it. Returns arrays keyed
    ``t, p, v, q, pd, vd, qd, ref, T, omega, eta1, h, jumps, status, fallback, z, b1``, one row
    per controller tick (``z``, ``b1`` after the update)."""
    inp = _inputs(sc)
    x = _initial_state(sc)
    if sc.vehicle is not None and sc.vehicle.actuators == "motors":
        return _simulate_vehicle(sc, controller, inp, x)
    if sc.model == "rigid" or controller == "lee-torque":
        return _simulate_rigid(sc, controller, inp, x)
    if isinstance(controller, str) and controller in ("c", "c-f32", "lee"):
        from hqsym.bindings.runtime import sim_run

        ctl = _controller(controller, sc)
        log = sim_run(ctl, inp.setpoints, x, np.asarray(sc.b, dtype=float), inp.n_sim,
                      inp.every, 1.0 / sc.sim_rate, inp.noise, _SENSOR_CODE[sc.sensor],
                      inp.q_sign, inp.kicks, sc.params)  # fmt: skip
        return _from_log(log, inp)
    ctl = _controller(controller, sc)
    d = sc.design or default_design()
    plant = FastFunction(plant_step_function(d.param_names))
    pvec, b = d.vector(sc.params), np.asarray(sc.b, dtype=float)
    dt_sim = 1.0 / sc.sim_rate
    return _python_loop(sc, ctl, inp, x, lambda x, u: plant(x, u, b, pvec, dt_sim)[0].copy())


def _simulate_vehicle(
    sc: Scenario, controller: str | Any, inp: _Inputs, x10: np.ndarray
) -> dict[str, np.ndarray]:
    """A vehicle with motors, the whole loop in C: the compiled runtime (``"c"`` or ``"c-f32"``,
    or a :class:`~hqsym.runtime.CController`), the adapter's body-rate loop with the vehicle's
    gain and inertia, the mixer, the motors and the rigid body (``hqsym_vehicle_run``)."""
    from hqsym.bindings.runtime import CController, vehicle_run

    assert sc.vehicle is not None
    if isinstance(controller, str) and controller not in ("c", "c-f32"):
        raise ValueError(f"controller {controller!r}: a vehicle with motors flies the compiled "
                         "runtime ('c' or 'c-f32')")  # fmt: skip
    ctl = _controller(controller, sc)
    if not isinstance(ctl, CController):
        raise ValueError("a vehicle with motors flies a CController")
    n_ctl = len(inp.setpoints)
    faults = None
    if sc.faults:
        t = np.arange(n_ctl) * inp.every / sc.sim_rate
        faults = np.zeros(n_ctl, dtype=np.uint8)
        for f in sc.faults:
            faults[(t >= f.start - 1e-12) & (t < f.start + f.duration - 1e-12)] |= _FAULT_BITS[
                f.kind]  # fmt: skip
    noise = inp.noise if any(sc.noise) else None
    gyro_noise = None
    if sc.gyro_noise > 0:  # a stream of its own: the other noises stay as they were
        gyro_noise = np.random.default_rng([sc.seed, 0x6779]).normal(size=(n_ctl, 3))
        gyro_noise *= sc.gyro_noise
    disturbance = None
    if sc.gusts:
        t_sim = np.arange(inp.n_sim) / sc.sim_rate
        disturbance = np.tile(np.asarray(sc.b, dtype=float), (inp.n_sim, 1))
        for g in sc.gusts:
            disturbance += g.at(t_sim)
    v = sc.vehicle
    log = vehicle_run(ctl, v, inp.setpoints, np.r_[x10, np.asarray(sc.w0, dtype=float)],
                      inp.n_sim, inp.every, 1.0 / sc.sim_rate, v.inertia, v.rate_gains,
                      np.asarray(sc.b, dtype=float), noise, faults, gyro_noise,
                      (float(sc.gyro_bias[0]), float(sc.gyro_bias[1]), float(sc.gyro_bias[2])),
                      sc.estimate_delay_ticks, disturbance)  # fmt: skip
    res = _from_log(log[:, :26], inp)
    res.update({"w": log[:, 26:29], "motor_thrust": log[:, 29:33], "saturated": log[:, 33],
                "torque": log[:, 34:37], "w_gyro": log[:, 37:40],
                "measured_p": log[:, 40:43], "measured_v": log[:, 43:46],
                "measured_q": log[:, 46:50]})  # fmt: skip
    return res


def _controller(controller: str | Any, sc: Scenario) -> Any:
    ctl = make_controller(controller, sc.params, sc.options, sc.design) if isinstance(
        controller, str) else controller  # fmt: skip
    if ctl.set_logic(sc.h0) != 0:
        raise ValueError(f"h0 = {sc.h0!r} rejected by the controller")
    return ctl


def _python_loop(
    sc: Scenario,
    ctl: Any,
    inp: _Inputs,
    x: np.ndarray,
    step: Callable[[np.ndarray, np.ndarray], np.ndarray],
    torque: bool = False,
) -> dict[str, np.ndarray]:
    """The simulation loop in Python: kicks, the sensor, the controller at its rate with
    sample-and-hold, and ``step(x, u)`` of the plant at the simulation rate."""
    u = np.zeros(4)
    dt_sim, dt_ctl = 1.0 / sc.sim_rate, inp.every / sc.sim_rate
    rows = []
    for tick in range(inp.n_sim):
        kq = inp.kicks[tick]
        if kq[0] != 1.0:
            x[6:10] = so3.quat_mul(kq, x[6:10])
        if tick % inp.every == 0:
            k = tick // inp.every
            ms = _sense(x[:10], inp.noise[k], float(inp.q_sign[k]), sc.sensor)
            if torque:  # the Lee baseline's torque output (rigid-body model)
                st, T, tau = ctl.update_torque(inp.setpoints[k], ms, x[10:13])
                u = np.r_[T, tau]
                tail = np.r_[0.0, 1.0, 0, int(st), 0, np.zeros(6)]
            else:
                out = ctl.update(inp.setpoints[k], ms, dt_ctl)
                u = np.r_[out.T, out.omega]
                state = getattr(ctl, "state", None)
                zb = np.r_[state["z"], state["b1"]] if isinstance(state, dict) else np.zeros(6)
                tail = np.r_[out.eta1, out.h, out.jump_count, int(out.status),
                             int(out.fallback), zb]  # fmt: skip
            rows.append(np.r_[tick * dt_sim, x[:10], u, tail])
        x = step(x, u)
    return _from_log(np.array(rows), inp)


def _simulate_rigid(
    sc: Scenario, controller: str | Any, inp: _Inputs, x10: np.ndarray
) -> dict[str, np.ndarray]:
    """The rigid-body model; ``"lee-torque"`` drives the torque directly."""
    from hqsym.symbolic.plant import rigid_step_function

    torque = controller == "lee-torque"
    if torque:
        from hqsym.bindings.runtime import CLee

        P = sc.params
        ctl: Any = CLee(m=P.m, g=P.g, kx=P.kp * P.m, kv=P.kv * P.m,
                        kR=sc.J[0] * sc.k_w * P.kq, kw=sc.J[0] * sc.k_w)  # fmt: skip
    else:
        ctl = _controller(controller, sc)
    d = sc.design or default_design()
    plant = FastFunction(rigid_step_function("torque" if torque else "rate", d.param_names))
    pvec, J, b = d.vector(sc.params), np.asarray(sc.J, dtype=float), np.asarray(sc.b, float)
    dt_sim = 1.0 / sc.sim_rate

    def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(plant(x, u, b, pvec, J, sc.k_w, dt_sim)[0].copy())

    return _python_loop(sc, ctl, inp, np.r_[x10, 0.0, 0.0, 0.0], step, torque)


def _column_names(key: str, n: int) -> list[str]:
    """CSV names of a logged quantity's components: ``p_x``, ``q_w``..., the reference's by its
    layout (``pd_x`` ... ``wd_z``), ``name_i`` only for other widths."""
    if n == 1:
        return [key]
    if key == "motor_thrust":
        return [f"motor_thrust_m{i + 1}" for i in range(n)]
    if n == 3:
        return [f"{key}_{a}" for a in "xyz"]
    if n == 4:
        return [f"{key}_{a}" for a in "wxyz"]
    if key == "ref" and n == 19:
        from hqsym.symbolic.reference import REF_LAYOUT

        out: list[str] = []
        for name, k, _ in REF_LAYOUT:
            out += [f"ref_{name}_{a}" for a in ("xyz" if k == 3 else "wxyz")]
        return out
    return [f"{key}_{i}" for i in range(n)]


class Describable(Protocol):
    """Anything that describes itself as JSON-able data (a :class:`Scenario`)."""

    def describe(self) -> dict[str, Any]:
        """A JSON-able description."""
        ...


def save_results(
    res: dict[str, np.ndarray],
    sc: Describable,
    path: str | Path,
    fmt: TableFormat | None = None,
) -> Path:
    """Write ``res`` as a table, one column per component (``path`` ending in ``.csv``,
    ``.parquet`` or ``.arrow``), or else as ``path.npz``, with ``path.json`` (the scenario) beside
    it; returns the path written.

    A table is written in ``fmt``, ``path``'s extension changed to match; without ``fmt``, a
    ``.csv`` path is written in :func:`hqsym.tableio.current_format` (what ``--format`` chose:
    a ``.csv`` path becomes ``.parquet`` or ``.arrow``), any other in its own format. Every value
    is a float64, exactly (CSV: the shortest decimal that reads back to it)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix in tableio.EXTENSIONS:
        if fmt is None:
            fmt = tableio.current_format() if path.suffix == ".csv" else tableio.format_of(path)
        path = tableio.with_format(path, fmt)
        cols, data = [], []
        for key, arr in res.items():
            a = np.asarray(arr, dtype=float).reshape(len(res["t"]), -1)
            cols += _column_names(key, a.shape[1])
            data.append(a)
        table = np.hstack(data)
        tableio.write_table(path, {c: table[:, j] for j, c in enumerate(cols)}, fmt)
    else:
        path = path.with_suffix(".npz")
        with tableio.replacing(path) as tmp:
            np.savez_compressed(tmp, **res)  # type: ignore[arg-type,unused-ignore]
    from hqsym.bindings.jsonout import dumps

    tableio.write_atomic(path.with_suffix(".json"), dumps(sc.describe()))
    return path


def true_attitude_error(
    res: dict[str, np.ndarray], params: Params | None = None, design: Design | None = None
) -> np.ndarray:
    """Attitude error against ``q0`` [rad], ``2 acos|eta1|``, evaluated on the TRUE state (the
    logged ``eta1`` is the controller's, from the noisy measurement)."""
    from hqsym.bindings.evaluate import evaluate_mapped

    d = design if design is not None else default_design()
    params = params if params is not None else d.default_params()
    meas = np.hstack([res["p"], res["v"], res["q"]])
    state = np.hstack([res["z"], res["h"][:, None], res["b1"]])
    eta1 = evaluate_mapped(d.functions().law, res["ref"], meas, state,
                           d.vector(params))["eta1"][:, 0]  # fmt: skip
    out: np.ndarray = 2 * np.arccos(np.clip(np.abs(eta1), 0.0, 1.0))
    return out


def angle_travelled(res: dict[str, np.ndarray], every: float = 0.1) -> np.ndarray:
    """Cumulative rotation angle of the vehicle [rad], sampled every ``every`` seconds: the sum of
    the angles between consecutive samples (coarse sampling keeps noise-driven jitter out of it),
    held between samples."""
    t, q = res["t"], res["q"]
    idx = np.unique(np.r_[np.searchsorted(t, np.arange(t[0], t[-1], every)), len(t) - 1])
    qs = q[idx]
    d = np.abs(np.sum(qs[1:] * qs[:-1], axis=1))
    cum = np.r_[0.0, np.cumsum(2 * np.arccos(np.clip(d, 0.0, 1.0)))]
    out: np.ndarray = cum[np.clip(np.searchsorted(idx, np.arange(len(t)), side="right") - 1, 0,
                                  len(cum) - 1)]  # fmt: skip
    return out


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

"""A family of vehicles and conditions to fly: the ``[variations]`` table of ``hqsym tune``.

A :class:`Variation` is one member of the family (every field defaults to the nominal: the
scenario flown as it is); :class:`Variations` is the parsed table, the ranges and lists each key
may take; :meth:`Variations.sample` draws a fixed sample of members with a scrambled Sobol
sequence (``scipy.stats.qmc``, seeded), the nominal member always first. The table sits in a
scenario TOML file (that scenario's family), in a vehicle TOML file beside ``[vehicle]``, or in a
file of its own (``hqsym tune --variations FILE``)::

    [variations]
    mass = [0.85, 1.25]                # scale of the true mass [-]
    inertia = [0.8, 1.2]               # scale of the true inertia [-]
    motor_time_constant = [0.0, 0.04]  # each motor's lag [s] (replaces the scenario's)
    motor = { values = [1, 2, 3, 4] }  # the motor whose effectiveness varies (M1..M4)
    motor_effectiveness = [0.8, 1.0]   # that motor's thrust per newton of the model [-]
    battery_thrust_scale = [0.85, 1.0] # every motor's thrust, from the battery [-]
    estimate_delay = [0.0, 0.02]       # the estimate's age [s] (added to the scenario's)
    gyro_noise = [0.0, 0.01]           # standard deviation per axis and tick [rad/s]
    gyro_bias = [-0.5, 0.5]            # per body axis [deg/s] (added to the scenario's)
    gyro_range = { values = [2000] }   # the gyro's range [deg/s] (replaces the vehicle's)
    wind = [[-1, 1], [-1, 1], 0]       # constant acceleration per world axis [m/s^2]
    gust_peak = [[-2, 2], 0, 0]        # a 1-cosine gust's peak per world axis [m/s^2]
    gust_start = [1.0, 4.0]            # when the gust starts [s]
    gust_duration = [0.2, 1.0]         # how long it lasts [s]

Every value is one of: a number (that value for every member), ``[low, high]`` (uniform over the
range, ``low <= high``) or ``{ values = [...] }`` (one of the values, picked by the sample's
coordinate: value ``floor(u n)`` of ``n``). The three per-axis keys (``wind``, ``gust_peak``,
``gyro_bias``) take three entries, one per axis, or one entry for every axis (each axis then
drawn on its own coordinate); ``[a, b, c]`` of three numbers is three fixed axes, ``[low,
high]`` a range. The gust is ``gust_peak / 2 (1 - cos(2 pi (t - gust_start) / gust_duration))``
on ``[gust_start, gust_start + gust_duration)`` (:class:`hqsym.simulation.sim.Gust`), beside the
wind and the scenario's constant disturbance; hqsym's world frame, e3 down (a negative z lifts).
The gyro reads the true rate plus the bias and the noise, clipped at its range, then the
calibration's bias subtracted (the Crazyflie's BMI088 driver). Unknown keys and bad values raise
:class:`VariationError`, one line naming the key.

Each coordinate of the sample is one key (one axis of a per-axis key) that takes more than one
value, in the order of the table above; a sample of ``n`` is the nominal member and the first
``n - 1`` points of a scrambled Sobol sequence of ``2^ceil(log2(n - 1))`` points, so it is the
same for the same table, ``n`` and seed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

__all__ = ["KEYS", "Spec", "Variation", "VariationError", "Variations"]


class VariationError(ValueError):
    """An invalid ``[variations]`` table; the message names the key (one line)."""


KEYS: dict[str, tuple[float, float, str]] = {
    "mass": (0.1, 10.0, "scale of the true mass [-]"),
    "inertia": (0.1, 10.0, "scale of the true inertia [-]"),
    "motor_time_constant": (0.0, 1.0, "each motor's lag [s]"),
    "motor": (1.0, 4.0, "the motor whose effectiveness varies (1..4: M1..M4)"),
    "motor_effectiveness": (0.1, 2.0, "that motor's thrust per newton of the model [-]"),
    "battery_thrust_scale": (0.1, 2.0, "every motor's thrust, from the battery [-]"),
    "estimate_delay": (0.0, 0.1, "the estimate's age [s]"),
    "gyro_noise": (0.0, 10.0, "gyro noise, standard deviation [rad/s]"),
    "gyro_bias": (-100.0, 100.0, "gyro bias per body axis [deg/s]"),
    "gyro_range": (1.0, 1e5, "the gyro's range [deg/s]"),
    "wind": (-50.0, 50.0, "constant acceleration per world axis [m/s^2]"),
    "gust_peak": (-50.0, 50.0, "the gust's peak per world axis [m/s^2]"),
    "gust_start": (0.0, 600.0, "the gust's start [s]"),
    "gust_duration": (0.0, 600.0, "the gust's duration [s]"),
}
"""The keys of ``[variations]``: the accepted interval of each value, and what it is."""

AXES = ("wind", "gust_peak", "gyro_bias")
"""The per-axis keys (three values)."""


@dataclass(frozen=True)
class Spec:
    """What one coordinate may take: the range ``[lo, hi]`` or one of ``values``."""

    lo: float = 0.0
    hi: float = 0.0
    values: tuple[float, ...] = ()

    @property
    def varies(self) -> bool:
        """More than one value (a coordinate of the sample)."""
        return len(set(self.values)) > 1 if self.values else self.hi > self.lo

    def pick(self, u: float) -> float:
        """The value at the coordinate ``u`` in ``[0, 1)``."""
        if self.values:
            return self.values[min(int(math.floor(u * len(self.values))), len(self.values) - 1)]
        return self.lo + u * (self.hi - self.lo)

    @property
    def fixed(self) -> float:
        """The value of a spec that does not vary."""
        return self.values[0] if self.values else self.lo


@dataclass(frozen=True)
class Variation:
    """One member of the family; every field defaults to the nominal (the scenario as it is)."""

    mass: float = 1.0
    """scale of the true mass [-]"""
    inertia: float = 1.0
    """scale of the true inertia [-]"""
    motor_time_constant: float | None = None
    """each motor's lag [s] (``None``: the scenario's)"""
    motor: int = 1
    """the motor whose effectiveness is scaled (1..4: M1..M4)"""
    motor_effectiveness: float = 1.0
    """that motor's thrust per newton of the model, times the vehicle's [-]"""
    battery_thrust_scale: float = 1.0
    """every motor's thrust from the battery, times the vehicle's [-]"""
    estimate_delay: float = 0.0
    """added to the scenario's estimate delay [s]"""
    gyro_noise: float = 0.0
    """gyro noise [rad/s] (with the scenario's: the root of the sum of squares)"""
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """added to the scenario's gyro bias, per body axis (FRD) [deg/s]"""
    gyro_range: float | None = None
    """the gyro's range [deg/s] (``None``: the vehicle's)"""
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """added to the scenario's constant disturbance, per world axis [m/s^2]"""
    gust_peak: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """a 1-cosine gust's peak per world axis [m/s^2] (0: none)"""
    gust_start: float = 0.0
    """[s]"""
    gust_duration: float = 0.0
    """[s] (0: none)"""

    @property
    def is_nominal(self) -> bool:
        """Every field at its nominal value."""
        return self == Variation()

    def describe(self) -> dict[str, Any]:
        """The fields that differ from the nominal (JSON-able)."""
        nominal = Variation()
        return {k: v for k, v in vars(self).items() if v != getattr(nominal, k)}

    def label(self) -> str:
        """A short text of :meth:`describe` (``nominal`` for the nominal member)."""
        d = self.describe()
        if not d:
            return "nominal"

        def fmt(v: Any) -> str:
            if isinstance(v, tuple):
                return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"
            return f"{v:.3g}" if isinstance(v, float) else str(v)

        return ", ".join(f"{k} {fmt(v)}" for k, v in d.items())

    def apply(self, scenario: Any) -> Any:
        """``scenario`` flown by this member: the vehicle's mass, inertia, motor lag, one motor's
        effectiveness, battery thrust scale and gyro range; the simulator's estimate delay, gyro
        noise and bias, wind and gust. Raises :class:`VariationError` when the varied vehicle
        breaks a rule of :class:`hqsym.designs.vehicle.Vehicle`."""
        from hqsym.designs.vehicle import VehicleError
        from hqsym.simulation.sim import Gust

        if self.is_nominal:
            return scenario
        v = scenario.vehicle
        eff = list(v.motor_effectiveness)
        eff[self.motor - 1] *= self.motor_effectiveness
        try:
            vehicle = replace(
                v,
                name=f"{v.name} (varied)",
                mass=v.mass * self.mass,
                inertia=(v.inertia[0] * self.inertia, v.inertia[1] * self.inertia,
                         v.inertia[2] * self.inertia),
                motor_time_constant=(v.motor_time_constant if self.motor_time_constant is None
                                     else self.motor_time_constant),
                motor_effectiveness=(eff[0], eff[1], eff[2], eff[3]),
                battery_thrust_scale=v.battery_thrust_scale * self.battery_thrust_scale,
                gyro_range=v.gyro_range if self.gyro_range is None else self.gyro_range,
            )  # fmt: skip
        except VehicleError as exc:
            raise VariationError(f"variation ({self.label()}): {exc}") from None
        gusts = scenario.gusts
        if self.gust_duration > 0 and any(self.gust_peak):
            gusts = (*gusts, Gust(self.gust_peak, self.gust_start, self.gust_duration))
        d, w, b0, b = scenario.disturbance, self.wind, scenario.gyro_bias, self.gyro_bias
        return replace(
            scenario,
            vehicle=vehicle,
            disturbance=(d[0] + w[0], d[1] + w[1], d[2] + w[2]),
            gusts=gusts,
            estimate_delay=scenario.estimate_delay + self.estimate_delay,
            gyro_noise=math.hypot(scenario.gyro_noise, self.gyro_noise),
            gyro_bias=(b0[0] + b[0], b0[1] + b[1], b0[2] + b[2]),
        )


def _number(where: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise VariationError(f"{where}: {value!r} must be a number")
    try:
        out = float(value)
    except OverflowError:
        raise VariationError(f"{where}: {value!r} is not a finite number") from None
    if not (math.isfinite(out) and lo <= out <= hi):
        raise VariationError(f"{where}: {value!r} must be finite and lie in [{lo:g}, {hi:g}]")
    return out


def _spec(where: str, key: str, value: Any) -> Spec:
    lo, hi, _ = KEYS[key]
    if key == "motor":
        if isinstance(value, dict):
            vals = _values(where, key, value)
        else:
            vals = (_number(where, value, lo, hi),)
        for v in vals:
            if v != int(v):
                raise VariationError(f"{where}: motor {v!r} must be 1, 2, 3 or 4")
        return Spec(values=vals)
    if isinstance(value, dict):
        return Spec(values=_values(where, key, value))
    if isinstance(value, list):
        if len(value) != 2:
            raise VariationError(f"{where}: {value!r} must be a number, [low, high] or "
                                 "{ values = [...] }")  # fmt: skip
        a, b = (_number(f"{where}[{i}]", v, lo, hi) for i, v in enumerate(value))
        if not a <= b:
            raise VariationError(f"{where}: [{a:g}, {b:g}]: need low <= high")
        return Spec(lo=a, hi=b)
    return Spec(values=(_number(where, value, lo, hi),))


def _values(where: str, key: str, table: Mapping[str, Any]) -> tuple[float, ...]:
    lo, hi, _ = KEYS[key]
    if set(table) != {"values"}:
        raise VariationError(f"{where}: a table must be {{ values = [...] }}, got keys "
                             f"{sorted(table)}")  # fmt: skip
    vals = table["values"]
    if not isinstance(vals, list) or not vals:
        raise VariationError(f"{where}.values: {vals!r} must be a non-empty array of numbers")
    return tuple(_number(f"{where}.values[{i}]", v, lo, hi) for i, v in enumerate(vals))


@dataclass(frozen=True)
class Variations:
    """A parsed ``[variations]`` table: what each coordinate of a member may take."""

    specs: tuple[tuple[str, Spec | tuple[Spec, Spec, Spec]], ...] = field(default=())
    """``(key, spec)`` in the order of :data:`KEYS`; a per-axis key has three specs"""

    @classmethod
    def parse(cls, table: Any, where: str = "[variations]") -> Variations:
        """The table (a parsed TOML mapping); raises :class:`VariationError` naming the key."""
        if not isinstance(table, Mapping):
            raise VariationError(f"{where}: must be a table, got {table!r}")
        for key in table:
            if key not in KEYS:
                raise VariationError(f"{where}.{key}: unknown key; known: {', '.join(KEYS)}")
        specs: list[tuple[str, Spec | tuple[Spec, Spec, Spec]]] = []
        for key in KEYS:
            if key not in table:
                continue
            value, at = table[key], f"{where}.{key}"
            if key in AXES:
                if isinstance(value, list) and len(value) == 3:
                    axes = tuple(_spec(f"{at}[{i}]", key, v) for i, v in enumerate(value))
                    specs.append((key, (axes[0], axes[1], axes[2])))
                else:
                    one = _spec(at, key, value)
                    specs.append((key, (one, one, one)))
            else:
                specs.append((key, _spec(at, key, value)))
        return cls(tuple(specs))

    @property
    def dimension(self) -> int:
        """The coordinates of a sample: the keys (and axes) that take more than one value."""
        return sum(1 for _, s in self._coordinates() if s.varies)

    def _coordinates(self) -> list[tuple[str, Spec]]:
        out: list[tuple[str, Spec]] = []
        for key, spec in self.specs:
            if isinstance(spec, tuple):
                out += [(f"{key}[{i}]", s) for i, s in enumerate(spec)]
            else:
                out.append((key, spec))
        return out

    def member(self, u: Any) -> Variation:
        """The member at the sample point ``u`` (one coordinate per varying key, in ``[0,
        1)``)."""
        it = iter([float(x) for x in u])
        values: dict[str, Any] = {}
        for key, spec in self.specs:
            if isinstance(spec, tuple):
                values[key] = tuple(s.pick(next(it)) if s.varies else s.fixed for s in spec)
            else:
                values[key] = spec.pick(next(it)) if spec.varies else spec.fixed
        if "motor" in values:
            values["motor"] = int(values["motor"])
        return Variation(**values)

    def sample(self, n: int, seed: int = 0) -> list[Variation]:
        """``n`` members: the nominal one, then ``n - 1`` drawn by a scrambled Sobol sequence
        seeded by ``seed`` (the same for the same table, ``n`` and seed)."""
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise VariationError(f"samples = {n!r}: at least 1 (the nominal member)")
        members = [Variation()]
        if n == 1:
            return members
        d = self.dimension
        if d == 0:
            return members + [self.member([])] * (n - 1)
        from scipy.stats import qmc

        points = qmc.Sobol(d, scramble=True, rng=seed).random_base2(
            max(0, math.ceil(math.log2(n - 1))))[: n - 1]  # fmt: skip
        return members + [self.member(p) for p in points]

    def describe(self) -> dict[str, Any]:
        """The table as JSON-able data."""

        def one(s: Spec) -> Any:
            return {"values": list(s.values)} if s.values else [s.lo, s.hi]

        return {k: [one(x) for x in s] if isinstance(s, tuple) else one(s) for k, s in self.specs}

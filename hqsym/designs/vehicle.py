"""Vehicles: the body the controller flies, with the limits of its actuators.

A :class:`Vehicle` holds what the plant needs and the law does not: the true mass and inertia, the
mixer geometry, the per-motor thrust range and thrust model, the motor lag, the gyro's range and
the loop rates. The law's ``m`` stays the controller's *estimate*; the limits belong to the
plant, as in a firmware (the certificate of the law is unchanged).

Two presets (:data:`PRESETS`):

* ``paper``: the paper's 80 g vehicle with ideal actuators: thrust and body rates are applied as
  commanded (model (2)), as hqsym has always simulated it;
* ``crazyflie``: a Crazyflie 2.1+ (the firmware's ``cf2_defconfig``), each value read from the
  firmware: ``CF_MASS``, ``ARM_LENGTH``, the ``VMOTOR2THRUST`` cubic, ``THRUST_MIN``,
  ``THRUST_MAX`` and ``THRUST2TORQUE`` of ``platform_defaults_cf2.h`` (``CONFIG_CRAZYFLIE_21_PLUS``,
  ``CONFIG_ENABLE_THRUST_BAT_COMPENSATED``), the inertia of ``controller_lee.c``, the mixer of
  ``power_distribution_quadrotor.c`` and the battery compensation of ``motors.c``. The firmware
  has no motor time constant (0 here: scenarios set one) and flies the ±2000 deg/s gyro range.
  It declares a disturbance envelope (``disturbance_envelope``) of 2.5 m/s^2 per axis: a 25 %
  mass error, decks and batteries included.

The TOML form is a ``[vehicle]`` table (:func:`parse_vehicle`); ``preset = "crazyflie"`` starts
from a preset and the other keys override it::

    [vehicle]
    preset = "crazyflie"
    mass = 0.0302                # kg: the true mass
    motor_time_constant = 0.03   # s
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

import numpy as np

__all__ = ["PRESETS", "Vehicle", "VehicleError", "parse_vehicle", "preset", "vehicle_toml"]


class VehicleError(ValueError):
    """An invalid vehicle; the message names the key, the value and the rule."""


ThrustModel = Literal["linear", "battery-compensated"]
Actuators = Literal["ideal", "motors"]

# the firmware's X layout, motors M1..M4 (front right, back right, back left, front left): the
# sign of tau_x and tau_y in each motor's force (power_distribution_quadrotor.c)
ROLL_SIGNS = (-1.0, -1.0, 1.0, 1.0)
PITCH_SIGNS = (-1.0, 1.0, 1.0, -1.0)


@dataclass(frozen=True)
class Vehicle:
    """A vehicle (SI units unless a field says otherwise). Construction validates every field
    and raises :class:`VehicleError` naming it."""

    name: str = "custom"
    """what the reports call it"""
    actuators: Actuators = "ideal"
    """``ideal``: thrust and body rate applied as commanded (model (2)); ``motors``: a rigid body
    behind the adapter's body-rate loop, the mixer and four motors"""
    mass: float = 0.080
    """true mass [kg] (the law's ``m`` is the controller's estimate)"""
    inertia: tuple[float, float, float] = (1.4e-5, 1.4e-5, 2.2e-5)
    """principal inertia, body axes [kg m^2]"""
    arm_length: float = 0.046
    """distance from the centre to each motor [m] (X layout)"""
    rotor_directions: tuple[float, float, float, float] = (-1.0, 1.0, -1.0, 1.0)
    """sign of each motor's reaction torque about body z (up), M1..M4"""
    thrust_to_torque: float = 0.0069928948992470565
    """reaction torque per unit thrust [m]"""
    thrust_model: ThrustModel = "linear"
    """``linear``: thrust = thrust_max x PWM ratio; ``battery-compensated``: the firmware's
    compensation of a cubic voltage-to-thrust fit (``thrust_poly``) at ``battery_voltage``"""
    thrust_min: float = 0.0
    """per motor [N]: below it the compensation stops the motor (battery-compensated)"""
    thrust_max: float = 0.12
    """per motor [N]: the command's full scale (linear: the largest thrust too)"""
    thrust_poly: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """thrust [N] = c0 + c1 V + c2 V^2 + c3 V^3 of the motor voltage V [V]"""
    battery_voltage: float = 3.7
    """supply voltage [V] (battery-compensated)"""
    motor_time_constant: float = 0.0
    """first-order lag of each motor's thrust [s] (0: none)"""
    motor_effectiveness: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    """thrust each motor M1..M4 delivers per newton of its model [-] (0.8: a worn propeller or a
    weak motor the firmware does not know of)"""
    battery_thrust_scale: float = 1.0
    """thrust of every motor per newton of its model, from the battery [-] (0.85: a sagging
    battery below the voltage the compensation assumes)"""
    gyro_range: float = 2000.0
    """largest body rate the gyro measures, per axis [deg/s]; beyond it the reading clips"""
    rate_gain: float | tuple[float, float, float] = 200.0
    """gain of the body-rate loop that turns the law's omega into torque [1/s] (the adapter's
    ``kw``): one number for every body axis, or three (x, y, z: the adapter's ``kwx kwy kwz``)"""
    lead_motor_tau: float = 0.0
    """the motors' lag the rate loop's lead cancels [s] (the adapter's ``motorTau``; 0: no lead):
    ``(lead_motor_tau s + 1) / (lead_ratio lead_motor_tau s + 1)`` on the torque"""
    lead_ratio: float = 1.0
    """the lead's pole over its zero [-] (the adapter's ``leadRatio``; 1: no lead)"""
    stabilizer_rate: int = 1000
    """rate of the stabilizer loop: the simulation step and the motor updates [Hz]"""
    controller_rate: int = 500
    """rate of the controller [Hz] (divides the stabilizer rate)"""
    disturbance_envelope: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """the largest constant disturbance the vehicle must reject, per world axis [m/s^2]: a mass
    error, a sagging battery, wind (the law's ``b_max`` must be at least its largest component;
    ``hqsym tune`` holds it there, and ``generate --crazyflie-config`` refuses a configuration
    below the ``crazyflie`` preset's). 0: none declared"""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise VehicleError(f"vehicle name = {self.name!r}: must be a non-empty string")
        if self.actuators not in ("ideal", "motors"):
            raise VehicleError(f"vehicle actuators = {self.actuators!r}: 'ideal' or 'motors'")
        if self.thrust_model not in ("linear", "battery-compensated"):
            raise VehicleError(f"vehicle thrust_model = {self.thrust_model!r}: 'linear' or "
                               "'battery-compensated'")  # fmt: skip
        for name, lo, hi in (("mass", 1e-4, 1e4), ("arm_length", 1e-3, 10.0),
                             ("thrust_to_torque", 1e-5, 1.0), ("thrust_max", 1e-4, 1e4),
                             ("battery_voltage", 0.5, 100.0),
                             ("gyro_range", 1.0, 1e5)):  # fmt: skip
            _number(name, getattr(self, name), lo, hi)
        gains = self.rate_gain
        if isinstance(gains, (tuple, list)):
            if len(gains) != 3:
                raise VehicleError(f"vehicle rate_gain = {gains!r}: one number or three (x, y, z)")
            object.__setattr__(self, "rate_gain", tuple(_number(f"rate_gain[{i}]", g, 1.0, 1e4)
                                                        for i, g in enumerate(gains)))  # fmt: skip
        else:
            _number("rate_gain", gains, 1.0, 1e4)
        _number("thrust_min", self.thrust_min, 0.0, self.thrust_max)
        _number("motor_time_constant", self.motor_time_constant, 0.0, 10.0)
        _number("battery_thrust_scale", self.battery_thrust_scale, 0.1, 2.0)
        _number("lead_motor_tau", self.lead_motor_tau, 0.0, 0.2)
        _number("lead_ratio", self.lead_ratio, 0.1, 1.0)
        for name, n, lo, hi in (("inertia", 3, 1e-9, 1e4), ("rotor_directions", 4, -1.0, 1.0),
                                ("thrust_poly", 4, -1e4, 1e4),
                                ("motor_effectiveness", 4, 0.1, 2.0),
                                ("disturbance_envelope", 3, 0.0, 1e3)):  # fmt: skip
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)) or len(value) != n:
                raise VehicleError(f"vehicle {name} = {value!r}: must be {n} numbers")
            object.__setattr__(self, name, tuple(_number(f"{name}[{i}]", x, lo, hi)
                                                 for i, x in enumerate(value)))  # fmt: skip
        if self.rotor_directions not in ((-1.0, 1.0, -1.0, 1.0), (1.0, -1.0, 1.0, -1.0)):
            raise VehicleError(
                f"vehicle rotor_directions = {list(self.rotor_directions)}: an X quadrotor's "
                "rotors alternate, [-1, 1, -1, 1] (the Crazyflie's) or [1, -1, 1, -1]"
            )
        for name in ("stabilizer_rate", "controller_rate"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 100_000:
                raise VehicleError(f"vehicle {name} = {value!r}: an integer in [1, 100000] Hz")
        if self.stabilizer_rate % self.controller_rate:
            raise VehicleError(
                f"vehicle controller_rate = {self.controller_rate}: must divide stabilizer_rate "
                f"= {self.stabilizer_rate}"
            )
        if self.thrust_model == "battery-compensated":
            c = self.thrust_poly
            volts = np.linspace(0.0, self.battery_voltage, 201)
            slope = c[1] + 2 * c[2] * volts + 3 * c[3] * volts**2
            if c[3] == 0 or np.any(slope <= 0):
                raise VehicleError(
                    f"vehicle thrust_poly = {list(c)}: the thrust must rise with the voltage on "
                    f"[0, {self.battery_voltage:g}] V and be cubic (c3 != 0) for the "
                    "compensation to invert it"
                )
            if self.motor_thrust_limit <= self.thrust_min:
                raise VehicleError(
                    f"vehicle battery_voltage = {self.battery_voltage:g}: the motors give at "
                    f"most {self.motor_thrust_limit:.4g} N, not above thrust_min"
                )

    # ---- derived limits

    @property
    def rate_gains(self) -> tuple[float, float, float]:
        """The body-rate loop's gain per body axis x, y, z [1/s]."""
        g = self.rate_gain
        if isinstance(g, tuple):
            return (float(g[0]), float(g[1]), float(g[2]))
        return (float(g), float(g), float(g))

    @property
    def motor_thrust_limit(self) -> float:
        """The largest thrust one motor gives [N]: at full PWM, the battery's voltage on the
        cubic fit (battery-compensated) or ``thrust_max`` (linear)."""
        if self.thrust_model == "linear":
            return float(self.thrust_max)
        c, v = self.thrust_poly, self.battery_voltage
        return float(c[0] + c[1] * v + c[2] * v * v + c[3] * v**3)

    @property
    def max_collective_thrust(self) -> float:
        """The largest collective thrust the motors deliver with no torque [N] (inf: ideal)."""
        return math.inf if self.actuators == "ideal" else 4.0 * self.motor_thrust_limit

    @property
    def torque_limits(self) -> tuple[float, float, float]:
        """The largest torque about each body axis the motors produce [N m] (inf: ideal): full
        thrust on the two motors on one side of the axis and none on the other two, so
        ``2 arm f_max`` about x and y and ``2 thrust_to_torque f_max`` about z. The Crazyflie
        adapter clips its torque commands there (``tauMax``)."""
        if self.actuators == "ideal":
            return (math.inf, math.inf, math.inf)
        f = self.motor_thrust_limit
        xy = 2.0 * self.arm * f
        return (xy, xy, 2.0 * self.thrust_to_torque * f)

    @property
    def arm(self) -> float:
        """Each motor's ``|x|`` and ``|y|`` from the centre [m] (``arm_length / sqrt 2``)."""
        return 0.707106781 * self.arm_length

    def mixer(self) -> np.ndarray:
        """The 4x4 matrix from ``(T [N], tau [N m], body FLU)`` to each motor's force [N], before
        the cut at 0: the firmware's ``powerDistributionForceTorque``."""
        a, c = self.arm, self.thrust_to_torque
        return np.array([[0.25, ROLL_SIGNS[i] * 0.25 / a, PITCH_SIGNS[i] * 0.25 / a,
                          self.rotor_directions[i] * 0.25 / c] for i in range(4)])  # fmt: skip

    def allocation(self) -> np.ndarray:
        """The 4x4 matrix from the motors' thrusts [N] to ``(T [N], tau [N m], body FLU)``: the
        physics of the X layout (the inverse of :meth:`mixer`)."""
        a, c = self.arm, self.thrust_to_torque
        return np.array([[1.0] * 4, [a * s for s in ROLL_SIGNS], [a * s for s in PITCH_SIGNS],
                         [c * s for s in self.rotor_directions]])  # fmt: skip

    def c_fields(self) -> dict[str, Any]:
        """The fields of ``hqsym_vehicle_t`` (``c_runtime/tools/sim/hqsym_vehicle.h``), by name; the
        float32 ones computed as the firmware computes them."""
        f32 = np.float32
        arm_part = f32(0.25) / (f32(0.707106781) * f32(self.arm_length))
        return {
            "mass": float(self.mass),
            "J": [float(x) for x in self.inertia],
            "gravity": 9.81,
            "arm_part": float(arm_part),
            "thrust_to_torque_f": float(f32(self.thrust_to_torque)),
            "roll_sign": list(ROLL_SIGNS),
            "pitch_sign": list(PITCH_SIGNS),
            "yaw_sign": [float(x) for x in self.rotor_directions],
            "arm": float(self.arm),
            "thrust_to_torque": float(self.thrust_to_torque),
            "thrust_model": 0 if self.thrust_model == "linear" else 1,
            "thrust_max": float(f32(self.thrust_max)),
            "thrust_min": float(f32(self.thrust_min)),
            "poly": [float(f32(x)) for x in self.thrust_poly],
            "battery_voltage": float(f32(self.battery_voltage)),
            "motor_tau": float(self.motor_time_constant),
            "motor_scale": [float(e * self.battery_thrust_scale) for e in self.motor_effectiveness],
        }

    def describe(self) -> dict[str, Any]:
        """A JSON-able description (saved beside results)."""
        out = asdict(self)
        out["motor_thrust_limit"] = self.motor_thrust_limit
        return out


def vehicle_toml(vehicle: Vehicle) -> list[str]:
    """``vehicle`` as the lines of a ``[vehicle]`` TOML table (every field, so
    :func:`parse_vehicle` reads back the same vehicle whatever its preset)."""

    def value(x: Any) -> str:
        if isinstance(x, str):
            return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(x, (tuple, list)):
            return "[" + ", ".join(value(v) for v in x) + "]"
        return repr(x)

    return [
        "[vehicle]",
        *(f"{f.name} = {value(getattr(vehicle, f.name))}" for f in fields(vehicle)),
    ]


def _number(name: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise VehicleError(f"vehicle {name} = {value!r}: must be a number")
    try:
        out = float(value)
    except OverflowError:
        raise VehicleError(f"vehicle {name}: an integer of {len(str(value))} digits is not a "
                           "finite number") from None  # fmt: skip
    if not (math.isfinite(out) and lo <= out <= hi):
        raise VehicleError(f"vehicle {name} = {value!r}: must lie in [{lo:g}, {hi:g}]")
    return out


PAPER = Vehicle(name="paper", actuators="ideal", mass=0.080)
"""The paper's vehicle (Section VI): 80 g, ideal actuators."""

CRAZYFLIE = Vehicle(
    name="crazyflie",
    actuators="motors",
    mass=0.029,  # CF_MASS
    inertia=(16.571710e-6, 16.655602e-6, 29.261652e-6),  # controller_lee.c
    arm_length=0.046,  # ARM_LENGTH
    rotor_directions=(-1.0, 1.0, -1.0, 1.0),  # power_distribution_quadrotor.c's yaw signs
    thrust_to_torque=0.0069928948992470565,  # THRUST2TORQUE (2.1+ propellers)
    thrust_model="battery-compensated",  # CONFIG_ENABLE_THRUST_BAT_COMPENSATED
    thrust_min=0.012817578393224994,  # THRUST_MIN
    thrust_max=0.12,  # THRUST_MAX
    thrust_poly=(
        -0.02476537915958403,
        0.06523793527519485,
        -0.026792504967750107,
        0.006776789303971145,
    ),  # VMOTOR2THRUST0..3  # fmt: skip
    battery_voltage=3.7,  # motors.c: "3.7V mid-charge"
    motor_time_constant=0.0,
    gyro_range=2000.0,
    rate_gain=200.0,
    stabilizer_rate=1000,
    controller_rate=500,
    disturbance_envelope=(2.5, 2.5, 2.5),  # a 25 % mass error (decks, batteries) and wind
)
"""A Crazyflie 2.1+ with the firmware's motor chain (values from the firmware, see the module);
it declares a disturbance envelope of 2.5 m/s^2 per axis (a 25 % mass error: decks and batteries
included)."""

PRESETS: dict[str, Vehicle] = {"paper": PAPER, "crazyflie": CRAZYFLIE}
"""The shipped vehicles by name."""


def preset(name: str) -> Vehicle:
    """The shipped vehicle ``name`` (``paper`` or ``crazyflie``)."""
    if name not in PRESETS:
        raise VehicleError(f"vehicle preset {name!r}: unknown; one of {sorted(PRESETS)}")
    return PRESETS[name]


_FIELDS = {f.name for f in fields(Vehicle)}


def parse_vehicle(table: Any, where: str = "[vehicle]") -> Vehicle:
    """A :class:`Vehicle` from a parsed ``[vehicle]`` TOML table (or a preset's name):
    ``preset`` picks the starting point (default ``paper``), every other key overrides a field.
    Unknown keys, wrong types and broken rules raise :class:`VehicleError` naming the key."""
    if isinstance(table, str):
        return preset(table)
    if not isinstance(table, Mapping):
        raise VehicleError(f"{where}: must be a table or a preset name, got {table!r}")
    base_name = table.get("preset", "paper")
    if not isinstance(base_name, str):
        raise VehicleError(f"{where} preset = {base_name!r}: must be a preset name")
    base = preset(base_name)
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key == "preset":
            continue
        if key not in _FIELDS:
            raise VehicleError(f"{where} key {key!r}: unknown; known: preset, "
                               f"{', '.join(sorted(_FIELDS))}")  # fmt: skip
        if isinstance(value, list):
            value = tuple(value)
        values[key] = value
    if "name" not in values and values:
        values["name"] = f"{base.name} (modified)"
    try:
        return replace(base, **values)
    except VehicleError as exc:
        raise VehicleError(f"{where}: {exc}") from None
    except TypeError as exc:  # pragma: no cover - every key is a field
        raise VehicleError(f"{where}: {exc}") from None

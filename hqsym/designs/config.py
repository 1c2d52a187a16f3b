"""The one configuration schema (TOML) shared by every command.

Flat, case-sensitive top-level keys: the parameter names of :data:`hqsym.params.PARAM_NAMES`
(among them the boxes ``z_max``, ``b1_max`` and ``b_max``, the declared bound on ``|b_i|``, which
must be ``< K``), the runtime options of :class:`hqsym.step.RuntimeOptions` (limits, fallback); an
optional ``[reference]``
table with ``kind = "circle" | "hover" | "figure8"`` and that kind's fields. A partial file
overrides the defaults; integers are accepted for floats, booleans and strings are not (except the
documented string values ``kind`` and ``yaw = "phase"``). Unknown keys and malformed TOML are
errors naming the key. Example::

    kp = 3
    kv = 5.0
    b_max = 0.5

    [reference]
    kind = "circle"
    radius = 1.0
    rate = 0.349    # rad/s
    yaw = "phase"
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hqsym.symbolic.controller import ControllerSpec
from hqsym.symbolic.params import (
    MAX_ACCELERATION,
    MAX_JERK,
    MAX_POSITION,
    MAX_RATE,
    MAX_VELOCITY,
    OPTION_NAMES,
    Params,
    RuntimeOptions,
)
from hqsym.symbolic.position_law import PositionLaw, check_assumption4
from hqsym.symbolic.reference import Circle, Figure8, Hover, ReferenceSource

if TYPE_CHECKING:  # pragma: no cover
    from hqsym.designs.design import Design
    from hqsym.designs.vehicle import Vehicle

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found,unused-ignore]

__all__ = ["REFERENCE_FIELDS", "Config", "ConfigError", "load_config", "parse_config"]


class ConfigError(ValueError):
    """An invalid configuration; the message names the key, the value and the rule."""


_NUMBER = "number"
_VEC3 = "vec3"
_YAW = "yaw"

REFERENCE_FIELDS: dict[str, dict[str, str]] = {
    "circle": {
        "radius": _NUMBER,
        "rate": _NUMBER,
        "center": _VEC3,
        "phase0": _NUMBER,
        "yaw": _YAW,
        "yaw_rate": _NUMBER,
    },
    "hover": {"position": _VEC3, "yaw": _NUMBER, "yaw_rate": _NUMBER},
    "figure8": {
        "ax": _NUMBER,
        "ay": _NUMBER,
        "az": _NUMBER,
        "rate": _NUMBER,
        "center": _VEC3,
        "yaw": _YAW,
        "yaw_rate": _NUMBER,
    },
}
"""Fields of each ``[reference]`` kind and their types (see :mod:`hqsym.reference`)."""

_REFERENCE_CLASSES: dict[str, type[ReferenceSource]] = {
    "circle": Circle,
    "hover": Hover,
    "figure8": Figure8,
}


@dataclass(frozen=True)
class Config:
    """A validated configuration: parameters, the optional disturbance bound and reference."""

    params: Params = field(default_factory=Params)
    b_max: float | None = None
    reference: ReferenceSource | None = None
    options: RuntimeOptions = field(default_factory=RuntimeOptions)
    rate_gain: tuple[float, float, float] | None = None
    """``[rate_loop] kw``: the body-rate loop's gain per body axis [1/s] (the Crazyflie adapter's
    ``kwx kwy kwz`` and the simulator's rate loop; ``None``: the vehicle's ``rate_gain``)"""
    vehicle: Vehicle | None = None
    """``[vehicle]``: the vehicle the gains are for (:func:`hqsym.designs.vehicle.parse_vehicle`:
    a preset and the keys that differ); the Crazyflie adapter takes its mass, inertia, torque
    bounds and rate loop from it (``generate --crazyflie-config``)"""
    lead: tuple[float, float] = (0.0, 1.0)
    """``[rate_loop] motor_tau`` [s] and ``lead_ratio`` [-]: the rate loop's lead
    ``(motor_tau s + 1) / (lead_ratio motor_tau s + 1)`` (the adapter's ``motorTau
    leadRatio``); ``(0, 1)``: none"""


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(
            f"config key {key!r}: {value!r} is a {type(value).__name__}, expected a number"
        )
    try:
        out = float(value)
    except OverflowError:
        raise ConfigError(f"config key {key!r}: an integer of {len(str(value))} digits must be "
                          "finite as a float") from None  # fmt: skip
    if not math.isfinite(out):
        raise ConfigError(f"config key {key!r}: {value!r} must be finite")
    return out


def _check_reference_bounds(source: ReferenceSource) -> None:
    """Reject a reference the runtime would reject on every call: its position, velocity,
    acceleration, jerk and rate, sampled at 601 instants over 60 s, must stay within the runtime's
    bounds (``hqsym_runtime.h``)."""
    limits = (("pd", 0, MAX_POSITION, "m"), ("vd", 3, MAX_VELOCITY, "m/s"),
              ("ad", 6, MAX_ACCELERATION, "m/s^2"), ("jd", 9, MAX_JERK, "m/s^3"),
              ("wd", 16, MAX_RATE, "rad/s"))  # fmt: skip
    with np.errstate(all="ignore"):
        for t in np.linspace(0.0, 60.0, 601):
            v = source.at(float(t)).vector()
            for name, i, bound, unit in limits:
                worst = float(np.max(np.abs(v[i : i + 3])))
                if not worst <= bound:
                    raise ConfigError(
                        f"config key 'reference': |{name}| reaches {worst:.3g} {unit} at t = "
                        f"{t:g} s, beyond the runtime's bound {bound:g} {unit} (every call "
                        "would be rejected)"
                    )


def _typed(key: str, kind: str, value: Any) -> Any:
    if kind == _VEC3:
        if not isinstance(value, list) or len(value) != 3:
            raise ConfigError(f"config key {key!r}: {value!r} must be an array of 3 numbers")
        return [_number(f"{key}[{i}]", v) for i, v in enumerate(value)]
    if kind == _YAW and isinstance(value, str):
        if value != "phase":
            raise ConfigError(f"config key {key!r}: {value!r} must be a number [rad] or 'phase'")
        return value
    return _number(key, value)


def _reference(table: Any) -> ReferenceSource:
    if not isinstance(table, dict):
        raise ConfigError(f"config key 'reference': must be a table, got {table!r}")
    if "kind" not in table:
        raise ConfigError(
            f"config key 'reference.kind': missing; one of {sorted(REFERENCE_FIELDS)}"
        )
    kind = table["kind"]
    if not isinstance(kind, str) or kind not in REFERENCE_FIELDS:
        raise ConfigError(
            f"config key 'reference.kind': {kind!r} must be one of {sorted(REFERENCE_FIELDS)}"
        )
    schema = REFERENCE_FIELDS[kind]
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key == "kind":
            continue
        if key not in schema:
            raise ConfigError(
                f"config key 'reference.{key}': unknown for kind {kind!r}; known: {sorted(schema)}"
            )
        kwargs[key] = _typed(f"reference.{key}", schema[key], value)
    try:
        source = _REFERENCE_CLASSES[kind](**kwargs)
        _check_reference_bounds(source)
        return source
    except ConfigError:
        raise
    except OverflowError:
        raise ConfigError("config key 'reference': its values overflow (a field far too large "
                          "for the runtime's bounds)") from None  # fmt: skip
    except (ValueError, FloatingPointError) as exc:
        raise ConfigError(f"config key 'reference': {exc}") from None


def parse_config(
    data: Mapping[str, Any], law: PositionLaw | None = None, design: Design | None = None
) -> Config:
    """Validate a parsed TOML mapping into a :class:`Config` (raises :class:`ConfigError`).

    The parameter keys are ``design``'s (default: the paper's design; the law's own parameters
    are keys too) and start from its defaults. Checks every rule of the design (``b_max < K``, the
    boxes ``z_max``, ``b1_max`` against ``b_max``) and
    Assumption 4 for the design's law (or ``law``), with ``max|ad|`` of the reference when one is
    given. A ``[design]`` table is the design file's and is ignored here.
    """
    from hqsym.designs.design import Design, default_design

    if design is None:
        design = Design(spec=ControllerSpec(law=law)) if law is not None else default_design()
    law = design.law
    names = design.param_names
    values: dict[str, float] = {}
    options: dict[str, float] = {}
    b_max: float | None = None
    reference: ReferenceSource | None = None
    rate_gain: tuple[float, float, float] | None = None
    lead = (0.0, 1.0)
    vehicle = None
    for key, value in data.items():
        if key == "design":
            continue
        if key in names:
            values[key] = _number(key, value)
        elif key in OPTION_NAMES:
            options[key] = _number(key, value)
        elif key == "reference":
            reference = _reference(value)
        elif key == "rate_loop":
            rate_gain, lead = _rate_loop(value)
        elif key == "vehicle":
            from hqsym.designs.vehicle import VehicleError, parse_vehicle

            try:
                vehicle = parse_vehicle(value, "config [vehicle]")
            except VehicleError as exc:
                raise ConfigError(str(exc)) from None
        else:
            raise ConfigError(
                f"config key {key!r}: unknown; known keys are {', '.join(names)}, "
                f"{', '.join(OPTION_NAMES)}, [reference], [rate_loop] and [vehicle]"
            )
    try:
        params = design.params(**values)
        check_assumption4(params, law)
        if reference is not None:
            check_assumption4(params, law, reference)
        b_max = values.get("b_max")
        runtime_options = RuntimeOptions(**options)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return Config(params, b_max, reference, runtime_options, rate_gain, vehicle, lead)


RATE_GAIN_MAX = 500.0
"""The largest body-rate loop gain [1/s]: ``kw dt <= 1`` at 500 Hz (the adapter's
``HQSYM_CF_KW_MAX``)."""


MOTOR_TAU_MAX = 0.2
"""The largest motor time constant the rate loop's lead takes [s] (``HQSYM_CF_MOTOR_TAU_MAX``)."""
LEAD_RATIO_MIN = 0.1
"""The smallest lead ratio [-] (``HQSYM_CF_LEAD_RATIO_MIN``: a high-frequency gain <= 10)."""


def _rate_loop(
    table: Any,
) -> tuple[tuple[float, float, float] | None, tuple[float, float]]:
    """``[rate_loop]``: ``kw``, one number or three (x, y, z body axes), each in (0, 500] 1/s;
    ``motor_tau`` in [0, 0.2] s and ``lead_ratio`` in [0.1, 1], the lead that cancels the
    motors' lag (both or neither)."""
    if not isinstance(table, Mapping):
        raise ConfigError("config key 'rate_loop': must be a table ([rate_loop] kw = ...)")
    for key in table:
        if key not in ("kw", "motor_tau", "lead_ratio"):
            raise ConfigError(f"config key 'rate_loop.{key}': unknown; known: kw, motor_tau, "
                              "lead_ratio")  # fmt: skip
    if ("motor_tau" in table) != ("lead_ratio" in table):
        raise ConfigError("config key 'rate_loop': motor_tau and lead_ratio go together")
    lead = (0.0, 1.0)
    if "motor_tau" in table:
        tau = _number("rate_loop.motor_tau", table["motor_tau"])
        ratio = _number("rate_loop.lead_ratio", table["lead_ratio"])
        if not 0.0 <= tau <= MOTOR_TAU_MAX:
            raise ConfigError(f"config key 'rate_loop.motor_tau': {tau!r} must lie in [0, "
                              f"{MOTOR_TAU_MAX:g}] s")  # fmt: skip
        if not LEAD_RATIO_MIN <= ratio <= 1.0:
            raise ConfigError(f"config key 'rate_loop.lead_ratio': {ratio!r} must lie in "
                              f"[{LEAD_RATIO_MIN:g}, 1]")  # fmt: skip
        lead = (tau, ratio)
    if "kw" not in table:
        if "motor_tau" in table:
            return None, lead
        raise ConfigError("config key 'rate_loop.kw': missing")
    raw = table["kw"]
    values = raw if isinstance(raw, list) else [raw]
    if len(values) not in (1, 3):
        raise ConfigError(f"config key 'rate_loop.kw': {raw!r}: one number or three (x, y, z)")
    gains = [_number("rate_loop.kw", v) for v in values]
    for g in gains:
        if not 0.0 < g <= RATE_GAIN_MAX:
            raise ConfigError(f"config key 'rate_loop.kw': {g!r} must lie in (0, "
                              f"{RATE_GAIN_MAX:g}] 1/s (kw dt <= 1 at 500 Hz)")  # fmt: skip
    if len(gains) == 1:
        gains *= 3
    return (gains[0], gains[1], gains[2]), lead


def load_config(
    path: str | Path | None, law: PositionLaw | None = None, design: Design | None = None
) -> Config:
    """Read and validate a TOML file; ``None`` gives the design's defaults (still validated)."""
    if path is None:
        return parse_config({}, law, design)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"config file {str(path)!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8-sig"))  # a byte-order mark is accepted
    except (ValueError, UnicodeDecodeError) as exc:  # TOMLDecodeError, 4,300-digit ints
        raise ConfigError(f"config file {str(path)!r}: malformed TOML: "
                          f"{' '.join(str(exc).split())}") from None  # fmt: skip
    except RecursionError:
        raise ConfigError(f"config file {str(path)!r}: nested too deeply") from None
    return parse_config(data, law, design)

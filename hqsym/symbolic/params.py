"""Controller and model parameters: a validated, typed object and its runtime vector layout.

The parameter vector is a runtime input of every generated function, so firmware retunes the gains
without regenerating code. Its order is :data:`PARAM_NAMES` and never changes within an ABI version.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = [
    "PARAM_NAMES",
    "PARAM_UNITS",
    "Parameter",
    "Params",
    "MAX_HOLD_TIME",
    "OPTION_NAMES",
    "RuntimeOptions",
    "SymbolicParams",
]


MIN_PARAM = 1.0e-6
"""Lower bound on every parameter (``HQSYM_MIN_PARAM`` of the C runtime)."""
MAX_PARAM = 1.0e4
"""Upper bound on every parameter (``HQSYM_MAX_PARAM`` of the C runtime)."""
MAX_HOLD_TIME = 10.0
"""Upper bound on ``hold_time`` and ``stale_time`` [s] (``HQSYM_MAX_HOLD_TIME``)."""
MAX_STATE = 1.0e6
"""Bound on ``|z_i|`` and ``|b1_i|`` [m/s^2] (``HQSYM_MAX_STATE``): the runtime clips the state
there when no box is set, so it never commits a state it would itself reject."""
BOXES: tuple[str, ...] = ("z_max", "b1_max", "b_max")
"""The parameters that may be 0 (a box switched off, no declared disturbance)."""

# the runtime's accepted inputs (``HQSYM_<name>`` of the C runtime; hqsym.step re-exports them)
QUAT_NORM_TOL = 0.1
"""Largest accepted ``| |q| - 1 |`` of a measured or desired quaternion."""
DT_MAX = 1.0
"""Largest accepted time step [s]."""
MAX_POSITION = 1.0e5
"""Bound on each component of ``pd`` and ``p`` [m]."""
MAX_VELOCITY = 1.0e3
"""Bound on each component of ``vd`` and ``v`` [m/s]."""
MAX_ACCELERATION = 1.0e3
"""Bound on each component of ``ad`` [m/s^2]."""
MAX_JERK = 1.0e4
"""Bound on each component of ``jd`` [m/s^3]."""
MAX_RATE = 1.0e3
"""Bound on each component of ``wd`` [rad/s]."""


@dataclass(frozen=True)
class Params:
    """Model and gains of the hybrid controller (SI units; defaults of docs/studies.md).

    Construction validates every field: the gains must be finite, positive and within
    ``[MIN_PARAM, MAX_PARAM]``, ``delta`` must lie in ``(0, 1)``, the boxes ``z_max`` and
    ``b1_max`` in ``[0, MAX_STATE]`` and ``b_max`` in ``[0, MAX_PARAM]``; a violation raises
    :class:`ValueError` naming the parameter, the value and the rule. The rules that relate
    parameters (Assumptions 3 and 4, the boxes against ``b_max``) are the design's
    (:meth:`hqsym.design.Design.check_params`, generated into C as ``<prefix>_params_valid``).
    """

    m: float = 0.080
    """vehicle mass [kg]"""
    g: float = 9.81
    """gravity [m/s^2] (acts along +e3, e3 down)"""
    kp: float = 3.0
    """position gain of the saturated PD [1/s^2]"""
    kv: float = 5.0
    """velocity gain of the saturated PD [1/s]"""
    L: float = 1.0
    """saturation level of ubar0 per axis [m/s^2]"""
    kV0: float = 0.01
    """weight of the position Lyapunov function in V [-]"""
    kz: float = 0.3
    """integral gain [1/s]"""
    kq: float = 3.0
    """attitude gain [1/s]"""
    kb1: float = 1.0
    """bias-estimator gain [-]"""
    k: float = 1.0
    """weight of the attitude term 2k(1 - h eta1) in V [-]"""
    K: float = 1.0
    """saturation level of the integral action per axis [m/s^2] (|b_i| < K, Assumption 3)"""
    delta: float = 0.5
    """hysteresis width of the jump set, h eta1 <= -delta, in (0, 1) [-]"""
    z_max: float = 3.0
    """box of the integrator, |z_i| <= z_max [m/s^2], by projection of z' in the law and clipping
    after the Euler step (0 = off). Rule: 0 or Sat_K(z_max) > b_max. At 3 K, tanh 3 = 0.995: almost
    all of Assumption 3 is admitted, and z cannot wind up during a recovery."""
    b1_max: float = 10.0
    """box of the disturbance estimate, |b1_i| <= b1_max [m/s^2], projected like z (0 = off).
    Rule: 0 or b1_max > b_max."""
    b_max: float = 0.5
    """declared bound on the disturbance, |b_i| <= b_max [m/s^2]; Assumption 3 needs b_max < K.
    The law does not read it: the rules of z_max and b1_max do."""
    extra: tuple[tuple[str, float], ...] = ()
    """values of a design's own parameters (:class:`Parameter`), in the design's order; a mapping
    is accepted too. Their bounds are the design's rule (``Design.check_params``)."""

    def __post_init__(self) -> None:
        extra = self.extra
        items = list(extra.items()) if isinstance(extra, Mapping) else list(extra)
        clean: list[tuple[str, float]] = []
        for item in items:
            if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)):
                raise ValueError(f"parameter extra: {item!r} is not a (name, value) pair")
            name, value = item
            if name in PARAM_NAMES or any(n == name for n, _ in clean):
                raise ValueError(f"parameter {name} given twice")
            clean.append((name, _real(name, value)))
        object.__setattr__(self, "extra", tuple(clean))
        for f in fields(self):
            if f.name == "extra":
                continue
            value = getattr(self, f.name)
            value = _real(f.name, value)
            object.__setattr__(self, f.name, value)
            if f.name in BOXES:
                lo, hi = param_bounds(f.name)
                if not lo <= value <= hi:
                    raise ValueError(f"parameter {f.name} = {value!r}: must lie in [0, {hi:g}]")
                continue
            if value <= 0.0:
                raise ValueError(f"parameter {f.name} = {value!r}: must be > 0")
            if not MIN_PARAM <= value <= MAX_PARAM:
                raise ValueError(
                    f"parameter {f.name} = {value!r}: must lie in [{MIN_PARAM:g}, {MAX_PARAM:g}] "
                    "(the runtime's bounds that keep every intermediate finite in float32)"
                )
        if not self.delta < 1.0:
            raise ValueError(f"parameter delta = {self.delta!r}: must lie in (0, 1)")

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the runtime vector: :data:`PARAM_NAMES`, then the extra parameters."""
        return PARAM_NAMES + tuple(n for n, _ in self.extra)

    def to_vector(self) -> np.ndarray:
        """The runtime parameter vector: :data:`PARAM_NAMES` order, then the extra parameters."""
        return np.array(
            [getattr(self, n) for n in PARAM_NAMES] + [v for _, v in self.extra], dtype=float
        )

    def as_dict(self) -> dict[str, float]:
        """Name to value, the extra parameters included."""
        out = {n: float(getattr(self, n)) for n in PARAM_NAMES}
        out.update(dict(self.extra))
        return out

    def __getattr__(self, name: str) -> float:
        # only reached for names that are not fields: the extra parameters
        for n, v in object.__getattribute__(self, "extra"):
            if n == name:
                return float(v)
        raise AttributeError(f"no parameter named {name!r}")

    def replace(self, **values: Any) -> Params:
        """A copy with some values changed (paper or extra parameters; validates)."""
        base = self.as_dict()
        unknown = sorted(set(values) - set(base))
        if unknown:
            raise ValueError(f"unknown parameter {unknown[0]!r}: expected one of {tuple(base)}")
        base.update(values)
        return Params.from_mapping(base, extra_names=tuple(n for n, _ in self.extra))

    @classmethod
    def from_vector(cls, p: Any, extra_names: tuple[str, ...] = ()) -> Params:
        """Inverse of :meth:`to_vector` (validates); ``extra_names`` name the entries after
        ``delta``."""
        arr = np.asarray(p, dtype=float).reshape(-1)
        names = PARAM_NAMES + tuple(extra_names)
        if arr.size != len(names):
            raise ValueError(f"parameter vector has {arr.size} entries, expected {len(names)}")
        return cls.from_mapping(dict(zip(names, arr.tolist(), strict=True)), extra_names)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], extra_names: tuple[str, ...] = ()) -> Params:
        """Defaults overridden by ``values``; unknown names raise :class:`ValueError`. Names in
        ``extra_names`` are the design's own parameters (each must then be given)."""
        unknown = sorted(set(values) - set(PARAM_NAMES) - set(extra_names))
        if unknown:
            known = PARAM_NAMES + tuple(extra_names)
            raise ValueError(f"unknown parameter {unknown[0]!r}: expected one of {known}")
        missing = [n for n in extra_names if n not in values]
        if missing:
            raise ValueError(f"parameter {missing[0]} missing (a parameter of the design)")
        paper = {n: v for n, v in values.items() if n in PARAM_NAMES}
        return cls(**paper, extra=tuple((n, values[n]) for n in extra_names))


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Params) if f.name != "extra")
"""Order of the runtime parameter vector (``params[0] = m`` ... ``params[11] = delta``, then
``z_max``, ``b1_max``, ``b_max``)."""
GAIN_NAMES: tuple[str, ...] = tuple(n for n in PARAM_NAMES if n not in BOXES)
"""The parameters bounded by ``[MIN_PARAM, MAX_PARAM]`` (all but the boxes and ``b_max``)."""


def param_bounds(name: str) -> tuple[float, float]:
    """``[lower, upper]`` of one of the paper's parameters (a rule of ``<prefix>_params_valid``
    too): ``[MIN_PARAM, MAX_PARAM]`` for the gains, ``[0, MAX_STATE]`` for the boxes and
    ``[0, MAX_PARAM]`` for ``b_max``."""
    if name in ("z_max", "b1_max"):
        return 0.0, MAX_STATE
    if name == "b_max":
        return 0.0, MAX_PARAM
    return MIN_PARAM, MAX_PARAM


def _show(value: Any) -> str:
    """``repr(value)``, shortened for integers too long to read."""
    text = repr(value)
    if isinstance(value, (int, np.integer)) and len(text) > 24:
        return f"{text[:12]}...({len(text)} digits)"
    return text


def _real(name: str, value: Any) -> float:
    """``value`` as a finite float (numpy scalars accepted), else :class:`ValueError`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.floating, np.integer)
    ):
        raise ValueError(
            f"parameter {name} = {value!r}: must be a real number, not {type(value).__name__}"
        )
    try:
        out = float(value)
    except OverflowError:
        raise ValueError(f"parameter {name} = {_show(value)}: must be finite") from None
    if not math.isfinite(out):
        raise ValueError(f"parameter {name} = {value!r}: must be finite")
    return out


PARAM_DOCS: dict[str, str] = {
    "m": "vehicle mass",
    "g": "gravity, along +e3 (down)",
    "kp": "position gain of the saturated PD",
    "kv": "velocity gain of the saturated PD",
    "L": "saturation of ubar0 per axis",
    "kV0": "weight of the position Lyapunov function",
    "kz": "integral gain",
    "kq": "attitude gain",
    "kb1": "bias-estimator gain",
    "k": "weight of the attitude term of V",
    "K": "saturation of the integral action per axis",
    "delta": "hysteresis of the jump set, in (0, 1)",
    "z_max": "integrator box |z_i| <= z_max (projection; 0 = off), 0 or Sat_K(z_max) > b_max",
    "b1_max": "box |b1_i| <= b1_max of the estimate (projection; 0 = off), 0 or > b_max",
    "b_max": "declared disturbance bound |b_i| <= b_max, < K (Assumption 3; read by the rules)",
}
"""One-line description of each paper parameter (the C struct's field comments)."""

PARAM_UNITS: dict[str, str] = {
    "m": "kg",
    "g": "m/s^2",
    "kp": "1/s^2",
    "kv": "1/s",
    "L": "m/s^2",
    "kV0": "-",
    "kz": "1/s",
    "kq": "1/s",
    "kb1": "-",
    "k": "-",
    "K": "m/s^2",
    "delta": "-",
    "z_max": "m/s^2",
    "b1_max": "m/s^2",
    "b_max": "m/s^2",
}


@dataclass(frozen=True)
class Parameter:
    """A parameter of a design's own (a position law's extra gain): it extends the runtime
    parameter vector, the C parameter struct and the TOML schema, and is retuned at run time like
    the paper's gains. Valid values lie in ``[lower, upper]`` (checked in Python and, by generated
    code, in C)."""

    name: str
    """C identifier, distinct from the paper's parameters and the runtime options"""
    default: float
    lower: float
    upper: float
    unit: str = "-"
    doc: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _C_IDENT.fullmatch(self.name):
            raise ValueError(f"parameter name {self.name!r}: not a C identifier")
        if self.name in PARAM_NAMES or self.name in RESERVED_NAMES:
            raise ValueError(f"parameter name {self.name!r}: taken by hqsym's own parameters")
        for what in ("default", "lower", "upper"):
            v = _real(f"{self.name}.{what}", getattr(self, what))
            if abs(v) > MAX_PARAM:
                raise ValueError(
                    f"parameter {self.name}: {what} = {v!r} must lie in [-{MAX_PARAM:g}, "
                    f"{MAX_PARAM:g}] (the runtime keeps every intermediate finite in float32)"
                )
            object.__setattr__(self, what, v)
        if not self.lower <= self.default <= self.upper:
            raise ValueError(
                f"parameter {self.name}: default {self.default!r} must lie in "
                f"[{self.lower!r}, {self.upper!r}]"
            )
        if not isinstance(self.unit, str) or "*/" in self.unit or "\n" in self.unit:
            raise ValueError(f"parameter {self.name}: unit {self.unit!r} must be a short string")

    def check(self, value: float) -> None:
        """Raise :class:`ValueError` unless ``lower <= value <= upper``."""
        if not self.lower <= value <= self.upper:
            raise ValueError(
                f"parameter {self.name} = {value!r}: must lie in [{self.lower!r}, {self.upper!r}]"
            )


_C_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
RESERVED_NAMES: frozenset[str] = frozenset(
    {"thrust_max", "rate_max", "hold_time", "fallback_thrust_ratio", "extra", "names", "replace"}
)
"""Names a design's own parameter may not take (runtime options, :class:`Params` attributes)."""


def disturbance_rules(P: Any, sat: Any) -> list[tuple[str, Any]]:
    """The rules of the declared disturbance bound and the boxes, as ``(text, condition)`` for
    ``P`` symbolic (CasADi) and ``sat`` the design's integral saturation: the one formula that
    ``Design.check_params``, :func:`hqsym.design.check_disturbance_bound` and the generated C
    evaluate."""
    import casadi as ca

    return [
        ("b_max < K (Assumption 3: |b_i| <= b_max < K)", P.b_max < P.K),
        (
            f"z_max = 0 or (Sat_K(z_max) > b_max and z_max <= {MAX_STATE:g})",
            ca.logic_or(
                P.z_max == 0, ca.logic_and(sat.sat(P.z_max, P.K) > P.b_max, P.z_max <= MAX_STATE)
            ),
        ),  # fmt: skip
        (
            f"b1_max = 0 or (b1_max > b_max and b1_max <= {MAX_STATE:g})",
            ca.logic_or(P.b1_max == 0, ca.logic_and(P.b1_max > P.b_max, P.b1_max <= MAX_STATE)),
        ),
    ]


@dataclass(frozen=True)
class RuntimeOptions:
    """Runtime options beyond the law's gains (``hqsym_params_t`` tail); 0 disables a limit."""

    thrust_max: float = 0.0
    """thrust limit [N] (voids the certificate when active)"""
    rate_max: float = 0.0
    """per-axis body-rate limit [rad/s] (voids the certificate when active)"""
    stale_time: float = 0.0
    """a measurement repeated bit for bit for this long is a stuck sensor: ``ERR_STALE`` [s]
    (0 = off, the default: a noise-free simulation at rest repeats legitimately)"""
    hold_time: float = 0.1
    """time a rejected call holds the last accepted command [s]"""
    fallback_thrust_ratio: float = 0.9
    """level-fallback thrust / (m g) [-]"""

    def __post_init__(self) -> None:
        for name, hi in (("thrust_max", MAX_PARAM), ("rate_max", MAX_PARAM),
                         ("stale_time", MAX_HOLD_TIME), ("hold_time", MAX_HOLD_TIME),
                         ("fallback_thrust_ratio", 2.0)):  # fmt: skip
            raw = getattr(self, name)
            try:
                v = _real(name, raw)
            except ValueError as exc:
                raise ValueError(str(exc).replace("parameter ", "runtime option ", 1)) from None
            if not 0 <= v <= hi:
                raise ValueError(f"runtime option {name} = {raw!r}: must lie in [0, {hi:g}]")
            object.__setattr__(self, name, v)


OPTION_NAMES: tuple[str, ...] = tuple(f.name for f in fields(RuntimeOptions))
"""Runtime options in ``hqsym_params_t`` order (after the law's parameters)."""


class SymbolicParams:
    """Named view of a parameter vector: ``P.kp`` is ``p[names.index("kp")]``.

    ``names`` defaults to :data:`PARAM_NAMES`; a design with parameters of its own passes its
    full list. ``p`` is a CasADi SX/MX vector (or anything indexable with ``numel``)."""

    def __init__(self, p: Any, names: tuple[str, ...] = PARAM_NAMES) -> None:
        if p.numel() != len(names):
            raise ValueError(f"parameter vector has {p.numel()} entries, expected {len(names)}")
        self.vector = p
        self.names = tuple(names)
        for i, name in enumerate(self.names):
            setattr(self, name, p[i])

    def __getattr__(self, name: str) -> Any:  # only reached for a name that is not a parameter
        raise AttributeError(f"no parameter named {name!r}; names are {self.names}")

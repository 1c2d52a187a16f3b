"""Controller and model parameters: a validated, typed object and its runtime vector layout.

The parameter vector is a runtime input of every generated function, so firmware retunes the gains
without regenerating code. Its order is :data:`PARAM_NAMES` and never changes within an ABI version.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - imported for annotations only
    from hqsym.position_law import PositionLaw
    from hqsym.reference import ReferenceSource

__all__ = [
    "PARAM_NAMES",
    "PARAM_UNITS",
    "Params",
    "check_assumption4",
    "check_disturbance_bound",
    "SymbolicParams",
]


MIN_PARAM = 1.0e-6
"""Lower bound on every parameter (``HQSYM_MIN_PARAM`` of the C runtime)."""
MAX_PARAM = 1.0e4
"""Upper bound on every parameter (``HQSYM_MAX_PARAM`` of the C runtime)."""


@dataclass(frozen=True)
class Params:
    """Model and gains of the hybrid controller (SI units; defaults of notes section 8).

    Construction validates every field: all must be finite, positive and within
    ``[MIN_PARAM, MAX_PARAM]``, and ``delta`` must lie in ``(0, 1)``; a violation raises
    :class:`ValueError` naming the parameter, the value and the rule. The position-law part
    of Assumption 4 is checked by :func:`check_assumption4`.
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

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise ValueError(
                    f"parameter {f.name} = {value!r}: must be a real number, "
                    f"not {type(value).__name__}"
                )
            value = float(value)
            object.__setattr__(self, f.name, value)
            if not math.isfinite(value):
                raise ValueError(f"parameter {f.name} = {value!r}: must be finite")
            if value <= 0.0:
                raise ValueError(f"parameter {f.name} = {value!r}: must be > 0")
            if not MIN_PARAM <= value <= MAX_PARAM:
                raise ValueError(
                    f"parameter {f.name} = {value!r}: must lie in [{MIN_PARAM:g}, {MAX_PARAM:g}] "
                    "(the runtime's bounds that keep every intermediate finite in float32)"
                )
        if not self.delta < 1.0:
            raise ValueError(f"parameter delta = {self.delta!r}: must lie in (0, 1)")

    def to_vector(self) -> np.ndarray:
        """The runtime parameter vector, in the order of :data:`PARAM_NAMES`."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=float)

    def as_dict(self) -> dict[str, float]:
        """Field name to value."""
        return asdict(self)

    @classmethod
    def from_vector(cls, p: Any) -> Params:
        """Inverse of :meth:`to_vector` (validates)."""
        arr = np.asarray(p, dtype=float).reshape(-1)
        if arr.size != len(PARAM_NAMES):
            raise ValueError(
                f"parameter vector has {arr.size} entries, expected {len(PARAM_NAMES)}"
            )
        return cls(**{n: float(v) for n, v in zip(PARAM_NAMES, arr, strict=True)})

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Params:
        """Defaults overridden by ``values``; unknown names raise :class:`ValueError`."""
        unknown = sorted(set(values) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(f"unknown parameter {unknown[0]!r}: expected one of {PARAM_NAMES}")
        return cls(**dict(values))


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Params))
"""Order of the runtime parameter vector (``params[0] = m`` ... ``params[11] = delta``)."""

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
}


def check_assumption4(
    params: Params, law: PositionLaw, reference: ReferenceSource | None = None
) -> float:
    """Check the sufficient condition for Assumption 4 (thrust never zero) and return its margin.

    Reference-free part: ``sup|ubar0| + sqrt(3) K < g``; with a reference, ``+ max|ad|`` too
    (notes section 3). Returns ``g - (sup|ubar0| + sqrt(3) K [+ max|ad|])`` > 0; raises
    :class:`ValueError` naming the terms when it fails.
    """
    ubar_sup = law.ubar0_sup(params)
    total = ubar_sup + math.sqrt(3.0) * params.K
    what = f"sup|ubar0| + sqrt(3) K = {ubar_sup:.6g} + {math.sqrt(3.0) * params.K:.6g}"
    if reference is not None:
        ad_max = reference.bounds().ad_max
        total += ad_max
        what += f" + max|ad| = ... + {ad_max:.6g}"
    if not total < params.g:
        raise ValueError(
            f"Assumption 4 violated: {what} = {total:.6g} must be < g = {params.g:.6g} "
            f"(law {law.name}: lower L, K or the reference's acceleration)"
        )
    return params.g - total


def check_disturbance_bound(params: Params, b_max: float) -> None:
    """Check a declared disturbance bound ``b_max`` on ``|b_i|`` against Assumption 3 (``< K``)."""
    if isinstance(b_max, bool) or not isinstance(b_max, (int, float)):
        raise ValueError(f"b_max = {b_max!r}: must be a real number")
    if not math.isfinite(b_max) or b_max < 0:
        raise ValueError(f"b_max = {b_max!r}: must be finite and >= 0")
    if not b_max < params.K:
        raise ValueError(f"b_max = {b_max!r}: must be < K = {params.K!r} (Assumption 3, |b_i| < K)")


class SymbolicParams:
    """Named view of a symbolic parameter vector: ``P.kp`` is ``p[PARAM_NAMES.index("kp")]``."""

    def __init__(self, p: Any) -> None:
        if p.numel() != len(PARAM_NAMES):
            raise ValueError(
                f"parameter vector has {p.numel()} entries, expected {len(PARAM_NAMES)}"
            )
        self.vector = p
        for i, name in enumerate(PARAM_NAMES):
            setattr(self, name, p[i])

    def __getattr__(self, name: str) -> Any:  # pragma: no cover - only reached on a typo
        raise AttributeError(f"no parameter named {name!r}; names are {PARAM_NAMES}")

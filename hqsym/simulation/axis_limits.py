"""Axis limits of the figures, computed from the data they show (unit-tested against it).

* :func:`log_limits`: a log axis from below the smallest positive value to above the largest
  (whole decades), so no curve is clipped at a fixed floor;
* :func:`recovery_limits`: an altitude axis over the flights that recover, the flights that fall
  far (end away from the setpoint) named to be annotated instead of squashing the others;
* :func:`rate_limits`: a symmetric body-rate axis scaled to the peak, the gyro's range drawn only
  when it lies within view;
* :func:`headroom_limits`: a linear axis whose top share is free of data and guide lines (where a
  legend goes).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "RateAxis",
    "RecoveryAxis",
    "headroom_limits",
    "log_limits",
    "rate_limits",
    "recovery_limits",
]


def _finite(values: Iterable[np.ndarray | Sequence[float]]) -> np.ndarray:
    arrays = [np.asarray(v, dtype=float).ravel() for v in values]
    flat = np.concatenate(arrays) if arrays else np.zeros(0)
    return flat[np.isfinite(flat)]


def log_limits(
    series: Iterable[np.ndarray | Sequence[float]],
    marks: Sequence[float] = (),
    default: tuple[float, float] = (1e-4, 1.0),
) -> tuple[float, float]:
    """``(low, high)`` of a log axis showing every positive finite value of ``series`` and the
    guide lines ``marks``: ``low`` the power of ten at or below the smallest (a tenth below when
    it is a power of ten itself), ``high`` the power of ten above the largest. ``default`` when
    there is no positive value."""
    values = _finite(series)
    values = np.concatenate([values[values > 0], [m for m in marks if m > 0]])
    if values.size == 0:
        return default
    lo = 10.0 ** math.floor(math.log10(float(values.min())))
    if lo >= float(values.min()):
        lo /= 10.0
    hi = 10.0 ** (math.floor(math.log10(float(values.max()))) + 1)
    return lo, hi


@dataclass(frozen=True)
class RecoveryAxis:
    """The altitude axis of a recovery panel (:func:`recovery_limits`)."""

    low: float
    """lower limit [m]"""
    high: float
    """upper limit [m]"""
    fallen: dict[str, float]
    """the flights left off scale: name -> their lowest altitude [m]"""


def recovery_limits(
    traces: Mapping[str, np.ndarray | Sequence[float]],
    setpoint: float,
    recovered_within: float = 0.5,
    pad: float = 0.1,
) -> RecoveryAxis:
    """The altitude axis of ``traces`` (name -> altitude [m]): the range of the flights whose last
    value is within ``recovered_within`` [m] of ``setpoint`` (and the setpoint), widened by ``pad``
    of that range (at least 0.05 m) each side; every other flight whose values leave that range is
    ``fallen`` (with its lowest finite altitude, NaN when it has none). No flight recovers: the
    range of them all."""
    ends = {n: np.asarray(z, dtype=float) for n, z in traces.items()}

    def recovered(z: np.ndarray) -> bool:
        last = z[np.isfinite(z)]
        return last.size > 0 and abs(float(last[-1]) - setpoint) <= recovered_within

    shown = [z for z in ends.values() if recovered(z)] or list(ends.values())
    values = np.concatenate([_finite(shown), [setpoint]])
    lo, hi = float(values.min()), float(values.max())
    margin = max(pad * (hi - lo), 0.05)
    lo, hi = lo - margin, hi + margin
    fallen = {}
    for name, z in ends.items():
        finite = z[np.isfinite(z)]
        if finite.size == 0 or (not recovered(z) and (finite.min() < lo or finite.max() > hi)):
            fallen[name] = float(finite.min()) if finite.size else math.nan
    return RecoveryAxis(lo, hi, fallen)


@dataclass(frozen=True)
class RateAxis:
    """The body-rate axis of a panel (:func:`rate_limits`)."""

    limit: float
    """the axis spans ``[-limit, limit]`` [deg/s]"""
    show_range: bool
    """whether the gyro's range lies within view (draw it), else note it"""


def rate_limits(rates_deg: np.ndarray | Sequence[float], gyro_range: float,
                pad: float = 0.15, floor: float = 1.0) -> RateAxis:  # fmt: skip
    """A symmetric axis over the peak finite ``|rates_deg|``, ``pad`` above it (at least
    ``floor`` deg/s). When the peak reaches half the gyro's range, the axis also spans the range
    (drawn, so a saturation is seen against it); below, the range is left out of view."""
    values = np.abs(_finite([rates_deg]))
    peak = float(values.max()) if values.size else 0.0
    if gyro_range > 0 and peak >= 0.5 * gyro_range:
        return RateAxis((1.0 + pad) * max(peak, gyro_range), True)
    return RateAxis(max((1.0 + pad) * peak, floor), False)


def headroom_limits(
    values: Iterable[np.ndarray | Sequence[float]],
    marks: Sequence[float] = (),
    room: float = 0.3,
    low: float | None = None,
) -> tuple[float, float]:
    """``(low, high)`` of a linear axis with every finite value and guide line ``marks`` in its
    lower ``1 - room`` share: the top ``room`` of the axis is free (for the legend). ``low``
    defaults to the smallest value (and guide line)."""
    data = np.concatenate([_finite(values), np.asarray(marks, dtype=float)])
    if data.size == 0:
        return (0.0 if low is None else low), 1.0
    lo = float(data.min()) if low is None else min(low, float(data.min()))
    top = float(data.max())
    span = top - lo if top > lo else max(abs(top), 1.0)
    return lo, lo + span / (1.0 - room)

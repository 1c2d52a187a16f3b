"""Reference trajectories (Assumption 1) with analytic derivatives.

A source gives, at time ``t`` [s], the position reference and its derivatives up to the fourth
(``pd, vd = pd', ad = pd'', jd = pd''', snap = pd''''``) and a yaw-only attitude reference
``qd = [cos(psi/2), 0, 0, sin(psi/2)]`` with body rate ``wd = [0, 0, psi']``, which always satisfies
Assumption 5 (``e3^T Rd e3 = 1 >= 0``). Frames are the paper's: ``e3`` points down.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = [
    "REF_LAYOUT",
    "Circle",
    "Figure8",
    "Hover",
    "ReferenceBounds",
    "ReferenceSample",
    "ReferenceSource",
    "yaw_attitude",
]

REF_LAYOUT: tuple[tuple[str, int, str], ...] = (
    ("pd", 3, "m"),
    ("vd", 3, "m/s"),
    ("ad", 3, "m/s^2"),
    ("jd", 3, "m/s^3"),
    ("qd", 4, "-"),
    ("wd", 3, "rad/s"),
)
"""Layout of the 19-entry reference vector ``[pd, vd, ad, jd, qd, wd]`` (name, size, unit)."""

YawSpec = float | Literal["phase"]


def yaw_attitude(psi: float, psi_dot: float) -> tuple[np.ndarray, np.ndarray]:
    """Yaw-only attitude reference from ``(psi, psi')``: ``qd = [cos(psi/2), 0, 0, sin(psi/2)]``,
    ``wd = [0, 0, psi']`` (so ``qd' = qd nu(wd) / 2``)."""
    qd = np.array([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)])
    wd = np.array([0.0, 0.0, psi_dot])
    return qd, wd


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant (``snap = pd''''`` serves only the Assumption 1 checks)."""

    t: float
    pd: np.ndarray
    vd: np.ndarray
    ad: np.ndarray
    jd: np.ndarray
    snap: np.ndarray
    qd: np.ndarray
    wd: np.ndarray
    wd_dot: np.ndarray

    def vector(self) -> np.ndarray:
        """The 19-entry reference input ``[pd, vd, ad, jd, qd, wd]`` (:data:`REF_LAYOUT`)."""
        return np.concatenate([self.pd, self.vd, self.ad, self.jd, self.qd, self.wd])


@dataclass(frozen=True)
class ReferenceBounds:
    """The constants of Assumption 1 and the quantities Assumptions 4 and 5 need.

    ``ad_max = sup|pd''|`` [m/s^2], ``snap_max = M_p >= sup|pd''''|`` [m/s^4],
    ``wd_dot_max = M_omega >= sup|wd'|`` [rad/s^2], ``e3Rde3_min = inf e3^T Rd e3`` (Assumption 5
    needs ``>= 0``). All are exact or upper bounds, never sampled estimates.
    """

    ad_max: float
    snap_max: float
    wd_dot_max: float
    e3Rde3_min: float


class ReferenceSource(ABC):
    """A reference trajectory: a position part and a yaw part with analytic derivatives."""

    kind: str = "reference"

    def __init__(self, yaw: YawSpec = 0.0, yaw_rate: float = 0.0) -> None:
        if yaw != "phase" and (isinstance(yaw, bool) or not isinstance(yaw, (int, float))):
            raise ValueError(f"yaw = {yaw!r}: must be a number [rad] or 'phase'")
        if yaw != "phase" and not math.isfinite(float(yaw)):
            raise ValueError(f"yaw = {yaw!r}: must be finite")
        _check_finite("yaw_rate", yaw_rate)
        self.yaw = yaw
        self.yaw_rate = float(yaw_rate)

    @abstractmethod
    def position(self, t: float) -> tuple[np.ndarray, ...]:
        """``(pd, vd, ad, jd, snap)`` at ``t``."""

    @abstractmethod
    def phase(self, t: float) -> tuple[float, float, float]:
        """The trajectory's phase angle and its first two derivatives (for ``yaw = 'phase'``)."""

    @abstractmethod
    def position_bounds(self) -> tuple[float, float]:
        """``(sup|ad|, sup|snap|)`` (exact or upper bounds)."""

    def yaw_of(self, t: float) -> tuple[float, float, float]:
        """``(psi, psi', psi'')`` at ``t``: the phase, or ``yaw + yaw_rate t``."""
        if self.yaw == "phase":
            return self.phase(t)
        return float(self.yaw) + self.yaw_rate * t, self.yaw_rate, 0.0

    def at(self, t: float) -> ReferenceSample:
        """The reference sample at time ``t`` [s]."""
        pd, vd, ad, jd, snap = self.position(t)
        psi, dpsi, ddpsi = self.yaw_of(t)
        qd, wd = yaw_attitude(psi, dpsi)
        return ReferenceSample(t, pd, vd, ad, jd, snap, qd, wd, np.array([0.0, 0.0, ddpsi]))

    def vectors(self, ts: np.ndarray) -> np.ndarray:
        """The reference vectors ``[pd, vd, ad, jd, qd, wd]`` at many times: ``(len(ts), 19)``.

        Vectorised (the simulators precompute whole runs); equal to stacking :meth:`at`.
        """
        ts = np.asarray(ts, dtype=float)
        pd, vd, ad, jd, _ = self.position_batch(ts)
        if self.yaw == "phase":
            psi, dpsi = self.phase_batch(ts)
        else:
            psi = float(self.yaw) + self.yaw_rate * ts
            dpsi = np.full_like(ts, self.yaw_rate)
        z = np.zeros_like(ts)
        qd = np.stack([np.cos(psi / 2), z, z, np.sin(psi / 2)], axis=1)
        wd = np.stack([z, z, dpsi], axis=1)
        return np.hstack([pd, vd, ad, jd, qd, wd])

    def position_batch(self, ts: np.ndarray) -> tuple[np.ndarray, ...]:
        """:meth:`position` at many times (``(n, 3)`` arrays); subclasses may vectorise it."""
        rows = [self.position(float(t)) for t in ts]
        return tuple(np.array([r[i] for r in rows]).reshape(len(ts), 3) for i in range(5))

    def phase_batch(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The phase and its rate at many times."""
        out = np.array([self.phase(float(t))[:2] for t in ts]).reshape(len(ts), 2)
        return out[:, 0], out[:, 1]

    def bounds(self) -> ReferenceBounds:
        """The Assumption-1 constants of this reference (see :class:`ReferenceBounds`)."""
        ad_max, snap_max = self.position_bounds()
        wd_dot = 0.0  # phase yaw and linear yaw both have constant rate
        return ReferenceBounds(ad_max, snap_max, wd_dot, 1.0)


def _check_finite(name: str, value: object, positive: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} = {value!r}: must be a real number")
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r}: must be finite")
    if positive and value <= 0:
        raise ValueError(f"{name} = {value!r}: must be > 0")


def _vec3(name: str, value: Sequence[float]) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != 3 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {value!r}: must be 3 finite numbers")
    return arr


class Circle(ReferenceSource):
    """The paper's circle: ``pd = c + r [cos(w t + phi), sin(w t + phi), 0]``.

    Defaults are the experiment's (docs/studies.md): radius 1 m, 20 deg/s, yaw equal to the phase.
    """

    kind = "circle"

    def __init__(
        self,
        radius: float = 1.0,
        rate: float = math.radians(20.0),
        center: Sequence[float] = (0.0, 0.0, 0.0),
        phase0: float = 0.0,
        yaw: YawSpec = "phase",
        yaw_rate: float = 0.0,
    ) -> None:
        super().__init__(yaw, yaw_rate)
        _check_finite("radius", radius, positive=True)
        _check_finite("rate", rate)
        _check_finite("phase0", phase0)
        self.radius, self.rate, self.phase0 = float(radius), float(rate), float(phase0)
        self.center = _vec3("center", center)

    def phase(self, t: float) -> tuple[float, float, float]:
        return self.rate * t + self.phase0, self.rate, 0.0

    def position(self, t: float) -> tuple[np.ndarray, ...]:
        r, w = self.radius, self.rate
        th = w * t + self.phase0
        c, s = math.cos(th), math.sin(th)
        pd = self.center + r * np.array([c, s, 0.0])
        vd = r * w * np.array([-s, c, 0.0])
        ad = -r * w**2 * np.array([c, s, 0.0])
        jd = r * w**3 * np.array([s, -c, 0.0])
        snap = r * w**4 * np.array([c, s, 0.0])
        return pd, vd, ad, jd, snap

    def position_bounds(self) -> tuple[float, float]:
        return self.radius * self.rate**2, self.radius * self.rate**4

    def position_batch(self, ts: np.ndarray) -> tuple[np.ndarray, ...]:
        r, w = self.radius, self.rate
        th = w * ts + self.phase0
        c, s, z = np.cos(th), np.sin(th), np.zeros_like(ts)
        pd = self.center + r * np.stack([c, s, z], axis=1)
        vd = r * w * np.stack([-s, c, z], axis=1)
        ad = -r * w**2 * np.stack([c, s, z], axis=1)
        jd = r * w**3 * np.stack([s, -c, z], axis=1)
        snap = r * w**4 * np.stack([c, s, z], axis=1)
        return pd, vd, ad, jd, snap

    def phase_batch(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.rate * ts + self.phase0, np.full_like(ts, self.rate)


class Hover(ReferenceSource):
    """A constant position and a constant (or linearly turning) yaw."""

    kind = "hover"

    def __init__(
        self, position: Sequence[float] = (0.0, 0.0, 0.0), yaw: float = 0.0, yaw_rate: float = 0.0
    ) -> None:
        super().__init__(yaw, yaw_rate)
        self.point = _vec3("position", position)

    def phase(self, t: float) -> tuple[float, float, float]:
        return 0.0, 0.0, 0.0

    def position(self, t: float) -> tuple[np.ndarray, ...]:
        z = np.zeros(3)
        return self.point.copy(), z, z.copy(), z.copy(), z.copy()

    def position_bounds(self) -> tuple[float, float]:
        return 0.0, 0.0


class Figure8(ReferenceSource):
    """A figure-eight (Lissajous 1:2): ``pd = c + [ax sin(w t), ay sin(2 w t), az sin(w t)]``.

    ``yaw = 'phase'`` turns the yaw at ``w`` (``psi = w t``).
    """

    kind = "figure8"

    def __init__(
        self,
        ax: float = 1.0,
        ay: float = 0.5,
        az: float = 0.0,
        rate: float = 0.5,
        center: Sequence[float] = (0.0, 0.0, 0.0),
        yaw: YawSpec = 0.0,
        yaw_rate: float = 0.0,
    ) -> None:
        super().__init__(yaw, yaw_rate)
        for name, val in (("ax", ax), ("ay", ay), ("az", az), ("rate", rate)):
            _check_finite(name, val)
        self.ax, self.ay, self.az, self.rate = float(ax), float(ay), float(az), float(rate)
        self.center = _vec3("center", center)

    def phase(self, t: float) -> tuple[float, float, float]:
        return self.rate * t, self.rate, 0.0

    def position(self, t: float) -> tuple[np.ndarray, ...]:
        w = self.rate
        s1, c1 = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        a1 = np.array([self.ax, 0.0, self.az])  # components moving at w
        a2 = np.array([0.0, self.ay, 0.0])  # components moving at 2w
        pd = self.center + a1 * s1 + a2 * s2
        vd = a1 * w * c1 + a2 * 2 * w * c2
        ad = -a1 * w**2 * s1 - a2 * 4 * w**2 * s2
        jd = -a1 * w**3 * c1 - a2 * 8 * w**3 * c2
        snap = a1 * w**4 * s1 + a2 * 16 * w**4 * s2
        return pd, vd, ad, jd, snap

    def position_bounds(self) -> tuple[float, float]:
        w = self.rate
        a1 = math.hypot(self.ax, self.az)
        # |x s1 + y s2| <= sqrt(|x|^2 + |y|^2) when x and y are orthogonal (they are: x-z vs y)
        return math.hypot(a1 * w**2, 4 * self.ay * w**2), math.hypot(a1 * w**4, 16 * self.ay * w**4)

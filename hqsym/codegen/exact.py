"""Thresholds computed exactly for each precision: the runtime's range tests written as two
compares whose bounds are the extreme representable values of a real interval.

``|x - 1| <= tol`` (one subtraction, one ``fabs``) hides from an interval analyser that ``x`` lies
in ``[1 - tol, 1 + tol]``; ``lo <= x && x <= hi`` shows it, and is the same test for every
``x`` when ``lo`` is the smallest value of the precision at or above ``1 - tol`` and ``hi`` the
largest at or below ``1 + tol`` (``tol`` as the value the runtime compares with, i.e. rounded to
the precision first), wherever ``x - 1`` is exact (``x`` in ``[0.5, 2]``, Sterbenz's lemma).
:func:`unit_band` computes those two values with rational arithmetic.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

__all__ = ["as_real", "unit_band"]


def as_real(x: float, real: str) -> float:
    """``x`` rounded to ``real`` (``"double"`` or ``"float"``), as a Python float."""
    if real == "double":
        return float(x)
    if real == "float":
        return float(np.float32(x))
    raise ValueError(f"real: {real!r}; expected 'double' or 'float'")


def _next(x: float, real: str, up: bool) -> float:
    """The neighbour of ``x`` (a value of ``real``) above (``up``) or below it in ``real``."""
    if real == "double":
        return math.nextafter(x, math.inf if up else -math.inf)
    f = np.float32(x)
    return float(np.nextafter(f, np.float32(np.inf if up else -np.inf)))


def unit_band(tol: float, real: str) -> tuple[float, float]:
    """``(lo, hi)``: the smallest value of ``real`` at or above ``1 - t`` and the largest at or
    below ``1 + t``, where ``t`` is ``tol`` rounded to ``real`` (exactly, in rationals); ``tol``
    in ``(0, 0.5)``, so that the band lies where ``x - 1`` is exact."""
    if not (0.0 < tol < 0.5):
        raise ValueError(f"tol: {tol!r}; expected 0 < tol < 0.5")
    t = Fraction(as_real(tol, real))
    lo_exact, hi_exact = 1 - t, 1 + t
    lo = as_real(float(lo_exact), real)
    while Fraction(lo) < lo_exact:
        lo = _next(lo, real, up=True)
    while Fraction(_next(lo, real, up=False)) >= lo_exact:
        lo = _next(lo, real, up=False)
    hi = as_real(float(hi_exact), real)
    while Fraction(hi) > hi_exact:
        hi = _next(hi, real, up=False)
    while Fraction(_next(hi, real, up=True)) <= hi_exact:
        hi = _next(hi, real, up=True)
    return lo, hi

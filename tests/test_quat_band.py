"""The runtime's unit-norm test as two compares (``HQ_QUAT_LO <= |q| <= HQ_QUAT_HI``) is the
``| |q| - 1 | <= tol`` test it replaced, for every norm: exhaustively over float32's [0.5, 2], and
over the ulps around both ends in double; the rendered runtime accepts the band's ends and
rejects their neighbours in both precisions (so EVA needs no hypothesis to bound ``1 / |q|``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hqsym.codegen.exact import unit_band
from hqsym.runtime import CController
from hqsym.step import QUAT_NORM_TOL, Status


def _fabs_form(x: np.ndarray, tol: float, dtype: type) -> np.ndarray:
    """The former test in the precision's own arithmetic: fabs(x - 1) <= (real)tol."""
    one = dtype(1.0)
    return np.abs(x - one) <= dtype(tol)


def test_float32_band_equals_the_fabs_test_on_every_float_in_half_to_two() -> None:
    lo, hi = unit_band(QUAT_NORM_TOL, "float")
    bits = np.arange(np.float32(0.5).view(np.uint32), np.float32(2.0).view(np.uint32) + 1,
                     dtype=np.uint32)  # fmt: skip
    x = bits.view(np.float32)
    two = (x >= np.float32(lo)) & (x <= np.float32(hi))
    assert np.array_equal(two, _fabs_form(x, QUAT_NORM_TOL, np.float32))
    assert two.sum() > 0 and np.float32(lo) == x[two][0] and np.float32(hi) == x[two][-1]


def test_double_band_equals_the_fabs_test_around_both_ends() -> None:
    lo, hi = unit_band(QUAT_NORM_TOL, "double")
    for end in (lo, hi, 1.0 - QUAT_NORM_TOL, 1.0 + QUAT_NORM_TOL):
        xs = [end]
        for _ in range(2000):
            xs.append(math.nextafter(xs[-1], math.inf))
        down = [end]
        for _ in range(2000):
            down.append(math.nextafter(down[-1], -math.inf))
        x = np.array(sorted(set(xs + down)))
        two = (x >= lo) & (x <= hi)
        assert np.array_equal(two, _fabs_form(x, QUAT_NORM_TOL, np.float64)), end
    assert unit_band(QUAT_NORM_TOL, "double") != unit_band(QUAT_NORM_TOL, "float")


@pytest.mark.parametrize("variant", ["double", "float32"])
def test_the_runtime_accepts_the_ends_and_rejects_their_neighbours(variant: str) -> None:
    """q = [n, 0, 0, 0] has |q| = sqrt(fl(n^2)) = n exactly (IEEE square root of a rounded
    square), so the band's ends and the values one ulp outside reach the test as they are."""
    real = "float" if variant == "float32" else "double"
    lo, hi = unit_band(QUAT_NORM_TOL, real)
    if real == "float":
        below = float(np.nextafter(np.float32(lo), np.float32(0)))
        above = float(np.nextafter(np.float32(hi), np.float32(3)))
    else:
        below, above = math.nextafter(lo, 0.0), math.nextafter(hi, 3.0)
    sp = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
    for n, ok in ((lo, True), (hi, True), (below, False), (above, False)):
        ctl = CController(variant=variant)
        ms = np.r_[0.3, 0, 0, np.zeros(3), n, 0, 0, 0]
        status = ctl.update(sp, ms, 0.002).status
        assert (status == Status.OK) if ok else (status == Status.ERR_MEASUREMENT_QUAT), (n, status)

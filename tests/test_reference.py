"""Reference sources: analytic derivatives against finite differences, and their bounds."""

from __future__ import annotations

import numpy as np
import pytest

from hqsym import so3
from hqsym.reference import Circle, Figure8, Hover, yaw_attitude
from tests.conftest import REFERENCES

H = 1e-5


@pytest.mark.parametrize("src", REFERENCES, ids=lambda s: f"{s.kind}")
def test_derivative_chain_matches_central_differences(src) -> None:
    for t in np.linspace(0.3, 40.0, 25):
        a, p, m = src.at(t), src.at(t + H), src.at(t - H)
        for f, df in (("pd", "vd"), ("vd", "ad"), ("ad", "jd"), ("jd", "snap")):
            fd = (getattr(p, f) - getattr(m, f)) / (2 * H)
            np.testing.assert_allclose(getattr(a, df), fd, atol=1e-8, err_msg=f"{f}'")
        # qd' = qd nu(wd) / 2
        fd_q = (p.qd - m.qd) / (2 * H)
        np.testing.assert_allclose(0.5 * so3.quat_mul(a.qd, so3.nu(a.wd)), fd_q, atol=1e-9)
        np.testing.assert_allclose((p.wd - m.wd) / (2 * H), a.wd_dot, atol=1e-8)


@pytest.mark.parametrize("src", REFERENCES, ids=lambda s: f"{s.kind}")
def test_bounds_hold_on_dense_samples(src) -> None:
    b = src.bounds()
    ts = np.linspace(0.0, 60.0, 6001)
    ad = max(np.linalg.norm(src.at(t).ad) for t in ts)
    snap = max(np.linalg.norm(src.at(t).snap) for t in ts)
    assert ad <= b.ad_max + 1e-12 and snap <= b.snap_max + 1e-12
    e3Rde3 = min(so3.quat_rot(src.at(t).qd)[2, 2] for t in ts[::50])
    assert e3Rde3 >= b.e3Rde3_min - 1e-12 >= 0  # Assumption 5


def test_paper_circle() -> None:
    c = Circle()
    w = np.radians(20)
    s = c.at(2.0)
    np.testing.assert_allclose(s.pd, [np.cos(2 * w), np.sin(2 * w), 0])
    np.testing.assert_allclose(s.wd, [0, 0, w])
    np.testing.assert_allclose(s.qd, [np.cos(w), 0, 0, np.sin(w)])  # yaw = phase = w t
    assert c.bounds().ad_max == pytest.approx(w**2)
    fixed = Circle(yaw=0.3).at(5.0)
    np.testing.assert_allclose(fixed.qd, yaw_attitude(0.3, 0.0)[0])
    np.testing.assert_allclose(fixed.wd, 0)


def test_hover_and_figure8_values() -> None:
    s = Hover(position=(1, 2, 3), yaw=0.5).at(7.0)
    np.testing.assert_allclose(s.pd, [1, 2, 3])
    assert np.all(s.vd == 0) and np.all(s.ad == 0)
    f = Figure8(ax=1.0, ay=0.5, rate=0.5)
    np.testing.assert_allclose(
        f.at(np.pi).pd, [np.sin(0.5 * np.pi), 0.5 * np.sin(np.pi), 0], atol=1e-15
    )
    assert len(f.at(1.0).vector()) == 19


def test_invalid_reference_arguments() -> None:
    with pytest.raises(ValueError, match="radius"):
        Circle(radius=0.0)
    with pytest.raises(ValueError, match="center"):
        Circle(center=(0.0, 1.0))
    with pytest.raises(ValueError, match="yaw"):
        Figure8(yaw="north")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rate"):
        Figure8(rate=float("nan"))

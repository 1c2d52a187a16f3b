"""omega01 and D_v0 R(q0) against central finite differences (issue 2, test 4)."""

from __future__ import annotations

import numpy as np
import pytest

from hqsym import so3
from hqsym.controller import ControllerSpec
from hqsym.params import Params
from tests.conftest import random_law_inputs
from tests.helpers import law_one, law_rows

H = 1e-5  # central differences: truncation ~ H^2 |f'''| ~ 1e-10, rounding ~ eps/H ~ 1e-11
TOL = 1e-6


def _R0(ref: np.ndarray, meas: np.ndarray, state: np.ndarray, params: Params) -> np.ndarray:
    return so3.quat_rot(law_one(ref, meas, state, params)["q0"])


def _closed_loop_field(ref, meas, state, params, b):
    """Time derivative of (ref, meas, state) along the continuous closed loop, true bias b."""
    out = law_one(ref, meas, state, params)
    vd, ad, jd, qd, wd = ref[3:6], ref[6:9], ref[9:12], ref[12:16], ref[16:19]
    v, q = meas[3:6], meas[6:10]
    e3 = np.array([0.0, 0.0, 1.0])
    ref_dot = np.r_[vd, ad, jd, np.zeros(3), 0.5 * so3.quat_mul(qd, so3.nu(wd)), np.zeros(3)]
    vdot = -so3.quat_rot(q)[:, 2] * out["T"][0] / params.m + params.g * e3 + b
    meas_dot = np.r_[v, vdot, 0.5 * so3.quat_mul(q, so3.nu(out["omega"]))]
    state_dot = np.r_[out["zdot"], 0.0, out["b1dot"]]
    return ref_dot, meas_dot, state_dot, out


def _moved(x: np.ndarray, dx: np.ndarray, t: float, quats: list[int]) -> np.ndarray:
    y = x + t * dx
    for i in quats:
        y[i : i + 4] /= np.linalg.norm(y[i : i + 4])
    return y


@pytest.mark.parametrize("where", ["anywhere", "on_the_box"])
def test_omega01_is_the_rate_of_R_q0_along_the_closed_loop(
    rng: np.random.Generator, params: Params, where: str
) -> None:
    """Along the projected flow: on_the_box puts every z_i on |z_i| = z_max or beyond, where the
    projection zeroes the outward components of z' and omega01 must follow."""
    refs, meas, states = random_law_inputs(rng, 150, b_scale=0.9)
    if where == "on_the_box":
        z = states[:, 0:3]
        z[:] = np.sign(z) * params.z_max * rng.choice([1.0, 1.5], size=z.shape)
        rows = zip(refs, meas, states, strict=True)
        zdot = np.array([law_one(r, m, s, params)["zdot"] for r, m, s in rows])
        assert 0.2 < np.mean(zdot == 0) < 0.8  # about half the components point outward
    worst = 0.0
    for r, m, s in zip(refs, meas, states, strict=True):
        b = s[4:7].copy()  # b1 = b, so omega01 = omega0
        dr, dm, ds, out = _closed_loop_field(r, m, s, params, b)
        Rp = _R0(_moved(r, dr, H, [12]), _moved(m, dm, H, [6]), s + H * ds, params)
        Rm = _R0(_moved(r, dr, -H, [12]), _moved(m, dm, -H, [6]), s - H * ds, params)
        dR0 = (Rp - Rm) / (2 * H)
        R0 = so3.quat_rot(out["q0"])
        omega0_fd = so3.vee(R0.T @ dR0)
        err = np.linalg.norm(out["omega01"] - omega0_fd) / (1 + np.linalg.norm(omega0_fd))
        worst = max(worst, err)
    assert worst <= TOL


def test_DvR_equals_central_differences_in_v0(rng: np.random.Generator, params: Params) -> None:
    refs, meas, states = random_law_inputs(rng, 150)
    for spec in (ControllerSpec(), ControllerSpec(form="rotation")):
        worst = 0.0
        for r, m, s in zip(refs, meas, states, strict=True):
            DvR = law_one(r, m, s, params, spec)["DvR"]
            fd = np.zeros((9, 3))
            for j in range(3):
                dm = np.zeros(10)
                dm[3 + j] = 1.0  # v0 = v - vd: moving v moves v0
                fd[:, j] = so3.vec(_R0(r, m + H * dm, s, params) - _R0(r, m - H * dm, s, params))
            fd /= 2 * H
            worst = max(worst, np.linalg.norm(DvR - fd) / (1 + np.linalg.norm(fd)))
        assert worst <= TOL, spec.form


def test_quaternion_form_identity_and_forms_agree(rng: np.random.Generator, params: Params) -> None:
    """Gamma(R)^T vec(dR) = -2 R dtheta for dR = R S(dtheta), and both forms give one law."""
    for q, dth in zip(rng.normal(size=(100, 4)), rng.normal(size=(100, 3)), strict=True):
        R = so3.quat_rot(q / np.linalg.norm(q))
        np.testing.assert_allclose(
            so3.Gamma(R).T @ so3.vec(R @ so3.S(dth)),
            -2 * R @ dth,
            atol=1e-14 * (1 + np.linalg.norm(dth)),
        )
    refs, meas, states = random_law_inputs(rng, 500)
    a = law_rows(refs, meas, states, params, ControllerSpec(form="quaternion"))
    b = law_rows(refs, meas, states, params, ControllerSpec(form="rotation"))
    for name in ("T", "omega", "zdot", "b1dot", "eta1", "omega01", "DvR"):
        scale = 1 + np.linalg.norm(b[name], axis=1)
        assert np.max(np.linalg.norm(a[name] - b[name], axis=1) / scale) <= 1e-13, name


def test_closed_form_gradient_equals_ad(rng: np.random.Generator, params: Params) -> None:
    """The optional closed-form grad Vbar0 of the saturated PD is the AD gradient, and the whole
    law built on it equals the default one."""
    from hqsym.position_law import ALGEBRAIC, SaturatedPD

    for law in (SaturatedPD(), SaturatedPD(ALGEBRAIC)):
        ad, cf = law.function("ad"), law.function("closed_form")
        for p0, v0 in zip(300 * rng.normal(size=(200, 3)) ** 3, rng.normal(size=(200, 3)),
                          strict=True):  # fmt: skip
            a = [np.array(x).ravel() for x in ad(p0, v0, params.to_vector())]
            c = [np.array(x).ravel() for x in cf(p0, v0, params.to_vector())]
            for x, y in zip(a, c, strict=True):
                assert np.max(np.abs(x - y)) <= 1e-13 * (1 + np.max(np.abs(x)))
    refs, meas, states = random_law_inputs(rng, 500)
    a = law_rows(refs, meas, states, params, ControllerSpec())
    b = law_rows(refs, meas, states, params, ControllerSpec(gradient="closed_form"))
    for name in ("T", "omega", "zdot", "b1dot", "eta1"):
        scale = 1 + np.linalg.norm(a[name], axis=1)
        assert np.max(np.linalg.norm(a[name] - b[name], axis=1) / scale) <= 1e-13, name
    bogus = ControllerSpec(gradient="bogus")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="closed_form"):
        law_rows(refs[:1], meas[:1], states[:1], params, bogus)

"""The runtime of a design whose law divides where the paper's does not: examples/designs/
approach_pd.py divides by ``d = 1 + |p0|^2/r^2 - |v0|^2/w^2``, a guard the generator derives from
the graph (hqsym.codegen.passes.guards). Built through ``CController(design=...)`` (its folder
generated into the cache without verify), in double and float32:

* at ``d = 0`` (``p0 = 0``, ``v0 = (w_app, 0, 0)``: exactly 0 in both precisions) and within the
  guard's ``|d| <= 1e-4``, update rejects with ``ERR_SINGULAR``, the controller's state bit for bit
  unchanged, and the output is the documented fallback (``LEVEL`` before any accepted step:
  ``T = fallback_thrust_ratio m g``, the levelling rate, 0 at a level attitude; ``HOLD`` after
  one: the last accepted command); without the guard the law's outputs there are not finite
  (CasADi's evaluation), which the runtime would have rejected as ``ERR_NUMERIC``;
* near but off the set (``|d|`` from 2e-4 to 0.2) the step is ``OK`` and its command and flows are
  the design's symbolic law (CasADi's evaluation of ``control_law``);
* the stateless ``law_eval`` (the pointer-table entry) gives the singular result there (every
  output 0: ``mu_norm = one_plus_c = 0``, which the runtime's rules reject), and off the set
  CasADi's evaluation (bit for bit in double).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hqsym.bindings.runtime import CController, law_eval
from hqsym.bindings.step import Fallback, Status
from hqsym.designs.design import Design, load_design
from hqsym.symbolic.params import RuntimeOptions

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ["double", "float32"]
DT = 0.002
TOL = {"double": 1e-9, "float32": 2e-4}
"""Relative (to each output's scale, at least 1) tolerance of the runtime against the symbolic
law: double's flat law uses hqsym's tanh (1 ulp), float32 rounds every operation (the scale of
the float32 tests of the paper's law, tests/test_c_runtime.py)."""


@pytest.fixture(scope="module")
def design() -> Design:
    return load_design(ROOT / "examples" / "designs" / "approach_pd.py")


def _setpoint() -> np.ndarray:
    """pd = vd = ad = jd = 0, qd = 1, wd = 0: mu = ubar0 - g e3, |mu| about g."""
    return np.r_[np.zeros(12), 1.0, 0.0, 0.0, 0.0, np.zeros(3)]


def _measurement(p0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    return np.r_[p0, v0, 1.0, 0.0, 0.0, 0.0]


def _margin(d: Design, p0: np.ndarray, v0: np.ndarray) -> float:
    p = d.default_params()
    r, w = float(p.r_app), float(p.w_app)
    return float(1 + p0 @ p0 / r**2 - v0 @ v0 / w**2)


def _symbolic(d: Design, sp: np.ndarray, ms: np.ndarray) -> dict[str, np.ndarray]:
    """CasADi's evaluation of the design's control_law at a fresh controller's first step
    (z = b1 = 0, h = +1; no lifting on the first step)."""
    F = d.functions().control_law
    state = np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    with np.errstate(all="ignore"):
        res = F(sp, ms, state, d.vector(d.default_params()))
    return {F.name_out(i): np.asarray(r, dtype=float).ravel() for i, r in enumerate(res)}


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_step_on_the_singular_set_is_rejected_with_the_fallback(
    design: Design, variant: str
) -> None:
    """d = 0 exactly, and |d| = 1e-5, 5e-5 (inside the guard): ERR_SINGULAR, the state bit for bit
    as before, the LEVEL fallback before any accepted step and HOLD (the last accepted command)
    after one; CasADi's law is not finite at d = 0."""
    w = float(design.default_params().w_app)
    sp = _setpoint()
    params = design.default_params()
    opts = RuntimeOptions()
    on_set = [_measurement(np.zeros(3), np.array([w, 0.0, 0.0]))]
    for dd in (1e-5, -5e-5):  # |v0|^2/w^2 = 1 - dd at p0 = 0
        on_set.append(_measurement(np.zeros(3), np.array([w * np.sqrt(1 - dd), 0.0, 0.0])))
    assert _margin(design, np.zeros(3), on_set[0][3:6]) == 0.0
    sym = _symbolic(design, sp, on_set[0])
    assert not all(np.isfinite(v).all() for v in sym.values())  # the law is undefined there
    for ms in on_set:
        ctl = CController(params, opts, variant, design=design)  # type: ignore[arg-type]
        before = ctl.state_bytes()
        out = ctl.update(sp, ms, DT)
        assert out.status == Status.ERR_SINGULAR
        assert ctl.state_bytes() == before
        assert out.fallback == Fallback.LEVEL and out.jumped == 0 and out.h == 1.0
        real = np.float32 if variant == "float32" else np.float64
        want_T = float(real(opts.fallback_thrust_ratio) * real(params.m) * real(params.g))
        assert out.T == pytest.approx(want_T, rel=1e-6)
        assert (out.omega == 0).all()  # level attitude: no levelling rate
        assert (out.zdot == 0).all() and (out.b1dot == 0).all()
        # after an accepted step: HOLD, the last command, and again the state unchanged
        ok = ctl.update(sp, _measurement(np.zeros(3), np.array([0.5 * w, 0.0, 0.0])), DT)
        assert ok.status == Status.OK
        before = ctl.state_bytes()
        held = ctl.update(sp, ms, DT)
        assert held.status == Status.ERR_SINGULAR and ctl.state_bytes() == before
        assert held.fallback == Fallback.HOLD
        assert held.T == ok.T and (held.omega == ok.omega).all()


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_step_near_the_singular_set_is_the_symbolic_law(design: Design, variant: str) -> None:
    """|d| from 2e-4 to 0.2 on both sides (fast and slow approach, random directions of v0):
    OK, and T, omega = omega_a + omega_h (h = +1), zdot and b1dot equal CasADi's evaluation of
    the design's law within TOL; the state's z after the step is dt zdot."""
    rng = np.random.default_rng(7)
    w = float(design.default_params().w_app)
    params = design.default_params()
    sp = _setpoint()
    dds = np.r_[np.geomspace(2e-4, 0.2, 12), -np.geomspace(2e-4, 0.2, 12)]
    checked = 0
    for dd in dds:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        p0 = rng.normal(size=3) * 0.3
        r = float(params.r_app)
        speed = w * np.sqrt(1 + p0 @ p0 / r**2 - dd)
        ms = _measurement(p0, direction * speed)
        margin = _margin(design, p0, ms[3:6])
        assert abs(margin - dd) < 1e-9 and abs(margin) > 1.5e-4
        ctl = CController(params, RuntimeOptions(), variant, design=design)  # type: ignore[arg-type]
        out = ctl.update(sp, ms, DT)
        assert out.status == Status.OK, (dd, out.status)
        sym = _symbolic(design, sp, ms)
        got = np.r_[out.T, out.omega, out.zdot, out.b1dot]
        want = np.r_[sym["T"], sym["omega_a"] + sym["omega_h"], sym["zdot"], sym["b1dot_h"]]
        assert np.isfinite(want).all()
        scale = max(float(np.abs(want).max()), 1.0)
        assert np.abs(got - want).max() <= TOL[variant] * scale, (dd, got, want)
        np.testing.assert_allclose(ctl.state["z"], DT * got[4:7], rtol=1e-5, atol=1e-12)
        checked += 1
    assert checked == len(dds)


@pytest.mark.parametrize("variant", VARIANTS)
def test_law_eval_gives_the_singular_result_on_the_set(design: Design, variant: str) -> None:
    """The runtime's stateless law_eval (the pointer-table entry): at d = 0 every output is 0
    (mu_norm = one_plus_c = 0, which the runtime's rules reject); off the set (|d| >= 1e-3) the
    outputs are CasADi's evaluation (bit for bit in double, libm's tanh; float32 within TOL)."""
    w = float(design.default_params().w_app)
    params = design.default_params()
    sp = _setpoint()
    rows = [_measurement(np.zeros(3), np.array([w, 0.0, 0.0]))]
    for dd in (1e-3, -1e-3, 0.1, -0.5):
        rows.append(_measurement(np.zeros(3), np.array([0.0, w * np.sqrt(1 - dd), 0.0])))
    meas = np.array(rows)
    refs = np.tile(sp, (len(meas), 1))
    states = np.tile(np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (len(meas), 1))
    got = law_eval(refs, meas, states, params, variant, design, diagnostics=False)  # type: ignore[arg-type]
    assert got["mu_norm"][0, 0] == 0.0 and got["one_plus_c"][0, 0] == 0.0
    assert got["T"][0, 0] == 0.0 and (got["omega"][0] == 0).all()
    for i in range(1, len(meas)):
        sym = _symbolic(design, sp, meas[i])
        for name in ("T", "mu_norm", "one_plus_c", "zdot", "eta1"):
            want = sym[name]
            if variant == "double":
                assert got[name][i].tobytes() == want.tobytes(), (i, name)
            else:
                scale = max(float(np.abs(want).max()), 1.0)
                assert np.abs(got[name][i] - want).max() <= TOL[variant] * scale, (i, name)
        omega = sym["omega_a"] + sym["omega_h"]
        np.testing.assert_allclose(got["omega"][i], omega, rtol=TOL[variant], atol=TOL[variant])

"""The compiled C runtime against the symbolic model (issue 3, tests 1-5)."""

from __future__ import annotations

import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hqsym import so3, step
from hqsym.controller import build_controller
from hqsym.params import PARAM_NAMES, Params
from hqsym.runtime import CController, law_eval
from hqsym.sim import Kick, paper_scenario, simulate
from hqsym.step import Fallback, ReferenceController, Status
from tests import numpy_reference as npref
from tests.conftest import edge_law_inputs, random_law_inputs
from tests.helpers import law_rows

LAW = ("T", "omega", "zdot", "b1dot", "eta1")
U32 = 2.0**-24  # float32 unit roundoff
HEADER = Path(__file__).resolve().parents[1] / "generated" / "hqsym_runtime.h"


def _stack(res: dict[str, np.ndarray]) -> np.ndarray:
    return np.hstack([res[n] for n in LAW])


def _edge_cases(rng: np.random.Generator, params: Params):
    refs, meas, states = edge_law_inputs()
    # h eta1 at and around -delta
    r2, m2, s2 = random_law_inputs(rng, 60)
    for i in range(len(r2)):
        q0, _ = npref.q0_of(r2[i, 12:16], m2[i, 0:3] - r2[i, 0:3], m2[i, 3:6] - r2[i, 3:6],
                            s2[i, 0:3], r2[i, 6:9], params.as_dict())  # fmt: skip
        eta1 = s2[i, 3] * (-params.delta + [-1e-12, 0.0, 1e-12, -1e-6, 1e-6, 0.2][i % 6])
        axis = rng.normal(size=3)
        q1 = np.r_[eta1, np.sqrt(1 - eta1**2) * axis / np.linalg.norm(axis)]
        m2[i, 6:10] = npref.qmul(q1, q0)
    # 300 m position errors in every direction
    r3, m3, s3 = random_law_inputs(rng, 60)
    d = rng.normal(size=(60, 3))
    m3[:, 0:3] = r3[:, 0:3] + 300.0 * d / np.linalg.norm(d, axis=1, keepdims=True)
    return (np.vstack([refs, r2, r3]), np.vstack([meas, m2, m3]), np.vstack([states, s2, s3]))


def test_c_double_law_equals_symbolic(rng: np.random.Generator, params: Params) -> None:
    r1, m1, s1 = random_law_inputs(rng, 10000)
    r2, m2, s2 = _edge_cases(rng, params)
    refs, meas, states = np.vstack([r1, r2]), np.vstack([m1, m2]), np.vstack([s1, s2])
    sym = law_rows(refs, meas, states, params)
    c = law_eval(refs, meas, states, params, "double")
    err = np.linalg.norm(_stack(c) - _stack(sym), axis=1) / np.linalg.norm(_stack(sym), axis=1)
    assert err.max() <= 1e-12  # measured: 0 (the same operations in the same order)
    # every diagnostic of the batch entry, at its offset in the row
    for name in ("mu_norm", "one_plus_c", "q0", "mu", "omega01", "DvR", "omega1_star"):
        scale = 1 + np.linalg.norm(sym[name], axis=1)
        assert np.max(np.linalg.norm(c[name] - sym[name], axis=1) / scale) <= 1e-12, name
    # the jump decision agrees everywhere, including at h eta1 = -delta exactly
    jt = build_controller().jump_test
    from hqsym.evaluate import evaluate_mapped

    jump_sym = evaluate_mapped(jt, refs, meas, states, params.to_vector())["jump"][:, 0]
    jump_c = (states[:, 3] * c["eta1"][:, 0] <= -params.delta).astype(float)
    np.testing.assert_array_equal(jump_c, jump_sym)


def test_float32_within_its_derived_bound(rng: np.random.Generator, params: Params) -> None:
    """Bound: rel. error <= 2 beta + 32 u, beta = u || |J| |x| || / ||f||, u = 2^-24.

    beta is the first-order effect of rounding every input to float32, through the exact Jacobian
    J of the law (CasADi); 32 u covers the rounding of the ~900 operations, which accumulates like
    a random walk (sqrt(900) = 30). Within the flight envelope the bound is about 1e-6 to 1e-5.
    """
    refs, meas, states = random_law_inputs(rng, 2000)
    r2, m2, s2 = _edge_cases(rng, params)
    refs, meas, states = np.vstack([refs, r2]), np.vstack([meas, m2]), np.vstack([states, s2])
    sym = _stack(law_rows(refs, meas, states, params))
    f32 = _stack(law_eval(refs, meas, states, params, "float32"))
    x = ca.SX.sym("x", 36)
    p = ca.SX.sym("p", len(PARAM_NAMES))
    out = ca.vertcat(*build_controller().law(x[:19], x[19:29], x[29:36], p))
    J = ca.Function("J", [x, p], [ca.jacobian(out, x)]).map(len(refs))
    X = np.hstack([refs, meas, states])
    Jn = np.array(J(X.T, np.tile(params.to_vector()[:, None], len(refs))))
    Jn = Jn.reshape(Jn.shape[0], len(refs), 36).transpose(1, 0, 2)
    beta = U32 * np.linalg.norm(np.einsum("nij,nj->ni", np.abs(Jn), np.abs(X)), axis=1)
    beta /= np.linalg.norm(sym, axis=1)
    err = np.linalg.norm(f32 - sym, axis=1) / np.linalg.norm(sym, axis=1)
    assert np.all(err <= 2 * beta + 32 * U32)
    assert err.max() <= 1e-5  # the documented envelope (measured max ~1e-6)


def _run(sc, kind):
    return simulate(sc, kind)


def test_c_update_equals_python_reference_step_with_jumps() -> None:
    """30 s of the paper's scenario with two fast spins that force jumps."""
    sc = paper_scenario(h0=-1.0, duration=30.0, kicks=(
        Kick(10.0, (1.0, 0.0, 0.0), np.radians(300.0), 0.3),
        Kick(20.0, (0.0, 0.6, 0.8), np.radians(-320.0), 0.25)))  # fmt: skip
    ref = _run(sc, "symbolic")
    c = _run(sc, "c")
    assert ref["jumps"][-1] >= 2
    np.testing.assert_array_equal(c["h"], ref["h"])
    np.testing.assert_array_equal(np.diff(c["jumps"]), np.diff(ref["jumps"]))
    for key in ("p", "v", "q", "T", "omega", "eta1"):
        assert np.max(np.abs(c[key] - ref[key])) <= 1e-9, key  # measured: 0
    assert np.all(c["status"] == 0)


def test_sign_flipped_quaternions_give_identical_outputs(rng: np.random.Generator) -> None:
    res = simulate(paper_scenario(duration=4.0), "c")
    a, b = CController(), CController()
    for i in range(len(res["t"])):
        sp = np.r_[res["pd"][i], res["vd"][i], np.zeros(6), res["qd"][i], np.zeros(3)]
        sp[6:9] = -(np.radians(20) ** 2) * np.r_[res["pd"][i][:2], 0]
        ms = np.r_[res["p"][i], res["v"][i], res["q"][i]]
        sp2, ms2 = sp.copy(), ms.copy()
        if i == 0:  # the first sample fixes the branch: flipping q and qd together is invariant
            sp2[12:16] *= -1.0
            ms2[6:10] *= -1.0
        else:  # afterwards every quaternion gets an independent random sign; lifting undoes it
            sp2[12:16] *= rng.choice([-1.0, 1.0])
            ms2[6:10] *= rng.choice([-1.0, 1.0])
        oa, ob = a.update(sp, ms, 0.002), b.update(sp2, ms2, 0.002)
        assert oa.status == ob.status == Status.OK
        assert oa.T == ob.T and np.array_equal(oa.omega, ob.omega) and oa.h == ob.h
    np.testing.assert_array_equal(a.state["z"], b.state["z"])
    np.testing.assert_array_equal(a.state["b1"], b.state["b1"])


def _valid_inputs() -> tuple[np.ndarray, np.ndarray]:
    r = paper_scenario().reference.at(1.0)
    ms = np.r_[r.pd + 0.1, r.vd, so3.quat_mul(so3.quat_from_yaw(0.3), r.qd)]
    return r.vector(), ms


BAD = [np.nan, np.inf, -np.inf]


@pytest.mark.parametrize("variant", ["double", "float32"])
def test_bad_inputs_statuses_safe_output_and_state_unchanged(variant) -> None:
    sp, ms = _valid_inputs()
    cases = []
    for field in range(19):
        for v in BAD:
            bad = sp.copy()
            bad[field] = v
            want = Status.ERR_SETPOINT_QUAT if 12 <= field < 16 else Status.ERR_SETPOINT
            cases.append((bad, ms, 0.002, want))
    for field in range(10):
        for v in BAD:
            bad = ms.copy()
            bad[field] = v
            want = Status.ERR_MEASUREMENT_QUAT if field >= 6 else Status.ERR_MEASUREMENT
            cases.append((sp, bad, 0.002, want))
    zq = ms.copy()
    zq[6:10] = 0
    cases.append((sp, zq, 0.002, Status.ERR_MEASUREMENT_QUAT))
    zqd = sp.copy()
    zqd[12:16] = 0
    cases.append((zqd, ms, 0.002, Status.ERR_SETPOINT_QUAT))
    for dt in (0.0, -0.002, np.nan, np.inf, 1.5):
        cases.append((sp, ms, dt, Status.ERR_DT))
    for kind in ("c", "symbolic"):
        ctl = CController(variant=variant) if kind == "c" else ReferenceController()
        if kind == "symbolic" and variant == "float32":
            continue
        first = ctl.update(sp, ms, 0.002)
        assert first.status == Status.OK
        for bad_sp, bad_ms, dt, want in cases:
            before = ctl.state_bytes()
            out = ctl.update(bad_sp, bad_ms, dt)
            assert out.status == want, (bad_sp, bad_ms, dt)
            assert ctl.state_bytes() == before
            assert out.fallback in (Fallback.HOLD, Fallback.LEVEL)
            vals = np.r_[out.T, out.omega, out.eta1, out.h]
            assert np.all(np.isfinite(vals))
        # 0.1 s hold at the first rejections, then the level command
        assert ctl.monitor["rejection_streak"] == len(cases)
        # and recovery on the next valid input
        assert ctl.update(sp, ms, 0.002).status == Status.OK


def test_hold_then_level_fallback_and_monitor() -> None:
    sp, ms = _valid_inputs()
    c, r = CController(), ReferenceController()
    for ctl in (c, r):
        good = ctl.update(sp, ms, 0.002)
        bad = ms.copy()
        bad[3] = np.nan
        outs = [ctl.update(sp, bad, 0.04) for _ in range(4)]
        assert [o.fallback for o in outs] == [Fallback.HOLD] * 3 + [Fallback.LEVEL]
        assert outs[0].T == good.T and np.array_equal(outs[0].omega, good.omega)
        level = outs[-1]
        assert level.T == pytest.approx(0.9 * 0.080 * 9.81)
        # the level command rotates e3_body towards world-down: omega = kq e3 x R^T e3
        R = so3.quat_rot(ms[6:10])
        np.testing.assert_allclose(level.omega, 3.0 * np.cross([0, 0, 1.0], R.T @ [0, 0, 1.0]),
                                   atol=1e-12)  # fmt: skip
    m = c.monitor
    assert m["n_rejected"] == 4 and m["rejection_streak"] == 4
    assert m["n_status"][Status.ERR_MEASUREMENT] == 4 and m["n_status"][Status.OK] == 1


def test_corrupted_state_and_singular_set(params: Params) -> None:
    sp, ms = _valid_inputs()
    c = CController()
    assert c.update(sp, ms, 0.002).status == Status.OK
    for name, value in (("h", 0.0), ("h", 0.5), ("z", [np.nan, 0, 0]), ("b1", [0, np.inf, 0]),
                        ("has_prev", 7)):  # fmt: skip
        good = c.state
        c.set_state_field(name, value)
        before = c.state_bytes()
        assert c.update(sp, ms, 0.002).status == Status.ERR_STATE
        assert c.state_bytes() == before
        c.set_state_field(name, good[name])
    # free fall (ad = g e3) and thrust reversal (ad = 2 g e3) at exact hover
    hover = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
    hm = np.r_[np.zeros(6), 1.0, 0, 0, 0]
    for az in (params.g, 2 * params.g):
        bad = hover.copy()
        bad[8] = az
        c2 = CController()
        before = c2.state_bytes()
        assert c2.update(bad, hm, 0.002).status == Status.ERR_SINGULAR
        assert c2.state_bytes() == before
        assert c2.update(hover, hm, 0.002).status == Status.OK


def test_python_mirror_matches_the_c_header() -> None:
    """Status values and validation constants of hqsym.step equal the header's."""
    text = HEADER.read_text()
    for st in Status:
        m = re.search(rf"HQSYM_{st.name} = (\d+)", text)
        assert m and int(m.group(1)) == st.value, st.name
    consts = {"QUAT_NORM_TOL": step.QUAT_NORM_TOL, "DT_MAX": step.DT_MAX,
              "MAX_POSITION": step.MAX_POSITION, "MAX_VELOCITY": step.MAX_VELOCITY,
              "MAX_ACCELERATION": step.MAX_ACCELERATION, "MAX_JERK": step.MAX_JERK,
              "MAX_RATE": step.MAX_RATE, "MAX_STATE": step.MAX_STATE, "MU_MIN": step.MU_MIN,
              "ONE_PLUS_C_MIN": step.ONE_PLUS_C_MIN, "MIN_PARAM": step.MIN_PARAM,
              "MAX_PARAM": step.MAX_PARAM, "MAX_HOLD_TIME": step.MAX_HOLD_TIME}  # fmt: skip
    for name, value in consts.items():
        m = re.search(rf"#define HQSYM_{name} (\S+)", text)
        assert m and float(m.group(1)) == value, name
    for fb in Fallback:
        assert re.search(rf"HQSYM_FALLBACK_{fb.name} = {fb.value}", text)

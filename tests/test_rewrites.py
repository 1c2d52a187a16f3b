"""Proofs for the exact rewrites of issue 11: each new symbolic form equals the form it replaced, in
values and in derivatives (Jacobians with respect to every input), and the single-evaluation jump
tick equals the two-evaluation path.

The forms replaced, rebuilt here from their definitions (the law before the rewrites):

* ``q0 = q_t qd`` with ``b = -mu/|mu|``, ``c = a.b``,
  ``q_t = [sqrt((1+c)/2), a x b / sqrt(2(1+c))]``,
  ``omega01 = 2 vec(q0^-1 dq0/dt)`` and ``J = 2 vec(q0^-1 dq0/dv0)`` by AD of ``q0`` itself
  (now: ``q0 = u/|u|`` and ``vec(conj(u) du)/|u|^2``);
* ``v' = -R(q) e3 T/m + ...`` (now ``|mu|``), ``omega1* = (2 kz kV0/(k h)) (eta1 S(mu) -
  S(mu) S(eps1)) grad`` as matrices (now cross products), ``b1' = kb1 k h (-J^T R0^T) eps1`` as a
  matrix product (now matrix-vector products), ``omega = omega01 + R0^T(-omega1* - kq h eps1)``
  (now ``omega_a + h omega_h``);
* ``grad Vbar0`` by AD (now the law's closed form by default).
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hqsym import so3
from hqsym.controller import (
    ControllerSpec,
    _inputs,
    build_controller,
    law_expressions,
    project_box,
)
from hqsym.evaluate import evaluate_mapped
from hqsym.params import Params, SymbolicParams
from hqsym.position_law import ALGEBRAIC, SaturatedPD
from hqsym.runtime import CController
from tests.conftest import random_law_inputs
from tests.helpers import compile_shared, run_law

OUTPUTS = ("T", "omega", "zdot", "b1dot", "eta1")


def _law_before(spec: ControllerSpec, ref: ca.SX, meas: ca.SX, state: ca.SX, params: ca.SX):
    """The quaternion-form law as it was before the rewrites (AD gradient, normalised q_t)."""
    P = SymbolicParams(params, spec.param_names)
    pd, vd, ad, jd, qd, wd = (ref[0:3], ref[3:6], ref[6:9], ref[9:12], ref[12:16], ref[16:19])
    p, v, q = meas[0:3], meas[3:6], meas[6:10]
    z, h, b1 = state[0:3], state[3], state[4:7]
    e3 = ca.DM([0, 0, 1])
    p0, v0 = p - pd, v - vd
    ubar0, _, grad_v0, _ = spec.law.function("ad")(p0, v0, params)
    mu = ubar0 - spec.integral_saturation.sat(z, P.K) - P.g * e3 + ad
    mu_norm = ca.norm_2(mu)
    a = so3.quat_rot(qd)[:, 2]
    b = -mu / mu_norm
    c = ca.dot(a, b)
    q_t = ca.vertcat(ca.sqrt((1 + c) / 2), ca.cross(a, b) / ca.sqrt(2 * (1 + c)))
    q0 = so3.quat_mul(q_t, qd)
    R0 = so3.quat_rot(q0)
    T = P.m * mu_norm
    zdot = project_box(z, P.kz * grad_v0, P.z_max)
    vdot = -so3.quat_rot(q)[:, 2] * T / P.m + P.g * e3 + b1
    x = ca.vertcat(qd, pd, vd, ad, p, v, z)
    xdot = ca.vertcat(so3.quat_mul(qd, so3.nu(wd)) / 2, vd, ad, jd, v, vdot, zdot)
    seeds = ca.SX.zeros(x.numel(), 4)
    seeds[:, 0] = xdot
    for j in range(3):
        seeds[16 + j, 1 + j] = 1
    dq0 = ca.jtimes(q0, x, seeds)
    q0inv = so3.quat_inv(q0)
    omega01 = 2 * so3.quat_mul(q0inv, dq0[:, 0])[1:]
    J = ca.horzcat(*[2 * so3.quat_mul(q0inv, dq0[:, 1 + j])[1:] for j in range(3)])
    q1 = so3.quat_mul(q, so3.quat_inv(q0))
    eta1, eps1 = q1[0], q1[1:]
    Smu = so3.S(mu)
    omega1s = (2 * P.kz * P.kV0 * h / P.k) * (eta1 * Smu - Smu @ so3.S(eps1)) @ grad_v0
    omega = omega01 + R0.T @ (-omega1s - P.kq * h * eps1)
    b1dot = project_box(b1, P.kb1 * P.k * h * ((-J.T @ R0.T) @ eps1), P.b1_max)
    return {"T": T, "omega": omega, "zdot": zdot, "b1dot": b1dot, "eta1": eta1}


def _values_and_jacobians(spec: ControllerSpec, before: bool) -> ca.Function:
    ref, meas, state, params = _inputs(len(spec.param_names))
    e = (_law_before if before else law_expressions)(spec, ref, meas, state, params)
    X = ca.vertcat(ref, meas, state)
    out = ca.vertcat(*[e[n] for n in OUTPUTS])
    return ca.Function("f", [ref, meas, state, params], [out, ca.jacobian(out, X)])


def _inside(rng: np.random.Generator, params: Params, n: int):
    refs, meas, states = random_law_inputs(rng, n)
    states[:, 0:3] = 0.99 * params.z_max * np.tanh(states[:, 0:3] / params.z_max)
    return refs, meas, states


@pytest.mark.parametrize(
    "spec",
    [ControllerSpec(), ControllerSpec(gradient="ad"),
     ControllerSpec(law=SaturatedPD(ALGEBRAIC), integral_saturation=ALGEBRAIC)],
    ids=["default", "ad-gradient", "algebraic"],
)  # fmt: skip
def test_rewritten_law_equals_the_form_it_replaced(
    rng: np.random.Generator, params: Params, spec: ControllerSpec
) -> None:
    """Values to 1e-12 and Jacobians (11 x 36 per state) to 1e-9, normwise relative: the forms
    are algebraically equal, so only rounding separates them (measured ~1e-15 and ~1e-13). The
    law is defined on unit quaternions: the Jacobian columns of qd and q are taken along the
    sphere (projected with I - q q^T), where the old form, which scaled with |qd|, and the new,
    which normalises, agree; off the sphere neither is the law."""
    refs, meas, states = _inside(rng, params, 300)
    new, old = _values_and_jacobians(spec, False), _values_and_jacobians(spec, True)
    pv = params.to_vector()
    for i in range(len(refs)):
        (vn, jn), (vo, jo) = (
            [np.array(x) for x in f(refs[i], meas[i], states[i], pv)] for f in (new, old)
        )
        for cols, qq in ((slice(12, 16), refs[i, 12:16]), (slice(25, 29), meas[i, 6:10])):
            tangent = np.eye(4) - np.outer(qq, qq)
            jn[:, cols], jo[:, cols] = jn[:, cols] @ tangent, jo[:, cols] @ tangent
        assert np.linalg.norm(vn - vo) <= 1e-12 * (1 + np.linalg.norm(vo)), i
        assert np.linalg.norm(jn - jo) <= 1e-9 * (1 + np.linalg.norm(jo)), i


def test_law_is_affine_in_h(rng: np.random.Generator, params: Params) -> None:
    """omega and b1' (before its projection) are affine in h and T, zdot, eta1 do not depend on
    it: law(+1) + law(-1) = 2 law(0), and the split outputs rebuild the law at either h."""
    refs, meas, states = _inside(rng, params, 400)
    states[:, 4:7] *= 0.1  # inside the b1 box: no projection
    F = build_controller()
    pv = params.to_vector()
    at = {}
    for h in (1.0, -1.0, 0.0):
        s = states.copy()
        s[:, 3] = h
        at[h] = evaluate_mapped(F.law, refs, meas, s, pv)
    for name in OUTPUTS:
        mid = at[1.0][name] + at[-1.0][name]
        assert np.max(np.abs(mid - 2 * at[0.0][name])) <= 1e-13 * (1 + np.max(np.abs(mid)))
    split = evaluate_mapped(F.control_law, refs, meas, states, pv)
    h = states[:, 3:4]
    law = evaluate_mapped(F.law, refs, meas, states, pv)
    np.testing.assert_allclose(split["omega_a"] + h * split["omega_h"], law["omega"],
                               rtol=0, atol=1e-13 * (1 + np.abs(law["omega"]).max()))  # fmt: skip
    np.testing.assert_allclose(h * split["b1dot_h"], law["b1dot"], rtol=0,
                               atol=1e-13 * (1 + np.abs(law["b1dot"]).max()))  # fmt: skip


@pytest.mark.parametrize("variant", ["double", "float32"])
def test_jump_tick_equals_the_two_evaluation_path(
    rng: np.random.Generator, params: Params, variant: str
) -> None:
    """On states in the jump set, hqsym_update's single evaluation gives what evaluating the law
    again at -h gives (the path of ABI 2): the same jump, h, thrust, rate, flows and the same next
    state (on and off the b1 box). double: 1e-13 normwise; float32: its error bound, 1e-5."""
    refs, meas, states = random_law_inputs(rng, 600)
    F = build_controller()
    pv = params.to_vector()
    eta1 = evaluate_mapped(F.law, refs, meas, states, pv)["eta1"][:, 0]
    jump = states[:, 3] * eta1 <= -params.delta
    assert jump.sum() > 50
    refs, meas, states = refs[jump], meas[jump], states[jump]
    states[::3, 4] = np.sign(states[::3, 4]) * params.b1_max  # some on the b1 box
    after = states.copy()
    after[:, 3] *= -1
    two = evaluate_mapped(F.law, refs, meas, after, pv)  # the second evaluation, at -h
    tol = 1e-13 if variant == "double" else 1e-5
    ctl = CController(params, variant=variant)
    for i in range(len(refs)):
        ctl.reset()
        for key, sl in (("z", slice(0, 3)), ("b1", slice(4, 7))):
            ctl.set_state_field(key, states[i, sl])
        assert ctl.set_logic(float(states[i, 3])) == 0
        out = ctl.update(refs[i], meas[i], 0.002)
        assert out.status == 0 and out.jumped == 1 and out.h == after[i, 3]
        got = np.r_[out.T, out.omega, out.zdot, out.b1dot]
        want = np.r_[two["T"][i], two["omega"][i], two["zdot"][i], two["b1dot"][i]]
        assert np.linalg.norm(got - want) <= tol * (1 + np.linalg.norm(want)), i


# ---- Performance, second step: the statement schedule and the inline tanh ----


def _keys(ir) -> tuple[set[tuple], list[tuple]]:
    """Every operation of an IR as a hash-consed key (its name and its operands' keys: a load
    or a constant by what it is), and each output's key in order: two IRs with the same keys
    compute the same operations on the same operands and store the same values."""
    from hqsym.symbolic.ir import Op

    keys: list[tuple] = []
    for v in ir.values:
        keys.append((v.op, tuple(keys[a] for a in v.args)) if isinstance(v, Op) else (v,))
    ops = {k for k, v in zip(keys, ir.values, strict=True) if isinstance(v, Op)}
    return ops, [(o.index, o.nz, keys[o.value]) for o in ir.outputs]


def test_scheduled_bodies_are_the_same_operations() -> None:
    """hqsym.codegen.passes.schedule reorders the values of an IR: every body computes exactly
    the operations of the canonical IR, on the same operands, and stores the same values; and
    every operand comes before its reader (IR.validate)."""
    from hqsym import codegen
    from hqsym.codegen.passes.schedule import schedule
    from hqsym.designs.design import default_design

    d = default_design()
    for fs in codegen.function_specs(d):
        ir = codegen.function_ir(fs.build(d))
        after = schedule(ir)
        after.validate()
        assert after.values != ir.values, fs.name  # it does reorder
        assert _keys(ir) == _keys(after), fs.name


def _compiled_law(tmp: Path, real: str, schedule: bool, reciprocals: bool = True) -> object:
    """The paper's law file compiled (:func:`_law_source`)."""
    import shutil

    if (shutil.which("cc") or shutil.which("gcc")) is None:
        pytest.skip("no C compiler")
    src = _law_source(real, schedule, reciprocals)
    return compile_shared(tmp, f"law_{real}_{int(schedule)}_{int(reciprocals)}", src)


def _law_source(real: str, schedule: bool, reciprocals: bool = True) -> str:
    """The paper's law file, with or without the schedule and the flat law's shared reciprocals
    (hqsym.codegen.passes.reciprocal): the switches of hqsym.codegen.functions, which reads
    them."""
    from hqsym import codegen
    from hqsym.designs.design import default_design

    d = default_design()
    fs = codegen.function_specs(d)[0]
    ir = codegen.function_ir(fs.build(d))
    ctx = codegen._context(d, None)
    sfx = "_f32" if real == "float" else ""
    saved = codegen.functions.SCHEDULE, codegen.functions.SHARE_RECIPROCALS
    try:
        codegen.functions.SCHEDULE, codegen.functions.SHARE_RECIPROCALS = schedule, reciprocals
        stamp = codegen._stamp(fs, ctx, real, ir)
        return codegen._c_source(fs, ir, real, sfx, stamp, "hqsym").text
    finally:
        codegen.functions.SCHEDULE, codegen.functions.SHARE_RECIPROCALS = saved


@pytest.mark.parametrize("real", ["double", "float"])
def test_scheduled_law_is_bit_identical(tmp_path: Path, rng: np.random.Generator,
                                        params: Params, real: str) -> None:  # fmt: skip
    """The law compiled from the scheduled body equals the one compiled in CasADi's order, bit
    for bit, through both entries (the same IEEE operations on the same operands)."""
    assert _law_source(real, False) != _law_source(real, True)  # the switch does reorder
    refs, meas, states = _inside(rng, params, 300)
    rows = (refs, meas, states, np.tile(params.to_vector(), (len(refs), 1)))
    libs = {s: _compiled_law(tmp_path, real, s) for s in (False, True)}
    for entry in ("flat", "table"):
        a, b = (run_law(libs[s], real, entry, rows) for s in (False, True))
        assert a.tobytes() == b.tobytes(), entry


def test_inline_tanh_law_equals_the_symbolic_law(tmp_path: Path, rng: np.random.Generator,
                                                 params: Params) -> None:  # fmt: skip
    """The flat entry (hqsym's inline tanh, what update calls) against CasADi's evaluation of
    the symbolic law, and against the pointer-table entry (libm's tanh, as CasADi): values to
    1e-12 normwise; the pointer-table entry is CasADi's bit for bit. The symbolic law itself is
    unchanged (its Jacobians are CasADi's, untouched); only the C evaluation of tanh differs,
    within 1 ulp (tests/test_tanh.py). The flat law is built without its shared reciprocals
    here, so that only the tanh differs (tests/test_reciprocal.py bounds the reciprocals)."""
    refs, meas, states = random_law_inputs(rng, 1000)
    pv = params.to_vector()
    rows = (refs, meas, states, np.tile(pv, (len(refs), 1)))
    lib = _compiled_law(tmp_path, "double", True, reciprocals=False)
    flat, table = run_law(lib, "double", "flat", rows), run_law(lib, "double", "table", rows)
    F = build_controller().control_law
    sym = np.array([np.concatenate([np.ravel(np.array(o)) for o in F(refs[i], meas[i], states[i],
                                                                      pv)])
                    for i in range(len(refs))])  # fmt: skip
    assert table.tobytes() == sym.tobytes()
    err = np.linalg.norm(flat - sym, axis=1) / np.linalg.norm(sym, axis=1)
    assert err.max() <= 1e-12, err.max()
    assert np.mean(np.all(flat == sym, axis=1)) > 0.2  # mostly the same bits

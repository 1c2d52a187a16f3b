"""The flat law's shared reciprocals (hqsym.codegen.passes.reciprocal): a rewrite that changes
the rounding, in update's law only, and its error bound (docs/runtime.md, "Shared reciprocals").

* Locally, argued in the pass's doc: ``fl(x fl(1/d))`` is within 1 ulp of ``fl(x/d)``; checked
  here on a million random quotients per precision (numpy's IEEE arithmetic, an independent
  truth), and the exact forms (``x/2^k -> x * 2^-k``, ``2/d -> 2 fl(1/d)``) bit for bit.
* Through the law, per output ``i`` and row: ``|f_new,i - f_old,i| <= C_old,i + C_new,i`` with
  ``C_i = u sum_j w_j |df_i/de_j|`` the first-order forward error bound of an evaluation (every
  rounded operation ``j`` of the body's IR multiplied by ``1 + e_j``, ``|e_j| <= w_j u``:
  ``w = 1`` for a correctly rounded operation, ``2.06`` for hq_tanh, within 1.03 ulp; the
  exact ones, ``twice``, ``neg``, ``fabs``, the guards, clamps and comparisons, ``w = 0``): each
  computed output is within its ``C_i`` of the exact law, to first order, so two evaluations are
  within the sum. The derivatives are CasADi's, of a model built from the IR itself. Measured on
  the C compiled with and without the pass, in double and float32.
* The float32 flat law with the pass stays within the runtime's float32 bound ``2 beta + 32 u``
  (docs/runtime.md, "float32: the error bound"), against CasADi's evaluation of the symbolic law.
* The pointer-table entries (``hqsym eval --backend c``) and every other function are untouched:
  their IR is the same with and without the pass, and the committed double pointer-table law is
  CasADi's evaluation bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

from hqsym import codegen
from hqsym.codegen.passes.reciprocal import share_reciprocals
from hqsym.designs.design import default_design
from hqsym.symbolic.controller import build_controller
from hqsym.symbolic.ir import IR, Const, Input, Op, op_counts
from tests.conftest import edge_law_inputs, random_law_inputs
from tests.helpers import compile_shared, run_law

U = {"double": 2.0**-53, "float": 2.0**-24}
DTYPE = {"double": np.float64, "float": np.float32}
EXACT_OPS = {"twice", "neg", "fabs", "guard_gt", "clamp", "if_else_zero", "lt", "le", "eq", "ne",
             "not", "and", "or", "fmin", "fmax"}  # fmt: skip
"""Operations whose result is exact (no rounding): ``w = 0`` in the bound."""
TANH_ULPS = 1.03
"""hq_tanh's rigorous bound (docs/runtime.md, "tanh: hqsym's own"): 1.03 ulp <= 2.06 u relative."""


def _flat_ir(real: str, reciprocals: bool) -> IR:
    d = default_design()
    fs = codegen.function_specs(d)[0]
    saved = codegen.functions.SHARE_RECIPROCALS
    try:
        codegen.functions.SHARE_RECIPROCALS = reciprocals
        return codegen.body_ir(fs.name, codegen.function_ir(fs.build(d)), real, flat=True)
    finally:
        codegen.functions.SHARE_RECIPROCALS = saved


def _law_source(real: str, reciprocals: bool) -> str:
    d = default_design()
    fs = codegen.function_specs(d)[0]
    ir = codegen.function_ir(fs.build(d))
    sfx = "_f32" if real == "float" else ""
    saved = codegen.functions.SHARE_RECIPROCALS
    try:
        codegen.functions.SHARE_RECIPROCALS = reciprocals
        stamp = codegen._stamp(fs, codegen._context(d, None), real, ir)
        return codegen._c_source(fs, ir, real, sfx, stamp, "hqsym").text
    finally:
        codegen.functions.SHARE_RECIPROCALS = saved


@pytest.fixture(scope="module")
def laws(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, bool], Any]:
    """(precision, with the pass) -> the paper's law file compiled."""
    tmp = tmp_path_factory.mktemp("reciprocal")
    return {(real, on): compile_shared(tmp, f"law_{real}_{int(on)}", _law_source(real, on))
            for real in ("double", "float") for on in (False, True)}  # fmt: skip


def _rows(n: int) -> tuple[np.ndarray, ...]:
    """``n`` random law inputs and the edge cases, at the defaults (2/3) and at parameters drawn
    around them (each times e^N(0, 0.1), 1/3)."""
    rng = np.random.default_rng(20261222)
    r1, m1, s1 = random_law_inputs(rng, n)
    r2, m2, s2 = edge_law_inputs()
    refs, meas, states = np.vstack([r1, r2]), np.vstack([m1, m2]), np.vstack([s1, s2])
    d = default_design()
    p = np.tile(d.vector(d.default_params()), (len(refs), 1))
    drawn = rng.random(len(refs)) < 1 / 3
    p[drawn] *= np.exp(0.1 * rng.normal(size=(int(drawn.sum()), p.shape[1])))
    return refs, meas, states, p


def _first_order_bound(ir: IR, x: np.ndarray, u: float) -> np.ndarray:
    """``C_i`` of the module doc for every row of ``x`` (the inputs concatenated) and output."""
    n_in = [sp.nnz for sp in ir.inputs]
    off = np.cumsum([0, *n_in])
    xs = ca.SX.sym("x", int(off[-1]))
    rounded = [k for k, v in enumerate(ir.values) if isinstance(v, Op) and v.op not in EXACT_OPS]
    eps = ca.SX.sym("e", len(rounded))
    where = {k: i for i, k in enumerate(rounded)}
    weight = [2 * TANH_ULPS if ir.values[k].op == "hq_tanh" else 1.0 for k in rounded]  # type: ignore[union-attr]
    ops: dict[str, Any] = {
        "add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b,
        "div": lambda a, b: a / b, "sq": lambda a: a * a, "twice": lambda a: 2 * a,
        "neg": lambda a: -a, "fabs": ca.fabs, "sqrt": ca.sqrt, "hq_tanh": ca.tanh,
        "guard_gt": lambda a, _c: a, "clamp": lambda a, c: ca.fmin(ca.fmax(a, -c), c),
        "if_else_zero": lambda c, a: ca.if_else(c, a, 0), "lt": lambda a, b: a < b,
        "le": lambda a, b: a <= b, "not": ca.logic_not, "and": ca.logic_and,
    }  # fmt: skip
    val: list[Any] = []
    for k, v in enumerate(ir.values):
        if isinstance(v, Input):
            e = xs[int(off[v.index]) + v.nz]
        elif isinstance(v, Const):
            e = ca.SX(v.value)
        else:
            e = ops[v.op](*(val[a] for a in v.args))
            if k in where:
                e = e * (1 + eps[where[k]])
        val.append(e)
    outs = ca.vertcat(*(val[o.value] for o in sorted(ir.outputs, key=lambda o: (o.index, o.nz))))
    J = ca.substitute(ca.jacobian(outs, eps), eps, ca.DM.zeros(len(rounded)))
    g = ca.Function("bound", [xs], [ca.mtimes(ca.fabs(J), ca.DM(weight))])
    return u * np.array(g.map(len(x))(x.T)).T


def test_the_pass_shares_the_flat_laws_divisions_only() -> None:
    """The paper's flat law: 33 divisions -> 6 (one reciprocal each of m, K, |mu|,
    sqrt(|u_t/|mu||^2); the single divisions by |u_t/|mu||^2 and by k stay), in both
    precisions; every other body (the pointer tables, the diagnostics, ...) the same IR with the
    pass on or off."""
    d = default_design()
    for real in ("double", "float"):
        before, after = _flat_ir(real, False), _flat_ir(real, True)
        assert op_counts(before)["div"] == 33 and op_counts(after)["div"] == 6, real
        assert "4 division(s) by a power of two" in after.notes[-2], after.notes
        for fs in codegen.function_specs(d):
            ir = codegen.function_ir(fs.build(d))
            saved = codegen.functions.SHARE_RECIPROCALS
            try:
                codegen.functions.SHARE_RECIPROCALS = False
                off = codegen.body_ir(fs.name, ir, real, flat=False)
            finally:
                codegen.functions.SHARE_RECIPROCALS = saved
            assert codegen.body_ir(fs.name, ir, real, flat=False) == off, (fs.name, real)


@pytest.mark.parametrize("real", ["double", "float"])
def test_a_shared_reciprocal_is_within_one_ulp_of_the_division(real: str) -> None:
    """The local bound, against numpy's IEEE arithmetic: fl(x fl(1/d)) - fl(x/d) is at most one
    ulp (of fl(x/d)), over quotients of 24 binades; the exact forms are bit for bit."""
    dt = DTYPE[real]
    rng = np.random.default_rng(5)
    x = (rng.uniform(-1, 1, 10**6) * 2.0 ** rng.integers(-12, 12, 10**6)).astype(dt)
    d = (rng.uniform(0.5, 1, 10**6) * 2.0 ** rng.integers(-12, 12, 10**6)).astype(dt)
    one, two, half = dt(1), dt(2), dt(0.5)
    q, r = x / d, one / d
    ulps = np.abs(x * r - q) / np.spacing(np.abs(q))
    assert ulps.max() == 1.0  # reached: the bound is tight
    assert (x * r != q).mean() > 0.1
    np.testing.assert_array_equal(r * half, one / (two * d))  # 0.5 fl(1/d) = fl(1/(2d))
    np.testing.assert_array_equal(two * r, two / d)  # 2 fl(1/d) = fl(2/d)
    np.testing.assert_array_equal(x * dt(0.125), x / dt(8))  # x/2^k = x 2^-k


def test_exact_forms_of_a_small_function() -> None:
    """On a small function the pass rewrites x/4 (exact), 2/d and y/d (shared), z/(2d) (0.5 r)
    and keeps w/e (e divides once)."""
    x, y, z, w, dd, e = (ca.SX.sym(n) for n in "xyzwde")
    F = ca.Function("f", [ca.vertcat(x, y, z, w, dd, e)],
                    [ca.vertcat(x / 4, 2 / dd, y / dd, z / (2 * dd), w / e)])  # fmt: skip
    ir = codegen.function_ir(F)
    out = share_reciprocals(ir)
    assert op_counts(ir)["div"] == 5 and op_counts(out)["div"] == 2
    assert out.notes[-1].startswith("reciprocals: 1 division(s) by a power of two")


def check_within_first_order_bound(laws: dict[tuple[str, bool], Any], real: str,
                                   rows: tuple[np.ndarray, ...], flat_ir: Callable[[str, bool], IR],
                                   most: float) -> None:  # fmt: skip
    """The flat law compiled without and with a rounding-changing pass (``laws[(real, on)]``)
    on ``rows``: both finite, ``|f_new - f_old| <= C_old + C_new`` per output and row (the
    first-order bounds of ``flat_ir(real, on)``), the pass changes some rounding, and the
    largest difference is at most ``most`` of its bound."""
    dt = DTYPE[real]
    rows = tuple(np.asarray(a, dtype=dt) for a in rows)
    old = run_law(laws[(real, False)], real, "flat", rows).astype(float)
    new = run_law(laws[(real, True)], real, "flat", rows).astype(float)
    assert np.all(np.isfinite(old)) and np.all(np.isfinite(new))
    x = np.hstack([r.astype(float) for r in rows])
    bound = sum(_first_order_bound(flat_ir(real, on), x, U[real]) for on in (False, True))
    diff = np.abs(new - old)
    assert np.all(diff <= bound), (diff / np.maximum(bound, 1e-300)).max(axis=0)
    assert (diff > 0).any()  # the pass does change the rounding
    assert (diff / np.where(diff > 0, bound, 1.0)).max() <= most


@pytest.mark.parametrize("real", ["double", "float"])
def test_the_flat_law_stays_within_its_first_order_bound(laws: dict[tuple[str, bool], Any],
                                                          real: str) -> None:  # fmt: skip
    """|f_new - f_old| <= C_old + C_new per output and row (module doc) on 1000 random rows and
    the edge cases, for the C compiled with and without the pass. Measured: at most 0.21 of the
    bound in double, 0.14 in float32 (docs/runtime.md, with the ulps per output)."""
    check_within_first_order_bound(laws, real, _rows(1000), _flat_ir, 0.5)  # measured 0.21


def test_the_float32_flat_law_is_within_the_runtimes_float32_bound(
    laws: dict[tuple[str, bool], Any],
) -> None:
    """The float32 flat law with the pass (what the M4F update calls) against CasADi's
    evaluation of the symbolic law in double: ||f32 - f|| / ||f|| <= 2 beta + 32 u per row, beta
    = u || |J| |x| || / ||f|| (docs/runtime.md) with J the law's Jacobian in its 16 outputs."""
    rows = _rows(1000)
    f32 = run_law(laws[("float", True)], "float", "flat",
                  tuple(np.asarray(a, dtype=np.float32) for a in rows)).astype(float)  # fmt: skip
    law = build_controller().control_law
    X = np.hstack(rows)
    xs = ca.SX.sym("x", X.shape[1])
    n = np.cumsum([0, 19, 10, 7, X.shape[1] - 36])
    out = ca.vertcat(*law(*(xs[int(n[i]) : int(n[i + 1])] for i in range(4))))
    G = ca.Function("G", [xs], [out, ca.mtimes(ca.fabs(ca.jacobian(out, xs)), ca.fabs(xs))])
    f, jx = (np.array(a).T for a in G.map(len(X))(X.T))
    u = U["float"]
    beta = u * np.linalg.norm(jx, axis=1) / np.linalg.norm(f, axis=1)
    err = np.linalg.norm(f32 - f, axis=1) / np.linalg.norm(f, axis=1)
    assert np.all(err <= 2 * beta + 32 * u), (err / (2 * beta + 32 * u)).max()


def test_the_pointer_table_entry_is_casadis_bit_for_bit(laws: dict[tuple[str, bool], Any]) -> None:
    """The pointer-table entry of the file the pass ran on (``hqsym eval --backend c``, libm's
    tanh, every division) equals CasADi's evaluation bit for bit; the flat entry (hq_tanh and
    the shared reciprocals) is within 1e-12 of it normwise (docs/runtime.md; measured 2.3e-16)."""
    rows = _rows(300)
    table = run_law(laws[("double", True)], "double", "table", rows)
    flat = run_law(laws[("double", True)], "double", "flat", rows)
    F = build_controller().control_law
    sym = np.array([np.concatenate([np.ravel(np.array(o)) for o in F(*(r[i] for r in rows))])
                    for i in range(len(rows[0]))])  # fmt: skip
    assert table.tobytes() == sym.tobytes()
    err = np.linalg.norm(flat - sym, axis=1) / np.linalg.norm(sym, axis=1)
    assert err.max() <= 1e-12, err.max()


def test_committed_law_has_the_pass() -> None:
    """generated/: the flat bodies divide 6 times (4 shared reciprocals ``1./x``), the
    pointer-table bodies 33."""
    gen = Path(__file__).resolve().parents[1] / "generated"
    for sfx, one in (("", "(1./"), ("_f32", "(1.f/")):
        text = (gen / f"hqsym_control_law{sfx}.c").read_text()
        flat = text[text.index("_flat_body(") :]
        table = text[: text.index("_flat_body(")]
        assert flat.count(one) >= 4, sfx
        assert table.count("/") - table.count("/*") - table.count("*/") >= 33, sfx


def test_the_header_says_whether_the_flat_law_shares_reciprocals(monkeypatch) -> None:
    """The flat law's declaration names the shared reciprocals exactly when the pass is on:
    hqsym.codegen.headers reads hqsym.codegen.functions' switch at each rendering."""
    note = "dividing by shared reciprocals"

    def header() -> str:
        return next(f.text for f in codegen.render() if f.name == "hqsym_generated.h")

    assert note in header()
    monkeypatch.setattr(codegen.functions, "SHARE_RECIPROCALS", False)
    assert note not in header()

"""The flat law's cancelled factors (hqsym.codegen.passes.cancel): ``L (t' (x (1/L))) -> t' x``
and ``K (t' (x (1/K))) -> t' x``, in update's law only, and their error bound (docs/runtime.md,
"Cancelled factors").

* What it rewrites: in the paper's flat law (both precisions) 9 pairs in 9 products (``K`` in the
  three components of ``Sat_K(z)'``, ``L`` in ``Sat_L(s)'`` and in its derivative along ``v0``),
  no product left with both a parameter and its reciprocal, 16 multiplications fewer; every
  other body (the pointer tables, the diagnostics, the jump test) the same IR with the pass or
  without; only the inputs it is given (the parameters whose rule excludes 0) cancel.
* Locally, argued in the pass's doc: the new root is within ``(n_old + n_new) u`` relatively, 5
  ulp, of the old one; checked on a million random products per precision over the whole rule
  interval of ``K`` and ``L`` (numpy's IEEE arithmetic).
* Through the law, per output and row: ``|f_new - f_old| <= C_old + C_new`` with ``C`` the
  first-order forward error bound of each evaluation (tests/test_reciprocal.py's
  ``_first_order_bound``), on the C compiled with and without the pass (the rest of the pipeline
  as generated: guards, clamps, shared reciprocals), in double and float32, at the defaults,
  around them and with ``K`` and ``L`` over four decades.
* The committed float32 flat law (what the M4F update calls) stays within the runtime's float32
  bound ``2 beta + 32 u`` against CasADi's evaluation of the symbolic law.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

from hqsym import codegen
from hqsym.codegen.passes.cancel import cancel_factors
from hqsym.designs.design import default_design
from hqsym.symbolic.controller import build_controller
from hqsym.symbolic.ir import IR, Const, Input, Op, Output, Sparsity, op_counts
from tests.helpers import compile_shared, run_law
from tests.test_reciprocal import DTYPE, U, check_within_first_order_bound
from tests.test_reciprocal import _rows as _rows_around_defaults

GENERATED = Path(__file__).resolve().parents[1] / "generated"
L_INDEX, K_INDEX = 4, 10
"""``params[4] = L``, ``params[10] = K`` (hqsym.symbolic.params.PARAM_NAMES)."""


def _built() -> tuple[Any, IR, Any]:
    d = default_design()
    built = [(fs, codegen.function_ir(fs.build(d))) for fs in codegen.function_specs(d)]
    plans = codegen.guard_plans(d, {fs.name: ir for fs, ir in built})
    fs, ir = built[0]
    assert fs.name == "control_law"
    return fs, ir, plans[fs.name]


def _flat_ir(real: str, cancel: bool) -> IR:
    """The flat law's IR as generated (guards, clamps, float32, hq_tanh, shared reciprocals),
    with the pass or without."""
    fs, ir, plan = _built()
    nonzero = codegen.nonzero_inputs(default_design()) if cancel else ()
    return codegen.body_ir(fs.name, ir, real, flat=True, guards=plan, nonzero=nonzero)


def _law_source(real: str, cancel: bool) -> str:
    """The law's file as ``hqsym generate`` writes it, with the pass in the flat body or not."""
    d = default_design()
    fs, ir, plan = _built()
    sfx = "_f32" if real == "float" else ""
    stamp = codegen._stamp(fs, codegen._context(d, None), real, ir)
    nonzero = codegen.nonzero_inputs(d) if cancel else frozenset()
    return codegen._c_source(fs, ir, real, sfx, stamp, "hqsym", plan, nonzero).text


def _pairs_left(ir: IR, index: int) -> int:
    """The products of ``ir`` whose operands include parameter ``index`` and whose other
    operand's product tree divides by it (``x (1/p)`` or ``x / p``) one level down."""
    values = ir.values
    p = next(k for k, v in enumerate(values) if v == Input(3, index))
    recips = {k for k, v in enumerate(values) if isinstance(v, Op) and v.op == "div"
              and v.args[1] == p}  # fmt: skip

    def divides(k: int, depth: int) -> bool:
        v = values[k]
        if k in recips:
            return True
        if depth == 0 or not (isinstance(v, Op) and v.op in ("mul", "neg", "twice")):
            return False
        return any(divides(a, depth - 1) for a in v.args)

    return sum(1 for v in values if isinstance(v, Op) and v.op == "mul" and p in v.args
               and divides(v.args[1 - v.args.index(p)], 6))  # fmt: skip


def test_the_pass_cancels_K_and_L_in_the_flat_law_only() -> None:
    """9 pairs in 9 products, both precisions; no product of K or L with a tree dividing by it
    left (3 of K and 6 of L before); 16
    multiplications fewer; the divisions the same; every other body unchanged."""
    d = default_design()
    for real in ("double", "float"):
        before, after = _flat_ir(real, False), _flat_ir(real, True)
        assert any(n.startswith("cancelled factors: 9 pair(s)") and "in 9 product(s)" in n
                   for n in after.notes), after.notes  # fmt: skip
        assert (_pairs_left(before, K_INDEX), _pairs_left(before, L_INDEX)) == (3, 6)
        assert (_pairs_left(after, K_INDEX), _pairs_left(after, L_INDEX)) == (0, 0)
        ob, oa = op_counts(before), op_counts(after)
        assert ob["mul"] - oa["mul"] == 16 and ob["div"] == oa["div"], (ob, oa)
    built = [(fs, codegen.function_ir(fs.build(d))) for fs in codegen.function_specs(d)]
    plans = codegen.guard_plans(d, {fs.name: ir for fs, ir in built})
    nonzero = codegen.nonzero_inputs(d)
    for fs, ir in built:
        for real in ("double", "float"):
            with_, without = (codegen.body_ir(fs.name, ir, real, flat=False,
                                              guards=plans.get(fs.name), nonzero=nz)
                              for nz in (nonzero, ()))  # fmt: skip
            assert with_ == without, (fs.name, real)


def test_only_the_given_inputs_cancel() -> None:
    """``nonzero_inputs``: the paper's parameters whose rule interval excludes 0 (not the boxes
    z_max, b1_max, b_max, which may be 0, nor any setpoint, measurement or state)."""
    nz = codegen.nonzero_inputs(default_design())
    assert nz == frozenset((3, k) for k in range(12))


def test_exact_forms_of_a_small_function() -> None:
    """As CasADi builds them: p (a (b/p)) -> a b; (p x)(y/p) -> x y; -(p (2 (x/p))) -> -(2 x);
    q (a (x/q)) kept (q not given); b/p, shared with (b/p) w, kept for it; p ((p a)((b/p)(y/p)))
    -> a (b y) (the inner product first, then the outer). And as the passes before build them:
    p (a (1/p)) and p (a inv(p)) -> a. Every value equal to the cancelled form's."""
    v = ca.SX.sym("v", 7)
    p, q, a, b, x, y, w = (v[i] for i in range(7))
    F = ca.Function("f", [v], [ca.vertcat(p * (a * (b / p)), (p * x) * (y / p),
                                          -(p * (2 * (x / p))), q * (a * (x / q)), (b / p) * w,
                                          p * ((p * a) * ((b / p) * (y / p))))])  # fmt: skip
    ir = codegen.function_ir(F)
    out = cancel_factors(ir, {(0, 0)})
    assert out.notes[-1].startswith("cancelled factors: 5 pair(s) p (1/p) in 5 product(s)")
    assert (op_counts(ir)["mul"], op_counts(out)["mul"]) == (12, 7)
    rng = np.random.default_rng(3)
    X = rng.uniform(0.5, 2.0, (200, 7))
    G = ca.Function("g", [v], [ca.vertcat(a * b, x * y, -(2 * x), q * (a * (x / q)), (b / p) * w,
                                          a * (b * y))])  # fmt: skip
    want = np.array(G.map(200)(X.T)).T
    got = np.array([_eval(out, row) for row in X])
    assert got.tobytes() == want.tobytes()  # each the one rounding order of the cancelled form
    # div(1, p) and inv(p), hand-built: p (a (1/p)) and p (a inv(p))
    sp = ir.inputs[0]
    vals = [
        Input(0, 0),
        Input(0, 2),
        Const(1.0),
        Op("div", (2, 0)),
        Op("mul", (1, 3)),
        Op("mul", (0, 4)),
        Op("inv", (0,)),
        Op("mul", (1, 6)),
        Op("mul", (0, 7)),
    ]
    hand = IR("h", vals, [Output(0, 0, 5), Output(0, 1, 8)], (sp,),
              (Sparsity(2, 1, (0, 2), (0, 1)),), ("i0",), ("o0",))  # fmt: skip
    done = cancel_factors(hand, {(0, 0)})
    assert [done.values[o.value] for o in done.outputs] == [Input(0, 2), Input(0, 2)]


def _eval(ir: IR, x: np.ndarray) -> list[float]:
    """``ir`` evaluated in double on the one input ``x`` (a small evaluator for the test)."""
    ops = {"add": lambda s, t: s + t, "sub": lambda s, t: s - t, "mul": lambda s, t: s * t,
           "div": lambda s, t: s / t, "neg": lambda s: -s, "twice": lambda s: 2 * s,
           "inv": lambda s: 1 / s}  # fmt: skip
    val: list[float] = []
    for v in ir.values:
        if isinstance(v, Input):
            val.append(float(x[v.nz]))
        elif isinstance(v, Const):
            val.append(v.value)
        else:
            val.append(ops[v.op](*(val[a] for a in v.args)))
    return [val[o.value] for o in sorted(ir.outputs, key=lambda o: o.nz)]


@pytest.mark.parametrize("real", ["double", "float"])
def test_a_cancelled_product_is_within_five_ulps(real: str) -> None:
    """The local bound, against numpy's IEEE arithmetic: fl(p fl(t fl(x fl(1/p)))) and fl(t x)
    are within 5 ulp (of the new value) for p over the whole rule interval [1e-6, 1e4] of K and
    L, t = tanh' in (0, 1], x over 24 binades. Measured: 3 ulp in both precisions."""
    dt = DTYPE[real]
    rng = np.random.default_rng(11)
    n = 10**6
    p = (10.0 ** rng.uniform(-6, 4, n)).astype(dt)
    t = rng.uniform(0, 1, n).astype(dt)
    x = (rng.uniform(-1, 1, n) * 2.0 ** rng.integers(-12, 12, n)).astype(dt)
    old = p * (t * (x * (dt(1) / p)))
    new = t * x
    ulps = np.abs(old.astype(float) - new.astype(float)) / np.spacing(np.abs(new))
    assert ulps.max() <= 5.0, ulps.max()
    assert (old != new).mean() > 0.1  # the pass does change the rounding


def _rows_wide(n: int) -> tuple[np.ndarray, ...]:
    """Law inputs around the defaults (tests/test_reciprocal.py's rows) and ``n`` more with K and L
    each at its default times 10^U(-2, 2) (the other parameters around their defaults)."""
    refs, meas, states, p = _rows_around_defaults(1000)
    rng = np.random.default_rng(20270101)
    idx = rng.integers(0, len(refs), n)
    q = p[idx].copy()
    q[:, [K_INDEX, L_INDEX]] *= 10.0 ** rng.uniform(-2, 2, (n, 2))
    return (np.vstack([refs, refs[idx]]), np.vstack([meas, meas[idx]]),
            np.vstack([states, states[idx]]), np.vstack([p, q]))  # fmt: skip


@pytest.fixture(scope="module")
def laws(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, bool], Any]:
    """(precision, with the pass) -> the paper's law file compiled (as generated but for it)."""
    tmp = tmp_path_factory.mktemp("cancel")
    return {(real, on): compile_shared(tmp, f"law_{real}_{int(on)}", _law_source(real, on))
            for real in ("double", "float") for on in (False, True)}  # fmt: skip


@pytest.mark.parametrize("real", ["double", "float"])
def test_the_flat_law_stays_within_its_first_order_bound(laws: dict[tuple[str, bool], Any],
                                                          real: str) -> None:  # fmt: skip
    """|f_new - f_old| <= C_old + C_new per output and row on 1,000 rows around the defaults, the
    edge cases and 500 rows with K and L over four decades, for the C compiled with and without
    the pass. Measured: at most 0.08 of the bound in both precisions (docs/runtime.md, with the
    ulps per output)."""
    check_within_first_order_bound(laws, real, _rows_wide(500), _flat_ir, 0.25)  # measured 0.08


def test_the_committed_float32_flat_law_is_within_the_runtimes_float32_bound(
    tmp_path: Path,
) -> None:
    """generated/hqsym_control_law_f32.c's flat entry (every pass: what the M4F update calls)
    against CasADi's evaluation of the symbolic law in double: ||f32 - f|| / ||f|| <= 2 beta +
    32 u per row, beta = u || |J| |x| || / ||f|| (docs/runtime.md), on the rows of the bound
    above; and it is the pipeline's (the source this test renders, bit for bit)."""
    text = (GENERATED / "hqsym_control_law_f32.c").read_text()
    assert text == _law_source("float", True)
    lib = compile_shared(tmp_path, "committed_f32", text)
    rows = _rows_wide(500)
    f32 = run_law(lib, "float", "flat",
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

"""The interval analysis (hqsym.codegen.intervals) and the guard pass (hqsym.codegen.passes.guards).

Every claim is held to an independent truth:

* the bounds: every operation on sampled points of random intervals (numpy in double and float32,
  exact rationals for the arithmetic), and every value of three designs' control laws, computed by
  the IR printed to C and compiled (double, and the float32 lowering), at inputs sampled over the
  runtime's boxes, lies in its bound;
* the paper's guards are today's: exactly two, on values that equal CasADi's ``mu_norm`` and
  ``2 one_plus_c`` at random inputs, with today's thresholds, in control_law and jump_test;
* a design that divides by ``d = 1 + |p0|^2/r^2 - |v0|^2/w^2`` (examples/designs/approach_pd.py)
  gets a guard on a value equal to ``d``; the guarded law, printed and compiled, gives the
  singular result (every output 0, return code 1) where CasADi's evaluation is not finite, and
  elsewhere CasADi's outputs bit for bit; brute force near ``d = 0``, ``|mu| = 0`` and ``c = -1``
  shows no non-finite output, in double and float32;
* the guarded IR has no hazard left;
* plan_guards: which entry has which guard (the values the symbolic model's
  ``singular_quantities`` names, against CasADi's evaluation of them), and the generated files of
  approach_pd (rendered, compiled) return the singular result at ``d = 0`` in every entry.
"""

from __future__ import annotations

import ctypes
import math
import re
from fractions import Fraction
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

from hqsym.codegen import MU_MIN_LITERAL, U2_MIN, function_ir, guard_plans, render
from hqsym.codegen.emit_c import emit_c
from hqsym.codegen.intervals import (
    UNIT,
    Interval,
    analyse,
    design_boxes,
    square_terms,
)
from hqsym.codegen.passes import lower_float32
from hqsym.codegen.passes.guards import (
    DEFAULT_THRESHOLD,
    MU_MIN,
    Q0_BOUND,
    UT_BOUND,
    Guard,
    apply_guards,
    carry_thresholds,
    find_guards,
    hazards,
)
from hqsym.designs.design import Design, default_design, load_design
from hqsym.symbolic.ir import (
    EARLY_RETURN_OPS,
    EXTRA_OPS,
    IR,
    OPS,
    Input,
    Op,
    Output,
    Sparsity,
    from_function,
)
from tests.conftest import edge_law_inputs, random_law_inputs, random_unit_quaternions
from tests.helpers import compile_shared

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ("paper", "blended_pd", "approach_pd")
_CACHE: dict[str, Design] = {}


def _design(key: str) -> Design:
    if key not in _CACHE:
        _CACHE[key] = (default_design() if key == "paper"
                       else load_design(ROOT / "examples" / "designs" / f"{key}.py"))  # fmt: skip
    return _CACHE[key]


def _law(key: str, name: str = "control_law") -> IR:
    return from_function(getattr(_design(key).functions(), name))


# ---- compiled evaluation of an IR ----


def _harness(sym: str, real: str, n_in: list[int], n_out: list[int]) -> str:
    """``hq_batch(n, in, out, rc)``: ``sym`` on ``n`` rows (the inputs, the outputs
    concatenated; ``rc``: each row's return code)."""
    i_off = np.cumsum([0, *n_in]).tolist()
    o_off = np.cumsum([0, *n_out]).tolist()
    lines = [
        f"int {sym}(const {real}* const* arg, {real}* const* res);",
        f"void hq_batch(int n, const {real}* in, {real}* out, int* rc);",
        f"void hq_batch(int n, const {real}* in, {real}* out, int* rc) {{",
        f"  const {real}* arg[{len(n_in)}];",
        f"  {real}* res[{len(n_out)}];",
        "  int i;",
        "  for (i = 0; i < n; ++i) {",
        *[f"    arg[{j}] = in + (long)i * {i_off[-1]} + {i_off[j]};" for j in range(len(n_in))],
        *[f"    res[{j}] = out + (long)i * {o_off[-1]} + {o_off[j]};" for j in range(len(n_out))],
        f"    rc[i] = {sym}(arg, res);",
        "  }",
        "}",
    ]
    return "\n".join(lines) + "\n"


def _flat_harness(sym: str, real: str, n_in: list[int], n_out: list[int]) -> str:
    """:func:`_harness` over a flat entry ``sym(in_0, ..., out)``."""
    i_off = np.cumsum([0, *n_in]).tolist()
    n = sum(n_out)
    args = ", ".join(f"in + (long)i * {i_off[-1]} + {i_off[j]}" for j in range(len(n_in)))
    return "\n".join([
        f"int {sym}({', '.join(f'const {real}*' for _ in n_in)}, {real}* out);",
        f"void hq_batch(int n, const {real}* in, {real}* out, int* rc);",
        f"void hq_batch(int n, const {real}* in, {real}* out, int* rc) {{",
        "  int i;",
        "  for (i = 0; i < n; ++i) {",
        f"    rc[i] = {sym}({args}, out + (long)i * {n});",
        "  }",
        "}",
        "",
    ])  # fmt: skip


class Compiled:
    """An IR printed by emit_c and compiled (or, with ``source``, that C file's entry ``sym``
    for ``ir``'s inputs and outputs; ``flat``: its flat entry); :meth:`run` evaluates it on rows
    of inputs."""

    def __init__(self, tmp: Path, stem: str, ir: IR, source: str | None = None,
                 sym: str | None = None, flat: bool = False) -> None:  # fmt: skip
        self.real = ir.real
        self.n_in = [sp.nnz for sp in ir.inputs]
        self.n_out = [sp.nnz for sp in ir.output_sparsity]
        sym = sym or f"g_{stem}"
        harness = (_flat_harness if flat else _harness)(sym, ir.real, self.n_in, self.n_out)
        src = (emit_c(ir, sym) if source is None else source) + "\n" + harness
        self.lib = compile_shared(tmp, stem, src)

    def run(self, rows: np.ndarray) -> np.ndarray:
        """The outputs (rows x all output nonzeros); unwritten entries would show as a NaN."""
        return self.run_rc(rows)[0]

    def run_rc(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The outputs (:meth:`run`) and each row's return code (1: a guard returned)."""
        dtype = np.float32 if self.real == "float" else np.float64
        x = np.ascontiguousarray(rows, dtype=dtype)
        out = np.full((x.shape[0], sum(self.n_out)), np.nan, dtype=dtype)
        rc = np.full(x.shape[0], -1, dtype=np.intc)
        P = ctypes.POINTER(ctypes.c_float if self.real == "float" else ctypes.c_double)
        self.lib.hq_batch(ctypes.c_int(x.shape[0]), x.ctypes.data_as(P), out.ctypes.data_as(P),
                          rc.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))  # fmt: skip
        return out, rc


def _all_values(ir: IR) -> IR:
    """``ir`` with one output, every value (so that the compiled C shows each one)."""
    n = len(ir.values)
    out = ir.copy()
    out.outputs = [Output(0, k, k) for k in range(n)]
    out.output_sparsity = (Sparsity(n, 1, (0, n), tuple(range(n))),)
    out.output_names = ("values",)
    return out


# ---- inputs ----


def _wide_rows(rng: np.random.Generator, design: Design, n: int) -> np.ndarray:
    """``n`` rows over the runtime's boxes: each entry of random sign, magnitude log-uniform
    from 1e-6 of its bound to the bound, unit quaternions, ``h = +-1``, parameters log-uniform
    over their rule intervals."""
    boxes = design_boxes(design)
    cols = []
    for box in boxes:
        for iv in box:
            hi = iv.hi
            if iv.lo >= 0.0:
                lo = max(iv.lo, hi * 1e-6)
                cols.append(np.exp(rng.uniform(math.log(lo), math.log(hi), n)))
            else:
                mag = hi * 10.0 ** rng.uniform(-6, 0, n)
                cols.append(mag * rng.choice([-1.0, 1.0], n))
    x = np.array(cols).T
    x[:, 12:16] = random_unit_quaternions(rng, n)  # qd
    x[:, 25:29] = random_unit_quaternions(rng, n)  # q
    x[:, 32] = rng.choice([-1.0, 1.0], n)  # h
    return x


def _physical_rows(rng: np.random.Generator, design: Design, n: int) -> np.ndarray:
    """``n`` random physical rows and the edge cases, at the design's default parameters."""
    r, m, s = random_law_inputs(rng, n)
    r2, m2, s2 = edge_law_inputs()
    base = np.hstack([np.vstack([r, r2]), np.vstack([m, m2]), np.vstack([s, s2])])
    p = design.vector(design.default_params())
    return np.hstack([base, np.tile(p, (len(base), 1))])


def _casadi(F: Any, rows: np.ndarray) -> np.ndarray:
    """CasADi's evaluation of ``F`` on every row (outputs concatenated)."""
    sizes = [int(F.nnz_in(i)) for i in range(F.n_in())]
    off = np.cumsum([0, *sizes])
    Fm = F.map(rows.shape[0])
    with np.errstate(all="ignore"):
        res = Fm(*[rows[:, off[i] : off[i + 1]].T for i in range(len(sizes))])
    res = res if isinstance(res, (list, tuple)) else [res]
    n = rows.shape[0]
    cols = []
    for i, r in enumerate(res):  # sample j: columns j*ncol .. (j+1)*ncol - 1, column-major
        nrow, ncol = int(F.size1_out(i)), int(F.size2_out(i))
        a = np.asarray(r, dtype=float).reshape(nrow, n, ncol)
        cols.append(a.transpose(1, 2, 0).reshape(n, nrow * ncol))
    return np.hstack(cols)


# ---- the bounds of every operation, against sampled points ----


def _random_interval(rng: np.random.Generator) -> tuple[float, float]:
    kind = rng.integers(5)
    scale = 10.0 ** rng.uniform(-3, 3)
    if kind == 0:  # a point
        x = float(rng.normal() * scale)
        return x, x
    if kind == 1:  # positive
        a, b = sorted(rng.uniform(0, 2, 2) * scale)
        return float(a), float(b)
    if kind == 2:  # small integers (the exponents of pow)
        x = float(rng.integers(-4, 5))
        return x, x
    a, b = sorted(rng.normal(size=2) * scale)
    return float(a), float(b)


def _ops_ir(ops: list[str]) -> IR:
    """Inputs ``x``, ``y``; output ``k`` is ``ops[k](x)`` or ``ops[k](x, y)``."""
    known = {**OPS, **EXTRA_OPS}
    values: list[Any] = [Input(0, 0), Input(1, 0)]
    outs = []
    for k, op in enumerate(ops):
        values.append(Op(op, (0,) if known[op] == 1 else (0, 1)))
        outs.append(Output(0, k, len(values) - 1))
    sp = Sparsity(1, 1, (0, 1), (0,))
    n = len(ops)
    return IR("ops", values, outs, (sp, sp), (Sparsity(n, 1, (0, n), tuple(range(n))),),
              ("x", "y"), ("out",))  # fmt: skip


def test_every_operation_bounds_its_sampled_values(tmp_path: Path,
                                                   rng: np.random.Generator) -> None:  # fmt: skip
    """Every operation of the IR (OPS and EXTRA_OPS), printed by emit_c and compiled, in double
    and float32 (against the bounds of ``real="float"``, overflow included): for random operand
    intervals (points, positive, signed, small integers; [0, 0], [-1, 1], [0, 1], [1, 1]), the
    result at the ends and at sampled points of the intervals
    (float32 points that lie in them, for float32) lies in the operation's bound, NaN only where
    the bound allows it. The early returns apart (they zero every output of the function):
    :func:`test_early_returns_bound_their_value`."""
    ops = sorted(set({**OPS, **EXTRA_OPS}) - set(EARLY_RETURN_OPS))
    ir = _ops_ir(ops)
    libs = {real: Compiled(tmp_path, f"ops_{real}", ir if real == "double" else lower_float32(ir))
            for real in ("double", "float")}  # fmt: skip
    checked = 0
    for trial in range(400):
        ivs = [_random_interval(rng) for _ in range(2)]
        if trial < 16:
            fixed = ((0.0, 0.0), (-1.0, 1.0), (0.0, 1.0), (1.0, 1.0))
            ivs = [fixed[trial % 4], fixed[trial // 4]]
        boxes = [[Interval(lo, hi)] for lo, hi in ivs]
        per_real = {real: analyse(ir, boxes, real=real).intervals[2:] for real in libs}
        pts = [np.r_[lo, hi, rng.uniform(lo, hi, 14)] for lo, hi in ivs]
        x, y = (g.ravel() for g in np.meshgrid(*pts))
        for real, dtype in (("double", np.float64), ("float", np.float32)):
            xy = np.c_[x, y].astype(dtype).astype(float)
            xy = xy[(xy[:, 0] >= ivs[0][0]) & (xy[:, 0] <= ivs[0][1])
                    & (xy[:, 1] >= ivs[1][0]) & (xy[:, 1] <= ivs[1][1])]  # fmt: skip
            got = libs[real].run(xy).astype(float)
            for k, op in enumerate(ops):
                b, v = per_real[real][k], got[:, k]
                nan = np.isnan(v)
                assert b.nan or not nan.any(), (op, ivs, str(b), real)
                bad = ~nan & ((v < b.lo) | (v > b.hi))
                assert not bad.any(), (op, ivs, str(b), xy[bad][:2], v[bad][:2], real)
                checked += int((~nan).sum())
    assert checked > 100000


@pytest.mark.parametrize("real", ["double", "float"])
def test_early_returns_bound_their_value(tmp_path: Path, rng: np.random.Generator,
                                         real: str) -> None:  # fmt: skip
    """guard_gt, guard_ge printed and compiled: the function returns 1 (every
    output 0) exactly where C's comparison of the operand with the bound fails (NaN included),
    else 0 with the operand's value, which lies in the operation's bound."""
    checked = 0
    dtype = np.float32 if real == "float" else np.float64
    for op in EARLY_RETURN_OPS:
        ir = _unary_ir(op, 2)
        lib = Compiled(tmp_path, f"early_{op}_{real}", ir if real == "double"
                       else lower_float32(ir))  # fmt: skip
        passes = {"guard_gt": lambda x, c: x > c, "guard_ge": lambda x, c: x >= c}[op]
        for _ in range(60):
            (a, b), c = _random_interval(rng), abs(float(rng.normal())) * 10.0 ** rng.uniform(-4, 1)
            x = np.r_[a, b, rng.uniform(a, b, 30), c, -c, 0.0, np.nan].astype(dtype)
            rows = np.c_[x, np.full(len(x), c, dtype=dtype)]
            out, rc = lib.run_rc(rows)
            ok = passes(x.astype(float), float(dtype(c)))
            np.testing.assert_array_equal(rc == 0, ok)
            assert (out[~ok] == 0).all()
            assert (out[ok, 0].astype(float) == x[ok].astype(float)).all()
            cr = float(dtype(c))  # the bound as the function reads it
            bound = analyse(ir, [[Interval(min(a, b), max(a, b))], [Interval(cr, cr)]],
                            real=real).intervals[-1]  # fmt: skip
            xf = x.astype(float)
            inside = ok & ~np.isnan(xf) & (xf >= min(a, b)) & (xf <= max(a, b))
            v = out[inside, 0].astype(float)
            assert not bound.nan and ((v >= bound.lo) & (v <= bound.hi)).all(), (op, a, b, c)
            checked += int(inside.sum())
    assert checked > 1000


def _unary_ir(op: str, n_args: int) -> IR:
    """``out = op(x[, y])`` as an IR of inputs ``x`` (and ``y``)."""
    ins = [Input(i, 0) for i in range(n_args)]
    sp = Sparsity(1, 1, (0, 1), (0,))
    return IR(op, [*ins, Op(op, tuple(range(n_args)))], [Output(0, 0, n_args)],
              tuple(sp for _ in range(n_args)), (sp,), tuple(f"x{i}" for i in range(n_args)),
              ("out",))  # fmt: skip


def test_arithmetic_bounds_hold_exactly(rng: np.random.Generator) -> None:
    """add, sub, mul, div: the exact rational result at each interval's corners and inside lies
    in the bound (the outward rounding covers the real result, not only a rounded one)."""
    checked = 0
    for op in ("add", "sub", "mul", "div"):
        ir = _unary_ir(op, 2)
        for _ in range(300):
            (a, b), (c, d) = _random_interval(rng), _random_interval(rng)
            bound = analyse(ir, [[Interval(a, b)], [Interval(c, d)]]).intervals[-1]
            for x in (a, b, float(rng.uniform(a, b))):
                for y in (c, d, float(rng.uniform(c, d))):
                    X, Y = Fraction(x), Fraction(y)
                    if op == "div" and Y == 0:
                        assert bound.nan and bound.lo == -math.inf
                        continue
                    exact = {"add": X + Y, "sub": X - Y, "mul": X * Y,
                             "div": X / Y if Y else Fraction(0)}[op]  # fmt: skip
                    assert bound.lo == -math.inf or Fraction(bound.lo) <= exact, (op, x, y, bound)
                    assert bound.hi == math.inf or exact <= Fraction(bound.hi), (op, x, y, bound)
                    checked += 1
    assert checked > 3000


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("key", DESIGNS)
def test_every_value_of_the_law_in_its_bound(tmp_path: Path, rng: np.random.Generator, key: str,
                                              real: str) -> None:  # fmt: skip
    """Every value of the control law (all of them made outputs, printed, compiled), at inputs
    over the runtime's boxes and physical ones, lies in its bound; in float32 the lowered IR
    against the float32 bounds (overflow to the infinity included)."""
    d = _design(key)
    ir = _law(key)
    an = analyse(ir, design_boxes(d), real=real)
    probe = _all_values(ir if real == "double" else lower_float32(ir))
    rows = np.vstack([_wide_rows(rng, d, 1500), _physical_rows(rng, d, 300)])
    if real == "float":  # inputs the float32 runtime accepts: representable, in their boxes
        rows = rows.astype(np.float32).astype(float)
    vals = Compiled(tmp_path, f"all_{key}_{real}", probe).run(rows).astype(float)
    lo = np.array([iv.lo for iv in an.intervals])
    hi = np.array([iv.hi for iv in an.intervals])
    may_nan = np.array([iv.nan for iv in an.intervals])
    nan = np.isnan(vals)
    assert not (nan & ~may_nan).any(), np.argwhere(nan & ~may_nan)[:5]
    inside = nan | ((vals >= lo) & (vals <= hi))
    bad = np.argwhere(~inside)
    assert bad.size == 0, [(int(j), vals[i, j], str(an.intervals[j])) for i, j in bad[:5]]
    assert np.isfinite(vals).mean() > 0.5  # the samples reach the law, not only its NaNs


def test_structure_sum_of_squares() -> None:
    """square_terms finds |mu|'s three squares and u2's four; x / sqrt(x^2 + y^2) is in [-1, 1]
    for x, y unbounded (intervals alone give an unbounded quotient)."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    F = ca.Function("ratio", [x, y], [x / ca.sqrt(x * x + y * y), ca.sqrt(x * x + y * y)])
    ir = from_function(F)
    big = [[Interval(-1e30, 1e30)], [Interval(-1e30, 1e30)]]
    an = analyse(ir, big)
    ratio = an.intervals[ir.outputs[0].value]
    assert -UNIT <= ratio.lo and ratio.hi <= UNIT
    norm = ir.outputs[1].value
    terms = square_terms(ir, norm)
    assert terms is not None and {ir.values[t] for t in terms} == {Input(0, 0), Input(1, 0)}
    assert an.intervals[norm].lo >= 0.0


# ---- the paper's guards are today's ----


def _value_of(tmp: Path, stem: str, ir: IR, ks: list[int], rows: np.ndarray) -> np.ndarray:
    """Values ``ks`` of ``ir`` at ``rows`` (compiled C)."""
    probe = ir.copy()
    probe.outputs = [Output(0, i, k) for i, k in enumerate(ks)]
    probe.output_sparsity = (Sparsity(len(ks), 1, (0, len(ks)), tuple(range(len(ks)))),)
    probe.output_names = ("probe",)
    return Compiled(tmp, stem, probe).run(rows)


def test_paper_guards_are_todays(tmp_path: Path, rng: np.random.Generator) -> None:
    """control_law: exactly two guards, on |mu| (= CasADi's mu_norm, threshold HQSYM_MU_MIN)
    and on 2 (1 + c) (= 2 one_plus_c, a sum of four squares, threshold U2_MIN), the two the
    generated law has had; the generated flat law has exactly two early returns. jump_test, with the
    thresholds carried from control_law: the same two quantities at the same thresholds."""
    d = default_design()
    boxes = design_boxes(d)
    cl = _law("paper")
    guards = find_guards(cl, boxes)
    assert [g.kind for g in guards] == ["div", "div"]
    assert [g.threshold for g in guards] == [float(MU_MIN_LITERAL.group(1)), float(U2_MIN)]  # type: ignore[union-attr]
    assert MU_MIN == float(MU_MIN_LITERAL.group(1)) and DEFAULT_THRESHOLD == float(U2_MIN)  # type: ignore[union-attr]
    mu, u2 = guards
    assert mu.outputs == ("mu_norm[0]",) and not mu.signed and not u2.signed
    assert mu.zero_set is not None and len(mu.zero_set) == 3
    assert u2.zero_set is not None and len(u2.zero_set) == 4
    rows = _physical_rows(rng, d, 200)
    diag = _casadi(d.functions().diagnostics, rows)  # ..., mu_norm, one_plus_c last
    got = _value_of(tmp_path, "paper_guards", cl, [mu.value, u2.value], rows)
    np.testing.assert_allclose(got[:, 0], diag[:, -2], rtol=1e-12)
    np.testing.assert_allclose(got[:, 1], 2 * diag[:, -1], rtol=1e-9, atol=1e-12)
    flat = (ROOT / "generated" / "hqsym_control_law.c").read_text()
    assert flat[flat.index("_flat_body(") :].count("return hq_singular(out);") == len(guards)

    jt = _law("paper", "jump_test")
    jguards = find_guards(jt, boxes, value_thresholds=carry_thresholds(cl, guards, jt))
    assert [g.threshold for g in jguards] == [MU_MIN, DEFAULT_THRESHOLD]
    jgot = _value_of(tmp_path, "paper_jguards", jt, [g.value for g in jguards], rows)
    np.testing.assert_array_equal(jgot, got)  # the same expressions, the same bits
    for ir, gs in ((cl, guards), (jt, jguards)):
        for g in gs:
            ops = {ir.values[k].op for k in g.sites if isinstance(ir.values[k], Op)}
            assert len(g.sites) > 0 and ops <= {"div", "inv", "sqrt"}, (g, ops)


@pytest.mark.parametrize("key", DESIGNS)
def test_guarded_ir_has_no_hazard_left(key: str) -> None:
    """apply_guards: the guarded law and jump test have no hazard (find_guards of them is
    empty), validate, and keep their outputs."""
    d = _design(key)
    boxes = design_boxes(d)
    cl = _law(key)
    guards = find_guards(cl, boxes)
    assert len(guards) == (3 if key == "approach_pd" else 2)
    for ir, gs in (
        (cl, guards),
        (
            jt := _law(key, "jump_test"),
            find_guards(jt, boxes, value_thresholds=carry_thresholds(cl, guards, jt)),
        ),
    ):
        g_ir = apply_guards(ir, gs)
        assert g_ir.output_names == ir.output_names
        assert sum(isinstance(v, Op) and v.op in EARLY_RETURN_OPS for v in g_ir.values) == len(gs)
        assert find_guards(g_ir, boxes) == []
        assert hazards(analyse(g_ir, boxes)) == []
        assert hazards(analyse(ir, boxes))  # the unguarded one had some


# ---- a design dividing in another shape ----


def _approach() -> tuple[Design, IR, list[Guard]]:
    d = _design("approach_pd")
    cl = _law("approach_pd")
    return d, cl, find_guards(cl, design_boxes(d))


def _approach_rows(rng: np.random.Generator, d: Design, n: int, rel: np.ndarray) -> np.ndarray:
    """Hover-like rows with ``|v0|^2 / w^2 = (1 + |p0|^2 / r^2) (1 + rel)^2``: ``d`` about
    ``-2 rel (1 + |p0|^2/r^2)`` (``rel = 0``: on the singular set)."""
    p = d.default_params()
    vec = d.vector(p)
    r_app, w_app = (vec[d.param_names.index(n_)] for n_ in ("r_app", "w_app"))
    rows = np.zeros((n, 19 + 10 + 7 + len(vec)))
    rows[:, 12] = 1.0  # qd
    rows[:, 8] = rng.uniform(-2, 2, n)  # ad_z
    p0 = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-2, 1, (n, 1))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    speed = w_app * np.sqrt(1 + np.sum(p0**2, axis=1) / r_app**2) * (1 + rel)
    rows[:, 19:22] = p0
    rows[:, 22:25] = direction * speed[:, None]
    rows[:, 25:29] = random_unit_quaternions(rng, n)
    rows[:, 29 + 3] = rng.choice([-1.0, 1.0], n)
    rows[:, 36:] = vec
    return rows


def test_approach_guard_is_the_margin(tmp_path: Path, rng: np.random.Generator) -> None:
    """The pass finds a signed guard on a value that equals d = 1 + |p0|^2/r^2 - |v0|^2/w^2
    (numpy at random rows), besides |mu| and 2 (1 + c)."""
    d, cl, guards = _approach()
    margin = [g for g in guards if g.signed]
    assert len(margin) == 1 and margin[0].threshold == DEFAULT_THRESHOLD
    assert margin[0].interval.lo < 0.0 < margin[0].interval.hi
    rows = _approach_rows(rng, d, 200, rng.uniform(-0.9, 3.0, 200))
    got = _value_of(tmp_path, "margin", cl, [margin[0].value], rows)[:, 0]
    vec = rows[0, 36:]
    r_app, w_app = (vec[d.param_names.index(n_)] for n_ in ("r_app", "w_app"))
    want = 1 + np.sum(rows[:, 19:22] ** 2, 1) / r_app**2 - np.sum(rows[:, 22:25] ** 2, 1) / w_app**2
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("real", ["double", "float"])
def test_approach_guarded_c(tmp_path: Path, rng: np.random.Generator, real: str) -> None:
    """The guarded law printed and compiled: on the singular set (d = 0 exactly, and brute force
    within 1e-12 .. 1e-2 of it, both sides) every output is finite, and either the singular
    result (all 0, return code 1) or, returning 0, CasADi's evaluation bit for bit (double;
    float32: within 1e-3 of each output's scale where the double law is finite and away from
    the guards)."""
    d, cl, guards = _approach()
    g_ir = apply_guards(cl, guards)
    lib = Compiled(tmp_path, f"approach_{real}", g_ir if real == "double"
                   else lower_float32(g_ir))  # fmt: skip
    exact = _approach_rows(rng, d, 40, np.zeros(40))
    exact[:, 19:22] = 0.0  # p0 = 0, |v0| = w: d = 1 - w^2/w^2 = 0 exactly
    w_app = exact[0, 36 + d.param_names.index("w_app")]
    exact[:, 22:25] = np.array([w_app, 0.0, 0.0])
    rel = np.r_[np.geomspace(1e-12, 1e-2, 200), -np.geomspace(1e-12, 1e-2, 200)]
    near = _approach_rows(rng, d, len(rel), rel)
    rel_far = rng.uniform(-0.9, 2.0, 400)
    far = _approach_rows(rng, d, 400, rel_far)
    rows = np.vstack([exact, near, far])
    if real == "float":
        rows = rows.astype(np.float32).astype(float)
    law, rc = lib.run_rc(rows)
    law = law.astype(float)
    flag = rc.astype(float)
    assert np.isfinite(law).all()
    assert set(np.unique(flag)) <= {0.0, 1.0}
    assert (law[flag == 1] == 0).all()
    F = d.functions().control_law
    ref = _casadi(F, rows)
    assert (flag[: len(exact)] == 1).all()
    assert not np.isfinite(ref[: len(exact)]).all(axis=1).any()  # CasADi: not finite there
    ok = flag == 0
    assert ok.sum() > 300 and (~ok).sum() > len(exact)
    assert np.isfinite(ref[ok]).all()  # the guard passes only where the law is finite
    if real == "double":
        assert law[ok].tobytes() == ref[ok].tobytes()
    else:  # far from d = 0 (|rel| > 0.05), float32 within 1e-3 of each output's scale
        far_ok = ok.copy()
        far_ok[: len(exact) + len(near)] = False
        far_ok[len(exact) + len(near) :] &= np.abs(rel_far) > 0.05
        scale = np.maximum(np.abs(ref[far_ok]).max(axis=0), 1.0)
        assert far_ok.sum() > 300
        assert (np.abs(law[far_ok] - ref[far_ok]) <= 1e-3 * scale).all()


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("key", ["paper", "approach_pd"])
def test_guarded_law_near_the_singular_set_is_finite(tmp_path: Path, rng: np.random.Generator,
                                                       key: str, real: str) -> None:  # fmt: skip
    """Brute force near free fall (|mu| from 1e-9 to 1e-1 about HQSYM_MU_MIN, exactly 0 too)
    and thrust reversal (1 + c from 0 to 1e-2) at random attitudes and both h: the guarded law
    never gives a non-finite output; it returns 1 exactly where a guard's test fails (the guard
    values, compiled, against the thresholds); returning 0, double equals CasADi bit for bit."""
    d = _design(key)
    cl = _law(key)
    guards = find_guards(cl, design_boxes(d))
    g_ir = apply_guards(cl, guards)
    vec = d.vector(d.default_params())
    g = vec[d.param_names.index("g")]
    rows = []
    for r in np.r_[0.0, np.geomspace(1e-9, 1e-1, 60)]:
        for direction in ((0, 0, 1), (0, 0, -1), (1, 0, 0), (0.6, 0.8, 0)):
            rows.append(np.r_[0, 0, g] + r * np.asarray(direction, float))  # ad: mu = ad - g e3
    for s in (2e-3, 0.1, 3.0, 50.0, 900.0):
        for opc in np.r_[0.0, np.geomspace(1e-12, 1e-2, 40)]:
            e = s * np.sqrt(opc * (2 - opc)) / (1 - opc)
            rows.append(np.r_[e, 0, g + s])
    n = len(rows)
    x = np.zeros((n, 36 + len(vec)))
    x[:, 6:9] = rows
    x[:, 12] = 1.0
    x[:, 25] = 1.0  # q = qd = 1, p = pd, v = vd
    x[:, 32] = rng.choice([-1.0, 1.0], n)
    x[:, 36:] = vec
    if real == "float":
        x = x.astype(np.float32).astype(float)
    lib = Compiled(tmp_path, f"near_{key}_{real}", g_ir if real == "double"
                   else lower_float32(g_ir))  # fmt: skip
    out, rc = lib.run_rc(x)
    out = out.astype(float)
    assert np.isfinite(out).all()
    flag = rc.astype(float)
    assert 0 < flag.sum() < n
    probe_ir = cl if real == "double" else lower_float32(cl)
    gv = _value_of(tmp_path, f"gv_{key}_{real}", probe_ir, [g_.value for g_ in guards], x)
    dtype = np.float32 if real == "float" else np.float64
    passes = np.ones(n, dtype=bool)
    for j, g_ in enumerate(guards):
        t = float(dtype(g_.threshold))
        v = np.abs(gv[:, j]) if g_.signed else gv[:, j]
        passes &= v > t  # NaN fails
    np.testing.assert_array_equal(flag == 0, passes)
    assert (out[flag == 1] == 0).all()
    if real == "double":
        ref = _casadi(d.functions().control_law, x)
        assert out[flag == 0].tobytes() == ref[flag == 0].tobytes()


def test_guards_reject_a_value_guarded_twice() -> None:
    """apply_guards refuses two guards on one value, and a value both guarded and clamped."""
    _, cl, guards = _approach()
    with pytest.raises(ValueError, match="two guards"):
        apply_guards(cl, [guards[0], guards[0]])
    with pytest.raises(ValueError, match="both guarded and clamped"):
        apply_guards(cl, guards, clamps=[guards[0].value])


# ---- which entry has which guard, and the generated files ----


def _built(key: str) -> dict[str, IR]:
    F = _design(key).functions()
    return {n: function_ir(getattr(F, n)) for n in ("control_law", "jump_test", "diagnostics")}


@pytest.mark.parametrize("key", DESIGNS)
def test_plan_guards_per_entry(tmp_path: Path, rng: np.random.Generator, key: str) -> None:
    """guard_plans: the flat law and the jump test have every guard (the paper's two, |mu| at
    HQSYM_MU_MIN, and approach_pd's margin d besides); the pointer-table entries of control_law
    and diagnostics all but |mu| and u2, which their outputs mu_norm and one_plus_c report; the
    clamps (8, in the entries that guard u2) are the components of u_t/|mu| (at UT_BOUND) and of
    q0 (at Q0_BOUND). Against CasADi's evaluation of the symbolic model's singular_quantities
    (mu_norm, u2, ut, q0) at physical rows: the reported values and the clamped ones, compiled,
    are those quantities, and the clamped ones lie within [-2, 2] (u_t/|mu|) and [-1, 1] (q0),
    plus a rounding, there, so no clamp acts."""
    d = _design(key)
    built = _built(key)
    plans = guard_plans(d, built)
    n_extra = 1 if key == "approach_pd" else 0
    rows = _physical_rows(rng, d, 300)
    want = _casadi(d.functions().singular_quantities, rows)  # mu_norm, u2, ut[4], q0[4]
    for name, plan in plans.items():
        flat_g, flat_c = plan.entry(evaluation=False)
        table_g, table_c = plan.entry(evaluation=True)
        assert len(flat_g) == 2 + n_extra and len(flat_c) == 8
        assert [b for _, b in flat_c] == [UT_BOUND] * 4 + [Q0_BOUND] * 4
        assert [k for k, _ in flat_c] == [*plan.clamps, *plan.unit]
        assert [g.threshold for g in flat_g if not g.signed] == [MU_MIN, U2_MIN]
        if name == "jump_test":
            assert table_g == flat_g and table_c == flat_c
        else:
            assert len(table_g) == n_extra and table_c == ()
            assert all(g.signed for g in table_g)
        reported = [g for g in flat_g if g.value in plan.reported]
        assert len(reported) == (0 if name == "jump_test" else 2)
        mu, u2 = (g for g in flat_g if not g.signed)
        got = _value_of(tmp_path, f"plan_{key}_{name}", built[name],
                        [mu.value, u2.value, *plan.clamps, *plan.unit], rows)  # fmt: skip
        np.testing.assert_allclose(got[:, 0], want[:, 0], rtol=1e-12)
        np.testing.assert_allclose(got[:, 1:], want[:, 1:], rtol=1e-9, atol=1e-12)
        assert np.abs(got[:, 2:6]).max() <= 2.0 + 1e-9 < UT_BOUND
        assert np.abs(got[:, 6:10]).max() <= 1.0 + 1e-9 < Q0_BOUND


def _approach_generated(tmp: Path) -> Path:
    folder = tmp / "approach"
    folder.mkdir()
    for f in render(_design("approach_pd"), folder):
        if "/" not in f.name and f.name.endswith((".c", ".h")):
            (folder / f.name).write_text(f.text)
    return folder


@pytest.mark.parametrize("real", ["double", "float"])
def test_generated_approach_entries_return_the_singular_result(
    tmp_path: Path, rng: np.random.Generator, real: str
) -> None:
    """examples/designs/approach_pd.py rendered by generate: its control law's flat and
    pointer-table entries, its jump test and its diagnostics, compiled, return 1 with every output
    0 at d = 0 (exactly) and within |d| < 0.9e-4, and 0 with finite outputs for |d| > 1.1e-4 on
    hover-like rows; there the pointer-table law and the diagnostics (libm's tanh, as CasADi) are
    CasADi's evaluation bit for bit in double."""
    d = _design("approach_pd")
    folder = _approach_generated(tmp_path)
    sfx = "_f32" if real == "float" else ""
    exact = _approach_rows(rng, d, 10, np.zeros(10))
    exact[:, 19:22] = 0.0
    w_app = exact[0, 36 + d.param_names.index("w_app")]
    exact[:, 22:25] = np.array([w_app, 0.0, 0.0])
    rel = np.r_[np.geomspace(1e-7, 1e-1, 150), -np.geomspace(1e-7, 1e-1, 150)]
    rows = np.vstack([exact, _approach_rows(rng, d, len(rel), rel)])
    if real == "float":
        rows = rows.astype(np.float32).astype(float)
    vec = rows[:, 36:]
    r_app, w = (vec[:, d.param_names.index(n_)] for n_ in ("r_app", "w_app"))
    margin = 1 + np.sum(rows[:, 19:22] ** 2, 1) / r_app**2 - np.sum(rows[:, 22:25] ** 2, 1) / w**2
    singular = np.abs(margin) < 0.9e-4
    regular = np.abs(margin) > 1.1e-4
    assert singular.sum() > len(exact) and regular.sum() > 150
    F = d.functions()
    for name, flat in (("control_law", True), ("control_law", False), ("jump_test", False),
                       ("diagnostics", False)):  # fmt: skip
        ir = from_function(getattr(F, name))
        ir = ir if real == "double" else lower_float32(ir)
        entry = f"approach_{name}{'_flat' if flat else ''}{sfx}"
        src = (folder / f"approach_{name}{sfx}.c").read_text()
        out, rc = Compiled(folder, f"t_{entry}", ir, src, entry, flat).run_rc(rows)
        out = out.astype(float)
        assert (rc[singular] == 1).all() and (out[singular] == 0).all(), entry
        assert (rc[regular] == 0).all() and np.isfinite(out[regular]).all(), entry
        if real == "double" and not flat and name != "jump_test":
            ref = _casadi(getattr(F, name), rows[regular])
            assert out[regular].tobytes() == ref.tobytes(), entry


def _unwrapped(comment: str) -> str:
    """A generated C block comment's text, its wrapped lines joined again."""
    return " ".join(ln.strip().lstrip("*").strip() for ln in comment.splitlines()[1:-1])


@pytest.mark.parametrize("key", DESIGNS)
def test_jump_test_stamp_names_its_own_guards(key: str) -> None:
    """The jump test's stamp and its declaration in the header say where its guards return: one
    test per guard of the C, in its order and with its threshold (approach_pd's margin d before
    |mu| and u2 = 2 (1 + c)), with the design's macros; the law's singular helper names the
    design's status."""
    d = _design(key)
    up = d.prefix.upper()
    files = {f.name: f.text for f in render(d)}
    tests = f"|mu| <= {up}_MU_MIN, or 2 (1 + c) <= 0.0001"
    thresholds = [MU_MIN, U2_MIN]
    if key == "approach_pd":
        tests = f"|d| <= 0.0001 for a denominator d of the design's law, |mu| <= {up}_MU_MIN, " \
                "or 2 (1 + c) <= 0.0001"  # fmt: skip
        thresholds = [DEFAULT_THRESHOLD, *thresholds]
    said = f"On the singular set, where update rejects the step ({tests}), it returns 1 with"
    for sfx in ("", "_f32"):
        text = files[f"{d.prefix}_jump_test{sfx}.c"]
        stamp, body = text.split("*/", 1)
        assert said in _unwrapped(stamp + "*/"), _unwrapped(stamp + "*/")
        assert "HQSYM" not in stamp or up == "HQSYM"
        guards = re.findall(r"if \(!\(\w+ > ([0-9.e+-]+)f?\)\) \{ /\* .*: the singular set", body)
        assert [float(t) for t in guards] == thresholds
        assert body.count("return 1;") == len(thresholds)
        header = files[f"{d.prefix}_generated{sfx}.h"]
        decl = next(c for c in re.findall(r"/\*.*?\*/", header, re.S) if "_jump_test" in c)
        assert said in _unwrapped(decl)
        law = files[f"{d.prefix}_control_law{sfx}.c"]
        assert f"with {up}_ERR_SINGULAR (1 + c = 0)" in law


def test_singular_set_names_every_kind_of_guard() -> None:
    """singular_set on a made-up plan: several denominators are numbered (signed or not), the
    operand of a square root is x, |mu| and u2 by their names, in the plan's order."""
    from hqsym.codegen.functions import singular_set
    from hqsym.codegen.passes.guards import GuardPlan, Kind

    def guard(value: int, kind: Kind, threshold: float, signed: bool = False) -> Guard:
        return Guard(value, kind, threshold, signed, (), Interval(-1.0, 1.0), None, ())

    guards = (guard(3, "div", 1e-4, True), guard(5, "div", MU_MIN), guard(7, "sqrt", 0.0),
              guard(9, "div", 0.5), guard(11, "div", U2_MIN))  # fmt: skip
    plan = GuardPlan(guards, frozenset(), (), 11, 5)
    assert singular_set(plan, "my") == (
        "|d1| <= 0.0001 for a denominator d1 of the design's law, |mu| <= MY_MU_MIN, x < 0 for "
        "the operand x of a square root, d2 <= 0.5 for a denominator d2 of the design's law, or "
        "2 (1 + c) <= 0.0001"
    )
    assert singular_set(GuardPlan((), frozenset(), (), None), "my") == ""
    only_mu = GuardPlan(guards[1:2], frozenset(), (), None, 5)
    assert singular_set(only_mu, "my") == "|mu| <= MY_MU_MIN"

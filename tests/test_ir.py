"""The IR round trip (hqsym.symbolic.ir -> hqsym.codegen.emit_c), bit for bit.

For every generated function of three designs (the paper's, examples/designs/blended_pd.py,
examples/designs/lean_embedded.toml), in double: CasADi's own C for the same casadi.Function
(``casadi.CodeGenerator``) and the C printed from the IR are compiled with the same flags and
evaluated on one corpus (random and edge-case inputs); their outputs must have the same bit
patterns, NaNs included (the same operations in the same order: nothing to round differently).
CasADi's C is checked against casadi.Function's own evaluation too. In float32, the IR lowered
(hqsym.codegen.passes) and printed must give the bit patterns of the committed
``generated/*_f32.c``.

The file runs under other CasADi versions too (``PYTHONPATH=. python -m pytest tests/test_ir.py``
with CasADi 3.6.0 installed: the functions are then that CasADi's, checked against its own C).
"""

from __future__ import annotations

import ctypes
import json
import math
import re
import shutil
import subprocess
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

from hqsym.codegen import function_specs
from hqsym.codegen.emit_c import emit_c, literal
from hqsym.codegen.passes import inline_tanh, lower_float32
from hqsym.designs.design import Design, default_design, load_design
from hqsym.symbolic.ir import (
    IR,
    OPS,
    Const,
    Input,
    IRError,
    Op,
    dump,
    eliminate_dead_code,
    from_function,
    op_counts,
)
from tests.conftest import edge_law_inputs, random_law_inputs, random_unit_quaternions

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated"
OPT_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math")
"""The flags every library of this file is compiled with (CasADi's C, the IR's, the committed)."""
WARN_FLAGS = ("-Wall", "-Wextra", "-Werror", "-pedantic")
"""Added for the IR-printed C: it must compile without a warning."""
DESIGNS = ("paper", "blended_pd", "lean_embedded")
N_RANDOM = 400  # physical inputs (unit quaternions, references of hqsym verify)
N_RAW = 200  # every input entry random over 12 decades, signs included


def _design(key: str) -> Design:
    if key == "paper":
        return default_design()
    path = {"blended_pd": "blended_pd.py", "lean_embedded": "lean_embedded.toml"}[key]
    return load_design(ROOT / "examples" / "designs" / path)


_FUNCTIONS: dict[str, list[tuple[str, ca.Function]]] = {}


def functions(key: str) -> list[tuple[str, ca.Function]]:
    """(generated name, casadi.Function) of each generated function of a design, as
    hqsym.codegen builds them."""
    if key not in _FUNCTIONS:
        d = _design(key)
        _FUNCTIONS[key] = [(fs.name, fs.build(d)) for fs in function_specs(d)]
    return _FUNCTIONS[key]


CASES = [(d, n) for d in DESIGNS for n, _ in functions("paper")]


# ---- compiling and running ----


def _cc() -> str:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.fail("no C compiler: this test compiles C")
    return cc


def _harness(sym: str, real: str, n_in: list[int], n_out: list[int], casadi: bool,
             sz_arg: int = 0, sz_res: int = 0, sz_iw: int = 0, sz_w: int = 0) -> str:  # fmt: skip
    """C of ``hq_batch(n, in, out, rc)``: ``sym`` on ``n`` rows, each row the inputs (outputs)
    concatenated; ``casadi`` for CasADi's calling convention (work vectors, memory)."""
    n_arg, n_res = max(sz_arg, len(n_in), 1), max(sz_res, len(n_out), 1)
    in_off = np.cumsum([0, *n_in]).tolist()
    out_off = np.cumsum([0, *n_out]).tolist()
    lines = ["#include <stddef.h>"]
    if casadi:
        lines.append(f"int {sym}(const {real}** arg, {real}** res, long long int* iw, "
                     f"{real}* w, int mem);")  # fmt: skip
    else:
        lines.append(f"int {sym}(const {real}* const* arg, {real}* const* res);")
    lines += [
        f"int hq_batch(int n, const {real}* in, {real}* out, int* rc);",
        f"int hq_batch(int n, const {real}* in, {real}* out, int* rc) {{",
        f"  const {real}* arg[{n_arg}] = {{0}};",
        f"  {real}* res[{n_res}] = {{0}};",
        f"  static long long int iw[{sz_iw + 1}];",
        f"  static {real} w[{sz_w + 1}];",
        "  int i;",
        "  (void)iw; (void)w;",
        "  for (i = 0; i < n; ++i) {",
        *[f"    arg[{j}] = in + (size_t)i * {in_off[-1]} + {in_off[j]};" for j in range(len(n_in))],
        *[f"    res[{j}] = out + (size_t)i * {out_off[-1]} + {out_off[j]};"
          for j in range(len(n_out))],
        ("    rc[i] = " + (f"{sym}(arg, res, iw, w, 0);" if casadi else f"{sym}(arg, res);")),
        "  }",
        "  return 0;",
        "}",
    ]  # fmt: skip
    return "\n".join(lines) + "\n"


@dataclass
class Lib:
    """A compiled function with its batch entry."""

    lib: Any
    real: str
    n_in: list[int]
    n_out: list[int]

    def run(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outputs (rows x total outputs) and return codes of the function on ``rows``; outputs
        start as a signalling pattern, so that a nonzero left unwritten shows."""
        dtype = np.float32 if self.real == "float" else np.float64
        itype = np.uint32 if self.real == "float" else np.uint64
        x = np.ascontiguousarray(rows, dtype=dtype)
        n = x.shape[0]
        out = np.full((n, sum(self.n_out)), 0x7FA5A5A5 if self.real == "float"
                      else 0x7FF5A5A5A5A5A5A5, dtype=itype).view(dtype)  # fmt: skip
        rc = np.zeros(n, dtype=np.intc)
        P = ctypes.POINTER(ctypes.c_float if self.real == "float" else ctypes.c_double)
        self.lib.hq_batch(ctypes.c_int(n), x.ctypes.data_as(P), out.ctypes.data_as(P),
                          rc.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))  # fmt: skip
        return out, rc


def compile_lib(tmp: Path, stem: str, sources: dict[str, str], flags: tuple[str, ...],
                real: str, n_in: list[int], n_out: list[int],
                include: Path | None = None) -> Lib:  # fmt: skip
    """``sources`` (name -> text) compiled with ``OPT_FLAGS + flags`` into ``tmp/stem.so``."""
    folder = tmp / stem
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in sources.items():
        p = folder / name
        p.write_text(text)
        paths.append(str(p))
    so = folder / f"{stem}.so"
    cmd = [_cc(), *OPT_FLAGS, *flags, "-fPIC", "-shared", *paths, "-o", str(so), "-lm"]
    if include is not None:
        cmd.insert(1, f"-I{include}")
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stderr}"
    return Lib(ctypes.CDLL(str(so)), real, n_in, n_out)


def casadi_c(F: ca.Function) -> str:
    """CasADi's own C of ``F`` (``casadi.CodeGenerator``, double, no header)."""
    cg = ca.CodeGenerator(f"{F.name()}_casadi.c", {"with_header": False})
    cg.add(F)
    return str(cg.dump())


def sizes(F: ca.Function) -> tuple[list[int], list[int]]:
    return ([int(F.nnz_in(i)) for i in range(F.n_in())],
            [int(F.nnz_out(i)) for i in range(F.n_out())])  # fmt: skip


def build_ir_lib(tmp: Path, stem: str, ir: IR) -> tuple[Lib, str]:
    """The IR printed (as ``ir_<name>``) and compiled with the warnings on."""
    sym = f"ir_{ir.name}"
    src = emit_c(ir, sym)
    n_in = [sp.nnz for sp in ir.inputs]
    n_out = [sp.nnz for sp in ir.output_sparsity]
    real = "float" if ir.real == "float" else "double"
    harness = _harness(sym, real, n_in, n_out, casadi=False)
    lib = compile_lib(tmp, stem, {"ir.c": src, "harness.c": harness}, WARN_FLAGS, real, n_in,
                      n_out)  # fmt: skip
    return lib, src


def build_casadi_lib(tmp: Path, stem: str, F: ca.Function) -> Lib:
    n_in, n_out = sizes(F)
    harness = _harness(str(F.name()), "double", n_in, n_out, casadi=True,
                       sz_arg=int(F.sz_arg()), sz_res=int(F.sz_res()), sz_iw=int(F.sz_iw()),
                       sz_w=int(F.sz_w()))  # fmt: skip
    return compile_lib(tmp, stem, {"casadi.c": casadi_c(F), "harness.c": harness}, (), "double",
                       n_in, n_out)  # fmt: skip


# ---- the corpus ----


def _param_rows(d: Design, rng: np.random.Generator, n: int) -> np.ndarray:
    """The defaults, then ``n`` draws around them (each entry times e^N(0, 0.3)): mostly valid,
    some breaking a rule."""
    p0 = d.vector(d.default_params())
    draws = p0 * np.exp(0.3 * rng.normal(size=(n, p0.size)))
    return np.vstack([p0, draws])


def _edge_rows(n_in: list[int], rows: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rows with special values written over a valid row: zeros, NaN, +-inf, huge and subnormal
    entries, -0, one entry at a time and whole inputs."""
    base = rows[0]
    out = []
    width = sum(n_in)
    for value in (0.0, -0.0, math.nan, math.inf, -math.inf, 1e300, -1e-310, 5e-324):
        out.append(np.full(width, value))
        for j in rng.choice(width, size=min(width, 6), replace=False):
            r = base.copy()
            r[j] = value
            out.append(r)
    off = np.cumsum([0, *n_in])
    for i in range(len(n_in)):  # one whole input zero / NaN
        for value in (0.0, math.nan):
            r = base.copy()
            r[off[i] : off[i + 1]] = value
            out.append(r)
    return np.array(out)


def corpus(key: str, name: str, F: ca.Function, physical_only: bool = False) -> np.ndarray:
    """Rows (inputs concatenated) for function ``name`` of design ``key``: physical random rows,
    the conftest edge cases, then (unless ``physical_only``) raw random rows and special values."""
    d = _design(key)
    rng = np.random.default_rng(20261213)
    n_in, _ = sizes(F)
    params = _param_rows(d, rng, N_RANDOM)
    if name in ("control_law", "jump_test", "diagnostics"):
        ref, meas, state = random_law_inputs(rng, N_RANDOM)
        er, em, es = edge_law_inputs()
        p = np.vstack([np.repeat(params[:1], N_RANDOM // 2, axis=0), params[1 : N_RANDOM // 2 + 1],
                       np.repeat(params[:1], len(er), axis=0)])  # fmt: skip
        rows = np.hstack([np.vstack([ref, er]), np.vstack([meas, em]), np.vstack([state, es]), p])
    elif name == "plant_step":
        n = N_RANDOM
        x = np.hstack([rng.normal(size=(n, 3)) * 10, rng.normal(size=(n, 3)) * 3,
                       random_unit_quaternions(rng, n)])  # fmt: skip
        m_g = params[0][0] * params[0][1]
        u = np.hstack([m_g * rng.uniform(0, 2, size=(n, 1)), rng.normal(size=(n, 3)) * 5])
        b = rng.normal(size=(n, 3)) * 0.5
        dt = 10.0 ** rng.uniform(-4, -1, size=(n, 1))
        rows = np.hstack([x, u, b, np.repeat(params[:1], n, axis=0), dt])
    else:
        rows = params
    assert rows.shape[1] == sum(n_in)
    if physical_only:
        return rows
    raw = rng.normal(size=(N_RAW, sum(n_in))) * 10.0 ** rng.uniform(-6, 6, size=(N_RAW, 1))
    return np.vstack([rows, raw, _edge_rows(n_in, rows, rng)])


def casadi_eval(F: ca.Function, rows: np.ndarray) -> np.ndarray:
    """casadi.Function's own (virtual machine) evaluation of ``F`` on ``rows`` (by nonzeros:
    ``F.map``'s arguments and results are the calls' blocks side by side)."""
    n_in, n_out = sizes(F)
    n = rows.shape[0]
    off = np.cumsum([0, *n_in])
    args = [ca.DM(ca.repmat(F.sparsity_in(i), 1, n), rows[:, off[i] : off[i + 1]].ravel())
            for i in range(len(n_in))]  # fmt: skip
    res = F.map(n)(*args)
    res = [res] if F.n_out() == 1 else res
    return np.hstack([np.array(r.nonzeros()).reshape(n, n_out[i]) for i, r in enumerate(res)])


def bits(a: np.ndarray) -> np.ndarray:
    return a.view(np.uint32 if a.dtype == np.float32 else np.uint64)


def mismatch(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None,
             nan_payload: bool = True) -> str:  # fmt: skip
    """'' when ``a`` and ``b`` have the same bit patterns (on the rows ``mask`` selects), else
    how many entries differ and the first one. ``nan_payload=False`` compares NaNs as NaNs (NaN
    in both or in neither): which operand's NaN an operation returns is left open by IEEE 754
    (6.2.3) and, for the commutative ones, by the compiler (GCC swaps the operands of an add or a
    multiply, so the payload and the sign bit of a NaN are not a property of the C source)."""
    diff = bits(a) != bits(b)
    if not nan_payload:
        diff &= ~(np.isnan(a) & np.isnan(b))
    if mask is not None:
        diff &= mask[:, None]
    if not diff.any():
        return ""
    i, j = np.argwhere(diff)[0]
    return (f"{int(diff.sum())} of {diff.size} entries differ; first row {i} output {j}: "
            f"{a[i, j]!r} vs {b[i, j]!r}")  # fmt: skip


# ---- libraries, built once per session ----


@pytest.fixture(scope="session")
def build_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("ir")


_LIBS: dict[tuple[str, str, str], Any] = {}


def lib_of(build_dir: Path, key: str, name: str, kind: str) -> Any:
    """The compiled ``kind`` ("casadi", "ir", "ir_f32", "committed_f32",
    "committed_f32_unclamped") of a function."""
    k = (key, name, kind)
    if k not in _LIBS:
        F = dict(functions(key))[name]
        stem = f"{key}_{name}_{kind}"
        if kind == "casadi":
            _LIBS[k] = build_casadi_lib(build_dir, stem, F)
        elif kind == "ir":
            _LIBS[k] = build_ir_lib(build_dir, stem, from_function(F))
        elif kind == "ir_f32":
            _LIBS[k] = build_ir_lib(build_dir, stem, float32_ir(name, F))
        else:
            n_in, n_out = sizes(F)
            sym = f"hqsym_{name}_f32"
            src = (GENERATED / f"{sym}.c").read_text()
            if kind == "committed_f32_unclamped":
                src, n = _CLAMPS.subn("", src)
                assert n == 8, n
            harness = _harness(sym, "float", n_in, n_out, casadi=False)
            _LIBS[k] = compile_lib(build_dir, stem, {"gen.c": src, "harness.c": harness}, (),
                                   "float", n_in, n_out, include=GENERATED)  # fmt: skip
    return _LIBS[k]


def float32_ir(name: str, F: ca.Function) -> IR:
    """The float32 IR the committed file computes: lowered, and with hqsym's tanh in every
    function but the parameter rules (hqsym.codegen.functions._uses_hq_tanh)."""
    ir = lower_float32(from_function(F))
    return ir if name == "params_valid" else inline_tanh(ir)


# ---- the round trip, double ----


@pytest.mark.parametrize(("key", "name"), CASES)
def test_ir_c_matches_casadi_c_bit_for_bit(build_dir: Path, key: str, name: str) -> None:
    F = dict(functions(key))[name]
    rows = corpus(key, name, F)
    ours, rc_ours = lib_of(build_dir, key, name, "ir")[0].run(rows)
    theirs, rc_theirs = lib_of(build_dir, key, name, "casadi").run(rows)
    assert (rc_ours == 0).all() and (rc_theirs == 0).all()
    assert not (bits(theirs) == 0x7FF5A5A5A5A5A5A5).any(), "CasADi's C left an output unwritten"
    assert np.isnan(rows).any() and np.isinf(rows).any()  # the special values are in
    assert mismatch(ours, theirs, nan_payload=False) == ""
    # casadi.Function's own evaluation: CasADi's C and the IR's have its bits, but in the payload
    # or sign of a NaN (mismatch's doc)
    vm = casadi_eval(F, rows)
    assert mismatch(theirs, vm, nan_payload=False) == ""
    assert mismatch(ours, vm, nan_payload=False) == ""


@pytest.mark.parametrize(("key", "name"), CASES)
def test_ir_c_compiles_clean_and_small(build_dir: Path, key: str, name: str) -> None:
    """No work vector, no heap, no helper: one function, its locals and libm."""
    _, src = lib_of(build_dir, key, name, "ir")
    assert src.count("int ir_") == 2  # the prototype and the definition
    for word in ("malloc", "casadi_", "w[", "static"):
        assert word not in src, word


# ---- float32 against the committed files ----


_CLAMPS = re.compile(
    r"  if \((a\d+) > ([24])\.f\) \{[^\n]*\n    \1 = \2\.f;\n  \}\n"
    r"  if \(\1 < -\2\.f\) \{\n    \1 = -\2\.f;\n  \}\n"
)
"""The committed jump test's clamps of u_t/|mu| to [-4, 4] (hqsym.codegen.UT_BOUND) and of q0 to
[-2, 2] (hqsym.codegen.Q0_BOUND), never active on unit quaternions
(hqsym.codegen.passes.guards, which the plain IR here has not had)."""


@pytest.mark.parametrize("name", [n for n, _ in functions("paper")])
def test_ir_float32_matches_committed_f32_bit_for_bit(build_dir: Path, name: str) -> None:
    """The committed float32 file, on the whole corpus (NaNs included, bit for bit) where it
    does not return early: the jump test returns 1 with its outputs 0 on the singular set, and
    clamps u_t/|mu| where a quaternion is not a unit one, which the IR does not (yet). The jump
    test is compared as committed on the physical rows (unit quaternions: the clamps never act)
    and with its eight clamps taken out on every row."""
    F = dict(functions("paper"))[name]
    with np.errstate(over="ignore"):  # 1e300 -> inf
        rows = corpus("paper", name, F).astype(np.float32)
    # generated by another CasADi, the file computes the same values from a graph CasADi
    # simplified otherwise (3.6.0: 2*x a mul, not twice): NaN payloads then differ (mismatch)
    manifest = json.loads((GENERATED / "hqsym-manifest.json").read_text())
    same_casadi = manifest["casadi"] == str(ca.__version__)
    ours, rc_ours = lib_of(build_dir, "paper", name, "ir_f32")[0].run(rows)
    assert (rc_ours == 0).all()
    physical = np.arange(len(rows)) < len(corpus("paper", name, F, physical_only=True))
    kinds = ["committed_f32"] + (["committed_f32_unclamped"] if name == "jump_test" else [])
    for kind in kinds:
        committed, rc = lib_of(build_dir, "paper", name, kind).run(rows)
        regular = rc == 0
        assert regular[physical].all()
        assert regular.sum() >= 0.9 * len(rows), (name, int((~regular).sum()))
        on = regular & physical if kind == "committed_f32" and name == "jump_test" else regular
        assert mismatch(ours, committed, on, nan_payload=same_casadi) == "", kind


def _nearest_float32(text: str) -> float:
    """The float32 nearest to the decimal ``text`` (ties to even): what a C compiler makes of
    ``text`` followed by ``f``."""
    exact = Fraction(text)
    f = np.float32(float(exact))
    cands = [np.nextafter(f, np.float32(-np.inf)), f, np.nextafter(f, np.float32(np.inf))]
    best = min(cands, key=lambda c: (abs(Fraction(float(c)) - exact),
                                     int(np.array(c).view(np.uint32)) & 1))  # fmt: skip
    return float(best)


@pytest.mark.parametrize("key", DESIGNS)
def test_float32_constants_are_what_the_committed_lowering_reads(key: str) -> None:
    """Every constant of the designs: the IR's float32 literal (the double rounded to float) is
    the float a compiler reads from CasADi's printed decimal with an ``f`` (the lowering of
    generated/*_f32.c), and :func:`literal` reads back exactly."""
    n = 0
    for _, F in functions(key):
        for v in from_function(F).values:
            if isinstance(v, Const) and math.isfinite(v.value):
                f32 = float(np.float32(v.value))
                assert _nearest_float32(f"{v.value:.16e}") == f32, v.value
                text = literal(f32, "float").strip("()").rstrip("f")
                assert _nearest_float32(text) == f32, (v.value, text)
                assert float(literal(v.value).strip("()")) == v.value
                n += 1
    assert n > 0


# ---- unit tests of the IR ----


def _small() -> ca.Function:
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2)
    a = ca.vertcat(ca.sin(x[0]) * y[1] + 3.5, ca.fmin(x[1], y[0]), ca.if_else(x[2] < y[0], x[0], 0))
    return ca.Function("small", [x, y], [a, ca.sign(x[0]) - 7], ["x", "y"], ["a", "b"])


def test_ir_of_a_small_function_and_its_dump() -> None:
    ir = from_function(_small())
    assert [sp.nnz for sp in ir.inputs] == [3, 2]
    assert [sp.nnz for sp in ir.output_sparsity] == [3, 1]
    assert op_counts(ir) == {"sin": 1, "mul": 1, "add": 1, "fmin": 1, "lt": 1,
                             "if_else_zero": 1, "sign": 1, "sub": 1}  # fmt: skip
    assert sum(isinstance(v, Input) for v in ir.values) == 5  # x[0] is loaded once, read 3 times
    text = dump(ir)
    assert text.splitlines()[0] == ("function small (double): 15 values (5 loads, 2 constants, "
                                    "8 operations), 4 stores")  # fmt: skip
    assert "  input  0 x: 3x1 dense" in text
    assert "%1  = sin %0" in text
    assert "%11 = if_else_zero %10, %0" in text
    assert "a[2] = %11" in text and "b[0] = %14" in text


def test_mx_functions_are_expanded() -> None:
    x = ca.MX.sym("x", 2)
    F = ca.Function("mxf", [x], [ca.sqrt(ca.dot(x, x)) * x])
    ir = from_function(F)
    assert op_counts(ir) == op_counts(from_function(F.expand()))
    assert op_counts(ir)["sqrt"] == 1


def test_dead_code_is_removed() -> None:
    ir = from_function(_small())
    before = emit_c(ir, "f")
    n = len(ir.values)
    dead = ir.copy()
    dead.values.append(Op("exp", (0,)))  # read by nothing
    dead.values.append(Op("mul", (n, 1)))
    assert "exp(" in emit_c(dead, "f")
    clean = eliminate_dead_code(dead)
    assert len(clean.values) == n
    assert clean.values == ir.values and clean.outputs == ir.outputs
    assert clean.notes == ["dead code: 2 value(s) removed"]
    assert emit_c(clean, "f").replace(" * dead code: 2 value(s) removed\n", "") == before
    # an output that no longer reads a value frees it and everything only it reads
    cut = ir.copy()
    cut.outputs = [o if o.index != 1 else type(o)(1, 0, 0) for o in ir.outputs]
    assert "sign" not in op_counts(eliminate_dead_code(cut))


def test_unknown_opcodes_are_refused_by_name() -> None:
    x = ca.SX.sym("x")
    with pytest.raises(IRError, match=r"OP_ERFINV \(id \d+\)"):
        from_function(ca.Function("g", [x], [ca.erfinv(x)]))


def test_invalid_ir_is_refused() -> None:
    ir = from_function(_small())
    bad = ir.copy()
    bad.values[1] = Op("sin", (5,))  # an operand defined after its user
    with pytest.raises(IRError, match="defined before"):
        bad.validate()
    bad = ir.copy()
    bad.outputs = bad.outputs[:-1]
    with pytest.raises(IRError, match="every output nonzero"):
        emit_c(bad)
    unlowered = ir.copy()
    unlowered.real = "float"  # 3.5 and 7 are float32 values; 0.1 is not
    unlowered.values.append(Const(0.1))
    with pytest.raises(IRError, match="not a float32"):
        unlowered.validate()


def test_literals_read_back_exactly() -> None:
    assert literal(2.0) == "2." and literal(-7.0) == "(-7.)" and literal(-0.0) == "(-0.)"
    assert literal(0.5) == "0.5" and literal(1 / 3) == "0.3333333333333333"
    assert literal(1e300) == "1e+300" and literal(5e-324) == "5e-324"
    assert literal(math.inf) == "HUGE_VAL" and literal(-math.inf, "float") == "(-HUGE_VALF)"
    assert literal(float(np.float32(0.1)), "float") == "0.1f"
    assert literal(3.0, "float") == "3.f"
    with pytest.raises(IRError):
        literal(0.1, "float")


# every operation of OPS, each on its own, against CasADi's C on special and random values
_X, _Y = ca.SX.sym("x"), ca.SX.sym("y")
_UNARY = {"neg": -_X, "twice": 2 * _X, "sq": _X**2, "inv": 1 / _X, "fabs": ca.fabs(_X),
          "sign": ca.sign(_X), "floor": ca.floor(_X), "ceil": ca.ceil(_X), "sqrt": ca.sqrt(_X),
          "exp": ca.exp(_X), "expm1": ca.expm1(_X), "log": ca.log(_X), "log1p": ca.log1p(_X),
          "sin": ca.sin(_X), "cos": ca.cos(_X), "tan": ca.tan(_X), "asin": ca.asin(_X),
          "acos": ca.acos(_X), "atan": ca.atan(_X), "sinh": ca.sinh(_X), "cosh": ca.cosh(_X),
          "tanh": ca.tanh(_X), "asinh": ca.asinh(_X), "acosh": ca.acosh(_X),
          "atanh": ca.atanh(_X), "erf": ca.erf(_X), "not": ca.logic_not(_X),
          "constpow": _X**3.5}  # fmt: skip
_BINARY = {"add": _X + _Y, "sub": _X - _Y, "mul": _X * _Y, "div": _X / _Y,
           "copysign": ca.copysign(_X, _Y), "fmin": ca.fmin(_X, _Y), "fmax": ca.fmax(_X, _Y),
           "fmod": ca.fmod(_X, _Y), "remainder": ca.remainder(_X, _Y), "pow": _X**_Y,
           "hypot": ca.hypot(_X, _Y), "atan2": ca.atan2(_X, _Y), "lt": _X < _Y, "le": _X <= _Y,
           "eq": _X == _Y, "ne": _X != _Y, "and": ca.logic_and(_X, _Y),
           "or": ca.logic_or(_X, _Y), "if_else_zero": ca.if_else(_X, _Y, 0)}  # fmt: skip


def test_every_operation_matches_casadi_c(build_dir: Path) -> None:
    assert set(_UNARY) | set(_BINARY) == set(OPS)
    F = ca.Function("every_op", [_X, _Y], [ca.vertcat(*_UNARY.values(), *_BINARY.values())])
    ir = from_function(F)
    major_minor = tuple(int(x) for x in str(ca.__version__).split(".")[:2])
    # CasADi 3.6 keeps 2*x a multiplication (3.8 makes it OP_TWICE)
    assert set(OPS) - set(op_counts(ir)) == (set() if major_minor >= (3, 8) else {"twice"})
    special = [0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 3.0, 1e-310, 1e300, -1e300, math.inf, -math.inf,
               math.nan, 0.75, 7.0]  # fmt: skip
    rng = np.random.default_rng(5)
    rows = np.array(
        [(a, b) for a in special for b in special]
        + list(rng.normal(size=(500, 2)) * 10.0 ** rng.uniform(-3, 3, size=(500, 1)))
    )
    ours, _ = build_ir_lib(build_dir, "every_op_ir", ir)[0].run(rows)
    theirs, _ = build_casadi_lib(build_dir, "every_op_casadi", F).run(rows)
    # fmin and fmax of +0 and -0 may be either zero (C99 F.9.9.2-3): GCC treats the builtins as
    # commutative and swaps operands of a direct call, glibc returns the second one; CasADi's C
    # calls them from its out-of-line casadi_fmin. Those two rows are compared without the sign.
    names = [*_UNARY, *_BINARY]
    ties = (
        (rows[:, 0] == 0) & (rows[:, 1] == 0) & (np.signbit(rows[:, 0]) != np.signbit(rows[:, 1]))
    )
    assert ties.sum() == 2
    for op in ("fmin", "fmax"):
        j = names.index(op)
        assert (ours[ties, j] == 0).all() and (theirs[ties, j] == 0).all()
        ours[ties, j] = theirs[ties, j] = 0.0
    assert mismatch(ours, theirs) == ""

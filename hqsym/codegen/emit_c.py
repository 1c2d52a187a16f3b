"""C from the IR (:mod:`hqsym.symbolic.ir`): one function, C99, no work vector, no heap.

:func:`emit_c` prints ``int NAME(const real* const* arg, real* const* res)`` (the signature of
the generated files' pointer-table entries) computing every value of the IR in its order with the
operation CasADi's C computes for it, so that the result is the same bit for bit:

* ``sq`` is ``x*x`` (CasADi's ``casadi_sq``), ``twice`` ``2.*x``, ``inv`` ``1./x``, ``fabs``,
  ``fmin``, ``fmax`` the C99 functions CasADi's helpers call, ``sign`` CasADi's
  ``x<0 ? -1 : x>0 ? 1 : x`` (NaN stays NaN), ``constpow`` ``pow``;
* comparisons and logic give ``1.`` or ``0.`` (``((x<y) ? 1. : 0.)``, the form of the generated
  files: MISRA C:2012 rule 10.3, the value C's ``int`` 0 or 1 converts to), ``if_else_zero`` is
  ``(c?x:0.)``;
* constants are written in so that the compiler reads them back exactly: integers as ``2.``,
  others as the shortest decimal that rounds to the value, ``HUGE_VAL`` / ``((double)NAN)`` for
  the infinities and NaN, negative ones in parentheses;
* loads (``arg[i][k]``) and constants are written into the statements that read them; every
  other value is a local (``double a07;``, one declaration a line), reused as soon as it is dead;
  every output nonzero is stored right after its value is computed (CasADi's C does the same).

In float32 (an IR lowered by :func:`hqsym.codegen.passes.lower_float32`) the type is ``float``,
every libm function its ``f`` variant and every literal an ``f`` literal of the float32 constant:
no double operation is left. ``hq_tanh`` (:func:`hqsym.codegen.passes.inline_tanh`) is hqsym's
inline tanh, whose source (:func:`hqsym.codegen.tanh.tanh_source`) is emitted before the function.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hqsym.codegen.tanh import TANH_NAME, tanh_source
from hqsym.symbolic.ir import EARLY_RETURN_OPS, IR, Const, Input, IRError, Op, op_counts

__all__ = [
    "C_TYPES",
    "POINTER_TABLES",
    "Convention",
    "comment_lines",
    "emit_c",
    "emit_function",
    "literal",
    "singular_stores",
]

C_TYPES: dict[str, str] = {"double": "double", "float": "float"}
"""IR precision -> C type."""

_LIBM1 = ("sqrt", "exp", "expm1", "log", "log1p", "sin", "cos", "tan", "asin", "acos", "atan",
          "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "erf", "fabs", "floor",
          "ceil")  # fmt: skip
_LIBM2 = ("fmin", "fmax", "copysign", "fmod", "remainder", "pow", "hypot", "atan2")
_INFIX = {"add": "+", "sub": "-", "mul": "*", "div": "/"}
_COMPARE = {"lt": "<", "le": "<=", "eq": "==", "ne": "!=", "and": "&&", "or": "||"}


def literal(x: float, real: str = "double") -> str:
    """A C literal of type ``real`` that the compiler reads back as exactly ``x`` (``x`` must be
    a float32 value when ``real`` is ``"float"``); negative values in parentheses."""
    f = real == "float"
    if math.isnan(x):
        return "NAN" if f else "((double)NAN)"
    if math.isinf(x):
        text = "HUGE_VALF" if f else "HUGE_VAL"
        return text if x > 0 else f"(-{text})"
    if f and float(np.float32(x)) != x:
        raise IRError(f"{x!r} is not a float32 value; lower the IR first")
    if x == int(x) and abs(x) < 2.0**53:
        text = f"{int(abs(x))}."
    else:
        text = str(np.float32(abs(x))) if f else repr(abs(x))
        if not any(c in text for c in ".e"):
            text += "."
    text += "f" if f else ""
    return f"(-{text})" if math.copysign(1.0, x) < 0 else text


Form = Callable[[list[str]], str]
"""An operation's C text from its operands' texts."""


def _forms(real: str) -> dict[str, Form]:
    """Operation -> its C text from its operands' texts: comparisons and logic as MISRA C:2012
    rule 10.3 has them, ``((x<y) ? 1. : 0.)`` (an essentially Boolean value is not assigned to a
    floating object); gcc and clang compile it as C's ``int`` result, within a few instructions
    (update at gcc -O2: 1,953 against 1,949, callgrind)."""
    suffix = "f" if real == "float" else ""

    def lit(x: float) -> str:
        return literal(x, real)

    def infix(sym: str) -> Form:
        return lambda a: f"({a[0]}{sym}{a[1]})"

    def boolean(sym: str) -> Form:
        return lambda a: f"(({a[0]}{sym}{a[1]}) ? {lit(1)} : {lit(0)})"

    def call(fn: str, n: int) -> Form:
        return lambda a: f"{fn}{suffix}(" + ",".join(a[:n]) + ")"

    forms: dict[str, Form] = {}
    for op, sym in _INFIX.items():
        forms[op] = infix(sym)
    for op, sym in _COMPARE.items():
        forms[op] = boolean(sym)
    for fn in _LIBM1:
        forms[fn] = call(fn, 1)
    for fn in _LIBM2:
        forms[fn] = call(fn, 2)
    forms["constpow"] = forms["pow"]
    forms["neg"] = lambda a: f"(-{a[0]})"
    forms["twice"] = lambda a: f"({lit(2)}*{a[0]})"
    forms["sq"] = lambda a: f"({a[0]}*{a[0]})"
    forms["inv"] = lambda a: f"({lit(1)}/{a[0]})"
    forms["sign"] = lambda a: (
        f"(({a[0]}<{lit(0)}) ? {lit(-1)} : (({a[0]}>{lit(0)}) ? {lit(1)} : {a[0]}))"
    )
    forms["not"] = lambda a: f"((!{a[0]}) ? {lit(1)} : {lit(0)})"
    forms["if_else_zero"] = lambda a: f"({a[0]}?{a[1]}:{lit(0)})"
    forms[TANH_NAME] = lambda a: f"{TANH_NAME}({a[0]})"
    return forms


_IN_PLACE = (*EARLY_RETURN_OPS, "clamp")
"""Operations printed on their operand's local when it dies there (``if`` statements)."""


def _locals(ir: IR) -> tuple[dict[int, int], int]:
    """Value -> local number for every operation (loads and constants are written in), a local
    reused once its value is dead (after its last reader, or its store right after it); a
    ``guard_gt`` or ``clamp`` takes its operand's local when it is the operand's last reader.
    And the number of locals."""
    last = list(range(len(ir.values)))  # a value's stores follow it at once
    for k, v in enumerate(ir.values):
        if isinstance(v, Op):
            for a in v.args:
                last[a] = k
    name: dict[int, int] = {}
    free: list[int] = []
    n = 0
    for k, v in enumerate(ir.values):
        if not isinstance(v, Op):
            continue
        x = v.args[0]
        if v.op in _IN_PLACE and x in name and last[x] == k:
            name[k] = name[x]
        else:
            free += [name[a] for a in set(v.args) if a in name and last[a] == k]
            free.sort(reverse=True)
            if free:
                name[k] = free.pop()
            else:
                name[k], n = n, n + 1
        if last[k] == k:  # stored only, or never read
            free.append(name[k])
    return name, n


@dataclass(frozen=True)
class Convention:
    """How a printed function reads its inputs and writes its outputs: through the pointer
    tables ``arg[i][k]`` / ``res[i][k]`` (``inputs`` empty), or flat: one pointer per input,
    named ``inputs[i]``, and every output nonzero in ``out[k]``, the outputs concatenated."""

    inputs: tuple[str, ...] = ()

    @property
    def flat(self) -> bool:
        """One pointer per input and one output array."""
        return bool(self.inputs)

    def load(self, i: int, k: int) -> str:
        """The C text of nonzero ``k`` of input ``i``."""
        return f"{self.inputs[i]}[{k}]" if self.flat else f"arg[{i}][{k}]"

    def store(self, ir: IR, i: int, k: int) -> str:
        """The C lvalue of nonzero ``k`` of output ``i``."""
        if not self.flat:
            return f"res[{i}][{k}]"
        return f"out[{sum(sp.nnz for sp in ir.output_sparsity[:i]) + k}]"

    def parameters(self, real: str) -> str:
        """The parameter list of a function of this convention."""
        if not self.flat:
            return f"const {real}* const* arg, {real}* const* res"
        return ", ".join(f"const {real}* {n}" for n in self.inputs) + f", {real}* out"


POINTER_TABLES = Convention()
"""``int f(const real* const* arg, real* const* res)``."""


def singular_stores(ir: IR, convention: Convention = POINTER_TABLES) -> list[str]:
    """What a guard (``guard_gt``, ...) does by default when it fails: every output nonzero 0,
    return 1."""
    zero = literal(0.0, ir.real)
    return [
        f"{convention.store(ir, o.index, o.nz)}={zero};"
        for o in sorted(ir.outputs, key=lambda o: (o.index, o.nz))
    ] + ["return 1;"]


def emit_function(
    ir: IR,
    symbol: str,
    convention: Convention = POINTER_TABLES,
    singular: list[str] | None = None,
    storage: str = "",
) -> tuple[str, int]:
    """The C definition of ``int symbol(...)`` computing ``ir`` (module doc) in ``convention``,
    with ``storage`` (``"static "``) before it; and its number of locals (comparisons and logic
    in MISRA C:2012 rule 10.3's form, :func:`_forms`). ``singular``: the statements a failing guard
    (``guard_gt``, ...) runs (default :func:`singular_stores`)."""
    ir.validate()
    if ir.real not in C_TYPES:
        raise IRError(f"{ir.name}: unknown precision {ir.real!r}")
    real = C_TYPES[ir.real]
    forms = _forms(ir.real)
    name, n_locals = _locals(ir)
    width = max(2, len(str(max(n_locals - 1, 0))))
    fail = singular if singular is not None else singular_stores(ir, convention)
    stores: dict[int, list[str]] = {}
    for o in ir.outputs:
        stores.setdefault(o.value, []).append(convention.store(ir, o.index, o.nz))
    text: dict[int, str] = {}
    body: list[str] = []
    read: set[int] = set()
    for k, v in enumerate(ir.values):
        if isinstance(v, Input):
            text[k] = convention.load(v.index, v.nz)
            read.add(v.index)
        elif isinstance(v, Const):
            text[k] = literal(v.value, ir.real)
        else:
            if v.op not in forms and v.op not in _IN_PLACE:
                raise IRError(f"{ir.name}: no C form for operation {v.op!r}")
            text[k] = f"a{name[k]:0{width}d}"
            body += _statement(ir, v, text, text[k], forms, fail)
        body += [f"  {target}={text[k]};" for target in stores.get(k, [])]
    decls = [f"  {real} a{i:0{width}d};" for i in range(n_locals)]
    if convention.flat:
        unused = [f"  (void){n};" for i, n in enumerate(convention.inputs) if i not in read]
        unused += [] if ir.outputs else ["  (void)out;"]
    else:
        unused = ([] if read else ["  (void)arg;"]) + ([] if ir.outputs else ["  (void)res;"])
    signature = f"{storage}int {symbol}({convention.parameters(real)})"
    lines = [signature + " {", *decls, *unused, *body, "  return 0;", "}", ""]
    return "\n".join(lines), n_locals


def _statement(ir: IR, v: Op, text: dict[int, str], lhs: str, forms: dict[str, Form],
               fail: list[str]) -> list[str]:  # fmt: skip
    """The C statements of operation ``v`` into the local ``lhs``."""
    a = [text[x] for x in v.args]
    if v.op not in _IN_PLACE:
        return [f"  {lhs}={forms[v.op](a)};"]
    out = [] if a[0] == lhs else [f"  {lhs}={a[0]};"]
    bound = a[1]
    if v.op in EARLY_RETURN_OPS:
        test, fails = {"guard_gt": (f"{lhs} > {bound}", f"{lhs} <= {bound}"),
                       "guard_ge": (f"{lhs} >= {bound}", f"{lhs} < {bound}")}[v.op]  # fmt: skip
        return out + [f"  if (!({test})) {{ /* {fails}: the singular set */",
                      *(f"    {s}" for s in fail), "  }"]  # fmt: skip
    neg = f"-{bound}"  # the clamps' bounds are positive
    return out + [f"  if ({lhs} > {bound}) {{ /* never active on the function's domain */",
                  f"    {lhs} = {bound};", "  }", f"  if ({lhs} < {neg}) {{",
                  f"    {lhs} = {neg};", "  }"]  # fmt: skip


def emit_c(ir: IR, symbol: str | None = None, comment: bool = True) -> str:
    """A C99 translation unit defining ``int symbol(const real* const* arg, real* const* res)``
    (``symbol`` defaults to the IR's name) that stores every output nonzero of ``ir`` into
    ``res[i][k]`` from the inputs' nonzeros ``arg[i][k]`` and returns 0 (module doc). Every
    ``arg[i]`` and ``res[i]`` must point to its full vector and no output may overlap an
    input."""
    sym = symbol or ir.name
    definition, _ = emit_function(ir, sym)
    real = C_TYPES[ir.real]
    out: list[str] = []
    if comment:
        out += [*comment_lines(ir, f"{sym} ({real}): printed by hqsym.codegen.emit_c from the "
                               f"IR of {ir.name}"), ""]  # fmt: skip
    out += ["#include <math.h>", ""]
    if any(isinstance(v, Op) and v.op == TANH_NAME for v in ir.values):
        out += [tanh_source(real).rstrip("\n"), ""]
    out += [f"int {sym}({POINTER_TABLES.parameters(real)});", "", definition]
    return "\n".join(out)


def comment_lines(ir: IR, title: str) -> list[str]:
    """A block comment: ``title``, the operation counts and the IR's notes."""
    counts = op_counts(ir)
    ranked = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    detail = ", ".join(f"{op} {n}" for op, n in ranked)
    return [f"/* {title}", f" * operations: {sum(counts.values())} ({detail})",
            *(f" * {note}" for note in ir.notes), " */"]  # fmt: skip

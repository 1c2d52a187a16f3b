"""A small SSA intermediate representation of a CasADi function, built from its instruction list.

It lives in the symbolic layer because both sides need it: the specification's identity and the
design hash are its canonical text (:mod:`hqsym.symbolic.canonical`), and the code generator's
passes (:mod:`hqsym.codegen.passes`) and C printer (:mod:`hqsym.codegen.emit_c`) work on it.

CasADi's C printer (``casadi.CodeGenerator``) is one view of an SX function; its algorithm, read
through the public instruction API (``n_instructions``, ``instruction_id``, ``instruction_input``,
``instruction_output``, ``instruction_constant``), is another that does not depend on how a
CasADi version prints. :func:`from_function` turns that list into single assignment:

* every **value** is defined once: an :class:`Input` (one nonzero of one input), a :class:`Const`
  or an :class:`Op` (an operation name of :data:`OPS` with the ids of its operands); values are
  kept in a topological order (CasADi's order: every operand before its users);
* every **output** nonzero (:class:`Output`) names the value stored there;
* every input and output keeps its :class:`Sparsity` (the nonzeros are what ``arg[i][k]`` and
  ``res[i][k]`` hold).

CasADi's work slots, reused between values, are resolved into value ids; loads of the same input
nonzero and constants with the same bit pattern are shared. Operations are named by hqsym (the
lower-case CasADi name without ``OP_``, so ``"if_else_zero"`` for ``OP_IF_ELSE_ZERO``) and mapped
from ``casadi.OP_*`` by name, not by number: the numbers differ between CasADi versions. An
opcode outside :data:`OPS` (a call, a free parameter, ``erfinv``, ...) is refused with
:class:`IRError` naming it. :func:`eliminate_dead_code` drops what no output reads;
:func:`dump` prints the IR one value a line.

The C printer is :mod:`hqsym.codegen.emit_c`; passes are in :mod:`hqsym.codegen.passes`.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "CASADI_OPS",
    "EARLY_RETURN_OPS",
    "EXTRA_OPS",
    "IR",
    "OPS",
    "Const",
    "IRError",
    "Input",
    "Op",
    "Output",
    "Sparsity",
    "Value",
    "dump",
    "eliminate_dead_code",
    "from_function",
    "op_counts",
    "reordered",
]


class IRError(ValueError):
    """A function the IR cannot represent (an unknown opcode, not an SX function, ...), or an IR
    that breaks its invariants; the message names the function and, for an opcode, its name."""


OPS: dict[str, int] = {
    # arithmetic
    "add": 2, "sub": 2, "mul": 2, "div": 2, "neg": 1, "twice": 1, "sq": 1, "inv": 1,
    "fabs": 1, "sign": 1, "copysign": 2, "fmin": 2, "fmax": 2, "fmod": 2, "remainder": 2,
    "floor": 1, "ceil": 1,
    # libm
    "sqrt": 1, "exp": 1, "expm1": 1, "log": 1, "log1p": 1, "pow": 2, "constpow": 2, "hypot": 2,
    "sin": 1, "cos": 1, "tan": 1, "asin": 1, "acos": 1, "atan": 1, "atan2": 2,
    "sinh": 1, "cosh": 1, "tanh": 1, "asinh": 1, "acosh": 1, "atanh": 1, "erf": 1,
    # comparisons and logic (values 0 or 1)
    "lt": 2, "le": 2, "eq": 2, "ne": 2, "not": 1, "and": 2, "or": 2,
    # c ? x : 0
    "if_else_zero": 2,
}  # fmt: skip
"""Operation name -> number of operands: CasADi's elementwise operations the IR represents. Passes
may add operations of their own (:data:`EXTRA_OPS`)."""

EXTRA_OPS: dict[str, int] = {
    "hq_tanh": 1, "guard_gt": 2, "guard_ge": 2, "clamp": 2}  # fmt: skip
"""Operations only passes create: ``hq_tanh`` is hqsym's inline tanh (:mod:`hqsym.codegen.tanh`,
:func:`hqsym.codegen.passes.inline_tanh`); ``guard_gt(x, c)`` is ``x``, and makes the function
return early (every output 0, return code 1) unless ``x > c`` (NaN returns), ``guard_ge(x, c)``
likewise unless ``x >= c``; ``clamp(x, c)`` is ``x`` limited
to ``[-c, c]`` (NaN stays NaN) (:mod:`hqsym.codegen.passes.guards`)."""
EARLY_RETURN_OPS: tuple[str, ...] = ("guard_gt", "guard_ge")
"""The operations of :data:`EXTRA_OPS` that may return early."""

_STRUCTURAL = ("input", "output", "const")


def _casadi_ops() -> dict[int, str]:
    """``casadi.OP_* number -> IR name`` for this CasADi, by name (see the module doc)."""
    table: dict[int, str] = {}
    for name in (*OPS, *_STRUCTURAL):
        code = getattr(ca, "OP_" + name.upper(), None)
        if code is not None:
            table[int(code)] = name
    return table


CASADI_OPS: dict[int, str] = _casadi_ops()
"""The opcodes of the running CasADi the IR reads (operations of :data:`OPS` and the structural
``input``, ``output``, ``const``)."""

_OPCODE_NAMES: dict[int, str] = {
    int(getattr(ca, a)): a for a in dir(ca) if a.startswith("OP_") and a.isupper()
}


@dataclass(frozen=True)
class Input:
    """Nonzero ``nz`` of input ``index`` (``arg[index][nz]``)."""

    index: int
    nz: int


@dataclass(frozen=True)
class Const:
    """A floating-point constant."""

    value: float

    def key(self) -> bytes:
        """The constant's bit pattern (``-0.0`` and ``0.0`` differ, every NaN is its own)."""
        return struct.pack("<d", self.value)


@dataclass(frozen=True)
class Op:
    """Operation ``op`` (a name of :data:`OPS` or :data:`EXTRA_OPS`) on the values ``args``."""

    op: str
    args: tuple[int, ...]


Value = Input | Const | Op


@dataclass(frozen=True)
class Output:
    """Nonzero ``nz`` of output ``index`` (``res[index][nz]``) holds value ``value``."""

    index: int
    nz: int
    value: int


@dataclass(frozen=True)
class Sparsity:
    """A compressed-column sparsity pattern (CasADi's): ``colind`` has ``ncol + 1`` entries."""

    nrow: int
    ncol: int
    colind: tuple[int, ...]
    row: tuple[int, ...]

    @property
    def nnz(self) -> int:
        """The number of structural nonzeros."""
        return len(self.row)

    @property
    def dense(self) -> bool:
        """Whether every entry is a structural nonzero."""
        return self.nnz == self.nrow * self.ncol

    @classmethod
    def of(cls, sp: Any) -> Sparsity:
        """From a ``casadi.Sparsity``."""
        return cls(int(sp.size1()), int(sp.size2()), tuple(int(c) for c in sp.colind()),
                   tuple(int(r) for r in sp.row()))  # fmt: skip

    def describe(self) -> str:
        """``3x1 dense`` or ``4x4, 7 nz``."""
        shape = f"{self.nrow}x{self.ncol}"
        return f"{shape} dense" if self.dense else f"{shape}, {self.nnz} nz"


@dataclass
class IR:
    """One function in single assignment (module doc). ``real`` is the precision the values are
    computed in: ``"double"`` as built, ``"float"`` after :func:`hqsym.codegen.passes.
    lower_float32` (then every constant is a float32 value)."""

    name: str
    values: list[Value]
    outputs: list[Output]
    inputs: tuple[Sparsity, ...]
    output_sparsity: tuple[Sparsity, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    real: str = "double"
    notes: list[str] = field(default_factory=list)
    """What the passes did, one line each (for the printed C's comment and :func:`dump`)."""

    def copy(self) -> IR:
        """A copy whose lists can be changed without changing this one."""
        return replace(self, values=list(self.values), outputs=list(self.outputs),
                       notes=list(self.notes))  # fmt: skip

    def users(self) -> list[int]:
        """How many operations and outputs read each value."""
        n = [0] * len(self.values)
        for v in self.values:
            if isinstance(v, Op):
                for a in v.args:
                    n[a] += 1
        for o in self.outputs:
            n[o.value] += 1
        return n

    def validate(self) -> None:
        """Check the invariants: operands defined before use and of the right number, known
        operations, every output nonzero stored exactly once, inputs within their sparsity."""
        known = {**OPS, **EXTRA_OPS}
        for k, v in enumerate(self.values):
            if isinstance(v, Op):
                if v.op not in known:
                    raise IRError(f"{self.name}: value %{k}: unknown operation {v.op!r}")
                if len(v.args) != known[v.op]:
                    raise IRError(f"{self.name}: value %{k}: {v.op} takes {known[v.op]} "
                                  f"operands, not {len(v.args)}")  # fmt: skip
                if any(not 0 <= a < k for a in v.args):
                    raise IRError(f"{self.name}: value %{k}: an operand not defined before it")
            elif isinstance(v, Input):
                if not (0 <= v.index < len(self.inputs) and 0 <= v.nz < self.inputs[v.index].nnz):
                    raise IRError(f"{self.name}: value %{k}: input ({v.index}, {v.nz}) out of "
                                  "range")  # fmt: skip
            elif self.real == "float" and not _is_float32(v.value):
                raise IRError(f"{self.name}: value %{k}: constant {v.value!r} is not a float32")
        seen = {(o.index, o.nz) for o in self.outputs}
        want = {(i, k) for i, sp in enumerate(self.output_sparsity) for k in range(sp.nnz)}
        if seen != want or len(seen) != len(self.outputs):
            raise IRError(f"{self.name}: the outputs do not store every output nonzero once")
        if any(not 0 <= o.value < len(self.values) for o in self.outputs):
            raise IRError(f"{self.name}: an output of an undefined value")


def _is_float32(x: float) -> bool:
    return math.isnan(x) or float(np.float32(x)) == x


def _expanded(F: Any) -> Any:
    """``F`` as an SX function (an MX one expanded)."""
    if not isinstance(F, ca.Function):
        raise IRError(f"not a casadi.Function: {type(F).__name__}")
    if F.is_a("SXFunction"):
        return F
    try:
        G = F.expand()
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise IRError(f"{F.name()}: a {F.class_name()} that does not expand to an SX function: "
                      f"{first}") from None  # fmt: skip
    if not G.is_a("SXFunction"):
        raise IRError(f"{F.name()}: expands to a {G.class_name()}, not an SXFunction")
    return G


def from_function(F: Any) -> IR:
    """The IR of ``F`` (an SX ``casadi.Function``; an MX one is expanded first), in CasADi's
    order. Raises :class:`IRError` naming the first opcode outside :data:`OPS`."""
    G = _expanded(F)
    name = str(G.name())
    values: list[Value] = []
    slot: dict[int, int] = {}  # CasADi work slot -> the value it holds now
    interned: dict[object, int] = {}
    outputs: list[Output] = []

    def define(v: Value, key: object | None = None) -> int:
        if key is not None and key in interned:
            return interned[key]
        values.append(v)
        if key is not None:
            interned[key] = len(values) - 1
        return len(values) - 1

    for k in range(G.n_instructions()):
        code = int(G.instruction_id(k))
        op = CASADI_OPS.get(code)
        if op is None:
            opname = _OPCODE_NAMES.get(code, f"opcode {code}")
            raise IRError(f"{name}: instruction {k} is {opname} (id {code}), which hqsym's IR "
                          f"does not support (supported: {', '.join(sorted(OPS))})")  # fmt: skip
        ins = [int(i) for i in G.instruction_input(k)]
        outs = [int(o) for o in G.instruction_output(k)]
        if op == "input":
            i, nz = ins
            slot[outs[0]] = define(Input(i, nz), ("input", i, nz))
        elif op == "const":
            c = Const(float(G.instruction_constant(k)))
            slot[outs[0]] = define(c, ("const", c.key()))
        elif op == "output":
            i, nz = outs
            outputs.append(Output(i, nz, slot[ins[0]]))
        else:
            arity = OPS[op]
            if len(ins) < arity:
                raise IRError(f"{name}: instruction {k} ({op}) has {len(ins)} operands, "
                              f"expected {arity}")  # fmt: skip
            slot[outs[0]] = define(Op(op, tuple(slot[i] for i in ins[:arity])))
    ir = IR(
        name=name,
        values=values,
        outputs=outputs,
        inputs=tuple(Sparsity.of(G.sparsity_in(i)) for i in range(G.n_in())),
        output_sparsity=tuple(Sparsity.of(G.sparsity_out(i)) for i in range(G.n_out())),
        input_names=tuple(str(G.name_in(i)) for i in range(G.n_in())),
        output_names=tuple(str(G.name_out(i)) for i in range(G.n_out())),
    )
    ir.validate()
    return ir


def reordered(ir: IR, order: list[int]) -> IR:
    """A copy of ``ir`` holding the values ``order`` names (old ids, every operand before its
    users), renumbered in that order; the outputs follow their values."""
    new_id = {old: new for new, old in enumerate(order)}
    out = ir.copy()
    out.values = [
        Op(v.op, tuple(new_id[a] for a in v.args)) if isinstance(v, Op) else v
        for v in (ir.values[k] for k in order)
    ]
    out.outputs = [replace(o, value=new_id[o.value]) for o in ir.outputs]
    return out


def eliminate_dead_code(ir: IR) -> IR:
    """``ir`` without the values no output depends on (order kept, ids renumbered)."""
    live = [False] * len(ir.values)
    for o in ir.outputs:
        live[o.value] = True
    for k in range(len(ir.values) - 1, -1, -1):  # operands come before their users
        v = ir.values[k]
        if live[k] and isinstance(v, Op):
            for a in v.args:
                live[a] = True
    out = reordered(ir, [k for k in range(len(ir.values)) if live[k]])
    removed = len(ir.values) - len(out.values)
    if removed:
        out.notes.append(f"dead code: {removed} value(s) removed")
    return out


def op_counts(ir: IR) -> Counter[str]:
    """Operations by name (inputs, constants and outputs not counted)."""
    return Counter(v.op for v in ir.values if isinstance(v, Op))


def _arg_name(ir: IR, i: int) -> str:
    return ir.input_names[i] if i < len(ir.input_names) else f"i{i}"


def dump(ir: IR) -> str:
    """The IR as text: a header (name, precision, counts), the inputs and outputs with their
    sparsity, one line per value (``%k = op %a, %b``) and one per output nonzero."""
    counts = op_counts(ir)
    n_in = sum(isinstance(v, Input) for v in ir.values)
    n_const = sum(isinstance(v, Const) for v in ir.values)
    lines = [
        f"function {ir.name} ({ir.real}): {len(ir.values)} values ({n_in} loads, {n_const} "
        f"constants, {sum(counts.values())} operations), {len(ir.outputs)} stores",
    ]
    lines += [f"  note: {n}" for n in ir.notes]
    for i, sp in enumerate(ir.inputs):
        lines.append(f"  input  {i} {_arg_name(ir, i)}: {sp.describe()}")
    for i, sp in enumerate(ir.output_sparsity):
        lines.append(f"  output {i} {ir.output_names[i]}: {sp.describe()}")
    width = len(str(max(len(ir.values) - 1, 0)))
    for k, v in enumerate(ir.values):
        lhs = f"%{k:<{width}} ="
        if isinstance(v, Input):
            lines.append(f"{lhs} input {_arg_name(ir, v.index)}[{v.nz}]")
        elif isinstance(v, Const):
            lines.append(f"{lhs} const {v.value!r}")
        else:
            lines.append(f"{lhs} {v.op} " + ", ".join(f"%{a}" for a in v.args))
    for o in ir.outputs:
        lines.append(f"{ir.output_names[o.index]}[{o.nz}] = %{o.value}")
    return "\n".join(lines) + "\n"

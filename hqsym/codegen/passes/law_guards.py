"""The law's guards on the singular set, as a pass on the IR (the paper's form, hqsym.controller).

Where the law has it, :func:`law_guards` finds on the graph

* ``|mu|``: the value of the output ``mu_norm`` (``mu_output``), which must be a ``sqrt``; for a
  function without that output, the one ``sqrt`` of a sum of three squares that some ``div``
  divides by;
* ``|u_t/|mu||^2 = 2 (1 + c)``: the one sum of four squares under a ``sqrt`` whose terms are each
  a quotient by ``|mu|``;

and inserts

* ``guard_gt(|mu|, HQSYM_MU_MIN)`` read by every operation that read ``|mu|`` (the output still
  stores ``|mu|`` itself): the printed function returns on the singular set (every output 0,
  return code 1) before it divides by ``|mu|``;
* ``guard_gt(|u_t/|mu||^2, U2_MIN)`` read by everything that read that sum;
* ``clamp(x, UT_BOUND)`` for each component ``x`` of ``u_t/|mu|``, read by everything that read
  ``x``: never active where the law is evaluated on unit quaternions (``|x| <= 2``), it makes
  the bound visible to an interval analysis (docs/runtime.md, lever C).

A ``guard_gt`` is its operand's value (with the early return as a side effect), a ``clamp`` its
operand limited to ``[-bound, bound]`` (NaN stays NaN): where no guard returns and no clamp acts
the values are the law's bit for bit. The runtime's update rejects every step these return on
(``HQSYM_ERR_SINGULAR``), so no status changes (tests/test_singular_guards.py). A function
without that form is returned unchanged.

A generic, graph-derived pass for every division may replace or extend this one
(:mod:`hqsym.codegen.passes`); this one keeps exactly the guards the generated law has had.
"""

from __future__ import annotations

from hqsym.codegen.ir import IR, Const, Op, Value

__all__ = ["MU_MIN", "U2_MIN", "UT_BOUND", "law_guards"]

MU_MIN = 1.0e-3
"""``HQSYM_MU_MIN`` of the runtime (hqsym/codegen/templates/runtime.h; a test checks they are
one number): the law returns below ``|mu|`` = this."""
U2_MIN = 1.0e-4
"""The early return below ``|u_t/|mu||^2 = 2 (1 + c)`` = this (hqsym.controller's ``u2``):
implied by the runtime's rejection (docs/runtime.md, "the singular set first"): ``1 + c <=
U2_MIN / 2 = 5e-5`` (plus the rounding, below 1e-6), below ``HQSYM_ONE_PLUS_C_MIN``."""
UT_BOUND = 4.0
"""The bound each component of ``u_t/|mu| = [1 + c, a x b]`` is clamped to: the law guarantees
``|.| <= 2`` (``|a| = |b| = 1``, plus the rounding), so the clamp is never active where the law
is evaluated on unit quaternions."""


def _op(values: list[Value], k: int, name: str) -> Op | None:
    v = values[k]
    return v if isinstance(v, Op) and v.op == name else None


def _square_terms(values: list[Value], k: int) -> list[int] | None:
    """The ``x`` of each ``sq(x)`` (``x`` an operation) when value ``k`` is a tree of ``add`` of
    such squares, else ``None``."""
    if (sq := _op(values, k, "sq")) is not None:
        return [sq.args[0]] if isinstance(values[sq.args[0]], Op) else None
    if (add := _op(values, k, "add")) is not None:
        left, right = (_square_terms(values, a) for a in add.args)
        return None if left is None or right is None else left + right
    return None


def law_guards(ir: IR, mu_output: str | None = None) -> IR:
    """``ir`` with the guards and clamps of the module doc. ``mu_output``: the name of the output
    that stores ``|mu|`` (the law's ``mu_norm``); ``None`` to find ``|mu|`` by its form. Raises
    ``ValueError`` when that output is not stored once, or not from a ``sqrt``."""
    values = ir.values
    sqrts = [k for k, v in enumerate(values) if isinstance(v, Op) and v.op == "sqrt"]
    terms = {k: _square_terms(values, values[k].args[0]) for k in sqrts}  # type: ignore[union-attr]
    mu: int | None = None
    if mu_output is not None:
        i = ir.output_names.index(mu_output)
        stores = [o.value for o in ir.outputs if o.index == i]
        if len(stores) != 1:
            raise ValueError(f"{ir.name}: {mu_output} is not stored once")
        mu = stores[0]
        if _op(values, mu, "sqrt") is None:
            raise ValueError(f"{ir.name}: {mu_output} is not a sqrt")
    else:
        divisors = {v.args[1] for v in values if isinstance(v, Op) and v.op == "div"}
        norms = [k for k in sqrts if (t := terms[k]) is not None and len(t) == 3 and k in divisors]
        if len(norms) == 1:
            mu = norms[0]
    if mu is None:
        return ir.copy()
    fours = [
        k
        for k in sqrts
        if (t := terms[k]) is not None
        and len(t) == 4
        and all((d := _op(values, x, "div")) is not None and d.args[1] == mu for x in t)
    ]
    redirect: dict[int, tuple[str, float]] = {mu: ("guard_gt", MU_MIN)}
    if len(fours) == 1:
        sqrt = values[fours[0]]
        assert isinstance(sqrt, Op)
        redirect[sqrt.args[0]] = ("guard_gt", U2_MIN)
        for x in terms[fours[0]] or []:
            redirect[x] = ("clamp", UT_BOUND)
    return _insert(ir, redirect)


def _insert(ir: IR, redirect: dict[int, tuple[str, float]]) -> IR:
    """``ir`` with ``op(k, bound)`` right after each value ``k`` of ``redirect``, read by every
    operation that read ``k`` (the outputs keep reading ``k``)."""
    values: list[Value] = []
    new_id: dict[int, int] = {}  # old value -> the value its readers read now
    stored: dict[int, int] = {}  # old value -> the value itself
    consts: dict[bytes, int] = {}
    for k, v in enumerate(ir.values):
        if isinstance(v, Const):
            consts.setdefault(v.key(), len(values))
        values.append(Op(v.op, tuple(new_id[a] for a in v.args)) if isinstance(v, Op) else v)
        new_id[k] = stored[k] = len(values) - 1
        if k in redirect:
            op, bound = redirect[k]
            c = Const(bound)
            if c.key() not in consts:
                consts[c.key()] = len(values)
                values.append(c)
            values.append(Op(op, (stored[k], consts[c.key()])))
            new_id[k] = len(values) - 1
    out = ir.copy()
    out.values = values
    out.outputs = [type(o)(o.index, o.nz, stored[o.value]) for o in ir.outputs]
    n_guard = sum(op == "guard_gt" for op, _ in redirect.values())
    out.notes.append(f"law guards: {n_guard} early return(s) on the singular set, "
                     f"{len(redirect) - n_guard} clamp(s) of u_t/|mu|")  # fmt: skip
    return out

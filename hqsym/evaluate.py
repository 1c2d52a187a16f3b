"""Stateless batch evaluation of the control law and its CSV format (``hqsym eval``).

Rows are independent: the law is evaluated at the given ``h``, without lifting, jumping or
integrating. Quaternions are normalised before use. The same columns and errors serve every backend.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hqsym.controller import DIAGNOSTIC_OUTPUTS
from hqsym.design import Design, default_design
from hqsym.params import Params

__all__ = [
    "BACKENDS",
    "DIAGNOSTIC_COLUMNS",
    "INPUT_COLUMNS",
    "MU_MIN",
    "ONE_PLUS_C_MIN",
    "OUTPUT_COLUMNS",
    "InputError",
    "LawBatch",
    "evaluate_batch",
    "evaluate_mapped",
    "format_csv",
    "parse_csv",
]

_XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")


def _cols(name: str, axes: Iterable[str]) -> list[str]:
    return [f"{name}_{a}" for a in axes]


INPUT_COLUMNS: tuple[str, ...] = tuple(
    _cols("pd", _XYZ)
    + _cols("vd", _XYZ)
    + _cols("ad", _XYZ)
    + _cols("jd", _XYZ)
    + _cols("qd", _WXYZ)
    + _cols("wd", _XYZ)
    + _cols("p", _XYZ)
    + _cols("v", _XYZ)
    + _cols("q", _WXYZ)
    + _cols("z", _XYZ)
    + ["h"]
    + _cols("b1", _XYZ)
)
"""Input columns in the order ``ref[19], meas[10], state[7]`` (any order accepted in a file)."""

OUTPUT_COLUMNS: tuple[str, ...] = tuple(
    ["T"] + _cols("omega", _XYZ) + _cols("zdot", _XYZ) + _cols("b1dot", _XYZ) + ["eta1", "jump"]
)
"""Leading output columns, in this order."""


def _diag_columns() -> tuple[str, ...]:
    out: list[str] = []
    for name, (rows, ncols), _ in DIAGNOSTIC_OUTPUTS:
        if name == "q0":
            out += _cols("q0", _WXYZ)
        elif ncols == 1 and rows == 3:
            out += _cols(name, _XYZ)
        elif ncols == 1 and rows == 1:
            out.append(name)
        else:  # DvR: entry (i, j) = d vec(R0)_i / d v0_j, i = 1..9 column-major
            out += [f"{name}_{i + 1}_{_XYZ[j]}" for i in range(rows) for j in range(ncols)]
    return tuple(out)


DIAGNOSTIC_COLUMNS: tuple[str, ...] = _diag_columns()
"""Diagnostic columns after :data:`OUTPUT_COLUMNS` (``DvR_i_j``: row ``i`` of ``vec R(q0)``)."""

MU_MIN = 1e-9
"""[m/s^2] ``|mu|`` at or below this is treated as commanded free fall: the law is undefined."""
ONE_PLUS_C_MIN = 1e-9
"""[-] ``1 + c`` at or below this is treated as thrust reversal: the law is undefined."""


class InputError(ValueError):
    """Bad input data; ``row`` is 1-based over data rows (0 for the header), ``column`` a name."""

    def __init__(self, row: int, column: str, message: str) -> None:
        where = "header" if row == 0 else f"row {row}"
        super().__init__(f"{where}, column {column}: {message}")
        self.row = row
        self.column = column


@dataclass(frozen=True)
class LawBatch:
    """Inputs of ``N`` independent rows: ``ref (N, 19)``, ``meas (N, 10)``, ``state (N, 7)``."""

    ref: np.ndarray
    meas: np.ndarray
    state: np.ndarray

    @property
    def n(self) -> int:
        """Number of rows."""
        return int(self.ref.shape[0])


def _normalise(block: np.ndarray, cols: list[str], row: int) -> np.ndarray:
    n = float(np.linalg.norm(block))
    if n == 0.0 or not math.isfinite(n):
        raise InputError(row, ",".join(cols), "zero quaternion (norm 0), cannot normalise")
    return block / n


def parse_csv(text: str) -> LawBatch:
    """Parse the ``hqsym eval`` input format; raises :class:`InputError` naming row and column."""
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputError(0, "-", "empty input, expected a header row") from None
    index = {name: i for i, name in enumerate(header)}
    missing = [c for c in INPUT_COLUMNS if c not in index]
    if missing:
        raise InputError(0, ",".join(missing), "missing column(s)")
    rows: list[list[float]] = []
    for r, line in enumerate(reader, start=1):
        if not line or all(not cell.strip() for cell in line):
            continue
        values: list[float] = []
        for col in INPUT_COLUMNS:
            i = index[col]
            cell = line[i].strip() if i < len(line) else ""
            try:
                x = float(cell)
            except ValueError:
                raise InputError(r, col, f"{cell!r} is not a number") from None
            if not math.isfinite(x):
                raise InputError(r, col, f"{cell!r} is not finite")
            values.append(x)
        if values[INPUT_COLUMNS.index("h")] not in (1.0, -1.0):
            raise InputError(r, "h", f"{line[index['h']].strip()!r} must be +1 or -1")
        arr = np.array(values)
        qd_i, q_i = INPUT_COLUMNS.index("qd_w"), INPUT_COLUMNS.index("q_w")
        arr[qd_i : qd_i + 4] = _normalise(arr[qd_i : qd_i + 4], _cols("qd", _WXYZ), r)
        arr[q_i : q_i + 4] = _normalise(arr[q_i : q_i + 4], _cols("q", _WXYZ), r)
        rows.append(list(arr))
    data = np.array(rows, dtype=float).reshape(-1, len(INPUT_COLUMNS))
    return LawBatch(data[:, :19], data[:, 19:29], data[:, 29:36])


Backend = Callable[[LawBatch, Params, Design], dict[str, np.ndarray]]


def evaluate_mapped(F: ca.Function, *inputs: np.ndarray) -> dict[str, np.ndarray]:
    """Evaluate ``F`` on ``N`` rows at once (``F.map``); each input is ``(N, size)`` or 1-D
    (broadcast to every row). Returns output name -> ``(N, rows*cols)`` in column-major order."""
    n = max(np.atleast_2d(x).shape[0] if np.ndim(x) == 2 else 1 for x in inputs)
    cols_in = [
        np.tile(np.asarray(x, float)[:, None], (1, n))
        if np.ndim(x) == 1
        else np.asarray(x, float).T
        for x in inputs
    ]
    out = F.map(n)(*cols_in)
    out = out if isinstance(out, (list, tuple)) else [out]
    res: dict[str, np.ndarray] = {}
    for name, value in zip(F.name_out(), out, strict=True):
        arr = np.array(value)  # (rows, cols * n): map stacks the outputs horizontally
        rows, cols = F.size1_out(name), F.size2_out(name)
        res[name] = arr.reshape(rows, n, cols).transpose(1, 2, 0).reshape(n, rows * cols)
    return res


def _symbolic(batch: LawBatch, params: Params, design: Design) -> dict[str, np.ndarray]:
    F = design.functions().full
    return evaluate_mapped(F, batch.ref, batch.meas, batch.state, design.vector(params))


def _c_backend(variant: str) -> Backend:
    def run(batch: LawBatch, params: Params, design: Design) -> dict[str, np.ndarray]:
        from hqsym.runtime import law_eval

        return law_eval(batch.ref, batch.meas, batch.state, params, variant, design)  # type: ignore[arg-type]

    return run


BACKENDS: dict[str, Backend] = {
    "symbolic": _symbolic,
    "c": _c_backend("double"),
    "c-f32": _c_backend("float32"),
}
"""Evaluation backends: the CasADi model, and the generated C law entry (double, float32), built
on first use. The C backends evaluate the law entry statelessly (no lifting, jump, integration)."""


def evaluate_batch(
    batch: LawBatch, params: Params, backend: str = "symbolic", design: Design | None = None
) -> dict[str, np.ndarray]:
    """Evaluate every row with ``design`` (default: the paper's); returns output name ->
    ``(N, size)`` array (incl. ``jump``).

    Raises :class:`InputError` for a row where the law is undefined (``|mu| <= MU_MIN`` or
    ``1 + c <= ONE_PLUS_C_MIN``) or any output is not finite.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; available: {sorted(BACKENDS)}")
    d = design if design is not None else default_design()
    res = BACKENDS[backend](batch, params, d) if batch.n else {}
    for r in range(batch.n):
        if res["mu_norm"][r, 0] <= MU_MIN:
            raise InputError(
                r + 1, "ad_*,z_*,p_*,v_*", "law undefined: |mu| = 0 (commanded free fall)"
            )
        if res["one_plus_c"][r, 0] <= ONE_PLUS_C_MIN:
            raise InputError(
                r + 1, "qd_*,ad_*", "law undefined: c = -1 (thrust reversal, R(qd) e3 = mu/|mu|)"
            )
        for name, arr in res.items():
            if not np.all(np.isfinite(arr[r])):
                raise InputError(r + 1, name, "law output is not finite")
    if batch.n:
        h = batch.state[:, 3]
        res["jump"] = (h * res["eta1"][:, 0] <= -params.delta).astype(float)[:, None]
    return res


def _fmt(x: float) -> str:
    return repr(float(x))


def format_csv(res: dict[str, np.ndarray], n: int, diagnostics: bool = True) -> str:
    """Format :func:`evaluate_batch` results: :data:`OUTPUT_COLUMNS` then diagnostics."""
    cols = list(OUTPUT_COLUMNS) + (list(DIAGNOSTIC_COLUMNS) if diagnostics else [])
    buf = io.StringIO()
    buf.write(",".join(cols) + "\n")
    groups = ["T", "omega", "zdot", "b1dot", "eta1"]
    diag = [name for name, _, _ in DIAGNOSTIC_OUTPUTS] if diagnostics else []
    for r in range(n):
        cells: list[str] = []
        for g in groups:
            cells += [_fmt(x) for x in res[g][r]]
        cells.append(str(int(res["jump"][r, 0])))
        for g in diag:
            if g == "DvR":
                # stored column-major (9x3 -> 27); print row-major DvR_i_j
                m = res[g][r].reshape(3, 9).T
                cells += [_fmt(x) for x in m.reshape(-1)]
            else:
                cells += [_fmt(x) for x in res[g][r]]
        buf.write(",".join(cells) + "\n")
    return buf.getvalue()

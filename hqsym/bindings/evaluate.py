"""Stateless batch evaluation of the control law and its table formats (``hqsym eval``).

Rows are independent: the law is evaluated at the given ``h``, without lifting, jumping or
integrating. Quaternions are normalised before use. The same columns and errors serve every backend.

Files are CSV, Parquet or Arrow IPC, in and out (:func:`eval_path`). A CSV is read by polars a
chunk at a time, and any chunk polars cannot read plainly, or whose values fail a check, is read
again by the exact parser (:func:`parse_csv`), whose messages name the row and column. Parquet and
Arrow are read and written by pyarrow, CSV written by polars: every value the shortest decimal that
reads back to the same double. Reading, the law, formatting and writing overlap on threads.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import os
import queue
import re
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, Protocol

import casadi as ca
import numpy as np

from hqsym.bindings import tableio
from hqsym.bindings.step import (
    MAX_ACCELERATION,
    MAX_JERK,
    MAX_POSITION,
    MAX_RATE,
    MAX_VELOCITY,
)
from hqsym.bindings.tableio import TableFormat
from hqsym.designs.design import Design, default_design
from hqsym.symbolic.controller import DIAGNOSTIC_OUTPUTS
from hqsym.symbolic.params import MAX_STATE, Params

if TYPE_CHECKING:
    import polars as pl

__all__ = [
    "BACKENDS",
    "BATCH_ROWS",
    "CHUNK_BYTES",
    "MAX_LINE_BYTES",
    "ByteSink",
    "DIAGNOSTIC_COLUMNS",
    "INPUT_COLUMNS",
    "MU_MIN",
    "ONE_PLUS_C_MIN",
    "OUTPUT_COLUMNS",
    "EncodingError",
    "InputError",
    "InputFileError",
    "LawBatch",
    "eval_file",
    "eval_path",
    "evaluate_batch",
    "evaluate_mapped",
    "format_csv",
    "format_header",
    "format_rows",
    "format_rows_bytes",
    "format_table_bytes",
    "output_columns",
    "output_frame",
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


_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
"""A plain decimal number of ASCII digits: ``1_0_5`` (Python reads it as 105), ``0x1p3``,
words and other scripts' digits (``\u0661``, ``\uff11``, which Python reads too) are not."""

_BLANKS = " \t"
"""What may pad a cell (ASCII space and tab): a no-break or any other Unicode space is not
stripped, so that a cell holding one is refused as not a plain number."""

_BOUNDS: tuple[tuple[str, float, str], ...] = (
    ("pd", MAX_POSITION, "setpoint not finite or beyond its bounds: |pd_i| <= 1e5 m"),
    ("vd", MAX_VELOCITY, "setpoint not finite or beyond its bounds: |vd_i| <= 1e3 m/s"),
    ("ad", MAX_ACCELERATION, "setpoint not finite or beyond its bounds: |ad_i| <= 1e3 m/s^2"),
    ("jd", MAX_JERK, "setpoint not finite or beyond its bounds: |jd_i| <= 1e4 m/s^3"),
    ("wd", MAX_RATE, "setpoint not finite or beyond its bounds: |wd_i| <= 1e3 rad/s"),
    ("p", MAX_POSITION, "measurement not finite or beyond its bounds: |p_i| <= 1e5 m"),
    ("v", MAX_VELOCITY, "measurement not finite or beyond its bounds: |v_i| <= 1e3 m/s"),
    ("z", MAX_STATE, "controller state beyond its bounds: |z_i| <= 1e6 m/s^2"),
    ("b1", MAX_STATE, "controller state beyond its bounds: |b1_i| <= 1e6 m/s^2"),
)
"""The runtime's input bounds (``hqsym_runtime.h``), applied by ``hqsym eval`` with the runtime's
words, so that eval never answers for an input the runtime would reject."""


def _unit_rows(q: np.ndarray) -> np.ndarray:
    """Each row of ``q`` divided by its norm, computed without overflow (scaled by the largest
    entry); rows of zeros give NaN (the callers reject them first)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.max(np.abs(q), axis=1, keepdims=True)
        s = q / scale  # every entry in [-1, 1], the largest +-1: the squares cannot overflow
        out: np.ndarray = s / np.sqrt(np.sum(s * s, axis=1, keepdims=True))
    return out


def _normalise(block: np.ndarray, cols: list[str], row: int) -> np.ndarray:
    """``block / |block|`` for any finite, non-zero ``block`` (the same arithmetic as the
    whole-array path)."""
    if not np.any(block):
        raise InputError(row, ",".join(cols), "zero quaternion (norm 0), cannot normalise")
    out: np.ndarray = _unit_rows(block[None, :])[0]
    return out


def _bad_cell(cell: str) -> str:
    shown = repr(cell if len(cell) <= 40 else cell[:40] + "...")
    try:
        x = float(cell)
    except ValueError:
        return f"{shown} is not a number"
    if not math.isfinite(x):
        return f"{shown} is not finite"
    return f"{shown} is not a plain decimal number (digits, '.', an exponent; no '_' or hex)"


_NOT_NUMERIC = str.maketrans("", "", "0123456789.eE+-, \t")
"""Deletes every character a plain decimal number may hold: what is left is not one."""


_BOUND_AT: tuple[tuple[int, float, str], ...] = tuple(
    (INPUT_COLUMNS.index(f"{g}_x"), b, t) for g, b, t in _BOUNDS
)
""":data:`_BOUNDS` by the index of each group's first column."""
_QD, _Q, _H = INPUT_COLUMNS.index("qd_w"), INPUT_COLUMNS.index("q_w"), INPUT_COLUMNS.index("h")


def _checked(data: np.ndarray) -> LawBatch | None:
    """The rows of ``data`` ``(N, 36)`` (input columns in :data:`INPUT_COLUMNS` order) as a batch,
    quaternions normalised, when every check of :func:`parse_csv` passes on the whole array;
    ``None`` otherwise (the exact parser then reports the first failing row)."""
    if not np.all(np.isfinite(data)):
        return None
    for k, bound, _ in _BOUND_AT:
        if np.any(np.abs(data[:, k : k + 3]) > bound):
            return None
    h = data[:, _H]
    if not np.all((h == 1.0) | (h == -1.0)):
        return None
    for k in (_QD, _Q):
        if not np.all(np.any(data[:, k : k + 4] != 0, axis=1)):
            return None
    for k in (_QD, _Q):
        data[:, k : k + 4] = _unit_rows(data[:, k : k + 4])
    return LawBatch(data[:, :19], data[:, 19:29], data[:, 29:36])


@dataclass(frozen=True)
class _Columns:
    """A chunk's inputs as they come from a table: one contiguous float64 column per input
    (:data:`INPUT_COLUMNS` order), checked, quaternions normalised. The law reads the columns as
    they are (no transposition); :attr:`ref`, :attr:`meas`, :attr:`state` give the row layout."""

    cols: tuple[np.ndarray, ...]
    n: int

    @classmethod
    def of(cls, batch: LawBatch) -> _Columns:
        """The columns of a checked ``batch``."""
        data = np.hstack([batch.ref, batch.meas, batch.state])
        return cls(tuple(np.ascontiguousarray(data[:, k]) for k in range(data.shape[1])), batch.n)

    def batch(self) -> LawBatch:
        """The rows, as :class:`LawBatch`."""
        data = np.column_stack(self.cols) if self.n else np.zeros((0, len(INPUT_COLUMNS)))
        return LawBatch(data[:, :19], data[:, 19:29], data[:, 29:36])

    @property
    def ref(self) -> np.ndarray:
        """``(N, 19)``."""
        return self.batch().ref

    @property
    def meas(self) -> np.ndarray:
        """``(N, 10)``."""
        return self.batch().meas

    @property
    def state(self) -> np.ndarray:
        """``(N, 7)``."""
        return self.batch().state


def _unit_columns(q: Sequence[np.ndarray]) -> list[np.ndarray]:
    """:func:`_unit_rows` on a quaternion held as four columns, bit for bit: the largest
    magnitude scales each entry, then the squares are summed in the order numpy sums a row of four
    (``((s0^2 + s1^2) + s2^2) + s3^2``) and each entry divided by the root."""
    scale = np.maximum(np.maximum(np.abs(q[0]), np.abs(q[1])),
                       np.maximum(np.abs(q[2]), np.abs(q[3])))  # fmt: skip
    s = [c / scale for c in q]
    total = s[0] * s[0]
    for c in s[1:]:
        total += c * c
    root = np.sqrt(total)
    return [c / root for c in s]


def _checked_columns(cols: Sequence[np.ndarray]) -> _Columns | None:
    """The 36 input columns ``cols`` (float64, :data:`INPUT_COLUMNS` order, as read) as a chunk,
    quaternions normalised, when every check of :func:`parse_csv` passes (the checks of
    :func:`_checked`, column by column: a NaN or an infinity fails a bound, ``h`` or the
    finiteness of a quaternion); ``None`` otherwise (the caller then finds the failing row)."""
    n = len(cols[0])
    if n == 0:
        return _Columns(tuple(np.zeros(0) for _ in cols), 0)
    with np.errstate(invalid="ignore"):
        for k, bound, _ in _BOUND_AT:
            for c in cols[k : k + 3]:
                if not (c.max() <= bound and c.min() >= -bound):  # (False for a NaN)
                    return None
        h = cols[_H]
        if not bool(np.all((h == 1.0) | (h == -1.0))):
            return None
        out = list(cols)
        for k in (_QD, _Q):
            q = cols[k : k + 4]
            if not all(math.isfinite(c.max()) and math.isfinite(c.min()) for c in q):
                return None
            if not bool(np.all((q[0] != 0) | (q[1] != 0) | (q[2] != 0) | (q[3] != 0))):
                return None
            out[k : k + 4] = _unit_columns(q)
    return _Columns(tuple(out), n)


_LINE_END = re.compile(r"\r\n|\r|\n")
"""A line end as the csv module reads one."""


def _fast_parse(text: str) -> LawBatch | None:
    """The common case on whole arrays: unquoted cells, every check passing. ``None`` when
    anything is unusual or wrong; :func:`parse_csv` then parses row by row and reports the exact
    row and column."""
    lines = _LINE_END.split(text)  # the csv module's line ends only (splitlines has more)
    if not lines or '"' in text:
        return None
    header = [h.strip(_BLANKS) for h in lines[0].split(",")]
    if len(set(header)) != len(header) or any(c not in header for c in INPUT_COLUMNS):
        return None
    index = {name: i for i, name in enumerate(header)}
    cols = [index[c] for c in INPUT_COLUMNS]
    rows = [ln.split(",") for ln in lines[1:] if ln.strip(", \t")]
    if not rows:
        return LawBatch(np.zeros((0, 19)), np.zeros((0, 10)), np.zeros((0, 7)))
    if any(len(row) != len(header) for row in rows):
        return None
    cells = [row[i] for row in rows for i in cols]
    # only digits, signs, '.', 'e' and blanks (no '_', hex, nan, inf): then float()'s grammar is
    # the plain decimal one, and the conversion below fails on anything malformed
    if ",".join(cells).translate(_NOT_NUMERIC):
        return None
    try:
        with np.errstate(over="ignore"):
            data = np.array(cells, dtype=float).reshape(len(rows), len(INPUT_COLUMNS))
    except ValueError:
        return None
    return _checked(data)


def _header_index(header: Sequence[str]) -> dict[str, int]:
    """Column name -> position in ``header``, once each input column is there exactly once:
    :class:`InputError` (row 0) for a duplicate name or missing columns."""
    seen: set[str] = set()
    for name in header:
        if name in seen and name:
            raise InputError(0, name, "duplicate column")
        seen.add(name)
    index = {name: i for i, name in enumerate(header)}
    missing = [c for c in INPUT_COLUMNS if c not in index]
    if missing:
        raise InputError(0, ",".join(missing), "missing column(s)")
    return index


def _check_values(values: np.ndarray, r: int, h_text: str) -> None:
    """The checks of one row's values (``(36,)``, :data:`INPUT_COLUMNS` order) once every cell is
    a finite number: the runtime's bounds, ``h`` (its cell was ``h_text``), non-zero quaternions;
    normalises the quaternions in place. :class:`InputError` names row ``r`` and the column."""
    for start, bound, words in _BOUND_AT:
        for k in range(start, start + 3):
            if abs(values[k]) > bound:
                raise InputError(r, INPUT_COLUMNS[k], f"{values[k]:g}: {words}")
    if values[_H] not in (1.0, -1.0):
        raise InputError(r, "h", f"{h_text!r} must be +1 or -1")
    values[_QD : _QD + 4] = _normalise(values[_QD : _QD + 4], _cols("qd", _WXYZ), r)
    values[_Q : _Q + 4] = _normalise(values[_Q : _Q + 4], _cols("q", _WXYZ), r)


def parse_csv(text: str, row_offset: int = 0) -> LawBatch:
    """Parse the ``hqsym eval`` input format; raises :class:`InputError` naming row and column.

    The first line is the header (a UTF-8 byte-order mark is dropped), with every input column
    once, in any order; other columns are ignored. Data rows are numbered from 1 and blank lines
    are skipped without a number. Every row has as many cells as the header; every input cell is
    a plain decimal number within the runtime's bounds (``pd`` ... ``b1``, the runtime's words),
    ``h`` is +1 or -1, and each quaternion is non-zero (it is normalised, whatever its norm: the
    runtime would accept only norms within 0.1 of 1). A header without rows is a valid, empty
    batch: the output is the header line alone, exit 0. ``row_offset`` numbers the rows of a
    chunk of a longer file (its header repeated) after the rows before it.

    This is the exact parser: :func:`eval_file` reads the common case faster (polars) and hands
    anything unusual or wrong to this function, so that the messages are these.
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    fast = _fast_parse(text)
    if fast is not None:
        return fast
    reader = csv.reader(io.StringIO(text, newline=""))  # any line end: \n, \r\n or \r alone
    try:
        header = [h.strip(_BLANKS) for h in next(reader)]
    except StopIteration:
        raise InputError(0, "-", "empty input, expected a header row") from None
    except csv.Error as exc:
        raise InputError(0, "-", f"malformed CSV ({exc})") from None
    index = _header_index(header)
    cols = [index[c] for c in INPUT_COLUMNS]
    rows: list[np.ndarray] = []
    r = row_offset
    while True:
        try:
            line = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:  # e.g. a cell beyond the field size limit
            raise InputError(r + 1, "-", f"malformed CSV ({exc})") from None
        if not line or all(not cell.strip(_BLANKS) for cell in line):
            continue
        r += 1
        if len(line) != len(header):
            raise InputError(r, "-", f"{len(line)} cells, the header has {len(header)}")
        values = np.empty(len(INPUT_COLUMNS))
        for k, i in enumerate(cols):
            cell = line[i].strip(_BLANKS)
            if not _NUMBER.fullmatch(cell):
                raise InputError(r, INPUT_COLUMNS[k], _bad_cell(cell))
            values[k] = float(cell)
            if not math.isfinite(values[k]):  # e.g. 1e999
                raise InputError(r, INPUT_COLUMNS[k], f"{cell!r} is not finite")
        _check_values(values, r, line[index["h"]].strip(_BLANKS))
        rows.append(values)
    data = np.array(rows, dtype=float).reshape(-1, len(INPUT_COLUMNS))
    return LawBatch(data[:, :19], data[:, 19:29], data[:, 29:36])


Backend = Callable[[LawBatch, Params, Design, bool], dict[str, np.ndarray]]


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


def _symbolic(
    batch: LawBatch, params: Params, design: Design, diagnostics: bool
) -> dict[str, np.ndarray]:
    F = design.functions().full
    return evaluate_mapped(F, batch.ref, batch.meas, batch.state, design.vector(params))


def _c_backend(variant: str) -> Backend:
    def run(
        batch: LawBatch, params: Params, design: Design, diagnostics: bool
    ) -> dict[str, np.ndarray]:
        from hqsym.bindings.runtime import law_eval

        return law_eval(batch.ref, batch.meas, batch.state, params, variant, design,  # type: ignore[arg-type]
                        diagnostics=diagnostics)  # fmt: skip

    return run


BACKENDS: dict[str, Backend] = {
    "symbolic": _symbolic,
    "c": _c_backend("double"),
    "c-f32": _c_backend("float32"),
}
"""Evaluation backends: the CasADi model, and the generated C law entry (double, float32), built
on first use. The C backends evaluate the law entry statelessly (no lifting, jump, integration)."""


def evaluate_batch(
    batch: LawBatch,
    params: Params,
    backend: str = "symbolic",
    design: Design | None = None,
    row_offset: int = 0,
    diagnostics: bool = True,
) -> dict[str, np.ndarray]:
    """Evaluate every row with ``design`` (default: the paper's); returns output name ->
    ``(N, size)`` array (incl. ``jump``; the diagnostics may be left out when ``diagnostics`` is
    false, as the C backends do).

    Raises :class:`InputError` for a row where the law is undefined (``|mu| <= MU_MIN`` or
    ``1 + c <= ONE_PLUS_C_MIN``) or any output is not finite (row numbers start after
    ``row_offset``, for a file evaluated in chunks).
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; available: {sorted(BACKENDS)}")
    d = design if design is not None else default_design()
    res = BACKENDS[backend](batch, params, d, diagnostics) if batch.n else {}
    if batch.n:  # the checks on whole arrays; the first failing row is reported
        _check_results(res, row_offset)
    if batch.n:
        h = batch.state[:, 3]
        res["jump"] = (h * res["eta1"][:, 0] <= -params.delta).astype(float)[:, None]
    return res


def _check_results(res: dict[str, np.ndarray], row_offset: int) -> None:
    """The law defined (``|mu| > MU_MIN``, ``1 + c > ONE_PLUS_C_MIN``) and every output of
    ``res`` (name -> ``(N, size)``) finite on every row; else :class:`InputError` names the
    first failing row (after ``row_offset``) and what failed."""
    with np.errstate(invalid="ignore"):
        free_fall = ~(res["mu_norm"][:, 0] > MU_MIN)
        reversal = ~(res["one_plus_c"][:, 0] > ONE_PLUS_C_MIN)
    bad = {name: ~np.all(np.isfinite(arr), axis=1) for name, arr in res.items()}
    any_bad = free_fall | reversal | np.logical_or.reduce(list(bad.values()))
    if np.any(any_bad):
        r = int(np.argmax(any_bad))
        if free_fall[r]:
            raise InputError(r + 1 + row_offset, "ad_*,z_*,p_*,v_*",
                             "law undefined: |mu| = 0 (commanded free fall)")  # fmt: skip
        if reversal[r]:
            raise InputError(r + 1 + row_offset, "qd_*,ad_*", "law undefined: c = -1 "
                             "(thrust reversal, R(qd) e3 = mu/|mu|)")  # fmt: skip
        name = next(k for k, v in bad.items() if v[r])
        raise InputError(r + 1 + row_offset, name, "law output is not finite")


_LAW_NAMES = (("T", 1), ("omega", 3), ("zdot", 3), ("b1dot", 3), ("eta1", 1), ("mu_norm", 1),
              ("one_plus_c", 1))  # fmt: skip
"""The rows of :func:`hqsym.runtime.law_eval_columns`'s block from the law, by output."""


def _block_rows(diagnostics: bool) -> list[int | None]:
    """For each of :func:`output_columns`, its row in a
    :func:`hqsym.runtime.law_eval_columns` block (``None``: ``jump``, computed here)."""
    from hqsym.bindings.runtime import N_LAW_OUT

    rows: list[int | None] = [*range(11), None]
    if diagnostics:
        d = N_LAW_OUT  # q0, mu, omega01; DvR (column-major 9x3) as DvR_i_j; omega1_star
        rows += [*range(d, d + 10), *(d + 10 + j * 9 + i for i in range(9) for j in range(3)),
                 *range(d + 37, d + 40), 11, 12]  # fmt: skip
    return rows


def _results_of_block(block: np.ndarray, diagnostics: bool) -> dict[str, np.ndarray]:
    """A :func:`hqsym.runtime.law_eval_columns` block as :func:`hqsym.runtime.law_eval`'s
    results (name -> ``(N, size)``; only to find a failing row)."""
    groups = list(_LAW_NAMES)
    if diagnostics:
        groups += [(name, r * c) for name, (r, c), _ in DIAGNOSTIC_OUTPUTS[:5]]
    res, at = {}, 0
    for name, size in groups:
        res[name] = block[at : at + size].T
        at += size
    return res


@dataclass(frozen=True)
class _Out:
    """The output columns of a chunk (:func:`output_columns`; each a 1-D array, ``jump`` int64),
    views of the law's block: written as they are (Arrow, Parquet) or formatted (CSV)."""

    names: tuple[str, ...]
    cols: list[np.ndarray]

    def arrow(self) -> Any:
        """As a pyarrow table (no copy)."""
        import pyarrow as pa

        return pa.Table.from_arrays([pa.array(c) for c in self.cols], names=list(self.names))

    def frame(self) -> pl.DataFrame:
        """As a polars frame (no copy)."""
        import polars as pl

        return pl.DataFrame([pl.Series(n, c) for n, c in zip(self.names, self.cols, strict=True)])


def _evaluate_columns(
    chunk: _Columns,
    params: Params,
    backend: str,
    design: Design | None,
    row_offset: int,
    diagnostics: bool,
) -> _Out:
    """:func:`evaluate_batch` on a chunk of columns, its output as columns: for the C backends one
    C call on the columns as they are (:func:`hqsym.runtime.law_eval_columns`), which checks the
    outputs as it writes them (a failing row is then named as :func:`evaluate_batch` names it,
    in its words); the symbolic
    backend through :func:`evaluate_batch`."""
    names = output_columns(diagnostics)
    if backend == "symbolic":
        res = evaluate_batch(chunk.batch(), params, backend, design, row_offset, diagnostics)
        arr = _output_columns_array(res, chunk.n, diagnostics)
        cols = list(arr)
        cols[_JUMP] = arr[_JUMP].astype(np.int64)
        return _Out(names, cols)
    from hqsym.bindings.runtime import law_eval_columns

    variant = "float32" if backend == "c-f32" else "double"
    d = design if design is not None else default_design()
    block, first_bad = law_eval_columns(chunk.cols, params, variant, d,  # type: ignore[arg-type]
                                        diagnostics, MU_MIN, ONE_PLUS_C_MIN)  # fmt: skip
    if first_bad < chunk.n:  # the row and the words as evaluate_batch finds them
        _check_results(_results_of_block(block, diagnostics), row_offset)
        raise AssertionError("a chunk failed a check, but no row does")  # pragma: no cover
    jump = (chunk.cols[_H] * block[10] <= -params.delta).astype(np.int64)
    return _Out(names, [jump if r is None else block[r] for r in _block_rows(diagnostics)])


def output_columns(diagnostics: bool = True) -> tuple[str, ...]:
    """The output columns: :data:`OUTPUT_COLUMNS`, then :data:`DIAGNOSTIC_COLUMNS`."""
    return OUTPUT_COLUMNS + (DIAGNOSTIC_COLUMNS if diagnostics else ())


def format_csv(res: dict[str, np.ndarray], n: int, diagnostics: bool = True) -> str:
    """Format :func:`evaluate_batch` results: :data:`OUTPUT_COLUMNS` then diagnostics."""
    return format_header(diagnostics) + format_rows(res, n, diagnostics)


def format_header(diagnostics: bool = True) -> str:
    """The header line of :func:`format_csv`."""
    return ",".join(output_columns(diagnostics)) + "\n"


_JUMP = len(OUTPUT_COLUMNS) - 1
"""Index of the ``jump`` column, an integer (0 or 1)."""


def _frame(columns: np.ndarray, names: Sequence[str], integer: Iterable[int] = ()) -> pl.DataFrame:
    """``columns`` ``(K, N)`` (one row per column) as a polars frame of float64 columns
    ``names``, those at ``integer`` as Int64."""
    import polars as pl

    ints = [names[j] for j in integer]
    if np.shape(columns)[1] == 0:
        return pl.DataFrame(schema={n: pl.Int64 if n in ints else pl.Float64 for n in names})
    cols = np.asarray(columns, dtype=np.float64)
    frame = pl.DataFrame([pl.Series(name, cols[j]) for j, name in enumerate(names)])
    return frame.with_columns(pl.col(ints).cast(pl.Int64)) if ints else frame


def _output_columns_array(res: dict[str, np.ndarray], n: int, diagnostics: bool) -> np.ndarray:
    """The output values of ``n`` rows, one row per column of :func:`output_columns` (``(K, n)``;
    ``jump`` as 0.0 or 1.0), built block by block."""
    groups = ["T", "omega", "zdot", "b1dot", "eta1", "jump"]
    if diagnostics:
        groups += [name for name, _, _ in DIAGNOSTIC_OUTPUTS]
    blocks = [np.asarray(res[g], dtype=float).reshape(n, -1) for g in groups]
    out = np.empty((sum(b.shape[1] for b in blocks), n))
    at = 0
    for g, block in zip(groups, blocks, strict=True):
        if g == "DvR":  # stored column-major (9x3 -> 27); written row-major DvR_i_j
            block = block.reshape(n, 3, 9).transpose(0, 2, 1).reshape(n, 27)
        k = block.shape[1]
        out[at : at + k] = block.T
        if g == "jump":
            out[at] = out[at] != 0
        at += k
    return out


def output_frame(res: dict[str, np.ndarray], n: int, diagnostics: bool = True) -> pl.DataFrame:
    """:func:`evaluate_batch` results of ``n`` rows as a polars frame: :func:`output_columns`,
    float64 except ``jump`` (Int64, 0 or 1). The same frame is written as CSV, Parquet or Arrow."""
    names = output_columns(diagnostics)
    if n == 0:
        return _frame(np.zeros((len(names), 0)), names, [_JUMP])
    return _frame(_output_columns_array(res, n, diagnostics), names, [_JUMP])


def _csv_bytes(frame: pl.DataFrame) -> bytes:
    """The rows of ``frame`` as CSV lines (no header): every float as the shortest decimal that
    reads back to the same double, integers as integers."""
    buf = io.BytesIO()
    frame.write_csv(buf, include_header=False, quote_style="never")  # (numbers need no quotes)
    return buf.getvalue()


def format_rows(res: dict[str, np.ndarray], n: int, diagnostics: bool = True) -> str:
    """The data lines of :func:`format_csv`: each value as the shortest decimal that reads back to
    the same double (``jump`` as 0 or 1), the bytes ``hqsym eval`` writes."""
    return format_rows_bytes(res, n, diagnostics).decode("ascii")


def format_rows_bytes(res: dict[str, np.ndarray], n: int, diagnostics: bool = True) -> bytes:
    """:func:`format_rows` as bytes."""
    return _csv_bytes(output_frame(res, n, diagnostics)) if n else b""


def format_table_bytes(table: np.ndarray, flag: np.ndarray) -> bytes:
    """The rows of ``table`` ``(N, K)`` as CSV lines: a column with ``flag`` set as an integer,
    every other value as the shortest decimal that reads back to the same double."""
    arr = np.asarray(table)
    if arr.dtype.kind not in "fiu" or arr.ndim != 2:
        raise ValueError(f"table: expected N x K real numbers, got {arr.dtype} {arr.shape}")
    flags = np.asarray(flag)
    if flags.shape != (arr.shape[1],):
        raise ValueError(f"flag: expected {arr.shape[1]} entries, got shape {flags.shape}")
    names = [f"c{j}" for j in range(arr.shape[1])]
    return _csv_bytes(_frame(arr.T, names, np.flatnonzero(flags).tolist())) if len(arr) else b""


CHUNK_BYTES = 4 << 20
"""[bytes] CSV input :func:`eval_file` reads, parses, evaluates and writes at a time (about
5,600 rows of full-precision numbers): a file of any length runs in bounded memory."""

BATCH_ROWS = 16_384
"""Rows of a Parquet or Arrow input evaluated at a time (larger record batches are sliced): one
row group of a Parquet output (:data:`PARQUET_ROW_GROUP`), few enough calls per row that their
overhead is small against the rows' own work."""

MAX_LINE_BYTES = 32 << 20
"""[bytes] The longest line :func:`eval_file` reads (the exact parser's cells are at most 131,072
characters each)."""


class ByteSink(Protocol):
    """Where :func:`eval_file` writes: anything with a binary ``write``."""

    def write(self, data: bytes | memoryview, /) -> int:
        """Write ``data`` (bytes, or a view of them); returns the number of bytes written."""
        ...


class InputFileError(ValueError):
    """The input file cannot be read as its format (not UTF-8 text, not a Parquet or Arrow file,
    corrupt data); the CLI names the file before the message."""


class EncodingError(InputFileError):
    """The input is not UTF-8 text; ``offset`` is the first bad byte's position in the file."""

    def __init__(self, byte: int, offset: int) -> None:
        super().__init__(f"not UTF-8 text (byte 0x{byte:02x} at offset {offset})")
        self.offset = offset


_BOM = b"\xef\xbb\xbf"


def _decode(data: bytes, at: int, bom: bool = False) -> str:
    """``data`` (found at offset ``at`` of the file) as UTF-8 text, a leading byte-order mark
    dropped when ``bom``; :class:`EncodingError` names the first bad byte's file offset."""
    skip = len(_BOM) if bom and data.startswith(_BOM) else 0
    try:
        return data[skip:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise EncodingError(data[skip + exc.start], at + skip + exc.start) from None


# ---- reading: CSV by polars, with the exact parser for anything unusual; Parquet and Arrow


@dataclass(frozen=True)
class _CsvLayout:
    """How polars reads the data lines of a CSV whose header has ``len(names)`` cells."""

    names: list[str]
    """A unique name per cell (``c0``, ``c1``, ...): the header's own may repeat or be blank."""
    schema: dict[str, Any]
    """Float64 for the input columns, String for the ignored ones."""
    order: list[str]
    """The names of the input columns' cells, in :data:`INPUT_COLUMNS` order."""

    @classmethod
    def of(cls, cells: Sequence[str], columns: Sequence[str] = INPUT_COLUMNS) -> _CsvLayout:
        """The layout of a header of ``cells`` (stripped, each of ``columns`` once)."""
        import polars as pl

        names = [f"c{i}" for i in range(len(cells))]
        index = {c: i for i, c in enumerate(cells)}
        order = [names[index[c]] for c in columns]
        wanted = set(order)
        schema = {n: pl.Float64 if n in wanted else pl.String for n in names}
        return cls(names, schema, order)


_BLANK_LINE = re.compile(rb"(?m)^\r?\n")
"""An empty line (the exact parser skips it without a row number)."""


def _fast_csv(data: bytes, at: int, layout: _CsvLayout) -> _Columns | None:
    """The data lines ``data`` (whole lines; found at offset ``at`` of the file) read by polars
    and checked on whole columns (:func:`_checked_columns`); ``None`` when anything is unusual or
    wrong (:func:`parse_csv` then reads the same text). Raises :class:`EncodingError` for bytes that
    are not UTF-8, as the exact path would.

    Only plain cells reach polars: no quote (the csv module's quoting rules differ), no NUL byte,
    no carriage return outside a CRLF line end. Polars' number grammar lies within the exact
    parser's, it reads every number to the same double, and a cell it cannot read or an extra
    cell fails the read; a missing or empty cell leaves a null (NaN here), which the checks
    refuse. Empty lines, which the exact parser skips without a row number, read as rows of nulls:
    when the checks fail and the chunk has empty lines, they are dropped and the chunk read again.
    """
    if b'"' in data or b"\x00" in data:
        return None
    if b"\r" in data and data.count(b"\r") != data.count(b"\r\n"):
        return None
    if not data.isascii():  # (polars reads no number with a non-ASCII character in it)
        _decode(data, at)
    batch = _polars_batch(data, layout)
    if batch is None and (b"\n\n" in data or b"\n\r\n" in data or data[:1] in (b"\n", b"\r")):
        batch = _polars_batch(_BLANK_LINE.sub(b"", data), layout)
    return batch


def _polars_batch(data: bytes, layout: _CsvLayout) -> _Columns | None:
    """``data`` read by polars and checked (:func:`_fast_csv`), or ``None``."""
    cols = _polars_columns(data, layout)
    return _checked_columns(cols) if cols is not None else None


def _polars_columns(data: bytes, layout: _CsvLayout) -> list[np.ndarray] | None:
    """The numbers of the lines ``data`` (no header; ``layout``'s columns, in its order) read by
    polars, one float64 column each (NaN for an empty or missing cell), or ``None`` when polars
    cannot read them (a cell that is not a number, an extra cell, ...)."""
    import polars as pl

    if not data:
        return [np.zeros(0) for _ in layout.order]
    try:
        # every column, the ignored ones as text: with a projection polars would not notice an
        # extra cell after the last column it reads
        frame = pl.read_csv(data, has_header=False, schema=layout.schema, quote_char=None,
                            raise_if_empty=False)  # fmt: skip
    except pl.exceptions.PolarsError:
        return None
    cols = [frame.get_column(c).to_numpy() for c in layout.order]
    return cols if all(c.dtype == np.float64 for c in cols) else None


def _polars_values(data: bytes, layout: _CsvLayout) -> np.ndarray | None:
    """The numbers of the lines ``data`` (no header; ``layout``'s columns, in its order) read by
    polars, ``(N, len(layout.order))`` float64 (NaN for an empty or missing cell), or ``None``
    when polars cannot read them (a cell that is not a number, an extra cell, ...)."""
    import polars as pl

    if not data:
        return np.zeros((0, len(layout.order)))
    try:
        # every column, the ignored ones as text: with a projection polars would not notice an
        # extra cell after the last column it reads
        frame = pl.read_csv(data, has_header=False, schema=layout.schema, quote_char=None,
                            raise_if_empty=False)  # fmt: skip
    except pl.exceptions.PolarsError:
        return None
    values: np.ndarray = frame.select(layout.order).to_numpy(writable=True)
    return values if values.dtype == np.float64 else None


_QUOTE_OR_LINE_END = re.compile(rb'["\r\n]')


def _record_ends(data: bytes, first: bool = False) -> Iterator[int]:
    """The offsets just after each record's end in ``data`` (which starts at a record's start),
    as the csv module reads them: a line end (``\n``, ``\r\n`` or ``\r``) outside quotes. A
    quote opens a quoted cell only at a cell's start; inside, ``""`` is a quote and a line end is
    the cell's. With ``first``, only the first offset is wanted (the scan stops there)."""
    if b'"' not in data:  # the common case: every line end is a record's end
        if first:
            ends = [i for i in (data.find(b"\n"), data.find(b"\r")) if i >= 0]
            if ends:
                i = min(ends)
                yield i + (2 if data[i : i + 2] == b"\r\n" else 1)
            return
        for m in _LINE_END_BYTES.finditer(data):
            yield m.end()
        return
    quoted, skip = False, -1
    for m in _QUOTE_OR_LINE_END.finditer(data):
        i = m.start()
        if i == skip:  # the second quote of a doubled one, or the \n of a \r\n
            continue
        c = data[i]
        if quoted:
            if c == 0x22:  # '"'
                if data[i + 1 : i + 2] == b'"':
                    skip = i + 1
                else:
                    quoted = False
        elif c == 0x22:
            quoted = i == 0 or data[i - 1] in b",\r\n"
        else:
            end = i + (2 if data[i : i + 2] == b"\r\n" else 1)
            skip = end - 1 if end == i + 2 else -1
            yield end
            if first:
                return


_LINE_END_BYTES = re.compile(rb"\r\n|\r|\n")


def _last_record_end(data: bytes) -> int:
    """The offset after the last record's end in ``data`` (0 when none ends there). A ``\r`` at
    the very end counts as one; its ``\n`` may come in the next block (a blank line, skipped)."""
    if b'"' not in data:
        return max(data.rfind(b"\n"), data.rfind(b"\r")) + 1
    ends = list(_record_ends(data))
    return ends[-1] if ends else 0


def _read_header(src: BinaryIO, block: int) -> tuple[bytes, bytes]:
    """The first record of a CSV (its header, with its line end, if any) and the bytes read after
    it; :class:`InputError` when it is longer than :data:`MAX_LINE_BYTES`."""
    data = b""
    while True:
        more = src.read(block)
        data += more
        end = next(_record_ends(data, first=True), None)
        if end is not None and (end < len(data) or not more or data[end - 1 : end] == b"\n"):
            return data[:end], data[end:]
        if not more:
            return data, b""
        if len(data) > MAX_LINE_BYTES:  # junk without line ends, or a header of absurd width
            _decode(data[: MAX_LINE_BYTES - 3], 0, bom=True)  # (a character may be cut at the end)
            raise InputError(0, "-", f"header line longer than {MAX_LINE_BYTES:,} bytes")


_Chunk = tuple[int, _Columns]
"""The rows before a batch in the file, and the batch."""


def _csv_chunks(
    src: BinaryIO, header: str, at: int, size: int, carry: bytes = b""
) -> Iterator[_Chunk]:
    """The data lines of a CSV after its ``header`` record (``at`` bytes; ``carry``, the bytes
    read after it, then the rest of ``src``), read ``size`` bytes at a time and cut after the last
    record's end (:func:`_record_ends`: a line end inside quotes is not one): each chunk read by
    polars and checked on whole arrays, or, when anything is unusual or wrong, by
    :func:`parse_csv`, which raises :class:`InputError` naming the first bad row (over the whole
    file) and column."""
    cells = [c.strip(_BLANKS) for c in next(csv.reader([header]))]
    layout = _CsvLayout.of(cells)
    offset = 0
    while True:
        block = src.read(size)
        if block and b'"' not in block and b'"' not in carry:  # the common case: one copy
            cut = max(block.rfind(b"\n"), block.rfind(b"\r")) + 1  # the last line end
            if cut > 0:
                data, carry = b"".join((carry, memoryview(block)[:cut])), block[cut:]
            else:
                data, carry = b"", carry + block
        elif block:  # cut after the last record's end; the rest waits for the next read
            data = carry + block
            cut = _last_record_end(data)
            data, carry = data[:cut], data[cut:]
        else:  # the end: the last line needs no line end, unless it is beyond the bound
            data = carry
            cut = _last_record_end(data)
            if len(data) - cut > MAX_LINE_BYTES:
                data, carry = data[:cut], data[cut:]
            else:
                carry = b""
        if data:
            batch = _fast_csv(data, at, layout)
            if batch is None:
                batch = _Columns.of(parse_csv(header + _decode(data, at), row_offset=offset))
            yield offset, batch
            offset += batch.n
            at += len(data)
        if len(carry) > MAX_LINE_BYTES:  # memory stays bounded whatever the input
            raise InputError(offset + 1, "-", f"line longer than {MAX_LINE_BYTES:,} bytes")
        if not block:
            return


def _cell_text(value: Any) -> str:
    """A Parquet or Arrow value as CSV would show it (the messages name it as the CSV path
    does): an integer as itself, a float as its repr."""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _column_values(column: Any) -> np.ndarray:
    """A pyarrow column's values as float64: NaN where null, and everywhere when the column is not
    numeric (float or integer; :func:`_array_error` then names the row and the type)."""
    import pyarrow as pa

    kind = column.type
    if pa.types.is_dictionary(kind):
        column, kind = column.dictionary_decode(), kind.value_type
    if not (pa.types.is_floating(kind) or pa.types.is_integer(kind)):
        return np.full(len(column), np.nan)
    values = np.asarray(column.to_numpy(zero_copy_only=False), dtype=np.float64)
    if column.null_count:
        values = np.where(column.is_null().to_numpy(zero_copy_only=False), np.nan, values)
    return values


def _array_error(data: np.ndarray, columns: list[Any], r: int, row: int) -> InputError:
    """The error of row ``r`` of a batch (``row`` over the file), in the exact parser's order:
    its cells in :data:`INPUT_COLUMNS` order (a null, not a number, not finite), then the checks
    of :func:`_check_values`."""
    for k, name in enumerate(INPUT_COLUMNS):
        column = columns[k]
        value = column[r].as_py()
        if value is None:
            return InputError(row, name, "null (a missing value) is not a number")
        if not np.isfinite(data[r, k]):
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return InputError(row, name, f"{_cell_text(value)!r} is not finite")
            shown = repr(value if not isinstance(value, str) or len(value) <= 40
                         else value[:40] + "...")  # fmt: skip
            return InputError(row, name, f"{shown} is not a number (a column of {column.type}; "
                              "expected float or integer)")  # fmt: skip
    values = data[r].copy()
    try:
        _check_values(values, row, _cell_text(columns[_H][r].as_py()))
    except InputError as exc:
        return exc
    raise AssertionError(f"row {row}: flagged, but every check passes")  # pragma: no cover


def _table_batch(batch: Any, offset: int) -> _Columns:
    """The input columns of a pyarrow record batch (or table) as a checked chunk of columns;
    :class:`InputError` names the first bad row (``offset`` rows before it) and column."""
    columns = [batch.column(name) for name in INPUT_COLUMNS]
    values = [_column_values(column) for column in columns]  # (float64 without nulls: no copy)
    checked = _checked_columns(values)
    if checked is not None:
        return checked
    data = np.column_stack(values)
    with np.errstate(invalid="ignore"):
        bad = ~np.all(np.isfinite(data), axis=1)
        for k, bound, _ in _BOUND_AT:
            bad |= np.any(np.abs(data[:, k : k + 3]) > bound, axis=1)
        bad |= (data[:, _H] != 1.0) & (data[:, _H] != -1.0)
        for k in (_QD, _Q):
            bad |= ~np.any(data[:, k : k + 4] != 0, axis=1)
    r = int(np.argmax(bad))
    raise _array_error(data, columns, r, offset + r + 1)


def _table_chunks(src: BinaryIO, fmt: TableFormat) -> Iterator[_Chunk]:
    """The rows of a Parquet or Arrow IPC file (file or stream format), :data:`BATCH_ROWS` at a
    time, only the input columns read; :class:`InputFileError` when it is not such a file."""
    import pyarrow as pa

    word = {"parquet": "Parquet", "arrow": "Arrow IPC"}[fmt]
    try:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            pfile = pq.ParquetFile(src)
            _header_index(pfile.schema_arrow.names)  # the checks of a CSV's header
            batches: Iterator[Any] = pfile.iter_batches(batch_size=BATCH_ROWS,
                                                        columns=list(INPUT_COLUMNS))  # fmt: skip
        else:
            batches = _ipc_batches(src)
            first = next(batches)
            _header_index(first.schema.names)
            batches = itertools.chain([first], batches)
        offset = 0
        for batch in batches:
            for start in range(0, batch.num_rows, BATCH_ROWS):
                part = batch.slice(start, BATCH_ROWS)
                yield offset, _table_batch(part, offset)
                offset += part.num_rows
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError) as exc:
        raise InputFileError(f"not a readable {word} file ({_one_line(exc)})") from None
    except OSError as exc:  # pyarrow's own (corrupt data: no errno), not the system's
        if exc.errno is not None:
            raise
        raise InputFileError(f"not a readable {word} file ({_one_line(exc)})") from None


def _ipc_batches(src: BinaryIO) -> Iterator[Any]:
    """The record batches of an Arrow IPC file, or of an IPC stream; first a batch of no rows with
    the schema, so that the header is checked before any row is read."""
    import pyarrow as pa

    try:
        reader: Any = pa.ipc.open_file(src)
    except pa.ArrowInvalid:  # not the file format: perhaps the stream format
        reader = None
    if reader is not None:
        yield _empty(reader.schema)
        for i in range(reader.num_record_batches):
            yield reader.get_batch(i)
        return
    src.seek(0)
    stream: Any = pa.ipc.open_stream(src)
    yield _empty(stream.schema)
    yield from stream


def _empty(schema: Any) -> Any:
    import pyarrow as pa

    return pa.RecordBatch.from_arrays([pa.array([], type=f.type) for f in schema], schema=schema)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 200 else text[:200] + " ..."


# ---- writing: CSV by polars; Parquet and Arrow IPC by pyarrow


PARQUET_ROW_GROUP = 16_384
"""Rows per row group of a Parquet output (chunks are gathered until there are this many): few
row groups keep the footer, which the writer holds until the end, small."""


WRITE_BUFFER = 1 << 20
"""[bytes] What pyarrow's Parquet and Arrow writers gather before a write to the output."""


class _Gate:
    """A sink for pyarrow's writers that drops every write once :meth:`shut` (after an error:
    no footer is added to what was written)."""

    def __init__(self, sink: ByteSink) -> None:
        self._sink: ByteSink | None = sink
        self._at = 0
        self.closed = False
        """A file-like object for pyarrow: never closed by it (the caller owns the sink)."""

    def write(self, data: bytes | memoryview, /) -> int:
        """Write ``data`` to the sink (nothing once shut)."""
        n = len(data) if self._sink is None else self._sink.write(data)
        self._at += n
        return n

    def tell(self) -> int:
        """The bytes written so far."""
        return self._at

    def writable(self) -> bool:
        """True."""
        return True

    def flush(self) -> None:
        """Nothing to flush: the sink's writes are its own."""

    def close(self) -> None:
        """Nothing to close: the sink is the caller's."""

    def shut(self) -> None:
        """Drop every later write."""
        self._sink = None


class _Writer:
    """Writes the output frames of one evaluation, in order, to a binary sink: :meth:`prepare`
    (formatting, on any thread) then :meth:`emit` (writing, in order); :meth:`close` at the end,
    or :meth:`abort` after an error."""

    def __init__(self, sink: ByteSink, fmt: TableFormat, diagnostics: bool) -> None:
        self.sink, self.fmt, self.diagnostics = sink, fmt, diagnostics
        self.started = False
        self._arrow: Any = None
        self._stream: Any = None
        self._gate = _Gate(sink)
        self._pending: list[Any] = []

    def prepare(self, out: _Out | pl.DataFrame) -> Any:
        """The rows of ``out`` (or of a frame of :func:`output_frame`) ready to write: CSV lines,
        or an Arrow table."""
        if isinstance(out, _Out):
            return _csv_bytes(out.frame()) if self.fmt == "csv" else out.arrow()
        return _csv_bytes(out) if self.fmt == "csv" else out.to_arrow()

    def emit(self, prepared: Any) -> None:
        """Write what :meth:`prepare` made (the header or schema before the first)."""
        if self.fmt == "csv":
            if not self.started:
                self.sink.write(format_header(self.diagnostics).encode())
            self.sink.write(prepared)
        elif self.fmt == "parquet":
            self._pending.append(prepared)
            if sum(t.num_rows for t in self._pending) >= PARQUET_ROW_GROUP:
                self._flush_rows()
        else:
            self._table_writer(prepared.schema).write_table(prepared)
        self.started = True

    def _flush_rows(self) -> None:
        """The gathered Parquet chunks as one row group."""
        if self._pending:
            import pyarrow as pa

            table = pa.concat_tables(self._pending)
            self._pending = []
            writer = self._table_writer(table.schema)
            if table.num_rows:  # (no rows: the schema alone, a file of no row group)
                writer.write_table(table, row_group_size=table.num_rows)

    def _table_writer(self, schema: Any) -> Any:
        if self._arrow is None:
            import pyarrow as pa

            # pyarrow writes each column's buffers apart: gathered into large writes
            out = pa.BufferedOutputStream(pa.PythonFile(self._gate, mode="w"), WRITE_BUFFER)
            self._stream = out
            if self.fmt == "parquet":
                import pyarrow.parquet as pq

                # no dictionary for the floats (outputs of the law rarely repeat: it costs more
                # than the rest of the write and is dropped), run-length for jump's 0 and 1
                self._arrow = pq.ParquetWriter(out, schema, use_dictionary=["jump"])
            else:
                self._arrow = pa.ipc.new_file(out, schema)
        return self._arrow

    def close(self) -> None:
        """Finish the file: the CSV header alone, or an empty table, when no row was written."""
        if not self.started:
            self.emit(self.prepare(output_frame({}, 0, self.diagnostics)))
        self._flush_rows()
        if self._arrow is not None:
            self._arrow.close()
            self._arrow = None
            self._stream.close()  # (the writer leaves its stream open) the last bytes written

    def abort(self) -> None:
        """After an error: write nothing more (a Parquet or Arrow output gets no footer)."""
        self._gate.shut()
        self._pending = []
        if self._arrow is not None:
            try:
                self._arrow.close()  # into the shut gate: releases pyarrow's writer
                self._stream.close()
            except Exception:  # nothing more is written either way
                pass
            self._arrow = None


# ---- the pipeline: a reader thread, the law in the caller's thread, formatting threads and a
# writer thread

_END = object()

FORMAT_THREADS = max(1, min(4, os.cpu_count() or 1))
"""Threads formatting output chunks at once (each chunk on one; written in order)."""


def _pipeline(
    chunks: Iterator[_Chunk],
    law: Callable[[int, _Columns], _Out],
    writer: _Writer,
    depth: int = 2,
) -> int:
    """Run ``chunks`` (reading and checking) on a thread, ``law`` on each chunk in the caller's
    thread, the formatting of its output on a pool of :data:`FORMAT_THREADS` and the writing on
    one more thread; at most ``depth`` chunks wait between two stages (memory stays bounded);
    returns the number of rows.

    Chunks are written in order. The first error (a bad row, a failed write) stops the reading;
    the chunks before it are written first (unless the error is the writer's own), then it is
    raised. polars, pyarrow and the C law release the GIL, so the stages overlap on the cores."""
    to_law: queue.Queue[Any] = queue.Queue(depth)
    to_write: queue.Queue[Any] = queue.Queue(depth + FORMAT_THREADS)
    stop = threading.Event()
    failed: list[BaseException] = []

    def put(q: queue.Queue[Any], item: Any) -> bool:
        """``q.put(item)`` unless the pipeline stops first."""
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def read() -> None:
        try:
            for item in chunks:
                if not put(to_law, item):
                    return
            put(to_law, _END)
        except BaseException as exc:  # handed to the caller's thread, raised there
            put(to_law, ("error", exc))

    def write() -> None:
        while True:
            item = to_write.get()
            if item is _END:
                return
            if failed:
                continue  # drain: the caller stops at its next chunk
            try:
                writer.emit(item.result())
            except BaseException as exc:
                failed.append(exc)
                stop.set()

    pool = ThreadPoolExecutor(FORMAT_THREADS, thread_name_prefix="hqsym-eval-format")
    reader = threading.Thread(target=read, name="hqsym-eval-read", daemon=True)
    out = threading.Thread(target=write, name="hqsym-eval-write", daemon=True)
    with tableio.deferring():  # a signal waits for the loop's next check, not inside a lock
        reader.start()
        out.start()
        rows, error = _drive(to_law, to_write, failed, put, pool, law, writer)
        stop.set()
        while reader.is_alive():  # unblock the reader, then let it finish its chunk
            try:
                to_law.get(timeout=0.05)
            except queue.Empty:
                pass
        reader.join()
        to_write.put(_END)  # the writer writes what it was given, then stops
        out.join()
        pool.shutdown()
    if failed:
        error = failed[0]
    if error is None:
        try:
            tableio.check_interrupt()  # one received during the clean-up
        except tableio.Interrupted as exc:
            error = exc
    if error is not None:
        writer.abort()
        raise error
    try:
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return rows


def _drive(
    to_law: queue.Queue[Any],
    to_write: queue.Queue[Any],
    failed: list[BaseException],
    put: Callable[[queue.Queue[Any], Any], bool],
    pool: ThreadPoolExecutor,
    law: Callable[[int, _Columns], _Out],
    writer: _Writer,
) -> tuple[int, BaseException | None]:
    """:func:`_pipeline`'s loop in the caller's thread: the law on each chunk from ``to_law``, its
    formatting submitted to ``pool`` and queued on ``to_write``, until the end, an error or a
    signal (:func:`hqsym.tableio.check_interrupt` between chunks and while waiting); returns the
    rows done and the error (``None``: none)."""
    rows = 0
    try:
        while not failed:
            tableio.check_interrupt()
            try:
                item = to_law.get(timeout=0.05)
            except queue.Empty:
                continue
            if item is _END:
                break
            if isinstance(item, tuple) and len(item) == 2 and item[0] == "error":
                return rows, item[1]
            offset, batch = item
            if batch.n:
                frame = law(offset, batch)
                if not put(to_write, pool.submit(writer.prepare, frame)):
                    break
            rows = offset + batch.n
    except BaseException as exc:  # a law's error, or the signal check_interrupt raised
        return rows, exc
    return rows, None


def eval_file(
    src: BinaryIO,
    dst: ByteSink,
    params: Params,
    backend: str = "symbolic",
    design: Design | None = None,
    diagnostics: bool = True,
    chunk_bytes: int | None = None,
    input_format: TableFormat = "csv",
    output_format: TableFormat = "csv",
) -> int:
    """``hqsym eval`` from the open binary file ``src`` to ``dst``: the rows evaluated in chunks
    (a CSV input about ``chunk_bytes`` at a time, default :data:`CHUNK_BYTES`; a Parquet or Arrow
    input :data:`BATCH_ROWS` rows at a time), reading, the law, formatting and writing overlapped
    on threads (:func:`_pipeline`); returns the number of data rows.

    A CSV chunk is read by polars and checked on whole arrays; a chunk where anything is unusual
    or wrong is parsed again by :func:`parse_csv`, which accepts what it can and raises
    :class:`InputError` naming the first bad row (numbered over the whole file) and column.
    Parquet and Arrow inputs must hold the input columns as float or integer columns, without
    nulls; their errors name the row and column as the CSV path does. Raises
    :class:`EncodingError` for CSV input that is not UTF-8 and :class:`InputFileError` for a file
    that is not the format named. The output is a CSV (the header, then the rows: every value the
    shortest decimal that reads back to the same double), a Parquet or an Arrow IPC file of the
    same columns (float64, ``jump`` Int64). Nothing is written before the first chunk has passed;
    an error in a later chunk leaves the rows of the chunks before it written (a Parquet or Arrow
    output then lacks its footer: :func:`eval_path` writes none of it).
    """
    size = CHUNK_BYTES if chunk_bytes is None else chunk_bytes
    if size < 1:
        raise ValueError(f"chunk_bytes: expected a positive size, got {size}")
    for name, fmt in (("input_format", input_format), ("output_format", output_format)):
        if fmt not in tableio.FORMATS:
            raise ValueError(f"{name}: {fmt!r}; expected one of {', '.join(tableio.FORMATS)}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; available: {sorted(BACKENDS)}")
    if input_format == "csv":
        head, rest = _read_header(src, min(size, 1 << 16))
        header = _decode(head, 0, bom=True)
        try:
            parse_csv(header)  # the header's own errors (and a file without one)
        except InputError:
            _decode(rest + src.read(size), len(head))  # binary junk is reported as such
            raise
        chunks = _csv_chunks(src, header, len(head), size, carry=rest)
    else:
        chunks = _table_chunks(src, input_format)

    def law(offset: int, chunk: _Columns) -> _Out:
        return _evaluate_columns(chunk, params, backend, design, offset, diagnostics)

    return _pipeline(chunks, law, _Writer(dst, output_format, diagnostics))


class _StdoutSink:
    """The standard output, every write checked: a short write is continued (a buffered stream
    returns one at a file size limit; the next write then fails), a failed one (other than a closed
    pipe) raises :class:`hqsym.tableio.OutputError` naming the standard output."""

    def __init__(self, stream: ByteSink) -> None:
        self._stream = stream

    def write(self, data: bytes | memoryview, /) -> int:
        view = memoryview(data).cast("B")
        done = 0
        try:
            while done < len(view):
                n = self._stream.write(view[done:])
                if not n or n < 0:
                    raise OSError(0, f"short write ({done} of {len(view)} bytes)")
                done += n
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise tableio.OutputError("<stdout>", exc.strerror or str(exc), _CUT) from None
        return done


_CUT = "the output stops there, incomplete"
"""What an :class:`hqsym.tableio.OutputError` on stdout says of the output."""


class _Source:
    """The input file, its read errors raised as :class:`InputFileError` (the CLI names the input
    file: an error elsewhere, in the cache or on the output, names its own file)."""

    def __init__(self, raw: BinaryIO, progress: Callable[[int], None] | None = None) -> None:
        self._raw = raw
        self._progress = progress

    def read(self, n: int = -1, /) -> bytes:
        try:
            data = self._raw.read(n)
        except OSError as exc:
            raise InputFileError(f"cannot read it ({exc.strerror or exc})") from None
        if self._progress is not None:
            self._progress(self._raw.tell())
        return data

    def seek(self, offset: int, whence: int = 0, /) -> int:
        return self._raw.seek(offset, whence)

    def tell(self) -> int:
        return self._raw.tell()

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return self._raw.seekable()

    @property
    def closed(self) -> bool:
        return self._raw.closed

    def close(self) -> None:
        """Nothing: the file is :func:`eval_path`'s to close."""


def eval_path(
    input: str | Path,
    output: str | Path | None,
    params: Params,
    backend: str = "symbolic",
    design: Design | None = None,
    diagnostics: bool = True,
    stdout: ByteSink | None = None,
    progress: Callable[[int], None] | None = None,
) -> int:
    """:func:`eval_file` from the file ``input`` to the file ``output`` (``None``: CSV on
    ``stdout``, default ``sys.stdout.buffer``), each format taken from the file's extension
    (``.csv``, ``.parquet``, ``.arrow``; :class:`hqsym.tableio.FormatError` for any other);
    returns the number of rows.

    ``output`` is written atomically (a temporary file in its folder, renamed onto it once
    complete; nothing is left there on an error) and every write is checked
    (:class:`hqsym.tableio.OutputError` names the file). An ``output`` that is ``input`` itself
    (same device and inode), or a standard output that is, is refused with
    :class:`hqsym.tableio.SameFileError` before anything is read. ``progress`` is called with the
    bytes of ``input`` read so far after each read (on the reading thread). A SIGTERM or SIGHUP
    raises :class:`hqsym.tableio.Interrupted` (a :class:`KeyboardInterrupt`, as SIGINT does) and
    the run stops as after an error: no file, or the previous ``output`` untouched.
    """
    with tableio.interruptible():  # a SIGTERM or SIGHUP cleans up as a SIGINT does
        return _eval_path(input, output, params, backend, design, diagnostics, stdout, progress)


def _eval_path(
    input: str | Path,
    output: str | Path | None,
    params: Params,
    backend: str,
    design: Design | None,
    diagnostics: bool,
    stdout: ByteSink | None,
    progress: Callable[[int], None] | None,
) -> int:
    """:func:`eval_path`, its signals handled by the caller."""
    in_fmt = tableio.format_of(input)
    out_fmt = tableio.format_of(output) if output is not None else "csv"
    if output is not None and tableio.same_file(input, output):
        raise tableio.SameFileError(f"--output {output}: is the input file {input}; "
                                    "write elsewhere")  # fmt: skip
    sink = stdout if stdout is not None else sys.stdout.buffer
    if output is None and tableio.same_file_fd(input, sink):
        raise tableio.SameFileError(f"the standard output is the input file {input}; "
                                    "write elsewhere")  # fmt: skip
    try:
        opened = open(input, "rb")
    except OSError as exc:
        raise InputFileError(f"cannot open it ({exc.strerror or exc})") from None
    with opened as raw:
        src: BinaryIO = _Source(raw, progress)  # type: ignore[assignment]
        if output is None:
            out = _StdoutSink(sink)
            rows = eval_file(src, out, params, backend=backend, design=design,
                             diagnostics=diagnostics, input_format=in_fmt)  # fmt: skip
            flush = getattr(sink, "flush", None)
            if flush is not None:
                try:
                    flush()
                except BrokenPipeError:
                    raise
                except OSError as exc:
                    raise tableio.OutputError("<stdout>", exc.strerror or str(exc), _CUT) from None
            return rows
        with tableio.AtomicFile(output) as atomic:
            return eval_file(src, atomic, params, backend=backend, design=design,
                             diagnostics=diagnostics, input_format=in_fmt,
                             output_format=out_fmt)  # fmt: skip

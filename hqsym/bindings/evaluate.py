"""Stateless batch evaluation of the control law and its CSV format (``hqsym eval``).

Rows are independent: the law is evaluated at the given ``h``, without lifting, jumping or
integrating. Quaternions are normalised before use. The same columns and errors serve every backend.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import BinaryIO, Protocol

import casadi as ca
import numpy as np

from hqsym.bindings.step import (
    MAX_ACCELERATION,
    MAX_JERK,
    MAX_POSITION,
    MAX_RATE,
    MAX_VELOCITY,
)
from hqsym.designs.design import Design, default_design
from hqsym.symbolic.controller import DIAGNOSTIC_OUTPUTS
from hqsym.symbolic.params import MAX_STATE, Params

__all__ = [
    "BACKENDS",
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
    "LawBatch",
    "eval_file",
    "evaluate_batch",
    "evaluate_mapped",
    "format_csv",
    "format_header",
    "format_rows",
    "format_rows_bytes",
    "format_table_bytes",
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


_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
"""A plain decimal number: ``1_0_5`` (Python reads it as 105), ``0x1p3`` and words are not."""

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
        n = scale * np.sqrt(np.sum((q / scale) ** 2, axis=1, keepdims=True))
        out: np.ndarray = q / n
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


def _checked(data: np.ndarray) -> LawBatch | None:
    """The rows of ``data`` ``(N, 36)`` (input columns in :data:`INPUT_COLUMNS` order) as a batch,
    quaternions normalised, when every check of :func:`parse_csv` passes on the whole array;
    ``None`` otherwise (the exact parser then reports the first failing row)."""
    if not np.all(np.isfinite(data)):
        return None
    for group, bound, _ in _BOUNDS:
        k = INPUT_COLUMNS.index(f"{group}_x")
        if np.any(np.abs(data[:, k : k + 3]) > bound):
            return None
    h = data[:, INPUT_COLUMNS.index("h")]
    if not np.all((h == 1.0) | (h == -1.0)):
        return None
    for name in ("qd_w", "q_w"):
        k = INPUT_COLUMNS.index(name)
        q = data[:, k : k + 4]
        if not np.all(np.any(q != 0, axis=1)):
            return None
        data[:, k : k + 4] = _unit_rows(q)
    return LawBatch(data[:, :19], data[:, 19:29], data[:, 29:36])


def _fast_parse(text: str) -> LawBatch | None:
    """The common case on whole arrays: unquoted cells, every check passing. ``None`` when
    anything is unusual or wrong; :func:`parse_csv` then parses row by row and reports the exact
    row and column."""
    lines = text.splitlines()
    if not lines or '"' in text:
        return None
    header = [h.strip() for h in lines[0].split(",")]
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
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    fast = _fast_parse(text)
    if fast is not None:
        return fast
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputError(0, "-", "empty input, expected a header row") from None
    except csv.Error as exc:
        raise InputError(0, "-", f"malformed CSV ({exc})") from None
    seen: set[str] = set()
    for name in header:
        if name in seen and name:
            raise InputError(0, name, "duplicate column")
        seen.add(name)
    index = {name: i for i, name in enumerate(header)}
    missing = [c for c in INPUT_COLUMNS if c not in index]
    if missing:
        raise InputError(0, ",".join(missing), "missing column(s)")
    cols = [index[c] for c in INPUT_COLUMNS]
    bounds = [(INPUT_COLUMNS.index(f"{g}_x"), b, t) for g, b, t in _BOUNDS]
    qd_i, q_i = INPUT_COLUMNS.index("qd_w"), INPUT_COLUMNS.index("q_w")
    h_i = INPUT_COLUMNS.index("h")
    rows: list[np.ndarray] = []
    r = row_offset
    while True:
        try:
            line = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:  # e.g. a cell beyond the field size limit
            raise InputError(r + 1, "-", f"malformed CSV ({exc})") from None
        if not line or all(not cell.strip() for cell in line):
            continue
        r += 1
        if len(line) != len(header):
            raise InputError(r, "-", f"{len(line)} cells, the header has {len(header)}")
        values = np.empty(len(INPUT_COLUMNS))
        for k, i in enumerate(cols):
            cell = line[i].strip()
            if not _NUMBER.fullmatch(cell):
                raise InputError(r, INPUT_COLUMNS[k], _bad_cell(cell))
            values[k] = float(cell)
            if not math.isfinite(values[k]):  # e.g. 1e999
                raise InputError(r, INPUT_COLUMNS[k], f"{cell!r} is not finite")
        for start, bound, words in bounds:
            for k in range(start, start + 3):
                if abs(values[k]) > bound:
                    raise InputError(r, INPUT_COLUMNS[k], f"{values[k]:g}: {words}")
        if values[h_i] not in (1.0, -1.0):
            raise InputError(r, "h", f"{line[index['h']].strip()!r} must be +1 or -1")
        values[qd_i : qd_i + 4] = _normalise(values[qd_i : qd_i + 4], _cols("qd", _WXYZ), r)
        values[q_i : q_i + 4] = _normalise(values[q_i : q_i + 4], _cols("q", _WXYZ), r)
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
    if batch.n:
        h = batch.state[:, 3]
        res["jump"] = (h * res["eta1"][:, 0] <= -params.delta).astype(float)[:, None]
    return res


def format_csv(res: dict[str, np.ndarray], n: int, diagnostics: bool = True) -> str:
    """Format :func:`evaluate_batch` results: :data:`OUTPUT_COLUMNS` then diagnostics."""
    return format_header(diagnostics) + format_rows(res, n, diagnostics)


def format_header(diagnostics: bool = True) -> str:
    """The header line of :func:`format_csv`."""
    cols = list(OUTPUT_COLUMNS) + (list(DIAGNOSTIC_COLUMNS) if diagnostics else [])
    return ",".join(cols) + "\n"


def _table(res: dict[str, np.ndarray], n: int, diagnostics: bool) -> np.ndarray:
    """The output values of ``n`` rows as one ``(n, K)`` array, in :func:`format_header`'s column
    order (``jump`` as 0.0 or 1.0)."""
    groups = ["T", "omega", "zdot", "b1dot", "eta1", "jump"]
    blocks = [np.asarray(res[g], dtype=float).reshape(n, -1) for g in groups]
    blocks[-1] = (blocks[-1] != 0).astype(float)
    if diagnostics:
        for g in (name for name, _, _ in DIAGNOSTIC_OUTPUTS):
            arr = np.asarray(res[g], dtype=float).reshape(n, -1)
            if g == "DvR":  # stored column-major (9x3 -> 27); printed row-major DvR_i_j
                arr = arr.reshape(n, 3, 9).transpose(0, 2, 1).reshape(n, 27)
            blocks.append(arr)
    return np.hstack(blocks)


_JUMP = len(OUTPUT_COLUMNS) - 1
"""Index of the ``jump`` column, written as ``0`` or ``1``."""


def _flags(table: np.ndarray) -> np.ndarray:
    """The integer-column flags of a :func:`_table`: ``jump`` only."""
    flag = np.zeros(table.shape[1], dtype=np.uint8)
    flag[_JUMP] = 1
    return flag


def _python_text(table: np.ndarray, flag: np.ndarray) -> str:
    """The rows of ``table`` as CSV lines, in Python: a flagged column as ``0``/``1``, every
    other value as its ``repr``."""
    lines = []
    for row in np.asarray(table, dtype=float).tolist():
        cells = [("1" if x else "0") if f else repr(x) for x, f in zip(row, flag, strict=True)]
        lines.append(",".join(cells) + "\n")
    return "".join(lines)


def _table_pieces(table: np.ndarray, flag: np.ndarray) -> list[bytes] | list[memoryview]:
    """:func:`format_table_bytes` in consecutive pieces (no copy to join them)."""
    from hqsym.bindings import csvio

    io_lib = csvio.load()
    if io_lib is None:
        return [_python_text(table, flag).encode()]
    return io_lib.format_views(table, flag)


def format_rows(res: dict[str, np.ndarray], n: int, diagnostics: bool = True) -> str:
    """The data lines of :func:`format_csv` (every value as its shortest round-trip repr), in
    Python; :func:`format_rows_bytes` writes the same bytes faster."""
    if n == 0:
        return ""
    table = _table(res, n, diagnostics)
    return _python_text(table, _flags(table))


def _format_pieces(
    res: dict[str, np.ndarray], n: int, diagnostics: bool
) -> list[bytes] | list[memoryview]:
    """:func:`format_rows_bytes` in consecutive pieces (no copy to join them)."""
    if n == 0:
        return []
    table = _table(res, n, diagnostics)
    return _table_pieces(table, _flags(table))


def format_rows_bytes(res: dict[str, np.ndarray], n: int, diagnostics: bool = True) -> bytes:
    """:func:`format_rows` as UTF-8 bytes, written by the C formatter when it is available
    (identical output, about ten times faster)."""
    return b"".join(_format_pieces(res, n, diagnostics))


def format_table_bytes(table: np.ndarray, flag: np.ndarray) -> bytes:
    """The rows of ``table`` ``(N, K)`` as CSV lines: a column with ``flag`` set as ``0``/``1``,
    every other value as its ``repr`` (by the C formatter when it is available)."""
    return b"".join(_table_pieces(table, flag))


CHUNK_BYTES = 8 << 20
"""[bytes] Input :func:`eval_file` reads, parses, evaluates and writes at a time (about 11,000
rows of full-precision numbers): a file of any length runs in bounded memory."""


MAX_LINE_BYTES = 32 << 20
"""[bytes] The longest line :func:`eval_file` reads (the exact parser's cells are at most 131,072
characters each)."""


class ByteSink(Protocol):
    """Where :func:`eval_file` writes: anything with a binary ``write``."""

    def write(self, data: bytes | memoryview, /) -> int:
        """Write ``data`` (bytes, or a view of them); returns the number of bytes written."""
        ...


class EncodingError(ValueError):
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


def eval_file(
    src: BinaryIO,
    dst: ByteSink,
    params: Params,
    backend: str = "symbolic",
    design: Design | None = None,
    diagnostics: bool = True,
    chunk_bytes: int | None = None,
) -> int:
    """``hqsym eval`` from the open binary file ``src`` to ``dst``: the output header, then the
    rows in chunks of about ``chunk_bytes`` of input (default :data:`CHUNK_BYTES`); returns the
    number of data rows.

    Each chunk is parsed by the C parser (:mod:`hqsym.csvio`) and checked on whole arrays; a
    chunk where anything is unusual or wrong is parsed again by :func:`parse_csv`, which accepts
    what it can and raises :class:`InputError` naming the first bad row (numbered over the whole
    file) and column. Raises :class:`EncodingError` for input that is not UTF-8. Nothing is
    written before the first chunk has passed; an error in a later chunk leaves the rows of the
    chunks before it written.
    """
    from hqsym.bindings import csvio

    io_lib = csvio.load()
    size = CHUNK_BYTES if chunk_bytes is None else chunk_bytes
    if size < 1:
        raise ValueError(f"chunk_bytes: expected a positive size, got {size}")
    head = src.readline(MAX_LINE_BYTES + 1)
    if len(head) > MAX_LINE_BYTES:  # junk without line ends, or a header of absurd width
        _decode(head[: MAX_LINE_BYTES - 3], 0, bom=True)  # (a character may be cut at the end)
        raise InputError(0, "-", f"header line longer than {MAX_LINE_BYTES:,} bytes")
    header = _decode(head, 0, bom=True)
    try:
        parse_csv(header)  # the header's own errors (and a file without one)
    except InputError:
        _decode(src.read(size), len(head))  # binary junk is reported as such, not as a header
        raise
    cells = [c.strip() for c in next(csv.reader([header]))]
    col_of_cell = [INPUT_COLUMNS.index(c) if c in INPUT_COLUMNS else -1 for c in cells]
    offset, at, carry, started = 0, len(head), b"", False
    while True:
        block = src.read(size)
        data = carry + block
        if block:  # cut after the last line end; the rest waits for the next read
            cut = max(data.rfind(b"\n"), data.rfind(b"\r")) + 1
            data, carry = data[:cut], data[cut:]
        else:
            carry = b""
        if data:
            arr = io_lib.parse(data, col_of_cell, len(INPUT_COLUMNS)) if io_lib else None
            batch = _checked(arr) if arr is not None else None
            if batch is None:
                batch = parse_csv(header + _decode(data, at), row_offset=offset)
            if batch.n:
                res = evaluate_batch(batch, params, backend=backend, design=design,
                                     row_offset=offset, diagnostics=diagnostics)  # fmt: skip
                if not started:  # nothing is written before the first chunk is known good
                    dst.write(format_header(diagnostics).encode())
                    started = True
                for piece in _format_pieces(res, batch.n, diagnostics):
                    dst.write(piece)
            offset += batch.n
            at += len(data)
        if len(carry) > MAX_LINE_BYTES:  # memory stays bounded whatever the input
            raise InputError(offset + 1, "-", f"line longer than {MAX_LINE_BYTES:,} bytes")
        if not block:
            if not started:
                dst.write(format_header(diagnostics).encode())
            return offset

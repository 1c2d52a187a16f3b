"""The C side of ``hqsym eval``'s CSV: a parser for the common case and a formatter that writes
every value as Python's ``repr`` does (``c_runtime/evalio/csvio.c``), built on first use.

The parser accepts only what it is sure of and answers "unusual" for anything else (quotes,
non-ASCII bytes, a wrong cell count, a cell that is not a plain decimal number, a non-finite
value); :func:`hqsym.evaluate.parse_csv` then parses the same text exactly and names the row and
column of the first error. The formatter's output equals ``repr(float(x))`` byte for byte (tested
against it on about 760,000 values, every binade included).
"""

from __future__ import annotations

import ctypes
import functools
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

__all__ = ["MAX_CHARS", "CsvIO", "load"]

MAX_CHARS = 24
"""Longest text of one value (``HQSYM_CSV_MAX_CHARS``: ``-2.2250738585072014e-308``)."""

_OK, _UNUSUAL = 0, 1
_PARALLEL_BYTES = 1 << 20
"""[bytes] Inputs at least this long are parsed in parallel parts."""
_PARALLEL_VALUES = 100_000
"""Outputs of at least this many values are formatted in parallel parts."""


class CsvIO:
    """The loaded ``csvio`` library (see :func:`load`)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._dll = ctypes.CDLL(str(path))
        vp, u32, sz = ctypes.c_void_p, ctypes.c_uint32, ctypes.c_size_t
        self._parse = self._dll.hqsym_csv_parse
        self._parse.argtypes = [vp, sz, u32, vp, u32, u32, vp, ctypes.POINTER(u32)]
        self._parse.restype = ctypes.c_int
        self._format = self._dll.hqsym_csv_format
        self._format.argtypes = [u32, u32, vp, vp, vp, sz, ctypes.POINTER(sz)]
        self._format.restype = ctypes.c_int
        self.parts = max(1, min(4, os.cpu_count() or 1))
        """Parts a large chunk is cut into, parsed or formatted on as many threads."""
        self._executor: ThreadPoolExecutor | None = None

    def _pool(self) -> ThreadPoolExecutor | None:
        """Threads for the parts of a chunk: the C calls release the GIL, so parts run on
        separate cores (``None`` on a single-core machine)."""
        if self.parts < 2:
            return None
        if self._executor is None:
            self._executor = ThreadPoolExecutor(self.parts, thread_name_prefix="hqsym-csvio")
        return self._executor

    def _parse_part(
        self, data: bytes, start: int, stop: int, cells: np.ndarray, ncols: int
    ) -> np.ndarray | None:
        """``data[start:stop]`` parsed in place (the C call reads ``data``'s own buffer)."""
        max_rows = data.count(b"\n", start, stop) + 1
        if max_rows >= 2**32:
            return None
        out = np.empty((max_rows, ncols), dtype=np.float64)
        rows = ctypes.c_uint32()
        base = ctypes.cast(ctypes.c_char_p(data), ctypes.c_void_p).value or 0
        st = self._parse(base + start, stop - start, len(cells), cells.ctypes.data, ncols,
                         max_rows, out.ctypes.data, ctypes.byref(rows))  # fmt: skip
        if st == _UNUSUAL:
            return None
        if st != _OK:
            raise RuntimeError(f"hqsym_csv_parse returned {st}")
        return out[: rows.value]

    def parse(self, data: bytes, col_of_cell: list[int], ncols: int) -> np.ndarray | None:
        """The data lines ``data`` as an ``(N, ncols)`` array (cell ``i`` into column
        ``col_of_cell[i]``, ``-1``: ignored), or ``None`` when the text is unusual (the exact
        parser then reads it). Large inputs are cut at line ends and parsed in parallel."""
        if not isinstance(data, bytes):
            raise ValueError(f"data: expected bytes, got {type(data).__name__}")
        if ncols < 1:
            raise ValueError(f"ncols: expected at least 1, got {ncols}")
        cells = np.asarray(col_of_cell)
        if cells.ndim != 1 or cells.size == 0 or cells.dtype.kind not in "iu":
            raise ValueError("col_of_cell: expected a non-empty list of column indices")
        if cells.min() < -1 or cells.max() >= ncols:
            raise ValueError(f"col_of_cell: indices must be -1 (ignored) or 0 .. {ncols - 1}")
        cells = cells.astype(np.int32)
        pool = self._pool() if len(data) >= _PARALLEL_BYTES else None
        if pool is None:
            return self._parse_part(data, 0, len(data), cells, ncols)
        cuts = [0]
        for i in range(1, self.parts):
            at = data.find(b"\n", max(cuts[-1], len(data) * i // self.parts))
            cuts.append(len(data) if at < 0 else at + 1)
        cuts.append(len(data))
        spans = [(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]
        done = list(pool.map(lambda ab: self._parse_part(data, ab[0], ab[1], cells, ncols), spans))
        if any(d is None for d in done):
            return None
        return np.concatenate([d for d in done if d is not None])

    def _format_part(self, arr: np.ndarray, flags: np.ndarray) -> memoryview:
        n, k = arr.shape
        buf = np.empty(n * (k * (MAX_CHARS + 1) + 1), dtype=np.uint8)
        written = ctypes.c_size_t()
        st = self._format(n, k, arr.ctypes.data, flags.ctypes.data, buf.ctypes.data, buf.size,
                          ctypes.byref(written))  # fmt: skip
        if st != _OK:
            raise RuntimeError(f"hqsym_csv_format returned {st}")
        return memoryview(buf)[: written.value]  # type: ignore[arg-type]

    def format_views(self, data: np.ndarray, flag: np.ndarray) -> list[memoryview]:
        """:meth:`format`'s text in consecutive pieces, without copying them together (write
        them in order). Many rows are formatted in parallel parts."""
        if np.asarray(data).dtype.kind not in "fiu":
            raise ValueError(f"data: expected real numbers, got dtype {np.asarray(data).dtype}")
        arr = np.ascontiguousarray(data, dtype=np.float64)
        if arr.ndim != 2:
            raise ValueError(f"data: expected N x K, got shape {arr.shape}")
        flags = np.ascontiguousarray(flag, dtype=np.uint8)
        if flags.shape != (arr.shape[1],):
            raise ValueError(f"flag: expected {arr.shape[1]} entries, got shape {flags.shape}")
        pool = self._pool() if arr.size >= _PARALLEL_VALUES else None
        if pool is None:
            return [self._format_part(arr, flags)]
        bounds = np.linspace(0, arr.shape[0], self.parts + 1).astype(int)
        parts = [arr[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        return list(pool.map(lambda part: self._format_part(part, flags), parts))

    def format(self, data: np.ndarray, flag: np.ndarray) -> bytes:
        """The rows of ``data`` ``(N, K)`` as CSV lines: a column with ``flag`` set as ``0``/``1``,
        every other value as ``repr`` writes it."""
        return b"".join(self.format_views(data, flag))

    def format_value(self, x: float) -> str:
        """One value as the formatter writes it (``repr(float(x))``)."""
        return self.format(np.array([[x]]), np.zeros(1, np.uint8)).decode()[:-1]


def _build() -> Path:
    from hqsym.bindings import runtime

    _, rt = runtime.source_dirs()
    here = rt / "evalio"
    texts = {n: (here / n).read_text(encoding="utf-8") for n in ("csvio.c", "csvio.h")}
    return runtime.compile_cached("hqsym_csvio", texts, {}, list(runtime.COMPILE_FLAGS),
                                  lambda stage: [str(here / "csvio.c")], "csvio")  # fmt: skip


@functools.lru_cache(maxsize=1)
def load() -> CsvIO | None:
    """The C CSV library, built on first use; ``None`` when the machine has no C compiler (eval
    then parses and formats in Python, with the same results, more slowly)."""
    from hqsym.bindings import runtime

    try:
        runtime.compiler()
    except RuntimeError:
        return None
    return CsvIO(_build())

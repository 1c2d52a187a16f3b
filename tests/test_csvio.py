"""``hqsym eval``'s C parser and formatter (issue 12, part 4) against independent truths: the
formatter against Python's ``repr`` and the parser against ``float()``, bit for bit, over every
binade, the halfway cases and the grammar's corners; the streamed, chunked, parallel file path
against the pure-Python path; and a million rows in bounded memory."""

from __future__ import annotations

import io
import math
import random
import subprocess
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from hqsym import csvio, evaluate, runtime
from hqsym.evaluate import INPUT_COLUMNS
from hqsym.params import Params
from tests.conftest import random_law_inputs

pytestmark = pytest.mark.skipif(csvio.load() is None, reason="no C compiler: the C path is off")


def _lib() -> csvio.CsvIO:
    lib = csvio.load()
    assert lib is not None
    return lib


def _format_one_column(lib: csvio.CsvIO, values: np.ndarray) -> list[str]:
    out = lib.format(values.reshape(-1, 1), np.zeros(1, np.uint8))
    return out.decode().split("\n")[:-1]


def _doubles() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(20261213)
    bits = rng.integers(0, 2**63, size=200_000, dtype=np.int64).view(np.float64)
    p2 = np.array([math.ldexp(1.0, k) for k in range(-1074, 1024)])
    dec = np.array([float(f"{a}e{b}") for a in (1, 2, 5, 9, 12, 99, 123) for b in range(-325, 309)])
    dec = dec[np.isfinite(dec) & (dec != 0)]
    return {
        # random bit patterns: every binade, mostly the multi-precision path
        "random bits": bits[np.isfinite(bits)],
        # the values eval writes: the 128-bit path
        "scaled normals": rng.normal(size=100_000) * 10.0 ** rng.integers(-25, 25, size=100_000),
        # powers of two and their neighbours: the asymmetric interval below a power of two
        "powers of two": np.concatenate([p2, np.nextafter(p2, np.inf), np.nextafter(p2, 0)]),
        # short decimals and their neighbours: the shortest digits are not 17 long
        "short decimals": np.concatenate([dec, np.nextafter(dec, np.inf), np.nextafter(dec, 0)]),
        "subnormals": np.arange(1, 20_000, dtype=np.int64).view(np.float64),
        "integers": np.arange(-20_000, 20_000, dtype=float) * 3.0,
        "format switches": np.array(
            [
                1e16,
                1e15,
                9999999999999998.0,
                0.0001,
                0.00001,
                1e22,
                1e23,
                123456789012345678.0,
                0.1,
                1 / 3,
                2 / 3,
                5e-324,
                1.7976931348623157e308,
                2.2250738585072014e-308,
            ]
        ),  # fmt: skip
        "specials": np.array([0.0, -0.0, np.inf, -np.inf, np.nan]),
    }


@pytest.mark.parametrize("name", list(_doubles()))
def test_formatter_writes_what_repr_writes(name: str) -> None:
    values = _doubles()[name]
    values = np.concatenate([values, -values])
    got = _format_one_column(_lib(), values)
    want = [repr(x) for x in values.tolist()]
    bad = [(g, w) for g, w in zip(got, want, strict=True) if g != w]
    assert not bad, bad[:5]
    assert max(map(len, got)) <= csvio.MAX_CHARS


def test_formatter_flags_and_layout() -> None:
    lib = _lib()
    table = np.array([[1.5, 0.0, -2.0], [0.1, 1.0, 1e-300]])
    out = lib.format(table, np.array([0, 1, 0], np.uint8)).decode()
    assert out == "1.5,0,-2.0\n0.1,1,1e-300\n"
    assert lib.format(np.zeros((0, 3)), np.zeros(3, np.uint8)) == b""
    assert lib.format_value(0.1) == "0.1" and lib.format_value(-1e-300) == "-1e-300"
    with pytest.raises(ValueError, match="flag"):
        lib.format(table, np.zeros(2, np.uint8))


def _strings() -> dict[str, list[str]]:
    rng = np.random.default_rng(7)
    x = rng.normal(size=40_000) * 10.0 ** rng.integers(-25, 25, size=40_000)
    bits = rng.integers(0, 2**63, size=40_000, dtype=np.int64).view(np.float64)
    bits = bits[np.isfinite(bits) & (bits != 0)]
    big = [random.Random(1).randrange(2**53, 2**64) for _ in range(20_000)]
    sets = {
        "repr of random bits": [repr(v) for v in bits.tolist()],
        "repr of scaled normals": [repr(v) for v in x.tolist()],
        # exact ties between two doubles (round half to even) and their neighbours
        "halfway integers": [str(2**53 + 2 * k + 1) for k in range(5_000)]
        + [str((2**53 + 2 * k + 1) << 11) for k in range(5_000)],
        "19-digit integers": [str(i) for i in big],
        "19 digits times 10^E": [f"{i}e{e}" for i in big[:4_000] for e in (-22, -9, -1, 5, 22)],
        "20 and more digits": [f"{v:.24e}" for v in x[:5_000].tolist()],
        "forms": [
            ".5",
            "5.",
            "-.5",
            "+5.",
            "0",
            "-0",
            "00012.5000",
            "1E5",
            "1e+05",
            "1e-05",
            " 1.5",
            "1.5\t",
            "0.000",
            "1e-400",
            "1e-320",
            "4.9e-324",
            "0.00012345678901234567",
            "2.2250738585072014e-308",
            "1.7976931348623157e308",
            "1" * 64,
        ],  # fmt: skip
    }
    for digits in (1, 6, 9, 15, 16, 17, 18, 19, 21):
        sets[f"%.{digits}g"] = [f"%.{digits}g" % v for v in x[:10_000].tolist()]
    return sets


@pytest.mark.parametrize("name", list(_strings()))
def test_parser_reads_what_float_reads(name: str) -> None:
    strings = _strings()[name]
    got = _lib().parse(("\n".join(strings) + "\n").encode(), [0], 1)
    assert got is not None
    want = np.array([float(s) for s in strings])
    same = got[:, 0].view(np.int64) == want.view(np.int64)
    bad = [(strings[i], got[i, 0], want[i]) for i in np.nonzero(~same)[0][:5]]
    assert not bad, bad


@pytest.mark.parametrize("cell", ["1e999", "-1e400", "nan", "inf", "-Infinity", "1_0", "0x10",
                                  "1.2.3", "e5", "1e", "1e+", "--1", "+", ".", "", "1 2", '"1"',
                                  "\u0661", "1" * 65, "1\x0b"])  # fmt: skip
def test_parser_leaves_anything_unusual_to_the_exact_parser(cell: str) -> None:
    """Not a plain finite decimal, or longer than 64 characters: "unusual", never a value."""
    data = f"1,{cell},2\n".encode()
    assert _lib().parse(data, [0, 1, 2], 3) is None


def test_parser_lines_cells_and_ignored_columns() -> None:
    lib = _lib()
    # CRLF, blank lines (blanks and commas only), a last line without its end, ignored cells
    data = b"1,x y,2\r\n\r\n , ,\t\n3,-,4"
    got = lib.parse(data, [0, -1, 1], 2)
    assert got is not None and got.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    unusual = [b"1,2\n",  # too few cells
               b"1,x,2,3\n",  # too many
               b'1,"x",2\n',  # quotes: the csv module's rules
               b"1,\xc3\xa9,2\n",  # non-ASCII (UTF-8 is checked by the exact path)
               b"1,x\ry,2\n",  # a lone carriage return
               b"1,x\x0c,2\n"]  # fmt: skip
    for bad in unusual:
        assert lib.parse(bad, [0, -1, 1], 2) is None, bad
    for args, word in [((b"1,2,3\n", [0, 5, 1], 2), "col_of_cell"),  # beyond ncols
                       ((b"1,2,3\n", [0, -2, 1], 2), "col_of_cell"),
                       ((b"1,2,3\n", [], 2), "col_of_cell"),
                       ((b"1,2,3\n", [0.5], 2), "col_of_cell"),
                       (("1,2,3\n", [0, 1, -1], 2), "data"),
                       ((b"1,2,3\n", [0, -1, -1], 0), "ncols")]:  # fmt: skip
        with pytest.raises(ValueError, match=word):
            lib.parse(*args)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="data"):
        lib.format(np.array([["a"]]), np.zeros(1, np.uint8))
    with pytest.raises(ValueError, match="data"):
        lib.format(np.zeros(3), np.zeros(3, np.uint8))


def test_parallel_parts_equal_one_part() -> None:
    lib = _lib()
    rng = np.random.default_rng(3)
    table = rng.normal(size=(40_000, 9)) * 10.0 ** rng.integers(-8, 8, size=(40_000, 9))
    flag = np.zeros(9, np.uint8)
    parts = lib.parts
    try:
        lib.parts = 1
        text_one = lib.format(table, flag)
        back_one = lib.parse(text_one, list(range(9)), 9)
        lib.parts = 3
        text_par = lib.format(table, flag)
        back_par = lib.parse(text_par, list(range(9)), 9)
    finally:
        lib.parts = parts
    assert len(text_one) > 1 << 20  # large enough to be cut into parts
    assert text_par == text_one
    assert back_one is not None and back_par is not None
    np.testing.assert_array_equal(back_par, table)
    np.testing.assert_array_equal(back_one, table)


def test_refuses_fast_math_and_gives_the_same_bits_under_finite_math(tmp_path: Path) -> None:
    """The formatter is integer arithmetic and the parser's exact operations need IEEE doubles:
    -ffast-math is refused at compile time; -O3 -ffinite-math-only changes nothing."""
    _, rt = runtime.source_dirs()
    src = rt / "evalio" / "csvio.c"
    cc = runtime.compiler()
    base = [cc, *runtime.COMPILE_FLAGS, str(src)]
    proc = subprocess.run([*base, "-ffast-math", "-o", str(tmp_path / "f.so")],
                          capture_output=True, text=True, check=False)  # fmt: skip
    assert proc.returncode != 0 and "-ffast-math" in proc.stderr
    lib_path = tmp_path / "finite.so"
    subprocess.run([*base, "-O3", "-ffinite-math-only", "-o", str(lib_path)], check=True)
    other = csvio.CsvIO(lib_path)
    values = np.concatenate(list(_doubles().values())[:4])
    assert other.format(values.reshape(-1, 1), np.zeros(1, np.uint8)) == _lib().format(
        values.reshape(-1, 1), np.zeros(1, np.uint8)
    )
    strings = _strings()["repr of random bits"] + ["1e999"]
    assert other.parse(("\n".join(strings) + "\n").encode(), [0], 1) is None  # 1e999
    data = ("\n".join(strings[:-1]) + "\n").encode()
    np.testing.assert_array_equal(other.parse(data, [0], 1), _lib().parse(data, [0], 1))


# ---- the file path: C parse, array checks, C format; exact fallback per chunk ----


def _rows_text(rng: np.random.Generator, n: int) -> str:
    refs, meas, states = random_law_inputs(rng, n)
    rows = np.hstack([refs, meas, states]).tolist()
    return "\n".join(",".join(map(repr, r)) for r in rows) + "\n"


def _python_path(text: str, params: Params, backend: str, diagnostics: bool) -> bytes:
    batch = evaluate.parse_csv(text)
    res = evaluate.evaluate_batch(batch, params, backend=backend)
    return (evaluate.format_header(diagnostics) + evaluate.format_rows(res, batch.n, diagnostics)
            ).encode()  # fmt: skip


def _eval(data: bytes, params: Params, **kw: object) -> bytes:
    out = io.BytesIO()
    evaluate.eval_file(io.BytesIO(data), out, params, **kw)  # type: ignore[arg-type]
    return out.getvalue()


@pytest.mark.parametrize("backend", ["symbolic", "c"])
@pytest.mark.parametrize("diagnostics", [True, False])
def test_eval_file_equals_the_python_path(rng, params: Params, backend: str,
                                          diagnostics: bool) -> None:  # fmt: skip
    text = ",".join(INPUT_COLUMNS) + "\n" + _rows_text(rng, 300)
    want = _python_path(text, params, backend, diagnostics)
    for chunk in (None, 5_000, 700):  # one chunk; several; about a row each
        got = _eval(text.encode(), params, backend=backend, diagnostics=diagnostics,
                    chunk_bytes=chunk)  # fmt: skip
        assert got == want, chunk


def test_unusual_chunks_fall_back_and_errors_name_the_file_row(rng, params: Params,
                                                               monkeypatch) -> None:  # fmt: skip
    header = ",".join(INPUT_COLUMNS) + ",note\n"
    lines = [ln + ",plain" for ln in _rows_text(rng, 40).splitlines()]
    lines[17] = lines[17][: -len("plain")] + '"quoted, é"'  # only the exact parser reads this
    text = header + "\r\n".join(lines[:20]) + "\n\n" + "\n".join(lines[20:]) + "\n"
    want = _python_path(text, params, "c", True)
    for chunk in (None, 3_000, 900):
        assert _eval(text.encode(), params, backend="c", chunk_bytes=chunk) == want, chunk
    # the same without the C library: the pure-Python path, byte for byte
    monkeypatch.setattr(csvio, "load", lambda: None)
    assert _eval(text.encode(), params, backend="c", chunk_bytes=900) == want
    monkeypatch.undo()
    bad = lines.copy()
    bad[33] = bad[33].replace(bad[33].split(",")[4], "oops", 1)
    data = (header + "\n".join(bad) + "\n").encode()
    with pytest.raises(evaluate.InputError, match="row 34, column vd_y"):
        _eval(data, params, backend="c", chunk_bytes=2_000)
    raw = (header + "\n".join(lines) + "\n").encode()
    at = raw.index(b"\n", len(raw) - 3_000) + 5
    raw = raw[:at] + b"\xff" + raw[at + 1 :]
    with pytest.raises(evaluate.EncodingError, match=f"byte 0xff at offset {at}"):
        _eval(raw, params, backend="c", chunk_bytes=1_000)
    # lines beyond the bound: one line each, memory bounded
    monkeypatch.setattr(evaluate, "MAX_LINE_BYTES", 5_000)
    with pytest.raises(evaluate.InputError, match="row 41, column -: line longer than 5,000"):
        _eval((header + "\n".join(lines) + "\n" + "1" * 12_000).encode(), params,
              chunk_bytes=1_000)  # fmt: skip
    with pytest.raises(evaluate.InputError, match="header, column -: header line longer"):
        _eval(b"pd_x," * 2_000, params)
    with pytest.raises(evaluate.EncodingError, match="byte 0xff at offset 3"):
        _eval(b"abc\xff" * 2_000, params)
    monkeypatch.undo()
    # in the header, after a byte-order mark: the offset counts the mark
    with pytest.raises(evaluate.EncodingError, match="byte 0xfe at offset 7"):
        _eval(b"\xef\xbb\xbfpd_x\xfe,pd_y\n1,2\n", params)


class _Repeated(io.RawIOBase):
    """A header, then ``block`` repeated ``times`` times, made on the fly (nothing on disk)."""

    def __init__(self, header: bytes, block: bytes, times: int) -> None:
        self._header, self._block, self._left, self._at = header, block, times, -1

    def readable(self) -> bool:
        return True

    def readline(self, size: int | None = -1) -> bytes:
        assert self._at == -1
        self._at = 0
        return self._header

    def read(self, size: int | None = -1) -> bytes:
        out = []
        want = size if size is not None and size >= 0 else 1 << 62
        while want > 0 and self._left > 0:
            piece = self._block[self._at : self._at + want]
            out.append(piece)
            want -= len(piece)
            self._at += len(piece)
            if self._at == len(self._block):
                self._at, self._left = 0, self._left - 1
        return b"".join(out)


class _Counting:
    def __init__(self) -> None:
        self.bytes, self.lines, self.first, self.last = 0, 0, b"", b""

    def write(self, view: bytes | memoryview) -> int:
        data = bytes(view)
        if len(self.first) < 200_000:
            self.first += data[:200_000]
        self.bytes += len(data)
        self.lines += data.count(b"\n")
        self.last = data[-200_000:]
        return len(data)


def test_a_million_rows_in_bounded_memory(rng, params: Params) -> None:
    """10^6 rows (about 550 MB of input) stream through in chunks: the peak memory traced stays
    within a few chunks' worth (8 MiB each), and the output is the one-chunk output of the same
    rows."""
    header = (",".join(INPUT_COLUMNS) + "\n").encode()
    block = _rows_text(rng, 1_000).encode()
    sink = _Counting()
    tracemalloc.start()
    try:
        rows = evaluate.eval_file(_Repeated(header, block, 1_000), sink, params,  # type: ignore[arg-type]
                                  backend="c", diagnostics=False)  # fmt: skip
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert rows == 10**6 and sink.lines == 10**6 + 1
    assert len(block) * 1_000 > 500e6 and peak < 8 * evaluate.CHUNK_BYTES, peak
    one = _eval(header + block, params, backend="c", diagnostics=False)
    lines = one.split(b"\n")
    assert sink.first.split(b"\n")[:50] == lines[:50]
    assert sink.last.split(b"\n")[-40:] == lines[-40:]

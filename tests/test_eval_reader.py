"""``hqsym eval``'s CSV path without the hand-written C parser and formatter: polars reads each
chunk and the exact Python parser (:func:`hqsym.evaluate.parse_csv`) reads any chunk polars cannot
read plainly or whose values fail a check. Tested here against independent truths:

* polars reads every plain decimal to the double ``float()`` gives, bit for bit (the strings of
  the old C parser's tests: every binade, the halfway cases, the grammar's corners);
* the written values read back to the same bits, with the shortest digits (``repr``'s);
* property tests (hypothesis): the fast path never accepts a chunk the exact parser refuses, gives
  the exact parser's values whenever it accepts, and ``eval_file`` gives the exact parser's error
  message for any malformed input, whichever path read it;
* the streamed, chunked file path against the one-chunk path and the pure exact path.
"""

from __future__ import annotations

import functools
import io
import math
import random
import string
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hqsym import evaluate
from hqsym.evaluate import INPUT_COLUMNS, InputError
from hqsym.params import Params
from tests.conftest import random_law_inputs

HEADER = ",".join(INPUT_COLUMNS) + "\n"


@functools.lru_cache(maxsize=1)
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
        "forms": [".5", "5.", "-.5", "+5.", "0", "-0", "+0.0", "1E5", "1e+05", "1.e-5", "00012",
                  "0.00012345678901234567", "2.2250738585072014e-308", "1.7976931348623157e308",
                  "4.9e-324", "2.4703282292062328e-324", "1e-400", "1" * 64, "9" * 400],
    }  # fmt: skip
    for digits in (1, 6, 9, 15, 16, 17, 18, 19, 21):
        sets[f"%.{digits}g"] = [f"%.{digits}g" % v for v in x[:10_000].tolist()]
    return sets


@pytest.mark.parametrize("name", list(_strings()))
def test_polars_reads_what_float_reads(name: str) -> None:
    strings = _strings()[name]
    layout = evaluate._CsvLayout.of(["x"], ["x"])
    got = evaluate._polars_values(("\n".join(strings) + "\n").encode(), layout)
    assert got is not None and got.shape == (len(strings), 1)
    want = np.array([float(s) for s in strings])
    same = got[:, 0].view(np.int64) == want.view(np.int64)
    bad = [(strings[i], got[i, 0], want[i]) for i in np.nonzero(~same)[0][:5]]
    assert not bad, bad


@functools.lru_cache(maxsize=1)
def _doubles() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(20261213)
    bits = rng.integers(0, 2**63, size=100_000, dtype=np.int64).view(np.float64)
    p2 = np.array([math.ldexp(1.0, k) for k in range(-1074, 1024)])
    dec = np.array([float(f"{a}e{b}") for a in (1, 2, 5, 9, 12, 99, 123) for b in range(-325, 309)])
    dec = dec[np.isfinite(dec) & (dec != 0)]
    return {
        "random bits": bits[np.isfinite(bits)],
        "scaled normals": rng.normal(size=50_000) * 10.0 ** rng.integers(-25, 25, size=50_000),
        "powers of two": np.concatenate([p2, np.nextafter(p2, np.inf), np.nextafter(p2, 0)]),
        "short decimals": np.concatenate([dec, np.nextafter(dec, np.inf), np.nextafter(dec, 0)]),
        "subnormals": np.arange(1, 20_000, dtype=np.int64).view(np.float64),
        "integers": np.arange(-20_000, 20_000, dtype=float) * 3.0,
        "format switches": np.array([1e16, 1e15, 9999999999999998.0, 0.0001, 0.00001, 1e22, 1e23,
                                     123456789012345678.0, 0.1, 1 / 3, 2 / 3, 5e-324,
                                     1.7976931348623157e308, 2.2250738585072014e-308, 0.0,
                                     -0.0]),
    }  # fmt: skip


def _digits(text: str) -> str:
    """The significant digits of a decimal (no sign, point, exponent or leading/trailing 0s)."""
    mantissa = text.lstrip("-").lower().split("e")[0].replace(".", "")
    return mantissa.strip("0") or "0"


@pytest.mark.parametrize("name", list(_doubles()))
def test_written_values_read_back_exactly_with_the_shortest_digits(name: str) -> None:
    """Every value written reads back to its own bits (``-0.0`` included), with the digits of
    ``repr`` (the shortest that round-trip; only the notation may differ, e.g. ``1e-7``)."""
    values = _doubles()[name]
    values = np.concatenate([values, -values])
    text = evaluate.format_table_bytes(values.reshape(-1, 1), np.zeros(1)).decode()
    cells = text.split("\n")[:-1]
    back = np.array([float(c) for c in cells])
    assert back.view(np.int64).tolist() == values.view(np.int64).tolist()
    bad = [(c, repr(v)) for c, v in zip(cells, values.tolist(), strict=True)
           if _digits(c) != _digits(repr(v))]  # fmt: skip
    assert not bad, bad[:5]


def test_integer_columns_and_layout() -> None:
    table = np.array([[1.5, 0.0, -2.0], [0.1, 1.0, 1e-300]])
    assert evaluate.format_table_bytes(table, np.array([0, 1, 0])) == b"1.5,0,-2.0\n0.1,1,1e-300\n"
    assert evaluate.format_table_bytes(np.zeros((0, 3)), np.zeros(3)) == b""
    with pytest.raises(ValueError, match="flag"):
        evaluate.format_table_bytes(table, np.zeros(2))
    with pytest.raises(ValueError, match="table"):
        evaluate.format_table_bytes(np.array([["a"]]), np.zeros(1))


# ---- the fast path against the exact parser


def _good_row(rng: np.random.Generator) -> list[str]:
    refs, meas, states = random_law_inputs(rng, 1)
    return [repr(float(x)) for x in np.r_[refs[0], meas[0], states[0]]]


_CELLS = st.one_of(
    st.sampled_from(["", " ", "1", "-1", "+1", "0", "-0", "1.", ".5", "1e3", "1E-3", "1e", "1e+",
                     "e5", ".", "-", "+", "--1", "1_0", "0x10", "nan", "-inf", "Infinity", "1e999",
                     "1e-999", "1.2.3", " 1", "1 ", "\t1", "1\t", "\u00a01", "1\x0b", "\u0661",
                     '"1"', '1"', "1,", "1\r", "\r", "1e5.5", "9" * 30, "0.5", "2", "1e300",
                     "-1e300", "1e4"]),
    st.text(alphabet=string.digits + ".eE+-_ \tnaifx\"'", max_size=8),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)  # fmt: skip


@st.composite
def _chunks(draw: st.DrawFn) -> tuple[str, bytes]:
    """A header (the input columns, perhaps an ignored one) and data lines: valid rows with a
    few cells replaced by adversarial text, blank lines, CRLF or lone CR line ends."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    extra = draw(st.booleans())
    header = list(INPUT_COLUMNS) + (["note"] if extra else [])
    lines = []
    for _ in range(draw(st.integers(1, 6))):
        row = _good_row(rng) + (["x y"] if extra else [])
        for _ in range(draw(st.integers(0, 3))):
            row[draw(st.integers(0, len(row) - 1))] = draw(_CELLS)
        if draw(st.integers(0, 9)) == 0:
            row = row[: draw(st.integers(0, len(row)))] if draw(st.booleans()) else row + ["1"]
        lines.append(",".join(row))
        if draw(st.integers(0, 7)) == 0:
            lines.append(draw(st.sampled_from(["", " ", ",,", "\t"])))
    end = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    data = end.join(lines) + (end if draw(st.booleans()) else "")
    return ",".join(header) + "\n", data.encode()


def _exact(header: str, data: bytes) -> evaluate.LawBatch | InputError:
    try:
        return evaluate.parse_csv(header + data.decode())
    except InputError as exc:
        return exc


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_chunks())
def test_fast_path_accepts_only_what_the_exact_parser_accepts(case: tuple[str, bytes]) -> None:
    header, data = case
    layout = evaluate._CsvLayout.of([c.strip() for c in header.strip().split(",")])
    fast = evaluate._fast_csv(data, 0, layout)
    exact = _exact(header, data)
    if fast is None:
        return
    assert not isinstance(exact, InputError), (data, exact)
    for a, b in ((fast.ref, exact.ref), (fast.meas, exact.meas), (fast.state, exact.state)):
        assert a.shape == b.shape and a.view(np.int64).tolist() == b.view(np.int64).tolist()


def _eval_error(data: bytes, params: Params, **kw: object) -> str | None:
    try:
        evaluate.eval_file(io.BytesIO(data), io.BytesIO(), params, backend="c", **kw)  # type: ignore[arg-type]
    except InputError as exc:
        return str(exc)
    return None


def _exact_eval_error(data: bytes, params: Params) -> str | None:
    """:func:`_eval_error` with every chunk read by the exact parser (the fast path off)."""
    with mock.patch.object(evaluate, "_fast_csv", lambda data, at, layout: None):
        return _eval_error(data, params)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])  # fmt: skip
@given(_chunks())
def test_eval_gives_the_exact_parsers_messages(params: Params, case: tuple[str, bytes]) -> None:
    """Whatever read the chunk (polars, or the exact parser after it), a malformed input gets the
    message the exact parser gives on the same chunks; a good one (whose law is defined)
    evaluates. Without a lone carriage return or a quote (a quoted cell may hold a line end
    where the file is cut into chunks), that is the exact parser's message on the whole text."""
    header, data = case
    got = _eval_error(header.encode() + data, params)
    assert got == _exact_eval_error(header.encode() + data, params)
    if data.count(b"\r") == data.count(b"\r\n") and b'"' not in data:
        exact = _exact(header, data)
        if isinstance(exact, InputError):
            assert got == str(exact)
        else:
            assert got is None or "law" in got, got


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])  # fmt: skip
@given(st.binary(max_size=3_000), st.sampled_from([None, 64, 700]))
def test_any_bytes_are_rows_or_a_one_line_error(params: Params, junk: bytes,
                                                chunk: int | None) -> None:  # fmt: skip
    """Arbitrary bytes, alone or after a valid header: eval returns rows or raises InputError
    or EncodingError (one line, exit 2 in the CLI), nothing else."""
    for data in (junk, HEADER.encode() + junk):
        try:
            evaluate.eval_file(io.BytesIO(data), io.BytesIO(), params, backend="c",
                               chunk_bytes=chunk)  # fmt: skip
        except (InputError, evaluate.EncodingError) as exc:
            assert "\n" not in str(exc)


MALFORMED = {
    "a word": ("p_x", "abc"),
    "empty": ("v_z", ""),
    "nan": ("wd_y", "nan"),
    "-inf": ("ad_x", "-inf"),
    "1e999": ("pd_y", "1e999"),
    "underscores": ("pd_x", "1_0_5"),
    "hex": ("q_w", "0x1"),
    "trailing e": ("jd_z", "1e"),
    "h = 0.5": ("h", "0.5"),
    "beyond the bound": ("v_x", "1e4"),
    "b1 = 1e300": ("b1_z", "1e300"),
    "quoted": ("p_y", '"1.5x"'),
    "blanks around a word": ("p_y", " x "),
}


@pytest.mark.parametrize("name", sorted(MALFORMED))
@pytest.mark.parametrize("where", [0, 40, 99])
def test_fast_reader_rejects_and_the_message_is_the_exact_parsers(
    rng: np.random.Generator, params: Params, name: str, where: int
) -> None:
    """A bad cell in row ``where + 1`` of 100: polars refuses the chunk (or its values fail a
    check), and the message names the row and column exactly as the exact parser does."""
    column, cell = MALFORMED[name]
    rows = [_good_row(rng) for _ in range(100)]
    rows[where][INPUT_COLUMNS.index(column)] = cell
    data = "\n".join(",".join(r) for r in rows).encode() + b"\n"
    layout = evaluate._CsvLayout.of(list(INPUT_COLUMNS))
    assert evaluate._fast_csv(data, 0, layout) is None
    exact = _exact(HEADER, data)
    assert isinstance(exact, InputError) and f"row {where + 1}, column {column}:" in str(exact)
    for chunk in (None, 3_000):
        assert _eval_error(HEADER.encode() + data, params, chunk_bytes=chunk) == str(exact)


def test_fast_path_lines_cells_and_ignored_columns(rng: np.random.Generator) -> None:
    cells = list(INPUT_COLUMNS[:10]) + ["note"] + list(INPUT_COLUMNS[10:])
    layout = evaluate._CsvLayout.of(cells)
    rows = [_good_row(rng) for _ in range(3)]
    lines = [",".join(r[:10] + [note] + r[10:]) for r, note in zip(rows, ["x y", "-", "é"],
                                                                      strict=True)]  # fmt: skip
    # CRLF, empty lines (dropped: no row number), a last line without its end, ignored cells
    data = ("\r\n".join([lines[0], "", lines[1]]) + "\r\n\r\n" + lines[2]).encode()
    fast = evaluate._fast_csv(data, 0, layout)
    exact = evaluate.parse_csv(",".join(cells) + "\n" + data.decode())
    assert fast is not None and fast.n == 3
    assert fast.ref.tolist() == exact.ref.tolist() and fast.state.tolist() == exact.state.tolist()
    unusual = [lines[0] + "\n" + ",".join(rows[1][:10] + ['"quoted, note"'] + rows[1][10:]),
               lines[0].replace(",x y,", ",x\ry,"),  # a lone carriage return
               lines[0].replace(",x y,", ",x\x00y,"),  # a NUL byte
               lines[0] + "\n" + ",".join(rows[1]),  # a missing cell
               lines[0] + ",extra",  # an extra cell
               lines[0] + "\n , ,\t\n"]  # a line of blanks (the exact parser skips it)  # fmt: skip
    for bad in unusual:
        assert evaluate._fast_csv(bad.encode(), 0, layout) is None, bad
    with pytest.raises(evaluate.EncodingError, match="byte 0xff at offset 12"):
        evaluate._fast_csv(lines[0].encode()[:2] + b"\xff" + lines[0].encode()[3:], 10, layout)


# ---- the streamed file path


def _rows_text(rng: np.random.Generator, n: int) -> str:
    refs, meas, states = random_law_inputs(rng, n)
    rows = np.hstack([refs, meas, states]).tolist()
    return "\n".join(",".join(map(repr, r)) for r in rows) + "\n"


def _python_path(text: str, params: Params, backend: str, diagnostics: bool) -> bytes:
    batch = evaluate.parse_csv(text)
    res = evaluate.evaluate_batch(batch, params, backend=backend)
    return evaluate.format_csv(res, batch.n, diagnostics).encode()


def _eval(data: bytes, params: Params, **kw: object) -> bytes:
    out = io.BytesIO()
    evaluate.eval_file(io.BytesIO(data), out, params, **kw)  # type: ignore[arg-type]
    return out.getvalue()


@pytest.mark.parametrize("backend", ["symbolic", "c"])
@pytest.mark.parametrize("diagnostics", [True, False])
def test_eval_file_equals_the_one_chunk_path(rng: np.random.Generator, params: Params,
                                             backend: str, diagnostics: bool) -> None:  # fmt: skip
    text = HEADER + _rows_text(rng, 300)
    want = _python_path(text, params, backend, diagnostics)
    for chunk in (None, 5_000, 700):  # one chunk; several; about a row each
        got = _eval(text.encode(), params, backend=backend, diagnostics=diagnostics,
                    chunk_bytes=chunk)  # fmt: skip
        assert got == want, chunk


def test_unusual_chunks_fall_back_and_errors_name_the_file_row(
    rng: np.random.Generator, params: Params, monkeypatch: pytest.MonkeyPatch
) -> None:
    header = HEADER[:-1] + ",note\n"
    lines = [ln + ",plain" for ln in _rows_text(rng, 40).splitlines()]
    lines[17] = lines[17][: -len("plain")] + '"quoted, é"'  # only the exact parser reads this
    text = header + "\r\n".join(lines[:20]) + "\n\n" + "\n".join(lines[20:]) + "\n"
    want = _python_path(text, params, "c", True)
    for chunk in (None, 3_000, 900):
        assert _eval(text.encode(), params, backend="c", chunk_bytes=chunk) == want, chunk
    # the same with every chunk read by the exact parser: the same bytes
    monkeypatch.setattr(evaluate, "_fast_csv", lambda data, at, layout: None)
    assert _eval(text.encode(), params, backend="c", chunk_bytes=900) == want
    monkeypatch.undo()
    bad = lines.copy()
    bad[33] = bad[33].replace(bad[33].split(",")[4], "oops", 1)
    data = (header + "\n".join(bad) + "\n").encode()
    with pytest.raises(InputError, match="row 34, column vd_y"):
        _eval(data, params, backend="c", chunk_bytes=2_000)
    raw = (header + "\n".join(lines) + "\n").encode()
    at = raw.index(b"\n", len(raw) - 3_000) + 5
    raw = raw[:at] + b"\xff" + raw[at + 1 :]
    with pytest.raises(evaluate.EncodingError, match=f"byte 0xff at offset {at}"):
        _eval(raw, params, backend="c", chunk_bytes=1_000)
    # lines beyond the bound: one line each, memory bounded
    monkeypatch.setattr(evaluate, "MAX_LINE_BYTES", 5_000)
    with pytest.raises(InputError, match="row 41, column -: line longer than 5,000"):
        _eval((header + "\n".join(lines) + "\n" + "1" * 12_000).encode(), params,
              chunk_bytes=1_000)  # fmt: skip
    with pytest.raises(InputError, match="header, column -: header line longer"):
        _eval(b"pd_x," * 2_000, params)
    with pytest.raises(evaluate.EncodingError, match="byte 0xff at offset 3"):
        _eval(b"abc\xff" * 2_000, params)
    monkeypatch.undo()
    # in the header, after a byte-order mark: the offset counts the mark
    with pytest.raises(evaluate.EncodingError, match="byte 0xfe at offset 7"):
        _eval(b"\xef\xbb\xbfpd_x\xfe,pd_y\n1,2\n", params)


def test_rows_before_a_later_bad_chunk_are_written(rng: np.random.Generator,
                                                   params: Params) -> None:  # fmt: skip
    """Streaming to a pipe: the chunks before the bad one are written, in order, before the error
    (the pipeline drains its writer first); nothing is written when the first chunk fails."""
    lines = _rows_text(rng, 60).splitlines()
    lines[50] = "oops" + lines[50][lines[50].index(",") :]
    data = (HEADER + "\n".join(lines) + "\n").encode()
    out = io.BytesIO()
    with pytest.raises(InputError, match="row 51, column pd_x"):
        evaluate.eval_file(io.BytesIO(data), out, params, backend="c", chunk_bytes=2_000)
    written = out.getvalue().decode().splitlines()
    assert written[0] == evaluate.format_header().strip() and 1 < len(written) <= 51
    whole = _python_path(HEADER + "\n".join(lines[:50]) + "\n", params, "c", True).decode()
    assert whole.splitlines()[: len(written)] == written
    out = io.BytesIO()
    with pytest.raises(InputError, match="row 51"):
        evaluate.eval_file(io.BytesIO(data), out, params, backend="c")
    assert out.getvalue() == b""


# ---- the column path: the law and the checks on the columns as a table holds them


def test_unit_columns_are_unit_rows_bit_for_bit(rng: np.random.Generator) -> None:
    """The quaternions normalised column by column hold the bits of the row path's
    ``_unit_rows`` (the exact parser's), from subnormal to near-overflow magnitudes, with zeros
    and signed zeros among the entries."""
    n = 60_000
    q = rng.normal(size=(n, 4)) * 10.0 ** rng.uniform(-300, 300, size=(n, 1))
    q *= 10.0 ** rng.uniform(-4, 4, size=(n, 4))
    q[:500] *= 1e-18  # subnormal entries (some flush to zero)
    q[rng.random((n, 4)) < 0.2] = 0.0
    q[rng.random((n, 4)) < 0.05] = -0.0
    q[np.all(q == 0, axis=1), 0] = 1.0
    want = evaluate._unit_rows(q)
    got = np.column_stack(evaluate._unit_columns([np.ascontiguousarray(q[:, k]) for k in range(4)]))
    assert np.array_equal(want.view(np.int64), got.view(np.int64))
    norms = np.sqrt(np.sum(got * got, axis=1))
    assert np.all(np.abs(norms - 1.0) <= 4 * np.finfo(float).eps)


@pytest.mark.parametrize("variant", ["double", "float32"])
@pytest.mark.parametrize("diagnostics", [True, False])
def test_the_law_on_columns_is_the_law_on_rows(
    rng: np.random.Generator, params: Params, variant: str, diagnostics: bool
) -> None:
    """``runtime.law_eval_columns`` (one C call reading the 36 input columns in place, writing
    each output as a column) gives the bits ``runtime.law_eval`` (rows in, rows out) gives, every
    output of every row."""
    from hqsym import runtime

    refs, meas, states = random_law_inputs(rng, 700)
    refs[:, 12:16] = evaluate._unit_rows(refs[:, 12:16])
    meas[:, 6:10] = evaluate._unit_rows(meas[:, 6:10])
    columns = [np.ascontiguousarray(c) for c in np.hstack([refs, meas, states]).T]
    block, bad = runtime.law_eval_columns(columns, params, variant, diagnostics=diagnostics)  # type: ignore[arg-type]
    assert bad == 700  # every row defined and finite
    rows = runtime.law_eval(refs, meas, states, params, variant, diagnostics=diagnostics)  # type: ignore[arg-type]
    names = ["T", "omega", "zdot", "b1dot", "eta1", "mu_norm", "one_plus_c"]
    if diagnostics:
        names += ["q0", "mu", "omega01", "DvR", "omega1_star"]
    want = np.hstack([rows[k] for k in names]).T  # (the diagnostics' own |mu|, 1 + c: not used)
    assert block.shape == ((55 if diagnostics else 13), 700) and want.shape[0] <= block.shape[0]
    assert np.array_equal(block[: len(want)].view(np.int64), want.view(np.int64))


def test_the_first_undefined_row_is_named_as_the_row_path_names_it(
    rng: np.random.Generator, params: Params
) -> None:
    """Commanded free fall in row 211 and thrust reversal in row 250 of 300: the C column call
    reports row 211 (index 210) as the first bad one, and eval names it in the words of the row
    path (``evaluate_batch`` on the exact parser's batch), whatever the chunking."""
    from hqsym import runtime

    rows = _rows_text(rng, 300).splitlines()
    hover = dict.fromkeys(INPUT_COLUMNS, "0")
    hover.update(qd_w="1", q_w="1", h="1", ad_z=repr(9.81))  # mu = 0: free fall
    rows[210] = ",".join(hover[c] for c in INPUT_COLUMNS)
    hover["ad_z"] = repr(2 * 9.81)  # mu = +g e3: c = -1
    rows[249] = ",".join(hover[c] for c in INPUT_COLUMNS)
    text = HEADER + "\n".join(rows) + "\n"
    batch = evaluate.parse_csv(text)
    columns = [np.ascontiguousarray(c) for c in np.hstack([batch.ref, batch.meas, batch.state]).T]
    _, bad = runtime.law_eval_columns(columns, params, "double", mu_min=evaluate.MU_MIN,
                                      one_plus_c_min=evaluate.ONE_PLUS_C_MIN)  # fmt: skip
    assert bad == 210
    with pytest.raises(InputError) as want:
        evaluate.evaluate_batch(batch, params, backend="c")
    assert str(want.value).startswith("row 211, column ad_*,z_*,p_*,v_*: law undefined")
    for chunk in (None, 5_000, 700):
        assert _eval_error(text.encode(), params, chunk_bytes=chunk) == str(want.value)
    rows[210] = rows[0]  # then the reversal is the first
    text = HEADER + "\n".join(rows) + "\n"
    got = str(_eval_error(text.encode(), params))
    assert "row 250, column qd_*,ad_*: law undefined: c = -1" in got

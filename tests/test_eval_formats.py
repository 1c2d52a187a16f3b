"""``hqsym eval`` on CSV, Parquet and Arrow IPC, in and out (issue "Ecosystem and the house",
items 1 and 2): the same values bit for bit whatever the formats; the binary inputs' refusals
named by row and column as the CSV's are; ``--output`` refuses its own input, writes atomically
and checks every write; memory stays bounded whatever the file's size; ``simulate`` and
``study`` write their tables in the format asked; ``hqsym bench --json`` carries eval's rows/s.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from decimal import Decimal
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hqsym import evaluate, tableio
from hqsym.cli import main
from hqsym.evaluate import INPUT_COLUMNS, output_columns
from tests.conftest import random_law_inputs
from tests.helpers import one_line_exit_2

HEADER = ",".join(INPUT_COLUMNS)


def _inputs(rng: np.random.Generator, n: int) -> np.ndarray:
    refs, meas, states = random_law_inputs(rng, n)
    return np.hstack([refs, meas, states])


def _write_csv(path: Path, table: np.ndarray, extra: bool = False) -> Path:
    lines = [HEADER + (",note" if extra else "")]
    lines += [",".join(map(repr, row)) + (",x" if extra else "") for row in table.tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


def _columns(table: np.ndarray) -> dict[str, np.ndarray]:
    """The input columns, ``h`` as an integer column (integers are numbers too)."""
    cols: dict[str, np.ndarray] = {c: table[:, k] for k, c in enumerate(INPUT_COLUMNS)}
    cols["h"] = table[:, INPUT_COLUMNS.index("h")].astype(np.int64)
    return cols


def _write_binary(path: Path, table: np.ndarray | pa.Table, stream: bool = False) -> Path:
    t = table if isinstance(table, pa.Table) else pa.table(_columns(table))
    if path.suffix == ".parquet":
        pq.write_table(t, path, row_group_size=700)  # several row groups
    elif stream:
        with pa.OSFile(str(path), "wb") as sink, pa.ipc.new_stream(sink, t.schema) as w:
            w.write_table(t, max_chunksize=900)
    else:
        with pa.OSFile(str(path), "wb") as sink, pa.ipc.new_file(sink, t.schema) as w:
            w.write_table(t, max_chunksize=900)
    return path


def _read(path: Path) -> pl.DataFrame:
    if path.suffix == ".csv":
        return pl.read_csv(path)
    return pl.read_parquet(path) if path.suffix == ".parquet" else pl.read_ipc(path)


def _bits(frame: pl.DataFrame) -> np.ndarray:
    """Every value as float64 bits (``jump`` too): bit-identical means equal here."""
    return np.column_stack([frame[c].cast(pl.Float64).to_numpy() for c in frame.columns]).view(
        np.int64
    )


def test_every_format_in_and_out_gives_the_same_bits(
    tmp_path: Path, capsys, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """CSV, Parquet, Arrow IPC (file and stream) in; CSV (stdout and file), Parquet and Arrow out:
    the same columns and float64 bits, ``jump`` an integer in each; 1,500 rows span several
    chunks, row groups and record batches."""
    monkeypatch.setattr(evaluate, "CHUNK_BYTES", 300_000)
    monkeypatch.setattr(evaluate, "BATCH_ROWS", 400)
    monkeypatch.setattr(evaluate, "PARQUET_ROW_GROUP", 500)
    table = _inputs(rng, 1_500)
    inputs = [_write_csv(tmp_path / "in.csv", table, extra=True),
              _write_binary(tmp_path / "in.parquet", table),
              _write_binary(tmp_path / "in.arrow", table),
              _write_binary(tmp_path / "stream.arrow", table, stream=True)]  # fmt: skip
    assert main(["eval", "--backend", "c", str(inputs[0])]) == 0
    stdout = capsys.readouterr().out
    (tmp_path / "stdout.csv").write_text(stdout)
    want = _read(tmp_path / "stdout.csv")
    assert tuple(want.columns) == output_columns() and want.height == 1_500
    assert want["jump"].dtype == pl.Int64 and set(want["jump"].to_list()) <= {0, 1}
    for src in inputs:
        for ext in (".csv", ".parquet", ".arrow"):
            dst = tmp_path / f"out_{src.stem}_{src.suffix[1:]}{ext}"
            assert main(["eval", "--backend", "c", str(src), "--output", str(dst)]) == 0
            got = _read(dst)
            assert got.columns == want.columns and got.schema == want.schema, dst
            assert np.array_equal(_bits(got), _bits(want)), dst
            if ext == ".csv":
                assert dst.read_text() == stdout  # the same bytes as on stdout
    # any Arrow reader reads the outputs: pyarrow's own, schema float64 except jump
    schema = pq.read_schema(tmp_path / "out_in_csv.parquet")
    assert {str(t) for t in schema.types} == {"double", "int64"}
    assert not list(tmp_path.glob(".*.part"))


def test_csv_numbers_are_shortest_round_trip(tmp_path: Path, capsys,
                                             rng: np.random.Generator) -> None:  # fmt: skip
    table = _inputs(rng, 50)
    src = _write_csv(tmp_path / "in.csv", table)
    assert main(["eval", "--backend", "c", "--no-diagnostics", str(src), "-o",
                 str(tmp_path / "o.parquet")]) == 0  # fmt: skip
    exact = pl.read_parquet(tmp_path / "o.parquet")
    assert main(["eval", "--backend", "c", "--no-diagnostics", str(src)]) == 0
    lines = capsys.readouterr().out.splitlines()
    cells = [ln.split(",") for ln in lines[1:]]
    for j, name in enumerate(lines[0].split(",")):
        for i, cell in enumerate(c[j] for c in cells):
            x = exact[name][i]
            assert float(cell) == x and (name == "jump" or len(cell) <= len(repr(float(x))) + 1)


BAD = {
    # name: (column, value (None: null), what the message says)
    "nan": ("wd_y", float("nan"), "'nan' is not finite"),
    "inf": ("ad_x", float("-inf"), "'-inf' is not finite"),
    "null": ("v_z", None, "null (a missing value) is not a number"),
    "beyond a bound": ("v_x", 1e4, "measurement not finite or beyond its bounds"),
    "b1 = 1e300": ("b1_z", 1e300, "controller state beyond its bounds"),
    "h = 0.5": ("h", 0.5, "'0.5' must be +1 or -1"),
}


@pytest.mark.parametrize("name", sorted(BAD))
@pytest.mark.parametrize("ext", [".parquet", ".arrow"])
def test_binary_inputs_refuse_like_csv(tmp_path: Path, capsys, rng: np.random.Generator,
                                       monkeypatch: pytest.MonkeyPatch, name: str,
                                       ext: str) -> None:  # fmt: skip
    """A bad value in row 1,234 of 2,000 (past the first batches): exit 2, one line naming the
    row and column, with the words the same value gets in a CSV (where it can be written);
    nothing written at --output."""
    monkeypatch.setattr(evaluate, "BATCH_ROWS", 500)
    monkeypatch.setattr(evaluate, "CHUNK_BYTES", 100_000)
    column, value, words = BAD[name]
    table = _inputs(rng, 2_000)
    cols: dict[str, object] = dict(_columns(table))
    k = INPUT_COLUMNS.index(column)
    if column == "h":
        cols["h"] = table[:, k].copy()
    if value is None:
        values = table[:, k].tolist()
        values[1_233] = None
        cols[column] = pa.array(values, type=pa.float64())
    else:
        arr = np.asarray(cols[column], dtype=float).copy()
        arr[1_233] = value
        cols[column] = arr
    src = _write_binary(tmp_path / f"in{ext}", pa.table(cols))
    out = tmp_path / "out.csv"
    line = one_line_exit_2(capsys, ["eval", "--backend", "c", str(src), "-o", str(out)],
                            f"row 1234, column {column}: ", words)  # fmt: skip
    assert not out.exists() and not list(tmp_path.glob(".*.part"))
    if value is not None:  # the same row as CSV: the same message
        csv_table = table.copy()
        csv_table[1_233, k] = value
        csv = _write_csv(tmp_path / "in.csv", csv_table)
        assert one_line_exit_2(capsys, ["eval", "--backend", "c", str(csv)]) == line


@pytest.mark.parametrize("ext", [".parquet", ".arrow"])
def test_binary_inputs_refuse_types_and_bad_headers(tmp_path: Path, capsys, ext: str,
                                                    rng: np.random.Generator) -> None:  # fmt: skip
    table = _inputs(rng, 30)
    cases: list[tuple[dict[str, object], tuple[str, ...]]] = [
        ({"p_x": [f"{x!r}" for x in table[:, 19]]}, ("row 1, column p_x:", "is not a number",
                                                       "string")),
        ({"h": table[:, 32] > 0}, ("row 1, column h:", "is not a number", "bool")),
        ({"q_w": pa.array([Decimal(f"{x:.12f}") for x in table[:, 25]],
                          type=pa.decimal128(38, 18))},
         ("row 1, column q_w:", "decimal")),
    ]  # fmt: skip
    for change, words in cases:
        cols = {**_columns(table), **change}
        src = _write_binary(tmp_path / f"in{ext}", pa.table(cols))
        one_line_exit_2(capsys, ["eval", str(src)], *words)
    cols = _columns(table)
    del cols["b1_y"]
    one_line_exit_2(capsys, ["eval", str(_write_binary(tmp_path / f"in{ext}", pa.table(cols)))],
                     "header, column b1_y: missing column(s)")  # fmt: skip
    # float32 and integer columns are numbers: read exactly (float32 -> float64 is exact)
    cols = _columns(table)
    cols["p_x"] = table[:, 19].astype(np.float32)
    src = _write_binary(tmp_path / f"f32{ext}", pa.table(cols))
    assert main(["eval", "--backend", "c", str(src), "-o", str(tmp_path / "f.parquet")]) == 0
    # not the format its name says, truncated, junk, empty: one line naming the file
    good = _write_binary(tmp_path / f"good{ext}", table).read_bytes()
    bad = tmp_path / f"not{ext}"
    for data in (_write_csv(tmp_path / "t.csv", table).read_bytes(), good[: len(good) // 2],
                 good[: len(good) // 2] + good[-200:], bytes(range(256)) * 20, b""):  # fmt: skip
        bad.write_bytes(data)
        one_line_exit_2(capsys, ["eval", str(bad)], str(bad), "not a readable")
    # an empty file of the right schema: the header alone / an empty table
    src = _write_binary(tmp_path / f"empty{ext}", pa.table(_columns(table[:0])))
    assert main(["eval", str(src)]) == 0
    assert capsys.readouterr().out.strip() == ",".join(output_columns())


# The output schema as the README states it (section ``hqsym eval``, OUTPUT), written out here
# rather than taken from the code: ``T omega_* zdot_* b1dot_* eta1 jump`` then the diagnostics
# ``q0_*``, ``mu_*``, ``omega01_*``, ``DvR_i_j``, ``omega1_star_*``, ``mu_norm``, ``one_plus_c``.
_XYZ = ("x", "y", "z")
README_OUTPUT = (["T", *(f"omega_{a}" for a in _XYZ), *(f"zdot_{a}" for a in _XYZ),
                  *(f"b1dot_{a}" for a in _XYZ), "eta1", "jump",
                  *(f"q0_{a}" for a in "wxyz"), *(f"mu_{a}" for a in _XYZ),
                  *(f"omega01_{a}" for a in _XYZ),
                  *(f"DvR_{i}_{a}" for i in range(1, 10) for a in _XYZ),
                  *(f"omega1_star_{a}" for a in _XYZ), "mu_norm", "one_plus_c"])  # fmt: skip


def _empty_input(path: Path, kind: str) -> Path:
    """An input of the full input schema and no row: a header-only CSV, a 0-row Parquet file, an
    Arrow IPC file of no record batch and one of a single empty batch, an IPC stream of no batch."""
    schema = pa.schema([(c, pa.int64() if c == "h" else pa.float64()) for c in INPUT_COLUMNS])
    if kind == "csv":
        path.write_text(HEADER + "\n")
    elif kind == "parquet":
        pq.write_table(schema.empty_table(), path)
    elif kind in ("arrow-no-batch", "arrow-empty-batch"):
        with pa.OSFile(str(path), "wb") as sink, pa.ipc.new_file(sink, schema) as w:
            if kind == "arrow-empty-batch":
                w.write_batch(pa.RecordBatch.from_pylist([], schema=schema))
    else:  # an IPC stream of no batch
        with pa.OSFile(str(path), "wb") as sink, pa.ipc.new_stream(sink, schema):
            pass
    return path


@pytest.mark.parametrize("kind", ["csv", "parquet", "arrow-no-batch", "arrow-empty-batch",
                                  "stream-no-batch"])  # fmt: skip
def test_an_input_of_no_row_gives_an_empty_table_in_every_format(tmp_path: Path, capsys,
                                                                 kind: str) -> None:  # fmt: skip
    """Zero rows in, any format out: exit 0 and the whole output schema, no row (before: a
    Parquet output was exit 3, "Row group size cannot be 0"). CSV: the header line alone;
    Parquet and Arrow: the README's 54 columns, float64 except ``jump`` (int64)."""
    ext = {"csv": ".csv", "parquet": ".parquet"}.get(kind, ".arrow")
    src = _empty_input(tmp_path / f"in{ext}", kind)
    assert len(README_OUTPUT) == 54
    for out_ext in (".csv", ".parquet", ".arrow"):
        for diag in (True, False):
            names = README_OUTPUT if diag else README_OUTPUT[:12]
            dst = tmp_path / f"out{out_ext}"
            argv = ["eval", "--backend", "c", str(src), "-o", str(dst)]
            assert main(argv + ([] if diag else ["--no-diagnostics"])) == 0, capsys.readouterr()
            if out_ext == ".csv":
                assert dst.read_text() == ",".join(names) + "\n"
                continue
            if out_ext == ".parquet":
                pf = pq.ParquetFile(dst)
                schema, rows = pf.schema_arrow, pf.metadata.num_rows
            else:
                with pa.ipc.open_file(dst) as reader:
                    table = reader.read_all()
                schema, rows = table.schema, table.num_rows
            assert rows == 0 and schema.names == names, (kind, out_ext)
            types = {n: str(t) for n, t in zip(schema.names, schema.types, strict=True)}
            assert types == {n: "int64" if n == "jump" else "double" for n in names}
            assert _read(dst).height == 0  # polars reads it too
    assert main(["eval", str(src)]) == 0  # stdout: the header alone
    assert capsys.readouterr().out == ",".join(README_OUTPUT) + "\n"
    assert not list(tmp_path.glob(".*.part"))


def test_unknown_extensions_and_arguments_before_any_work(
    tmp_path: Path, capsys, rng: np.random.Generator
) -> None:
    src = _write_csv(tmp_path / "in.csv", _inputs(rng, 3))
    (tmp_path / "in.txt").write_text(src.read_text())
    one_line_exit_2(capsys, ["eval", str(tmp_path / "in.txt")], "in.txt", "unknown table format",
                     "'.txt'")  # fmt: skip
    one_line_exit_2(capsys, ["eval", str(src), "--output", str(tmp_path / "o.json")], "o.json",
                     "unknown table format")  # fmt: skip
    one_line_exit_2(capsys, ["eval", str(src), "-o", str(tmp_path / "noext")], "extension none")
    one_line_exit_2(capsys, ["eval", str(src), "-o", str(tmp_path / "no" / "o.csv")],
                     "does not exist")  # fmt: skip
    one_line_exit_2(capsys, ["eval", str(src), "-o", str(tmp_path)], "is a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "in.txt"]


def test_output_refuses_its_own_input(tmp_path: Path, capsys, rng: np.random.Generator) -> None:
    """The same file by device and inode: by its name, another path, a hard link or a symbolic
    link; the input is left as it was."""
    src = _write_csv(tmp_path / "in.csv", _inputs(rng, 3))
    before = src.read_bytes()
    os.link(src, tmp_path / "hard.csv")
    (tmp_path / "soft.csv").symlink_to(src)
    (tmp_path / "sub").mkdir()
    for other in (str(src), str(tmp_path / "sub" / ".." / "in.csv"), str(tmp_path / "hard.csv"),
                  str(tmp_path / "soft.csv")):  # fmt: skip
        one_line_exit_2(capsys, ["eval", str(src), "--output", other], "is the input file")
    assert src.read_bytes() == before


def test_output_is_written_atomically(tmp_path: Path, capsys, rng: np.random.Generator,
                                      monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """An error in a later chunk leaves the previous output untouched and no temporary file; a
    success replaces it whole, with a new file's permissions."""
    monkeypatch.setattr(evaluate, "CHUNK_BYTES", 4_000)
    table = _inputs(rng, 60)
    good = _write_csv(tmp_path / "good.csv", table)
    lines = good.read_text().splitlines()
    lines[50] = "oops" + lines[50][lines[50].index(",") :]
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    for ext in (".csv", ".parquet", ".arrow"):
        out = tmp_path / f"out{ext}"
        out.write_bytes(b"previous")
        one_line_exit_2(capsys, ["eval", "--backend", "c", str(bad), "-o", str(out)],
                         "row 50, column pd_x")  # fmt: skip
        assert out.read_bytes() == b"previous"
        assert main(["eval", "--backend", "c", str(good), "-o", str(out)]) == 0
        assert _read(out).height == 60
        umask = os.umask(0)
        os.umask(umask)
        assert out.stat().st_mode & 0o777 == 0o666 & ~umask
    assert not list(tmp_path.glob(".*.part"))


def test_atomic_file_continues_partial_writes_and_fails_on_none(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch
                                                                ) -> None:  # fmt: skip
    real = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: real(fd, bytes(data)[:3]))
    with tableio.AtomicFile(tmp_path / "a.bin") as out:
        assert out.write(b"0123456789") == 10
    assert (tmp_path / "a.bin").read_bytes() == b"0123456789"
    monkeypatch.setattr(os, "write", lambda fd, data: 0)
    with pytest.raises(tableio.OutputError, match=r"a\.bin: cannot write it \(short write"):
        with tableio.AtomicFile(tmp_path / "a.bin") as out:
            out.write(b"new")
    assert (tmp_path / "a.bin").read_bytes() == b"0123456789"
    assert not list(tmp_path.glob(".*.part"))


_LIMITED = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
from hqsym.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("ext", [".parquet", "stdout"])
def test_a_failed_write_is_an_error_naming_the_output(
    tmp_path: Path, ext: str, rng: np.random.Generator
) -> None:
    """The file size limit (as a full disk would) stops the write: exit 2, one line naming the
    output file (or stdout, redirected to a file), no file and no temporary file left, never a
    truncated file and exit 0."""
    src = _write_csv(tmp_path / "in.csv", _inputs(rng, 1_500))  # about 1.4 MB out
    out = tmp_path / ("redirected.csv" if ext == "stdout" else f"out{ext}")
    argv = [sys.executable, "-c", _LIMITED, "eval", "--backend", "c", str(src)]
    if ext == "stdout":
        with open(out, "wb") as fh:
            proc = subprocess.run(argv, stdout=fh, stderr=subprocess.PIPE, text=True, timeout=120)
    else:
        proc = subprocess.run([*argv, "-o", str(out)], capture_output=True, text=True,
                              timeout=120)  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert ("<stdout>" if ext == "stdout" else str(out)) in lines[0] and "cannot write" in lines[0]
    assert ext == "stdout" or not out.exists()
    assert not list(tmp_path.glob(".*.part"))


_SLOW = """
import faulthandler, signal, sys, time
faulthandler.register(signal.SIGUSR1, all_threads=True)  # the test's view of a hang
from hqsym import evaluate
law = evaluate.evaluate_batch
def slow(*args, **kwargs):  # 0.2 s a chunk: the run lasts seconds, its output part-written
    time.sleep(0.2)
    return law(*args, **kwargs)
evaluate.evaluate_batch = slow
evaluate.CHUNK_BYTES = 100_000
evaluate.PARQUET_ROW_GROUP = 200
evaluate.WRITE_BUFFER = 4096
from hqsym.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
@pytest.mark.parametrize("ext", [".csv", ".parquet"])
def test_a_signal_leaves_no_temporary_file_and_the_previous_output(
    tmp_path: Path, rng: np.random.Generator, sig: signal.Signals, ext: str
) -> None:
    """SIGTERM, SIGHUP (and SIGINT) while eval is writing: the process ends with ``128 + sig``
    and one line, the ``.FILE.*.part`` it was writing is gone, and the previous FILE is
    byte-identical (before: SIGTERM and SIGHUP killed it with the multi-MB part left behind)."""
    src = _write_csv(tmp_path / "in.csv", _inputs(rng, 3_000))  # about 30 chunks
    out = tmp_path / f"out{ext}"
    previous = b"the previous output\n" * 1000
    out.write_bytes(previous)
    proc = subprocess.Popen([sys.executable, "-c", _SLOW, "eval", "--backend", "c", str(src),
                             "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        parts: list[Path] = []
        while time.monotonic() < deadline and proc.poll() is None:
            parts = list(tmp_path.glob(f".{out.name}.*.part"))
            if parts and parts[0].stat().st_size > 0:  # rows are being written
                break
            time.sleep(0.02)
        assert proc.poll() is None and parts, "eval ended before the signal"
        proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:  # say where every thread waits, then fail
            proc.send_signal(signal.SIGUSR1)
            time.sleep(1)
            proc.kill()
            _, err = proc.communicate()
            pytest.fail(f"eval did not end within 60 s of {sig.name}; its threads:\n{err}")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, (proc.returncode, err)
    assert err.strip().splitlines() == ["hqsym eval: interrupted"], err
    assert not list(tmp_path.glob(".*.part"))
    assert out.read_bytes() == previous


def test_a_signal_within_the_pipeline_waits_for_the_next_chunk(
    tmp_path: Path, rng: np.random.Generator, params, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A signal while the pipeline's loop runs (it holds the queues' and the pool's locks) is not
    raised where it lands but at the loop's next check: the law's chunk completes, no further
    chunk starts, the run raises :class:`tableio.Interrupted` with the signal's number, the
    previous output is byte-identical, no part is left and the handlers are restored. (Raised
    where it landed, inside a lock's ``with``, it could leave that lock held: the clean-up then
    waited on it forever, which CI saw once in several hundred signalled runs.)"""
    from hqsym.bindings import evaluate as module

    src = _write_csv(tmp_path / "in.csv", _inputs(rng, 3_000))
    out = tmp_path / "out.csv"
    previous = b"the previous output\n" * 100
    out.write_bytes(previous)
    real = module._evaluate_columns
    seen: list[str] = []

    def law(*args, **kwargs):
        seen.append("start")
        if seen.count("start") == 3:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(100):  # bytecodes and calls: a raising handler would have run here
                time.sleep(0.001)
            seen.append("finished after the signal")
        return real(*args, **kwargs)

    monkeypatch.setattr(module, "_evaluate_columns", law)
    monkeypatch.setattr(module, "CHUNK_BYTES", 20_000)
    before = {sig: signal.getsignal(sig) for sig in tableio.INTERRUPTING}
    with pytest.raises(tableio.Interrupted) as info:
        evaluate.eval_path(src, out, params, backend="c")
    assert info.value.signum == signal.SIGTERM
    assert seen == ["start"] * 3 + ["finished after the signal"]
    assert out.read_bytes() == previous
    assert not list(tmp_path.glob(".*.part"))
    assert {sig: signal.getsignal(sig) for sig in tableio.INTERRUPTING} == before


def test_interruptible_raises_at_once_outside_deferring_and_keeps_ignored_signals() -> None:
    """Outside :func:`tableio.deferring` the signal is raised where it lands (a blocked read
    stops); SIGINT is turned into :class:`tableio.Interrupted` (exit 130) only where Python's own
    handler is installed, an ignored SIGTERM stays ignored, and a second signal is not raised."""
    with pytest.raises(tableio.Interrupted) as info, tableio.interruptible():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)  # interrupted, not slept through
    assert info.value.signum == signal.SIGINT
    old = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with tableio.interruptible():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, old)
    with pytest.raises(tableio.Interrupted), tableio.interruptible():
        with tableio.deferring():
            os.kill(os.getpid(), signal.SIGHUP)
            os.kill(os.getpid(), signal.SIGTERM)  # the second one, ignored
            time.sleep(0.01)
        try:
            tableio.check_interrupt()
        except tableio.Interrupted as exc:
            assert exc.signum == signal.SIGHUP
            tableio.check_interrupt()  # raised once: nothing now
            raise


_PEAK = """
import resource, sys
from hqsym.cli import main
rc = main(sys.argv[1:])
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)
sys.exit(rc)
"""


def _peak_rss_mb(argv: list[str]) -> float:
    """The peak resident memory of ``hqsym`` ``argv`` in a fresh process (stdout discarded)."""
    proc = subprocess.run([sys.executable, "-c", _PEAK, *argv], stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return int(proc.stderr.strip().splitlines()[-1]) / 1024


def _big_csv(path: Path, rng: np.random.Generator, megabytes: int) -> Path:
    """A CSV of about ``megabytes`` MB: one block of rows written over and over (fast)."""
    block = "\n".join(",".join(map(repr, r)) for r in _inputs(rng, 2_000).tolist()) + "\n"
    data = block.encode()
    with open(path, "wb") as fh:
        fh.write((HEADER + "\n").encode())
        for _ in range(max(1, megabytes * 2**20 // len(data))):
            fh.write(data)
    return path


@pytest.mark.parametrize("megabytes", [
    120,
    pytest.param(600, marks=pytest.mark.skipif(not os.environ.get("HQSYM_BIG_TESTS"),
                                               reason="set HQSYM_BIG_TESTS=1 (about 40 s)")),
])  # fmt: skip
def test_memory_stays_bounded_whatever_the_file_size(tmp_path: Path, rng: np.random.Generator,
                                                     megabytes: int) -> None:  # fmt: skip
    """The peak RSS of eval over a CSV of ``megabytes`` MB (to stdout; the big variant also to a
    Parquet file) is within 50 MB of its peak over a 24 MB one, whose chunks already fill the
    pipeline: it does not grow with the file (about 200 MB, the interpreter, CasADi, polars and
    pyarrow included, for 48 MB as for 600 MB)."""
    small = _big_csv(tmp_path / "small.csv", rng, 24)
    big = _big_csv(tmp_path / "big.csv", rng, megabytes)
    assert big.stat().st_size > 4 * small.stat().st_size
    outputs: list[list[str]] = [[]]
    if megabytes > 120:
        outputs.append(["--output", str(tmp_path / "out.parquet")])
    for extra in outputs:
        base = _peak_rss_mb(["eval", "--backend", "c", str(small), *extra])
        peak = _peak_rss_mb(["eval", "--backend", "c", str(big), *extra])
        assert peak < base + 50, (megabytes, extra, base, peak)


def test_bench_json_carries_eval_rows_per_second(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "--only", "eval", "--eval-rows", "1500", "--rounds", "3",
                 "--json", str(out)]) == 0  # fmt: skip
    data = json.loads(out.read_text())
    rates = data["eval_rows_per_s"]
    assert set(rates) == {"symbolic", "symbolic, no diagnostics", "c", "c, no diagnostics"}
    assert all(r["median"] > 0 and r["rounds"] == 3 for r in rates.values())
    assert set(data["eval_stages_rows_per_s"]) == {"read", "law", "write"}
    # CPU time against the floor, per format, measured in the same rounds: each per-round ratio
    # lies between the extremes of eval / floor, the rate is the inverse of eval's CPU time
    cpu = data["eval_cpu"]
    assert set(cpu) == {"csv", "parquet", "arrow", "law"} and cpu["law"]["cpu_s"]["median"] > 0
    for fmt in ("csv", "parquet", "arrow"):
        e, f, ratio = cpu[fmt]["eval_cpu_s"], cpu[fmt]["floor_cpu_s"], cpu[fmt]["ratio"]
        assert all(x["rounds"] == 3 and x["low"] > 0 for x in (e, f, ratio)), fmt
        assert e["low"] / f["high"] * 0.999 <= ratio["low"] <= ratio["high"]
        assert ratio["high"] <= e["high"] / f["low"] * 1.001
        rate = cpu[fmt]["rows_per_cpu_s"]
        assert rate["high"] == pytest.approx(1e6 / e["low"])
        assert rate["low"] == pytest.approx(1e6 / e["high"])
        assert cpu[fmt]["bound_ratio"]["low"] > 1
    targets = {"csv_ratio": 1.3, "parquet_ratio": 1.5, "arrow_ratio": 1.5,
               "csv_rows_per_cpu_s": 150_000}  # fmt: skip
    assert data["eval_cpu_targets"] == targets
    out = capsys.readouterr().out
    assert "rows / s" in out and "eval / floor" in out and "rows per CPU-second" in out
    one_line_exit_2(capsys, ["bench", "--only", "eval", "--docs", str(tmp_path / "b.md")],
                     "--docs")  # fmt: skip
    one_line_exit_2(capsys, ["bench", "--eval-rows", "0"], "--eval-rows")


def test_simulate_and_study_write_the_format_asked(tmp_path: Path, capsys) -> None:
    """``--format parquet`` (``save_results``): the same columns and bits as the CSV, the
    scenario's JSON beside; a study's table as Arrow; ``study peers`` refuses (CSV only) before
    any work."""
    for fmt in ("csv", "parquet"):
        assert main(["simulate", "paper", "--duration", "0.05", "--format", fmt, "--out",
                     str(tmp_path / fmt)]) == 0  # fmt: skip
    capsys.readouterr()
    for fmt in ("parquet",):
        for run in ("paper_h0_plus", "paper_h0_minus"):
            got = _read(tmp_path / fmt / f"{run}.{fmt}")
            want = pl.read_csv(tmp_path / "csv" / f"{run}.csv")
            assert got.columns == want.columns and np.array_equal(_bits(got), _bits(want))
            assert not (tmp_path / fmt / f"{run}.csv").exists()
            assert (tmp_path / fmt / f"{run}.json").exists()
    study = tmp_path / "study"
    assert main(["study", "global", "-n", "2", "--duration", "0.5", "--workers", "1",
                 "--format", "arrow", "--out", str(study)]) == 0  # fmt: skip
    capsys.readouterr()
    rows = _read(study / "global_study.arrow")
    assert rows.height == 2 and "index" in rows.columns
    assert not (study / "global_study.csv").exists()
    one_line_exit_2(capsys, ["study", "peers", "--format", "arrow", "--out",
                              str(tmp_path / "p")], "--format", "CSV only")  # fmt: skip
    assert not (tmp_path / "p").exists()


def test_a_failed_table_write_in_simulate_is_one_line(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(self: tableio.AtomicFile, data: bytes) -> int:
        raise tableio.OutputError(self.path, "No space left on device")

    monkeypatch.setattr(tableio.AtomicFile, "write", full)
    out = tmp_path / "sim"
    argv = ["simulate", "paper", "--duration", "0.2", "--format", "parquet", "--out", str(out)]
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()  # the error after the work started: last
    assert lines[0].startswith("hqsym simulate: simulating") and len(lines) == 2, lines
    assert "paper_h0_plus.parquet" in lines[-1] and "No space left" in lines[-1], lines
    assert not list(out.glob("*.parquet")) and not list(out.glob(".*.part"))

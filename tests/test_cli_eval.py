"""``hqsym eval``: round trip and every error message (issue 2, test 7)."""

from __future__ import annotations

import csv
import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hqsym.cli import main
from hqsym.evaluate import DIAGNOSTIC_COLUMNS, INPUT_COLUMNS, OUTPUT_COLUMNS
from hqsym.params import Params
from tests.conftest import random_law_inputs
from tests.helpers import law_rows


def _write(path: Path, header: list[str], rows: list[list[str]]) -> Path:
    path.write_text("\n".join(",".join(r) for r in [header, *rows]) + "\n")
    return path


def _rows(refs, meas, states) -> list[list[str]]:
    return [
        [repr(float(x)) for x in np.r_[r, m, s]] for r, m, s in zip(refs, meas, states, strict=True)
    ]


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_round_trip_matches_symbolic_law(tmp_path: Path, capsys, rng, params: Params) -> None:
    refs, meas, states = random_law_inputs(rng, 25)
    # shuffled columns, an extra column, integer h, unnormalised quaternions
    meas[:, 6:10] *= 3.5
    refs[:, 12:16] *= 0.25
    order = list(rng.permutation(len(INPUT_COLUMNS)))
    header = [INPUT_COLUMNS[i] for i in order] + ["comment"]
    rows = []
    for row in _rows(refs, meas, states):
        row = [row[i] for i in order] + ["ignored"]
        hpos = header.index("h")
        row[hpos] = "1" if float(row[hpos]) > 0 else "-1.0"
        rows.append(row)
    path = _write(tmp_path / "in.csv", header, rows)
    rc, out, err = _run(capsys, "eval", str(path))
    assert rc == 0 and err == ""
    table = list(csv.reader(io.StringIO(out)))
    assert tuple(table[0]) == OUTPUT_COLUMNS + DIAGNOSTIC_COLUMNS
    got = np.array([[float(x) for x in r] for r in table[1:]])
    assert got.shape == (25, len(OUTPUT_COLUMNS) + len(DIAGNOSTIC_COLUMNS))
    meas[:, 6:10] /= np.linalg.norm(meas[:, 6:10], axis=1, keepdims=True)
    refs[:, 12:16] /= np.linalg.norm(refs[:, 12:16], axis=1, keepdims=True)
    truth = law_rows(refs, meas, states, params)
    expect = np.hstack([truth[n] for n in ("T", "omega", "zdot", "b1dot", "eta1")])
    # repr round-trips exactly; normalisation in the CLI may differ from numpy's by an ulp
    np.testing.assert_allclose(got[:, :11], expect, rtol=1e-14, atol=1e-15)
    jump = (states[:, 3] * truth["eta1"][:, 0] <= -params.delta).astype(float)
    np.testing.assert_array_equal(got[:, 11], jump)
    # DvR_i_j columns are d vec(R0)_i / d v0_j
    j = list(table[0]).index("DvR_4_y")
    np.testing.assert_allclose(got[:, j], truth["DvR"][:, 9 * 1 + 3], rtol=1e-13, atol=1e-15)
    # the strings themselves round-trip (shortest repr)
    assert all(float(repr(float(c))) == float(c) for c in table[1][:11])


def test_console_script_and_config(tmp_path: Path, rng) -> None:
    refs, meas, states = random_law_inputs(rng, 3)
    path = _write(tmp_path / "in.csv", list(INPUT_COLUMNS), _rows(refs, meas, states))
    cfg = tmp_path / "c.toml"
    cfg.write_text("kq = 6\nm = 1\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "hqsym.cli",
            "eval",
            "--config",
            str(cfg),
            "--no-diagnostics",
            str(path),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    table = list(csv.reader(io.StringIO(proc.stdout)))
    assert tuple(table[0]) == OUTPUT_COLUMNS
    truth = law_rows(refs, meas, states, Params(kq=6, m=1))
    np.testing.assert_allclose([float(r[0]) for r in table[1:]], truth["T"][:, 0], rtol=1e-15)


def test_a_reader_that_stops_early_ends_eval_quietly(tmp_path: Path, rng) -> None:
    """`hqsym eval big.csv | head -1`: exit 0 and nothing on stderr once the pipe closes."""
    refs, meas, states = random_law_inputs(rng, 2_000)  # about 2 MB out: beyond a pipe's buffer
    path = _write(tmp_path / "in.csv", list(INPUT_COLUMNS), _rows(refs, meas, states))
    argv = [sys.executable, "-m", "hqsym.cli", "eval", "--backend", "c", str(path)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 0, err
    assert first.startswith(b"T,omega_x") and err == b""


def _base_row(rng) -> dict[str, str]:
    refs, meas, states = random_law_inputs(rng, 1)
    return dict(zip(INPUT_COLUMNS, _rows(refs, meas, states)[0], strict=True))


def _one(tmp_path: Path, row: dict[str, str], drop: str | None = None) -> Path:
    header = [c for c in INPUT_COLUMNS if c != drop]
    return _write(tmp_path / "bad.csv", header, [[row[c] for c in header]])


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("p_x", "abc", "row 1, column p_x: 'abc' is not a number"),
        ("v_z", "", "row 1, column v_z: '' is not a number"),
        ("wd_y", "nan", "row 1, column wd_y: 'nan' is not finite"),
        ("ad_x", "-inf", "row 1, column ad_x: '-inf' is not finite"),
        ("h", "0", "row 1, column h: '0' must be +1 or -1"),
        ("h", "0.5", "row 1, column h: '0.5' must be +1 or -1"),
        ("h", "2", "row 1, column h: '2' must be +1 or -1"),
    ],
)
def test_bad_cells(tmp_path: Path, capsys, rng, column: str, value: str, message: str) -> None:
    row = _base_row(rng)
    row[column] = value
    rc, out, err = _run(capsys, "eval", str(_one(tmp_path, row)))
    assert rc == 2 and out == ""
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize("quat", ["q", "qd"])
def test_zero_quaternion(tmp_path: Path, capsys, rng, quat: str) -> None:
    row = _base_row(rng)
    for a in "wxyz":
        row[f"{quat}_{a}"] = "0"
    rc, _, err = _run(capsys, "eval", str(_one(tmp_path, row)))
    assert rc == 2
    assert f"row 1, column {quat}_w,{quat}_x,{quat}_y,{quat}_z: zero quaternion" in err


def test_missing_columns(tmp_path: Path, capsys, rng) -> None:
    rc, _, err = _run(capsys, "eval", str(_one(tmp_path, _base_row(rng), drop="b1_y")))
    assert rc == 2 and "header, column b1_y: missing column(s)" in err
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    rc, _, err = _run(capsys, "eval", str(empty))
    assert rc == 2 and "empty input" in err
    rc, _, err = _run(capsys, "eval", str(tmp_path / "nope.csv"))
    assert rc == 2 and "No such file" in err


def _hover_row() -> dict[str, str]:
    vals = dict.fromkeys(INPUT_COLUMNS, "0")
    vals.update(qd_w="1", q_w="1", h="1")
    return vals


def test_law_undefined_free_fall_and_reversal(tmp_path: Path, capsys) -> None:
    row = _hover_row()
    row["ad_z"] = repr(9.81)  # mu = u0 - g e3 + ad = 0: commanded free fall
    rc, _, err = _run(capsys, "eval", str(_one(tmp_path, row)))
    assert rc == 2 and "row 1" in err and "|mu| = 0" in err
    row["ad_z"] = repr(2 * 9.81)  # mu = +g e3: thrust reversal, c = -1
    rc, _, err = _run(capsys, "eval", str(_one(tmp_path, row)))
    assert rc == 2 and "row 1" in err and "c = -1" in err
    row["ad_z"] = "0"  # and the hover row itself is fine
    rc, out, _ = _run(capsys, "eval", str(_one(tmp_path, row)))
    assert rc == 0 and out.splitlines()[1].startswith(repr(0.08 * 9.81) + ",0.0,0.0,0.0,")


def test_error_row_numbers_count_data_rows(tmp_path: Path, capsys, rng) -> None:
    good = _base_row(rng)
    bad = dict(good, v_x="oops")
    path = _write(
        tmp_path / "x.csv",
        list(INPUT_COLUMNS),
        [[good[c] for c in INPUT_COLUMNS]] * 2 + [[bad[c] for c in INPUT_COLUMNS]],
    )
    rc, _, err = _run(capsys, "eval", str(path))
    assert rc == 2 and "row 3, column v_x" in err


@pytest.mark.parametrize("backend", ["c", "c-f32"])
def test_c_backends_same_columns_values_and_errors(tmp_path: Path, capsys, rng,
                                                   backend: str) -> None:  # fmt: skip
    refs, meas, states = random_law_inputs(rng, 20)
    path = _write(tmp_path / "in.csv", list(INPUT_COLUMNS), _rows(refs, meas, states))
    outs = {}
    for b in ("symbolic", backend):
        rc, out, err = _run(capsys, "eval", "--backend", b, str(path))
        assert rc == 0, err
        outs[b] = list(csv.reader(io.StringIO(out)))
    assert outs["symbolic"][0] == outs[backend][0]  # same columns, diagnostics included
    sym = np.array([[float(x) for x in r] for r in outs["symbolic"][1:]])
    got = np.array([[float(x) for x in r] for r in outs[backend][1:]])
    if backend == "c":
        np.testing.assert_array_equal(got, sym)  # the generated C is bit-identical here
    else:
        rel = np.linalg.norm(got[:, :11] - sym[:, :11], axis=1) / np.linalg.norm(
            sym[:, :11], axis=1
        )
        assert rel.max() < 1e-5
    row = _hover_row()
    row["ad_z"] = repr(2 * 9.81)
    rc, _, err = _run(capsys, "eval", "--backend", backend, str(_one(tmp_path, row)))
    assert rc == 2 and "row 1" in err and "c = -1" in err
    row["q_w"] = "0"
    rc, _, err = _run(capsys, "eval", "--backend", backend, str(_one(tmp_path, row)))
    assert rc == 2 and "zero quaternion" in err


def test_eval_streams_in_chunks_with_global_row_numbers(tmp_path: Path, capsys, rng,
                                                        monkeypatch) -> None:  # fmt: skip
    """A file longer than a chunk gives the same output as one chunk, and an error in a later
    chunk names its row in the whole file."""
    from hqsym import evaluate

    refs, meas, states = random_law_inputs(rng, 7)
    path = _write(tmp_path / "in.csv", list(INPUT_COLUMNS), list(_rows(refs, meas, states)))
    assert main(["eval", "--backend", "c", str(path)]) == 0
    whole = capsys.readouterr().out
    monkeypatch.setattr(evaluate, "CHUNK_BYTES", 2000)  # two or three rows a chunk
    assert main(["eval", "--backend", "c", str(path)]) == 0
    assert capsys.readouterr().out == whole
    rows = list(_rows(refs, meas, states))
    rows[5][0] = "oops"
    _write(path, list(INPUT_COLUMNS), rows)
    assert main(["eval", str(path)]) == 2
    assert "row 6, column pd_x" in capsys.readouterr().err

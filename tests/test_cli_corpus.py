"""A corpus of bad inputs for the CLI (issue 12, parts 2 and 3): every one exits 2 with one line on
stderr and no traceback, checked before any work starts; the edge cases the CLI now accepts are
answered correctly; an unexpected exception is one line naming it a bug (exit 3), and ``--debug``
shows its traceback."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

from hqsym import cli
from hqsym.cli import main
from hqsym.evaluate import INPUT_COLUMNS
from tests.conftest import random_law_inputs
from tests.helpers import one_line_exit_2

HEADER = ",".join(INPUT_COLUMNS)


def _row(rng: np.random.Generator) -> list[str]:
    refs, meas, states = random_law_inputs(rng, 1)
    return [repr(float(x)) for x in np.r_[refs[0], meas[0], states[0]]]


def _csv(rng: np.random.Generator, n: int = 2) -> str:
    return HEADER + "\n" + "\n".join(",".join(_row(rng)) for _ in range(n)) + "\n"


def _bad_csvs(rng: np.random.Generator) -> dict[str, tuple[bytes, tuple[str, ...]]]:
    good = _csv(rng)
    row = _row(rng)
    long_cell = ",".join(["1" * 140_000] + row[1:])
    cases: dict[str, tuple[bytes, tuple[str, ...]]] = {
        "binary junk": (bytes(range(256)) * 4, ("not UTF-8",)),
        "latin-1": ((HEADER + "\n" + "é," * 35 + "1\n").encode("latin-1"), ("not UTF-8",)),
        "utf-16": (good.encode("utf-16"), ("not UTF-8",)),
        "cell of 140,000 characters": ((HEADER + "\n" + long_cell + "\n").encode(),
                                       ("row 1", "malformed CSV")),
        "duplicate column": ((HEADER + ",p_x\n" + ",".join(row + ["0"]) + "\n").encode(),
                             ("header", "p_x", "duplicate")),
        "extra cells": ((HEADER + "\n" + ",".join(row + ["9"]) + "\n").encode(),
                        ("row 1", "37 cells, the header has 36")),
        "underscore digits": (
            (HEADER + "\n" + ",".join(["1_0_5"] + row[1:]) + "\n").encode(),
            ("row 1", "pd_x", "'1_0_5' is not a plain decimal number")),
        "b1 = 1e300 (the runtime's bound)": (
            (HEADER + "\n" + ",".join(row[:-1] + ["1e300"]) + "\n").encode(),
            ("row 1", "b1_z", "controller state beyond its bounds")),
        "velocity 1e4": ((HEADER + "\n" + ",".join(row[:22] + ["1e4"] + row[23:]) + "\n").encode(),
                         ("row 1", "v_x", "measurement not finite or beyond its bounds")),
        "row numbers skip blank lines": (
            (HEADER + "\n" + ",".join(row) + "\n\n\n" + ",".join(["x"] + row[1:]) + "\n").encode(),
            ("row 2,", "pd_x")),
        "empty": (b"", ("empty input",)),
    }  # fmt: skip
    return cases


def test_bad_csvs_exit_2_with_one_line(tmp_path: Path, capsys, rng) -> None:
    for name, (data, words) in _bad_csvs(rng).items():
        path = tmp_path / "in.csv"
        path.write_bytes(data)
        for backend in ("symbolic", "c"):
            line = one_line_exit_2(capsys, ["eval", "--backend", backend, str(path)], *words)
            assert str(path) in line or "row" in line or "header" in line, (name, line)


def test_accepted_edge_cases(tmp_path: Path, capsys, rng) -> None:
    good = _csv(rng, 3)
    path = tmp_path / "in.csv"
    path.write_bytes(b"\xef\xbb\xbf" + good.encode())  # a UTF-8 BOM
    assert main(["eval", str(path)]) == 0
    bom_out = capsys.readouterr().out
    path.write_text(good)
    assert main(["eval", str(path)]) == 0
    assert capsys.readouterr().out == bom_out
    # a header without rows: the output header alone, exit 0 (documented)
    path.write_text(HEADER + "\n")
    assert main(["eval", str(path)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("T,omega_x")
    # a quaternion of norm 1e200 is normalised (no overflow, no warning)
    row = _row(rng)
    q = INPUT_COLUMNS.index("q_w")
    big = row[:q] + [repr(1e200 * float(x)) for x in row[q : q + 4]] + row[q + 4 :]
    path.write_text(HEADER + "\n" + ",".join(big) + "\n" + ",".join(row) + "\n")
    assert main(["eval", "--no-diagnostics", str(path)]) == 0
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))[1:]
    np.testing.assert_allclose(np.array(rows[0], float), np.array(rows[1], float), rtol=1e-13,
                               atol=1e-15)  # the same quaternion, scaled by 1e200  # fmt: skip
    assert capsys.readouterr().err == ""


BAD_TOML = {
    "400-digit integer": ("kp = 1" + "0" * 400, "kp"),
    "rate 1e200": ('[reference]\nkind = "circle"\nrate = 1e200', "reference"),
    "radius 1e300": ('[reference]\nkind = "circle"\nradius = 1e300', "beyond the runtime's bound"),
    "yaw_rate 1e308": ('[reference]\nkind = "hover"\nyaw_rate = 1e308', "|wd| reaches"),
    "not UTF-8": ("kp = 'é'", "malformed TOML"),
    "5,000-digit integer": ("kp = " + "1" * 5000, "4300 digits"),
    "nested 3,000 deep": ("a = " + "[" * 3000 + "]" * 3000, "nested too deeply"),
    "inline tables 2,000 deep": ("a = " + "{b = " * 2000 + "1" + "}" * 2000, "nested too deeply"),
}


@pytest.mark.parametrize("name", sorted(BAD_TOML))
def test_bad_toml_exit_2_with_one_line(tmp_path: Path, capsys, name: str) -> None:
    text, word = BAD_TOML[name]
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(text.encode("latin-1" if name == "not UTF-8" else "utf-8"))
    one_line_exit_2(capsys, ["simulate", "paper", "--config", str(cfg), "--duration", "1",
                              "--out", str(tmp_path / "o")], word)  # fmt: skip
    assert not (tmp_path / "o" / "paper_h0_plus.csv").exists()


def test_toml_with_a_bom_is_read(tmp_path: Path) -> None:
    from hqsym.config import load_config

    cfg = tmp_path / "c.toml"
    cfg.write_bytes(b"\xef\xbb\xbfkp = 2\n")
    assert load_config(cfg).params.kp == 2.0


def test_bad_arguments_exit_2_before_any_work(tmp_path: Path, capsys) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    cases = [
        *[(["simulate", "paper", "--duration", d], "--duration")
          for d in ("nan", "inf", "0", "-1", "0.0001", "1e9")],
        (["study", "global", "-n", "0"], "-n 0"),
        (["study", "global", "-n", "-5"], "-n -5"),
        (["study", "global", "--duration", "nan"], "--duration"),
        (["study", "global", "--duration", "-3"], "--duration"),
        (["study", "global", "--workers", "0"], "--workers"),
        (["simulate", "paper", "--out", str(afile)], "not a folder"),
        (["simulate", "paper", "--out", str(afile / "sub")], "cannot create"),
        (["generate", "--out", str(afile)], "not a folder"),
        (["generate", "--out", str(afile / "sub")], "cannot create"),
        (["verify", "--seed", "-1"], "--seed -1"),
        (["embedded", "--work", str(afile)], "not a folder"),
        (["demo", "--out", str(afile)], "not a folder"),
        (["study", "global", "--dask", "x"], "not a scheduler address"),
        (["tune", "--vehicle", "crazyflie", "--scenarios", "step", "--dask", "x",
          "--out", str(tmp_path / "t.toml")], "not a scheduler address"),
        (["study", "rate", "--out", str(afile)], "not a folder"),
        (["bench", "--json", str(tmp_path / "missing" / "b.json")], "does not exist"),
        (["bench", "--rounds", "2"], "--rounds"),
        (["embedded", "--json", str(tmp_path / "missing" / "m.json")], "does not exist"),
        (["verify", "-n", "3"], "-n 3"),
        (["verify", "--json", str(tmp_path / "missing" / "v.json")], "does not exist"),
        (["eval", str(tmp_path / "nope.csv")], "nope.csv"),
        (["simulate", "paper", "--duration", "abc"], "invalid float"),
        (["frobnicate"], "invalid choice"),
    ]  # fmt: skip
    for argv, word in cases:
        one_line_exit_2(capsys, argv, word)
    assert not list(tmp_path.glob("missing*"))


def test_an_unexpected_error_is_one_line_and_a_bug(monkeypatch, capsys) -> None:
    def broken(args):  # type: ignore[no-untyped-def]
        raise KeyError("boom")

    monkeypatch.setattr(cli.checks, "_cmd_verify", broken)
    rc = main(["verify"])
    err = capsys.readouterr().err
    assert rc == cli.EXIT_BUG == 3
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "bug" in err and "--debug" in err and "KeyError" in err
    with pytest.raises(KeyError):
        main(["--debug", "verify"])
    with pytest.raises(KeyError):
        main(["verify", "--debug"])


def test_every_option_has_help_with_its_default() -> None:
    import argparse

    sub = next(a for a in cli._parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        for action in parser._actions:
            if not action.option_strings or action.dest == "help":
                continue
            assert action.help, (name, action.option_strings)
            if action.default not in (None, False, argparse.SUPPRESS):
                assert "default" in action.help, (name, action.option_strings, action.help)


def test_json_output_is_strict() -> None:
    """Every JSON hqsym writes turns NaN and Inf into null (no bare NaN)."""
    import json
    import math

    from hqsym.jsonout import dumps

    text = dumps({"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": np.float64(2.0)})
    assert json.loads(text) == {"a": None, "b": [1.0, None, {"c": None}], "d": 2.0}
    assert "NaN" not in text and "Infinity" not in text

"""Progress on stderr and help that points to the docs (the CLI's manners): one plain line per
phase when stderr is piped, a bar redrawn in place on a terminal, nothing with ``--quiet``; an error
found before work is the only stderr line, a later one the last; each subcommand's help names a
document that exists."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hqsym import cli
from hqsym.evaluate import INPUT_COLUMNS, output_columns

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hqsym.cli", *args], capture_output=True,
                          text=True)  # fmt: skip


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_piped_progress_is_one_plain_line_per_phase_and_a_line_a_quarter() -> None:
    out = io.StringIO()
    p = cli.Progress("tune", stream=out)
    p.phase("first")
    for k in range(1, 101):
        p.step(k, 100)
    p.phase("second")
    p.done()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and "\x1b" not in out.getvalue()
    assert [ln.split(" [")[0] for ln in lines] == [
        "hqsym tune: first", *(f"hqsym tune: first: {k}/100" for k in (25, 50, 75, 100)),
        "hqsym tune: second"]  # fmt: skip
    assert all(re.search(r"\[\d+\.\d s\]$", ln) for ln in lines)


def test_terminal_progress_is_a_bar_redrawn_in_place_and_cleared() -> None:
    tty = _Tty()
    p = cli.Progress("study", stream=tty)
    p.phase("global: 10 starts")
    p.step(5, 10)
    p.done()
    text = tty.getvalue()
    assert "\n" not in text and text.count("\r") == 3
    assert "[###############...............] 5/10" in text and text.endswith("\r\x1b[2K")


def test_quiet_prints_nothing() -> None:
    for stream in (io.StringIO(), _Tty()):
        p = cli.Progress("bench", quiet=True, stream=stream)
        p.phase("x")
        p.step(1, 2)
        p.done()
        assert stream.getvalue() == ""


def test_commands_report_progress_when_piped(tmp_path: Path) -> None:
    """verify and study (subprocesses, stderr a pipe): phase lines, then the results on stdout;
    ``--quiet`` leaves stderr empty and stdout the same."""
    proc = _cli("verify", "-n", "20")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    # docs/designs.md: piped, one plain line per phase, 8 for the paper's design
    assert len(lines) == 8 and all(ln.startswith("hqsym verify: ") for ln in lines), lines
    assert "\r" not in proc.stderr
    # every "worst at" names an input (assumption4, a row of the parameters alone, has none)
    worst = [ln.split("worst at", 1)[1] for ln in proc.stdout.splitlines() if "worst at" in ln]
    assert worst and all("=" in w for w in worst), proc.stdout
    quiet = _cli("verify", "-n", "20", "--quiet")
    assert quiet.returncode == 0 and quiet.stderr == ""

    def untimed(text: str) -> str:
        return re.sub(r"in [0-9.]+ s", "in T s", text)

    assert untimed(quiet.stdout) == untimed(proc.stdout)
    proc = _cli("study", "rate", "--out", str(tmp_path / "r"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.splitlines()[0].startswith("hqsym study: rate: "), proc.stderr


def test_errors_before_work_are_the_only_line_and_later_ones_the_last(tmp_path: Path) -> None:
    proc = _cli("verify", "-n", "5")
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0, proc.stderr
    # a later error (a file-size limit when the results are written): after the progress lines
    proc = subprocess.run(f"ulimit -f 1; {sys.executable} -m hqsym.cli simulate paper --duration "
                          f"1 --out {tmp_path / 'o'}", shell=True, capture_output=True,
                          text=True)  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) >= 2, proc.stderr
    assert lines[0].startswith("hqsym simulate: simulating")
    assert lines[-1].startswith("hqsym simulate: error: ") and "File too large" in lines[-1]


def test_eval_reports_progress_on_a_large_input(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.test_trust import _csv_text, _law_rows

    src = tmp_path / "in.csv"
    src.write_text(_csv_text(list(INPUT_COLUMNS), [[repr(v) for v in r] for r in _law_rows(2000)]))
    monkeypatch.setattr(cli.evaluation, "EVAL_PROGRESS_BYTES", 100_000)
    monkeypatch.setattr("hqsym.bindings.evaluate.CHUNK_BYTES", 200_000)
    assert cli.main(["eval", "--backend", "c", str(src), "--output", str(tmp_path / "o.csv")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"hqsym eval: {src} (") and "-> " in err[0]
    assert err[-1].startswith("hqsym eval: ") and "/" in err[-1], err


def test_demo_reports_its_phases_and_its_time(tmp_path: Path) -> None:
    proc = _cli("demo", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.splitlines()[-1].startswith("hqsym demo: done in ")
    summary = json.loads((tmp_path / "demo_summary.json").read_text())
    assert summary["elapsed_s"] > 0 and len(summary["runs"]) == 2
    assert set(summary["files"]) >= {"fig5_euler_angles.png", "paper_h0_plus.csv"}


def test_every_subcommand_help_names_a_document_that_exists() -> None:
    import argparse

    parser = cli._parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, cmd in sub.choices.items():
        text = " ".join(cmd.format_help().split())
        assert "Documentation: " in text, name
        docs = re.findall(r"(README\.md|docs/[a-z]+\.md)", cli.DOCS[name])
        assert docs, name
        for doc in docs:
            assert doc in text and (ROOT / doc).is_file(), (name, doc)


def test_eval_help_lists_columns_formats_and_where_output_goes() -> None:
    text = _cli("eval", "--help").stdout
    for col in (*INPUT_COLUMNS, *output_columns(True)):
        assert re.search(rf"(^|\s){re.escape(col)}(\s|$)", text), col
    for word in (".csv", ".parquet", ".arrow", "stdout", "--output"):
        assert word in text, word
    assert "at least 3" in _cli("bench", "--help").stdout


def test_the_wrote_lines_list_every_file_and_quiet_silences_them(tmp_path: Path) -> None:
    """simulate and demo name each file they write on stderr (the paper's runs: their tables and
    the scenario JSON beside each, the figures, the summary), and ``--quiet`` silences them."""
    for argv, folder in ((["simulate", "paper", "--duration", "0.3"], "sim"),
                         (["simulate", "step", "--duration", "0.3"], "step"),
                         (["demo"], "demo")):  # fmt: skip
        out = tmp_path / folder
        proc = _cli(*argv, "--out", str(out))
        assert proc.returncode == 0, proc.stderr
        wrote = {Path(ln[len("wrote "):]).name for ln in proc.stderr.splitlines()
                 if ln.startswith("wrote ")}  # fmt: skip
        assert wrote == {p.name for p in out.iterdir()}, (argv, wrote)
        quiet = _cli(*argv, "--out", str(tmp_path / f"{folder}-q"), "-q")
        assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr

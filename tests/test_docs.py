"""Docs that cannot go stale (issue 21, item 6): every marked figure of README.md and docs/*.md
equals what its JSON gives (``hqsym docs --check``), a changed figure or a changed JSON value is
reported, and the operation counts come from the stamps of ``generated/``."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hqsym.cli import main
from hqsym.tools import docs

ROOT = Path(__file__).resolve().parents[1]


def _copy_tree(tmp: Path) -> Path:
    """What the docs generator reads: the docs, the snapshots, the stamps, the tune report."""
    root = tmp / "repo"
    root.mkdir()
    shutil.copy(ROOT / "README.md", root / "README.md")
    shutil.copytree(ROOT / "docs", root / "docs", ignore=shutil.ignore_patterns("figures"))
    shutil.copytree(
        ROOT / "generated", root / "generated", ignore=shutil.ignore_patterns("crazyflie")
    )
    (root / "hqsym" / "tuned").mkdir(parents=True)
    shutil.copy(
        ROOT / "hqsym/tuned/crazyflie_report.json", root / "hqsym/tuned/crazyflie_report.json"
    )
    return root


def _span_lines(path: Path, key: str) -> list[tuple[int, str]]:
    """(line number, text) of every span of ``key`` in ``path``."""
    pattern = re.compile(rf"<!-- hqsym: {re.escape(key)} -->(.*?)<!-- /hqsym -->")
    return [(i, m.group(1)) for i, line in enumerate(path.read_text().split("\n"), 1)
            for m in pattern.finditer(line)]  # fmt: skip


def test_the_committed_docs_agree_with_their_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert docs.check(ROOT) == []
    assert main(["docs", "--check"]) == 0
    n_marks = len(list(docs.marks(ROOT)))
    # success says so, on stdout, with the count it checked
    assert capsys.readouterr().out == f"docs: all {n_marks} figures and blocks of " \
        f"{len({f for f, *_ in docs.marks(ROOT)})} files match docs/data\n"  # fmt: skip
    # the check covers the figures it is for: many marks in every measured doc
    counted: dict[str, int] = {}
    for file, _, _, value in docs.marks(ROOT):
        assert value is not None
        counted[file] = counted.get(file, 0) + 1
    assert counted["README.md"] >= 20 and counted["docs/benchmarks.md"] >= 30
    assert counted["docs/firmware.md"] >= 30 and counted["docs/studies.md"] >= 25
    every = {key for _, _, key, _ in docs.marks(ROOT)}
    assert {"block host", "block embedded", "block paper", "block peers", "block m4f-timing",
            "block tune-crazyflie", "block noise", "block lee"} <= every  # fmt: skip


def test_every_snapshot_records_its_command() -> None:
    for path in sorted((ROOT / "docs" / "data").glob("*.json")):
        snap = json.loads(path.read_text())
        assert path.stem in docs.REFRESH, path
        assert snap["command"].startswith("hqsym "), path
        assert re.fullmatch(r"hqsym \S+(, commit [0-9a-f]{12}( with uncommitted changes)?)?",
                            snap["code"]), path  # fmt: skip
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", snap["recorded"]), path
        assert snap["machine"]["cpus"] >= 1 and snap["result"], path
    names = {p.stem for p in (ROOT / "docs" / "data").glob("*.json")}
    assert {"bench", "embedded", "prove", "demo", "simulate_paper", "study_peers"} <= names


def test_docs_help_lists_every_snapshot_and_refresh_repeats() -> None:
    """``hqsym docs --help`` names every snapshot --refresh takes (the CLI keeps the list
    without importing the docs tool), and a repeated --refresh adds to the names."""
    from hqsym.cli import _parser

    parser = _parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    text = " ".join(sub.choices["docs"].format_help().split())
    for name in docs.REFRESH:
        assert re.search(rf"\b{name}\b", text), name
    args = parser.parse_args(["docs", "--refresh", "bench", "--refresh", "prove", "embedded"])
    assert args.refresh == ["bench", "prove", "embedded"]


def test_the_known_drift_is_gone() -> None:
    """Issue 21's list: the operation count, the vector agreement, the errno note, the demo's
    time, the -O2 and the -O3 ratio."""
    readme = (ROOT / "README.md").read_text()
    firmware = (ROOT / "docs/firmware.md").read_text()
    bench_doc = (ROOT / "docs/benchmarks.md").read_text()
    assert "896 operations" not in readme and "855" not in readme
    assert "282 of 290" not in firmware and "about 2 seconds" not in readme
    assert "`expf` and `expm1f` set it" not in firmware
    embedded = json.loads((ROOT / "docs/data/embedded.json").read_text())["result"]
    n = embedded["n_vectors"]
    assert f"{embedded['bit_identical_to_host_f32']}<!-- /hqsym --> of <!-- hqsym: " \
           f"embedded.n_vectors -->{n}<!-- /hqsym --> test vectors" in firmware  # fmt: skip
    demo = json.loads((ROOT / "docs/data/demo.json").read_text())["result"]
    assert (
        _span_lines(ROOT / "README.md", "demo.warm_wall_s:.1f")[0][1]
        == f"{demo['warm_wall_s']:.1f}"
    )
    ratios = json.loads((ROOT / "docs/data/bench.json").read_text())["result"]["ratios"]
    for flags in ("O2", "O3"):
        spans = _span_lines(
            ROOT / "docs/benchmarks.md", f"bench.ratios.update_vs_lee_ir_{flags}.value:.2f"
        )
        assert len(spans) >= 2
        assert {text for _, text in spans} == {
            f"{ratios[f'update_vs_lee_ir_{flags}']['value']:.2f}"
        }
    assert "where Lee vectorises" in bench_doc


def test_the_operation_counts_are_the_stamps() -> None:
    """The README's operation counts are the stamps of generated/, read independently here."""
    for stem in ("hqsym_control_law", "hqsym_diagnostics", "hqsym_plant_step"):
        text = (ROOT / "generated" / f"{stem}.c").read_text()
        count = int(re.search(r"^ \* operations: (\d+) ", text, re.M).group(1))  # type: ignore[union-attr]
        spans = _span_lines(ROOT / "README.md", f"stamp.{stem}.operations")
        assert spans and {t for _, t in spans} == {str(count)}
    # 623 before the proof's lever R (u_t/|mu|: four divisions by |mu| for a scaling, one product)
    assert docs.stamps(ROOT / "generated")["hqsym_control_law"]["operations"] == 628
    libm = docs.stamps(ROOT / "generated")["hqsym_control_law_f32"]["libm"]
    assert libm == ["sqrtf", "fabsf"]  # the law's tanh is hqsym's own, inline


def test_a_regenerated_op_count_fails_the_check_until_docs_runs(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]
                                                                ) -> None:  # fmt: skip
    root = _copy_tree(tmp_path)
    law = root / "generated" / "hqsym_control_law.c"
    now = docs.stamps(root / "generated")["hqsym_control_law"]["operations"]
    law.write_text(law.read_text().replace(f" * operations: {now} (", " * operations: 641 (", 1))
    found = docs.check(root)
    key = "stamp.hqsym_control_law.operations"
    want = {f"{path.relative_to(root)}:{n}: {key}: doc '{now}', data '641'"
            for path in docs.doc_files(root) for n, _ in _span_lines(path, key)}  # fmt: skip
    assert {w.split(":")[0] for w in want} >= {"README.md", "docs/runtime.md", "docs/benchmarks.md"}
    assert {str(m) for m in found} == want and len(want) >= 2
    assert main(["docs", "--check", "--root", str(root)]) == 1
    assert sorted(capsys.readouterr().out.splitlines()) == sorted(want)
    assert main(["docs", "--root", str(root)]) == 0
    assert docs.check(root) == []
    assert {
        t for _, t in _span_lines(root / "README.md", "stamp.hqsym_control_law.operations")
    } == {"641"}


def test_a_changed_figure_in_a_doc_is_reported(tmp_path: Path) -> None:
    root = _copy_tree(tmp_path)
    path = root / "docs" / "benchmarks.md"
    text = path.read_text()
    key = "bench.ratios.update_vs_lee_ir_O2.value:.2f"
    (n, value), *_ = _span_lines(path, key)
    edited = text.replace(f"<!-- hqsym: {key} -->{value}<!-- /hqsym -->",
                          f"<!-- hqsym: {key} -->1.80<!-- /hqsym -->", 1)  # fmt: skip
    # and a row of a generated table, by hand
    row = next(
        line for line in edited.split("\n") if line.startswith("| hqsym_update | double | -O2 |")
    )
    edited = edited.replace(row, row.replace("| double |", "| float64 |"), 1)
    path.write_text(edited)
    found = [str(m) for m in docs.check(root)]
    block_line = edited.split("\n").index(row.replace("| double |", "| float64 |")) + 1
    changed = row.replace("| double |", "| float64 |")
    assert block_line < n  # one line per mark, in the file's order
    assert found == [
        f"docs/benchmarks.md:{block_line}: block host: doc {changed!r}, data {row!r}",
        f"docs/benchmarks.md:{n}: {key}: doc '1.80', data '{value}'",
    ]
    written, problems = docs.fill(root)
    assert written == [path] and problems == [] and path.read_text() == text


def test_a_changed_json_value_is_reported(tmp_path: Path) -> None:
    root = _copy_tree(tmp_path)
    snap_path = root / "docs" / "data" / "embedded.json"
    snap = json.loads(snap_path.read_text())
    before = snap["result"]["bit_identical_to_host_f32"]
    snap["result"]["bit_identical_to_host_f32"] = before - 8
    snap_path.write_text(json.dumps(snap))
    found = docs.check(root)
    spans = [m for m in found if m.key == "embedded.bit_identical_to_host_f32"]
    assert spans and all(m.doc == str(before) and m.data == str(before - 8) for m in spans)
    assert {m.file for m in spans} >= {"README.md", "docs/firmware.md"}
    table = [m for m in found if m.key == "block embedded"]  # the table row of benchmarks.md
    assert len(table) == 1 and f"{before - 8} / {snap['result']['n_vectors']}" in table[0].data
    # a value no mark uses changes nothing
    snap["result"]["bit_identical_to_host_f32"] = before
    snap["result"]["not_in_any_doc"] = 1
    snap_path.write_text(json.dumps(snap))
    assert docs.check(root) == []


def test_a_missing_key_or_source_is_reported(tmp_path: Path) -> None:
    root = _copy_tree(tmp_path)
    (root / "docs" / "data" / "demo.json").unlink()
    path = root / "docs" / "extra.md"
    path.write_text("x <!-- hqsym: bench.ratios.no_such_ratio:.2f -->1.0<!-- /hqsym --> y\n"
                    "a `<!-- hqsym: KEY -->example<!-- /hqsym -->` in code is no mark\n"
                    "<!-- hqsym: bench.ir.update half a span\n")  # fmt: skip
    found = [str(m) for m in docs.check(root)]
    missing = "<no 'no_such_ratio' in bench.ratios.no_such_ratio>"
    assert f"docs/extra.md:1: bench.ratios.no_such_ratio:.2f: doc '1.0', data {missing!r}" in found
    assert any(f.startswith("docs/extra.md:3: span: ") and "unterminated" in f for f in found)
    assert not any("docs/extra.md:2" in f for f in found)
    assert any(f.startswith("README.md:") and "no source 'demo'" in f for f in found)
    # hqsym docs leaves what it cannot make as it is, says so and exits 1
    before = {p: p.read_text() for p in docs.doc_files(root)}
    written, problems = docs.fill(root)
    assert written == [] and all(m.missing for m in problems)
    assert {m.line for m in problems if m.file == "docs/extra.md"} == {1, 3}
    assert {p: p.read_text() for p in docs.doc_files(root)} == before
    assert main(["docs", "--root", str(root)]) == 1


def test_render_value_and_lookup() -> None:
    result = {"a": [1.5, {"b c": 1234567.0}], "e": 0.006869, "l": ["sqrtf"], "t": None}
    src = {"s": {"version": 1, "command": "hqsym x", "recorded": "t", "machine": {"cpus": 2},
                 "result": result}}  # fmt: skip
    assert docs.span_value(src, "s.a.0") == "1.5"
    assert docs.span_value(src, "s.a.1[b c]:,.0f") == "1,234,567"
    assert docs.span_value(src, "s.a.1[b c]/1e6:.2f") == "1.23"
    assert docs.span_value(src, "s.e:.1e") == "6.9e-3"
    assert docs.span_value(src, "s.e*1e3:.2f") == "6.87"
    assert docs.span_value(src, "s.l") == "`sqrtf`"
    assert docs.span_value(src, "s.command") == "hqsym x"
    assert docs.span_value(src, "s.machine.cpus") == "2"
    assert docs.span_value(src, "s.t:.2f|never") == "never"  # a NaN of the run
    assert docs.span_value(src, "s.e*1e3:.1f|never") == "6.9"
    with pytest.raises(TypeError):
        docs.span_value(src, "s.t:.2f")  # a null without its text is a problem, not "None"
    with pytest.raises(KeyError):
        docs.span_value(src, "s.a.7")
    with pytest.raises(KeyError):
        docs.span_value(src, "t.a")


def test_user_errors_exit_2_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["docs", "--check", "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no README.md and docs/" in err
    assert main(["docs", "--check", "--data", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a folder" in err
    with pytest.raises(SystemExit) as exit_:
        main(["docs", "--check", "--design", "examples/designs/blended_pd.py"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unrecognized arguments: --design" in err
    with pytest.raises(SystemExit):
        main(["docs", "--help"])
    assert "--design" not in capsys.readouterr().out  # docs takes no --design: not listed
    assert main(["docs", "--refresh", "nonsense"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--refresh nonsense: not a snapshot" in err
    root = _copy_tree(tmp_path)
    (root / "docs" / "data" / "bench.json").write_text("{not json")
    assert main(["docs", "--check", "--root", str(root)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bench.json" in err


def test_refresh_records_the_command_and_the_result(tmp_path: Path) -> None:
    """A quick snapshot made for real by ``hqsym docs --refresh``: the paper's experiment, in
    process; deterministic, so the docs still agree afterwards."""
    root = _copy_tree(tmp_path)
    path = root / "docs" / "data" / "simulate_paper.json"
    committed = json.loads(path.read_text())
    path.unlink()
    assert main(["docs", "--root", str(root), "--refresh", "simulate_paper"]) == 0
    snap = json.loads(path.read_text())
    assert snap["command"].startswith("hqsym simulate paper") and snap["wall_s"] > 0
    assert snap["recorded"] >= committed["recorded"]
    rows = snap["result"]["rows"]
    assert [r["h0"] for r in rows] == [1.0, -1.0] and all(r["jumps"] == 0 for r in rows)
    assert 7.0 < rows[0]["time_to_1cm"] < 7.7 and 0.1e-3 < rows[0]["error_final"] < 0.2e-3
    assert rows == committed["result"]["rows"]  # the same bits as the committed snapshot
    assert docs.check(root) == []


def test_a_recording_run_imports_the_package_that_records(tmp_path: Path) -> None:
    """docs --refresh runs its commands in a child Python: with another hqsym first on
    PYTHONPATH (as an editable install shared by two checkouts puts one on the path), the child
    still imports this package, the folder that holds it first on its PYTHONPATH."""
    import hqsym

    decoy = tmp_path / "other" / "hqsym"
    decoy.mkdir(parents=True)
    (decoy / "__init__.py").write_text("raise SystemExit('the other checkout')\n")
    env = docs.child_env({**os.environ, "PYTHONPATH": str(decoy.parent)})
    here = str(Path(hqsym.__file__).resolve().parents[1])
    assert env["PYTHONPATH"].split(os.pathsep) == [here, str(decoy.parent)]
    cwd = tmp_path / "scratch"
    cwd.mkdir()
    out = subprocess.run([sys.executable, "-c", "import hqsym; print(hqsym.__file__)"],
                         cwd=cwd, env=env, capture_output=True, text=True, check=True)  # fmt: skip
    assert Path(out.stdout.strip()).resolve() == Path(hqsym.__file__).resolve()
    assert docs.child_env({"PYTHONPATH": here})["PYTHONPATH"] == here  # (not twice)

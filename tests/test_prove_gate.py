"""The proof gate's parts that need no EVA run: the record of accepted admits is the generator's
current text, every admit of the committed C is accepted and no other text is, the scope and the
floors judge as documented, the adapter's entry is never silently skipped, and hq_tanh's admitted
bounds hold on all 2^32 float32 patterns.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import pytest

from hqsym.bindings.runtime import design_dir
from hqsym.cli import main
from hqsym.tools import prove
from hqsym.tools.prove import gate, record, tanh_check

ROOT = Path(__file__).resolve().parents[1]


def _sha(text: str) -> str:
    return hashlib.sha256(" ".join(text.split()).encode()).hexdigest()


def test_the_record_is_the_generators_current_text() -> None:
    """record.ADMITS (written by hqsym prove --record) equals the admits the generator's sources
    give now, and the texts found independently (by a plain regex over the generator's templates
    and the committed generated C) are exactly those: none. hq_tanh states its bounds as C (its
    tests on x and two clamps that never act) and the runtime's unit-norm test is two compares
    with exact bounds, so the proof rests on no hypothesis of the generator."""
    assert record.ADMITS == gate.generator_admits() == {}
    template = (ROOT / "hqsym" / "codegen" / "templates" / "runtime.c").read_text()
    texts = re.findall(r"/\*@ (admit [^;]*;) \*/", template)
    for path in design_dir().glob("*.c"):
        texts += re.findall(r"/\*@ (admit [^;]*;) \*/", path.read_text())
    assert texts == [], "an admit in the generated C"
    assert {_sha(t) for t in texts} == set(record.ADMITS)


def test_the_committed_c_states_no_hypothesis() -> None:
    files = sorted(design_dir().glob("*.c")) + sorted(design_dir().glob("*.h"))
    files += sorted((design_dir() / "crazyflie").glob("*.[ch]"))
    assert gate.judge_hypotheses(files, "hqsym", record.ADMITS) == []


def test_a_hypothesis_is_found_in_every_form(tmp_path: Path) -> None:
    """admit in any form, axiom and assume, in /*@ */ and //@ annotations, are hypotheses; a
    check and a loop annotation are not; an accepted text with other whitespace is accepted, one
    character changed is not, and a user's prefix maps back to hqsym's names."""
    c = tmp_path / "x.c"
    c.write_text("/*@ admit \\false; */\n//@ admit requires x > 0;\n/*@ axiomatic A { axiom a: "
                 "\\true; } */\n/*@ assume y; */\n/*@ check z: 1; */\n/*@ loop unroll 2; */\n"
                 "/*@ admit   -0x1p-4 <= y\n  <= 0x1p-4; */\n/*@ admit -0x1p-4 <= y <= 0x1p-3; */\n"
                 "/*@ admit HQ_R(1.0) - (real)BLEND_QUAT_NORM_TOL <= n <= HQ_R(1.0) + "
                 "(real)BLEND_QUAT_NORM_TOL; */\n")  # fmt: skip
    accepted = {  # a table of two accepted texts, as record.ADMITS holds them (hqsym's names)
        gate.digest("admit -0x1p-4 <= y <= 0x1p-4;"): "cell",
        gate.digest("admit HQ_R(1.0) - (real)HQSYM_QUAT_NORM_TOL <= n <= HQ_R(1.0) + "
                    "(real)HQSYM_QUAT_NORM_TOL;"): "quat",
    }  # fmt: skip
    found = gate.judge_hypotheses([c], "blend", accepted)
    assert [h.line for h in found] == [1, 2, 3, 4, 7, 9, 10]
    assert [bool(h.accepted) for h in found] == [False, False, False, False, True, False, True]
    assert found[4].accepted == "cell" and found[6].accepted == "quat"


def test_the_scope_judgement() -> None:
    """A public function reached passes; one neither reached nor excluded fails; an excluded one
    passes; a recorded one whose entries did not run is listed as not analysed; a recorded entry
    that ran and no longer reaches its function fails; a recorded function gone fails."""
    public = {"hqsym_a": "r.c", "hqsym_new": "r.c", "controllerOutOfTree": "c.c",
              "hqsym_b": "r.c", "hqsym_c": "r.c"}  # fmt: skip
    reached = {"hqsym_a": {"init/double"}}
    rec = {"hqsym_a": ["init/double"], "hqsym_b": ["api/double"], "hqsym_c": ["init/double"],
           "hqsym_gone": ["api/double"]}  # fmt: skip
    fails, missing = gate.judge_scope(public, reached, {"init/double"}, "hqsym", rec,
                                      {"api/double": "not run"})  # fmt: skip
    assert [f.text.split(" ")[0] for f in fails] == ["hqsym_c", "hqsym_new"]
    assert "not reached there now" in fails[0].text and "no entry analyses" in fails[1].text
    assert missing == ["hqsym_b (r.c): its entries api/double not run"]
    gone = gate.judge_removed(set(public), "hqsym", rec, {"r.c"}, {"hqsym_gone": "r.c"})
    assert [g.kind for g in gone] == ["removed"] and gone[0].text.startswith("hqsym_gone:")


def test_the_floors_and_a_removed_entry() -> None:
    assert gate.judge_floors({"init/double": 90.0}, {"init/double": 89.0}) == []
    low = gate.judge_floors({"init/double": 90.0}, {"init/double": 88.9, "new/double": 50.0})
    assert [f.text.split(":")[0] for f in low] == ["init/double", "new/double"]
    assert gate.judge_entries(list(record.ENTRIES)) == []
    gone = gate.judge_entries([*record.ENTRIES, "retired"])
    assert len(gone) == 1 and "entry retired" in gone[0].text


def test_the_record_covers_every_entry_and_public_function() -> None:
    """The record has a coverage for every (entry, precision) that runs, and its scope names
    every public function of the committed C that is not excluded (the full run recorded it)."""
    names = prove.entry_names()
    assert list(record.ENTRIES) == list(names)
    want = {f"{e.name}/{p}" for e in prove.ENTRIES for p in ("double", "float32")
            if not (e.adapter and p == "double")}  # fmt: skip
    assert set(record.COVERAGE) == want
    assert all(0.0 < v <= 100.0 for v in record.COVERAGE.values())
    defined: set[str] = set()
    for path in design_dir().glob("*.c"):
        defined |= set(re.findall(r"^(?!static)[A-Za-z_][\w \*]*?\b(hqsym_\w+)\(", path.read_text(),
                                  re.M))  # fmt: skip
    assert defined and defined <= set(record.SCOPE), defined - set(record.SCOPE)


def test_without_the_firmware_prove_fails_unless_skip_adapter(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """No CRAZYFLIE_FIRMWARE_DIR: exit 1 with one line saying why and what to do; with
    --skip-adapter the run goes on and the report says NOT PROVEN first."""
    from hqsym.simulation import firmware_tree

    monkeypatch.setattr(firmware_tree, "firmware_dir", lambda: None)
    monkeypatch.setattr(prove, "missing_tools", lambda misra=False: [])
    rc = main(["prove", "--precision", "float32", "--entries", "cf_update"])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1
    assert "CRAZYFLIE_FIRMWARE_DIR" in err and "--skip-adapter" in err
    if shutil.which("frama-c") is None or shutil.which("cc") is None:
        return
    js = tmp_path / "p.json"
    rc = main(["prove", "--precision", "float32", "--entries", "cf_update", "--skip-adapter",
               "--quiet", "--json", str(js)])  # fmt: skip
    out = capsys.readouterr().out
    assert "NOT PROVEN: cf_update (float32) skipped by --skip-adapter" in out
    assert out.splitlines()[-1].startswith("PASSED (partial")
    report = json.loads(js.read_text())
    assert report["entries"][0]["status"] == "skipped"
    assert any("skipped by --skip-adapter" in t for t in report["gate"]["not_proven"])


def test_ci_fails_when_prove_would_skip_the_adapter() -> None:
    text = (ROOT / ".ci" / "run").read_text()
    assert "hqsym prove --misra" in text
    assert not re.search(r"^\s*hqsym prove .*--skip-adapter", text, re.M)
    i = text.index("== proof")
    assert 'if [ -z "${CRAZYFLIE_FIRMWARE_DIR:-}" ]' in text[i : text.index("hqsym prove --misra")]


def test_the_tanh_check_counts_each_clamp_and_the_table_index() -> None:
    """tanh_check adds one counter after each never-acting clamp of hq_tanh and one for the table
    index; a file without the clamp is refused."""
    src = (design_dir() / "hqsym_control_law_f32.c").read_text()
    program, labels = tanh_check.instrumented_source(src)
    assert len(labels) == 3 and program.count("++hq_fail[") == 3
    assert "if (a != a0) { ++hq_fail[0]; }" in program
    assert "if (y != y0) { ++hq_fail[1]; }" in program
    with pytest.raises(ValueError, match="no clamp of y0"):
        tanh_check.instrumented_source(src.replace("const float y = ", "const float yy = "))


@pytest.mark.skipif(shutil.which("cc") is None, reason="cc not installed")
def test_hq_tanh_clamps_never_act_on_any_float32_pattern(tmp_path: Path) -> None:
    """All 2^32 float32 inputs through the generated hq_tanh (about 8 s of CPU): neither clamp
    acts and the table index stays in the table, for every one; the same check on a copy whose
    cell clamp is narrowed to 1/32 counts the inputs where it then acts (the check can fail)."""
    rows = tanh_check.run(design_dir() / "hqsym_control_law_f32.c")
    assert [n for _t, n in rows] == [0, 0, 0], rows
    narrowed = tmp_path / "narrowed_f32.c"
    text = (design_dir() / "hqsym_control_law_f32.c").read_text()
    clamp = "(y0 < -0x1p-4f) ? -0x1p-4f : ((y0 > 0x1p-4f) ? 0x1p-4f : y0)"
    assert clamp in text
    narrowed.write_text(text.replace(clamp, clamp.replace("0x1p-4f", "0x1p-5f")))
    counts = [n for _t, n in tanh_check.run(narrowed)]
    assert counts[0] == 0 and counts[1] > 10**7 and counts[2] == 0, counts  # measured 33,619,832

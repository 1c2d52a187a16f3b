"""MISRA C:2012 through cppcheck's addon: every violation under a deviation record, every finding of
cppcheck's own checks triaged, anything else a failure (hqsym/tools/prove/misra_records.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from hqsym.designs.design import default_design
from hqsym.tools.prove.misra import CPPCHECK, run_misra
from hqsym.tools.prove.misra_records import DEVIATIONS, TRIAGE, deviation_for

ROOT = Path(__file__).resolve().parents[1]
needs_cppcheck = pytest.mark.skipif(
    shutil.which(CPPCHECK) is None, reason="cppcheck not installed (apt-get install cppcheck)"
)


def test_one_record_per_rule_and_each_names_what_shows_it_safe() -> None:
    rules = [d.rule for d in DEVIATIONS]
    assert len(rules) == len(set(rules))
    for d in DEVIATIONS:
        assert d.category in ("required", "advisory"), d  # no mandatory rule is deviated
        assert d.rationale and d.safety and d.files
        for test in {w.rstrip(",.;)") for w in d.safety.split() if w.startswith("tests/")}:
            assert (ROOT / test).is_file(), (d.rule, test)  # the check it names exists
    for t in TRIAGE:
        assert t.verdict == "false positive" and t.reason and t.line_text


def test_the_recorded_run_is_covered_by_the_records() -> None:
    """docs/data/prove.json's MISRA counts: every rule it found has a record."""
    m = json.loads((ROOT / "docs" / "data" / "prove.json").read_text())["result"]["misra"]
    recorded = {d.rule for d in DEVIATIONS}
    assert m["by_rule"] and set(m["by_rule"]) <= recorded, set(m["by_rule"]) - recorded
    assert deviation_for("15.5", "hqsym_runtime.c", "hqsym") is not None
    assert deviation_for("15.5", "hqsym_runtime.c", "blend") is None  # the prefix is the design's
    assert deviation_for("15.1", "hqsym_runtime.c", "hqsym") is None


@needs_cppcheck
def test_the_committed_paper_design_passes(tmp_path: Path) -> None:
    r = run_misra(default_design(), ROOT / "generated")
    assert r.error == "" and r.passed, (r.undeviated, r.untriaged)
    assert r.total == sum(r.by_rule.values()) > 0
    # cppcheck's own uninitvar on law_eval's law[] is found, and triaged, not dropped
    assert any(f["check"] == "uninitvar" and f["verdict"] == "false positive"
               for f in r.findings), r.findings  # fmt: skip


@needs_cppcheck
def test_an_undeviated_violation_and_an_untriaged_finding_fail(tmp_path: Path) -> None:
    """A planted goto (rule 15.1, no record) and a planted null dereference (cppcheck's
    nullPointer, no triage) each fail the run, named by file and line."""
    gen = tmp_path / "generated"
    shutil.copytree(ROOT / "generated", gen, ignore=shutil.ignore_patterns("crazyflie"))
    src = gen / "hqsym_runtime.c"
    text = src.read_text()
    anchor = "hqsym_status_t hqsym_law_eval("
    assert text.count(anchor) == 1
    planted = (
        "int hqsym_planted_goto(int x);\nint hqsym_planted_goto(int x) {\n"
        "    if (x > 0) {\n        goto done;\n    }\n    x = -x;\ndone:\n"
        "    return x;\n}\n\nint hqsym_planted_null(void);\n"
        "int hqsym_planted_null(void) {\n    int *q = 0;\n    return *q;\n}\n\n"
    )
    src.write_text(text.replace(anchor, planted + anchor))
    r = run_misra(default_design(), gen)
    assert not r.passed
    assert any(u.startswith("hqsym_runtime.c:") and "rule 15.1" in u for u in r.undeviated), \
        r.undeviated  # fmt: skip
    assert any("nullPointer" in u for u in r.untriaged), r.untriaged

"""The state invariant update's entries assume is checked, not assumed: two real updates from
init, and one step from any state inside the boxes, land inside the boxes (Frama-C EVA, the
driver's ACSL checks; docs/runtime.md, What is proven)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from hqsym.cli import main

pytestmark = pytest.mark.skipif(
    shutil.which("frama-c") is None, reason="frama-c not installed (apt-get install frama-c-base)"
)


def test_two_steps_from_init_and_the_inductive_step_are_proven(tmp_path: Path, capsys) -> None:
    out = tmp_path / "p.json"
    main(["prove", "--entries", "update_two_steps,update", "--skip-adapter", "--json",
          str(out), "-q"])  # fmt: skip
    capsys.readouterr()
    report = json.loads(out.read_text())
    got = {(e["entry"], e["precision"]): e for e in report["entries"]}
    assert set(got) == {(n, p) for n in ("update_two_steps", "update")
                        for p in ("double", "float32")}  # fmt: skip
    for (name, precision), e in got.items():
        assert e["status"] == "ok", (name, precision, e.get("reason"))
        a = e["alarms"]
        assert a["undefined_behaviour"] == 0 and a["non_finite"] == 0, (name, precision, a)
        # every check proven: z, b1 and h after each step (two-step: the lifting memory too)
        want = 5 if name == "update_two_steps" else 3
        assert e["checks"] == {"proven": want, "unproven": 0}, (name, precision, e["checks"])
        assert not [x for x in a["list"] if x["klass"] == "check"]

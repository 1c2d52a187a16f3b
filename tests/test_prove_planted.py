"""A self-test corpus of planted bugs: each makes ``hqsym prove`` fail, and its report names it.

Each test copies the paper design's generated folder into a temporary one, applies one small
textual patch at a place found by pattern (the test asserts the pattern is there, so that it
cannot silently patch nothing), runs ``hqsym prove --generated DIR --entries ...`` on the entries
needed to catch it (double: the shortest runs) and asserts exit 1 and the report's line that names
the cause. The unpatched folder passes the same runs (``test_the_unpatched_copy_passes``), so each
failure is the patch's.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from hqsym.bindings.runtime import design_dir
from hqsym.cli import main

pytestmark = pytest.mark.skipif(
    shutil.which("frama-c") is None or shutil.which("cc") is None,
    reason="frama-c or cc not installed (apt-get install frama-c-base gcc)",
)


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each run in its own folder: the paper design's justification template, written where
    groups are unjustified (./hqsym.justified.md), never lands in the checkout."""
    monkeypatch.chdir(tmp_path)


def _copy(tmp_path: Path) -> Path:
    folder = tmp_path / "generated"
    shutil.copytree(design_dir(), folder)
    return folder


def _patch(path: Path, pattern: str, edit: Callable[[re.Match[str]], str]) -> None:
    """Replace the one match of ``pattern`` in ``path`` by ``edit(match)``; the pattern must
    match exactly once."""
    text = path.read_text()
    found = list(re.finditer(pattern, text, re.M))
    assert len(found) == 1, f"{path.name}: {pattern!r} matched {len(found)} times"
    m = found[0]
    path.write_text(text[: m.start()] + edit(m) + text[m.end() :])


def _prove(folder: Path, entries: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    rc = main(["prove", "--generated", str(folder), "--precision", "double", "--entries", entries,
               "--quiet"])  # fmt: skip
    return rc, capsys.readouterr().out


def _line(out: str, pattern: str) -> str:
    """The report's one line matching ``pattern``."""
    lines = [ln for ln in out.splitlines() if re.search(pattern, ln)]
    assert lines, f"no line matches {pattern!r} in:\n{out}"
    return lines[0]


def test_the_unpatched_copy_passes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The reference: the copy as generated passes the entries the planted bugs use most."""
    rc, out = _prove(_copy(tmp_path), "set_logic,api", capsys)
    assert rc == 0, out
    assert out.splitlines()[-1].startswith("PASSED")


def test_an_out_of_bounds_write_in_lift(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_runtime.c", r"for \(i = 0; i < 4; \+\+i\) \{\n\s+q\[i\] = -q\[i\];",
           lambda m: m.group(0).replace("i < 4", "i <= 4"))  # fmt: skip
    rc, out = _prove(folder, "update", capsys)
    assert rc == 1
    assert "mem_access" in _line(out, r"^undefined behaviour: update \(double\) .* lift:")


def test_an_integer_division_by_zero(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_runtime.c",
           r"^hqsym_status_t hqsym_reset\(hqsym_controller_t \*self\) \{\n",
           lambda m: "static int hq_planted;\n" + m.group(0) + "    if (self != NULL) {\n"
           "        hq_planted = 100 / (int)self->monitor.rejection_streak;\n    }\n")  # fmt: skip
    rc, out = _prove(folder, "set_logic", capsys)
    assert rc == 1
    assert "division_by_zero" in _line(out, r"^undefined behaviour: .* hqsym_reset:")


def test_an_unguarded_float_division(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A division by |q| - 1, which the accepted set holds 0 in: a non-finite alarm the
    justified list does not have."""
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_runtime.c", r"^    n = HQ_SQRT\(n2\);\n",
           lambda m: m.group(0) + "    out[0] = q[0] / (n - HQ_R(1.0));\n")  # fmt: skip
    rc, out = _prove(folder, "update", capsys)
    assert rc == 1
    line = _line(out, r"^unjustified: update \(double\) hqsym_runtime.c unit_quaternion:")
    assert "0 justified" in line
    assert "unit_quaternion" in (tmp_path / "hqsym.justified.md").read_text()  # the template


def test_an_out_of_bounds_read_on_a_parameter_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A read past an array in the rate clamp, which runs only when rate_max > 0: the default
    parameters' entry (update) does not reach it, update_params does."""
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_runtime.c",
           r"^static real clamp\(real x, real lim, uint32_t \*hit, uint32_t bit\) \{\n"
           r"    if \(lim > HQ_R\(0\.0\)\) \{\n",
           lambda m: "static const real hq_planted[1] = {HQ_R(0.0)};\n" + m.group(0)
           + "        x = x + hq_planted[bit];\n")  # fmt: skip
    rc, out = _prove(folder, "update,update_params", capsys)
    assert rc == 1
    line = _line(out, r"^undefined behaviour: update_params \(double\) .* clamp:")
    assert re.search(r"clamp: (index_bound|mem_access)", line), line
    assert not re.search(r"^undefined behaviour: update \(double\)", out, re.M), out


def test_an_out_of_bounds_write_in_a_function_no_controller_entry_calls(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """hqsym_struct_sizes, which only the api entry calls."""
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_runtime.c", r"^    sizes\[6\] = \(uint32_t\)sizeof\(hqsym_output_t\);\n",
           lambda m: m.group(0) + "    sizes[7] = 0u;\n")  # fmt: skip
    rc, out = _prove(folder, "api", capsys)
    assert rc == 1
    assert "mem_access" in _line(
        out, r"^undefined behaviour: api \(double\) .* hqsym_struct_sizes:"
    )


def test_an_admit_false(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``admit \\false`` in unit_quaternion would hide every alarm after it: the text gate names
    it whatever the entries run."""
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_runtime.c", r"^    inv = HQ_R\(1\.0\) / n;\n",
           lambda m: "    /*@ admit \\false; */\n" + m.group(0))  # fmt: skip
    line = (folder / "hqsym_runtime.c").read_text().split("\n").index("    /*@ admit \\false; */")
    rc, out = _prove(folder, "set_logic", capsys)
    assert rc == 1
    assert _line(out, r"^gate \(hypothesis\)").startswith(
        f"gate (hypothesis): hqsym_runtime.c:{line + 1}: /*@ admit \\false; */ is not a recorded"
    )


def test_a_former_admit_planted_back(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """hq_tanh's cell bound as the ACSL admit it once was (its text then accepted): the record
    accepts no admit now, so the gate names it."""
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_control_law.c", r"^    const double y2 = y \* y;\n",
           lambda m: "    /*@ admit -0x1p-4 <= y <= 0x1p-4; */\n" + m.group(0))  # fmt: skip
    rc, out = _prove(folder, "set_logic", capsys)
    assert rc == 1
    assert "admit -0x1p-4 <= y <= 0x1p-4;" in _line(
        out, r"^gate \(hypothesis\): hqsym_control_law.c:"
    )


def test_a_removed_entry_point(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """hqsym_real_size deleted from the runtime: the record says the api entry analysed it."""
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_runtime.c", r"^int hqsym_real_size\(void\) \{[^\n]*\}\n", lambda m: "")
    rc, out = _prove(folder, "set_logic", capsys)
    assert rc == 1
    assert "no longer defined" in _line(out, r"^gate \(removed\): hqsym_real_size:")


def test_a_coverage_drop(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """set_logic returning at once: its entry's checks still hold, its coverage falls below the
    recorded floor."""
    folder = _copy(tmp_path)
    _patch(folder / "hqsym_runtime.c",
           r"^hqsym_status_t hqsym_set_logic\(hqsym_controller_t \*self, hqsym_real h\) \{\n",
           lambda m: m.group(0) + "    if (self != NULL || h != h) {\n"
           "        return HQSYM_ERR_STATE;\n    }\n")  # fmt: skip
    rc, out = _prove(folder, "set_logic", capsys)
    assert rc == 1
    assert "below its floor" in _line(out, r"^gate \(coverage\): set_logic/double:")

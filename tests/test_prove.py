"""``hqsym prove``: the EVA drivers use the runtime's own bounds, the justified list parses, a
reduced run reports its counts, and a deliberately broken runtime is caught.

The full run (every entry, both precisions) is CI's (``.ci/run``); the runs here are the short
entries of one precision. Frama-C is ``apt-get install frama-c-base`` (``.ci/run`` installs it).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hqsym.bindings import step
from hqsym.bindings.runtime import design_dir
from hqsym.cli import main
from hqsym.designs.design import default_design
from hqsym.tools import prove

needs_frama_c = pytest.mark.skipif(
    shutil.which("frama-c") is None, reason="frama-c not installed (apt-get install frama-c-base)"
)

DOCS = Path(__file__).resolve().parents[1] / "docs" / "runtime.md"


def _header_defines() -> dict[str, float]:
    """The bounds of the generated runtime header, read independently of prove.py."""
    text = (design_dir() / "hqsym_runtime.h").read_text()
    out = {}
    for field, define in prove.BOUND_DEFINES.items():
        m = re.search(rf"#define HQSYM_{define} (\S+)", text)
        assert m, define
        out[field] = float(m.group(1))
    return out


def test_driver_bounds_equal_the_runtime_header() -> None:
    """The driver's bounds are the header's defines, never narrower, and the header's equal
    the Python mirror's (hqsym.step)."""
    header = _header_defines()
    bounds = prove.runtime_bounds(design_dir() / "hqsym_runtime.h")
    source = prove.driver_source(default_design(), bounds)
    in_driver = prove.driver_bounds(source)
    for key in ("position", "velocity", "acceleration", "jerk", "rate", "quat_norm_tol",
                "dt_max", "max_state", "max_param", "max_hold_time"):  # fmt: skip
        assert in_driver[key] == header[key], key
    assert header["position"] == step.MAX_POSITION and header["velocity"] == step.MAX_VELOCITY
    assert header["acceleration"] == step.MAX_ACCELERATION and header["jerk"] == step.MAX_JERK
    assert header["rate"] == step.MAX_RATE and header["dt_max"] == step.DT_MAX
    assert header["quat_norm_tol"] == step.QUAT_NORM_TOL
    # the accepted set of the driver: dt from the smallest positive value to DT_MAX, the
    # quaternion components over [-(1 + tol), 1 + tol]
    assert "*dt = RANGE(POS_MIN, B_DT);" in source
    assert "prv_within4(sp->qd, B_QUAT);" in source and "prv_within4(ms->q, B_QUAT);" in source


def test_a_missing_bound_is_an_error(tmp_path: Path) -> None:
    text = (design_dir() / "hqsym_runtime.h").read_text()
    bad = tmp_path / "hqsym_runtime.h"
    bad.write_text(text.replace("#define HQSYM_MAX_JERK", "#define HQSYM_MAX_JERK_GONE"))
    with pytest.raises(prove.ProveError, match="MAX_JERK"):
        prove.runtime_bounds(bad)


def test_the_justified_list_parses() -> None:
    """docs/runtime.md's list is machine-readable (empty for the paper's design since levers K
    and U): known entries, positive counts, a cause each explained in the causes table."""
    text = DOCS.read_text()
    assert "```prove-justified\n" in text, "docs/runtime.md has no prove-justified block"
    rows = prove.parse_justified(text)
    for r in rows:
        assert r.entry in prove.entry_names() and r.count > 0, r
        for cause in r.cause.split(","):
            assert f"| {cause} |" in text, f"cause {cause} is not explained"
    with pytest.raises(prove.ProveError, match="row 1"):
        prove.parse_justified("```prove-justified\nupdate double x.c\n```\n")


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                 monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    assert main(["prove", "--entries", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--entries nope" in err
    monkeypatch.setenv("PATH", str(tmp_path))  # no frama-c
    assert main(["prove", "--precision", "double"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "frama-c" in err and "apt-get install" in err


def test_progress_starts_before_the_first_frama_c_process(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``hqsym prove`` (stderr not a terminal) says what it does before Frama-C's first process
    starts: the runner is replaced by one that records stderr so far and stops the run (no
    frama-c needed); ``--quiet`` leaves only the error line."""
    from hqsym.tools.prove import frama_c

    seen: list[tuple[list[str], str]] = []

    def runner(args: list[str], log: Path, timeout: float = 0.0) -> int:
        seen.append((capsys.readouterr().err.splitlines(), args[-1]))
        raise prove.ProveError("stopped by the test")

    monkeypatch.setattr(frama_c, "_frama_c", runner)
    monkeypatch.setattr(prove, "missing_tools", lambda misra=False: [])
    for quiet in (False, True):
        seen.clear()
        rc = main(["prove", "--precision", "double", "--entries", "init,update_any",
                   *(["--quiet"] if quiet else [])])  # fmt: skip
        err = capsys.readouterr().err
        assert rc == 2 and err == "hqsym prove: error: stopped by the test\n"
        assert len(seen) == 1 and seen[0][1].endswith("functions.json")  # the pre-pass's
        before = seen[0][0]
        if quiet:
            assert before == []
        else:  # one plain line: the pre-pass of the one precision asked for, with its time
            assert [re.sub(r" \[\d+\.\d s\]$", "", ln) for ln in before] == [
                "hqsym prove: public functions (cc, nm)",
                "hqsym prove: preprocessing double",
            ]


def test_progress_of_the_runs_counts_every_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """The EVA phase says how many runs and how many at a time, then one line per run as it ends,
    counted to the total (the runs replaced by stubs)."""
    from hqsym.tools.prove import frama_c

    def stub(s: object, entry: prove.Entry, precision: str, functions: object) -> object:
        return prove.EntryResult(entry.name, precision, entry.mode, entry.inputs, seconds=2.4,
                                 status="skipped" if entry.adapter else "ok")  # fmt: skip

    monkeypatch.setattr(frama_c, "_run_entry", stub)
    lines: list[str] = []
    todo = [(e, p) for p in ("double", "float32") for e in prove.ENTRIES
            if e.name in ("init", "update", "cf_update")]  # fmt: skip
    results = frama_c.run_entries(None, todo, {}, 2, lines.append)  # type: ignore[arg-type]
    assert sorted(results) == sorted((e.name, p) for e, p in todo)
    assert lines[0] == "EVA: 6 runs, 2 at a time (the longest first)"
    assert sorted(int(ln.split()[1].split("/")[0]) for ln in lines[1:]) == [1, 2, 3, 4, 5, 6]
    assert all(re.fullmatch(r"EVA [1-6]/6: \w+ \((double|float32)\) (2 s|skipped)", ln)
               for ln in lines[1:])  # fmt: skip
    assert sum(ln.endswith("skipped") for ln in lines) == 2


@needs_frama_c
def test_prove_json_reports_the_counts(tmp_path: Path) -> None:
    """A reduced run (two ub entries, double): no undefined behaviour, the checks proven,
    coverage with every unreached statement explained."""
    out = tmp_path / "prove.json"
    rc = main(["prove", "--precision", "double", "--entries", "init,set_logic", "--json",
               str(out)])  # fmt: skip
    report = json.loads(out.read_text())
    assert rc == 0 and report["passed"], report["totals"]
    assert [e["entry"] for e in report["entries"]] == ["init", "set_logic"]
    for e in report["entries"]:
        assert e["status"] == "ok" and e["alarms"]["undefined_behaviour"] == 0
        assert e["checks"]["proven"] >= 1 and e["checks"]["unproven"] == 0
        assert "-warn-special-float" in e["eva_options"]
        assert e["eva_options"][e["eva_options"].index("-warn-special-float") + 1] == "none"
        assert 50.0 < e["coverage"]["percent"] <= 100.0
        assert all(u["reason"] for u in e["coverage"]["unreached"])
        assert e["seconds"] > 0
    assert report["bounds"]["position"] == step.MAX_POSITION


@needs_frama_c
def test_a_broken_runtime_is_caught(tmp_path: Path) -> None:
    """Self-test: a copy of the runtime whose set_logic reads an uninitialised variable is
    reported (undefined behaviour), and the run fails."""
    folder = tmp_path / "generated"
    shutil.copytree(design_dir(), folder, ignore=shutil.ignore_patterns("crazyflie"))
    runtime = folder / "hqsym_runtime.c"
    text = runtime.read_text()
    head = re.search(r"hqsym_status_t hqsym_set_logic\([^)]*\)\s*\{\n", text)
    assert head, "hqsym_set_logic not found in the runtime"
    broken = (
        "    int hq_broken[1];\n    if (hq_broken[0] == 1) {\n        return HQSYM_OK;\n    }\n"
    )
    runtime.write_text(text[: head.end()] + broken + text[head.end() :])
    report = prove.prove(default_design(), ("double",), ["set_logic"], folder=folder,
                         misra=False, justified=[])  # fmt: skip
    (entry,) = report.entries
    assert entry.status == "ok", entry.reason
    assert entry.undefined_behaviour >= 1 and not report.passed
    assert any(a.kind == "initialization" and a.function == "hqsym_set_logic"
               for a in entry.alarms), entry.alarms  # fmt: skip


def test_the_generators_admits_are_hypotheses_and_no_other(tmp_path: Path) -> None:
    """A hypothesis EVA met at the place of an accepted admit (the text gate's, by file and
    line) is reported as a hypothesis; one anywhere else, even in hq_tanh, is an unproven check
    (the run fails): no assumption enters the proof unannounced."""
    csv = tmp_path / "alarms.csv"
    rows = [
        "directory\tfile\tline\tfunction\tproperty kind\tstatus\tproperty",
        ".\thqsym_control_law.c\t212\thq_tanh\tuser hypothesis\tConsidered valid\t-0x1p-4 <= y",
        ".\thqsym_jump_test_f32.c\t90\thq_tanh_0\tuser hypothesis\tConsidered valid\ty <= 1",
        ".\thqsym_runtime.c\t126\tunit_quaternion\tuser hypothesis\tConsidered valid\tn <= 1.1",
        ".\thqsym_runtime.c\t180\tproject\tuser hypothesis\tConsidered valid\tx > 0",
        ".\thqsym_control_law.c\t300\thq_tanh\tuser hypothesis\tDead\tx < 1",
        ".\thqsym_control_law.c\t214\thq_tanh\tuser hypothesis\tConsidered valid\t\\false",
    ]
    csv.write_text("\n".join(rows) + "\n")
    accepted = frozenset({("hqsym_control_law.c", 212), ("hqsym_jump_test_f32.c", 90),
                          ("hqsym_runtime.c", 126)})  # fmt: skip
    alarms, proven, hypotheses = prove._csv_alarms(csv, "prove_driver.c", "finite", accepted)
    assert [h.function for h in hypotheses] == ["hq_tanh", "hq_tanh_0", "unit_quaternion"]
    assert [(a.function, a.klass) for a in alarms] == [("project", "check"), ("hq_tanh", "check")]
    assert proven == 0


def test_the_generated_c_states_no_admit() -> None:
    """No file of generated/ states an ACSL admit: hq_tanh's bounds are C (tests on x, two clamps
    that never act: tanh_check), and the runtime's unit-norm test is two compares with exact
    bounds (tests/test_quat_band.py); hq_tanh's files hold the clamps."""
    for path in sorted(design_dir().glob("*.c")) + sorted(design_dir().glob("crazyflie/*.c")):
        text = path.read_text()
        assert re.findall(r"/\*@ admit ([^;]*); \*/", text) == [], path.name
        if path.name == "hqsym_runtime.c":
            assert "HQ_QUAT_LO" in text
        if "static inline" in text and "hq_tanh(" in text:
            assert "? 0x1.2p-1" in text and "(y0 < -0x1p-4" in text, path.name


def test_the_retuned_box_is_inside_the_rules_and_holds_the_tuned_gains() -> None:
    """update_retuned's box: each parameter within a factor RETUNE_FACTOR of its default and
    inside its rule's interval, written into its driver; the Crazyflie's tuned gains
    (hqsym/tuned/crazyflie.toml) are inside it, so the proof covers the gains that fly."""
    import tomllib

    d = default_design()
    defaults = d.default_params()
    rules = {n: (lo, hi) for n, lo, hi in prove._param_box(d)}
    box = {n: (lo, hi) for n, lo, hi in prove.retuned_box(d)}
    assert set(box) == set(d.param_names)
    f = prove.RETUNE_FACTOR
    for name, (lo, hi) in box.items():
        value, (rlo, rhi) = float(getattr(defaults, name)), rules[name]
        assert lo == max(rlo, value / f)
        if rhi is None:  # delta: below 1
            assert hi is None or hi == value * f < 1.0
        else:
            assert hi == min(rhi, value * f)
    source = prove.driver_source(d, prove.runtime_bounds(design_dir() / "hqsym_runtime.h"))
    body = source[source.index("void prove_update_retuned(void)") :]
    body = body[: body.index("\n}\n")]
    for name, (lo, hi) in box.items():
        upper = "BELOW_ONE" if hi is None else repr(hi)
        assert f"prm.{name} = RANGE({lo!r}, {upper});" in body, name
    tuned = tomllib.loads(
        (Path(__file__).resolve().parents[1] / "hqsym" / "tuned" / "crazyflie.toml").read_text()
    )
    for name, value in tuned.items():
        if isinstance(value, dict):  # [rate_loop]: the adapter's, not a law parameter
            continue
        lo, hi = box[name]
        assert lo <= value and (value < 1.0 if hi is None else value <= hi), (name, value)


@needs_frama_c
def test_a_users_design_is_analysed_in_float32(tmp_path: Path) -> None:
    """A design with its own prefix: the float32 runtime is selected by its own switch
    (``BLEND_FLOAT32``, not ``HQSYM_FLOAT32``), so EVA finds every function it calls."""
    design = Path(__file__).resolve().parents[1] / "examples" / "designs" / "blended_pd.py"
    out = tmp_path / "prove.json"
    rc = main(["prove", "--design", str(design), "--precision", "float32", "--entries",
               "params_valid,set_logic", "--quiet", "--json", str(out)])  # fmt: skip
    report = json.loads(out.read_text())
    assert rc == 0 and report["passed"], report["entries"]
    assert [e["status"] for e in report["entries"]] == ["ok", "ok"]
    assert all(e["coverage"]["reached"] > 0 for e in report["entries"])


@needs_frama_c
def test_a_users_generated_folder_and_its_adapter_are_found(tmp_path: Path) -> None:
    """`prove --design D --generated DIR`: the design's folder wherever `generate --out` put it,
    its adapter in DIR/crazyflie; without the adapter the skip reason says how to point at one;
    a folder without the design's runtime is a one-line error (exit 2)."""
    design = Path(__file__).resolve().parents[1] / "examples" / "designs" / "blended_pd.py"
    out = tmp_path / "my_controller"
    assert main(["generate", "--design", str(design), "--out", str(out), "--no-verify",
                 "-q"]) == 0  # fmt: skip
    js = tmp_path / "prove.json"
    args = ["prove", "--design", str(design), "--generated", str(out), "--precision", "float32",
            "--entries", "params_valid,cf_update", "--quiet", "--json", str(js)]  # fmt: skip
    from hqsym.tools import firmware

    if firmware.firmware_dir() is not None:  # no adapter there: the run fails and says how
        assert main(args) == 1
        cf = next(e for e in json.loads(js.read_text())["entries"] if e["entry"] == "cf_update")
        assert cf["status"] == "error" and "--generated" in cf["reason"], cf
    # with --skip-adapter: skipped, the reason says how to point at one (without the firmware,
    # that first), and the report's NOT PROVEN says so
    rc = main([*args, "--skip-adapter"])
    report = json.loads(js.read_text())
    cf = next(e for e in report["entries"] if e["entry"] == "cf_update")
    want = "--generated" if firmware.firmware_dir() is not None else "CRAZYFLIE_FIRMWARE_DIR"
    assert cf["status"] == "skipped" and want in cf["reason"], cf
    assert cf["reason"].startswith("skipped by --skip-adapter")
    assert any(t.startswith("cf_update (float32) skipped") for t in report["gate"]["not_proven"])
    assert report["entries"][0]["status"] == "ok"
    assert rc == 0 and report["passed"]
    proc = subprocess.run([sys.executable, "-m", "hqsym.cli", "prove", "--design", str(design),
                           "--generated", str(tmp_path / "nowhere")],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "blend_runtime.h" in proc.stderr


@needs_frama_c
def test_a_users_design_gets_its_justification_template(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """blended_pd's float32 update_retuned (its gains within a factor 30 of its defaults) has
    non-finite alarms no list justifies (its update has none since levers K and U of
    docs/runtime.md). prove fails, writes the template where --justified says, with a TODO row for
    each unjustified group (the JSON's, counted independently from the alarm list), and says so
    in its last lines; a TODO row justifies nothing, a row with a cause does."""
    design = Path(__file__).resolve().parents[1] / "examples" / "designs" / "blended_pd.py"
    tpl = tmp_path / "blend.justified.md"
    js = tmp_path / "prove.json"
    rc = main(["prove", "--design", str(design), "--precision", "float32",
               "--entries", "update_retuned", "--justified", str(tpl), "--quiet",
               "--json", str(js)])  # fmt: skip
    out = capsys.readouterr().out
    report = json.loads(js.read_text())
    assert rc == 1 and not report["passed"]
    assert report["justified"]["template"] == str(tpl) and tpl.is_file()
    assert f"justification template: {tpl}" in "\n".join(out.splitlines()[-2:])
    groups: dict[tuple[str, str, str, str], int] = {}
    for e in report["entries"]:
        for a in e["alarms"]["list"]:
            if a["klass"] == "non-finite":
                key = (e["entry"], e["precision"], a["file"], a["function"])
                groups[key] = groups.get(key, 0) + 1
    assert groups, "blended_pd's update_retuned has no non-finite alarm any more"
    unjust = {(u["entry"], u["precision"], u["file"], u["function"]): u["alarms"]
              for u in report["justified"]["unjustified"]}  # fmt: skip
    assert unjust == groups
    rows = prove.parse_justified(tpl.read_text())
    assert {(r.entry, r.precision, r.file, r.function): r.count for r in rows} == groups
    assert all(r.cause == "TODO" for r in rows)
    text = tpl.read_text()
    assert all(f"`{k[3]}`" in text for k in groups) and "What to change" in text
    results = [prove.EntryResult(e["entry"], e["precision"], e["mode"], e["inputs"],
                                 alarms=[prove.Alarm(**a) for a in e["alarms"]["list"]])
               for e in report["entries"]]  # fmt: skip
    assert len(prove._judge(results, rows, "blend")[0]) == len(groups)
    given = [prove.Justified(r.entry, r.precision, r.file, r.function, r.count, "G") for r in rows]
    assert prove._judge(results, given, "blend")[0] == []


@needs_frama_c
def test_a_users_design_records_its_floors_and_is_judged_against_them(tmp_path: Path) -> None:
    """`prove --record` for a user's design writes ``<stem>.prove-floors.json`` beside it (its
    digest, each entry's coverage); the next run of the same design applies the floors (no NOT
    PROVEN for them), fails when an entry's coverage falls below its floor, and says to record
    again when the file is another version's; a file that is not one is a one-line error."""
    src = Path(__file__).resolve().parents[1] / "examples" / "designs" / "blended_pd.py"
    design_file = tmp_path / "blended_pd.py"
    shutil.copy(src, design_file)
    from hqsym.designs.design import load_design

    design = load_design(design_file)
    gen = tmp_path / "gen"
    assert main(["generate", "--design", str(design_file), "--out", str(gen), "--no-verify",
                 "-q"]) == 0  # fmt: skip
    run = dict(precisions=["float32"], entries=["params_valid", "set_logic"], misra=False,
               folder=gen, skip_adapter=True)  # fmt: skip
    before = prove.prove(design, **run)  # type: ignore[arg-type]
    assert before.passed and any(t.startswith("coverage floors: none recorded")
                                 for t in before.not_proven)  # fmt: skip
    recorded = prove.prove(design, record=True, **run)  # type: ignore[arg-type]
    floors = tmp_path / "blended_pd.prove-floors.json"
    assert recorded.passed and recorded.recorded_to == str(floors) and floors.is_file()
    data = json.loads(floors.read_text())
    assert data["coverage"] == {f"{e.entry}/{e.precision}": round(e.coverage, 1)
                                for e in recorded.entries}  # fmt: skip
    after = prove.prove(design, **run)  # type: ignore[arg-type]
    assert after.passed and str(floors) in after.floors
    assert not any(t.startswith("coverage floors") for t in after.not_proven)
    data["coverage"]["set_logic/float32"] += 5.0  # a drop of 5 points against the record
    floors.write_text(json.dumps(data))
    low = prove.prove(design, **run)  # type: ignore[arg-type]
    assert not low.passed and [f.text.split(":")[0] for f in low.gate] == ["set_logic/float32"]
    data["design"] = "0" * 64  # another version of the design
    floors.write_text(json.dumps(data))
    other = prove.prove(design, **run)  # type: ignore[arg-type]
    assert any("another version of the design" in t for t in other.not_proven)
    floors.write_text("{not json")
    with pytest.raises(prove.ProveError, match="not a floors file"):
        prove.prove(design, **run)  # type: ignore[arg-type]

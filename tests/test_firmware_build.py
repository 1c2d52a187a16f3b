"""The real firmware build of a design's Crazyflie app (``make`` in the app folder, ``hqsym firmware
build``; docs/firmware.md, section Building the firmware).

* Fast, with ``make`` only: the app Makefile's default goal is the firmware build, ``make sources``
  copies without a firmware tree and again only what is stale, a moved folder says in one line
  that HQSYM_GENERATED_DIR is not set, ``build_info.json`` is copied only for a firmware tree that
  is not a git repository; the size-report parser on a captured report; the CLI's one-line
  errors; the whole ``hqsym firmware build`` against a stand-in firmware tree whose make prints a
  size report.
* Long (about a minute on 2 cores; ``.ci/run`` runs it): ``make`` in the rendered app folder
  builds the real ``cf2.elf`` from ``CRAZYFLIE_FIRMWARE_DIR`` with no warning from hqsym's files.
  It skips, saying so, without the firmware or arm-none-eabi-gcc.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import textwrap
from pathlib import Path

import pytest

from hqsym.cli import main
from hqsym.tools import firmware_build as fwb
from tests.helpers import one_line_exit_2

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
MAKE = shutil.which("make")
needs_make = pytest.mark.skipif(MAKE is None, reason="make not installed")

REPORT = (
    "Build for the cf2 platform!\n"
    "\x1b[1;31mProduction build 2026.08+2 (2a18fc299d7b)\x1b[m\n"
    "Version extracted from build info file\n"
    "Flash |  308840/1032192 (30%),  723352 free | text: 299988, data: 8852, ccmdata: 0\n"
    "RAM   |   94584/131072  (72%),   36488 free | bss: 85732, data: 8852\n"
    "CCM   |   64984/65536   (99%),     552 free | ccmbss: 64984, ccmdata: 0\n"
)
"""The end of the firmware's own build output (the example app, at the shared commit)."""


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("CRAZYFLIE_FIRMWARE_DIR", "HQSYM_GENERATED_DIR", "MAKEFLAGS")}  # fmt: skip
    env.update(extra)
    return env


def _make(app: Path, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["make", "-C", str(app), *args], capture_output=True, text=True,
                          env=_env(**env))  # fmt: skip


FAKE_OOT_MK = """\
# a stand-in for the firmware's tools/make/oot.mk: checks what the real one needs, writes
# build/cf2.elf and prints a size report (the app with hqsym's sources is 1,500 B larger)
OOT ?= $(PWD)
all:
\t@test -f $(OOT)/build/build_info.json || { echo "no build_info.json" >&2; exit 1; }
\t@printf elf > $(OOT)/build/cf2.elf
\t@if [ -n "$(FAKE_FAIL)" ]; then echo "$(OOT)/src/x.c:3:1: error: boom"; exit 1; fi
\t@if [ -n "$(FAKE_WARN)" ]; then \\
\t  echo "$(OOT)/src/controller_hqsym.c:10:5: warning: unused variable 'x' [-Wunused-variable]"; fi
\t@if ls $(OOT)/src/controller_*.c >/dev/null 2>&1; then f=310340; r=95352; else \\
\t  f=308840; r=94584; fi; \\
\t  echo "Flash |  $$f/1032192 (30%),  1 free | text: 1, data: 8852, ccmdata: 0"; \\
\t  echo "RAM   |   $$r/131072  (72%),   1 free | bss: 1, data: 8852"; \\
\t  echo "CCM   |   64984/65536   (99%),     552 free | ccmbss: 64984, ccmdata: 0"
"""


@pytest.fixture
def fake_fw(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A stand-in firmware tree (the marker, make files, the example app, the build info
    example) and stand-ins for the cross tools on PATH; the cache in ``tmp_path``."""
    fw = tmp_path / "fw"
    (fw / "src/modules/interface").mkdir(parents=True)
    (fw / "src/modules/interface/stabilizer_types.h").write_text("/* marker */\n")
    (fw / "tools/make").mkdir(parents=True)
    (fw / "tools/make/oot.mk").write_text(FAKE_OOT_MK)
    (fw / "Makefile").write_text("all:\n")
    (fw / "build_info.json.example").write_text('{"tag": "fake"}\n')
    ex = fw / fwb.EXAMPLE
    (ex / "src").mkdir(parents=True)
    (ex / "Makefile").write_text("CRAZYFLIE_BASE := ../..\nOOT_CONFIG := $(PWD)/app-config\n"
                                 "include $(CRAZYFLIE_BASE)/tools/make/oot.mk\n")  # fmt: skip
    (ex / "src" / "out_of_tree_controller.c").write_text("int x;\n")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-size"):
        path = bin_dir / tool
        path.write_text(f"#!/bin/sh\necho '{tool} (stand-in) 0'\n")
        path.chmod(path.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("HQSYM_BUILD_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CRAZYFLIE_FIRMWARE_DIR", str(fw))
    monkeypatch.delenv("MAKEFLAGS", raising=False)
    return fw


@pytest.fixture
def gen(tmp_path: Path) -> Path:
    """A copy of the committed generated/ (the paper's design and its app folder)."""
    out = tmp_path / "gen"
    shutil.copytree(GEN, out)
    return out


# ---------------------------------------------------------------- the app Makefile --------


@needs_make
def test_the_default_goal_is_the_firmware_build(gen: Path, fake_fw: Path) -> None:
    """`make` with no goal copies the design's C, the build info, then runs the firmware's
    `all`; without a firmware tree it says so (it is not `make sources`)."""
    app = gen / "crazyflie" / "app_hqsym"
    assert ".DEFAULT_GOAL := all" in (app / "Makefile").read_text()
    proc = _make(app)
    assert proc.returncode == 2 and "set CRAZYFLIE_FIRMWARE_DIR" in proc.stderr, proc.stderr
    assert not (app / "src" / "controller_hqsym.c").exists()
    proc = _make(app, f"CRAZYFLIE_FIRMWARE_DIR={fake_fw}")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (app / "src" / "controller_hqsym.c").is_file()
    assert (app / "src" / "hqsym" / "hqsym_control_law_f32.c").is_file()
    assert (app / "build" / "cf2.elf").is_file()
    assert "is not a git repository: copied its build_info.json.example" in proc.stdout
    assert json.loads((app / "build" / "build_info.json").read_text()) == {"tag": "fake"}
    assert fwb.parse_size_report(proc.stdout).flash == 310340
    proc = _make(app, f"CRAZYFLIE_FIRMWARE_DIR={fake_fw}", "FAKE_FAIL=1")
    assert proc.returncode != 0 and "error: boom" in proc.stdout
    proc = _make(app, "CRAZYFLIE_FIRMWARE_DIR=" + str(gen))
    assert proc.returncode == 2 and "is not a crazyflie-firmware checkout" in proc.stderr


@needs_make
def test_build_info_is_left_alone_when_present_or_for_a_git_firmware(
    gen: Path, fake_fw: Path
) -> None:
    app = gen / "crazyflie" / "app_hqsym"
    (app / "build").mkdir()
    (app / "build" / "build_info.json").write_text('{"tag": "mine"}\n')
    proc = _make(app, f"CRAZYFLIE_FIRMWARE_DIR={fake_fw}")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert json.loads((app / "build" / "build_info.json").read_text()) == {"tag": "mine"}
    if shutil.which("git") is None:
        pytest.skip("git not installed: the git-checkout case is not tested")
    (app / "build" / "build_info.json").unlink()
    subprocess.run(["git", "init", "-q", str(fake_fw)], check=True)
    proc = _make(app, f"CRAZYFLIE_FIRMWARE_DIR={fake_fw}")
    # a git checkout: the firmware's version step asks git; nothing copied (the stand-in's make
    # then fails for want of the file, which the real one does not need)
    assert "build_info.json.example" not in proc.stdout
    assert not (app / "build" / "build_info.json").exists()


@needs_make
def test_make_sources_copies_without_a_firmware_tree_and_only_what_is_stale(gen: Path) -> None:
    app = gen / "crazyflie" / "app_hqsym"
    proc = _make(app, "sources")
    assert proc.returncode == 0, proc.stderr
    copies = sorted(p.relative_to(app / "src").as_posix() for p in (app / "src").rglob("*.[ch]")
                    if not p.name.endswith("_app.c"))  # fmt: skip
    assert len(copies) == 9, copies
    proc = _make(app, "sources")
    assert proc.returncode == 0 and "cp " not in proc.stdout, proc.stdout
    law = gen / "hqsym_control_law_f32.c"
    os.utime(law, (law.stat().st_atime, (app / "src/hqsym/hqsym_control_law_f32.c").stat()
                   .st_mtime + 10))  # fmt: skip
    proc = _make(app, "sources")
    assert proc.returncode == 0
    assert [ln for ln in proc.stdout.splitlines() if ln.startswith("cp ")] == [
        f"cp {law} {app}/src/hqsym/hqsym_control_law_f32.c"]  # fmt: skip


@needs_make
def test_a_moved_app_folder_says_hqsym_generated_dir_is_not_set(gen: Path, tmp_path: Path) -> None:
    moved = tmp_path / "my_repo" / "firmware" / "app_hqsym"
    shutil.copytree(gen / "crazyflie" / "app_hqsym", moved)
    for goal in ("sources", ""):
        proc = _make(moved, *([goal] if goal else []), "CRAZYFLIE_FIRMWARE_DIR=/nonexistent")
        if not goal:  # the firmware check comes first for the firmware build
            assert proc.returncode == 2 and "not a crazyflie-firmware checkout" in proc.stderr
            continue
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr
        assert "HQSYM_GENERATED_DIR is not set" in lines[0]
        assert f"{tmp_path / 'my_repo'}" in lines[0] and "hqsym_crazyflie.h" in lines[0]
    proc = _make(moved, "sources", HQSYM_GENERATED_DIR="/nowhere")
    assert proc.returncode == 2 and "HQSYM_GENERATED_DIR=/nowhere does not hold" in proc.stderr
    proc = _make(moved, "sources", HQSYM_GENERATED_DIR=str(gen))
    assert proc.returncode == 0, proc.stderr
    assert (moved / "src" / "hqsym" / "hqsym_runtime.c").read_bytes() == (
        gen / "hqsym_runtime.c").read_bytes()  # fmt: skip


# ---------------------------------------------------------------- the size report ---------


def test_the_size_report_parser_reads_the_firmwares_lines() -> None:
    sizes = fwb.parse_size_report("  CC  x.o\n" + REPORT)
    assert (sizes.flash, sizes.ram, sizes.ccm) == (308840, 94584, 64984)
    assert (sizes.flash_total, sizes.ram_total, sizes.ccm_total) == (1032192, 131072, 65536)
    assert sizes.sections == {"text": 299988, "data": 8852, "ccmdata": 0, "bss": 85732,
                              "ccmbss": 64984}  # fmt: skip
    assert sizes.flash == sizes.sections["text"] + sizes.sections["data"]
    with pytest.raises(fwb.FirmwareBuildError, match="CCM"):
        fwb.parse_size_report(REPORT.rsplit("CCM", 1)[0])


def test_diagnostics_are_counted_only_in_the_apps_files(tmp_path: Path) -> None:
    app = tmp_path / "app"
    log = textwrap.dedent(f"""\
        {app}/src/hqsym/hqsym_runtime.c:12:7: warning: unused variable 'y' [-Wunused-variable]
        /fw/src/modules/src/stabilizer.c:3:1: warning: not ours
        In file included from {app}/src/controller_hqsym.c:4:
        /fw/src/modules/interface/log.h:9:2: warning: a firmware header's
        {app}/src/controller_hqsym.c:40: error: oops
        """)  # fmt: skip
    assert fwb.diagnostics_in(log, app) == [
        "src/hqsym/hqsym_runtime.c:12: warning: unused variable 'y' [-Wunused-variable]",
        "src/controller_hqsym.c:40: error: oops",
    ]


# ---------------------------------------------------------------- hqsym firmware build ----


def test_firmware_build_errors_are_one_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv("CRAZYFLIE_FIRMWARE_DIR", raising=False)
    one_line_exit_2(capsys, ["firmware", "build"], "CRAZYFLIE_FIRMWARE_DIR is not set")
    monkeypatch.setenv("CRAZYFLIE_FIRMWARE_DIR", str(tmp_path))
    one_line_exit_2(capsys, ["firmware", "build"], f"{tmp_path} is not a crazyflie-firmware")
    one_line_exit_2(capsys, ["firmware"], "required")
    one_line_exit_2(capsys, ["firmware", "build", "--crazyflie-config", "nope.toml"],
                    "--crazyflie-config nope.toml: no such file")  # fmt: skip
    one_line_exit_2(capsys, ["firmware", "build", "--json", str(tmp_path / "no" / "x.json")],
                    "--json")  # fmt: skip


def test_firmware_build_missing_tools_out_in_the_tree_and_a_failed_build(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, fake_fw: Path,
    tmp_path: Path,
) -> None:  # fmt: skip
    if MAKE is None:
        pytest.skip("make not installed")
    with monkeypatch.context() as m:
        m.setattr(fwb, "missing_tools", lambda: ["arm-none-eabi-gcc"])
        one_line_exit_2(capsys, ["firmware", "build"], "arm-none-eabi-gcc not found",
                        "apt-get install")  # fmt: skip
    one_line_exit_2(capsys, ["firmware", "build", "--out", str(fake_fw / "out")],
                    "inside the firmware tree")  # fmt: skip
    monkeypatch.setenv("FAKE_FAIL", "1")
    line = one_line_exit_2(capsys, ["firmware", "build", "--quiet", "--out", str(tmp_path / "o")],
                           "building the hqsym app failed (make exit 2)", "error: boom",
                           "the log: ")  # fmt: skip
    log = Path(line.rsplit("the log: ", 1)[1])
    assert log.is_file() and "error: boom" in log.read_text()


def test_firmware_build_reports_both_images_and_the_difference(
    capsys: pytest.CaptureFixture[str], fake_fw: Path, tmp_path: Path
) -> None:
    if MAKE is None:
        pytest.skip("make not installed")
    out = tmp_path / "o"
    rc = main(["firmware", "build", "--out", str(out), "--json", str(tmp_path / "fw.json")])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    progress = captured.err.splitlines()
    assert all(ln.startswith("hqsym firmware build: ") for ln in progress), progress
    assert any("rendering design 'hqsym'" in ln for ln in progress)
    data = json.loads((tmp_path / "fw.json").read_text())
    assert data["passed"] and data["added"] == {"flash": 1500, "ram": 768, "ccm": 0}
    assert data["hqsym"]["sizes"]["flash"] == 310340 and data["example"]["sizes"]["flash"] == 308840
    assert data["hqsym"]["warnings"] == [] and not data["example"]["cached"]
    assert Path(data["hqsym"]["elf"]) == out / "crazyflie/app_hqsym/build/cf2.elf"
    assert "hqsym adds" in captured.out and "1,500" in captured.out
    assert "targets: flash added <= 24,576 B (met), RAM added <= 1,024 B (met)" in captured.out
    # a second design in the same run reuses the example's build; a warning fails the report
    os.environ["FAKE_WARN"] = "1"
    try:
        rc = main(["firmware", "build", "--out", str(out), "--json", str(tmp_path / "fw.json")])
    finally:
        del os.environ["FAKE_WARN"]
    captured = capsys.readouterr()
    data = json.loads((tmp_path / "fw.json").read_text())
    assert rc == 1 and data["example"]["cached"] and not data["passed"]
    assert data["hqsym"]["warnings"] == [
        "src/controller_hqsym.c:10: warning: unused variable 'x' [-Wunused-variable]"
    ]
    assert captured.err.splitlines()[-1].startswith("hqsym firmware build: 1 warning(s) from")


def test_firmware_build_without_out_removes_its_scratch_unless_keep(
    capsys: pytest.CaptureFixture[str], fake_fw: Path, tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    if MAKE is None:
        pytest.skip("make not installed")
    monkeypatch.setenv("TMPDIR", str(tmp_path / "t"))
    (tmp_path / "t").mkdir()
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)
    assert main(["firmware", "build", "-q"]) == 0
    assert "scratch folder is removed" in capsys.readouterr().out
    assert list((tmp_path / "t").iterdir()) == []
    assert main(["firmware", "build", "-q", "--keep"]) == 0
    kept = capsys.readouterr()
    (scratch,) = (tmp_path / "t").iterdir()
    assert f"kept {scratch}" in kept.err
    assert (scratch / "design/crazyflie/app_hqsym/build/cf2.elf").is_file()


# ---------------------------------------------------------------- the real firmware -------


def _real_firmware() -> Path | None:
    try:
        return fwb.require_firmware()
    except fwb.FirmwareBuildError:
        return None


FW = _real_firmware()


@pytest.mark.skipif(
    FW is None or MAKE is None or shutil.which("arm-none-eabi-gcc") is None,
    reason="set CRAZYFLIE_FIRMWARE_DIR to a whole crazyflie-firmware tree and install make and "
    "arm-none-eabi-gcc to build the real cf2.elf",
)
def test_make_in_the_app_folder_builds_cf2_elf_from_the_firmware(gen: Path) -> None:
    """The documented command, `make CRAZYFLIE_FIRMWARE_DIR=...` in the rendered app folder (a
    copy of the committed one), builds the firmware's cf2.elf with the app, its size report
    printed, and no diagnostic from hqsym's files. About a minute on 2 cores."""
    assert FW is not None
    app = gen / "crazyflie" / "app_hqsym"
    jobs = f"-j{os.cpu_count() or 1}"
    proc = _make(app, jobs, f"CRAZYFLIE_FIRMWARE_DIR={FW}")
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-3000:]
    assert (app / "build" / "cf2.elf").is_file() and (app / "build" / "cf2.bin").is_file()
    sizes = fwb.parse_size_report(log)
    assert 0 < sizes.flash < sizes.flash_total and 0 < sizes.ram < sizes.ram_total
    assert fwb.diagnostics_in(log, app) == []
    assert (app / "src" / "hqsym" / "built-in.o").is_file()  # the runtime was compiled in

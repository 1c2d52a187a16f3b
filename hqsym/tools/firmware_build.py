"""The real Crazyflie firmware with hqsym's app in it (``hqsym firmware build``).

A design's rendered app folder (``<out>/crazyflie/app_<prefix>/``, :mod:`hqsym.codegen.crazyflie`)
is built into the firmware's ``cf2.elf`` by its own ``make``: the firmware's out-of-tree kbuild
from ``$CRAZYFLIE_FIRMWARE_DIR``, its toolchain flags and linker script, everything written under
the app folder (the firmware tree is only read). The firmware's own
``examples/app_out_of_tree_controller``, copied into a scratch folder, is built the same way; the
difference of the two images' sizes, as the firmware's own size report prints them (``Flash |
...``, ``RAM | ...``, ``CCM | ...``; its ``tools/make/size.py``), is what hqsym adds to a
Crazyflie over the example controller app.

The example's result is cached in ``<cache>/firmware/oot-example/``
(:func:`hqsym.runtime.cache_dir`), keyed by the firmware tree (every file's path, size and
time), the example's files and the compiler, so a second design built in the same run (CI
builds two) does not build it again.

Diagnostics (``file:line:col: warning: ...``) in the build log whose file lies in the app folder
are hqsym's: :func:`build` counts them and the report fails with any (the firmware builds with
``-Wall -Werror``, so a warning is also a failed build).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hqsym.bindings.runtime import cache_dir
from hqsym.tools.firmware import ENV_VAR, MARKER, firmware_commit

__all__ = [
    "EXAMPLE",
    "FLASH_ADDED_MAX",
    "RAM_ADDED_MAX",
    "AppBuild",
    "FirmwareBuildError",
    "FirmwareReport",
    "Sizes",
    "build",
    "build_app",
    "build_example",
    "cached_example",
    "diagnostics_in",
    "elf_sizes",
    "format_report",
    "missing_tools",
    "parse_size_report",
    "require_firmware",
]

EXAMPLE = "examples/app_out_of_tree_controller"
"""The firmware's own out-of-tree controller app (relative to the firmware)."""
FLASH_ADDED_MAX = 24 * 1024
"""Target: flash [B] hqsym's app adds over the example app (24 kB, the firmware's k = 1024)."""
RAM_ADDED_MAX = 1024
"""Target: RAM [B] (``.data`` + ``.bss``) hqsym's app adds over the example app (1 kB)."""
TOOLS: tuple[str, ...] = ("make", "arm-none-eabi-gcc", "arm-none-eabi-size")
"""What a firmware build needs on PATH (besides the firmware's Python scripts' ``python3``)."""
LOG_NAME = "hqsym-firmware-build.log"
"""The build log, in the app folder."""
_SIZE_LINE = re.compile(
    r"^(Flash|RAM|CCM)\s*\|\s*(\d+)\s*/\s*(\d+)\b[^|]*\|\s*(.*?)\s*$", re.MULTILINE
)
_SECTION = re.compile(r"(\w+):\s*(\d+)")
_DIAGNOSTIC = re.compile(
    r"^(?P<file>[^\s:][^:\n]*):(?P<line>\d+):(?:(?P<col>\d+):)?\s*(?P<kind>warning|error):\s*"
    r"(?P<text>.*)$",
    re.MULTILINE,
)
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class FirmwareBuildError(RuntimeError):
    """A firmware build cannot start or failed; the message is one line (with the log's path
    when there is one)."""


@dataclass(frozen=True)
class Sizes:
    """An image's memory use as the firmware's size report computes it: flash = ``.text`` +
    ``.data`` + ``.ccmdata``, RAM = ``.bss`` + ``.data``, CCM = ``.ccmbss`` + ``.ccmdata``
    [B]; the totals are the firmware's (``MEM_SIZE_*_K``; 0 when unknown)."""

    flash: int
    ram: int
    ccm: int
    flash_total: int = 0
    ram_total: int = 0
    ccm_total: int = 0
    sections: dict[str, int] = field(default_factory=dict)


def parse_size_report(text: str) -> Sizes:
    """The last ``Flash | ...``, ``RAM | ...`` and ``CCM | ...`` lines of a firmware build's
    output (colour codes ignored); :class:`FirmwareBuildError` when one is missing."""
    found: dict[str, tuple[int, int, dict[str, int]]] = {}
    for m in _SIZE_LINE.finditer(_ANSI.sub("", text)):
        parts = {k: int(v) for k, v in _SECTION.findall(m.group(4))}
        found[m.group(1)] = (int(m.group(2)), int(m.group(3)), parts)
    missing = [k for k in ("Flash", "RAM", "CCM") if k not in found]
    if missing:
        raise FirmwareBuildError(f"no {'/'.join(missing)} line in the firmware's size report")
    sections: dict[str, int] = {}
    for _, _, parts in found.values():
        sections.update(parts)
    return Sizes(flash=found["Flash"][0], ram=found["RAM"][0], ccm=found["CCM"][0],
                 flash_total=found["Flash"][1], ram_total=found["RAM"][1],
                 ccm_total=found["CCM"][1], sections=sections)  # fmt: skip


def elf_sizes(elf: Path, size_tool: str = "arm-none-eabi-size") -> Sizes:
    """:class:`Sizes` of ``elf`` from ``arm-none-eabi-size -A``, by the firmware's size report's
    rules (for a firmware that prints no report); totals unknown."""
    proc = subprocess.run([size_tool, "-A", str(elf)], capture_output=True, text=True,
                          check=False)  # fmt: skip
    if proc.returncode != 0:
        raise FirmwareBuildError(f"{size_tool} -A {elf} failed: {' '.join(proc.stderr.split())}")
    sec: dict[str, int] = {}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            sec[parts[0][1:]] = int(parts[1])
    keep = ("text", "data", "bss", "ccmdata", "ccmbss")
    s = {k: sec.get(k, 0) for k in keep}
    return Sizes(flash=s["text"] + s["data"] + s["ccmdata"], ram=s["bss"] + s["data"],
                 ccm=s["ccmbss"] + s["ccmdata"], sections=s)  # fmt: skip


def diagnostics_in(log: str, folder: Path) -> list[str]:
    """The compiler's warnings and errors in ``log`` whose file lies in ``folder`` (the app's
    own files), as ``path:line: kind: text`` with ``path`` relative to ``folder``."""
    base = folder.resolve()
    out = []
    for m in _DIAGNOSTIC.finditer(_ANSI.sub("", log)):
        path = Path(m.group("file"))
        try:
            rel = (path if path.is_absolute() else base / path).resolve().relative_to(base)
        except ValueError:
            continue
        out.append(f"{rel.as_posix()}:{m.group('line')}: {m.group('kind')}: {m.group('text')}")
    return out


@dataclass
class AppBuild:
    """One app built into ``cf2.elf``."""

    name: str
    """``<prefix>`` for hqsym's app, ``example`` for the firmware's example"""
    app_dir: str
    elf: str
    sizes: Sizes
    seconds: float
    log: str
    warnings: list[str] = field(default_factory=list)
    """the compiler's diagnostics from the app's own files (:func:`diagnostics_in`)"""
    warnings_total: int = 0
    """every ``warning:`` line of the log (the firmware's own files included)"""
    cached: bool = False
    """the result of an earlier build of the same example and firmware (:func:`build_example`)"""


def missing_tools() -> list[str]:
    """The tools of :data:`TOOLS` not on PATH."""
    return [t for t in TOOLS if shutil.which(t) is None]


def require_firmware(value: str | None = None) -> Path:
    """The firmware tree of ``value`` (default: ``$CRAZYFLIE_FIRMWARE_DIR``) for a real build: a
    firmware checkout with its make files and the example app; else one line."""
    value = value if value is not None else os.environ.get(ENV_VAR)
    if not value:
        raise FirmwareBuildError(f"{ENV_VAR} is not set: point it at a crazyflie-firmware "
                                 "checkout (git clone --recursive "
                                 "https://github.com/bitcraze/crazyflie-firmware)")  # fmt: skip
    fw = Path(value).expanduser()
    if not (fw / MARKER).is_file():
        raise FirmwareBuildError(f"{ENV_VAR}={value} is not a crazyflie-firmware checkout "
                                 f"(no {MARKER})")  # fmt: skip
    for need in ("tools/make/oot.mk", "Makefile", EXAMPLE + "/Makefile"):
        if not (fw / need).is_file():
            raise FirmwareBuildError(f"{ENV_VAR}={value}: no {need} (a firmware build needs the "
                                     "whole tree, its submodules included)")  # fmt: skip
    return fw.resolve()


def _is_git_tree(fw: Path) -> bool:
    if shutil.which("git") is None:
        return False
    proc = subprocess.run(["git", "-C", str(fw), "rev-parse", "--git-dir"], capture_output=True,
                          check=False)  # fmt: skip
    return proc.returncode == 0


def _summary_of_failure(log: str) -> str:
    """The first compiler or make error of a failed build's log, else its last line."""
    text = _ANSI.sub("", log)
    for m in _DIAGNOSTIC.finditer(text):
        if m.group("kind") == "error":
            return " ".join(m.group(0).split())
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errs = [ln for ln in lines if "***" in ln or "Error" in ln or "error" in ln]
    return (errs[0] if errs else lines[-1] if lines else "no output")[:300]


def _run_make(
    app: Path,
    fw: Path,
    args: Sequence[str],
    log_path: Path,
    jobs: int,
    env_extra: Mapping[str, str] | None = None,
) -> tuple[int, str, float]:
    env = dict(os.environ)
    env.update({"PWD": str(app), "LC_ALL": "C", ENV_VAR: str(fw), **(env_extra or {})})
    env.pop("MAKEFLAGS", None)
    env.pop("MFLAGS", None)
    cmd = ["make", f"-j{jobs}", *args]
    t0 = time.perf_counter()
    with log_path.open("w", encoding="utf-8", errors="replace") as fh:
        fh.write(f"$ cd {app} && {' '.join(cmd)}\n")
        fh.flush()
        proc = subprocess.run(cmd, cwd=app, env=env, stdout=fh, stderr=subprocess.STDOUT,
                              check=False)  # fmt: skip
    seconds = time.perf_counter() - t0
    return proc.returncode, log_path.read_text(encoding="utf-8", errors="replace"), seconds


def _jobs() -> int:
    return max(1, os.cpu_count() or 1)


def build_app(
    app: Path, fw: Path, name: str, jobs: int | None = None, make_args: Sequence[str] = ()
) -> AppBuild:
    """``make`` in the app folder ``app`` (its default goal builds the firmware), with
    ``CRAZYFLIE_FIRMWARE_DIR`` = ``fw``; the log goes to ``app/`` :data:`LOG_NAME`.
    :class:`FirmwareBuildError` (one line, the log's path) when the build fails."""
    app = app.resolve()
    log_path = app / LOG_NAME
    code, log, seconds = _run_make(app, fw, [f"CRAZYFLIE_FIRMWARE_DIR={fw}", *make_args],
                                   log_path, jobs or _jobs())  # fmt: skip
    elf = app / "build" / "cf2.elf"
    if code != 0 or not elf.is_file():
        why = _summary_of_failure(log) if code != 0 else "no build/cf2.elf"
        raise FirmwareBuildError(f"building the {name} app failed (make exit {code}): {why}; "
                                 f"the log: {log_path}")  # fmt: skip
    try:
        sizes = parse_size_report(log)
    except FirmwareBuildError:
        sizes = elf_sizes(elf)
    clean = _ANSI.sub("", log)
    return AppBuild(name=name, app_dir=str(app), elf=str(elf), sizes=sizes,
                    seconds=round(seconds, 1), log=str(log_path),
                    warnings=diagnostics_in(log, app),
                    warnings_total=len(re.findall(r"\bwarning:", clean)))  # fmt: skip


def _copy_tree(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` with the files writable (a read-only firmware tree's modes are
    not kept)."""
    shutil.copytree(src, dst, copy_function=shutil.copyfile)


def _example_key(fw: Path) -> str:
    """The firmware tree (every file's path, size and modification time), the example's files
    and the compiler's version."""
    key = hashlib.sha256(str(fw).encode() + b"\0")
    for root, dirs, files in os.walk(fw):
        dirs.sort()
        for f in sorted(files):
            p = Path(root, f)
            try:
                st = p.stat()
            except OSError:
                continue
            key.update(f"{p.relative_to(fw)}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
    for p in sorted((fw / EXAMPLE).rglob("*")):
        if p.is_file():
            key.update(p.read_bytes())
    cc = subprocess.run(["arm-none-eabi-gcc", "--version"], capture_output=True, text=True,
                        check=False)  # fmt: skip
    key.update(cc.stdout.encode())
    return key.hexdigest()[:16]


def _example_store(fw: Path) -> Path:
    return cache_dir() / "firmware" / "oot-example" / _example_key(fw)


def cached_example(fw: Path) -> AppBuild | None:
    """The cached result of :func:`build_example` for the firmware ``fw`` and the current
    compiler, or ``None``."""
    path = _example_store(fw) / "result.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        data["sizes"] = Sizes(**data["sizes"])
        return AppBuild(**{**data, "cached": True})
    except (ValueError, TypeError, KeyError):
        return None  # an older or broken entry: build again


def build_example(fw: Path, scratch: Path, jobs: int | None = None, cache: bool = True) -> AppBuild:
    """The firmware's own :data:`EXAMPLE`, copied into ``scratch/example`` and built as the
    firmware's README says (``make all CRAZYFLIE_BASE=...``; ``build_info.json.example`` into
    its ``build/`` for a firmware tree that is not a git repository). Reused from the cache
    when the same firmware and compiler built it before (``cached`` says so)."""
    store = _example_store(fw) if cache else None
    found = cached_example(fw) if cache else None
    if found is not None:
        return found
    app = scratch / "example"
    if app.exists():
        shutil.rmtree(app)
    _copy_tree(fw / EXAMPLE, app)
    if not _is_git_tree(fw) and (fw / "build_info.json.example").is_file():
        (app / "build").mkdir(exist_ok=True)
        shutil.copyfile(fw / "build_info.json.example", app / "build" / "build_info.json")
    result = build_app(app, fw, "example", jobs, ["all", f"CRAZYFLIE_BASE={fw}"])
    if store is not None:
        store.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(result.log, store / LOG_NAME)
        kept = AppBuild(**{**asdict(result), "sizes": result.sizes, "log": str(store / LOG_NAME)})
        tmp = store / "result.json.tmp"
        tmp.write_text(json.dumps(asdict(kept), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, store / "result.json")
    return result


@dataclass
class FirmwareReport:
    """``hqsym firmware build``: hqsym's app and the firmware's example app, and what hqsym
    adds."""

    design: str
    firmware_dir: str
    firmware_commit: str | None
    compiler: str
    out: str
    hqsym: AppBuild
    example: AppBuild
    added: dict[str, int]
    """flash, ram, ccm [B]: hqsym's image minus the example's"""
    targets: dict[str, int] = field(
        default_factory=lambda: {"flash_added_max": FLASH_ADDED_MAX, "ram_added_max": RAM_ADDED_MAX}
    )
    failures: list[str] = field(default_factory=list)
    """why the report fails: hqsym's warnings, a target missed"""
    kept: bool = True
    """the app folder (image, log) is kept (``--out`` or ``--keep``), not a removed scratch"""

    @property
    def passed(self) -> bool:
        return not self.failures

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "passed": self.passed}

    def to_json(self) -> str:
        from hqsym.bindings.jsonout import dumps

        return dumps(self.to_dict())


def _compiler_version() -> str:
    proc = subprocess.run(["arm-none-eabi-gcc", "--version"], capture_output=True, text=True,
                          check=False)  # fmt: skip
    return proc.stdout.splitlines()[0].strip() if proc.stdout else "arm-none-eabi-gcc"


def build(
    app: Path,
    fw: Path,
    design: str,
    scratch: Path,
    progress: Callable[[str], None] | None = None,
    jobs: int | None = None,
) -> FirmwareReport:
    """Build the rendered app folder ``app`` of ``design`` (its prefix) and the firmware's
    example app (in ``scratch``, or its cached result) with the firmware ``fw``; the report
    fails (:attr:`FirmwareReport.failures`) on a warning from hqsym's files or a size target
    missed. :class:`FirmwareBuildError` when a build fails."""
    say = progress or (lambda _text: None)
    missing = missing_tools()
    if missing:
        raise FirmwareBuildError(f"{', '.join(missing)} not found; on Debian: apt-get install "
                                 "make gcc-arm-none-eabi libnewlib-arm-none-eabi")  # fmt: skip
    say(f"building cf2.elf with the {design} app ({app})")
    ours = build_app(app, fw, design, jobs)
    example = cached_example(fw)
    if example is None:
        say("building cf2.elf with the firmware's examples/app_out_of_tree_controller")
        example = build_example(fw, scratch, jobs, cache=True)
    else:
        say("the firmware's examples/app_out_of_tree_controller: its build reused from the cache")
    added = {
        "flash": ours.sizes.flash - example.sizes.flash,
        "ram": ours.sizes.ram - example.sizes.ram,
        "ccm": ours.sizes.ccm - example.sizes.ccm,
    }
    failures = []
    if ours.warnings:
        failures.append(f"{len(ours.warnings)} warning(s) from hqsym's files: {ours.warnings[0]}")
    if added["flash"] > FLASH_ADDED_MAX:
        failures.append(f"flash added {added['flash']} B > {FLASH_ADDED_MAX} B")
    if added["ram"] > RAM_ADDED_MAX:
        failures.append(f"RAM added {added['ram']} B > {RAM_ADDED_MAX} B")
    return FirmwareReport(design=design, firmware_dir=str(fw), firmware_commit=firmware_commit(fw),
                          compiler=_compiler_version(), out=str(app), hqsym=ours,
                          example=example, added=added, failures=failures)  # fmt: skip


def format_report(report: FirmwareReport) -> str:
    """The report as text: both images' sizes, the difference and its targets, the warnings."""
    commit = (report.firmware_commit or "unknown")[:12]
    rows = [("example app (the firmware's)", report.example),
            (f"{report.design} app", report.hqsym)]  # fmt: skip
    lines = [
        f"firmware: {report.firmware_dir} (commit {commit}), {report.compiler}",
        f"{'cf2.elf':<30} {'flash B':>9} {'RAM B':>8} {'CCM B':>8} {'build s':>8}",
    ]
    for label, b in rows:
        note = " (cached)" if b.cached else ""
        lines.append(f"{label:<30} {b.sizes.flash:>9,} {b.sizes.ram:>8,} {b.sizes.ccm:>8,} "
                     f"{b.seconds:>8.1f}{note}")  # fmt: skip
    a = report.added
    lines.append(f"{'hqsym adds':<30} {a['flash']:>9,} {a['ram']:>8,} {a['ccm']:>8,}")
    flash_ok = "met" if a["flash"] <= FLASH_ADDED_MAX else "MISSED"
    ram_ok = "met" if a["ram"] <= RAM_ADDED_MAX else "MISSED"
    lines.append(f"targets: flash added <= {FLASH_ADDED_MAX:,} B ({flash_ok}), RAM added <= "
                 f"{RAM_ADDED_MAX:,} B ({ram_ok})")  # fmt: skip
    lines.append(f"warnings from hqsym's files: {len(report.hqsym.warnings)} "
                 f"(the whole build: {report.hqsym.warnings_total})")  # fmt: skip
    lines += [f"  {w}" for w in report.hqsym.warnings]
    if report.kept:
        lines.append(f"image: {report.hqsym.elf}")
        lines.append(f"log: {report.hqsym.log}")
    else:
        lines.append("the scratch folder is removed (--keep or --out keeps the image and log)")
    return "\n".join(lines) + "\n"

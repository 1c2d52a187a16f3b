"""MISRA C:2012: cppcheck's MISRA addon over a design's generated C, its runtime and its Crazyflie
adapter, counted by rule and by file (:func:`run_misra`, ``hqsym prove --misra``).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time
from collections import Counter
from pathlib import Path

from hqsym.codegen import rename
from hqsym.designs.design import Design
from hqsym.tools.prove.misra_records import deviation_for, triage_for
from hqsym.tools.prove.report import MisraReport

CPPCHECK = "cppcheck"
"""cppcheck, with its ``misra.py`` addon (Debian: ``apt-get install cppcheck``)."""

_MISRA_LINE = re.compile(
    r"^(?P<file>[^:\n]+):(?P<line>\d+):(?:\d+:)? .*?\[(?P<id>misra-c2012-[\d.]+)\]"
)
_FINDING_LINE = re.compile(
    r"^(?P<file>[^:\n]+):(?P<line>\d+):(?:\d+:)? (?P<severity>error|warning|style|performance|"
    r"portability|information) \[(?P<id>[A-Za-z0-9_]+)\] (?P<message>.*)$"
)
_NOT_FINDINGS = frozenset({"missingInclude", "missingIncludeSystem", "checkersReport",
                           "unmatchedSuppression", "toomanyconfigs"})  # fmt: skip
"""cppcheck ids about the run itself, not the code."""


def run_misra(design: Design, folder: Path, fw: Path | None = None) -> MisraReport:
    """cppcheck's MISRA C:2012 addon over the design's runtime, law, jump test and parameter
    rule (both precisions) and the Crazyflie adapter (with the firmware's headers when ``fw``
    names them); violations in the design's folder counted by rule and by file (each (file,
    line, rule) once across the configurations; the firmware's own headers are not counted).
    Each violation must fall under a deviation record and each of cppcheck's own findings under
    a triage record (:mod:`~hqsym.tools.prove.misra_records`): the others are listed in
    ``undeviated`` and ``untriaged``, and fail the run."""
    report = MisraReport()
    if shutil.which(CPPCHECK) is None:
        report.error = "cppcheck not found (apt-get install cppcheck)"
        return report
    started = time.perf_counter()
    proc = subprocess.run([CPPCHECK, "--version"], capture_output=True, text=True, check=False)
    report.version = proc.stdout.strip()
    p = design.prefix
    f32 = rename("-DHQSYM_FLOAT32", p)  # the runtime's float32 switch, <PREFIX>_FLOAT32
    groups: list[tuple[list[str], list[Path]]] = [
        ([], [folder / f"{p}_runtime.c", folder / f"{p}_control_law.c",
              folder / f"{p}_jump_test.c", folder / f"{p}_params_valid.c"]),
        ([f32], [folder / f"{p}_runtime.c", folder / f"{p}_control_law_f32.c",
                               folder / f"{p}_jump_test_f32.c",
                               folder / f"{p}_params_valid_f32.c"]),
    ]  # fmt: skip
    cf = folder / "crazyflie" / f"{p}_crazyflie.c"
    if cf.is_file():
        inc = [f"-I{folder / 'crazyflie'}"]
        if fw is not None:
            from hqsym.simulation import firmware_tree as firmware

            inc += firmware.include_flags(fw)
        groups.append(([f32, *inc], [cf]))
    seen: set[tuple[str, int, str]] = set()
    by_file: dict[str, Counter[str]] = {}
    found: set[tuple[str, int, str]] = set()
    with tempfile.TemporaryDirectory(prefix="hqsym-misra-") as tmp:
        for i, (flags, files) in enumerate(groups):
            present = [f for f in files if f.is_file()]
            report.files += [f.name for f in present if f.name not in report.files]
            args = [CPPCHECK, "--addon=misra", "--std=c99", "--platform=unix64", "--quiet",
                    f"-I{folder}", *rename(" ".join(flags), p).split(),
                    f"--cppcheck-build-dir={tmp}",
                    "--template={file}:{line}:{column}: {severity} [{id}] {message}",
                    f"-D{p.upper()}_PROVE_MISRA_{i}", *map(str, present)]  # fmt: skip
            proc = subprocess.run(args, capture_output=True, text=True, check=False)
            for line in (proc.stderr + proc.stdout).splitlines():
                m = _MISRA_LINE.match(line)
                if not m:
                    f = _FINDING_LINE.match(line)
                    if f and f["id"] not in _NOT_FINDINGS:
                        where = Path(f["file"]).resolve()
                        key = (str(where), int(f["line"]), f["id"])
                        if where.is_relative_to(folder.resolve()) and key not in found:
                            found.add(key)  # once per location, whatever the configuration
                            _triage(report, where, int(f["line"]), f["id"], f["message"], p)
                    continue
                where = Path(m["file"]).resolve()
                if not where.is_relative_to(folder.resolve()):
                    continue  # the firmware's own headers
                key = (where.name, int(m["line"]), m["id"].removeprefix("misra-c2012-"))
                if key in seen:
                    continue  # once per location, whatever the configuration
                seen.add(key)
                by_file.setdefault(key[0], Counter())[key[2]] += 1
                if deviation_for(key[2], key[0], p) is None:
                    report.undeviated.append(f"{key[0]}:{key[1]}: rule {key[2]} (no deviation "
                                             "record covers it: fix it, or record one in "
                                             "hqsym/tools/prove/misra_records.py)")  # fmt: skip
    total: Counter[str] = Counter()
    for counts in by_file.values():
        total.update(counts)
    report.by_rule = dict(sorted(total.items(), key=lambda kv: _rule_key(kv[0])))
    report.by_file = {f: dict(sorted(c.items(), key=lambda kv: _rule_key(kv[0])))
                      for f, c in sorted(by_file.items())}  # fmt: skip
    report.seconds = time.perf_counter() - started
    return report


def _triage(
    report: MisraReport, where: Path, line: int, check: str, message: str, prefix: str
) -> None:
    """File one of cppcheck's own findings under its triage record, or as untriaged."""
    lines = where.read_text(errors="replace").splitlines()
    text = lines[line - 1] if 0 < line <= len(lines) else ""
    record = triage_for(check, where.name, text, prefix)
    entry = {"file": where.name, "line": line, "check": check, "message": message,
             "verdict": record.verdict if record else "untriaged",
             "reason": record.reason if record else ""}  # fmt: skip
    report.findings.append(entry)
    if record is None:
        report.untriaged.append(f"{where.name}:{line}: cppcheck {check}: {message} (no triage "
                                "record: fix it, or record why it is false in "
                                "hqsym/tools/prove/misra_records.py)")  # fmt: skip


def _rule_key(rule: str) -> tuple[int, ...]:
    return tuple(int(x) for x in rule.split(".") if x.isdigit())

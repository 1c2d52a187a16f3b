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
from hqsym.tools.prove.report import MisraReport

CPPCHECK = "cppcheck"
"""cppcheck, with its ``misra.py`` addon (Debian: ``apt-get install cppcheck``)."""

_MISRA_LINE = re.compile(
    r"^(?P<file>[^:\n]+):(?P<line>\d+):(?:\d+:)? .*?\[(?P<id>misra-c2012-[\d.]+)\]"
)


def run_misra(design: Design, folder: Path, fw: Path | None = None) -> MisraReport:
    """cppcheck's MISRA C:2012 addon over the design's runtime, law, jump test and parameter
    rule (both precisions) and the Crazyflie adapter (with the firmware's headers when ``fw``
    names them); violations in the design's folder counted by rule and by file (each (file,
    line, rule) once; the firmware's own headers are not counted)."""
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
                    continue
                where = Path(m["file"]).resolve()
                if not where.is_relative_to(folder.resolve()):
                    continue  # the firmware's own headers
                key = (where.name, int(m["line"]), m["id"].removeprefix("misra-c2012-"))
                if key in seen:
                    continue
                seen.add(key)
                by_file.setdefault(key[0], Counter())[key[2]] += 1
    total: Counter[str] = Counter()
    for counts in by_file.values():
        total.update(counts)
    report.by_rule = dict(sorted(total.items(), key=lambda kv: _rule_key(kv[0])))
    report.by_file = {f: dict(sorted(c.items(), key=lambda kv: _rule_key(kv[0])))
                      for f, c in sorted(by_file.items())}  # fmt: skip
    report.seconds = time.perf_counter() - started
    return report


def _rule_key(rule: str) -> tuple[int, ...]:
    return tuple(int(x) for x in rule.split(".") if x.isdigit())

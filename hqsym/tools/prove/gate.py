"""The proof gate beyond EVA's alarms: which hypotheses may enter the proof, which public functions
must be analysed, and how much coverage each entry must keep.

* **Hypotheses** (:func:`scan_hypotheses`, :func:`judge_hypotheses`): every ACSL annotation
  (``/*@ ... */``, ``//@ ...``) of every analysed file (the design's generated C and headers, the
  runtime, the adapter, the drivers, the libm models) that states a hypothesis (``admit`` in any
  form: an assertion, ``admit requires``, ``admit lemma``, ...; ``axiom``; ``assume``) is accepted
  only when its text, whitespace normalised and the design's prefix mapped back to ``hqsym``,
  hashes (sha256) to a value of :data:`hqsym.tools.prove.record.ADMITS`. That table is written
  by code (:func:`generator_admits`, from the generator's sources; ``hqsym prove --record``),
  never by hand, and is empty: the generator states no hypothesis (``hq_tanh``'s bounds are C,
  :data:`hqsym.codegen.tanh.CLAMPS`). ``tests/test_prove_gate.py`` checks it is the generator's
  current text.
* **Scope** (:func:`public_functions`, :func:`judge_scope`): every externally visible function
  (a global text symbol of the object the C compiler builds) of the generated C, the runtime and
  the adapter is reached by some entry, or listed in :data:`EXCLUDED` with its reason; a function
  the record says some entry reached and that is no longer defined, or no longer reached by that
  entry, fails the run.
* **Coverage floors** (:func:`judge_floors`): each (entry, precision) of the recorded design keeps
  at least its recorded statement coverage minus :data:`FLOOR_MARGIN` points; an entry of the
  record that :data:`~hqsym.tools.prove.entries.ENTRIES` no longer has fails the run.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hqsym.codegen import rename
from hqsym.tools.prove.entries import ENTRIES, ProveError

FLOOR_MARGIN = 1.0
"""Points of statement coverage an entry may lose against the record before the run fails: the
coverage of a run is deterministic for the same C, so the margin only absorbs a small, deliberate
change of the generated code (a recorded run, ``hqsym prove --record``, moves the floor)."""

EXCLUDED: dict[str, str] = {
    "hqsym_cf_instance": "the firmware app's accessor of its one static adapter "
    "(controller_hqsym.c, built only inside the firmware): returns its address",
    "controllerOutOfTreeInit": "the firmware's OOT hook (controller_hqsym.c): one call of "
    "hqsym_cf_init on the static adapter, analysed by cf_update",
    "controllerOutOfTreeTest": "the firmware's OOT hook (controller_hqsym.c): one call of "
    "hqsym_cf_test, analysed by cf_update",
    "controllerOutOfTree": "the firmware's OOT hook (controller_hqsym.c): one call of "
    "hqsym_cf_update on the static adapter with the firmware's arguments, analysed by cf_update",
}
"""Externally visible functions no entry analyses, each with the reason (the report shows them).
The canonical (``hqsym``) names; the firmware app's glue in ``controller_hqsym.c`` (the firmware's
PARAM and LOG macros around the adapter's calls)."""

_HYPOTHESIS = re.compile(r"\b(admit|axiom|assume)\b")
_ANNOTATION = re.compile(r"/\*@(.*?)\*/|//@([^\n]*)", re.S)


@dataclass(frozen=True)
class Hypothesis:
    """One ACSL hypothesis found in an analysed file."""

    file: str
    line: int
    text: str
    """The annotation's text, whitespace normalised, in the design's names."""
    digest: str
    """sha256 of the text in hqsym's names (:func:`digest`)."""
    accepted: str
    """The id of the recorded admit it equals (``tanh-cell-float32``, ...), ``""`` if none."""


def normalise(text: str) -> str:
    """An annotation's text with every run of whitespace one space, no leading or trailing."""
    return " ".join(text.split())


def canonical(text: str, prefix: str) -> str:
    """``text`` with ``prefix``'s names mapped back to hqsym's (``BLEND_QUAT_NORM_TOL`` ->
    ``HQSYM_QUAT_NORM_TOL``): the form the record hashes."""
    if prefix == "hqsym":
        return text
    text = re.sub(rf"\b{re.escape(prefix.upper())}_", "HQSYM_", text)
    return re.sub(rf"\b{re.escape(prefix)}_", "hqsym_", text)


def digest(text: str) -> str:
    """sha256 (hex) of the normalised ``text``."""
    return hashlib.sha256(normalise(text).encode("utf-8")).hexdigest()


def scan_hypotheses(text: str) -> list[tuple[int, str]]:
    """``(line, normalised annotation)`` of every ACSL annotation of a C ``text`` that states a
    hypothesis (``admit``, ``axiom`` or ``assume`` as a word), in order."""
    out: list[tuple[int, str]] = []
    for m in _ANNOTATION.finditer(text):
        body = m.group(1) if m.group(1) is not None else m.group(2)
        if _HYPOTHESIS.search(body):
            out.append((text.count("\n", 0, m.start()) + 1, normalise(body)))
    return out


def generator_admits() -> dict[str, str]:
    """``{sha256: id}`` of every admit the code generator writes, computed from its sources now:
    none. ``hq_tanh`` (:func:`hqsym.codegen.tanh.tanh_source`) states its bounds in C (its tests
    on ``x`` itself and two clamps that never act, ``tanh_check`` tests every float32), where its
    three admits per precision were; the runtime template states none either (its former
    ``unit-quaternion``: the unit-norm test is two compares with exact bounds,
    :mod:`hqsym.codegen.exact`). Raises :class:`AssertionError` if either source has one. What
    ``hqsym prove --record`` writes into :data:`hqsym.tools.prove.record.ADMITS`."""
    from hqsym.codegen.tanh import tanh_source

    out: dict[str, str] = {}
    for real in ("double", "float"):
        found = scan_hypotheses(tanh_source(real))
        if found:
            raise AssertionError(f"hq_tanh ({real}): {len(found)} admits, expected none")
    template = Path(__file__).resolve().parents[2] / "codegen" / "templates" / "runtime.c"
    found = scan_hypotheses(template.read_text(encoding="utf-8"))
    if found:  # its unit-norm test is two compares with exact bounds: EVA needs no hypothesis
        raise AssertionError(f"{template}: {len(found)} admits, expected none")
    return out


def judge_hypotheses(files: Sequence[Path], prefix: str,
                     accepted: dict[str, str]) -> list[Hypothesis]:  # fmt: skip
    """Every hypothesis of ``files`` (each once, in order), each with the id of the accepted
    admit (``accepted``: sha256 -> id) its canonical text hashes to, or ``""``."""
    out: list[Hypothesis] = []
    for path in files:
        for line, text in scan_hypotheses(path.read_text(encoding="utf-8", errors="replace")):
            h = digest(canonical(text, prefix))
            out.append(Hypothesis(path.name, line, text, h, accepted.get(h, "")))
    return out


# ------------------------------------------------------------------------------------------------
# scope: the externally visible functions


def public_functions(units: Sequence[tuple[Path, Sequence[str]]]) -> dict[str, str]:
    """``{function: file}`` of the global text symbols of each ``(source, flags)`` compiled by
    the C compiler (``cc -c``, then ``nm -g --defined-only``): the externally visible functions
    it defines. :class:`ProveError` when a file does not compile or a tool is missing."""
    for tool in ("cc", "nm"):
        if shutil.which(tool) is None:
            raise ProveError(f"{tool} not found (apt-get install gcc binutils): prove lists the "
                             "public functions with it")  # fmt: skip
    out: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="hqsym-scope-") as tmp:
        for i, (src, flags) in enumerate(units):
            obj = Path(tmp) / f"{i}.o"
            proc = subprocess.run(["cc", "-c", "-w", "-std=gnu11", "-O0", *flags, str(src),
                                   "-o", str(obj)], capture_output=True, text=True,
                                  check=False)  # fmt: skip
            if proc.returncode != 0:
                tail = (proc.stderr.strip().splitlines() or ["no message"])[0]
                raise ProveError(f"{src}: does not compile ({tail[:200]})")
            nm = subprocess.run(["nm", "-g", "--defined-only", str(obj)], capture_output=True,
                                text=True, check=True)  # fmt: skip
            for row in nm.stdout.splitlines():
                parts = row.split()
                if len(parts) == 3 and parts[1] == "T":
                    out[parts[2]] = src.name
    return out


@dataclass(frozen=True)
class GateFailure:
    """A reason the gate fails the run (one line in the report)."""

    kind: str
    """``hypothesis``, ``scope``, ``removed``, ``coverage``."""
    text: str


def judge_scope(public: dict[str, str], reached: dict[str, set[str]], ran: set[str],
                prefix: str, record: dict[str, list[str]],
                not_run_reason: dict[str, str]) -> tuple[list[GateFailure], list[str]]:  # fmt: skip
    """``(failures, not analysed)`` of the scope: ``public`` the functions defined (design's
    names -> file), ``reached`` the entries (``entry/precision``) that reached each, ``ran`` the
    entries run, ``record`` the recorded scope (canonical name -> entries). A function neither
    reached nor in :data:`EXCLUDED` fails, unless the record names entries for it and none of
    them ran (then it is listed as not analysed in this run, with ``not_run_reason`` of its
    entries); a function the record has and the C no longer defines fails (a removed entry
    point); a recorded entry that ran and no longer reaches its function fails."""
    failures: list[GateFailure] = []
    missing: list[str] = []
    canon = {canonical(f, prefix): f for f in public}
    for name in sorted(canon):
        fn = canon[name]
        if name in EXCLUDED:
            continue
        got = reached.get(fn, set())
        want = set(record.get(name, []))
        lost = sorted((want & ran) - got)
        if lost:
            failures.append(GateFailure("scope", f"{fn} ({public[fn]}): recorded as analysed by "
                                        f"{', '.join(lost)}, not reached there now"))  # fmt: skip
        if got:
            continue
        pending = sorted(want - ran)
        if pending:
            why = "; ".join(sorted({not_run_reason.get(e, "not run") for e in pending}))
            missing.append(f"{fn} ({public[fn]}): its entries {', '.join(pending)} {why}")
        elif not lost:
            failures.append(GateFailure("scope", f"{fn} ({public[fn]}): an externally visible "
                                        "function no entry analyses and not excluded "
                                        "(hqsym/tools/prove/gate.py EXCLUDED)"))  # fmt: skip
    return failures, missing


def judge_removed(public_names: set[str], prefix: str, record: dict[str, list[str]],
                  checked_files: set[str],
                  files_of: dict[str, str]) -> list[GateFailure]:  # fmt: skip
    """The recorded functions (``record``: canonical name -> entries) of the files checked now
    (``checked_files``; ``files_of``: the recorded file of each) that the C no longer defines."""
    have = {canonical(f, prefix) for f in public_names}
    out = []
    for name in sorted(record):
        if rename(files_of.get(name, ""), prefix) in checked_files and name not in have:
            out.append(GateFailure("removed", f"{rename(name, prefix)}: recorded as analysed by "
                                   f"{', '.join(record[name])}, no longer defined "
                                   "(a removed entry point)"))  # fmt: skip
    return out


def judge_entries(recorded: Sequence[str]) -> list[GateFailure]:
    """An entry of the record (``entry`` names) that :data:`ENTRIES` no longer has."""
    names = {e.name for e in ENTRIES}
    return [GateFailure("removed", f"entry {n}: in the record, no longer in ENTRIES (a removed "
                        "entry point; hqsym prove --record records the table)")
            for n in recorded if n not in names]  # fmt: skip


def judge_floors(coverage: dict[str, float], measured: dict[str, float]) -> list[GateFailure]:
    """Each measured ``entry/precision`` coverage [%] below its recorded one minus
    :data:`FLOOR_MARGIN`; a measured entry without a recorded coverage fails too."""
    out = []
    for key, value in sorted(measured.items()):
        floor = coverage.get(key)
        if floor is None:
            out.append(GateFailure("coverage", f"{key}: no recorded coverage (hqsym prove "
                                   "--record)"))  # fmt: skip
        elif value < floor - FLOOR_MARGIN:
            out.append(GateFailure("coverage", f"{key}: coverage {value:.1f} % below its floor "
                                   f"{floor - FLOOR_MARGIN:.1f} % (recorded {floor:.1f} % minus "
                                   f"{FLOOR_MARGIN:g})"))  # fmt: skip
    return out


# ------------------------------------------------------------------------------------------------
# the record (hqsym/tools/prove/record.py)


def record_path() -> Path:
    """hqsym/tools/prove/record.py."""
    return Path(__file__).resolve().parent / "record.py"


def record_source(record: dict[str, Any]) -> str:
    """The text of record.py for ``record`` (keys ``design``, ``admits``, ``coverage``,
    ``scope``, ``files``, ``entries``): the JSON in a string, one value per line."""
    body = json.dumps(record, indent=1, sort_keys=True)
    if '"""' in body or "\\" in body:
        raise AssertionError("record: a value that does not fit the record's string")
    return (
        '"""What ``hqsym prove`` checks a run against, written by ``hqsym prove --record``\n'
        "(hqsym.tools.prove.gate.record_source): do not edit by hand. ADMITS: sha256 of each\n"
        "accepted admit's normalised text -> its id (gate.generator_admits); COVERAGE:\n"
        "entry/precision -> the statement coverage [%] recorded for DESIGN (the sha256 of its\n"
        "describe()); SCOPE: each\n"
        "externally visible function (hqsym's names) -> the entries that reached it, FILES its\n"
        'file; ENTRIES: the recorded entry points."""\n\n'
        "from __future__ import annotations\n\n"
        "import json\n"
        "from typing import Any\n\n"
        f'RECORD: dict[str, Any] = json.loads("""\n{body}\n""")\n'
        'DESIGN: str = RECORD["design"]\n'
        'ADMITS: dict[str, str] = RECORD["admits"]\n'
        'COVERAGE: dict[str, float] = RECORD["coverage"]\n'
        'SCOPE: dict[str, list[str]] = RECORD["scope"]\n'
        'FILES: dict[str, str] = RECORD["files"]\n'
        'ENTRIES: list[str] = RECORD["entries"]\n'
    )

"""What ``hqsym prove`` reports: the alarms, coverage and verdict of each entry (the dataclasses,
their JSON), the justified list of docs/runtime.md (its parsing and the judgement of the measured
non-finite alarms against it) and the text report.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hqsym.codegen import rename
from hqsym.tools.prove.entries import Bounds, ProveError, eva_options

JUSTIFIED_FENCE = "prove-justified"
"""The info string of the fenced block in docs/runtime.md that lists the justified alarms."""


# ------------------------------------------------------------------------------------------------
# results


@dataclass(frozen=True)
class Alarm:
    """One property EVA could not prove."""

    file: str
    line: int
    function: str
    kind: str
    """EVA's kind: ``is_nan_or_infinite``, ``mem_access``, ``initialization``, ``user check``..."""
    klass: str
    """``undefined behaviour``, ``non-finite`` or ``check``."""
    status: str
    property: str


@dataclass(frozen=True)
class Unreached:
    """A statement EVA never reached from the entry."""

    file: str
    line: int
    function: str
    statement: str
    reason: str


@dataclass
class EntryResult:
    """One entry point at one precision."""

    entry: str
    precision: str
    mode: str
    inputs: str
    status: str = "ok"
    """``ok``, ``skipped`` (why in ``reason``) or ``error``."""
    reason: str = ""
    seconds: float = 0.0
    eva_options: list[str] = field(default_factory=list)
    alarms: list[Alarm] = field(default_factory=list)
    checks_proven: int = 0
    statements: int = 0
    statements_reached: int = 0
    unreached: list[Unreached] = field(default_factory=list)
    unreached_functions: list[str] = field(default_factory=list)
    hypotheses: list[Alarm] = field(default_factory=list)
    """The accepted ACSL ``admit``s EVA met (class ``hypothesis``; gate.judge_hypotheses
    accepted their text): EVA assumes each where it reaches it."""
    functions_reached: list[str] = field(default_factory=list)
    """The functions EVA reached from this entry (the metrics' list)."""
    statement_keys: dict[str, tuple[list[str], set[str]]] = field(default_factory=dict,
                                                                  repr=False)  # fmt: skip
    """Per function counted in :attr:`statements`: its statements' keys (``file:line:function#n``)
    and those reached; what the design's total coverage joins over the entries."""

    @property
    def undefined_behaviour(self) -> int:
        """Undefined-behaviour alarms."""
        return sum(a.klass == "undefined behaviour" for a in self.alarms)

    @property
    def non_finite(self) -> int:
        """Non-finite alarms."""
        return sum(a.klass == "non-finite" for a in self.alarms)

    @property
    def checks_unproven(self) -> int:
        """The driver's checks EVA could not prove."""
        return sum(a.klass == "check" for a in self.alarms)

    @property
    def coverage(self) -> float:
        """Reached statements / statements of the functions the entry can call [%]."""
        return 100.0 * self.statements_reached / self.statements if self.statements else 0.0

    def by_kind(self) -> dict[str, int]:
        """Alarm counts by EVA kind."""
        return dict(sorted(Counter(a.kind for a in self.alarms).items()))

    def to_dict(self) -> dict[str, Any]:
        """The JSON form."""
        return {
            "entry": self.entry, "precision": self.precision, "mode": self.mode,
            "inputs": self.inputs, "status": self.status, "reason": self.reason,
            "seconds": round(self.seconds, 1), "eva_options": self.eva_options,
            "alarms": {"undefined_behaviour": self.undefined_behaviour,
                       "non_finite": self.non_finite, "by_kind": self.by_kind(),
                       "list": [asdict(a) for a in self.alarms]},
            "checks": {"proven": self.checks_proven, "unproven": self.checks_unproven},
            "hypotheses": {"count": len(self.hypotheses),
                           "list": [asdict(a) for a in self.hypotheses]},
            "coverage": {"statements": self.statements, "reached": self.statements_reached,
                         "percent": round(self.coverage, 1),
                         "unreached_functions": self.unreached_functions,
                         "functions_reached": self.functions_reached,
                         "unreached": [asdict(u) for u in self.unreached]},
        }  # fmt: skip


@dataclass(frozen=True)
class Justified:
    """One row of the justified list: up to ``count`` non-finite alarms of ``entry`` at
    ``precision`` in ``function`` of ``file``, for ``cause`` (docs/runtime.md explains it)."""

    entry: str
    precision: str
    file: str
    function: str
    count: int
    cause: str


@dataclass
class MisraReport:
    """cppcheck's MISRA C:2012 addon over the generated C, the runtime and the adapter."""

    files: list[str] = field(default_factory=list)
    by_rule: dict[str, int] = field(default_factory=dict)
    by_file: dict[str, dict[str, int]] = field(default_factory=dict)
    seconds: float = 0.0
    version: str = ""
    error: str = ""
    undeviated: list[str] = field(default_factory=list)
    """violations no deviation record covers (``file:line: rule R ...``): they fail the run"""
    findings: list[dict[str, Any]] = field(default_factory=list)
    """cppcheck's own (non-MISRA) findings, each with its triage verdict and reason"""
    untriaged: list[str] = field(default_factory=list)
    """findings no triage record covers: they fail the run"""

    @property
    def total(self) -> int:
        """All violations."""
        return sum(self.by_rule.values())

    @property
    def passed(self) -> bool:
        """Every violation deviated by a record, every finding triaged, cppcheck ran."""
        return not (self.error or self.undeviated or self.untriaged)


@dataclass
class ProveReport:
    """Everything ``hqsym prove`` measured."""

    design: str
    frama_c: str
    bounds: Bounds
    entries: list[EntryResult] = field(default_factory=list)
    justified_source: str = ""
    justified: list[Justified] = field(default_factory=list)
    unjustified: list[dict[str, Any]] = field(default_factory=list)
    """Groups ``(entry, precision, file, function)`` with more non-finite alarms than listed."""
    stale: list[dict[str, Any]] = field(default_factory=list)
    """Listed groups that now have fewer alarms than listed (the list can shrink)."""
    misra: MisraReport | None = None
    seconds: float = 0.0
    hypotheses: list[Any] = field(default_factory=list)
    """Every ACSL hypothesis of the analysed files (gate.Hypothesis), accepted or not."""
    gate: list[Any] = field(default_factory=list)
    """The gate's failures (gate.GateFailure): an admit not recorded, a public function no entry
    analyses, a removed entry point, a coverage below its floor."""
    not_proven: list[str] = field(default_factory=list)
    """What this run did not analyse and does not claim (an entry skipped by --skip-adapter,
    entries not run, public functions they would have analysed)."""
    excluded: dict[str, str] = field(default_factory=dict)
    """The public functions excluded from the scope (gate.EXCLUDED) defined here, with why."""
    floors: str = ""
    """How the coverage floors applied (the record's design, or why none)."""
    total_coverage: dict[str, tuple[int, int]] = field(default_factory=dict)
    """Per precision: ``(reached, statements)`` over every function of the files analysed at
    that precision, each statement counted once and reached when some entry reached it (a
    function no entry calls counts all its statements unreached)."""
    justified_template: str = ""
    recorded_to: str = ""
    """where ``--record`` wrote the record (the package's record.py, or a design's floors)"""
    """Where the justification template of the unjustified groups was written, ``""`` if none."""

    @property
    def passed(self) -> bool:
        """No undefined behaviour, every check proven, every non-finite alarm justified, no
        entry failed, no gate failure (hypotheses, scope, removed entries, coverage floors)."""
        ok = all(e.status != "error" for e in self.entries)
        ok = ok and all(e.undefined_behaviour == 0 and e.checks_unproven == 0
                        for e in self.entries)  # fmt: skip
        return (ok and not self.unjustified and not self.gate
                and (self.misra is None or self.misra.passed))  # fmt: skip

    def to_json(self) -> str:
        """The report as JSON."""
        return json.dumps({
            "design": self.design, "frama_c": self.frama_c, "passed": self.passed,
            "seconds": round(self.seconds, 1), "bounds": asdict(self.bounds),
            "entries": [e.to_dict() for e in self.entries],
            "totals": _totals(self.entries),
            "justified": {"source": self.justified_source, "rows": len(self.justified),
                          "unjustified": self.unjustified, "stale": self.stale,
                          "template": self.justified_template},
            "gate": {"failures": [asdict(g) for g in self.gate],
                     "hypotheses": [asdict(h) for h in self.hypotheses],
                     "not_proven": self.not_proven, "excluded": self.excluded,
                     "floors": self.floors,
                     "total_coverage": {p: {"reached": r, "statements": n,
                                            "percent": round(100.0 * r / n, 1) if n else 0.0}
                                        for p, (r, n) in self.total_coverage.items()}},
            "misra": None if self.misra is None else {
                "files": self.misra.files, "total": self.misra.total,
                "by_rule": self.misra.by_rule, "by_file": self.misra.by_file,
                "seconds": round(self.misra.seconds, 1), "cppcheck": self.misra.version,
                "error": self.misra.error, "undeviated": self.misra.undeviated,
                "findings": self.misra.findings, "untriaged": self.misra.untriaged},
        }, indent=2)  # fmt: skip


def _totals(entries: Sequence[EntryResult]) -> dict[str, Any]:
    run = [e for e in entries if e.status == "ok"]
    return {"undefined_behaviour": sum(e.undefined_behaviour for e in run),
            "non_finite": sum(e.non_finite for e in run),
            "checks_unproven": sum(e.checks_unproven for e in run),
            "hypotheses": sum(len(e.hypotheses) for e in run),
            "entries_run": len(run),
            "entries_skipped": sum(e.status == "skipped" for e in entries),
            "entries_failed": sum(e.status == "error" for e in entries)}  # fmt: skip


# ------------------------------------------------------------------------------------------------
# the justified list (docs/runtime.md)


def justified_path() -> Path | None:
    """docs/runtime.md of the checkout hqsym runs from (``None`` for an installed wheel)."""
    path = Path(__file__).resolve().parents[3] / "docs" / "runtime.md"
    return path if path.is_file() else None


def parse_justified(text: str) -> list[Justified]:
    """The rows of the fenced ``prove-justified`` blocks of a markdown ``text``: whitespace
    separated ``entry precision file function count cause``, ``#`` comments; a malformed row is
    a :class:`ProveError` naming it."""
    rows: list[Justified] = []
    blocks = re.findall(rf"^```{JUSTIFIED_FENCE}[ \t]*\n(.*?)^```", text, re.S | re.M)
    for block in blocks:
        for number, raw in enumerate(block.splitlines(), 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            parts = line.split()
            if len(parts) != 6 or not parts[4].isdigit():
                raise ProveError(f"{JUSTIFIED_FENCE} row {number} {raw.strip()!r}: expected "
                                 "'entry precision file function count cause'")  # fmt: skip
            if parts[1] not in ("double", "float32"):
                raise ProveError(f"{JUSTIFIED_FENCE} row {number}: precision {parts[1]!r}")
            rows.append(Justified(parts[0], parts[1], parts[2], parts[3], int(parts[4]),
                                  parts[5]))  # fmt: skip
    return rows


def _judge(entries: Sequence[EntryResult], rows: Sequence[Justified],
           prefix: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:  # fmt: skip
    """``(unjustified, stale)``: the groups of non-finite alarms over their row's count (or
    without a row), and the rows whose group now has fewer."""
    allowed = {(r.entry, r.precision, rename(r.file, prefix), rename(r.function, prefix)): r
               for r in rows}  # fmt: skip
    measured: Counter[tuple[str, str, str, str]] = Counter()
    for e in entries:
        if e.status != "ok":
            continue
        for a in e.alarms:
            if a.klass == "non-finite":
                measured[(e.entry, e.precision, a.file, a.function)] += 1
    unjustified = []
    for key, n in sorted(measured.items()):
        row = allowed.get(key)
        if row is not None and row.cause.upper() == "TODO":
            row = None  # a template's row: no cause given yet
        if row is None or n > row.count:
            unjustified.append({"entry": key[0], "precision": key[1], "file": key[2],
                                "function": key[3], "alarms": n,
                                "justified": 0 if row is None else row.count})  # fmt: skip
    ran = {(e.entry, e.precision) for e in entries if e.status == "ok"}
    stale = [{"entry": k[0], "precision": k[1], "file": k[2], "function": k[3],
              "alarms": measured.get(k, 0), "justified": r.count}
             for k, r in sorted(allowed.items())
             if (k[0], k[1]) in ran and measured.get(k, 0) < r.count]  # fmt: skip
    return unjustified, stale


# ------------------------------------------------------------------------------------------------
# the text report


def format_report(report: ProveReport) -> str:
    """The report as text: one row per entry and precision, then the verdict."""
    lines = [f"hqsym prove: {report.design}", f"Frama-C {report.frama_c}; EVA options: "
             f"{' '.join(eva_options('finite'))} (finite entries; ub entries: "
             "-warn-special-float none)", ""]  # fmt: skip
    head = (
        f"{'entry':<14} {'precision':<9} {'mode':<6} {'UB':>4} {'non-fin':>7} "
        f"{'checks':>9} {'coverage':>16} {'time':>7}"
    )
    lines += [head, "-" * len(head)]
    for e in report.entries:
        if e.status != "ok":
            lines.append(f"{e.entry:<14} {e.precision:<9} {e.mode:<6} {e.status}: {e.reason}")
            continue
        checks = f"{e.checks_proven}/{e.checks_proven + e.checks_unproven}"
        cov = f"{e.coverage:5.1f}% of {e.statements}"
        lines.append(f"{e.entry:<14} {e.precision:<9} {e.mode:<6} {e.undefined_behaviour:>4} "
                     f"{e.non_finite:>7} {checks:>9} {cov:>16} {e.seconds:>6.0f}s")  # fmt: skip
    for p, (r, n) in report.total_coverage.items():
        pct = 100.0 * r / n if n else 0.0
        lines.append(f"total coverage ({p}): {r}/{n} statements ({pct:.1f} %) of every function "
                     "of the files analysed, each counted once")  # fmt: skip
    lines.append("")
    accepted = [h for h in report.hypotheses if h.accepted]
    if accepted:
        ids = sorted({h.accepted for h in accepted})
        lines.append(f"hypotheses: {len(accepted)} admits, each a recorded text "
                     f"({', '.join(ids)}; docs/runtime.md)")  # fmt: skip
    for name, why in sorted(report.excluded.items()):
        lines.append(f"excluded: {name}: {why}")
    if report.floors:
        lines.append(f"coverage floors: {report.floors}")
    for g in report.gate:
        lines.append(f"gate ({g.kind}): {g.text}")
    for e in report.entries:
        for a in e.alarms:
            if a.klass != "non-finite":
                lines.append(f"{a.klass}: {e.entry} ({e.precision}) {a.file}:{a.line} "
                             f"{a.function}: {a.kind} {a.property}")  # fmt: skip
    for u in report.unjustified:
        lines.append(f"unjustified: {u['entry']} ({u['precision']}) {u['file']} {u['function']}: "
                     f"{u['alarms']} non-finite alarms, {u['justified']} justified")  # fmt: skip
    for u in report.stale:
        lines.append(f"note: {u['entry']} ({u['precision']}) {u['file']} {u['function']}: "
                     f"{u['alarms']} non-finite alarms, the list allows {u['justified']} "
                     "(it can shrink)")  # fmt: skip
    if report.misra is not None:
        m = report.misra
        if m.error:
            lines.append(f"MISRA C:2012: {m.error}")
        else:
            rules = ", ".join(f"{r}: {n}" for r, n in m.by_rule.items())
            lines.append(f"MISRA C:2012 ({m.version}, {len(m.files)} files): {m.total} "
                         f"violations, each under a deviation record but "
                         f"{len(m.undeviated)}; by rule: {rules or 'none'}; cppcheck's own "
                         f"findings: {len(m.findings)}, {len(m.untriaged)} untriaged")  # fmt: skip
            lines += [f"MISRA: {u}" for u in m.undeviated]
            lines += [f"cppcheck: {u}" for u in m.untriaged]
    for text in report.not_proven:
        lines.append(f"NOT PROVEN: {text}")
    if report.justified_template:
        lines.append(f"justification template: {report.justified_template} lists the "
                     f"{len(report.unjustified)} unjustified groups, each with its cause and what "
                     "to change (give each row a cause, or change the design)")  # fmt: skip
    verdict = "PASSED" if report.passed else "FAILED"
    if report.passed and report.not_proven:
        verdict = "PASSED (partial: see NOT PROVEN)"
    lines.append(f"{verdict}: {_totals(report.entries)['undefined_behaviour']} undefined-behaviour "
                 f"alarms, {_totals(report.entries)['non_finite']} non-finite alarms "
                 f"({len(report.unjustified)} groups unjustified), "
                 f"{_totals(report.entries)['checks_unproven']} unproven checks, "
                 f"{_totals(report.entries)['hypotheses']} hypotheses of the generator "
                 f"(docs/runtime.md), {len(report.gate)} gate failures; "
                 f"{report.seconds:.0f} s")  # fmt: skip
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# the justification template of a design (hqsym prove --justified)

_OPERATIONS: tuple[tuple[str, str, str], ...] = (
    (r" / ", "a division", "guard the divisor where it is computed (return, or a documented "
     "threshold, when |d| is small) or bound what is divided, so the quotient stays finite"),
    (r" \* ", "a product", "clamp a factor to its physical bound where it is computed: EVA "
     "multiplies the factors' bounds, which pass the largest finite value"),
    (r" [+-] ", "a sum", "bound the terms (clamp them) before the sum: their bounds add beyond "
     "the largest finite value"),
    (r"sqrt", "a square root", "keep its argument within a finite bound"),
)  # fmt: skip
"""``(pattern of the alarm's expression, operation, what to change)``, the first match."""


def alarm_cause(prop: str) -> tuple[str, str]:
    """``(operation, what to change)`` of a non-finite alarm's property (EVA's
    ``\\is_finite((float)(a / b))``): the top operation of its expression."""
    for pattern, what, fix in _OPERATIONS:
        if re.search(pattern, prop):
            return what, fix
    return "a value", "bound the inputs it is computed from"


def justification_template(report: ProveReport, design: str, prefix: str) -> str:
    """A markdown file with one ``prove-justified`` block: a row for every group of non-finite
    alarms of ``report`` (a row of the justified list keeps its cause; an unjustified group gets
    cause ``TODO``, which :func:`_judge` never accepts), then per ``TODO`` group its operations
    (:func:`alarm_cause`), the first alarm's line and property, and what to change."""
    causes = {(r.entry, r.precision, rename(r.file, prefix), rename(r.function, prefix)): r.cause
              for r in report.justified if r.cause.upper() != "TODO"}  # fmt: skip
    groups: dict[tuple[str, str, str, str], list[Alarm]] = {}
    for e in report.entries:
        if e.status != "ok":
            continue
        for a in e.alarms:
            if a.klass == "non-finite":
                groups.setdefault((e.entry, e.precision, a.file, a.function), []).append(a)
    head = (f"# The justified non-finite alarms of {design}\n\n"
            "Written by `hqsym prove` (hqsym/tools/prove/report.py, `justification_template`): "
            "one row per group of non-finite alarms (entry, precision, file, function) with the "
            "number measured. A row whose cause is `TODO` is not a justification: `hqsym prove` "
            "still fails on it. Give each its cause (a word, explained below it as "
            "docs/runtime.md explains the paper's) once you have shown the alarms false or "
            "accepted them, or change the design (each group says what would remove it) and "
            "rerun `hqsym prove --justified` on this file.\n\n")  # fmt: skip
    rows = ["```" + JUSTIFIED_FENCE,
            "# entry  precision  file  function  count  cause"]  # fmt: skip
    notes: list[str] = []
    for key in sorted(groups):
        alarms = groups[key]
        cause = causes.get(key, "TODO")
        rows.append(f"{key[0]}  {key[1]}  {key[2]}  {key[3]}  {len(alarms)}  {cause}")
        if cause != "TODO":
            continue
        ops = Counter(alarm_cause(a.property)[0] for a in alarms)
        first = min(alarms, key=lambda a: a.line)
        fixes = sorted({alarm_cause(a.property)[1] for a in alarms})
        notes.append(f"- `{key[0]}` ({key[1]}) `{key[2]}` `{key[3]}`: {len(alarms)} alarms ("
                     + ", ".join(f"{n} at {op}" for op, n in ops.most_common())
                     + f"); the first at line {first.line}: `{first.property[:120]}`. "
                     "What to change: " + "; ".join(fixes) + ".")  # fmt: skip
    rows.append("```")
    body = head + "\n".join(rows) + "\n"
    if notes:
        body += "\n## The groups without a cause (TODO)\n\n" + "\n".join(notes) + "\n"
    return body

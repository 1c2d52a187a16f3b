"""Frama-C EVA over the generated C: no undefined behaviour, no non-finite value, for every input.

Tests sample; this module gives evidence for *every* input the runtime documents as accepted. It
writes EVA drivers from the runtime's own bounds (the ``<PREFIX>_MAX_*``, ``QUAT_NORM_TOL`` and
``DT_MAX`` defines of the design's generated ``<prefix>_runtime.h``, never narrower), runs Frama-C's
abstract interpreter EVA on the design's generated runtime, law, jump test and parameter rule (and
the Crazyflie adapter's tick when ``$CRAZYFLIE_FIRMWARE_DIR`` names the firmware), and reports per
entry point and precision:

* the alarms by kind: *undefined behaviour* (an invalid memory access, an uninitialised read, an
  integer overflow, a float-to-int conversion out of range, a libc precondition, ...) and
  *non-finite* (an operation that may produce NaN or an infinity);
* the driver's own ``check`` annotations (``+-Inf`` in any one input field is rejected);
* the hypotheses: every ACSL ``admit`` (``axiom``, ``assume``) of every analysed file, accepted
  only when its text hashes to one the code generator's sources give (the record,
  :mod:`hqsym.tools.prove.gate`; any other fails the run, naming its file, line and text);
* statement coverage: which statements EVA reached, and each unreached statement with why; the
  design's total over every function of the files analysed; each entry's floor (the recorded
  coverage minus one point, for the recorded design);
* the scope: every externally visible function is reached by some entry or excluded with a
  reason (:data:`~hqsym.tools.prove.gate.EXCLUDED`);
* the EVA options (the same list for every entry of a mode, :func:`eva_options`) and the time.

Two kinds of entries (:data:`ENTRIES`):

* ``finite`` entries run EVA with its default ``-warn-special-float non-finite``: every operation
  that may produce NaN or Inf is an alarm, for every input in the accepted set (``update``,
  ``update_params``, ``update_retuned``, ``jump_test``);
* ``ub`` entries run with ``-warn-special-float none``: NaN and Inf propagate silently, and every
  remaining alarm is undefined behaviour, for *any* input bits (``init``, ``set_params``,
  ``params_valid``, ``update_any``, ``set_logic``, ``law_eval``, ``api``, ``diagnostics``,
  ``plant_step``, ``cf_update``).

The verdict (:attr:`ProveReport.passed`, ``hqsym prove`` exits 1 otherwise): no undefined-behaviour
alarm, every check proven, no hypothesis but the recorded ones, no gate failure (scope, removed
entry points, coverage floors), no entry failed (the adapter's entry fails without the firmware
unless ``skip_adapter``, which the report shows as NOT PROVEN), and every non-finite alarm inside
the justified list (the paper's: ``docs/runtime.md``'s fenced ``prove-justified`` block; a user's
design: its own file, :func:`default_justified_file`; per entry, precision, file, function, the
number of alarms measured there and their cause; :func:`parse_justified`). The MISRA C:2012
part (:func:`run_misra`) runs cppcheck's MISRA addon over the same C and counts by rule.

The package, by responsibility: :mod:`~hqsym.tools.prove.entries` (the entry table, the bounds,
the EVA options, the parameter boxes), :mod:`~hqsym.tools.prove.drivers` (the C drivers and the
libm models), :mod:`~hqsym.tools.prove.frama_c` (running Frama-C and reading its results),
:mod:`~hqsym.tools.prove.misra` (cppcheck's MISRA addon), :mod:`~hqsym.tools.prove.report` (the
results, the justified list, the text report); :func:`prove` here runs them in order.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from hqsym.bindings import tableio
from hqsym.designs.design import Design, default_design
from hqsym.tools.prove import gate
from hqsym.tools.prove.drivers import (
    cf_driver_source,
    driver_bounds,
    driver_source,
    libm_model_source,
)
from hqsym.tools.prove.entries import (
    BOUND_DEFINES,
    ENTRIES,
    EVA_PRECISION,
    RETUNE_FACTOR,
    Bounds,
    Entry,
    Mode,
    Precision,
    ProveError,
    entry_names,
    eva_options,
    retuned_box,
    runtime_bounds,
)
from hqsym.tools.prove.entries import _param_box as _param_box  # the tests read it
from hqsym.tools.prove.frama_c import (
    CHECK_KINDS,
    CONTRACT_KINDS,
    FRAMA_C,
    HYPOTHESIS_KIND,
    NON_FINITE_KINDS,
    RUN_TIMEOUT,
    _cf_source,
    _cpp_args,
    _Setup,
    _write_inputs,
    frama_c_version,
    prepass,
    run_entries,
)
from hqsym.tools.prove.frama_c import _csv_alarms as _csv_alarms  # the tests read it
from hqsym.tools.prove.misra import CPPCHECK, run_misra
from hqsym.tools.prove.report import (
    JUSTIFIED_FENCE,
    Alarm,
    EntryResult,
    Justified,
    MisraReport,
    ProveReport,
    Unreached,
    _judge,
    format_report,
    justification_template,
    justified_path,
    parse_justified,
)

__all__ = [
    "BOUND_DEFINES",
    "CHECK_KINDS",
    "CONTRACT_KINDS",
    "CPPCHECK",
    "ENTRIES",
    "EVA_PRECISION",
    "FRAMA_C",
    "HYPOTHESIS_KIND",
    "JUSTIFIED_FENCE",
    "NON_FINITE_KINDS",
    "RETUNE_FACTOR",
    "RUN_TIMEOUT",
    "Alarm",
    "Bounds",
    "Entry",
    "EntryResult",
    "Justified",
    "MisraReport",
    "Mode",
    "Precision",
    "ProveError",
    "ProveReport",
    "Unreached",
    "cf_driver_source",
    "default_justified_file",
    "driver_bounds",
    "driver_source",
    "entry_names",
    "eva_options",
    "format_report",
    "gate",
    "justification_template",
    "frama_c_version",
    "justified_path",
    "libm_model_source",
    "missing_tools",
    "parse_justified",
    "prove",
    "retuned_box",
    "run_misra",
    "runtime_bounds",
]


def missing_tools(misra: bool = False) -> list[str]:
    """The tools ``hqsym prove`` needs that are not on PATH."""
    need = [FRAMA_C] + ([CPPCHECK] if misra else [])
    return [t for t in need if shutil.which(t) is None]


def default_justified_file(design: Design) -> Path:
    """Where a design's justification list lives when ``--justified`` does not say: beside the
    design's file, ``<stem>.justified.md``; for a design without a file (the paper's, whose list
    is docs/runtime.md's), ``<prefix>.justified.md`` in the current directory (only the template
    of its unjustified groups is written there)."""
    if design.source is not None:
        src = Path(design.source.path)
        return src.with_name(f"{src.stem}.justified.md")
    return Path.cwd() / f"{design.prefix}.justified.md"


def floors_file(design: Design) -> Path | None:
    """Where ``hqsym prove --record`` keeps a user's design's coverage floors: beside the
    design's file, ``<stem>.prove-floors.json`` (the design's digest and each entry's
    coverage); ``None`` for the paper's design, whose record is hqsym/tools/prove/record.py."""
    if design.source is None:
        return None
    src = Path(design.source.path)
    return src.with_name(f"{src.stem}.prove-floors.json")


def _coverage_by_entry(report: ProveReport) -> dict[str, float]:
    """``entry/precision -> coverage [%]`` (one decimal) of the entries that ran: what the gate
    judges against the floors and what ``--record`` writes."""
    return {f"{e.entry}/{e.precision}": round(e.coverage, 1) for e in report.entries
            if e.status == "ok"}  # fmt: skip


def _design_digest(d: Design) -> str:
    """The design's id in the record and in a floors file: the sha256 of its ``describe()``."""
    return gate.digest(str(d.describe()))


def read_floors(path: Path) -> tuple[str, dict[str, float]] | None:
    """``(design digest, entry/precision -> coverage [%])`` from a floors file, ``None`` when it
    does not exist; :class:`ProveError` (one line) when it is not one."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        coverage = {str(k): float(v) for k, v in data["coverage"].items()}
        return str(data["design"]), coverage
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ProveError(
            f"{path}: not a floors file written by `hqsym prove --record` "
            f"({type(exc).__name__}: {exc}); delete it and record again"
        ) from None


def _scope_units(s: _Setup, precisions: Sequence[Precision],
                 adapter: bool) -> list[tuple[Path, list[str]]]:  # fmt: skip
    """``(source, compiler flags)`` of every file whose public functions the scope covers: the
    design's generated C of each precision run (the runtime once per precision), and with
    ``adapter`` the Crazyflie adapter and its firmware app glue."""
    p = s.design.prefix
    units: list[tuple[Path, list[str]]] = []
    for prec in precisions:
        flags = _cpp_args(s, prec, False)
        units.append((s.folder / f"{p}_runtime.c", flags))
        for path in sorted(s.folder.glob(f"{p}_*.c")):
            f32 = path.stem.endswith("_f32")
            if path.name != f"{p}_runtime.c" and f32 == (prec == "float32"):
                units.append((path, flags))
    if adapter:
        from hqsym.simulation import firmware_tree

        flags = [*_cpp_args(s, "float32", True), *firmware_tree.HOST_FLAGS[1:]]
        units.append((_cf_source(s), flags))
        glue = s.folder / "crazyflie" / f"controller_{p}.c"
        if glue.is_file():
            units.append((glue, flags))
    return units


def _analysed_texts(s: _Setup) -> list[Path]:
    """Every file an entry may analyse, whatever the entries run: the drivers, the libm models,
    the design's generated C and headers (its folder and its crazyflie/ folder)."""
    files = sorted(s.work.glob("*/prove_*driver.c")) + [s.work / "prove_libm_model.c"]
    for folder in (s.folder, s.folder / "crazyflie"):
        if folder.is_dir():
            files += sorted(q for q in folder.iterdir() if q.suffix in (".c", ".h"))
    return files


def prove(
    design: Design | None = None,
    precisions: Sequence[Precision] = ("double", "float32"),
    entries: Iterable[str] | None = None,
    *,
    folder: Path | None = None,
    work: Path | None = None,
    justified: Sequence[Justified] | None = None,
    justified_file: Path | None = None,
    misra: bool = True,
    jobs: int | None = None,
    skip_adapter: bool = False,
    record: bool = False,
    progress: Callable[[str], None] | None = None,
) -> ProveReport:
    """Run EVA on every entry of :data:`ENTRIES` (or the named ``entries``) at each precision, for
    ``design`` (default: the paper's) from its generated ``folder`` (default:
    :func:`hqsym.runtime.design_dir`); then the gate (:mod:`~hqsym.tools.prove.gate`: the
    hypotheses by text, the scope, the removed entry points, the coverage floors). The justified
    list: ``justified`` when given, else ``justified_file`` (default: docs/runtime.md for the
    paper's design, :func:`default_justified_file` for a user's) when it exists; with
    unjustified groups left, their template is written to ``justified_file`` (default:
    :func:`default_justified_file`), or beside it as ``<name>.template.md`` when it exists.
    ``skip_adapter``: the adapter's entry, without the firmware or the adapter, is skipped
    (NOT PROVEN in the report) instead of failing. ``record``: write the run's coverage,
    scope and entries, and the generator's admits, into
    hqsym/tools/prove/record.py (the paper's design only; the floors and the recorded scope are
    not applied). With ``misra``, cppcheck's MISRA addon too. ``jobs`` Frama-C runs in parallel
    (default: the cores). ``progress`` hears one line per phase, the first before any Frama-C
    process starts. :class:`ProveError` for a missing tool or folder, in one line."""
    from hqsym.bindings.runtime import design_dir
    from hqsym.simulation import firmware_tree
    from hqsym.tools.prove import record as recorded

    started = time.perf_counter()
    d = design if design is not None else default_design()
    missing = missing_tools(misra)
    if missing:
        raise ProveError(f"{', '.join(missing)} not found; on Debian: apt-get install "
                         "frama-c-base cppcheck")  # fmt: skip
    names = entry_names()
    chosen = list(entries) if entries is not None else list(names)
    for name in chosen:
        if name not in names:
            raise ProveError(f"entry {name!r}: one of {', '.join(names)}")
    paper_record = record and d.source is None  # the package's record; a user's: its floors
    if record and d.source is None and d.prefix != "hqsym":
        raise ProveError("--record: a design without a file has no place for its floors")
    gen = folder if folder is not None else design_dir(d)
    header = gen / f"{d.prefix}_runtime.h"
    if not header.is_file():
        raise ProveError(f"{header}: missing (generate the design with `hqsym generate`)")
    bounds = runtime_bounds(header, d.prefix)
    say = progress or (lambda _text: None)
    accepted = gate.generator_admits() if paper_record else dict(recorded.ADMITS)
    with tempfile.TemporaryDirectory(prefix="hqsym-prove-") as tmp:
        s = _Setup(d, gen, work if work is not None else Path(tmp), bounds,
                   firmware_tree.firmware_dir(), skip_adapter)  # fmt: skip
        _write_inputs(s, precisions)
        hypotheses = gate.judge_hypotheses(_analysed_texts(s), d.prefix, accepted)
        s = replace(s, accepted_at=frozenset((h.file, h.line) for h in hypotheses
                                             if h.accepted))  # fmt: skip
        todo = [(e, p) for p in precisions for e in ENTRIES if e.name in chosen]
        adapter = (s.firmware is not None and _cf_source(s).is_file()
                   and "float32" in precisions)  # fmt: skip
        say("public functions (cc, nm)")
        public = gate.public_functions(_scope_units(s, precisions, adapter))
        functions = prepass(s, precisions, todo, say)
        results = run_entries(s, todo, functions, jobs, say)
        report = ProveReport(str(d.describe()), frama_c_version(), bounds)
        report.entries = [results[(e.name, p)] for e, p in todo]
        if misra:
            say("MISRA C:2012 (cppcheck)")
            report.misra = run_misra(d, gen, s.firmware)
    report.hypotheses = hypotheses
    _judge_gate(report, d, public, precisions, adapter, paper_record, recorded, record)
    if justified is None:
        path = justified_file
        if path is None:
            path = justified_path() if d.source is None else default_justified_file(d)
        have = path is not None and path.is_file()
        rows = parse_justified(path.read_text(encoding="utf-8")) if have and path else []
        report.justified_source = str(path) if have else ""
    else:
        rows = list(justified)
        report.justified_source = "given"
    report.justified = rows
    report.unjustified, report.stale = _judge(report.entries, rows, d.prefix)
    if report.unjustified and justified is None:
        out = justified_file if justified_file is not None else default_justified_file(d)
        if out.exists():  # never over a list someone wrote: the template beside it
            out = out.with_name(f"{out.name.removesuffix('.md')}.template.md")
        out.write_text(justification_template(report, str(d.describe()), d.prefix),
                       encoding="utf-8")  # fmt: skip
        report.justified_template = str(out)
    if paper_record and report.passed:
        _write_record(report, d, public, recorded)
    elif record and report.passed:
        _write_floors(report, d)
    report.seconds = time.perf_counter() - started
    return report


def _judge_gate(report: ProveReport, d: Design, public: dict[str, str],
                precisions: Sequence[Precision], adapter: bool, record: bool,
                recorded: Any, floors_record: bool = False) -> None:  # fmt: skip
    """The gate's verdicts into ``report``: hypotheses, scope, removed entry points, floors
    (``record``: the paper's record is being written; ``floors_record``: a design's floors)."""
    for h in report.hypotheses:
        if not h.accepted:
            report.gate.append(
                gate.GateFailure(
                    "hypothesis",
                    f"{h.file}:{h.line}: /*@ {h.text} "
                    "*/ is not a recorded admit (its sha256 "
                    f"{h.digest[:12]}... is not in the record)",
                )
            )
    ok = [e for e in report.entries if e.status == "ok"]
    ran = {f"{e.entry}/{e.precision}" for e in ok}
    reached: dict[str, set[str]] = {}
    for e in ok:
        for fn in e.functions_reached:
            reached.setdefault(fn, set()).add(f"{e.entry}/{e.precision}")
    reasons = {f"{e.entry}/{e.precision}": f"{e.status} ({e.reason})" for e in report.entries
               if e.status != "ok"}  # fmt: skip
    scope_record: dict[str, list[str]] = {} if record else dict(recorded.SCOPE)
    if not adapter:  # the adapter's entry did not run: its share of the recorded scope is moot
        scope_record = {k: [x for x in v if not x.startswith("cf_update/")]
                        for k, v in scope_record.items()}  # fmt: skip
        scope_record = {k: v for k, v in scope_record.items() if v}
        if "float32" in precisions:
            report.not_proven.append("the adapter's functions (hqsym_crazyflie.c): "
                                     "cf_update did not run")  # fmt: skip
    fails, missing = gate.judge_scope(public, reached, ran, d.prefix, scope_record, reasons)
    report.gate += fails
    report.not_proven += [f"not analysed in this run: {m}" for m in missing]
    report.excluded = {
        gate.canonical(f, d.prefix): gate.EXCLUDED[gate.canonical(f, d.prefix)]
        for f in public
        if gate.canonical(f, d.prefix) in gate.EXCLUDED
    }
    if not record:
        checked = set(public.values())
        compiled = {k: v for k, v in scope_record.items()
                    if any(x.endswith(f"/{q}") for x in v for q in precisions)}  # fmt: skip
        report.gate += gate.judge_removed(set(public), d.prefix, compiled, checked,
                                          dict(recorded.FILES))  # fmt: skip
        report.gate += gate.judge_entries(list(recorded.ENTRIES))
    for e in report.entries:
        if e.status == "skipped":
            report.not_proven.insert(0, f"{e.entry} ({e.precision}) {e.reason}")
    measured = _coverage_by_entry(report)
    design = _design_digest(d)
    path = floors_file(d)
    users = read_floors(path) if path is not None and not floors_record else None
    if record or floors_record:
        report.floors = "not applied (--record records them)"
    elif design == recorded.DESIGN:
        report.gate += gate.judge_floors(dict(recorded.COVERAGE), measured)
        report.floors = (f"each entry at least its recorded coverage minus {gate.FLOOR_MARGIN:g} "
                         "point (hqsym/tools/prove/record.py)")  # fmt: skip
    elif users is not None and users[0] == design:
        report.gate += gate.judge_floors(users[1], measured)
        report.floors = (f"each entry at least its recorded coverage minus {gate.FLOOR_MARGIN:g} "
                         f"point ({path})")  # fmt: skip
    elif users is not None:
        report.floors = (f"{path} was recorded for another version of the design; after a "
                         "passing run, record again: "
                         "hqsym prove --design FILE --record")  # fmt: skip
        report.not_proven.append(f"coverage floors: {report.floors}")
    else:
        where = f" (they go to {path})" if path is not None else ""
        report.floors = (f"none recorded for {d.describe()}: after a passing run, record them "
                         f"with hqsym prove --design FILE --record{where}")  # fmt: skip
        report.not_proven.append(f"coverage floors: {report.floors}")
    for prec in precisions:
        keys: dict[str, bool] = {}
        for e in ok:
            if e.precision != prec:
                continue
            for all_keys, hit in e.statement_keys.values():
                for k in all_keys:
                    keys[k] = keys.get(k, False) or k in hit
        if keys:
            report.total_coverage[prec] = (sum(keys.values()), len(keys))


def _write_floors(report: ProveReport, d: Design) -> None:
    """A user's design's floors file (:func:`floors_file`): its digest and the coverage of each
    entry that ran; the next runs of the same design judge their coverage against it."""
    path = floors_file(d)
    assert path is not None
    coverage = _coverage_by_entry(report)
    tableio.write_atomic(path, json.dumps({"design": _design_digest(d),
                                           "coverage": dict(sorted(coverage.items()))},
                                          indent=1) + "\n")  # fmt: skip
    report.recorded_to = str(path)


def _write_record(report: ProveReport, d: Design, public: dict[str, str], recorded: Any) -> None:
    """Merge the run into hqsym/tools/prove/record.py: the generator's admits, the coverage and
    scope of the entries run (the others' kept), the entry table, the design."""
    ran = {f"{e.entry}/{e.precision}" for e in report.entries if e.status == "ok"}
    coverage = {k: v for k, v in recorded.COVERAGE.items() if k in ran or k.split("/")[0]
                in entry_names()}  # fmt: skip
    coverage.update(_coverage_by_entry(report))
    scope = {k: [x for x in v if x not in ran] for k, v in recorded.SCOPE.items()}
    files = dict(recorded.FILES)
    for e in report.entries:
        if e.status != "ok":
            continue
        for fn in e.functions_reached:
            if fn in public:
                scope.setdefault(fn, []).append(f"{e.entry}/{e.precision}")
                files[fn] = public[fn]
    scope = {k: sorted(set(v)) for k, v in scope.items() if v}
    files = {k: v for k, v in files.items() if k in scope}
    gate.record_path().write_text(gate.record_source({
        "design": _design_digest(d), "admits": gate.generator_admits(),
        "coverage": coverage, "scope": scope, "files": files, "entries": list(entry_names())}),
        encoding="utf-8")  # fmt: skip
    report.recorded_to = str(gate.record_path())

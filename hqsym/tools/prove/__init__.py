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
* the hypotheses: the code generator's ACSL ``admit``s (only ``hq_tanh``'s and
  ``unit_quaternion``'s, what an interval analysis cannot relate: :data:`ADMITTED_FUNCTIONS`;
  any other fails the run);
* statement coverage: which statements EVA reached, and each unreached statement with why;
* the EVA options (the same list for every entry of a mode, :func:`eva_options`) and the time.

Two kinds of entries (:data:`ENTRIES`):

* ``finite`` entries run EVA with its default ``-warn-special-float non-finite``: every operation
  that may produce NaN or Inf is an alarm, for every input in the accepted set (``update``,
  ``update_params``, ``update_retuned``, ``jump_test``);
* ``ub`` entries run with ``-warn-special-float none``: NaN and Inf propagate silently, and every
  remaining alarm is undefined behaviour, for *any* input bits (``init``, ``set_params``,
  ``params_valid``, ``update_any``, ``set_logic``, ``law_eval``, ``cf_update``).

The verdict (:attr:`ProveReport.passed`, ``hqsym prove`` exits 1 otherwise): no undefined-behaviour
alarm, every check proven, no ``admit`` outside ``hq_tanh`` and ``unit_quaternion``, and every
non-finite alarm inside the justified list of ``docs/runtime.md`` (the fenced ``prove-justified``
block: per entry, precision, file, function, the number of alarms measured there and their
cause; :func:`parse_justified`). The MISRA C:2012 part (:func:`run_misra`) runs cppcheck's MISRA
addon over the same C and counts by rule.

The package, by responsibility: :mod:`~hqsym.tools.prove.entries` (the entry table, the bounds,
the EVA options, the parameter boxes), :mod:`~hqsym.tools.prove.drivers` (the C drivers and the
libm models), :mod:`~hqsym.tools.prove.frama_c` (running Frama-C and reading its results),
:mod:`~hqsym.tools.prove.misra` (cppcheck's MISRA addon), :mod:`~hqsym.tools.prove.report` (the
results, the justified list, the text report); :func:`prove` here runs them in order.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from hqsym.designs.design import Design, default_design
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
    ADMITTED_FUNCTIONS,
    CHECK_KINDS,
    CONTRACT_KINDS,
    FRAMA_C,
    HYPOTHESIS_KIND,
    NON_FINITE_KINDS,
    RUN_TIMEOUT,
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
    justified_path,
    parse_justified,
)

__all__ = [
    "ADMITTED_FUNCTIONS",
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
    "driver_bounds",
    "driver_source",
    "entry_names",
    "eva_options",
    "format_report",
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


def prove(
    design: Design | None = None,
    precisions: Sequence[Precision] = ("double", "float32"),
    entries: Iterable[str] | None = None,
    *,
    folder: Path | None = None,
    work: Path | None = None,
    justified: Sequence[Justified] | None = None,
    misra: bool = True,
    jobs: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> ProveReport:
    """Run EVA on every entry of :data:`ENTRIES` (or the named ``entries``) at each precision, for
    ``design`` (default: the paper's) from its generated ``folder`` (default:
    :func:`hqsym.runtime.design_dir`); ``justified`` defaults to docs/runtime.md's list; with
    ``misra``, cppcheck's MISRA addon too. ``jobs`` Frama-C runs in parallel (default: the
    cores). ``progress`` hears one line per phase, the first before any Frama-C process starts:
    each precision's pre-pass, the start of the EVA runs and each run as it ends, MISRA.
    :class:`ProveError` for a missing tool or folder, in one line."""
    from hqsym.bindings.runtime import design_dir
    from hqsym.simulation import firmware_tree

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
    gen = folder if folder is not None else design_dir(d)
    header = gen / f"{d.prefix}_runtime.h"
    if not header.is_file():
        raise ProveError(f"{header}: missing (generate the design with `hqsym generate`)")
    bounds = runtime_bounds(header, d.prefix)
    say = progress or (lambda _text: None)
    with tempfile.TemporaryDirectory(prefix="hqsym-prove-") as tmp:
        s = _Setup(d, gen, work if work is not None else Path(tmp), bounds,
                   firmware_tree.firmware_dir())  # fmt: skip
        _write_inputs(s, precisions)
        todo = [(e, p) for p in precisions for e in ENTRIES if e.name in chosen]
        functions = prepass(s, precisions, todo, say)
        results = run_entries(s, todo, functions, jobs, say)
        report = ProveReport(str(d.describe()), frama_c_version(), bounds)
        report.entries = [results[(e.name, p)] for e, p in todo]
        if misra:
            say("MISRA C:2012 (cppcheck)")
            report.misra = run_misra(d, gen, s.firmware)
    if justified is None:
        path = justified_path()
        rows = parse_justified(path.read_text(encoding="utf-8")) if path else []
        report.justified_source = str(path) if path else ""
    else:
        rows = list(justified)
        report.justified_source = "given"
    report.justified = rows
    report.unjustified, report.stale = _judge(report.entries, rows, d.prefix)
    report.seconds = time.perf_counter() - started
    return report

"""Running Frama-C: the drivers and models written into the work folder, the pre-pass that lists the
analysed functions, one EVA run per entry and precision, and what is read back from it (the report
plugin's CSV of alarms, the metrics' coverage, the server's dead code with the reason of every
unreached statement).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hqsym.codegen import rename
from hqsym.designs.design import Design
from hqsym.tools.prove.drivers import (
    cf_driver_source,
    driver_source,
    extra_driver_source,
    libm_model_source,
)
from hqsym.tools.prove.entries import Bounds, Entry, Mode, Precision, ProveError, eva_options
from hqsym.tools.prove.report import Alarm, EntryResult, Unreached

FRAMA_C = "frama-c"
"""The Frama-C executable (Debian: ``apt-get install frama-c-base``; Frama-C 25 Manganese)."""
RUN_TIMEOUT = 900.0
"""Seconds one Frama-C run may take before it is an error."""
NON_FINITE_KINDS = frozenset({"is_nan_or_infinite", "is_nan"})
"""EVA's alarm kinds for a value that may be NaN or infinite."""
CONTRACT_KINDS = frozenset({"assigns clause", "from clause", "postcondition", "termination clause",
                            "exit clause", "complete behaviors", "disjoint behaviors",
                            "allocates clause", "frees clause"})  # fmt: skip
"""Properties of library specifications that Frama-C considers without proving: not alarms."""
CHECK_KINDS = frozenset({"user check", "check", "assertion", "user assertion"})
"""The driver's own annotations."""
HYPOTHESIS_KIND = "user hypothesis"
"""The report plugin's kind of an ACSL ``admit``: a property EVA assumes without proving it."""
_PROVE_PREFIX = "prv_"
"""The driver's helper functions (excluded from coverage)."""
_MODEL_FUNCTIONS = frozenset({"fabs", "fabsf", "tanh", "tanhf", "expm1", "expm1f"})


def frama_c_version() -> str:
    """``frama-c -version`` (e.g. ``25.0-beta (Manganese)``)."""
    proc = subprocess.run([FRAMA_C, "-version"], capture_output=True, text=True, check=False)
    return proc.stdout.strip() or proc.stderr.strip()


@dataclass(frozen=True)
class _Setup:
    design: Design
    folder: Path
    work: Path
    bounds: Bounds
    firmware: Path | None
    skip_adapter: bool = False
    accepted_at: frozenset[tuple[str, int]] = frozenset()
    """``(file, line)`` of every accepted admit (gate.judge_hypotheses)."""


def _group(entry: Entry) -> str:
    return "adapter" if entry.adapter else "extra" if entry.extra else "runtime"


def _driver(s: _Setup, precision: Precision, group: str) -> Path:
    name = {"adapter": "prove_cf_driver.c", "extra": "prove_extra_driver.c"}.get(
        group, "prove_driver.c"
    )
    return s.work / precision / name


def _sources(s: _Setup, precision: Precision, group: str = "runtime") -> list[Path]:
    """The design's generated files an entry of ``group`` analyses (with the adapter's for
    ``adapter``, added by the caller)."""
    suffix = "_f32" if precision == "float32" else ""
    p = s.design.prefix
    if group == "extra":
        names = [f"{p}_diagnostics{suffix}.c", f"{p}_plant_step{suffix}.c"]
    else:
        names = [f"{p}_runtime.c", f"{p}_control_law{suffix}.c", f"{p}_jump_test{suffix}.c",
                 f"{p}_params_valid{suffix}.c"]  # fmt: skip
    paths = [s.folder / n for n in names]
    missing = [q for q in paths if not q.is_file()]
    if missing:
        raise ProveError(f"{missing[0]}: missing (generate the design with `hqsym generate`)")
    return paths


def _cf_source(s: _Setup) -> Path:
    return s.folder / "crazyflie" / f"{s.design.prefix}_crazyflie.c"


def _cpp_args(s: _Setup, precision: Precision, adapter: bool) -> list[str]:
    args = [f"-I{s.folder}"]
    if precision == "float32":
        args.append(rename("-DHQSYM_FLOAT32", s.design.prefix))  # the runtime's switch
    if adapter and s.firmware is not None:
        from hqsym.simulation import firmware_tree as firmware

        args += [f"-I{s.folder / 'crazyflie'}", "-include", str(s.firmware / firmware.AUTOCONF),
                 *firmware.include_flags(s.firmware)]  # fmt: skip
    return args


def _frama_c(args: Sequence[str], log: Path, timeout: float = RUN_TIMEOUT) -> int:
    with log.open("w", encoding="utf-8") as out:
        try:
            proc = subprocess.run([FRAMA_C, *args], stdout=out, stderr=subprocess.STDOUT,
                                  timeout=timeout, check=False)  # fmt: skip
        except subprocess.TimeoutExpired:
            raise ProveError(f"frama-c ran longer than {timeout:g} s (log: {log})") from None
    return proc.returncode


def _defined_functions(s: _Setup, files: Sequence[Path], cpp: Sequence[str], work: Path,
                       machdep: str) -> list[str]:  # fmt: skip
    """The functions the files define (Frama-C's own parse: a metrics pre-pass)."""
    out = work / "functions.json"
    log = work / "functions.log"
    rc = _frama_c(["-machdep", machdep, f"-cpp-extra-args={' '.join(cpp)}", *map(str, files),
                   "-metrics", "-metrics-output", str(out)], log)  # fmt: skip
    if rc != 0 or not out.is_file():
        raise ProveError(f"frama-c could not parse the sources: {_first_error(log)} "
                         f"(log: {log})")  # fmt: skip
    data = json.loads(out.read_text(encoding="utf-8"))
    names = [next(iter(d)) for d in data.get("defined-functions", [])]
    return [n for n in names if not n.startswith(("Frama_C_", "__fc_", "__FC_"))]


def _first_error(log: Path) -> str:
    text = log.read_text(encoding="utf-8", errors="replace") if log.is_file() else ""
    for line in text.splitlines():
        if "User Error" in line or "Error:" in line or "fatal" in line.lower():
            return " ".join(line.split())[:300]
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return " ".join(lines[-1].split())[:300] if lines else "no output"


def _machdep(entry: Entry) -> str:
    # the runtime on the hosts the bindings and the SITL run on (LP64); the adapter on the
    # Crazyflie's Cortex-M4F (ILP32)
    return "x86_32" if entry.adapter else "x86_64"


_REASONS: tuple[tuple[str, str, str], ...] = (
    (r"params_valid_body", r".", "a branch of the generated parameter rule that this entry's "
     "parameters do not take (valid parameters: no failure code is assigned)"),
    (r".", r"== NULL|!= NULL|NULL\)|ERR_NULL", "a NULL-pointer guard: this entry passes valid "
     "pointers there"),
    (r".", r"NOT_INITIALIZED|magic", "the uninitialised-controller guard: this entry initialises "
     "the controller"),
    (r".", r"ERR_STATE|has_prev != 0", "a corrupt-state guard: this entry's state is one update "
     "can reach"),
    (r".", r"ERR_STALE|stale_t|last_meas", "the stale-sensor monitor: off (stale_time = 0) in "
     "this entry's parameters"),
    (r".", r"thrust_max|rate_max|LIMITED_THRUST|LIMITED_RATE|clamp", "a command limit: off (0) "
     "in this entry's parameters"),
    (r".", r"ERR_NUMERIC", "reached only through a non-finite law output or state, which this "
     "entry's non-finite alarms stand for (EVA ends a path at its alarm)"),
    (r".", r"ERR_PARAM|valid ==", "a parameter rejection: this entry's parameters are valid"),
    (r".", r"ERR_DT|ERR_SETPOINT|ERR_MEASUREMENT", "an input-bound rejection: this entry's "
     "inputs are within the bounds"),
    (r".", r"default:|case ", "a switch case this entry's values never take"),
)  # fmt: skip
"""``(function pattern, statement pattern, reason)``: the first match explains an unreached
statement; :func:`_reason` has the fallback."""


def _reason(entry: Entry, function: str, statement: str) -> str:
    for fpattern, spattern, text in _REASONS:
        if re.search(fpattern, function) and re.search(spattern, statement):
            if fpattern != "." and entry.name in ("init", "set_params", "params_valid",
                                                  "update_params", "update_retuned"):  # fmt: skip
                continue  # those entries give the rule any parameters
            return text
    if entry.mode == "finite":
        return (f"not reachable from this entry's inputs ({entry.name}); EVA's dead-code "
                "verdict is sound for the set, except behind a non-finite alarm, where EVA "
                "ends the path")  # fmt: skip
    return f"not reachable from this entry's inputs ({entry.name}); EVA's verdict is sound"


def _markers(node: Any, acc: dict[str, None]) -> None:
    """Every ``#sN`` statement marker of a printed function (a tagged-text tree)."""
    if isinstance(node, list):
        if node and isinstance(node[0], str) and node[0].startswith("#s"):
            acc[node[0]] = None
        for child in node:
            _markers(child, acc)


def _parse_metrics(log_text: str) -> tuple[set[str], set[str]]:
    """``(reached, unreached)`` function names of the metrics' Eva coverage section."""
    reached = set(re.findall(r"^\s+(\w+): \d+ stmts out of \d+", log_text, re.M))
    unreached: set[str] = set()
    m = re.search(r"Unreached functions \(\d+\) =\n(.*?)\n\[", log_text, re.S)
    if m:
        for names in re.findall(r">:\s*([^\n]*)", m.group(1)):
            unreached.update(n for n in re.split(r"[;\s]+", names) if n)
    return reached, unreached


def _csv_alarms(path: Path, driver: str, mode: Mode,
                accepted_at: frozenset[tuple[str, int]] = frozenset()
                ) -> tuple[list[Alarm], int, list[Alarm]]:  # fmt: skip
    """``(alarms, checks proven, hypotheses)`` from the report plugin's CSV: a hypothesis at
    the ``(file, line)`` of an accepted admit (``accepted_at``, the text gate's) is a
    hypothesis, any other is an unproven check."""
    alarms: list[Alarm] = []
    hypotheses: list[Alarm] = []
    proven = 0
    lines = path.read_text(encoding="utf-8").splitlines()
    for row in lines[1:]:
        cols = row.split("\t")
        if len(cols) < 7:
            continue
        _dir, file, line, function, kind, status, prop = cols[:7]
        base = Path(file).name
        if kind in CHECK_KINDS and base == driver:
            if status.startswith("Valid"):
                proven += 1
            elif status not in ("Dead",):
                alarms.append(Alarm(base, int(line or 0), function, kind, "check", status, prop))
            continue
        if kind == HYPOTHESIS_KIND:
            if status.startswith("Dead"):
                continue
            if (base, int(line or 0)) in accepted_at:
                hypotheses.append(Alarm(base, int(line or 0), function, kind, "hypothesis",
                                        status, prop))  # fmt: skip
            else:
                alarms.append(Alarm(base, int(line or 0), function, kind, "check", status, prop))
            continue
        if (status.startswith(("Valid", "Considered valid")) or status.startswith("Dead")
                or kind in CONTRACT_KINDS):  # fmt: skip
            continue
        # with -warn-special-float none, EVA's is_nan_or_infinite alarms are the conversions
        # of a non-finite value to an integer: undefined behaviour
        finite_mode = mode == "finite"
        klass = "non-finite" if kind in NON_FINITE_KINDS and finite_mode else "undefined behaviour"
        alarms.append(Alarm(base, int(line or 0), function, kind, klass, status, prop))
    return alarms, proven, hypotheses


def _run_entry(s: _Setup, entry: Entry, precision: Precision,
               functions: dict[tuple[str, str], list[str]]) -> EntryResult:  # fmt: skip
    result = EntryResult(entry.name, precision, entry.mode, entry.inputs,
                         eva_options=eva_options(entry.mode))  # fmt: skip
    if entry.adapter:
        if precision != "float32":
            result.status, result.reason = "n/a", "the adapter is float32 only"
            return result
        why = ""
        if s.firmware is None:
            why = ("CRAZYFLIE_FIRMWARE_DIR does not name the firmware: the adapter's tick is not "
                   "analysed (set it, or pass --skip-adapter)")  # fmt: skip
        elif not _cf_source(s).is_file():
            why = (f"{_cf_source(s)}: no adapter (generate the design with --crazyflie, point "
                   "--generated at the folder that has it, or pass --skip-adapter)")  # fmt: skip
        if why:
            result.status = "skipped" if s.skip_adapter else "error"
            result.reason = f"skipped by --skip-adapter: {why}" if s.skip_adapter else why
            return result
    start = time.perf_counter()
    work = s.work / precision / entry.name
    work.mkdir(parents=True, exist_ok=True)
    driver = _driver(s, precision, _group(entry))
    files = [driver, s.work / "prove_libm_model.c", *_sources(s, precision, _group(entry))]
    if entry.adapter:
        files.append(_cf_source(s))
    cpp = _cpp_args(s, precision, entry.adapter)
    key = (precision, _group(entry))
    if key not in functions:
        (s.work / precision / _group(entry)).mkdir(parents=True, exist_ok=True)
        functions[key] = _defined_functions(
            s, files, cpp, s.work / precision / _group(entry), _machdep(entry)
        )
    ours = [f for f in functions[key] if not f.startswith((_PROVE_PREFIX, "prove_"))
            and f not in _MODEL_FUNCTIONS]  # fmt: skip
    batch = work / "batch.json"
    requests: list[dict[str, Any]] = []
    for f in ours:
        requests.append({"id": f"dead:{f}", "request": "plugins.eva.general.getDeadCode",
                         "data": f})  # fmt: skip
        requests.append({"id": f"print:{f}", "request": "kernel.ast.printFunction", "data": f})
    requests.append({"id": "markers", "request": "kernel.ast.fetchMarkerInfo", "data": 10**7})
    batch.write_text(json.dumps(requests), encoding="utf-8")
    csv = work / "alarms.csv"
    log = work / "frama-c.log"
    for stale in (csv, work / "batch.out.json"):
        stale.unlink(missing_ok=True)
    args = ["-machdep", _machdep(entry), f"-cpp-extra-args={' '.join(cpp)}", *map(str, files),
            "-main", entry.function, *result.eva_options, "-eva-no-print",
            "-eva-msg-key=-summary", "-then", "-report-csv", str(csv), "-metrics",
            "-metrics-eva-cover", "-then", "-server-batch", str(batch)]  # fmt: skip
    _frama_c(args, log)
    result.seconds = time.perf_counter() - start
    log_text = log.read_text(encoding="utf-8", errors="replace")
    out_json = work / "batch.out.json"
    if not csv.is_file() or not out_json.is_file() or "[eva] done for function" not in log_text:
        result.status = "error"
        result.reason = f"frama-c failed: {_first_error(log)} (log: {log})"
        return result
    if re.search(r"NON TERMINATING FUNCTION|degeneration occurred", log_text):
        result.status = "error"
        result.reason = (f"EVA found no terminating path through {entry.function} or degenerated "
                         f"(log: {log})")  # fmt: skip
        return result
    result.alarms, result.checks_proven, result.hypotheses = _csv_alarms(
        csv, driver.name, entry.mode, s.accepted_at
    )
    _coverage(result, entry, json.loads(out_json.read_text(encoding="utf-8")), log_text,
              {p.name for p in files[2:]})  # fmt: skip
    return result


def _coverage(result: EntryResult, entry: Entry, answers: list[dict[str, Any]], log_text: str,
              analysed: set[str]) -> None:  # fmt: skip
    reached_fns, unreached_fns = _parse_metrics(log_text)
    result.functions_reached = sorted(reached_fns)
    info: dict[str, dict[str, Any]] = {}
    dead: dict[str, list[str]] = {}
    printed: dict[str, list[str]] = {}
    for answer in answers:
        ident = str(answer.get("id", ""))
        data = answer.get("data")
        if ident == "markers" and isinstance(data, dict):
            for row in data.get("updated", []):
                info[row["key"]] = row
        elif ident.startswith("dead:") and isinstance(data, dict):
            dead[ident[5:]] = list(data.get("unreachable", []))
        elif ident.startswith("print:") and data is not None:
            acc: dict[str, None] = {}
            _markers(data, acc)
            printed[ident[6:]] = list(acc)
    total = reached = 0
    seen: set[tuple[str, int, str]] = set()
    for fn, stmts in sorted(printed.items()):
        if fn not in reached_fns and fn not in unreached_fns:
            continue  # not callable from this entry
        files = {Path(info[m]["sloc"]["file"]).name for m in stmts if m in info}
        if not files & analysed:
            continue
        gone = set(dead.get(fn, stmts if fn in unreached_fns else []))
        keys: list[str] = []
        for m in stmts:
            row = info.get(m, {})
            sloc = row.get("sloc", {})
            base = f"{Path(str(sloc.get('file', ''))).name}:{sloc.get('line', 0)}:{fn}"
            keys.append(f"{base}#{sum(k.startswith(base + '#') for k in keys)}")
        result.statement_keys[fn] = (keys, {k for k, m in zip(keys, stmts, strict=True)
                                            if m not in gone})  # fmt: skip
        total += len(stmts)
        reached += len(stmts) - len(gone & set(stmts))
        if fn in unreached_fns:
            result.unreached_functions.append(fn)
        for m in stmts:
            if m not in gone or m not in info:
                continue
            row = info[m]
            text = " ".join(str(row.get("descr", "")).split())
            if text.startswith("{") or not text:
                continue  # a block: its statements are listed
            where = (Path(row["sloc"]["file"]).name, int(row["sloc"]["line"]), fn)
            if where in seen:
                continue
            seen.add(where)
            result.unreached.append(Unreached(where[0], where[1], fn, text[:160],
                                              _reason(entry, fn, text)))  # fmt: skip
    result.statements, result.statements_reached = total, reached
    result.unreached.sort(key=lambda u: (u.file, u.line))


def _write_inputs(s: _Setup, precisions: Sequence[Precision]) -> None:
    s.work.mkdir(parents=True, exist_ok=True)
    (s.work / "prove_libm_model.c").write_text(libm_model_source(), encoding="utf-8")
    text = driver_source(s.design, s.bounds)
    for p in precisions:
        (s.work / p).mkdir(parents=True, exist_ok=True)
        (s.work / p / "prove_driver.c").write_text(text, encoding="utf-8")
        (s.work / p / "prove_extra_driver.c").write_text(extra_driver_source(s.design),
                                                         encoding="utf-8")  # fmt: skip
        (s.work / p / "prove_cf_driver.c").write_text(cf_driver_source(s.design),
                                                      encoding="utf-8")  # fmt: skip


def prepass(s: _Setup, precisions: Sequence[Precision], todo: Sequence[tuple[Entry, Precision]],
            say: Callable[[str], None]) -> dict[tuple[str, str], list[str]]:  # fmt: skip
    """The functions Frama-C finds in the files of each precision and group of entries (the
    runtime's, the adapter's, the extra ones), by ``(precision, group)``: one parse each, before
    the parallel runs that share them; ``say`` hears each before its Frama-C process starts."""
    functions: dict[tuple[str, str], list[str]] = {}
    names = {"runtime": "", "adapter": ", the Crazyflie adapter",
             "extra": ", the diagnostics and the plant step"}  # fmt: skip
    for p in precisions:
        for group in ("runtime", "adapter", "extra"):
            sample = next((e for e, q in todo if q == p and _group(e) == group), None)
            adapter = group == "adapter"
            if sample is None or (adapter and (p != "float32" or s.firmware is None
                                               or not _cf_source(s).is_file())):  # fmt: skip
                continue
            say(f"preprocessing {p}{names[group]}")
            files = [_driver(s, p, group), s.work / "prove_libm_model.c",
                     *_sources(s, p, group)]  # fmt: skip
            if adapter:
                files.append(_cf_source(s))
            cpp = _cpp_args(s, p, adapter)
            (s.work / p / group).mkdir(parents=True, exist_ok=True)
            functions[(p, group)] = _defined_functions(s, files, cpp, s.work / p / group,
                                                       _machdep(sample))  # fmt: skip
    return functions


LONG_RUNS = ("cf_update", "update", "update_params", "update_retuned", "update_any")
"""The entries that take longest: started first, so that the pool ends together."""


def run_entries(s: _Setup, todo: Sequence[tuple[Entry, Precision]],
                functions: dict[tuple[str, str], list[str]], jobs: int | None,
                say: Callable[[str], None]) -> dict[tuple[str, str], EntryResult]:  # fmt: skip
    """EVA on every ``(entry, precision)`` of ``todo``, ``jobs`` runs at a time (default: the
    cores), the longest first; by ``(entry name, precision)``. ``say`` hears the start and each
    run as it ends."""
    order = sorted(todo, key=lambda t: t[0].name not in LONG_RUNS)
    workers = max(1, jobs or os.cpu_count() or 1)
    say(f"EVA: {len(order)} runs, {min(workers, len(order))} at a time (the longest first)")
    lock = threading.Lock()
    done = 0

    def one(item: tuple[Entry, Precision]) -> EntryResult:
        nonlocal done
        res = _run_entry(s, item[0], item[1], functions)
        with lock:
            done += 1
            how = f"{res.seconds:.0f} s" if res.status == "ok" else res.status
            say(f"EVA {done}/{len(order)}: {item[0].name} ({item[1]}) {how}")
        return res

    results: dict[tuple[str, str], EntryResult] = {}
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for item, res in zip(order, pool.map(one, order), strict=True):
            results[(item[0].name, item[1])] = res
    return results

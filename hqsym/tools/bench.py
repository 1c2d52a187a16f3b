"""Host benchmarks (``hqsym bench``): measured side by side in one run, never pass/fail.

* **Instruction counts** (callgrind, when valgrind is installed): instructions per call of
  ``hqsym_update``, the law alone (in-flight states: ``z != 0``, both ``h``), a rejected call and
  the Lee baseline, built with the same compiler and flags (``-O2``). These are exact and
  repeatable; the ratios ``update_vs_lee_ir_O2`` and ``law_vs_lee_ir`` carry their targets, and
  ``update_vs_lee_ir_O3`` the same update and Lee built with plain ``-O3`` (CMake's Release
  default, without ``-march=native``). For the
  paper's design the algebraic-saturation variant (the lean embedded design's law) is measured too
  (``lean_update_vs_lee_ir``). A breakdown says where the instructions of an update go.
* **Time**: ``c_runtime/tools/bench/bench_update.c`` runs the implementations in interleaved
  rounds (A B C D E A B C ...), at ``-O2`` and at ``-O3 -march=native`` (each against a Lee built
  with the same flags); each figure is the median over the rounds with its min-max spread, and
  each ratio is taken per round, so drift of the shared machine cancels.
* **Python**: the CasADi function (plain call and buffer path) and the Python reference step,
  interleaved the same way; and the simulations, as milliseconds per simulated second.
* **hqsym eval**: rows per second end to end, file to file (``hqsym eval IN.csv --output
  OUT.csv``), per backend, with and without the diagnostics; and, for the C backend with the
  diagnostics, each stage alone (read and check, the law, format and write), so that the end to
  end figure can be read against its parts. ``only="eval"`` (``hqsym bench --only eval``) runs
  just these.
"""

from __future__ import annotations

import json
import re
import shutil
import statistics
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hqsym.bindings.runtime import REQUIRED_CFLAGS, compiler, design_dir, source_dirs
from hqsym.bindings.step import ReferenceController
from hqsym.codegen import rename
from hqsym.designs.design import Design, DesignError, default_design
from hqsym.symbolic.controller import ControllerSpec, build_controller
from hqsym.symbolic.fastcall import FastFunction
from hqsym.symbolic.reference import Circle

__all__ = [
    "COMPILERS",
    "FLAG_SETS",
    "IMPLS",
    "SPEED_TARGETS",
    "TARGETS",
    "BenchResult",
    "Spread",
    "format_table",
    "run",
]

FLAG_SETS: dict[str, list[str]] = {"-O2": ["-O2"], "-O3 -march=native": ["-O3", "-march=native"]}
IMPLS: tuple[str, ...] = ("update", "law", "lee_rate", "lee_torque", "rejected")
"""The C harness's implementations (``bench_update time|ir``)."""
TARGETS: dict[str, float] = {
    "update_vs_lee_ir_O2": 1.5,
    "update_vs_lee_ir_O3": 2.0,
    "law_vs_lee_ir": 1.35,
    "lean_update_vs_lee_ir": 1.5,
}
"""Targets for the x86-64 instruction ratios (double; ``-O2`` unless the name says ``O3``, plain
``-O3``): issue 11's, and Performance, second step's for the update."""
SPEED_TARGETS: dict[str, float] = {
    "update_vs_lee_ir_gcc_O2": 1.25,
    "update_vs_lee_ir_gcc_O3": 1.8,
    "update_vs_lee_ir_clang_O2": 1.5,
    "update_vs_lee_ir_clang_O3": 2.0,
}
"""The x86-64 speed targets of the issue "Code generation on an IR" (item 4): ``hqsym_update``
against the Lee rate step, callgrind instructions, double, both built with the same compiler and
plain ``-O2`` / ``-O3``. Reported in :attr:`BenchResult.speed_targets`, met or not, as
information: instruction counts on x86-64 depend on the compiler's version, so ``hqsym bench``
never fails on them."""
COMPILERS: tuple[str, ...] = ("gcc", "clang")
"""The compilers of :data:`SPEED_TARGETS` (each skipped, with a note, when not installed)."""
O3_FLAGS: list[str] = ["-O3"]
"""The flags of ``update_vs_lee_ir_O3`` (both sides): CMake's Release default."""
_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", *REQUIRED_CFLAGS]
_BENCH_SOURCES = ("tools/bench/bench_update.c", "tools/baselines/lee.c")
_BENCH_HEADERS = ("tools/baselines/lee.h", "tools/baselines/rotation.h", "examples/paper_circle.h")


@dataclass
class Spread:
    """Median and min-max over the rounds."""

    median: float
    low: float
    high: float
    rounds: int

    @classmethod
    def of(cls, values: list[float]) -> Spread:
        """From per-round values."""
        return cls(float(statistics.median(values)), min(values), max(values), len(values))


@dataclass
class BenchResult:
    """Every figure of one run (``to_json`` writes all of them)."""

    design: str = "hqsym"
    rounds: int = 0
    ns: dict[str, Spread] = field(default_factory=dict)
    """ns per call, ``<impl>_<precision>_<flags>`` (e.g. ``update_double_O2``)"""
    ns_ratio_vs_lee: dict[str, Spread] = field(default_factory=dict)
    """per-round ratio to the Lee rate step of the same build"""
    ir: dict[str, float] = field(default_factory=dict)
    """callgrind instructions per call (``-O2``), or empty without valgrind"""
    ir_breakdown: dict[str, float] = field(default_factory=dict)
    """instructions of one update by part (law, libm, validation, lifting, integration, ...)"""
    ratios: dict[str, dict[str, float]] = field(default_factory=dict)
    """``update_vs_lee_ir_O2``, ``update_vs_lee_ir_O3``, ``law_vs_lee_ir``,
    ``lean_update_vs_lee_ir``: value and target"""
    ir_O3: dict[str, float] = field(default_factory=dict)
    """callgrind instructions per call of ``update`` and ``lee_rate`` built with plain ``-O3``"""
    ir_compilers: dict[str, dict[str, Any]] = field(default_factory=dict)
    """callgrind instructions per call of ``update`` and ``lee_rate`` (double) per compiler and
    flags: ``gcc -O2``, ``gcc -O3``, ``clang -O2``, ``clang -O3`` (with the compiler's version)"""
    speed_targets: dict[str, dict[str, Any]] = field(default_factory=dict)
    """:data:`SPEED_TARGETS` with their figures: ``{"value", "target", "met"}`` each
    (information, never a failure)"""
    python_ns: dict[str, Spread] = field(default_factory=dict)
    sim_ms_per_s: dict[str, Spread] = field(default_factory=dict)
    """milliseconds of wall time per simulated second"""
    eval_rows_per_s: dict[str, Spread] = field(default_factory=dict)
    """``hqsym eval`` in process, file in to file out (read, evaluate, write, overlapped on
    threads), with and without the diagnostic columns; targets: 200,000 (C) and 20,000
    (symbolic) on 2 cores"""
    eval_stages_rows_per_s: dict[str, Spread] = field(default_factory=dict)
    """The stages of ``hqsym eval --backend c`` with the diagnostics, each alone in one thread of
    Python (polars may use more): ``read`` (parse and check), ``law`` (the C law and diagnostics,
    the output table), ``write`` (format and write)"""
    eval_cpu: dict[str, dict[str, Spread]] = field(default_factory=dict)
    """``hqsym eval --backend c`` (diagnostics) file to file, the same format in and out, against
    its floor, in CPU seconds (all threads) per million rows, per format (``csv``, ``parquet``,
    ``arrow``): ``eval_cpu_s``; ``floor_cpu_s`` (polars reading the same file and writing the same
    output, already in memory: no computation, measured in the same rounds); ``ratio`` (eval to
    floor, per round); ``rows_per_cpu_s`` (eval's); ``bound_ratio`` (per round, floor plus the
    law alone over the floor: the least the ratio can be without a cheaper law); and under
    ``law`` the law and diagnostics alone (``cpu_s``: the C call on columns in memory)"""
    eval_cpu_targets: dict[str, float] = field(default_factory=dict)
    """The targets of :attr:`eval_cpu`: ``<format>_ratio`` (at most), ``csv_rows_per_cpu_s`` (at
    least)"""
    flags: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> str:
        """As JSON (strict: no NaN)."""
        return json.dumps(asdict(self), indent=2, allow_nan=False)


def _build(
    work: Path,
    flags: list[str],
    float32: bool,
    design: Design,
    tag: str,
    split: bool = False,
    cc: str | None = None,
) -> Path:
    """The harness for ``design``; ``split`` compiles the runtime with its helpers not inlined
    (``-fno-inline``), so that callgrind can attribute its instructions to them; ``cc``: the
    compiler (default: the runtime's, :func:`hqsym.bindings.runtime.compiler`)."""
    _, rt = source_dirs()
    gen, p = design_dir(design), design.prefix
    sfx = "_f32" if float32 else ""
    stage = work / f"src_{p}"
    stage.mkdir(exist_ok=True)
    for name in _BENCH_SOURCES + _BENCH_HEADERS:  # the harness and Lee, renamed to the design
        (stage / Path(name).name).write_text(rename((rt / name).read_text(encoding="utf-8"), p))
    exe = work / f"bench_{tag}{sfx}"
    cmd = [cc or compiler(), *_FLAGS, *flags, f"-I{stage}", f"-I{gen}",
           *(str(stage / Path(n).name) for n in _BENCH_SOURCES),
           str(gen / f"{p}_runtime.c"), str(gen / f"{p}_control_law{sfx}.c"),
           str(gen / f"{p}_params_valid{sfx}.c"), "-lm", "-o", str(exe)]  # fmt: skip
    if float32:
        cmd.insert(1, f"-D{p.upper()}_FLOAT32")
    if split:
        runtime = str(gen / f"{p}_runtime.c")
        obj = work / f"runtime_{tag}.o"
        pre = [compiler(), *_FLAGS, *flags, "-fno-inline", f"-I{gen}", "-c", runtime, "-o",
               str(obj)]  # fmt: skip
        if float32:
            pre.insert(1, f"-D{p.upper()}_FLOAT32")
        subprocess.run(pre, check=True, capture_output=True, text=True)
        cmd[cmd.index(runtime)] = str(obj)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"building the benchmark failed:\n{' '.join(cmd)}\n{proc.stderr}")
    return exe


def _time_rounds(exe: Path, rounds: int) -> dict[str, list[float]]:
    out = subprocess.run([str(exe), "time", str(rounds)], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    per: dict[str, list[float]] = {k: [] for k in IMPLS}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] in per:
            per[parts[1]].append(float(parts[2]))
    return per


def _callgrind(exe: Path, impl: str, reps: int = 4) -> tuple[float, dict[str, float]]:
    """Instructions per call of ``impl`` and, by function, per call."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cg.out"
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
               "--collect-atstart=no", f"--toggle-collect=bench_measured_{impl}", str(exe),
               "ir", impl, str(reps)]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"callgrind failed: {proc.stderr[-500:]}")
        calls = int(proc.stdout.split()[1])
        text = out.read_text()
        total = re.search(r"^(?:summary|totals):\s+(\d+)", text, re.M)
        assert total is not None
        ann = subprocess.run(["callgrind_annotate", "--inclusive=no", str(out)],
                             capture_output=True, text=True).stdout  # fmt: skip
    by_fn: dict[str, float] = {}
    for line in ann.splitlines():
        m = re.match(r"\s*([\d,]+)\s+(?:\([^)]*\)\s+)?(\S+):(\S+)\s", line)
        if m and "PROGRAM TOTALS" not in line:
            name = m.group(3)
            by_fn[name] = by_fn.get(name, 0.0) + int(m.group(1).replace(",", "")) / calls
    return int(total.group(1)) / calls, by_fn


_PARTS: dict[str, str] = {
    "law": r"_control_law\w*$",
    "libm": r"^(tanh|expm1|exp|__expm1\w*|__tanh\w*|__ieee754\w*|sqrt|log1p)",
    "validation": r"^(validate|unit_quaternion|bounded3|finite1|abs_bits|norm2_4)$",
    "lifting": r"^lift$",
    "guards and h": r"^(law_guards|at_h|project)$",
}


def _compiler_version(cc: str) -> str:
    """The first line of ``cc --version``."""
    out = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    return out.splitlines()[0] if out else cc


def _compilers(res: BenchResult, work: Path, des: Design, say: Callable[[str], None]) -> None:
    """:attr:`BenchResult.ir_compilers` and :attr:`BenchResult.speed_targets`: update and Lee
    (double) under each compiler of :data:`COMPILERS` at plain ``-O2`` and ``-O3``."""
    for cc in COMPILERS:
        path = shutil.which(cc)
        if path is None:
            res.notes.append(f"{cc} not installed: no {cc} instruction counts")
            continue
        for opt in ("-O2", "-O3"):
            key = f"{cc} {opt}"
            say(f"counting instructions with {key} (callgrind)")
            exe = _build(work, [opt], False, des, f"{cc}{opt}", cc=path)
            counts = {impl: round(_callgrind(exe, impl)[0], 1) for impl in ("update", "lee_rate")}
            res.ir_compilers[key] = {**counts, "compiler": _compiler_version(path)}
            name = f"update_vs_lee_ir_{cc}_{opt[1:]}"
            value = counts["update"] / counts["lee_rate"]
            res.speed_targets[name] = {"value": value, "target": SPEED_TARGETS[name],
                                       "met": value <= SPEED_TARGETS[name]}  # fmt: skip


def _breakdown(by_fn: dict[str, float]) -> dict[str, float]:
    parts = dict.fromkeys([*_PARTS, "integration, outputs, monitor"], 0.0)
    for name, n in by_fn.items():
        for part, pat in _PARTS.items():
            if re.search(pat, name):
                parts[part] += n
                break
        else:
            parts["integration, outputs, monitor"] += n
    return {k: round(v, 1) for k, v in parts.items()}


def _inputs(n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    src = Circle()
    rows = []
    for k in range(n):
        r = src.at(0.01 * k).vector()
        q = np.r_[1.0, 0.1 * rng.normal(size=3)]
        ms = np.r_[r[0:3] + 0.5 * rng.normal(size=3), r[3:6], q / np.linalg.norm(q)]
        st = np.r_[0.3 * rng.normal(size=3), 1.0 if k % 2 else -1.0, 0.2 * rng.normal(size=3)]
        rows.append((r, ms, st))
    return rows


def _interleaved(fns: dict[str, Callable[[], None]], calls: int, rounds: int) -> dict[str, Spread]:
    per: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for key, fn in fns.items():
            t0 = time.perf_counter_ns()
            fn()
            per[key].append((time.perf_counter_ns() - t0) / calls)
    return {k: Spread.of(v) for k, v in per.items()}


def run(
    design: Design | None = None,
    rounds: int = 30,
    progress: Callable[[str], None] | None = None,
    eval_rows: int = 100_000,
    only: Literal["all", "eval"] = "all",
) -> BenchResult:
    """Build and run every benchmark for ``design`` (default: the paper's; it must emit both
    precisions), or with ``only="eval"`` just ``hqsym eval``'s; ``rounds`` >= 3 interleaved rounds
    per timing; ``eval_rows`` rows in the eval file. Returns the figures."""
    des = design if design is not None else default_design()
    if set(des.precisions) != {"double", "float32"}:
        where = str(des.source.path) if des.source is not None else f"design {des.prefix}"
        raise DesignError(f"{where}: emits {', '.join(des.precisions)} only; the benchmark "
                          "compares double and float32 (emit both)")  # fmt: skip
    if rounds < 3:
        raise ValueError(f"rounds = {rounds}: at least 3")
    if only not in ("all", "eval"):
        raise ValueError(f"only = {only!r}: 'all' or 'eval'")
    if eval_rows < 1:
        raise ValueError(f"eval_rows = {eval_rows}: at least 1")
    say = progress if progress is not None else (lambda _s: None)
    res = BenchResult(design=f"{des.prefix} ({des.digest()})", rounds=rounds)
    if only == "eval":
        _eval_bench(res, des, des.default_params(), rounds, eval_rows, say)
        return res
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        exes: dict[tuple[str, bool], Path] = {}
        for label, flags in FLAG_SETS.items():
            for f32 in (False, True):
                say(f"building {label} {'float32' if f32 else 'double'}")
                exes[(label, f32)] = _build(work, flags, f32, des, label.replace(" ", ""))
            res.flags[label] = " ".join(_FLAGS + flags)
        for (label, f32), exe in exes.items():
            say(f"timing {label} {'float32' if f32 else 'double'} ({rounds} rounds)")
            per = _time_rounds(exe, rounds)
            tag = f"{'float32' if f32 else 'double'}_{_TAGS[label]}"
            for impl, vals in per.items():
                res.ns[f"{impl}_{tag}"] = Spread.of(vals)
                ratios = [a / b for a, b in zip(vals, per["lee_rate"], strict=True)]
                res.ns_ratio_vs_lee[f"{impl}_{tag}"] = Spread.of(ratios)
        if shutil.which("valgrind") and shutil.which("callgrind_annotate"):
            say("counting instructions (callgrind)")
            exe = exes[("-O2", False)]
            for impl in IMPLS:
                res.ir[impl] = round(_callgrind(exe, impl)[0], 1)
            split = _build(work, ["-O2"], False, des, "split", split=True)
            n_split, by_fn = _callgrind(split, "update")
            res.ir_breakdown = _breakdown(by_fn)
            res.notes.append(f"the breakdown comes from a build with the runtime's helpers not "
                             f"inlined: {n_split:,.0f} instructions instead of "
                             f"{res.ir['update']:,.0f}")  # fmt: skip
            lee = res.ir["lee_rate"]
            res.ratios["update_vs_lee_ir_O2"] = {
                "value": res.ir["update"] / lee,
                "target": TARGETS["update_vs_lee_ir_O2"],
            }
            say("counting instructions at -O3 (callgrind)")
            exe_o3 = _build(work, O3_FLAGS, False, des, "O3")
            res.ir_O3 = {impl: round(_callgrind(exe_o3, impl)[0], 1)
                         for impl in ("update", "lee_rate")}  # fmt: skip
            res.ratios["update_vs_lee_ir_O3"] = {
                "value": res.ir_O3["update"] / res.ir_O3["lee_rate"],
                "target": TARGETS["update_vs_lee_ir_O3"]}  # fmt: skip
            res.notes.append(f"built with plain {' '.join(O3_FLAGS)} (both sides): hqsym_update "
                             f"{res.ir_O3['update']:,.0f} instructions, Lee "
                             f"{res.ir_O3['lee_rate']:,.0f}")  # fmt: skip
            _compilers(res, work, des, say)
            res.ratios["law_vs_lee_ir"] = {"value": res.ir["law"] / lee,
                                           "target": TARGETS["law_vs_lee_ir"]}  # fmt: skip
            if des.is_default:
                from hqsym.symbolic.position_law import ALGEBRAIC, SaturatedPD

                lean = Design(
                    ControllerSpec(law=SaturatedPD(ALGEBRAIC), integral_saturation=ALGEBRAIC),
                    prefix="lean",
                )
                lean_exe = _build(work, ["-O2"], False, lean, "lean")
                n, _ = _callgrind(lean_exe, "update")
                res.ir["lean_update"] = round(n, 1)
                res.ratios["lean_update_vs_lee_ir"] = {
                    "value": n / lee, "target": TARGETS["lean_update_vs_lee_ir"]}  # fmt: skip
        else:
            res.notes.append("valgrind not installed: no instruction counts "
                             "(apt-get install valgrind)")  # fmt: skip
    say("timing the Python paths")
    rows = _inputs(200)
    P = des.default_params()
    pv = des.vector(P)
    law = build_controller(des.spec).control_law
    fast = FastFunction(law)
    ref = ReferenceController(P, spec=des.spec)

    def plain() -> None:
        for r, m, s in rows:
            law(r, m, s, pv)

    def buffered() -> None:
        for r, m, s in rows:
            fast(r, m, s, pv)

    def ref_step() -> None:
        for r, m, _ in rows:
            ref.update(r, m, 0.002)

    res.python_ns = _interleaved({"casadi_function_call": plain,
                                  "casadi_function_buffer": buffered,
                                  "python_reference_step": ref_step}, len(rows),
                                 max(3, rounds // 6))  # fmt: skip
    say("timing the simulations")
    from hqsym.simulation.sim import paper_scenario, simulate

    sc = paper_scenario(duration=30.0, design=des, params=P)
    short = paper_scenario(duration=3.0, design=des, params=P)
    simulate(sc, "c")  # warm-up (library load)
    c_runs, py_runs = [], []
    for _ in range(max(3, rounds // 10)):
        t0 = time.perf_counter()
        simulate(sc, "c")
        c_runs.append((time.perf_counter() - t0) * 1e3 / 30.0)
        t0 = time.perf_counter()
        simulate(short, "symbolic")
        py_runs.append((time.perf_counter() - t0) * 1e3 / 3.0)
    _eval_bench(res, des, P, rounds, eval_rows, say)
    res.sim_ms_per_s = {
        "paper scenario, whole loop in C": Spread.of(c_runs),
        "paper scenario, Python loop + reference step": Spread.of(py_runs),
    }
    return res


EVAL_CPU_TARGETS: dict[str, float] = {
    "csv_ratio": 1.3,
    "parquet_ratio": 1.5,
    "arrow_ratio": 1.5,
    "csv_rows_per_cpu_s": 150_000,
}
"""``hqsym eval``'s CPU targets against its floor (issue "Every path a user takes"): at most 1.3
times the floor for CSV, 1.5 for Parquet and Arrow; at least 150,000 CSV rows per CPU-second."""


def _eval_bench(res: BenchResult, des: Design, params: Any, rounds: int, rows: int,
                say: Callable[[str], None]) -> None:  # fmt: skip
    """``hqsym eval``'s figures into ``res``: end to end per backend, then its stages, then its
    CPU time per format against the floor."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="hqsym-bench-") as tmp:
        src = _eval_input(des, params, rows, Path(tmp))
        say(f"timing hqsym eval ({rows:,} rows, file to file)")
        res.eval_rows_per_s = _eval_rates(des, params, max(3, rounds // 10), src)
        if "double" in des.precisions:
            say("timing hqsym eval's stages alone (c, diagnostics)")
            res.eval_stages_rows_per_s = _eval_stages(des, params, max(3, rounds // 10), src)
            say("measuring hqsym eval's CPU time per format against its floor")
            res.eval_cpu = _eval_cpu(des, params, max(3, rounds // 10), src)
            res.eval_cpu_targets = dict(EVAL_CPU_TARGETS)


def _eval_cpu(des: Design, params: Any, rounds: int, src: Path) -> dict[str, dict[str, Spread]]:
    """CPU seconds (``time.process_time``: every thread of the process) per million rows of
    ``hqsym eval --backend c`` with the diagnostics, from ``src`` written as CSV, Parquet and
    Arrow IPC to an output of the same format (``--output``: atomic, synced), against the floor:
    polars reading the same file (``read_csv``, ``read_parquet``, ``read_ipc`` of the file's
    bytes, not memory-mapped: every value read) and writing eval's output, held in memory (the same
    rows and columns: CSV as eval writes it, Parquet with snappy as eval does, Arrow
    uncompressed), with no computation. Interleaved rounds (eval and floor of each format, then
    the next), after a warm-up; and the law alone (the C law and diagnostics on the columns in
    memory, :data:`hqsym.evaluate.BATCH_ROWS` rows a call), for the bound: floor plus law."""
    import polars as pl

    from hqsym.bindings import evaluate
    from hqsym.bindings.runtime import law_eval_columns

    frame = pl.read_csv(src)
    n = frame.height
    inputs = {"csv": src, "parquet": src.with_name("in.parquet"),
              "arrow": src.with_name("in.arrow")}  # fmt: skip
    frame.write_parquet(inputs["parquet"], compression="snappy")
    frame.write_ipc(inputs["arrow"])
    outputs = {fmt: src.with_name(f"eval_out.{fmt}") for fmt in inputs}
    floors = {fmt: src.with_name(f"floor_out.{fmt}") for fmt in inputs}
    readers: dict[str, Callable[[Path], pl.DataFrame]] = {
        "csv": pl.read_csv, "parquet": pl.read_parquet,
        "arrow": lambda p: pl.read_ipc(p.read_bytes())}  # fmt: skip
    writers: dict[str, Callable[[pl.DataFrame, Path], Any]] = {
        "csv": lambda f, p: f.write_csv(p),
        "parquet": lambda f, p: f.write_parquet(p, compression="snappy"),
        "arrow": lambda f, p: f.write_ipc(p)}  # fmt: skip

    def cpu(fn: Callable[[], Any]) -> float:
        t0 = time.process_time()
        fn()
        return (time.process_time() - t0) * 1e6 / n

    def run_eval(fmt: str) -> float:
        return cpu(lambda: evaluate.eval_path(inputs[fmt], outputs[fmt], params, backend="c",
                                              design=des))  # fmt: skip

    for fmt in inputs:  # warm-up, and eval's own output: what the floor writes
        run_eval(fmt)
    produced = {fmt: readers[fmt](outputs[fmt]) for fmt in inputs}
    chunk = evaluate._checked_columns([frame[c].to_numpy() for c in evaluate.INPUT_COLUMNS])
    assert chunk is not None

    def law() -> None:
        step, lo, hi = evaluate.BATCH_ROWS, evaluate.MU_MIN, evaluate.ONE_PLUS_C_MIN
        for at in range(0, n, step):
            cols = [c[at : at + step] for c in chunk.cols]
            law_eval_columns(cols, params, "double", des, mu_min=lo, one_plus_c_min=hi)

    def floor(fmt: str) -> float:
        def run() -> None:
            read = readers[fmt](inputs[fmt])
            writers[fmt](produced[fmt], floors[fmt])
            del read

        return cpu(run)

    per: dict[str, dict[str, list[float]]] = {fmt: {} for fmt in inputs}
    laws: list[float] = []
    for _ in range(rounds):
        law_s = cpu(law)
        laws.append(law_s)
        for fmt in inputs:
            e = run_eval(fmt)
            f = floor(fmt)
            got = per[fmt]
            for key, value in (("eval_cpu_s", e), ("floor_cpu_s", f), ("ratio", e / f),
                               ("rows_per_cpu_s", 1e6 / e),
                               ("bound_ratio", (f + law_s) / f)):  # fmt: skip
                got.setdefault(key, []).append(value)
    out = {fmt: {k: Spread.of(v) for k, v in got.items()} for fmt, got in per.items()}
    out["law"] = {"cpu_s": Spread.of(laws)}
    return out


def _eval_input(des: Design, params: Any, n: int, folder: Path) -> Path:
    """A CSV of ``n`` rows of full-precision (17-digit) numbers, the law defined on each."""
    from hqsym.bindings import evaluate
    from hqsym.verification.verify import sample_law_inputs

    ref, meas, state, _ = sample_law_inputs(np.random.default_rng(3), n, params.K)
    state[:, 0:3] *= 0.1
    meas[:, 3:6] = np.clip(meas[:, 3:6], -900, 900)
    table = np.hstack([ref, meas, state])
    src = folder / "in.csv"
    with open(src, "wb") as fh:
        fh.write((",".join(evaluate.INPUT_COLUMNS) + "\n").encode())
        fh.write(evaluate.format_table_bytes(table, np.zeros(table.shape[1])))
    return src


def _eval_rates(des: Design, params: Any, rounds: int, src: Path) -> dict[str, Spread]:
    """``hqsym eval``'s rows per second end to end, from the file ``src`` to an output file
    (written as ``--output`` writes it: atomically), per backend, with and without the
    diagnostics; interleaved rounds after a warm-up (library builds and loads)."""
    from hqsym.bindings import evaluate

    backends = ["symbolic"] + (["c"] if "double" in des.precisions else [])
    per: dict[str, list[float]] = {}
    dst = src.with_name("out.csv")

    def run(backend: str, diag: bool) -> float:
        t0 = time.perf_counter()
        rows = evaluate.eval_path(src, dst, params, backend=backend, design=des,
                                  diagnostics=diag)  # fmt: skip
        return rows / (time.perf_counter() - t0)

    for backend in backends:  # warm-up
        run(backend, True)
    for _ in range(rounds):
        for backend in backends:
            for diag in (True, False):
                key = f"{backend}{'' if diag else ', no diagnostics'}"
                per.setdefault(key, []).append(run(backend, diag))
    return {k: Spread.of(v) for k, v in per.items()}


def _eval_stages(des: Design, params: Any, rounds: int, src: Path) -> dict[str, Spread]:
    """Each stage of ``hqsym eval --backend c`` (diagnostics on) alone, in rows per second:
    ``read`` (the file read, parsed and checked, chunk by chunk), ``law`` (the law and the
    diagnostics on those chunks, and the output tables), ``write`` (those tables formatted and
    written to a file); interleaved rounds."""
    from hqsym.bindings import evaluate

    def read() -> list[Any]:
        with open(src, "rb") as fh:
            head = fh.readline()
            return list(evaluate._csv_chunks(fh, head.decode(), len(head), evaluate.CHUNK_BYTES))

    chunks = read()
    n = sum(b.n for _, b in chunks)

    def law() -> list[Any]:
        return [evaluate._evaluate_columns(b, params, "c", des, off, True) for off, b in chunks]

    outs = law()

    def write() -> None:
        with open(src.with_name("stages.csv"), "wb") as fh:
            out = evaluate._Writer(fh, "csv", True)
            for frame in outs:
                out.emit(out.prepare(frame))
            out.close()

    per: dict[str, list[float]] = {"read": [], "law": [], "write": []}
    for _ in range(rounds):
        for key, fn in (("read", read), ("law", law), ("write", write)):
            t0 = time.perf_counter()
            fn()
            per[key].append(n / (time.perf_counter() - t0))
    return {k: Spread.of(v) for k, v in per.items()}


_LABELS = {
    "update": "hqsym_update",
    "law": "generated law alone (in-flight states)",
    "lee_rate": "Lee geometric, rate output",
    "lee_torque": "Lee geometric, torque output",
    "rejected": "hqsym_update, rejected call",
}


_TAGS = {"-O2": "O2", "-O3 -march=native": "O3native"}
_FLAG_LABELS = {v: k for k, v in _TAGS.items()}


def _fmt(s: Spread, digits: int = 0) -> str:
    return f"{s.median:,.{digits}f} ({s.low:,.{digits}f} - {s.high:,.{digits}f})"


def _met(ok: bool) -> str:
    return "met" if ok else "not met"


def format_table(r: BenchResult) -> str:
    """Markdown: instruction counts and their ratios with targets, the breakdown, timings with
    their spread, Python paths and simulations."""
    lines = [f"Design {r.design}; {r.rounds} interleaved rounds per timing; median (min - max).",
             ""]  # fmt: skip
    if r.ir:
        lines += ["**Instructions per call** (callgrind, x86-64, `-O2`, double, libm included):",
                  "", "| call | instructions | vs Lee |", "|---|---|---|"]  # fmt: skip
        lee = r.ir["lee_rate"]
        for key, n in r.ir.items():
            label = _LABELS.get(key, "hqsym_update, algebraic-saturation (lean) variant")
            lines.append(f"| {label} | {n:,.0f} | {n / lee:.2f} |")
        lines += ["", "| ratio | measured | target |", "|---|---|---|"]
        for key, v in r.ratios.items():
            mark = "met" if v["value"] <= v["target"] else "not met"
            lines.append(f"| `{key}` | {v['value']:.2f} | <= {v['target']} ({mark}) |")
        if r.speed_targets:
            lines += ["", "| speed target (issue: code generation on an IR; information, the "
                      "counts depend on the compiler's version) | update | Lee | measured | "
                      "target |", "|---|---|---|---|---|"]  # fmt: skip
            for key, v in r.speed_targets.items():
                cc, opt = key.rsplit("_", 2)[-2:]
                cnt = r.ir_compilers[f"{cc} -{opt}"]
                mark = "met" if v["met"] else "not met"
                lines.append(f"| `{key}` ({cnt['compiler']}) | {cnt['update']:,.0f} | "
                             f"{cnt['lee_rate']:,.0f} | {v['value']:.3f} | <= {v['target']} "
                             f"({mark}) |")  # fmt: skip
        total = sum(r.ir_breakdown.values())
        parts = ", ".join(f"{k} {v:,.0f}" for k, v in r.ir_breakdown.items())
        lines += ["", f"Where the instructions of one update go ({total:,.0f}): {parts}.", ""]
    for note in r.notes:
        lines += [f"Note: {note}", ""]
    if r.ns:
        lines += ["**Time per call** [ns], and the per-round ratio to the Lee rate step of the "
                  "same build:", "", "| call | precision | flags | ns / call | vs Lee (same build) "
                  "|", "|---|---|---|---|---|"]  # fmt: skip
        for key, s in r.ns.items():
            impl, precision, flags = key.rsplit("_", 2)
            ratio = r.ns_ratio_vs_lee[key]
            lines.append(f"| {_LABELS.get(impl, impl)} | {precision} | {_FLAG_LABELS[flags]} | "
                         f"{_fmt(s)} | {_fmt(ratio, 2)} |")  # fmt: skip
    if r.python_ns:
        lines += ["", "| Python path | us / call |", "|---|---|"]
        for key, s in r.python_ns.items():
            us = Spread(s.median / 1e3, s.low / 1e3, s.high / 1e3, s.rounds)
            lines.append(f"| {key.replace('_', ' ')} | {_fmt(us, 1)} |")
    if r.sim_ms_per_s:
        lines += ["", "| simulation | ms per simulated second |", "|---|---|"]
        for key, s in r.sim_ms_per_s.items():
            lines.append(f"| {key} | {_fmt(s, 2)} |")
    if r.eval_rows_per_s:
        head = "| `hqsym eval`, file in to file out (17-digit numbers) | rows / s | target |"
        lines += ["", head, "|---|---|---|"]
        for key, s in r.eval_rows_per_s.items():
            target = "200,000" if key.startswith("c") else "20,000"
            lines.append(f"| {key} | {_fmt(s)} | {target} |")
    if r.eval_cpu:
        t = r.eval_cpu_targets
        lines += ["", "| `hqsym eval --backend c`, CPU-s per million rows (all threads), same "
                  "format in and out | eval | floor (polars: read, write) | eval / floor | target "
                  "| floor + law alone, / floor |", "|---|---|---|---|---|---|"]  # fmt: skip
        for fmt in ("csv", "parquet", "arrow"):
            c = r.eval_cpu.get(fmt)
            if c is None:
                continue
            mark = ""
            limit = t.get(f"{fmt}_ratio")
            if limit is not None:
                mark = f"<= {limit} ({_met(c['ratio'].median <= limit)})"
            cells = [_fmt(c[k], 2) for k in ("eval_cpu_s", "floor_cpu_s", "ratio")]
            lines.append(f"| {fmt} | {' | '.join(cells)} | {mark} | "
                         f"{_fmt(c['bound_ratio'], 2)} |")  # fmt: skip
        if "csv" in r.eval_cpu:
            rate = r.eval_cpu["csv"]["rows_per_cpu_s"]
            want = t.get("csv_rows_per_cpu_s", 0.0)
            law = r.eval_cpu.get("law", {}).get("cpu_s")
            lines += ["", f"CSV, diagnostics: {_fmt(rate)} rows per CPU-second (target >= "
                      f"{want:,.0f}: {_met(rate.median >= want)})"
                      + (f"; the law and diagnostics alone (C, on columns in memory) "
                         f"{_fmt(law, 2)} CPU-s per million rows." if law else ".")]  # fmt: skip
    if r.eval_stages_rows_per_s:
        parts = ", ".join(f"{k} {_fmt(s)}" for k, s in r.eval_stages_rows_per_s.items())
        lines += ["", f"`hqsym eval --backend c` (diagnostics), each stage alone [rows / s]: "
                  f"{parts}."]  # fmt: skip
    lines.append("")
    return "\n".join(lines)

"""Host benchmarks (``hqsym bench``): nanoseconds per controller call, side by side in one run.

The C figures come from ``c_runtime/bench/bench_update.c`` (best of 7 repetitions over 512 inputs,
built with the flags shown); the Python figures time the CasADi function (plain call and the buffer
path) and the Python reference step on the same kind of inputs. Timings are benchmarks, never
pass/fail tests: the machine is shared and noisy, so compare the ratios of one run.
"""

from __future__ import annotations

import json
import math
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hqsym.codegen import rename
from hqsym.controller import build_controller
from hqsym.design import Design, DesignError, default_design
from hqsym.fastcall import FastFunction
from hqsym.reference import Circle
from hqsym.runtime import compiler, design_dir, source_dirs
from hqsym.step import ReferenceController

__all__ = ["BenchResult", "format_table", "run"]

FLAG_SETS: dict[str, list[str]] = {"-O2": ["-O2"], "-O3 -march=native": ["-O3", "-march=native"]}


@dataclass
class BenchResult:
    """ns per call by implementation (``c_double``, ``c_float32``, ``lee_rate_c``, ...)."""

    ns: dict[str, float] = field(default_factory=dict)
    flags: dict[str, str] = field(default_factory=dict)
    design: str = "hqsym"
    """the design measured: its prefix and hash"""

    def to_json(self) -> str:
        """As JSON."""
        return json.dumps({"ns_per_call": self.ns, "flags": self.flags, "design": self.design},
                          indent=2)  # fmt: skip


_BENCH_SOURCES = ("bench/bench_update.c", "baselines/lee.c")
_BENCH_HEADERS = ("baselines/lee.h", "baselines/rotation.h", "examples/paper_circle.h")


def _c_bench(work: Path, flags: list[str], float32: bool, design: Design) -> dict[str, float]:
    _, rt = source_dirs()
    gen, p = design_dir(design), design.prefix
    sfx = "_f32" if float32 else ""
    stage = work / "src"
    stage.mkdir(exist_ok=True)
    for name in _BENCH_SOURCES + _BENCH_HEADERS:  # the harness and Lee, renamed to the design
        (stage / Path(name).name).write_text(rename((rt / name).read_text(encoding="utf-8"), p))
    exe = work / f"bench{sfx}{len(flags)}"
    cmd = [compiler(), "-std=c99", *flags, "-Wall", "-Wextra", "-Werror", "-pedantic",
           f"-I{stage}", f"-I{gen}",
           *(str(stage / Path(n).name) for n in _BENCH_SOURCES),
           str(gen / f"{p}_runtime.c"), str(gen / f"{p}_control_law{sfx}.c"),
           str(gen / f"{p}_params_valid{sfx}.c"), "-lm",
           "-o", str(exe)]  # fmt: skip
    if float32:
        cmd.insert(1, f"-D{p.upper()}_FLOAT32")
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    return {ln.split()[0]: float(ln.split()[1]) for ln in out.splitlines() if ln.strip()}


def _inputs(n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    src = Circle()
    rows = []
    for k in range(n):
        r = src.at(0.01 * k).vector()
        q = np.r_[1.0, 0.1 * rng.normal(size=3)]
        ms = np.r_[r[0:3] + 0.5 * rng.normal(size=3), r[3:6], q / np.linalg.norm(q)]
        rows.append((r, ms, np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    return rows


def _best_ns(fn: object, calls: int, reps: int = 5) -> float:
    best = math.inf
    for _ in range(reps):
        t0 = time.perf_counter_ns()
        fn()  # type: ignore[operator]
        best = min(best, (time.perf_counter_ns() - t0) / calls)
    return best


def run(design: Design | None = None) -> BenchResult:
    """Build and run every benchmark once for ``design`` (default: the paper's; it must emit
    both precisions); returns the figures."""
    des = design if design is not None else default_design()
    if set(des.precisions) != {"double", "float32"}:
        where = str(des.source.path) if des.source is not None else f"design {des.prefix}"
        raise DesignError(f"{where}: emits {', '.join(des.precisions)} only; the benchmark "
                          "compares double and float32 (emit both)")  # fmt: skip
    res = BenchResult(design=f"{des.prefix} ({des.digest()})")
    with tempfile.TemporaryDirectory() as tmp:
        for label, flags in FLAG_SETS.items():
            key = "" if label == "-O2" else "_O3native"
            d = _c_bench(Path(tmp), flags, float32=False, design=des)
            f = _c_bench(Path(tmp), flags, float32=True, design=des)
            res.ns[f"c_update_double{key}"] = d[f"{des.prefix}_update"]
            res.ns[f"c_update_float32{key}"] = f[f"{des.prefix}_update"]
            res.ns[f"c_law_double{key}"] = d["control_law"]
            res.ns[f"lee_rate_c_double{key}"] = d["lee_rate"]
            res.ns[f"lee_torque_c_double{key}"] = d["lee_torque"]
            res.flags[key or "_O2"] = label
    rows = _inputs(200)
    P = des.default_params()
    pv = des.vector(P)
    law = build_controller(des.spec).control_law
    fast = FastFunction(law)

    def plain() -> None:
        for r, m, s in rows:
            law(r, m, s, pv)

    def buffered() -> None:
        for r, m, s in rows:
            fast(r, m, s, pv)

    ref = ReferenceController(P, spec=des.spec)

    def ref_step() -> None:
        for r, m, _ in rows:
            ref.update(r, m, 0.002)

    from hqsym.sim import paper_scenario, simulate

    sc = paper_scenario(duration=30.0, design=des, params=P)
    simulate(sc, "c")  # warm-up (library load)
    res.ns["sim_paper_30s_c_batch"] = _best_ns(lambda: simulate(sc, "c"), 1, 3)
    res.ns["sim_paper_30s_python_loop"] = _best_ns(lambda: simulate(sc, "symbolic"), 1, 1)
    res.ns["casadi_function_call"] = _best_ns(plain, len(rows), 3)
    res.ns["casadi_function_buffer"] = _best_ns(buffered, len(rows))
    res.ns["python_reference_step"] = _best_ns(ref_step, len(rows), 3)
    return res


_LABELS = {
    "c_update_double": "generated C, hqsym_update, double",
    "c_update_float32": "generated C, hqsym_update, float32",
    "c_law_double": "generated C, law entry only, double",
    "lee_rate_c_double": "Lee geometric (rate variant), C, double",
    "lee_torque_c_double": "Lee geometric (torque variant), C, double",
    "casadi_function_call": "CasADi Function from Python (plain call)",
    "casadi_function_buffer": "CasADi Function from Python (buffer path)",
    "python_reference_step": "Python reference step (hqsym.step)",
    "sim_paper_30s_c_batch": "30 s paper scenario, whole loop in C (ns per run)",
    "sim_paper_30s_python_loop": "30 s paper scenario, Python loop + reference step (ns per run)",
}


def format_table(r: BenchResult) -> str:
    """Markdown table: ns per call, and ratios to the C double update and to Lee."""
    base = r.ns["c_update_double"]
    lee = r.ns["lee_rate_c_double"]
    lines = [
        f"Design {r.design}.",
        "",
        "| implementation | flags | ns / call | vs C update (double) | vs Lee (C) |",
        "|---|---|---|---|---|",
    ]
    for key, ns in r.ns.items():
        stem = key.replace("_O3native", "")
        flags = "-O3 -march=native" if key.endswith("_O3native") else (
            "-O2" if key.startswith(("c_", "lee")) else "-")  # fmt: skip
        lines.append(f"| {_LABELS.get(stem, stem)} | {flags} | {ns:,.0f} | {ns / base:.2f} | "
                     f"{ns / lee:.2f} |")  # fmt: skip
    lines += [
        "",
        f"Targets: <= 250 ns per double update (measured {base:.0f} ns at -O2), within 2x of the "
        f"hand-written Lee controller (measured {base / lee:.1f}x), although hqsym_update also "
        "validates, lifts, tests the jump and computes omega01 and D_v0 q0 exactly.",
        "",
    ]
    return "\n".join(lines)

"""Docs that cannot go stale: the measured figures of README.md and docs/*.md from the JSON of runs.

The markdown marks each figure that a run measures or a stamp records, and :func:`check` compares
it with its source; :func:`fill` rewrites it. Two kinds of marks:

- a **span**, on one line: ``<!-- hqsym: KEY -->1.40<!-- /hqsym -->``. ``KEY`` is
  ``SOURCE.PATH`` with an optional scale and format: ``bench.ratios.update_vs_lee_ir_O2.value:.2f``,
  ``simulate_paper.rows.0.error_final*1e3:.3f``, ``embedded.flash_bytes/1024:.1f``. The path walks
  dict keys and list indices, separated by dots; a key with other characters is bracketed
  (``bench.eval_rows_per_s[c, no diagnostics].median:,.0f``). The format is Python's format spec
  (default: ``str`` for integers, ``{:g}`` for floats; a list is written as ```a`, `b```);
  ``|TEXT`` at the end is the text for a null value, a NaN of the run
  (``study_peers.rows.2.t_within_5cm_s:.2f|never``).
  A span written between backticks is an example, not a mark.
- a **block**, whole lines: ``<!-- hqsym NAME: begin -->`` ... ``<!-- hqsym NAME: end -->``, the
  lines between written by the renderer ``NAME`` of :data:`BLOCKS` (the tables ``hqsym bench``
  and ``hqsym embedded`` print, the paper's summary, the tune report's tables, the peers table,
  the margins table and the two robustness matrices).

The sources (:func:`load_sources`):

- ``stamp``: the stamps of the generated C (``generated/*.c``): ``stamp.<file stem>.operations``
  (the operation count), ``stamp.<file stem>.libm`` (the libm functions the file calls);
- ``tune_crazyflie``: the shipped tune report, ``hqsym/tuned/crazyflie_report.json``;
- every snapshot ``docs/data/<name>.json`` (:data:`REFRESH` lists them and their commands): the
  JSON of one recorded run with the command that produced it, when, its wall time and the
  machine's load; ``<name>.PATH`` addresses its result (``<name>.command``, ``.recorded``,
  ``.wall_s``, ``.machine`` the snapshot's own fields), ``<name>.derived.PATH`` the figures
  :data:`DERIVED` computes from it (ratios, percentages, met or not met).

``hqsym docs --refresh NAME`` runs the command again and stores its snapshot (and the figures
of that same run the docs show, :attr:`Refresh.figures`, in ``docs/figures/``); ``hqsym docs``
rewrites the marks; ``hqsym docs --check`` exits 1 with one line per mark that differs.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hqsym.bindings import tableio

__all__ = [
    "BLOCKS",
    "DERIVED",
    "REFRESH",
    "DocsError",
    "Mismatch",
    "Refresh",
    "check",
    "code_version",
    "default_root",
    "doc_files",
    "fill",
    "load_sources",
    "lookup",
    "marks",
    "refresh",
    "render_value",
    "span_value",
    "stamps",
]

SNAPSHOT_VERSION = 1
"""The layout of a ``docs/data/*.json`` snapshot: version, command, code (:func:`code_version`),
recorded, wall_s, machine and result."""

_SNAPSHOT_FIELDS = ("version", "command", "code", "recorded", "wall_s", "machine")
SPAN = re.compile(r"<!-- hqsym: (?P<key>[^>]*?) -->(?P<text>.*?)<!-- /hqsym -->")
"""An inline mark: the key (with scale and format) and the text the doc holds."""
BLOCK_BEGIN = re.compile(r"^<!-- hqsym (?P<name>[a-z0-9_-]+): begin -->$")
"""The first line of a block; its last is ``<!-- hqsym NAME: end -->``."""
_KEY = re.compile(
    r"(?P<path>[A-Za-z0-9_]+(?:\.[A-Za-z0-9_+-]+|\[[^\]]+\])*)"
    r"(?:(?P<op>[*/])(?P<factor>[0-9.eE+-]+))?(?::(?P<fmt>[^|]*))?(?:\|(?P<null>.*))?$"
)
_SEGMENT = re.compile(r"\.?([A-Za-z0-9_+-]+)|\[([^\]]+)\]")
_OPS = re.compile(r"^ \* operations: (\d+) ", re.M)
_LIBM = ("sqrt", "tanh", "exp", "expm1", "log", "log1p", "fabs", "atan2", "sin", "cos", "pow")


class DocsError(Exception):
    """A user error: no docs folder, an unreadable or malformed snapshot, an unknown name."""


@dataclass(frozen=True)
class Mismatch:
    """One mark whose text is not what its source gives."""

    file: str
    line: int
    key: str
    doc: str
    data: str
    """what the source gives, or ``<why it cannot be made>`` when :attr:`missing`"""
    missing: bool = False
    """the source, the key or the renderer is missing (or a value cannot be formatted)"""

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.key}: doc {self.doc!r}, data {self.data!r}"


# ------------------------------------------------------------------------------- sources


def default_root() -> Path:
    """The checkout holding this package (README.md and docs/ beside ``hqsym/``), else the current
    folder."""
    here = Path(__file__).resolve().parents[2]
    return here if (here / "docs").is_dir() and (here / "README.md").is_file() else Path.cwd()


def doc_files(root: Path) -> list[Path]:
    """README.md and docs/*.md under ``root``, in that order."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def stamps(generated: Path) -> dict[str, dict[str, Any]]:
    """The operation count and the libm calls of each generated C file (``{stem: {...}}``)."""
    out: dict[str, dict[str, Any]] = {}
    for path in sorted(generated.glob("*.c")):
        text = path.read_text()
        entry: dict[str, Any] = {}
        ops = _OPS.search(text)
        if ops:
            entry["operations"] = int(ops.group(1))
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        names = [f"{f}{s}" for f in _LIBM for s in ("f", "")]
        entry["libm"] = [n for n in names if re.search(rf"\b{n}\(", code)]
        out[path.stem] = entry
    return out


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DocsError(f"{path}: {exc}") from None


def load_sources(root: Path, data: Path | None = None) -> dict[str, Any]:
    """Every source the marks may name (see the module's docstring); ``data`` defaults to
    ``root/docs/data``."""
    folder = data if data is not None else root / "docs" / "data"
    if not folder.is_dir():
        raise DocsError(f"--data {folder}: not a folder")
    sources: dict[str, Any] = {"stamp": stamps(root / "generated")}
    tuned = root / "hqsym" / "tuned" / "crazyflie_report.json"
    if tuned.is_file():
        sources["tune_crazyflie"] = _read_json(tuned)
    for path in sorted(folder.glob("*.json")):
        snap = _read_json(path)
        if not isinstance(snap, dict) or "result" not in snap or "command" not in snap:
            raise DocsError(f"{path}: not a snapshot (no command and result; hqsym docs --refresh)")
        result = snap["result"]
        if isinstance(result, dict) and path.stem in DERIVED:
            result = {**result, "derived": DERIVED[path.stem](result)}
        sources[path.stem] = {**snap, **({"result": result})}
    return sources


def lookup(sources: Mapping[str, Any], path: str) -> Any:
    """The value at ``path`` (``SOURCE.a.b[c d].0``); a snapshot's path starts in its result
    (``SOURCE.command``, ``.recorded``, ``.wall_s``, ``.machine`` name the snapshot's own
    fields). Raises KeyError with the first segment that is missing."""
    segs = [a or b for a, b in _SEGMENT.findall(path)]
    if not segs or segs[0] not in sources:
        raise KeyError(f"no source {segs[0] if segs else path!r}")
    node = sources[segs[0]]
    if isinstance(node, dict) and "result" in node and "command" in node:
        node = node if len(segs) > 1 and segs[1] in _SNAPSHOT_FIELDS else node["result"]
    for seg in segs[1:]:
        if (
            isinstance(node, list)
            and seg.lstrip("-").isdigit()
            and -len(node) <= int(seg) < len(node)
        ):
            node = node[int(seg)]
        elif isinstance(node, dict) and seg in node:
            node = node[seg]
        else:
            raise KeyError(f"no {seg!r} in {path}")
    return node


def render_value(value: Any, fmt: str | None = None) -> str:
    """``value`` as the doc writes it: ``format(value, fmt)``, or by default ``str`` for an
    integer or text, ``{:g}`` for a float, ```a`, `b``` for a list. An exponent is written
    short: ``:.1e`` gives ``6.9e-3``."""
    if fmt:
        text = format(value, fmt)
        if fmt.endswith("e"):  # 6.9e-3, not 6.9e-03
            text = re.sub(
                r"e([+-])0*(\d)", lambda m: "e" + m.group(1).lstrip("+") + m.group(2), text
            )
        return text
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return ", ".join(f"`{v}`" for v in value)
    return str(value)


def span_value(sources: Mapping[str, Any], key: str) -> str:
    """The text a span with ``key`` must hold; KeyError or ValueError when it cannot be made."""
    m = _KEY.match(key.strip())
    if not m:
        raise ValueError(f"malformed key {key!r}")
    value = lookup(sources, m.group("path"))
    if value is None and m.group("null") is not None:  # strict JSON writes NaN as null
        return m.group("null")
    if m.group("op"):
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ValueError(f"{m.group('path')} is not a number")
        factor = float(m.group("factor"))
        value = value * factor if m.group("op") == "*" else value / factor
    return render_value(value, m.group("fmt"))


# -------------------------------------------------------------------------------- derived


def _embedded_derived(r: dict[str, Any]) -> dict[str, Any]:
    mhz = 168.0  # the Crazyflie's STM32F405
    out = {
        "flash_kib": r["flash_bytes"] / 1024,
        "us_typical": r["cycles_typical"] / mhz,
        "us_jump": r["cycles_jump"] / mhz,
        "us_rejected": r["cycles_rejected"] / mhz,
        "us_lee": r["lee_cycles"] / mhz,
        "idle_500hz_percent": 100.0 * (1 - r["cycles_jump"] * 500 / (mhz * 1e6)),
    }
    for key in ("m4f_typical_vs_lee", "m4f_jump_vs_typical", "m4f_rejected_vs_typical"):
        v = r.get(key) or {}
        if "value" in v:
            out[key + "_met"] = _met(v["value"], v["target"])
    ratio = r.get("m4f_adapter_vs_firmware_lee")
    if ratio is not None:
        out["m4f_adapter_vs_firmware_lee_met"] = _met(
            ratio, r["m4f_adapter_vs_firmware_lee_target"]
        )
    return out


def _met(value: float, target: float) -> str:
    return "met" if value <= target else "not met"


def _bench_derived(r: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("update_vs_lee_ir_O2", "update_vs_lee_ir_O3", "law_vs_lee_ir"):
        if key in r.get("ratios", {}):
            v = r["ratios"][key]
            out[key + "_met"] = _met(v["value"], v["target"])
    if "update" in r.get("ir", {}) and "law" in r.get("ir_breakdown", {}):
        out["runtime_ir"] = r["ir"]["update"] - r["ir_breakdown"]["law"]
    cpu = r.get("eval_cpu", {})
    if "law" in cpu:  # eval's CPU beyond its floor and the law alone (per million rows)
        law = cpu["law"]["cpu_s"]["median"]
        out["eval_overhead_cpu_s"] = {
            fmt: cpu[fmt]["eval_cpu_s"]["median"] - cpu[fmt]["floor_cpu_s"]["median"] - law
            for fmt in ("csv", "parquet", "arrow") if fmt in cpu}  # fmt: skip
    if "update" in r.get("ir_O3", {}):
        target = r["ratios"]["update_vs_lee_ir_O3"]["target"]
        out["O3_update_for_target"] = target * r["ir_O3"]["lee_rate"]
        out["O3_update_excess"] = r["ir_O3"]["update"] - out["O3_update_for_target"]
    return out


def _margins_derived(r: dict[str, Any]) -> dict[str, Any]:
    """Per controller and quantity the smallest margin over the scenarios (null when one
    scenario fails at 0) and that scenario; the searches that are not monotone."""
    out: dict[str, Any] = {}
    quantities = list(r.get("ranges_ms", {}))
    for row in r["rows"]:
        c = out.setdefault(row["controller"], {})
        label = row["scenario"] + (f"{row['yaw_offset_deg']:+g}" if row["yaw_offset_deg"] else "")
        for q in quantities:
            m = row[f"{q}_margin_ms"]
            key = f"{q}_min_ms"
            if key not in c or (c[key] is not None and (m is None or m < c[key])):
                c[key], c[f"{q}_worst_scenario"] = m, label
    again = [f"{s['controller']} {s['scenario']}"
             + (f"{s['yaw_offset_deg']:+g}" if s["yaw_offset_deg"] else "")
             + f" ({s['quantity'].replace('_', ' ')})"
             for s in r["searches"] if s["passes_again_ms"] is not None]  # fmt: skip
    out["non_monotone"] = ", ".join(again) if again else "none"
    out["non_monotone_count"] = len(again)
    return out


def _robustness_derived(r: dict[str, Any]) -> dict[str, Any]:
    """Per chain and controller the rows it does not hold (``none`` or ``a, b``)."""
    missed: dict[str, dict[str, str]] = {}
    for cell in r["cells"]:
        by = missed.setdefault(cell["estimator"], {})
        names = by.get(cell["controller"], "")
        if not cell["holds"]:
            names = f"{names}, {cell['variation']}" if names else cell["variation"]
        by[cell["controller"]] = names
    return {"missed": {e: {c: v or "none" for c, v in by.items()} for e, by in missed.items()}}


DERIVED: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "embedded": _embedded_derived,
    "bench": _bench_derived,
    "study_margins": _margins_derived,
    "study_robustness": _robustness_derived,
}
"""Figures computed from a snapshot's result, under ``<name>.derived``."""


# --------------------------------------------------------------------------------- blocks


def _result(sources: Mapping[str, Any], name: str) -> Any:
    if name not in sources:
        raise KeyError(f"no source {name!r}")
    snap = sources[name]
    return snap["result"] if isinstance(snap, dict) and "result" in snap else snap


def _block_embedded(sources: Mapping[str, Any]) -> str:
    from hqsym.tools.embedded import EmbeddedReport, format_report

    return format_report(EmbeddedReport(**_fields(EmbeddedReport, _result(sources, "embedded"))))


def _fields(cls: Any, result: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``result`` that are fields of the dataclass ``cls`` (a snapshot may carry
    more, e.g. ``derived``, or a newer run's)."""
    from dataclasses import fields

    names = {f.name for f in fields(cls)}
    return {k: v for k, v in result.items() if k in names}


def _block_host(sources: Mapping[str, Any]) -> str:
    from hqsym.tools.bench import BenchResult, Spread, format_table

    r = _fields(BenchResult, _result(sources, "bench"))
    spreads = ("ns", "ns_ratio_vs_lee", "python_ns", "sim_ms_per_s", "eval_rows_per_s",
               "eval_stages_rows_per_s")  # fmt: skip
    for key in spreads:
        r[key] = {k: Spread(**v) for k, v in r.get(key, {}).items()}
    r["eval_cpu"] = {fmt: {k: Spread(**v) for k, v in figures.items()}
                     for fmt, figures in r.get("eval_cpu", {}).items()}  # fmt: skip
    return format_table(BenchResult(**r))


def _block_m4f_timing(sources: Mapping[str, Any]) -> str:
    r = _result(sources, "embedded")
    d = r["derived"]
    rows = [
        ("`hqsym_update`, typical tick (median)", r["instructions_typical"],
         r["cycles_typical"], d["us_typical"]),
        ("`hqsym_update`, jump tick (one law evaluation: the law is affine in `h`)",
         r["instructions_jump"], r["cycles_jump"], d["us_jump"]),
        ("`hqsym_update`, rejected call (instructions: the worst; cycles: the median)",
         r["instructions_rejected"], r["cycles_rejected"], d["us_rejected"]),
        ("Lee rate step (`c_runtime/tools/baselines/lee.c`, float32, same flags)",
         r["lee_instructions"], r["lee_cycles"], d["us_lee"]),
    ]  # fmt: skip
    lines = ["| call | instructions | estimated cycles | at 168 MHz |", "|---|---|---|---|"]
    lines += [f"| {a} | {b:,} | {c:,} | {us:.1f} us |" for a, b, c, us in rows]
    worst = f"| `hqsym_update`, worst accepted tick | {r['instructions_worst']:,} | - | - |"
    lines.insert(4, worst)
    return "\n".join(lines) + "\n"


def _block_paper(sources: Mapping[str, Any]) -> str:
    from hqsym.simulation.experiments import PaperRun, format_summary

    return format_summary([PaperRun(**row) for row in _result(sources, "simulate_paper")["rows"]])


def _nan_for_null(table: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """A report's metrics with JSON's null (a time never reached: NaN) back as NaN."""
    return {
        k: {m: math.nan if v is None else v for m, v in row.items()} for k, row in table.items()
    }


def _block_tune(sources: Mapping[str, Any]) -> str:
    from hqsym.designs.design import default_design
    from hqsym.designs.vehicle import preset
    from hqsym.simulation.tune import TuneResult, report_text
    from hqsym.symbolic.params import Params

    r = _result(sources, "tune_crazyflie")
    design = default_design()
    result = TuneResult(params=Params(**r["params"]), objective=r["objective"],
                        objective_before=r["objective_before"], evaluations=r["evaluations"],
                        before=_nan_for_null(r["before"]), after=_nan_for_null(r["after"]),
                        names=tuple(r["tuned"]),
                        verify_passed=r["verify_passed"],
                        verify_failed_rows=r["verify_failed_rows"])  # fmt: skip
    text = report_text(result, design, preset(r["vehicle"]["name"]))
    return text.split("\n\n", 2)[2]  # the tables, without the title and the objective line


def _block_peers(sources: Mapping[str, Any]) -> str:
    from hqsym.simulation.peers import format_markdown

    rows = [{k: math.nan if v is None else v for k, v in row.items()}  # strict JSON: NaN -> null
            for row in _result(sources, "study_peers")["rows"]]  # fmt: skip
    return format_markdown(rows)


def _block_margins(sources: Mapping[str, Any]) -> str:
    from hqsym.simulation.robustness import format_margins_markdown

    r = _result(sources, "study_margins")
    return format_margins_markdown(r["rows"], list(r["ranges_ms"]))


def _block_robustness(chain: str) -> Callable[[Mapping[str, Any]], str]:
    def render(sources: Mapping[str, Any]) -> str:
        from hqsym.simulation.robustness import format_robustness_markdown

        return format_robustness_markdown(_result(sources, "study_robustness")["cells"], chain)

    return render


_NOISE_START = {"180deg": "180 deg", "unwind": "`h eta1 = -0.9`"}
_NOISE_LAW = {"discontinuous": "discontinuous (`h = sign(eta1)`)", "continuous": "continuous (`h` "
              "fixed)"}  # fmt: skip


def _block_noise(sources: Mapping[str, Any]) -> str:
    rows = _result(sources, "study_noise")["rows"]
    lines = ["| start | feedback | delta | jumps | time to 10 deg [s] | rotation to get within "
             "10 deg [deg] |", "|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        start = _NOISE_START.get(r["start"], r["start"])
        law = _NOISE_LAW.get(r["law"], r["law"])
        cells = [start, law, _delta(r["delta"]), str(r["jumps"]), _time(r["time_to_10deg_s"]),
                 f"{r['angle_travelled_deg']:.0f}"]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _delta(d: float) -> str:
    """0.5, 1e-6, 1 - 1e-6: the hysteresis as the paper's discussion writes it."""
    if 0 < 1 - d < 1e-3:
        return "1 - " + render_value(1 - d, ".0e")
    return render_value(d, ".0e") if 0 < d < 1e-3 else f"{d:g}"


def _time(t: float | None) -> str:
    return "never" if t is None or not math.isfinite(t) else f"{t:.2f}"


def _block_lee(sources: Mapping[str, Any]) -> str:
    rows = _result(sources, "study_lee")["rows"]
    by = {(r["case"], r["model"], r["controller"]): r for r in rows}
    cases = list(dict.fromkeys((r["case"], r["model"]) for r in rows))
    lines = ["| case | model | hybrid: time to 10 deg [s] | Lee: time to 10 deg [s] | "
             "Lee final error [deg] |", "|---|---|---|---|---|"]  # fmt: skip
    for case, model in cases:
        hy, lee = by[(case, model, "hybrid")], by[(case, model, "lee")]
        label = case.replace("180deg", "180 deg").replace("+noise", " + noise 0.05")
        cells = [label, model, _time(hy["time_to_10deg_s"]), _time(lee["time_to_10deg_s"]),
                 f"{lee['final_error_deg']:.1f}"]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _block_prove(sources: Mapping[str, Any]) -> str:
    """The table of ``hqsym prove --json``: per entry and precision, the alarms by kind, the
    checks, the hypotheses, the coverage and the time."""
    r = _result(sources, "prove")
    lines = ["| entry | precision | mode | UB alarms | non-finite alarms | checks proven | "
             "hypotheses | statements reached | time [s] |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for e in r["entries"]:
        head = f"| {e['entry']} | {e['precision']} | {e['mode']} |"
        if e["status"] != "ok":
            lines.append(f"{head} {e['status']}: {e['reason']} | | | | | |")
            continue
        a, c, cov = e["alarms"], e["checks"], e["coverage"]
        checks = c["proven"] + c["unproven"]
        lines.append(f"{head} {a['undefined_behaviour']} | {a['non_finite']} | "
                     f"{c['proven']}/{checks} | {e['hypotheses']['count']} | "
                     f"{cov['reached']}/{cov['statements']} ({cov['percent']:.1f} %) | "
                     f"{e['seconds']:.0f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def _block_misra(sources: Mapping[str, Any]) -> str:
    """The MISRA deviations: every record of :mod:`hqsym.tools.prove.misra_records` with the
    recorded run's count of its rule, and the triage of cppcheck's own findings."""
    from hqsym.tools.prove.misra_records import DEVIATIONS, TRIAGE

    m = _result(sources, "prove")["misra"]
    lines = ["| rule | category | violations | files | why (deviation) | what shows it safe |",
             "|---|---|---:|---|---|---|"]  # fmt: skip
    for d in DEVIATIONS:
        files = ", ".join(f.format(p="hqsym") for f in d.files)
        lines.append(f"| {d.rule} | {d.category} | {m['by_rule'].get(d.rule, 0)} | {files} | "
                     f"{d.rationale.format(p='hqsym')} | {d.safety} |")  # fmt: skip
    lines += ["", "| cppcheck finding | file | verdict | why |", "|---|---|---|---|"]
    for t in TRIAGE:
        lines.append(f"| {t.check} | {t.file.format(p='hqsym')} (`{t.line_text}`) | {t.verdict} "
                     f"| {t.reason} |")  # fmt: skip
    return "\n".join(lines) + "\n"


BLOCKS: dict[str, Callable[[Mapping[str, Any]], str]] = {
    "prove": _block_prove,
    "misra": _block_misra,
    "embedded": _block_embedded,
    "host": _block_host,
    "m4f-timing": _block_m4f_timing,
    "paper": _block_paper,
    "tune-crazyflie": _block_tune,
    "peers": _block_peers,
    "noise": _block_noise,
    "lee": _block_lee,
    "margins": _block_margins,
    "robustness-true": _block_robustness("true"),
    "robustness-kalman": _block_robustness("kalman"),
}
"""Block renderers by name: the markdown between ``<!-- hqsym NAME: begin -->`` and ``end``."""


# ----------------------------------------------------------------------- check and fill


@dataclass
class _Mark:
    line: int
    key: str
    doc: str
    data: str | None
    problem: str | None = None


def _process(text: str, sources: Mapping[str, Any]) -> tuple[str, list[_Mark]]:
    """The text with every mark filled from ``sources`` (a mark that cannot be made is kept as
    it is) and the marks with what they hold and should hold."""
    lines = text.split("\n")
    out: list[str] = []
    marks: list[_Mark] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        begin = BLOCK_BEGIN.match(line)
        if begin:
            name = begin.group("name")
            end = f"<!-- hqsym {name}: end -->"
            try:
                j = next(k for k in range(i + 1, len(lines)) if lines[k] == end)
            except StopIteration:
                marks.append(_Mark(i + 1, f"block {name}", line, None, f"no {end!r} line"))
                out.append(line)
                i += 1
                continue
            doc = "\n".join(lines[i + 1 : j]) + "\n"
            try:
                if name not in BLOCKS:
                    raise KeyError(f"no block renderer {name!r}")
                want: str | None = BLOCKS[name](sources)
                problem = None
            except (KeyError, ValueError, TypeError, IndexError) as exc:
                want, problem = None, _why(exc)
            if want is not None and not want.endswith("\n"):
                want += "\n"
            marks.append(_Mark(i + 1, f"block {name}", doc, want, problem))
            out.append(line)
            out += (want if want is not None else doc)[:-1].split("\n") if j > i + 1 or want else []
            out.append(end)
            i = j + 1
            continue
        if "<!-- hqsym:" in line or "<!-- /hqsym" in line:
            line = _spans(line, i + 1, sources, marks)
        out.append(line)
        i += 1
    return "\n".join(out), marks


def _spans(line: str, number: int, sources: Mapping[str, Any], marks: list[_Mark]) -> str:
    pieces: list[str] = []
    pos = 0
    for m in SPAN.finditer(line):
        if line[m.start() - 1 : m.start()] == "`" and line[m.end() : m.end() + 1] == "`":
            continue  # an example in inline code, not a mark
        pieces.append(line[pos : m.start()])
        key, doc = m.group("key"), m.group("text")
        try:
            want: str | None = span_value(sources, key)
            problem = None
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            want, problem = None, _why(exc)
        marks.append(_Mark(number, key, doc, want, problem))
        pieces.append(f"<!-- hqsym: {key} -->{want if want is not None else doc}<!-- /hqsym -->")
        pos = m.end()
    rest = line[pos:]
    if SPAN.sub("", rest).count("<!-- hqsym:") or SPAN.sub("", rest).count("<!-- /hqsym"):
        marks.append(_Mark(number, "span", rest, None, "unterminated span (a span is on one line)"))
    pieces.append(rest)
    return "".join(pieces)


def _why(exc: BaseException) -> str:
    return str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)


def _first_difference(doc: str, data: str) -> tuple[int, str, str]:
    a, b = doc.split("\n"), data.split("\n")
    for k in range(max(len(a), len(b))):
        x = a[k] if k < len(a) else "<no line>"
        y = b[k] if k < len(b) else "<no line>"
        if x != y:
            return k, x, y
    return 0, "", ""


def _mismatches(path: Path, root: Path, marks: list[_Mark]) -> list[Mismatch]:
    rel = str(path.relative_to(root)) if path.is_relative_to(root) else str(path)
    out = []
    for mk in marks:
        if mk.problem is not None:
            out.append(Mismatch(rel, mk.line, mk.key, mk.doc.strip()[:80], f"<{mk.problem}>",
                                missing=True))  # fmt: skip
        elif mk.data != mk.doc:
            if mk.key.startswith("block "):
                k, x, y = _first_difference(mk.doc, mk.data or "")
                out.append(Mismatch(rel, mk.line + 1 + k, mk.key, x, y))
            else:
                out.append(Mismatch(rel, mk.line, mk.key, mk.doc, mk.data or ""))
    return out


def check(root: Path, data: Path | None = None, files: Sequence[Path] | None = None
          ) -> list[Mismatch]:  # fmt: skip
    """Every mark of ``files`` (default: README.md and docs/*.md) whose text differs from its
    source, or whose source is missing; empty when the docs agree with the data."""
    sources = load_sources(root, data)
    found: list[Mismatch] = []
    for path in files if files is not None else doc_files(root):
        _, marks = _process(path.read_text(), sources)
        found += _mismatches(path, root, marks)
    return found


def fill(root: Path, data: Path | None = None, files: Sequence[Path] | None = None
         ) -> tuple[list[Path], list[Mismatch]]:  # fmt: skip
    """Rewrite every mark from its source (atomically, only the files that change); returns the
    files written and the marks that could not be made (missing source or key)."""
    sources = load_sources(root, data)
    written: list[Path] = []
    problems: list[Mismatch] = []
    for path in files if files is not None else doc_files(root):
        text = path.read_text()
        new, marks = _process(text, sources)
        problems += [m for m in _mismatches(path, root, marks) if m.missing]
        if new != text:
            tableio.write_atomic(path, new)
            written.append(path)
    return written, problems


def marks(root: Path, data: Path | None = None) -> Iterator[tuple[str, int, str, str | None]]:
    """Every mark of the docs: ``(file, line, key, value from the data)``."""
    sources = load_sources(root, data)
    for path in doc_files(root):
        _, found = _process(path.read_text(), sources)
        for mk in found:
            yield str(path.relative_to(root)), mk.line, mk.key, mk.data


# -------------------------------------------------------------------------------- refresh


@dataclass(frozen=True)
class Refresh:
    """How one snapshot is made: the command (as a user types it) and the runner."""

    command: str
    run: Callable[[Path], Any]
    """makes the run in a scratch folder and returns its result"""
    needs: str = ""
    """what it needs beyond the package (shown by ``--help`` and in errors)"""
    figures: tuple[str, ...] = ()
    """files the run writes in its ``out`` folder that are copied to ``docs/figures/`` (the
    folder beside the snapshots')"""


def child_env(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a recording run (``env``, default this process's) with the folder that
    holds this ``hqsym`` package first on ``PYTHONPATH``: the child imports the package that
    records, never another checkout's that the interpreter's own path would find first (an
    editable install shared by two checkouts)."""
    out = dict(os.environ if env is None else env)
    here = str(Path(__file__).resolve().parents[2])
    rest = [p for p in out.get("PYTHONPATH", "").split(os.pathsep) if p and p != here]
    out["PYTHONPATH"] = os.pathsep.join([here, *rest])
    return out


def _hqsym(args: Sequence[str], cwd: Path, env: Mapping[str, str] | None = None
           ) -> subprocess.CompletedProcess[str]:  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "hqsym.cli", *args], cwd=cwd, text=True,
                          capture_output=True, env=child_env(env), check=False)  # fmt: skip
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise DocsError(f"hqsym {' '.join(args)} exited {proc.returncode}: {tail}")
    return proc


def _json_run(args: list[str], out_name: str) -> Callable[[Path], Any]:
    def run(tmp: Path) -> Any:
        _hqsym([*args, str(tmp / out_name)], tmp)
        return _read_json(tmp / out_name)

    return run


def _prove_run(tmp: Path) -> Any:
    """``hqsym prove --misra --json``, its counts: per entry the alarms by kind, the checks,
    the number of hypotheses, the coverage and the time; the totals, the MISRA count by rule
    (the lists of alarms and unreached statements stay in the run's own JSON)."""
    _hqsym(["prove", "--misra", "--quiet", "--json", str(tmp / "prove.json")], tmp)
    r = _read_json(tmp / "prove.json")
    keep = ("entry", "precision", "mode", "status", "reason", "seconds", "checks")
    entries = [{**{k: e[k] for k in keep},
                "alarms": {k: v for k, v in e["alarms"].items() if k != "list"},
                "hypotheses": {"count": e["hypotheses"]["count"]},
                "coverage": {k: e["coverage"][k] for k in ("statements", "reached", "percent")}}
               for e in r["entries"]]  # fmt: skip
    misra = r.get("misra") or {}
    return {
        "passed": r["passed"],
        "seconds": r["seconds"],
        "frama_c": r["frama_c"],
        "design": r["design"],
        "totals": r["totals"],
        "entries": entries,
        "justified": {
            "rows": r["justified"]["rows"],
            "unjustified": len(r["justified"]["unjustified"]),
            "stale": len(r["justified"]["stale"]),
        },
        "misra": {k: misra.get(k) for k in ("total", "by_rule", "seconds", "cppcheck")},
    }


def _study_run(study: str) -> Callable[[Path], Any]:
    def run(tmp: Path) -> Any:
        _hqsym(["study", study, "--out", str(tmp / "out")], tmp)
        summary = _read_json(tmp / "out" / f"{study}_summary.json")
        if isinstance(summary, dict):  # the scratch folder's file names change on every run
            summary.pop("files", None)
        return summary

    return run


_ROBUSTNESS_KEEP = ("variation", "chain", "controller", "scenario", "yaw_offset_deg", "holds",
                    "failures", "final_err_m", "t_within_5cm_s", "alt_lost_m",
                    "late_rate_rms_dps", "supervisor_cut")  # fmt: skip
"""The fields of each flight the ``study_robustness`` snapshot keeps (the run's own
``robustness_summary.json`` and ``robustness_table.csv`` keep every field)."""


def _robustness_run(tmp: Path) -> Any:
    """``hqsym study robustness``: its summary, each flight's row reduced to
    :data:`_ROBUSTNESS_KEEP`."""
    summary = _study_run("robustness")(tmp)
    summary["rows"] = [{k: " ".join(row[k]) if k == "failures" else row[k]
                        for k in _ROBUSTNESS_KEEP if k in row}
                       for row in summary["rows"]]  # fmt: skip
    return summary


def _peers_paper_gains_run(tmp: Path) -> Any:
    """``hqsym study peers`` with the paper's gains on the Crazyflie's mass (the adapter's
    shipped defaults are the tuned gains)."""
    from hqsym.designs.vehicle import preset

    config = tmp / "paper-gains.toml"
    mass = preset("crazyflie").mass
    config.write_text(f"m = {mass!r}  # the Crazyflie's; every other value the paper's\n")
    _hqsym(["study", "peers", "--config", str(config), "--out", str(tmp / "out")], tmp)
    summary = _read_json(tmp / "out" / "peers_summary.json")
    return summary


def _paper_run(tmp: Path) -> Any:
    from dataclasses import asdict

    from hqsym.simulation.experiments import run_paper

    rows, _ = run_paper(tmp / "out")
    return {"rows": [asdict(r) for r in rows]}


def _demo_run(tmp: Path) -> Any:
    """``hqsym demo`` twice: with an empty build cache (the C runtime compiled) and again warm;
    the wall time of each process, the time the demo reports itself (``elapsed_s`` of its
    ``demo_summary.json``: since the command started) and its stderr lines."""
    env = {**os.environ, "HQSYM_BUILD_DIR": str(tmp / "cache")}
    result: dict[str, Any] = {}
    for label in ("cold", "warm"):
        out = tmp / label
        t0 = time.perf_counter()
        proc = _hqsym(["demo", "--out", str(out)], tmp, env)
        wall = time.perf_counter() - t0
        summary = out / "demo_summary.json"
        reported = _read_json(summary).get("elapsed_s") if summary.is_file() else None
        result[f"{label}_wall_s"] = wall
        result[f"{label}_reported_s"] = reported
        text = proc.stderr.replace(str(tmp), "DIR").replace(str(default_root()), ".")
        result[f"{label}_stderr"] = text.splitlines()  # no machine's paths in the record
    result["summary"] = proc.stdout
    return result


_FIRMWARE_DESIGNS: tuple[tuple[str, str | None], ...] = (
    ("hqsym", None),
    ("blend", "examples/designs/blended_pd.py"),
)
"""The designs of the ``firmware_build`` snapshot: the paper's and a user's (relative to the
checkout)."""


def _firmware_build_run(tmp: Path) -> Any:
    """``hqsym firmware build --json`` for each of :data:`_FIRMWARE_DESIGNS` (one example build,
    in an empty ``HQSYM_BUILD_DIR``): per design the sizes of both images, what hqsym adds, the
    number of warnings from hqsym's files and their lines, the build times (no machine's
    paths)."""
    env = {**os.environ, "HQSYM_BUILD_DIR": str(tmp / "cache")}
    designs: dict[str, Any] = {}
    for name, design in _FIRMWARE_DESIGNS:
        flags = ["--design", str(default_root() / design)] if design else []
        out = tmp / f"{name}.json"
        _hqsym(["firmware", "build", "--quiet", *flags, "--json", str(out)], tmp, env)
        r = _read_json(out)
        designs[name] = {
            "design": design or "the paper's",
            "added": r["added"],
            "passed": r["passed"],
            "hqsym": {**{k: r["hqsym"][k] for k in ("sizes", "seconds", "warnings_total")},
                      "warnings": len(r["hqsym"]["warnings"]),
                      "warning_lines": r["hqsym"]["warnings"]},
            "example": {k: r["example"][k] for k in ("sizes", "seconds", "cached")},
        }  # fmt: skip
        firmware = {"commit": r["firmware_commit"], "compiler": r["compiler"]}
    return {"firmware": firmware, "targets": r["targets"], "designs": designs}


REFRESH: dict[str, Refresh] = {
    "bench": Refresh("hqsym bench --json bench.json", _json_run(["bench", "--json"], "bench.json"),
                     "valgrind (callgrind), gcc"),
    "embedded": Refresh("hqsym embedded --json embedded.json",
                        _json_run(["embedded", "--json"], "embedded.json"),
                        "arm-none-eabi-gcc with newlib, qemu-system-arm; CRAZYFLIE_FIRMWARE_DIR "
                        "for the firmware-Lee comparison"),
    "prove": Refresh("hqsym prove --misra --json prove.json (its counts: the alarm and "
                     "coverage lists left out)", _prove_run,
                     "frama-c-base, cppcheck; CRAZYFLIE_FIRMWARE_DIR for the adapter's entry"),
    "demo": Refresh("hqsym demo --out DIR (twice: an empty HQSYM_BUILD_DIR, then warm)",
                    _demo_run),
    "simulate_paper": Refresh("hqsym simulate paper --out DIR (the rows it prints, by "
                              "hqsym.simulation.experiments.run_paper)", _paper_run),
    **{f"study_{s}": Refresh(f"hqsym study {s} --out DIR ({s}_summary.json)", _study_run(s))
       for s in ("noise", "global", "disturbance", "rate", "lee")},
    "study_peers": Refresh("hqsym study peers --out DIR (peers_summary.json; its three figures "
                           "to docs/figures/)", _study_run("peers"), "CRAZYFLIE_FIRMWARE_DIR",
                           figures=("peers_recover_altitude.png", "peers_step_error.png",
                                    "peers_circle_error.png")),
    "study_peers_paper_gains": Refresh("hqsym study peers --config paper-gains.toml --out DIR "
                                       "(paper-gains.toml: m = the crazyflie vehicle's mass, "
                                       "every other parameter the paper's)",
                                       _peers_paper_gains_run,
                                       "CRAZYFLIE_FIRMWARE_DIR"),
    "study_margins": Refresh("hqsym study margins --out DIR (margins_summary.json; margins.png "
                             "to docs/figures/)", _study_run("margins"),
                             "CRAZYFLIE_FIRMWARE_DIR", figures=("margins.png",)),
    "study_robustness": Refresh("hqsym study robustness --out DIR (robustness_summary.json, each "
                                "flight's row reduced to its verdict and figures)",
                                _robustness_run, "CRAZYFLIE_FIRMWARE_DIR"),
    "firmware_build": Refresh("hqsym firmware build --json (the paper's design, then "
                              "--design examples/designs/blended_pd.py; sizes, warnings, times)",
                              _firmware_build_run,
                              "CRAZYFLIE_FIRMWARE_DIR (a whole firmware tree), make, "
                              "arm-none-eabi-gcc"),
}  # fmt: skip
"""Every snapshot ``docs/data/<name>.json`` and how ``--refresh`` makes it again."""


def _machine() -> dict[str, Any]:
    import platform

    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return {"cpus": os.cpu_count(), "load_1_5_15": [round(x, 2) for x in load],
            "platform": platform.platform(), "python": platform.python_version()}  # fmt: skip


def code_version() -> str:
    """The code a snapshot comes from: hqsym's version and its checkout's commit (``with
    uncommitted changes`` when the tracked files differ from it); the version alone outside
    a git checkout."""
    from hqsym import __version__

    root = default_root()
    try:
        git = ["git", "-C", str(root)]
        head = subprocess.run([*git, "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()  # fmt: skip
        status = [*git, "status", "--porcelain", "--untracked-files=no"]
        dirty = subprocess.run(status, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return f"hqsym {__version__}"
    return f"hqsym {__version__}, commit {head}" + (" with uncommitted changes" if dirty else "")


def refresh(names: Sequence[str], data: Path,
            progress: Callable[[str], None] | None = None) -> list[Path]:  # fmt: skip
    """Run the command of each snapshot in ``names`` (:data:`REFRESH`) and store its result with
    the command, the code's version, the time and the machine's load in ``data/<name>.json``;
    returns the files."""
    unknown = [n for n in names if n not in REFRESH]
    if unknown:
        raise DocsError(f"--refresh {unknown[0]}: not a snapshot ({', '.join(REFRESH)})")
    data.mkdir(parents=True, exist_ok=True)
    written = []
    code = code_version()
    for name in names:
        spec = REFRESH[name]
        if progress:
            progress(f"{name}: {spec.command}")
        before = _machine()
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            result = spec.run(Path(tmp))
            for name_ in spec.figures:  # the figures the docs show, from the same run
                figure = Path(tmp) / "out" / name_
                (data.parent / "figures").mkdir(parents=True, exist_ok=True)
                tableio.write_atomic(data.parent / "figures" / name_, figure.read_bytes())
                written.append(data.parent / "figures" / name_)
        wall = time.perf_counter() - t0
        snap = {"version": SNAPSHOT_VERSION, "command": spec.command, "code": code,
                "recorded": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "wall_s": wall,
                "machine": {**before, "load_1_5_15_after": _machine()["load_1_5_15"]},
                "result": result}  # fmt: skip
        from hqsym.bindings.jsonout import dumps

        path = data / f"{name}.json"
        tableio.write_atomic(path, dumps(snap) + "\n")
        written.append(path)
    return written

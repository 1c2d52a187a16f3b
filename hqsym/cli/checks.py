"""The commands that check or measure a design: ``verify`` (the derivative-correctness
certificate), ``embedded`` (the Cortex-M4F image under QEMU), ``prove`` (Frama-C EVA and MISRA)
and ``bench`` (the host benchmarks)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hqsym.bindings import tableio
from hqsym.cli.common import (
    UsageError,
    add_design_flag,
    design_of,
    out_dir,
    out_file,
    progress_done,
    start_progress,
)


def _cmd_verify(args: argparse.Namespace) -> int:

    from hqsym.verification.verify import verify

    if args.n < 10:
        raise UsageError(f"-n {args.n}: at least 10 states")
    if not 0 <= args.seed < 2**63:
        raise UsageError(f"--seed {args.seed}: must be in [0, 2^63)")
    design = design_of(args)
    out_file("--json", args.json)
    report = verify(design, n=args.n, seed=args.seed, progress=start_progress("verify", args))
    progress_done()
    sys.stdout.write(report.format_table())
    if args.json:
        tableio.write_atomic(args.json, report.to_json() + "\n")
    return 0 if report.passed else 1


def _cmd_embedded(args: argparse.Namespace) -> int:
    import tempfile

    from hqsym.tools import embedded

    design = design_of(args)
    out_file("--json", args.json)
    out_file("--docs", args.docs)
    if args.work:
        out_dir("--work", args.work)
    missing = embedded.missing_tools()
    if missing:
        raise UsageError(
            f"missing {', '.join(missing)}; on Debian: apt-get install gcc-arm-none-eabi "
            "libnewlib-arm-none-eabi qemu-system-arm"
        )
    say = start_progress("embedded", args)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        report = embedded.measure(work, design, progress=say)
    progress_done()
    text = embedded.format_report(report)
    sys.stdout.write(text)
    if args.json:
        tableio.write_atomic(args.json, report.to_json() + "\n")
    if args.docs:
        embedded.update_benchmarks_doc(Path(args.docs), text, section="embedded")
    missed = embedded.missed_targets(report)
    if missed:  # the targets are checks, for any design (docs/benchmarks.md)
        print(f"embedded: {len(missed)} target(s) missed: "
              + ", ".join(f"{t.name} {t.measured:.4g} > {t.target:g}" for t in missed),
              file=sys.stderr)  # fmt: skip
    return 0 if report.exit_code == 0 and report.statuses_match_host and not missed else 1


def _cmd_prove(args: argparse.Namespace) -> int:

    from hqsym.tools import prove

    precisions: tuple[Any, ...] = (
        ("double", "float32") if args.precision == "both" else (args.precision,)
    )
    entries = None
    if args.entries is not None:
        entries = [e for e in (x.strip() for x in args.entries.split(",")) if e]
        unknown = [e for e in entries if e not in prove.entry_names()]
        if unknown or not entries:
            raise UsageError(f"--entries {args.entries}: each one of "
                             f"{', '.join(prove.entry_names())}")  # fmt: skip
    if args.jobs is not None and not 1 <= args.jobs <= 64:
        raise UsageError(f"--jobs {args.jobs}: must lie in [1, 64]")
    out_file("--json", args.json)
    if args.work:
        out_dir("--work", args.work)
    design = design_of(args)
    folder = None
    if args.generated is not None:
        folder = Path(args.generated)
        if not (folder / f"{design.prefix}_runtime.h").is_file():
            raise UsageError(
                f"--generated {args.generated}: no {design.prefix}_runtime.h there "
                "(the folder `hqsym generate --out` wrote for this design)"
            )
    if args.justified is not None:
        out_file("--justified", args.justified)
    paper = design.source is None
    if args.record and (entries is not None or args.precision != "both"
                        or (paper and args.skip_adapter)):  # fmt: skip
        raise UsageError("--record: records a full run (every entry, both precisions, the "
                         "paper's adapter): drop --entries, --precision and "
                         "--skip-adapter")  # fmt: skip
    missing = prove.missing_tools(misra=args.misra)
    if missing:
        raise UsageError(f"{', '.join(missing)} not found; on Debian: apt-get install "
                         "frama-c-base cppcheck")  # fmt: skip
    from hqsym.simulation import firmware_tree

    adapter = (entries is None or "cf_update" in entries) and "float32" in precisions
    if adapter and not args.skip_adapter and firmware_tree.firmware_dir() is None:
        print("hqsym prove: FAILED: CRAZYFLIE_FIRMWARE_DIR does not name the Crazyflie firmware, "
              "so cf_update (the adapter's tick) cannot be analysed: set it to the firmware's "
              "checkout, or pass --skip-adapter (reported as NOT PROVEN)",
              file=sys.stderr)  # fmt: skip
        return 1
    try:
        report = prove.prove(design, precisions, entries, misra=args.misra, jobs=args.jobs,
                             work=Path(args.work) if args.work else None, folder=folder,
                             skip_adapter=args.skip_adapter, record=args.record,
                             justified_file=Path(args.justified) if args.justified else None,
                             progress=start_progress("prove", args))  # fmt: skip
    except prove.ProveError as exc:
        raise UsageError(str(exc)) from None
    progress_done()
    sys.stdout.write(prove.format_report(report))
    if args.record:
        print(f"recorded: {report.recorded_to}" if report.recorded_to else
              "not recorded: the run failed")  # fmt: skip
    if args.json:
        tableio.write_atomic(args.json, report.to_json() + "\n")
    return 0 if report.passed else 1


def _cmd_bench(args: argparse.Namespace) -> int:

    from hqsym.tools import bench
    from hqsym.tools.embedded import update_benchmarks_doc

    design = design_of(args)
    if args.rounds < 3:
        raise UsageError(f"--rounds {args.rounds}: at least 3")
    if not 1 <= args.eval_rows <= 100_000_000:
        raise UsageError(f"--eval-rows {args.eval_rows}: must lie in [1, 100000000]")
    if args.docs and args.only != "all":
        raise UsageError(f"--docs: the host section needs every benchmark (not --only {args.only})")
    out_file("--json", args.json)
    out_file("--docs", args.docs)
    result = bench.run(design, rounds=args.rounds, progress=start_progress("bench", args),
                       eval_rows=args.eval_rows, only=args.only)  # fmt: skip
    progress_done()
    text = bench.format_table(result)
    sys.stdout.write(text)
    if args.json:
        tableio.write_atomic(args.json, result.to_json() + "\n")
    if args.docs:
        update_benchmarks_doc(Path(args.docs), text, section="host")
    return 0


def add_parsers(sub: Any) -> None:
    """Register ``verify``, ``embedded``, ``prove``, ``bench`` on the subcommands ``sub``."""
    ver = sub.add_parser("verify", help="the derivative-correctness certificate of a design: one "
                         "row per check, exit 0 only when every row passes")  # fmt: skip
    add_design_flag(ver)
    ver.add_argument("-n", type=int, default=2000, help="random states (default: 2000)")
    ver.add_argument("--seed", type=int, default=20261213,
                     help="sampling seed (default: 20261213)")  # fmt: skip
    ver.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    ver.set_defaults(func=_cmd_verify)
    emb = sub.add_parser("embedded", help="build, run and measure the float32 controller on an "
                         "emulated Cortex-M4F (QEMU mps2-an386)")  # fmt: skip
    add_design_flag(emb)
    emb.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    emb.add_argument("--docs", metavar="FILE", help="update the embedded section of this "
                     "markdown file (e.g. docs/benchmarks.md)")  # fmt: skip
    emb.add_argument("--work", metavar="DIR", help="keep the build in DIR")
    emb.set_defaults(func=_cmd_embedded)
    prv = sub.add_parser("prove", help="Frama-C EVA over the generated C: no undefined "
                         "behaviour, no non-finite value, for every input the runtime accepts "
                         "(docs/runtime.md)")  # fmt: skip
    add_design_flag(prv)
    prv.add_argument("--precision", default="both", choices=["double", "float32", "both"],
                     help="the variants to analyse (default: both)")  # fmt: skip
    prv.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    prv.add_argument("--entries", metavar="E[,E...]", default=None,
                     help="only these entry points (default: all; docs/runtime.md lists "
                     "them)")  # fmt: skip
    prv.add_argument("--misra", action="store_true",
                     help="also run cppcheck's MISRA C:2012 addon and count by rule")  # fmt: skip
    prv.add_argument("--jobs", type=int, default=None,
                     help="Frama-C runs in parallel (default: all cores)")  # fmt: skip
    prv.add_argument("--work", metavar="DIR", help="keep the drivers, logs and CSVs in DIR")
    prv.add_argument("--generated", metavar="DIR", default=None,
                     help="the design's generated folder, its Crazyflie adapter in DIR/crazyflie "
                     "when it was generated with --crazyflie (default: the design's default "
                     "folder: generated/ for the paper's, <design's folder>/<prefix>_generated/ "
                     "for a user's)")  # fmt: skip
    prv.add_argument("--skip-adapter", action="store_true",
                     help="without the firmware (CRAZYFLIE_FIRMWARE_DIR) or the design's adapter, "
                     "skip cf_update instead of failing; the report says NOT PROVEN")  # fmt: skip
    prv.add_argument("--justified", metavar="FILE", default=None,
                     help="the design's justified list (a markdown file with a prove-justified "
                     "block), and where the template of the unjustified groups is written "
                     "(default: docs/runtime.md's list for the paper's design, the template in "
                     "./<prefix>.justified.md; <design's folder>/<stem>.justified.md for a "
                     "user's)")  # fmt: skip
    prv.add_argument("--record", action="store_true",
                     help="after a full passing run, record its coverage floors: the paper's "
                     "design writes its coverage, scope and entries and the generator's admits "
                     "into hqsym/tools/prove/record.py; a user's design writes "
                     "<design's folder>/<stem>.prove-floors.json, which later runs of the same "
                     "design are judged against")  # fmt: skip
    prv.set_defaults(func=_cmd_prove)
    bn = sub.add_parser("bench", help="host benchmarks: ns per update, C vs CasADi vs Python "
                        "vs the Lee baseline, in one run")  # fmt: skip
    add_design_flag(bn)
    bn.add_argument("--rounds", type=int, default=30,
                    help="interleaved timing rounds, at least 3 (default: 30)")  # fmt: skip
    bn.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    bn.add_argument("--docs", metavar="FILE", help="update the host section of this markdown file")
    bn.add_argument("--only", default="all", choices=["all", "eval"],
                    help="eval: only hqsym eval's throughput and its stages (default: "
                    "all)")  # fmt: skip
    bn.add_argument("--eval-rows", type=int, default=100_000, metavar="N",
                    help="rows in hqsym eval's benchmark file (default: 100000)")  # fmt: skip
    bn.set_defaults(func=_cmd_bench)

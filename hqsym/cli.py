"""The ``hqsym`` command line.

``hqsym eval [--backend symbolic] [--config FILE] INPUT.csv`` evaluates the control law row by row
and writes CSV to stdout. Errors in the user's input exit with status 2 and a one-line message
naming the row and column (or configuration key), never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from hqsym import __version__
from hqsym.config import ConfigError, load_config

__all__ = ["UsageError", "main"]

EXIT_USAGE = 2


class UsageError(Exception):
    """A user error the CLI reports in one line with exit status 2."""


def _cmd_eval(args: argparse.Namespace) -> int:
    from hqsym import evaluate

    cfg = load_config(args.config)
    try:
        with open(args.input, encoding="utf-8", newline="") as fh:
            text = fh.read()
    except OSError as exc:
        raise UsageError(f"{args.input}: {exc.strerror}") from None
    batch = evaluate.parse_csv(text)
    res = evaluate.evaluate_batch(batch, cfg.params, backend=args.backend)
    sys.stdout.write(evaluate.format_csv(res, batch.n, diagnostics=not args.no_diagnostics))
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from hqsym import codegen

    if args.check:
        diff = codegen.check(args.out)
        if diff:
            sys.stdout.write(diff)
            print(
                f"hqsym generate: {args.out} is stale; run `hqsym generate --out {args.out}`",
                file=sys.stderr,
            )
            return 1
        print(f"hqsym generate: {args.out} is up to date", file=sys.stderr)
        return 0
    for path in codegen.generate(args.out):
        print(path)
    return 0


def _cmd_embedded(args: argparse.Namespace) -> int:
    import tempfile
    from pathlib import Path

    from hqsym import embedded

    missing = embedded.missing_tools()
    if missing:
        raise UsageError(
            f"missing {', '.join(missing)}; on Debian: apt-get install gcc-arm-none-eabi "
            "libnewlib-arm-none-eabi qemu-system-arm"
        )
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        report = embedded.measure(work)
    text = embedded.format_report(report)
    sys.stdout.write(text)
    if args.json:
        Path(args.json).write_text(report.to_json() + "\n")
    if args.docs:
        embedded.update_benchmarks_doc(Path(args.docs), text, section="embedded")
    return 0 if report.exit_code == 0 and report.statuses_match_host else 1


def _cmd_bench(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hqsym import bench
    from hqsym.embedded import update_benchmarks_doc

    result = bench.run()
    text = bench.format_table(result)
    sys.stdout.write(text)
    if args.json:
        Path(args.json).write_text(result.to_json() + "\n")
    if args.docs:
        update_benchmarks_doc(Path(args.docs), text, section="host")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from hqsym.experiments import format_summary, run_paper

    if args.scenario != "paper":
        raise UsageError(f"unknown scenario {args.scenario!r}; available: paper")
    rows, files = run_paper(args.out, controller=args.controller, duration=args.duration)
    for path in files:
        print(f"wrote {path}", file=sys.stderr)
    sys.stdout.write(format_summary(rows))
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from hqsym import studies

    out = Path(args.out)
    if args.study == "noise":
        result = studies.noise_study(out)
    elif args.study == "global":

        def bar(done: int, total: int) -> None:
            filled = int(40 * done / total)
            print(f"\r[{'#' * filled}{'.' * (40 - filled)}] {done}/{total}", end="",
                  file=sys.stderr, flush=True)  # fmt: skip

        result = studies.global_study(out, n=args.n, duration=args.duration,
                                      workers=args.workers, progress=bar,
                                      dask=args.dask)  # fmt: skip
        print(file=sys.stderr)
    elif args.study == "disturbance":
        result = studies.disturbance_study(out)
    elif args.study == "lee":
        result = studies.lee_comparison(out)
    else:
        result = studies.rate_study(out)
    text = json.dumps(result, indent=2, default=str)
    (out / f"{args.study}_summary.json").write_text(text + "\n")
    sys.stdout.write(text + "\n")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    import tempfile
    import time
    from pathlib import Path

    from hqsym import codegen, runtime
    from hqsym.experiments import format_summary, run_paper

    out = Path(args.out)
    t0 = time.perf_counter()

    def step(i: int, text: str) -> None:
        print(f"[{i}/4] {text} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)

    gen_dir, _ = runtime.source_dirs()
    with tempfile.TemporaryDirectory() as tmp:
        paths = codegen.generate(tmp)
        stale = codegen.check(gen_dir)
    if stale:
        raise UsageError(f"{gen_dir} differs from freshly generated code; run `hqsym generate`")
    step(1, f"regenerated the C code: {len(paths)} files, identical to {gen_dir}")
    lib = runtime.build_library("double")
    step(2, f"built the C runtime: {lib}")
    rows, files = run_paper(out, controller="c")
    step(3, "simulated the paper's experiment, h(0) = +1 and -1, compiled controller in the loop")
    for path in files:
        print(f"      wrote {path}", file=sys.stderr)
    step(4, "summary")
    sys.stdout.write(format_summary(rows))
    return 0


def _parser() -> argparse.ArgumentParser:
    from hqsym.evaluate import BACKENDS

    parser = argparse.ArgumentParser(
        prog="hqsym",
        description="Hybrid quaternion tracking controller: symbolic model, C code, verification.",
    )
    parser.add_argument("--version", action="version", version=f"hqsym {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("eval", help="evaluate the control law on the rows of a CSV file")
    ev.add_argument("input", metavar="INPUT.csv")
    ev.add_argument("--backend", default="symbolic", choices=sorted(BACKENDS))
    ev.add_argument("--config", metavar="FILE", default=None, help="TOML configuration")
    ev.add_argument(
        "--no-diagnostics", action="store_true", help="write only the leading output columns"
    )
    ev.set_defaults(func=_cmd_eval)
    gen = sub.add_parser("generate", help="write (or check) the generated C code")
    gen.add_argument("--out", default="generated", metavar="DIR", help="default: generated/")
    gen.add_argument(
        "--check", action="store_true", help="exit 1 with a unified diff when DIR is stale"
    )
    gen.set_defaults(func=_cmd_generate)
    emb = sub.add_parser("embedded", help="build, run and measure the float32 controller on an "
                         "emulated Cortex-M4F (QEMU mps2-an386)")  # fmt: skip
    emb.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    emb.add_argument("--docs", metavar="FILE", help="update the embedded section of this "
                     "markdown file (e.g. docs/benchmarks.md)")  # fmt: skip
    emb.add_argument("--work", metavar="DIR", help="keep the build in DIR")
    emb.set_defaults(func=_cmd_embedded)
    bn = sub.add_parser("bench", help="host benchmarks: ns per update, C vs CasADi vs Python "
                        "vs the Lee baseline, in one run")  # fmt: skip
    bn.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    bn.add_argument("--docs", metavar="FILE", help="update the host section of this markdown file")
    bn.set_defaults(func=_cmd_bench)
    sim = sub.add_parser("simulate", help="run a closed-loop scenario and write figures and CSV")
    sim.add_argument("scenario", choices=["paper"], help="paper: the experiment of Section VI")
    sim.add_argument("--out", default="out/paper", metavar="DIR")
    sim.add_argument("--controller", default="c", choices=["c", "c-f32", "symbolic", "lee"])
    sim.add_argument("--duration", type=float, default=30.0, metavar="S")
    sim.set_defaults(func=_cmd_simulate)
    st = sub.add_parser("study", help="the studies: noise, global, disturbance, rate, lee")
    st.add_argument("study", choices=["noise", "global", "disturbance", "rate", "lee"])
    st.add_argument("--out", default="out/studies", metavar="DIR")
    st.add_argument("-n", type=int, default=1000, help="global: number of random initial states")
    st.add_argument("--duration", type=float, default=60.0, metavar="S", help="global: horizon")
    st.add_argument("--workers", type=int, default=None, help="global: processes (all cores)")
    st.add_argument("--dask", metavar="ADDRESS", default=None,
                    help="global: the Dask scheduler to run on (hqsym[cluster])")  # fmt: skip
    st.set_defaults(func=_cmd_study)
    demo = sub.add_parser("demo", help="regenerate, build, and reproduce the paper's experiment")
    demo.add_argument("--out", default="out/demo", metavar="DIR")
    demo.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 success, 2 user error)."""
    from hqsym.evaluate import InputError

    parser = _parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except (ConfigError, InputError, UsageError) as exc:
        print(f"hqsym {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # pragma: no cover - e.g. `hqsym eval x.csv | head`
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

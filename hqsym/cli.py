"""The ``hqsym`` command line.

Every command takes ``--design FILE`` (a ``.py`` with ``DESIGN = ...`` or a ``.toml`` with a
``[design]`` table; default: the paper's design). ``hqsym eval`` evaluates the control law row by
row, ``generate`` writes (or checks) a design's C, ``verify`` prints its derivative-correctness
certificate. Errors in the user's input exit with status 2 and a one-line message naming the file
and the rule (row and column, configuration key), never a traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from hqsym import __version__
from hqsym.config import ConfigError, load_config
from hqsym.design import Design, DesignError, load_design

__all__ = ["UsageError", "main"]

EXIT_USAGE = 2
"""A user error, reported in one line."""
EXIT_BUG = 3
"""An unexpected exception: a bug in hqsym, reported in one line (``--debug``: the traceback)."""


class UsageError(Exception):
    """A user error the CLI reports in one line with exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors in one line (exit 2) instead of a usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _out_dir(flag: str, value: str) -> Path:
    """An output folder that exists or can be created, and is writable; checked before work."""
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {value}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {value}: cannot create it ({exc.strerror})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {value}: not writable")
    return path


def _out_file(flag: str, value: str | None) -> None:
    """An output file whose folder exists and is writable; checked before work."""
    if not value:
        return
    path = Path(value)
    parent = path.resolve().parent
    if path.is_dir():
        raise UsageError(f"{flag} {value}: is a folder, not a file")
    if not parent.is_dir():
        raise UsageError(f"{flag} {value}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{flag} {value}: folder {parent} is not writable")


def _duration(flag: str, value: float, lo: float, hi: float) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise UsageError(f"{flag} {value:g}: must lie in [{lo:g}, {hi:g}] s")


def _design(args: argparse.Namespace) -> Design:
    return load_design(args.design)


def _progress(command: str) -> Callable[[str], None]:
    """A one-line progress report on a terminal (stderr); silent when stderr is piped."""
    tty = sys.stderr.isatty()

    def say(text: str) -> None:
        if tty:
            print(f"\rhqsym {command}: {text:<60}", end="", file=sys.stderr, flush=True)

    return say


def _progress_done() -> None:
    if sys.stderr.isatty():
        print("\r" + " " * 80 + "\r", end="", file=sys.stderr, flush=True)


def _cmd_eval(args: argparse.Namespace) -> int:
    from hqsym import evaluate

    design = _design(args)
    cfg = load_config(args.config, design=design)
    try:
        with open(args.input, "rb") as src:
            sys.stdout.flush()  # eval writes bytes, after any text already written
            out = getattr(sys.stdout, "buffer", None)
            sink = out if out is not None else _TextSink(sys.stdout)
            evaluate.eval_file(src, sink, cfg.params, backend=args.backend, design=design,
                               diagnostics=not args.no_diagnostics)  # fmt: skip
            (out if out is not None else sys.stdout).flush()
    except evaluate.EncodingError as exc:
        raise UsageError(f"{args.input}: {exc}") from None
    except BrokenPipeError:  # the reader went away (`| head`): not an input error
        raise
    except OSError as exc:
        raise UsageError(f"{args.input}: {exc.strerror}") from None
    return 0


class _TextSink:
    """A binary ``write`` onto a text stream without a buffer (ASCII: eval writes no other)."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, data: bytes | memoryview) -> int:
        return int(self._stream.write(str(data, "ascii")))

    def flush(self) -> None:
        self._stream.flush()


def _cmd_generate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hqsym import codegen

    design = _design(args)
    out = Path(args.out)
    if args.check:
        if not out.is_dir():
            raise UsageError(f"--check: {args.out} does not exist; run `hqsym generate"
                             f"{_design_flag(args)} --out {args.out}` first")  # fmt: skip
        if not any(out.glob(f"{design.prefix}_*")):
            raise UsageError(f"--check: {args.out} holds no files of design {design.prefix!r} "
                             "(wrong --design or --out, or run outside a checkout?)")  # fmt: skip
        diff = codegen.check(out, design)
        if diff:
            sys.stdout.write(diff)
            print(
                f"hqsym generate: {args.out} is stale; run `hqsym generate{_design_flag(args)} "
                f"--out {args.out}`",
                file=sys.stderr,
            )
            return 1
        print(f"hqsym generate: {args.out} is up to date", file=sys.stderr)
        return 0
    _out_dir("--out", args.out)
    try:
        paths = codegen.generate(out, design)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror}") from None
    for path in paths:
        print(path)
    return 0


def _design_flag(args: argparse.Namespace) -> str:
    return f" --design {args.design}" if args.design else ""


def _cmd_verify(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hqsym.verify import verify

    design = _design(args)
    if args.n < 10:
        raise UsageError(f"-n {args.n}: at least 10 states")
    _out_file("--json", args.json)
    report = verify(design, n=args.n, seed=args.seed, progress=_progress("verify"))
    _progress_done()
    sys.stdout.write(report.format_table())
    if args.json:
        Path(args.json).write_text(report.to_json() + "\n")
    return 0 if report.passed else 1


def _cmd_embedded(args: argparse.Namespace) -> int:
    import tempfile
    from pathlib import Path

    from hqsym import embedded

    design = _design(args)
    missing = embedded.missing_tools()
    if missing:
        raise UsageError(
            f"missing {', '.join(missing)}; on Debian: apt-get install gcc-arm-none-eabi "
            "libnewlib-arm-none-eabi qemu-system-arm"
        )
    _out_file("--json", args.json)
    _out_file("--docs", args.docs)
    say = _progress("embedded")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        say("building the M4F image, running it under QEMU with an instruction trace")
        report = embedded.measure(work, design)
    _progress_done()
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

    design = _design(args)
    if args.rounds < 3:
        raise UsageError(f"--rounds {args.rounds}: at least 3")
    _out_file("--json", args.json)
    _out_file("--docs", args.docs)
    result = bench.run(design, rounds=args.rounds, progress=_progress("bench"))
    _progress_done()
    text = bench.format_table(result)
    sys.stdout.write(text)
    if args.json:
        Path(args.json).write_text(result.to_json() + "\n")
    if args.docs:
        update_benchmarks_doc(Path(args.docs), text, section="host")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from hqsym.experiments import format_summary, run_paper
    from hqsym.sim import MAX_DURATION

    if args.scenario != "paper":
        raise UsageError(f"unknown scenario {args.scenario!r}; available: paper")
    _duration("--duration", args.duration, 0.01, MAX_DURATION)
    design = _design(args)
    cfg = load_config(args.config, design=design)
    out = _out_dir("--out", args.out)
    say = _progress("simulate")
    say(f"simulating {args.duration:g} s twice (h(0) = +1 and -1)")
    rows, files = run_paper(out, controller=args.controller, duration=args.duration,
                            design=design, params=cfg.params)  # fmt: skip
    _progress_done()
    for path in files:
        print(f"wrote {path}", file=sys.stderr)
    sys.stdout.write(format_summary(rows))
    return 0


def _cmd_study(args: argparse.Namespace) -> int:

    from hqsym import studies
    from hqsym.sim import MAX_DURATION

    if not 1 <= args.n <= 1_000_000:
        raise UsageError(f"-n {args.n}: must lie in [1, 1000000]")
    _duration("--duration", args.duration, 0.01, MAX_DURATION)
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise UsageError(f"--workers {args.workers}: must lie in [1, 1024]")
    design = _design(args)
    out = _out_dir("--out", args.out)
    say = _progress("study")
    if args.study == "noise":
        say("noise: three feedbacks from two starts")
        result = studies.noise_study(out, design=design)
    elif args.study == "global":

        def bar(done: int, total: int) -> None:
            filled = int(40 * done / total)
            say(f"[{'#' * filled}{'.' * (40 - filled)}] {done}/{total}")

        result = studies.global_study(out, n=args.n, duration=args.duration,
                                      workers=args.workers, progress=bar,
                                      dask=args.dask, design=design)  # fmt: skip
    elif args.study == "disturbance":
        say("disturbance: 120 s with b, then beyond K")
        result = studies.disturbance_study(out, design=design)
    elif args.study == "lee":
        say("lee: hybrid and Lee from 180 deg")
        result = studies.lee_comparison(out, design=design)
    else:
        say("rate: the paper's scenario at 11 controller rates")
        result = studies.rate_study(out, design=design)
    _progress_done()
    from hqsym.jsonout import dumps

    text = dumps(result)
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

    design = _design(args)
    if design.is_default:
        gen_dir, _ = runtime.source_dirs()
        with tempfile.TemporaryDirectory() as tmp:
            paths = codegen.generate(tmp)
            stale = codegen.check(gen_dir)
        if stale:
            raise UsageError(f"{gen_dir} differs from freshly generated code; run `hqsym generate`")
        step(1, f"regenerated the C code: {len(paths)} files, identical to {gen_dir}")
    else:
        gen_dir = runtime.design_dir(design)
        step(1, f"generated design {design.prefix} ({design.digest()}) into {gen_dir}")
    lib = runtime.build_library("double", design=design)
    step(2, f"built the C runtime: {lib}")
    rows, files = run_paper(out, controller="c", design=design)
    step(3, "simulated the paper's experiment, h(0) = +1 and -1, compiled controller in the loop")
    for path in files:
        print(f"      wrote {path}", file=sys.stderr)
    step(4, "summary")
    sys.stdout.write(format_summary(rows))
    return 0


def _parser() -> argparse.ArgumentParser:
    from hqsym.evaluate import BACKENDS

    parser = _Parser(
        prog="hqsym",
        description="Hybrid quaternion tracking controller: symbolic model, C code, verification. "
        "Exit status: 0 success, 1 a check failed (verify, generate --check, embedded), 2 a user "
        "error (one line on stderr), 3 a bug in hqsym (rerun with --debug for the traceback).",
    )
    parser.add_argument("--version", action="version", version=f"hqsym {__version__}")
    debug_help = "show the traceback of an unexpected error (default: off, one line)"
    parser.add_argument("--debug", action="store_true", help=debug_help)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    design_help = ("the design: a .py file with DESIGN = ControllerSpec(...) or Design(...), or a "
                   ".toml file with a [design] table (default: the paper's design)")  # fmt: skip
    ev = sub.add_parser("eval", help="evaluate the control law on the rows of a CSV file")
    ev.add_argument("input", metavar="INPUT.csv")
    ev.add_argument("--design", metavar="FILE", default=None, help=design_help)
    ev.add_argument("--backend", default="symbolic", choices=sorted(BACKENDS),
                    help="symbolic: the CasADi model; c, c-f32: the generated C law entry "
                    "(default: symbolic)")  # fmt: skip
    ev.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="TOML configuration (default: the design's defaults)",
    )
    ev.add_argument(
        "--no-diagnostics", action="store_true", help="write only the leading output columns"
    )
    ev.set_defaults(func=_cmd_eval)
    gen = sub.add_parser("generate", help="write (or check) the generated C code")
    gen.add_argument("--design", metavar="FILE", default=None, help=design_help)
    gen.add_argument("--out", default="generated", metavar="DIR", help="default: generated/")
    gen.add_argument(
        "--check", action="store_true", help="exit 1 with a unified diff when DIR is stale"
    )
    gen.set_defaults(func=_cmd_generate)
    ver = sub.add_parser("verify", help="the derivative-correctness certificate of a design: one "
                         "row per check, exit 0 only when every row passes")  # fmt: skip
    ver.add_argument("--design", metavar="FILE", default=None, help=design_help)
    ver.add_argument("-n", type=int, default=2000, help="random states (default: 2000)")
    ver.add_argument("--seed", type=int, default=20261213,
                     help="sampling seed (default: 20261213)")  # fmt: skip
    ver.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    ver.set_defaults(func=_cmd_verify)
    emb = sub.add_parser("embedded", help="build, run and measure the float32 controller on an "
                         "emulated Cortex-M4F (QEMU mps2-an386)")  # fmt: skip
    emb.add_argument("--design", metavar="FILE", default=None, help=design_help)
    emb.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    emb.add_argument("--docs", metavar="FILE", help="update the embedded section of this "
                     "markdown file (e.g. docs/benchmarks.md)")  # fmt: skip
    emb.add_argument("--work", metavar="DIR", help="keep the build in DIR")
    emb.set_defaults(func=_cmd_embedded)
    bn = sub.add_parser("bench", help="host benchmarks: ns per update, C vs CasADi vs Python "
                        "vs the Lee baseline, in one run")  # fmt: skip
    bn.add_argument("--design", metavar="FILE", default=None, help=design_help)
    bn.add_argument("--rounds", type=int, default=30,
                    help="interleaved timing rounds (default: 30)")  # fmt: skip
    bn.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    bn.add_argument("--docs", metavar="FILE", help="update the host section of this markdown file")
    bn.set_defaults(func=_cmd_bench)
    sim = sub.add_parser("simulate", help="run a closed-loop scenario and write figures and CSV")
    sim.add_argument("scenario", choices=["paper"], help="paper: the experiment of Section VI")
    sim.add_argument("--design", metavar="FILE", default=None, help=design_help)
    sim.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="TOML configuration (parameters; default: the design's defaults)",
    )
    sim.add_argument(
        "--out",
        default="out/paper",
        metavar="DIR",
        help="folder for the CSV, JSON and figures (default: out/paper)",
    )
    sim.add_argument(
        "--controller",
        default="c",
        choices=["c", "c-f32", "symbolic", "lee"],
        help="the compiled runtime (double, float32), the Python reference step, "
        "or the Lee baseline (default: c)",
    )
    sim.add_argument("--duration", type=float, default=30.0, metavar="S",
                     help="simulated seconds, 0.01 to 600 (default: 30)")  # fmt: skip
    sim.set_defaults(func=_cmd_simulate)
    st = sub.add_parser("study", help="the studies: noise, global, disturbance, rate, lee")
    st.add_argument("study", choices=["noise", "global", "disturbance", "rate", "lee"])
    st.add_argument("--design", metavar="FILE", default=None, help=design_help)
    st.add_argument(
        "--out",
        default="out/studies",
        metavar="DIR",
        help="folder for the figures, CSV and summary JSON (default: out/studies)",
    )
    st.add_argument(
        "-n", type=int, default=1000, help="global: number of random initial states (default: 1000)"
    )
    st.add_argument("--duration", type=float, default=60.0, metavar="S",
                    help="global: horizon of each run, 0.01 to 600 s (default: 60)")  # fmt: skip
    st.add_argument(
        "--workers", type=int, default=None, help="global: processes (default: all cores)"
    )
    st.add_argument("--dask", metavar="ADDRESS", default=None,
                    help="global: the Dask scheduler to run on (hqsym[cluster])")  # fmt: skip
    st.set_defaults(func=_cmd_study)
    demo = sub.add_parser("demo", help="regenerate, build, and reproduce the paper's experiment")
    demo.add_argument("--design", metavar="FILE", default=None, help=design_help)
    demo.add_argument(
        "--out",
        default="out/demo",
        metavar="DIR",
        help="folder for the CSV and figures (default: out/demo)",
    )
    demo.set_defaults(func=_cmd_demo)
    for cmd in sub.choices.values():  # --debug after the command too
        cmd.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                         help=debug_help)  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 success, 2 user error)."""
    from hqsym.evaluate import InputError

    parser = _parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except (ConfigError, InputError, UsageError, DesignError) as exc:
        _progress_done()
        print(f"hqsym {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. `hqsym eval x.csv | head`: stop quietly
        # what is still buffered would fail again at exit: send it nowhere
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 0
    except KeyboardInterrupt:
        _progress_done()
        print(f"hqsym {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # the boundary: anything else is a bug, said in one line
        _progress_done()
        if args.debug:
            raise
        print(f"hqsym {args.command}: internal error ({type(exc).__name__}: {_one_line(exc)}); "
              "this is a bug in hqsym: rerun with --debug for the traceback and report it",
              file=sys.stderr)  # fmt: skip
        return EXIT_BUG


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 400 else text[:400] + " ..."


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""The ``hqsym`` command line.

Every command takes ``--design FILE`` (a ``.py`` with ``DESIGN = ...`` or a ``.toml`` with a
``[design]`` table; default: the paper's design). ``hqsym eval`` evaluates the control law row by
row, ``generate`` writes (or checks) a design's C, ``verify`` prints its derivative-correctness
certificate. Errors in the user's input exit with status 2 and a one-line message naming the file
and the rule (row and column, configuration key), never a traceback.
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

_START = time.perf_counter()
"""When the command started (the demo reports its time from here: the imports included)."""

from hqsym import __version__  # noqa: E402
from hqsym.bindings import tableio  # noqa: E402
from hqsym.designs.config import ConfigError, load_config  # noqa: E402
from hqsym.designs.design import Design, DesignError, load_design  # noqa: E402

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


def _check_out_dir(flag: str, value: str) -> None:
    """As :func:`_out_dir`, without creating anything: the folder exists, or the nearest
    existing folder above it is writable."""
    path = Path(value)
    if path.exists():
        if not path.is_dir():
            raise UsageError(f"{flag} {value}: exists and is not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise UsageError(f"{flag} {value}: not writable")
        return
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{flag} {value}: cannot create it ({parent} is not a folder)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {value}: cannot create it ({parent} is not writable)")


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


class Progress:
    """Progress of one command on stderr. On a terminal, one line redrawn in place (a bar for
    counted steps); when stderr is piped or a file, one plain line per phase (and one per quarter
    of a counted phase), never a carriage return; nothing with ``--quiet``.

    A command creates it once its arguments are checked, so an error found before any work is the
    only line on stderr; :meth:`done` clears the terminal line before an error or the results,
    so a later error is the last line."""

    def __init__(self, command: str, quiet: bool = False, stream: Any = None) -> None:
        self.command = command
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet or self.stream is None
        try:
            self.tty = bool(self.stream.isatty()) if not self.quiet else False
        except (AttributeError, ValueError, OSError):
            self.tty = False
        self._t0 = time.perf_counter()
        self._shown = False  # a terminal line is on screen
        self._phase = ""
        self._quarter = -1
        self._lazy = False

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed stderr never stops the work
            self.quiet = True

    def __call__(self, text: str) -> None:
        """A new phase, ``text``."""
        self.phase(text)

    def phase(self, text: str, lazy: bool = False) -> None:
        """A new phase: its own line when piped, the terminal line otherwise. ``lazy``: shown at
        its first :meth:`step` (for work that still checks its arguments first)."""
        if self.quiet:
            return
        self._phase, self._quarter = text, -1
        self._lazy = lazy
        if lazy:
            return
        elapsed = time.perf_counter() - self._t0
        if self.tty:
            self._write(f"\r\x1b[2Khqsym {self.command}: {text} [{elapsed:.0f} s]")
            self._shown = True
        else:
            self._write(f"hqsym {self.command}: {text} [{elapsed:.1f} s]\n")

    def step(self, done: int, total: int) -> None:
        """``done`` of ``total`` steps of the current phase: a bar on a terminal; a line at each
        quarter when piped."""
        if self.quiet or total <= 0:
            return
        if self._lazy:
            self.phase(self._phase)
        frac = min(max(done / total, 0.0), 1.0)
        elapsed = time.perf_counter() - self._t0
        if self.tty:
            filled = int(30 * frac)
            bar = "#" * filled + "." * (30 - filled)
            self._write(f"\r\x1b[2Khqsym {self.command}: {self._phase} [{bar}] {done}/{total} "
                        f"[{elapsed:.0f} s]")  # fmt: skip
            self._shown = True
            return
        quarter = int(4 * frac)
        if quarter > self._quarter and quarter > 0:
            self._quarter = quarter
            self._write(f"hqsym {self.command}: {self._phase}: {done}/{total} "
                        f"[{elapsed:.1f} s]\n")  # fmt: skip

    def done(self) -> None:
        """Clear the terminal line (nothing to do when piped)."""
        if self._shown and not self.quiet:
            self._write("\r\x1b[2K")
        self._shown = False


_CURRENT: list[Progress] = []
"""The running command's reporter (so that :func:`main` can clear it before an error)."""


def _progress(command: str, args: argparse.Namespace | None = None) -> Progress:
    """The progress reporter of ``command`` (``--quiet`` in ``args`` silences it); created once
    the command's arguments are checked."""
    quiet = bool(getattr(args, "quiet", False)) if args is not None else False
    reporter = Progress(command, quiet=quiet)
    _CURRENT[:] = [reporter]
    return reporter


def _progress_done() -> None:
    for reporter in _CURRENT:
        reporter.done()


EVAL_PROGRESS_BYTES = 64 << 20
"""[bytes] ``hqsym eval`` reports progress on inputs of this size and more (a few seconds)."""


def _cmd_eval(args: argparse.Namespace) -> int:
    from hqsym.bindings import evaluate, tableio

    try:  # the arguments first: the input, its format, the output, before any work
        tableio.format_of(args.input)
    except tableio.FormatError as exc:
        raise UsageError(str(exc)) from None
    try:
        with open(args.input, "rb"):
            pass
    except OSError as exc:
        raise UsageError(f"{args.input}: {exc.strerror}") from None
    if args.output is not None:
        _out_file("--output", args.output)
        try:
            tableio.format_of(args.output)
        except tableio.FormatError as exc:
            raise UsageError(f"--output {exc}") from None
        if tableio.same_file(args.input, args.output):
            raise UsageError(f"--output {args.output}: is the input file {args.input}; "
                             "write elsewhere")  # fmt: skip
    elif tableio.same_file_fd(args.input, sys.stdout):
        raise UsageError(f"the standard output is the input file {args.input} (1<> or >>); "
                         "write elsewhere, or use --output")  # fmt: skip
    design = _design(args)
    _check_precision(design, args.backend, "--backend")
    cfg = load_config(args.config, design=design)
    size = os.stat(args.input).st_size
    progress = None
    if size >= EVAL_PROGRESS_BYTES:  # a large file: progress by the megabytes read
        say = _progress("eval", args)
        say(f"{args.input} ({size / 1e6:,.0f} MB) -> {args.output or 'stdout'}")

        def progress(done: int) -> None:
            say.step(done // 1_000_000, max(size // 1_000_000, 1))

    try:
        sys.stdout.flush()  # eval writes bytes, after any text already written
        out = getattr(sys.stdout, "buffer", None)
        evaluate.eval_path(args.input, args.output, cfg.params, backend=args.backend,
                           design=design, diagnostics=not args.no_diagnostics,
                           stdout=out if out is not None else _TextSink(sys.stdout),
                           progress=progress)  # fmt: skip
        _progress_done()
    except (evaluate.InputFileError, tableio.FormatError) as exc:
        raise UsageError(f"{args.input}: {exc}") from None
    except tableio.OutputError as exc:
        raise UsageError(str(exc)) from None
    except tableio.SameFileError as exc:  # (checked again as eval starts)
        raise UsageError(str(exc)) from None
    return 0  # any other OSError (the cache, say) names its own file (main)


class _TextSink:
    """A binary ``write`` onto a text stream without a buffer (ASCII: eval writes no other)."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, data: bytes | memoryview) -> int:
        return int(self._stream.write(str(data, "ascii")))

    def flush(self) -> None:
        self._stream.flush()


QUICK_VERIFY_STATES = 50
"""States of the quick verify ``generate`` runs before writing (about 1 s)."""


def _cmd_generate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hqsym import codegen
    from hqsym.codegen.crazyflie import CrazyflieError

    design = _design(args)
    if args.out is None:  # the paper's: generated/; a user's: beside its file, never generated/
        src = design.source
        args.out = ("generated" if src is None
                    else str(src.path.parent / f"{design.prefix}_generated"))  # fmt: skip
    out = Path(args.out)
    if args.crazyflie_config is not None and not Path(args.crazyflie_config).is_file():
        raise UsageError(f"--crazyflie-config {args.crazyflie_config}: no such file")
    if (args.crazyflie or args.crazyflie_config) and "float32" not in design.precisions:
        raise UsageError(
            f"--crazyflie: design {design.prefix!r} emits no float32 variant, which the "
            'Crazyflie adapter needs (add "float32" to its precisions)'
        )
    if args.check:
        if not out.is_dir():
            raise UsageError(f"--check: {args.out} does not exist; run `hqsym generate"
                             f"{_design_flag(args)} --out {args.out}` first")  # fmt: skip
        if not any(out.glob(f"{design.prefix}_*")):
            raise UsageError(f"--check: {args.out} holds no files of design {design.prefix!r} "
                             "(wrong --design or --out, or run outside a checkout?)")  # fmt: skip
        try:
            diff = codegen.check(out, design, crazyflie=True if args.crazyflie else None,
                                 crazyflie_config=args.crazyflie_config)  # fmt: skip
        except CrazyflieError as exc:
            raise UsageError(f"--crazyflie: {exc}") from None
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
    _check_out_dir("--out", args.out)  # arguments before the work
    _check_envelope(args, design, out)
    if not args.no_verify:
        from hqsym.verification.verify import verify

        quick = verify(design, n=QUICK_VERIFY_STATES, compiled=False)
        if not quick.passed:
            print(f"hqsym generate: design {design.prefix!r} fails verify (row "
                  f"{', '.join(quick.failed())}); see `hqsym verify{_design_flag(args)}`, or "
                  "generate anyway with --no-verify", file=sys.stderr)  # fmt: skip
            return 1
    _out_dir("--out", args.out)
    try:
        paths = codegen.generate(out, design, crazyflie=True if args.crazyflie else None,
                                 crazyflie_config=args.crazyflie_config)  # fmt: skip
    except CrazyflieError as exc:
        raise UsageError(f"--crazyflie: {exc}") from None
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror}") from None
    for path in paths:
        print(path)
    return 0


def _cmd_firmware_build(args: argparse.Namespace) -> int:
    import shutil
    import tempfile

    from hqsym import codegen
    from hqsym.codegen.crazyflie import CrazyflieError
    from hqsym.tools import firmware_build as fwb

    design = _design(args)  # the arguments first, before any work
    if args.crazyflie_config is not None and not Path(args.crazyflie_config).is_file():
        raise UsageError(f"--crazyflie-config {args.crazyflie_config}: no such file")
    if "float32" not in design.precisions:
        raise UsageError(f"design {design.prefix!r} emits no float32 variant, which the "
                         'Crazyflie adapter needs (add "float32" to its precisions)')  # fmt: skip
    _out_file("--json", args.json)
    try:
        fw = fwb.require_firmware()
    except fwb.FirmwareBuildError as exc:
        raise UsageError(str(exc)) from None
    missing = fwb.missing_tools()
    if missing:
        raise UsageError(f"{', '.join(missing)} not found; on Debian: apt-get install make "
                         "gcc-arm-none-eabi libnewlib-arm-none-eabi")  # fmt: skip
    if args.out is not None:
        _check_out_dir("--out", args.out)
        if Path(args.out).resolve().is_relative_to(fw):
            raise UsageError(f"--out {args.out}: inside the firmware tree {fw}; the build never "
                             "writes there (choose a folder outside it)")  # fmt: skip
    args.crazyflie = True
    scratch = Path(tempfile.mkdtemp(prefix="hqsym-firmware-"))
    out = Path(args.out) if args.out is not None else scratch / "design"
    _check_envelope(args, design, out)
    say = _progress("firmware build", args)
    ok = False
    try:
        say(f"rendering design {design.prefix!r} with its Crazyflie app into {out}")
        _out_dir("--out", str(out))
        try:
            codegen.generate(out, design, crazyflie=True, crazyflie_config=args.crazyflie_config)
        except CrazyflieError as exc:
            raise UsageError(f"--crazyflie: {exc}") from None
        app = out / "crazyflie" / f"app_{design.prefix}"
        try:
            report = fwb.build(app, fw, design.prefix, scratch, progress=say)
        except fwb.FirmwareBuildError as exc:
            raise UsageError(str(exc)) from None
        ok = True
    finally:
        # a failed build keeps its log (the error names it)
        keep = args.keep or (not ok and any(scratch.rglob(fwb.LOG_NAME)))
        if not keep:
            shutil.rmtree(scratch, ignore_errors=True)
    report.kept = args.out is not None or args.keep
    _progress_done()
    sys.stdout.write(fwb.format_report(report))
    if args.keep:
        print(f"hqsym firmware build: kept {scratch}", file=sys.stderr)
    if args.json:
        tableio.write_atomic(args.json, report.to_json() + "\n")
    for failure in report.failures:
        print(f"hqsym firmware build: {failure}", file=sys.stderr)
    return 0 if report.passed else 1


def _design_flag(args: argparse.Namespace) -> str:
    return f" --design {args.design}" if args.design else ""


def _cmd_verify(args: argparse.Namespace) -> int:

    from hqsym.verification.verify import verify

    if args.n < 10:
        raise UsageError(f"-n {args.n}: at least 10 states")
    if not 0 <= args.seed < 2**63:
        raise UsageError(f"--seed {args.seed}: must be in [0, 2^63)")
    design = _design(args)
    _out_file("--json", args.json)
    report = verify(design, n=args.n, seed=args.seed, progress=_progress("verify", args))
    _progress_done()
    sys.stdout.write(report.format_table())
    if args.json:
        tableio.write_atomic(args.json, report.to_json() + "\n")
    return 0 if report.passed else 1


def _cmd_embedded(args: argparse.Namespace) -> int:
    import tempfile
    from pathlib import Path

    from hqsym.tools import embedded

    design = _design(args)
    _out_file("--json", args.json)
    _out_file("--docs", args.docs)
    if args.work:
        _out_dir("--work", args.work)
    missing = embedded.missing_tools()
    if missing:
        raise UsageError(
            f"missing {', '.join(missing)}; on Debian: apt-get install gcc-arm-none-eabi "
            "libnewlib-arm-none-eabi qemu-system-arm"
        )
    say = _progress("embedded", args)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        report = embedded.measure(work, design, progress=say)
    _progress_done()
    text = embedded.format_report(report)
    sys.stdout.write(text)
    if args.json:
        tableio.write_atomic(args.json, report.to_json() + "\n")
    if args.docs:
        embedded.update_benchmarks_doc(Path(args.docs), text, section="embedded")
    return 0 if report.exit_code == 0 and report.statuses_match_host else 1


def _cmd_prove(args: argparse.Namespace) -> int:
    from pathlib import Path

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
    _out_file("--json", args.json)
    if args.work:
        _out_dir("--work", args.work)
    design = _design(args)
    folder = None
    if args.generated is not None:
        folder = Path(args.generated)
        if not (folder / f"{design.prefix}_runtime.h").is_file():
            raise UsageError(
                f"--generated {args.generated}: no {design.prefix}_runtime.h there "
                "(the folder `hqsym generate --out` wrote for this design)"
            )
    missing = prove.missing_tools(misra=args.misra)
    if missing:
        raise UsageError(f"{', '.join(missing)} not found; on Debian: apt-get install "
                         "frama-c-base cppcheck")  # fmt: skip
    try:
        report = prove.prove(design, precisions, entries, misra=args.misra, jobs=args.jobs,
                             work=Path(args.work) if args.work else None, folder=folder,
                             progress=_progress("prove", args))  # fmt: skip
    except prove.ProveError as exc:
        raise UsageError(str(exc)) from None
    _progress_done()
    sys.stdout.write(prove.format_report(report))
    if args.json:
        tableio.write_atomic(args.json, report.to_json() + "\n")
    return 0 if report.passed else 1


def _cmd_bench(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hqsym.tools import bench
    from hqsym.tools.embedded import update_benchmarks_doc

    design = _design(args)
    if args.rounds < 3:
        raise UsageError(f"--rounds {args.rounds}: at least 3")
    if not 1 <= args.eval_rows <= 100_000_000:
        raise UsageError(f"--eval-rows {args.eval_rows}: must lie in [1, 100000000]")
    if args.docs and args.only != "all":
        raise UsageError(f"--docs: the host section needs every benchmark (not --only {args.only})")
    _out_file("--json", args.json)
    _out_file("--docs", args.docs)
    result = bench.run(design, rounds=args.rounds, progress=_progress("bench", args),
                       eval_rows=args.eval_rows, only=args.only)  # fmt: skip
    _progress_done()
    text = bench.format_table(result)
    sys.stdout.write(text)
    if args.json:
        tableio.write_atomic(args.json, result.to_json() + "\n")
    if args.docs:
        update_benchmarks_doc(Path(args.docs), text, section="host")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from hqsym.bindings import tableio
    from hqsym.simulation.scenario import ScenarioError, load_scenario
    from hqsym.simulation.sim import MAX_DURATION

    if args.duration is not None:
        _duration("--duration", args.duration, 0.01, MAX_DURATION)
    if args.sitl:
        return _simulate_sitl(args)
    for flag, value in (("--estimator", args.estimator), ("--kalman-start", args.kalman_start),
                        ("--imu", args.imu), ("--motor-lag", args.motor_lag),
                        ("--yaw-offset", args.yaw_offset)):  # fmt: skip
        if value is not None:
            raise UsageError(f"{flag}: for the firmware SITL only (add --sitl)")
    try:
        scenario = None if args.scenario == "paper" else load_scenario(args.scenario)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    design = _design(args)
    _check_precision(design, args.controller, "--controller")
    config, config_label = _flown_config(args.config, design, getattr(scenario, "vehicle", None))
    cfg = load_config(config, design=design)
    out = _out_dir("--out", args.out)
    args.config_label = config_label
    with tableio.writing(args.format):
        return _simulate(args, scenario, design, cfg, out)


def _simulate_sitl(args: argparse.Namespace) -> int:
    """``hqsym simulate SCENARIO --sitl``: hqsym's rendered Crazyflie adapter in the firmware
    SITL (the peers study's: the firmware's motor chain and supervisor, its Kalman filter with
    --estimator kalman), with the configuration's gains as PARAM writes."""
    from hqsym.simulation import peers
    from hqsym.tools.firmware import FirmwareError

    if args.design is not None:
        raise UsageError("--design: --sitl flies the Crazyflie adapter built on the committed "
                         "generated/ design")  # fmt: skip
    if args.scenario not in peers.SCENARIO_NAMES:
        raise UsageError(f"--sitl: scenario {args.scenario!r}: one of "
                         f"{', '.join(peers.SCENARIO_NAMES)}")  # fmt: skip
    if args.controller != "c":
        raise UsageError("--controller: --sitl flies the adapter (the float32 runtime)")
    if args.format != "csv":
        raise UsageError(f"--format {args.format}: --sitl writes its trace as CSV only")
    lag = 0.0 if args.motor_lag is None else args.motor_lag
    if not (math.isfinite(lag) and 0.0 <= lag <= 1.0):
        raise UsageError(f"--motor-lag {lag!r}: must lie in [0, 1] s")
    if args.yaw_offset is not None and not math.isfinite(args.yaw_offset):
        raise UsageError(f"--yaw-offset {args.yaw_offset!r}: must be finite")
    design = _design(args)
    config, label = _flown_config(args.config, design, peers.peers_vehicle(lag))
    params = None if config == str(_tuned_path()) else peers.config_params(
        load_config(config, design=design))  # fmt: skip
    if params is not None and config is None:  # the paper's gains on the Crazyflie's mass
        params["mass"] = peers.CONTROLLER_MASS
    out = _out_dir("--out", args.out)
    try:
        from hqsym.tools.firmware import require_firmware_dir

        require_firmware_dir()  # before any work: the only stderr line
    except FirmwareError as exc:
        raise UsageError(f"--sitl needs the Crazyflie firmware: {exc}") from None
    try:
        options = peers.SitlOptions(estimator=args.estimator or "true",
                                    kalman_start=args.kalman_start or "true",
                                    imu=args.imu or "raw")  # fmt: skip
        flight = peers.Flight("hqsym", args.scenario, args.yaw_offset or 0.0, lag)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    say = _progress("simulate", args)
    say(f"building the firmware SITL and flying {flight.label} with {label}")
    try:
        exe = peers.build_sitl()
        out.mkdir(parents=True, exist_ok=True)
        vf = peers.write_vehicle(peers.peers_vehicle(lag), out / f"{flight.label}_vehicle.txt")
        trace = out / f"{flight.label}.csv"
        row = peers.fly(exe, flight, vf, trace, params, args.duration, options=options)
    except FirmwareError as exc:
        raise UsageError(f"--sitl needs the Crazyflie firmware: {exc}") from None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    row["config"] = label
    summary = out / f"{flight.label}_summary.json"
    from hqsym.bindings.jsonout import dumps

    tableio.write_atomic(summary, dumps(row) + "\n")
    _progress_done()
    for path in (trace, summary):
        print(f"wrote {path}", file=sys.stderr)
    t5 = row["t_within_5cm_s"]
    sys.stdout.write(
        "| scenario | estimate | motor lag | altitude lost | within 5 cm after | final error | "
        "largest body rate | supervisor cut |\n|---|---|---|---|---|---|---|---|\n"
        f"| {flight.label} | {options.estimator} ({options.imu} IMU) | {1000 * lag:g} ms | "
        f"{row['alt_lost_m']:.3f} m | {'never' if t5 != t5 else f'{t5:.2f} s'} | "
        f"{1e3 * row['final_err_m']:.3f} mm | {row['max_rate_dps']:.0f} deg/s | "
        f"{row['supervisor_cut']} |\n\ngains: {label}\n"
    )
    return 0


def _tuned_path() -> Path:
    from hqsym.codegen.crazyflie import TUNED

    return TUNED


def _flown_config(value: str | None, design: Design, vehicle: Any) -> tuple[str | None, str]:
    """The configuration a flight takes and how to name it: ``--config FILE``; ``paper`` (the
    design's defaults: for the paper's design, the paper's gains); by default the tuned
    configuration of the ``crazyflie`` vehicle (hqsym/tuned/crazyflie.toml) when the paper's
    design flies a vehicle derived from that preset, else the design's defaults."""
    from hqsym.codegen.crazyflie import TUNED

    if value == "paper":
        return None, "the design's defaults" if not design.is_default else "the paper's gains"
    if value is not None:
        return value, value
    if design.is_default and vehicle is not None and vehicle.name.startswith("crazyflie"):
        return str(TUNED), "hqsym/tuned/crazyflie.toml (the crazyflie vehicle's tuned gains)"
    return None, "the design's defaults" if not design.is_default else "the paper's gains"


def _with_rate_loop(vehicle: Any, cfg: Any) -> Any:
    """``vehicle`` with the configuration's ``[rate_loop]`` (gains, lead) where it has one."""
    from dataclasses import replace

    if cfg.rate_gain is not None:
        vehicle = replace(vehicle, rate_gain=cfg.rate_gain)
    if cfg.lead != (0.0, 1.0):
        vehicle = replace(vehicle, lead_motor_tau=cfg.lead[0], lead_ratio=cfg.lead[1])
    return vehicle


def _check_precision(design: Design, backend: str, flag: str) -> None:
    """The C backends ``c`` and ``c-f32`` need the design to emit double and float32 C."""
    variant = {"c": "double", "c-f32": "float32"}.get(backend)
    if variant is not None and variant not in design.precisions:
        where = str(design.source.path) if design.source is not None else f"design {design.prefix}"
        other = "c-f32" if variant == "double" else "c"
        raise UsageError(f"{where}: emits {', '.join(design.precisions)} only, not {variant} "
                         f"(use {flag} {other})")  # fmt: skip


def _simulate(args: argparse.Namespace, scenario: Any, design: Design, cfg: Any, out: Path) -> int:
    """``hqsym simulate`` once its arguments are checked."""
    from dataclasses import replace

    from hqsym.simulation.experiments import format_summary, run_paper
    from hqsym.simulation.scenario import fly, metrics, write_outputs

    say = _progress("simulate", args)
    if scenario is None:
        duration = 30.0 if args.duration is None else args.duration
        say(f"simulating {duration:g} s twice (h(0) = +1 and -1)")
        rows, files = run_paper(out, controller=args.controller, duration=duration,
                                design=design, params=cfg.params)  # fmt: skip
        _progress_done()
        for path in files:
            print(f"wrote {path}", file=sys.stderr)
        sys.stdout.write(format_summary(rows))
        return 0
    if args.controller not in ("c", "c-f32") and scenario.vehicle.actuators == "motors":
        raise UsageError(f"--controller {args.controller}: a vehicle with motors flies the "
                         "compiled runtime (c or c-f32)")  # fmt: skip
    if args.duration is not None:
        scenario = replace(scenario, duration=args.duration)
    if scenario.vehicle.actuators == "motors":
        # the configuration's [rate_loop] flies the rate loop, as the adapter's kw* and lead
        scenario = replace(scenario, vehicle=_with_rate_loop(scenario.vehicle, cfg))
    say(
        f"flying {scenario.name} ({scenario.duration:g} s) on {scenario.vehicle.name} with "
        f"{args.config_label}"
    )
    res = fly(scenario, cfg.params, design, args.controller, cfg.options)
    summary = {"scenario": scenario.name, "vehicle": scenario.vehicle.name,
               "design": design.prefix, "config": args.config_label, **metrics(res)}  # fmt: skip
    title = f"{scenario.name} on {scenario.vehicle.name}" + (
        "" if design.is_default else f" (design {design.prefix})"
    )
    files = write_outputs(scenario, res, summary, out, title)
    _progress_done()
    for path in files:
        print(f"wrote {path}", file=sys.stderr)
    sys.stdout.write(_format_metrics(summary))
    return 0


def _format_metrics(summary: dict[str, Any]) -> str:
    """The printed summary of one flight."""

    def ms(x: float) -> str:
        return "never" if not math.isfinite(x) else f"{x:.2f} s"

    return (
        f"| scenario | altitude lost | within 5 cm after | final error | largest error | "
        f"largest body rate | saturated | NaN |\n|---|---|---|---|---|---|---|---|\n"
        f"| {summary['scenario']} | {summary['altitude_lost_m']:.3f} m | "
        f"{ms(summary['time_within_5cm_s'])} | {1e3 * summary['final_error_m']:.3f} mm | "
        f"{summary['max_error_m']:.3f} m | {summary['max_body_rate_deg_s']:.0f} deg/s | "
        f"{100 * summary['saturation_share']:.1f} % | {summary['nan_count']} |\n"
        + (f"\ngains: {summary['config']}\n" if "config" in summary else "")
    )


def _load_toml(flag: str, path: str) -> dict[str, Any]:
    """A TOML file for a flag, or a one-line error."""
    from hqsym.designs.config import tomllib  # type: ignore[attr-defined]

    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise UsageError(f"{flag} {path}: {exc.strerror}") from None
    try:
        data: dict[str, Any] = tomllib.loads(raw.decode("utf-8-sig"))
        return data
    except (ValueError, UnicodeDecodeError) as exc:  # TOMLDecodeError, 4,300-digit ints
        raise UsageError(f"{flag} {path}: malformed TOML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise UsageError(f"{flag} {path}: nested too deeply") from None


def _check_envelope(args: argparse.Namespace, design: Design, out: Path) -> None:
    """``generate`` with the Crazyflie adapter: its configuration (``--crazyflie-config``, the
    one the folder records, or the shipped tuned one) must hold ``b_max`` at the crazyflie
    vehicle's disturbance envelope."""
    from hqsym import codegen
    from hqsym.codegen.crazyflie import CrazyflieError, check_envelope

    opts = codegen._options(out, True if args.crazyflie else None, args.crazyflie_config)
    if not opts["crazyflie"]:
        return
    cfg = opts["crazyflie_config"]
    if args.crazyflie_config is not None:  # given from the current folder
        path: Path | None = Path(args.crazyflie_config)
    else:  # recorded: relative to the folder
        path = None if cfg is None else (Path(cfg) if Path(cfg).is_absolute() else out / cfg)
    try:
        check_envelope(design, path)
    except CrazyflieError as exc:
        default = cfg or "hqsym/tuned/crazyflie.toml"
        shown = (f"--crazyflie-config {args.crazyflie_config}" if args.crazyflie_config
                 is not None else f"--crazyflie: {default}")  # fmt: skip
        raise UsageError(f"{shown}: {exc}") from None


def _tune_settings(path: str | None) -> tuple[Any, dict[str, tuple[float, float]] | None]:
    """``[tune.weights]`` and ``[tune.space]`` of a settings file."""
    from dataclasses import fields

    from hqsym.simulation.tune import Weights

    if path is None:
        return Weights(), None
    data = _load_toml("--settings", path)
    unknown = sorted(set(data) - {"tune"})
    tune = data.get("tune", {})
    if unknown or not isinstance(tune, dict) or set(tune) - {"weights", "space"}:
        raise UsageError(f"--settings {path}: expected only [tune.weights] and [tune.space]")
    names = {f.name for f in fields(Weights)}
    weights: dict[str, float] = {}
    for key, value in tune.get("weights", {}).items():
        if key not in names:
            raise UsageError(f"--settings {path}: tune.weights.{key}: unknown; known: "
                             f"{', '.join(sorted(names))}")  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(float(value)) and value >= 0):  # fmt: skip
            raise UsageError(f"--settings {path}: tune.weights.{key} = {value!r}: a number >= 0")
        weights[key] = float(value)
    space: dict[str, tuple[float, float]] | None = None
    if "space" in tune:
        space = {}
        for key, value in tune["space"].items():
            if (not isinstance(value, list) or len(value) != 2 or any(
                    isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)
                    or not 0 < value[0] < value[1] < math.inf):  # fmt: skip
                raise UsageError(f"--settings {path}: tune.space.{key} = {value!r}: [low, high] "
                                 "with 0 < low < high")  # fmt: skip
            space[key] = (float(value[0]), float(value[1]))
    return Weights(**weights), space


def _vehicle(value: str) -> Any:
    return _vehicle_and_variations(value)[0]


def _vehicle_and_variations(value: str) -> tuple[Any, Any]:
    """The ``--vehicle`` (a preset or a TOML file's ``[vehicle]``) and the file's
    ``[variations]`` (or None)."""
    from hqsym.designs.vehicle import VehicleError, parse_vehicle, preset
    from hqsym.simulation.variations import VariationError, Variations

    try:
        if not value.endswith(".toml"):
            return preset(value), None
        data = _load_toml("--vehicle", value)
        if "vehicle" not in data:
            raise UsageError(f"--vehicle {value}: no [vehicle] table")
        vehicle = parse_vehicle(data["vehicle"], f"--vehicle {value}: [vehicle]")
        variations = None
        if "variations" in data:
            variations = Variations.parse(data["variations"], f"--vehicle {value}: [variations]")
        return vehicle, variations
    except (VehicleError, VariationError) as exc:
        raise UsageError(str(exc)) from None


def _variations_file(path: str) -> Any:
    """``--variations FILE``: its ``[variations]`` table."""
    from hqsym.simulation.variations import VariationError, Variations

    data = _load_toml("--variations", path)
    if set(data) != {"variations"}:
        raise UsageError(f"--variations {path}: expected only a [variations] table")
    try:
        return Variations.parse(data["variations"], f"--variations {path}: [variations]")
    except VariationError as exc:
        raise UsageError(str(exc)) from None


def _cmd_tune(args: argparse.Namespace) -> int:

    from hqsym.simulation.scenario import ScenarioError, load_scenario
    from hqsym.simulation.tune import parse_measure, tune, write_report
    from hqsym.simulation.variations import VariationError

    if not 10 <= args.budget <= 1_000_000:
        raise UsageError(f"--budget {args.budget}: must lie in [10, 1000000] evaluations")
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be >= 0")
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise UsageError(f"--workers {args.workers}: must lie in [1, 1024]")
    if not 1 <= args.samples <= 4096:
        raise UsageError(f"--samples {args.samples}: must lie in [1, 4096] members")
    if not (math.isfinite(args.rate_fraction) and 0 < args.rate_fraction <= 1):
        raise UsageError(f"--rate-fraction {args.rate_fraction}: must lie in (0, 1]")
    try:
        parse_measure(args.objective)
    except ValueError as exc:
        raise UsageError(f"--objective: {exc}") from None
    if not args.out.endswith(".toml"):
        raise UsageError(f"--out {args.out}: the tuned configuration is a .toml file")
    _out_file("--out", args.out)
    vehicle, variations = _vehicle_and_variations(args.vehicle)
    if args.variations is not None:
        variations = _variations_file(args.variations)
    try:
        scenarios = [load_scenario(s) for s in args.scenarios]
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    for sc in scenarios:
        if sc.vehicle.actuators != "motors":
            raise UsageError(f"scenario {sc.name}: tune flies vehicles with motors")
    if vehicle.actuators != "motors":
        raise UsageError(f"--vehicle {args.vehicle}: tune flies vehicles with motors "
                         "(e.g. crazyflie)")  # fmt: skip
    weights, space = _tune_settings(args.settings)
    design = _design(args)
    config, config_label = _flown_config(args.config, design, vehicle)
    try:
        start = load_config(config, design=design)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    vehicle = _with_rate_loop(vehicle, start)  # the start's [rate_loop] flies the rate loop
    dask = _dask_client("--dask", args.dask)
    say = _progress("tune", args)
    say(f"starting from {config_label}")
    members = [1 if sc.variations is None and variations is None else args.samples
               for sc in scenarios]  # fmt: skip
    say.phase(f"differential evolution over {len(scenarios)} scenario(s) x {max(members)} "
              f"member(s), {args.budget} evaluations of {sum(members)} flight(s) each "
              "(progress: evaluations)", lazy=True)  # fmt: skip

    try:
        result = tune(vehicle, scenarios, design, budget=args.budget, seed=args.seed,
                      workers=args.workers, dask=dask,
                      weights=weights, space=space,
                      progress=say.step, variations=variations, samples=args.samples,
                      measure=args.objective, rate_fraction=args.rate_fraction,
                      start=start.params)  # fmt: skip
    except VariationError as exc:
        raise UsageError(str(exc)) from None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    say("writing the configuration, the report and the figures")
    command = "hqsym " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["tune"] else "hqsym tune"
    files = write_report(result, design, vehicle, scenarios, Path(args.out), command)
    _progress_done()
    for path in files:
        print(f"wrote {path}", file=sys.stderr)
    sys.stdout.write(Path(files[1]).read_text())
    return 0 if result.verify_passed else 1


def _cmd_study(args: argparse.Namespace) -> int:
    from hqsym.bindings import tableio
    from hqsym.simulation.sim import MAX_DURATION

    if not 1 <= args.n <= 1_000_000:
        raise UsageError(f"-n {args.n}: must lie in [1, 1000000]")
    _duration("--duration", args.duration, 0.01, MAX_DURATION)
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise UsageError(f"--workers {args.workers}: must lie in [1, 1024]")
    sitl = ("peers", "margins", "robustness")
    if args.study in sitl and args.format != "csv":
        raise UsageError(f"--format {args.format}: study {args.study} writes its tables as CSV "
                         "only")  # fmt: skip
    for flag, value in (("--estimator", args.estimator), ("--kalman-start", args.kalman_start),
                        ("--imu", args.imu)):  # fmt: skip
        if value is not None and args.study not in ("peers", "margins"):
            raise UsageError(f"{flag}: only study peers and margins take the SITL's estimator "
                             "chain (robustness flies both)")  # fmt: skip
    takes = {"--controllers": ("margins", "robustness"), "--scenarios": ("margins",),
             "--grid-ms": ("margins",), "--tolerance-ms": ("margins",),
             "--rows": ("robustness",), "--estimators": ("robustness",)}  # fmt: skip
    for flag, studies_ in takes.items():
        if getattr(args, flag[2:].replace("-", "_")) is not None and args.study not in studies_:
            raise UsageError(f"{flag}: only study {' and '.join(studies_)} takes it")
    if args.config is not None and args.study not in sitl:
        raise UsageError("--config: only study peers, margins and robustness fly the adapter's "
                         "law parameters")  # fmt: skip
    design = _design(args)
    out = _out_dir("--out", args.out)
    with tableio.writing(args.format):
        result = _study(args, design, out)
    from hqsym.bindings.jsonout import dumps

    text = dumps(result)
    tableio.write_atomic(out / f"{args.study}_summary.json", text + "\n")
    sys.stdout.write(text + "\n")
    return 0


def _study(args: argparse.Namespace, design: Design, out: Path) -> dict[str, Any]:
    """The study ``hqsym study`` names, once its arguments are checked; returns its summary."""
    from hqsym.simulation import studies

    say = _progress("study", args)
    result: dict[str, Any]
    if args.study == "noise":
        say("noise: three feedbacks from two starts")
        result = studies.noise_study(out, design=design)
    elif args.study == "global":
        dask = _dask_client("--dask", args.dask)
        say.phase(f"global: {args.n} starts, {args.duration:g} s each", lazy=True)
        result = studies.global_study(out, n=args.n, duration=args.duration,
                                      workers=args.workers, progress=say.step,
                                      dask=dask, design=design)  # fmt: skip
    elif args.study == "disturbance":
        say("disturbance: 120 s with b, then beyond K")
        result = studies.disturbance_study(out, design=design)
    elif args.study == "lee":
        say("lee: hybrid and Lee from 180 deg")
        result = studies.lee_comparison(out, design=design)
    elif args.study in ("peers", "margins", "robustness"):
        result = _sitl_study(args, out, say)
    else:
        say("rate: the paper's scenario at 11 controller rates")
        result = studies.rate_study(out, design=design)
    _progress_done()
    return result


def _sitl_study(args: argparse.Namespace, out: Path, say: Progress) -> dict[str, Any]:
    """``study peers``, ``margins`` or ``robustness``: the SITL's studies (the adapter and the
    firmware's controllers), their options checked before any work."""
    from hqsym.simulation import robustness
    from hqsym.simulation.peers import CONTROLLERS, SCENARIOS, SitlOptions, peers_study
    from hqsym.tools.firmware import FirmwareError

    if args.design is not None:
        raise UsageError(f"--design: study {args.study} flies the Crazyflie adapter, which is "
                         "built on the committed generated/ design")  # fmt: skip
    params = None
    if args.config is not None:  # the configuration, as PARAM writes of the adapter
        from hqsym.simulation.peers import config_params

        params = config_params(load_config(args.config))
    try:
        options = SitlOptions(estimator=args.estimator or "true",
                              kalman_start=args.kalman_start or "true",
                              imu=args.imu or "raw")  # fmt: skip
        controllers = args.controllers or CONTROLLERS
        if args.study == "peers":
            return peers_study(out, progress=say, hqsym_params=params, options=options)
        if args.study == "margins":
            scenarios = (robustness.parse_scenarios(args.scenarios) if args.scenarios
                         else SCENARIOS)  # fmt: skip
            return robustness.margins_study(
                out, progress=say, hqsym_params=params, controllers=controllers,
                scenarios=scenarios, options=options,
                grid_ms=10 if args.grid_ms is None else args.grid_ms,
                tolerance_ms=1 if args.tolerance_ms is None else args.tolerance_ms,
            )  # fmt: skip
        return robustness.robustness_study(out, progress=say, hqsym_params=params,
                                           controllers=controllers, variations=args.rows,
                                           estimators=args.estimators or
                                           tuple(robustness.ESTIMATORS))  # fmt: skip
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except FirmwareError as exc:
        raise UsageError(f"study {args.study} needs the Crazyflie firmware: {exc}") from None


def _cmd_demo(args: argparse.Namespace) -> int:
    import json

    from hqsym import codegen
    from hqsym.bindings import runtime
    from hqsym.simulation.experiments import format_summary, run_paper

    out = _out_dir("--out", args.out)  # before any work
    design = _design(args)
    say = _progress("demo", args)
    checked: list[str] = []

    def check_generated() -> None:
        """The committed generated/ regenerated in memory and compared (while the figures are
        drawn in a child process)."""
        gen_dir, _ = runtime.source_dirs()
        stale = codegen.check(gen_dir)
        if stale:
            raise UsageError(f"{gen_dir} differs from freshly generated code; run `hqsym generate`")
        manifest = json.loads((gen_dir / codegen.MANIFEST).read_text(encoding="utf-8"))
        checked.append(f"regenerated the C code: {len(manifest['files'])} files, identical to "
                       f"{gen_dir}")  # fmt: skip

    if design.is_default:
        say("building the C runtime")
    else:
        say(f"generating design {design.prefix} ({design.digest()}) and building its runtime")
    lib = runtime.build_library("double", design=design)
    say("simulating the paper's experiment, h(0) = +1 and -1; writing tables and figures"
        + ("; regenerating the C code" if design.is_default else ""))  # fmt: skip
    rows, files = run_paper(out, controller="c", design=design,
                            meanwhile=check_generated if design.is_default else None)  # fmt: skip
    from dataclasses import asdict

    from hqsym.bindings.jsonout import dumps

    elapsed = time.perf_counter() - _START
    summary = out / "demo_summary.json"
    tableio.write_atomic(summary, dumps({"command": "hqsym demo", "elapsed_s": elapsed,
                                         "runs": [asdict(r) for r in rows],
                                         "files": [p.name for p in files]}) + "\n")  # fmt: skip
    say.done()
    if not say.quiet:
        for line in [f"built the C runtime: {lib}", *checked,
                     *(f"wrote {p}" for p in [*files, summary])]:  # fmt: skip
            print(line, file=sys.stderr)
        print(f"hqsym demo: done in {elapsed:.1f} s (since the command started)", file=sys.stderr)
    sys.stdout.write(format_summary(rows))
    return 0


def _cmd_docs(args: argparse.Namespace) -> int:
    from hqsym.tools import docs

    if args.design is not None:
        raise UsageError("--design: hqsym docs writes the figures of the committed paper's design "
                         "(generated/ and docs/data/), not of a user's")  # fmt: skip
    root = Path(args.root) if args.root else docs.default_root()
    if not (root / "docs").is_dir() or not (root / "README.md").is_file():
        raise UsageError(f"--root {root}: no README.md and docs/ (run from a checkout)")
    data = Path(args.data) if args.data else root / "docs" / "data"
    if args.check and args.refresh:
        raise UsageError("--check and --refresh: choose one (a refresh rewrites the docs)")
    unknown = [n for n in args.refresh or [] if n not in docs.REFRESH]
    if unknown:
        raise UsageError(f"--refresh {unknown[0]}: not a snapshot ({', '.join(docs.REFRESH)})")
    try:
        if args.refresh:
            say = _progress("docs", args)
            written_snapshots = docs.refresh(args.refresh, data, progress=say)
            say.done()
            for path in written_snapshots:
                print(f"wrote {path}", file=sys.stderr)
        if args.check:
            found = docs.check(root, data)
            for m in found:
                print(m)
            return 1 if found else 0
        written, problems = docs.fill(root, data)
    except docs.DocsError as exc:
        raise UsageError(str(exc)) from None
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    for m in problems:
        print(m)
    return 1 if problems else 0


DOCS: dict[str, str] = {
    "eval": "README.md, section `hqsym eval`",
    "generate": "README.md, section Code generation and the C runtime; docs/designs.md",
    "verify": "docs/designs.md (what verify proves, samples and searches)",
    "embedded": "docs/benchmarks.md (the M4F figures), docs/firmware.md",
    "bench": "docs/benchmarks.md",
    "simulate": "docs/studies.md",
    "study": "docs/studies.md",
    "tune": "docs/studies.md (tuning), docs/firmware.md (the tuned adapter)",
    "demo": "README.md, section Quick start",
    "prove": "docs/runtime.md, section Proof",
    "docs": "README.md, section Development: docs from data",
    "firmware": "docs/firmware.md, section Building the firmware",
}
"""The document each subcommand's ``--help`` names (a test checks that each exists)."""


def _eval_epilog() -> str:
    """``hqsym eval --help``'s columns, formats and where the output goes."""
    from textwrap import fill

    from hqsym.bindings.evaluate import INPUT_COLUMNS, output_columns

    def cols(names: Sequence[str]) -> str:
        return fill(" ".join(names), width=88, initial_indent="  ", subsequent_indent="  ")

    return (
        "formats: the extension of INPUT and of --output chooses: .csv (UTF-8, a header row),\n"
        ".parquet, .arrow (Arrow IPC, file or stream format). Output goes to --output (written\n"
        "atomically), else to stdout as CSV. Values round-trip exactly (CSV: the shortest "
        "decimal).\n\ninput columns (any order, each once; others ignored):\n"
        + cols(INPUT_COLUMNS)
        + "\n\noutput columns (--no-diagnostics: up to jump):\n"
        + cols(output_columns(True))
        + "\n\nbad input: exit 2, one line naming the row and column."
    )


def _add_sitl_chain(parser: argparse.ArgumentParser, scope: str) -> None:
    """The firmware SITL's sensor and estimator chain flags (``--estimator``, ``--kalman-start``,
    ``--imu``: :class:`hqsym.simulation.peers.SitlOptions`' choices), their help saying where
    they apply (``scope``)."""
    parser.add_argument("--estimator", choices=["true", "kalman"], default=None,
                        help=f"{scope}: fly on the true state or the firmware's extended Kalman "
                        "filter on 100 Hz motion capture, 1 mm noise (default: true)")  # fmt: skip
    parser.add_argument("--kalman-start", choices=["true", "level"], default=None,
                        help=f"{scope}, --estimator kalman: the filter's initial attitude, the "
                        "true one or level (the firmware's start; default: true)")  # fmt: skip
    parser.add_argument("--imu", choices=["raw", "bmi088"], default=None,
                        help=f"{scope}: the gyro and accelerometer raw, or through the BMI088 "
                        "driver's low-pass filters (default: raw)")  # fmt: skip


def _parser() -> argparse.ArgumentParser:
    from hqsym.bindings.evaluate import BACKENDS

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
    ev = sub.add_parser("eval", help="evaluate the control law on the rows of a table (CSV, "
                        "Parquet or Arrow)")  # fmt: skip
    ev.add_argument("input", metavar="INPUT", help="a .csv, .parquet or .arrow file (Arrow IPC, "
                    "file or stream format)")  # fmt: skip
    ev.add_argument("--output", "-o", metavar="FILE", default=None,
                    help="write the results here, atomically, in the format of its extension "
                    "(.csv, .parquet, .arrow; default: CSV on stdout)")  # fmt: skip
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
    gen.add_argument("--out", default=None, metavar="DIR",
                     help="default: generated/ for the paper's design, <design's folder>/"
                     "<prefix>_generated/ for a user's")  # fmt: skip
    gen.add_argument("--no-verify", action="store_true",
                     help="skip the quick verify (a few seconds) that refuses a design whose "
                     "certificate fails")  # fmt: skip
    gen.add_argument(
        "--check", action="store_true", help="exit 1 with a unified diff when DIR is stale"
    )
    gen.add_argument("--crazyflie", action="store_true",
                     help="also the Crazyflie adapter, its PARAM/LOG groups, a host SITL and the "
                     "firmware app folder, in DIR/crazyflie/ (kept on regeneration: the folder's "
                     "manifest records it)")  # fmt: skip
    gen.add_argument("--crazyflie-config", metavar="FILE", default=None,
                     help="the adapter's default gains from this configuration (an `hqsym tune` "
                     "output; implies --crazyflie; default for the paper's design: hqsym's "
                     "tuned crazyflie configuration, else the design's defaults)")  # fmt: skip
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
    prv = sub.add_parser("prove", help="Frama-C EVA over the generated C: no undefined "
                         "behaviour, no non-finite value, for every input the runtime accepts "
                         "(docs/runtime.md)")  # fmt: skip
    prv.add_argument("--design", metavar="FILE", default=None, help=design_help)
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
    prv.set_defaults(func=_cmd_prove)
    bn = sub.add_parser("bench", help="host benchmarks: ns per update, C vs CasADi vs Python "
                        "vs the Lee baseline, in one run")  # fmt: skip
    bn.add_argument("--design", metavar="FILE", default=None, help=design_help)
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
    sim = sub.add_parser("simulate", help="fly a scenario and write figures, CSV and a JSON "
                         "summary (docs/studies.md)")  # fmt: skip
    sim.add_argument("scenario", metavar="SCENARIO",
                     help="paper (the experiment of Section VI), recover-120, recover-170, step, "
                     "circle-yaw-flip, or a scenario file (.toml, hqsym.scenario)")  # fmt: skip
    sim.add_argument("--design", metavar="FILE", default=None, help=design_help)
    sim.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="TOML configuration (parameters), or `paper` for the design's defaults (the "
        "paper's gains); default: the crazyflie vehicle's tuned configuration "
        "(hqsym/tuned/crazyflie.toml) when the paper's design flies a crazyflie scenario, else "
        "the design's defaults; the summary says which was flown",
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
    sim.add_argument("--duration", type=float, default=None, metavar="S",
                     help="simulated seconds, 0.01 to 600 (default: the scenario's; paper: "
                     "30)")  # fmt: skip
    sim.add_argument("--format", default="csv", choices=["csv", "parquet", "arrow"],
                     help="the results' tables: CSV, Parquet or Arrow IPC (default: "
                     "csv)")  # fmt: skip
    sim.add_argument("--sitl", action="store_true",
                     help="fly hqsym's rendered Crazyflie adapter in the firmware SITL (the "
                     "firmware's motor chain and supervisor; needs CRAZYFLIE_FIRMWARE_DIR): "
                     "SCENARIO one of recover-120 recover-170 step circle-yaw-flip spin-x spin-y "
                     "spin-z")  # fmt: skip
    _add_sitl_chain(sim, "--sitl")
    sim.add_argument("--motor-lag", type=float, default=None, metavar="S",
                     help="--sitl: the motors' time constant [s] (default: 0)")  # fmt: skip
    sim.add_argument(
        "--yaw-offset",
        type=float,
        default=None,
        metavar="DEG",
        help="--sitl: the initial yaw off the reference (circle-yaw-flip) [deg]",
    )
    sim.set_defaults(func=_cmd_simulate)
    st = sub.add_parser("study", help="the studies: noise, global, disturbance, rate, lee, peers, "
                        "margins, robustness")  # fmt: skip
    st.add_argument("study", choices=["noise", "global", "disturbance", "rate", "lee", "peers",
                                      "margins", "robustness"])  # fmt: skip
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
    st.add_argument("--config", metavar="FILE", default=None,
                    help="peers: the adapter's law parameters (a configuration TOML, e.g. from "
                    "hqsym tune; default: the adapter's defaults)")  # fmt: skip
    st.add_argument("--dask", metavar="ADDRESS", default=None,
                    help="global: the Dask scheduler to run on (hqsym[cluster])")  # fmt: skip
    _add_sitl_chain(st, "peers, margins")
    st.add_argument("--controllers", nargs="+", metavar="C", default=None,
                    help="margins, robustness: the controllers flown (hqsym lee mellinger "
                    "brescianini pid; default: all)")  # fmt: skip
    st.add_argument("--scenarios", nargs="+", metavar="S", default=None,
                    help="margins: the scenarios (recover-120 recover-170 step "
                    "circle-yaw-flip+178 circle-yaw-flip-178 spin-x spin-y spin-z; default: "
                    "the first five)")  # fmt: skip
    st.add_argument("--grid-ms", type=int, default=None, metavar="MS",
                    help="margins: the coarse grid's step, 1 to 150 ms (default: 10)")  # fmt: skip
    st.add_argument("--tolerance-ms", type=int, default=None, metavar="MS",
                    help="margins: the bisection's tolerance, 1 ms to the grid's step "
                    "(default: 1)")  # fmt: skip
    st.add_argument("--rows", nargs="+", metavar="V", default=None,
                    help="robustness: the variations flown (nominal, lag20, ..., spin-z; "
                    "default: all)")  # fmt: skip
    st.add_argument("--estimators", nargs="+", metavar="E", default=None,
                    help="robustness: the chains (true kalman; default: both)")  # fmt: skip
    st.add_argument("--format", default="csv", choices=["csv", "parquet", "arrow"],
                    help="the study's tables: CSV, Parquet or Arrow IPC (default: "
                    "csv)")  # fmt: skip
    st.set_defaults(func=_cmd_study)
    tn = sub.add_parser("tune", help="find gains for a design on a vehicle over scenarios "
                        "(differential evolution; docs/studies.md)")  # fmt: skip
    tn.add_argument("--design", metavar="FILE", default=None, help=design_help)
    tn.add_argument("--vehicle", required=True, metavar="V",
                    help="a preset (crazyflie) or a .toml file with a [vehicle] table")  # fmt: skip
    tn.add_argument("--scenarios", required=True, nargs="+", metavar="S",
                    help="built-in scenarios (recover-120, recover-170, step, circle-yaw-flip) "
                    "or .toml files")  # fmt: skip
    tn.add_argument("--budget", type=int, default=600, metavar="N",
                    help="objective evaluations, exactly (each flies every member of every "
                    "scenario), at least 10 (default: 600)")  # fmt: skip
    tn.add_argument("--variations", metavar="FILE", default=None,
                    help="TOML with a [variations] table: the family flown for the scenarios "
                    "without their own (default: the --vehicle file's; "
                    "hqsym.simulation.variations)")  # fmt: skip
    tn.add_argument("--samples", type=int, default=8, metavar="N",
                    help="members of each family, the nominal first (Sobol, by --seed; "
                    "default: 8)")  # fmt: skip
    tn.add_argument("--objective", default="worst", metavar="M",
                    help="a scenario's cost over its members: worst, or cvar:ALPHA (the mean "
                    "of the worst ALPHA share; default: worst)")  # fmt: skip
    tn.add_argument("--rate-fraction", type=float, default=0.8, metavar="F",
                    help="the body rate must stay within this share of the gyro's range; a "
                    "candidate beyond it is penalised (default: 0.8)")  # fmt: skip
    tn.add_argument("--config", metavar="FILE", default=None,
                    help="the configuration to start from (its gains are the first candidate, "
                    "its other parameters and [rate_loop] stay), or `paper` for the design's "
                    "defaults; default: hqsym/tuned/crazyflie.toml for the paper's design on a "
                    "crazyflie vehicle, else the design's defaults")  # fmt: skip
    tn.add_argument("--seed", type=int, default=0, help="optimiser seed (default: 0)")
    tn.add_argument("--workers", type=int, default=None,
                    help="processes (default: all cores)")  # fmt: skip
    tn.add_argument("--dask", metavar="ADDRESS", default=None,
                    help="the Dask scheduler to evaluate on (hqsym[cluster])")  # fmt: skip
    tn.add_argument("--settings", metavar="FILE", default=None,
                    help="TOML with [tune.weights] (altitude_lost, time_within, "
                    "tracking_error, peak_rate, saturation) and [tune.space] (gain = [low, "
                    "high])")  # fmt: skip
    tn.add_argument("--out", required=True, metavar="FILE",
                    help="the tuned configuration (.toml); report, figures beside it")  # fmt: skip
    tn.set_defaults(func=_cmd_tune)
    demo = sub.add_parser("demo", help="regenerate, build, and reproduce the paper's experiment")
    demo.add_argument("--design", metavar="FILE", default=None, help=design_help)
    demo.add_argument(
        "--out",
        default="out/demo",
        metavar="DIR",
        help="folder for the CSV and figures (default: out/demo)",
    )
    demo.set_defaults(func=_cmd_demo)
    dc = sub.add_parser("docs", help="fill the measured figures of README.md and docs/*.md from "
                        "the JSON of recorded runs (docs/data/), or --check them")  # fmt: skip
    dc.add_argument("--design", metavar="FILE", default=None,
                    help="not taken: the docs are of the committed paper's design")  # fmt: skip
    dc.add_argument("--check", action="store_true",
                    help="change nothing; exit 1 with one line per figure that differs from its "
                    "JSON (file:line, key, doc text, JSON value)")  # fmt: skip
    dc.add_argument("--data", metavar="DIR", default=None,
                    help="the snapshots' folder (default: docs/data)")  # fmt: skip
    dc.add_argument("--root", metavar="DIR", default=None,
                    help="the checkout (default: the one holding this package)")  # fmt: skip
    dc.add_argument("--refresh", nargs="+", action="extend", metavar="NAME", default=None,
                    help="first run these snapshots' commands again and store their JSON "
                    "(repeatable): bench, embedded, prove, demo, simulate_paper, study_noise, "
                    "study_global, "
                    "study_disturbance, study_rate, study_lee, study_peers, "
                    "study_peers_paper_gains, study_margins, study_robustness, "
                    "firmware_build")  # fmt: skip
    dc.set_defaults(func=_cmd_docs)
    fwp = sub.add_parser("firmware", help="the real Crazyflie firmware with a design's app: "
                         "build cf2.elf and its size report (needs "
                         "CRAZYFLIE_FIRMWARE_DIR)")  # fmt: skip
    fw_sub = fwp.add_subparsers(
        dest="action", metavar="ACTION", required=True, parser_class=_Parser
    )
    fwb = fw_sub.add_parser("build", help="render the design's Crazyflie app, build the "
                            "firmware's cf2.elf with it and the firmware's own "
                            "examples/app_out_of_tree_controller, and report the flash and RAM "
                            "hqsym adds (exit 1 on a warning from hqsym's files or a size target "
                            "missed)")  # fmt: skip
    fwb.add_argument("--design", metavar="FILE", default=None, help=design_help)
    fwb.add_argument("--crazyflie-config", metavar="FILE", default=None,
                     help="the adapter's default gains from this configuration (as generate's; "
                     "default for the paper's design: hqsym's tuned crazyflie configuration, "
                     "else the design's defaults)")  # fmt: skip
    fwb.add_argument("--out", metavar="DIR", default=None,
                     help="render the design's folder here and build in its "
                     "crazyflie/app_<prefix>/ (kept; default: a scratch folder, removed "
                     "unless --keep)")  # fmt: skip
    fwb.add_argument("--json", metavar="FILE", help="also write the sizes and warnings as JSON")
    fwb.add_argument("--keep", action="store_true",
                     help="keep the scratch folder (the rendered app, the example app, the "
                     "build logs) and say where")  # fmt: skip
    fwb.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=debug_help)
    fwb.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS,
                     help="no progress on stderr (errors are still reported)")  # fmt: skip
    fwb.set_defaults(func=_cmd_firmware_build)
    fwb_help = next(a.help for a in fw_sub._choices_actions)
    helps = {a.dest: a.help for a in sub._choices_actions}
    for name, cmd in sub.choices.items():  # each command's help names its documentation
        doc = DOCS.get(name)
        if doc is not None:
            cmd.description = f"{helps.get(name) or name}. Documentation: {doc}."
    fwb.description = f"{fwb_help}. Documentation: {DOCS['firmware']}."
    ev.formatter_class = argparse.RawDescriptionHelpFormatter
    ev.epilog = _eval_epilog()
    for cmd in sub.choices.values():  # --debug after the command too
        cmd.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                         help=debug_help)  # fmt: skip
        cmd.add_argument("--quiet", "-q", action="store_true",
                         help="no progress on stderr (errors are still reported)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 success, 2 user error)."""
    from hqsym.bindings.evaluate import InputError
    from hqsym.bindings.runtime import CacheError
    from hqsym.bindings.tableio import OutputError

    parser = _parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    if sys.stdout is None or not _fd_open(sys.stdout):
        print(f"hqsym {args.command}: error: stdout is closed; redirect it to a file or "
              "/dev/null", file=sys.stderr)  # fmt: skip
        return EXIT_USAGE
    try:
        return func(args)
    except (ConfigError, InputError, UsageError, DesignError, OutputError, CacheError) as exc:
        _progress_done()
        print(f"hqsym {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. `hqsym eval x.csv | head`: stop quietly
        # what is still buffered would fail again at exit: send it nowhere
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 0
    except KeyboardInterrupt as exc:  # SIGINT; SIGTERM, SIGHUP in eval (tableio.Interrupted)
        _progress_done()
        print(f"hqsym {args.command}: interrupted", file=sys.stderr)
        return 128 + int(getattr(exc, "signum", 2))
    except OSError as exc:
        if exc.errno not in _USER_ERRNOS:
            raise
        _progress_done()  # a full disk, a quota, a file-size limit, a read-only folder
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"hqsym {args.command}: error: {where}{exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # the boundary: anything else is a bug, said in one line
        _progress_done()
        if args.debug:
            raise
        print(f"hqsym {args.command}: internal error ({type(exc).__name__}: {_one_line(exc)}); "
              "this is a bug in hqsym: rerun with --debug for the traceback and report it",
              file=sys.stderr)  # fmt: skip
        return EXIT_BUG


_USER_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES,
                          errno.EPERM})  # fmt: skip
"""OSErrors that are the environment's, not a bug: said in one line, exit 2."""


DASK_TIMEOUT = 10.0
"""Seconds to reach a Dask scheduler before it is a one-line error."""
_DASK_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx|inproc)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}")


def _dask_client(flag: str, address: str | None) -> Any:
    """A connected ``distributed.Client`` for ``--dask ADDRESS`` (None without it), or a
    one-line error: a malformed address at once, an unreachable scheduler after
    :data:`DASK_TIMEOUT` seconds."""
    if address is None:
        return None
    if not _DASK_ADDRESS.fullmatch(address):
        raise UsageError(f"{flag} {address}: not a scheduler address (tcp://HOST:PORT)")
    try:
        from distributed import Client
    except ImportError:
        raise UsageError(f"{flag}: needs dask.distributed (pip install 'hqsym[cluster]')") from None
    try:
        return Client(address, timeout=DASK_TIMEOUT)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError) as exc:
        raise UsageError(f"{flag} {address}: cannot reach the scheduler within "
                         f"{DASK_TIMEOUT:g} s ({type(exc).__name__})") from None  # fmt: skip


def _fd_open(stream: Any) -> bool:
    """False when ``stream`` is closed or its file descriptor is (``hqsym ... >&-``); a stream
    without a descriptor (a test's capture, a StringIO) counts as open."""
    if getattr(stream, "closed", False):
        return False
    try:
        fd = stream.fileno()
    except (OSError, ValueError, AttributeError):
        return True
    try:
        os.fstat(fd)
    except OSError:
        return False
    return True


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 400 else text[:400] + " ..."


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

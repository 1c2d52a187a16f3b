"""``hqsym generate`` (a design's C, or ``--check`` it) and ``hqsym firmware build`` (the
real Crazyflie firmware with a design's app)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hqsym.bindings import tableio
from hqsym.cli.common import (
    DEBUG_HELP,
    DOCS,
    Parser,
    UsageError,
    add_design_flag,
    check_out_dir,
    design_flag,
    design_of,
    out_dir,
    out_file,
    progress_done,
    start_progress,
)
from hqsym.designs.design import Design

QUICK_VERIFY_STATES = 50
"""States of the quick verify ``generate`` runs before writing (about 1 s)."""


def _cmd_generate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hqsym import codegen
    from hqsym.codegen.crazyflie import CrazyflieError

    design = design_of(args)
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
                             f"{design_flag(args)} --out {args.out}` first")  # fmt: skip
        if not any(out.glob(f"{design.prefix}_*")):
            raise UsageError(f"--check: {args.out} holds no files of design {design.prefix!r} "
                             "(wrong --design or --out, or run outside a checkout?)")  # fmt: skip
        notes: list[str] = []
        try:
            diff = codegen.check(out, design, crazyflie=True if args.crazyflie else None,
                                 crazyflie_config=args.crazyflie_config, notes=notes)  # fmt: skip
        except CrazyflieError as exc:
            raise UsageError(f"--crazyflie: {exc}") from None
        for note in notes:
            print(f"hqsym generate: note: {note}", file=sys.stderr)
        if diff:
            sys.stdout.write(diff)
            print(
                f"hqsym generate: {args.out} is stale; run `hqsym generate{design_flag(args)} "
                f"--out {args.out}`",
                file=sys.stderr,
            )
            return 1
        print(f"hqsym generate: {args.out} is up to date", file=sys.stderr)
        return 0
    check_out_dir("--out", args.out)  # arguments before the work
    _check_envelope(args, design, out)
    if not args.no_verify:
        from hqsym.verification.verify import verify

        quick = verify(design, n=QUICK_VERIFY_STATES, compiled=False)
        if not quick.passed:
            print(f"hqsym generate: design {design.prefix!r} fails verify (row "
                  f"{', '.join(quick.failed())}); see `hqsym verify{design_flag(args)}`, or "
                  "generate anyway with --no-verify", file=sys.stderr)  # fmt: skip
            return 1
    out_dir("--out", args.out)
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


def _check_envelope(args: argparse.Namespace, design: Design, out: Path) -> None:
    """``generate`` with the Crazyflie adapter: its configuration (``--crazyflie-config``, the
    one the folder records, or the shipped tuned one) must hold ``b_max`` at the crazyflie
    vehicle's disturbance envelope."""
    from hqsym import codegen
    from hqsym.codegen.crazyflie import CrazyflieError, check_envelope

    opts = codegen.resolve_options(out, True if args.crazyflie else None, args.crazyflie_config)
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


def _cmd_firmware_build(args: argparse.Namespace) -> int:
    import shutil
    import tempfile

    from hqsym import codegen
    from hqsym.codegen.crazyflie import CrazyflieError
    from hqsym.tools import firmware_build as fwb

    design = design_of(args)  # the arguments first, before any work
    if args.crazyflie_config is not None and not Path(args.crazyflie_config).is_file():
        raise UsageError(f"--crazyflie-config {args.crazyflie_config}: no such file")
    if "float32" not in design.precisions:
        raise UsageError(f"design {design.prefix!r} emits no float32 variant, which the "
                         'Crazyflie adapter needs (add "float32" to its precisions)')  # fmt: skip
    out_file("--json", args.json)
    try:
        fw = fwb.require_firmware()
    except fwb.FirmwareBuildError as exc:
        raise UsageError(str(exc)) from None
    missing = fwb.missing_tools()
    if missing:
        raise UsageError(f"{', '.join(missing)} not found; on Debian: apt-get install make "
                         "gcc-arm-none-eabi libnewlib-arm-none-eabi")  # fmt: skip
    if args.out is not None:
        check_out_dir("--out", args.out)
        if Path(args.out).resolve().is_relative_to(fw):
            raise UsageError(f"--out {args.out}: inside the firmware tree {fw}; the build never "
                             "writes there (choose a folder outside it)")  # fmt: skip
    args.crazyflie = True
    scratch = Path(tempfile.mkdtemp(prefix="hqsym-firmware-"))
    out = Path(args.out) if args.out is not None else scratch / "design"
    _check_envelope(args, design, out)
    say = start_progress("firmware build", args)
    ok = False
    try:
        say(f"rendering design {design.prefix!r} with its Crazyflie app into {out}")
        out_dir("--out", str(out))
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
    progress_done()
    sys.stdout.write(fwb.format_report(report))
    if args.keep:
        print(f"hqsym firmware build: kept {scratch}", file=sys.stderr)
    if args.json:
        tableio.write_atomic(args.json, report.to_json() + "\n")
    for failure in report.failures:
        print(f"hqsym firmware build: {failure}", file=sys.stderr)
    return 0 if report.passed else 1


def add_parsers(sub: Any) -> None:
    """Register ``generate``, ``firmware`` on the subcommands ``sub``."""
    gen = sub.add_parser("generate", help="write (or check) the generated C code")
    add_design_flag(gen)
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
    fwp = sub.add_parser("firmware", help="the real Crazyflie firmware with a design's app: "
                         "build cf2.elf and its size report (needs "
                         "CRAZYFLIE_FIRMWARE_DIR)")  # fmt: skip
    fw_sub = fwp.add_subparsers(dest="action", metavar="ACTION", required=True, parser_class=Parser)
    fwb = fw_sub.add_parser("build", help="render the design's Crazyflie app, build the "
                            "firmware's cf2.elf with it and the firmware's own "
                            "examples/app_out_of_tree_controller, and report the flash and RAM "
                            "hqsym adds (exit 1 on a warning from hqsym's files or a size target "
                            "missed)")  # fmt: skip
    add_design_flag(fwb)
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
    fwb.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)
    fwb.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS,
                     help="no progress on stderr (errors are still reported)")  # fmt: skip
    fwb.set_defaults(func=_cmd_firmware_build)
    fwb_help = next(a.help for a in fw_sub._choices_actions)
    fwb.description = f"{fwb_help}. Documentation: {DOCS['firmware']}."

"""``hqsym eval``: the control law on the rows of a table, streamed file to file."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from hqsym.bindings import tableio
from hqsym.cli.common import (
    UsageError,
    add_design_flag,
    check_precision,
    design_of,
    out_file,
    progress_done,
    start_progress,
)
from hqsym.designs.config import load_config

EVAL_PROGRESS_BYTES = 64 << 20
"""[bytes] ``hqsym eval`` reports progress on inputs of this size and more (a few seconds)."""


def _cmd_eval(args: argparse.Namespace) -> int:
    from hqsym.bindings import evaluate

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
        out_file("--output", args.output)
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
    design = design_of(args)
    check_precision(design, args.backend, "--backend")
    cfg = load_config(args.config, design=design)
    size = os.stat(args.input).st_size
    progress = None
    if size >= EVAL_PROGRESS_BYTES:  # a large file: progress by the megabytes read
        say = start_progress("eval", args)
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
        progress_done()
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


def add_parsers(sub: Any) -> None:
    """Register ``eval`` on the subcommands ``sub``."""
    from hqsym.bindings.evaluate import BACKENDS

    ev = sub.add_parser("eval", help="evaluate the control law on the rows of a table (CSV, "
                        "Parquet or Arrow)")  # fmt: skip
    ev.add_argument("input", metavar="INPUT", help="a .csv, .parquet or .arrow file (Arrow IPC, "
                    "file or stream format)")  # fmt: skip
    ev.add_argument("--output", "-o", metavar="FILE", default=None,
                    help="write the results here, atomically, in the format of its extension "
                    "(.csv, .parquet, .arrow; default: CSV on stdout)")  # fmt: skip
    add_design_flag(ev)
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
    ev.formatter_class = argparse.RawDescriptionHelpFormatter
    ev.epilog = _eval_epilog()

"""``hqsym docs``: the docs' measured figures from the recorded runs of docs/data, or
``--check`` them."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hqsym.cli.common import (
    UsageError,
    report_written,
    start_progress,
)


def _cmd_docs(args: argparse.Namespace) -> int:
    from hqsym.tools import docs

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
            say = start_progress("docs", args)
            written_snapshots = docs.refresh(args.refresh, data, progress=say)
            say.done()
            report_written(args, written_snapshots)
        if args.check:
            found = docs.check(root, data)
            for m in found:
                print(m)
            if not found:
                every = list(docs.marks(root, data))
                shown = data.relative_to(root) if data.is_relative_to(root) else data
                print(f"docs: all {len(every)} figures and blocks of "
                      f"{len({f for f, *_ in every})} files match {shown}")  # fmt: skip
            return 1 if found else 0
        written, problems = docs.fill(root, data)
    except docs.DocsError as exc:
        raise UsageError(str(exc)) from None
    report_written(args, written)
    for m in problems:
        print(m)
    return 1 if problems else 0


def add_parsers(sub: Any) -> None:
    """Register ``docs`` on the subcommands ``sub``."""
    dc = sub.add_parser("docs", help="fill the measured figures of README.md and docs/*.md from "
                        "the JSON of recorded runs (docs/data/), or --check them")  # fmt: skip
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

"""The ``hqsym`` command line, one module per family of subcommands.

Every command that flies, builds or checks a design takes ``--design FILE`` (a ``.py`` with
``DESIGN = ...`` or a ``.toml`` with a ``[design]`` table; default: the paper's design); ``docs``
does not (the docs are the committed paper design's). Errors in the user's input exit with status
2 and a one-line message naming the file and the rule (row and column, configuration key), never
a traceback.

- :mod:`hqsym.cli.common`: exit statuses, argument checks, progress, the ``wrote`` lines
- :mod:`hqsym.cli.evaluation`: ``eval``
- :mod:`hqsym.cli.generation`: ``generate``, ``firmware build``
- :mod:`hqsym.cli.checks`: ``verify``, ``embedded``, ``prove``, ``bench``
- :mod:`hqsym.cli.simulate`: ``simulate``, ``demo``
- :mod:`hqsym.cli.tune`: ``tune``
- :mod:`hqsym.cli.study`: ``study``
- :mod:`hqsym.cli.documentation`: ``docs``
"""

from __future__ import annotations

import argparse  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402

from hqsym import __version__  # noqa: E402
from hqsym.cli import (  # noqa: E402
    checks,
    documentation,
    evaluation,
    generation,
    simulate,
    study,
    tune,
)
from hqsym.cli.common import (  # noqa: E402
    _START,  # noqa: F401  (first: the demo's clock starts here)
    DEBUG_HELP,
    DOCS,
    EXIT_BUG,
    EXIT_USAGE,
    USER_ERRNOS,
    Parser,
    Progress,
    UsageError,
    fd_open,
    one_line,
    progress_done,
)
from hqsym.cli.simulate import simulate_out  # noqa: E402
from hqsym.designs.config import ConfigError  # noqa: E402
from hqsym.designs.design import DesignError  # noqa: E402

__all__ = ["DOCS", "EXIT_BUG", "EXIT_USAGE", "Progress", "UsageError", "main", "simulate_out"]

_FAMILIES = (evaluation, generation, checks, simulate, study, tune, documentation)
"""The modules that register subcommands, in the order ``hqsym --help`` lists them."""


def _parser() -> argparse.ArgumentParser:
    """The whole command line: each family's subcommands, then what every command shares (the
    document its ``--help`` names, ``--debug`` and ``--quiet`` after the command)."""
    parser = Parser(
        prog="hqsym",
        description="Hybrid quaternion tracking controller: symbolic model, C code, verification. "
        "Exit status: 0 success, 1 a check failed (verify, generate --check, embedded), 2 a user "
        "error (one line on stderr), 3 a bug in hqsym (rerun with --debug for the traceback).",
    )
    parser.add_argument("--version", action="version", version=f"hqsym {__version__}")
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for family in _FAMILIES:
        family.add_parsers(sub)
    helps = {a.dest: a.help for a in sub._choices_actions}
    for name, cmd in sub.choices.items():  # each command's help names its documentation
        doc = DOCS.get(name)
        if doc is not None:
            cmd.description = f"{helps.get(name) or name}. Documentation: {doc}."
    for cmd in sub.choices.values():  # --debug after the command too
        cmd.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                         help=DEBUG_HELP)  # fmt: skip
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
    if sys.stdout is None or not fd_open(sys.stdout):
        print(f"hqsym {args.command}: error: stdout is closed; redirect it to a file or "
              "/dev/null", file=sys.stderr)  # fmt: skip
        return EXIT_USAGE
    try:
        return func(args)
    except (ConfigError, InputError, UsageError, DesignError, OutputError, CacheError) as exc:
        progress_done()
        print(f"hqsym {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. `hqsym eval x.csv | head`: stop quietly
        # what is still buffered would fail again at exit: send it nowhere
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 0
    except KeyboardInterrupt as exc:  # SIGINT; SIGTERM, SIGHUP in eval (tableio.Interrupted)
        progress_done()
        print(f"hqsym {args.command}: interrupted", file=sys.stderr)
        return 128 + int(getattr(exc, "signum", 2))
    except OSError as exc:
        if exc.errno not in USER_ERRNOS:
            raise
        progress_done()  # a full disk, a quota, a file-size limit, a read-only folder
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"hqsym {args.command}: error: {where}{exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # the boundary: anything else is a bug, said in one line
        progress_done()
        if args.debug:
            raise
        print(f"hqsym {args.command}: internal error ({type(exc).__name__}: {one_line(exc)}); "
              "this is a bug in hqsym: rerun with --debug for the traceback and report it",
              file=sys.stderr)  # fmt: skip
        return EXIT_BUG

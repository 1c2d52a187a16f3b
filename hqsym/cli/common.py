"""What every ``hqsym`` command shares: exit statuses, the one-line user error, argument checks
(output folders and files, durations), the design flag, progress on stderr and the ``wrote``
lines, the Dask client, and the document each command's ``--help`` names."""

from __future__ import annotations

import argparse
import errno
import math
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

_START = time.perf_counter()
"""When the command started (the demo reports its time from here: the imports included)."""

from hqsym.designs.design import Design, load_design  # noqa: E402

DESIGN_HELP = ("the design: a .py file with DESIGN = ControllerSpec(...) or Design(...), or a "
               ".toml file with a [design] table (default: the paper's design)")  # fmt: skip
"""The ``--design`` flag's help, the same for every command that takes it."""


def add_design_flag(parser: argparse.ArgumentParser) -> None:
    """``--design FILE``, the same on every command that takes it."""
    parser.add_argument("--design", metavar="FILE", default=None, help=DESIGN_HELP)


DEBUG_HELP = "show the traceback of an unexpected error (default: off, one line)"
"""The ``--debug`` flag's help."""

EXIT_USAGE = 2
"""A user error, reported in one line."""


EXIT_BUG = 3
"""An unexpected exception: a bug in hqsym, reported in one line (``--debug``: the traceback)."""


class UsageError(Exception):
    """A user error the CLI reports in one line with exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse, with its errors in one line (exit 2) instead of a usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def out_dir(flag: str, value: str) -> Path:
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


def check_out_dir(flag: str, value: str) -> None:
    """As :func:`out_dir`, without creating anything: the folder exists, or the nearest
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


def out_file(flag: str, value: str | None) -> None:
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


def check_duration(flag: str, value: float, lo: float, hi: float) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise UsageError(f"{flag} {value:g}: must lie in [{lo:g}, {hi:g}] s")


def design_of(args: argparse.Namespace) -> Design:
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


def start_progress(command: str, args: argparse.Namespace | None = None) -> Progress:
    """The progress reporter of ``command`` (``--quiet`` in ``args`` silences it); created once
    the command's arguments are checked."""
    quiet = bool(getattr(args, "quiet", False)) if args is not None else False
    reporter = Progress(command, quiet=quiet)
    _CURRENT[:] = [reporter]
    return reporter


def progress_done() -> None:
    for reporter in _CURRENT:
        reporter.done()


def report_written(args: argparse.Namespace, paths: Sequence[Path | str]) -> None:
    """The ``wrote FILE`` lines on stderr, one per file written; none with ``--quiet``."""
    if getattr(args, "quiet", False):
        return
    for path in paths:
        print(f"wrote {path}", file=sys.stderr)


def design_flag(args: argparse.Namespace) -> str:
    return f" --design {args.design}" if args.design else ""


def check_precision(design: Design, backend: str, flag: str) -> None:
    """The C backends ``c`` and ``c-f32`` need the design to emit double and float32 C."""
    variant = {"c": "double", "c-f32": "float32"}.get(backend)
    if variant is not None and variant not in design.precisions:
        where = str(design.source.path) if design.source is not None else f"design {design.prefix}"
        other = "c-f32" if variant == "double" else "c"
        raise UsageError(f"{where}: emits {', '.join(design.precisions)} only, not {variant} "
                         f"(use {flag} {other})")  # fmt: skip


def load_toml(flag: str, path: str) -> dict[str, Any]:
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


USER_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES,
                          errno.EPERM})  # fmt: skip
"""OSErrors that are the environment's, not a bug: said in one line, exit 2."""


DASK_TIMEOUT = 10.0
"""Seconds to reach a Dask scheduler before it is a one-line error."""


DASK_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx|inproc)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}")


def dask_client(flag: str, address: str | None) -> Any:
    """A connected ``distributed.Client`` for ``--dask ADDRESS`` (None without it), or a
    one-line error: a malformed address at once, an unreachable scheduler after
    :data:`DASK_TIMEOUT` seconds."""
    if address is None:
        return None
    if not DASK_ADDRESS.fullmatch(address):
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


def fd_open(stream: Any) -> bool:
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


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 400 else text[:400] + " ..."

"""The table files hqsym reads and writes: CSV, Parquet and Arrow IPC, the format taken from the
file's extension, and every output file written atomically with each write checked.

:class:`AtomicFile` writes into a temporary file in the destination's folder and renames it over
the destination only once everything is written and synced: a failed or interrupted run leaves the
previous file (or none), never a truncated one. A write that fails (a full disk, a file size limit)
raises :class:`OutputError`, whose message names the destination. :func:`interruptible` turns a
SIGINT, SIGTERM or SIGHUP into :class:`Interrupted` (a :class:`KeyboardInterrupt`), so that the
same clean-up runs for each: an interrupted or terminated run leaves no temporary file either.
Code that holds other threads' locks and queues runs in :func:`deferring`, where the signal waits
for the next :func:`check_interrupt` (an exception raised inside a lock's handling can leave the
lock held, and the clean-up would wait on it forever).

``hqsym simulate`` and ``hqsym study`` choose their tables' format with :func:`writing` (the
command line's ``--format``); :func:`hqsym.sim.save_results` and the studies' writers follow it.
"""

from __future__ import annotations

import contextlib
import contextvars
import io
import os
import signal
import tempfile
import threading
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

__all__ = [
    "EXTENSIONS",
    "FORMATS",
    "AtomicFile",
    "FormatError",
    "Interrupted",
    "OutputError",
    "SameFileError",
    "TableFormat",
    "check_interrupt",
    "current_format",
    "deferring",
    "format_of",
    "interruptible",
    "replacing",
    "same_file",
    "same_file_fd",
    "write_atomic",
    "write_table",
    "writing",
]

TableFormat = Literal["csv", "parquet", "arrow"]
"""A table file's format: CSV text, Apache Parquet, or the Arrow IPC file format."""

FORMATS: tuple[TableFormat, ...] = ("csv", "parquet", "arrow")
"""Every format, in the order the command line lists them."""

EXTENSIONS: dict[str, TableFormat] = {".csv": "csv", ".parquet": "parquet", ".arrow": "arrow"}
"""The extension that selects each format (compared in lower case)."""


class FormatError(ValueError):
    """A file name whose extension selects no table format."""


class SameFileError(ValueError):
    """An output that is the input file itself (writing it would destroy what is being read)."""


class OutputError(Exception):
    """An output file that could not be written completely; the message names it."""

    def __init__(self, path: str | Path, reason: str,
                 outcome: str = "nothing was written there") -> None:  # fmt: skip
        super().__init__(f"{path}: cannot write it ({reason}); {outcome}")
        self.path = Path(path)


class Interrupted(KeyboardInterrupt):
    """A SIGTERM or SIGHUP received within :func:`interruptible`; ``signum`` is the signal's
    number (the command line exits with ``128 + signum``, as a shell reports a death by it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"{signal.Signals(signum).name} received")
        self.signum = signum


INTERRUPTING: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The signals :func:`interruptible` raises :class:`Interrupted` for (SIGINT only where Python's
own handler is installed: one a caller set, or ``SIG_IGN``, stays)."""


class _Interrupts:
    """The process's signal state within :func:`interruptible` (signals are per process): the
    signal received (``None``: none yet), whether it was raised, and how deep the current
    :func:`deferring` blocks nest (while > 0, a signal is recorded, not raised)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.raised = False
        self.defer = 0

    def reset(self) -> None:
        """No signal received, none deferred."""
        self.__init__()  # type: ignore[misc]


_STATE = _Interrupts()


def _handler(signum: int, frame: object) -> None:
    """Record the first signal; raise it as :class:`Interrupted` unless within :func:`deferring`
    (a second signal, during the clean-up, is ignored)."""
    if _STATE.signum is not None:
        return
    _STATE.signum = signum
    if _STATE.defer == 0:
        _STATE.raised = True
        raise Interrupted(signum)


def check_interrupt() -> None:
    """Raise :class:`Interrupted` if a signal was received (and not yet raised) within
    :func:`interruptible`: the polling point of a :func:`deferring` block."""
    if _STATE.signum is not None and not _STATE.raised:
        _STATE.raised = True
        raise Interrupted(_STATE.signum)


@contextlib.contextmanager
def deferring() -> Iterator[None]:
    """Within the block a signal is recorded, not raised, until :func:`check_interrupt` raises it
    (the block, or the code after it, polls it; :func:`interruptible`'s end does too): for code
    that holds locks and queues of other threads (a ``KeyboardInterrupt`` raised inside
    ``queue.get`` or ``ThreadPoolExecutor.submit`` can leave their lock held or released by the
    wrong thread, and the clean-up then waits on it forever). The block polls
    :func:`check_interrupt` often enough to stop soon."""
    _STATE.defer += 1
    try:
        yield
    finally:
        _STATE.defer -= 1


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Within the block, a SIGINT, SIGTERM or SIGHUP raises :class:`Interrupted` (a
    :class:`KeyboardInterrupt`) in the main thread, once (a second one, during the clean-up, is
    ignored), so that every ``finally`` and ``with`` runs: an :class:`AtomicFile` removes its
    temporary file, the previous file stays as it was. Within a :func:`deferring` block it is
    raised at the block's next :func:`check_interrupt` instead. A signal that is ignored
    (``nohup``) stays ignored; the previous handlers come back after the block. Outside the main
    thread (where Python cannot install handlers) the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[signal.Signals, Any] = {}
    _STATE.reset()  # a fresh state for this block
    try:
        for sig in INTERRUPTING:
            current = signal.getsignal(sig)
            if sig == signal.SIGINT and current is not signal.default_int_handler:
                continue  # the caller's own SIGINT handling (or SIG_IGN) stays
            if current is not signal.SIG_IGN:
                previous[sig] = signal.signal(sig, _handler)
        yield
        check_interrupt()  # one received while deferred and not yet polled
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        _STATE.reset()


def format_of(path: str | Path) -> TableFormat:
    """The format selected by ``path``'s extension; :class:`FormatError` for any other."""
    ext = Path(path).suffix.lower()
    try:
        return EXTENSIONS[ext]
    except KeyError:
        known = ", ".join(EXTENSIONS)
        shown = repr(ext) if ext else "none"
        raise FormatError(f"{path}: unknown table format (extension {shown}; expected {known})"
                          ) from None  # fmt: skip


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` name the same existing file (same device and inode), whatever the
    names, links or symbolic links; ``False`` when either does not exist."""
    try:
        sa, sb = os.stat(a), os.stat(b)
    except OSError:
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def same_file_fd(path: str | Path, stream: Any) -> bool:
    """Whether the open file ``stream`` (a file descriptor, or an object with ``fileno()``: the
    standard output, say, after ``1<>in.csv`` or ``>> in.csv``) is the file ``path`` (same device
    and inode); ``False`` when either cannot be examined."""
    try:
        fd = stream if isinstance(stream, int) else stream.fileno()
        sa, sb = os.stat(path), os.fstat(fd)
    except (AttributeError, OSError, ValueError, TypeError):
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def _file_mode() -> int:
    """The permissions a new file gets: ``0o666`` less the umask. Read once, at import (reading
    the umask sets it for a moment, which must not race with threads creating files)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


_FILE_MODE = _file_mode()


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


class AtomicFile:
    """A binary output file written into a temporary file beside ``path`` and renamed onto it by
    :meth:`commit` (or removed by :meth:`abort`); a context manager that commits on success.

    Every :meth:`write` writes all its bytes (a partial write is continued; a write that makes
    no progress, or fails, raises :class:`OutputError` naming ``path``), and :meth:`commit` checks
    that the file holds every byte written before it syncs and renames it. The data is synced as
    it goes, every ``sync_bytes`` (the disk works while the caller computes; the sync at the end
    waits for the rest only). The file gets the permissions a new file would (``0o666`` less the
    umask).
    """

    SYNC_BYTES = 32 << 20
    """[bytes] Default for ``sync_bytes``."""

    def __init__(self, path: str | Path, sync_bytes: int | None = None) -> None:
        self.path = Path(path)
        self._sync_bytes = self.SYNC_BYTES if sync_bytes is None else sync_bytes
        self._synced = 0
        folder = self.path.absolute().parent.resolve()
        try:
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{self.path.name}.", suffix=".part")
        except OSError as exc:
            raise OutputError(self.path, _reason(exc)) from None
        self._fd: int | None = fd
        self.tmp = Path(tmp)
        """The temporary file, removed or renamed onto :attr:`path` at the end."""
        self.written = 0
        """Bytes written so far."""

    def write(self, data: bytes | bytearray | memoryview) -> int:
        """Write every byte of ``data``; returns their number."""
        if self._fd is None:
            raise ValueError(f"{self.path}: write after commit or abort")
        view = memoryview(data).cast("B")
        done = 0
        try:
            while done < len(view):
                n = os.write(self._fd, view[done:])
                if n <= 0:
                    raise OSError(0, f"short write ({done} of {len(view)} bytes)")
                done += n
            self.written += done
            if self._sync_bytes > 0 and self.written - self._synced >= self._sync_bytes:
                os.fdatasync(self._fd)  # a write error the disk reports late surfaces here
                self._synced = self.written
        except OSError as exc:
            raise OutputError(self.path, _reason(exc)) from None
        return done

    def flush(self) -> None:
        """Nothing to do: every write goes straight to the file."""

    def writable(self) -> bool:
        """Always true (a file-like object for pyarrow)."""
        return True

    def tell(self) -> int:
        """The number of bytes written (a file-like object for pyarrow)."""
        return self.written

    @property
    def closed(self) -> bool:
        """Whether the file is committed or aborted (a file-like object for pyarrow)."""
        return self._fd is None

    def commit(self) -> Path:
        """Check, sync and close the file, then rename it onto :attr:`path`; returns the path."""
        if self._fd is None:
            raise ValueError(f"{self.path}: already committed or aborted")
        fd, self._fd = self._fd, None
        renamed = False
        try:
            size = os.fstat(fd).st_size
            if size != self.written:
                raise OSError(0, f"the file holds {size} of the {self.written} bytes written")
            os.fchmod(fd, _FILE_MODE)
            os.fsync(fd)
            os.close(fd)
            fd = -1
            os.replace(self.tmp, self.path)
            renamed = True
        except BaseException as exc:  # an OSError, or an interrupt: no temporary file is left
            if fd >= 0:
                os.close(fd)
            if not renamed:
                self.tmp.unlink(missing_ok=True)
            if isinstance(exc, OSError):
                raise OutputError(self.path, _reason(exc)) from None
            raise
        return self.path

    def abort(self) -> None:
        """Remove and close the temporary file (nothing is written at :attr:`path`)."""
        self.tmp.unlink(missing_ok=True)  # first: an interrupt during the close leaves no file
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)

    def __enter__(self) -> AtomicFile:
        return self

    def __exit__(self, kind: object, exc: object, tb: object) -> None:
        if kind is None:
            self.commit()
        else:
            self.abort()


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically (:class:`AtomicFile`); returns
    ``path``. :class:`OutputError` names ``path`` when it cannot be written completely."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with AtomicFile(path) as out:
        out.write(raw)
    return Path(path)


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same extension, so writers that infer the format from it,
    matplotlib's ``savefig`` say, write the same file), renamed onto ``path`` when the block
    succeeds and removed when it fails: for writers that want a file name, not a stream.
    :class:`OutputError` names ``path`` when writing or renaming fails."""
    dest = Path(path)
    try:
        fd, name = tempfile.mkstemp(dir=dest.absolute().parent.resolve(), prefix=f".{dest.stem}.",
                                    suffix=dest.suffix)  # fmt: skip
        os.close(fd)
    except OSError as exc:
        raise OutputError(dest, _reason(exc)) from None
    tmp = Path(name)
    try:
        try:
            yield tmp
        except OSError as exc:
            raise OutputError(dest, _reason(exc)) from None
        try:
            os.chmod(tmp, _FILE_MODE)
            os.replace(tmp, dest)
        except OSError as exc:
            raise OutputError(dest, _reason(exc)) from None
    finally:
        tmp.unlink(missing_ok=True)


_FORMAT: contextvars.ContextVar[TableFormat] = contextvars.ContextVar("hqsym_table_format",
                                                                       default="csv")  # fmt: skip


def current_format() -> TableFormat:
    """The format results are written in (:func:`writing`; default ``"csv"``)."""
    return _FORMAT.get()


@contextlib.contextmanager
def writing(fmt: TableFormat) -> Iterator[None]:
    """Within the block, simulation and study results are written as ``fmt`` tables."""
    if fmt not in FORMATS:
        raise FormatError(f"unknown table format {fmt!r}; expected one of {', '.join(FORMATS)}")
    token = _FORMAT.set(fmt)
    try:
        yield
    finally:
        _FORMAT.reset(token)


def with_format(path: str | Path, fmt: TableFormat) -> Path:
    """``path`` with the extension of ``fmt``."""
    ext = next(e for e, f in EXTENSIONS.items() if f == fmt)
    return Path(path).with_suffix(ext)


def write_table(
    path: str | Path,
    columns: Mapping[str, np.ndarray | Sequence[Any]],
    fmt: TableFormat,
) -> Path:
    """Write ``columns`` (name -> values, all the same length; numbers, booleans or text; a
    CSV takes numeric arrays only) as a CSV, Parquet or Arrow IPC file at ``path``, atomically;
    returns ``path``. Floats are stored as float64, exactly; in a CSV, as the shortest decimal
    that reads back to the same double (polars' writer, the one ``hqsym eval`` uses)."""
    if fmt not in FORMATS:
        raise FormatError(f"write_table: {fmt!r}; expected one of {', '.join(FORMATS)}")
    if fmt == "csv":
        import polars as pl

        if not all(isinstance(v, np.ndarray) and v.dtype.kind in "fiu" for v in columns.values()):
            raise FormatError("write_table: a CSV table takes numeric arrays only")

        frame = pl.DataFrame([pl.Series(name, v) for name, v in columns.items()])
        buf = io.BytesIO()
        frame.write_csv(buf, quote_style="necessary")
        with AtomicFile(path) as out:
            out.write(buf.getbuffer())
        return Path(path)
    import pyarrow as pa

    table = pa.table({name: _arrow_array(v) for name, v in columns.items()})
    with AtomicFile(path) as out:
        sink = pa.PythonFile(out, mode="w")
        if fmt == "parquet":
            import pyarrow.parquet as pq

            pq.write_table(table, sink)
        else:
            with pa.ipc.new_file(sink, table.schema) as writer:
                writer.write_table(table)
    return Path(path)


def _arrow_array(values: np.ndarray | Sequence[Any]) -> Any:
    """``values`` as a pyarrow array: floats as float64; a column mixing kinds (text and
    numbers) as text."""
    import pyarrow as pa

    if isinstance(values, np.ndarray) and values.dtype.kind == "f":
        return pa.array(np.ascontiguousarray(values, dtype=np.float64))
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError):
        return pa.array([None if v is None else str(v) for v in values], type=pa.string())

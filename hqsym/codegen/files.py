"""Writing a generated folder: safe targets, atomic writes, the folder lock and stale files.

:func:`generate` renders (:func:`hqsym.codegen.rendering.render`) and writes every file
atomically (:func:`_write_atomic`) to a target that is no link and no folder
(:func:`_safe_target`), under :func:`folder_lock`, and removes what an earlier run left and this
one does not write (:func:`_unlisted_adapter_files`, :func:`_remove_empty_parents`).
:func:`is_generated_file` and :func:`_copied_by_make_sources` tell hqsym's files from the
user's, here and in :mod:`hqsym.codegen.checking`.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Iterator
from pathlib import Path

from hqsym.codegen.functions import as_design
from hqsym.codegen.manifest import MANIFEST, _recorded_files, resolve_options
from hqsym.codegen.rendering import GenerateError, render
from hqsym.designs.design import Design
from hqsym.symbolic.controller import ControllerSpec


def _safe_target(out: Path, name: str) -> Path:
    """``out/name``, refusing a symlink or a non-regular file at it or at any folder between
    ``out`` (included) and it: a generated file is never written through a link or outside
    ``out``."""
    rel = Path(name)
    if rel.is_absolute() or ".." in rel.parts:
        raise GenerateError(f"{name}: not a path inside the output folder")
    path = out
    for part in (None, *rel.parts):
        if part is not None:
            path = path / part
        if path.is_symlink():
            raise GenerateError(f"{path}: a symbolic link; hqsym generate writes only regular "
                                "files inside --out (remove the link)")  # fmt: skip
        if path.exists():
            want_dir = path != out / rel
            if want_dir and not path.is_dir():
                raise GenerateError(f"{path}: not a folder; remove it to regenerate")
            if not want_dir and not path.is_file():
                raise GenerateError(f"{path}: not a regular file; remove it to regenerate")
    return out / rel


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it over ``path``: a reader
    sees the old file or the new one, never a part."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def folder_lock(out_dir: str | Path, shared: bool = False) -> Iterator[None]:
    """Hold an advisory lock (``flock``) on the folder ``out_dir`` itself for the block: exclusive
    for ``generate`` (a second generate into the same folder waits until the first has written
    its whole set and its manifest), shared for ``check`` (it never reads a half-written set).
    The lock is on the folder, not on a file in it: nothing is left behind, and a read-only
    folder can still be checked. A no-op where ``fcntl`` does not exist (Windows)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    fd = os.open(out_dir, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def generate(
    out_dir: str | Path,
    design: Design | ControllerSpec | None = None,
    crazyflie: bool | None = None,
    crazyflie_config: str | Path | None = None,
) -> list[Path]:
    """Write every generated file of ``design`` into ``out_dir``; returns the paths written.
    ``crazyflie=None`` keeps the options the folder's manifest records (off for a new folder);
    ``crazyflie_config`` (relative to the current folder) sets the adapter's tuned gains.
    Files the previous manifest lists that this design no longer emits (another design's, or the
    ``crazyflie/`` adapter when it is switched off) are removed when they are unchanged, and so
    are the folders that leaves empty. Every file is written atomically; a symlink or a
    non-regular file in the way raises :class:`GenerateError` before anything is written.

    The whole of it (reading the recorded options, rendering, writing, removing) runs under
    :func:`folder_lock`: generates into one folder at once run one after the other, so the folder
    always ends as one run's complete set, consistent with that run's manifest."""
    out = Path(out_dir)
    _safe_target(out, MANIFEST)  # out itself: no link, no file where the folder belongs
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        files = render(design, out, **resolve_options(out, crazyflie, crazyflie_config))
        targets = [_safe_target(out, f.name) for f in files]  # every check before any write
        old = _recorded_files(out)
        paths = []
        for f, path in zip(files, targets, strict=True):
            path.parent.mkdir(parents=True, exist_ok=True)
            _write_atomic(path, f.text.encode("utf-8"))
            paths.append(path)
        names = {f.name for f in files}
        for name, digest in old.items():
            path = out / name
            if name not in names and path.is_file() and not path.is_symlink():
                if hashlib.sha256(path.read_bytes()).hexdigest() == digest:
                    path.unlink()
                    _remove_empty_parents(out, path.parent)
        for path in _unlisted_adapter_files(out, as_design(design), names):
            path.unlink()
            _remove_empty_parents(out, path.parent)
    return paths


_STAMPED_BUILD_FILES = ("Makefile", "Kbuild", "app-config", ".gitignore")
"""The app folder's build files, stamped with '#' lines (:mod:`hqsym.codegen.crazyflie`)."""


def _unlisted_adapter_files(out: Path, design: Design, names: set[str]) -> list[Path]:
    """Files under ``out/crazyflie`` stamped by hqsym for ``design`` (its hash in the stamp: the
    adapter's C, the app folder's Makefile, Kbuild, app-config) that this run does not write and
    no manifest lists (left by an interrupted run, or by the race of two generates before
    :func:`folder_lock`): ``--check`` calls them stale, so ``generate`` removes them, whatever the
    options, and the folder ends consistent with its manifest."""
    cf = out / "crazyflie"
    if not cf.is_dir() or cf.is_symlink():
        return []
    mark = f"design hash: {design.digest()}".encode()
    found = []
    for path in sorted(cf.rglob("*")):
        if (
            (path.suffix in (".c", ".h", ".cmake") or path.name in _STAMPED_BUILD_FILES)
            and path.is_file()
            and not path.is_symlink()
            and path.relative_to(out).as_posix() not in names
            and not _copied_by_make_sources(out, path)
            and is_generated_file(path)
        ):
            with path.open("rb") as fh:
                if mark in fh.read(4000):
                    found.append(path)
    return found


def _remove_empty_parents(out: Path, folder: Path) -> None:
    """Remove ``folder`` and its parents up to (not including) ``out`` while they are empty."""
    while folder != out and out in folder.parents:
        try:
            folder.rmdir()
        except OSError:  # not empty (or not ours to remove): stop
            return
        folder = folder.parent


def is_generated_file(path: Path) -> bool:
    """A file that ``hqsym generate`` wrote (its stamp says so)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(400)
    except OSError:
        return False
    return b"-- DO NOT EDIT." in head and b"generated by hqsym" in head


def _copied_by_make_sources(out: Path, path: Path) -> bool:
    """A copy ``make sources`` put into an app folder's ``src/`` (ignored by its .gitignore)."""
    parts = path.relative_to(out).parts
    return (len(parts) >= 4 and parts[0] == "crazyflie" and parts[1].startswith("app_")
            and parts[2] == "src" and not path.name.endswith("_app.c")
            and "Kbuild" not in path.name)  # fmt: skip

"""Checking a generated folder: stale files (``hqsym generate --check``) and its manifest.

:func:`check` regenerates in memory and returns a unified diff of anything stale, under the
folder's shared lock; under another CasADi than the manifest records, :func:`_other_casadi`
says which files cannot be reproduced here and why. :func:`folder_problems` judges a folder by
its manifest alone.
"""

from __future__ import annotations

import difflib
import hashlib
import json
from pathlib import Path
from typing import Any

from hqsym.codegen.files import _copied_by_make_sources, folder_lock, is_generated_file
from hqsym.codegen.functions import VARIANTS, as_design
from hqsym.codegen.manifest import CASADI_VERSION, MANIFEST, _recorded_files, resolve_options
from hqsym.codegen.rendering import GenerateError, render
from hqsym.designs.design import Design
from hqsym.symbolic.controller import ControllerSpec


def folder_problems(
    out_dir: str | Path, design: Design | ControllerSpec | None = None
) -> list[str]:
    """What is wrong with a generated folder, by its manifest alone (no regeneration): a missing
    or foreign manifest, another design's hash, a listed file missing, truncated or changed (its
    sha256). Empty when every file is what ``generate`` wrote."""
    out = Path(out_dir)
    d = as_design(design)
    try:
        data = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return [f"{out / MANIFEST}: missing or unreadable"]
    if not isinstance(data, dict) or not isinstance(data.get("files"), dict):
        return [f"{out / MANIFEST}: not a manifest hqsym wrote"]
    problems = []
    if data.get("design_hash") != d.digest():
        problems.append(f"{out}: generated for design hash {data.get('design_hash')!r}, not "
                        f"{d.digest()!r}")  # fmt: skip
    for name, digest in sorted(_recorded_files(out).items()):
        path = out / name
        if path.is_symlink() or not path.is_file():
            problems.append(f"{path}: missing")
        elif hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            problems.append(f"{path}: changed since it was generated (sha256 mismatch)")
    return problems


def check(
    out_dir: str | Path,
    design: Design | ControllerSpec | None = None,
    crazyflie: bool | None = None,
    crazyflie_config: str | Path | None = None,
    notes: list[str] | None = None,
) -> str:
    """Regenerate in memory; return a unified diff against ``out_dir`` ('' when fresh).

    ``crazyflie=None`` reuses the option the folder's manifest records. Files in ``out_dir``
    (and its ``crazyflie/`` folder) that hqsym generated (stamped) but would not write now are
    reported as stale too, and so are ``.c``/``.h`` files carrying the design's prefix. Raises
    :class:`FileNotFoundError` when ``out_dir`` does not exist.

    Under another CasADi than the one the manifest records, a function whose canonical IR that
    CasADi builds otherwise (the manifest keeps each function's fingerprint) cannot be
    reproduced: its files, and the manifest's entries for them and for the version, are checked
    against the manifest's sha256 only, and ``notes`` (when given) receives the explanation:
    which functions, both fingerprints, and that their graphs differ
    (:mod:`hqsym.symbolic.canonical`).
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise FileNotFoundError(f"{out_dir}: no such folder (nothing generated there yet)")
    with folder_lock(out, shared=True):  # never against a generate half-way through
        return _check(out, str(out_dir), as_design(design), crazyflie, crazyflie_config,
                      notes if notes is not None else [])  # fmt: skip


def _check(
    out: Path,
    shown: str,
    d: Design,
    crazyflie: bool | None,
    crazyflie_config: str | Path | None,
    notes: list[str],
) -> str:
    """:func:`check`'s work, under the folder's lock (``shown``: the folder as the caller named
    it, for the diff's headers; ``notes``: :func:`check`'s)."""
    options = resolve_options(out, crazyflie, crazyflie_config)
    fresh = {f.name: f.text for f in render(d, out, **options)}
    exempt = _other_casadi(out, fresh, d, notes)
    names = set(fresh)
    for p in [*out.iterdir(), *((out / "crazyflie").rglob("*") if (out / "crazyflie").is_dir()
                                else [])]:  # fmt: skip
        if (
            p.is_file()
            and p.suffix in (".c", ".h", ".cmake")
            and (p.name.startswith(d.prefix + "_") or is_generated_file(p))
            and not _copied_by_make_sources(out, p)
        ):
            names.add(p.relative_to(out).as_posix())
    names |= set(_recorded_files(out))
    diff: list[str] = []
    for name in sorted(names - exempt):
        path = out / name
        if path.is_symlink() or (path.exists() and not path.is_file()):
            raise GenerateError(f"{path}: not a regular file (a folder or a link where hqsym "
                                "generates a file); remove it and regenerate")  # fmt: skip
        old = path.read_text(encoding="utf-8", errors="replace") if path.exists() else ""
        new = fresh.get(name, "")
        if old != new:
            diff += difflib.unified_diff(
                old.splitlines(keepends=True),
                new.splitlines(keepends=True),
                fromfile=f"{shown}/{name} (committed)",
                tofile=f"{shown}/{name} (regenerated)",
            )
    return "".join(diff)


def _other_casadi(out: Path, fresh: dict[str, str], d: Design, notes: list[str]) -> set[str]:
    """The files :func:`check` cannot reproduce under this CasADi (its doc), which are unchanged
    since they were generated; the explanation appended to ``notes``."""
    try:
        recorded = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return set()
    if not isinstance(recorded, dict) or recorded.get("casadi") in (None, CASADI_VERSION):
        return set()
    new = json.loads(fresh[MANIFEST])
    found = recorded.get("functions")
    old_fps: dict[str, Any] = found if isinstance(found, dict) else {}
    differing = sorted(n for n, fp in new["functions"].items() if old_fps.get(n) not in (None, fp))
    if not differing:
        return set()
    digests = _recorded_files(out)
    exempt = set()
    for n in differing:
        for precision in d.precisions:
            name = f"{d.prefix}_{n}{VARIANTS[precision][1]}.c"
            path = out / name
            if (
                path.is_file()
                and not path.is_symlink()
                and hashlib.sha256(path.read_bytes()).hexdigest() == digests.get(name)
            ):
                exempt.add(name)  # fmt: skip
    marks = [m for n in differing for m in (n, n.upper())]
    for name, text in fresh.items():  # the headers: only the lines of those functions differ
        path = out / name
        if (
            name.endswith(".h")
            and path.is_file()
            and not path.is_symlink()
            and (hashlib.sha256(path.read_bytes()).hexdigest() == digests.get(name))
        ):
            old = path.read_text(encoding="utf-8").split("\n")
            lines = text.split("\n")
            changed = [a for a, b in zip(old, lines, strict=False) if a != b]
            if (
                len(old) == len(lines)
                and changed
                and all(any(m in a for m in marks) for a in changed)
            ):
                exempt.add(name)  # fmt: skip
    masked = dict(new)
    masked["casadi"] = recorded["casadi"]
    masked["functions"] = {**new["functions"], **{n: old_fps[n] for n in differing}}
    masked["files"] = {**new["files"], **{n: digests[n] for n in exempt if n in digests}}
    if json.dumps(masked, indent=1) + "\n" == (out / MANIFEST).read_text(encoding="utf-8"):
        exempt.add(MANIFEST)
    shown = ", ".join(f"{n} (canonical IR {new['functions'][n]} here, {old_fps[n]} recorded)"
                      for n in differing)  # fmt: skip
    notes.append(
        f"{out} was generated with CasADi {recorded['casadi']}; this is CasADi {CASADI_VERSION}, "
        f"which builds another graph for {shown}: not an exact rewrite of the recorded one "
        "(hqsym.symbolic.canonical), so their files cannot be reproduced here and are "
        "checked against the manifest's sha256 only (the headers but for those functions' "
        f"lines): {', '.join(sorted(exempt)) or 'none'} unchanged since generated. Every other "
        "file is regenerated and compared."
    )
    return exempt

"""The folder's manifest (:data:`MANIFEST`): what it records, and what is read back from it.

:func:`_manifest` writes it (the generator, :data:`CASADI_VERSION`, each function's canonical-IR
fingerprint, the design hash, the options of :data:`OPTIONS`, each file's sha256);
:func:`read_options` and :func:`_recorded_files` read a folder's back, and
:func:`resolve_options` says which options to render with (those given, else those recorded).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import casadi as ca

from hqsym import __version__
from hqsym.codegen.stamps import GeneratedFile, _Context

CASADI_VERSION: str = str(ca.CasadiMeta.version())
"""The CasADi version the code is generated with (any of pyproject.toml's range): the manifest
records it; the C does not depend on it where the canonical IR does not
(:mod:`hqsym.symbolic.canonical`)."""


MANIFEST = "hqsym-manifest.json"
"""The manifest of a generated folder: generator, design hash, the options the folder was
generated with and the sha256 of every file written (``--check`` reuses the options)."""

OPTIONS: tuple[str, ...] = ("crazyflie", "crazyflie_config")
"""The generation options a manifest records."""


def read_options(out_dir: str | Path) -> dict[str, Any]:
    """The options recorded in ``out_dir``'s manifest: ``crazyflie`` (bool) and
    ``crazyflie_config`` (the tuned configuration's path relative to ``out_dir``, or None); the
    defaults when there is no manifest hqsym wrote."""
    path = Path(out_dir) / MANIFEST
    opts: dict[str, Any] = {"crazyflie": False, "crazyflie_config": None}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        recorded = data.get("options", {}) if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return opts
    if isinstance(recorded, dict):
        opts["crazyflie"] = recorded.get("crazyflie") is True
        cfg = recorded.get("crazyflie_config")
        opts["crazyflie_config"] = cfg if isinstance(cfg, str) and cfg else None
    return opts


def _manifest(ctx: _Context, files: list[GeneratedFile], options: dict[str, Any],
              fingerprints: dict[str, str]) -> str:  # fmt: skip
    data = {
        "generator": f"hqsym {__version__}",
        "casadi": CASADI_VERSION,
        "functions": fingerprints,
        "note": "written by hqsym generate -- DO NOT EDIT",
        "prefix": ctx.prefix,
        "design_hash": ctx.design.digest(),
        "options": {k: options.get(k) for k in OPTIONS},
        "files": {f.name: hashlib.sha256(f.text.encode("utf-8")).hexdigest()
                  for f in sorted(files, key=lambda f: f.name)},
    }  # fmt: skip
    return json.dumps(data, indent=1, sort_keys=False) + "\n"


def resolve_options(
    out_dir: Path, crazyflie: bool | None, crazyflie_config: str | Path | None
) -> dict[str, Any]:
    """The options to render with: those given, else those the folder's manifest records (a
    recorded configuration is relative to the folder)."""
    recorded = read_options(out_dir)
    on = recorded["crazyflie"] if crazyflie is None else crazyflie
    cfg: str | Path | None = crazyflie_config
    if cfg is None and crazyflie is None:
        cfg = recorded["crazyflie_config"]
    elif cfg is not None and not Path(cfg).is_absolute():
        cfg = os.path.relpath(Path(cfg).resolve(), out_dir.resolve())  # given from the cwd
    on = bool(on or cfg is not None)  # a tuned configuration implies the adapter
    return {"crazyflie": on, "crazyflie_config": cfg if on else None}


def _recorded_files(out: Path) -> dict[str, str]:
    try:
        data = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
        files = data.get("files", {}) if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}
    return {str(k): str(v) for k, v in files.items() if isinstance(v, str)
            and ".." not in Path(str(k)).parts and not Path(str(k)).is_absolute()}  # fmt: skip

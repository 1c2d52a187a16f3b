"""Every file of a design, in memory (:func:`render`): the stages put together.

The layout header, each precision's header and function files (:mod:`hqsym.codegen.functions`,
:mod:`hqsym.codegen.headers`), the runtime and its CMake manifest
(:mod:`hqsym.codegen.runtime_files`), the Crazyflie adapter when asked
(:mod:`hqsym.codegen.crazyflie`) and, last, the manifest (:mod:`hqsym.codegen.manifest`).
:class:`GenerateError` is what a design or a folder that cannot be generated raises.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from hqsym.codegen.functions import (
    VARIANTS,
    _c_source,
    _fingerprint,
    _flat_nonzero,
    _header_name,
    as_design,
    function_ir,
    function_specs,
    guard_plans,
)
from hqsym.codegen.headers import _header, _layout_header
from hqsym.codegen.manifest import MANIFEST, _manifest
from hqsym.codegen.runtime_files import _cmake_manifest, _runtime_files, rename
from hqsym.codegen.stamps import GeneratedFile, _comment, _context, _stamp
from hqsym.designs.design import Design, DesignError
from hqsym.symbolic.controller import ControllerSpec


def render(
    design: Design | ControllerSpec | None = None,
    out_dir: str | Path | None = None,
    crazyflie: bool = False,
    crazyflie_config: str | Path | None = None,
) -> list[GeneratedFile]:
    """All generated files of ``design`` (default: the paper's), in memory. ``out_dir`` is where
    they will live: the stamps name the design file relative to it. ``crazyflie`` adds the
    Crazyflie adapter under ``crazyflie/`` (:mod:`hqsym.codegen.crazyflie`; it needs the float32
    variant, else :class:`~hqsym.codegen.crazyflie.CrazyflieError`), with its default gains from
    ``crazyflie_config`` (a tuned configuration; relative paths are relative to ``out_dir``; the
    paper's design defaults to its committed tuned configuration). The last file is the manifest
    (:data:`MANIFEST`)."""
    d = as_design(design)
    ctx = _context(d, Path(out_dir) if out_dir is not None else None)
    for precision in d.precisions:  # the defaults become <prefix>_params_default in each one
        try:
            d.check_params(d.default_params(), precision)
        except ValueError as exc:
            raise GenerateError(f"design {d.prefix!r}: its defaults fail in {precision}: "
                                f"{exc}") from None  # fmt: skip
    if crazyflie and "float32" not in d.precisions:
        from hqsym.codegen.crazyflie import render_crazyflie

        render_crazyflie(d, "", rename)  # raises CrazyflieError with the reason
    irs = {fs.name: function_ir(fs.build(d)) for fs in function_specs(d)}
    plans = guard_plans(d, irs)
    built = [(fs, irs[fs.name]) for fs in function_specs(d, plans)]  # summaries with the guards
    p = d.prefix
    files = [GeneratedFile(f"{p}_layout.h", _layout_header(ctx))]
    for precision in d.precisions:
        real, suffix = VARIANTS[precision]
        sources = [(fs, _c_source(fs, ir, real, suffix, _stamp(fs, ctx, real, ir), p,
                                  plans.get(fs.name), _flat_nonzero(d, fs, ir)))
                   for fs, ir in built]  # fmt: skip
        header = _header(built, [src.n_locals for _, src in sources], ctx, real, suffix)
        files.append(GeneratedFile(_header_name(p, suffix), header))
        files += [GeneratedFile(f"{p}_{fs.name}{suffix}.c", src.text) for fs, src in sources]
    files += _runtime_files(ctx)
    files.append(
        GeneratedFile(f"{p}_sources.cmake", _cmake_manifest(ctx, [f.name for f, _ in built]))
    )
    cfg_rel: str | None = None
    if crazyflie:
        from hqsym.codegen.crazyflie import render_crazyflie, tuned_config

        base = Path(out_dir) if out_dir is not None else Path.cwd()
        cfg_path = None
        if crazyflie_config is not None:
            cfg_path = Path(crazyflie_config)
            cfg_path = cfg_path if cfg_path.is_absolute() else base / cfg_path
            cfg_rel = _rel(cfg_path, base)
        cfg = tuned_config(d, cfg_path)
        what = ("The Crazyflie adapter rendered with the design's names, parameters and "
                "defaults (template: hqsym/codegen/templates/crazyflie).")  # fmt: skip
        digest = "-"
        if cfg is not None and cfg.is_file():
            digest = hashlib.sha256(cfg.read_bytes()).hexdigest()[:16]

        def adapter_stamp(folder: str) -> str:
            """The adapter's stamp for a file in ``folder`` (paths relative to it)."""
            gains = "default gains: the design's own"
            if cfg is not None:
                shown = ("hqsym/tuned/crazyflie.toml (hqsym's tuned configuration)"
                         if crazyflie_config is None else _rel(cfg, base / folder))  # fmt: skip
                gains = f"default gains: {shown}, sha256 {digest}"
            return _comment([*_context(d, base, folder).head(), what, gains])

        files += [GeneratedFile(n, t) for n, t in render_crazyflie(d, adapter_stamp, rename, cfg)]
    options = {"crazyflie": crazyflie, "crazyflie_config": cfg_rel}
    fingerprints = {fs.name: _fingerprint(ir) for fs, ir in built}
    files.append(GeneratedFile(MANIFEST, _manifest(ctx, files, options, fingerprints)))
    return files


def _rel(path: Path, base: Path) -> str:
    """``path`` relative to ``base`` (posix): no absolute path enters a generated file."""
    return Path(os.path.relpath(path.resolve(), base.resolve())).as_posix()


class GenerateError(DesignError):
    """The output folder cannot be written or checked as asked (a symlink, a folder where a file
    belongs, ...); the message names the path, in one line."""

"""Build, load and drive the C runtime of a design from Python.

:func:`build_library` compiles a design's generated folder (the committed ``generated/`` for the
paper's design, else a folder generated into the cache, keyed by the design hash) together with
hqsym's batch simulator and Lee baseline, renamed to the design's prefix, into a shared library
(double or float32). Builds are cached by a hash of every source, the flags and the compiler, so
an up-to-date build is reused, once it passes :func:`cached_library_problem`: the library's sha256
is the one its seal (``lib*.so.sha256``) recorded, and it is a whole ELF shared library
(:func:`elf_problem`: a truncated file, even with a seal rewritten to match, is rebuilt, never
mapped: the loader would kill the process with SIGBUS). A library the loader still refuses is
rebuilt once; then it is an error. It works from a source checkout and from an installed wheel,
which carries the C sources (``hqsym/_csrc``). :class:`CController` wraps ``<prefix>_init /
<prefix>_update`` with numpy in and out, mirroring :class:`hqsym.step.ReferenceController`.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hqsym.bindings import step
from hqsym.bindings.step import (
    OPTION_NAMES,
    Fallback,
    RuntimeOptions,
    Status,
    StepOutput,
    _real_array,
    _real_scalar,
)
from hqsym.codegen import GENERATED_FUNCTIONS, RUNTIME_API, rename
from hqsym.codegen.runtime_files import REQUIRED_CFLAGS
from hqsym.designs.design import Design, DesignError, default_design
from hqsym.designs.vehicle import Vehicle
from hqsym.symbolic.controller import DIAGNOSTIC_OUTPUTS
from hqsym.symbolic.params import Params

__all__ = [
    "COMPILE_FLAGS",
    "GENERATED_NAMES",
    "REQUIRED_CFLAGS",
    "CController",
    "CLee",
    "Variant",
    "build_library",
    "CacheError",
    "cached_library_problem",
    "cache_dir",
    "committed_generated",
    "compile_cached",
    "compiler",
    "design_dir",
    "elf_problem",
    "law_eval",
    "law_eval_columns",
    "load_library",
    "source_dirs",
]

Variant = Literal["double", "float32"]
GENERATED_NAMES = tuple(f"hqsym_{n}" for n in GENERATED_FUNCTIONS)
"""The paper design's generated entry points (a design's are ``<prefix>_<name>``)."""
_SUFFIX: dict[str, str] = {"double": "", "float32": "_f32"}
COMPILE_FLAGS: tuple[str, ...] = (
    "-std=c99",
    "-O2",
    "-fPIC",
    "-shared",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    *REQUIRED_CFLAGS,
)
"""The flags of every shared library hqsym builds (with :data:`REQUIRED_CFLAGS`)."""
# hqsym's own C beside the runtime, compiled with the design's names
_TOOL_SOURCES = ("tools/baselines/lee.c", "tools/sim/hqsym_sim.c", "tools/sim/hqsym_vehicle.c",
                 "tools/sim/hqsym_vehicle_sim.c", "tools/evalio/hqsym_eval_batch.c")  # fmt: skip
_TOOL_HEADERS = ("tools/baselines/lee.h", "tools/baselines/rotation.h", "tools/sim/hqsym_sim.h",
                 "tools/sim/hqsym_vehicle.h", "tools/sim/hqsym_vehicle_sim.h",
                 "tools/evalio/hqsym_eval_batch.h")  # fmt: skip


def source_dirs() -> tuple[Path, Path]:
    """``(generated, c_runtime)`` folders: the checkout's, else the installed package's copy."""
    here = Path(__file__).resolve().parents[1]  # the hqsym package
    for base in (here.parent, here / "_csrc"):
        gen, rt = base / "generated", base / "c_runtime"
        if (gen / "hqsym_runtime.c").is_file() and (rt / "tools" / "baselines" / "lee.c").is_file():
            return gen, rt
    raise FileNotFoundError(
        "hqsym: C sources not found (neither a checkout's generated/ and c_runtime/ nor the "
        "installed hqsym/_csrc); reinstall hqsym"
    )


def _is_checkout(folder: Path) -> bool:
    """``folder`` is an hqsym source checkout: the package, the C runtime and the committed
    ``generated/`` of the paper's design side by side."""
    return (
        (folder / "pyproject.toml").is_file()
        and (folder / "hqsym" / "__init__.py").is_file()
        and (folder / "c_runtime" / "CMakeLists.txt").is_file()
        and (folder / "generated" / "hqsym_runtime.c").is_file()
    )


def committed_generated(start: str | Path | None = None) -> tuple[Path, str]:
    """The ``generated/`` that ``hqsym demo`` compares against, and a phrase naming which copy it
    is: the checkout's at ``start`` (default: the current folder) or the nearest parent holding one
    (so a non-editable ``pip install .`` run inside the repository still checks the repository's
    committed folder); else the one this hqsym imports from (its own checkout when installed
    editable, the installed package's copy ``hqsym/_csrc/generated`` otherwise)."""
    here = Path(start if start is not None else Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if _is_checkout(folder):
            return folder / "generated", "the checkout's committed generated/"
    gen, _ = source_dirs()
    if gen.parent.name == "_csrc":
        return gen, "the installed package's copy (no hqsym checkout at or above this folder)"
    return gen, "the committed generated/ of the checkout hqsym is installed from"


def compiler() -> str:
    """The C compiler: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on PATH."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return cand
    raise RuntimeError("hqsym: no C compiler found (set CC or install gcc)")


class CacheError(Exception):
    """The build cache (:func:`cache_dir`) cannot be written: a full disk, a read-only folder, a
    file where a folder belongs. The message names the cache folder."""


@contextlib.contextmanager
def _cache_writes(where: Path) -> Iterator[None]:
    """Raise any :class:`OSError` of the block as :class:`CacheError` naming ``where``."""
    try:
        yield
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        name = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(where) else ""
        raise CacheError(f"{where}: cannot write hqsym's build cache{name}: {reason}; free space "
                         "there or set HQSYM_BUILD_DIR to a writable folder") from None  # fmt: skip


def cache_dir() -> Path:
    """Where hqsym keeps built libraries and generated design folders: ``$HQSYM_BUILD_DIR``,
    else ``$XDG_CACHE_HOME/hqsym`` (``~/.cache/hqsym``)."""
    env = os.environ.get("HQSYM_BUILD_DIR")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "hqsym"


@functools.lru_cache(maxsize=1)
def _generator_fingerprint() -> str:
    """Short hash of hqsym's Python sources and C templates (what generates a design's folder)."""
    here = Path(__file__).resolve().parents[1]  # the hqsym package
    key = hashlib.sha256()
    templates = [q for q in (here / "codegen" / "templates").rglob("*") if q.is_file()]
    for path in sorted([*here.rglob("*.py"), *templates]):
        key.update(path.relative_to(here).as_posix().encode() + b"\0" + path.read_bytes())
    return key.hexdigest()[:8]


def design_dir(design: Design | None = None) -> Path:
    """The generated folder of ``design``: hqsym's committed ``generated/`` for the paper's
    design, else ``<cache>/designs/<prefix>-<design hash>-<generator hash>`` (generated on first
    use)."""
    d = design if design is not None else default_design()
    from hqsym import codegen

    if d.is_default:
        gen = source_dirs()[0]
        problems = codegen.folder_problems(gen, d)
        if problems:  # never build from a committed folder that is not what generate wrote
            raise DesignError(f"{problems[0]}; run `hqsym generate` (and commit generated/)")
        return gen
    # the design's hash names what it computes; the generator's own sources are part of the key
    # too, so a changed hqsym never reuses a folder generated by an older one
    out = cache_dir() / "designs" / f"{d.prefix}-{d.digest()}-{_generator_fingerprint()}"
    if out.is_dir():
        if not codegen.folder_problems(out, d):
            return out
        # an edited, truncated or incomplete cached folder: regenerate it, never use it
        shutil.rmtree(out, ignore_errors=True)
    with _cache_writes(cache_dir()):
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=".gen-"))
        try:
            codegen.generate(tmp, d)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        try:
            os.replace(tmp, out)  # atomic: concurrent builders never see a partial folder
        except OSError:  # another process won the race
            shutil.rmtree(tmp, ignore_errors=True)
            if not out.is_dir():
                raise
    return out


def build_library(
    variant: Variant = "double", extra_flags: tuple[str, ...] = (), design: Design | None = None
) -> Path:
    """Compile (or reuse) the runtime shared library of ``design`` (default: the paper's) for
    ``variant``; returns its path."""
    if variant not in _SUFFIX:
        raise ValueError(f"unknown variant {variant!r}; expected 'double' or 'float32'")
    d = design if design is not None else default_design()
    if variant not in d.precisions:
        where = str(d.source.path) if d.source is not None else f"design {d.prefix}"
        raise DesignError(
            f"{where}: emits {', '.join(d.precisions)} only, not {variant} (use "
            f"the {'c-f32' if variant == 'double' else 'c'} backend or controller)"
        )
    gen = design_dir(d)
    _, rt = source_dirs()
    sfx = _SUFFIX[variant]
    p = d.prefix
    gen_sources = [gen / f"{p}_runtime.c"] + [gen / f"{p}_{n}{sfx}.c" for n in GENERATED_FUNCTIONS]
    headers = sorted(gen.glob(f"{p}_*.h"))
    texts = {f.name: f.read_text(encoding="utf-8") for f in gen_sources + headers}
    tools = {rename(Path(t).name, p): rename((rt / t).read_text(encoding="utf-8"), p)
             for t in _TOOL_SOURCES + _TOOL_HEADERS}  # fmt: skip
    flags = [*COMPILE_FLAGS, *extra_flags]
    if variant == "float32":
        flags.append(f"-D{p.upper()}_FLOAT32")

    def args(stage: Path) -> list[str]:
        tool_srcs = [str(stage / rename(Path(t).name, p)) for t in _TOOL_SOURCES]
        return [f"-I{gen}", f"-I{stage}", *map(str, gen_sources), *tool_srcs, "-lm"]

    return compile_cached(f"{p}{sfx}", texts, tools, flags, args, "the C runtime")


def compile_cached(
    stem: str,
    texts: dict[str, str],
    staged: dict[str, str],
    flags: list[str],
    args: Callable[[Path], list[str]],
    what: str,
) -> Path:
    """Compile (or reuse) ``<cache>/lib<stem>-<hash>.so``; returns its path. The hash covers
    ``texts`` and ``staged`` (file name -> content), the compiler, its version and ``flags``;
    ``staged`` files are written to a temporary folder ``stage`` first, and ``args(stage)`` gives
    the rest of the command (sources, include folders, libraries). Raises :class:`RuntimeError`
    with the compiler's output, naming ``what``, when the build fails."""
    cc = compiler()
    key = hashlib.sha256()
    for name, text in sorted({**texts, **staged}.items()):
        key.update(name.encode() + b"\0" + text.encode())
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    key.update(" ".join([cc, *flags]).encode() + version.stdout.encode())
    out_dir = cache_dir()
    out = out_dir / f"lib{stem}-{key.hexdigest()[:16]}.so"
    seal = out.with_name(out.name + ".sha256")
    if cached_library_problem(out, seal) is None:
        return out
    # missing, truncated or corrupt (its sha256 no longer the one recorded at build, or the
    # file no longer a whole shared library, whatever its seal says): rebuild
    with _cache_writes(out_dir):
        built = _compile_into(out, seal, cc, staged, flags, args, what)
    problem = cached_library_problem(built, seal)
    if problem is not None:  # the compiler's own output: never mapped
        raise RuntimeError(f"hqsym: building {what}: {problem}")
    return built


def cached_library_problem(lib: Path, seal: Path) -> str | None:
    """Why the cached library ``lib`` must not be loaded (missing, its seal missing or another
    file's sha256, not a whole shared library: :func:`elf_problem`), or ``None`` when it may be.
    The library is read once: the seal and the structure are checked on the same bytes."""
    try:
        data = lib.read_bytes()
        recorded = seal.read_text(encoding="ascii", errors="replace").strip()
    except OSError as exc:
        return f"{exc.filename}: {exc.strerror or exc}"
    if hashlib.sha256(data).hexdigest() != recorded:
        return f"{lib}: its sha256 is not the one its seal recorded"
    problem = elf_problem(data)
    return None if problem is None else f"{lib}: {problem}"


_ELF_CLASSES = {1: ("I", 52, 32, 40), 2: ("Q", 64, 56, 64)}
"""ELF class -> (address word, header size, program header size, section header size)."""
_PT_LOAD, _PT_DYNAMIC, _SHT_NOBITS, _ET_DYN = 1, 2, 8, 3


def elf_problem(data: bytes) -> str | None:
    """Why ``data`` is not a whole ELF shared library (``None`` when it is): the header, the
    program and section header tables within the file, every segment's and every section's bytes
    within the file, a loadable segment and a dynamic one. A truncated library (a full disk, an
    interrupted copy) whose seal was rewritten to match would otherwise be mapped by the dynamic
    loader and kill the process with SIGBUS on the first page beyond the end. On a platform whose
    libraries are not ELF (macOS) nothing is checked beyond the seal."""
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return None
    size = len(data)
    if size < 16 or data[:4] != b"\x7fELF":
        return "not an ELF file"
    cls, order = data[4], data[5]
    if cls not in _ELF_CLASSES or order not in (1, 2):
        return f"an ELF file of unknown class {cls} or byte order {order}"
    word, ehsize, phsize, shsize = _ELF_CLASSES[cls]
    end = "<" if order == 1 else ">"
    if size < ehsize:
        return f"truncated: {size} bytes, shorter than its ELF header"
    e_type = struct.unpack_from(end + "H", data, 16)[0]
    phoff, shoff = struct.unpack_from(f"{end}{word}{word}", data, 32 if cls == 2 else 28)
    ph_ent, ph_num, sh_ent, sh_num = struct.unpack_from(end + "HHHH", data, ehsize - 10)
    if e_type != _ET_DYN:
        return f"not a shared library (ELF type {e_type})"
    if ph_num == 0 or ph_ent != phsize or phoff + ph_num * ph_ent > size:
        return f"truncated or corrupt: the program headers end beyond its {size} bytes"
    if sh_num and (sh_ent != shsize or shoff + sh_num * sh_ent > size):
        return f"truncated or corrupt: the section headers end beyond its {size} bytes"
    kinds = set()
    for i in range(ph_num):
        at = phoff + i * ph_ent
        p_type = struct.unpack_from(end + "I", data, at)[0]
        p_offset, p_filesz = (struct.unpack_from(end + word, data, at + k)[0]
                              for k in ((8, 32) if cls == 2 else (4, 16)))  # fmt: skip
        if p_offset + p_filesz > size:
            return (f"truncated: segment {i} (type {p_type}) ends at byte {p_offset + p_filesz}, "
                    f"beyond its {size} bytes")  # fmt: skip
        kinds.add(p_type)
    if not {_PT_LOAD, _PT_DYNAMIC} <= kinds:
        return "corrupt: no loadable or no dynamic segment"
    for i in range(sh_num):
        at = shoff + i * sh_ent
        sh_type = struct.unpack_from(end + "I", data, at + 4)[0]
        off, length = struct.unpack_from(end + word + word, data, at + (24 if cls == 2 else 16))
        if sh_type != _SHT_NOBITS and off + length > size:
            return (f"truncated: section {i} ends at byte {off + length}, beyond its {size} "
                    "bytes")  # fmt: skip
    return None


def _compile_into(
    out: Path,
    seal: Path,
    cc: str,
    staged: dict[str, str],
    flags: list[str],
    args: Callable[[Path], list[str]],
    what: str,
) -> Path:
    """The build of :func:`compile_cached`: ``out`` and its ``seal``, renamed into place."""
    out_dir = out.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=".build-") as work:
        stage = Path(work)
        for name, text in staged.items():
            (stage / name).write_text(text, encoding="utf-8")
        tmp_path = stage / "lib.so"
        cmd = [cc, *flags, *args(stage), "-o", str(tmp_path)]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"hqsym: building {what} failed:\n{' '.join(cmd)}\n{proc.stderr}")
        digest = hashlib.sha256(tmp_path.read_bytes()).hexdigest()
        tmp_seal = stage / "lib.so.sha256"
        tmp_seal.write_text(digest + "\n")
        os.replace(tmp_path, out)  # atomic: concurrent builders never see a partial library
        os.replace(tmp_seal, seal)
    return out


# ---- argument checks: nothing reaches C unless it has the shape and type C expects ----


# ---- ctypes mirrors of the public structs (sizes checked against the library at load) ----


class _Prefixed:
    """``c.update`` is the library's ``<prefix>_update`` (``<prefix>_update_f32`` in the float32
    build, see :data:`hqsym.codegen.RUNTIME_API`)."""

    def __init__(self, dll: ctypes.CDLL, prefix: str, float32: bool) -> None:
        self._dll = dll
        self._prefix = prefix
        self._suffix = "_f32" if float32 else ""

    def __getattr__(self, name: str) -> Any:
        sfx = self._suffix if name in RUNTIME_API else ""
        fn = getattr(self._dll, f"{self._prefix}_{name}{sfx}")
        setattr(self, name, fn)
        return fn


def _structs(real: Any, param_names: tuple[str, ...]) -> dict[str, type[ctypes.Structure]]:
    u32, i32 = ctypes.c_uint32, ctypes.c_int32
    n_status = len(Status) + 0

    class ParamsT(ctypes.Structure):
        _fields_ = [(n, real) for n in param_names + OPTION_NAMES]

    class SetpointT(ctypes.Structure):
        _fields_ = [("pd", real * 3), ("vd", real * 3), ("ad", real * 3), ("jd", real * 3),
                    ("qd", real * 4), ("wd", real * 3)]  # fmt: skip

    class MeasurementT(ctypes.Structure):
        _fields_ = [("p", real * 3), ("v", real * 3), ("q", real * 4)]

    class StateT(ctypes.Structure):
        _fields_ = [("z", real * 3), ("h", real), ("b1", real * 3), ("q_prev", real * 4),
                    ("qd_prev", real * 4), ("has_prev", i32)]  # fmt: skip

    class MonitorT(ctypes.Structure):
        _fields_ = [("n_updates", u32), ("n_accepted", u32), ("n_rejected", u32),
                    ("n_jumps", u32), ("rejection_streak", u32), ("n_status", u32 * n_status),
                    ("last_status", ctypes.c_int), ("hold_timer", real), ("last_T", real),
                    ("last_omega", real * 3), ("last_dt", real), ("stale_timer", real),
                    ("last_meas", real * 10)]  # fmt: skip

    class ControllerT(ctypes.Structure):
        _fields_ = [("magic", u32), ("params", ParamsT), ("law_params", real * len(param_names)),
                    ("state", StateT), ("monitor", MonitorT)]  # fmt: skip

    class OutputT(ctypes.Structure):
        _fields_ = [("T", real), ("omega", real * 3), ("eta1", real), ("h", real),
                    ("zdot", real * 3), ("b1dot", real * 3), ("jumped", u32),
                    ("jump_count", u32), ("limited", u32), ("fallback", ctypes.c_int),
                    ("status", ctypes.c_int)]  # fmt: skip

    return {
        "params": ParamsT,
        "setpoint": SetpointT,
        "measurement": MeasurementT,
        "state": StateT,
        "monitor": MonitorT,
        "controller": ControllerT,
        "output": OutputT,
    }


class _Lib:
    def __init__(self, variant: Variant, design: Design) -> None:
        self.variant = variant
        self.design = design
        self.real: Any = ctypes.c_float if variant == "float32" else ctypes.c_double
        self.np_real = np.float32 if variant == "float32" else np.float64
        self.path = build_library(variant, design=design)
        try:
            self.dll = ctypes.CDLL(str(self.path))
        except OSError:  # a whole, sealed ELF file the loader still refuses: rebuild it once
            Path(str(self.path) + ".sha256").unlink(missing_ok=True)
            self.path = build_library(variant, design=design)
            try:
                self.dll = ctypes.CDLL(str(self.path))
            except OSError as exc:
                raise RuntimeError(f"hqsym: cannot load {self.path} ({exc})") from None
        self.c = _Prefixed(self.dll, design.prefix, variant == "float32")
        self.s = _structs(self.real, design.param_names)
        self.suffix = _SUFFIX[variant]
        if self.c.real_size() != ctypes.sizeof(self.real):
            raise RuntimeError(f"hqsym: {self.path} has the wrong real type")
        sizes = (ctypes.c_uint32 * 7)()
        self.c.struct_sizes(sizes)
        for i, name in enumerate(
            ("params", "setpoint", "measurement", "state", "monitor", "controller", "output")
        ):
            if sizes[i] != ctypes.sizeof(self.s[name]):
                raise RuntimeError(
                    f"hqsym: struct {name} is {sizes[i]} bytes in C and "
                    f"{ctypes.sizeof(self.s[name])} in the bindings (ABI mismatch)"
                )
        P = ctypes.POINTER
        self.c.init.argtypes = [P(self.s["controller"]), P(self.s["params"])]
        self.c.update.argtypes = [
            P(self.s["controller"]),
            P(self.s["setpoint"]),
            P(self.s["measurement"]),
            self.real,
            P(self.s["output"]),
        ]
        self.c.reset.argtypes = [P(self.s["controller"])]
        self.c.set_params.argtypes = [P(self.s["controller"]), P(self.s["params"])]
        self.c.set_logic.argtypes = [P(self.s["controller"]), self.real]
        self.c.params_default.argtypes = [P(self.s["params"])]
        self.c.status_str.restype = ctypes.c_char_p
        self.lee_params = type(
            "LeeParamsT",
            (ctypes.Structure,),
            {"_fields_": [(n, self.real) for n in ("m", "g", "kx", "kv", "kR", "kw")]
             + [("J", self.real * 3)]},
        )  # fmt: skip
        self.lee_output = type(
            "LeeOutputT",
            (ctypes.Structure,),
            {"_fields_": [("T", self.real), ("omega", self.real * 3), ("torque", self.real * 3),
                          ("eR", self.real * 3)]},
        )  # fmt: skip
        self.c.lee_params_default.argtypes = [P(self.lee_params)]
        R = P(self.real)
        self.c.sim_run.argtypes = [
            P(self.s["controller"]), P(self.lee_params), ctypes.c_int32, ctypes.c_int32,
            self.real, R, R, ctypes.c_int32, R, R, R, R, R]  # fmt: skip
        self.c.sim_run.restype = ctypes.c_int
        self.vehicle = vehicle_struct()
        self.vehicle_loop = type(
            "VehicleLoopT",
            (ctypes.Structure,),
            {"_fields_": [("n_sim", ctypes.c_int32), ("every", ctypes.c_int32),
                          ("dt", ctypes.c_double), ("J_ctl", ctypes.c_double * 3),
                          ("kw", ctypes.c_double * 3), ("lead_motor_tau", ctypes.c_double),
                          ("lead_ratio", ctypes.c_double), ("gyro_range", ctypes.c_double),
                          ("tau_max", ctypes.c_double * 3),
                          ("b", ctypes.c_double * 3), ("gyro_bias", ctypes.c_double * 3),
                          ("delay", ctypes.c_int32)]},
        )  # fmt: skip
        D = P(ctypes.c_double)
        self.c.vehicle_run.argtypes = [
            P(self.s["controller"]), P(self.vehicle), P(self.vehicle_loop), R, D,
            P(ctypes.c_uint8), D, D, D, D]  # fmt: skip
        self.c.vehicle_run.restype = ctypes.c_int
        self.c.lee_update_rate.argtypes = [
            P(self.lee_params),
            P(self.s["setpoint"]),
            P(self.s["measurement"]),
            P(self.lee_output),
        ]
        self.c.lee_update_torque.argtypes = [
            P(self.lee_params), P(self.s["setpoint"]), P(self.s["measurement"]),
            P(self.real), P(self.lee_output)]  # fmt: skip
        self.c.eval_columns.argtypes = [ctypes.c_uint32, ctypes.c_void_p, ctypes.c_void_p,
                                        ctypes.c_void_p, ctypes.c_int, self.real, self.real,
                                        ctypes.POINTER(ctypes.c_uint32)]  # fmt: skip
        self.c.eval_columns.restype = ctypes.c_int
        for name in GENERATED_FUNCTIONS:  # (arg, res): two pointer tables, filled by address
            fn = getattr(self.c, name + self.suffix)
            fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
            fn.restype = ctypes.c_int


_LOADED: dict[tuple[str, str], _Lib] = {}


def load_library(variant: Variant = "double", design: Design | None = None) -> _Lib:
    """Build if needed and load the runtime library of ``design`` for ``variant`` (cached per
    process by the design hash)."""
    d = design if design is not None else default_design()
    key = (variant, d.digest())
    if key not in _LOADED:
        _LOADED[key] = _Lib(variant, d)
    return _LOADED[key]


_LAW_SIZES = [1, 3, 3, 3, 1, 1, 1]
_DIAG_SIZES = [rows * cols for _, (rows, cols), _ in DIAGNOSTIC_OUTPUTS]


def law_eval(
    ref: np.ndarray,
    meas: np.ndarray,
    state: np.ndarray,
    params: Params,
    variant: Variant,
    design: Design | None = None,
    diagnostics: bool = True,
) -> dict[str, np.ndarray]:
    """Stateless batch evaluation of the runtime's law entry (``<prefix>_law_eval_batch``: one C
    call over all rows, the generated law at each state's ``h``) and, with ``diagnostics``, the
    generated diagnostics (``<prefix>_diagnostics_batch``, one more call). Returns ``(N, k)``
    arrays, float64, with the names of :data:`hqsym.evaluate`'s symbolic backend."""
    lib = load_library(variant, design)
    pvec = lib.design.vector(params)
    ref = _real_array("ref", ref, (-1, 19), finite=True)
    meas = _real_array("meas", meas, (-1, 10), finite=True)
    state = _real_array("state", state, (-1, 7), finite=True)
    if not ref.shape[0] == meas.shape[0] == state.shape[0]:
        raise ValueError(f"ref, meas, state: {ref.shape[0]}, {meas.shape[0]} and "
                         f"{state.shape[0]} rows; they must be equal")  # fmt: skip
    ref, meas = _law_inputs(ref, meas, state)
    names = ["T", "omega", "zdot", "b1dot", "eta1", "mu_norm", "one_plus_c"]
    dnames = ["q0", "mu", "omega01", "DvR", "omega1_star"]
    n = ref.shape[0]
    r, m, s = (np.ascontiguousarray(x, dtype=lib.np_real) for x in (ref, meas, state))
    pv = np.ascontiguousarray(pvec, dtype=lib.np_real)
    out = np.zeros((n, sum(_LAW_SIZES)), dtype=lib.np_real)
    ptr = ctypes.POINTER(lib.real)
    if n:
        st = lib.c.law_eval_batch(ctypes.c_uint32(n), r.ctypes.data_as(ptr),
                                  m.ctypes.data_as(ptr), s.ctypes.data_as(ptr),
                                  pv.ctypes.data_as(ptr), out.ctypes.data_as(ptr))  # fmt: skip
        if st != 0:
            raise RuntimeError(f"{lib.design.prefix}_law_eval_batch returned {st}")
    res: dict[str, np.ndarray] = {}
    at = 0
    for k, size in zip(names, _LAW_SIZES, strict=True):
        res[k] = out[:, at : at + size].astype(float)
        at += size
    if diagnostics:
        diag = np.zeros((n, sum(_DIAG_SIZES)), dtype=lib.np_real)
        if n:
            st = lib.c.diagnostics_batch(ctypes.c_uint32(n), r.ctypes.data_as(ptr),
                                         m.ctypes.data_as(ptr), s.ctypes.data_as(ptr),
                                         pv.ctypes.data_as(ptr),
                                         diag.ctypes.data_as(ptr))  # fmt: skip
            if st != 0:
                raise RuntimeError(f"{lib.design.prefix}_diagnostics_batch returned {st}")
        at = 0
        for k, size in zip(dnames, _DIAG_SIZES[:5], strict=True):
            res[k] = diag[:, at : at + size].astype(float)
            at += size
    return res


N_LAW_OUT = sum(_LAW_SIZES)
"""Rows of :func:`law_eval_columns`'s block from the law: ``T, omega[3], zdot[3], b1dot[3], eta1,
mu_norm, one_plus_c``; the diagnostics follow (``q0[4], mu[3], omega01[3], DvR[27]`` column-major,
``omega1_star[3], mu_norm, one_plus_c``)."""


def law_eval_columns(
    columns: Sequence[np.ndarray],
    params: Params,
    variant: Variant,
    design: Design | None = None,
    diagnostics: bool = True,
    mu_min: float = 0.0,
    one_plus_c_min: float = 0.0,
) -> tuple[np.ndarray, int]:
    """The law entry and, with ``diagnostics``, the generated diagnostics of ``N`` rows held as
    36 columns (``ref[19], meas[10], state[7]``, each a 1-D array of ``N``), in one C call
    (``<prefix>_eval_columns``) that reads the columns in place and writes column by column:
    returns a float64 block ``(K, N)``, one row per output (:data:`N_LAW_OUT` from the law, then
    the diagnostics' 42), and the first row where the law is undefined (``|mu| <= mu_min`` or
    ``1 + c <= one_plus_c_min``) or an output (the law's, the diagnostics' first 40) is not
    finite, ``N`` when none is: found as the C writes them, so that a good block is not read
    again. For ``hqsym eval``, whose inputs are checked already: the columns must hold values
    within the runtime's bounds, ``h = +-1`` and unit quaternions (:func:`law_eval` checks them;
    this does not)."""
    lib = load_library(variant, design)
    if len(columns) != 36:
        raise ValueError(f"columns: expected 36 (ref, meas, state), got {len(columns)}")
    n = len(columns[0])
    cols = [np.ascontiguousarray(c, dtype=lib.np_real) for c in columns]
    if any(c.shape != (n,) for c in cols):
        raise ValueError(f"columns: expected 36 columns of {n} rows")
    k = N_LAW_OUT + (sum(_DIAG_SIZES) if diagnostics else 0)
    out = np.empty((k, n), dtype=lib.np_real)
    first_bad = ctypes.c_uint32(n)
    if n:
        table = (ctypes.c_void_p * 36)(*(c.ctypes.data for c in cols))
        pv = np.ascontiguousarray(lib.design.vector(params), dtype=lib.np_real)
        st = lib.c.eval_columns(ctypes.c_uint32(n), ctypes.cast(table, ctypes.c_void_p),
                                pv.ctypes.data, out.ctypes.data, int(diagnostics), mu_min,
                                one_plus_c_min, ctypes.byref(first_bad))  # fmt: skip
        if st != 0:
            raise RuntimeError(f"{lib.design.prefix}_eval_columns returned {st}")
    block = out if out.dtype == np.float64 else out.astype(np.float64)
    return block, int(first_bad.value)


_BOUNDS: tuple[tuple[str, int, int, float], ...] = (
    ("ref", 0, 3, step.MAX_POSITION), ("ref", 3, 6, step.MAX_VELOCITY),
    ("ref", 6, 9, step.MAX_ACCELERATION), ("ref", 9, 12, step.MAX_JERK),
    ("ref", 16, 19, step.MAX_RATE), ("meas", 0, 3, step.MAX_POSITION),
    ("meas", 3, 6, step.MAX_VELOCITY), ("state", 0, 3, step.MAX_STATE),
    ("state", 4, 7, step.MAX_STATE),
)  # fmt: skip
"""The runtime's input bounds, per column range of law_eval's arrays."""


def _law_inputs(
    ref: np.ndarray, meas: np.ndarray, state: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The runtime's input rules for the stateless law (as ``update`` and eval apply them): every
    component within its bound, ``h = +1`` or ``-1``, each quaternion within
    ``QUAT_NORM_TOL`` of unit norm and normalised (scaled first, so no norm overflows); a
    :class:`ValueError` names the first row and column that breaks one. Returns ``ref`` and
    ``meas`` with unit quaternions."""
    arrays = {"ref": ref, "meas": meas, "state": state}
    for name, a, b, bound in _BOUNDS:
        bad = np.argwhere(np.abs(arrays[name][:, a:b]) > bound)
        if len(bad):
            r, c = bad[0]
            value = float(arrays[name][r, a + c])
            raise ValueError(f"{name}: row {r}, column {a + c}: |{value!r}| "
                             f"is beyond the runtime's bound {bound:g}")  # fmt: skip
    h = state[:, 3]
    bad_h = np.flatnonzero((h != 1.0) & (h != -1.0))
    if len(bad_h):
        raise ValueError(f"state: row {bad_h[0]}, column 3: h = {float(h[bad_h[0]])!r}; must be "
                         "+1 or -1")  # fmt: skip
    out = []
    for name, arr, cols in (("ref", ref, slice(12, 16)), ("meas", meas, slice(6, 10))):
        q = arr[:, cols]
        scale = np.max(np.abs(q), axis=1, keepdims=True)
        with np.errstate(all="ignore"):
            unit = q / scale
            norm = scale[:, 0] * np.linalg.norm(unit, axis=1)
        off = np.flatnonzero(~(np.abs(norm - 1.0) <= step.QUAT_NORM_TOL))
        if len(off):
            r = off[0]
            raise ValueError(f"{name}: row {r}: the quaternion's norm is {float(norm[r])!r}; it "
                             "must be "
                             f"within {step.QUAT_NORM_TOL:g} of 1")  # fmt: skip
        fixed = arr.copy()
        # normalised where it is not unit already (to 4 ulp): a unit quaternion keeps its bits,
        # so the C and the symbolic backends see the same input
        redo = np.abs(norm - 1.0) > 4 * np.finfo(float).eps
        fixed[redo, cols] = (unit / np.linalg.norm(unit, axis=1, keepdims=True))[redo]
        out.append(fixed)
    return out[0], out[1]


class CController:
    """The compiled ``hqsym_update`` (double or float32) with numpy in and out.

    Same contract as :class:`hqsym.step.ReferenceController`: ``update(setpoint[19],
    measurement[10], dt) -> StepOutput``. ``design`` (default: the paper's) selects the compiled
    design; ``params`` default to its defaults. Raises :class:`ValueError` when ``<prefix>_init``
    rejects the parameters.
    """

    def __init__(
        self,
        params: Params | None = None,
        options: RuntimeOptions | None = None,
        variant: Variant = "double",
        design: Design | None = None,
    ) -> None:
        d = design if design is not None else default_design()
        self.design = d
        self.params = params if params is not None else d.default_params()
        d.vector(self.params)  # the parameters carry the design's names
        self.options = options if options is not None else RuntimeOptions()
        self._lib = load_library(variant, d)
        s = self._lib.s
        self._ctl = s["controller"]()
        self._prm = s["params"]()
        self._sp = s["setpoint"]()
        self._ms = s["measurement"]()
        self._out = s["output"]()
        self._fill_params(self._prm, self.params, self.options)
        st = Status(self._lib.c.init(ctypes.byref(self._ctl), ctypes.byref(self._prm)))
        if st != Status.OK:
            raise ValueError(f"{d.prefix}_init rejected the parameters ({st.name})")

    def _fill_params(self, prm: ctypes.Structure, params: Params, options: RuntimeOptions) -> None:
        self.design.vector(params)  # the parameters carry the design's names
        for name in self.design.param_names:
            setattr(prm, name, getattr(params, name))
        for name in OPTION_NAMES:
            setattr(prm, name, getattr(options, name))

    def set_params(self, params: Params, options: RuntimeOptions | None = None) -> Status:
        """``<prefix>_set_params``: validate and swap the parameters (and the runtime options,
        kept when ``None``), keeping z, h, b1, the lifting memory and the fault monitor. A
        rejected set returns ``ERR_PARAM`` and changes nothing."""
        opts = options if options is not None else self.options
        prm = self._lib.s["params"]()
        self._fill_params(prm, params, opts)
        st = Status(self._lib.c.set_params(ctypes.byref(self._ctl), ctypes.byref(prm)))
        if st == Status.OK:
            self.params, self.options, self._prm = params, opts, prm
        return st

    @property
    def variant(self) -> Variant:
        """``"double"`` or ``"float32"``."""
        return self._lib.variant

    def reset(self) -> None:
        """z = b1 = 0, h = +1, lifting memory and fault monitor cleared."""
        self._lib.c.reset(ctypes.byref(self._ctl))

    def set_logic(self, h: float) -> Status:
        """Set the logic variable (+1 or -1); anything else is ``ERR_STATE``."""
        value = _real_scalar("h", h)
        return Status(self._lib.c.set_logic(ctypes.byref(self._ctl), self._lib.real(value)))

    def update(self, setpoint: np.ndarray, measurement: np.ndarray, dt: float) -> StepOutput:
        """One ``hqsym_update``: ``setpoint[19] = [pd, vd, ad, jd, qd, wd]``,
        ``measurement[10] = [p, v, q]``, ``dt`` [s]. A wrong shape or type raises
        :class:`ValueError` naming the argument before anything reaches C; NaN and Inf are
        passed on, and the runtime rejects them with its status and safe output."""
        sp = _real_array("setpoint", setpoint, (19,), finite=False)
        ms = _real_array("measurement", measurement, (10,), finite=False)
        step = _real_scalar("dt", dt)
        real, np_real = self._lib.real, self._lib.np_real
        with np.errstate(over="ignore"):  # float32: beyond-range values become Inf, then rejected
            sp_r, ms_r = sp.astype(np_real), ms.astype(np_real)
        ctypes.memmove(ctypes.byref(self._sp), sp_r.tobytes(), ctypes.sizeof(self._sp))
        ctypes.memmove(ctypes.byref(self._ms), ms_r.tobytes(), ctypes.sizeof(self._ms))
        status = self._lib.c.update(
            ctypes.byref(self._ctl),
            ctypes.byref(self._sp),
            ctypes.byref(self._ms),
            real(step),
            ctypes.byref(self._out),
        )
        o = self._out
        return StepOutput(
            Status(status),
            float(o.T),
            np.array(o.omega[:], dtype=float),
            float(o.eta1),
            float(o.h),
            np.array(o.zdot[:], dtype=float),
            np.array(o.b1dot[:], dtype=float),
            int(o.jumped),
            int(o.jump_count),
            int(o.limited),
            Fallback(o.fallback),
        )

    @property
    def state(self) -> dict[str, np.ndarray | float | int]:
        """The controller state (copies): z, h, b1, q_prev, qd_prev, has_prev."""
        st = self._ctl.state
        return {
            "z": np.array(st.z[:], dtype=float),
            "h": float(st.h),
            "b1": np.array(st.b1[:], dtype=float),
            "q_prev": np.array(st.q_prev[:], dtype=float),
            "qd_prev": np.array(st.qd_prev[:], dtype=float),
            "has_prev": int(st.has_prev),
        }

    def state_bytes(self) -> bytes:
        """The raw bytes of the state struct (for bit-for-bit comparisons)."""
        return bytes(self._ctl.state)

    def set_state_field(self, name: str, value: Any) -> None:
        """Overwrite one state field (tests use it to corrupt the state deliberately)."""
        field = getattr(self._ctl.state, name)
        if isinstance(field, ctypes.Array):
            for i, v in enumerate(np.asarray(value, dtype=float).ravel()):
                field[i] = v
        else:
            setattr(self._ctl.state, name, value)

    @property
    def monitor(self) -> dict[str, Any]:
        """The fault monitor: counters, streak, per-status counts, hold timer."""
        m = self._ctl.monitor
        return {
            "n_updates": int(m.n_updates),
            "n_accepted": int(m.n_accepted),
            "n_rejected": int(m.n_rejected),
            "n_jumps": int(m.n_jumps),
            "rejection_streak": int(m.rejection_streak),
            "n_status": [int(x) for x in m.n_status],
            "last_status": Status(m.last_status),
            "hold_timer": float(m.hold_timer),
        }

    @property
    def law_params(self) -> np.ndarray:
        """The params vector as the generated functions see it."""
        return np.array(self._ctl.law_params[:], dtype=float)

    def status_text(self, status: Status | int) -> str:
        """The C library's text for a status; :class:`ValueError` for an unknown one."""
        if isinstance(status, bool) or not isinstance(status, (int, np.integer)):
            raise ValueError(f"status: expected a Status, got {type(status).__name__}")
        try:
            known = Status(int(status))
        except ValueError:
            raise ValueError(
                f"status {status!r}: not a hqsym status (0-{len(Status) - 1})"
            ) from None
        text: bytes = self._lib.c.status_str(int(known))
        return text.decode()


class CLee:
    """The Lee geometric baseline (``c_runtime/tools/baselines/lee.c``) through the same binding.

    ``update(setpoint, measurement, dt)`` returns a :class:`~hqsym.step.StepOutput` with the
    rate-command variant's ``T`` and ``omega``; :meth:`update_torque` gives the firmware's torque
    output for a rigid-body model. ``gains`` overrides the defaults (``m g kx kv kR kw``).
    ``variant`` defaults to double, or to float32 for a design that emits float32 only.
    """

    def __init__(self, variant: Variant | None = None, design: Design | None = None,
                 **gains: float) -> None:  # fmt: skip
        if variant is None:  # the design's library: double when it emits double
            d = design if design is not None else default_design()
            variant = "double" if "double" in d.precisions else "float32"
        self._lib = load_library(variant, design)
        self._prm = self._lib.lee_params()
        self._lib.c.lee_params_default(ctypes.byref(self._prm))
        for name, value in gains.items():
            if name not in ("m", "g", "kx", "kv", "kR", "kw"):
                raise ValueError(f"unknown Lee gain {name!r}")
            v = _real_scalar(name, value)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Lee gain {name} = {value!r}: must be finite and > 0")
            setattr(self._prm, name, v)
        self._sp = self._lib.s["setpoint"]()
        self._ms = self._lib.s["measurement"]()
        self._out = self._lib.lee_output()

    def set_logic(self, h: float) -> Status:
        """Lee has no logic variable; accepted for interface compatibility."""
        return Status.OK

    def _load(self, setpoint: np.ndarray, measurement: np.ndarray) -> None:
        sp = _real_array("setpoint", setpoint, (19,), finite=False)
        ms = _real_array("measurement", measurement, (10,), finite=False)
        for buf, arr in ((self._sp, sp), (self._ms, ms)):
            with np.errstate(over="ignore"):
                a = arr.astype(self._lib.np_real)
            ctypes.memmove(ctypes.byref(buf), a.tobytes(), ctypes.sizeof(buf))

    def _result(self, status: int, omega: np.ndarray) -> StepOutput:
        z3 = np.zeros(3)
        return StepOutput(Status(status), float(self._out.T), omega, 0.0, 1.0, z3, z3.copy(), 0,
                          0, 0, Fallback.NONE)  # fmt: skip

    def update(self, setpoint: np.ndarray, measurement: np.ndarray, dt: float) -> StepOutput:
        """Rate-command variant: ``omega = R^T Rd omega_d - kR e_R``."""
        self._load(setpoint, measurement)
        st = self._lib.c.lee_update_rate(
            ctypes.byref(self._prm), ctypes.byref(self._sp), ctypes.byref(self._ms),
            ctypes.byref(self._out))  # fmt: skip
        return self._result(st, np.array(self._out.omega[:], dtype=float))

    def update_torque(
        self, setpoint: np.ndarray, measurement: np.ndarray, w_meas: np.ndarray
    ) -> tuple[Status, float, np.ndarray]:
        """Torque variant: ``(status, T [N], torque [N m])``."""
        self._load(setpoint, measurement)
        w_arr = _real_array("w_meas", w_meas, (3,), finite=False)
        if not np.all(np.isfinite(w_arr)):  # the C baseline does not look: the binding does
            return Status.ERR_MEASUREMENT, 0.0, np.zeros(3)
        w = (self._lib.real * 3)(*w_arr.tolist())
        st = self._lib.c.lee_update_torque(ctypes.byref(self._prm), ctypes.byref(self._sp),
                                                   ctypes.byref(self._ms), w,
                                                   ctypes.byref(self._out))  # fmt: skip
        return Status(st), float(self._out.T), np.array(self._out.torque[:], dtype=float)


SIM_LOG_WIDTH = 26
"""Columns of a batch-simulation log row (``c_runtime/tools/sim/hqsym_sim.h``)."""
VEHICLE_LOG_WIDTH = 50
"""Columns of a vehicle-simulation log row (``c_runtime/tools/sim/hqsym_vehicle_sim.h``)."""
VEHICLE_MAX_DELAY = 128
"""Longest estimate delay of the vehicle simulation [controller ticks]
(``HQSYM_VEHICLE_MAX_DELAY``)."""
FAULT_NAN_POSITION = 1
"""Sensor fault bit: the position estimate is NaN (``HQSYM_FAULT_NAN_POSITION``)."""
FAULT_FROZEN = 2
"""Sensor fault bit: the estimate repeats the previous one (``HQSYM_FAULT_FROZEN``)."""


def vehicle_struct() -> type[ctypes.Structure]:
    """The ctypes twin of ``hqsym_vehicle_t`` (``c_runtime/tools/sim/hqsym_vehicle.h``)."""
    d, f = ctypes.c_double, ctypes.c_float
    return type(
        "VehicleT",
        (ctypes.Structure,),
        {"_fields_": [("mass", d), ("J", d * 3), ("gravity", d), ("arm_part", f),
                      ("thrust_to_torque_f", f), ("roll_sign", f * 4), ("pitch_sign", f * 4),
                      ("yaw_sign", f * 4), ("arm", d), ("thrust_to_torque", d),
                      ("thrust_model", ctypes.c_int32), ("thrust_max", f), ("thrust_min", f),
                      ("poly", f * 4), ("battery_voltage", f), ("motor_tau", d),
                      ("motor_scale", d * 4)]},
    )  # fmt: skip


def fill_vehicle(struct: ctypes.Structure, vehicle: Vehicle) -> ctypes.Structure:
    """``struct`` (a :func:`vehicle_struct`) set from ``vehicle.c_fields()``."""
    for name, value in vehicle.c_fields().items():
        if isinstance(value, list):
            getattr(struct, name)[:] = value
        else:
            setattr(struct, name, value)
    return struct


def vehicle_run(
    controller: CController,
    vehicle: Vehicle,
    setpoints: np.ndarray,
    x0: np.ndarray,
    n_sim: int,
    every: int,
    dt: float,
    J_ctl: tuple[float, float, float],
    kw: float | tuple[float, float, float],
    b: np.ndarray,
    meas_noise: np.ndarray | None = None,
    faults: np.ndarray | None = None,
    gyro_noise: np.ndarray | None = None,
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
    delay: int = 0,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """Fly ``controller`` on ``vehicle`` in C (``hqsym_vehicle_run``): the body-rate loop
    (``J_ctl`` [kg m^2], ``kw`` [1/s], one gain or one per body axis) on the gyro (the true
    rate plus ``gyro_noise`` ``(n_ctrl, 3)`` [rad/s] and ``gyro_bias`` [rad/s], clipped at the
    vehicle's range, the bias subtracted), the mixer and motors, the rigid body; the controller
    is given the measurement of ``delay`` controller ticks before (at most
    :data:`VEHICLE_MAX_DELAY`). ``b`` [m/s^2] is the constant world disturbance, or
    ``disturbance`` ``(n_sim, 3)`` one per stabilizer tick. ``x0`` is ``[p, v, q, w]`` (13,
    hqsym's frames); returns the ``(n_ctrl, 50)`` log."""
    lib = controller._lib
    n_ctrl = (n_sim + every - 1) // every
    if isinstance(delay, bool) or not isinstance(delay, int) or not (
            0 <= delay <= VEHICLE_MAX_DELAY):  # fmt: skip
        raise ValueError(f"estimate delay = {delay!r} controller ticks: must lie in [0, "
                         f"{VEHICLE_MAX_DELAY}]")  # fmt: skip
    keep: list[np.ndarray] = []

    def arr(a: np.ndarray | None, shape: tuple[int, ...], dtype: Any) -> Any:
        if a is None:
            return None
        out = np.ascontiguousarray(np.asarray(a, dtype=dtype).reshape(shape))
        keep.append(out)
        ctype: Any = {np.float64: ctypes.c_double, np.float32: ctypes.c_float,
                      np.uint8: ctypes.c_uint8}[dtype]  # fmt: skip
        return out.ctypes.data_as(ctypes.POINTER(ctype))

    veh = fill_vehicle(lib.vehicle(), vehicle)
    loop = lib.vehicle_loop(n_sim=n_sim, every=every, dt=dt,
                            gyro_range=math.radians(vehicle.gyro_range))  # fmt: skip
    loop.kw[:] = [float(kw)] * 3 if isinstance(kw, (int, float)) else [float(k) for k in kw]
    loop.lead_motor_tau = float(vehicle.lead_motor_tau)  # the adapter's motorTau, leadRatio
    loop.lead_ratio = float(vehicle.lead_ratio)
    loop.J_ctl[:] = [float(x) for x in J_ctl]
    loop.tau_max[:] = [0.0 if math.isinf(x) else float(x) for x in vehicle.torque_limits]
    loop.b[:] = [float(x) for x in b]
    loop.gyro_bias[:] = [float(x) for x in gyro_bias]
    loop.delay = delay
    log = np.zeros((n_ctrl, VEHICLE_LOG_WIDTH), dtype=np.float64)
    rows = lib.c.vehicle_run(
        ctypes.byref(controller._ctl), ctypes.byref(veh), ctypes.byref(loop),
        arr(setpoints, (n_ctrl, 19), lib.np_real), arr(meas_noise, (n_ctrl, 10), np.float64),
        arr(faults, (n_ctrl,), np.uint8), arr(gyro_noise, (n_ctrl, 3), np.float64),
        arr(disturbance, (n_sim, 3), np.float64), arr(x0, (13,), np.float64),
        log.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))  # fmt: skip
    if rows != n_ctrl:
        raise RuntimeError(f"hqsym_vehicle_run failed ({rows})")
    return log


def sim_run(
    controller: CController | CLee,
    setpoints: np.ndarray,
    x0: np.ndarray,
    b: np.ndarray,
    n_sim: int,
    every: int,
    dt_sim: float,
    meas_noise: np.ndarray | None = None,
    sensor: int = 0,
    q_sign: np.ndarray | None = None,
    kicks: np.ndarray | None = None,
    params: Params | None = None,
) -> np.ndarray:
    """Run the whole closed loop in C (``hqsym_sim_run``); returns the ``(n_ctrl, 20)`` log."""
    lib = controller._lib
    real = lib.real
    n_ctrl = (n_sim + every - 1) // every

    def arr(a: np.ndarray | None, shape: tuple[int, ...]) -> Any:
        if a is None:
            return None
        out = np.ascontiguousarray(np.asarray(a, dtype=lib.np_real).reshape(shape))
        keep.append(out)
        return out.ctypes.data_as(ctypes.POINTER(real))

    keep: list[np.ndarray] = []
    log = np.zeros((n_ctrl, SIM_LOG_WIDTH), dtype=lib.np_real)
    if isinstance(controller, CLee):
        host = CController(params, variant=lib.variant, design=lib.design)  # m and g of the plant
        ctl_ptr, lee_ptr = ctypes.byref(host._ctl), ctypes.byref(controller._prm)
    else:
        ctl_ptr, lee_ptr = ctypes.byref(controller._ctl), None
    rows = lib.c.sim_run(
        ctl_ptr, lee_ptr, n_sim, every, real(dt_sim), arr(setpoints, (n_ctrl, 19)),
        arr(meas_noise, (n_ctrl, 10)), sensor, arr(q_sign, (n_ctrl,)),
        arr(kicks, (n_sim, 4)), arr(b, (3,)), arr(x0, (10,)),
        log.ctypes.data_as(ctypes.POINTER(real)))  # fmt: skip
    if rows != n_ctrl:
        raise RuntimeError(f"hqsym_sim_run failed ({rows})")
    return log.astype(float)

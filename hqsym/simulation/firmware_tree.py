"""The Crazyflie firmware beside hqsym: where it is, how it is compiled, at which commit.

The firmware (GPL-3.0, Bitcraze AB) is never copied into hqsym: every build takes it from
``$CRAZYFLIE_FIRMWARE_DIR``, a checkout of ``bitcraze/crazyflie-firmware`` (or a subset with the
same paths), recognised by its ``src/modules/interface/stabilizer_types.h``. This module knows the
firmware's include folders and its compiler flags for two targets, and compiles a list of its
sources (or of hqsym's own sources against its headers) into cached objects and executables:

* ``host``: ``gcc -O2 -std=gnu11 -DUNIT_TEST_MODE -fno-strict-aliasing`` (the no-op PARAM and LOG
  variants, ``DEBUG_PRINT`` to ``printf``), for the SITL;
* ``m4f``: the firmware's own Cortex-M4F flags (its Makefile and ``tools/kbuild``), with
  ``arm-none-eabi-gcc``.

Both compile the firmware's files with ``-include build/include/generated/autoconf.h`` (the
generated configuration, ``cf2_defconfig``). Objects live in ``<cache>/firmware/<target>/``
(:func:`hqsym.runtime.cache_dir`), keyed by a hash of the source, every header of the include
folders, the flags and the compiler's version, so an unchanged build is reused.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Literal

from hqsym.bindings.runtime import cache_dir, compiler

__all__ = [
    "AUTOCONF",
    "ENV_VAR",
    "ESTIMATOR_INCLUDE_DIRS",
    "ESTIMATOR_SOURCES",
    "HOST_FLAGS",
    "INCLUDE_DIRS",
    "M4F_FLAGS",
    "MARKER",
    "PEER_SOURCES",
    "SUPERVISOR_DEFINES",
    "SUPERVISOR_INCLUDE_DIRS",
    "SUPERVISOR_SOURCES",
    "FirmwareError",
    "Target",
    "compile_objects",
    "firmware_commit",
    "firmware_dir",
    "firmware_flags",
    "include_flags",
    "link_executable",
    "require_firmware_dir",
    "sources_present",
    "target_compiler",
]

Target = Literal["host", "m4f"]

ENV_VAR = "CRAZYFLIE_FIRMWARE_DIR"
"""The environment variable that names the firmware checkout."""
MARKER = "src/modules/interface/stabilizer_types.h"
"""The file that makes a folder a firmware checkout."""
INCLUDE_DIRS: tuple[str, ...] = (
    "src/modules/interface",
    "src/modules/interface/controller",
    "src/hal/interface",
    "src/utils/interface",
    "src/utils/interface/lighthouse",
    "src/config",
    "src/drivers/interface",
    "src/platform/interface",
    "build/include/generated",
)
"""The include folders the firmware's controllers and motor chain need (relative to it)."""
AUTOCONF = "build/include/generated/autoconf.h"
"""The firmware's generated configuration, included before every firmware source."""
HOST_FLAGS: tuple[str, ...] = ("-O2", "-std=gnu11", "-DUNIT_TEST_MODE", "-fno-strict-aliasing")
"""Host build of the firmware's sources."""
M4F_FLAGS: tuple[str, ...] = (
    "-mcpu=cortex-m4",
    "-mthumb",
    "-mfloat-abi=hard",
    "-mfpu=fpv4-sp-d16",
    "-fno-math-errno",
    "-DARM_MATH_CM4",
    "-D__FPU_PRESENT=1",
    "-mfp16-format=ieee",
    "-Os",
    "-ffunction-sections",
    "-fdata-sections",
    "-Wdouble-promotion",
    "-std=gnu11",
    "-fno-strict-aliasing",
    "-DCRAZYFLIE_FW",
)
"""The firmware's own Cortex-M4F flags (its Makefile and ``tools/kbuild``)."""
PEER_SOURCES: tuple[str, ...] = (
    "src/modules/src/controller/controller_lee.c",
    "src/modules/src/controller/controller_mellinger.c",
    "src/modules/src/controller/controller_brescianini.c",
    "src/modules/src/controller/controller_pid.c",
    "src/modules/src/controller/position_controller_pid.c",
    "src/modules/src/controller/attitude_pid_controller.c",
    "src/utils/src/pid.c",
    "src/utils/src/filter.c",
    "src/utils/src/num.c",
    "src/modules/src/power_distribution_quadrotor.c",
)
"""The firmware's controllers (Lee, Mellinger, Brescianini, PID), their helpers and the motor
mixer and cap: what the peers SITL links. They need no host stubs (they reference only each
other and libm)."""
ESTIMATOR_SOURCES: tuple[str, ...] = (
    "src/modules/src/kalman_core/kalman_core.c",
    "src/modules/src/kalman_core/mm_position.c",
    "src/modules/src/kalman_supervisor.c",
    "src/modules/src/axis3fSubSampler.c",
    "vendor/CMSIS/CMSIS/DSP/Source/FastMathFunctions/arm_cos_f32.c",
    "vendor/CMSIS/CMSIS/DSP/Source/FastMathFunctions/arm_sin_f32.c",
    "vendor/CMSIS/CMSIS/DSP/Source/CommonTables/arm_common_tables.c",
    "vendor/CMSIS/CMSIS/DSP/Source/MatrixFunctions/arm_mat_mult_f32.c",
    "vendor/CMSIS/CMSIS/DSP/Source/MatrixFunctions/arm_mat_scale_f32.c",
    "vendor/CMSIS/CMSIS/DSP/Source/MatrixFunctions/arm_mat_trans_f32.c",
)
"""The firmware's extended Kalman filter as ``estimator_kalman.c`` drives it: the core, its
position measurement model, its bounds check (``kalman_supervisor.c``), the IMU sub-sampler, and
the CMSIS-DSP functions they call (their generic C paths on the host). They call
``assertFail`` (cfassert.h), which the SITL's host stubs define."""
ESTIMATOR_INCLUDE_DIRS: tuple[str, ...] = (
    "src/modules/interface/kalman_core",
    "vendor/CMSIS/CMSIS/DSP/Include",
    "vendor/CMSIS/CMSIS/DSP/PrivateInclude",
    "vendor/CMSIS/CMSIS/Core/Include",
)
"""The extra include folders of :data:`ESTIMATOR_SOURCES` (after :data:`INCLUDE_DIRS`)."""
SUPERVISOR_SOURCES: tuple[str, ...] = (
    "src/modules/src/supervisor.c",
    "src/modules/src/supervisor_state_machine.c",
)
"""The firmware's supervisor (the tumble check, the state machine that cuts the motors). It
calls FreeRTOS's tick count, the motors' ratios, the commander, the crtp and deck supervisors:
the SITL's host stubs (``c_runtime/tools/crazyflie_sitl/cf_fw_host.c``) define them."""
SUPERVISOR_INCLUDE_DIRS: tuple[str, ...] = (
    "src/deck/interface",
    "src/lib/CMSIS/STM32F4xx/Include",
    "src/lib/STM32F4xx_StdPeriph_Driver/inc",
    "vendor/CMSIS/CMSIS/Core/Include",
    "vendor/FreeRTOS/include",
    "vendor/FreeRTOS/portable/GCC/ARM_CM4F",
)
"""The extra include folders of :data:`SUPERVISOR_SOURCES`: ``motors.h`` names the STM32F4's
timer and GPIO types, ``task.h`` is FreeRTOS's (only declarations are used on the host)."""
SUPERVISOR_DEFINES: tuple[str, ...] = ("-DSTM32F40_41xxx", "-DUSE_STDPERIPH_DRIVER")
"""What ``stm32fxxx.h`` needs to pick the Crazyflie 2.x's device header (as the cf2 build)."""

_COMMIT_LINE = re.compile(r"\bat commit ([0-9a-f]{7,40})\b")


class FirmwareError(RuntimeError):
    """The firmware is missing, invalid, or one of its builds failed; the message is one line
    for a missing or invalid checkout."""


def firmware_dir() -> Path | None:
    """``$CRAZYFLIE_FIRMWARE_DIR`` when it names a firmware checkout (it holds
    ``src/modules/interface/stabilizer_types.h``), else ``None``."""
    value = os.environ.get(ENV_VAR)
    if not value:
        return None
    path = Path(value).expanduser()
    return path.resolve() if (path / MARKER).is_file() else None


def require_firmware_dir() -> Path:
    """:func:`firmware_dir`, or :class:`FirmwareError` saying in one line what is wrong."""
    found = firmware_dir()
    if found is not None:
        return found
    value = os.environ.get(ENV_VAR)
    if not value:
        raise FirmwareError(f"{ENV_VAR} is not set: point it at a crazyflie-firmware checkout "
                            f"(the folder holding {MARKER})")  # fmt: skip
    raise FirmwareError(f"{ENV_VAR}={value} is not a crazyflie-firmware checkout (no {MARKER})")


def _resolve(fw: Path | None) -> Path:
    return fw if fw is not None else require_firmware_dir()


def include_flags(fw: Path | None = None) -> list[str]:
    """``-I`` for each of :data:`INCLUDE_DIRS` of the firmware ``fw`` (default: the
    environment's)."""
    base = _resolve(fw)
    return [f"-I{base / d}" for d in INCLUDE_DIRS]


def sources_present(sources: Iterable[str], fw: Path | None = None) -> None:
    """:class:`FirmwareError` in one line naming the first of ``sources`` (relative to the
    firmware) that the checkout lacks (a subset without the estimator, say)."""
    base = _resolve(fw)
    for src in sources:
        if not (base / src).is_file():
            raise FirmwareError(f"{base}: no {src} (the SITL's estimator and supervisor build "
                                "needs it)")  # fmt: skip


def firmware_flags(target: Target = "host", fw: Path | None = None) -> list[str]:
    """The full flags that compile a firmware source for ``target``: the target's flags,
    ``-include`` the generated configuration, and the include folders."""
    if target not in ("host", "m4f"):
        raise ValueError(f"target {target!r}: 'host' or 'm4f'")
    base = _resolve(fw)
    own = HOST_FLAGS if target == "host" else M4F_FLAGS
    return [*own, "-include", str(base / AUTOCONF), *include_flags(base)]


def firmware_commit(fw: Path | None = None) -> str | None:
    """The firmware's commit: ``git rev-parse HEAD`` in a git checkout, else the ``at commit
    <sha>`` line of its README (a copied subset); ``None`` when neither says."""
    base = _resolve(fw)
    if (base / ".git").exists() and shutil.which("git"):
        proc = subprocess.run(["git", "-C", str(base), "rev-parse", "HEAD"], capture_output=True,
                              text=True, check=False)  # fmt: skip
        if proc.returncode == 0 and proc.stdout.strip():
            return proc.stdout.strip()
    readme = base / "README.md"
    if readme.is_file():
        found = _COMMIT_LINE.search(readme.read_text(encoding="utf-8", errors="replace"))
        if found:
            return found.group(1)
    return None


def target_compiler(target: Target) -> str:
    """The C compiler for ``target``: :func:`hqsym.runtime.compiler` on the host,
    ``arm-none-eabi-gcc`` for the M4F (:class:`FirmwareError` when it is not installed)."""
    if target == "host":
        return compiler()
    cc = shutil.which("arm-none-eabi-gcc")
    if cc is None:
        raise FirmwareError("arm-none-eabi-gcc not found (apt-get install gcc-arm-none-eabi)")
    return cc


@functools.lru_cache(maxsize=8)
def _compiler_version(cc: str) -> str:
    proc = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    return proc.stdout


def _header_digest(flags: Sequence[str]) -> str:
    """A hash of every header of the ``-I`` folders and of each ``-include`` file of
    ``flags``."""
    key = hashlib.sha256()
    dirs = [Path(f[2:]) for f in flags if f.startswith("-I")]
    extra = [Path(flags[i + 1]) for i, f in enumerate(flags[:-1]) if f == "-include"]
    for d in dirs:
        for h in sorted(d.glob("*.h")) if d.is_dir() else []:
            key.update(str(h).encode() + b"\0" + h.read_bytes())
    for h in extra:
        key.update(str(h).encode() + b"\0" + (h.read_bytes() if h.is_file() else b""))
    return key.hexdigest()


def _work_dir(target: Target, kind: str) -> Path:
    out = cache_dir() / "firmware" / target / kind
    out.mkdir(parents=True, exist_ok=True)
    return out


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FirmwareError(f"building {what} failed:\n{' '.join(cmd)}\n{proc.stderr}")


def compile_objects(
    sources: Iterable[str | Path],
    target: Target = "host",
    fw: Path | None = None,
    flags: Sequence[str] | None = None,
    jobs: int | None = None,
) -> list[Path]:
    """Compile (or reuse) one object per source, in order; returns their paths.

    ``sources`` relative to the firmware (``src/...``) name its files, absolute paths name any
    file (hqsym's own sources against the firmware's headers). ``flags`` default to
    :func:`firmware_flags` of ``target``. Compiles ``jobs`` files at a time (default: up to 4,
    at most the cores). Raises :class:`FirmwareError` with the compiler's output on failure.
    """
    base = _resolve(fw)
    cc = target_compiler(target)
    use = list(flags) if flags is not None else firmware_flags(target, base)
    headers = _header_digest(use)
    out_dir = _work_dir(target, "obj")
    paths = [Path(s) if Path(s).is_absolute() else base / s for s in sources]

    def one(src: Path) -> Path:
        if not src.is_file():
            raise FirmwareError(f"{src}: no such source")
        key = hashlib.sha256()
        for part in (cc, _compiler_version(cc), "\0".join(use), headers, str(src)):
            key.update(part.encode() + b"\0")
        key.update(src.read_bytes())
        obj = out_dir / f"{src.stem}-{key.hexdigest()[:16]}.o"
        if obj.is_file():
            return obj
        fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=f".{src.stem}-", suffix=".o")
        os.close(fd)
        try:
            _run([cc, *use, "-c", str(src), "-o", tmp], str(src))
            os.replace(tmp, obj)  # atomic: a concurrent build never sees a partial object
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return obj

    workers = jobs if jobs is not None else max(1, min(4, os.cpu_count() or 1))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, paths))


def link_executable(
    name: str,
    objects: Sequence[Path],
    target: Target = "host",
    flags: Sequence[str] = (),
    libs: Sequence[str] = ("-lm",),
) -> Path:
    """Link (or reuse) ``<cache>/firmware/<target>/bin/<name>-<hash>`` from ``objects`` (the
    hash covers the objects, which are named by their own hashes, and the flags); returns it.
    For ``m4f``, ``flags`` must bring the startup and linker script of the image."""
    cc = target_compiler(target)
    key = hashlib.sha256()
    for part in (cc, *map(str, objects), *flags, *libs):
        key.update(part.encode() + b"\0")
    out_dir = _work_dir(target, "bin")
    exe = out_dir / f"{name}-{key.hexdigest()[:16]}"
    if exe.is_file():
        return exe
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=f".{name}-")
    os.close(fd)
    try:
        _run([cc, *flags, *map(str, objects), *libs, "-o", tmp], name)
        os.chmod(tmp, 0o755)
        os.replace(tmp, exe)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return exe

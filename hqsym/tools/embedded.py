"""The float32 controller on an emulated Cortex-M4F (QEMU ``mps2-an386``): build, run, measure.

:func:`make_vectors` produces a few hundred update calls (tracking from 179 deg, a spin that forces
a jump, rejected inputs, a reset with ``h = -1``) from the symbolic model; :func:`build_image`
compiles the runtime, the float32 generated law and ``c_runtime/tools/embedded`` into a
bare-metal image;
:func:`run_image` runs it under QEMU with semihosting and parses the exact (hex) outputs;
:func:`measure` adds flash, RAM, stack, symbol and instruction-count figures.

Beside those -O2 figures, :func:`compare_firmware_lee` builds hqsym's Crazyflie adapter
(``generated/crazyflie``) and the firmware's own Lee controller (``$CRAZYFLIE_FIRMWARE_DIR``,
:mod:`hqsym.firmware`) with the firmware's M4F flags into one image on the same QEMU setup, feeds
both the same stabilizer ticks recorded on the host from a circle flown with the adapter in the
loop (:func:`record_ticks`), and counts the instructions of each computing (500 Hz) tick.
"""

from __future__ import annotations

import math
import re
import shutil
import statistics
import struct
import subprocess
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hqsym.bindings import tableio
from hqsym.bindings.runtime import REQUIRED_CFLAGS, design_dir, source_dirs
from hqsym.codegen import rename
from hqsym.designs.design import Design, DesignError, default_design
from hqsym.simulation.sim import Kick, paper_scenario, simulate
from hqsym.symbolic import so3
from hqsym.tools import firmware

__all__ = [
    "CHECK_TICKS",
    "FIRMWARE_LEE_TARGET",
    "LEE_SOURCES",
    "M4F_TARGETS",
    "SPEED_TARGETS",
    "DIVIDE_AND_ROOT",
    "Target",
    "M4_FLAGS",
    "REPLAY_TICKS",
    "TICK_WORDS",
    "CfImage",
    "CfRecording",
    "CfReplay",
    "EmbeddedReport",
    "FirmwareLeeComparison",
    "ImageRun",
    "build_cf_replay",
    "build_image",
    "compare_firmware_lee",
    "firmware_report_fields",
    "format_report",
    "instruction_cycles",
    "divisions_and_roots",
    "speed_targets",
    "update_benchmarks_doc",
    "make_vectors",
    "measure",
    "missed_targets",
    "missing_tools",
    "record_ticks",
    "targets",
    "run_cf_replay",
    "run_image",
]

M4_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
"""The Cortex-M4F ABI flags (as in ``c_runtime/cmake/arm-none-eabi.cmake``)."""
CFLAGS = [*M4_FLAGS, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
          "-Wdouble-promotion", "-ffunction-sections", "-fdata-sections", "-fstack-usage",
          *REQUIRED_CFLAGS,
          "-DHQSYM_FLOAT32"]  # fmt: skip
"""What ``hqsym embedded`` compiles with: the M4F ABI, -O2 and the flags the CMake targets carry
(``c_runtime/cmake/hqsym_design.cmake``)."""
M4F_TARGETS: dict[str, float] = {
    "typical_vs_lee": 1.25,
    "jump_vs_typical": 1.1,
    "rejected_vs_typical": 0.2,
}
"""Targets of the M4F instruction ratios (Performance, second step): the typical update against
the project's Lee rate step, the worst jump tick against the typical update, the median rejected
call against the typical update; each is reported with its target beside it."""
SPEED_TARGETS: dict[str, float] = {
    "m4f_typical_vs_lee": 0.9,
    "m4f_adapter_vs_firmware_lee": 0.55,
    "m4f_adapter_vs_firmware_lee_cycles": 0.55,
    "divisions_typical": 24,
}
"""The speed targets of the issue "Code generation on an IR" (item 4) for the M4F: the typical
update against the project's Lee rate step (instructions), the Crazyflie adapter against the
firmware's controller_lee.c with the firmware's flags (instructions and estimated cycles), and
the VDIV + VSQRT of the typical accepted update (the firmware's Lee: 19). Reported, met or not,
in :attr:`EmbeddedReport.speed_targets`; the checks ``hqsym embedded`` exits 1 on are
:func:`targets`'."""
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm")
DOUBLE_LIBM = {"sqrt", "tanh", "exp", "log", "log1p", "fabs", "sin", "cos", "atan2", "pow",
               "expm1", "atanh", "floor", "ceil"}  # fmt: skip
HEAP = {"malloc", "free", "calloc", "realloc", "_sbrk", "_malloc_r", "_free_r"}


def missing_tools() -> list[str]:
    """The cross tools not on PATH (``apt install gcc-arm-none-eabi libnewlib-arm-none-eabi
    qemu-system-arm``)."""
    return [t for t in TOOLS if shutil.which(t) is None]


def _f32_bits(x: float) -> int:
    return int(struct.unpack("<I", struct.pack("<f", x))[0])


def make_vectors(design: Design | None = None) -> np.ndarray:
    """Rows ``[op, setpoint[19], measurement[10], dt]`` as float32 values (``op`` 0 update, 1 reset
    with ``h = +1``, 2 reset with ``h = -1``), flown by ``design`` (default: the paper's)."""
    d = design if design is not None else default_design()
    rows: list[np.ndarray] = []

    def add(op: int, sp: np.ndarray, ms: np.ndarray, dt: float) -> None:
        rows.append(np.r_[op, sp, ms, dt].astype(np.float32))

    # 1. the paper's scenario from 179 deg with a spin at 1 s that forces a jump
    sc = paper_scenario(h0=1.0, duration=3.0, design=d, params=d.default_params(),
                        kicks=(Kick(1.0, (1.0, 0.0, 0.0), math.radians(340.0), 0.25),))  # fmt: skip
    res = simulate(sc, "symbolic")
    ref = sc.reference
    for i in range(0, len(res["t"]), 6):  # 250 calls, dt = 6 ticks of 2 ms
        sp = ref.at(float(res["t"][i])).vector()
        ms = np.r_[res["p"][i], res["v"][i], res["q"][i]]
        add(1 if i == 0 else 0, sp, ms, 0.012)
    last_sp, last_ms = sp, ms
    # 2. rejected inputs, then recovery
    bad = [
        (last_sp, np.r_[last_ms[:3], np.nan, last_ms[4:]], 0.012),
        (last_sp, np.r_[last_ms[:6], 0.0, 0.0, 0.0, 0.0], 0.012),
        (last_sp, last_ms, 0.0),
        (last_sp, last_ms, -0.01),
        (np.r_[last_sp[:6], 0.0, 0.0, 2 * 9.81, last_sp[9:]], last_ms, 0.012),  # reversal
        (np.r_[last_sp[:12], 2.0, 0.0, 0.0, 0.0, last_sp[16:]], last_ms, 0.012),
        (np.r_[np.inf, last_sp[1:]], last_ms, 0.012),
    ]
    for sp_b, ms_b, dt in bad:
        add(0, sp_b, ms_b, dt)
    for _ in range(3):
        add(0, last_sp, last_ms, 0.012)
    # 3. reset with h = -1 near 180 deg, sign-flipped quaternions
    r0 = ref.at(0.0)
    q = so3.quat_mul(so3.quat_from_yaw(math.radians(179.0)), r0.qd)
    for k in range(30):
        sgn = -1.0 if k % 3 == 1 else 1.0
        add(2 if k == 0 else 0, r0.vector(), np.r_[r0.pd, np.zeros(3), sgn * q], 0.002)
    return np.array(rows, dtype=np.float32)


def _write_vectors(path: Path, vectors: np.ndarray, prefix: str) -> None:
    lines = [
        "/* generated by hqsym embedded -- test vectors (float32 bit patterns) */",
        "#include <stdint.h>",
        f"#define HQSYM_N_VECTORS {len(vectors)}u",
        f"static const uint32_t hqsym_vectors[{len(vectors)}][31] = {{",
    ]
    for row in vectors:
        words = [int(row[0])] + [_f32_bits(float(x)) for x in row[1:]]
        lines.append("  {" + ", ".join(f"0x{w:08x}u" for w in words) + "},")
    lines.append("};")
    path.write_text(rename("\n".join(lines) + "\n", prefix))


@dataclass
class Image:
    """A built test image and its controller objects."""

    elf: Path
    objects: dict[str, Path]
    stack_usage: dict[str, int]
    prefix: str = "hqsym"


def build_image(
    out_dir: Path, vectors: np.ndarray, gen_dir: Path | None = None, prefix: str = "hqsym"
) -> Image:
    """Compile the runtime, the float32 law of design ``prefix`` (from ``gen_dir``, default the
    committed ``generated/``) and the test harness (renamed to ``prefix``) into
    ``out_dir/<prefix>_m4.elf``."""
    gen, rt = source_dirs()
    gen = gen_dir if gen_dir is not None else gen
    emb = rt / "tools" / "embedded"
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_vectors(out_dir / f"{prefix}_vectors.h", vectors, prefix)
    harness = out_dir / f"{prefix}_test_image.c"
    harness.write_text(rename((emb / "test_image.c").read_text(encoding="utf-8"), prefix))
    for name in ("lee.c", "lee.h", "rotation.h"):  # the Lee baseline, renamed to the design
        text = (rt / "tools" / "baselines" / name).read_text(encoding="utf-8")
        (out_dir / name).write_text(rename(text, prefix))
    inc = [f"-I{gen}", f"-I{emb}", f"-I{out_dir}"]
    sources = {
        "runtime": gen / f"{prefix}_runtime.c",
        "control_law": gen / f"{prefix}_control_law_f32.c",
        "params_valid": gen / f"{prefix}_params_valid_f32.c",
        "startup": emb / "startup.c",
        "test_image": harness,
        "lee": out_dir / "lee.c",
    }
    objects = {}
    for name, src in sources.items():
        obj = out_dir / f"{name}.o"
        flags = [rename(f, prefix) for f in CFLAGS if not (name == "startup" and f == "-pedantic")]
        cmd = ["arm-none-eabi-gcc", *flags, *inc, "-c", str(src), "-o", str(obj)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=out_dir)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {src.name} failed:\n{proc.stderr}")
        objects[name] = obj
    elf = out_dir / f"{prefix}_m4.elf"
    cmd = ["arm-none-eabi-gcc", *M4_FLAGS, "-nostartfiles", "-T", str(emb / "mps2_an386.ld"),
           "-Wl,--gc-sections", "--specs=nano.specs", "--specs=nosys.specs",
           *map(str, objects.values()), "-lm", "-o", str(elf)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"linking the test image failed:\n{proc.stderr}")
    usage: dict[str, int] = {}
    for su in out_dir.glob("*.su"):
        for line in su.read_text().splitlines():
            parts = line.split("\t")
            usage[parts[0].split(":")[-1]] = int(parts[1])
    return Image(elf, objects, usage, prefix)


_COND = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt",
         "gt", "le", "al")  # fmt: skip
_BRANCHES = {"b", "bl", "bx", "blx", "cbz", "cbnz", *(f"b{c}" for c in _COND)}
_REG_RANGE = re.compile(r"([rsd])(\d+)-[rsd](\d+)")


def _n_words(operands: str) -> int:
    """Words moved by a register list (``{r4, r5, lr}``, ``{d8-d9}``: a d register is two)."""
    inner = operands[operands.find("{") + 1 : operands.find("}")]
    n = 0
    for part in (p.strip() for p in inner.split(",") if p.strip()):
        m = _REG_RANGE.fullmatch(part)
        count = int(m.group(3)) - int(m.group(2)) + 1 if m else 1
        n += count * (2 if part.startswith("d") else 1)
    return n


def instruction_cycles(mnemonic: str, operands: str, taken: bool) -> int:
    """Estimated Cortex-M4 cycles of one executed instruction (ARM Cortex-M4 TRM, section 3.3,
    zero-wait-state memory, pipeline refill P = 2): VDIV/VSQRT 14, loads 2 (LDRD 3, LDM and POP
    1 + N, + P when they load pc), stores 1 (STM and PUSH 1 + N), VLDR/VSTR 2, VPUSH/VPOP/VLDM/
    VSTM 1 + N, multiply-accumulate VFP 3, SDIV/UDIV 7 (2 to 12), a taken branch 1 + P, everything
    else 1. An estimate: wait states, bus contention and branch prediction are not modelled."""
    base = mnemonic.split(".")[0]
    if base in ("vdiv", "vsqrt"):
        return 14
    if base in ("vpush", "vpop") or base.startswith(("vldm", "vstm")):
        return 1 + _n_words(operands)
    if base.startswith(("vldr", "vstr")):
        return 2
    if base in ("vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"):
        return 3
    if base.startswith("v"):
        return 1
    if base == "push" or base.startswith("stm"):
        return 1 + _n_words(operands)
    if base == "pop" or base.startswith("ldm"):
        return 1 + _n_words(operands) + (2 if "pc" in operands else 0)
    if base.startswith(("ldrd", "strd")):
        return 3
    if base.startswith("ldr"):
        return 2 + (2 if operands.startswith("pc") else 0)
    if base.startswith("str"):
        return 1
    if base in ("sdiv", "udiv"):
        return 7
    if base in _BRANCHES:
        return 3 if (taken or base in ("bl", "blx", "bx")) else 1
    return 1


DIVIDE_AND_ROOT = ("vdiv", "vsqrt")
"""The single-precision divide and square root of the FPv4-SP: 14 cycles each, not pipelined
(Cortex-M4 TRM, table 7-1): what ``hqsym embedded`` counts per tick."""


def divisions_and_roots(mnemonic: str) -> int:
    """1 for a VDIV or a VSQRT (any condition or size suffix), else 0."""
    return int(mnemonic.split(".")[0] in DIVIDE_AND_ROOT)


def _disassemble(elf: Path) -> dict[int, tuple[str, str, int]]:
    """``pc -> (mnemonic, operands, size in bytes)`` of every instruction in ``elf``."""
    out = subprocess.run(["arm-none-eabi-objdump", "-d", str(elf)], capture_output=True,
                         text=True, check=True).stdout  # fmt: skip
    pat = re.compile(r"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{4}\s?){1,2})\s+(\S+)\s*([^@;]*)")
    table: dict[int, tuple[str, str, int]] = {}
    for line in out.splitlines():
        m = pat.match(line)
        if m:
            size = 2 * len(m.group(2).split())
            table[int(m.group(1), 16)] = (m.group(3), m.group(4).strip(), size)
    return table


@dataclass
class ImageRun:
    """What the image printed: per-vector outputs and the painted-stack measurement."""

    exit_code: int
    status: np.ndarray
    outputs: np.ndarray
    """float32 columns T, omega_x, omega_y, omega_z, eta1, h"""
    jump_count: np.ndarray
    fallback: np.ndarray
    stack_used: int
    stack_reserved: int
    instructions: list[int] = field(default_factory=list)
    by_function: list[dict[str, int]] = field(default_factory=list)
    """instructions per function symbol, for each update"""
    cycles: list[int] = field(default_factory=list)
    """estimated Cortex-M4 cycles of each update (:func:`instruction_cycles`)"""
    lee_status: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    """status of the Lee rate step on each update vector (the image runs it after hqsym)"""
    lee_instructions: list[int] = field(default_factory=list)
    lee_cycles: list[int] = field(default_factory=list)
    divisions: list[int] = field(default_factory=list)
    """VDIV + VSQRT executed in each update (:func:`divisions_and_roots`)"""
    lee_divisions: list[int] = field(default_factory=list)
    """the same for each Lee rate step"""


def _qemu(elf: Path, extra: list[str]) -> subprocess.CompletedProcess[str]:
    cmd = ["qemu-system-arm", "-M", "mps2-an386", "-cpu", "cortex-m4", "-display", "none",
           "-monitor", "none", "-serial", "none", "-semihosting-config",
           "enable=on,target=native", *extra, "-kernel", str(elf)]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                          timeout=300)  # fmt: skip


def _marker_addresses(elf: Path, prefix: str) -> tuple[int, int]:
    nm = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True,
                        check=True).stdout  # fmt: skip
    addr = {ln.split()[-1]: int(ln.split()[0], 16) & ~1 for ln in nm.splitlines()
            if ln.split()[-1].startswith(f"{prefix}_marker_")}  # fmt: skip
    return addr[f"{prefix}_marker_begin"], addr[f"{prefix}_marker_end"]


def run_image(image: Image, count_instructions: bool = False) -> ImageRun:
    """Run the image under QEMU; with ``count_instructions`` also trace every instruction
    (``-singlestep -d exec,nochain``) and count those between the markers of each update."""
    extra: list[str] = []
    log = image.elf.with_suffix(".trace")
    if count_instructions:
        extra = ["-singlestep", "-d", "exec,nochain", "-D", str(log)]
    proc = _qemu(image.elf, extra)
    text = proc.stdout + proc.stderr  # QEMU writes the semihosting console to stderr
    v_rows, s_row, l_rows = [], None, []
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0] == "V":
            v_rows.append([int(p, 16) for p in parts[1:]])
        elif parts and parts[0] == "L":
            l_rows.append([int(p, 16) for p in parts[1:]])
        elif parts and parts[0] == "S":
            s_row = [int(p, 16) for p in parts[1:]]
    if not v_rows or s_row is None or "DONE" not in text:
        raise RuntimeError(f"the image did not finish (exit {proc.returncode}):\n{text[-2000:]}")
    arr = np.array(v_rows, dtype=np.uint64)
    outs = np.array([[struct.unpack("<f", struct.pack("<I", int(w)))[0] for w in row[2:8]]
                     for row in arr], dtype=np.float32)  # fmt: skip
    run = ImageRun(proc.returncode, arr[:, 1].astype(int), outs, arr[:, 8].astype(int),
                   arr[:, 9].astype(int), s_row[0], s_row[1])  # fmt: skip
    run.lee_status = np.array([r[1] for r in l_rows], dtype=int)
    if count_instructions:
        begin, end = _marker_addresses(image.elf, image.prefix)
        table = _disassemble(image.elf)
        pat = re.compile(r"\[[0-9a-f]+/([0-9a-f]+)/[0-9a-f]+/[0-9a-f]+\]\s*(\S*)")
        counting, n, cyc, prev, nd = False, 0, 0, -1, 0
        funcs: dict[str, int] = {}
        counts: list[int] = []
        cycles: list[int] = []
        divs: list[int] = []
        by_function: list[dict[str, int]] = []

        def close(pc: int) -> int:
            # the cycles of the previous instruction, now that the next pc shows a taken branch
            if prev < 0:
                return 0
            mnem, ops, size = table.get(prev, ("?", "", 2))
            return instruction_cycles(mnem, ops, pc != prev + size)

        with log.open() as fh:
            for line in fh:
                m = pat.search(line)
                if not m:
                    continue
                pc = int(m.group(1), 16)
                if pc == begin:
                    counting, n, cyc, prev, nd, funcs = True, 0, 0, -1, 0, {}
                elif pc == end and counting:
                    cyc += close(pc)
                    counts.append(n)
                    cycles.append(cyc)
                    divs.append(nd)
                    by_function.append(funcs)
                    counting = False
                elif counting:
                    cyc += close(pc)
                    prev = pc
                    n += 1
                    nd += divisions_and_roots(table.get(pc, ("?", "", 2))[0])
                    name = m.group(2) or "?"
                    funcs[name] = funcs.get(name, 0) + 1
        log.unlink(missing_ok=True)
        nv = len(v_rows)
        run.instructions, run.cycles, run.by_function = counts[:nv], cycles[:nv], by_function[:nv]
        run.lee_instructions, run.lee_cycles = counts[nv:], cycles[nv:]
        run.divisions, run.lee_divisions = divs[:nv], divs[nv:]
    return run


@dataclass
class EmbeddedReport:
    """The figures of the issue, measured on the M4F build."""

    flash_bytes: int
    """.text + .rodata of the controller and runtime objects (no libc, no libm)"""
    static_ram_bytes: int
    """.data + .bss of the same objects"""
    stack_usage_bytes: int
    """-fstack-usage: hqsym_update_f32 + the law's flat entry and body (their frames summed)"""
    painted_stack_bytes: int
    """deepest stack of the whole test program (main + update + libm), measured by painting"""
    heap_symbols: list[str]
    double_symbols: list[str]
    instructions_typical: int
    """instructions of the median accepted update without a jump (the tick whose cycles and
    breakdown are reported, and what the ratios divide by)"""
    instructions_worst: int
    instructions_rejected: int
    n_vectors: int
    max_rel_error_vs_double: float
    bit_identical_to_host_f32: int
    ulp_max_vs_host_f32: int
    statuses_match_host: bool
    exit_code: int
    n_jumps: int
    sizes: dict[str, dict[str, int]] = field(default_factory=dict)
    breakdown_typical: dict[str, int] = field(default_factory=dict)
    """instructions per function in the median accepted update without a jump"""
    cycles_typical: int = 0
    """estimated Cortex-M4 cycles of the median accepted update (:func:`instruction_cycles`)"""
    cycles_jump: int = 0
    """estimated cycles of the worst jump tick"""
    cycles_rejected: int = 0
    """estimated cycles of the median rejected update"""
    instructions_jump: int = 0
    """instructions of the worst jump tick"""
    lee_instructions: int = 0
    """instructions of the median Lee rate step (float32, same flags), on the same vectors"""
    lee_cycles: int = 0
    """estimated cycles of the median Lee rate step"""
    divisions_typical: int = 0
    """VDIV + VSQRT executed in the median accepted update without a jump (the typical tick)"""
    divisions_worst: int = 0
    """the most VDIV + VSQRT of any accepted update"""
    lee_divisions: int = 0
    """VDIV + VSQRT of the median Lee rate step"""
    m4f_typical_vs_lee_cycles: float = 0.0
    """typical update / Lee rate step, estimated cycles"""
    m4f_typical_vs_lee: dict[str, float] = field(default_factory=dict)
    """typical update / Lee rate step, instructions: ``{"value", "target"}`` (target 1.25)"""
    m4f_jump_vs_typical: dict[str, float] = field(default_factory=dict)
    """worst jump tick / typical update, instructions (target 1.1)"""
    m4f_rejected_vs_typical: dict[str, float] = field(default_factory=dict)
    """median rejected call / typical update, instructions (target 0.2)"""
    options: dict[str, dict[str, int]] = field(default_factory=dict)
    """the same measurements for the code-generation options: ``closed_form_gradient``
    (``ad_gradient``: ``ControllerSpec(gradient="ad")``; the default takes the law's closed-form
    gradient) and ``algebraic_saturation`` (x / sqrt(1 +
    (x/K)^2) saturations with the closed-form gradient); empty for a user's design"""
    design: str = "hqsym"
    """the design measured: its prefix and hash"""
    firmware_lee: str = "skipped: not measured"
    """the firmware-flags comparison of the Crazyflie adapter with the firmware's Lee controller
    (:func:`compare_firmware_lee`): ``measured (...)``, or ``skipped: <one-line reason>`` (no
    ``$CRAZYFLIE_FIRMWARE_DIR``, a user's design); the fields below are ``None`` when skipped"""
    firmware_lee_instructions_per_tick: int | None = None
    """the firmware's Lee, its own M4F flags: instructions per computing (500 Hz) tick, median"""
    adapter_instructions_per_tick: int | None = None
    """hqsym's Crazyflie adapter (adapter + runtime + law), the firmware's M4F flags with the
    app's ``-ffp-contract=off -fno-fast-math``: instructions per computing tick, median"""
    firmware_lee_flash_bytes: int | None = None
    """flash of controller_lee.o: code + constants + initialised data + PARAM/LOG tables"""
    adapter_flash_bytes: int | None = None
    """flash of the adapter's objects (adapter, entry points, runtime, law, parameter rules)"""
    m4f_adapter_vs_firmware_lee: float | None = None
    """adapter / firmware Lee, instructions per computing tick"""
    m4f_adapter_vs_firmware_lee_target: float = 0.75
    """the target of that ratio"""
    adapter_instructions_per_tick_default_fp: int | None = None
    """the adapter built with the firmware's defaults instead (no ``-ffp-contract=off
    -fno-fast-math``): instructions per computing tick, median"""
    firmware_comparison: dict[str, Any] = field(default_factory=dict)
    """the comparison's details: ticks, spreads, flash by object, host agreement, flags"""
    adapter_cycles_per_tick: int | None = None
    """estimated cycles (:func:`instruction_cycles`) of the adapter's median computing tick, from
    the instruction trace of the comparison's first ticks"""
    firmware_lee_cycles_per_tick: int | None = None
    """the same for the firmware's Lee"""
    m4f_adapter_vs_firmware_lee_cycles: float | None = None
    """adapter / firmware Lee, estimated cycles per computing tick (the traced ticks)"""
    adapter_divisions_per_tick: int | None = None
    """VDIV + VSQRT of the adapter's median computing tick (the traced ticks)"""
    firmware_lee_divisions_per_tick: int | None = None
    """VDIV + VSQRT of the firmware Lee's median computing tick (the traced ticks)"""
    speed_targets: dict[str, dict[str, Any]] = field(default_factory=dict)
    """the speed targets of the issue "Code generation on an IR" (item 4), each ``{"value",
    "target", "met"}``: information beside the figures, not checks (:data:`SPEED_TARGETS`)"""

    def to_json(self) -> str:
        """As JSON."""
        from hqsym.bindings.jsonout import dumps

        return dumps(asdict(self))


def _section_sizes(obj: Path) -> dict[str, int]:
    out = subprocess.run(["arm-none-eabi-size", "-A", str(obj)], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    sizes = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith("."):
            for key in sizes:
                if parts[0] == f".{key}" or parts[0].startswith(f".{key}."):
                    sizes[key] += int(parts[1])
    return sizes


def _undefined(obj: Path) -> set[str]:
    out = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    return {ln.split()[-1] for ln in out.splitlines() if ln.strip()}


def _ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ia = a.astype(np.float32).view(np.int32).astype(np.int64)
    ib = b.astype(np.float32).view(np.int32).astype(np.int64)
    out: np.ndarray = np.abs(ia - ib)
    return out


def measure(
    work_dir: Path,
    design: Design | None = None,
    progress: Callable[[str], None] | None = None,
) -> EmbeddedReport:
    """Build, run and measure ``design`` (default: the paper's; it must emit float32); raises
    :class:`RuntimeError` when a tool is missing. The code-generation options (closed-form
    gradient, algebraic saturations) and the firmware-flags comparison with the firmware's Lee
    (:func:`firmware_report_fields`: skipped, in one line, without ``$CRAZYFLIE_FIRMWARE_DIR``)
    are measured beside the paper's design only."""
    from hqsym.bindings.runtime import CController
    from hqsym.bindings.step import ReferenceController

    missing = missing_tools()
    if missing:
        raise RuntimeError(f"missing cross tools: {', '.join(missing)}")
    d = design if design is not None else default_design()
    if "float32" not in d.precisions:
        where = str(d.source.path) if d.source is not None else f"design {d.prefix}"
        raise DesignError(f"{where}: emits {', '.join(d.precisions)} only; the M4F build needs "
                          "float32 (add it to the design's precisions)")  # fmt: skip
    p = d.prefix
    say = progress if progress is not None else (lambda _text: None)
    say("making the test vectors and building the M4F image")
    vectors = make_vectors(d)
    image = build_image(work_dir, vectors, gen_dir=design_dir(d), prefix=p)
    say(f"running {len(vectors)} vectors under QEMU with an instruction trace")
    run = run_image(image, count_instructions=True)
    say("the same vectors on the host (float32 C and the symbolic model)")
    # host expectations: float32 C (same code, host libm) and the symbolic double model
    prm = d.default_params()
    host = CController(prm, variant="float32", design=d)
    sym = ReferenceController(prm, spec=d.spec)
    host_out, sym_out, host_status = [], [], []
    for row in vectors.astype(float):
        op, sp, ms, dt = int(row[0]), row[1:20], row[20:30], float(row[30])
        for ctl in (host, sym):
            if op:
                ctl.reset()
                ctl.set_logic(-1.0 if op == 2 else 1.0)
        o, s = host.update(sp, ms, dt), sym.update(sp, ms, dt)
        host_status.append(int(o.status))
        host_out.append([o.T, *o.omega, o.eta1, o.h])
        sym_out.append([s.T, *s.omega, s.eta1, s.h])
    host_arr = np.array(host_out, dtype=np.float32)
    sym_arr = np.array(sym_out)
    ok = run.status == 0
    rel = np.linalg.norm(run.outputs[ok, :5] - sym_arr[ok, :5], axis=1) / np.linalg.norm(
        sym_arr[ok, :5], axis=1
    )
    ulps = _ulps(run.outputs, host_arr)
    ctl_objs = [image.objects["runtime"], image.objects["control_law"]]
    sizes = {p.stem: _section_sizes(p) for p in ctl_objs}
    undefined = set().union(*(_undefined(p) for p in ctl_objs))
    doubles = sorted(s for s in undefined if s.startswith("__aeabi_d") or s in DOUBLE_LIBM)
    heap = sorted(undefined & HEAP)
    su = image.stack_usage
    # the call chain update -> the law's flat entry -> its body (frames of inlined callees are
    # part of their caller's)
    stack = (
        su.get(f"{p}_update_f32", 0)
        + su.get(f"{p}_control_law_flat_f32", 0)
        + su.get(f"{p}_control_law_f32_flat_body", 0)
    )
    accepted = [n for n, st in zip(run.instructions, run.status, strict=True) if st == 0]
    rejected = [n for n, st in zip(run.instructions, run.status, strict=True) if st != 0]
    jumps = np.r_[0, np.diff(run.jump_count)] > 0
    median_i = _median_plain_tick(run)
    jump_ticks = [i for i, st in enumerate(run.status) if st == 0 and jumps[i]]
    rejected_i = [i for i, st in enumerate(run.status) if st != 0]
    typical = run.instructions[median_i]
    jump_n = max((run.instructions[i] for i in jump_ticks), default=0)
    jump_c = max((run.cycles[i] for i in jump_ticks), default=0)
    rej_n = int(statistics.median(run.instructions[i] for i in rejected_i)) if rejected_i else 0
    rej_c = int(statistics.median(run.cycles[i] for i in rejected_i)) if rejected_i else 0
    lee_ok = [i for i, st in enumerate(run.lee_status) if st == 0]
    lee_n = int(statistics.median(run.lee_instructions[i] for i in lee_ok))
    lee_c = int(statistics.median(run.lee_cycles[i] for i in lee_ok))
    lee_d = int(statistics.median(run.lee_divisions[i] for i in lee_ok))
    accepted_i = [i for i, st in enumerate(run.status) if st == 0]
    breakdown = dict(sorted(run.by_function[median_i].items(), key=lambda kv: -kv[1]))
    from hqsym.symbolic.controller import ControllerSpec
    from hqsym.symbolic.position_law import ALGEBRAIC, SaturatedPD

    option_specs = {
        "ad_gradient": ControllerSpec(gradient="ad"),
        "algebraic_saturation": ControllerSpec(law=SaturatedPD(ALGEBRAIC),
                                               integral_saturation=ALGEBRAIC,
                                               gradient="closed_form"),
    }  # fmt: skip
    options = ({k: _variant(work_dir / k, vectors, sp) for k, sp in option_specs.items()}
               if d.is_default else {})  # fmt: skip
    say("the adapter against the firmware's own Lee on the recorded ticks")
    fw_fields = firmware_report_fields(work_dir / "firmware", d)
    report = EmbeddedReport(
        flash_bytes=sum(s["text"] + s["rodata"] for s in sizes.values()),
        static_ram_bytes=sum(s["data"] + s["bss"] for s in sizes.values()),
        stack_usage_bytes=stack,
        painted_stack_bytes=run.stack_used,
        heap_symbols=heap,
        double_symbols=doubles,
        instructions_typical=typical,
        instructions_worst=max(accepted),
        instructions_rejected=max(rejected) if rejected else 0,
        n_vectors=len(vectors),
        max_rel_error_vs_double=float(rel.max()),
        bit_identical_to_host_f32=int(np.sum(np.all(ulps == 0, axis=1))),
        ulp_max_vs_host_f32=int(ulps.max()),
        statuses_match_host=bool(np.array_equal(run.status, np.array(host_status))),
        exit_code=run.exit_code,
        n_jumps=int(run.jump_count.max()),
        sizes=sizes,
        breakdown_typical=breakdown,
        options=options,
        design=f"{p} ({d.digest()})",
        cycles_typical=run.cycles[median_i],
        cycles_jump=jump_c,
        cycles_rejected=rej_c,
        instructions_jump=jump_n,
        lee_instructions=lee_n,
        lee_cycles=lee_c,
        divisions_typical=run.divisions[median_i],
        divisions_worst=max(run.divisions[i] for i in accepted_i),
        lee_divisions=lee_d,
        m4f_typical_vs_lee_cycles=run.cycles[median_i] / lee_c,
        m4f_typical_vs_lee={"value": typical / lee_n, "target": M4F_TARGETS["typical_vs_lee"]},
        m4f_jump_vs_typical={"value": jump_n / typical, "target": M4F_TARGETS["jump_vs_typical"]},
        m4f_rejected_vs_typical={
            "value": rej_n / typical,
            "target": M4F_TARGETS["rejected_vs_typical"],
        },
        **fw_fields,
    )
    report.speed_targets = speed_targets(report)
    return report


def speed_targets(r: EmbeddedReport) -> dict[str, dict[str, Any]]:
    """:data:`SPEED_TARGETS` with the report's figures (those measured): ``{"value", "target",
    "met"}`` each."""
    values: dict[str, float | None] = {
        "m4f_typical_vs_lee": r.m4f_typical_vs_lee.get("value"),
        "m4f_adapter_vs_firmware_lee": r.m4f_adapter_vs_firmware_lee,
        "m4f_adapter_vs_firmware_lee_cycles": r.m4f_adapter_vs_firmware_lee_cycles,
        "divisions_typical": float(r.divisions_typical),
    }
    return {k: {"value": v, "target": SPEED_TARGETS[k], "met": v <= SPEED_TARGETS[k]}
            for k, v in values.items() if v is not None}  # fmt: skip


def _median_plain_tick(run: ImageRun) -> int:
    """The index of the median accepted update without a jump (the upper one of an even count):
    "typical" everywhere in the report."""
    jumps = np.r_[0, np.diff(run.jump_count)] > 0
    plain = [i for i, st in enumerate(run.status) if st == 0 and not jumps[i]]
    return sorted(plain, key=lambda i: run.instructions[i])[len(plain) // 2]


def _variant(work_dir: Path, vectors: np.ndarray, spec: Any) -> dict[str, int]:
    """Generate the law for another ``ControllerSpec`` into ``work_dir`` and measure it too."""
    from hqsym import codegen

    gen = work_dir / "generated"
    codegen.generate(gen, spec)
    image = build_image(work_dir, vectors, gen_dir=gen)
    run = run_image(image, count_instructions=True)
    accepted = [n for n, st in zip(run.instructions, run.status, strict=True) if st == 0]
    size = _section_sizes(image.objects["control_law"])
    return {
        "instructions_typical": run.instructions[_median_plain_tick(run)],
        "instructions_worst": max(accepted),
        "control_law_flash_bytes": size["text"] + size["rodata"],
    }


# ------------------------------------------------------------------ the firmware's own Lee

LEE_SOURCES: tuple[str, ...] = (
    "src/modules/src/controller/controller_lee.c",
    "src/modules/src/power_distribution_quadrotor.c",
)
"""The firmware's Lee controller, then the firmware source of the one helper it links
(``powerDistributionGetMaxThrust``, for its attitude modes: the mixer module, in every firmware
build, so not counted in Lee's flash)."""
ADAPTER_DEFINES: tuple[str, ...] = ("-DHQSYM_FLOAT32", "-DCONFIG_CONTROLLER_OOT")
"""What the adapter's app build defines (``generated/crazyflie/app_hqsym``: the float32 runtime;
the firmware's out-of-tree controller entry points)."""
ADAPTER_FP_FLAGS: tuple[str, ...] = REQUIRED_CFLAGS
"""What the adapter's app adds to the firmware's flags for its own files (its src/Kbuild), so the
law runs as generated."""
OUR_WARNINGS: tuple[str, ...] = ("-Wall", "-Wextra", "-Werror")
"""hqsym's own C (the adapter, the replay harness, the recorder); never the firmware's sources."""
HOST_ADAPTER_FLAGS: tuple[str, ...] = ("-std=gnu11", "-O2", *OUR_WARNINGS, *REQUIRED_CFLAGS,
                                       *ADAPTER_DEFINES)  # fmt: skip
"""The host build of the adapter (as in the peers SITL, :func:`hqsym.peers.build_sitl`)."""
REPLAY_TICKS = 6000
"""Stabilizer ticks (1 kHz) recorded and replayed: 6 s of the circle, 3,000 computing ticks."""
CHECK_TICKS = 200
"""The first ticks of the replay, replayed once more under an instruction trace: its count of
every call must equal the ``-icount`` count (a trace of all 6,000 ticks logs some 24 million lines
and takes 80 s; ``-icount`` counts them all in about a second)."""
ICOUNT_SHIFT = 10
"""QEMU ``-icount shift=10``: each instruction advances the virtual clock by 2^10 ns."""
SYSTICK_HZ = 25_000_000
"""The mps2-an386's processor clock, SysTick's source: 25.6 SysTick ticks per instruction."""
FIRMWARE_LEE_TARGET = 0.75
"""Target of ``m4f_adapter_vs_firmware_lee`` (Performance, second step)."""
TICK_WORDS = 41
"""Words per recorded tick (``HQSYM_CF_TICK_WORDS``, c_runtime/tools/embedded/cf_ticks.h)."""
_RATE_DIVIDER = 2  # RATE_MAIN_LOOP / RATE_500_HZ: a tick computes when tick % 2 == 0


def _adapter_sources(gen: Path) -> dict[str, Path]:
    """The adapter's C sources: the rendered adapter and entry points, the float32 runtime."""
    cf = gen / "crazyflie"
    return {
        "hqsym_crazyflie": cf / "hqsym_crazyflie.c",
        "controller_hqsym": cf / "controller_hqsym.c",
        "runtime": gen / "hqsym_runtime.c",
        "control_law": gen / "hqsym_control_law_f32.c",
        "params_valid": gen / "hqsym_params_valid_f32.c",
    }


def _require_adapter(gen: Path) -> dict[str, Path]:
    sources = _adapter_sources(gen)
    missing = [p.name for p in sources.values() if not p.is_file()]
    if missing:
        raise firmware.FirmwareError(f"{gen} lacks {', '.join(missing)} (the Crazyflie adapter: "
                                     "hqsym generate --crazyflie)")  # fmt: skip
    return sources


@dataclass
class CfRecording:
    """Stabilizer ticks recorded on the host (``c_runtime/tools/embedded/cf_record.c``) and the host
    build's commands on them."""

    ticks: np.ndarray
    """``(n, TICK_WORDS)`` uint32: the words of cf_ticks.h, one row per 1 kHz tick"""
    adapter: np.ndarray
    """``(computing ticks, 7)`` uint32: tick, status, controlMode, the bits of thrustSi and
    torque x, y, z, of the adapter (host build, in the loop)"""
    lee: np.ndarray
    """the same for the firmware's Lee (host build, open loop on the same ticks; status 0)"""


def _controls(text: str, tag: str) -> np.ndarray:
    """The ``tag`` lines' first 7 words: tick, status, controlMode, thrustSi, torque x, y, z."""
    rows = [[int(w, 16) for w in ln.split()[1:8]] for ln in text.splitlines()
            if ln.startswith(f"{tag} ")]  # fmt: skip
    return np.array(rows, dtype=np.uint32).reshape(-1, 7)


def _floats(rows: np.ndarray) -> np.ndarray:
    """The float32 columns (thrustSi, torque x, y, z) of :class:`CfRecording`-style rows."""
    out: np.ndarray = np.ascontiguousarray(rows[:, 3:7]).view(np.float32)
    return out


def record_ticks(n_ticks: int = REPLAY_TICKS, fw: Path | None = None) -> CfRecording:
    """Build (or reuse) the host recorder and fly ``n_ticks`` of the paper's circle with the
    adapter in the loop: radius 1 m about (0, 0, 1) m at 20 deg/s, full-state setpoints
    (attitudeQuaternion, attitudeRate, velocity, acceleration, jerk), started at rest on the
    circle; the firmware's Lee runs open loop on the same ticks. Raises
    :class:`hqsym.firmware.FirmwareError` without the firmware or on a failed build."""
    base = fw if fw is not None else firmware.require_firmware_dir()
    gen, rt = source_dirs()
    emb = rt / "tools" / "embedded"
    flags = [*HOST_ADAPTER_FLAGS, *firmware.include_flags(base),
             *(f"-I{d}" for d in (gen, gen / "crazyflie", emb))]  # fmt: skip
    objects = firmware.compile_objects(LEE_SOURCES, "host", fw=base)
    objects += firmware.compile_objects(_require_adapter(gen).values(), "host", fw=base,
                                        flags=flags)  # fmt: skip
    objects += firmware.compile_objects([emb / "cf_record.c"], "host", fw=base,
                                        flags=[*flags, "-std=c99"])  # fmt: skip
    exe = firmware.link_executable("cf_record", objects, "host")
    proc = subprocess.run([str(exe), str(n_ticks)], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"the tick recorder failed (exit {proc.returncode}): {proc.stderr}")
    rows = [[int(w, 16) for w in ln.split()[1:]] for ln in proc.stdout.splitlines()
            if ln.startswith("T ")]  # fmt: skip
    ticks = np.array(rows, dtype=np.uint32).reshape(-1, TICK_WORDS)
    return CfRecording(ticks, _controls(proc.stdout, "A"), _controls(proc.stdout, "F"))


def _write_cf_ticks(path: Path, ticks: np.ndarray) -> None:
    lines = [
        "/* generated by hqsym embedded -- recorded stabilizer ticks (layout: cf_ticks.h) */",
        "#include <stdint.h>",
        f"#define HQSYM_CF_N_TICKS {len(ticks)}u",
        f"static const uint32_t hqsym_cf_ticks[{len(ticks)}][HQSYM_CF_TICK_WORDS] = {{",
    ]
    for row in ticks:
        lines.append("  {" + ", ".join(f"0x{int(w):08x}u" for w in row) + "},")
    lines.append("};")
    text = "\n".join(lines) + "\n"
    if not path.is_file() or path.read_text() != text:  # unchanged: the cached object stays
        path.write_text(text)


@dataclass
class CfImage:
    """A built replay image and the objects of each controller."""

    elf: Path
    adapter: dict[str, Path]
    """the adapter's objects by name (see :func:`_adapter_sources`)"""
    lee: dict[str, Path]
    """``controller_lee`` (empty for an adapter-only image)"""
    ticks: np.ndarray
    """the ticks it replays (:attr:`CfRecording.ticks`)"""


def build_cf_replay(
    out_dir: Path,
    ticks: np.ndarray,
    fw: Path | None = None,
    fp_flags: bool = True,
    lee: bool = True,
) -> CfImage:
    """Compile (or reuse) the replay image of ``ticks``: the adapter with the firmware's M4F
    flags, :data:`ADAPTER_DEFINES` and (``fp_flags``) :data:`ADAPTER_FP_FLAGS`; with ``lee`` the
    firmware's :data:`LEE_SOURCES` with its own flags; the harness cf_replay.c and the startup of
    the test image. Objects and the image are cached (:func:`hqsym.firmware.compile_objects`)."""
    base = fw if fw is not None else firmware.require_firmware_dir()
    gen, rt = source_dirs()
    emb = rt / "tools" / "embedded"
    sources = _require_adapter(gen)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_cf_ticks(out_dir / "hqsym_cf_ticks.h", ticks)
    m4f = firmware.firmware_flags("m4f", base)
    dirs = [f"-I{d}" for d in (gen, gen / "crazyflie")]
    adapter_flags = [*m4f, *ADAPTER_DEFINES, *(ADAPTER_FP_FLAGS if fp_flags else ()),
                     *OUR_WARNINGS, *dirs]  # fmt: skip
    harness_flags = [*m4f, "-std=c99", *OUR_WARNINGS, *ADAPTER_DEFINES, *dirs, f"-I{emb}",
                     f"-I{out_dir}", f"-DHQSYM_CF_REPLAY_LEE={int(lee)}"]  # fmt: skip
    startup_flags = [*M4_FLAGS, "-std=c99", "-O2", *OUR_WARNINGS, f"-I{emb}"]
    adapter = firmware.compile_objects(sources.values(), "m4f", fw=base, flags=adapter_flags)
    lee_objs = firmware.compile_objects(LEE_SOURCES, "m4f", fw=base) if lee else []
    harness = firmware.compile_objects([emb / "cf_replay.c"], "m4f", fw=base, flags=harness_flags)
    startup = firmware.compile_objects([emb / "startup.c"], "m4f", fw=base, flags=startup_flags)
    link = [*M4_FLAGS, "-nostartfiles", "-T", str(emb / "mps2_an386.ld"), "-Wl,--gc-sections",
            "--specs=nano.specs", "--specs=nosys.specs"]  # fmt: skip
    elf = firmware.link_executable("cf_replay", [*startup, *harness, *adapter, *lee_objs], "m4f",
                                   flags=link)  # fmt: skip
    return CfImage(elf, dict(zip(sources, adapter, strict=True)),
                   {"controller_lee": lee_objs[0]} if lee else {}, ticks)  # fmt: skip


@dataclass
class CfReplay:
    """What the replay image printed and, when counted, the instructions of each call."""

    adapter: np.ndarray
    """``(computing ticks, 7)`` uint32, as :attr:`CfRecording.adapter`"""
    lee: np.ndarray
    """the same for the firmware's Lee (empty for an adapter-only image)"""
    instructions: dict[str, list[int]] = field(default_factory=dict)
    """per controller (``adapter``, ``lee``): the instructions of each computing tick's call,
    those of the call statement between the markers (arguments, call, the controller with
    its libm and libgcc calls, return), the markers' own not counted"""
    other_ticks: dict[str, list[int]] = field(default_factory=dict)
    """per controller: the same on the other ticks (nothing to compute)"""
    breakdown: dict[str, dict[str, int]] = field(default_factory=dict)
    """per controller (traced runs only): instructions per function in its median computing
    tick"""
    cycles: dict[str, list[int]] = field(default_factory=dict)
    """per controller (traced runs only): estimated cycles of each computing tick's call
    (:func:`instruction_cycles`), less those of the empty pair of markers"""
    divisions: dict[str, list[int]] = field(default_factory=dict)
    """per controller (traced runs only): VDIV + VSQRT of each computing tick's call"""


def _marked_spans(mm: Any, begin: int, end: int) -> list[tuple[int, int]]:
    """Byte spans of a QEMU ``-singlestep -d exec,nochain`` log, one per marked call: from the
    line of ``begin``'s first instruction to that of ``end``'s (excluded)."""
    pat = re.compile(rb"\[[0-9a-f]+/(%b|%b)/" % (b"%08x" % begin, b"%08x" % end))
    spans: list[tuple[int, int]] = []
    start = -1
    for m in pat.finditer(mm):
        line = mm.rfind(b"\n", 0, m.start()) + 1
        if int(m.group(1), 16) == begin:
            start = line
        elif start >= 0:
            spans.append((start, line))
            start = -1
    return spans


def _span_count(mm: Any, span: tuple[int, int]) -> int:
    """Instructions of a call, as :func:`run_image` counts them: the trace lines after begin's,
    each one "\\nTrace " (every line ends with a newline), without parsing them."""
    n: int = mm[span[0] : span[1]].count(b"\nTrace ")
    return n


def _span_costs(mm: Any, span: tuple[int, int], table: dict[int, tuple[str, str, int]],
                end: int) -> tuple[int, int]:  # fmt: skip
    """Estimated cycles and VDIV + VSQRT of a span's instructions (after begin's line), as
    :func:`run_image` weighs them: each instruction closed by the next pc (``end``'s after the
    last)."""
    pat = re.compile(r"\[[0-9a-f]+/([0-9a-f]+)/")
    pcs = [int(m.group(1), 16) for line in
           mm[span[0] : span[1]].decode("ascii", "replace").splitlines()[1:]
           if (m := pat.search(line))]  # fmt: skip
    cycles = divs = 0
    for pc, nxt in zip(pcs, [*pcs[1:], end], strict=True):
        mnem, ops, size = table.get(pc, ("?", "", 2))
        cycles += instruction_cycles(mnem, ops, nxt != pc + size)
        divs += divisions_and_roots(mnem)
    return cycles, divs


def _span_functions(mm: Any, span: tuple[int, int]) -> dict[str, int]:
    """Instructions per function symbol in a span (after begin's line), most first."""
    pat = re.compile(r"\[[0-9a-f]+/[0-9a-f]+/[0-9a-f]+/[0-9a-f]+\]\s*(\S*)")
    funcs: dict[str, int] = {}
    lines = mm[span[0] : span[1]].decode("ascii", "replace").splitlines()[1:]
    for line in lines:
        m = pat.search(line)
        if m:
            funcs[m.group(1) or "?"] = funcs.get(m.group(1) or "?", 0) + 1
    return dict(sorted(funcs.items(), key=lambda kv: -kv[1]))


def _split(image: CfImage, counts: list[int], run: CfReplay) -> None:
    """Split one count per call (the adapter's calls, then Lee's) by controller and tick."""
    names = ["adapter", "lee"] if image.lee else ["adapter"]
    n = len(image.ticks)
    if len(counts) != n * len(names):
        raise RuntimeError(f"the replay counted {len(counts)} calls, expected {n * len(names)}")
    computing = image.ticks[:, 0] % _RATE_DIVIDER == 0
    for k, name in enumerate(names):
        mine = counts[k * n : (k + 1) * n]
        run.instructions[name] = [c for c, comp in zip(mine, computing, strict=True) if comp]
        run.other_ticks[name] = [c for c, comp in zip(mine, computing, strict=True) if not comp]


def run_cf_replay(
    image: CfImage, count: str | None = "icount", trace_dir: Path | None = None
) -> CfReplay:
    """Run the replay image under QEMU and, with ``count``, count the instructions of each call:
    ``"icount"`` under ``-icount shift=ICOUNT_SHIFT`` from the SysTick reads of the markers (the
    harness prints them), ``"trace"`` from an instruction trace (``-singlestep -d exec,nochain``,
    the log in ``trace_dir`` while it is read), as :func:`run_image` counts, and the functions of
    each controller's median computing tick. Both count a call less the empty pair of markers."""
    import mmap

    if count not in (None, "icount", "trace"):
        raise ValueError(f"count {count!r}: None, 'icount' or 'trace'")
    log = (trace_dir if trace_dir is not None else image.elf.parent) / f"{image.elf.name}.trace"
    extra = {None: [], "icount": ["-icount", f"shift={ICOUNT_SHIFT}"],
             "trace": ["-singlestep", "-d", "exec,nochain", "-D", str(log)]}[count]  # fmt: skip
    proc = _qemu(image.elf, extra)
    text = proc.stdout + proc.stderr
    if "DONE" not in text or proc.returncode != 0:
        log.unlink(missing_ok=True)
        raise RuntimeError(f"the replay image did not finish (exit {proc.returncode}):\n"
                           f"{text[-2000:]}")  # fmt: skip
    run = CfReplay(_controls(text, "A"), _controls(text, "F"))
    if count == "icount":
        # the lines come in call order (E, then one A or a per tick, then one F or f per tick),
        # the SysTick delta last on each
        per_insn = (1 << ICOUNT_SHIFT) * SYSTICK_HZ / 1e9
        deltas = [round(int(ln.split()[-1], 16) / per_insn) for ln in text.splitlines()
                  if ln[:2] in ("E ", "A ", "a ", "F ", "f ")]  # fmt: skip
        _split(image, [d - deltas[0] for d in deltas[1:]], run)
    elif count == "trace":
        try:
            begin, end = _marker_addresses(image.elf, "hqsym")
            with log.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                spans = _marked_spans(mm, begin, end)
                counts = [_span_count(mm, s) for s in spans]
                _split(image, [c - counts[0] for c in counts[1:]], run)
                n = len(image.ticks)
                for k, name in enumerate(run.instructions):
                    comp = [i for i in range(n) if image.ticks[i, 0] % _RATE_DIVIDER == 0]
                    median_i = sorted(comp, key=lambda i: counts[1 + k * n + i])[len(comp) // 2]
                    run.breakdown[name] = _span_functions(mm, spans[1 + k * n + median_i])
                table = _disassemble(image.elf)
                costs = [_span_costs(mm, s, table, end) for s in spans]
                for k, name in enumerate(list(run.instructions)):
                    comp = [i for i in range(n) if image.ticks[i, 0] % _RATE_DIVIDER == 0]
                    run.cycles[name] = [costs[1 + k * n + i][0] - costs[0][0] for i in comp]
                    run.divisions[name] = [costs[1 + k * n + i][1] - costs[0][1] for i in comp]
        finally:
            log.unlink(missing_ok=True)
    return run


def _flash(obj: Path) -> dict[str, int]:
    """Bytes an object puts in flash, by kind: ``code`` (.text), ``constants`` (.rodata),
    ``data`` (.data, its load image) and ``param_log`` (the firmware's PARAM and LOG tables,
    .param.* and .log.*, kept in flash by its linker script); ``bss`` beside them (RAM only)."""
    out = subprocess.run(["arm-none-eabi-size", "-A", str(obj)], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    kinds = {"text": "code", "rodata": "constants", "data": "data", "param": "param_log",
             "log": "param_log", "bss": "bss"}  # fmt: skip
    sizes = dict.fromkeys(("code", "constants", "data", "param_log", "bss"), 0)
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            kind = kinds.get(parts[0].split(".")[1])
            if kind is not None:
                sizes[kind] += int(parts[1])
    sizes["flash"] = sizes["code"] + sizes["constants"] + sizes["data"] + sizes["param_log"]
    return sizes


def _code(objects: list[Path]) -> str:
    """The disassembly of ``objects`` (what their code is, without the file names)."""
    parts = []
    for obj in objects:
        out = subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True,
                             text=True, check=True).stdout  # fmt: skip
        parts.append("\n".join(ln for ln in out.splitlines() if "file format" not in ln))
    return "\n".join(parts)


def _median(values: list[int]) -> int:
    return int(statistics.median(values))


@dataclass
class FirmwareLeeComparison:
    """:func:`compare_firmware_lee`'s figures and the outputs behind them."""

    figures: dict[str, Any]
    """the report fields (see :class:`EmbeddedReport`, ``firmware_lee_*`` and ``adapter_*``)"""
    details: dict[str, Any]
    """:attr:`EmbeddedReport.firmware_comparison`"""
    recording: CfRecording
    replay: CfReplay
    """the full replay (every recorded tick; not counted)"""


def compare_firmware_lee(
    work_dir: Path,
    fw: Path | None = None,
    n_ticks: int = REPLAY_TICKS,
    check_ticks: int = CHECK_TICKS,
) -> FirmwareLeeComparison:
    """The Crazyflie adapter against the firmware's own Lee controller, both with the firmware's
    M4F flags, on the same QEMU image setup: records ``n_ticks`` stabilizer ticks on the host
    (:func:`record_ticks`), replays them all on the M4F, each controller from its init (outputs
    against the host build, instructions of every call under ``-icount``), the adapter once more
    built with the firmware's defaults (no :data:`ADAPTER_FP_FLAGS`), and the first
    ``check_ticks`` under an instruction trace, whose count of every call must equal
    ``-icount``'s (:class:`RuntimeError` if not). Raises :class:`hqsym.firmware.FirmwareError`
    (one line) when the firmware or the rendered adapter is missing."""
    base = fw if fw is not None else firmware.require_firmware_dir()
    _require_adapter(source_dirs()[0])
    check_ticks = min(check_ticks, n_ticks)
    rec = record_ticks(n_ticks, base)
    full = build_cf_replay(work_dir / "replay", rec.ticks, base)
    replay = run_cf_replay(full, "icount")
    plain = build_cf_replay(work_dir / "replay", rec.ticks, base, fp_flags=False, lee=False)
    plain_run = run_cf_replay(plain, "icount")
    check = build_cf_replay(work_dir / "check", rec.ticks[:check_ticks], base)
    traced = run_cf_replay(check, "trace", trace_dir=work_dir)
    counted = run_cf_replay(check, "icount")
    if traced.instructions != counted.instructions or traced.other_ticks != counted.other_ticks:
        bad = sum(
            a != b
            for k in traced.instructions
            for a, b in zip(traced.instructions[k], counted.instructions[k], strict=True)
        )
        raise RuntimeError(f"QEMU -icount and the instruction trace disagree on {bad} of the "
                           f"first {check_ticks} ticks' calls")  # fmt: skip
    if counted.instructions != {k: v[: len(counted.instructions[k])]
                                for k, v in replay.instructions.items()}:  # fmt: skip
        raise RuntimeError("the replay of the first ticks counts other instructions than the "
                           "full replay")  # fmt: skip
    ad, lee = replay.instructions["adapter"], replay.instructions["lee"]
    ad_plain = plain_run.instructions["adapter"]
    ad_other, lee_other = replay.other_ticks["adapter"], replay.other_ticks["lee"]
    ad_n, lee_n, plain_n = _median(ad), _median(lee), _median(ad_plain)
    ad_flash = {k: _flash(p) for k, p in full.adapter.items()}
    lee_flash = {k: _flash(p) for k, p in full.lee.items()}
    if replay.adapter.shape != rec.adapter.shape or replay.lee.shape != rec.lee.shape:
        raise RuntimeError(f"the replay printed {len(replay.adapter)} / {len(replay.lee)} "
                           f"commands, the host {len(rec.adapter)} / {len(rec.lee)}")  # fmt: skip
    # the M4F against the host build on every computing tick
    host_ad, m4_ad = _floats(rec.adapter), _floats(replay.adapter)
    host_lee, m4_lee = _floats(rec.lee), _floats(replay.lee)
    same_rows = np.all(rec.adapter == replay.adapter, axis=1)
    scale = np.maximum(np.abs(host_ad).max(axis=0), np.finfo(np.float32).tiny)
    same_code = _code(list(full.adapter.values())) == _code(list(plain.adapter.values()))
    figures: dict[str, Any] = {
        "firmware_lee": f"measured (firmware {firmware.firmware_commit(base) or 'unknown'}, "
        f"{n_ticks} ticks)",
        "firmware_lee_instructions_per_tick": lee_n,
        "adapter_instructions_per_tick": ad_n,
        "firmware_lee_flash_bytes": sum(s["flash"] for s in lee_flash.values()),
        "adapter_flash_bytes": sum(s["flash"] for s in ad_flash.values()),
        "m4f_adapter_vs_firmware_lee": ad_n / lee_n,
        "m4f_adapter_vs_firmware_lee_target": FIRMWARE_LEE_TARGET,
        "adapter_instructions_per_tick_default_fp": plain_n,
        "adapter_cycles_per_tick": _median(traced.cycles["adapter"]),
        "firmware_lee_cycles_per_tick": _median(traced.cycles["lee"]),
        "m4f_adapter_vs_firmware_lee_cycles": _median(traced.cycles["adapter"])
        / _median(traced.cycles["lee"]),
        "adapter_divisions_per_tick": _median(traced.divisions["adapter"]),
        "firmware_lee_divisions_per_tick": _median(traced.divisions["lee"]),
    }
    details: dict[str, Any] = {
        "firmware_dir": str(base),
        "firmware_commit": firmware.firmware_commit(base),
        "scenario": "circle r = 1 m about (0, 0, 1) m at 20 deg/s, yaw = phase, full-state "
        "setpoints; adapter in the loop on the host (cf_record.c), from rest on the circle",
        "ticks_replayed": int(n_ticks),
        "computing_ticks_replayed": len(rec.adapter),
        "computing_ticks_counted": len(ad),
        "counting": f"QEMU -icount shift={ICOUNT_SHIFT} (the SysTick reads of the markers), "
        f"equal call by call to the instruction trace over the first {check_ticks} ticks",
        "flags_firmware": list(firmware.M4F_FLAGS),
        "flags_adapter_extra": [*ADAPTER_DEFINES, *ADAPTER_FP_FLAGS],
        "adapter_instructions_min_max": [min(ad), max(ad)],
        "firmware_lee_instructions_min_max": [min(lee), max(lee)],
        "adapter_instructions_other_ticks": _median(ad_other) if ad_other else 0,
        "firmware_lee_instructions_other_ticks": _median(lee_other) if lee_other else 0,
        "adapter_breakdown": dict(list(traced.breakdown["adapter"].items())[:8]),
        "firmware_lee_breakdown": dict(list(traced.breakdown["lee"].items())[:8]),
        "adapter_flash_by_object": ad_flash,
        "firmware_lee_flash_by_object": lee_flash,
        "default_fp_same_code": same_code,
        "default_fp_cost": ad_n - plain_n,
        "default_fp_ticks_bit_identical_to_host": int(np.sum(np.all(
            plain_run.adapter == rec.adapter, axis=1))),
        "default_fp_ticks_compared": len(plain_run.adapter),
        "adapter_ticks_bit_identical_to_host": int(np.sum(same_rows)),
        "adapter_max_abs_diff_vs_host": np.abs(m4_ad - host_ad).max(axis=0).tolist(),
        "adapter_max_diff_vs_host_over_scale": float((np.abs(m4_ad - host_ad) / scale).max()),
        "adapter_status_and_mode_match_host": bool(np.array_equal(rec.adapter[:, :3],
                                                                  replay.adapter[:, :3])),
        "firmware_lee_max_rel_diff_vs_host": float(np.abs(m4_lee - host_lee).max()
                                                   / np.abs(host_lee).max()),
        "outputs_finite": bool(np.isfinite(m4_ad).all() and np.isfinite(m4_lee).all()),
    }  # fmt: skip
    return FirmwareLeeComparison(figures, details, rec, replay)


def firmware_report_fields(work_dir: Path, design: Design | None = None) -> dict[str, Any]:
    """The :class:`EmbeddedReport` fields of :func:`compare_firmware_lee` for ``design``, or
    ``{"firmware_lee": "skipped: <reason>"}`` when the firmware (``$CRAZYFLIE_FIRMWARE_DIR``) or
    the rendered adapter is missing, or for a user's design (the adapter in generated/crazyflie
    is the paper's)."""
    d = design if design is not None else default_design()
    if not d.is_default:
        return {"firmware_lee": "skipped: the Crazyflie adapter (generated/crazyflie) is the "
                "paper's design; measured without --design"}  # fmt: skip
    try:
        cmp = compare_firmware_lee(work_dir)
    except firmware.FirmwareError as exc:
        return {"firmware_lee": f"skipped: {str(exc).splitlines()[0]}"}
    return {**cmp.figures, "firmware_comparison": cmp.details}


@dataclass(frozen=True)
class Target:
    """One of the report's targets: a check (``hqsym embedded`` exits 1 when one is missed)."""

    name: str
    """the figure, as the table names it"""
    measured: float
    target: float
    """the bound: ``measured <= target`` meets it"""

    @property
    def met(self) -> bool:
        """Whether the figure is within its target."""
        return self.measured <= self.target


def targets(r: EmbeddedReport) -> list[Target]:
    """Every target of the report, for any design: the M4F budgets (flash, stack, instructions,
    the float32 error bound), the ratios of :data:`M4F_TARGETS` and, when it was measured, the
    adapter against the firmware's Lee (:data:`FIRMWARE_LEE_TARGET`). Instruction counts under
    QEMU are deterministic, so a target is a check, not a timing."""
    out = [
        Target("flash (.text + .rodata), controller + runtime", r.flash_bytes, 24 * 1024),
        Target("stack, -fstack-usage", r.stack_usage_bytes, 1024),
        Target("heap symbols", len(r.heap_symbols), 0),
        Target("double-precision symbols", len(r.double_symbols), 0),
        Target("instructions per update, typical", r.instructions_typical, 5000),
        Target("instructions per update, worst accepted", r.instructions_worst, 5000),
        Target("float32 vs double, max normwise rel. error", r.max_rel_error_vs_double, 1e-5),
        Target("statuses different from the host", 0 if r.statuses_match_host else 1, 0),
    ]
    for key in ("typical_vs_lee", "jump_vs_typical", "rejected_vs_typical"):
        ratio = getattr(r, f"m4f_{key}")
        if ratio:
            out.append(Target(f"m4f_{key}", float(ratio["value"]), float(ratio["target"])))
    for name, o in r.options.items():
        for k in ("instructions_typical", "instructions_worst"):
            if o.get(k) is not None:
                out.append(Target(f"{name}: {k}", float(o[k]), 5000))
    if r.m4f_adapter_vs_firmware_lee is not None:
        out.append(Target("m4f_adapter_vs_firmware_lee", r.m4f_adapter_vs_firmware_lee,
                          r.m4f_adapter_vs_firmware_lee_target))  # fmt: skip
    return out


def missed_targets(r: EmbeddedReport) -> list[Target]:
    """The targets the report misses (``hqsym embedded`` exits 1 when there is one)."""
    return [t for t in targets(r) if not t.met]


def format_report(r: EmbeddedReport) -> str:
    """A markdown table of the figures, each target beside its figure with whether it is met
    (:func:`targets`)."""
    kb = 1024
    top = ", ".join(f"{k} {v}" for k, v in list(r.breakdown_typical.items())[:6])

    checked = targets(r)
    met = {t.name: t.met for t in checked}

    def m(name: str) -> str:
        """The table's ``met`` cell of the target ``name``."""
        return "yes" if met[name] else "**MISSED**"

    rows = [
        ("flash (.text + .rodata), controller + runtime, no libc/libm",
         f"{r.flash_bytes} B ({r.flash_bytes / kb:.1f} KiB)", "<= 24 KB",
         m("flash (.text + .rodata), controller + runtime")),
        ("static RAM (.data + .bss) of those objects", f"{r.static_ram_bytes} B", "-", "-"),
        ("stack, -fstack-usage (hqsym_update + generated law)", f"{r.stack_usage_bytes} B",
         "<= 1 KB", m("stack, -fstack-usage")),
        ("stack, painted (whole test program incl. libm)", f"{r.painted_stack_bytes} B", "-",
         "-"),
        ("heap symbols (malloc, free, _sbrk, ...)", ", ".join(r.heap_symbols) or "none",
         "none", m("heap symbols")),
        ("double-precision symbols (__aeabi_d*, double libm)",
         ", ".join(r.double_symbols) or "none", "none", m("double-precision symbols")),
        ("instructions per update, typical (median)", str(r.instructions_typical), "<= 5,000",
         m("instructions per update, typical")),
        ("instructions per update, worst accepted (a jump tick: still one law evaluation)",
         str(r.instructions_worst), "<= 5,000", m("instructions per update, worst accepted")),
        ("instructions per rejected update (worst)", str(r.instructions_rejected), "-", "-"),
        ("estimated cycles: typical / jump tick / rejected (median)",
         f"{r.cycles_typical} / {r.cycles_jump} / {r.cycles_rejected}", "-", "-"),
        ("Lee rate step, float32, same target and flags: instructions / est. cycles",
         f"{r.lee_instructions} / {r.lee_cycles}", "-", "-"),
        ("VDIV + VSQRT per update: typical / worst accepted; Lee rate step",
         f"{r.divisions_typical} / {r.divisions_worst}; {r.lee_divisions}",
         f"typical <= {SPEED_TARGETS['divisions_typical']:g} (issue, information)",
         _speed_met(r, "divisions_typical")),
        ("typical update / Lee rate step, estimated cycles", f"{r.m4f_typical_vs_lee_cycles:.2f}",
         "-", "-"),
        ("m4f_typical_vs_lee (instructions)", f"{r.m4f_typical_vs_lee['value']:.2f}",
         f"<= {r.m4f_typical_vs_lee['target']}", m("m4f_typical_vs_lee")),
        ("m4f_typical_vs_lee against the issue's speed target (information)",
         f"{r.m4f_typical_vs_lee['value']:.2f}",
         f"<= {SPEED_TARGETS['m4f_typical_vs_lee']:g}", _speed_met(r, "m4f_typical_vs_lee")),
        ("m4f_jump_vs_typical (instructions)", f"{r.m4f_jump_vs_typical['value']:.2f}",
         f"<= {r.m4f_jump_vs_typical['target']}", m("m4f_jump_vs_typical")),
        ("m4f_rejected_vs_typical (instructions)", f"{r.m4f_rejected_vs_typical['value']:.2f}",
         f"<= {r.m4f_rejected_vs_typical['target']}", m("m4f_rejected_vs_typical")),
        ("M4F float32 vs double symbolic model, max normwise rel. error",
         f"{r.max_rel_error_vs_double:.2e}", "<= 1e-5 (the derived bound)",
         m("float32 vs double, max normwise rel. error")),
        ("vectors bit-identical to the host float32 build",
         f"{r.bit_identical_to_host_f32} / {r.n_vectors} (max {r.ulp_max_vs_host_f32} ulp: "
         "newlib vs glibc libm)", "-", "-"),
        ("statuses identical to the host", "yes" if r.statuses_match_host else "NO", "yes",
         m("statuses different from the host")),
    ]  # fmt: skip
    for name, label in (("ad_gradient", "AD gradient option (the default is the closed form)"),
                        ("algebraic_saturation", "algebraic saturation option")):  # fmt: skip
        if name not in r.options:
            continue
        o = r.options[name]
        ok = all(t.met for t in checked if t.name.startswith(f"{name}: "))
        rows.append((f"{label}: instructions typical / worst",
                     f"{o.get('instructions_typical')} / {o.get('instructions_worst')}",
                     "<= 5,000", "yes" if ok else "**MISSED**"))  # fmt: skip
        rows.append((f"{label}: generated law flash", f"{o.get('control_law_flash_bytes')} B",
                     "-", "-"))  # fmt: skip
    idle = 100.0 * (1 - r.cycles_jump * 500 / 168e6)
    lines = [
        "| figure | measured | target | met |",
        "|---|---|---|---|",
        *[f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows],
        "",
        _targets_line(r),
        "",
        f"Where the typical update spends its instructions: {top}.",
        f"Cycles are an estimate: each executed instruction weighted by its Cortex-M4 cycle count "
        f"(VDIV/VSQRT 14, loads 2, taken branches 3, ...; no wait states). At 500 Hz on the "
        f"Crazyflie's 168 MHz STM32F405 the worst jump tick, {r.cycles_jump} cycles = "
        f"{r.cycles_jump / 168:.1f} us, leaves the core {idle:.1f} % idle. {r.n_vectors} vectors, "
        f"{r.n_jumps} jump(s), QEMU exit status {r.exit_code}. Design {r.design}.",
        "",
        *_format_firmware_lee(r),
    ]
    return "\n".join(lines)


def _speed_met(r: EmbeddedReport, name: str) -> str:
    """The ``met`` cell of a speed target (information, not a check): ``yes``, ``no`` or ``-``
    when not measured."""
    t = r.speed_targets.get(name)
    return "-" if t is None else ("yes" if t["met"] else "no")


def _speed_cell(r: EmbeddedReport, name: str) -> str:
    """``value (target <= t: met|not met)`` of a speed target, or ``-`` when not measured."""
    t = r.speed_targets.get(name)
    if t is None:
        return "-"
    return f"{t['value']:.2f} (target <= {t['target']:g}: {'met' if t['met'] else 'not met'})"


def _targets_line(r: EmbeddedReport) -> str:
    """The sentence under the table: the targets are checks, and which are missed."""
    missed = missed_targets(r)
    every = len(targets(r))
    if not missed:
        return (f"Every target is met ({every} of {every}); the targets are checks: "
                "`hqsym embedded` exits 1 when one is missed, for any design.")  # fmt: skip
    names = ", ".join(f"{t.name} {t.measured:.4g} > {t.target:g}" for t in missed)
    return (f"**{len(missed)} of {every} targets missed**: {names}; `hqsym embedded` exits 1 "
            "(the targets are checks, for any design).")  # fmt: skip


def _flash_text(by_object: dict[str, dict[str, int]]) -> str:
    total = {k: sum(s[k] for s in by_object.values())
             for k in ("flash", "code", "constants", "data", "param_log")}  # fmt: skip
    return (f"{total['flash']} B (code {total['code']}, constants {total['constants']}, data "
            f"{total['data']}, PARAM/LOG tables {total['param_log']})")  # fmt: skip


def _format_firmware_lee(r: EmbeddedReport) -> list[str]:
    """The firmware-flags comparison: a table, or the one line that says why it was skipped."""
    title = "Crazyflie adapter vs the firmware's own Lee controller, firmware M4F flags"
    if r.firmware_lee.startswith("skipped") or r.adapter_instructions_per_tick is None:
        return [f"{title}: {r.firmware_lee}.", ""]
    c = r.firmware_comparison
    ad_lo, ad_hi = c["adapter_instructions_min_max"]
    lee_lo, lee_hi = c["firmware_lee_instructions_min_max"]
    plain = r.adapter_instructions_per_tick_default_fp
    cost = c["default_fp_cost"]
    same = ("the same code" if c["default_fp_same_code"] else
            f"{cost:+d} instructions for the flags; outputs bit-identical to the host on "
            f"{c['default_fp_ticks_bit_identical_to_host']} / {c['default_fp_ticks_compared']} "
            "ticks without them")  # fmt: skip
    ratio, target = r.m4f_adapter_vs_firmware_lee, r.m4f_adapter_vs_firmware_lee_target
    rows = [
        ("instructions per computing tick (500 Hz), median (min-max)",
         f"{r.adapter_instructions_per_tick} ({ad_lo}-{ad_hi})",
         f"{r.firmware_lee_instructions_per_tick} ({lee_lo}-{lee_hi})"),
        ("instructions on the other ticks (median)",
         str(c["adapter_instructions_other_ticks"]),
         str(c["firmware_lee_instructions_other_ticks"])),
        ("flash of its own objects (libc, libm, libgcc not counted)",
         _flash_text(c["adapter_flash_by_object"]), _flash_text(c["firmware_lee_flash_by_object"])),
        ("m4f_adapter_vs_firmware_lee (instructions per computing tick)",
         (f"{ratio:.2f} (target <= {target}: "
          f"{'met' if ratio <= target else '**MISSED**'})") if ratio is not None else "-",
         "-"),
        ("m4f_adapter_vs_firmware_lee against the issue's speed target (information)",
         _speed_cell(r, "m4f_adapter_vs_firmware_lee"), "-"),
        ("estimated cycles per computing tick, median of the traced ticks",
         str(r.adapter_cycles_per_tick), str(r.firmware_lee_cycles_per_tick)),
        ("adapter / firmware Lee, estimated cycles (information)",
         _speed_cell(r, "m4f_adapter_vs_firmware_lee_cycles"), "-"),
        ("VDIV + VSQRT per computing tick, median of the traced ticks",
         str(r.adapter_divisions_per_tick), str(r.firmware_lee_divisions_per_tick)),
        ("adapter without -ffp-contract=off -fno-fast-math (the firmware's defaults)",
         f"{plain} ({same})", "-"),
        ("replay outputs on the M4F vs the host build, computing ticks",
         f"{c['adapter_ticks_bit_identical_to_host']} / {c['computing_ticks_replayed']} "
         f"bit-identical (max diff {c['adapter_max_diff_vs_host_over_scale']:.1e} of full scale)",
         f"max rel. diff {c['firmware_lee_max_rel_diff_vs_host']:.1e} (FMA contraction, "
         "newlib's libm)"),
    ]  # fmt: skip
    return [
        f"{title} (`{' '.join(c['flags_firmware'])}`; the adapter adds "
        f"`{' '.join(c['flags_adapter_extra'])}`), fed the same recorded stabilizer ticks:",
        "",
        "| figure | hqsym adapter | firmware Lee |",
        "|---|---|---|",
        *[f"| {a} | {b} | {e} |" for a, b, e in rows],
        "",
        f"{r.firmware_lee}. Ticks: {c['scenario']}; both controllers called on every 1 kHz tick "
        "as the stabilizer calls them, computing on RATE_DO_EXECUTE(RATE_500_HZ, tick); "
        f"instructions of the call (the markers' own not counted) on all "
        f"{c['computing_ticks_counted']} computing ticks of each, by {c['counting']}. The "
        "adapter's flash is the adapter, its entry points with the PARAM/LOG groups, the runtime, "
        "the law and its parameter rules; Lee's is controller_lee.o.",
        "Where the median computing tick of those traced spends its instructions: adapter "
        + ", ".join(f"{k} {v}" for k, v in list(c["adapter_breakdown"].items())[:6])
        + "; Lee "
        + ", ".join(f"{k} {v}" for k, v in list(c["firmware_lee_breakdown"].items())[:6])
        + ".",
        "",
    ]


_TITLES = {
    "embedded": "Cortex-M4F (QEMU mps2-an386, `hqsym embedded`)",
    "host": "Host (x86-64, `hqsym bench`)",
}


def update_benchmarks_doc(path: Path, table: str, section: str = "embedded") -> None:
    """Replace (or append) one generated section (``embedded`` or ``host``) of ``path``."""
    begin, end = f"<!-- hqsym {section}: begin -->", f"<!-- hqsym {section}: end -->"
    body = f"{begin}\n{table}{end}\n"
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    if begin in text and end in text:
        pre, rest = text.split(begin, 1)
        text = pre + body + "\n" + rest.split(end, 1)[1].lstrip("\n")
    else:
        text = text.rstrip("\n") + f"\n\n## {_TITLES[section]}\n\n" + body
    tableio.write_atomic(path, text)

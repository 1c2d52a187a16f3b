"""The float32 runtime on an emulated Cortex-M4F (QEMU mps2-an386), issue 5.

Skipped, with the reason shown, only when the cross tools are absent (``.ci/run`` installs them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hqsym import embedded
from hqsym.runtime import CController
from hqsym.step import ReferenceController, Status

missing = embedded.missing_tools()
pytestmark = pytest.mark.skipif(bool(missing), reason=f"missing {', '.join(missing)}")
U32 = 2.0**-24


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> embedded.EmbeddedReport:
    return embedded.measure(tmp_path_factory.mktemp("m4"))


def test_image_runs_and_matches_the_host(tmp_path: Path) -> None:
    vectors = embedded.make_vectors()
    assert 200 <= len(vectors) <= 400
    image = embedded.build_image(tmp_path, vectors)
    run = embedded.run_image(image)
    assert run.exit_code == 0
    host, sym = CController(variant="float32"), ReferenceController()
    statuses = set()
    for i, row in enumerate(vectors.astype(float)):
        op, sp, ms, dt = int(row[0]), row[1:20], row[20:30], float(row[30])
        for ctl in (host, sym):
            if op:
                ctl.reset()
                ctl.set_logic(-1.0 if op == 2 else 1.0)
        h, s = host.update(sp, ms, dt), sym.update(sp, ms, dt)
        assert run.status[i] == int(h.status) == int(s.status), i
        statuses.add(Status(run.status[i]))
        m4 = run.outputs[i].astype(float)
        hf = np.array([h.T, *h.omega, h.eta1, h.h])
        # same code, same float32 arithmetic: only libm (newlib vs glibc) may differ by ulps
        assert np.all(np.abs(m4 - hf) <= 16 * U32 * (1 + np.abs(hf))), i
        if s.status == Status.OK:
            ref = np.array([s.T, *s.omega, s.eta1])
            # the float32 bound of docs/runtime.md, evaluated where it is largest (1e-5)
            assert np.linalg.norm(m4[:5] - ref) <= 1e-5 * np.linalg.norm(ref), i
        assert run.outputs[i, 5] == h.h and run.jump_count[i] == h.jump_count
    assert Status.OK in statuses and len(statuses) >= 5  # rejected inputs are exercised
    assert run.jump_count.max() >= 1  # and at least one jump


def test_sizes_symbols_and_stack(report: embedded.EmbeddedReport) -> None:
    assert report.double_symbols == []
    assert report.heap_symbols == []
    assert report.static_ram_bytes == 0
    assert report.flash_bytes <= 24 * 1024
    assert report.stack_usage_bytes <= 1024
    assert report.statuses_match_host and report.exit_code == 0
    assert report.bit_identical_to_host_f32 >= 0.9 * report.n_vectors
    # instruction counts are measured and reported (benchmarks, not pass/fail)
    assert (
        report.instructions_typical > 0 and report.instructions_worst >= report.instructions_typical
    )
    table = embedded.format_report(report)
    assert "instructions per update" in table and str(report.instructions_typical) in table


def test_lee_on_the_m4f_and_the_ratio_fields(report: embedded.EmbeddedReport) -> None:
    """The Lee rate step runs float32 in the same image; the ratio fields are present, computed
    from the measured counts, and carry their targets (benchmarks: not asserted to be met)."""
    r = report
    assert r.lee_instructions > 0 and r.lee_cycles >= r.lee_instructions
    assert r.cycles_typical >= r.instructions_typical and r.cycles_jump >= r.instructions_jump
    assert r.instructions_jump >= r.instructions_typical
    for name, value, target in (
        ("m4f_typical_vs_lee", r.instructions_typical / r.lee_instructions, 1.6),
        ("m4f_jump_vs_typical", r.instructions_jump / r.instructions_typical, 1.15),
        ("m4f_rejected_vs_typical", None, 0.3),
    ):
        field = getattr(r, name)
        assert set(field) == {"value", "target"} and field["target"] == target
        if value is not None:
            assert field["value"] == pytest.approx(value)
        assert 0 < field["value"] < 10 and name in embedded.format_report(r)
    data = __import__("json").loads(r.to_json())
    assert data["m4f_typical_vs_lee"]["target"] == 1.6


@pytest.mark.parametrize(
    ("mnemonic", "operands", "taken", "cycles"),
    [
        ("vdiv.f32", "s0, s1, s2", False, 14),
        ("vsqrt.f32", "s0, s0", False, 14),
        ("ldr", "r3, [r0, #0]", False, 2),
        ("ldr.w", "pc, [sp], #4", False, 4),
        ("str", "r3, [r0, #4]", False, 1),
        ("push", "{r4, r5, r6, lr}", False, 5),
        ("pop", "{r4, r5, pc}", False, 6),
        ("vpush", "{d8-d9}", False, 5),
        ("vldr", "s15, [r3, #8]", False, 2),
        ("vmul.f32", "s0, s1, s2", False, 1),
        ("vfma.f32", "s0, s1, s2", False, 3),
        ("beq.n", "6a0", True, 3),
        ("beq.n", "6a0", False, 1),
        ("bl", "1234 <f>", False, 3),
        ("bic", "r0, r1", False, 1),
        ("adds", "r0, #1", False, 1),
    ],
)
def test_cycle_weights(mnemonic: str, operands: str, taken: bool, cycles: int) -> None:
    """The weights of the Cortex-M4 TRM's instruction timings (section 3.3), P = 2."""
    assert embedded.instruction_cycles(mnemonic, operands, taken) == cycles


@pytest.mark.skipif(__import__("shutil").which("cmake") is None, reason="no cmake")
def test_toolchain_file_one_line_build(tmp_path: Path) -> None:
    import subprocess

    root = Path(__file__).resolve().parents[1]
    tc = root / "c_runtime" / "embedded" / "arm-none-eabi.cmake"
    cmd = ["cmake", "-S", str(root / "c_runtime"), "-B", str(tmp_path),
           f"-DCMAKE_TOOLCHAIN_FILE={tc}"]  # fmt: skip
    cfg = subprocess.run(cmd, capture_output=True, text=True)
    assert cfg.returncode == 0, cfg.stderr
    bld = subprocess.run(["cmake", "--build", str(tmp_path), "--target", "hqsym_runtime_f32"],
                         capture_output=True, text=True)  # fmt: skip
    assert bld.returncode == 0, bld.stdout + bld.stderr
    lib = tmp_path / "libhqsym_runtime_f32.a"
    out = subprocess.run(["arm-none-eabi-objdump", "-f", str(lib)], capture_output=True,
                         text=True, check=True).stdout  # fmt: skip
    assert "elf32-littlearm" in out

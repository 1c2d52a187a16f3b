"""The float32 runtime on an emulated Cortex-M4F (QEMU mps2-an386), issue 5, and the
firmware-flags comparison of the Crazyflie adapter with the firmware's own Lee controller.

Skipped, with the reason shown, only when the cross tools are absent (``.ci/run`` installs them);
the firmware comparison's own tests also when ``$CRAZYFLIE_FIRMWARE_DIR`` is not set (the report
then says so in one line, which is tested either way).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from hqsym import embedded, firmware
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
    from the measured counts, and carry their targets (whether they are met: the next test)."""
    r = report
    assert r.lee_instructions > 0 and r.lee_cycles >= r.lee_instructions
    assert r.cycles_typical >= r.instructions_typical and r.cycles_jump >= r.instructions_jump
    # a jump costs a few instructions; the rest depends on the tick's inputs, so a jump tick may
    # cost a little less than the typical one: no ordering is asserted, only the target ratio
    for name, value, target in (
        ("m4f_typical_vs_lee", r.instructions_typical / r.lee_instructions, 1.25),
        ("m4f_jump_vs_typical", r.instructions_jump / r.instructions_typical, 1.1),
        ("m4f_rejected_vs_typical", None, 0.2),
    ):
        field = getattr(r, name)
        assert set(field) == {"value", "target"} and field["target"] == target
        if value is not None:
            assert field["value"] == pytest.approx(value)
        assert 0 < field["value"] < 10 and name in embedded.format_report(r)
    data = __import__("json").loads(r.to_json())
    assert data["m4f_typical_vs_lee"]["target"] == 1.25


def test_divisions_and_roots_per_tick(report: embedded.EmbeddedReport) -> None:
    """VDIV + VSQRT per tick, from the trace. The typical accepted tick executes the flat law's
    divisions and square roots (its float32 IR's: straight-line code, the guards pass), one
    division in each hq_tanh that takes a rational branch (0 to 6 of them) and a square root
    and a division per unit quaternion in validation (2): so between law + 2 * 2 and law + 6 +
    2 * 2. The speed targets of the issue are information: met is value <= target."""
    from hqsym import codegen
    from hqsym.designs.design import default_design
    from hqsym.symbolic.ir import op_counts

    r = report
    d = default_design()
    fs = codegen.function_specs(d)[0]
    flat = codegen.body_ir(fs.name, codegen.function_ir(fs.build(d)), "float", flat=True)
    law = op_counts(flat)["div"] + op_counts(flat)["sqrt"]
    assert law == 8  # 6 divisions (4 shared reciprocals), 2 square roots
    assert law + 4 <= r.divisions_typical <= law + 6 + 4
    assert r.divisions_typical <= r.divisions_worst <= law + 6 + 4
    assert 0 < r.lee_divisions < 100
    assert r.m4f_typical_vs_lee_cycles == pytest.approx(r.cycles_typical / r.lee_cycles)
    st = r.speed_targets
    assert st["divisions_typical"]["value"] == r.divisions_typical
    assert st["m4f_typical_vs_lee"]["target"] == 0.9
    assert all(t["met"] == (t["value"] <= t["target"]) for t in st.values())
    assert set(st) <= set(embedded.SPEED_TARGETS)
    table = embedded.format_report(r)
    assert f"| {r.divisions_typical} / {r.divisions_worst}; {r.lee_divisions} |" in table
    if r.adapter_cycles_per_tick is not None:
        assert r.firmware_lee_cycles_per_tick and r.adapter_divisions_per_tick
        assert r.m4f_adapter_vs_firmware_lee_cycles == pytest.approx(
            r.adapter_cycles_per_tick / r.firmware_lee_cycles_per_tick
        )
        assert r.adapter_cycles_per_tick >= r.adapter_instructions_per_tick * 0.9
        assert "m4f_adapter_vs_firmware_lee_cycles" in st


@pytest.mark.parametrize(
    ("mnemonic", "n"),
    [("vdiv.f32", 1), ("vsqrt.f32", 1), ("vmul.f32", 0), ("sdiv", 0), ("udiv", 0), ("vldr", 0)],
)
def test_divisions_and_roots_are_the_fpu_ones(mnemonic: str, n: int) -> None:
    """Only the FPv4-SP's VDIV and VSQRT count (the integer dividers are other units)."""
    assert embedded.divisions_and_roots(mnemonic) == n


def test_targets_are_checks(report: embedded.EmbeddedReport, monkeypatch, capsys) -> None:
    """Every target is a check: the table's met column is ``measured <= target`` recomputed
    from the report's own fields, and a missed one (the user design's 1.35 > 1.25 of the
    campaign) is marked and makes ``hqsym embedded`` exit 1 with one stderr line naming it."""
    from dataclasses import replace

    from hqsym.cli import main

    r = report
    by_name = {t.name: t for t in embedded.targets(r)}
    assert by_name["flash (.text + .rodata), controller + runtime"].measured == r.flash_bytes
    assert by_name["m4f_typical_vs_lee"].measured == r.m4f_typical_vs_lee["value"]
    assert by_name["m4f_typical_vs_lee"].target == 1.25
    assert all(t.met == (t.measured <= t.target) for t in by_name.values())
    table = embedded.format_report(r)
    assert "| figure | measured | target | met |" in table
    assert table.count("**MISSED**") == len(embedded.missed_targets(r))
    slow = replace(r, m4f_typical_vs_lee={"value": 1.35, "target": 1.25})
    assert [t.name for t in embedded.missed_targets(slow)] == \
        [t.name for t in embedded.missed_targets(r)] + ["m4f_typical_vs_lee"]  # fmt: skip
    row = next(x for x in embedded.format_report(slow).splitlines()
               if x.startswith("| m4f_typical_vs_lee"))  # fmt: skip
    assert row == "| m4f_typical_vs_lee (instructions) | 1.35 | <= 1.25 | **MISSED** |"
    monkeypatch.setattr(embedded, "measure", lambda *a, **k: slow)
    rc = main(["embedded", "-q"])
    captured = capsys.readouterr()
    assert rc == 1 and "| 1.35 | <= 1.25 | **MISSED** |" in captured.out
    last = captured.err.strip().splitlines()[-1]
    assert last.startswith("embedded: ") and "m4f_typical_vs_lee 1.35 > 1.25" in last
    if not embedded.missed_targets(r):
        monkeypatch.setattr(embedded, "measure", lambda *a, **k: r)
        assert main(["embedded", "-q"]) == 0
        assert "Every target is met" in capsys.readouterr().out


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
    tc = root / "c_runtime" / "cmake" / "arm-none-eabi.cmake"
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


# ------------------------------------------------------------------ the firmware's own Lee

has_firmware = firmware.firmware_dir() is not None
needs_firmware = pytest.mark.skipif(
    not has_firmware, reason=f"{firmware.ENV_VAR} is not set to a crazyflie-firmware checkout"
)


def test_firmware_lee_comparison_fields(report: embedded.EmbeddedReport) -> None:
    """With the firmware: both controllers' instructions per computing tick (plausible counts),
    their flash, the ratio and its target, the cost of the fp flags, in the report, its JSON and
    its table. Without it: one line saying so."""
    data = json.loads(report.to_json())
    table = embedded.format_report(report)
    if not has_firmware:
        assert report.firmware_lee.startswith("skipped: ") and "\n" not in report.firmware_lee
        assert data["firmware_lee"] == report.firmware_lee
        assert data["m4f_adapter_vs_firmware_lee"] is None
        assert sum(report.firmware_lee in line for line in table.splitlines()) == 1
        return
    r = report
    assert r.firmware_lee.startswith("measured")
    for name in ("firmware_lee_instructions_per_tick", "adapter_instructions_per_tick",
                 "adapter_instructions_per_tick_default_fp"):  # fmt: skip
        assert 500 <= data[name] <= 20_000, name
    assert r.adapter_flash_bytes is not None and r.firmware_lee_flash_bytes is not None
    assert 1_000 < r.adapter_flash_bytes < 64 * 1024 and 1_000 < r.firmware_lee_flash_bytes
    assert r.adapter_instructions_per_tick is not None and r.firmware_lee_instructions_per_tick
    assert data["m4f_adapter_vs_firmware_lee"] == pytest.approx(
        r.adapter_instructions_per_tick / r.firmware_lee_instructions_per_tick
    )
    assert data["m4f_adapter_vs_firmware_lee_target"] == 0.75
    c = r.firmware_comparison
    assert c["computing_ticks_counted"] == c["computing_ticks_replayed"]
    assert c["computing_ticks_replayed"] == embedded.REPLAY_TICKS // 2
    assert "equal call by call to the instruction trace" in c["counting"]
    lo, hi = c["adapter_instructions_min_max"]
    assert lo <= r.adapter_instructions_per_tick <= hi
    assert 0 < c["adapter_instructions_other_ticks"] < 200  # the 1 kHz ticks that only return
    assert 0 < c["firmware_lee_instructions_other_ticks"] < 200
    assert c["outputs_finite"] and c["adapter_status_and_mode_match_host"]
    assert c["default_fp_cost"] == r.adapter_instructions_per_tick - (
        r.adapter_instructions_per_tick_default_fp or 0
    )
    # the flash split adds up, object by object
    for by_obj in (c["adapter_flash_by_object"], c["firmware_lee_flash_by_object"]):
        for s in by_obj.values():
            assert s["flash"] == s["code"] + s["constants"] + s["data"] + s["param_log"]
    assert r.adapter_flash_bytes == sum(s["flash"] for s in c["adapter_flash_by_object"].values())
    assert "m4f_adapter_vs_firmware_lee" in table and str(r.adapter_instructions_per_tick) in table
    assert str(r.firmware_lee_instructions_per_tick) in table


@needs_firmware
def test_firmware_replay_outputs_match_the_host(tmp_path: Path) -> None:
    """The same recorded ticks: the adapter on the M4F (firmware flags, -Os) gives the host
    build's commands, the same statuses and modes, bit-identical on most ticks (same float32
    code under -ffp-contract=off: only libm, newlib vs glibc, differs by ulps on isolated ticks,
    which the rate loop's gain and a torque near zero make large in ulps, hence a tolerance
    against each column's full scale, the float32 bound of docs/runtime.md); Lee's commands are
    finite and close to its host build's. -icount counts each call as the trace does."""
    rec = embedded.record_ticks(400)
    assert rec.ticks.shape == (400, embedded.TICK_WORDS) and len(rec.adapter) == 200
    assert np.array_equal(rec.adapter[:, 0], np.arange(0, 400, 2))  # computing ticks only
    image = embedded.build_cf_replay(tmp_path, rec.ticks)
    run = embedded.run_cf_replay(image, "icount")
    assert run.adapter.shape == rec.adapter.shape and run.lee.shape == rec.lee.shape
    assert np.array_equal(run.adapter[:, :3], rec.adapter[:, :3])  # tick, status, mode
    assert np.all(run.adapter[:, 1] == 0) and np.all(run.adapter[:, 2] == 1)  # OK, ForceTorque
    m4, host = embedded._floats(run.adapter), embedded._floats(rec.adapter)
    assert np.isfinite(m4).all() and np.isfinite(host).all()
    assert np.all(np.abs(m4 - host) <= 1e-5 * np.abs(host).max(axis=0))
    assert np.mean(np.all(run.adapter == rec.adapter, axis=1)) >= 0.9  # mostly bit-identical
    assert 0.2 < float(np.median(host[:, 0])) < 0.4  # thrust about the true weight [N]
    lee_m4, lee_host = embedded._floats(run.lee), embedded._floats(rec.lee)
    assert np.isfinite(lee_m4).all() and np.array_equal(run.lee[:, :3], rec.lee[:, :3])
    assert np.all(np.abs(lee_m4 - lee_host) <= 1e-5 * np.abs(lee_host).max(axis=0))
    traced = embedded.run_cf_replay(image, "trace", trace_dir=tmp_path)
    assert traced.instructions == run.instructions and traced.other_ticks == run.other_ticks
    assert np.array_equal(traced.adapter, run.adapter) and np.array_equal(traced.lee, run.lee)
    for name in ("adapter", "lee"):
        assert len(run.instructions[name]) == 200 and len(run.other_ticks[name]) == 200
        assert all(500 <= n <= 20_000 for n in run.instructions[name])
        # the median tick's functions: its instructions and the empty markers' few
        markers = sum(traced.breakdown[name].values()) - sorted(run.instructions[name])[100]
        assert 0 <= markers < 20, markers
    assert not list(tmp_path.glob("*.trace"))  # the trace is removed once read


def test_firmware_lee_skipped_in_one_line(
    report: embedded.EmbeddedReport, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Without (or with an invalid) $CRAZYFLIE_FIRMWARE_DIR the comparison is skipped with a
    one-line reason, in the report, its JSON and its table; everything else is measured."""
    for value in (None, str(tmp_path)):
        if value is None:
            monkeypatch.delenv(firmware.ENV_VAR, raising=False)
        else:
            monkeypatch.setenv(firmware.ENV_VAR, value)
        fields = embedded.firmware_report_fields(tmp_path)
        assert set(fields) == {"firmware_lee"}
        line = fields["firmware_lee"]
        assert line.startswith("skipped: ") and "\n" not in line and firmware.ENV_VAR in line
        skipped = dataclasses.replace(report, **{
            **{f.name: f.default for f in dataclasses.fields(report)
               if f.name.startswith(("firmware_lee", "adapter_", "m4f_adapter"))},
            "firmware_comparison": {}, **fields})  # fmt: skip
        table = embedded.format_report(skipped)
        assert [ln for ln in table.splitlines() if "firmware" in ln.lower()] == [
            f"Crazyflie adapter vs the firmware's own Lee controller, firmware M4F flags: {line}."
        ]
        data = json.loads(skipped.to_json())
        assert data["firmware_lee"] == line and data["adapter_instructions_per_tick"] is None
        assert "instructions per update" in table  # the -O2 figures are still there


def test_span_count_matches_the_line_by_line_count(tmp_path: Path) -> None:
    """The replay's fast count (newlines between the markers' lines) is run_image's count."""
    import mmap

    def line(pc: int, sym: str) -> str:
        return f"Trace 0: 0x7f0000000100 [00800408/{pc:08x}/00000110/ff000201] {sym}\n"

    body = [0x100, 0x102, 0x104, 0x1F0, 0x1F2]
    text = line(0x80, "main") + line(0x40, "hqsym_marker_begin")
    text += "".join(line(pc, "f") for pc in body) + line(0x44, "hqsym_marker_end")
    text += line(0x82, "main") + line(0x40, "hqsym_marker_begin") + line(0x100, "f")
    text += line(0x44, "hqsym_marker_end")
    log = tmp_path / "t.log"
    log.write_text(text)
    with log.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        spans = embedded._marked_spans(mm, 0x40, 0x44)
        assert [embedded._span_count(mm, s) for s in spans] == [len(body), 1]
        assert embedded._span_functions(mm, spans[0]) == {"f": len(body)}

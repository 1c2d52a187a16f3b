"""The Lee geometric baseline and the host benchmark (issue 5; comparisons are issue 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hqsym import so3
from hqsym.bench import format_table, run
from hqsym.runtime import CLee
from hqsym.sim import paper_scenario, position_error, simulate
from hqsym.step import Status

HOVER_SP = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]


def test_lee_hover_and_attitude_error() -> None:
    lee = CLee()
    out = lee.update(HOVER_SP, np.r_[np.zeros(6), 1.0, 0, 0, 0], 0.002)
    assert out.status == Status.OK and out.T == pytest.approx(0.080 * 9.81)
    np.testing.assert_allclose(out.omega, 0, atol=1e-15)
    # a pure yaw error psi: e_R = 1/2 vee(Rd^T R - R^T Rd) = [0, 0, sin psi]; omega = -kR e_R
    for psi in (0.3, 1.0, 2.5):
        q = so3.quat_from_yaw(psi)
        out = lee.update(HOVER_SP, np.r_[np.zeros(6), q], 0.002)
        np.testing.assert_allclose(out.omega, [0, 0, -3.0 * math.sin(psi)], atol=1e-12)
    # at 180 deg the geometric error vanishes: the equilibrium Lee cannot leave (why hybrid)
    out = lee.update(HOVER_SP, np.r_[np.zeros(6), so3.quat_from_yaw(math.pi)], 0.002)
    np.testing.assert_allclose(out.omega, 0, atol=1e-12)


def test_lee_torque_variant_has_the_gyroscopic_term() -> None:
    lee = CLee()
    w = np.array([1.0, -2.0, 3.0])
    st, T, M = lee.update_torque(HOVER_SP, np.r_[np.zeros(6), 1.0, 0, 0, 0], w)
    J = np.array([1.4e-5, 1.4e-5, 2.2e-5])
    assert st == Status.OK and T == pytest.approx(0.080 * 9.81)
    np.testing.assert_allclose(M, -0.0006 * w + np.cross(w, J * w), rtol=1e-12)


def test_lee_tracks_the_paper_circle_from_a_small_error() -> None:
    res = simulate(paper_scenario(duration=15.0, yaw_offset=0.3), "lee")
    assert position_error(res)[-1] < 1e-3


def test_bench_reports_every_implementation() -> None:
    """Every figure is present and computed (benchmarks: their values are not asserted)."""
    import json
    import shutil

    from hqsym.bench import IMPLS, TARGETS

    res = run(rounds=3, eval_rows=5_000)
    for impl in IMPLS:
        for tag in ("double_O2", "float32_O2", "double_O3native", "float32_O3native"):
            s = res.ns[f"{impl}_{tag}"]
            assert 0 < s.low <= s.median <= s.high and s.rounds == 3, (impl, tag)
            assert res.ns_ratio_vs_lee[f"{impl}_{tag}"].median > 0
    assert set(res.python_ns) == {"casadi_function_call", "casadi_function_buffer",
                                  "python_reference_step"}  # fmt: skip
    assert all(s.median > 0 for s in res.sim_ms_per_s.values()) and len(res.sim_ms_per_s) == 2
    assert set(res.eval_rows_per_s) == {"symbolic", "symbolic, no diagnostics", "c",
                                        "c, no diagnostics"}  # fmt: skip
    assert all(s.median > 0 for s in res.eval_rows_per_s.values())
    if shutil.which("valgrind"):
        for impl in IMPLS:
            assert res.ir[impl] > 100, impl
        for name, target in TARGETS.items():
            assert res.ratios[name]["target"] == target
        assert res.ratios["update_vs_lee_ir_O2"]["value"] == pytest.approx(
            res.ir["update"] / res.ir["lee_rate"]
        )
        assert res.ratios["update_vs_lee_ir_O3"]["value"] == pytest.approx(
            res.ir_O3["update"] / res.ir_O3["lee_rate"]
        )
        assert res.ratios["law_vs_lee_ir"]["value"] == pytest.approx(
            res.ir["law"] / res.ir["lee_rate"]
        )
        # the speed targets, per compiler: information (met or not), never a failure
        from hqsym.tools.bench import COMPILERS, SPEED_TARGETS

        for cc in COMPILERS:
            if shutil.which(cc) is None:
                continue
            for opt in ("O2", "O3"):
                t = res.speed_targets[f"update_vs_lee_ir_{cc}_{opt}"]
                c = res.ir_compilers[f"{cc} -{opt}"]
                assert t["value"] == pytest.approx(c["update"] / c["lee_rate"])
                assert t["target"] == SPEED_TARGETS[f"update_vs_lee_ir_{cc}_{opt}"]
                assert t["met"] == (t["value"] <= t["target"])
        assert res.ir_compilers["gcc -O2"]["update"] == pytest.approx(res.ir["update"], rel=0.05)
        # the update calls no libm any more (the saturation's tanh is generated inline)
        assert res.ir_breakdown["law"] > 0 and res.ir_breakdown["libm"] == 0
    else:
        assert any("valgrind" in n for n in res.notes)
    data = json.loads(res.to_json())
    assert (
        data["rounds"] == 3
        and "update_vs_lee_ir_O2" in data["ratios"]
        or not shutil.which("valgrind")
    )
    table = format_table(res)
    assert "vs Lee (same build)" in table and "hqsym_update" in table


def test_speed_targets_table() -> None:
    """The speed-target rows of the table: each compiler's update and Lee counts, the ratio and
    whether it meets its target (information: "not met" is printed, nothing fails)."""
    from hqsym.tools.bench import BenchResult

    res = BenchResult(design="d", rounds=3)
    res.ir = {"update": 1900.0, "lee_rate": 1300.0}
    res.ir_compilers = {"gcc -O2": {"update": 1900.0, "lee_rate": 1300.0, "compiler": "gcc 12"},
                        "clang -O3": {"update": 1400.0, "lee_rate": 755.0,
                                      "compiler": "clang 14"}}  # fmt: skip
    res.speed_targets = {
        "update_vs_lee_ir_gcc_O2": {"value": 1900 / 1300, "target": 1.25, "met": False},
        "update_vs_lee_ir_clang_O3": {"value": 1400 / 755, "target": 2.0, "met": True},
    }
    table = format_table(res)
    gcc = "| `update_vs_lee_ir_gcc_O2` (gcc 12) | 1,900 | 1,300 | 1.462 | <= 1.25 (not met) |"
    clang = "| `update_vs_lee_ir_clang_O3` (clang 14) | 1,400 | 755 | 1.854 | <= 2.0 (met) |"
    assert gcc in table and clang in table

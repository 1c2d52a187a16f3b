"""Closed-loop simulation and the paper's experiment (issue 4, part 1)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hqsym.experiments import format_summary, run_paper
from hqsym.sim import Kick, paper_scenario, position_error, save_results, simulate


@pytest.fixture(scope="module")
def paper(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("paper")
    rows, files = run_paper(out, controller="c")
    return rows, files


def test_paper_experiment_claims(paper) -> None:
    rows, files = paper
    plus, minus = rows
    assert plus.h0 == 1.0 and minus.h0 == -1.0
    # opposite yaw-turn directions (Fig. 5), about half a turn each
    assert np.sign(plus.yaw_turn_deg) == -np.sign(minus.yaw_turn_deg)
    assert 150 < abs(plus.yaw_turn_deg) < 210 and 150 < abs(minus.yaw_turn_deg) < 210
    for r in rows:
        assert r.error_10s < 0.01  # |p0| < 1 cm by 10 s (notes: 2-3 mm)
        assert r.time_to_1cm < 10.0
        assert r.error_final < 1e-3
        assert r.jumps == 0
    assert "| +1 |" in format_summary(rows) and "| -1 |" in format_summary(rows)


def test_figures_and_csv_are_written(paper) -> None:
    _, files = paper
    names = {p.name for p in files}
    assert {"fig5_euler_angles.png", "fig6_position_error.png", "paper_h0_plus.csv",
            "paper_h0_minus.csv"} <= names  # fmt: skip
    tables = [p for p in files if p.suffix == ".csv"]
    assert {p.with_suffix(".json") for p in tables} <= set(files)  # each scenario listed too
    for p in files:
        if p.suffix == ".png":
            assert p.stat().st_size > 10_000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        elif p.suffix == ".csv":
            assert p.stat().st_size > 1000 and p.with_suffix(".json").is_file()
        else:  # the scenario beside its table
            assert p.suffix == ".json" and json.loads(p.read_text())


@pytest.mark.parametrize("sensor", ["quaternion", "random_sign", "rotation_matrix"])
def test_symbolic_and_compiled_controllers_give_the_same_trajectories(sensor: str) -> None:
    sc = paper_scenario(h0=-1.0, duration=12.0, noise=(1e-3, 1e-3, 5e-3), sensor=sensor, seed=4,
                        kicks=(Kick(6.0, (1.0, 0.0, 0.0), np.radians(300.0), 0.3),))  # fmt: skip
    a, b = simulate(sc, "symbolic"), simulate(sc, "c")
    assert a["jumps"][-1] >= 1
    np.testing.assert_array_equal(a["h"], b["h"])
    for key in ("p", "v", "q", "T", "omega"):
        assert np.max(np.abs(a[key] - b[key])) <= 1e-9, key


def test_sign_flipping_sensors_do_not_change_the_flight() -> None:
    base = simulate(paper_scenario(duration=10.0), "c")
    for sensor in ("random_sign", "rotation_matrix"):
        res = simulate(paper_scenario(duration=10.0, sensor=sensor, seed=1), "c")
        assert np.max(np.abs(res["p"] - base["p"])) <= 1e-12, sensor


def test_results_save_as_csv_and_npz(tmp_path: Path) -> None:
    sc = paper_scenario(duration=1.0)
    res = simulate(sc, "c")
    npz = save_results(res, sc, tmp_path / "run.npz")
    with np.load(npz) as data:
        np.testing.assert_array_equal(data["p"], res["p"])
    csv = save_results(res, sc, tmp_path / "run.csv")
    table = np.genfromtxt(csv, delimiter=",", names=True)
    np.testing.assert_allclose(table["p_x"], res["p"][:, 0], rtol=1e-16)
    assert '"h0": 1.0' in csv.with_suffix(".json").read_text()
    assert position_error(res).shape == (500,)


def test_demo_runs_end_to_end(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "hqsym.cli", "demo", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for words in ("built the C runtime", "regenerated the C code", "identical to",
                  "fig5_euler_angles.png", "hqsym demo: done in "):  # fmt: skip
        assert words in proc.stderr, words
    assert "| +1 |" in proc.stdout and (tmp_path / "fig6_position_error.png").is_file()


def test_rigid_body_model_behind_the_rate_loop() -> None:
    """With a fast rate loop the rigid model approaches the rate model (the rate-command
    assumption); a slow loop degrades tracking but the hybrid law still converges."""
    from dataclasses import replace

    base = simulate(paper_scenario(duration=10.0), "c")
    fast = simulate(replace(paper_scenario(duration=10.0), model="rigid", k_w=2000.0), "c")
    slow = simulate(replace(paper_scenario(duration=10.0), model="rigid", k_w=50.0), "c")
    e_fast = np.max(np.abs(fast["p"] - base["p"]))
    e_slow = np.max(np.abs(slow["p"] - base["p"]))
    assert e_fast < 0.01 and e_fast < e_slow
    assert position_error(slow)[-1] < 0.02

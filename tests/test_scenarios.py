"""Scenarios and ``hqsym simulate SCENARIO`` (issue 17, item 2), and ``hqsym tune`` (item 3).

* every built-in scenario runs, through the CLI, writing figures, CSV and a JSON summary;
* the paper's vehicle leaves the paper's experiment bit-identical;
* the figures of merit against a hand-made run, and sensor faults reach the runtime;
* a corpus of bad scenario and vehicle files exits 2 with one line each;
* ``tune`` on a small budget improves on the defaults, deterministically for a seed, and its
  result passes every rule in both precisions and ``hqsym verify``.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hqsym.cli import main
from hqsym.design import default_design
from hqsym.params import Params
from hqsym.runtime import CController
from hqsym.scenario import BUILTINS, builtin, fly, load_scenario, metrics
from hqsym.sim import Scenario, paper_scenario, simulate
from hqsym.step import RuntimeOptions
from hqsym.vehicle import PAPER, preset


@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_each_builtin_scenario_runs(tmp_path: Path, capsys, name: str) -> None:
    assert main(["simulate", name, "--out", str(tmp_path), "--duration", "3"]) == 0
    out = capsys.readouterr().out
    assert f"| {name} |" in out
    summary = json.loads((tmp_path / f"{name}_summary.json").read_text())
    assert summary["nan_count"] == 0 and summary["scenario"] == name
    assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    header = (tmp_path / f"{name}.csv").read_text().splitlines()[0].split(",")
    assert {"t", "p_x", "w_z", "motor_thrust_m4", "saturated"} <= set(header)


def test_simulates_default_folder_is_the_scenarios(tmp_path: Path, capsys, monkeypatch) -> None:
    """Without --out, each scenario lands in out/<its name> (a file's stem): never out/paper."""
    from hqsym.cli import simulate_out

    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "step", "--duration", "0.5", "-q"]) == 0
    capsys.readouterr()
    assert (tmp_path / "out" / "step" / "step.csv").is_file()
    assert not (tmp_path / "out" / "paper").exists()
    assert simulate_out("paper") == "out/paper" and simulate_out("x/my.toml") == "out/my"
    assert simulate_out("recover-170", sitl=True) == "out/recover-170-sitl"


def test_paper_vehicle_leaves_the_paper_bit_identical() -> None:
    base = paper_scenario(duration=2.0)
    a = simulate(base, "c")
    b = simulate(replace(base, vehicle=PAPER), "c")
    for key in a:
        assert np.array_equal(a[key], b[key]), key


def test_metrics_against_a_hand_made_run() -> None:
    t = np.arange(0, 5.0, 0.5)
    p = np.zeros((len(t), 3))
    p[:, 2] = [-1, -0.5, 0.2, -0.7, -0.98, -1.0, -1.0, -1.07, -1.0, -1.0]  # z down
    res = {"t": t, "p": p, "pd": np.tile([0.0, 0.0, -1.0], (len(t), 1)), "v": np.zeros((10, 3)),
           "q": np.tile([1.0, 0, 0, 0], (10, 1)), "T": np.ones(10), "omega": np.zeros((10, 3)),
           "w": np.c_[np.zeros(10), np.r_[0, 3.0, -4.0, np.zeros(7)], np.zeros(10)],
           "saturated": np.r_[1.0, 1.0, np.zeros(8)], "status": np.zeros(10),
           "jumps": np.zeros(10)}  # fmt: skip
    m = metrics(res)
    assert m["altitude_lost_m"] == pytest.approx(1.2)  # from -1 m down to +0.2 m
    assert m["time_within_5cm_s"] == 4.0  # 1.07 m at 3.5 s is the last one outside
    assert m["max_error_m"] == pytest.approx(1.2)
    assert m["max_body_rate_deg_s"] == pytest.approx(math.degrees(4.0))
    assert m["saturation_share"] == 0.2 and m["nan_count"] == 0 and m["final_error_m"] == 0


def test_sensor_faults_reach_the_runtime(tmp_path: Path) -> None:
    path = tmp_path / "faults.toml"
    path.write_text("""
[scenario]
name = "faults"
duration = 3
mass_estimate = 0.029
[reference]
kind = "hover"
position = [0, 0, -1]
[vehicle]
preset = "crazyflie"
[[fault]]
kind = "nan-position"
start = 1.0
duration = 0.2
[[fault]]
kind = "frozen"
start = 2.0
duration = 0.5
""")
    sc = load_scenario(str(path))
    res = fly(sc, options=RuntimeOptions(stale_time=0.1))
    t, st = res["t"], res["status"]
    assert np.all(st[(t >= 1.0) & (t < 1.2)] == 7)  # HQSYM_ERR_MEASUREMENT
    frozen = st[(t >= 2.0) & (t < 2.5)]
    assert np.any(frozen == 12) and np.all(st[(t > 0.5) & (t < 1.0)] == 0)  # STALE, then OK
    assert metrics(res)["nan_count"] == 0  # the fallback flies on


def test_scenario_file_attitude_and_vehicle_overrides(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("""
[scenario]
duration = 2
[initial]
position = [0.5, 0, -2]
attitude = { roll = 90, yaw = 30 }
[reference]
kind = "hover"
position = [0, 0, -2]
[vehicle]
preset = "crazyflie"
motor_time_constant = 0.03
mass = 0.031
""")
    sc = load_scenario(str(path))
    assert sc.name == "s" and sc.vehicle.motor_time_constant == 0.03 and sc.vehicle.mass == 0.031
    q = np.array(sc.attitude)
    # z-y-x: q = q_yaw(30 deg) q_roll(90 deg), by hand: y = sin(15 deg) sin(45 deg)
    h = math.radians(45.0)
    y = math.radians(15.0)
    expected = [math.cos(y) * math.cos(h), math.cos(y) * math.sin(h), math.sin(y) * math.sin(h),
                math.sin(y) * math.cos(h)]  # fmt: skip
    assert np.allclose(q, expected)
    res = fly(sc, replace(Params(), m=0.029))
    assert np.allclose(res["p"][0], [0.5, 0, -2])
    # flown on another vehicle (tune --vehicle), the file's own vehicle keys stay
    from hqsym.tune import on_vehicle

    other = on_vehicle(sc, replace(preset("crazyflie"), mass=0.05))
    assert other.vehicle.motor_time_constant == 0.03 and other.mass_estimate == 0.05


BAD_SCENARIOS = {
    "not toml": ("[scenario\n", "malformed TOML"),
    "no reference": ("[scenario]\nduration = 1\n", "[reference] is missing"),
    "unknown table": ('[reference]\nkind = "hover"\n[wind]\nx = 1\n', "'wind'"),
    "unknown key": ('[scenario]\nspeed = 1\n[reference]\nkind = "hover"\n', "speed"),
    "duration": ('[scenario]\nduration = -1\n[reference]\nkind = "hover"\n', "duration"),
    "h0": ('[scenario]\nh0 = 0.5\n[reference]\nkind = "hover"\n', "h0"),
    "reference kind": ('[reference]\nkind = "spiral"\n', "spiral"),
    "zero quaternion": ('[initial]\nattitude = [0, 0, 0, 0]\n[reference]\nkind = "hover"\n',
                        "zero"),
    "vector length": ('[initial]\nposition = [0, 0]\n[reference]\nkind = "hover"\n',
                      "position"),
    "vehicle preset": ('[reference]\nkind = "hover"\n[vehicle]\npreset = "blimp"\n', "blimp"),
    "vehicle key": ('[reference]\nkind = "hover"\n[vehicle]\npreset = "crazyflie"\nwings = 2\n',
                    "wings"),
    "vehicle value": ('[reference]\nkind = "hover"\n[vehicle]\npreset = "crazyflie"\n'
                      "mass = 0\n", "mass"),
    "fault kind": ('[reference]\nkind = "hover"\n[vehicle]\npreset = "crazyflie"\n[[fault]]\n'
                   'kind = "fire"\n', "fire"),
    "fault on an ideal vehicle": ('[reference]\nkind = "hover"\n[[fault]]\nkind = "frozen"\n',
                                  "motors"),
    "huge integer": ("[scenario]\nduration = " + "9" * 5000 + '\n[reference]\nkind = "hover"\n',
                     "5000 digits"),
    "nested": ("x = " + "[" * 5000 + "]" * 5000 + "\n", "scenario"),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(BAD_SCENARIOS))
def test_bad_scenario_files_exit_2_with_one_line(tmp_path: Path, capsys, name: str) -> None:
    text, word = BAD_SCENARIOS[name]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    rc = main(["simulate", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and word in lines[0], (word, err)


@pytest.mark.parametrize(
    "argv, word",
    [
        (["simulate", "nosuch"], "unknown scenario"),
        (["simulate", "missing.toml"], "missing.toml"),
        (["tune", "--vehicle", "blimp", "--scenarios", "step", "--out", "x.toml"], "blimp"),
        (["tune", "--vehicle", "paper", "--scenarios", "step", "--out", "x.toml"], "motors"),
        (["tune", "--vehicle", "crazyflie", "--scenarios", "nosuch", "--out", "x.toml"],
         "nosuch"),
        (["tune", "--vehicle", "crazyflie", "--scenarios", "step", "--out", "x.json"], ".toml"),
        (["tune", "--vehicle", "crazyflie", "--scenarios", "step", "--budget", "3", "--out",
          "x.toml"], "budget"),
        (["tune", "--vehicle", "crazyflie", "--scenarios", "step", "--seed", "-1", "--out",
          "x.toml"], "seed"),
    ],
)  # fmt: skip
def test_bad_arguments_exit_2(tmp_path: Path, capsys, monkeypatch, argv, word) -> None:
    monkeypatch.chdir(tmp_path)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and word in err, err


def test_tune_out_folder_is_created_only_for_checked_inputs(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    """tune's --out folder: refused in one line under a file, not created when the inputs are
    refused (created only once they pass, as simulate's and study's)."""
    monkeypatch.chdir(tmp_path)
    Path("afile").write_text("")
    base = ["tune", "--vehicle", "crazyflie", "--scenarios", "step"]
    assert main(base + ["--out", "afile/x.toml"]) == 2
    assert "afile" in capsys.readouterr().err
    assert main(base + ["--budget", "3", "--out", "new/sub/x.toml"]) == 2
    assert "budget" in capsys.readouterr().err and not Path("new").exists()
    assert main(base + ["--scenarios", "nosuch", "--out", "new/sub/x.toml"]) == 2
    capsys.readouterr()
    assert not Path("new").exists()


def test_bad_tune_settings_and_vehicle_files(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("w.toml").write_text("[tune.weights]\nspeed = 1\n")
    Path("v.toml").write_text('[vehicle]\npreset = "crazyflie"\nmass = -3\n')
    Path("nov.toml").write_text("mass = 1\n")
    for extra, word in ((["--settings", "w.toml"], "speed"), (["--vehicle", "v.toml"], "mass"),
                        (["--vehicle", "nov.toml"], "[vehicle]")):  # fmt: skip
        argv = ["tune", "--vehicle", "crazyflie", "--scenarios", "step", "--out", "t.toml"]
        if extra[0] == "--vehicle":
            argv[2] = extra[1]
        else:
            argv += extra
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1 and word in err, err


def test_tune_improves_on_the_defaults_and_passes_every_rule(tmp_path: Path, capsys) -> None:
    out = tmp_path / "cf.toml"
    argv = ["tune", "--vehicle", "crazyflie", "--scenarios", "recover-120", "--budget", "30",
            "--seed", "3", "--workers", "2", "--config", "paper", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    capsys.readouterr()
    report = json.loads(out.with_name("cf_report.json").read_text())
    assert report["objective"] < 0.5 * report["objective_before"]
    before, after = report["before"]["recover-120"], report["after"]["recover-120"]
    assert after["altitude_lost_m"] < before["altitude_lost_m"]
    assert report["verify_passed"] is True
    # the configuration reads back through the one schema, with the vehicle's mass as m
    from hqsym.config import load_config

    cfg = load_config(out)
    assert cfg.params.m == preset("crazyflie").mass
    assert cfg.params.as_dict() == report["params"]
    d = default_design()
    d.check_params(cfg.params)  # every rule, double
    for variant in ("double", "float32"):
        CController(cfg.params, variant=variant)  # init accepts them in both precisions
    # deterministic for a seed: the same command gives the same gains
    again = tmp_path / "again.toml"
    assert main(argv[:-1] + [str(again)]) == 0
    capsys.readouterr()
    assert json.loads(again.with_name("again_report.json").read_text())["params"] == \
        report["params"]  # fmt: skip
    assert out.with_name("cf_recover-120.png").stat().st_size > 10_000
    assert "| recover-120 | tuned |" in out.with_name("cf_report.md").read_text()


def test_builtins_are_the_documented_flights() -> None:
    cf = preset("crazyflie")
    for name, sc in BUILTINS.items():
        assert sc.vehicle.mass == pytest.approx(1.04 * cf.mass) and sc.mass_estimate == cf.mass
        assert sc.vehicle.motor_time_constant == 0.0, name
    r = builtin("recover-170")
    roll = 2 * math.degrees(math.atan2(r.attitude[1], r.attitude[0]))  # type: ignore[index]
    assert roll == pytest.approx(170.0)
    assert builtin("step").position == (-0.5, 0.0, -1.0)
    assert isinstance(paper_scenario(), Scenario)


def test_simulate_on_the_crazyflie_flies_its_tuned_gains_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A new user's `hqsym simulate step` (a crazyflie scenario) flies the vehicle's tuned
    configuration, not the paper's gains, and the summary names it; `--config paper` flies the
    paper's gains: the two flights are those of `fly` with each configuration."""
    from hqsym.codegen.crazyflie import TUNED
    from hqsym.config import load_config

    sc = replace(builtin("step"), duration=2.0)
    flown = {}
    for label, extra in (("tuned", []), ("paper", ["--config", "paper"])):
        out = tmp_path / label
        assert main(["simulate", "step", "--duration", "2", "--out", str(out), "-q", *extra]) == 0
        flown[label] = json.loads((out / "step_summary.json").read_text())
    assert "tuned" in capsys.readouterr().out
    assert flown["tuned"]["config"].startswith("hqsym/tuned/crazyflie.toml")
    assert flown["paper"]["config"] == "the paper's gains"
    tuned = load_config(TUNED)
    assert tuned.rate_gain is not None  # the tuned rate loop flies too: [rate_loop] kw per axis
    on_tuned = replace(
        sc,
        vehicle=replace(
            sc.vehicle,
            rate_gain=tuned.rate_gain,
            lead_motor_tau=tuned.lead[0],
            lead_ratio=tuned.lead[1],
        ),
    )
    for label, scenario, params in (("tuned", on_tuned, tuned.params), ("paper", sc, Params())):
        m = metrics(fly(scenario, params, default_design(), "c"))
        assert flown[label]["final_error_m"] == pytest.approx(m["final_error_m"], rel=1e-12)
    assert flown["tuned"]["final_error_m"] < 0.5 * flown["paper"]["final_error_m"]


def test_tune_on_the_crazyflie_starts_from_its_tuned_configuration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without --config, tune on the crazyflie vehicle starts from hqsym/tuned/crazyflie.toml
    (its gains the first candidate, its [rate_loop] flown) and says so; the result is never
    worse than that start, and the written configuration carries the rate loop it flew."""
    from hqsym.codegen.crazyflie import TUNED
    from hqsym.config import load_config

    out = tmp_path / "out" / "tune" / "cf.toml"  # the README's --out out/tune/...: created
    argv = ["tune", "--vehicle", "crazyflie", "--scenarios", "step", "--budget", "10",
            "--workers", "2", "--out", str(out)]  # fmt: skip
    assert not out.parent.exists()
    assert main(argv) == 0
    assert "starting from hqsym/tuned/crazyflie.toml" in capsys.readouterr().err
    report = json.loads(out.with_name("cf_report.json").read_text())
    tuned = load_config(TUNED)
    before = report.get("params_before") or {}
    for name in ("kp", "kv", "K", "kq", "kz"):
        assert before[name] == pytest.approx(getattr(tuned.params, name), rel=1e-12), name
    # L: the start's, or the search space's ceiling below it (Assumption 4 with tune's 2 % of g
    # spare; the shipped L keeps less)
    assert 0.97 * tuned.params.L <= before["L"] <= tuned.params.L
    assert report["objective"] <= report["objective_before"]
    assert load_config(out).rate_gain == tuned.rate_gain

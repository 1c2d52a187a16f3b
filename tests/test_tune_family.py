"""``hqsym tune`` over a family of vehicles ("flight-worthy off the nominal model"): the
``[variations]`` table and its sampler, the compiled simulator's gyro, estimate delay and gusts,
the disturbance envelope in the tune space and in ``generate``, the rate-fraction penalty, the
exact budget, and a small tune that improves the family's worst case deterministically."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hqsym.cli import main
from hqsym.designs.design import default_design
from hqsym.designs.vehicle import Vehicle, VehicleError, preset
from hqsym.simulation.scenario import builtin, parse_scenario
from hqsym.simulation.sim import Gust, Scenario, simulate
from hqsym.simulation.tune import (
    ASSUMPTION4_MARGIN,
    DEFAULT_SPACE,
    RATE_PENALTY,
    Weights,
    aggregate,
    population,
    scenario_cost,
    space_for,
    tune,
)
from hqsym.simulation.variations import Variation, VariationError, Variations
from hqsym.symbolic.reference import Hover

ROOT = Path(__file__).resolve().parents[1]

CF = preset("crazyflie")
HOVER = Hover(position=(0.0, 0.0, -1.0))


def _flight(duration: float = 0.1, vehicle: Vehicle = CF, **kw: object) -> dict[str, np.ndarray]:
    sc = Scenario(reference=HOVER, params=replace(default_design().default_params(), m=CF.mass),
                  vehicle=vehicle, duration=duration, q0=(1.0, 0.0, 0.0, 0.0), **kw)  # type: ignore[arg-type]  # fmt: skip
    return simulate(sc, "c")


# ---------------------------------------------------------------------------- the gyro


def test_the_gyro_clips_then_the_calibration_subtracts_the_bias() -> None:
    """True 2500 deg/s, range 2000, bias -0.5: raw = clip(2499.5) = 2000, the driver's reading
    2000.5 deg/s, which the adapter clamps to the range: the rate loop acts on 2000 deg/s (the
    torque is the adapter's law of that reading)."""
    res = _flight(w0=(math.radians(2500.0), 0.0, 0.0),
                  gyro_bias=(math.radians(-0.5), 0.0, 0.0))  # fmt: skip
    assert math.degrees(res["w_gyro"][0, 0]) == pytest.approx(2000.0, rel=1e-13)
    assert res["w"][0, 0] == pytest.approx(math.radians(2500.0), rel=1e-15)
    # away from the clip the bias cancels: the reading is the true rate
    res = _flight(w0=(math.radians(100.0), 0.0, 0.0),
                  gyro_bias=(math.radians(-0.5), math.radians(0.3), 0.0))  # fmt: skip
    np.testing.assert_allclose(res["w_gyro"], res["w"], rtol=0, atol=1e-15)
    # the torque is J kw (omega - w_gyro) + w_gyro x J w_gyro on that reading, clipped at tauMax
    J, kw = np.array(CF.inertia), CF.rate_gain
    for k in range(len(res["t"])):
        wm = res["w_gyro"][k]
        tau = J * kw * (res["omega"][k] - wm) + np.cross(wm, J * wm)
        tau = np.clip(tau, -np.array(CF.torque_limits), np.array(CF.torque_limits))
        np.testing.assert_allclose(res["torque"][k], tau, rtol=1e-12, atol=1e-18)


def test_gyro_noise_is_added_to_the_reading_from_its_own_stream() -> None:
    plain = _flight(w0=(0.5, 0.0, 0.0))
    noisy = _flight(w0=(0.5, 0.0, 0.0), gyro_noise=0.01, seed=3)
    assert np.array_equal(plain["p"][0], noisy["p"][0])
    draw = np.random.default_rng([3, 0x6779]).normal(size=(len(noisy["t"]), 3)) * 0.01
    np.testing.assert_allclose(noisy["w_gyro"] - noisy["w"], draw, rtol=0, atol=1e-14)


# ---------------------------------------------------------------------------- estimate delay


def test_the_estimate_delay_shifts_the_measurement_by_exactly_its_ticks() -> None:
    sc = replace(builtin("step"), duration=0.5)
    for delay, ticks in ((0.0, 0), (0.002, 1), (0.01, 5), (0.1, 50)):
        res = _flight_of(replace(sc, estimate_delay=delay))
        p, mp, v, mv = res["p"], res["measured_p"], res["v"], res["measured_v"]
        assert np.array_equal(mp[ticks:], p[: len(p) - ticks]), delay
        assert np.array_equal(mv[ticks:], v[: len(v) - ticks]), delay
        assert np.array_equal(mp[:ticks], np.repeat(p[:1], ticks, axis=0)), delay
        np.testing.assert_allclose(res["measured_q"][ticks:], res["q"][: len(p) - ticks],
                                   atol=1e-15)  # fmt: skip
    with pytest.raises(ValueError, match="estimate_delay"):
        _flight(estimate_delay=0.15)
    from hqsym.bindings.runtime import CController, vehicle_run

    with pytest.raises(ValueError, match="estimate delay"):
        vehicle_run(CController(default_design().default_params()), CF, np.zeros((1, 19)),
                    np.zeros(13), 2, 2, 1e-3, CF.inertia, CF.rate_gain, np.zeros(3),
                    delay=129)  # fmt: skip


def _flight_of(sc: object) -> dict[str, np.ndarray]:
    from hqsym.simulation.scenario import fly

    return fly(sc)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- gusts


def test_a_one_cosine_gust() -> None:
    g = Gust((2.0, 0.0, -1.0), start=1.0, duration=0.5)
    a = g.at(np.array([0.99, 1.0, 1.25, 1.4999, 1.5, 3.0]))
    np.testing.assert_allclose(a[:, 0], [0.0, 0.0, 2.0, 0.0, 0.0, 0.0], atol=1e-6)
    assert a[2, 2] == pytest.approx(-1.0)
    calm = _flight(duration=0.6)
    gust = _flight(duration=0.6, gusts=(Gust((3.0, 0.0, 0.0), 0.3, 0.2),))
    before = calm["t"] <= 0.3
    assert np.array_equal(calm["p"][before], gust["p"][before])
    assert gust["p"][-1, 0] > calm["p"][-1, 0] + 1e-3


# ---------------------------------------------------------------------------- [variations]


def test_the_sampler_is_deterministic_includes_nominal_and_respects_the_table() -> None:
    v = Variations.parse({"mass": [0.9, 1.25], "motor": {"values": [2, 4]},
                          "motor_effectiveness": [0.7, 1.0], "estimate_delay": 0.01,
                          "gyro_range": {"values": [1000, 2000]},
                          "wind": [[-1, 1], 0.5, {"values": [-0.2, 0.2]}]})  # fmt: skip
    assert v.dimension == 6
    a, b = v.sample(9, seed=4), v.sample(9, seed=4)
    assert a == b and a != v.sample(9, seed=5)
    assert a[0] == Variation() and a[0].is_nominal and len(a) == 9
    for m in a[1:]:
        assert 0.9 <= m.mass <= 1.25 and 0.7 <= m.motor_effectiveness <= 1.0
        assert m.motor in (2, 4) and m.gyro_range in (1000.0, 2000.0)
        assert m.estimate_delay == 0.01 and m.wind[1] == 0.5 and m.wind[2] in (-0.2, 0.2)
        assert -1 <= m.wind[0] <= 1
    assert {m.motor for m in a[1:]} == {2, 4} and {m.gyro_range for m in a[1:]} == {1000, 2000}
    assert v.sample(1, 0) == [Variation()]
    # one spec for every axis: each axis its own coordinate
    w = Variations.parse({"gyro_bias": [-0.5, 0.5]})
    assert w.dimension == 3 and len({m.gyro_bias for m in w.sample(4, 0)[1:]}) == 3


def test_a_variation_applies_to_the_vehicle_and_the_simulator() -> None:
    sc = builtin("step")
    m = Variation(mass=1.2, inertia=0.9, motor_time_constant=0.03, motor=3,
                  motor_effectiveness=0.8, battery_thrust_scale=0.9, estimate_delay=0.004,
                  gyro_noise=0.02, gyro_bias=(0.5, 0, 0), gyro_range=1000.0, wind=(1, 0, 0),
                  gust_peak=(0, 2, 0), gust_start=1, gust_duration=0.5)  # fmt: skip
    out = m.apply(sc)
    v = out.vehicle
    assert v.mass == pytest.approx(1.2 * sc.vehicle.mass)
    assert v.inertia == pytest.approx(tuple(0.9 * x for x in sc.vehicle.inertia))
    assert v.motor_time_constant == 0.03 and v.gyro_range == 1000.0
    assert v.motor_effectiveness == (1.0, 1.0, 0.8, 1.0) and v.battery_thrust_scale == 0.9
    assert out.disturbance == (1.0, 0.0, 0.0) and out.estimate_delay == 0.004
    assert out.gyro_noise == 0.02 and out.gyro_bias == (0.5, 0.0, 0.0)
    assert out.gusts == (Gust((0.0, 2.0, 0.0), 1.0, 0.5),)
    assert Variation().apply(sc) is sc
    res = _flight_of(replace(out, duration=0.2))
    assert res["w_gyro"].shape == res["w"].shape


@pytest.mark.parametrize(
    "table, word",
    [
        ({"speed": [1, 2]}, "speed"),
        ({"mass": [1.2, 0.9]}, "mass"),
        ({"mass": [0.9, 1.1, 1.2]}, "mass"),
        ({"mass": "heavy"}, "mass"),
        ({"mass": [0.01, 1.0]}, "mass[0]"),
        ({"motor": 5}, "motor"),
        ({"motor": {"values": [1.5]}}, "motor"),
        ({"motor": [1, 4]}, "motor"),
        ({"gyro_range": {"values": []}}, "gyro_range.values"),
        ({"gyro_range": {"list": [1]}}, "gyro_range"),
        ({"estimate_delay": 0.2}, "estimate_delay"),
        ({"wind": [[0, 1], 0, 0, 0]}, "wind"),
        ({"wind": [0, [2, 1], 0]}, "wind[1]"),
        ({"gyro_noise": math.inf}, "gyro_noise"),
    ],
)  # fmt: skip
def test_bad_variations_raise_one_line_naming_the_key(table: dict, word: str) -> None:
    with pytest.raises(VariationError) as exc:
        Variations.parse(table)
    text = str(exc.value)
    assert "\n" not in text and word in text, text


def test_variations_in_files_and_on_the_command_line(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    sc = parse_scenario({"reference": {"kind": "hover"}, "vehicle": {"preset": "crazyflie"},
                         "variations": {"mass": [0.9, 1.1]}})  # fmt: skip
    assert sc.variations is not None and sc.variations.dimension == 1
    Path("bad.toml").write_text("[variations]\nmass = [2, 1]\n")
    Path("extra.toml").write_text("[variations]\nmass = 1.0\n[other]\n")
    Path("v.toml").write_text('[vehicle]\npreset = "crazyflie"\n[variations]\nwind = "x"\n')
    Path("s.toml").write_text('[reference]\nkind = "hover"\n[vehicle]\npreset = "crazyflie"\n'
                              "[variations]\nmotor = 7\n")  # fmt: skip
    base = ["tune", "--vehicle", "crazyflie", "--scenarios", "step", "--out", "t.toml"]
    for argv, word in ((base + ["--variations", "bad.toml"], "mass"),
                       (base + ["--variations", "extra.toml"], "only a [variations]"),
                       (base + ["--variations", "nosuch.toml"], "nosuch.toml"),
                       (["tune", "--vehicle", "v.toml", "--scenarios", "step", "--out", "t.toml"],
                        "wind"),
                       (["tune", "--vehicle", "crazyflie", "--scenarios", "s.toml", "--out",
                         "t.toml"], "motor"),
                       (base + ["--objective", "mean"], "--objective"),
                       (base + ["--objective", "cvar:0"], "cvar"),
                       (base + ["--samples", "0"], "--samples"),
                       (base + ["--rate-fraction", "1.5"], "--rate-fraction")):  # fmt: skip
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1 and word in err, (argv, err)


# ---------------------------------------------------------------------------- envelope


def test_the_envelope_fixes_b_max_and_keeps_every_candidate_inside_the_rules() -> None:
    d = default_design()
    assert CF.disturbance_envelope == (2.5, 2.5, 2.5)
    sp = space_for(d, CF, dict(DEFAULT_SPACE))
    assert dict(sp.base)["b_max"] == 2.5
    assert sp.lo[sp.names.index("K")] == pytest.approx(2.75)
    rng = np.random.default_rng(0)
    for u in [np.zeros(6), np.ones(6), *rng.random((40, 6))]:
        prm = sp.params(u)  # Design.params checks every rule: none breaks
        d.check_params(prm, "float32")
        assert prm.b_max == 2.5 and prm.K >= 2.75 - 1e-12
        assert math.sqrt(3) * (prm.L + prm.K) <= (1 - ASSUMPTION4_MARGIN) * prm.g + 1e-9
        assert prm.z_max >= 3 * prm.K - 1e-12
    # no envelope: the design's own b_max, K from the space
    none = space_for(d, replace(CF, disturbance_envelope=(0.0, 0.0, 0.0)), dict(DEFAULT_SPACE))
    assert dict(none.base)["b_max"] == 0.5 and none.lo[none.names.index("K")] == 0.55
    with pytest.raises(ValueError, match="disturbance_envelope 5.5"):
        space_for(d, replace(CF, disturbance_envelope=(0.0, 5.5, 0.0)), dict(DEFAULT_SPACE))
    with pytest.raises(ValueError, match="b_max"):
        space_for(d, CF, {"b_max": (1.0, 3.0)})
    # K fixed (not searched): raised above the envelope
    kp_only = space_for(d, CF, {"kp": (1.0, 10.0)})
    assert kp_only.params([0.5]).K == pytest.approx(2.75)
    for bad in ((-1.0, 0.0, 0.0), (0.0, math.nan, 0.0), (1.0, 1.0)):
        with pytest.raises(VehicleError, match="disturbance_envelope"):
            Vehicle(disturbance_envelope=bad)  # type: ignore[arg-type]


def test_generate_refuses_a_configuration_below_the_envelope(tmp_path: Path, capsys,
                                                             monkeypatch) -> None:  # fmt: skip
    from hqsym.codegen.crazyflie import check_envelope

    monkeypatch.chdir(tmp_path)
    Path("low.toml").write_text("kp = 7.5\nb_max = 1.0\nK = 1.2\n")
    rc = main(["generate", "--crazyflie-config", "low.toml", "--out", "g", "--no-verify"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "low.toml" in err and "b_max = 1" in err and "envelope 2.5" in err, err
    assert not Path("g").exists()
    Path("ok.toml").write_text("kp = 7.5\nb_max = 2.5\nK = 2.75\nz_max = 8.25\nL = 1.0\n")
    check_envelope(default_design(), "ok.toml")  # passes


# ---------------------------------------------------------------------------- objective


def test_a_body_rate_beyond_the_fraction_of_the_gyro_range_is_penalised() -> None:
    sc = builtin("step")
    m = {"altitude_lost_m": 0.0, "time_within_5cm_s": 1.0, "final_error_m": 0.0,
         "max_body_rate_deg_s": 0.85 * sc.vehicle.gyro_range, "saturation_share": 0.0,
         "nan_count": 0}  # fmt: skip
    w = Weights()
    free = scenario_cost(m, sc, w, rate_fraction=0.9)
    assert free == pytest.approx(1.0 + 0.85)
    held = scenario_cost(m, sc, w, rate_fraction=0.8)
    assert held - free == pytest.approx(RATE_PENALTY + 1000 * 0.05)
    # the member's own gyro range counts
    small = replace(sc, vehicle=replace(sc.vehicle, gyro_range=1000.0))
    assert scenario_cost(m, small, w, 0.9) > RATE_PENALTY


def test_worst_and_cvar() -> None:
    c = [1.0, 5.0, 2.0, 9.0, 3.0]
    assert aggregate(c) == 9.0 and aggregate(c, "worst") == 9.0
    assert aggregate(c, "cvar:0.2") == 9.0
    assert aggregate(c, "cvar:0.4") == 7.0
    assert aggregate(c, "cvar:1") == 4.0
    for bad in ("cvar", "cvar:0", "cvar:1.5", "mean"):
        with pytest.raises(ValueError, match="objective"):
            aggregate(c, bad)


def test_the_budget_is_split_exactly() -> None:
    for budget in range(10, 700, 7):
        for n in (1, 2, 6):
            pop, gens, extra = population(budget, n)
            assert pop >= 5 and gens >= 1 and 0 <= extra < pop
            assert pop * (gens + 1) + extra == budget
    assert population(480, 6) == (48, 9, 0) and population(20, 6) == (6, 2, 2)
    with pytest.raises(ValueError, match="at least 10"):
        population(9, 2)


# ---------------------------------------------------------------------------- a small tune


def test_tune_over_a_family_improves_the_worst_case_deterministically() -> None:
    family = Variations.parse({"mass": [0.9, 1.25], "motor": {"values": [1, 2, 3, 4]},
                               "motor_effectiveness": [0.8, 1.0],
                               "wind": [[-1, 1], 0, 0]})  # fmt: skip
    sc = replace(builtin("recover-120"), duration=3.0)
    counts: list[tuple[int, int]] = []
    kw = dict(budget=13, seed=2, workers=2, space={"kp": (0.5, 40.0), "kq": (1.0, 80.0)},
              variations=family, samples=3, verify_n=10)  # fmt: skip
    a = tune(CF, [sc], progress=lambda k, n: counts.append((k, n)), **kw)  # type: ignore[arg-type]
    b = tune(CF, [sc], **kw)  # type: ignore[arg-type]
    assert a.params == b.params and a.objective == b.objective
    # the budget is what it says: 13 = 5 (1 + 1) + 3, a screen of 8 then one generation of 5
    assert a.evaluations == 13 and counts[-1] == (13, 13) and all(n == 13 for _, n in counts)
    worst_before = max(a.costs_before[sc.name])
    worst_after = max(a.costs_after[sc.name])
    assert a.objective == pytest.approx(worst_after) and a.objective_before == worst_before
    assert worst_after < 0.5 * worst_before
    assert len(a.family_after[sc.name]) == 3 and a.members[sc.name][0] == "nominal"
    assert a.params.b_max == 2.5 and a.params.K >= 2.75 - 1e-12
    assert a.verify_passed is True


def test_the_rate_loops_lead_is_the_adapters() -> None:
    """With lead_motor_tau and lead_ratio, the torque is des + (1/r - 1) (des - lp), lp the
    backward-Euler low-pass of des with time constant r tau over the controller tick, clipped
    at tauMax after; des is the rate loop's torque, clipped first. Recomputed from the log."""
    lead = replace(CF, lead_motor_tau=0.03, lead_ratio=0.3)
    res = _flight(vehicle=lead, w0=(3.0, -2.0, 1.0))
    J, kw, lim = np.array(CF.inertia), CF.rate_gains[0], np.array(CF.torque_limits)
    dt = 1.0 / CF.controller_rate
    a, boost = dt / (0.3 * 0.03 + dt), 1.0 / 0.3 - 1.0
    lp = np.zeros(3)
    for k in range(len(res["t"])):
        wm = res["w_gyro"][k]
        des = np.clip(J * kw * (res["omega"][k] - wm) + np.cross(wm, J * wm), -lim, lim)
        lp = lp + a * (des - lp)
        tau = np.clip(des + boost * (des - lp), -lim, lim)
        np.testing.assert_allclose(res["torque"][k], tau, rtol=1e-12, atol=1e-18)
    plain = _flight(w0=(3.0, -2.0, 1.0))
    assert not np.array_equal(plain["torque"], res["torque"])


def test_the_shipped_searchs_budget_counts_what_scipy_evaluates() -> None:
    """``--search N`` of the tuning example makes exactly the evaluations it records: SciPy's own
    count of objective calls under the example's settings, and the shipped TOML's header."""
    import importlib.util
    import re

    from scipy.optimize import differential_evolution

    spec = importlib.util.spec_from_file_location(
        "crazyflie_robust_sitl", ROOT / "examples" / "tuning" / "crazyflie_robust_sitl.py"
    )
    assert spec is not None and spec.loader is not None
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    n = len(ex.SPACE)
    for budget in (100, 480, 600):
        calls = [0]

        def mapper(fn: Any, xs: Any, calls: list[int] = calls) -> list[float]:
            out = [fn(x) for x in xs]
            calls[0] += len(out)
            return out

        differential_evolution(lambda x: float(np.sum(x**2)), [(-1.0, 1.0)] * n, seed=0,
                               popsize=3, maxiter=ex.search_generations(budget) - 1, tol=0,
                               atol=0, polish=False, updating="deferred", workers=mapper,
                               x0=np.full(n, 0.1), init="sobol")  # fmt: skip
        assert calls[0] == ex.search_evaluations(budget)
    header = (ROOT / "hqsym" / "tuned" / "crazyflie.toml").read_text().splitlines()[:3]
    searched = int(re.search(r"--search (\d+)", header[1]).group(1))  # type: ignore[union-attr]
    recorded = int(re.search(r"after (\d+) evaluations", header[2]).group(1))  # type: ignore[union-attr]
    assert (searched, recorded) == (600, 640) and recorded == ex.search_evaluations(searched)

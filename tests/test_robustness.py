"""``hqsym study margins`` and ``hqsym study robustness`` (hqsym.simulation.robustness).

The firmware comes from ``CRAZYFLIE_FIRMWARE_DIR`` (as in tests/test_peers.py); without it the
tests that fly skip, saying so.

* the search: a grid, then the bisection of its first failing interval, on made-up pass/fail
  curves (one crossing, none, a failure at 0, a curve that passes again);
* margins on a small grid (two controllers, the step, a coarse tolerance) agree with direct
  flights: the flight at the reported margin ends within 5 cm, the one at the first failure does
  not, and a non-monotone search's "passes again" value passes;
* the matrix on a tiny subset writes its files, and its verdicts are the definition applied to
  its rows, read from the CSV it wrote;
* bad options exit 2 with one line, before any flight; so does a missing firmware.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from hqsym.cli import main
from hqsym.designs.vehicle import preset
from hqsym.simulation import peers, robustness
from hqsym.tools import firmware
from tests.helpers import needs_firmware_sitl as needs_fw


@pytest.mark.parametrize(
    ("passes", "margin", "failure", "again", "beyond"),
    [
        (lambda ms: ms <= 37, 37, 38, None, False),  # one crossing
        (lambda ms: True, 100, None, None, True),  # never fails in the range
        (lambda ms: ms > 0, None, 0, 10, False),  # fails at 0 only: passes again
        (lambda ms: ms <= 23 or ms >= 60, 23, 24, 60, False),  # passes again later
        (lambda ms: ms < 0, None, 0, None, False),  # fails everywhere
    ],
)  # fmt: skip
def test_the_search_is_a_grid_then_a_bisection(
    passes: object, margin: int | None, failure: int | None, again: int | None, beyond: bool
) -> None:
    flown: list[int] = []

    def fly(ms: int) -> bool:
        flown.append(ms)
        return bool(passes(ms))  # type: ignore[operator]

    s = robustness._search(fly, 100, 10, 1)
    assert (s["margin_ms"], s["first_failure_ms"], s["passes_again_ms"], s["beyond_range"]) == (
        margin, failure, again, beyond)  # fmt: skip
    assert len(flown) == len(set(flown))  # each value flown once
    assert flown[:11] == list(range(0, 101, 10))  # the whole grid first
    assert len(flown) <= 11 + math.ceil(math.log2(10))


@needs_fw
def test_margins_agree_with_direct_flights(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                           ) -> None:  # fmt: skip
    out = tmp_path / "m"
    argv = ["study", "margins", "--controllers", "hqsym", "mellinger", "--scenarios", "step",
            "--grid-ms", "25", "--tolerance-ms", "4", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "margins: 1/4 hqsym step motor time constant" in err and "margins: 4/4" in err
    for name in ("margins_table.csv", "margins_table.md", "margins.png", "margins_summary.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "margins_summary.json").read_text())
    assert summary["tolerance_ms"] == 4 and summary["grid_ms"] == 25
    searches = {(s["controller"], s["quantity"]): s for s in summary["searches"]}
    exe = peers.build_sitl()

    def ends(controller: str, quantity: str, ms: int) -> bool:
        lag = ms if quantity == "motor_lag" else 0
        vfile = peers.write_vehicle(peers.peers_vehicle(lag / 1000), tmp_path / f"v{lag}.txt")
        delay = ms / 1000 if quantity == "estimate_delay" else 0.0
        row = peers.fly(exe, peers.Flight(controller, "step", 0.0, lag / 1000), vfile,
                        options=peers.SitlOptions(estimate_delay=delay))  # fmt: skip
        return robustness.ends_within_5cm(row)

    for quantity in robustness.QUANTITIES:
        s = searches[("hqsym", quantity)]
        m, f = s["margin_ms"], s["first_failure_ms"]
        assert m is not None and f is not None and 0 < f - m <= 4, s
        assert ends("hqsym", quantity, m) and not ends("hqsym", quantity, f), s
        # every flight the search made is in its record, margin and failure among them
        assert [m, True] in s["flights"] and [f, False] in s["flights"]
    # Mellinger chatters on ideal motors and does not end within 5 cm at 0 ms, but does at the
    # first grid value above: reported as failing at 0 and passing again, not as a margin
    s = searches[("mellinger", "motor_lag")]
    assert s["margin_ms"] is None and s["first_failure_ms"] == 0, s
    assert s["passes_again_ms"] == 25 and ends("mellinger", "motor_lag", 25)
    table = list(csv.DictReader((out / "margins_table.csv").open()))
    assert [r["controller"] for r in table] == ["hqsym", "mellinger"]
    md = (out / "margins_table.md").read_text()
    assert "| mellinger | step | fails at 0; passes again at 25" in md


def _holds(row: dict[str, str]) -> bool:
    """The definition of a holding flight, from a CSV row, independently of the module."""
    bound = 40.0 if row["scenario"] == "circle-yaw-flip" else 20.0
    final = float(row["final_err_m"])
    return (int(row["nan_ticks"]) == 0 and math.isfinite(final) and final <= 0.05
            and float(row["late_rate_rms_dps"]) < bound
            and row["supervisor_cut"] == "none")  # fmt: skip


@needs_fw
def test_the_matrix_verdicts_follow_the_definition(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r"
    argv = ["study", "robustness", "--controllers", "hqsym", "pid", "mellinger", "--rows",
            "nominal", "lag30", "spin-z", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "robustness: 1/6 true nominal: hqsym" in err and "robustness: 6/6 kalman spin-z" in err
    for name in ("robustness_table.csv", "robustness_table.md", "robustness_summary.json"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "robustness_table.csv").open()))
    summary = json.loads((out / "robustness_summary.json").read_text())
    # 2 chains x 3 controllers x (3 + 3 + 1 flights: the spin row flies its spin alone)
    assert len(rows) == len(summary["rows"]) == 2 * 3 * 7
    assert {r["scenario"] for r in rows if r["variation"] == "spin-z"} == {"spin-z"}
    chains = {(r["chain"], r["estimator"], r["imu"]) for r in rows}
    assert chains == {("true", "true", "raw"), ("kalman", "kalman", "bmi088")}
    for r in rows:
        assert (r["holds"] == "True") == _holds(r), r
    verdicts = 0
    for cell in summary["cells"]:
        mine = [r for r in rows if (r["variation"], r["controller"], r["chain"])
                == (cell["variation"], cell["controller"], cell["estimator"])]  # fmt: skip
        assert cell["holds"] == all(_holds(r) for r in mine) and cell["flights"] == len(mine)
        verdicts += cell["holds"]
        if cell["holds"]:
            assert cell["worst_t_within_5cm_s"] == max(float(r["t_within_5cm_s"]) for r in mine)
    assert verdicts == sum(n for chain in summary["held"].values() for n in chain.values())
    # the best of a row: the holding cell with the shortest worst time within 5 cm
    for chain in ("true", "kalman"):
        for v in ("nominal", "lag30", "spin-z"):
            cells = [c for c in summary["cells"] if (c["estimator"], c["variation"]) == (chain, v)]
            best = [c for c in cells if c["best"]]
            holding = [c for c in cells if c["holds"]]
            assert len(best) == (1 if holding else 0)
            if holding:
                fastest = min(c["worst_t_within_5cm_s"] for c in holding)
                assert best[0]["worst_t_within_5cm_s"] == fastest
    md = (out / "robustness_table.md").read_text()
    assert md.count("| variation | hqsym | pid | mellinger |") == 2 and "### kalman" in md
    assert "| **rows held** |" in md


BAD = [
    (["study", "margins", "--controllers", "px4"], "controller 'px4'"),
    (["study", "margins", "--scenarios", "loop"], "scenario 'loop'"),
    (["study", "margins", "--tolerance-ms", "0"], "tolerance_ms = 0"),
    (["study", "margins", "--grid-ms", "20", "--tolerance-ms", "30"], "tolerance_ms = 30"),
    (["study", "margins", "--grid-ms", "151"], "grid_ms = 151"),
    (["study", "margins", "--rows", "nominal"], "--rows: only study robustness"),
    (["study", "margins", "--format", "arrow"], "CSV only"),
    (["study", "robustness", "--rows", "lag60"], "variation 'lag60'"),
    (["study", "robustness", "--estimators", "ukf"], "estimator 'ukf'"),
    (["study", "robustness", "--estimator", "kalman"], "robustness flies both"),
    (["study", "robustness", "--tolerance-ms", "2"], "--tolerance-ms: only study margins"),
    (["study", "rate", "--controllers", "hqsym"], "--controllers: only study margins"),
    (["study", "noise", "--config", "x.toml"], "--config: only study peers"),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "says"), BAD, ids=lambda a: " ".join(a) if isinstance(a, list)
                         else "")  # fmt: skip
def test_bad_options_exit_2_in_one_line(argv: list[str], says: str, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1, captured.err
    assert says in captured.err and captured.err.startswith("hqsym study: error: ")
    assert not (tmp_path / "o" / "margins_vehicles").exists()  # nothing flown


@pytest.mark.parametrize("study", ["margins", "robustness"])
def test_without_the_firmware_one_line(study: str, tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    monkeypatch.setenv(firmware.ENV_VAR, str(tmp_path / "nowhere"))
    assert main(["study", study, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"study {study} needs the Crazyflie firmware" in err


def test_the_variations_are_the_issues() -> None:
    """One change each from the nominal; the wind and the gust within the preset's envelope."""
    names = [v.name for v in robustness.VARIATIONS]
    assert names == ["nominal", "lag20", "lag30", "lag40", "lag50", "mass+25", "mass-15",
                     "battery0.85", "wind", "gust", "inertia0.7", "inertia1.5", "motor1-80",
                     "delay20", "gyro-noise", "gyro-bias+0.5", "gyro-bias-0.5", "spin-x",
                     "spin-y", "spin-z"]  # fmt: skip
    envelope = preset("crazyflie").disturbance_envelope
    by = {v.name: v for v in robustness.VARIATIONS}
    assert 0 < by["wind"].wind[0] <= envelope[0] and by["wind"].wind[1:] == (0.0, 0.0)
    gust = by["gust"].gust
    assert gust is not None and 0 < gust[0] <= envelope[0]
    nominal = by["nominal"]
    for v in robustness.VARIATIONS[1:]:
        changed = [k for k in ("mass", "lag", "battery", "effectiveness", "inertia", "wind",
                               "gust", "estimate_delay", "gyro_noise", "gyro_bias", "scenarios")
                   if getattr(v, k) != getattr(nominal, k)]  # fmt: skip
        assert len(changed) == 1 or changed == ["gyro_bias"], (v.name, changed)
    assert robustness.ESTIMATORS["kalman"] == peers.SitlOptions(estimator="kalman", imu="bmi088")

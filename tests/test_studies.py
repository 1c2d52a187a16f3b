"""The studies (issue 4, part 2): noise ordering, global convergence, disturbance rejection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hqsym import studies
from hqsym.params import Params


@pytest.fixture(scope="module")
def noise(tmp_path_factory: pytest.TempPathFactory):
    return studies.noise_study(tmp_path_factory.mktemp("noise"))


def _row(result, start: str, law: str):
    return next(r for r in result["rows"] if r["start"] == start and r["law"] == law)


def test_noise_makes_discontinuous_feedback_chatter(noise) -> None:
    hybrid = _row(noise, "180deg", "hybrid")["jumps"]
    disc = _row(noise, "180deg", "discontinuous")["jumps"]
    assert disc >= 10 * max(1, hybrid)


def test_continuous_feedback_unwinds_and_hybrid_does_not(noise) -> None:
    cont = _row(noise, "unwind", "continuous")
    hyb = _row(noise, "unwind", "hybrid")
    assert cont["angle_travelled_deg"] > 270.0
    assert hyb["angle_travelled_deg"] < 180.0
    assert hyb["jumps"] >= 1 and cont["jumps"] == 0
    assert hyb["time_to_10deg_s"] < cont["time_to_10deg_s"]
    for f in noise["files"]:
        assert Path(f).stat().st_size > 0


def test_fifty_random_initial_states_all_converge(tmp_path: Path) -> None:
    """Within 60 s since the integrator's box (the paper's unbounded z needed up to 78 s)."""
    result = studies.global_study(tmp_path, n=50, duration=60.0, workers=2)
    assert result["converged"] == 50, result["worst"]
    assert (tmp_path / "global_settling_histogram.png").stat().st_size > 10_000
    assert (tmp_path / "global_study.csv").read_text().count("\n") == 51


def test_disturbance_rejection(tmp_path: Path) -> None:
    r = studies.disturbance_study(tmp_path)
    assert r["p0_at_60s_m"] < 1e-3
    assert r["z_err_at_60s"] < 1e-2  # about 7e-3 at 60 s, as the issue says
    # z within 1e-3 of K atanh(b/K) by 120 s holds once b1 settles at b: started at b1 = b it
    # does (3e-6); started at b1 = 0 the estimate settles elsewhere (b1 - b is free in Theorem 1)
    # and a residual of ~5e-3 persists on the moving reference (see the study's statement)
    assert r["with_b1_0_equal_b_z_err_final"] < 1e-3
    assert r["with_b1_0_equal_b_p0_final_m"] < 1e-5
    assert r["z_err_max_after_100s"] < 1e-2 and r["p0_max_after_100s_m"] < 1e-3
    # beyond K (Assumption 3 violated) the paper's z grows without bound; the clamp holds it
    assert r["beyond_K_z_final_unclamped"] > 100.0
    assert r["beyond_K_z_final_clamped"] == Params().z_max  # held on its box by the projection
    assert (tmp_path / "disturbance_rejection.png").stat().st_size > 10_000


def test_rate_study_finds_the_slowest_rate(tmp_path: Path) -> None:
    r = studies.rate_study(tmp_path, rates=(500, 50, 4, 2))
    assert r["slowest_rate_hz"] == 4
    assert all(x["jumps"] == 0 for x in r["rows"] if x["rate_hz"] >= 4)
    assert np.isfinite([x["final_error_m"] for x in r["rows"] if x["rate_hz"] == 4]).all()


def test_global_study_on_a_dask_local_cluster(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed", reason="optional extra hqsym[cluster]")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:  # fmt: skip
        with distributed.Client(cluster) as client:
            via_dask = studies.global_study(tmp_path / "dask", n=8, duration=20.0, dask=client)
    via_pool = studies.global_study(tmp_path / "pool", n=8, duration=20.0, workers=2)
    a = (tmp_path / "dask" / "global_study.csv").read_text()
    b = (tmp_path / "pool" / "global_study.csv").read_text()
    assert a == b  # the same tasks, the same results
    assert via_dask["n"] == via_pool["n"] == 8


def test_lee_comparison(tmp_path: Path) -> None:
    rows = studies.lee_comparison(tmp_path)["rows"]

    def get(case: str, model: str, ctl: str):
        return next(r for r in rows if (r["case"], r["model"], r["controller"]) ==
                    (case, model, ctl))  # fmt: skip

    for model in ("rate", "rigid"):
        # exactly at 180 deg the geometric controller has no error to act on and stays there
        assert get("180deg", model, "lee")["final_error_deg"] > 179.0
        assert get("180deg", model, "hybrid")["time_to_10deg_s"] < 3.0
        # with noise it escapes, later than the hybrid one
        noisy_lee = get("180deg+noise", model, "lee")["time_to_10deg_s"]
        assert noisy_lee > get("180deg+noise", model, "hybrid")["time_to_10deg_s"]
    assert (tmp_path / "lee_comparison.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", ["noise", "lee", "rate", "global", "disturbance", "margins",
                                  "robustness", "peers"])  # fmt: skip
def test_every_study_prints_tables_of_its_summary(name: str) -> None:
    """``hqsym study NAME`` prints tables, not its JSON: on each recorded summary of docs/data,
    every row of every list of rows is a table line, with its values (4 significant digits)."""
    import json

    from hqsym.simulation.studies import format_study

    root = Path(__file__).resolve().parents[1]
    result = json.loads((root / "docs" / "data" / f"study_{name}.json").read_text())["result"]
    text = format_study(name, result)
    assert not text.lstrip().startswith("{") and ("| " in text or name == "peers")
    lines = text.splitlines()
    rows = {"margins": result.get("rows"), "robustness": None, "peers": None}.get(name)
    if name not in ("margins", "robustness", "peers"):
        for key, value in result.items():
            if isinstance(value, list) and value and isinstance(value[0], dict):
                rows = value
                for r in value:
                    first = next(v for v in r.values() if not isinstance(v, dict))
                    shown = f"{first:.4g}" if isinstance(first, float) else str(first)
                    assert any(ln.startswith(f"| {shown} |") for ln in lines), (key, r)
                assert sum(ln.startswith("| ") for ln in lines) >= len(value) + 1
            elif isinstance(value, (int, float)) and not isinstance(value, bool):
                assert f"| {key} | {value:.4g} |" in text
    elif name == "margins":
        assert rows and sum(ln.startswith("| ") for ln in lines) == len(rows) + 1
    elif name == "robustness":
        chains = {c["estimator"] for c in result["cells"]}
        assert all(f"{c}:" in lines for c in chains)
        variations = {c["variation"] for c in result["cells"]}
        assert sum(ln.startswith("| ") and "---" not in ln for ln in lines) >= \
            len(chains) * (len(variations) + 1)  # fmt: skip
    elif name == "peers":  # aligned columns, a line per flight (strict JSON: NaN read as null)
        for r in result["rows"]:
            assert any(ln.split()[:2] == [r["controller"], r["scenario"]] for ln in lines), r
    if name == "disturbance":  # a bar inside a cell is escaped: the table keeps its columns
        assert "| statement | With \\|b_i\\| < K" in text

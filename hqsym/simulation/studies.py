"""Studies that show the controller's claims with numbers and figures (``hqsym study ...``).

* :func:`noise_study`: hybrid (``delta = 0.5``) vs discontinuous (``delta -> 0``, i.e.
  ``h = sign(eta1)``) vs continuous (``h`` fixed, ``delta -> 1``) feedback under attitude noise,
  from 180 deg (chattering) and from ``h eta1 = -0.9`` (unwinding), docs/studies.md.
* :func:`global_study`: many random initial states, all cores (process pool).
* :func:`disturbance_study`: constant disturbance rejection, and windup beyond ``K``.
* :func:`rate_study`: the slowest controller rate that still converges without spurious jumps.
* :func:`lee_comparison`: the hybrid controller against the Lee geometric baseline (C) from
  180 deg, with and without noise, on the rate model and on the rigid-body model.

Every study writes PNG figures and a CSV beside its summary and returns the summary as a dict.
Attitude errors are measured against ``q0`` on the true state (``2 acos|eta1|``). Every study takes
``design`` (default: the paper's) and flies it at its default parameters.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hqsym.designs.design import Design, default_design, load_design
from hqsym.simulation.sim import (
    Scenario,
    angle_travelled,
    first_time_below,
    paper_scenario,
    position_error,
    simulate,
    true_attitude_error,
)
from hqsym.symbolic.reference import Hover

__all__ = [
    "LAWS",
    "disturbance_study",
    "format_study",
    "global_study",
    "lee_comparison",
    "noise_study",
    "rate_study",
]

LAWS: dict[str, float] = {"hybrid": 0.5, "discontinuous": 1e-6, "continuous": 1.0 - 1e-6}
"""``delta`` of each feedback: hysteresis 0.5; ``1e-6`` is ``h = sign(eta1)``; ``1 - 1e-6`` keeps
``h`` fixed (the jump set ``h eta1 <= -delta`` is then practically empty)."""


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _designed(sc: Scenario, design: Design | None, **params: float) -> Scenario:
    """``sc`` flown by ``design`` (default: the paper's) at its defaults overridden by
    ``params``."""
    d = design if design is not None else default_design()
    return replace(sc, design=d, params=d.params(**params))


def _c(sc: Scenario) -> str:
    """The compiled controller of ``sc``'s design: double when it emits double, else float32."""
    return "c" if sc.design is None or "double" in sc.design.precisions else "c-f32"


@lru_cache(maxsize=8)
def _load(path: str | None) -> Design:
    """The design of a worker process: loaded once per process from its file."""
    return default_design() if path is None else load_design(path)


def _design_path(design: Design | None) -> str | None:
    """How a worker finds ``design``: ``None`` for the paper's, else the file it was loaded
    from."""
    if design is None or design.is_default:
        return None
    if design.source is None:
        raise ValueError(
            f"design {design.prefix!r} was not loaded from a file; the worker processes load "
            "a design by its path (use hqsym.design.load_design)"
        )
    return str(design.source.path)


def _marks(n: int, k: int) -> tuple[int, int]:
    """Marker positions for curve ``k``: a dozen per curve, staggered so that markers of
    coinciding curves do not cover each other."""
    every = max(1, n // 12)
    return (k * every // 3, every)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    """A study's table, one row per dict: CSV at ``path``, or Parquet or Arrow beside it (the
    extension changed) when :func:`hqsym.tableio.writing` chose that format; returns the path."""
    from hqsym.bindings import tableio

    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = tableio.current_format()
    if fmt != "csv":
        columns = {name: [row[name] for row in rows] for name in rows[0]}
        return tableio.write_table(tableio.with_format(path, fmt), columns, fmt)
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    return tableio.write_atomic(path, text.getvalue())


def _save(fig: Any, path: Path) -> None:
    """``fig`` as the PNG ``path``, atomically (:func:`hqsym.tableio.replacing`)."""
    from hqsym.bindings import tableio

    with tableio.replacing(path) as tmp:
        fig.savefig(tmp, dpi=120)


# ---------------------------------------------------------------------------- noise


def _noise_case(
    start: str, law: str, sigma_q: float, duration: float, seed: int, design: Design | None
) -> Scenario:
    if start == "180deg":
        q0 = (0.0, 0.0, 0.0, 1.0)  # yaw 180 deg from the hover reference: eta1 = 0
    else:
        q0 = (-0.9, 0.0, 0.0, math.sqrt(1 - 0.81))  # h eta1 = -0.9 with h(0) = +1
    sc = Scenario(
        reference=Hover(), h0=1.0, duration=duration, q0=q0, noise=(0.0, 0.0, sigma_q), seed=seed
    )
    return _designed(sc, design, delta=LAWS[law])


def noise_study(
    out_dir: str | Path,
    sigma_q: float = 0.05,
    duration: float = 20.0,
    seed: int = 0,
    design: Design | None = None,
) -> dict[str, Any]:
    """Jumps, time to 10 deg and angle travelled for the three feedbacks from both starts."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    runs: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for start in ("180deg", "unwind"):
        for law in LAWS:
            sc = _noise_case(start, law, sigma_q, duration, seed, design)
            res = simulate(sc, _c(sc))
            err = true_attitude_error(res, sc.params, sc.design)
            res["att_err"] = err
            res["travel"] = angle_travelled(res)
            runs[(start, law)] = res
            t10 = first_time_below(res, err, math.radians(10.0))
            i10 = int(np.searchsorted(res["t"], t10)) if math.isfinite(t10) else -1
            rows.append(
                {
                    "start": start,
                    "law": law,
                    "delta": LAWS[law],
                    "jumps": int(res["jumps"][-1]),
                    "time_to_10deg_s": t10,
                    # the rotation it took to get within 10 deg (the maneuver), and in all
                    "angle_travelled_deg": float(np.degrees(res["travel"][i10])),
                    "angle_travelled_total_deg": float(np.degrees(res["travel"][-1])),
                    "final_att_err_deg": float(np.degrees(err[-1])),
                }
            )
    _write_csv(out / "noise_study.csv", rows)
    plt = _plt()
    colors = {"hybrid": "tab:green", "discontinuous": "tab:red", "continuous": "tab:blue"}
    # distinct line styles and markers: no curve hides under another where they coincide
    styles = {"hybrid": dict(ls="-", marker="o"), "discontinuous": dict(ls="--", marker="s"),
              "continuous": dict(ls=":", marker="^")}  # fmt: skip
    fig, axes = plt.subplots(2, 1, figsize=(8, 6))
    for k, law in enumerate(LAWS):
        res = runs[("180deg", law)]
        m = res["t"] <= 0.6
        axes[0].step(res["t"][m], res["h"][m] + 0.04 * (k - 1), where="post", color=colors[law],
                     label=f"{law} ({int(res['jumps'][-1])} jumps)", lw=1,
                     ls=styles[law]["ls"])  # fmt: skip
        axes[1].plot(res["t"], np.degrees(res["att_err"]), color=colors[law], lw=1,
                     markevery=_marks(len(res["t"]), k), ms=4, label=law,
                     **styles[law])  # fmt: skip
    axes[0].set_ylabel("h (first 0.6 s, offset for legibility)")
    axes[0].legend(loc="center right")
    axes[1].legend(loc="upper right")
    axes[0].set_title(f"From 180 deg with attitude noise sigma = {sigma_q}: chattering of h")
    axes[1].set_ylabel("attitude error vs q0 [deg]")
    axes[1].set_xlabel("time [s]")
    fig.tight_layout()
    _save(fig, out / "noise_chattering.png")
    plt.close(fig)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for k, law in enumerate(LAWS):
        res = runs[("unwind", law)]
        every = _marks(len(res["t"]), k)
        axes[0].plot(res["t"], np.degrees(res["att_err"]), color=colors[law], label=law,
                     markevery=every, ms=4, **styles[law])  # fmt: skip
        axes[1].plot(res["t"], np.degrees(res["travel"]), color=colors[law], label=law,
                     markevery=every, ms=4, **styles[law])  # fmt: skip
    axes[0].set_title("From h eta1 = -0.9: unwinding under continuous feedback")
    axes[0].set_ylabel("attitude error vs q0 [deg]")
    axes[0].legend()
    axes[1].legend()
    axes[1].set_ylabel("angle travelled [deg]")
    axes[1].set_xlabel("time [s]")
    fig.tight_layout()
    _save(fig, out / "noise_unwinding.png")
    plt.close(fig)
    return {"rows": rows, "files": sorted(str(p) for p in out.glob("noise_*"))}


# ---------------------------------------------------------------------------- global


def _random_scenario(i: int, seed: int, duration: float, design: Design | None = None) -> Scenario:
    rng = np.random.default_rng([seed, i])
    q = rng.normal(size=4)
    d = rng.normal(size=3)
    v = rng.normal(size=3)
    return replace(
        _designed(paper_scenario(duration=duration), design),
        h0=float(rng.choice([-1.0, 1.0])),
        q0=tuple(q / np.linalg.norm(q)),  # uniform on S^3: all attitudes, upside down included
        p_offset=tuple(5.0 * rng.uniform() ** (1 / 3) * d / np.linalg.norm(d)),
        v0=tuple(3.0 * rng.uniform() ** (1 / 3) * v / np.linalg.norm(v)),
        b=tuple(rng.uniform(-0.5, 0.5, size=3)),  # |b_i| <= 0.5 K
    )


def _global_task(args: tuple[int, int, float, str | None]) -> dict[str, Any]:
    i, seed, duration, design_path = args
    sc = _random_scenario(i, seed, duration, _load(design_path))
    res = simulate(sc, _c(sc))
    err = position_error(res)
    # no measurement noise here, so the controller's eta1 is the true one (against q0)
    att = 2 * np.arccos(np.clip(np.abs(res["eta1"]), 0.0, 1.0))
    ok = (err < 0.01) & (att < math.radians(1.0))
    t_settle = first_time_below(res, ~ok, 0.5) if ok[-1] else math.nan
    return {
        "index": i,
        "h0": sc.h0,
        "initial_att_err_deg": float(np.degrees(att[0])),
        "p0_norm": float(np.linalg.norm(sc.p_offset)),
        "v0_norm": float(np.linalg.norm(sc.v0)),
        "converged": bool(ok[-1]),
        "settling_time_s": t_settle,
        "final_error_m": float(err[-1]),
        "jumps": int(res["jumps"][-1]),
    }


def global_study(
    out_dir: str | Path,
    n: int = 1000,
    duration: float = 60.0,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    dask: Any = None,
    design: Design | None = None,
) -> dict[str, Any]:
    """``n`` random initial states through a process pool (all cores by default), or through a
    Dask cluster: ``dask`` is a scheduler address or a ``distributed.Client`` (optional extra
    ``hqsym[cluster]``). The tasks and results are the same either way. A user's ``design`` must
    come from :func:`~hqsym.design.load_design`: each worker loads it from its file."""
    path = _design_path(design)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = [(i, seed, duration, path) for i in range(n)]
    rows: list[dict[str, Any]] = []
    if dask is not None:
        from distributed import Client, as_completed  # untyped optional dependency

        client: Any = dask if isinstance(dask, Client) else Client(dask)  # type: ignore[no-untyped-call]
        futures = client.map(_global_task, tasks, pure=False)
        for k, fut in enumerate(as_completed(futures)):  # type: ignore[no-untyped-call]
            rows.append(fut.result())
            if progress is not None:
                progress(k + 1, n)
        rows.sort(key=lambda r: int(r["index"]))
        if client is not dask:
            client.close()
    else:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count()) as pool:
            for k, row in enumerate(pool.map(_global_task, tasks, chunksize=max(1, n // 64))):
                rows.append(row)
                if progress is not None:
                    progress(k + 1, n)
    _write_csv(out / "global_study.csv", rows)
    settle = np.array([r["settling_time_s"] for r in rows if r["converged"]])
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(settle):
        ax.hist(settle, bins=40, color="tab:green")
    ax.set_xlabel("settling time to |p0| < 1 cm and attitude error < 1 deg [s]")
    ax.set_ylabel("runs")
    ax.set_title(f"{len(settle)} of {n} random initial states converged within {duration:g} s")
    fig.tight_layout()
    _save(fig, out / "global_settling_histogram.png")
    plt.close(fig)
    worst = sorted(rows, key=lambda r: -(r["settling_time_s"] if r["converged"] else math.inf))
    return {
        "n": n,
        "converged": int(sum(r["converged"] for r in rows)),
        "fraction": float(np.mean([r["converged"] for r in rows])),
        "settling_median_s": float(np.median(settle)) if len(settle) else math.nan,
        "settling_max_s": float(settle.max()) if len(settle) else math.nan,
        "worst": worst[:5],
    }


# ---------------------------------------------------------------------------- disturbance


def disturbance_study(
    out_dir: str | Path,
    b: tuple[float, float, float] = (0.3, -0.2, 0.1),
    duration: float = 120.0,
    design: Design | None = None,
) -> dict[str, Any]:
    """The paper's circle with a constant ``b`` (``|b_i| < K``), and once beyond ``K``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = replace(_designed(paper_scenario(duration=duration), design), b=b, yaw_offset=0.0)
    res = simulate(sc, _c(sc))
    K = sc.params.K
    z_star = K * np.arctanh(np.asarray(b) / K)
    err = position_error(res)
    z_err = np.max(np.abs(res["z"] - z_star), axis=1)
    # the same with the estimate started at the true bias: b1 need not converge to b (Theorem 1
    # leaves b1 - b free); when it does not, the feed-forward error -1/2 R0^T Gamma^T D_v0 R (b1 -
    # b) on the moving reference leaves a small periodic residual in p0 and z
    from hqsym.bindings.runtime import CController

    informed = CController(sc.params, sc.options, "double" if _c(sc) == "c" else "float32",
                           design=sc.design)  # fmt: skip
    informed.set_state_field("b1", b)
    res_b = simulate(sc, informed)
    z_err_b = np.max(np.abs(res_b["z"] - z_star), axis=1)
    # beyond K: Assumption 3 violated; the runtime's anti-windup clamp off, then on
    beyond = (1.5, 0.0, 0.0)
    wild = simulate(replace(sc, b=beyond, params=sc.params.replace(z_max=0.0)), _c(sc))
    clamped = simulate(replace(sc, b=beyond), _c(sc))
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].semilogy(res["t"], err, label="|b_i| < K")
    axes[0].set_ylabel("|p0| [m]")
    for i in range(3):
        axes[1].plot(res["t"], res["z"][:, i], label=f"z_{'xyz'[i]}")
        axes[1].axhline(z_star[i], color="k", ls=":", lw=0.8)
    axes[1].set_ylabel("z [m/s^2] (dotted: K atanh(b/K))")
    axes[1].legend()
    axes[2].plot(wild["t"], wild["z"][:, 0], label="b_x = 1.5 K, no clamp: z grows without bound")
    axes[2].plot(clamped["t"], clamped["z"][:, 0],
                 label=f"same, projected onto the box z_max = {sc.params.z_max:g}")  # fmt: skip
    axes[2].set_ylabel("z_x [m/s^2]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend()
    fig.tight_layout()
    _save(fig, out / "disturbance_rejection.png")
    plt.close(fig)
    t = res["t"]
    summary = {
        "b": b,
        "z_star": z_star.tolist(),
        "p0_at_60s_m": float(err[np.searchsorted(t, 60.0)]),
        "p0_final_m": float(err[-1]),
        "z_err_at_60s": float(z_err[np.searchsorted(t, 60.0)]),
        "z_err_final": float(z_err[-1]),
        "z_err_max_after_100s": float(z_err[t > 100.0].max()),
        "p0_max_after_100s_m": float(err[t > 100.0].max()),
        "b1_final": res["b1"][-1].tolist(),
        "with_b1_0_equal_b_z_err_final": float(z_err_b[-1]),
        "with_b1_0_equal_b_p0_final_m": float(position_error(res_b)[-1]),
        "statement": (
            "With |b_i| < K, p0 -> 0 to a residual of about 3e-4 m and z -> K atanh(b/K) to "
            "about 5e-3: b1 settles at a value != b (Theorem 1 leaves b1 - b free), and on the "
            "moving reference the resulting feed-forward error persists. Started at b1 = b, the "
            "residuals drop to ~1e-6. Beyond K (Assumption 3 violated) the paper's z grows "
            "without bound and p0 does not converge; the projection holds z on its box z_max."
        ),
        "beyond_K_z_final_unclamped": float(wild["z"][-1, 0]),
        "beyond_K_z_final_clamped": float(clamped["z"][-1, 0]),
        "beyond_K_p0_final_m": float(position_error(wild)[-1]),
    }
    _write_csv(out / "disturbance_study.csv", [{k: str(v) for k, v in summary.items()}])
    return summary


# ---------------------------------------------------------------------------- sample rate


def rate_study(
    out_dir: str | Path,
    rates: tuple[int, ...] = (500, 250, 125, 50, 25, 20, 10, 8, 5, 4, 2),
    design: Design | None = None,
) -> dict[str, Any]:
    """The paper's scenario at decreasing controller rates (simulation at 1 kHz)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    runs = {}
    for rate in rates:
        for h0 in (1.0, -1.0):
            sc = replace(_designed(paper_scenario(h0=h0, duration=30.0), design), ctrl_rate=rate)
            res = simulate(sc, _c(sc))
            err = position_error(res)
            runs[(rate, h0)] = res
            converged = bool(np.all(np.isfinite(err)) and err[-1] < 0.01)
            rows.append({"rate_hz": rate, "h0": h0, "final_error_m": float(err[-1]),
                         "jumps": int(res["jumps"][-1]), "converged": converged})  # fmt: skip
    ok_rates = [r for r in rates if all(x["converged"] and x["jumps"] == 0 for x in rows
                                        if x["rate_hz"] == r)]  # fmt: skip
    slowest = min(ok_rates) if ok_rates else None
    _write_csv(out / "rate_study.csv", rows)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    for rate in rates:
        res = runs[(rate, 1.0)]
        ax.semilogy(res["t"], np.maximum(position_error(res), 1e-6), label=f"{rate} Hz", lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|p0| [m], h(0) = +1")
    ax.set_title(f"Controller rate: slowest that converges without jumps = {slowest} Hz")
    ax.legend(ncol=2, fontsize=8)
    fig.tight_layout()
    _save(fig, out / "rate_study.png")
    plt.close(fig)
    return {"rows": rows, "slowest_rate_hz": slowest}


# ---------------------------------------------------------------------------- Lee baseline


def _error_to_reference(res: dict[str, np.ndarray]) -> np.ndarray:
    """Angle between the vehicle's attitude and the reference attitude [rad]."""
    d = np.abs(np.sum(res["q"] * res["qd"], axis=1))
    out: np.ndarray = 2 * np.arccos(np.clip(d, 0.0, 1.0))
    return out


def lee_comparison(
    out_dir: str | Path,
    sigma_q: float = 0.05,
    duration: float = 10.0,
    seed: int = 0,
    design: Design | None = None,
) -> dict[str, Any]:
    """Hybrid vs the Lee geometric controller from a 180 deg yaw error at hover, without and with
    attitude noise, on the rate model (rate commands) and on the rigid-body model (hybrid through
    the rate loop, Lee's firmware torque output)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    curves: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]] = {}
    for case, noise in (("180deg", 0.0), ("180deg+noise", sigma_q)):
        models: tuple[tuple[Literal["rate", "rigid"], tuple[tuple[str, str], ...]], ...] = (
            ("rate", (("hybrid", "hybrid"), ("lee", "lee"))),
            ("rigid", (("hybrid", "hybrid"), ("lee", "lee-torque"))),
        )
        for model, pairs in models:
            for name, kind in pairs:
                sc = _designed(Scenario(reference=Hover(), duration=duration,
                                        q0=(0.0, 0.0, 0.0, 1.0), noise=(0.0, 0.0, noise),
                                        seed=seed, model=model), design)  # fmt: skip
                res = simulate(sc, _c(sc) if kind == "hybrid" else kind)
                err = _error_to_reference(res)
                travel = angle_travelled(res)
                t10 = first_time_below(res, err, math.radians(10.0))
                curves[(case, model, name)] = (res["t"], np.degrees(err))
                rows.append({"case": case, "model": model, "controller": name,
                             "time_to_10deg_s": t10,
                             "final_error_deg": float(np.degrees(err[-1])),
                             "angle_travelled_deg": float(np.degrees(travel[-1])),
                             "jumps": int(res["jumps"][-1])})  # fmt: skip
    _write_csv(out / "lee_comparison.csv", rows)
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True, sharey=True)
    for i, case in enumerate(("180deg", "180deg+noise")):
        for j, model_name in enumerate(("rate", "rigid")):
            ax = axes[i, j]
            for name, color in (("hybrid", "tab:green"), ("lee", "tab:purple")):
                t, e = curves[(case, model_name, name)]
                ax.plot(t, e, color=color, label=name)
            ax.set_title(f"{case}, {model_name} model")
            ax.set_ylabel("attitude error vs reference [deg]")
            ax.axhline(10.0, color="gray", ls="--", lw=0.8)
    axes[0, 0].legend()
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    fig.tight_layout()
    _save(fig, out / "lee_comparison.png")
    plt.close(fig)
    return {"rows": rows}


def _cell(value: Any) -> str:
    """A table cell: floats with 4 significant digits, lists of numbers in brackets, None as -."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    return str(value).replace("|", "\\|")  # a bar inside a cell is escaped


def _rows_table(rows: list[dict[str, Any]]) -> list[str]:
    """A Markdown table of ``rows``: the columns whose values are scalars or number lists."""
    cols = [k for k in rows[0] if all(not isinstance(r.get(k), dict) for r in rows)]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_cell(r.get(k)) for k in cols) + " |" for r in rows]
    return lines


def format_study(name: str, result: dict[str, Any]) -> str:
    """What ``hqsym study NAME`` prints on stdout: its summary as tables (the JSON goes to
    ``NAME_summary.json``). The SITL studies print their own tables (peers: a row per flight;
    margins: a row per controller and scenario; robustness: a matrix per estimator chain); the
    others a table of their scalar figures and one per list of rows."""
    if name == "peers":
        from hqsym.simulation.peers import format_table

        return format_table(result).rstrip("\n") + "\n"
    if name == "margins":
        from hqsym.simulation.robustness import format_margins_markdown

        return format_margins_markdown(result["rows"], list(result["ranges_ms"]))
    if name == "robustness":
        from hqsym.simulation.robustness import format_robustness_markdown

        chains = list(dict.fromkeys(c["estimator"] for c in result["cells"]))
        return "\n".join(f"{chain}:\n\n" + format_robustness_markdown(result["cells"], chain)
                         for chain in chains)  # fmt: skip

    def scalar(v: Any) -> bool:
        return not isinstance(v, (dict, list)) or (
            isinstance(v, list) and all(isinstance(x, (int, float)) for x in v))  # fmt: skip

    scalars = {k: v for k, v in result.items() if scalar(v)}
    lines: list[str] = [f"study {name}", ""]
    if scalars:
        lines += ["| figure | value |", "|---|---|"]
        lines += [f"| {k} | {_cell(v)} |" for k, v in scalars.items()]
        lines.append("")
    for key, value in result.items():
        if isinstance(value, list) and value and all(isinstance(r, dict) for r in value):
            lines += [f"{key}:", "", *_rows_table(value), ""]
    return "\n".join(lines)

"""The paper's experiment (Section VI, docs/studies.md): two runs, its Figures 5 and 6, a summary.

``run_paper(out_dir, controller="c")`` simulates the pinned scenario once with ``h(0) = 1`` and once
with ``h(0) = -1``, writes ``fig5_euler_angles.png``, ``fig6_position_error.png``, one CSV per run
(with the scenario as JSON beside it) and returns the summary rows.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hqsym.bindings import tableio
from hqsym.designs.design import Design, default_design
from hqsym.simulation.sim import (
    Scenario,
    first_time_below,
    paper_scenario,
    position_error,
    save_results,
)
from hqsym.simulation.sim import simulate as run_sim
from hqsym.symbolic import so3
from hqsym.symbolic.params import Params

__all__ = ["PaperRun", "euler_angles", "fig5", "fig6", "format_summary", "run_paper", "yaw_error"]


@dataclass(frozen=True)
class PaperRun:
    """Summary of one run of the paper's experiment."""

    h0: float
    time_to_1cm: float
    """first time after which |p0| stays below 1 cm [s]"""
    error_10s: float
    error_final: float
    jumps: int
    yaw_turn_deg: float
    """signed yaw rotation of the vehicle relative to the reference over the run [deg]"""

    @property
    def direction(self) -> str:
        """``+e3`` or ``-e3``: the sense of the yaw turn (e3 points down)."""
        return "+e3" if self.yaw_turn_deg > 0 else "-e3"


def euler_angles(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw [deg] (z-y-x) per row of ``q``, yaw unwrapped."""
    e = so3.quat_to_euler_zyx(q)
    e[:, 2] = np.unwrap(e[:, 2])
    out: np.ndarray = np.degrees(e)
    return out


def yaw_error(res: dict[str, np.ndarray]) -> np.ndarray:
    """Vehicle yaw minus reference yaw [deg], unwrapped continuously from the start."""
    yaw = so3.quat_to_euler_zyx(res["q"])[:, 2]
    yaw_d = so3.quat_to_euler_zyx(res["qd"])[:, 2]
    out: np.ndarray = np.degrees(np.unwrap(yaw - yaw_d))
    return out


def _summary(res: dict[str, np.ndarray], h0: float) -> PaperRun:
    err = position_error(res)
    t = res["t"]
    yerr = yaw_error(res)
    return PaperRun(
        h0=h0,
        time_to_1cm=first_time_below(res, err, 0.01),
        error_10s=float(err[np.searchsorted(t, 10.0)]) if t[-1] >= 10.0 else math.nan,
        error_final=float(err[-1]),
        jumps=int(res["jumps"][-1]),
        yaw_turn_deg=float(yerr[-1] - yerr[0]),
    )


def _figures(
    runs: dict[float, dict[str, np.ndarray]], out: Path, design: Design | None = None
) -> list[Path]:
    paths = []
    for fig, name in ((fig5(runs, design), "fig5_euler_angles.png"),
                      (fig6(runs, design), "fig6_position_error.png")):  # fmt: skip
        with tableio.replacing(out / name) as tmp:  # atomically: never a half-written figure
            fig.savefig(tmp, dpi=120)
        paths.append(out / name)
    return paths


_COLORS = {1.0: "tab:blue", -1.0: "tab:red"}


def _named(design: Design | None) -> str:
    return "" if design is None or design.is_default else f" (design {design.prefix})"


def fig5(runs: dict[float, dict[str, np.ndarray]], design: Design | None = None) -> Any:
    """The paper's Fig. 5 (Euler angles of both runs, the reference yaw under them) as a
    matplotlib figure; the legend sits beside the axes, over no data."""
    from matplotlib.figure import Figure  # (no pyplot: no global figure registry, no GUI)

    named, colors = _named(design), _COLORS
    fig = Figure(figsize=(9, 7))
    axes = fig.subplots(3, 1, sharex=True)
    for h0, res in runs.items():
        e = euler_angles(res["q"])
        ed = euler_angles(res["qd"])
        for i, name in enumerate(("roll", "pitch", "yaw")):
            if i == 2 and h0 == next(iter(runs)):  # the reference under the curves, wide and pale
                axes[i].plot(res["t"], ed[:, 2], color="0.75", lw=5, zorder=1, label="reference")
            axes[i].plot(res["t"], e[:, i], color=colors[h0], lw=1.3, zorder=2,
                         label=f"h(0) = {h0:+.0f}")  # fmt: skip
            axes[i].set_ylabel(f"{name} [deg]")
    handles, labels = axes[2].get_legend_handles_labels()
    # the legend beside the axes, where it covers no data
    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(0.80, 0.5), frameon=False)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(
        f"Fig. 5: Euler angles, initial yaw 179 deg from the reference{named}\n"
        "(yaw unwrapped: the h(0) = -1 run turns the other way and ends 360 deg above)"
    )
    # fixed margins (tight_layout measured every label: half a second a figure)
    fig.subplots_adjust(left=0.09, right=0.79, bottom=0.08, top=0.89, hspace=0.12)
    return fig


def fig6(runs: dict[float, dict[str, np.ndarray]], design: Design | None = None) -> Any:
    """The paper's Fig. 6 (position error of both runs, log scale fitted to every point to the
    end of the run) as a matplotlib figure."""
    from matplotlib.figure import Figure

    named, colors = _named(design), _COLORS
    fig = Figure(figsize=(9, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for h0, res in runs.items():
        err = res["p"] - res["pd"]
        norm = np.linalg.norm(err, axis=1)
        shown = norm > 0  # a log axis: the exact zero at t = 0 is left out, not plunged into
        axes[0].semilogy(res["t"][shown], norm[shown], color=colors[h0],
                         label=f"h(0) = {h0:+.0f}")  # fmt: skip
        for i, ls in enumerate(("-", "--", ":")):
            axes[1].plot(res["t"], err[:, i], ls, color=colors[h0], lw=1,
                         label=f"{'xyz'[i]}, h(0) = {h0:+.0f}")  # fmt: skip
    axes[0].axhline(0.01, color="gray", lw=0.8, ls="--", label="1 cm")
    positive = np.concatenate([np.linalg.norm(r["p"] - r["pd"], axis=1) for r in runs.values()])
    positive = positive[positive > 0]
    if positive.size:  # every point of both curves inside, to the end of the run
        axes[0].set_ylim(0.5 * float(positive.min()), 2.0 * max(float(positive.max()), 0.01))
    axes[0].set_ylabel("|p - pd| [m]")
    axes[1].set_ylabel("p - pd [m]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    fig.suptitle(f"Fig. 6: position error{named}")
    fig.subplots_adjust(left=0.09, right=0.80, bottom=0.09, top=0.93, hspace=0.12)
    return fig


def run_paper(
    out_dir: str | Path,
    controller: str = "c",
    duration: float = 30.0,
    design: Design | None = None,
    params: Params | None = None,
    meanwhile: Callable[[], None] | None = None,
) -> tuple[list[PaperRun], list[Path]]:
    """Both runs of the experiment with ``design`` (default: the paper's) at ``params`` (default:
    the design's defaults); returns the summaries and the files written.

    The figures are drawn in a child process (forked, where the platform forks) while this one
    writes the tables and then calls ``meanwhile`` (the demo checks the generated code there):
    matplotlib's import and drawing take most of the time, and a second core does them."""
    d = design if design is not None else default_design()
    prm = params if params is not None else d.default_params()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs: dict[float, dict[str, np.ndarray]] = {}
    scenarios: dict[float, Scenario] = {}
    summaries = []
    # Lee has no logic variable: its h(0) = -1 run would repeat the first one
    for h0 in (1.0,) if controller == "lee" else (1.0, -1.0):
        scenarios[h0] = paper_scenario(h0=h0, duration=duration, design=d, params=prm)
        runs[h0] = run_sim(scenarios[h0], controller)
        summaries.append(_summary(runs[h0], h0))
    with _background(_figures, runs, out, d) as figures:
        tables = [save_results(runs[h0], sc, out / f"paper_h0_{'plus' if h0 > 0 else 'minus'}.csv")
                  for h0, sc in scenarios.items()]  # fmt: skip
        files = [f for t in tables for f in (t, t.with_suffix(".json"))]  # each with its scenario
        if meanwhile is not None:
            meanwhile()
    return summaries, files + figures.result()


class _Pending:
    """The result of a call made by :func:`_background`."""

    def __init__(self, future: Any = None, value: Any = None) -> None:
        self._future, self._value = future, value

    def result(self) -> Any:
        """The call's return value (its exception raised here)."""
        return self._future.result() if self._future is not None else self._value


@contextlib.contextmanager
def _background(fn: Callable[..., Any], *args: Any) -> Iterator[_Pending]:
    """``fn(*args)`` in a forked child process while the block runs (in this process, after the
    block, where fork is unavailable); the block's end waits for the child."""
    import multiprocessing

    if "fork" not in multiprocessing.get_all_start_methods():
        pending = _Pending()
        yield pending
        pending._value = fn(*args)
        return
    import sys
    from concurrent.futures import ProcessPoolExecutor

    for stream in (sys.stdout, sys.stderr):  # the child must not write what is buffered here
        if stream is not None:
            stream.flush()
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
        pending = _Pending(pool.submit(fn, *args))
        yield pending
        pending.result()  # (the block's error, if any, wins: this line is not reached)


def format_summary(rows: list[PaperRun]) -> str:
    """The printed summary table."""
    lines = [
        "| h(0) | time to 1 cm [s] | error at 10 s [mm] | final error [mm] | jumps | yaw turn |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.h0:+.0f} | {r.time_to_1cm:.2f} | {1e3 * r.error_10s:.2f} | "
            f"{1e3 * r.error_final:.3f} | {r.jumps} | {r.yaw_turn_deg:+.0f} deg ({r.direction}) |"
        )
    return "\n".join(lines) + "\n"

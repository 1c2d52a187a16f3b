"""The figures show their data: every plotted series lies inside its axes, no legend covers a
data point, and a user's design is named in the titles."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hqsym.design import Design
from hqsym.sim import paper_scenario, simulate
from hqsym.simulation.experiments import fig5, fig6


@pytest.fixture(scope="module")
def runs() -> dict[float, dict[str, np.ndarray]]:
    return {h0: simulate(paper_scenario(h0=h0, duration=30.0), "symbolic") for h0 in (1.0, -1.0)}


def series_outside(fig: Any) -> list[str]:
    """Every line's points that fall outside its axes' limits (positive values only on a log
    axis): '<axes title or ylabel>: <label>' for each offending series."""
    bad = []
    for ax in fig.axes:
        x0, x1 = sorted(ax.get_xlim())
        y0, y1 = sorted(ax.get_ylim())
        for line in ax.get_lines():
            x, y = (np.asarray(a, float) for a in line.get_data())
            if len(x) < 3:  # a horizontal/vertical guide line (axhline) spans the axes
                continue
            ok = np.isfinite(y)
            out = (x[ok] < x0) | (x[ok] > x1) | (y[ok] < y0) | (y[ok] > y1)
            if np.any(out):
                bad.append(f"{ax.get_ylabel()}: {line.get_label()} ({int(out.sum())} points)")
    return bad


def legends_over_data(fig: Any) -> list[str]:
    """Legends whose box (in display coordinates) contains a plotted point of any axes."""
    fig.canvas.draw()
    bad = []
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
    for leg in legends:
        box = leg.get_window_extent()
        for ax in fig.axes:
            for line in ax.get_lines():
                pts = ax.transData.transform(np.column_stack(line.get_data()))
                inside = ((pts[:, 0] > box.x0) & (pts[:, 0] < box.x1) & (pts[:, 1] > box.y0)
                          & (pts[:, 1] < box.y1))  # fmt: skip
                if np.any(inside):
                    bad.append(f"legend over {ax.get_ylabel()}: {line.get_label()}")
    return bad


def test_fig6_shows_both_curves_to_the_end(runs: dict[float, dict[str, np.ndarray]]) -> None:
    fig = fig6(runs)
    assert series_outside(fig) == [] and legends_over_data(fig) == []
    ax = fig.axes[0]
    for line in ax.get_lines()[:2]:  # both error curves: their final point is on the plot
        t, e = line.get_data()
        assert t[-1] > 29.9 and ax.get_ylim()[0] < e[-1] < ax.get_ylim()[1]


def test_fig5_legend_covers_no_data_and_the_reference_is_distinct(
    runs: dict[float, dict[str, np.ndarray]],
) -> None:
    fig = fig5(runs)
    assert series_outside(fig) == [] and legends_over_data(fig) == []
    yaw = fig.axes[2]
    ref = [ln for ln in yaw.get_lines() if ln.get_label() == "reference"][0]
    curves = [ln for ln in yaw.get_lines() if ln.get_label().startswith("h(0)")]
    # drawn beneath the curves, wider, and in another colour
    assert all(ref.get_zorder() < c.get_zorder() for c in curves)
    assert all(ref.get_linewidth() >= 3 * c.get_linewidth() for c in curves)
    assert all(ref.get_color() != c.get_color() for c in curves)


def test_a_users_design_is_named_in_the_titles(runs: dict[float, dict[str, np.ndarray]]) -> None:
    d = Design(prefix="mine")
    for make in (fig5, fig6):
        assert "design mine" in make(runs, d)._suptitle.get_text()
        assert "design" not in make(runs)._suptitle.get_text().split(":")[0]

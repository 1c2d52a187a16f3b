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


# ------------------------------------------------------------------ limits computed from the data


def test_log_limits_hold_every_positive_value_within_whole_decades() -> None:
    from hqsym.simulation.axis_limits import log_limits

    # the smallest positive value 6.05e-6 (the start's 0 is left out), the largest 0.6: the
    # decades 1e-6 and 1; a guide line at 5 cm changes neither
    series = [np.array([0.0, 6.05e-6, 2.5e-5]), np.array([0.6, 0.1, np.nan])]
    assert log_limits(series, marks=(0.05,)) == (1e-6, 1.0)
    # a value on a decade keeps a decade below it, so it is not drawn on the frame
    assert log_limits([np.array([1e-3, 0.2])]) == (1e-4, 1.0)
    assert log_limits([np.zeros(3)]) == (1e-4, 1.0)  # nothing positive: the default


def test_recovery_limits_span_the_recoveries_and_name_who_falls() -> None:
    from hqsym.simulation.axis_limits import recovery_limits

    t = np.linspace(0.0, 10.0, 1001)
    traces = {
        "dips": 1.0 - 0.5 * np.exp(-t) * np.sin(3 * t).clip(0),  # lowest 1 - 0.5 * ...
        "overshoots": 1.0 + 0.4 * np.exp(-t) * np.sin(2 * t).clip(0),
        "falls": 1.0 - 4.905 * t**2,
    }  # free fall from 1 m: -489.5 m at 10 s
    axis = recovery_limits(traces, setpoint=1.0)
    lo = min(traces["dips"].min(), 1.0)
    hi = traces["overshoots"].max()
    pad = 0.1 * (hi - lo)
    assert axis.low == pytest.approx(lo - pad) and axis.high == pytest.approx(hi + pad)
    assert axis.fallen == {"falls": pytest.approx(-489.5)}
    # no flight recovers: the axis spans them all and none is off scale
    both = recovery_limits({"falls": traces["falls"]}, setpoint=1.0)
    assert both.low < -489.5 and both.high > 1.0 and both.fallen == {}


def test_rate_limits_scale_to_the_peak_and_draw_the_range_only_near_it() -> None:
    from hqsym.simulation.axis_limits import rate_limits

    small = rate_limits(np.array([[-12.0, 30.0, 0.0]]), 2000.0)
    assert small.limit == pytest.approx(1.15 * 30.0) and not small.show_range
    near = rate_limits(np.array([1500.0, -1900.0]), 2000.0)
    assert near.limit == pytest.approx(1.15 * 2000.0) and near.show_range
    beyond = rate_limits(np.array([2500.0]), 2000.0)
    assert beyond.limit == pytest.approx(1.15 * 2500.0) and beyond.show_range
    assert rate_limits(np.zeros(4), 2000.0).limit == 1.0  # a hover: the floor


def test_headroom_limits_leave_the_top_share_free() -> None:
    from hqsym.simulation.axis_limits import headroom_limits

    lo, hi = headroom_limits([np.array([0.02, 0.17])], marks=(0.193,), room=0.25, low=0.0)
    assert lo == 0.0 and (0.193 - lo) / (hi - lo) == pytest.approx(0.75)


def _flight(peak_rate_dps: float) -> tuple[Any, dict[str, np.ndarray]]:
    """A made-up flight of the crazyflie built-in step: the error decaying from 0.5 m, body rates
    peaking at ``peak_rate_dps``, motor 1 touching its limit at 0.1 s."""
    from hqsym.simulation.scenario import builtin

    sc = builtin("step")
    t = np.linspace(0.0, 5.0, 501)
    pd = np.tile([0.0, 0.0, -1.0], (t.size, 1))
    p = pd + np.outer(0.5 * np.exp(-2 * t), [1.0, 0.0, 0.0])
    w = np.radians(np.column_stack([peak_rate_dps * np.exp(-t) * np.sin(4 * t) / 0.6,
                                    np.zeros_like(t), np.zeros_like(t)]))  # fmt: skip
    limit = sc.vehicle.motor_thrust_limit
    thrust = np.tile([0.075, 0.074, 0.076, 0.073], (t.size, 1))
    thrust[10, 0] = limit
    return sc, {"t": t, "p": p, "pd": pd, "w": w, "motor_thrust": thrust}


@pytest.mark.parametrize("peak", [30.0, 1900.0])
def test_simulate_figure_scales_the_rates_and_keeps_legends_off_data(peak: float) -> None:
    import matplotlib.pyplot as plt

    from hqsym.simulation.scenario import figure

    sc, res = _flight(peak)
    fig = figure(sc, res, "step")
    try:
        assert series_outside(fig) == [] and legends_over_data(fig) == []
        rates = fig.axes[2]
        top = rates.get_ylim()[1]
        peak_drawn = max(np.abs(ln.get_ydata()).max() for ln in rates.get_lines()
                         if len(ln.get_xdata()) > 2)  # fmt: skip
        guides = [ln.get_ydata()[0] for ln in rates.get_lines() if len(ln.get_xdata()) == 2]
        if peak < 1000:  # 30 deg/s: the axis within a factor 2 of it, the range only named
            assert peak_drawn < top < 2 * peak_drawn and guides == []
            assert any("off scale" in t.get_text() for t in rates.get_legend().get_texts())
        else:  # near the range: drawn, within view
            assert sorted(guides) == [-2000.0, 2000.0] and top > 2000.0
        # the motor panel's legend sits above its limit line
        motors = fig.axes[3]
        fig.canvas.draw()
        box = motors.get_legend().get_window_extent()
        limit_y = motors.transData.transform((0.0, sc.vehicle.motor_thrust_limit))[1]
        assert box.y0 > limit_y
    finally:
        plt.close(fig)

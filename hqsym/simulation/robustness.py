"""``hqsym study margins`` and ``hqsym study robustness``: flight-worthy off the nominal model.

Both fly the peers SITL (:mod:`hqsym.simulation.peers`): hqsym's adapter with its shipped defaults
(no PARAM writes unless ``hqsym_params`` are given) and the firmware's Lee, Mellinger, Brescianini
and PID controllers, compiled from ``$CRAZYFLIE_FIRMWARE_DIR``, on the peers vehicle (the
``crazyflie`` preset, true mass 4 % above the controllers' ``CF_MASS``).

**Ends within 5 cm** (:func:`ends_within_5cm`, the one definition both studies use): the flight
has no NaN tick and its final position error ``|p - pd|`` (at the scenario's last tick) is at most
:data:`END_TOLERANCE` = 0.05 m.

**Margins** (:func:`margins_study`): for each controller and scenario, the largest motor time
constant (whole ms in [0, 150]) and, separately (no lag), the largest estimate delay (whole ms in
[0, 100]: the SITL's ring) at which the flight still ends within 5 cm. A bisection assumes one
crossing, so each search first flies a coarse grid (every ``grid_ms``, 10 ms by default, and the
range's end), then bisects the first grid interval whose right end fails down to ``tolerance_ms``
(1 ms by default): the margin is the largest value found to pass below the first failure, the
first failure is the value just above it (within the tolerance). When a later grid value passes
again the search says so (``passes_again_ms``): the flight is not monotone in the quantity there,
and the margin is the first crossing's, not the largest value that passes. A search whose grid
never fails reports the range's end with ``beyond_range``; one that fails at 0 reports no margin.

**Robustness** (:func:`robustness_study`): :data:`VARIATIONS`, each one change from the nominal,
flown by every controller on the true state and on the firmware's Kalman estimate
(:data:`ESTIMATORS`), in recover-170, step and circle-yaw-flip +178 deg (the spin rows in their
spin). A flight **holds** (:func:`flight_holds`) when it ends within 5 cm, the supervisor never
cuts the motors, and its late body rate (the RMS ``|omega|`` over the last second,
``late_rate_rms_dps``) is below :data:`LATE_RATE_LIMIT_DPS` = 20 deg/s above the reference's own
rate (:data:`REFERENCE_RATE_DPS`: 0 in hover, 20 deg/s on the circle, which turns at 20 deg/s, so
the circle's bound is 40 deg/s; by the triangle inequality a flight within 20 deg/s RMS of the
reference's rate is within it). A cell holds when every flight of it holds; its figure of merit is
the worst altitude lost and the worst time to stay within 5 cm over its flights, and the best cell
of a row is the holding one with the shortest worst time within 5 cm (then the least altitude).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from hqsym.bindings import tableio
from hqsym.designs.vehicle import Vehicle, preset
from hqsym.simulation import firmware_tree as firmware
from hqsym.simulation import peers
from hqsym.simulation.peers import (
    CONTROLLERS,
    MASS_RATIO,
    SCENARIOS,
    SPIN_SCENARIOS,
    Flight,
    SitlOptions,
)

__all__ = [
    "END_TOLERANCE",
    "ESTIMATORS",
    "HOLD_SCENARIOS",
    "LATE_RATE_LIMIT_DPS",
    "QUANTITIES",
    "REFERENCE_RATE_DPS",
    "VARIATIONS",
    "Variation",
    "cell_text",
    "ends_within_5cm",
    "flight_failures",
    "flight_holds",
    "format_margins_markdown",
    "format_robustness_markdown",
    "margins_study",
    "parse_scenarios",
    "robustness_study",
    "scenario_label",
]

END_TOLERANCE = 0.05
"""[m] a flight "ends within 5 cm" when its final error is at most this (and no tick is NaN)."""
QUANTITIES: dict[str, tuple[str, int]] = {
    "motor_lag": ("motor time constant", 150),
    "estimate_delay": ("estimate delay", round(1000 * peers.MAX_ESTIMATE_DELAY)),
}
"""The margins searched: name -> (what, the range's end [ms]); each range starts at 0."""
LATE_RATE_LIMIT_DPS = 20.0
"""[deg/s] the late body rate a holding flight stays below, above the reference's own rate."""
REFERENCE_RATE_DPS: dict[str, float] = {"circle-yaw-flip": 20.0}
"""[deg/s] the reference's own body rate per scenario (0 when not listed: hover)."""
HOLD_SCENARIOS: tuple[tuple[str, float], ...] = (
    ("recover-170", 0.0),
    ("step", 0.0),
    ("circle-yaw-flip", 178.0),
)
"""The scenarios each robustness cell flies (the spin rows fly their spin instead)."""
ESTIMATORS: dict[str, SitlOptions] = {
    "true": SitlOptions(),
    "kalman": SitlOptions(estimator="kalman", imu="bmi088", kalman_start="true"),
}
"""The two chains of the matrix: the true state (raw IMU), and the firmware's extended Kalman filter
on 1 mm motion capture with the BMI088 driver's filters, started at the true attitude."""


def scenario_label(scenario: str, yaw_offset: float) -> str:
    """``recover-170``, ``circle-yaw-flip+178``: a scenario and its initial yaw offset."""
    return scenario + (f"{yaw_offset:+g}" if yaw_offset else "")


def parse_scenarios(labels: Sequence[str]) -> list[tuple[str, float]]:
    """The ``(scenario, yaw offset)`` of each label of :func:`scenario_label` (from
    :data:`~hqsym.simulation.peers.SCENARIOS` and :data:`~hqsym.simulation.peers.SPIN_SCENARIOS`);
    :class:`ValueError` in one line for an unknown one."""
    known = {scenario_label(s, y): (s, y) for s, y in (*SCENARIOS, *SPIN_SCENARIOS)}
    out = []
    for label in labels:
        if label not in known:
            raise ValueError(f"scenario {label!r}: one of {', '.join(known)}")
        out.append(known[label])
    return out


def ends_within_5cm(row: Mapping[str, Any]) -> bool:
    """The flight of ``row`` (:func:`hqsym.simulation.peers.fly`) has no NaN tick and ends at most
    :data:`END_TOLERANCE` from the reference."""
    final = row["final_err_m"]
    return (
        row["nan_ticks"] == 0
        and isinstance(final, (int, float))
        and math.isfinite(final)
        and final <= END_TOLERANCE
    )


def _late_rate_bound(scenario: str) -> float:
    return LATE_RATE_LIMIT_DPS + REFERENCE_RATE_DPS.get(scenario, 0.0)


def flight_failures(row: Mapping[str, Any]) -> list[str]:
    """Why the flight of ``row`` does not hold: ``nan``, ``final`` (does not end within 5 cm),
    ``rate`` (late body rate too high), ``cut`` (the supervisor cut the motors); empty when it
    holds."""
    why = []
    if row["nan_ticks"] != 0:
        why.append("nan")
    if not ends_within_5cm(row):
        why.append("final")
    late = row["late_rate_rms_dps"]
    if not (isinstance(late, (int, float)) and late < _late_rate_bound(row["scenario"])):
        why.append("rate")
    if row["supervisor_cut"] != "none":
        why.append("cut")
    return why


def flight_holds(row: Mapping[str, Any]) -> bool:
    """The flight of ``row`` holds: no NaN, ends within 5 cm, late body rate below
    :data:`LATE_RATE_LIMIT_DPS` above the reference's (:data:`REFERENCE_RATE_DPS`), no
    supervisor cut."""
    return not flight_failures(row)


def _check_controllers(controllers: Sequence[str]) -> list[str]:
    if not controllers:
        raise ValueError("controllers: at least one")
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"controller {c!r}: one of {', '.join(CONTROLLERS)}")
    return list(dict.fromkeys(controllers))


def _check_scenarios(scenarios: Sequence[tuple[str, float]]) -> list[tuple[str, float]]:
    if not scenarios:
        raise ValueError("scenarios: at least one")
    known = (*SCENARIOS, *SPIN_SCENARIOS)
    for s in scenarios:
        if tuple(s) not in known:
            raise ValueError(f"scenario {s!r}: one of "
                             f"{', '.join(scenario_label(*k) for k in known)}")  # fmt: skip
    return list(dict.fromkeys((str(s), float(y)) for s, y in scenarios))


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    table = io.StringIO(newline="")
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r))
    writer = csv.DictWriter(table, fieldnames=list(names))
    writer.writeheader()
    writer.writerows(rows)
    tableio.write_atomic(path, table.getvalue())


# ------------------------------------------------------------------------------ margins


def _search(passes: Callable[[int], bool], end_ms: int, grid_ms: int, tol_ms: int
            ) -> dict[str, Any]:  # fmt: skip
    """The coarse grid on [0, end_ms], then bisection of its first failing interval down to
    ``tol_ms``; ``passes(ms)`` flies one value (each value is flown once)."""
    seen: dict[int, bool] = {}

    def fly(ms: int) -> bool:
        if ms not in seen:
            seen[ms] = passes(ms)
        return seen[ms]

    grid = sorted({*range(0, end_ms + 1, grid_ms), end_ms})
    ok = [fly(ms) for ms in grid]
    first = next((i for i, good in enumerate(ok) if not good), None)
    out: dict[str, Any] = {"grid_ms": grid, "grid_passes": ok, "beyond_range": first is None}
    if first is None:
        margin, failure = end_ms, None
    elif first == 0:
        margin, failure = None, 0
    else:
        lo, hi = grid[first - 1], grid[first]
        while hi - lo > tol_ms:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if fly(mid) else (lo, mid)
        margin, failure = lo, hi
    later = [ms for ms, good in zip(grid, ok, strict=True)
             if good and failure is not None and ms > failure]  # fmt: skip
    out.update(margin_ms=margin, first_failure_ms=failure,
               passes_again_ms=later[0] if later else None,
               last_pass_ms=max((ms for ms, good in seen.items() if good), default=None),
               flights=[[ms, seen[ms]] for ms in sorted(seen)])  # fmt: skip
    return out


def margins_study(
    out_dir: str | Path,
    progress: Callable[[str], None] | None = None,
    hqsym_params: Mapping[str, float] | None = None,
    *,
    controllers: Sequence[str] = CONTROLLERS,
    scenarios: Sequence[tuple[str, float]] = SCENARIOS,
    quantities: Sequence[str] = tuple(QUANTITIES),
    grid_ms: int = 10,
    tolerance_ms: int = 1,
    options: SitlOptions | None = None,
) -> dict[str, Any]:
    """For each controller and scenario, the largest motor time constant and the largest estimate
    delay at which the flight still ends within 5 cm (see the module); writes
    ``margins_table.csv``, ``margins_table.md`` and ``margins.png`` to ``out_dir`` and returns
    the summary (``rows``: one per controller and scenario; ``searches``: each search's grid and
    flights ``[ms, ends within 5 cm]``).

    ``controllers``, ``scenarios``, ``quantities`` (of :data:`QUANTITIES`), ``grid_ms`` (the
    coarse grid's step, 1 to 150) and ``tolerance_ms`` (the bisection's, 1 to ``grid_ms``)
    reduce the study; ``options`` is the chain of every flight (its estimate delay must be 0:
    the delay search sets it). Raises :class:`hqsym.firmware.FirmwareError` without the
    firmware, :class:`ValueError` for a bad option (before any work)."""
    say = progress or (lambda _text: None)
    ctrl = _check_controllers(controllers)
    scen = _check_scenarios(scenarios)
    qty = list(dict.fromkeys(quantities))
    if not qty:
        raise ValueError("quantities: at least one")
    for q in qty:
        if q not in QUANTITIES:
            raise ValueError(f"quantity {q!r}: one of {', '.join(QUANTITIES)}")
    for name, value, lo, hi in (("grid_ms", grid_ms, 1, 150),
                                ("tolerance_ms", tolerance_ms, 1, grid_ms)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ValueError(f"{name} = {value!r}: a whole number of ms in [{lo}, {hi}]")
    opts = options if options is not None else SitlOptions()
    if not isinstance(opts, SitlOptions) or opts.estimate_delay != 0:
        raise ValueError(f"options {opts!r}: a SitlOptions with estimate_delay 0")
    params = peers._check_params(hqsym_params)
    fw = firmware.require_firmware_dir()
    out = Path(out_dir)
    vdir = out / "margins_vehicles"
    vdir.mkdir(parents=True, exist_ok=True)
    say("margins: building the SITL with the firmware's controllers")
    exe = peers.build_sitl(fw)
    vehicles: dict[int, Path] = {}

    def vehicle(ms: int) -> Path:
        if ms not in vehicles:
            path = vdir / f"vehicle_lag{ms}ms.txt"
            vehicles[ms] = peers.write_vehicle(peers.peers_vehicle(ms / 1000), path)
        return vehicles[ms]

    searches: list[dict[str, Any]] = []
    total = len(ctrl) * len(scen) * len(qty)
    for c in ctrl:
        for sc, yaw in scen:
            for q in qty:

                def passes(ms: int, c: str = c, sc: str = sc, yaw: float = yaw, q: str = q
                           ) -> bool:  # fmt: skip
                    lag = ms if q == "motor_lag" else 0
                    o = replace(opts, estimate_delay=ms / 1000) if q == "estimate_delay" else opts
                    row = peers.fly(exe, Flight(c, sc, yaw, lag / 1000), vehicle(lag),
                                    hqsym_params=params, options=o)  # fmt: skip
                    return ends_within_5cm(row)

                s = _search(passes, QUANTITIES[q][1], grid_ms, tolerance_ms)
                searches.append({"controller": c, "scenario": sc, "yaw_offset_deg": yaw,
                                 "quantity": q, **s})  # fmt: skip
                say(f"margins: {len(searches)}/{total} {c} {scenario_label(sc, yaw)} "
                    f"{QUANTITIES[q][0]}: {_margin_text(s)}")  # fmt: skip
    rows = _margin_rows(searches, qty)
    _write_csv(out / "margins_table.csv", rows)
    tableio.write_atomic(out / "margins_table.md", format_margins_markdown(rows, qty))
    say("margins: figure")
    _margins_figure(out / "margins.png", rows, ctrl, scen, qty)
    return {
        "firmware_commit": firmware.firmware_commit(fw),
        "vehicle": peers.peers_vehicle(0.0).describe(),
        "controller_mass_kg": peers.CONTROLLER_MASS,
        "true_mass_kg": MASS_RATIO * peers.CONTROLLER_MASS,
        "hqsym_params": params,
        "sitl_options": asdict(opts),
        "criterion": f"no NaN tick and final error <= {END_TOLERANCE:g} m",
        "ranges_ms": {q: [0, QUANTITIES[q][1]] for q in qty},
        "grid_ms": grid_ms,
        "tolerance_ms": tolerance_ms,
        "flights": sum(len(s["flights"]) for s in searches),
        "rows": rows,
        "searches": searches,
        "table": "margins_table.csv",
        "table_markdown": "margins_table.md",
        "figures": ["margins.png"],
    }


def _margin_rows(searches: Sequence[Mapping[str, Any]], qty: Sequence[str]
                 ) -> list[dict[str, Any]]:  # fmt: skip
    """One row per controller and scenario: each quantity's margin, first failure, whether a
    later grid value passes again, and beyond-range."""
    rows: dict[tuple[str, str, float], dict[str, Any]] = {}
    for s in searches:
        key = (s["controller"], s["scenario"], s["yaw_offset_deg"])
        row = rows.setdefault(key, {"controller": key[0], "scenario": key[1],
                                    "yaw_offset_deg": key[2]})  # fmt: skip
        q = s["quantity"]
        keys = ("margin_ms", "first_failure_ms", "passes_again_ms", "last_pass_ms", "beyond_range")
        for k in keys:
            row[f"{q}_{k}"] = s[k]
    return [r for r in rows.values() if all(f"{q}_margin_ms" in r for q in qty)]


def _margin_text(s: Mapping[str, Any], prefix: str = "") -> str:
    """``36``, ``>= 150``, ``fails at 0``; when not monotone, where a later grid value passes
    again and the largest value flown that passes (``last pass``)."""
    margin, beyond = s[f"{prefix}margin_ms"], s[f"{prefix}beyond_range"]
    if beyond:
        return f">= {margin}"
    again = s[f"{prefix}passes_again_ms"]
    if margin is None:
        text = "fails at 0"
        if again is not None:
            text += f"; passes again at {again} (last pass {s[f'{prefix}last_pass_ms']})"
        return text
    text = f"{margin}"
    if again is not None:
        text += (f" (fails at {s[f'{prefix}first_failure_ms']}; passes again at {again}, "
                 f"last pass {s[f'{prefix}last_pass_ms']})")  # fmt: skip
    return text


def format_margins_markdown(rows: Sequence[Mapping[str, Any]],
                            quantities: Sequence[str] = tuple(QUANTITIES)) -> str:  # fmt: skip
    """The margins table in Markdown: per controller and scenario, each quantity's margin [ms]
    (``>= end``: no failure in the range; ``fails at 0``: not even the nominal ends within
    5 cm; ``(fails at a, passes again at b)``: not monotone)."""
    heads = {"motor_lag": "motor time constant [ms]", "estimate_delay": "estimate delay [ms]"}
    head = ["controller", "scenario", *(heads[q] for q in quantities)]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["controller"], scenario_label(r["scenario"], r["yaw_offset_deg"])]
        cells += [_margin_text(r, f"{q}_") for q in quantities]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _margins_figure(
    path: Path,
    rows: Sequence[Mapping[str, Any]],
    controllers: Sequence[str],
    scenarios: Sequence[tuple[str, float]],
    qty: Sequence[str],
) -> None:
    plt = peers._plt()
    size = (max(6.0, 1.6 * len(scenarios) + 3), 3.4 * len(qty))
    fig, axes = plt.subplots(len(qty), 1, figsize=size, squeeze=False)
    by = {(r["controller"], r["scenario"], r["yaw_offset_deg"]): r for r in rows}
    width = 0.8 / len(controllers)
    for ax, q in zip(axes[:, 0], qty, strict=True):
        end = QUANTITIES[q][1]
        for j, c in enumerate(controllers):
            color = peers._COLORS.get(c)
            for i, (sc, yaw) in enumerate(scenarios):
                r = by.get((c, sc, yaw))
                if r is None:
                    continue
                x = i - 0.4 + width * (j + 0.5)
                m = r[f"{q}_margin_ms"]
                ax.bar(x, m if m is not None else 0.0, width * 0.9, color=color,
                       label=c if i == 0 else None)  # fmt: skip
                if m is None:
                    ax.plot(x, 0.0, "x", color=color, ms=7, mew=2)
                if r[f"{q}_beyond_range"]:
                    ax.plot(x, end, "^", color=color, ms=7)
                if r[f"{q}_passes_again_ms"] is not None:
                    ax.plot(x, r[f"{q}_passes_again_ms"], "o", mfc="none", color=color, ms=7)
        ax.set_xticks(range(len(scenarios)))
        ax.set_xticklabels([scenario_label(s, y) for s, y in scenarios], fontsize=8)
        ax.set_ylim(0, end * 1.3)
        ax.set_ylabel(f"{QUANTITIES[q][0]} [ms]")
        ax.set_title(f"largest {QUANTITIES[q][0]} that still ends within 5 cm (x: fails at 0, "
                     "^: no failure up to the range's end, o: passes again there)",
                     fontsize=9)  # fmt: skip
        ax.legend(fontsize=7, ncol=len(controllers), loc="upper right")
    fig.tight_layout()
    with tableio.replacing(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------- robustness

_ENVELOPE = preset("crazyflie").disturbance_envelope[0]


@dataclass(frozen=True)
class Variation:
    """One row of the robustness matrix: one change from the nominal peers vehicle (true mass 4 %
    above the controllers', no motor lag, the chain's defaults)."""

    name: str
    """a short key (``lag20``, ``mass+25``)"""
    label: str
    """what the table writes"""
    mass: float = MASS_RATIO
    """true mass / the controllers' ``CF_MASS``"""
    lag: float = 0.0
    """motor time constant [s]"""
    battery: float = 1.0
    """every motor's thrust scale (the battery)"""
    effectiveness: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    """each motor's thrust per newton of the model"""
    inertia: float = 1.0
    """scale of the true inertia"""
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """constant world acceleration [m/s^2] (:attr:`SitlOptions.wind`)"""
    gust: tuple[float, float, float, float, float] | None = None
    """1 - cos gust (:attr:`SitlOptions.gust`)"""
    estimate_delay: float = 0.0
    """[s], whole ms"""
    gyro_noise: float = 0.0
    """[rad/s] per 1 kHz sample"""
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """[deg/s] per body axis"""
    scenarios: tuple[tuple[str, float], ...] = field(default=HOLD_SCENARIOS)
    """the scenarios the row flies"""

    def vehicle(self) -> Vehicle:
        """The row's vehicle (the ``crazyflie`` preset with its changes)."""
        base = preset("crazyflie")
        return replace(base, name=f"crazyflie, {self.label}", mass=self.mass * base.mass,
                       motor_time_constant=self.lag, battery_thrust_scale=self.battery,
                       motor_effectiveness=self.effectiveness,
                       inertia=(self.inertia * base.inertia[0], self.inertia * base.inertia[1],
                                self.inertia * base.inertia[2]))  # fmt: skip

    def options(self, chain: SitlOptions) -> SitlOptions:
        """``chain`` with the row's disturbance and sensor changes."""
        return replace(chain, wind=self.wind, gust=self.gust, estimate_delay=self.estimate_delay,
                       gyro_noise=self.gyro_noise, gyro_bias=self.gyro_bias)  # fmt: skip


VARIATIONS: tuple[Variation, ...] = (
    Variation("nominal", "nominal (mass +4 %)"),
    *(Variation(f"lag{ms}", f"motor lag {ms} ms", lag=ms / 1000) for ms in (20, 30, 40, 50)),
    Variation("mass+25", "mass +25 %", mass=1.25),
    Variation("mass-15", "mass -15 %", mass=0.85),
    Variation("battery0.85", "battery thrust x 0.85", battery=0.85),
    Variation("wind", f"wind {0.8 * _ENVELOPE:g} m/s^2 along x", wind=(0.8 * _ENVELOPE, 0.0, 0.0)),
    Variation("gust", f"gust 1 - cos, {_ENVELOPE:g} m/s^2 along x at 4 s for 1 s",
              gust=(_ENVELOPE, 0.0, 0.0, 4.0, 1.0)),
    Variation("inertia0.7", "inertia x 0.7", inertia=0.7),
    Variation("inertia1.5", "inertia x 1.5", inertia=1.5),
    Variation("motor1-80", "motor M1 at 80 %", effectiveness=(0.8, 1.0, 1.0, 1.0)),
    Variation("delay20", "estimate delay 20 ms", estimate_delay=0.02),
    Variation("gyro-noise", "gyro noise 0.05 rad/s", gyro_noise=0.05),
    Variation("gyro-bias+0.5", "gyro bias +0.5 deg/s (each axis)", gyro_bias=(0.5, 0.5, 0.5)),
    Variation("gyro-bias-0.5", "gyro bias -0.5 deg/s (each axis)", gyro_bias=(-0.5, -0.5, -0.5)),
    *(Variation(s, f"spin 2500 deg/s about {s[-1]}", scenarios=((s, 0.0),))
      for s, _ in SPIN_SCENARIOS),
)  # fmt: skip
"""The rows of the matrix (the issue's list; wind and gust within the ``crazyflie`` preset's
declared disturbance envelope: the wind 80 % of it, the gust's peak at it)."""


def _cell(variation: Variation, controller: str, estimator: str,
          flights: Sequence[Mapping[str, Any]]) -> dict[str, Any]:  # fmt: skip
    failed = sorted({w for r in flights for w in r["failures"]})
    where = {w: [scenario_label(r["scenario"], r["yaw_offset_deg"]) for r in flights
                 if w in r["failures"]] for w in failed}  # fmt: skip
    t5 = [r["t_within_5cm_s"] for r in flights]
    return {
        "variation": variation.name,
        "label": variation.label,
        "controller": controller,
        "estimator": estimator,
        "flights": len(flights),
        "holds": not failed,
        "failed": failed,
        "failed_in": where,
        "worst_alt_lost_m": max(r["alt_lost_m"] for r in flights),
        "worst_t_within_5cm_s": math.nan if any(not math.isfinite(t) for t in t5) else max(t5),
        "worst_final_err_m": max(r["final_err_m"] for r in flights),
        "worst_late_rate_rms_dps": max(r["late_rate_rms_dps"] for r in flights),
        "best": False,
    }


def _mark_best(cells: Sequence[dict[str, Any]]) -> None:
    """The best holding cell of each row and chain (shortest worst time within 5 cm, then least
    altitude lost): ``best`` = True."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for c in cells:
        groups.setdefault((c["variation"], c["estimator"]), []).append(c)
    for group in groups.values():
        holding = [c for c in group if c["holds"]]
        if holding:
            min(holding, key=lambda c: (c["worst_t_within_5cm_s"], c["worst_alt_lost_m"]))[
                "best"
            ] = True


def _nan(value: Any) -> float:
    return math.nan if value is None else float(value)


_SHORT = {"recover-170": "recover", "recover-120": "recover-120", "step": "step",
          "circle-yaw-flip+178": "circle", "circle-yaw-flip-178": "circle-178"}  # fmt: skip


def cell_text(cell: Mapping[str, Any]) -> str:
    """A cell's figure of merit: ``0.53 m / 2.3 s`` (worst altitude lost / worst time to stay
    within 5 cm), bold when the row's best; ``fails: final (circle), rate`` with the criteria
    missed and where (the scenarios, unless the row flies one)."""
    if not cell["holds"]:
        parts = []
        for w in cell["failed"]:
            where = cell["failed_in"][w]
            if cell["flights"] > 1:
                w += " (" + ("all" if len(where) == cell["flights"] else
                             ", ".join(_SHORT.get(x, x) for x in where)) + ")"  # fmt: skip
            parts.append(w)
        return "fails: " + ", ".join(parts)
    text = f"{cell['worst_alt_lost_m']:.2f} m / {_nan(cell['worst_t_within_5cm_s']):.1f} s"
    return f"**{text}**" if cell["best"] else text


def format_robustness_markdown(cells: Sequence[Mapping[str, Any]], estimator: str) -> str:
    """The matrix of chain ``estimator`` in Markdown: a row per variation, a column per
    controller (:func:`cell_text`)."""
    mine = [c for c in cells if c["estimator"] == estimator]
    controllers = list(dict.fromkeys(c["controller"] for c in mine))
    rows: dict[str, dict[str, Mapping[str, Any]]] = {}
    labels: dict[str, str] = {}
    for c in mine:
        rows.setdefault(c["variation"], {})[c["controller"]] = c
        labels[c["variation"]] = c["label"]
    out = ["| variation | " + " | ".join(controllers) + " |", "|" + "---|" * (1 + len(controllers))]
    for name, by in rows.items():
        texts = [cell_text(by[c]) if c in by else "" for c in controllers]
        out.append(f"| {labels[name]} | " + " | ".join(texts) + " |")
    held = {c: sum(1 for x in mine if x["controller"] == c and x["holds"]) for c in controllers}
    out.append("| **rows held** | " + " | ".join(f"{held[c]} of {len(rows)}" for c in controllers)
               + " |")  # fmt: skip
    return "\n".join(out) + "\n"


def robustness_study(
    out_dir: str | Path,
    progress: Callable[[str], None] | None = None,
    hqsym_params: Mapping[str, float] | None = None,
    *,
    controllers: Sequence[str] = CONTROLLERS,
    variations: Sequence[str] | None = None,
    estimators: Sequence[str] = tuple(ESTIMATORS),
) -> dict[str, Any]:
    """Fly the robustness matrix (see the module): every variation of :data:`VARIATIONS` (or
    those named in ``variations``) by every controller on every chain of ``estimators``; writes
    ``robustness_table.csv`` (every flight, with ``holds`` and ``failures``) and
    ``robustness_table.md`` (a matrix per chain) to ``out_dir`` and returns the summary
    (``rows``: every flight; ``cells``: each cell's verdict and figure of merit; ``held``:
    rows held per chain and controller). Raises :class:`hqsym.firmware.FirmwareError` without the
    firmware, :class:`ValueError` for a bad name (before any work)."""
    say = progress or (lambda _text: None)
    ctrl = _check_controllers(controllers)
    by_name = {v.name: v for v in VARIATIONS}
    names = list(dict.fromkeys(variations)) if variations is not None else list(by_name)
    if not names:
        raise ValueError("variations: at least one")
    for n in names:
        if n not in by_name:
            raise ValueError(f"variation {n!r}: one of {', '.join(by_name)}")
    chains = list(dict.fromkeys(estimators))
    if not chains:
        raise ValueError("estimators: at least one")
    for e in chains:
        if e not in ESTIMATORS:
            raise ValueError(f"estimator {e!r}: one of {', '.join(ESTIMATORS)}")
    params = peers._check_params(hqsym_params)
    fw = firmware.require_firmware_dir()
    out = Path(out_dir)
    vdir = out / "robustness_vehicles"
    vdir.mkdir(parents=True, exist_ok=True)
    say("robustness: building the SITL with the firmware's controllers, Kalman filter, supervisor")
    exe = peers.build_sitl(fw)
    rows: list[dict[str, Any]] = []
    cells: list[dict[str, Any]] = []
    total = len(names) * len(chains)
    for k, (chain, name) in enumerate(((e, n) for e in chains for n in names), 1):
        v = by_name[name]
        vfile = peers.write_vehicle(v.vehicle(), vdir / f"{v.name}.txt")
        opts = v.options(ESTIMATORS[chain])
        verdicts = []
        for c in ctrl:
            flights = []
            for sc, yaw in v.scenarios:
                r = peers.fly(exe, Flight(c, sc, yaw, v.lag), vfile, hqsym_params=params,
                              options=opts)  # fmt: skip
                why = flight_failures(r)
                r = {"variation": v.name, "chain": chain, **r, "holds": not why,
                     "failures": why}  # fmt: skip
                flights.append(r)
            rows += flights
            cells.append(_cell(v, c, chain, flights))
            verdicts.append(f"{c} {'holds' if cells[-1]['holds'] else 'fails'}")
        say(f"robustness: {k}/{total} {chain} {v.name}: {', '.join(verdicts)}")
    _mark_best(cells)
    csv_rows = [{**r, "failures": " ".join(r["failures"])} for r in rows]
    _write_csv(out / "robustness_table.csv", csv_rows)
    md = "\n".join(f"### {chain}\n\n" + format_robustness_markdown(cells, chain)
                   for chain in chains)  # fmt: skip
    tableio.write_atomic(out / "robustness_table.md", md)
    held = {e: {c: sum(1 for x in cells if x["estimator"] == e and x["controller"] == c
                       and x["holds"]) for c in ctrl} for e in chains}  # fmt: skip
    best = {e: {c: sum(1 for x in cells if x["estimator"] == e and x["controller"] == c
                       and x["best"]) for c in ctrl} for e in chains}  # fmt: skip
    return {
        "firmware_commit": firmware.firmware_commit(fw),
        "vehicle": peers.peers_vehicle(0.0).describe(),
        "controller_mass_kg": peers.CONTROLLER_MASS,
        "hqsym_params": params,
        "chains": {e: asdict(ESTIMATORS[e]) for e in chains},
        "variations": [{**asdict(by_name[n])} for n in names],
        "criterion": {
            "ends_within_m": END_TOLERANCE,
            "late_rate_limit_dps": LATE_RATE_LIMIT_DPS,
            "reference_rate_dps": dict(REFERENCE_RATE_DPS),
            "supervisor_cut": "none",
        },
        "controllers": ctrl,
        "row_count": len(names),
        "flight_count": len(rows),
        "held": held,
        "best": best,
        "cells": cells,
        "rows": rows,
        "table": "robustness_table.csv",
        "table_markdown": "robustness_table.md",
    }

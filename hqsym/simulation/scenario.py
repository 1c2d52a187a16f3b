"""Flight scenarios: built-in names or TOML files, flown on a vehicle, with the figures of merit a
flight-control engineer asks for (``hqsym simulate SCENARIO``).

A scenario is the initial state, the reference, the vehicle (:mod:`hqsym.vehicle`), a constant
disturbance, noise, sensor faults and the duration. Everything is in hqsym's frames: world ``e3``
DOWN (an altitude of 1 m is ``z = -1``), body FRD, scalar-first quaternions, angles in degrees
where a key says ``_deg`` or the table is ``attitude``. A file::

    [scenario]
    name = "recover-170"
    duration = 10.0              # s
    h0 = 1
    mass_estimate = 0.029        # kg: the law's m (default: the configuration's)
    disturbance = [0, 0, 0]      # m/s^2, world
    noise = [0, 0, 0]            # standard deviation of p [m], v [m/s], q [-]
    seed = 0
    estimate_delay = 0.0         # s: the controller is given the estimate this old (<= 0.1)
    gyro_noise = 0.0             # rad/s: standard deviation per axis and controller tick
    gyro_bias = [0, 0, 0]        # deg/s per body axis: calibrated out, seen where it clips

    [initial]                    # default: at rest at the reference's position and attitude
    position = [0, 0, -1]        # m
    velocity = [0, 0, 0]         # m/s
    attitude = { roll = 170, pitch = 0, yaw = 0 }   # deg, z-y-x; or quaternion = [w, x, y, z]
    rate = [0, 0, 0]             # rad/s, body

    [reference]                  # the configuration's kinds: circle, hover, figure8
    kind = "hover"
    position = [0, 0, -1]

    [vehicle]                    # a preset, and keys that override it (hqsym.vehicle)
    preset = "crazyflie"
    mass = 0.03016

    [[fault]]                    # sensor faults: nan-position, frozen
    kind = "frozen"
    start = 2.0
    duration = 0.5

    [[gust]]                     # a 1-cosine gust (hqsym.simulation.sim.Gust)
    peak = [1.5, 0, 0]           # m/s^2, world
    start = 3.0                  # s
    duration = 0.5               # s

    [variations]                 # this scenario's family for hqsym tune
    mass = [0.9, 1.2]            # (hqsym.simulation.variations)

The built-ins (:data:`BUILTINS`) fly a Crazyflie whose true mass is 4 % above the controller's
estimate: ``recover-120`` and ``recover-170`` (hover 1 m up, starting there rolled 120 or 170
deg), ``step`` (a 0.5 m step in x), ``circle-yaw-flip`` (the paper's circle, 20 deg/s, from 178
deg of yaw). ``paper`` is the paper's experiment (:mod:`hqsym.experiments`).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hqsym.bindings import tableio
from hqsym.bindings.step import RuntimeOptions
from hqsym.designs.config import ConfigError, _reference
from hqsym.designs.design import Design, default_design
from hqsym.designs.vehicle import CRAZYFLIE, Vehicle, VehicleError, parse_vehicle
from hqsym.simulation.sim import (
    MAX_DURATION,
    MAX_ESTIMATE_DELAY,
    Fault,
    Gust,
    Scenario,
    first_time_below,
    position_error,
    simulate,
)
from hqsym.symbolic import so3
from hqsym.symbolic.params import Params
from hqsym.symbolic.reference import Circle, Hover, ReferenceSource

if TYPE_CHECKING:
    from hqsym.simulation.variations import Variations

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found,unused-ignore]

__all__ = [
    "BUILTINS",
    "FlightScenario",
    "ScenarioError",
    "builtin",
    "figure",
    "fly",
    "load_scenario",
    "metrics",
    "parse_scenario",
    "write_outputs",
]

WITHIN = 0.05
"""The band of "time to stay within" [m]."""
MASS_ERROR = 1.04
"""The built-ins' true mass over the controller's estimate."""


class ScenarioError(ValueError):
    """An invalid scenario; the message names the file, the key and the rule."""


@dataclass(frozen=True)
class FlightScenario:
    """A scenario to fly: see the module. ``mass_estimate`` replaces the law's ``m`` (``None``:
    the configuration's)."""

    name: str
    reference: ReferenceSource
    vehicle: Vehicle
    duration: float = 10.0
    h0: float = 1.0
    position: tuple[float, float, float] | None = None
    """initial position [m] (``None``: the reference's at t = 0)"""
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude: tuple[float, float, float, float] | None = None
    """initial attitude, unit quaternion (``None``: the reference's at t = 0)"""
    rate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass_estimate: float | None = None
    disturbance: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seed: int = 0
    faults: tuple[Fault, ...] = field(default=())
    vehicle_overrides: tuple[tuple[str, Any], ...] = ()
    """the ``[vehicle]`` keys the file set beside ``preset`` and ``mass`` (e.g. a motor lag): what
    this scenario changes on any vehicle it is flown on (:func:`hqsym.tune.on_vehicle`)"""
    gusts: tuple[Gust, ...] = ()
    """1-cosine gusts beside the constant disturbance"""
    estimate_delay: float = 0.0
    """the controller is given the estimate this long before [s]"""
    gyro_noise: float = 0.0
    """standard deviation of the gyro's noise per axis and controller tick [rad/s]"""
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """the gyro's bias per body axis (FRD) [deg/s]: calibrated out, seen where the gyro clips"""
    variations: Variations | None = None
    """the ``[variations]`` table of the file: this scenario's family for ``hqsym tune``"""

    def describe(self) -> dict[str, Any]:
        """A JSON-able description (saved beside results)."""
        return {"scenario": self.name, "reference": {"kind": self.reference.kind},
                "vehicle": self.vehicle.describe(), "duration": self.duration, "h0": self.h0,
                "position": self.position, "velocity": self.velocity, "attitude": self.attitude,
                "rate": self.rate, "mass_estimate": self.mass_estimate,
                "disturbance": self.disturbance, "noise": self.noise, "seed": self.seed,
                "faults": [vars(f) for f in self.faults],
                "gusts": [vars(g) for g in self.gusts], "estimate_delay": self.estimate_delay,
                "gyro_noise": self.gyro_noise, "gyro_bias": self.gyro_bias,
                "variations": None if self.variations is None else
                self.variations.describe()}  # fmt: skip

    def to_sim(
        self, params: Params, design: Design | None = None, options: RuntimeOptions | None = None
    ) -> Scenario:
        """The :class:`hqsym.sim.Scenario` of this flight with the law's ``params`` and the
        runtime's ``options`` (default: its defaults)."""
        d = design if design is not None else default_design()
        if self.mass_estimate is not None:
            params = replace(params, m=self.mass_estimate)
        r0 = self.reference.at(0.0)
        p = np.asarray(self.position if self.position is not None else r0.pd, dtype=float)
        qd = r0.qd
        q = (
            self.attitude
            if self.attitude is not None
            else (float(qd[0]), float(qd[1]), float(qd[2]), float(qd[3]))
        )
        off = p - r0.pd
        return Scenario(
            reference=self.reference, params=params, design=d, h0=self.h0,
            duration=self.duration, b=self.disturbance,
            p_offset=(float(off[0]), float(off[1]), float(off[2])), v0=self.velocity, q0=q,
            noise=self.noise, seed=self.seed, vehicle=self.vehicle, w0=self.rate,
            faults=self.faults, J=self.vehicle.inertia, k_w=self.vehicle.rate_gains[0],
            options=options if options is not None else RuntimeOptions(), gusts=self.gusts,
            estimate_delay=self.estimate_delay, gyro_noise=self.gyro_noise,
            gyro_bias=(math.radians(self.gyro_bias[0]), math.radians(self.gyro_bias[1]),
                       math.radians(self.gyro_bias[2])),
        )  # fmt: skip


def _rolled(deg: float) -> tuple[float, float, float, float]:
    q = so3.quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), math.radians(deg))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _yawed(deg: float) -> tuple[float, float, float, float]:
    q = so3.quat_from_yaw(math.radians(deg))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


_HOVER = (0.0, 0.0, -1.0)
_TRUE_CF = replace(CRAZYFLIE, name="crazyflie (4 % heavier)", mass=MASS_ERROR * CRAZYFLIE.mass)

BUILTINS: dict[str, FlightScenario] = {
    "recover-120": FlightScenario("recover-120", Hover(position=_HOVER), _TRUE_CF,
                                  duration=25.0, attitude=_rolled(120.0),
                                  mass_estimate=CRAZYFLIE.mass),
    "recover-170": FlightScenario("recover-170", Hover(position=_HOVER), _TRUE_CF,
                                  duration=25.0, attitude=_rolled(170.0),
                                  mass_estimate=CRAZYFLIE.mass),
    "step": FlightScenario("step", Hover(position=_HOVER), _TRUE_CF, position=(-0.5, 0.0, -1.0),
                           mass_estimate=CRAZYFLIE.mass),
    "circle-yaw-flip": FlightScenario("circle-yaw-flip", Circle(center=_HOVER), _TRUE_CF,
                                      duration=20.0, attitude=_yawed(178.0),
                                      mass_estimate=CRAZYFLIE.mass),
}  # fmt: skip
"""The built-in scenarios (beside ``paper``)."""


def builtin(name: str) -> FlightScenario:
    """The built-in scenario ``name``."""
    if name not in BUILTINS:
        raise ScenarioError(f"unknown scenario {name!r}; built-in: paper, {', '.join(BUILTINS)} "
                            "(or a .toml file)")  # fmt: skip
    return BUILTINS[name]


# ---------------------------------------------------------------------------- files

_SCENARIO_KEYS = (
    "name",
    "duration",
    "h0",
    "mass_estimate",
    "disturbance",
    "noise",
    "seed",
    "estimate_delay",
    "gyro_noise",
    "gyro_bias",
)
_INITIAL_KEYS = ("position", "velocity", "attitude", "rate")


def _num(where: str, value: Any, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where}: {value!r} must be a number")
    try:
        out = float(value)
    except OverflowError:
        raise ScenarioError(f"{where}: an integer of {len(str(value))} digits is not a finite "
                            "number") from None  # fmt: skip
    if not (math.isfinite(out) and lo <= out <= hi):
        raise ScenarioError(f"{where}: {value!r} must be finite and lie in [{lo:g}, {hi:g}]")
    return out


def _vec(
    where: str, value: Any, n: int = 3, lo: float = -1e5, hi: float = 1e5
) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise ScenarioError(f"{where}: {value!r} must be an array of {n} numbers")
    return tuple(_num(f"{where}[{i}]", v, lo, hi) for i, v in enumerate(value))


def _table(where: str, value: Any, keys: tuple[str, ...]) -> Mapping[str, Any]:
    if not isinstance(value, dict):
        raise ScenarioError(f"{where}: must be a table, got {value!r}")
    for key in value:
        if key not in keys:
            raise ScenarioError(f"{where}.{key}: unknown key; known: {', '.join(keys)}")
    return value


def _attitude(where: str, value: Any) -> tuple[float, float, float, float]:
    if isinstance(value, list):
        q = np.array(_vec(where, value, 4, -1e3, 1e3))
        n = float(np.linalg.norm(q))
        if not n > 1e-9:
            raise ScenarioError(f"{where}: the quaternion {value!r} is zero")
        q = q / n
        return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    t = _table(where, value, ("roll", "pitch", "yaw", "quaternion"))
    if "quaternion" in t:
        if len(t) > 1:
            raise ScenarioError(f"{where}: give roll/pitch/yaw or quaternion, not both")
        return _attitude(f"{where}.quaternion", t["quaternion"])
    ang = [math.radians(_num(f"{where}.{k}", t.get(k, 0.0), -720.0, 720.0))
           for k in ("roll", "pitch", "yaw")]  # fmt: skip
    ex, ey = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    q = so3.quat_mul(so3.quat_from_yaw(ang[2]),
                     so3.quat_mul(so3.quat_from_axis_angle(ey, ang[1]),
                                  so3.quat_from_axis_angle(ex, ang[0])))  # fmt: skip
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def parse_scenario(data: Mapping[str, Any], where: str = "scenario") -> FlightScenario:
    """A :class:`FlightScenario` from a parsed TOML mapping (see the module); raises
    :class:`ScenarioError` naming the key."""
    for key in data:
        if key not in ("scenario", "initial", "reference", "vehicle", "fault", "gust",
                       "variations"):  # fmt: skip
            raise ScenarioError(f"{where}: unknown table or key {key!r}; known: [scenario], "
                                "[initial], [reference], [vehicle], [[fault]], [[gust]], "
                                "[variations]")  # fmt: skip
    s = _table(f"{where}: [scenario]", data.get("scenario", {}), _SCENARIO_KEYS)
    ini = _table(f"{where}: [initial]", data.get("initial", {}), _INITIAL_KEYS)
    if "reference" not in data:
        raise ScenarioError(f"{where}: [reference] is missing (kind = circle, hover or figure8)")
    try:
        reference = _reference(data["reference"])
    except ConfigError as exc:
        raise ScenarioError(f"{where}: {str(exc).replace('config key', 'key')}") from None
    try:
        vehicle = parse_vehicle(data.get("vehicle", "paper"), f"{where}: [vehicle]")
    except VehicleError as exc:
        raise ScenarioError(str(exc) if str(exc).startswith(where) else f"{where}: {exc}") from None
    name = s.get("name", Path(where).stem)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{where}: [scenario].name = {name!r}: must be a non-empty string")
    h0 = _num(f"{where}: [scenario].h0", s.get("h0", 1.0))
    if h0 not in (1.0, -1.0):
        raise ScenarioError(f"{where}: [scenario].h0 = {h0!r}: must be 1 or -1")
    seed = s.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ScenarioError(f"{where}: [scenario].seed = {seed!r}: an integer >= 0")
    faults_raw = data.get("fault", [])
    if not isinstance(faults_raw, list):
        raise ScenarioError(f"{where}: fault must be an array of tables ([[fault]])")
    faults = []
    for i, f in enumerate(faults_raw):
        t = _table(f"{where}: [[fault]] {i + 1}", f, ("kind", "start", "duration"))
        kind = t.get("kind")
        if kind not in ("nan-position", "frozen"):
            raise ScenarioError(f"{where}: [[fault]] {i + 1}.kind = {kind!r}: 'nan-position' or "
                                "'frozen'")  # fmt: skip
        faults.append(Fault(kind, _num(f"{where}: [[fault]] {i + 1}.start", t.get("start", 0.0),
                                       0.0, MAX_DURATION),
                            _num(f"{where}: [[fault]] {i + 1}.duration", t.get("duration", 0.0),
                                 0.0, MAX_DURATION)))  # fmt: skip
    if faults and vehicle.actuators != "motors":
        raise ScenarioError(f"{where}: [[fault]] needs a vehicle with motors (e.g. preset = "
                            "'crazyflie')")  # fmt: skip
    gusts_raw = data.get("gust", [])
    if not isinstance(gusts_raw, list):
        raise ScenarioError(f"{where}: gust must be an array of tables ([[gust]])")
    gusts = []
    for i, g in enumerate(gusts_raw):
        at = f"{where}: [[gust]] {i + 1}"
        t = _table(at, g, ("peak", "start", "duration"))
        peak = _vec(f"{at}.peak", t.get("peak", [0, 0, 0]), 3, -1e3, 1e3)
        gusts.append(Gust((peak[0], peak[1], peak[2]),
                          _num(f"{at}.start", t.get("start", 0.0), 0.0, MAX_DURATION),
                          _num(f"{at}.duration", t.get("duration", 0.0), 0.0,
                               MAX_DURATION)))  # fmt: skip
    delay = _num(f"{where}: [scenario].estimate_delay", s.get("estimate_delay", 0.0), 0.0,
                 MAX_ESTIMATE_DELAY)  # fmt: skip
    gyro_noise = _num(f"{where}: [scenario].gyro_noise", s.get("gyro_noise", 0.0), 0.0, 1e3)
    gyro_bias = _vec(f"{where}: [scenario].gyro_bias", s.get("gyro_bias", [0, 0, 0]), 3, -1e3,
                     1e3)  # fmt: skip
    if (gusts or delay or gyro_noise or any(gyro_bias)) and vehicle.actuators != "motors":
        raise ScenarioError(f"{where}: [[gust]], estimate_delay and the gyro's noise and bias "
                            "need a vehicle with motors (e.g. preset = 'crazyflie')")  # fmt: skip
    variations = None
    if "variations" in data:
        from hqsym.simulation.variations import VariationError, Variations

        try:
            variations = Variations.parse(data["variations"], f"{where}: [variations]")
        except VariationError as exc:
            raise ScenarioError(str(exc)) from None
    mass = s.get("mass_estimate")
    vtable = data.get("vehicle", {})
    vtable = vtable if isinstance(vtable, dict) else {}
    overrides = tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in vtable.items()
                      if k not in ("preset", "mass", "name"))  # fmt: skip
    try:
        return FlightScenario(
            name=name,
            reference=reference,
            vehicle=vehicle,
            duration=_num(f"{where}: [scenario].duration", s.get("duration", 10.0), 0.01,
                          MAX_DURATION),
            h0=h0,
            position=(_vec(f"{where}: [initial].position", ini["position"])  # type: ignore[arg-type]
                      if "position" in ini else None),
            velocity=_vec(f"{where}: [initial].velocity", ini.get("velocity", [0, 0, 0]), 3,
                          -1e3, 1e3),  # type: ignore[arg-type]
            attitude=(_attitude(f"{where}: [initial].attitude", ini["attitude"])
                      if "attitude" in ini else None),
            rate=_vec(f"{where}: [initial].rate", ini.get("rate", [0, 0, 0]), 3, -1e3,
                      1e3),  # type: ignore[arg-type]
            mass_estimate=None if mass is None else _num(f"{where}: [scenario].mass_estimate",
                                                         mass, 1e-6, 1e4),
            disturbance=_vec(f"{where}: [scenario].disturbance", s.get("disturbance", [0, 0, 0]),
                             3, -1e3, 1e3),  # type: ignore[arg-type]
            noise=_vec(f"{where}: [scenario].noise", s.get("noise", [0, 0, 0]), 3, 0.0,
                       1e3),  # type: ignore[arg-type]
            seed=seed,
            faults=tuple(faults),
            vehicle_overrides=overrides,
            gusts=tuple(gusts),
            estimate_delay=delay,
            gyro_noise=gyro_noise,
            gyro_bias=gyro_bias,  # type: ignore[arg-type]
            variations=variations,
        )  # fmt: skip
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"{where}: {exc}") from None


def load_scenario(name_or_path: str) -> FlightScenario:
    """A built-in scenario by name, or a TOML file (``*.toml``)."""
    if not name_or_path.endswith(".toml"):
        return builtin(name_or_path)
    path = Path(name_or_path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"scenario file {name_or_path!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8-sig"))
    except (ValueError, UnicodeDecodeError) as exc:  # TOMLDecodeError, 4,300-digit ints
        raise ScenarioError(f"scenario file {name_or_path!r}: malformed TOML: "
                            f"{' '.join(str(exc).split())}") from None  # fmt: skip
    except RecursionError:
        raise ScenarioError(f"scenario file {name_or_path!r}: nested too deeply") from None
    return parse_scenario(data, where=name_or_path)


# ---------------------------------------------------------------------------- flying


def fly(
    sc: FlightScenario,
    params: Params | None = None,
    design: Design | None = None,
    controller: str = "c",
    options: RuntimeOptions | None = None,
) -> dict[str, np.ndarray]:
    """Fly ``sc`` with ``design`` at ``params`` (default: its defaults) and the runtime's
    ``options`` on the compiled runtime; returns the results of :func:`hqsym.sim.simulate`
    (rotorpy-style dict of arrays)."""
    d = design if design is not None else default_design()
    prm = params if params is not None else d.default_params()
    return simulate(sc.to_sim(prm, d, options), controller)


def metrics(res: dict[str, np.ndarray]) -> dict[str, float]:
    """The figures of merit of a run: ``altitude_lost_m`` (the largest drop below the reference's
    altitude), ``time_within_5cm_s`` (first time after which ``|p - pd| < 5 cm`` for the rest of
    the run; NaN: never), ``final_error_m``, ``max_error_m``, ``max_body_rate_deg_s`` (the
    vehicle's true rate; the commanded one on an ideal vehicle), ``saturation_share`` (share of
    controller ticks with a saturated motor), ``nan_count`` (ticks with a non-finite command or
    state) and ``rejected`` (ticks the runtime rejected)."""
    err = position_error(res)
    finite = np.all(np.isfinite(np.c_[res["p"], res["v"], res["q"], res["T"], res["omega"]]),
                    axis=1)  # fmt: skip
    # e3 points down: the altitude is -z
    lost = float(np.nanmax(np.r_[0.0, res["p"][:, 2] - res["pd"][:, 2]]))
    rates = res["w"] if "w" in res else res["omega"]
    return {
        "altitude_lost_m": lost,
        "time_within_5cm_s": first_time_below(
            res, np.where(np.isfinite(err), err, np.inf), WITHIN
        ),  # fmt: skip
        "final_error_m": float(err[-1]),
        "max_error_m": float(np.nanmax(err)),
        "max_body_rate_deg_s": float(np.degrees(np.nanmax(np.abs(rates)))),
        "saturation_share": float(np.mean(res["saturated"])) if "saturated" in res else 0.0,
        "nan_count": int(np.sum(~finite)),
        "rejected": int(np.sum(res["status"] != 0)),
        "jumps": int(res["jumps"][-1]),
    }


def write_outputs(
    sc: FlightScenario,
    res: dict[str, np.ndarray],
    summary: dict[str, Any],
    out: Path,
    title: str,
) -> list[Path]:
    """Figures (``<name>.png``), the CSV of the run and its JSON summary into ``out``."""
    from hqsym.bindings.jsonout import dumps
    from hqsym.simulation.sim import save_results

    out.mkdir(parents=True, exist_ok=True)
    stem = sc.name.replace("/", "_")
    csv = save_results(res, sc, out / f"{stem}.csv")
    js = out / f"{stem}_summary.json"
    tableio.write_atomic(js, dumps(summary) + "\n")
    png = _figure(sc, res, out / f"{stem}.png", title)
    return [csv, csv.with_suffix(".json"), js, png]


def _figure(sc: FlightScenario, res: dict[str, np.ndarray], path: Path, title: str) -> Path:
    import matplotlib.pyplot as plt

    fig = figure(sc, res, title)
    with tableio.replacing(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def figure(sc: FlightScenario, res: dict[str, np.ndarray], title: str) -> Any:
    """The figure of a flight (``<name>.png`` of ``hqsym simulate``): position error, altitude,
    body rates on their own scale (the gyro's range drawn when within view, else named in the
    legend) and the motors' thrusts with their limit, each legend in a band free of data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hqsym.simulation.axis_limits import headroom_limits, rate_limits

    t = res["t"]
    err = position_error(res)
    motors = "motor_thrust" in res
    fig, axes = plt.subplots(4 if motors else 3, 1, figsize=(8, 9 if motors else 7), sharex=True)
    shown = err > 0
    axes[0].semilogy(t[shown], err[shown], color="tab:blue", label="|p - pd|")
    axes[0].axhline(WITHIN, color="gray", ls="--", lw=0.8, label="5 cm")
    axes[0].set_ylabel("position error [m]")
    axes[0].legend(loc="lower left")
    axes[1].plot(t, -res["p"][:, 2], color="tab:blue", label="altitude")
    axes[1].plot(t, -res["pd"][:, 2], "k--", lw=1, label="reference")
    axes[1].set_ylabel("altitude (-z) [m]")
    axes[1].legend(loc="lower right")
    rates = np.degrees(res["w"] if "w" in res else res["omega"])
    for i, (axis, ls) in enumerate(zip("xyz", ("-", "--", ":"), strict=True)):
        axes[2].plot(t, rates[:, i], ls=ls, lw=1, label=f"w_{axis}")
    gyro = sc.vehicle.gyro_range
    rate_axis = rate_limits(rates, gyro)
    low, high = headroom_limits([rates], (-rate_axis.limit, rate_axis.limit), room=0.2)
    if rate_axis.show_range:  # the range within view: drawn, a saturation seen against it
        axes[2].axhline(gyro, color="gray", lw=0.8, ls="--", label="gyro range")
        axes[2].axhline(-gyro, color="gray", lw=0.8, ls="--")
    else:  # far beyond the flight's rates: named, not drawn
        axes[2].plot([], [], " ", label=f"gyro range +-{gyro:g} (off scale)")
    axes[2].set_ylim(low, high)
    axes[2].set_ylabel("body rate [deg/s]")
    axes[2].legend(loc="upper right", ncol=4, fontsize=8)
    if motors:
        thrust = res["motor_thrust"]
        for i in range(4):
            axes[3].plot(t, thrust[:, i], lw=1, label=f"M{i + 1}")
        limit = sc.vehicle.motor_thrust_limit
        axes[3].axhline(limit, color="gray", lw=0.8, ls="--", label="motor limit")
        axes[3].set_ylim(*headroom_limits([thrust], (limit,), room=0.25, low=0.0))
        axes[3].set_ylabel("motor thrust [N]")
        axes[3].legend(loc="upper right", ncol=5, fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig

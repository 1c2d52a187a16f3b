"""``hqsym study peers``: the Crazyflie firmware's own controllers as the yardstick.

hqsym's out-of-tree controller (``generated/crazyflie``, with its defaults) and the
firmware's Lee, Mellinger, Brescianini and PID controllers, compiled from
``$CRAZYFLIE_FIRMWARE_DIR`` (:mod:`hqsym.firmware`), each flown by the same host SITL
(``sitl/cf_peers.c``) exactly as the firmware's stabilizer flies them: 1 kHz ticks, setpoints as
the commander decodes full-state packets, ``state_t`` and ``sensorData_t`` as the estimator and the
IMU give them, the firmware's ``powerDistribution``, hqsym's battery compensation, cap and motor
model (``hqsym_vehicle_motors_from_commands``, checked tick by tick against the firmware's own
``powerDistributionCap``), and hqsym's rigid body with per-motor lag (``hqsym_vehicle_step``).

The vehicle is the ``crazyflie`` preset of :mod:`hqsym.vehicle` (the single source of truth: its
``c_fields()`` are written to a file the SITL reads) with the true mass 4 % above the controllers'
``CF_MASS`` = 0.029 kg, and a motor time constant of 0 or 30 ms.

Scenarios (firmware frames, hover point (0, 0, 1) m): ``recover-120`` and ``recover-170`` (hover
setpoint; start there at rest, rolled 120 / 170 deg about body x; 10 s), ``step`` (hover setpoint;
start at rest, level, 0.5 m behind in x; 10 s), ``circle-yaw-flip`` (circle r = 1 m about the hover
point at 20 deg/s, yaw following the phase; start at rest at its t = 0 point, +178 and -178 deg off
in yaw; 20 s); by name only (:data:`SPIN_SCENARIOS`), ``spin-x``, ``spin-y``, ``spin-z`` (hover
setpoint; start there, level, at rest but spinning at 2500 deg/s about that body axis; 10 s).

:class:`SitlOptions` choose the sensor and estimator chain and the disturbance of a flight: the
IMU's low-pass filters (``imu="bmi088"``, the firmware driver's), gyro noise and bias, the
firmware's extended Kalman filter on motion-capture positions instead of the true state
(``estimator="kalman"``), an estimate delay, a constant wind or a 1 - cos gust. The defaults are
the SITL's ideal chain (raw gyro and accelerometer, the true state, no disturbance). The
firmware's own supervisor runs in every flight; when it would cut the motors is recorded
(``supervisor_cut_s``), never acted on.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from hqsym.bindings import tableio
from hqsym.bindings.runtime import REQUIRED_CFLAGS, source_dirs
from hqsym.codegen.crazyflie import param_entries
from hqsym.designs.design import default_design
from hqsym.designs.vehicle import Vehicle, preset
from hqsym.simulation import firmware_tree as firmware

__all__ = [
    "config_params",
    "CONTROLLERS",
    "CONTROLLER_MASS",
    "HQSYM_PARAMS",
    "LAGS",
    "MASS_RATIO",
    "METRICS",
    "SCENARIOS",
    "SCENARIO_NAMES",
    "SPIN_SCENARIOS",
    "Flight",
    "SitlOptions",
    "build_sitl",
    "fly",
    "format_markdown",
    "peers_study",
    "peers_vehicle",
    "write_vehicle",
]

CONTROLLERS: tuple[str, ...] = ("hqsym", "lee", "mellinger", "brescianini", "pid")
"""hqsym's adapter, then the firmware's controllers, by the SITL's names."""
SCENARIOS: tuple[tuple[str, float], ...] = (
    ("recover-120", 0.0),
    ("recover-170", 0.0),
    ("step", 0.0),
    ("circle-yaw-flip", 178.0),
    ("circle-yaw-flip", -178.0),
)
"""``(scenario, initial yaw offset [deg])`` of the study."""
SPIN_SCENARIOS: tuple[tuple[str, float], ...] = (("spin-x", 0.0), ("spin-y", 0.0), ("spin-z", 0.0))
"""The spin scenarios (not in the default study): 2500 deg/s about one body axis at the start."""
SCENARIO_NAMES: tuple[str, ...] = ("recover-120", "recover-170", "step", "circle-yaw-flip",
                                   "spin-x", "spin-y", "spin-z")  # fmt: skip
"""Every scenario the SITL flies."""
LAGS: tuple[float, ...] = (0.0, 0.030)
"""Motor time constants [s]."""
CONTROLLER_MASS = 0.029
"""The mass every controller assumes [kg] (the firmware's ``CF_MASS``, hqsym's
``HQSYM_CF_MASS``)."""
MASS_RATIO = 1.04
"""True mass / controller mass."""
HQSYM_PARAMS: tuple[str, ...] = tuple(e.name for e in param_entries(default_design()))
"""hqsym's PARAM group (``controller_hqsym.c``): what ``hqsym_params`` may set."""
METRICS: dict[str, str] = {
    "final_err": "final_err_m",
    "max_err": "max_err_m",
    "t_within_5cm": "t_within_5cm_s",
    "alt_lost": "alt_lost_m",
    "max_rate_dps": "max_rate_dps",
    "nan_ticks": "nan_ticks",
    "final_yaw_err_deg": "final_yaw_err_deg",
    "capped_ticks": "capped_ticks",
    "gyro_clipped_ticks": "gyro_clipped_ticks",
    "gyro_fault_ticks": "gyro_fault_ticks",
    "gyro_saturated_ticks": "gyro_saturated_ticks",
    "tumble_s": "tumble_s",
    "supervisor_cut_s": "supervisor_cut_s",
    "supervisor_cut": "supervisor_cut",
    "cap_mismatch": "cap_mismatch",
    "est_att_err_max_deg": "est_att_err_max_deg",
    "est_att_std_at_max_deg": "est_att_std_at_max_deg",
    "est_att_err_final_deg": "est_att_err_final_deg",
    "est_pos_err_max_m": "est_pos_err_max_m",
    "kalman_resets": "kalman_resets",
    "onset_s": "onset_s",
    "onset_max_err": "onset_max_err_m",
    "onset_recover_s": "onset_recover_s",
    "late_rate_rms_dps": "late_rate_rms_dps",
}
"""The SITL's summary keys and the row names they get (``gyro_fault_ticks``: the adapter's
``n_gyro_faults``, -1 for the firmware's controllers; ``supervisor_cut``: ``none``, ``tumbled``,
``locked`` or ``reset``)."""
_COUNTS = {"nan_ticks", "capped_ticks", "gyro_clipped_ticks", "gyro_fault_ticks",
           "gyro_saturated_ticks", "cap_mismatch",
           "kalman_resets"}  # fmt: skip
_WORDS = {"supervisor_cut"}
MAX_ESTIMATE_DELAY = 0.1
"""The longest estimate delay the SITL holds [s] (its ring of 100 ticks)."""
_OUR_FLAGS: tuple[str, ...] = ("-std=gnu11", "-O2", "-Wall", "-Wextra", "-Werror",
                               *REQUIRED_CFLAGS, "-DHQSYM_FLOAT32",
                               "-DCONFIG_CONTROLLER_OOT")  # fmt: skip


@dataclass(frozen=True)
class Flight:
    """One flight of the study."""

    controller: str
    """one of :data:`CONTROLLERS`"""
    scenario: str
    """``recover-120``, ``recover-170``, ``step`` or ``circle-yaw-flip``"""
    yaw_offset: float = 0.0
    """initial yaw off the reference [deg]"""
    lag: float = 0.0
    """motor time constant [s]"""

    @property
    def label(self) -> str:
        """A file-name-safe name: ``<controller>_<scenario>[_yaw+178]_lag<ms>``."""
        yaw = f"_yaw{self.yaw_offset:+g}" if self.yaw_offset else ""
        return f"{self.controller}_{self.scenario}{yaw}_lag{round(self.lag * 1000)}ms"


def _finite(name: str, value: object, low: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"SitlOptions.{name} = {value!r}: must be a number")
    x = float(value)
    if not math.isfinite(x) or (low is not None and x < low):
        raise ValueError(f"SitlOptions.{name} = {value!r}: must be finite"
                         + (f" and >= {low:g}" if low is not None else ""))  # fmt: skip
    return x


def _vector(name: str, value: object, n: int) -> tuple[float, ...]:
    if not isinstance(value, (tuple, list)) or len(value) != n:
        raise ValueError(f"SitlOptions.{name} = {value!r}: must be {n} numbers")
    return tuple(_finite(f"{name}[{i}]", v) for i, v in enumerate(value))


@dataclass(frozen=True)
class SitlOptions:
    """The sensor and estimator chain and the disturbance of a SITL flight (validated on
    construction; :class:`ValueError` in one line). The defaults are the ideal chain."""

    estimator: str = "true"
    """``true`` (the true state) or ``kalman`` (the firmware's extended Kalman filter on
    motion-capture positions)"""
    kalman_start: str = "true"
    """the filter's initial attitude: ``true`` (converged before t = 0) or ``level`` (at the
    true yaw: the firmware's own kalmanCoreInit)"""
    imu: str = "raw"
    """``raw`` (readings unfiltered) or ``bmi088`` (the firmware driver's 80 Hz gyro and 30 Hz
    accelerometer lpf2p)"""
    estimate_delay: float = 0.0
    """delay of the state the controllers see [s]: whole ms, at most :data:`MAX_ESTIMATE_DELAY`"""
    gyro_noise: float = 0.0
    """gyro white noise, std per 1 kHz sample [rad/s]"""
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """gyro bias (and calibration) [deg/s]"""
    mocap_noise: float = 0.001
    """motion-capture position noise, std per axis [m]"""
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """constant disturbance acceleration, world (z up) [m/s^2]"""
    gust: tuple[float, float, float, float, float] | None = None
    """1 - cos gust: peak acceleration x, y, z [m/s^2], start [s], duration [s]"""
    seed: int = 0
    """the noise streams' seed (a flight is deterministic for a seed)"""

    def __post_init__(self) -> None:
        choices = (("estimator", ("true", "kalman")), ("kalman_start", ("true", "level")),
                   ("imu", ("raw", "bmi088")))  # fmt: skip
        for name, allowed in choices:
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"SitlOptions.{name} = {value!r}: one of {', '.join(allowed)}")
        delay = _finite("estimate_delay", self.estimate_delay, 0.0)
        ticks = delay * 1000.0
        if delay > MAX_ESTIMATE_DELAY + 1e-12 or abs(ticks - round(ticks)) > 1e-6:
            raise ValueError(f"SitlOptions.estimate_delay = {delay!r}: a whole number of ms in "
                             f"[0, {MAX_ESTIMATE_DELAY:g}] s")  # fmt: skip
        _finite("gyro_noise", self.gyro_noise, 0.0)
        _finite("mocap_noise", self.mocap_noise, 0.0)
        _vector("gyro_bias", self.gyro_bias, 3)
        _vector("wind", self.wind, 3)
        if self.gust is not None:
            gust = _vector("gust", self.gust, 5)
            if gust[3] < 0 or gust[4] <= 0:
                raise ValueError(f"SitlOptions.gust = {self.gust!r}: start >= 0 and duration > 0")
        if (isinstance(self.seed, bool) or not isinstance(self.seed, int)
                or not 0 <= self.seed < 2**64):  # fmt: skip
            raise ValueError(f"SitlOptions.seed = {self.seed!r}: an integer in [0, 2**64)")

    def args(self) -> list[str]:
        """The SITL's command-line options for these options."""

        def vec(values: Sequence[float]) -> str:
            return ",".join(repr(float(v)) for v in values)

        out = ["--estimator", self.estimator, "--kalman-start", self.kalman_start,
               "--imu", self.imu, "--estimate-delay", repr(float(self.estimate_delay)),
               "--gyro-noise", repr(float(self.gyro_noise)), "--gyro-bias", vec(self.gyro_bias),
               "--mocap-noise", repr(float(self.mocap_noise)), "--wind", vec(self.wind),
               "--seed", str(self.seed)]  # fmt: skip
        if self.gust is not None:
            out += ["--gust", vec(self.gust)]
        return out


def peers_vehicle(lag: float = 0.0) -> Vehicle:
    """The study's vehicle: the ``crazyflie`` preset with the true mass ``MASS_RATIO x
    CONTROLLER_MASS`` and the motor time constant ``lag`` [s]."""
    base = preset("crazyflie")
    return replace(base, name=f"crazyflie, mass +4 %, motor lag {lag * 1000:g} ms",
                   mass=MASS_RATIO * CONTROLLER_MASS, motor_time_constant=lag)  # fmt: skip


def write_vehicle(vehicle: Vehicle, path: Path) -> Path:
    """Write ``vehicle`` for the SITL: one ``hqsym_vehicle_t`` field a line (``name value...``,
    from :meth:`Vehicle.c_fields`, shortest round-trip decimals), then ``gyro_range``."""
    lines = [f"# {vehicle.name}"]
    for name, value in vehicle.c_fields().items():
        values = value if isinstance(value, (list, tuple)) else [value]
        lines.append(" ".join([name, *(repr(v) for v in values)]))
    lines.append(f"gyro_range {vehicle.gyro_range!r}")
    tableio.write_atomic(path, "\n".join(lines) + "\n")
    return path


def build_sitl(fw: Path | None = None) -> Path:
    """Build (or reuse) the peers SITL: the firmware's :data:`hqsym.firmware.PEER_SOURCES`,
    :data:`~hqsym.firmware.ESTIMATOR_SOURCES` (its Kalman filter) and
    :data:`~hqsym.firmware.SUPERVISOR_SOURCES` with its host flags (the last two with their own
    extra include folders), and hqsym's SITL, IMU, Kalman driver, host stubs, full-state packet,
    adapter, float32 runtime and vehicle with ``-Wall -Wextra -Werror``; returns the executable.
    Raises :class:`hqsym.firmware.FirmwareError` when the firmware (or a source the build needs)
    is missing or a build fails."""
    base = fw if fw is not None else firmware.require_firmware_dir()
    firmware.sources_present((*firmware.ESTIMATOR_SOURCES, *firmware.SUPERVISOR_SOURCES), base)
    gen, rt = source_dirs()
    sitl = rt / "tools" / "crazyflie_sitl"
    cf = gen / "crazyflie"  # the paper's adapter, rendered by `hqsym generate --crazyflie`
    ours = [sitl / "cf_peers.c", sitl / "cf_fullstate.c", sitl / "cf_imu.c", sitl / "cf_kalman.c",
            cf / "hqsym_crazyflie.c", cf / "controller_hqsym.c", gen / "hqsym_runtime.c",
            gen / "hqsym_control_law_f32.c", gen / "hqsym_params_valid_f32.c",
            rt / "tools" / "sim" / "hqsym_vehicle.c"]  # fmt: skip
    est_dirs = [f"-I{base / d}" for d in firmware.ESTIMATOR_INCLUDE_DIRS]
    sup_dirs = [f"-I{base / d}" for d in firmware.SUPERVISOR_INCLUDE_DIRS]
    flags = [*_OUR_FLAGS, *firmware.include_flags(base), *est_dirs,
             *(f"-I{d}" for d in (gen, cf, sitl, rt / "tools" / "sim"))]  # fmt: skip
    fw_flags = firmware.firmware_flags("host", base)
    objects = firmware.compile_objects(firmware.PEER_SOURCES, "host", fw=base)
    objects += firmware.compile_objects(firmware.ESTIMATOR_SOURCES, "host", fw=base,
                                        flags=[*fw_flags, *est_dirs])  # fmt: skip
    objects += firmware.compile_objects(firmware.SUPERVISOR_SOURCES, "host", fw=base,
                                        flags=[*fw_flags, *sup_dirs,
                                               *firmware.SUPERVISOR_DEFINES])  # fmt: skip
    objects += firmware.compile_objects(ours, "host", fw=base, flags=flags)
    host_flags = [*flags, *sup_dirs, *firmware.SUPERVISOR_DEFINES, "-include",
                  str(base / firmware.AUTOCONF)]  # fmt: skip
    objects += firmware.compile_objects([sitl / "cf_fw_host.c"], "host", fw=base, flags=host_flags)
    return firmware.link_executable("cf_peers", objects, "host")


def config_params(cfg: Any) -> dict[str, float]:
    """The PARAM writes of group ``hqsym`` that fly the configuration ``cfg``
    (:class:`hqsym.designs.config.Config`): every law parameter but ``g`` and every runtime
    option it sets away from the runtime's default, by its PARAM name
    (:func:`hqsym.codegen.crazyflie.param_entries`, the adapter's one list), and its
    ``[rate_loop]``: ``kwx kwy kwz``, ``motorTau leadRatio``."""
    fields = {e.field: e.name for e in param_entries(default_design())}
    out: dict[str, float] = {}
    for name, value in cfg.params.as_dict().items():
        if name != "g":
            out[fields[f"law.{name}"]] = float(value)
    defaults = vars(type(cfg.options)())
    for name, value in vars(cfg.options).items():  # the options the configuration sets (the
        key = f"law.{name}"  # adapter keeps its own stale time otherwise)
        if key in fields and value != defaults[name]:
            out[fields[key]] = float(value)
    if cfg.rate_gain is not None:
        out.update(zip(("kwx", "kwy", "kwz"), (float(k) for k in cfg.rate_gain), strict=True))
    out["motorTau"], out["leadRatio"] = (float(x) for x in cfg.lead)
    return out


def _check_params(params: Mapping[str, float] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, value in (params or {}).items():
        if name not in HQSYM_PARAMS:
            raise ValueError(f"hqsym_params {name!r}: not in hqsym's PARAM group; one of "
                             f"{', '.join(HQSYM_PARAMS)}")  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"hqsym_params {name} = {value!r}: must be a number")
        if not math.isfinite(float(value)):
            raise ValueError(f"hqsym_params {name} = {value!r}: must be finite")
        out[name] = float(value)
    return out


def _parse_summary(text: str) -> dict[str, Any]:
    for line in text.splitlines():
        if line.startswith("summary "):
            pairs = dict(item.split("=", 1) for item in line.split()[1:])
            row: dict[str, Any] = {}
            for key, name in METRICS.items():
                if key in _WORDS:
                    row[name] = pairs[key]
                    continue
                value = float(pairs[key])
                row[name] = int(value) if key in _COUNTS else value
            return row
    raise RuntimeError(f"hqsym: the peers SITL printed no summary line:\n{text}")


def fly(
    exe: Path,
    flight: Flight,
    vehicle_file: Path,
    csv_path: Path | None = None,
    hqsym_params: Mapping[str, float] | None = None,
    duration: float | None = None,
    *,
    options: SitlOptions | None = None,
) -> dict[str, Any]:
    """Fly ``flight`` in the SITL ``exe`` on the vehicle of ``vehicle_file``; returns its row
    (the flight's fields, the chain of ``options`` (default :class:`SitlOptions()`), then
    :data:`METRICS`). ``hqsym_params`` are PARAM writes of group ``hqsym`` before init
    (hqsym's flights only); ``duration`` [s] overrides the scenario's; ``csv_path`` receives the
    10 ms trace."""
    opts = options if options is not None else SitlOptions()
    if not isinstance(opts, SitlOptions):
        raise ValueError(f"options {opts!r}: must be a SitlOptions")
    cmd = [str(exe), "fly", flight.controller, flight.scenario, str(vehicle_file),
           "--yaw-offset", repr(float(flight.yaw_offset)), *opts.args()]  # fmt: skip
    if duration is not None:
        cmd += ["--duration", repr(float(duration))]
    if flight.controller == "hqsym":
        for name, value in _check_params(hqsym_params).items():
            cmd += ["--param", f"{name}={value!r}"]
    with contextlib.ExitStack() as stack:
        if csv_path is not None:  # the SITL writes a temporary file, renamed once it succeeds
            cmd += ["--csv", str(stack.enter_context(tableio.replacing(csv_path)))]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"hqsym: {' '.join(cmd)} failed: {proc.stderr.strip()}")
    summary = _parse_summary(proc.stdout)
    row: dict[str, Any] = {"controller": flight.controller, "scenario": flight.scenario,
                           "yaw_offset_deg": float(flight.yaw_offset),
                           "motor_tau_s": float(flight.lag), "estimator": opts.estimator,
                           "kalman_start": opts.kalman_start, "imu": opts.imu}  # fmt: skip
    row.update(summary)
    return row


def _read_trace(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.asarray(data[name], dtype=float) for name in data.dtype.names or ()}


def _fmt(value: float) -> str:
    """Three significant digits, no exponent (``never`` for NaN)."""
    if math.isnan(value):
        return "never"
    return f"{value:.0f}" if abs(value) >= 1000 else f"{value:.3g}"


def format_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The study's table in Markdown: one row per flight (errors in mm, times in s)."""
    head = (
        "| controller | scenario | lag [ms] | final error [mm] | largest error [m] | "
        "within 5 cm from [s] | altitude lost [m] | largest rate [deg/s] | NaN ticks |"
    )
    out = [head, "|" + "---|" * 9]
    for r in rows:
        scenario = r["scenario"] + (f" {r['yaw_offset_deg']:+g} deg" if r["yaw_offset_deg"] else "")
        t5 = r["t_within_5cm_s"]
        out.append(
            f"| {r['controller']} | {scenario} | {round(r['motor_tau_s'] * 1000)} | "
            f"{_fmt(1000 * r['final_err_m'])} | {_fmt(r['max_err_m'])} | "
            f"{'never' if math.isnan(t5) else f'{t5:.2f}'} | {_fmt(r['alt_lost_m'])} | "
            f"{r['max_rate_dps']:.0f} | {r['nan_ticks']} |"
        )
    return "\n".join(out) + "\n"


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


_COLORS = {"hqsym": "tab:green", "lee": "tab:purple", "mellinger": "tab:orange",
           "brescianini": "tab:blue", "pid": "tab:red"}  # fmt: skip


def _figures(
    out: Path,
    traces: Mapping[Flight, dict[str, np.ndarray]],
    controllers: Sequence[str],
    lags: Sequence[float],
) -> list[str]:
    plt = _plt()
    written: list[str] = []

    def panel_grid(cases: Sequence[tuple[str, float]]) -> tuple[Any, Any]:
        fig, axes = plt.subplots(len(cases), len(lags), figsize=(5.5 * len(lags),
                                 3.6 * len(cases)), sharex="row", squeeze=False)  # fmt: skip
        return fig, axes

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        with tableio.replacing(out / name) as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
        written.append(name)

    recover = [(s, 0.0) for s in ("recover-120", "recover-170")
               if any(f.scenario == s for f in traces)]  # fmt: skip
    if recover:
        fig, axes = panel_grid(recover)
        for i, (scenario, _) in enumerate(recover):
            for j, lag in enumerate(lags):
                ax = axes[i, j]
                for c in controllers:
                    tr = traces.get(Flight(c, scenario, 0.0, lag))
                    if tr is None:
                        continue
                    fell = tr["z"].min() < -25.0
                    ax.plot(tr["t"], tr["z"], color=_COLORS.get(c), lw=1.2,
                            label=c + (" (free fall, off scale)" if fell else ""))  # fmt: skip
                ax.axhline(1.0, color="gray", ls="--", lw=0.8)
                ax.set_ylim(-25.0, 3.0)
                ax.set_title(f"{scenario}, motor lag {lag * 1000:g} ms")
                ax.set_ylabel("altitude z [m] (setpoint 1 m)")
                ax.set_xlabel("time [s]")
                ax.legend(fontsize=7, loc="lower left")
        save(fig, "peers_recover_altitude.png")

    for scenario, name, cases in (
        ("step", "peers_step_error.png", [("step", 0.0)]),
        ("circle-yaw-flip", "peers_circle_error.png",
         [("circle-yaw-flip", 178.0), ("circle-yaw-flip", -178.0)]),
    ):  # fmt: skip
        present = [cs for cs in cases if any((f.scenario, f.yaw_offset) == cs for f in traces)]
        if not present:
            continue
        fig, axes = panel_grid(present)
        for i, (sc, yaw) in enumerate(present):
            for j, lag in enumerate(lags):
                ax = axes[i, j]
                for c in controllers:
                    tr = traces.get(Flight(c, sc, yaw, lag))
                    if tr is not None:
                        ax.semilogy(tr["t"], np.maximum(tr["err"], 1e-5), color=_COLORS.get(c),
                                    lw=1.2, label=c)  # fmt: skip
                ax.axhline(0.05, color="gray", ls="--", lw=0.8)
                yaw_text = f", yaw {yaw:+g} deg off" if yaw else ""
                ax.set_title(f"{scenario}{yaw_text}, motor lag {lag * 1000:g} ms")
                ax.set_ylabel("position error |p - pd| [m]")
                ax.set_xlabel("time [s]")
                ax.set_ylim(1e-4, 3.0)
                ax.legend(fontsize=7, loc="upper right", ncol=3)
        save(fig, name)
    return written


def peers_study(
    out_dir: str | Path,
    progress: Callable[[str], None] | None = None,
    hqsym_params: dict[str, float] | None = None,
    *,
    controllers: Sequence[str] = CONTROLLERS,
    scenarios: Sequence[tuple[str, float]] = SCENARIOS,
    lags: Sequence[float] = LAGS,
    duration: float | None = None,
    options: SitlOptions | None = None,
) -> dict[str, Any]:
    """Build everything, fly every controller in every scenario with every motor lag, and write
    ``peers_table.csv``, ``peers_table.md``, the figures and each flight's 10 ms trace
    (``peers_traces/<label>.csv``) to ``out_dir``; returns the summary (rows, firmware commit,
    vehicle, figures).

    ``hqsym_params`` override the adapter's law parameters before init (PARAM names of group
    ``hqsym``, e.g. ``{"kp": 5.0, "L": 3.0}``). ``controllers``, ``scenarios``, ``lags`` and
    ``duration`` [s] reduce the study (tests); ``options`` choose the sensor and estimator
    chain and the disturbance of every flight (default :class:`SitlOptions()`). Raises
    :class:`hqsym.firmware.FirmwareError` when ``$CRAZYFLIE_FIRMWARE_DIR`` is unset or invalid,
    :class:`ValueError` for a bad name or option.
    """
    say = progress or (lambda _text: None)
    opts = options if options is not None else SitlOptions()
    if not isinstance(opts, SitlOptions):
        raise ValueError(f"options {opts!r}: must be a SitlOptions")
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"controller {c!r}: one of {', '.join(CONTROLLERS)}")
    for sc, _yaw in scenarios:
        if sc not in SCENARIO_NAMES:
            raise ValueError(f"scenario {sc!r}: one of {', '.join(SCENARIO_NAMES)}")
    params = _check_params(hqsym_params)
    fw = firmware.require_firmware_dir()
    out = Path(out_dir)
    traces_dir = out / "peers_traces"
    traces_dir.mkdir(parents=True, exist_ok=True)
    say("peers: building the SITL with the firmware's controllers, Kalman filter and supervisor")
    exe = build_sitl(fw)
    vehicle_files = {lag: write_vehicle(peers_vehicle(lag),
                                        traces_dir / f"vehicle_lag{round(lag * 1000)}ms.txt")
                     for lag in lags}  # fmt: skip
    flights = [Flight(c, s, y, lag) for c in controllers for (s, y) in scenarios for lag in lags]
    rows: list[dict[str, Any]] = []
    traces: dict[Flight, dict[str, np.ndarray]] = {}
    for i, flight in enumerate(flights, 1):
        say(f"peers: {i}/{len(flights)} {flight.label}")
        trace = traces_dir / f"{flight.label}.csv"
        rows.append(fly(exe, flight, vehicle_files[flight.lag], trace, params, duration,
                        options=opts))  # fmt: skip
        traces[flight] = _read_trace(trace)
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    tableio.write_atomic(out / "peers_table.csv", table.getvalue())
    tableio.write_atomic(out / "peers_table.md", format_markdown(rows))
    say("peers: figures")
    figures = _figures(out, traces, controllers, lags)
    return {
        "firmware_commit": firmware.firmware_commit(fw),
        "firmware_dir": str(fw),
        "vehicle": peers_vehicle(0.0).describe(),
        "motor_time_constants_s": list(lags),
        "controller_mass_kg": CONTROLLER_MASS,
        "true_mass_kg": MASS_RATIO * CONTROLLER_MASS,
        "hqsym_params": params,
        "sitl_options": asdict(opts),
        "rows": rows,
        "table": "peers_table.csv",
        "table_markdown": "peers_table.md",
        "figures": figures,
        "traces": "peers_traces/",
    }

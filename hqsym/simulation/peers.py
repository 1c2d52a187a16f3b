"""``hqsym study peers``: the Crazyflie firmware's own controllers as the yardstick.

hqsym's out-of-tree controller (``generated/crazyflie``, with its defaults; or another design's
adapter, rendered into the build cache by :func:`adapter_dirs`) and the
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
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from hqsym.bindings import tableio
from hqsym.bindings.runtime import REQUIRED_CFLAGS, source_dirs
from hqsym.codegen.crazyflie import param_entries
from hqsym.designs.design import Design, default_design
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
    "adapter_dirs",
    "build_sitl",
    "fly",
    "adapter_name",
    "format_markdown",
    "format_table",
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


def adapter_dirs(design: Design | None = None) -> tuple[Path, Path]:
    """``(generated, crazyflie)``: the folders of ``design``'s float32 runtime and its rendered
    Crazyflie adapter (``hqsym generate --crazyflie``, with the design's own default gains). The
    paper's design: the committed ``generated/`` and ``generated/crazyflie``. Another design:
    ``<cache>/designs/<prefix>-<design hash>-<generator hash>-crazyflie``, rendered on first use
    (and again when a file there is not what ``generate`` wrote). Raises
    :class:`~hqsym.codegen.crazyflie.CrazyflieError` (one line) for a design without the adapter
    (no float32 variant)."""
    from hqsym import codegen
    from hqsym.bindings import runtime

    d = design if design is not None else default_design()
    if d.is_default:
        gen = source_dirs()[0]
        return gen, gen / "crazyflie"
    fingerprint = runtime._generator_fingerprint()
    out = runtime.cache_dir() / "designs" / f"{d.prefix}-{d.digest()}-{fingerprint}-crazyflie"
    if out.is_dir() and not codegen.folder_problems(out, d):
        return out, out / "crazyflie"
    with runtime._cache_writes(runtime.cache_dir()):
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=".gen-"))
        try:
            codegen.generate(tmp, d, crazyflie=True)
            if out.is_dir():  # an edited or incomplete folder: replaced, never used
                shutil.rmtree(out, ignore_errors=True)
            os.replace(tmp, out)
        except OSError:  # another process won the race
            if not out.is_dir():
                raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return out, out / "crazyflie"


def _alias_header(design: Design, folder: Path) -> Path:
    """``folder/hqsym_crazyflie.h`` for ``design``'s adapter: its header with the names the
    SITL (``cf_peers.c``) uses, ``hqsym_cf_t``, ``hqsym_cf_instance`` and ``hqsym_cf_param``,
    aliased to ``<prefix>_cf_...``; returns the folder (an include path ahead of the adapter's)."""
    p = design.prefix
    text = (f"/* generated by hqsym: the peers SITL's names for design {p}'s adapter */\n"
            "#ifndef HQSYM_PEERS_ALIAS_H\n#define HQSYM_PEERS_ALIAS_H\n"
            f'#include "{p}_crazyflie.h"\n'
            f"typedef {p}_cf_t hqsym_cf_t;\n"
            f"#define hqsym_cf_instance {p}_cf_instance\n"
            f"#define hqsym_cf_param {p}_cf_param\n#endif\n")  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    header = folder / "hqsym_crazyflie.h"
    if not header.is_file() or header.read_text() != text:
        tableio.write_atomic(header, text)
    return folder


def build_sitl(fw: Path | None = None, design: Design | None = None) -> Path:
    """Build (or reuse) the peers SITL: the firmware's :data:`hqsym.firmware.PEER_SOURCES`,
    :data:`~hqsym.firmware.ESTIMATOR_SOURCES` (its Kalman filter) and
    :data:`~hqsym.firmware.SUPERVISOR_SOURCES` with its host flags (the last two with their own
    extra include folders), and hqsym's SITL, IMU, Kalman driver, host stubs, full-state packet,
    adapter, float32 runtime and vehicle with ``-Wall -Wextra -Werror``; returns the executable.
    The adapter is ``design``'s (default: the paper's; :func:`adapter_dirs`), flown as the SITL's
    controller ``hqsym``. Raises :class:`hqsym.firmware.FirmwareError` when the firmware (or a
    source the build needs) is missing or a build fails."""
    d = design if design is not None else default_design()
    base = fw if fw is not None else firmware.require_firmware_dir()
    firmware.sources_present((*firmware.ESTIMATOR_SOURCES, *firmware.SUPERVISOR_SOURCES), base)
    rt = source_dirs()[1]
    gen, cf = adapter_dirs(d)  # the design's adapter, rendered by `hqsym generate --crazyflie`
    sitl = rt / "tools" / "crazyflie_sitl"
    p = d.prefix
    ours = [sitl / "cf_peers.c", sitl / "cf_fullstate.c", sitl / "cf_imu.c", sitl / "cf_kalman.c",
            cf / f"{p}_crazyflie.c", cf / f"controller_{p}.c", gen / f"{p}_runtime.c",
            gen / f"{p}_control_law_f32.c", gen / f"{p}_params_valid_f32.c",
            rt / "tools" / "sim" / "hqsym_vehicle.c"]  # fmt: skip
    alias = [] if d.is_default else [_alias_header(d, gen / "peers_alias")]
    est_dirs = [f"-I{base / d_}" for d_ in firmware.ESTIMATOR_INCLUDE_DIRS]
    sup_dirs = [f"-I{base / d_}" for d_ in firmware.SUPERVISOR_INCLUDE_DIRS]
    ours_flags = [f for f in _OUR_FLAGS if f != "-DHQSYM_FLOAT32"] + [f"-D{p.upper()}_FLOAT32"]
    flags = [*ours_flags, *firmware.include_flags(base), *est_dirs,
             *(f"-I{x}" for x in (*alias, gen, cf, sitl, rt / "tools" / "sim"))]  # fmt: skip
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
    return firmware.link_executable("cf_peers" if d.is_default else f"cf_peers_{p}", objects,
                                    "host")  # fmt: skip


def config_params(cfg: Any, design: Design | None = None) -> dict[str, float]:
    """The PARAM writes of group ``hqsym`` that fly the configuration ``cfg``
    (:class:`hqsym.designs.config.Config`): every law parameter but ``g`` and every runtime
    option it sets away from the runtime's default, by its PARAM name
    (:func:`hqsym.codegen.crazyflie.param_entries`, the adapter's one list), and its
    ``[rate_loop]``: ``kwx kwy kwz``, ``motorTau leadRatio``. ``design``: whose adapter
    (default: the paper's)."""
    fields = {e.field: e.name for e in param_entries(design or default_design())}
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


def _check_params(params: Mapping[str, float] | None,
                  design: Design | None = None) -> dict[str, float]:  # fmt: skip
    d = design if design is not None else default_design()
    names = HQSYM_PARAMS if d.is_default else tuple(e.name for e in param_entries(d))
    out: dict[str, float] = {}
    for name, value in (params or {}).items():
        if name not in names:
            raise ValueError(f"hqsym_params {name!r}: not in {d.prefix}'s PARAM group; one of "
                             f"{', '.join(names)}")  # fmt: skip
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
    design: Design | None = None,
) -> dict[str, Any]:
    """Fly ``flight`` in the SITL ``exe`` on the vehicle of ``vehicle_file``; returns its row
    (the flight's fields, the chain of ``options`` (default :class:`SitlOptions()`), then
    :data:`METRICS`). ``hqsym_params`` are PARAM writes of group ``hqsym`` before init
    (hqsym's flights only); ``duration`` [s] overrides the scenario's; ``csv_path`` receives the
    10 ms trace; ``design``: whose adapter ``exe`` flies (:func:`build_sitl`; checks the
    ``hqsym_params`` names)."""
    opts = options if options is not None else SitlOptions()
    if not isinstance(opts, SitlOptions):
        raise ValueError(f"options {opts!r}: must be a SitlOptions")
    cmd = [str(exe), "fly", flight.controller, flight.scenario, str(vehicle_file),
           "--yaw-offset", repr(float(flight.yaw_offset)), *opts.args()]  # fmt: skip
    if duration is not None:
        cmd += ["--duration", repr(float(duration))]
    if flight.controller == "hqsym":
        for name, value in _check_params(hqsym_params, design).items():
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
_STYLES = {"hqsym": "-", "lee": (0, (5, 2)), "mellinger": "-", "brescianini": "-.",
           "pid": (0, (1, 1))}  # fmt: skip
"""Line styles: distinct per controller, so equal curves (Lee and Mellinger falling alike) show
both (Lee dashed, wider, over Mellinger)."""
_WIDTHS = {"lee": 2.2}
_ORDER = {"lee": 3.0}
HOVER_Z = 1.0
"""The hover setpoint's altitude [m] (firmware frame, z up)."""


def _style(c: str, names: Mapping[str, str]) -> dict[str, Any]:
    return {"color": _COLORS.get(c), "ls": _STYLES.get(c, "-"), "lw": _WIDTHS.get(c, 1.2),
            "zorder": _ORDER.get(c, 2.0), "label": names.get(c, c)}  # fmt: skip


def _figures(
    out: Path,
    traces: Mapping[Flight, dict[str, np.ndarray]],
    controllers: Sequence[str],
    lags: Sequence[float],
    names: Mapping[str, str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[str]:
    """Draw the study's figures into ``out``; returns their names. ``names``: the legend's name
    of a controller (the adapter's design prefix); ``progress`` hears one line per figure."""
    from hqsym.simulation.axis_limits import log_limits, recovery_limits

    plt = _plt()
    say = progress or (lambda _text: None)
    shown = dict(names or {})
    written: list[str] = []
    recover = [(s, 0.0) for s in ("recover-120", "recover-170")
               if any(f.scenario == s for f in traces)]  # fmt: skip
    errors = [
        (name, [cs for cs in cases if any((f.scenario, f.yaw_offset) == cs for f in traces)])
        for name, cases in (
            ("peers_step_error.png", [("step", 0.0)]),
            ("peers_circle_error.png", [("circle-yaw-flip", 178.0), ("circle-yaw-flip", -178.0)]),
        )
    ]
    jobs = ([("peers_recover_altitude.png", recover)] if recover else []) + [
        (n, cs) for n, cs in errors if cs]  # fmt: skip

    def grid(cases: Sequence[tuple[str, float]]) -> tuple[Any, Any]:
        fig, axes = plt.subplots(len(cases), len(lags), figsize=(5.5 * len(lags), 3.6 * len(cases)
                            + 0.6), sharex="row", squeeze=False, layout="constrained")  # fmt: skip
        return fig, axes

    def save(fig: Any, axes: Any, name: str) -> None:
        handles: dict[str, Any] = {}
        for ax in axes.flat:
            for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
                handles.setdefault(label, h)
        fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                   ncol=min(len(handles), 6), fontsize=8)  # fmt: skip
        with tableio.replacing(out / name) as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
        written.append(name)

    for k, (name, cases) in enumerate(jobs, 1):
        say(f"peers: figure {k}/{len(jobs)} {name}")
        fig, axes = grid(cases)
        for i, (sc, yaw) in enumerate(cases):
            for j, lag in enumerate(lags):
                ax = axes[i, j]
                flown = [(c, traces[Flight(c, sc, yaw, lag)]) for c in controllers
                         if Flight(c, sc, yaw, lag) in traces]  # fmt: skip
                yaw_text = f", yaw {yaw:+g} deg off" if yaw else ""
                ax.set_title(f"{sc}{yaw_text}, motor lag {lag * 1000:g} ms")
                ax.set_xlabel("time [s]")
                if name == "peers_recover_altitude.png":
                    _altitude_panel(ax, flown, shown, recovery_limits)
                    continue
                for c, tr in flown:
                    positive = tr["err"] > 0  # the start's zero has no place on a log axis
                    ax.semilogy(tr["t"][positive], tr["err"][positive], **_style(c, shown))
                ax.axhline(0.05, color="gray", ls="--", lw=0.8, label="5 cm")
                ax.set_ylabel("position error |p - pd| [m]")
                ax.set_ylim(*log_limits([tr["err"] for _, tr in flown], marks=(0.05,)))
        save(fig, axes, name)
    return written


def _altitude_panel(ax: Any, flown: Sequence[tuple[str, dict[str, np.ndarray]]],
                    names: Mapping[str, str], limits: Any) -> None:  # fmt: skip
    """One recovery panel: the altitudes of the flights that recover, on their own range; those
    that fall far are drawn to the edge and named in a note with their lowest altitude."""
    axis = limits({c: tr["z"] for c, tr in flown}, HOVER_Z)
    for c, tr in flown:
        style = _style(c, names)
        if c in axis.fallen:
            style["label"] += " (falls, off scale)"
        ax.plot(tr["t"], tr["z"], **style)
    ax.axhline(HOVER_Z, color="gray", ls="--", lw=0.8, label="setpoint")
    ax.set_ylim(axis.low, axis.high)
    ax.set_ylabel("altitude z [m]")
    if axis.fallen:
        text = "; ".join(f"{names.get(c, c)} falls to {z:.1f} m" for c, z in axis.fallen.items())
        ax.annotate(f"off scale: {text}", xy=(0.98, 0.03), xycoords="axes fraction",
                    ha="right", va="bottom", fontsize=7,
                    bbox={"boxstyle": "round", "fc": "white", "ec": "0.7"})  # fmt: skip


def adapter_name(design: Design | None = None) -> str:
    """The adapter's name in the study's rows, traces and figures: the design's prefix
    (``hqsym`` for the paper's), ``<prefix>-adapter`` when the prefix is a firmware
    controller's."""
    p = (design if design is not None else default_design()).prefix
    return f"{p}-adapter" if p in CONTROLLERS[1:] else p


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
    design: Design | None = None,
) -> dict[str, Any]:
    """Build everything, fly every controller in every scenario with every motor lag, and write
    ``peers_table.csv``, ``peers_table.md``, the figures and each flight's 10 ms trace
    (``peers_traces/<label>.csv``) to ``out_dir``; returns the summary (rows, firmware commit,
    vehicle, figures).

    ``design`` (default: the paper's) is the design whose Crazyflie adapter flies as ``hqsym``
    (:func:`adapter_dirs`: another design's is rendered with its own default gains); its rows,
    traces and figures carry :func:`adapter_name`. ``hqsym_params`` override the adapter's law
    parameters before init (PARAM names of the adapter's group, e.g. ``{"kp": 5.0, "L": 3.0}``).
    ``controllers``, ``scenarios``, ``lags`` and ``duration`` [s] reduce the study (tests);
    ``options`` choose the sensor and estimator chain and the disturbance of every flight
    (default :class:`SitlOptions()`). ``progress`` hears one line per phase: the build, each
    flight, the tables, each figure. Raises :class:`hqsym.firmware.FirmwareError` when
    ``$CRAZYFLIE_FIRMWARE_DIR`` is unset or invalid, :class:`ValueError` for a bad name or
    option, :class:`~hqsym.codegen.crazyflie.CrazyflieError` for a design without the adapter.
    """
    say = progress or (lambda _text: None)
    d = design if design is not None else default_design()
    opts = options if options is not None else SitlOptions()
    if not isinstance(opts, SitlOptions):
        raise ValueError(f"options {opts!r}: must be a SitlOptions")
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"controller {c!r}: one of {', '.join(CONTROLLERS)}")
    for sc, _yaw in scenarios:
        if sc not in SCENARIO_NAMES:
            raise ValueError(f"scenario {sc!r}: one of {', '.join(SCENARIO_NAMES)}")
    params = _check_params(hqsym_params, d)
    fw = firmware.require_firmware_dir()
    out = Path(out_dir)
    traces_dir = out / "peers_traces"
    traces_dir.mkdir(parents=True, exist_ok=True)
    name = adapter_name(d)
    names = {"hqsym": name}
    if not d.is_default:
        say(f"peers: rendering design {d.prefix!r}'s Crazyflie adapter")
        adapter_dirs(d)
    whose = "hqsym's" if d.is_default else f"design {d.prefix!r}'s"
    say(
        f"peers: building the SITL with {whose} adapter and the firmware's controllers, Kalman "
        "filter and supervisor"
    )
    exe = build_sitl(fw, d)
    vehicle_files = {lag: write_vehicle(peers_vehicle(lag),
                                        traces_dir / f"vehicle_lag{round(lag * 1000)}ms.txt")
                     for lag in lags}  # fmt: skip
    flights = [Flight(c, s, y, lag) for c in controllers for (s, y) in scenarios for lag in lags]
    rows: list[dict[str, Any]] = []
    traces: dict[Flight, dict[str, np.ndarray]] = {}
    for i, flight in enumerate(flights, 1):
        shown = replace(flight, controller=names.get(flight.controller, flight.controller))
        say(f"peers: {i}/{len(flights)} {shown.label}")
        trace = traces_dir / f"{shown.label}.csv"
        row = fly(exe, flight, vehicle_files[flight.lag], trace, params, duration,
                  options=opts, design=d)  # fmt: skip
        row["controller"] = shown.controller
        rows.append(row)
        traces[flight] = _read_trace(trace)
    say("peers: writing peers_table.csv and peers_table.md")
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    tableio.write_atomic(out / "peers_table.csv", table.getvalue())
    tableio.write_atomic(out / "peers_table.md", format_markdown(rows))
    figures = _figures(out, traces, controllers, lags, names, say)
    summary: dict[str, Any] = {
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
    if not d.is_default:  # the paper's summary stays as recorded (docs/data/study_peers.json)
        summary["design"] = {
            "prefix": d.prefix,
            "digest": d.digest(),
            "adapter": name,
            "source": None if d.source is None else str(d.source.path),
        }
    return summary


def format_table(summary: Mapping[str, Any]) -> str:
    """The study's results as ``hqsym study peers`` prints them: one row per flight (final and
    largest error, time within 5 cm, altitude lost, largest rate, NaN ticks), aligned, with
    where the files went below."""
    head = ("controller", "scenario", "lag [ms]", "final err [mm]", "max err [m]",
            "within 5 cm [s]", "alt lost [m]", "max rate [deg/s]", "NaN")  # fmt: skip
    body = []
    for r in summary["rows"]:
        t5 = r["t_within_5cm_s"]
        body.append((r["controller"],
                     r["scenario"] + (f" {r['yaw_offset_deg']:+g}" if r["yaw_offset_deg"] else ""),
                     f"{round(r['motor_tau_s'] * 1000)}", _fmt(1000 * r["final_err_m"]),
                     _fmt(r["max_err_m"]),
                     "never" if t5 is None or math.isnan(t5) else f"{t5:.2f}",
                     _fmt(r["alt_lost_m"]), f"{r['max_rate_dps']:.0f}",
                     str(r["nan_ticks"])))  # fmt: skip
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(
            c.ljust(w) if i < 2 else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    out = [line(head), line(["-" * w for w in widths]), *(line(b) for b in body)]
    design = summary.get("design")
    adapter = f"design {design['prefix']}'s adapter" if design else "hqsym's adapter"
    out.append(f"{len(body)} flights: {adapter} and the firmware's controllers at commit "
               f"{str(summary['firmware_commit'])[:12]}")  # fmt: skip
    return "\n".join(out) + "\n"

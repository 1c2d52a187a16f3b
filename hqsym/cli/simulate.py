"""``hqsym simulate`` (a scenario, on hqsym's simulator or the firmware SITL) and ``hqsym demo``
(the paper's experiment, compiled), with what the flight commands share: which configuration
flies, the rate loop it carries, the SITL's chain flags."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from hqsym.bindings import tableio
from hqsym.cli.common import (
    _START,
    UsageError,
    add_design_flag,
    check_duration,
    check_precision,
    design_of,
    out_dir,
    progress_done,
    report_written,
    start_progress,
)
from hqsym.designs.config import load_config
from hqsym.designs.design import Design


def simulate_out(scenario: str, sitl: bool = False) -> str:
    """``simulate``'s default output folder: ``out/`` and the scenario's name (a built-in's, or
    a scenario file's stem), ``-sitl`` added for the firmware SITL."""
    name = Path(scenario).stem if scenario.endswith(".toml") else scenario
    return f"out/{name}{'-sitl' if sitl else ''}"


def _cmd_simulate(args: argparse.Namespace) -> int:
    from hqsym.bindings import tableio
    from hqsym.simulation.scenario import ScenarioError, load_scenario
    from hqsym.simulation.sim import MAX_DURATION

    if args.out is None:
        args.out = simulate_out(args.scenario, args.sitl)

    if args.duration is not None:
        check_duration("--duration", args.duration, 0.01, MAX_DURATION)
    if args.sitl:
        return _simulate_sitl(args)
    for flag, value in (("--estimator", args.estimator), ("--kalman-start", args.kalman_start),
                        ("--imu", args.imu), ("--motor-lag", args.motor_lag),
                        ("--yaw-offset", args.yaw_offset)):  # fmt: skip
        if value is not None:
            raise UsageError(f"{flag}: for the firmware SITL only (add --sitl)")
    try:
        scenario = None if args.scenario == "paper" else load_scenario(args.scenario)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    design = design_of(args)
    check_precision(design, args.controller, "--controller")
    config, config_label = flown_config(args.config, design, getattr(scenario, "vehicle", None))
    cfg = load_config(config, design=design)
    out = out_dir("--out", args.out)
    args.config_label = config_label
    with tableio.writing(args.format):
        return _simulate(args, scenario, design, cfg, out)


def _simulate_sitl(args: argparse.Namespace) -> int:
    """``hqsym simulate SCENARIO --sitl``: hqsym's rendered Crazyflie adapter in the firmware
    SITL (the peers study's: the firmware's motor chain and supervisor, its Kalman filter with
    --estimator kalman), with the configuration's gains as PARAM writes."""
    from hqsym.simulation import peers
    from hqsym.tools.firmware import FirmwareError

    if args.design is not None:
        raise UsageError("--design: --sitl flies the Crazyflie adapter built on the committed "
                         "generated/ design")  # fmt: skip
    if args.scenario not in peers.SCENARIO_NAMES:
        raise UsageError(f"--sitl: scenario {args.scenario!r}: one of "
                         f"{', '.join(peers.SCENARIO_NAMES)}")  # fmt: skip
    if args.controller != "c":
        raise UsageError("--controller: --sitl flies the adapter (the float32 runtime)")
    if args.format != "csv":
        raise UsageError(f"--format {args.format}: --sitl writes its trace as CSV only")
    lag = 0.0 if args.motor_lag is None else args.motor_lag
    if not (math.isfinite(lag) and 0.0 <= lag <= 1.0):
        raise UsageError(f"--motor-lag {lag!r}: must lie in [0, 1] s")
    if args.yaw_offset is not None and not math.isfinite(args.yaw_offset):
        raise UsageError(f"--yaw-offset {args.yaw_offset!r}: must be finite")
    design = design_of(args)
    config, label = flown_config(args.config, design, peers.peers_vehicle(lag))
    params = None if config == str(tuned_path()) else peers.config_params(
        load_config(config, design=design))  # fmt: skip
    if params is not None and config is None:  # the paper's gains on the Crazyflie's mass
        params["mass"] = peers.CONTROLLER_MASS
    out = out_dir("--out", args.out)
    try:
        from hqsym.tools.firmware import require_firmware_dir

        require_firmware_dir()  # before any work: the only stderr line
    except FirmwareError as exc:
        raise UsageError(f"--sitl needs the Crazyflie firmware: {exc}") from None
    try:
        options = peers.SitlOptions(estimator=args.estimator or "true",
                                    kalman_start=args.kalman_start or "true",
                                    imu=args.imu or "raw")  # fmt: skip
        flight = peers.Flight("hqsym", args.scenario, args.yaw_offset or 0.0, lag)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    say = start_progress("simulate", args)
    say(f"building the firmware SITL and flying {flight.label} with {label}")
    try:
        exe = peers.build_sitl()
        out.mkdir(parents=True, exist_ok=True)
        vf = peers.write_vehicle(peers.peers_vehicle(lag), out / f"{flight.label}_vehicle.txt")
        trace = out / f"{flight.label}.csv"
        row = peers.fly(exe, flight, vf, trace, params, args.duration, options=options)
    except FirmwareError as exc:
        raise UsageError(f"--sitl needs the Crazyflie firmware: {exc}") from None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    row["config"] = label
    summary = out / f"{flight.label}_summary.json"
    from hqsym.bindings.jsonout import dumps

    tableio.write_atomic(summary, dumps(row) + "\n")
    progress_done()
    report_written(args, (trace, summary))
    t5 = row["t_within_5cm_s"]
    sys.stdout.write(
        "| scenario | estimate | motor lag | altitude lost | within 5 cm after | final error | "
        "largest body rate | supervisor cut |\n|---|---|---|---|---|---|---|---|\n"
        f"| {flight.label} | {options.estimator} ({options.imu} IMU) | {1000 * lag:g} ms | "
        f"{row['alt_lost_m']:.3f} m | {'never' if t5 != t5 else f'{t5:.2f} s'} | "
        f"{1e3 * row['final_err_m']:.3f} mm | {row['max_rate_dps']:.0f} deg/s | "
        f"{row['supervisor_cut']} |\n\ngains: {label}\n"
    )
    return 0


def tuned_path() -> Path:
    from hqsym.codegen.crazyflie import TUNED

    return TUNED


def flown_config(value: str | None, design: Design, vehicle: Any) -> tuple[str | None, str]:
    """The configuration a flight takes and how to name it: ``--config FILE``; ``paper`` (the
    design's defaults: for the paper's design, the paper's gains); by default the tuned
    configuration of the ``crazyflie`` vehicle (hqsym/tuned/crazyflie.toml) when the paper's
    design flies a vehicle derived from that preset, else the design's defaults."""
    from hqsym.codegen.crazyflie import TUNED

    if value == "paper":
        return None, "the design's defaults" if not design.is_default else "the paper's gains"
    if value is not None:
        return value, value
    if design.is_default and vehicle is not None and vehicle.name.startswith("crazyflie"):
        return str(TUNED), "hqsym/tuned/crazyflie.toml (the crazyflie vehicle's tuned gains)"
    return None, "the design's defaults" if not design.is_default else "the paper's gains"


def with_rate_loop(vehicle: Any, cfg: Any) -> Any:
    """``vehicle`` with the configuration's ``[rate_loop]`` (gains, lead) where it has one."""
    from dataclasses import replace

    if cfg.rate_gain is not None:
        vehicle = replace(vehicle, rate_gain=cfg.rate_gain)
    if cfg.lead != (0.0, 1.0):
        vehicle = replace(vehicle, lead_motor_tau=cfg.lead[0], lead_ratio=cfg.lead[1])
    return vehicle


def _simulate(args: argparse.Namespace, scenario: Any, design: Design, cfg: Any, out: Path) -> int:
    """``hqsym simulate`` once its arguments are checked."""
    from dataclasses import replace

    from hqsym.simulation.experiments import format_summary, run_paper
    from hqsym.simulation.scenario import fly, metrics, write_outputs

    say = start_progress("simulate", args)
    if scenario is None:
        duration = 30.0 if args.duration is None else args.duration
        say(f"simulating {duration:g} s twice (h(0) = +1 and -1)")
        rows, files = run_paper(out, controller=args.controller, duration=duration,
                                design=design, params=cfg.params)  # fmt: skip
        progress_done()
        report_written(args, files)
        sys.stdout.write(format_summary(rows))
        return 0
    if args.controller not in ("c", "c-f32") and scenario.vehicle.actuators == "motors":
        raise UsageError(f"--controller {args.controller}: a vehicle with motors flies the "
                         "compiled runtime (c or c-f32)")  # fmt: skip
    if args.duration is not None:
        scenario = replace(scenario, duration=args.duration)
    if scenario.vehicle.actuators == "motors":
        # the configuration's [rate_loop] flies the rate loop, as the adapter's kw* and lead
        scenario = replace(scenario, vehicle=with_rate_loop(scenario.vehicle, cfg))
    say(
        f"flying {scenario.name} ({scenario.duration:g} s) on {scenario.vehicle.name} with "
        f"{args.config_label}"
    )
    res = fly(scenario, cfg.params, design, args.controller, cfg.options)
    summary = {"scenario": scenario.name, "vehicle": scenario.vehicle.name,
               "design": design.prefix, "config": args.config_label, **metrics(res)}  # fmt: skip
    title = f"{scenario.name} on {scenario.vehicle.name}" + (
        "" if design.is_default else f" (design {design.prefix})"
    )
    files = write_outputs(scenario, res, summary, out, title)
    progress_done()
    report_written(args, files)
    sys.stdout.write(_format_metrics(summary))
    return 0


def _format_metrics(summary: dict[str, Any]) -> str:
    """The printed summary of one flight."""

    def ms(x: float) -> str:
        return "never" if not math.isfinite(x) else f"{x:.2f} s"

    return (
        f"| scenario | altitude lost | within 5 cm after | final error | largest error | "
        f"largest body rate | saturated | NaN |\n|---|---|---|---|---|---|---|---|\n"
        f"| {summary['scenario']} | {summary['altitude_lost_m']:.3f} m | "
        f"{ms(summary['time_within_5cm_s'])} | {1e3 * summary['final_error_m']:.3f} mm | "
        f"{summary['max_error_m']:.3f} m | {summary['max_body_rate_deg_s']:.0f} deg/s | "
        f"{100 * summary['saturation_share']:.1f} % | {summary['nan_count']} |\n"
        + (f"\ngains: {summary['config']}\n" if "config" in summary else "")
    )


def add_sitl_chain(parser: argparse.ArgumentParser, scope: str) -> None:
    """The firmware SITL's sensor and estimator chain flags (``--estimator``, ``--kalman-start``,
    ``--imu``: :class:`hqsym.simulation.peers.SitlOptions`' choices), their help saying where
    they apply (``scope``)."""
    parser.add_argument("--estimator", choices=["true", "kalman"], default=None,
                        help=f"{scope}: fly on the true state or the firmware's extended Kalman "
                        "filter on 100 Hz motion capture, 1 mm noise (default: true)")  # fmt: skip
    parser.add_argument("--kalman-start", choices=["true", "level"], default=None,
                        help=f"{scope}, --estimator kalman: the filter's initial attitude, the "
                        "true one or level (the firmware's start; default: true)")  # fmt: skip
    parser.add_argument("--imu", choices=["raw", "bmi088"], default=None,
                        help=f"{scope}: the gyro and accelerometer raw, or through the BMI088 "
                        "driver's low-pass filters (default: raw)")  # fmt: skip


def _cmd_demo(args: argparse.Namespace) -> int:
    import json

    from hqsym import codegen
    from hqsym.bindings import runtime
    from hqsym.simulation.experiments import format_summary, run_paper

    out = out_dir("--out", args.out)  # before any work
    design = design_of(args)
    say = start_progress("demo", args)
    checked: list[str] = []

    def check_generated() -> None:
        """The committed generated/ regenerated in memory and compared (while the figures are
        drawn in a child process)."""
        gen_dir, which = runtime.committed_generated()
        stale = codegen.check(gen_dir)
        if stale:
            raise UsageError(f"{gen_dir} ({which}) differs from freshly generated code; run "
                             "`hqsym generate`")  # fmt: skip
        manifest = json.loads((gen_dir / codegen.MANIFEST).read_text(encoding="utf-8"))
        checked.append(f"regenerated the C code: {len(manifest['files'])} files, identical to "
                       f"{which}: {gen_dir}")  # fmt: skip

    if design.is_default:
        say("building the C runtime")
    else:
        say(f"generating design {design.prefix} ({design.digest()}) and building its runtime")
    lib = runtime.build_library("double", design=design)
    say("simulating the paper's experiment, h(0) = +1 and -1; writing tables and figures"
        + ("; regenerating the C code" if design.is_default else ""))  # fmt: skip
    rows, files = run_paper(out, controller="c", design=design,
                            meanwhile=check_generated if design.is_default else None)  # fmt: skip
    from dataclasses import asdict

    from hqsym.bindings.jsonout import dumps

    elapsed = time.perf_counter() - _START
    summary = out / "demo_summary.json"
    tableio.write_atomic(summary, dumps({"command": "hqsym demo", "elapsed_s": elapsed,
                                         "runs": [asdict(r) for r in rows],
                                         "files": [p.name for p in files]}) + "\n")  # fmt: skip
    say.done()
    if not say.quiet:
        for line in [f"built the C runtime: {lib}", *checked,
                     *(f"wrote {p}" for p in [*files, summary])]:  # fmt: skip
            print(line, file=sys.stderr)
        print(f"hqsym demo: done in {elapsed:.1f} s (since the command started)", file=sys.stderr)
    sys.stdout.write(format_summary(rows))
    return 0


def add_parsers(sub: Any) -> None:
    """Register ``simulate``, ``demo`` on the subcommands ``sub``."""
    sim = sub.add_parser("simulate", help="fly a scenario and write figures, CSV and a JSON "
                         "summary (docs/studies.md)")  # fmt: skip
    sim.add_argument("scenario", metavar="SCENARIO",
                     help="paper (the experiment of Section VI), recover-120, recover-170, step, "
                     "circle-yaw-flip, or a scenario file (.toml, hqsym.scenario)")  # fmt: skip
    add_design_flag(sim)
    sim.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="TOML configuration (parameters), or `paper` for the design's defaults (the "
        "paper's gains); default: the crazyflie vehicle's tuned configuration "
        "(hqsym/tuned/crazyflie.toml) when the paper's design flies a crazyflie scenario, else "
        "the design's defaults; the summary says which was flown",
    )
    sim.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="folder for the CSV, JSON and figures (default: out/SCENARIO, the scenario's name "
        "or its file's stem: out/paper, out/step; with --sitl out/SCENARIO-sitl)",
    )
    sim.add_argument(
        "--controller",
        default="c",
        choices=["c", "c-f32", "symbolic", "lee"],
        help="the compiled runtime (double, float32), the Python reference step, "
        "or the Lee baseline (default: c)",
    )
    sim.add_argument("--duration", type=float, default=None, metavar="S",
                     help="simulated seconds, 0.01 to 600 (default: the scenario's; paper: "
                     "30)")  # fmt: skip
    sim.add_argument("--format", default="csv", choices=["csv", "parquet", "arrow"],
                     help="the results' tables: CSV, Parquet or Arrow IPC (default: "
                     "csv)")  # fmt: skip
    sim.add_argument("--sitl", action="store_true",
                     help="fly hqsym's rendered Crazyflie adapter in the firmware SITL (the "
                     "firmware's motor chain and supervisor; needs CRAZYFLIE_FIRMWARE_DIR): "
                     "SCENARIO one of recover-120 recover-170 step circle-yaw-flip spin-x spin-y "
                     "spin-z")  # fmt: skip
    add_sitl_chain(sim, "--sitl")
    sim.add_argument("--motor-lag", type=float, default=None, metavar="S",
                     help="--sitl: the motors' time constant [s] (default: 0)")  # fmt: skip
    sim.add_argument(
        "--yaw-offset",
        type=float,
        default=None,
        metavar="DEG",
        help="--sitl: the initial yaw off the reference (circle-yaw-flip) [deg]",
    )
    sim.set_defaults(func=_cmd_simulate)
    demo = sub.add_parser("demo", help="regenerate, build, and reproduce the paper's experiment")
    add_design_flag(demo)
    demo.add_argument(
        "--out",
        default="out/demo",
        metavar="DIR",
        help="folder for the CSV and figures (default: out/demo)",
    )
    demo.set_defaults(func=_cmd_demo)

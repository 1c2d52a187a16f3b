"""``hqsym tune``: gains for a design on a vehicle over scenarios (and their families)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from hqsym.cli.common import (
    UsageError,
    add_design_flag,
    check_out_dir,
    dask_client,
    design_of,
    load_toml,
    out_dir,
    progress_done,
    report_written,
    start_progress,
)
from hqsym.cli.simulate import flown_config, with_rate_loop
from hqsym.designs.config import ConfigError, load_config


def _tune_settings(path: str | None) -> tuple[Any, dict[str, tuple[float, float]] | None]:
    """``[tune.weights]`` and ``[tune.space]`` of a settings file."""
    from dataclasses import fields

    from hqsym.simulation.tune import Weights

    if path is None:
        return Weights(), None
    data = load_toml("--settings", path)
    unknown = sorted(set(data) - {"tune"})
    tune = data.get("tune", {})
    if unknown or not isinstance(tune, dict) or set(tune) - {"weights", "space"}:
        raise UsageError(f"--settings {path}: expected only [tune.weights] and [tune.space]")
    names = {f.name for f in fields(Weights)}
    weights: dict[str, float] = {}
    for key, value in tune.get("weights", {}).items():
        if key not in names:
            raise UsageError(f"--settings {path}: tune.weights.{key}: unknown; known: "
                             f"{', '.join(sorted(names))}")  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(float(value)) and value >= 0):  # fmt: skip
            raise UsageError(f"--settings {path}: tune.weights.{key} = {value!r}: a number >= 0")
        weights[key] = float(value)
    space: dict[str, tuple[float, float]] | None = None
    if "space" in tune:
        space = {}
        for key, value in tune["space"].items():
            if (not isinstance(value, list) or len(value) != 2 or any(
                    isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)
                    or not 0 < value[0] < value[1] < math.inf):  # fmt: skip
                raise UsageError(f"--settings {path}: tune.space.{key} = {value!r}: [low, high] "
                                 "with 0 < low < high")  # fmt: skip
            space[key] = (float(value[0]), float(value[1]))
    return Weights(**weights), space


def _vehicle(value: str) -> Any:
    return _vehicle_and_variations(value)[0]


def _vehicle_and_variations(value: str) -> tuple[Any, Any]:
    """The ``--vehicle`` (a preset or a TOML file's ``[vehicle]``) and the file's
    ``[variations]`` (or None)."""
    from hqsym.designs.vehicle import VehicleError, parse_vehicle, preset
    from hqsym.simulation.variations import VariationError, Variations

    try:
        if not value.endswith(".toml"):
            return preset(value), None
        data = load_toml("--vehicle", value)
        if "vehicle" not in data:
            raise UsageError(f"--vehicle {value}: no [vehicle] table")
        vehicle = parse_vehicle(data["vehicle"], f"--vehicle {value}: [vehicle]")
        variations = None
        if "variations" in data:
            variations = Variations.parse(data["variations"], f"--vehicle {value}: [variations]")
        return vehicle, variations
    except (VehicleError, VariationError) as exc:
        raise UsageError(str(exc)) from None


def _variations_file(path: str) -> Any:
    """``--variations FILE``: its ``[variations]`` table."""
    from hqsym.simulation.variations import VariationError, Variations

    data = load_toml("--variations", path)
    if set(data) != {"variations"}:
        raise UsageError(f"--variations {path}: expected only a [variations] table")
    try:
        return Variations.parse(data["variations"], f"--variations {path}: [variations]")
    except VariationError as exc:
        raise UsageError(str(exc)) from None


def _cmd_tune(args: argparse.Namespace) -> int:

    from hqsym.simulation.scenario import ScenarioError, load_scenario
    from hqsym.simulation.tune import parse_measure, tune, write_report
    from hqsym.simulation.variations import VariationError

    if not 10 <= args.budget <= 1_000_000:
        raise UsageError(f"--budget {args.budget}: must lie in [10, 1000000] evaluations")
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be >= 0")
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise UsageError(f"--workers {args.workers}: must lie in [1, 1024]")
    if not 1 <= args.samples <= 4096:
        raise UsageError(f"--samples {args.samples}: must lie in [1, 4096] members")
    if not (math.isfinite(args.rate_fraction) and 0 < args.rate_fraction <= 1):
        raise UsageError(f"--rate-fraction {args.rate_fraction}: must lie in (0, 1]")
    try:
        parse_measure(args.objective)
    except ValueError as exc:
        raise UsageError(f"--objective: {exc}") from None
    if not args.out.endswith(".toml"):
        raise UsageError(f"--out {args.out}: the tuned configuration is a .toml file")
    check_out_dir("--out", str(Path(args.out).parent))  # created once the inputs are checked
    if Path(args.out).is_dir():
        raise UsageError(f"--out {args.out}: is a folder, not a file")
    vehicle, variations = _vehicle_and_variations(args.vehicle)
    if args.variations is not None:
        variations = _variations_file(args.variations)
    try:
        scenarios = [load_scenario(s) for s in args.scenarios]
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    for sc in scenarios:
        if sc.vehicle.actuators != "motors":
            raise UsageError(f"scenario {sc.name}: tune flies vehicles with motors")
    if vehicle.actuators != "motors":
        raise UsageError(f"--vehicle {args.vehicle}: tune flies vehicles with motors "
                         "(e.g. crazyflie)")  # fmt: skip
    weights, space = _tune_settings(args.settings)
    design = design_of(args)
    config, config_label = flown_config(args.config, design, vehicle)
    try:
        start = load_config(config, design=design)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    vehicle = with_rate_loop(vehicle, start)  # the start's [rate_loop] flies the rate loop
    dask = dask_client("--dask", args.dask)
    out_dir("--out", str(Path(args.out).parent))  # like simulate's and study's folders
    say = start_progress("tune", args)
    say(f"starting from {config_label}")
    members = [1 if sc.variations is None and variations is None else args.samples
               for sc in scenarios]  # fmt: skip
    say.phase(f"differential evolution over {len(scenarios)} scenario(s) x {max(members)} "
              f"member(s), {args.budget} evaluations of {sum(members)} flight(s) each "
              "(progress: evaluations)", lazy=True)  # fmt: skip

    try:
        result = tune(vehicle, scenarios, design, budget=args.budget, seed=args.seed,
                      workers=args.workers, dask=dask,
                      weights=weights, space=space,
                      progress=say.step, variations=variations, samples=args.samples,
                      measure=args.objective, rate_fraction=args.rate_fraction,
                      start=start.params)  # fmt: skip
    except VariationError as exc:
        raise UsageError(str(exc)) from None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    say("writing the configuration, the report and the figures")
    command = "hqsym " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["tune"] else "hqsym tune"
    files = write_report(result, design, vehicle, scenarios, Path(args.out), command)
    progress_done()
    report_written(args, files)
    sys.stdout.write(Path(files[1]).read_text())
    return 0 if result.verify_passed else 1


def add_parsers(sub: Any) -> None:
    """Register ``tune`` on the subcommands ``sub``."""
    tn = sub.add_parser("tune", help="find gains for a design on a vehicle over scenarios "
                        "(differential evolution; docs/studies.md)")  # fmt: skip
    add_design_flag(tn)
    tn.add_argument("--vehicle", required=True, metavar="V",
                    help="a preset (crazyflie) or a .toml file with a [vehicle] table")  # fmt: skip
    tn.add_argument("--scenarios", required=True, nargs="+", metavar="S",
                    help="built-in scenarios (recover-120, recover-170, step, circle-yaw-flip) "
                    "or .toml files")  # fmt: skip
    tn.add_argument("--budget", type=int, default=600, metavar="N",
                    help="objective evaluations, exactly (each flies every member of every "
                    "scenario), at least 10 (default: 600)")  # fmt: skip
    tn.add_argument("--variations", metavar="FILE", default=None,
                    help="TOML with a [variations] table: the family flown for the scenarios "
                    "without their own (default: the --vehicle file's; "
                    "hqsym.simulation.variations)")  # fmt: skip
    tn.add_argument("--samples", type=int, default=8, metavar="N",
                    help="members of each family, the nominal first (Sobol, by --seed; "
                    "default: 8)")  # fmt: skip
    tn.add_argument("--objective", default="worst", metavar="M",
                    help="a scenario's cost over its members: worst, or cvar:ALPHA (the mean "
                    "of the worst ALPHA share; default: worst)")  # fmt: skip
    tn.add_argument("--rate-fraction", type=float, default=0.8, metavar="F",
                    help="the body rate must stay within this share of the gyro's range; a "
                    "candidate beyond it is penalised (default: 0.8)")  # fmt: skip
    tn.add_argument("--config", metavar="FILE", default=None,
                    help="the configuration to start from (its gains are the first candidate, "
                    "its other parameters and [rate_loop] stay), or `paper` for the design's "
                    "defaults; default: hqsym/tuned/crazyflie.toml for the paper's design on a "
                    "crazyflie vehicle, else the design's defaults")  # fmt: skip
    tn.add_argument("--seed", type=int, default=0, help="optimiser seed (default: 0)")
    tn.add_argument("--workers", type=int, default=None,
                    help="processes (default: all cores)")  # fmt: skip
    tn.add_argument("--dask", metavar="ADDRESS", default=None,
                    help="the Dask scheduler to evaluate on (hqsym[cluster])")  # fmt: skip
    tn.add_argument("--settings", metavar="FILE", default=None,
                    help="TOML with [tune.weights] (altitude_lost, time_within, "
                    "tracking_error, peak_rate, saturation) and [tune.space] (gain = [low, "
                    "high])")  # fmt: skip
    tn.add_argument("--out", required=True, metavar="FILE",
                    help="the tuned configuration (.toml); report, figures beside it")  # fmt: skip
    tn.set_defaults(func=_cmd_tune)

"""``hqsym study``: the studies of docs/studies.md, hqsym's simulator and the firmware SITL's."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hqsym.bindings import tableio
from hqsym.cli.common import (
    Progress,
    UsageError,
    add_design_flag,
    check_duration,
    dask_client,
    design_of,
    out_dir,
    progress_done,
    start_progress,
)
from hqsym.cli.simulate import add_sitl_chain
from hqsym.designs.config import load_config
from hqsym.designs.design import Design


def _cmd_study(args: argparse.Namespace) -> int:
    from hqsym.simulation.sim import MAX_DURATION

    if not 1 <= args.n <= 1_000_000:
        raise UsageError(f"-n {args.n}: must lie in [1, 1000000]")
    check_duration("--duration", args.duration, 0.01, MAX_DURATION)
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise UsageError(f"--workers {args.workers}: must lie in [1, 1024]")
    sitl = ("peers", "margins", "robustness")
    if args.study in sitl and args.format != "csv":
        raise UsageError(f"--format {args.format}: study {args.study} writes its tables as CSV "
                         "only")  # fmt: skip
    for flag, value in (("--estimator", args.estimator), ("--kalman-start", args.kalman_start),
                        ("--imu", args.imu)):  # fmt: skip
        if value is not None and args.study not in ("peers", "margins"):
            raise UsageError(f"{flag}: only study peers and margins take the SITL's estimator "
                             "chain (robustness flies both)")  # fmt: skip
    takes = {"--controllers": ("margins", "robustness"), "--scenarios": ("margins",),
             "--grid-ms": ("margins",), "--tolerance-ms": ("margins",),
             "--rows": ("robustness",), "--estimators": ("robustness",)}  # fmt: skip
    for flag, studies_ in takes.items():
        if getattr(args, flag[2:].replace("-", "_")) is not None and args.study not in studies_:
            raise UsageError(f"{flag}: only study {' and '.join(studies_)} takes it")
    if args.config is not None and args.study not in sitl:
        raise UsageError("--config: only study peers, margins and robustness fly the adapter's "
                         "law parameters")  # fmt: skip
    design = design_of(args)
    out = out_dir("--out", args.out)
    with tableio.writing(args.format):
        result = _study(args, design, out)
    from hqsym.bindings.jsonout import dumps

    text = dumps(result)
    tableio.write_atomic(out / f"{args.study}_summary.json", text + "\n")
    from hqsym.simulation.studies import format_study

    sys.stdout.write(format_study(args.study, result))  # tables; the JSON went to the file
    return 0


def _study(args: argparse.Namespace, design: Design, out: Path) -> dict[str, Any]:
    """The study ``hqsym study`` names, once its arguments are checked; returns its summary."""
    from hqsym.simulation import studies

    say = start_progress("study", args)
    result: dict[str, Any]
    if args.study == "noise":
        say("noise: three feedbacks from two starts")
        result = studies.noise_study(out, design=design)
    elif args.study == "global":
        dask = dask_client("--dask", args.dask)
        say.phase(f"global: {args.n} starts, {args.duration:g} s each", lazy=True)
        result = studies.global_study(out, n=args.n, duration=args.duration,
                                      workers=args.workers, progress=say.step,
                                      dask=dask, design=design)  # fmt: skip
    elif args.study == "disturbance":
        say("disturbance: 120 s with b, then beyond K")
        result = studies.disturbance_study(out, design=design)
    elif args.study == "lee":
        say("lee: hybrid and Lee from 180 deg")
        result = studies.lee_comparison(out, design=design)
    elif args.study in ("peers", "margins", "robustness"):
        result = _sitl_study(args, design, out, say)
    else:
        say("rate: the paper's scenario at 11 controller rates")
        result = studies.rate_study(out, design=design)
    say(f"{args.study}: writing {args.study}_summary.json")  # _cmd_study writes it next
    progress_done()
    return result


def _sitl_study(args: argparse.Namespace, design: Design, out: Path, say: Progress
                ) -> dict[str, Any]:  # fmt: skip
    """``study peers``, ``margins`` or ``robustness``: the SITL's studies (the adapter and the
    firmware's controllers), their options checked before any work."""
    from hqsym.codegen.crazyflie import CrazyflieError
    from hqsym.simulation import robustness
    from hqsym.simulation.peers import CONTROLLERS, SCENARIOS, SitlOptions, peers_study
    from hqsym.tools.firmware import FirmwareError

    if args.design is not None and args.study != "peers":
        raise UsageError(f"--design: study {args.study} flies the paper design's adapter only "
                         "(study peers flies a design's)")  # fmt: skip
    params = None
    if args.config is not None:  # the configuration, as PARAM writes of the adapter
        from hqsym.simulation.peers import config_params

        params = config_params(load_config(args.config, design=design), design)
    try:
        options = SitlOptions(estimator=args.estimator or "true",
                              kalman_start=args.kalman_start or "true",
                              imu=args.imu or "raw")  # fmt: skip
        controllers = args.controllers or CONTROLLERS
        if args.study == "peers":
            return peers_study(out, progress=say, hqsym_params=params, options=options,
                               design=design)  # fmt: skip
        if args.study == "margins":
            scenarios = (robustness.parse_scenarios(args.scenarios) if args.scenarios
                         else SCENARIOS)  # fmt: skip
            return robustness.margins_study(
                out, progress=say, hqsym_params=params, controllers=controllers,
                scenarios=scenarios, options=options,
                grid_ms=10 if args.grid_ms is None else args.grid_ms,
                tolerance_ms=1 if args.tolerance_ms is None else args.tolerance_ms,
            )  # fmt: skip
        return robustness.robustness_study(out, progress=say, hqsym_params=params,
                                           controllers=controllers, variations=args.rows,
                                           estimators=args.estimators or
                                           tuple(robustness.ESTIMATORS))  # fmt: skip
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except FirmwareError as exc:
        raise UsageError(f"study {args.study} needs the Crazyflie firmware: {exc}") from None
    except CrazyflieError as exc:
        raise UsageError(f"--design: {exc}") from None


def add_parsers(sub: Any) -> None:
    """Register ``study`` on the subcommands ``sub``."""
    st = sub.add_parser("study", help="the studies: noise, global, disturbance, rate, lee, peers, "
                        "margins, robustness")  # fmt: skip
    st.add_argument("study", choices=["noise", "global", "disturbance", "rate", "lee", "peers",
                                      "margins", "robustness"])  # fmt: skip
    add_design_flag(st)
    st.add_argument(
        "--out",
        default="out/studies",
        metavar="DIR",
        help="folder for the figures, CSV and summary JSON (default: out/studies)",
    )
    st.add_argument(
        "-n", type=int, default=1000, help="global: number of random initial states (default: 1000)"
    )
    st.add_argument("--duration", type=float, default=60.0, metavar="S",
                    help="global: horizon of each run, 0.01 to 600 s (default: 60)")  # fmt: skip
    st.add_argument(
        "--workers", type=int, default=None, help="global: processes (default: all cores)"
    )
    st.add_argument("--config", metavar="FILE", default=None,
                    help="peers: the adapter's law parameters (a configuration TOML, e.g. from "
                    "hqsym tune; default: the adapter's defaults)")  # fmt: skip
    st.add_argument("--dask", metavar="ADDRESS", default=None,
                    help="global: the Dask scheduler to run on (hqsym[cluster])")  # fmt: skip
    add_sitl_chain(st, "peers, margins")
    st.add_argument("--controllers", nargs="+", metavar="C", default=None,
                    help="margins, robustness: the controllers flown (hqsym lee mellinger "
                    "brescianini pid; default: all)")  # fmt: skip
    st.add_argument("--scenarios", nargs="+", metavar="S", default=None,
                    help="margins: the scenarios (recover-120 recover-170 step "
                    "circle-yaw-flip+178 circle-yaw-flip-178 spin-x spin-y spin-z; default: "
                    "the first five)")  # fmt: skip
    st.add_argument("--grid-ms", type=int, default=None, metavar="MS",
                    help="margins: the coarse grid's step, 1 to 150 ms (default: 10)")  # fmt: skip
    st.add_argument("--tolerance-ms", type=int, default=None, metavar="MS",
                    help="margins: the bisection's tolerance, 1 ms to the grid's step "
                    "(default: 1)")  # fmt: skip
    st.add_argument("--rows", nargs="+", metavar="V", default=None,
                    help="robustness: the variations flown (nominal, lag20, ..., spin-z; "
                    "default: all)")  # fmt: skip
    st.add_argument("--estimators", nargs="+", metavar="E", default=None,
                    help="robustness: the chains (true kalman; default: both)")  # fmt: skip
    st.add_argument("--format", default="csv", choices=["csv", "parquet", "arrow"],
                    help="the study's tables: CSV, Parquet or Arrow IPC (default: "
                    "csv)")  # fmt: skip
    st.set_defaults(func=_cmd_study)

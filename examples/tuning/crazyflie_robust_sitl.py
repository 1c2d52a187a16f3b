"""The shipped Crazyflie gains (hqsym/tuned/crazyflie.toml): a worst-case search on the peers SITL.

`hqsym tune` optimises a design on hqsym's compiled vehicle simulator, for any design and vehicle.
The Crazyflie's shipped gains are found here instead, on the peers SITL (hqsym.simulation.peers):
the rendered adapter itself (float32, the adapter's per-axis body-rate loop), the firmware's own
mixer and motor chain, compiled from $CRAZYFLIE_FIRMWARE_DIR. The objective is a sum over a family
of vehicles (FAMILY: motor lag 0-50 ms, mass +25 % / -15 %, battery thrust x 0.85, inertia x 0.7 and
x 1.5, one motor at 80 %) and four scenarios (recover-170, step, circle-yaw-flip +-178 deg) of the
flight's figures plus heavy penalties for each of the targets of the issue "Flight-worthy off the
nominal model" it misses (``limits``), so a candidate that misses a row pays for it.

    python examples/tuning/crazyflie_robust_sitl.py --search 600 --out hqsym/tuned/crazyflie.toml
    python examples/tuning/crazyflie_robust_sitl.py --out out/cf.toml    # evaluate SHIPPED only

The search is SciPy's differential evolution (seed 0, deferred updating) in a log box around a
hand-picked start (SPACE, START), K, b_max and z_max fixed (b_max = the crazyflie preset's
disturbance envelope, 2.5 m/s^2). It writes the configuration TOML (the law's gains and
``[rate_loop] kw``) and, beside it, the report ``<stem>_report.json`` / ``.md`` in hqsym tune's
format: the previous and the new gains flown in every member of the family.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

import hqsym.simulation.peers as peers
from hqsym.designs.design import default_design
from hqsym.designs.vehicle import preset
from hqsym.simulation.robustness import Variation, flight_holds

FAMILY: list[dict[str, Any]] = [
    {"lag": 0.0}, {"lag": 0.02}, {"lag": 0.03}, {"lag": 0.04}, {"lag": 0.05},
    {"mass": 1.25}, {"mass": 0.85}, {"batt": 0.85}, {"inertia": 0.7}, {"inertia": 1.5},
    {"eff": (0.8, 1.0, 1.0, 1.0)}, {"delay": 0.02},
    {"lag": 0.0, "imu": "bmi088"}, {"lag": 0.02, "imu": "bmi088"},
    {"lag": 0.03, "imu": "bmi088"}, {"lag": 0.05, "imu": "bmi088"},
    {"lag": 0.0, "imu": "bmi088", "estimator": "kalman"},
    {"lag": 0.03, "imu": "bmi088", "estimator": "kalman"},
    {"inertia": 0.7, "imu": "bmi088"}, {"inertia": 0.7, "imu": "bmi088", "estimator": "kalman"},
]  # fmt: skip
"""The members: one change each from the nominal (mass +4 % of the controller's estimate; the
raw IMU, the true state), the motor lag behind the BMI088 driver's low-pass filters, and the
firmware's Kalman estimate (started at the true attitude, 1 mm motion capture)."""
CASES = [("recover-170", 0.0), ("step", 0.0), ("circle-yaw-flip", 178.0),
         ("circle-yaw-flip", -178.0)]  # fmt: skip
SPACE = [("kp", 10, 25), ("kv", 4.5, 8.5), ("L", 2.2, 2.85), ("kq", 12, 19), ("kz", 0.4, 1.5),
         ("delta", 0.12, 0.35), ("kwxy", 60, 200), ("kwz", 8, 30), ("motorTau", 0.01, 0.06),
         ("leadRatio", 0.2, 0.8)]  # fmt: skip
START = (17.05, 6.110, 2.788, 14.48, 0.555, 0.257, 153.6, 9.16, 0.0175, 0.286)
"""The search's first candidate (the previous search's result)."""
FIXED = {"K": 2.8, "bMax": 2.5, "zMax": 8.0}
SHIPPED = {"kp": 23.075873883008242, "kv": 7.4284347250242675, "L": 2.8111374557070095,
           "kq": 13.68948432012209, "kz": 0.5268254796194033, "delta": 0.1367421737242615,
           "kwxy": 105.5556471887399, "kwz": 14.364636317222125, "motorTau": 0.04365319867264839,
           "leadRatio": 0.3177076736228748}  # fmt: skip
"""The result of ``--search 600`` (the shipped gains; 640 evaluations: whole generations)."""
PREVIOUS = {"kp": 33.12901650997316, "kv": 6.302170077907435, "L": 4.52201309066315,
            "kq": 23.697872393258297, "kz": 0.07707899368218218, "K": 0.9731700071284413,
            "bMax": 0.5, "zMax": 3.0, "delta": 0.5, "kwx": 200.0, "kwy": 200.0,
            "kwz": 200.0, "motorTau": 0.0, "leadRatio": 1.0}  # fmt: skip
"""The gains shipped before (hqsym tune on the nominal vehicle; that adapter had no lead: every
value is written, so the comparison does not depend on the adapter's current defaults)."""
PARAM_OF = {"kp": "kp", "kv": "kv", "L": "L", "kq": "kq", "kz": "kz", "delta": "delta",
            "K": "K", "bMax": "b_max", "zMax": "z_max"}  # fmt: skip


def sitl_params(values: dict[str, float]) -> dict[str, float]:
    """PARAM writes of group hqsym for ``values`` (kwxy -> kwx, kwy)."""
    p = {**FIXED, **values}
    if "kwxy" in p:
        p["kwx"] = p["kwy"] = p.pop("kwxy")
    return p


class Family:
    """The SITL and one vehicle file per member."""

    def __init__(self, tmp: Path) -> None:
        self.exe = peers.build_sitl()
        self.files: dict[int, Path] = {}
        self.options: dict[int, peers.SitlOptions] = {}
        tmp.mkdir(parents=True, exist_ok=True)
        for i, c in enumerate(FAMILY):  # a member as a row of hqsym study robustness
            v = Variation(f"member{i}", _label(c), mass=c.get("mass", peers.MASS_RATIO),
                          lag=c.get("lag", 0.0), battery=c.get("batt", 1.0),
                          effectiveness=c.get("eff", (1.0, 1.0, 1.0, 1.0)),
                          inertia=c.get("inertia", 1.0),
                          estimate_delay=c.get("delay", 0.0))  # fmt: skip
            self.files[i] = peers.write_vehicle(v.vehicle(), tmp / f"member{i}.txt")
            self.options[i] = v.options(
                peers.SitlOptions(imu=c.get("imu", "raw"), estimator=c.get("estimator", "true"))
            )

    def fly(self, params: dict[str, float]) -> list[tuple[dict[str, Any], str, dict[str, Any]]]:
        out = []
        for i, c in enumerate(FAMILY):
            for sc, yaw in CASES:
                f = peers.Flight("hqsym", sc, yaw, c.get("lag", 0.0))
                row = peers.fly(self.exe, f, self.files[i], hqsym_params=params,
                                options=self.options[i])  # fmt: skip
                out.append((c, sc + (f"{yaw:+g}" if yaw else ""), row))
        return out


def limits(c: dict[str, Any], k: str) -> tuple[float, float, float]:
    """(altitude lost [m], time within 5 cm [s], final error [m]) the issue asks of member c."""
    circle = k.startswith("circle")
    lost, t5, fin = 0.5, (1.5 if k == "step" else 3.0), (0.002 if circle else 0.005)
    if c.get("lag", 0.0) > 0:
        lost, t5 = (0.8, 4.0) if k == "recover-170" else (lost, 2.0 if k == "step" else 4.5)
        fin = fin * 1.5 if circle else 0.005
    elif "mass" in c or "batt" in c:
        lost, t5, fin = lost * 1.5, t5 * 1.5, 0.005
    elif "inertia" in c or "eff" in c or "delay" in c:
        lost, t5, fin = lost * 1.5, t5 * 1.5, fin * 1.5
    return lost, t5, fin


def cost(flights: list[tuple[dict[str, Any], str, dict[str, Any]]]) -> float:
    """The figures, plus a penalty for every missed target (and peak rate > 1,560 deg/s up to
    40 ms of lag, 80 % of the gyro's range with a margin)."""
    total = 0.0
    for c, k, r in flights:
        fin, t5, lost, rate = (r["final_err_m"], r["t_within_5cm_s"], r["alt_lost_m"],
                               r["max_rate_dps"])  # fmt: skip
        cc = 200.0 if not (math.isfinite(fin) and fin < 0.05) or r["nan_ticks"] else 0.0
        if not flight_holds(r):  # a late wobble or a supervisor cut (hqsym study robustness)
            cc += 50.0 + min(r["late_rate_rms_dps"], 1000.0)
        t5 = 20.0 if not math.isfinite(t5) else t5
        cc += 10 * min(lost, 5.0) + t5 + 200 * min(fin, 0.05)
        ml, mt, mf = limits(c, k)
        cc += 20 * (lost > ml) + 50 * max(0.0, lost - ml) + 20 * (t5 > mt) + 10 * max(0.0, t5 - mt)
        cc += 20 * (fin > mf) + 1e4 * max(0.0, min(fin, 0.05) - mf)
        if c.get("lag", 0.0) <= 0.04 and rate > 1560:
            cc += 20.0 + 0.2 * (rate - 1560)
        total += cc
    return total


def _metrics(r: dict[str, Any], duration: float) -> dict[str, float]:
    """A SITL row in hqsym tune's report keys."""
    return {"altitude_lost_m": r["alt_lost_m"], "time_within_5cm_s": r["t_within_5cm_s"],
            "final_error_m": r["final_err_m"], "max_body_rate_deg_s": r["max_rate_dps"],
            "saturation_share": r["capped_ticks"] / (1000 * duration + 1),
            "nan_count": r["nan_ticks"]}  # fmt: skip


def _label(c: dict[str, Any]) -> str:
    if "lag" in c:
        return (f"lag{round(1000 * c['lag'])}ms" + (f" {c['imu']}" if "imu" in c else "")
                + (f" {c['estimator']}" if "estimator" in c else ""))  # fmt: skip
    if "delay" in c:
        return f"delay{round(1000 * c['delay'])}ms"
    key, value = next(iter(c.items()))
    chain = "".join(f" {c[k]}" for k in ("imu", "estimator") if k in c)
    return f"{key}{value[0] if isinstance(value, tuple) else value:g}{chain}"


def write(out: Path, values: dict[str, float], fam: Family, evaluations: int, command: str) -> None:
    """The configuration and the report (hqsym tune's format) for ``values``."""
    design = default_design()
    params = {PARAM_OF[k]: v for k, v in {**FIXED, **values}.items() if k in PARAM_OF}
    kw = (values["kwxy"], values["kwxy"], values["kwz"])
    lead = (values.get("motorTau", 0.0), values.get("leadRatio", 1.0))
    new, old = fam.fly(sitl_params(values)), fam.fly(PREVIOUS)
    lines = ["# hqsym: gains of design hqsym for vehicle crazyflie, worst case over a family on "
             "the peers SITL", f"# {command}",
             f"# objective {cost(old):.6g} (the gains shipped before) -> {cost(new):.6g} after "
             f"{evaluations} evaluations (examples/tuning/crazyflie_robust_sitl.py)",
             f"m = {preset('crazyflie').mass!r}  # the vehicle's mass"]  # fmt: skip
    full = {**design.default_params().as_dict(), "m": preset("crazyflie").mass, **params}
    for name, value in full.items():
        if name == "m":
            continue
        lines.append(f"{name} = {value!r}" + ("  # tuned" if name in params else ""))
    lines += ["", "[rate_loop]", f"kw = [{kw[0]!r}, {kw[1]!r}, {kw[2]!r}]  # tuned: kwx kwy kwz"]
    if lead != (0.0, 1.0):
        lines += [f"motor_tau = {lead[0]!r}  # tuned: the lead's motorTau [s]",
                  f"lead_ratio = {lead[1]!r}  # tuned: leadRatio"]  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    before, after = {}, {}
    for (c, k, r_old), (_, _, r_new) in zip(old, new, strict=True):
        dur = 20.0 if k.startswith("circle") else 10.0
        before[f"{k} {_label(c)}"] = _metrics(r_old, dur)
        after[f"{k} {_label(c)}"] = _metrics(r_new, dur)
    from hqsym.verification.verify import verify

    rep = verify(design, n=200, params=design.params(**full))
    report = {"design": "hqsym", "vehicle": preset("crazyflie").describe(),
              "objective_before": cost(old), "objective": cost(new), "evaluations": evaluations,
              "params": full, "tuned": sorted(params), "rate_loop_kw": list(kw),
              "rate_loop_lead": list(lead),
              "before": before, "after": after, "verify_passed": rep.passed,
              "verify_failed_rows": rep.failed(), "simulator": "peers SITL",
              "family": [_label(c) for c in FAMILY]}  # fmt: skip
    from hqsym.bindings.jsonout import dumps

    out.with_name(out.stem + "_report.json").write_text(dumps(report) + "\n")
    from hqsym.simulation.tune import TuneResult, report_text
    from hqsym.symbolic.params import Params

    result = TuneResult(params=Params(**full), objective=cost(new), objective_before=cost(old),
                        evaluations=evaluations, before=before, after=after,
                        names=tuple(sorted(params)), verify_passed=rep.passed,
                        verify_failed_rows=rep.failed())  # fmt: skip
    out.with_name(out.stem + "_report.md").write_text(
        report_text(result, design, preset("crazyflie")).replace("| defaults |", "| previous |")
    )


POPULATION = 32
"""The search's population: SciPy's ``popsize=3`` per gain (30 for the 10 gains), which its Sobol
initialisation rounds up to a power of two."""


def search_generations(budget: int) -> int:
    """The generations ``--search budget`` runs, the initial population included: ``budget //
    30``, 30 being SciPy's ``popsize=3`` times the 10 gains (at least 2)."""
    return max(2, budget // (3 * len(SPACE)))


def search_evaluations(budget: int) -> int:
    """The evaluations ``--search budget`` makes: :func:`search_generations` whole generations of
    :data:`POPULATION` (600 -> 20 x 32 = 640, 480 -> 512): the budget names the generations, the
    evaluations are what is counted, printed and recorded."""
    return POPULATION * search_generations(budget)


def search(fam: Family, budget: int) -> tuple[dict[str, float], int]:
    """Differential evolution (seed 0) over SPACE from START, :func:`search_evaluations`
    evaluations (``budget`` rounded up to whole generations); the best values and the count."""
    from scipy.optimize import differential_evolution

    def values(x: np.ndarray) -> dict[str, float]:
        return {n: float(math.exp(v)) for (n, _, _), v in zip(SPACE, x, strict=True)}

    def f(x: np.ndarray) -> float:
        try:
            return cost(fam.fly(sitl_params(values(x))))
        except RuntimeError:  # a set the adapter refuses
            return 1e6

    pool = ThreadPoolExecutor(2)
    done, best = [0], [math.inf]
    total = search_evaluations(budget)

    def mapper(fn: Any, xs: Any) -> list[float]:
        out = list(pool.map(fn, list(xs)))
        done[0] += len(out)
        best[0] = min(best[0], *out)
        print(f"search: {done[0]}/{total} evaluations, best {best[0]:.6g}", file=sys.stderr,
              flush=True)  # fmt: skip
        return out

    pm = 3
    res = differential_evolution(f, [(math.log(lo), math.log(hi)) for _, lo, hi in SPACE], seed=0,
                                 popsize=pm, maxiter=search_generations(budget) - 1,
                                 tol=0, atol=0, polish=False, updating="deferred",
                                 workers=mapper, x0=np.log(START), init="sobol")  # fmt: skip
    if done[0] != total:
        raise RuntimeError(f"the search made {done[0]} evaluations, not {total}")
    return values(res.x), done[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--search",
        type=int,
        default=0,
        metavar="BUDGET",
        help=f"run the search for BUDGET // 30 generations of {POPULATION} candidates (600 -> 640 "
        "evaluations, printed and recorded; default: re-evaluate SHIPPED)",
    )
    ap.add_argument("--out", default="out/tune/crazyflie_robust.toml")
    args = ap.parse_args()
    out = Path(args.out)
    fam = Family(out.parent / "members")
    if args.search:
        values, evaluations = search(fam, args.search)
    else:
        values, evaluations = dict(SHIPPED), search_evaluations(600)
    write(out, values, fam, evaluations, "python " + " ".join(sys.argv))
    print(json.dumps(values))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``hqsym tune``: gains for a design on a vehicle over a set of scenarios.

The objective is a weighted sum over the scenarios (:class:`Weights`, TOML ``[tune.weights]``) of
the altitude lost [m], the time to stay within 5 cm [s] (twice the duration when it never does),
the final tracking error [mm], the peak body rate (a share of the gyro range) and the share of
ticks with a saturated motor. Candidates that break a rule are not flown: every parameter rule of
the design (the bounds, Assumption 3, the boxes, Assumption 4 and a design's own rules, in double
by ``Design.check_params`` and in float32 by the float32 runtime's ``init``), and the vehicle's
limits: the motors' largest collective thrust must cover ``m |mu|`` at its largest,
``m (g + sup|ubar0| + sqrt(3) K + max|ad|)``, and the body rate must stay within the gyro's range
in every scenario (a run beyond it is penalised by its excess).

The optimiser is SciPy's differential evolution (``scipy.optimize.differential_evolution``): a
derivative-free global method for a few bounded continuous variables whose objective comes from
simulations (not differentiable: times to settle, saturations, hybrid jumps), well kept and
deterministic for a seed with deferred updating, and it evaluates a whole generation at once,
which is what the process pool (or a Dask cluster) needs. The gains are searched on a log scale;
the design's defaults seed the first population, so the result is never worse than them.

Every candidate flies the compiled C simulator (:func:`hqsym.sim.simulate` with the vehicle's
motors, ``hqsym_vehicle_run``) in worker processes; the result is a configuration TOML with the
gains, a report (before/after table per scenario, JSON beside it) and figures.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hqsym.bindings import tableio
from hqsym.designs.design import Design, default_design
from hqsym.designs.vehicle import Vehicle
from hqsym.simulation.scenario import FlightScenario, fly, metrics
from hqsym.simulation.studies import _design_path, _load
from hqsym.symbolic.params import Params

__all__ = ["DEFAULT_SPACE", "TuneResult", "Weights", "feasible", "objective", "tune"]

DEFAULT_SPACE: dict[str, tuple[float, float]] = {
    "kp": (0.5, 40.0),
    "kv": (0.5, 40.0),
    "L": (0.1, 5.5),
    "K": (0.55, 5.0),
    "kq": (1.0, 80.0),
    "kz": (0.05, 5.0),
}
"""The gains searched by default and their ranges (a ``[tune.space]`` table overrides them)."""

PENALTY = 1.0e6
"""The objective of a candidate that breaks a rule or gives a non-finite flight."""


@dataclass(frozen=True)
class Weights:
    """Weights of the objective's terms, per scenario."""

    altitude_lost: float = 10.0
    """per metre of altitude lost"""
    time_within: float = 1.0
    """per second until the vehicle stays within 5 cm"""
    tracking_error: float = 0.2
    """per millimetre of final error"""
    peak_rate: float = 1.0
    """per gyro range of peak body rate"""
    saturation: float = 5.0
    """per share of ticks with a saturated motor"""


@dataclass
class TuneResult:
    """What :func:`tune` found."""

    params: Params
    """the tuned parameters (the design's defaults with the tuned gains and ``m``)"""
    objective: float
    objective_before: float
    evaluations: int
    before: dict[str, dict[str, float]]
    after: dict[str, dict[str, float]]
    names: tuple[str, ...]
    verify_passed: bool | None = None
    verify_failed_rows: list[str] = field(default_factory=list)


def _mu_bound(params: Params, design: Design, scenarios: Sequence[FlightScenario]) -> float:
    """``g + sup|ubar0| + sqrt(3) K + max|ad|`` [m/s^2]: the largest ``|mu|`` of the law."""
    import casadi as ca

    from hqsym.symbolic.params import SymbolicParams

    p = ca.SX.sym("p", len(design.param_names))
    sup = float(ca.Function("sup", [p], [design.law.ubar0_sup(SymbolicParams(
        p, design.param_names))])(design.vector(params)))  # fmt: skip
    ad = max(s.reference.bounds().ad_max for s in scenarios)
    return params.g + sup + math.sqrt(3.0) * params.K + ad


def feasible(
    params: Params, design: Design, vehicle: Vehicle, scenarios: Sequence[FlightScenario]
) -> str | None:
    """``None`` when ``params`` satisfy every rule of :mod:`hqsym.tune`'s docstring (but the
    gyro's, which needs a flight), else the first rule broken."""
    try:
        design.check_params(params)
    except ValueError as exc:
        return str(exc)
    if "float32" in design.precisions:
        from hqsym.bindings.runtime import CController

        try:
            CController(params, variant="float32", design=design)
        except ValueError as exc:
            return f"float32: {exc}"
    need = params.m * _mu_bound(params, design, scenarios)
    if need > vehicle.max_collective_thrust:
        return (f"the motors give {vehicle.max_collective_thrust:.4g} N, m |mu| reaches "
                f"{need:.4g} N")  # fmt: skip
    return None


def scenario_cost(m: dict[str, float], sc: FlightScenario, w: Weights) -> float:
    """The objective's terms of one flight, weighted."""
    if m["nan_count"] or not all(math.isfinite(m[k]) for k in ("altitude_lost_m", "final_error_m",
                                                              "max_body_rate_deg_s")):  # fmt: skip
        return PENALTY
    t_in = m["time_within_5cm_s"]
    t_in = 2 * sc.duration if not math.isfinite(t_in) else t_in
    rate = m["max_body_rate_deg_s"] / sc.vehicle.gyro_range
    cost = (w.altitude_lost * m["altitude_lost_m"] + w.time_within * t_in
            + w.tracking_error * 1e3 * m["final_error_m"] + w.peak_rate * rate
            + w.saturation * m["saturation_share"])  # fmt: skip
    if rate > 1.0:  # beyond the gyro's range: the rate loop flies blind
        cost += 100.0 * (rate - 1.0) + 10.0
    return float(cost)


def _flights(params: Params, design: Design,
             scenarios: Sequence[FlightScenario]) -> dict[str, dict[str, float]]:  # fmt: skip
    c = "c" if "double" in design.precisions else "c-f32"
    return {s.name: metrics(fly(s, params, design, c)) for s in scenarios}


def objective(
    params: Params,
    design: Design,
    vehicle: Vehicle,
    scenarios: Sequence[FlightScenario],
    weights: Weights,
) -> float:
    """The weighted objective of ``params`` (:data:`PENALTY` when a rule breaks)."""
    if feasible(params, design, vehicle, scenarios) is not None:
        return PENALTY
    flights = _flights(params, design, scenarios)
    return float(sum(scenario_cost(flights[s.name], s, weights) for s in scenarios))


@dataclass(frozen=True)
class _Task:
    """One objective evaluation, picklable for the workers."""

    design_path: str | None
    base: dict[str, float]
    names: tuple[str, ...]
    vehicle: Vehicle
    scenarios: tuple[FlightScenario, ...]
    weights: Weights

    def params(self, x: np.ndarray) -> Params:
        d = _load(self.design_path)
        values = {**self.base, **{n: float(math.exp(v)) for n, v in zip(self.names, x,
                                                                        strict=True)}}  # fmt: skip
        return d.params(**values)

    def __call__(self, x: np.ndarray) -> float:
        try:
            params = self.params(x)
        except ValueError:
            return PENALTY
        return objective(params, _load(self.design_path), self.vehicle, self.scenarios,
                         self.weights)  # fmt: skip


def on_vehicle(sc: FlightScenario, vehicle: Vehicle) -> FlightScenario:
    """``sc`` flown on ``vehicle`` (the controller's estimate ``m`` is ``vehicle.mass``), with
    the scenario's own ratio of true mass to estimate (4 % for the built-ins) and its own vehicle
    keys (``FlightScenario.vehicle_overrides``, e.g. a motor lag)."""
    ratio = sc.vehicle.mass / sc.mass_estimate if sc.mass_estimate else 1.0
    true = replace(vehicle, **dict(sc.vehicle_overrides), mass=vehicle.mass * ratio,
                   name=vehicle.name if ratio == 1.0 else
                   f"{vehicle.name} ({100 * (ratio - 1):+.0f} % mass)")  # fmt: skip
    return replace(sc, vehicle=true, mass_estimate=vehicle.mass)


def tune(
    vehicle: Vehicle,
    scenarios: Sequence[FlightScenario],
    design: Design | None = None,
    budget: int = 600,
    seed: int = 0,
    workers: int | None = None,
    dask: Any = None,
    weights: Weights | None = None,
    space: dict[str, tuple[float, float]] | None = None,
    progress: Callable[[int, int], None] | None = None,
    verify_n: int = 200,
) -> TuneResult:
    """Differential evolution over ``space`` (default :data:`DEFAULT_SPACE`) for ``design`` on
    ``vehicle``, about ``budget`` objective evaluations in ``workers`` processes (or on a Dask
    scheduler: an address or a ``distributed.Client``). Deterministic for ``seed``. The result is
    checked by every rule and by ``hqsym verify`` (``verify_n`` states) at the tuned
    parameters."""
    from scipy.optimize import differential_evolution

    d = design if design is not None else default_design()
    w = weights if weights is not None else Weights()
    sp = dict(space if space is not None else DEFAULT_SPACE)
    for name, (lo, hi) in sp.items():
        if name not in d.param_names or name == "m" or name == "g":
            raise ValueError(f"tune space: {name!r} is not a gain of design {d.prefix}")
        if not (0 < lo < hi):
            raise ValueError(f"tune space {name} = [{lo!r}, {hi!r}]: need 0 < low < high")
    if budget < 10:
        raise ValueError(f"budget = {budget}: at least 10 evaluations")
    flights = tuple(on_vehicle(s, vehicle) for s in scenarios)
    defaults = replace(d.default_params(), m=vehicle.mass)
    base = {k: v for k, v in defaults.as_dict().items()}
    names = tuple(sp)
    task = _Task(_design_path(d), base, names, vehicle, flights, w)
    bounds = [(math.log(lo), math.log(hi)) for lo, hi in sp.values()]
    x0 = np.array([math.log(min(max(base[n], sp[n][0]), sp[n][1])) for n in names])
    pop_mult = max(1, min(8, budget // (3 * len(names))))
    pop = pop_mult * len(names)
    maxiter = max(1, budget // pop - 1)
    total = pop * (maxiter + 1)
    done = [0]

    def report(k: int) -> None:
        done[0] += k
        if progress is not None:
            progress(min(done[0], total), total)

    client: Any = None
    pool: ProcessPoolExecutor | None = None
    if dask is not None:
        from distributed import Client

        client = dask if isinstance(dask, Client) else Client(dask)  # type: ignore[no-untyped-call]

        def mapper(f: Callable[[Any], float], xs: Iterable[Any]) -> list[float]:
            batch = list(xs)
            out = client.gather(client.map(f, batch, pure=False))
            report(len(batch))
            return list(out)
    else:
        pool = ProcessPoolExecutor(max_workers=workers or os.cpu_count())

        def mapper(f: Callable[[Any], float], xs: Iterable[Any]) -> list[float]:
            batch = list(xs)
            assert pool is not None
            out = list(pool.map(f, batch, chunksize=max(1, len(batch) // (4 * (workers or 2)))))
            report(len(batch))
            return out

    try:
        res = differential_evolution(task, bounds, seed=seed, popsize=pop_mult, maxiter=maxiter,
                                     tol=0.0, atol=0.0, polish=False, updating="deferred",
                                     workers=mapper, x0=x0, init="sobol" if pop_mult * len(
                                         names) >= 8 else "latinhypercube")  # fmt: skip
    finally:
        if pool is not None:
            pool.shutdown()
        if client is not None and client is not dask:
            client.close()
    best = task.params(res.x)
    before_obj = task(x0)
    after_obj = float(res.fun)
    if not after_obj <= before_obj:  # the defaults were in the population: never worse
        best, after_obj = task.params(x0), before_obj
    result = TuneResult(
        params=best,
        objective=after_obj,
        objective_before=before_obj,
        evaluations=int(res.nfev),
        before=_flights(task.params(x0), d, flights),
        after=_flights(best, d, flights),
        names=names,
    )
    from hqsym.verification.verify import verify

    rep = verify(d, n=verify_n, params=best)
    result.verify_passed = rep.passed
    result.verify_failed_rows = rep.failed()
    return result


# ---------------------------------------------------------------------------- output


def config_text(result: TuneResult, design: Design, vehicle: Vehicle, command: str) -> str:
    """The tuned configuration as TOML (every parameter of the design, tuned ones marked)."""
    lines = [
        f"# hqsym tune: gains of design {design.prefix} for vehicle {vehicle.name}",
        f"# {command}",
        f"# objective {result.objective_before:.6g} (defaults) -> {result.objective:.6g} "
        f"after {result.evaluations} evaluations",
    ]
    for name, value in result.params.as_dict().items():
        mark = "  # tuned" if name in result.names else ("  # the vehicle's mass" if name == "m"
                                                          else "")  # fmt: skip
        lines.append(f"{name} = {value!r}{mark}")
    return "\n".join(lines) + "\n"


_COLUMNS = (("altitude_lost_m", "altitude lost [m]", "{:.3f}"),
            ("time_within_5cm_s", "within 5 cm after [s]", "{:.2f}"),
            ("final_error_m", "final error [mm]", "{:.3f}"),
            ("max_body_rate_deg_s", "peak body rate [deg/s]", "{:.0f}"),
            ("saturation_share", "saturated [%]", "{:.1f}"),
            ("nan_count", "NaN", "{:d}"))  # fmt: skip


def _cell(key: str, fmt: str, value: float) -> str:
    if key == "final_error_m":
        value = 1e3 * value
    if key == "saturation_share":
        value = 100 * value
    if key == "nan_count":
        return fmt.format(int(value))
    return "never" if not math.isfinite(value) else fmt.format(value)


def report_text(result: TuneResult, design: Design, vehicle: Vehicle) -> str:
    """The before/after table per scenario (markdown)."""
    out = [f"# hqsym tune: design {design.prefix} on {vehicle.name}", "",
           f"Objective {result.objective_before:.6g} with the design's defaults, "
           f"{result.objective:.6g} tuned ({result.evaluations} evaluations). `hqsym verify` "
           f"at the tuned parameters: {'PASS' if result.verify_passed else 'FAIL'}"
           + (f" ({', '.join(result.verify_failed_rows)})" if result.verify_failed_rows else "")
           + ".", "", "| parameter | default | tuned |", "|---|---|---|"]  # fmt: skip
    base = design.default_params().as_dict()
    for name in ("m", *result.names):
        out.append(f"| {name} | {base[name]:.6g} | {result.params.as_dict()[name]:.6g} |")
    out += ["", "| scenario | gains | " + " | ".join(c[1] for c in _COLUMNS) + " |",
            "|---|---|" + "---|" * len(_COLUMNS)]  # fmt: skip
    for name in result.before:
        for label, m in (("defaults", result.before[name]), ("tuned", result.after[name])):
            cells = " | ".join(_cell(k, f, m[k]) for k, _, f in _COLUMNS)
            out.append(f"| {name} | {label} | {cells} |")
    return "\n".join(out) + "\n"


def write_report(
    result: TuneResult,
    design: Design,
    vehicle: Vehicle,
    scenarios: Sequence[FlightScenario],
    out: Path,
    command: str,
) -> list[Path]:
    """The configuration ``out``, and beside it ``<stem>_report.md``, ``<stem>_report.json`` and
    one figure per scenario (``<stem>_<scenario>.png``: before and after)."""
    from hqsym.bindings.jsonout import dumps

    files = [out]
    tableio.write_atomic(out, config_text(result, design, vehicle, command))
    md = out.with_name(out.stem + "_report.md")
    tableio.write_atomic(md, report_text(result, design, vehicle))
    js = out.with_name(out.stem + "_report.json")
    tableio.write_atomic(js, dumps({"design": design.prefix, "vehicle": asdict(vehicle),
                         "objective_before": result.objective_before,
                         "objective": result.objective, "evaluations": result.evaluations,
                         "params": result.params.as_dict(), "tuned": list(result.names),
                         "before": result.before, "after": result.after,
                         "verify_passed": result.verify_passed,
                         "verify_failed_rows": result.verify_failed_rows}) + "\n")  # fmt: skip
    files += [md, js]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before = replace(design.default_params(), m=vehicle.mass)
    for sc in (on_vehicle(s, vehicle) for s in scenarios):
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for label, prm, color, ls in (("defaults", before, "tab:red", "--"),
                                      ("tuned", result.params, "tab:green", "-")):  # fmt: skip
            res = fly(sc, prm, design, "c" if "double" in design.precisions else "c-f32")
            err = np.linalg.norm(res["p"] - res["pd"], axis=1)
            shown = err > 0
            axes[0].semilogy(res["t"][shown], err[shown], color=color, ls=ls, label=label)
            axes[1].plot(res["t"], -res["p"][:, 2], color=color, ls=ls, label=label)
        axes[1].plot(res["t"], -res["pd"][:, 2], "k:", lw=1, label="reference")
        axes[0].axhline(0.05, color="gray", lw=0.8, ls="--", label="5 cm")
        axes[0].set_ylabel("|p - pd| [m]")
        axes[1].set_ylabel("altitude [m]")
        axes[1].set_xlabel("time [s]")
        axes[0].legend(loc="upper right")
        axes[1].legend(loc="lower right")
        fig.suptitle(f"{sc.name} on {sc.vehicle.name}: defaults and tuned gains"
                     + ("" if design.is_default else f" (design {design.prefix})"))  # fmt: skip
        fig.tight_layout()
        path = out.with_name(f"{out.stem}_{sc.name}.png")
        with tableio.replacing(path) as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
        files.append(path)
    return files

"""``hqsym tune``: gains for a design on a family of vehicles over a set of scenarios.

**The family.** Each scenario is flown by a fixed sample of members of its family
(:mod:`hqsym.simulation.variations`: mass, inertia, motor lag, one weak motor, battery, estimate
delay, gyro noise, bias and range, wind and gusts), the nominal member first. The family is the
scenario file's own ``[variations]`` table, else the tune's (``--variations FILE``, else the
``--vehicle`` file's ``[variations]``); none: the nominal member alone. The sample is ``samples``
members drawn by a scrambled Sobol sequence seeded by ``seed``, so a tune is deterministic for
its seed.

**The objective.** Per flight, a weighted sum (:class:`Weights`, TOML ``[tune.weights]``) of the
altitude lost [m], the time to stay within 5 cm [s] (twice the duration when it never does), the
final tracking error [mm], the peak body rate (a share of the gyro range) and the share of ticks
with a saturated motor. Per scenario, the worst over its members (``measure = "worst"``, the
default) or the CVaR (``"cvar:0.2"``: the mean of the worst 20 % of the members, at least one);
the objective is the sum over the scenarios.

**The rules.** A candidate that breaks a rule is not flown (:data:`PENALTY`): every parameter
rule of the design (the bounds, Assumption 3, the boxes, Assumption 4 and a design's own rules, in
double by ``Design.check_params`` and in float32 by the float32 runtime's ``init``), and the
vehicle's limits: the motors' largest collective thrust must cover ``m |mu|`` at its largest,
``m (g + sup|ubar0| + sqrt(3) K + max|ad|)``. The body rate of every flight must stay within
``rate_fraction`` (default 0.8) of its gyro's range: a flight beyond it costs
``RATE_PENALTY + 1000 x`` more, ``x`` the excess as a share of the range (penalised, never
accepted quietly; the report says whether the result holds it).

**The space respects the rules by construction.** The vehicle declares the largest constant
disturbance it must reject (``Vehicle.disturbance_envelope``); ``b_max`` is held at its largest
component (the design's default when none is declared), ``K`` is searched above
``K_MARGIN b_max`` (Assumption 3 with a margin), ``z_max`` follows ``K`` (``max(default, 3 K)``:
``Sat_K(z_max) > b_max``), ``b1_max`` stays above ``b_max``, and ``L`` is searched below the
largest value Assumption 4 admits at the candidate's other gains with ``ASSUMPTION4_MARGIN g``
to spare (``K``'s, when ``L`` is not searched). Each gain is searched on a log scale between its
bounds: the search variable is its share of that interval (of the interval Assumption 4 leaves,
for ``L``).

**The optimiser** is SciPy's differential evolution (``scipy.optimize.differential_evolution``):
a derivative-free global method for a few bounded continuous variables whose objective comes from
simulations (not differentiable: times to settle, saturations, hybrid jumps), deterministic for a
seed with deferred updating, and it evaluates a whole generation at once, which is what the
process pool (or a Dask cluster) needs. **The budget is exact**: ``budget`` objective evaluations
(one evaluation flies every member of every scenario), as ``P (G + 1) + r`` with the population
``P = max(5, min(8 N, budget // 3))`` (``N`` gains), ``G`` generations and ``r < P``: the first
``P + r`` candidates (the design's defaults, brought inside the rules, and a scrambled Sobol
sample) are screened and the best ``P`` start the evolution. The result is never worse than the
defaults. The report flies the defaults and the result once more over the family (not counted).

Every flight is the compiled C simulator (:func:`hqsym.sim.simulate` on the vehicle's motors,
``hqsym_vehicle_run``) in worker processes; the result is a configuration TOML with the gains, a
report (per scenario: the nominal flight, and the worst and the spread over the family, before and
after; JSON beside it) and figures.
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
from hqsym.simulation.variations import Variation, Variations
from hqsym.symbolic.params import Params

__all__ = [
    "ASSUMPTION4_MARGIN",
    "DEFAULT_SPACE",
    "K_MARGIN",
    "RATE_FRACTION",
    "TuneResult",
    "TuneSpace",
    "Weights",
    "aggregate",
    "feasible",
    "objective",
    "parse_measure",
    "population",
    "scenario_cost",
    "tune",
]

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
K_MARGIN = 1.1
"""``K`` is searched at or above ``K_MARGIN b_max`` (Assumption 3, ``b_max < K``, with 10 %)."""
ASSUMPTION4_MARGIN = 0.02
"""Assumption 4 is held with ``ASSUMPTION4_MARGIN g`` to spare: ``sup|ubar0| + sqrt(3) K <
0.98 g``."""
RATE_FRACTION = 0.8
"""The default share of the gyro's range the body rate must stay within."""
RATE_PENALTY = 100.0
"""The cost of a flight whose body rate goes beyond ``rate_fraction`` of the gyro's range (plus
1000 per range of excess)."""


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
    """What :func:`tune` found. ``before`` and ``after`` are the nominal member's metrics per
    scenario; ``family_before`` and ``family_after`` every member's, ``costs_before`` and
    ``costs_after`` every member's cost (empty for a result read from an older report)."""

    params: Params
    """the tuned parameters (the design's defaults with the tuned gains, ``m`` and the
    envelope's ``b_max``)"""
    objective: float
    objective_before: float
    evaluations: int
    before: dict[str, dict[str, float]]
    after: dict[str, dict[str, float]]
    names: tuple[str, ...]
    verify_passed: bool | None = None
    verify_failed_rows: list[str] = field(default_factory=list)
    measure: str = "worst"
    """how a scenario's members make its cost: ``worst`` or ``cvar:ALPHA``"""
    rate_fraction: float = RATE_FRACTION
    members: dict[str, list[str]] = field(default_factory=dict)
    """per scenario, each member's label (:meth:`Variation.label`)"""
    family_before: dict[str, list[dict[str, float]]] = field(default_factory=dict)
    family_after: dict[str, list[dict[str, float]]] = field(default_factory=dict)
    costs_before: dict[str, list[float]] = field(default_factory=dict)
    costs_after: dict[str, list[float]] = field(default_factory=dict)
    params_before: Params | None = None
    """the parameters the objective before is of: the design's defaults brought inside the
    rules (``K``, ``z_max``, ``b_max`` for the envelope)"""
    envelope: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """the vehicle's disturbance envelope [m/s^2]"""


def parse_measure(text: str) -> tuple[str, float]:
    """``worst`` -> ``("worst", 0)``, ``cvar:0.2`` -> ``("cvar", 0.2)``; raises
    :class:`ValueError` (one line) otherwise."""
    if text == "worst":
        return "worst", 0.0
    head, _, tail = text.partition(":")
    if head == "cvar":
        try:
            alpha = float(tail)
        except ValueError:
            alpha = math.nan
        if 0 < alpha <= 1:
            return "cvar", alpha
    raise ValueError(f"objective {text!r}: 'worst' or 'cvar:ALPHA' with 0 < ALPHA <= 1 (the "
                     "mean of the worst ALPHA share of the members)")  # fmt: skip


def aggregate(costs: Sequence[float], measure: str = "worst") -> float:
    """A scenario's cost from its members': the largest (``worst``), or the mean of the worst
    ``ceil(alpha n)`` (``cvar:alpha``)."""
    kind, alpha = parse_measure(measure)
    c = sorted((float(x) for x in costs), reverse=True)
    if kind == "worst":
        return c[0]
    k = max(1, math.ceil(alpha * len(c) - 1e-9))
    return float(sum(c[:k]) / k)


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


def scenario_cost(
    m: dict[str, float], sc: FlightScenario, w: Weights, rate_fraction: float = RATE_FRACTION
) -> float:
    """The objective's terms of one flight, weighted, and the penalty of a body rate beyond
    ``rate_fraction`` of the gyro's range (:data:`RATE_PENALTY` + 1000 per range of excess)."""
    if m["nan_count"] or not all(math.isfinite(m[k]) for k in ("altitude_lost_m", "final_error_m",
                                                              "max_body_rate_deg_s")):  # fmt: skip
        return PENALTY
    t_in = m["time_within_5cm_s"]
    t_in = 2 * sc.duration if not math.isfinite(t_in) else t_in
    rate = m["max_body_rate_deg_s"] / sc.vehicle.gyro_range
    cost = (w.altitude_lost * m["altitude_lost_m"] + w.time_within * t_in
            + w.tracking_error * 1e3 * m["final_error_m"] + w.peak_rate * rate
            + w.saturation * m["saturation_share"])  # fmt: skip
    if rate > rate_fraction:  # too near the gyro's range (beyond it the rate loop flies blind)
        cost += RATE_PENALTY + 1000.0 * (rate - rate_fraction)
    return float(cost)


def _controller(design: Design) -> str:
    return "c" if "double" in design.precisions else "c-f32"


def _family_metrics(params: Params, design: Design,
                    members: Sequence[FlightScenario]) -> list[dict[str, float]]:  # fmt: skip
    return [metrics(fly(s, params, design, _controller(design))) for s in members]


def _flights(params: Params, design: Design,
             scenarios: Sequence[FlightScenario]) -> dict[str, dict[str, float]]:  # fmt: skip
    return {s.name: metrics(fly(s, params, design, _controller(design))) for s in scenarios}


def _costs(
    params: Params,
    design: Design,
    families: Sequence[Sequence[FlightScenario]],
    weights: Weights,
    rate_fraction: float,
) -> list[list[float]]:
    return [[scenario_cost(m, s, weights, rate_fraction)
             for m, s in zip(_family_metrics(params, design, fam), fam, strict=True)]
            for fam in families]  # fmt: skip


def objective(
    params: Params,
    design: Design,
    vehicle: Vehicle,
    scenarios: Sequence[FlightScenario],
    weights: Weights,
    members: Sequence[Sequence[FlightScenario]] | None = None,
    measure: str = "worst",
    rate_fraction: float = RATE_FRACTION,
) -> float:
    """The objective of ``params`` (:data:`PENALTY` when a rule breaks): per scenario the
    ``measure`` of its ``members``' costs (default: the scenario alone), summed."""
    if feasible(params, design, vehicle, scenarios) is not None:
        return PENALTY
    fams = members if members is not None else [[s] for s in scenarios]
    return float(sum(aggregate(c, measure) for c in _costs(params, design, fams, weights,
                                                           rate_fraction)))  # fmt: skip


# ---------------------------------------------------------------------------- the space


@dataclass(frozen=True)
class TuneSpace:
    """The searched gains and how a candidate (one share in ``[0, 1]`` per gain) becomes the
    law's parameters, inside the rules by construction (see the module)."""

    design_path: str | None
    names: tuple[str, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    base: tuple[tuple[str, float], ...]
    """the fixed parameters (the defaults with ``m``, ``b_max`` and a raised ``K``)"""
    ceiling: str | None
    """the gain Assumption 4 bounds at each candidate (``L``, else ``K``, else none)"""
    z_max_floor: float
    """``z_max`` is ``max(z_max_floor, 3 K)`` (0: the default's, fixed)"""

    def margin(self, values: dict[str, float]) -> float:
        """Assumption 4's margin ``g - (sup|ubar0| + sqrt(3) K)`` at ``values`` [m/s^2]."""
        d = _load(self.design_path)
        return float(_margin_function(self.design_path)([float(values[n]) for n in d.param_names]))

    def largest(self, name: str, values: dict[str, float], lo: float, hi: float) -> float:
        """The largest ``name`` in ``[lo, hi]`` that keeps Assumption 4's margin at
        ``ASSUMPTION4_MARGIN g`` (``lo`` when none does)."""
        need = ASSUMPTION4_MARGIN * values["g"]
        if self.margin({**values, name: hi}) >= need:
            return hi
        if self.margin({**values, name: lo}) < need:
            return lo
        a, b = lo, hi
        for _ in range(60):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if self.margin({**values, name: mid}) >= need else (a, mid)
        return a

    def values(self, u: Sequence[float] | np.ndarray) -> dict[str, float]:
        """The law's parameters (by name) of the candidate ``u``."""
        values = dict(self.base)
        shares = dict(zip(self.names, (float(x) for x in u), strict=True))
        for i, name in enumerate(self.names):
            if name != self.ceiling:
                values[name] = _log_interp(self.lo[i], self.hi[i], shares[name])
        if self.ceiling is not None:
            i = self.names.index(self.ceiling)
            top = self.largest(self.ceiling, values, self.lo[i], self.hi[i])
            values[self.ceiling] = _log_interp(self.lo[i], top, shares[self.ceiling])
        if self.z_max_floor > 0:
            values["z_max"] = max(self.z_max_floor, 3.0 * values["K"])
        return values

    def params(self, u: Sequence[float] | np.ndarray) -> Params:
        """:meth:`values` as the design's :class:`Params`."""
        return _load(self.design_path).params(**self.values(u))

    def shares(self, values: dict[str, float]) -> np.ndarray:
        """The candidate nearest ``values`` (each gain clipped into its interval)."""
        out, v = [], dict(self.base)
        for i, name in enumerate(self.names):
            if name != self.ceiling:
                out.append(_log_share(self.lo[i], self.hi[i], values[name]))
                v[name] = _log_interp(self.lo[i], self.hi[i], out[-1])
            else:
                out.append(0.0)
        if self.ceiling is not None:
            i = self.names.index(self.ceiling)
            top = self.largest(self.ceiling, v, self.lo[i], self.hi[i])
            out[i] = _log_share(self.lo[i], top, values[self.ceiling])
        return np.array(out)


_MARGINS: dict[str | None, Any] = {}


def _margin_function(design_path: str | None) -> Any:
    """Assumption 4's margin of the design as a CasADi function of the parameter vector (one per
    design and process; not pickled with the space)."""
    if design_path not in _MARGINS:
        import casadi as ca

        from hqsym.symbolic.params import SymbolicParams
        from hqsym.symbolic.position_law import assumption4_margin

        d = _load(design_path)
        p = ca.SX.sym("p", len(d.param_names))
        margin = assumption4_margin(d.law, SymbolicParams(p, d.param_names))
        _MARGINS[design_path] = ca.Function("margin", [p], [margin])
    return _MARGINS[design_path]


def _log_interp(lo: float, hi: float, u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))) if hi > lo else lo


def _log_share(lo: float, hi: float, x: float) -> float:
    if not hi > lo:
        return 0.0
    x = min(max(x, lo), hi)
    return (math.log(x) - math.log(lo)) / (math.log(hi) - math.log(lo))


def space_for(
    design: Design,
    vehicle: Vehicle,
    space: dict[str, tuple[float, float]],
    start: Params | None = None,
) -> TuneSpace:
    """The :class:`TuneSpace` of ``space`` for ``design`` on ``vehicle``: ``b_max`` at the
    vehicle's envelope, ``K`` above ``K_MARGIN b_max``, ``z_max``, ``b1_max`` and Assumption 4
    kept (see the module); the parameters not searched are ``start``'s (default: the design's
    defaults), ``m`` the vehicle's. Raises :class:`ValueError` (one line) when no gain fits."""
    for name, (lo, hi) in space.items():
        if name not in design.param_names or name in ("m", "g", "b_max"):
            raise ValueError(f"tune space: {name!r} is not a gain of design {design.prefix}"
                             + (" (b_max is the vehicle's disturbance_envelope)"
                                if name == "b_max" else ""))  # fmt: skip
        if not (0 < lo < hi):
            raise ValueError(f"tune space {name} = [{lo!r}, {hi!r}]: need 0 < low < high")
    base = replace(start if start is not None else design.default_params(),
                   m=vehicle.mass).as_dict()  # fmt: skip
    env = max(vehicle.disturbance_envelope)
    if env > 0:
        base["b_max"] = env
    b_max = base["b_max"]
    if base["b1_max"] != 0 and base["b1_max"] <= b_max:
        base["b1_max"] = 2.0 * b_max
    names = tuple(space)
    lows = [space[n][0] for n in names]
    highs = [space[n][1] for n in names]
    k_min = K_MARGIN * b_max
    if "K" in names:
        i = names.index("K")
        lows[i] = max(lows[i], k_min)
    elif base["K"] < k_min:
        base["K"] = k_min
    z_floor = 0.0
    if "z_max" not in names and base["z_max"] != 0:
        z_floor = base["z_max"]
        base["z_max"] = max(z_floor, 3.0 * base["K"])
    ceiling = "L" if "L" in names else ("K" if "K" in names else None)
    sp = TuneSpace(_design_path(design), names, tuple(lows), tuple(highs),
                   tuple(base.items()), ceiling, z_floor)  # fmt: skip
    if "K" in names and ceiling == "L":  # room for L at its lowest: K's ceiling
        i, j = names.index("K"), names.index("L")
        at = {**base, "L": lows[j]}
        top = sp.largest("K", at, lows[i], highs[i])
        if not (sp.margin({**at, "K": top}) >= ASSUMPTION4_MARGIN * base["g"] and top > lows[i]):
            raise ValueError(_too_large(env, b_max, lows[i]))
        highs[i] = min(highs[i], top)
        sp = replace(sp, hi=tuple(highs))
    probe = sp.values([0.0] * len(names))
    if sp.margin(probe) < ASSUMPTION4_MARGIN * base["g"]:
        raise ValueError(_too_large(env, b_max, probe["K"]))
    return sp


def _too_large(env: float, b_max: float, k: float) -> str:
    return (
        f"disturbance_envelope {env:g} m/s^2 (b_max = {b_max:g}): needs K >= {k:.4g}, which "
        "leaves no room for Assumption 4 (sup|ubar0| + sqrt(3) K < g) in the tune space"
    )


def population(budget: int, n_gains: int) -> tuple[int, int, int]:
    """``(P, G, r)`` with ``budget = P (G + 1) + r``: the population, the generations and the
    extra candidates screened at the start (``r < P``)."""
    if budget < 10:
        raise ValueError(f"budget = {budget}: at least 10 evaluations")
    pop = max(5, min(8 * n_gains, budget // 3))
    gens = budget // pop - 1
    return pop, gens, budget - pop * (gens + 1)


@dataclass(frozen=True)
class _Task:
    """One objective evaluation, picklable for the workers."""

    space: TuneSpace
    vehicle: Vehicle
    scenarios: tuple[FlightScenario, ...]
    families: tuple[tuple[FlightScenario, ...], ...]
    weights: Weights
    measure: str
    rate_fraction: float

    def params(self, x: np.ndarray) -> Params:
        return self.space.params(x)

    def __call__(self, x: np.ndarray) -> float:
        try:
            params = self.params(x)
        except ValueError:
            return PENALTY
        return objective(params, _load(self.space.design_path), self.vehicle, self.scenarios,
                         self.weights, self.families, self.measure,
                         self.rate_fraction)  # fmt: skip


def on_vehicle(sc: FlightScenario, vehicle: Vehicle) -> FlightScenario:
    """``sc`` flown on ``vehicle`` (the controller's estimate ``m`` is ``vehicle.mass``), with
    the scenario's own ratio of true mass to estimate (4 % for the built-ins) and its own vehicle
    keys (``FlightScenario.vehicle_overrides``, e.g. a motor lag)."""
    ratio = sc.vehicle.mass / sc.mass_estimate if sc.mass_estimate else 1.0
    true = replace(vehicle, **dict(sc.vehicle_overrides), mass=vehicle.mass * ratio,
                   name=vehicle.name if ratio == 1.0 else
                   f"{vehicle.name} ({100 * (ratio - 1):+.0f} % mass)")  # fmt: skip
    return replace(sc, vehicle=true, mass_estimate=vehicle.mass)


def family(
    sc: FlightScenario, variations: Variations | None, samples: int, seed: int
) -> list[tuple[Variation, FlightScenario]]:
    """The members flown for ``sc``: its own ``[variations]``, else ``variations``, sampled
    (``samples`` members, the nominal first); the nominal alone when there is none."""
    fam = sc.variations if sc.variations is not None else variations
    members = fam.sample(samples, seed) if fam is not None else [Variation()]
    return [(m, m.apply(sc)) for m in members]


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
    variations: Variations | None = None,
    samples: int = 8,
    measure: str = "worst",
    rate_fraction: float = RATE_FRACTION,
    start: Params | None = None,
) -> TuneResult:
    """Differential evolution over ``space`` (default :data:`DEFAULT_SPACE`) for ``design`` on
    ``vehicle``: exactly ``budget`` objective evaluations (``progress(done, budget)`` counts
    them) in ``workers`` processes (or on a Dask scheduler: an address or a
    ``distributed.Client``), each flying ``samples`` members of every scenario's family
    (:func:`family`; ``variations`` for the scenarios without their own), the objective the sum
    of each scenario's ``measure`` (``worst`` or ``cvar:ALPHA``). Deterministic for ``seed``.
    The search starts from ``start`` (default: the design's defaults): its gains are the first
    candidate (so the result is never worse), its other parameters stay. The result is checked
    by every rule and by ``hqsym verify`` (``verify_n`` states) at the tuned parameters."""
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc

    d = design if design is not None else default_design()
    w = weights if weights is not None else Weights()
    parse_measure(measure)
    if not (isinstance(rate_fraction, (int, float)) and 0 < rate_fraction <= 1.0):
        raise ValueError(f"rate fraction = {rate_fraction!r}: must lie in (0, 1]")
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= 4096:
        raise ValueError(f"samples = {samples!r}: must lie in [1, 4096]")
    sp = space_for(d, vehicle, dict(space if space is not None else DEFAULT_SPACE), start)
    pop, gens, extra = population(budget, len(sp.names))
    flights = tuple(on_vehicle(s, vehicle) for s in scenarios)
    fams = [family(s, variations, samples, seed) for s in flights]
    families = tuple(tuple(f for _, f in fam) for fam in fams)
    task = _Task(sp, vehicle, flights, families, w, measure, float(rate_fraction))
    first = start if start is not None else d.default_params()
    defaults = {**dict(sp.base), **{n: getattr(first, n) for n in sp.names}}
    u0 = sp.shares(defaults)
    n = len(sp.names)
    sobol = qmc.Sobol(n, scramble=True, rng=seed).random_base2(
        max(0, math.ceil(math.log2(pop + extra))))[: pop + extra - 1]  # fmt: skip
    screen = np.vstack([u0[None, :], sobol])
    done = [0]

    def report(k: int) -> None:
        done[0] += k
        if progress is not None:
            progress(min(done[0], budget), budget)

    client: Any = None
    pool: ProcessPoolExecutor | None = None
    if dask is not None:
        from distributed import Client

        client = dask if isinstance(dask, Client) else Client(dask)  # type: ignore[no-untyped-call]

        def run(batch: list[Any]) -> list[float]:
            return [float(x) for x in client.gather(client.map(task, batch, pure=False))]
    else:
        pool = ProcessPoolExecutor(max_workers=workers or os.cpu_count())

        def run(batch: list[Any]) -> list[float]:
            assert pool is not None
            size = max(1, len(batch) // (4 * (workers or 2)))
            return [float(x) for x in pool.map(task, batch, chunksize=size)]

    try:
        energies = run([np.asarray(x) for x in screen])
        report(len(screen))
        order = np.argsort(np.asarray(energies), kind="stable")[:pop]
        init = screen[order]
        known = [np.asarray(energies)[order]]  # the first generation: already evaluated

        def mapper(f: Callable[[Any], float], xs: Iterable[Any]) -> list[float]:
            batch = [np.asarray(x) for x in xs]
            if known and len(batch) == pop and np.allclose(np.array(batch), init, atol=1e-12):
                return [float(e) for e in known.pop()]
            out = run(batch)
            report(len(batch))
            return out

        res = differential_evolution(task, [(0.0, 1.0)] * n, rng=seed, maxiter=gens,
                                     tol=0.0, atol=-1.0, polish=False, updating="deferred",
                                     workers=mapper, init=init)  # fmt: skip
    finally:
        if pool is not None:
            pool.shutdown()
        if client is not None and client is not dask:
            client.close()
    before_params = sp.params(u0)
    before_obj = float(energies[0])
    best, after_obj = sp.params(res.x), float(res.fun)
    if not after_obj <= before_obj:  # the defaults were screened: never worse
        best, after_obj = before_params, before_obj
    labels = {s.name: [m.label() for m, _ in fam] for s, fam in zip(flights, fams, strict=True)}
    fb = {s.name: _family_metrics(before_params, d, fam)
          for s, fam in zip(flights, families, strict=True)}  # fmt: skip
    fa = {s.name: _family_metrics(best, d, fam) for s, fam in zip(flights, families, strict=True)}
    result = TuneResult(
        params=best,
        objective=after_obj,
        objective_before=before_obj,
        evaluations=done[0],
        before={k: v[0] for k, v in fb.items()},
        after={k: v[0] for k, v in fa.items()},
        names=sp.names,
        measure=measure,
        rate_fraction=float(rate_fraction),
        members=labels,
        family_before=fb,
        family_after=fa,
        costs_before={s.name: [scenario_cost(m, f, w, rate_fraction)
                               for m, f in zip(fb[s.name], fam, strict=True)]
                      for s, fam in zip(flights, families, strict=True)},
        costs_after={s.name: [scenario_cost(m, f, w, rate_fraction)
                              for m, f in zip(fa[s.name], fam, strict=True)]
                     for s, fam in zip(flights, families, strict=True)},
        params_before=before_params,
        envelope=vehicle.disturbance_envelope,
    )  # fmt: skip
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
    if result.members and any(len(v) > 1 for v in result.members.values()):
        n = max(len(v) for v in result.members.values())
        lines.append(f"# over a family of {n} members per scenario, objective {result.measure}, "
                     f"body rate within {result.rate_fraction:g} of the gyro's range")  # fmt: skip
    base = design.default_params().as_dict()
    for name, value in result.params.as_dict().items():
        mark = "  # tuned" if name in result.names else ("  # the vehicle's mass" if name == "m"
                                                          else "")  # fmt: skip
        if not mark and name == "b_max" and value == max(result.envelope) > 0:
            mark = "  # the vehicle's disturbance envelope"
        elif not mark and name in ("z_max", "b1_max", "K") and value != base[name]:
            mark = "  # kept inside the rules for b_max"
        lines.append(f"{name} = {value!r}{mark}")
    if vehicle.actuators == "motors":  # the rate loop the gains were flown with (not tuned)
        kw = ", ".join(repr(k) for k in vehicle.rate_gains)
        lines += ["", "[rate_loop]", f"kw = [{kw}]  # the rate loop flown (kwx kwy kwz)"]
        if vehicle.lead_motor_tau > 0 and vehicle.lead_ratio < 1:
            lines += [f"motor_tau = {vehicle.lead_motor_tau!r}  # the lead flown (motorTau)",
                      f"lead_ratio = {vehicle.lead_ratio!r}  # (leadRatio)"]  # fmt: skip
        from hqsym.designs.vehicle import vehicle_toml

        # the vehicle tuned for: generate --crazyflie-config renders its mass, inertia, torque
        # bounds and rate loop into the adapter
        lines += ["", *vehicle_toml(vehicle)]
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
    moved = ""
    if result.params_before is not None:
        base0 = design.default_params().as_dict()
        diff = [f"{n} = {v:.4g}" for n, v in result.params_before.as_dict().items()
                if n in ("K", "z_max", "b1_max", "b_max") and v != base0[n]]  # fmt: skip
        moved = f" (brought inside the rules: {', '.join(diff)})" if diff else ""
    out = [f"# hqsym tune: design {design.prefix} on {vehicle.name}", "",
           f"Objective {result.objective_before:.6g} with the design's defaults{moved}, "
           f"{result.objective:.6g} tuned ({result.evaluations} evaluations). `hqsym verify` "
           f"at the tuned parameters: {'PASS' if result.verify_passed else 'FAIL'}"
           + (f" ({', '.join(result.verify_failed_rows)})" if result.verify_failed_rows else "")
           + ".", "", "| parameter | default | tuned |", "|---|---|---|"]  # fmt: skip
    base = design.default_params().as_dict()
    shown = ("m", *result.names, *(n for n in ("K", "b_max", "z_max", "b1_max")
                                   if n not in result.names
                                   and result.params.as_dict()[n] != base[n]))  # fmt: skip
    for name in shown:
        out.append(f"| {name} | {base[name]:.6g} | {result.params.as_dict()[name]:.6g} |")
    out += ["", "| scenario | gains | " + " | ".join(c[1] for c in _COLUMNS) + " |",
            "|---|---|" + "---|" * len(_COLUMNS)]  # fmt: skip
    for name in result.before:
        for label, m in (("defaults", result.before[name]), ("tuned", result.after[name])):
            cells = " | ".join(_cell(k, f, m[k]) for k, _, f in _COLUMNS)
            out.append(f"| {name} | {label} | {cells} |")
    if result.family_before:
        out += ["", *_family_text(result)]
    return "\n".join(out) + "\n"


_WORST = {"altitude_lost_m": max, "time_within_5cm_s": max, "final_error_m": max,
          "max_body_rate_deg_s": max, "saturation_share": max, "nan_count": max}  # fmt: skip


def _worst(ms: Sequence[dict[str, float]]) -> dict[str, float]:
    """Each metric's worst over the members (never within 5 cm: ``inf``)."""
    out: dict[str, float] = {}
    for k in _WORST:
        vals = [math.inf if not math.isfinite(m[k]) else m[k] for m in ms]
        out[k] = max(vals)
    return out


def family_summary(result: TuneResult, when: str) -> dict[str, dict[str, Any]]:
    """Per scenario, over the family (``when`` = ``before`` or ``after``): the members' costs
    (min, median, worst, the measure's value), each metric's worst, and the largest body rate as
    a share of its gyro's range."""
    fam = result.family_before if when == "before" else result.family_after
    costs = result.costs_before if when == "before" else result.costs_after
    out: dict[str, dict[str, Any]] = {}
    for name, ms in fam.items():
        c = costs[name]
        out[name] = {"members": len(ms), "cost_min": float(min(c)),
                     "cost_median": float(np.median(c)), "cost_worst": float(max(c)),
                     "cost": aggregate(c, result.measure), "worst": _worst(ms)}  # fmt: skip
    return out


def _family_text(result: TuneResult) -> list[str]:
    n = max(len(v) for v in result.family_before.values())
    kind, alpha = parse_measure(result.measure)
    how = "the worst member" if kind == "worst" else f"the mean of the worst {100 * alpha:g} %"
    out = [f"Over the family ({n} members per scenario, the nominal first; a scenario's cost is "
           f"{how}; the body rate must stay within {result.rate_fraction:g} of the gyro's "
           "range). Cost per member: min / median / worst; the metrics: each one's worst over "
           "the family.", "",
           "| scenario | gains | cost min | median | worst | " + " | ".join(c[1] for c in _COLUMNS)
           + " |", "|---|---|---|---|---|" + "---|" * len(_COLUMNS)]  # fmt: skip
    summaries = {"defaults": family_summary(result, "before"),
                 "tuned": family_summary(result, "after")}  # fmt: skip
    for name in result.family_before:
        for label, summary in summaries.items():
            s = summary[name]
            cells = " | ".join(_cell(k, f, s["worst"][k]) for k, _, f in _COLUMNS)
            out.append(f"| {name} | {label} | {s['cost_min']:.4g} | {s['cost_median']:.4g} | "
                       f"{s['cost_worst']:.4g} | {cells} |")  # fmt: skip
    return out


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
                         "verify_failed_rows": result.verify_failed_rows,
                         "measure": result.measure, "rate_fraction": result.rate_fraction,
                         "params_before": (None if result.params_before is None
                                           else result.params_before.as_dict()),
                         "family": {"members": result.members,
                                    "before": result.family_before,
                                    "after": result.family_after,
                                    "costs_before": result.costs_before,
                                    "costs_after": result.costs_after,
                                    "summary_before": family_summary(result, "before"),
                                    "summary_after": family_summary(result, "after")}})
                         + "\n")  # fmt: skip
    files += [md, js]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before = (result.params_before if result.params_before is not None
              else replace(design.default_params(), m=vehicle.mass))  # fmt: skip
    for sc in (on_vehicle(s, vehicle) for s in scenarios):
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for label, prm, color, ls in (("defaults", before, "tab:red", "--"),
                                      ("tuned", result.params, "tab:green", "-")):  # fmt: skip
            res = fly(sc, prm, design, _controller(design))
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

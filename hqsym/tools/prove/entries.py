"""What ``hqsym prove`` analyses: the runtime's input bounds, the entry points and their EVA
options, the parameter boxes of the ``update_params`` and ``update_retuned`` drivers.

:data:`ENTRIES` is the table of entry points in report order (two modes: ``finite``, where NaN and
Inf are alarms, and ``ub``, where only undefined behaviour is); :func:`runtime_bounds` reads the
bounds of a design's ``<prefix>_runtime.h`` (:class:`Bounds`); :func:`eva_options` is the one list
of EVA options of a mode; :func:`retuned_box` is ``update_retuned``'s box. The lowest module of
:mod:`hqsym.tools.prove`: :class:`ProveError` lives here.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hqsym.designs.design import Design

Precision = Literal["double", "float32"]
Mode = Literal["finite", "ub"]

EVA_PRECISION = 4
"""``-eva-precision`` of every entry: measured on ``update`` (double), levels 1 to 4 report the
same alarms within 1 % in 10 to 15 s of CPU, level 5 takes 20 times longer for 4 fewer (the
alarms that remain are relational: more states do not remove them; docs/runtime.md)."""
BOUND_DEFINES: dict[str, str] = {
    "position": "MAX_POSITION",
    "velocity": "MAX_VELOCITY",
    "acceleration": "MAX_ACCELERATION",
    "jerk": "MAX_JERK",
    "rate": "MAX_RATE",
    "quat_norm_tol": "QUAT_NORM_TOL",
    "dt_max": "DT_MAX",
    "max_state": "MAX_STATE",
    "min_param": "MIN_PARAM",
    "max_param": "MAX_PARAM",
    "max_hold_time": "MAX_HOLD_TIME",
}
""":class:`Bounds` field -> the define of the runtime header (``<PREFIX>_<name>``)."""


class ProveError(RuntimeError):
    """A missing tool, an unusable design folder or a failed Frama-C run (one line)."""


# ------------------------------------------------------------------------------------------------
# what is analysed


@dataclass(frozen=True)
class Bounds:
    """The runtime's documented input bounds (from its header): every component of ``pd, p``
    within ``position``, ``vd, v`` within ``velocity``, ... ``|q|`` within ``quat_norm_tol`` of
    1, ``0 < dt <= dt_max``; the state bound and the parameter bounds."""

    position: float
    velocity: float
    acceleration: float
    jerk: float
    rate: float
    quat_norm_tol: float
    dt_max: float
    max_state: float
    min_param: float
    max_param: float
    max_hold_time: float


def runtime_bounds(header: Path, prefix: str = "hqsym") -> Bounds:
    """The bounds ``header`` (a design's ``<prefix>_runtime.h``) defines; :class:`ProveError`
    when one is missing or not a finite number."""
    text = header.read_text(encoding="utf-8")
    up = prefix.upper()
    values: dict[str, float] = {}
    for name, define in BOUND_DEFINES.items():
        m = re.search(rf"^#define {up}_{define}\s+([-+0-9.eE]+)\s*$", text, re.MULTILINE)
        if m is None:
            raise ProveError(f"{header}: no #define {up}_{define} (is it a runtime header?)")
        value = float(m.group(1))
        if not math.isfinite(value):
            raise ProveError(f"{header}: {up}_{define} = {m.group(1)} is not finite")
        values[name] = value
    return Bounds(**values)


@dataclass(frozen=True)
class Entry:
    """One EVA entry point of the drivers (:func:`driver_source`)."""

    name: str
    """Its name in the report (``update``, ``init``, ...)."""
    function: str
    """The driver function EVA starts at (``-main``)."""
    mode: Mode
    """``finite``: NaN and Inf are alarms; ``ub``: only undefined behaviour is."""
    inputs: str
    """What it covers, in one sentence."""
    adapter: bool = False
    """The Crazyflie adapter's entry (float32 only; needs the firmware's headers)."""
    extra: bool = False
    """An entry of the generated functions outside the controller (the diagnostics, the plant
    step): its driver and files are its own (``prove_extra_driver.c``)."""


ENTRIES: tuple[Entry, ...] = (
    Entry("update", "prove_update", "finite",
          "update over every accepted input (each component of pd, p within MAX_POSITION, vd, v "
          "within MAX_VELOCITY, ad within MAX_ACCELERATION, jd within MAX_JERK, wd within "
          "MAX_RATE, quaternion components within 1 + QUAT_NORM_TOL, 0 < dt <= DT_MAX), every "
          "state update can reach (z, b1 in their boxes, h = +-1, either lifting memory), the "
          "default parameters"),
    Entry("update_two_steps", "prove_update_two_steps", "finite",
          "two consecutive updates from init (the defaults), each over every accepted input: "
          "no state assumed; after init and after each update the state is checked inside the "
          "boxes (the invariant the other update entries assume, and which they check after "
          "their step: the inductive step)"),
    Entry("update_params", "prove_update_params", "finite",
          "update as above with every parameter an interval: each law parameter over its "
          "rule's interval, thrust_max, rate_max in [0, MAX_PARAM], stale_time, hold_time in "
          "[0, MAX_HOLD_TIME], fallback ratio in [0, 2]; init validates them"),
    Entry("update_retuned", "prove_update_retuned", "finite",
          "update as update_params with each law parameter within a factor RETUNE_FACTOR of "
          "the design's default (inside its rule's interval; delta below 1): every retuning "
          "of the gains by up to that factor"),
    Entry("jump_test", "prove_jump_test", "finite",
          "the generated jump test over the accepted inputs (normalised quaternions), every "
          "reachable state, the default parameters"),
    Entry("init", "prove_init", "ub",
          "init with any parameter bits (NaN, Inf, any value), NULL pointers; then +-Inf in "
          "each parameter in turn (the others any bits) must be rejected"),
    Entry("set_params", "prove_set_params", "ub",
          "set_params on an initialised controller in any reachable state, with any parameter "
          "bits; +-Inf in each parameter in turn must be rejected"),
    Entry("params_valid", "prove_params_valid", "ub",
          "the generated parameter rule with any bits in every entry"),
    Entry("update_any", "prove_update_any", "ub",
          "update with any input bits (out of bounds, NaN, Inf), any state and monitor bits, "
          "initialised or not, NULL pointers; +-Inf in each setpoint, measurement and dt field "
          "in turn (the others any value of magnitude up to 2^510, 2^62 in float32; the state "
          "any bits) must be rejected"),
    Entry("set_logic", "prove_set_logic", "ub",
          "set_logic with any h on any controller state, initialised or not; +-Inf must be "
          "rejected"),
    Entry("law_eval", "prove_law_eval", "ub",
          "law_eval and law_eval_batch (n <= 3 rows) with any input bits, NULL pointers"),
    Entry("api", "prove_api", "ub",
          "the runtime's small public functions: status_str with every status value and any "
          "other int, abi_version, real_size, struct_sizes (and NULL), params_default"),
    Entry("diagnostics", "prove_diagnostics", "ub",
          "the generated diagnostics function with any bits in every input entry", extra=True),
    Entry("plant_step", "prove_plant_step", "ub",
          "the generated plant step (the SITL plant) with any bits in every input entry",
          extra=True),
    Entry("cf_update", "prove_cf_update", "ub",
          "the Crazyflie adapter's tick, two ticks in a row, over any setpoint_t, state_t and "
          "sensorData_t bits the firmware can pass (valid enum and bool fields), any tick, any "
          "PARAM write (staged values any bits); the PARAM table's lookups (every index, every "
          "name, an unknown one, NULL), the staging and apply callbacks", adapter=True),
)  # fmt: skip
"""Every entry point, in report order."""


def entry_names() -> tuple[str, ...]:
    """The names of :data:`ENTRIES`."""
    return tuple(e.name for e in ENTRIES)


def eva_options(mode: Mode) -> list[str]:
    """The EVA options of every entry of ``mode`` (what the report's ``eva_options`` shows)."""
    special = "non-finite" if mode == "finite" else "none"
    return [
        "-eva",
        "-eva-precision", str(EVA_PRECISION),
        "-eva-split-return", "auto",
        "-warn-special-float", special,
        "-kernel-warn-key", "annot:missing-spec=error",
        "-eva-warn-key", "builtins:missing-spec=error",
    ]  # fmt: skip


# ------------------------------------------------------------------------------------------------
# the parameter boxes of the drivers


def _param_box(design: Design) -> list[tuple[str, float, float | None]]:
    """``(name, lower, upper)`` of every law parameter's own rule interval (``None``: below 1,
    for ``delta``); the relational rules (b_max < K, Assumption 4, ...) are left to init."""
    from hqsym.symbolic.params import PARAM_NAMES, param_bounds

    extra = {p.name: (float(p.lower), float(p.upper)) for p in design.extra_parameters}
    out: list[tuple[str, float, float | None]] = []
    for name in design.param_names:
        lo, hi = param_bounds(name) if name in PARAM_NAMES else extra[name]
        out.append((name, lo, None if name == "delta" else hi))
    return out


RETUNE_FACTOR = 30.0
"""``update_retuned``'s box: each law parameter within ``[default / RETUNE_FACTOR, default *
RETUNE_FACTOR]``, inside its rule's interval. The Crazyflie's tuned gains (hqsym/tuned) are
inside it for the paper's defaults (kp 11x, kq 7.9x: ``tests/test_prove.py``)."""


def retuned_box(design: Design) -> list[tuple[str, float, float | None]]:
    """``(name, lower, upper)`` of ``update_retuned``'s box (``None``: below 1, ``delta``): each
    law parameter within a factor :data:`RETUNE_FACTOR` of ``design``'s default, inside its
    rule's interval (:func:`_param_box`); a default of 0 (a box that is off) keeps the rule's
    interval."""
    defaults = design.default_params().to_vector()
    out: list[tuple[str, float, float | None]] = []
    for (name, lo, hi), d in zip(_param_box(design), defaults, strict=True):
        d = float(d)
        if d <= 0.0:
            out.append((name, lo, hi))
            continue
        upper = None if hi is None and d * RETUNE_FACTOR >= 1.0 else d * RETUNE_FACTOR
        if upper is not None and hi is not None:
            upper = min(upper, hi)
        out.append((name, max(lo, d / RETUNE_FACTOR), upper))
    return out

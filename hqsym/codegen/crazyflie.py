"""The Crazyflie adapter rendered per design (``hqsym generate --crazyflie``).

From the templates in ``templates/crazyflie`` and the design, into ``<out>/crazyflie/``:

* ``<prefix>_crazyflie.h`` / ``.c``: the adapter (parameter staging, frames, the 500 Hz schedule,
  the body-rate loop, the fault cases), with the design's names;
* ``controller_<prefix>.c``: the firmware's out-of-tree entry points, the PARAM group
  ``<prefix>`` (every law parameter, the design's own included, hqsym's runtime options and the
  adapter's own parameters, each ``PARAM_ADD_WITH_CALLBACK`` on the staged copy) and the LOG group;
* ``sitl/<prefix>_cf_sitl.c``: a host SITL harness (a rigid body flown through the entry points);
* ``app_<prefix>/``: the firmware app folder (Kbuild, Makefile, app-config); ``make sources``
  copies the design's float32 sources into it without a firmware tree.

One list (:func:`param_entries`) renders both the PARAM group and the adapter's name table, so
they cannot disagree. The adapter's defaults come from the ``crazyflie`` vehicle preset
(:mod:`hqsym.vehicle`): the mass, the inertia, the rate-loop gain, the gyro range and the torque
each axis of the mixer can produce at full motor thrust.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from hqsym.codegen.runtime_files import REQUIRED_CFLAGS
from hqsym.designs.design import Design

if TYPE_CHECKING:
    from hqsym.designs.config import Config
    from hqsym.designs.vehicle import Vehicle

__all__ = [
    "ADAPTER_PARAMS",
    "CrazyflieError",
    "LAW_PARAM_NAMES",
    "ParamEntry",
    "adapter_defines",
    "check_envelope",
    "TUNED",
    "law_defaults",
    "param_entries",
    "lead_defaults",
    "rate_gain_defaults",
    "render_crazyflie",
    "tuned_config",
]

TEMPLATES = Path(__file__).resolve().parent / "templates" / "crazyflie"

LAW_PARAM_NAMES: dict[str, str] = {"m": "mass", "fallback_thrust_ratio": "fbThrust"}
"""PARAM names that are not the camelCase of the C field."""

ADAPTER_PARAMS: tuple[tuple[str, str], ...] = (
    ("Jxx", "cf.J[0]"), ("Jyy", "cf.J[1]"), ("Jzz", "cf.J[2]"),
    ("kwx", "cf.kw[0]"), ("kwy", "cf.kw[1]"), ("kwz", "cf.kw[2]"),
    ("tauMaxX", "cf.tau_max[0]"), ("tauMaxY", "cf.tau_max[1]"), ("tauMaxZ", "cf.tau_max[2]"),
    ("h0", "cf.h0"), ("motorTau", "cf.motor_tau"), ("leadRatio", "cf.lead_ratio"),
)  # fmt: skip
"""The adapter's own PARAM entries: name and field of ``<prefix>_cf_config_t``."""

J_RANGE = (1.0e-7, 1.0)
"""Accepted principal moments of inertia [kg m^2]: from a 10 g micro drone to a 10 kg vehicle."""
KW_MAX = 500.0
"""Largest rate-loop gain [1/s]: kw dt <= 1 at 500 Hz (beyond it the discrete loop overshoots on
every tick; at 2 it is unstable)."""
TAU_LIMIT = 10.0
"""Largest accepted per-axis torque bound [N m]."""
MOTOR_TAU_MAX = 0.2
"""Largest motor time constant the rate loop's lead accepts [s]."""
LEAD_RATIO_MIN = 0.1
"""Smallest lead ratio [-]: the lead's high-frequency gain is at most 10."""
STALE_TIME = 0.1
"""The adapter's stale_time [s]: a frozen estimator is rejected after 50 identical states."""


class CrazyflieError(ValueError):
    """The design cannot have a Crazyflie adapter (the message says why, in one line)."""


@dataclass(frozen=True)
class ParamEntry:
    """One PARAM entry: its name in the firmware and the field of ``<prefix>_cf_config_t``."""

    name: str
    field: str


def _camel(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(w[:1].upper() + w[1:] for w in rest)


def param_entries(design: Design) -> tuple[ParamEntry, ...]:
    """Every PARAM entry of the design's adapter, in order: the law's parameters (the design's
    own included), hqsym's runtime options, the adapter's parameters."""
    from hqsym.symbolic.params import OPTION_NAMES

    entries = [ParamEntry(LAW_PARAM_NAMES.get(n, _camel(n)), f"law.{n}")
               for n in (*design.param_names, *OPTION_NAMES)]  # fmt: skip
    entries += [ParamEntry(n, f) for n, f in ADAPTER_PARAMS]
    seen: dict[str, str] = {}
    for e in entries:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9]{0,23}", e.name):
            raise CrazyflieError(f"parameter {e.field}: PARAM name {e.name!r} is not a short "
                                 "identifier (letters and digits, at most 24)")  # fmt: skip
        if e.name in seen:
            raise CrazyflieError(f"parameters {seen[e.name]} and {e.field} share the PARAM name "
                                 f"{e.name!r}; rename one")  # fmt: skip
        seen[e.name] = e.field
    return tuple(entries)


def _tuned(design: Design | None, config: str | Path | None) -> Config | None:
    """The tuned configuration of ``design``'s adapter (:func:`tuned_config`), loaded; ``None``
    when it has none. :class:`CrazyflieError` (one line) when it does not load."""
    from hqsym.designs.config import ConfigError, load_config

    path = tuned_config(design, config) if design is not None else None
    if path is None:
        return None
    try:
        return load_config(path, design=design)
    except ConfigError as exc:
        raise CrazyflieError(f"tuned configuration: {exc}") from None


def _vehicle(design: Design | None = None, config: str | Path | None = None) -> Vehicle:
    """The vehicle of the adapter: the tuned configuration's ``[vehicle]`` when it has one
    (:func:`tuned_config`), else the ``crazyflie`` preset."""
    return _vehicle_of(_tuned(design, config), config)


def _vehicle_of(cfg: Config | None, where: str | Path | None = None) -> Vehicle:
    """``cfg``'s ``[vehicle]`` (one with motors), else the ``crazyflie`` preset."""
    from hqsym.designs.vehicle import preset

    if cfg is None or cfg.vehicle is None:
        return preset("crazyflie")
    if cfg.vehicle.actuators != "motors":
        shown = f" {where}" if where is not None else ""
        raise CrazyflieError(f"tuned configuration{shown}: [vehicle] has ideal actuators; the "
                             "adapter needs a vehicle with motors (its torque bounds)")  # fmt: skip
    return cfg.vehicle


TUNED = Path(__file__).resolve().parents[1] / "tuned" / "crazyflie.toml"
"""The ``crazyflie`` vehicle's tuned configuration of the paper's design (``hqsym tune`` output,
committed with its report beside it): the paper's adapter takes its default gains from it."""


def tuned_config(design: Design, config: str | Path | None = None) -> Path | None:
    """The configuration the adapter of ``design`` takes its default gains from: ``config`` when
    given, :data:`TUNED` for the paper's design, else none (the design's own defaults)."""
    if config is not None:
        return Path(config)
    return TUNED if design.is_default else None


def check_envelope(design: Design, config: str | Path | None = None) -> None:
    """Raise :class:`CrazyflieError` (one line) when the configuration the adapter takes its
    gains from (:func:`tuned_config`) declares a ``b_max`` below the ``crazyflie`` vehicle's
    disturbance envelope (its largest component): the gains were not tuned for the
    disturbances the vehicle must reject. No configuration: nothing to check."""
    cfg = _tuned(design, config)
    if cfg is None:
        return
    env = max(_vehicle().disturbance_envelope)
    b_max = float(cfg.params.b_max)
    if b_max < env:
        raise CrazyflieError(
            f"b_max = {b_max:g} m/s^2 is below the crazyflie vehicle's disturbance "
            f"envelope {env:g} m/s^2; tune for it (hqsym tune --vehicle crazyflie holds b_max "
            "there) or set b_max >= the envelope with K and z_max to match"
        )


def law_defaults(design: Design, config: str | Path | None = None) -> dict[str, float]:
    """The law parameters and runtime options whose adapter default differs from the design's
    ``<prefix>_params_default``: the law's parameters the tuned configuration sets
    (:func:`tuned_config`: those that differ from the design's defaults; its runtime options are
    not taken), the controller's mass (the configuration's ``m`` when it sets one, else its
    ``[vehicle]``'s, else the ``crazyflie`` preset's) and the stale time. Raises
    :class:`CrazyflieError` for a configuration that does not load for the design."""
    out: dict[str, float] = {}
    cfg = _tuned(design, config)
    if cfg is not None:
        base = design.default_params()
        for name in design.param_names:
            value = float(getattr(cfg.params, name))
            if value != float(getattr(base, name)):  # what the configuration sets
                out[name] = value
    if "m" not in out:  # the controller's mass: the configuration's estimate, else the vehicle's
        out["m"] = float(_vehicle_of(cfg, config).mass)
    out["stale_time"] = STALE_TIME
    return out


def rate_gain_defaults(
    design: Design, config: str | Path | None = None
) -> tuple[float, float, float]:
    """The adapter's default body-rate loop gains ``kwx kwy kwz`` [1/s]: the ``[rate_loop] kw``
    of the tuned configuration (:func:`tuned_config`) when it has one, else the vehicle's
    ``rate_gain`` (``HQSYM_CF_KW``)."""
    cfg = _tuned(design, config)
    if cfg is not None and cfg.rate_gain is not None:
        return cfg.rate_gain
    return _vehicle_of(cfg, config).rate_gains


def lead_defaults(design: Design, config: str | Path | None = None) -> tuple[float, float]:
    """The adapter's default rate-loop lead ``(motorTau [s], leadRatio [-])``: the tuned
    configuration's ``[rate_loop] motor_tau`` and ``lead_ratio`` (:func:`tuned_config`), else
    ``(0, 1)``: no lead."""
    cfg = _tuned(design, config)
    if cfg is not None and (cfg.lead != (0.0, 1.0) or cfg.vehicle is None):
        return cfg.lead
    v = _vehicle_of(cfg, config)
    return (float(v.lead_motor_tau), float(v.lead_ratio))


def adapter_defines(
    design: Design | None = None, config: str | Path | None = None
) -> dict[str, float]:
    """The adapter's constants, from its vehicle (:func:`_vehicle`: the tuned configuration's
    ``[vehicle]``, else the ``crazyflie`` preset) and the bounds above: ``HQSYM_CF_<name>``."""
    v = _vehicle(design, config)
    tau = v.torque_limits
    return {
        "MASS": float(v.mass),
        "JXX": float(v.inertia[0]),
        "JYY": float(v.inertia[1]),
        "JZZ": float(v.inertia[2]),
        "KW": float(v.rate_gains[0]),
        "TAU_MAX_XY": tau[0],
        "TAU_MAX_Z": tau[2],
        "GYRO_RANGE": float(v.gyro_range),
        "J_MIN": J_RANGE[0],
        "J_MAX": J_RANGE[1],
        "KW_MAX": KW_MAX,
        "TAU_LIMIT": TAU_LIMIT,
        "MOTOR_TAU_MAX": MOTOR_TAU_MAX,
        "LEAD_RATIO_MIN": LEAD_RATIO_MIN,
    }


_DEFINE_DOCS: dict[str, str] = {
    "MASS": "the controller's mass [kg] (the vehicle's CF_MASS)",
    "JXX": "inertia [kg m^2] (controller_lee.c's)",
    "JYY": "inertia [kg m^2]",
    "JZZ": "inertia [kg m^2]",
    "KW": "default body-rate loop gain per axis [1/s]",
    "TAU_MAX_XY": "roll and pitch torque at full thrust on two motors, zero on the other two: "
    "2 (arm_length / sqrt 2) f_max [N m], f_max the motor thrust at the vehicle's battery voltage",
    "TAU_MAX_Z": "yaw torque: 2 THRUST2TORQUE f_max [N m]",
    "GYRO_RANGE": "the gyro's range [deg/s]: a reading at or beyond it is clamped to it and used",
    "J_MIN": "smallest accepted principal moment [kg m^2]",
    "J_MAX": "largest accepted principal moment [kg m^2]",
    "KW_MAX": "largest accepted rate-loop gain [1/s] (kw dt <= 1 at 500 Hz)",
    "TAU_LIMIT": "largest accepted per-axis torque bound [N m]",
    "MOTOR_TAU_MAX": "largest motor time constant of the rate loop's lead [s]",
    "LEAD_RATIO_MIN": "smallest lead ratio of the rate loop's lead [-] (high-frequency gain <= 10)",
}


def _float_literal(x: float) -> str:
    text = repr(float(x))
    return (text if any(c in text for c in ".en") else text + ".0") + "f"


def _subst(text: str, values: dict[str, str]) -> str:
    for key, val in values.items():
        text = text.replace(f"@{key}@", val)
    leftover = re.findall(r"@[A-Z_]+@", text)
    if leftover:
        raise RuntimeError(f"crazyflie template markers left unfilled: {leftover}")
    return text


def render_crazyflie(
    design: Design,
    stamp: str | Callable[[str], str],
    rename: Callable[[str, str], str],
    config: str | Path | None = None,
) -> list[tuple[str, str]]:
    """The adapter files of ``design`` as (relative path, text); ``stamp`` is the C comment every
    C file starts with (or a function of the file's folder relative to the output folder, e.g.
    ``crazyflie/sitl``, giving it: a stamp's paths are relative to its file's folder),
    ``rename`` the codegen's ``rename(text, prefix)``, ``config`` the tuned configuration of the
    default gains (:func:`tuned_config`)."""
    if "float32" not in design.precisions:
        raise CrazyflieError(
            f"design {design.prefix!r} emits no float32 variant: the Crazyflie adapter needs it "
            '(add "float32" to its precisions)'
        )
    p = design.prefix
    entries = param_entries(design)
    defines = "\n".join(
        f"/** {_DEFINE_DOCS[k]} */\n#define HQSYM_CF_{k} {_float_literal(v)}"
        for k, v in adapter_defines(design, config).items()
    )
    table = "\n".join(f'    {{"{e.name}", offsetof(hqsym_cf_config_t, {e.field})}},'
                      for e in entries)  # fmt: skip
    params = "\n".join(
        f"PARAM_ADD_WITH_CALLBACK(PARAM_FLOAT, {e.name}, &hqsym_cf_self.staged.{e.field}, "
        "&hqsym_param_written)"
        for e in entries
    )
    law = "\n".join(
        f"    c->law.{n} = {_float_literal(v)};" for n, v in law_defaults(design, config).items()
    )
    kw = rate_gain_defaults(design, config)
    kw_lines = "\n".join(f"    c->cf.kw[{i}] = {_float_literal(k)};" for i, k in enumerate(kw))
    tau, ratio = lead_defaults(design, config)
    lead_lines = (f"    c->cf.motor_tau = {_float_literal(tau)};\n"
                  f"    c->cf.lead_ratio = {_float_literal(ratio)};")  # fmt: skip
    values = {"PREFIX": p, "UPPER": p.upper(), "CF_DEFINES": defines, "PARAM_TABLE": table,
              "PARAM_ENTRIES": params, "LAW_DEFAULTS": law, "KW_DEFAULTS": kw_lines,
              "LEAD_DEFAULTS": lead_lines,
              "REQUIRED_CFLAGS": " ".join(REQUIRED_CFLAGS)}  # fmt: skip
    c_files = {
        "crazyflie.h": f"crazyflie/{p}_crazyflie.h",
        "crazyflie.c": f"crazyflie/{p}_crazyflie.c",
        "controller.c": f"crazyflie/controller_{p}.c",
        "sitl.c": f"crazyflie/sitl/{p}_cf_sitl.c",
    }

    def stamp_of(dst: str) -> str:
        return stamp if isinstance(stamp, str) else stamp(dst.rpartition("/")[0])

    out: list[tuple[str, str]] = []
    for src, dst in c_files.items():
        text = _subst((TEMPLATES / src).read_text(encoding="utf-8"), values)
        out.append((dst, stamp_of(dst) + rename(text, p)))
    app = TEMPLATES / "app"
    for path in sorted(q for q in app.rglob("*") if q.is_file()):
        rel = path.relative_to(app).as_posix().replace("@PREFIX@", p)
        if rel == "src/app.c":
            rel = f"src/{p}_app.c"
        text = _subst(path.read_text(encoding="utf-8"), values)
        dst = f"crazyflie/app_{p}/{rel}"
        if path.suffix == ".c":
            text = stamp_of(dst) + text
        elif path.name in ("Makefile", "Kbuild", "app-config", ".gitignore"):
            text = "".join(f"# {ln}\n" for ln in _stamp_lines(stamp_of(dst))) + text
        out.append((dst, text))
    return out


def _stamp_lines(stamp: str) -> list[str]:
    """The lines of a C block comment, without the comment markers."""
    lines = []
    for ln in stamp.strip().splitlines():
        ln = ln.strip()
        if ln in ("/*", "*/"):
            continue
        lines.append(ln[2:] if ln.startswith("* ") else ln.lstrip("*").strip())
    return lines

"""A design: everything that defines one generated controller, and how users write one.

A :class:`Design` is the :class:`~hqsym.controller.ControllerSpec` (position law, integral
saturation, form, gradient), a symbol prefix, the precisions to emit and the parameter defaults;
the law's own parameters (:attr:`hqsym.position_law.PositionLaw.parameters`) extend the runtime
vector. Three rules hold for every design:

* its identity is what it computes: :meth:`Design.digest` hashes the canonical IR
  (:mod:`hqsym.symbolic.canonical`: the same under every supported CasADi) of the design's
  law, integral saturation and parameter rules, the parameter table and the names, so caches,
  stamps and build folders never confuse two designs;
* one naming scheme, ``<prefix>_<name>[_f32]``, for every generated and runtime symbol, type,
  macro, include guard and file;
* its parameter rules reach C: every bound and Assumption 4 with the law's own ``ubar0_sup`` are
  one symbolic function (:meth:`Design.rules_function`), generated as ``<prefix>_params_valid``
  and evaluated by Python for its error messages.

Users write a design in their own file (:func:`load_design`): a Python file whose module-level
``DESIGN`` is a :class:`ControllerSpec` or a :class:`Design`, or a TOML file with a ``[design]``
table.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import inspect
import keyword
import math
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np

from hqsym.symbolic.controller import (
    ControllerFunctions,
    ControllerSpec,
    _ir_text,
    build_controller,
)
from hqsym.symbolic.params import (
    PARAM_NAMES,
    PARAM_UNITS,
    Parameter,
    Params,
    RuntimeOptions,
    SymbolicParams,
    disturbance_rules,
    param_bounds,
)
from hqsym.symbolic.position_law import (
    SATURATIONS,
    PositionLaw,
    SaturatedPD,
    assumption4_margin,
    check_assumption4,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found,unused-ignore]

__all__ = [
    "DEFAULT_PREFIX",
    "PRECISIONS",
    "Design",
    "DesignError",
    "DesignSource",
    "ParamRule",
    "default_design",
    "load_design",
]

Precision = Literal["double", "float32"]
PRECISIONS: tuple[Precision, ...] = ("double", "float32")
"""The precisions a design can emit (``float32`` files and symbols carry the ``_f32`` suffix)."""
DEFAULT_PREFIX = "hqsym"
"""The paper's design keeps hqsym's own names."""

_PREFIX = re.compile(r"[a-z][a-z0-9_]{0,30}")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while".split()
)


class DesignError(ValueError):
    """A design that breaks a rule; the message names the file and the rule (CLI: exit 2)."""


@dataclass(frozen=True)
class DesignSource:
    """Where a design came from: the file and the SHA-256 of its content (for stamps)."""

    path: Path
    sha256: str


@dataclass(frozen=True)
class ParamRule:
    """One rule of the parameter check: a text and the index of the failing code in C."""

    code: int
    text: str


@dataclass(frozen=True, eq=False)
class Design:
    """What defines one generated controller (see the module docstring).

    ``defaults`` overrides the paper's default values (``Params()``) and the law's own parameter
    defaults; it becomes ``<prefix>_params_default`` in C. ``source`` is set by
    :func:`load_design`.
    """

    spec: ControllerSpec = field(default_factory=ControllerSpec)
    prefix: str = DEFAULT_PREFIX
    precisions: tuple[Precision, ...] = PRECISIONS
    defaults: Mapping[str, float] = field(default_factory=dict)
    source: DesignSource | None = None

    def __post_init__(self) -> None:
        where = str(self.source.path) if self.source is not None else "design"
        if not isinstance(self.spec, ControllerSpec):
            raise DesignError(f"{where}: spec must be a ControllerSpec, not {_kind(self.spec)}")
        check_prefix(self.prefix, where)
        precisions = (self.precisions,) if isinstance(self.precisions, str) else self.precisions
        if not precisions or any(p not in PRECISIONS for p in precisions):
            raise DesignError(
                f"{where}: precisions {self.precisions!r}: a non-empty subset of {PRECISIONS}"
            )
        object.__setattr__(
            self, "precisions", tuple(p for p in PRECISIONS if p in tuple(precisions))
        )
        check_law(self.spec, where)
        if not isinstance(self.defaults, Mapping):
            raise DesignError(f"{where}: defaults must be a mapping of parameter name to value")
        object.__setattr__(self, "defaults", dict(self.defaults))
        try:
            self.default_params()
        except ValueError as exc:
            raise DesignError(f"{where}: defaults: {exc}") from None

    # ---- parameters ----

    @property
    def law(self) -> PositionLaw:
        """The position law."""
        return self.spec.law

    @property
    def extra_parameters(self) -> tuple[Parameter, ...]:
        """The law's own parameters, in vector order."""
        return tuple(self.spec.law.parameters)

    @property
    def param_names(self) -> tuple[str, ...]:
        """Names of the runtime parameter vector."""
        return self.spec.param_names

    @property
    def extra_names(self) -> tuple[str, ...]:
        """Names of the law's own parameters."""
        return tuple(p.name for p in self.extra_parameters)

    def units(self) -> dict[str, str]:
        """Unit of every parameter."""
        out = dict(PARAM_UNITS)
        out.update({p.name: p.unit for p in self.extra_parameters})
        return out

    def params(self, **values: Any) -> Params:
        """The design's defaults overridden by ``values``, validated by every rule of the design
        (:class:`ValueError` names the parameter and the rule)."""
        base = Params().as_dict()
        base.update({p.name: p.default for p in self.extra_parameters})
        base.update(self.defaults)
        unknown = sorted(set(values) - set(base))
        if unknown:
            raise ValueError(
                f"unknown parameter {unknown[0]!r}: expected one of {self.param_names}"
            )
        base.update(values)
        params = Params.from_mapping(
            {n: v for n, v in base.items() if n in self.param_names}, self.extra_names
        )
        self.check_params(params)
        return params

    def default_params(self) -> Params:
        """The design's default parameters (what ``<prefix>_params_default`` writes in C)."""
        unknown = sorted(set(self.defaults) - set(self.param_names))
        if unknown:
            raise ValueError(f"unknown parameter {unknown[0]!r}: expected one of "
                             f"{self.param_names}")  # fmt: skip
        return self.params()

    def vector(self, params: Params) -> np.ndarray:
        """``params`` as this design's runtime vector (checks it carries the design's names)."""
        if params.names != self.param_names:
            if not self.extra_names and not params.extra:
                return params.to_vector()
            raise ValueError(
                f"parameters {params.names} do not match the design's {self.param_names}; "
                "build them with design.params(...)"
            )
        return params.to_vector()

    def rules(self) -> tuple[ParamRule, ...]:
        """The parameter rules, in the order ``<prefix>_params_valid`` checks them (code = index
        + 1)."""
        texts = [f"{n} in [{param_bounds(n)[0]:g}, {param_bounds(n)[1]:g}]" for n in PARAM_NAMES]
        texts.append("delta < 1")
        P = SymbolicParams(ca.SX.sym("params", len(self.param_names)), self.param_names)
        texts += [t for t, _ in disturbance_rules(P, self.spec.integral_saturation)]
        texts += [f"{p.name} in [{p.lower!r}, {p.upper!r}]" for p in self.extra_parameters]
        texts.append("Assumption 4: ubar0_sup + sqrt(3) K < g")
        return tuple(ParamRule(i + 1, t) for i, t in enumerate(texts))

    def rules_function(self) -> ca.Function:
        """``params_valid(params) -> (valid, rule)``: ``valid`` is 1 when every rule holds, else
        0, and ``rule`` the code of the first broken rule (0 when valid). NaN breaks every
        rule. This is the function generated as ``<prefix>_params_valid``."""
        return self._rules

    @cached_property
    def _rules(self) -> ca.Function:
        p = ca.SX.sym("params", len(self.param_names))
        P = SymbolicParams(p, self.param_names)
        ok: list[ca.SX] = [
            ca.logic_and(p[i] >= param_bounds(n)[0], p[i] <= param_bounds(n)[1])
            for i, n in enumerate(PARAM_NAMES)
        ]
        ok.append(P.delta < 1)
        ok += [c for _, c in disturbance_rules(P, self.spec.integral_saturation)]
        for prm in self.extra_parameters:
            x = getattr(P, prm.name)
            ok.append(ca.logic_and(x >= prm.lower, x <= prm.upper))
        ok.append(assumption4_margin(self.law, P) > 0)
        rule = ca.SX(0)
        for code in range(len(ok), 0, -1):  # the first broken rule wins
            rule = ca.if_else(ok[code - 1], rule, code)
        valid = rule == 0
        return ca.Function("params_valid", [p], [valid, rule], ["params"], ["valid", "rule"])

    def check_params(self, params: Params, precision: Precision = "double") -> None:
        """Apply every rule of the design to ``params`` (the generated rule, evaluated by
        CasADi); raise :class:`ValueError` naming the first rule that fails. With ``precision =
        "float32"`` the values are rounded to float32 and the rule is evaluated in float32,
        operation by operation, as ``<prefix>_params_valid_f32`` evaluates it
        (:mod:`hqsym.float32`): a value float32 cannot hold, or one that breaks a rule only once
        rounded (``b_max = 0.99999999`` against ``K = 1``), is named."""
        vec = self.vector(params)
        if precision == "float32":
            from hqsym.symbolic.float32 import Float32Error, evaluate_float32, to_float32

            names = self.param_names
            try:
                vec32 = [to_float32(f"parameter {n}", float(v))
                         for n, v in zip(names, vec, strict=True)]  # fmt: skip
            except Float32Error as exc:
                raise ValueError(f"{exc} (the float32 variant)") from None
            valid32, rule32 = evaluate_float32(self.rules_function(), [vec32])
            if int(valid32[0]) == 1:
                return
            code = int(rule32[0])
            text = self.rules()[code - 1].text
            moved = [f"{n} = {float(v)!r} is {float(f)!r}"
                     for n, v, f in zip(names, vec, vec32, strict=True)
                     if float(f) != float(v)
                     and re.search(rf"\b{re.escape(n)}\b", text)]  # fmt: skip
            shown = "; ".join(moved) if moved else "rounded to float32"
            raise ValueError(f"parameters break the rule {text!r} in float32 ({shown})")
        if precision != "double":
            raise ValueError(f"precision {precision!r}: 'double' or 'float32'")
        valid, rule = self.rules_function()(vec)
        if int(valid) == 1:
            return
        code = int(rule)
        text = self.rules()[code - 1].text
        if text.startswith("Assumption 4"):
            check_assumption4(params, self.law)  # raises with the terms named
        names = self.param_names
        if code <= len(PARAM_NAMES):
            name = names[code - 1]
            lo, hi = param_bounds(name)
            raise ValueError(f"parameter {name} = {vec[code - 1]!r}: must lie in "
                             f"[{lo:g}, {hi:g}]")  # fmt: skip
        named = ("K", "z_max", "b1_max", "b_max")
        values = ", ".join(f"{n} = {getattr(params, n)!r}" for n in named if n in text)
        raise ValueError(f"parameters break the rule {text!r} ({values})" if values else
                         f"parameters of the design break the rule {text!r}")  # fmt: skip

    # ---- identity ----

    def functions(self) -> ControllerFunctions:
        """The CasADi functions of the design's controller (cached)."""
        return build_controller(self.spec)

    @cached_property
    def identity(self) -> str:
        """Canonical text of everything that changes the generated code."""

        defaults, units = self.default_params(), self.units()
        table = [f"{n} default={getattr(defaults, n)!r} unit={units[n]}" for n in self.param_names]
        table += [f"{p.name} bounds=[{p.lower!r}, {p.upper!r}]" for p in self.extra_parameters]
        opts = RuntimeOptions()
        table += [f"option {k}={getattr(opts, k)!r}" for k in opts.__dataclass_fields__]
        return "\n".join(
            [
                f"prefix={self.prefix}",
                f"precisions={','.join(self.precisions)}",
                self.spec.identity,
                _ir_text(self.rules_function()),
                *table,
            ]
        )

    def digest(self) -> str:
        """Short SHA-256 of :attr:`identity`: the design hash of stamps, caches and build
        folders."""
        return hashlib.sha256(self.identity.encode()).hexdigest()[:16]

    @property
    def is_default(self) -> bool:
        """True for the paper's design as hqsym ships it (the committed ``generated/``)."""
        return self.digest() == default_design().digest()

    def describe(self) -> str:
        """One line for stamps and reports."""
        return (
            f"prefix={self.prefix}; precisions={','.join(self.precisions)}; {self.spec.describe()}"
        )


_DEFAULT: list[Design] = []


def default_design() -> Design:
    """The paper's design: saturated PD with tanh, tanh integral saturation, quaternion form, AD
    gradient, prefix ``hqsym``, both precisions."""
    if not _DEFAULT:
        _DEFAULT.append(Design())
    return _DEFAULT[0]


def _kind(x: Any) -> str:
    return type(x).__name__


_RESERVED_PREFIXES = frozenset({"casadi"})
"""Prefixes whose symbols would collide with what the generated code uses."""


def check_prefix(prefix: Any, where: str) -> None:
    """Raise :class:`DesignError` unless ``prefix`` is a usable C identifier prefix."""
    if not isinstance(prefix, str) or not _PREFIX.fullmatch(prefix):
        raise DesignError(
            f"{where}: prefix {prefix!r} is not a C identifier prefix (lowercase letters, digits "
            "and _, starting with a letter, at most 31 characters)"
        )
    if prefix in _RESERVED_PREFIXES:
        raise DesignError(f"{where}: prefix {prefix!r} is reserved: the generated code's own "
                          f"helpers use it ({prefix}_sq, ...); choose another")  # fmt: skip
    if prefix in _C_KEYWORDS or prefix.endswith("_") or "__" in prefix:
        raise DesignError(f"{where}: prefix {prefix!r} is a C keyword or has a trailing or "
                          "double underscore")  # fmt: skip


def check_law(spec: ControllerSpec, where: str) -> None:
    """Build the law's expressions once and check their types and shapes, so that a broken law
    is reported by its method name, never as a CasADi traceback."""
    law = spec.law
    if not isinstance(law, PositionLaw):
        raise DesignError(f"{where}: law {law!r} is not a hqsym.position_law.PositionLaw subclass")
    for prm in law.parameters:
        if not isinstance(prm, Parameter):
            raise DesignError(f"{where}: {_kind(law)}.parameters: {prm!r} is not a Parameter")
    names = law.param_names
    if len(set(names)) != len(names):
        raise DesignError(f"{where}: {_kind(law)}.parameters: a name is used twice in {names}")
    p0, v0 = ca.SX.sym("p0", 3), ca.SX.sym("v0", 3)
    p = ca.SX.sym("params", len(names))
    P = SymbolicParams(p, names)
    syms = ca.vertcat(p0, v0, p)

    def expr(method: str, shape: tuple[int, int], *args: Any) -> ca.SX:
        try:
            value = getattr(law, method)(*args)
        except Exception as exc:  # user code: report it in one line
            raise DesignError(
                f"{where}: {_kind(law)}.{method} raised {_kind(exc)}: {exc}".splitlines()[0]
            ) from None
        if isinstance(value, (int, float)) and not isinstance(value, bool) and shape == (1, 1):
            value = ca.SX(float(value))
        if not isinstance(value, ca.SX):
            raise DesignError(f"{where}: {_kind(law)}.{method} returned {_kind(value)}, expected "
                              f"a casadi.SX of shape {shape}")  # fmt: skip
        if value.shape != shape:
            raise DesignError(f"{where}: {_kind(law)}.{method} returned shape {value.shape}, "
                              f"expected {shape}")  # fmt: skip
        free = ca.symvar(value)
        foreign = [str(s) for s in free if not ca.depends_on(syms, s)]
        if foreign:
            raise DesignError(f"{where}: {_kind(law)}.{method} depends on symbols that are not "
                              f"its inputs: {', '.join(foreign[:3])}")  # fmt: skip
        return value

    expr("ubar0", (3, 1), p0, v0, P)
    expr("Vbar0", (1, 1), p0, v0, P)
    sup = expr("ubar0_sup", (1, 1), P)
    if ca.depends_on(sup, ca.vertcat(p0, v0)):
        raise DesignError(f"{where}: {_kind(law)}.ubar0_sup depends on p0 or v0; it must be a "
                          "function of the parameters only")  # fmt: skip
    grads = None
    if spec.gradient in ("closed_form", "auto"):
        try:
            grads = law.gradients(p0, v0, P)
        except Exception as exc:
            raise DesignError(f"{where}: {_kind(law)}.gradients raised {_kind(exc)}: "
                              f"{exc}".splitlines()[0]) from None  # fmt: skip
        if grads is None and spec.gradient == "closed_form":
            raise DesignError(f"{where}: gradient = 'closed_form' but {_kind(law)}.gradients "
                              "returns None")  # fmt: skip
    if spec.gradient in ("closed_form", "auto") and grads is not None:
        if not (isinstance(grads, tuple) and len(grads) == 2):
            raise DesignError(f"{where}: {_kind(law)}.gradients must return a pair "
                              "(grad_p0, grad_v0)")  # fmt: skip
        for i, g in enumerate(grads):
            if not isinstance(g, ca.SX) or g.shape != (3, 1):
                raise DesignError(f"{where}: {_kind(law)}.gradients()[{i}] must be a casadi.SX "
                                  "of shape (3, 1)")  # fmt: skip
    if spec.form not in ("quaternion", "rotation"):
        raise DesignError(f"{where}: form {spec.form!r}: 'quaternion' or 'rotation'")
    if spec.gradient not in ("auto", "ad", "closed_form"):
        raise DesignError(f"{where}: gradient {spec.gradient!r}: 'auto', 'ad' or 'closed_form'")


# ---- loading a user's file ----


def _source(path: Path) -> DesignSource:
    return DesignSource(path, hashlib.sha256(path.read_bytes()).hexdigest())


def load_design(path: str | Path | None) -> Design:
    """Load a design from a ``.py`` or ``.toml`` file; ``None`` gives :func:`default_design`.

    Raises :class:`DesignError` with a one-line message that names the file and the rule.
    """
    if path is None:
        return default_design()
    p = Path(path)
    if not p.is_file():
        raise DesignError(f"{p}: design file not found")
    if p.suffix == ".py":
        return _load_python(p)
    if p.suffix == ".toml":
        return _load_toml(p)
    raise DesignError(f"{p}: a design file is a .py (with DESIGN = ...) or a .toml ([design])")


def _import_file(path: Path, where: str) -> Any:
    name = "hqsym_user_design_" + hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise DesignError(f"{where}: cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    # the file's folder is on the import path while it loads, as when Python runs a script, so
    # a design can import a module beside it (a design file is code that runs with the user's
    # rights, like a setup.py)
    folder = str(path.resolve().parent)
    sys.path.insert(0, folder)
    try:
        spec.loader.exec_module(module)
    except SyntaxError as exc:
        sys.modules.pop(name, None)
        raise DesignError(f"{where}: syntax error on line {exc.lineno}: {exc.msg}") from None
    except SystemExit as exc:  # no exit while importing may pass for a result
        sys.modules.pop(name, None)
        raise DesignError(f"{where}: importing it called sys.exit({exc.code!r}); a design file "
                          "must define DESIGN, not exit") from None  # fmt: skip
    except DesignError as exc:  # hqsym's own check of what the file built: name the file
        sys.modules.pop(name, None)
        text = str(exc).removeprefix("design: ")
        raise DesignError(f"{where}: {text}") from None
    except BaseException as exc:  # KeyboardInterrupt, GeneratorExit, ... and every Exception
        sys.modules.pop(name, None)
        text = f"{exc}".splitlines()[0] if f"{exc}" else ""
        raise DesignError(f"{where}: importing it raised {_kind(exc)}"
                          + (f": {text}" if text else "")) from None  # fmt: skip
    finally:
        try:
            sys.path.remove(folder)
        except ValueError:
            pass
    return module


def _load_python(path: Path) -> Design:
    where = str(path)
    module = _import_file(path, where)
    if not hasattr(module, "DESIGN"):
        raise DesignError(f"{where}: no module-level DESIGN (a ControllerSpec or a hqsym Design)")
    obj = module.DESIGN
    src = _source(path)
    if isinstance(obj, ControllerSpec):
        return Design(spec=obj, source=src)
    if isinstance(obj, Design):
        return dataclasses.replace(obj, source=src)
    raise DesignError(
        f"{where}: DESIGN is a {_kind(obj)}; expected a hqsym.controller.ControllerSpec or a "
        "hqsym.design.Design"
    )


_TOML_KEYS = ("law", "saturation", "integral_saturation", "gradient", "form", "prefix",
              "precision", "defaults")  # fmt: skip


def _load_toml(path: Path) -> Design:
    where = str(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
        data = tomllib.loads(text)
    except UnicodeDecodeError:
        raise DesignError(f"{where}: not UTF-8 text") from None
    except ValueError as exc:  # TOMLDecodeError, 4,300-digit ints
        raise DesignError(f"{where}: malformed TOML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise DesignError(f"{where}: nested too deeply") from None
    except OSError as exc:
        raise DesignError(f"{where}: {exc.strerror}") from None
    table = data.get("design")
    if not isinstance(table, dict):
        raise DesignError(f"{where}: no [design] table")
    for key in table:
        if key not in _TOML_KEYS:
            raise DesignError(f"{where}: [design] key {key!r} unknown; known: "
                              f"{', '.join(_TOML_KEYS)}")  # fmt: skip

    def choice(key: str, allowed: tuple[str, ...], default: str) -> str:
        value = table.get(key, default)
        if not isinstance(value, str) or value not in allowed:
            raise DesignError(f"{where}: [design] {key} = {value!r}: one of {', '.join(allowed)}")
        return value

    saturations = tuple(SATURATIONS)
    law_name = table.get("law", "saturated_pd")
    if not isinstance(law_name, str):
        raise DesignError(f"{where}: [design] law = {law_name!r}: 'saturated_pd' or "
                          "'file.py:Class'")  # fmt: skip
    law: PositionLaw
    if law_name == "saturated_pd":
        law = SaturatedPD(SATURATIONS[choice("saturation", saturations, "tanh")])
    elif ":" in law_name:
        if "saturation" in table:
            raise DesignError(f"{where}: [design] saturation applies to law = 'saturated_pd' "
                              "only")  # fmt: skip
        law = _user_law(path, law_name, where)
    else:
        raise DesignError(f"{where}: [design] law = {law_name!r}: 'saturated_pd' or "
                          "'file.py:Class'")  # fmt: skip
    precision = table.get("precision", list(PRECISIONS))
    if isinstance(precision, str):
        precision = [precision]
    if (
        not isinstance(precision, list)
        or not precision
        or any(p not in PRECISIONS for p in precision)
    ):
        raise DesignError(f"{where}: [design] precision = {table.get('precision')!r}: "
                          "'double', 'float32' or a list of them")  # fmt: skip
    defaults = table.get("defaults", {})
    if not isinstance(defaults, dict):
        raise DesignError(f"{where}: [design.defaults] must be a table of numbers")
    for k, v in defaults.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise DesignError(f"{where}: [design.defaults] {k} = {v!r}: must be a finite number")
    spec = ControllerSpec(
        law=law,
        integral_saturation=SATURATIONS[choice("integral_saturation", saturations, "tanh")],
        form=choice("form", ("quaternion", "rotation"), "quaternion"),  # type: ignore[arg-type]
        gradient=choice("gradient", ("auto", "ad", "closed_form"), "auto"),  # type: ignore[arg-type]
    )
    return Design(
        spec=spec,
        prefix=table.get("prefix", DEFAULT_PREFIX),
        precisions=tuple(precision),
        defaults={k: float(v) for k, v in defaults.items()},
        source=_source(path),
    )


def _user_law(toml_path: Path, ref: str, where: str) -> PositionLaw:
    file_part, _, cls_name = ref.rpartition(":")
    law_file = (toml_path.parent / file_part).resolve()
    if not law_file.is_file() or law_file.suffix != ".py":
        raise DesignError(f"{where}: [design] law = {ref!r}: {file_part} is not a .py file next "
                          "to the design")  # fmt: skip
    if not cls_name.isidentifier() or keyword.iskeyword(cls_name):
        raise DesignError(f"{where}: [design] law = {ref!r}: {cls_name!r} is not a class name")
    module = _import_file(law_file, str(law_file))
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise DesignError(f"{where}: [design] law = {ref!r}: {file_part} has no {cls_name}")
    if not (inspect.isclass(cls) and issubclass(cls, PositionLaw)):
        raise DesignError(f"{where}: [design] law = {ref!r}: {cls_name} is not a "
                          "hqsym.position_law.PositionLaw subclass")  # fmt: skip
    missing = sorted(getattr(cls, "__abstractmethods__", ()))
    if missing:
        raise DesignError(f"{where}: [design] law = {ref!r}: {cls_name} does not implement "
                          f"{', '.join(missing)}")  # fmt: skip
    try:
        return cls()
    except Exception as exc:
        raise DesignError(f"{where}: [design] law = {ref!r}: {cls_name}() raised "
                          f"{_kind(exc)}: {exc}".splitlines()[0]) from None  # fmt: skip


def check_disturbance_bound(params: Params, b_max: float, design: Any = None) -> None:
    """Check a declared disturbance bound ``b_max`` on ``|b_i|``: Assumption 3 (``< K``) and the
    boxes ``z_max``, ``b1_max`` against it, by the rules of ``design`` (default: the paper's)."""
    if isinstance(b_max, (bool, np.bool_)) or not isinstance(
        b_max, (int, float, np.floating, np.integer)
    ):
        raise ValueError(f"b_max = {b_max!r}: must be a real number")
    if not math.isfinite(float(b_max)) or b_max < 0:
        raise ValueError(f"b_max = {b_max!r}: must be finite and >= 0")
    d = design if design is not None else default_design()
    d.check_params(params.replace(b_max=float(b_max)))

"""Position laws (Section IV): the pluggable pair ``(ubar0, Vbar0)`` and K-saturations.

A position law gives a globally stabilising ``ubar0(p0, v0)`` for the double integrator
(Assumption 2) and a Lyapunov function ``Vbar0`` for it. Everything else the controller needs,
``grad_v0 Vbar0`` and ``W0 = -<grad Vbar0, [v0; ubar0]>``, is computed by algorithmic
differentiation in :meth:`PositionLaw.function`, so adding a law is one small class::

    class MyLaw(PositionLaw):
        name = "my_law"
        def ubar0(self, p0, v0, P): ...
        def Vbar0(self, p0, v0, P): ...
        def ubar0_sup(self, P): ...          # symbolic in P, like ubar0

A law may declare parameters of its own (``parameters = (Parameter("c", 0.5, 0.0, 1.0),)``): they
extend the runtime parameter vector after the paper's twelve and are read as ``P.c``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca

from hqsym.symbolic.params import PARAM_NAMES, Parameter, Params, SymbolicParams

if TYPE_CHECKING:
    from hqsym.symbolic.reference import ReferenceSource

__all__ = [
    "ALGEBRAIC",
    "SATURATIONS",
    "TANH",
    "PositionLaw",
    "SaturatedPD",
    "Saturation",
    "assumption4_margin",
    "check_assumption4",
    "log_cosh",
]


def log_cosh(x: Any) -> Any:
    """Overflow-free ``log(cosh(x)) = |x| + log1p(exp(-2|x|)) - log 2`` (derivative ``tanh x``).

    The naive form overflows for ``|x| > 710`` in double (``> 89`` in float32) and its AD
    derivative ``sinh/cosh`` becomes ``inf/inf = NaN`` (docs/equations.md).
    """
    ax = ca.fabs(x)
    return ax + ca.log1p(ca.exp(-2 * ax)) - math.log(2.0)


@dataclass(frozen=True)
class Saturation:
    """A K-saturation (Definition 1), applied per component with level ``K``.

    ``sat(x, K) = K s(x/K)``; ``integral(x, K) = int_0^x sat(t, K) dt``; ``inverse`` solves
    ``sat(x, K) = y`` for ``|y| < K``.
    """

    name: str

    def sat(self, x: Any, K: Any) -> Any:
        """``Sat_K(x)`` per component."""
        if self.name == "tanh":
            return K * ca.tanh(x * (1 / K))  # one division per call, not per component
        if self.name == "algebraic":
            return x / ca.sqrt(1 + (x / K) ** 2)
        raise ValueError(f"unknown saturation {self.name!r}")

    def integral(self, x: Any, K: Any) -> Any:
        """``int_0^x Sat_K(t) dt`` per component (overflow-free)."""
        if self.name == "tanh":
            return K**2 * log_cosh(x / K)
        if self.name == "algebraic":
            return K**2 * (ca.sqrt(1 + (x / K) ** 2) - 1)
        raise ValueError(f"unknown saturation {self.name!r}")

    def inverse(self, y: Any, K: Any) -> Any:
        """``Sat_K^-1(y)`` per component, for ``|y_i| < K``."""
        if self.name == "tanh":
            return K * ca.atanh(y / K)
        if self.name == "algebraic":
            return y / ca.sqrt(1 - (y / K) ** 2)
        raise ValueError(f"unknown saturation {self.name!r}")


TANH = Saturation("tanh")
"""``K tanh(x / K)``: the default (smooth, the paper's example)."""
ALGEBRAIC = Saturation("algebraic")
"""``x / sqrt(1 + (x/K)^2)``: cheaper on a microcontroller (no transcendental call)."""
SATURATIONS: dict[str, Saturation] = {s.name: s for s in (TANH, ALGEBRAIC)}


class PositionLaw(ABC):
    """A pair ``(ubar0, Vbar0)`` satisfying Assumption 2; subclasses implement three methods."""

    name: str = "position_law"
    parameters: tuple[Parameter, ...] = ()
    """The law's own parameters (appended to the runtime vector in this order)."""

    @property
    def param_names(self) -> tuple[str, ...]:
        """Names of the runtime parameter vector this law reads."""
        return PARAM_NAMES + tuple(p.name for p in self.parameters)

    @abstractmethod
    def ubar0(self, p0: Any, v0: Any, P: SymbolicParams) -> Any:
        """Nominal acceleration command ``ubar0(p0, v0)`` [m/s^2] (3x1 SX)."""

    @abstractmethod
    def Vbar0(self, p0: Any, v0: Any, P: SymbolicParams) -> Any:
        """Its Lyapunov function ``Vbar0(p0, v0)`` (scalar SX, smooth, radially unbounded)."""

    @abstractmethod
    def ubar0_sup(self, P: SymbolicParams) -> Any:
        """``sup |ubar0|`` over all ``(p0, v0)`` [m/s^2] as an expression of the parameters (SX
        scalar, or a number): Assumption 4 needs ``ubar0_sup + sqrt(3) K < g``. It is generated
        into C (``<prefix>_params_valid``), so Python and C apply the same rule."""

    def spec(self) -> str:
        """A readable label of the law and its options, shown in stamps. The identity of a design
        is the hash of its expressions, not this label."""
        return self.name

    def gradients(self, p0: Any, v0: Any, P: SymbolicParams) -> tuple[Any, Any] | None:
        """Optional closed-form ``(grad_p0 Vbar0, grad_v0 Vbar0)``; ``None`` (the default) means
        AD only. Used by default (``ControllerSpec(gradient="auto")``) when given, and a test holds
        it to the AD gradient; ``verify`` has a row for it."""
        return None

    def function(self, gradient: str = "ad") -> ca.Function:
        """``position_law(p0, v0, params) -> (ubar0, Vbar0, grad_v0_Vbar0, W0)``; the gradients by
        AD (default) or, with ``gradient="closed_form"``, from :meth:`gradients`. ``params`` has
        :attr:`param_names` entries."""
        p0 = ca.SX.sym("p0", 3)
        v0 = ca.SX.sym("v0", 3)
        p = ca.SX.sym("params", len(self.param_names))
        P = SymbolicParams(p, self.param_names)
        u = self.ubar0(p0, v0, P)
        V = self.Vbar0(p0, v0, P)
        closed = self.gradients(p0, v0, P) if gradient == "closed_form" else None
        if gradient not in ("ad", "closed_form") or (gradient == "closed_form" and closed is None):
            raise ValueError(f"gradient = {gradient!r}: 'ad', or 'closed_form' for a law with one")
        grad_p0, grad_v0 = closed if closed is not None else (
            ca.gradient(V, p0), ca.gradient(V, v0))  # fmt: skip
        W0 = -(ca.dot(grad_p0, v0) + ca.dot(grad_v0, u))
        return ca.Function(
            "position_law",
            [p0, v0, p],
            [u, V, grad_v0, W0],
            ["p0", "v0", "params"],
            ["ubar0", "Vbar0", "grad_v0_Vbar0", "W0"],
        )


class SaturatedPD(PositionLaw):
    """The default law of docs/equations.md.

    ``s = kp p0 + kv v0``, ``ubar0 = -Sat_L(s)``,
    ``Vbar0 = sum_i int_0^{s_i} Sat_L + (kp/2)|v0|^2`` (tanh: ``sum L^2 log cosh(s_i/L) + ...``),
    so ``grad_v0 Vbar0 = kv Sat_L(s) + kp v0`` and ``W0 = kv |Sat_L(s)|^2 >= 0``.
    """

    name = "saturated_pd"

    def __init__(self, saturation: Saturation = TANH) -> None:
        self.saturation = saturation

    def spec(self) -> str:
        return f"{self.name}(saturation={self.saturation.name})"

    def _s(self, p0: Any, v0: Any, P: SymbolicParams) -> Any:
        return P.kp * p0 + P.kv * v0

    def ubar0(self, p0: Any, v0: Any, P: SymbolicParams) -> Any:
        return -self.saturation.sat(self._s(p0, v0, P), P.L)

    def Vbar0(self, p0: Any, v0: Any, P: SymbolicParams) -> Any:
        s = self._s(p0, v0, P)
        return ca.sum1(self.saturation.integral(s, P.L)) + P.kp / 2 * ca.dot(v0, v0)

    def ubar0_sup(self, P: SymbolicParams) -> Any:
        return math.sqrt(3.0) * P.L

    def gradients(self, p0: Any, v0: Any, P: SymbolicParams) -> tuple[Any, Any]:
        # d/ds int_0^s Sat_L = Sat_L(s): grad_p0 = kp Sat_L(s), grad_v0 = kv Sat_L(s) + kp v0
        sat = self.saturation.sat(self._s(p0, v0, P), P.L)
        return P.kp * sat, P.kv * sat + P.kp * v0


def assumption4_margin(law: PositionLaw, P: Any) -> Any:
    """``g - (sup|ubar0| + sqrt(3) K)`` for ``P`` (symbolic or numeric): Assumption 4 holds when it
    is > 0. The one formula that Python (:func:`check_assumption4`) and C (the generated
    ``<prefix>_params_valid``) both evaluate."""
    return P.g - (law.ubar0_sup(P) + math.sqrt(3.0) * P.K)


def check_assumption4(
    params: Params, law: PositionLaw, reference: ReferenceSource | None = None
) -> float:
    """Check the sufficient condition for Assumption 4 (thrust never zero) and return its margin.

    Reference-free part: ``sup|ubar0| + sqrt(3) K < g``; with a reference, ``+ max|ad|`` too.
    ``sup|ubar0|`` is the law's (symbolic) :meth:`PositionLaw.ubar0_sup`,
    evaluated by CasADi exactly as the generated C evaluates it. Returns
    ``g - (sup|ubar0| + sqrt(3) K [+ max|ad|])`` > 0; raises :class:`ValueError` naming the terms
    when it fails.
    """
    import casadi as ca

    names = params.names
    p = ca.SX.sym("params", len(names))
    P = SymbolicParams(p, names)
    f = ca.Function("assumption4", [p], [law.ubar0_sup(P), assumption4_margin(law, P)])
    sup_dm, margin_dm = f(params.to_vector())
    ubar_sup, margin = float(sup_dm), float(margin_dm)
    what = f"sup|ubar0| + sqrt(3) K = {ubar_sup:.6g} + {math.sqrt(3.0) * params.K:.6g}"
    total = params.g - margin
    if reference is not None:
        ad_max = reference.bounds().ad_max
        margin -= ad_max
        total += ad_max
        what += f" + max|ad| = ... + {ad_max:.6g}"
    if not margin > 0:
        raise ValueError(
            f"Assumption 4 violated: {what} = {total:.6g} must be < g = {params.g:.6g} "
            f"(law {law.name}: lower L, K or the reference's acceleration)"
        )
    return margin

"""The hybrid tracking controller of Sections IV-V as CasADi functions.

Every function takes the same four vector inputs (layouts below; units in brackets):

* ``ref[19]``    = ``[pd, vd, ad, jd, qd, wd]``  (:data:`hqsym.reference.REF_LAYOUT`)
* ``meas[10]``   = ``[p, v, q]``                 (:data:`MEAS_LAYOUT`)
* ``state[7]``   = ``[z, h, b1]``                (:data:`STATE_LAYOUT`)
* ``params[15]`` = :data:`hqsym.params.PARAM_NAMES` (then a design's own parameters)

Quaternions are scalar first and assumed unit (the runtimes normalise them first); ``h`` is +-1.
The control law is evaluated at the given ``h``; jumps and integration are the caller's.

The two hard parts are exact derivatives by forward-mode AD, four directions in total:

* ``omega01`` (the paper's ``omega_{0,1}``, Section V): the total time derivative of ``q0`` along
  ``qd' = qd nu(wd)/2, pd' = vd, vd' = ad, ad' = jd, p' = v, v' = -R(q) e3 T/m + g e3 + b1,
  z' = kz grad_v0 Vbar0`` projected onto the box ``|z_i| <= z_max`` (measured ``q``, estimate
  ``b1``), so the feed-forward follows the projected flow;
* ``D_v0 R(q0)`` (9x3): the derivative of ``vec R(q0)`` along the three unit directions of ``v0``.

In the default ``"quaternion"`` form the four directions are taken of the 4-vector ``q0`` and turned
into angular quantities with ``omega01 = 2 vec(q0^-1 dq0/dt)`` and
``Gamma(R0)^T D_v0 R(q0) = -2 R0 J``, ``J = 2 vec(q0^-1 dq0/dv0)``; the ``"rotation"`` form follows
the paper literally on the 9-vector ``vec R(q0)``. Both are exact; the tests prove them equal.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Literal

import casadi as ca

from hqsym.symbolic import so3
from hqsym.symbolic.params import PARAM_NAMES, SymbolicParams
from hqsym.symbolic.position_law import TANH, PositionLaw, SaturatedPD, Saturation
from hqsym.symbolic.reference import REF_LAYOUT

__all__ = [
    "DIAGNOSTIC_OUTPUTS",
    "GUARD_OUTPUTS",
    "LAW_OUTPUTS",
    "MEAS_LAYOUT",
    "RUNTIME_LAW_OUTPUTS",
    "SINGULAR_QUANTITIES",
    "STATE_LAYOUT",
    "ControllerFunctions",
    "ControllerSpec",
    "build_controller",
    "law_expressions",
    "project_box",
]

MEAS_LAYOUT: tuple[tuple[str, int, str], ...] = (("p", 3, "m"), ("v", 3, "m/s"), ("q", 4, "-"))
"""Layout of the 10-entry measurement vector ``[p, v, q]`` (name, size, unit)."""

STATE_LAYOUT: tuple[tuple[str, int, str], ...] = (
    ("z", 3, "m/s^2"),
    ("h", 1, "-"),
    ("b1", 3, "m/s^2"),
)
"""Layout of the 7-entry controller state ``[z, h, b1]`` (name, size, unit)."""

LAW_OUTPUTS: tuple[tuple[str, int, str], ...] = (
    ("T", 1, "N"),
    ("omega", 3, "rad/s"),
    ("zdot", 3, "m/s^3"),
    ("b1dot", 3, "m/s^3"),
    ("eta1", 1, "-"),
)
"""Outputs of the control law: thrust, body-rate command, flows of ``z`` and ``b1``, ``eta1``."""

DIAGNOSTIC_OUTPUTS: tuple[tuple[str, tuple[int, int], str], ...] = (
    ("q0", (4, 1), "-"),
    ("mu", (3, 1), "m/s^2"),
    ("omega01", (3, 1), "rad/s"),
    ("DvR", (9, 3), "s/m"),
    ("omega1_star", (3, 1), "rad/s"),
    ("mu_norm", (1, 1), "m/s^2"),
    ("one_plus_c", (1, 1), "-"),
)
"""Diagnostics: ``q0``, ``mu``, ``omega01``, ``D_v0 R(q0)`` (9x3, column-major ``vec R``),
``omega1*``, ``|mu|`` and ``1 + c`` with ``c = (R(qd) e3) . (-mu/|mu|)`` (the law is undefined at
``|mu| = 0`` and ``1 + c = 0``, docs/equations.md)."""

RUNTIME_LAW_OUTPUTS: tuple[tuple[str, int, str], ...] = (
    ("T", 1, "N"),
    ("omega_a", 3, "rad/s"),
    ("omega_h", 3, "rad/s"),
    ("zdot", 3, "m/s^3"),
    ("b1dot_h", 3, "m/s^3"),
    ("eta1", 1, "-"),
    ("mu_norm", 1, "m/s^2"),
    ("one_plus_c", 1, "-"),
)
"""Outputs of ``control_law``, the entry the C runtime evaluates once per tick: the law is affine
in ``h`` and nothing else depends on it, so ``omega = omega_a + h omega_h`` and ``b1' =
project(b1, h b1dot_h, b1_max)`` are formed after the jump decision (``T``, ``zdot``, ``eta1``
and the guards do not depend on ``h``)."""

GUARD_OUTPUTS: tuple[str, ...] = ("mu_norm", "one_plus_c")
"""Outputs that tell whether the law was evaluated inside its domain (``|mu| > 0``, ``c > -1``)."""

SINGULAR_QUANTITIES: tuple[str, ...] = ("mu_norm", "u2", "ut", "q0")
"""Outputs of ``ControllerFunctions.singular_quantities``: the quantities of the attitude
extraction (8) that every design shares, which the guard outputs report: ``|mu|`` (``mu_norm``
itself) and ``u2 = |u_t/|mu||^2 = 2 (1 + c)`` (``one_plus_c``), and ``ut = u_t/|mu| = [1 + c, a x
b]``, whose components lie in ``[-2, 2]`` (``|a| = |b| = 1``), and ``q0 = u/sqrt(u2)``, a unit
quaternion (``|u| = |ut| |qd|``). The code generator matches them with the values of the
generated functions' graphs (hqsym.codegen.passes.guards)."""

Form = Literal["quaternion", "rotation"]


def _sizes(layout: tuple[tuple[str, int, str], ...]) -> int:
    return sum(n for _, n, _ in layout)


@dataclass(frozen=True, eq=False)
class ControllerSpec:
    """What defines the symbolic controller (everything but the runtime parameters).

    ``law``: the position law ``(ubar0, Vbar0)``; ``integral_saturation``: ``Sat_K`` of eq. (6);
    ``form``: how the four derivative directions are taken (see the module docstring);
    ``gradient``: ``grad Vbar0`` from the law's closed form when it has one (``"auto"``, the
    default; it spares the transcendental calls of the overflow-free log cosh's derivative, and a
    test holds it to AD in values and derivatives), always by AD (``"ad"``), or the closed form
    required (``"closed_form"``).
    """

    law: PositionLaw = field(default_factory=SaturatedPD)
    integral_saturation: Saturation = TANH
    form: Form = "quaternion"
    gradient: Literal["auto", "ad", "closed_form"] = "auto"

    @property
    def gradient_used(self) -> Literal["ad", "closed_form"]:
        """The gradient the law is built with: ``"auto"`` resolved for this law."""
        if self.gradient == "auto":
            p0, v0 = ca.SX.sym("p0", 3), ca.SX.sym("v0", 3)
            P = SymbolicParams(ca.SX.sym("params", len(self.param_names)), self.param_names)
            return "closed_form" if self.law.gradients(p0, v0, P) is not None else "ad"
        return self.gradient

    @property
    def param_names(self) -> tuple[str, ...]:
        """Names of the runtime parameter vector: the paper's twelve, then the law's own."""
        return self.law.param_names

    def describe(self) -> str:
        """Readable text of the specification, shown in the generated stamps."""
        grad = "" if self.gradient_used == "ad" else f"gradient={self.gradient_used}; "
        return (
            f"law={self.law.spec()}; integral_saturation={self.integral_saturation.name}; "
            f"form={self.form}; {grad}params={', '.join(self.param_names)}"
        )

    @cached_property
    def identity(self) -> str:
        """What the specification computes: :meth:`describe` plus the canonical IR of
        the position law (with its gradient option) and the integral saturation. Two laws
        that keep the same ``name`` but compute different things differ here."""
        law = self.law.function(self.gradient_used)
        z = ca.SX.sym("z", 3)
        K = ca.SX.sym("K")
        sat = self.integral_saturation
        isat = ca.Function(
            "integral_saturation", [z, K], [sat.sat(z, K), sat.integral(z, K), sat.inverse(z, K)]
        )
        return "\n".join([self.describe(), _ir_text(law), _ir_text(isat)])

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ControllerSpec) and other.identity == self.identity

    def __hash__(self) -> int:
        return hash(self.identity)

    def digest(self) -> str:
        """Short SHA-256 of :attr:`identity` (the hash of the expressions)."""
        return hashlib.sha256(self.identity.encode()).hexdigest()[:16]


def _ir_text(F: ca.Function) -> str:
    """``F``'s canonical IR as text (:func:`hqsym.symbolic.canonical.canonical_text`): what
    ``F`` computes, the same under every CasADi the generator supports (CasADi's own C, or its
    serialisation, differs between versions for the same expressions)."""
    from hqsym.symbolic.canonical import canonical_text  # codegen imports this module

    return canonical_text(F)


def project_box(x: ca.SX, xdot: ca.SX, box: ca.SX) -> ca.SX:
    """``xdot`` with the components that leave the box ``|x_i| <= box`` removed: ``x_i' = 0`` when
    ``|x_i| >= box`` and ``x_i x_i' > 0``; the identity when ``box = 0`` (off).

    Why the certificate survives: ``V`` changes along ``x_i'`` by ``kV0 (Sat_K(z_i) - b_i) z_i'``
    (for ``z``) and ``(b1_i - b_i) b1_i' / kb1`` (for ``b1``). At the boundary both factors have
    the sign of ``x_i`` when ``Sat_K(z_max) > b_max >= |b_i|`` and ``b1_max > b_max``, so the
    dropped term was positive and ``dV/dt <= -kV0 kz W0 - k kq |eps1|^2``, with equality strictly
    inside. The projected field is discontinuous at the boundary; the hybrid basic conditions are
    kept by its Krasovskii regularisation there (component ``i`` in ``[0, 1] x_i'``, convex and
    outer semicontinuous), for which the same inequality holds (docs/equations.md).
    """
    out = []
    for i in range(x.numel()):
        outward = ca.logic_and(ca.logic_and(box > 0, ca.fabs(x[i]) >= box), x[i] * xdot[i] > 0)
        out.append(ca.if_else(outward, 0, xdot[i]))
    return ca.vertcat(*out)


def _split(x: ca.SX, layout: tuple[tuple[str, int, str], ...]) -> dict[str, ca.SX]:
    out, i = {}, 0
    for name, n, _ in layout:
        out[name] = x[i : i + n]
        i += n
    return out


def law_expressions(
    spec: ControllerSpec, ref: ca.SX, meas: ca.SX, state: ca.SX, params: ca.SX
) -> dict[str, ca.SX]:
    """All quantities of the control law as SX expressions of the four (symbolic) inputs.

    ``ref``, ``meas``, ``state``, ``params`` must be purely symbolic SX vectors of sizes 19, 10,
    7 and ``len(spec.param_names)``. Returns a dict with the :data:`LAW_OUTPUTS` and
    :data:`DIAGNOSTIC_OUTPUTS` names and the intermediate ``eps1``, ``R0``, ``Vbar0``, ``W0``,
    ``grad_v0_Vbar0``.
    """
    r = _split(ref, REF_LAYOUT)
    m_ = _split(meas, MEAS_LAYOUT)
    s_ = _split(state, STATE_LAYOUT)
    P = SymbolicParams(params, spec.param_names)
    pd, vd, ad, jd, qd, wd = r["pd"], r["vd"], r["ad"], r["jd"], r["qd"], r["wd"]
    p, v, q = m_["p"], m_["v"], m_["q"]
    z, h, b1 = s_["z"], s_["h"], s_["b1"]
    e3 = ca.DM([0, 0, 1])

    # errors (Section III)
    p0 = p - pd
    v0 = v - vd

    # position law and eq. (6): u0 = ubar0 - Sat_K(z)
    ubar0, Vbar0, grad_v0, W0 = spec.law.function(spec.gradient_used)(p0, v0, params)
    u0 = ubar0 - spec.integral_saturation.sat(z, P.K)
    # eq. (7): mu = u0 - g e3 + ad, T = m |mu|
    mu = u0 - P.g * e3 + ad
    mu_norm = ca.norm_2(mu)
    # eq. (8) in the smooth quaternion form of docs/equations.md: q0 = q_t qd, q_t the smallest
    # rotation taking a = R(qd) e3 to b = -mu/|mu|, q_t = [sqrt((1+c)/2), a x b / sqrt(2(1+c))],
    # c = a.b. Scaled by the positive sqrt(2(1+c)) |mu|, q_t is u_t = [|mu| + a.m, a x m] with
    # m = -mu: a polynomial in mu but for |mu|, so q0 = u/|u| with u = u_t qd, and the
    # derivatives below are taken of u (exact; far fewer divisions than through b and q_t).
    Rd = so3.quat_rot(qd)
    a = Rd[:, 2]
    m_ = -mu
    am = ca.dot(a, m_)
    u_t = ca.vertcat(mu_norm + am, ca.cross(a, m_))
    # ut = u_t/|mu| = [1 + c, a x b]: each component within [-2, 2] (|a| = |b| = 1), |ut|^2 =
    # 2 (1 + c): the same q0, with sizes an interval analysis can bound (hqsym.codegen clamps
    # the components at 4, never active, and returns below |ut|^2 <= U2_MIN)
    r = 1 / mu_norm
    ut = r * u_t
    u = so3.quat_mul(ut, qd)
    u2 = ca.dot(ut, ut)  # = |u|^2 = 2 (1 + c), qd being unit
    q0 = u / ca.sqrt(u2)
    c = am / mu_norm
    R0 = so3.quat_rot(q0)
    T = P.m * mu_norm  # (11a)
    # Lemma 1, z' = kz grad_v0 Vbar0, projected onto the box |z_i| <= z_max (see project_box)
    zdot = project_box(z, P.kz * grad_v0, P.z_max)

    # the vector field along which q0 is differentiated (docs/equations.md); T/m = |mu|
    vdot = -so3.quat_rot(q)[:, 2] * mu_norm + P.g * e3 + b1
    qd_dot = so3.quat_mul(qd, so3.nu(wd)) / 2
    x = ca.vertcat(qd, pd, vd, ad, p, v, z)
    xdot = ca.vertcat(qd_dot, vd, ad, jd, v, vdot, zdot)
    iv = 4 + 3 + 3 + 3 + 3  # offset of v inside x
    seeds = ca.SX.zeros(x.numel(), 4)
    seeds[:, 0] = xdot
    for j in range(3):
        seeds[iv + j, 1 + j] = 1
    # D_v0 R(q0) in both forms: d/dv0 = d/dv at fixed vd
    DvR = ca.jtimes(so3.vec(R0), x, seeds[:, 1:])  # 9x3, three forward directions
    if spec.form == "rotation":
        dR = ca.jtimes(so3.vec(R0), x, seeds[:, 0])  # D_t vec R(q0), one forward direction
        G0 = so3.Gamma(R0)
        omega01 = -0.5 * R0.T @ G0.T @ dR  # Section V, below (9)

        # b1' = 1/2 kb1 k h D_v0(R(q0))^T Gamma(R(q0)) eps1  (10a, docs/equations.md)
        def b1dot_core(v: ca.SX) -> ca.SX:
            out: ca.SX = 0.5 * DvR.T @ (G0 @ v)
            return out
    else:
        # q0 = q_t qd with q_t = u_t/|u_t|: q0^-1 dq0 = qd^-1 (q_t^-1 dq_t) qd + qd^-1 dqd, so
        # vec(q0^-1 dq0) = R(qd)^T vec(conj(u_t) du_t)/|u_t|^2 + wd/2 along the flow (dqd =
        # qd nu(wd)/2) and without the wd term along v0 (the d|u_t| term is scalar)
        du_t = ca.jtimes(u_t, x, seeds)  # 4x4: [d/dt, d/dv0_x, d/dv0_y, d/dv0_z]
        # with ut = u_t/|mu|: 2 vec(conj(u_t) du_t)/|u_t|^2 = (2/(|mu| u2)) vec(conj(ut) du_t)
        uc = so3.quat_inv(ut)  # the conjugate (quat_inv conjugates)
        two_over_u2 = 2 * r / u2
        tilt = [two_over_u2 * so3.quat_mul(uc, du_t[:, j])[1:] for j in range(4)]
        omega01 = Rd.T @ tilt[0] + wd
        # J = 2 vec(q0^-1 dq0/dv0) = R(qd)^T Tv with Tv the three tilt rates
        Tv = ca.horzcat(*tilt[1:])

        # Gamma(R0)^T D_v0 R(q0) = -2 R0 J, hence 1/2 D_v0R^T Gamma(R0) = -J^T R0^T
        # = -Tv^T R(qd) R0^T: matrix-vector products only, J itself is never formed
        def b1dot_core(v: ca.SX) -> ca.SX:
            out: ca.SX = -(Tv.T @ (Rd @ (R0.T @ v)))
            return out

    # q1 = q q0^-1 = [eta1, eps1]
    q1 = so3.quat_mul(q, so3.quat_inv(q0))
    eta1, eps1 = q1[0], q1[1:]
    # omega1* = (2 kz kV0 / (k h)) (eta1 S(mu) - S(mu) S(eps1)) grad_v0 Vbar0 = h w1 (1/h = h)
    # (eta1 S(mu) - S(mu) S(eps1)) g = eta1 mu x g - mu x (eps1 x g): cross products only
    w1 = (2 * P.kz * P.kV0 / P.k) * (
        eta1 * ca.cross(mu, grad_v0) - ca.cross(mu, ca.cross(eps1, grad_v0))
    )
    omega1_star = h * w1
    # (11b): omega = omega01 + R(q0)^T (-omega1* - kq h eps1) = omega01 + h omega_h: the law is
    # affine in h and nothing else depends on it, so a jump tick needs no second evaluation
    omega_h = -(R0.T @ (w1 + P.kq * eps1))
    omega_a = omega01
    omega = omega_a + h * omega_h
    # (10a) = h b1dot_h, projected onto |b1_i| <= b1_max after h is chosen
    b1dot_h = P.kb1 * P.k * b1dot_core(eps1)
    b1dot = project_box(b1, h * b1dot_h, P.b1_max)

    return {
        "T": T,
        "omega": omega,
        "zdot": zdot,
        "b1dot": b1dot,
        "eta1": eta1,
        "q0": q0,
        "mu": mu,
        "omega01": omega01,
        "DvR": DvR,
        "omega1_star": omega1_star,
        "omega_a": omega_a,
        "omega_h": omega_h,
        "b1dot_h": b1dot_h,
        "mu_norm": mu_norm,
        "one_plus_c": 1 + c,
        "u2": u2,
        "ut": ut,
        "eps1": eps1,
        "R0": R0,
        "Vbar0": Vbar0,
        "W0": W0,
        "grad_v0_Vbar0": grad_v0,
    }


@dataclass(frozen=True)
class ControllerFunctions:
    """The named CasADi functions of one :class:`ControllerSpec` (all SX, all four inputs).

    * ``law``: ``(ref, meas, state, params) -> (T, omega, zdot, b1dot, eta1)`` (the control path)
    * ``diagnostics``: ``-> (q0, mu, omega01, DvR, omega1_star, mu_norm, one_plus_c)``
    * ``full``: both output lists, in that order
    * ``control_law``: :data:`RUNTIME_LAW_OUTPUTS`, the law split into its ``h``-free part and
      its ``h`` part, plus the guards ``mu_norm`` and ``one_plus_c`` (what the C runtime evaluates,
      once per tick: it rejects a step whose guards show the singular set)
    * ``jump_test``: ``-> h_eta1`` and ``jump`` (1 when ``h eta1 <= -delta``, (10d))
    * ``flow_set`` / ``jump_set``: indicator of (10b) / (10d)
    * ``jump_map``: ``(state) -> state`` with ``h <- -h`` (10c)
    * ``lyapunov``: ``(ref, meas, state, params, b) -> V`` of docs/equations.md (``b``: true bias)
    * ``singular_quantities``: ``-> (mu_norm, u2, ut, q0)`` (:data:`SINGULAR_QUANTITIES`)
    """

    spec: ControllerSpec
    law: ca.Function
    diagnostics: ca.Function
    full: ca.Function
    control_law: ca.Function
    jump_test: ca.Function
    flow_set: ca.Function
    jump_set: ca.Function
    jump_map: ca.Function
    lyapunov: ca.Function
    singular_quantities: ca.Function


def _inputs(n_params: int = len(PARAM_NAMES)) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    return (
        ca.SX.sym("ref", _sizes(REF_LAYOUT)),
        ca.SX.sym("meas", _sizes(MEAS_LAYOUT)),
        ca.SX.sym("state", _sizes(STATE_LAYOUT)),
        ca.SX.sym("params", n_params),
    )


IN_NAMES = ["ref", "meas", "state", "params"]


@lru_cache(maxsize=16)
def build_controller(spec: ControllerSpec | None = None) -> ControllerFunctions:
    """Build (and cache) every CasADi function of the controller for ``spec``."""
    spec = spec if spec is not None else ControllerSpec()
    ref, meas, state, params = _inputs(len(spec.param_names))
    ins = [ref, meas, state, params]
    e = law_expressions(spec, ref, meas, state, params)
    law_names = [n for n, _, _ in LAW_OUTPUTS]
    diag_names = [n for n, _, _ in DIAGNOSTIC_OUTPUTS]

    def function(name: str, outs: list[str]) -> ca.Function:
        # common-subexpression elimination merges nodes that AD and the law build twice
        # (e.g. Sat_L(s) in ubar0 and in grad Vbar0): the same values, fewer operations
        return ca.Function(name, ins, ca.cse([e[n] for n in outs]), IN_NAMES, outs)

    law = function("hqsym_law", law_names)
    diagnostics = function("hqsym_diagnostics", diag_names)
    full = function("hqsym_law_full", law_names + diag_names)
    control_law = function("hqsym_control_law", [n for n, _, _ in RUNTIME_LAW_OUTPUTS])
    P = SymbolicParams(params, spec.param_names)
    h = state[3]
    h_eta1 = h * e["eta1"]
    jump_test = ca.Function(
        "hqsym_jump_test",
        ins,
        [h_eta1, h_eta1 <= -P.delta],
        IN_NAMES,
        ["h_eta1", "jump"],
    )
    flow_set = ca.Function("hqsym_flow_set", ins, [h_eta1 >= -P.delta], IN_NAMES, ["in_C"])
    jump_set = ca.Function("hqsym_jump_set", ins, [h_eta1 <= -P.delta], IN_NAMES, ["in_D"])
    jumped = ca.vertcat(state[0:3], -state[3], state[4:7])
    jump_map = ca.Function("hqsym_jump_map", [state], [jumped], ["state"], ["state_plus"])

    # closed-loop Lyapunov function (docs/equations.md), b the true constant disturbance
    b = ca.SX.sym("b", 3)
    sat = spec.integral_saturation
    z, b1 = state[0:3], state[4:7]
    zb = sat.inverse(b, P.K)
    integral = ca.sum1(sat.integral(z, P.K) - sat.integral(zb, P.K) - b * (z - zb))
    b_err = b1 - b
    V = (
        P.kV0 * (P.kz * e["Vbar0"] + integral)
        + 2 * P.k * (1 - h_eta1)
        + ca.dot(b_err, b_err) / (2 * P.kb1)
    )
    lyapunov = ca.Function("hqsym_lyapunov", [*ins, b], [V], [*IN_NAMES, "b"], ["V"])
    singular_quantities = function("hqsym_singular_quantities", list(SINGULAR_QUANTITIES))
    return ControllerFunctions(
        spec, law, diagnostics, full, control_law, jump_test, flow_set, jump_set, jump_map,
        lyapunov, singular_quantities,
    )  # fmt: skip

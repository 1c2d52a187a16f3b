"""A user's design whose law divides in a shape the paper's law does not have.

The velocity gain of a saturated PD is scheduled by the approach margin

    d(p0, v0) = 1 + |p0|^2 / r^2 - |v0|^2 / w^2        (r [m], w [m/s]: design parameters)

    s = kp p0 + kv v0 / d,   ubar0 = -L tanh(s / L)

so the damping grows as the vehicle closes in fast. ``d`` takes either sign and is 0 on the
hypersurface ``|v0|^2 / w^2 = 1 + |p0|^2 / r^2`` (too fast for the distance left), which the
runtime's accepted inputs reach. The paper's law has no such division; the guard pass
(``hqsym.codegen.passes.guards``) derives a guard ``|d| > 1e-4`` from the graph, and there every
entry of the law, the jump test and the diagnostics returns its singular result (every output 0),
which the runtime rejects with ``HQSYM_ERR_SINGULAR`` (tests/test_runtime_any_design.py).

This law is an example for the guard pass, not a recommended controller: ``Vbar0`` is the
saturated PD's and Assumption 2 does not hold for the scheduled gain (``hqsym verify`` fails its
``w0_nonnegative`` row, so ``generate`` refuses it without ``--no-verify``):

    hqsym generate --design examples/designs/approach_pd.py --out approach_controller --no-verify
"""

import math

import casadi as ca

from hqsym.controller import ControllerSpec
from hqsym.design import Design
from hqsym.params import Parameter
from hqsym.position_law import PositionLaw, log_cosh


class ApproachPD(PositionLaw):
    """Saturated PD whose velocity gain is divided by the approach margin ``d(p0, v0)``."""

    name = "approach_pd"
    parameters = (
        Parameter("r_app", default=1.0, lower=0.1, upper=100.0, unit="m",
                  doc="distance scale of the approach margin"),
        Parameter("w_app", default=2.0, lower=0.1, upper=100.0, unit="m/s",
                  doc="speed scale of the approach margin"),
    )  # fmt: skip

    def margin(self, p0, v0, P):
        """``d = 1 + |p0|^2 / r^2 - |v0|^2 / w^2`` (0 on the singular set)."""
        return 1 + ca.dot(p0, p0) / P.r_app**2 - ca.dot(v0, v0) / P.w_app**2

    def _s(self, p0, v0, P):
        return P.kp * p0 + P.kv * v0 / self.margin(p0, v0, P)

    def ubar0(self, p0, v0, P):
        return -P.L * ca.tanh(self._s(p0, v0, P) / P.L)

    def Vbar0(self, p0, v0, P):
        s = P.kp * p0 + P.kv * v0
        return ca.sum1(P.L**2 * log_cosh(s / P.L)) + P.kp / 2 * ca.dot(v0, v0)

    def ubar0_sup(self, P):
        return math.sqrt(3.0) * P.L  # |L tanh(.)| < L on each axis


DESIGN = Design(spec=ControllerSpec(law=ApproachPD()), prefix="approach")

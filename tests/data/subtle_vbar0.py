"""A subtly wrong design (a test fixture for verify's search): Vbar0 has kv/2 |v0|^2 where the
saturated PD needs kp/2 |v0|^2. Then W0 = kv |sigma|^2 + (kv - kp) sigma . v0, which is negative
only where v0 points against sigma with |v0| > kv |sigma| / (kv - kp) (about 2.5 |sigma| at the
paper's gains): a thin part of the state space that sampling alone misses at small -n."""

import casadi as ca

from hqsym.controller import ControllerSpec
from hqsym.design import Design
from hqsym.position_law import SaturatedPD, log_cosh


class SubtlyWrongPD(SaturatedPD):
    name = "subtly_wrong_pd"

    def Vbar0(self, p0, v0, P):
        s = P.kp * p0 + P.kv * v0
        return ca.sum1(P.L**2 * log_cosh(s / P.L)) + P.kv / 2 * ca.dot(v0, v0)  # kv: wrong

    def gradients(self, p0, v0, P):
        return None  # AD of the (wrong) Vbar0, not the closed form of the right one


DESIGN = Design(spec=ControllerSpec(law=SubtlyWrongPD()), prefix="subtle")

"""A user's own design: a saturated PD whose saturation blends tanh with the algebraic one.

    sigma(x) = L [(1 - blend) tanh(x / L) + blend (x / L) / sqrt(1 + (x / L)^2)]

is odd, increasing and bounded by L for every blend in [0, 1], so with s = kp p0 + kv v0 the pair

    ubar0 = -sigma(s),   Vbar0 = sum_i int_0^{s_i} sigma + (kp / 2) |v0|^2

satisfies Assumption 2 (W0 = kv |sigma(s)|^2 >= 0). ``blend`` is a parameter of the design's own:
it extends the runtime parameter vector, the C struct (``blend_params_t.blend``) and the TOML
schema, and is retuned at run time like the paper's gains.

    hqsym generate --design examples/designs/blended_pd.py --out my_controller
    cmake -S c_runtime -B build-blend -DHQSYM_GENERATED_DIR=my_controller
    cmake --build build-blend
    hqsym verify --design examples/designs/blended_pd.py
"""

import math

import casadi as ca

from hqsym.controller import ControllerSpec
from hqsym.design import Design
from hqsym.params import Parameter
from hqsym.position_law import PositionLaw, log_cosh


class BlendedPD(PositionLaw):
    """Saturated PD with a tanh/algebraic blend of saturations."""

    name = "blended_pd"
    parameters = (
        Parameter("blend", default=0.5, lower=0.0, upper=1.0, unit="-",
                  doc="weight of the algebraic saturation in the blend"),
    )  # fmt: skip

    def _s(self, p0, v0, P):
        return P.kp * p0 + P.kv * v0

    def _sigma(self, x, P):
        y = x / P.L
        return P.L * ((1 - P.blend) * ca.tanh(y) + P.blend * y / ca.sqrt(1 + y**2))

    def ubar0(self, p0, v0, P):
        return -self._sigma(self._s(p0, v0, P), P)

    def Vbar0(self, p0, v0, P):
        y = self._s(p0, v0, P) / P.L
        integral = P.L**2 * ((1 - P.blend) * log_cosh(y) + P.blend * (ca.sqrt(1 + y**2) - 1))
        return ca.sum1(integral) + P.kp / 2 * ca.dot(v0, v0)

    def ubar0_sup(self, P):
        return math.sqrt(3.0) * P.L  # |sigma_i| < L on each axis


DESIGN = Design(spec=ControllerSpec(law=BlendedPD()), prefix="blend", defaults={"kp": 2.5})

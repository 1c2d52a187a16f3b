"""The CasADi law against the independent numpy implementation (issue 2, test 3)."""

from __future__ import annotations

import numpy as np

from hqsym.controller import ControllerSpec
from hqsym.params import Params
from tests import numpy_reference as npref
from tests.conftest import edge_law_inputs, random_law_inputs
from tests.helpers import law_rows, normwise_rel

# Both sides are exact to rounding: the complex step has no truncation or cancellation error and
# CasADi's AD is exact, so the difference is a few hundred ulps of accumulated rounding at most.
TOL = 1e-9
LAW = ("T", "omega", "zdot", "b1dot", "eta1")


def _near_jump_threshold(rng: np.random.Generator, params: Params):
    """Inputs with h eta1 at and around -delta, built from the numpy q0."""
    refs, meas, states = random_law_inputs(rng, 40)
    for i in range(len(refs)):
        r, m, s = refs[i], meas[i], states[i]
        q0, _ = npref.q0_of(
            r[12:16], m[0:3] - r[0:3], m[3:6] - r[3:6], s[0:3], r[6:9], params.as_dict()
        )
        target = -params.delta + [-1e-9, 0.0, 1e-9, -0.1, 0.1][i % 5]
        eta1 = s[3] * target  # h eta1 = target
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        q1 = np.r_[eta1, np.sqrt(1 - eta1**2) * axis]
        meas[i, 6:10] = npref.qmul(q1, q0)
    return refs, meas, states


def test_casadi_law_equals_numpy_reference(rng: np.random.Generator, params: Params) -> None:
    sets = [random_law_inputs(rng, 1200), edge_law_inputs(), _near_jump_threshold(rng, params)]
    refs = np.vstack([s[0] for s in sets])
    meas = np.vstack([s[1] for s in sets])
    states = np.vstack([s[2] for s in sets])
    assert len(refs) >= 1000
    for spec in (ControllerSpec(), ControllerSpec(form="rotation")):
        res = law_rows(refs, meas, states, params, spec)
        worst = {"law": 0.0, "omega01": 0.0, "DvR": 0.0, "q0": 0.0}
        P = params.as_dict()
        for i in range(len(refs)):
            ref_out = npref.law(refs[i], meas[i], states[i], P)
            mine = np.concatenate([res[n][i] for n in LAW])
            theirs = np.concatenate([ref_out[n] for n in LAW])
            worst["law"] = max(worst["law"], normwise_rel(mine, theirs))
            for n in ("omega01", "DvR", "q0"):
                # relative to 1 + |value|: in saturation DvR ~ tanh'(s) underflows towards 0 and
                # CasADi's d tanh = 1 - tanh^2 is only accurate to ~1e-16 absolute there
                err = np.linalg.norm(res[n][i] - ref_out[n]) / (1 + np.linalg.norm(ref_out[n]))
                worst[n] = max(worst[n], float(err))
        for name, err in worst.items():
            assert err <= TOL, (spec.form, name, err)

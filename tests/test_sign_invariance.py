"""Sign invariance of the law under quaternion sign flips (issue 2, test 6)."""

from __future__ import annotations

import numpy as np

from hqsym import so3
from hqsym.params import Params
from tests.conftest import random_law_inputs
from tests.helpers import law_rows

OUT = ("T", "omega", "zdot", "b1dot", "eta1")


def test_flipping_q_and_qd_together_changes_nothing(
    rng: np.random.Generator, params: Params
) -> None:
    refs, meas, states = random_law_inputs(rng, 500)
    base = law_rows(refs, meas, states, params)
    r2, m2 = refs.copy(), meas.copy()
    r2[:, 12:16] *= -1
    m2[:, 6:10] *= -1
    flipped = law_rows(r2, m2, states, params)
    for n in OUT:  # q1 = q q0^-1 is invariant: both factors flip
        np.testing.assert_allclose(flipped[n], base[n], rtol=0, atol=1e-14, err_msg=n)


def test_lifting_undoes_random_sign_flips(rng: np.random.Generator, params: Params) -> None:
    """A sensor returns q and qd with arbitrary signs; lifting against the previous sample
    restores the continuous quaternions, so T and omega equal those of the unflipped inputs."""
    refs, meas, states = random_law_inputs(rng, 400)
    base = law_rows(refs, meas, states, params)
    r2, m2 = refs.copy(), meas.copy()
    flips_q = rng.choice([-1.0, 1.0], size=len(refs))
    flips_qd = rng.choice([-1.0, 1.0], size=len(refs))
    assert 0 < flips_q.sum() + len(refs) < 2 * len(refs)
    for i in range(len(refs)):
        # previous samples: the true quaternions rotated slightly (a continuous stream)
        small = so3.quat_from_axis_angle(np.array([0.0, 0.6, 0.8]), 0.02)
        q_prev = so3.quat_mul(small, meas[i, 6:10])
        qd_prev = so3.quat_mul(small, refs[i, 12:16])
        m2[i, 6:10] = so3.lift(flips_q[i] * meas[i, 6:10], q_prev)
        r2[i, 12:16] = so3.lift(flips_qd[i] * refs[i, 12:16], qd_prev)
    np.testing.assert_array_equal(m2[:, 6:10], meas[:, 6:10])
    np.testing.assert_array_equal(r2[:, 12:16], refs[:, 12:16])
    lifted = law_rows(r2, m2, states, params)
    for n in OUT:
        np.testing.assert_array_equal(lifted[n], base[n], err_msg=n)


def test_without_lifting_a_flip_of_q_alone_changes_the_attitude_term(
    rng: np.random.Generator, params: Params
) -> None:
    """Why lifting matters: flipping q alone negates eta1, i.e. moves to the other side of the
    hybrid switch (the rotation command changes, the thrust does not)."""
    refs, meas, states = random_law_inputs(rng, 200)
    base = law_rows(refs, meas, states, params)
    m2 = meas.copy()
    m2[:, 6:10] *= -1
    flipped = law_rows(refs, m2, states, params)
    np.testing.assert_allclose(flipped["eta1"], -base["eta1"], atol=1e-15)
    np.testing.assert_allclose(flipped["T"], base["T"], atol=0)
    assert np.max(np.abs(flipped["omega"] - base["omega"])) > 0.1

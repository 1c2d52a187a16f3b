"""Numeric wrappers around the CasADi controller used by several tests."""

from __future__ import annotations

import numpy as np

from hqsym.controller import ControllerSpec, build_controller
from hqsym.evaluate import evaluate_mapped
from hqsym.params import Params


def law_rows(
    ref: np.ndarray,
    meas: np.ndarray,
    state: np.ndarray,
    params: Params,
    spec: ControllerSpec | None = None,
) -> dict[str, np.ndarray]:
    """Evaluate the full law (outputs and diagnostics) on rows, without the eval-time checks."""
    F = build_controller(spec).full
    return evaluate_mapped(
        F, np.atleast_2d(ref), np.atleast_2d(meas), np.atleast_2d(state), params.to_vector()
    )


def law_one(
    ref: np.ndarray,
    meas: np.ndarray,
    state: np.ndarray,
    params: Params,
    spec: ControllerSpec | None = None,
) -> dict[str, np.ndarray]:
    """Evaluate the full law on one input; values as flat arrays (DvR as a 9x3 matrix)."""
    res = {n: v[0] for n, v in law_rows(ref, meas, state, params, spec).items()}
    res["DvR"] = res["DvR"].reshape(3, 9).T
    return res


def normwise_rel(a: np.ndarray, b: np.ndarray) -> float:
    """||a - b|| / ||b|| (0 when both are zero)."""
    nb = float(np.linalg.norm(b))
    d = float(np.linalg.norm(np.asarray(a) - np.asarray(b)))
    return d / nb if nb > 0 else d

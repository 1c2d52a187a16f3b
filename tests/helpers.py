"""Numeric wrappers around the CasADi controller used by several tests."""

from __future__ import annotations

import numpy as np
import pytest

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


def one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], *words: str) -> str:
    """Run the CLI in-process: exit status 2, exactly one stderr line (no traceback) holding each
    of ``words``; returns that line."""
    from hqsym.cli import main

    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors exit through SystemExit
        rc = int(exc.code or 0)
    err = capsys.readouterr().err
    assert rc == 2, (argv, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]

"""The flat law's early returns on the singular set (hqsym/codegen: ``_singular_guards``, the
proof's lever S, docs/runtime.md) change no status of update: near free fall (``|mu|`` about
``HQSYM_MU_MIN``) and near thrust reversal (``1 + c`` from 1e-9 to 1e-2), the compiled update's
status is the one its rules give on the law's own values (the evaluation entry, which has no
early return), in double and float32; and the guards use the runtime's thresholds."""

from __future__ import annotations

import re

import numpy as np
import pytest

from hqsym.bindings import step
from hqsym.bindings.runtime import CController, design_dir, law_eval
from hqsym.bindings.step import Status
from hqsym.codegen import MU_MIN_LITERAL, U2_MIN
from hqsym.designs.design import default_design

HOVER_MEAS = np.r_[np.zeros(6), 1.0, 0, 0, 0]


def _setpoints(g: float) -> np.ndarray:
    """At hover (p = pd, v = vd, qd = q = 1, z = 0: mu = ad - g e3), ad near free fall and near
    thrust reversal: 1 + c = 1 - s / sqrt(s^2 + e^2) for ad = (e, 0, g + s)."""
    rows = []
    for r in np.geomspace(1e-5, 1e-1, 41):  # |mu| around MU_MIN = 1e-3, both sides
        for direction in ((0, 0, 1), (0, 0, -1), (1, 0, 0), (0.6, 0.8, 0)):
            ad = np.r_[0, 0, g] + r * np.asarray(direction, float)
            rows.append(ad)
    for s in (2e-3, 0.1, 3.0, 50.0, 900.0):  # thrust reversal: mu along +e3
        for opc in np.geomspace(1e-9, 1e-2, 57):
            e = s * np.sqrt(opc * (2 - opc)) / (1 - opc)
            rows.append(np.r_[e, 0, g + s])
    out = np.zeros((len(rows), 19))
    out[:, 6:9] = rows
    out[:, 12] = 1.0
    return out


@pytest.mark.parametrize("variant", ["double", "float32"])
def test_update_status_is_the_rules_on_the_laws_values(variant: str) -> None:
    d = default_design()
    params = d.default_params()
    sps = _setpoints(params.g)
    n = len(sps)
    meas = np.tile(HOVER_MEAS, (n, 1))
    state = np.zeros((n, 7))
    state[:, 3] = 1.0  # h
    law = law_eval(sps, meas, state, params, variant, d, diagnostics=False)  # type: ignore[arg-type]
    mu, opc = law["mu_norm"][:, 0], law["one_plus_c"][:, 0]
    real = np.float32 if variant == "float32" else np.float64  # the runtime's (real) thresholds
    mu_min, opc_min = float(real(step.MU_MIN)), float(real(step.ONE_PLUS_C_MIN))
    seen = set()
    for i in range(n):
        ok = mu[i] > mu_min and opc[i] > opc_min
        expected = Status.OK if ok else Status.ERR_SINGULAR
        got = CController(params, variant=variant).update(sps[i], HOVER_MEAS, 0.002).status  # type: ignore[arg-type]
        assert got == expected, (i, sps[i, 6:9], mu[i], opc[i], got)
        seen.add(expected)
    assert seen == {Status.OK, Status.ERR_SINGULAR}


def test_the_guards_use_the_runtimes_thresholds() -> None:
    header = (design_dir() / "hqsym_runtime.h").read_text()
    m = re.search(r"#define HQSYM_MU_MIN (\S+)", header)
    assert m and MU_MIN_LITERAL is not None and MU_MIN_LITERAL.group(1) == m.group(1)
    assert float(m.group(1)) == step.MU_MIN
    # |u_t|^2 <= U2_MIN with |mu| > MU_MIN bounds 1 + c by U2_MIN / (2 MU_MIN^2), far below the
    # runtime's ONE_PLUS_C_MIN (the rounding of 1 + c is below 1e-6 in float32)
    assert float(U2_MIN) / (2 * step.MU_MIN**2) + 1e-6 < step.ONE_PLUS_C_MIN
    for name in ("hqsym_control_law.c", "hqsym_control_law_f32.c"):
        text = (design_dir() / name).read_text()
        flat = text[text.index("_flat_body(") :]
        assert len(re.findall(r"return hq_singular\(out\);", flat)) == 2, name
        assert "hq_singular" not in text[: text.index("static int hq_singular")], name

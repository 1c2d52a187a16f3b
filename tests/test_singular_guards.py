"""The flat law's early returns on the singular set (hqsym.codegen.passes.guards, the proof's
lever S, docs/runtime.md) change no status of update: near free fall (``|mu|`` about
``HQSYM_MU_MIN``) and near thrust reversal (``1 + c`` from 1e-9 to 1e-2), the compiled update's
status is the one its rules give on the law's own values (the evaluation entry, which has no early
return), in double and float32; and the guards use the runtime's thresholds. The clamps of
``u_t/|mu|`` (lever C) and of ``q0`` (lever U) are never active, and the generated jump test is the
symbolic one off the singular set and "no jump" on it."""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np
import pytest

from hqsym.bindings import step
from hqsym.bindings.runtime import CController, design_dir, law_eval
from hqsym.bindings.step import Status
from hqsym.codegen import MU_MIN_LITERAL, U2_MIN
from hqsym.designs.design import default_design
from tests.conftest import edge_law_inputs, random_law_inputs
from tests.helpers import compile_shared, run_law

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
    # |u_t/|mu||^2 = 2 (1 + c) <= U2_MIN bounds 1 + c by U2_MIN / 2, far below the runtime's
    # ONE_PLUS_C_MIN (the rounding of either side is below 1e-6 in float32)
    assert float(U2_MIN) / 2 + 1e-6 < step.ONE_PLUS_C_MIN
    for name in ("hqsym_control_law.c", "hqsym_control_law_f32.c"):
        text = (design_dir() / name).read_text()
        flat = text[text.index("_flat_body(") :]
        assert len(re.findall(r"return hq_singular\(out\);", flat)) == 2, name
        assert "hq_singular" not in text[: text.index("static int hq_singular")], name


# ---- the clamps of u_t/|mu| (lever C) and the jump test's singular set ----

_CLAMP = re.compile(
    r"  if \((a\d+) > ([24]\.f?)\) \{ /\* never[^\n]*\n    \1 = \2;\n  \}\n"
    r"  if \(\1 < -\2\) \{\n    \1 = -\2;\n  \}\n"
)
"""A clamp of the flat law: of u_t/|mu| at 4 (UT_BOUND), of q0 at 2 (Q0_BOUND)."""


def _rows(rng: np.random.Generator, params) -> tuple[np.ndarray, ...]:
    """Random and edge inputs (exact hover alignment, c = 1, upside down, h eta1 near -delta),
    free fall and thrust reversal on both sides of the guards."""
    r1, m1, s1 = random_law_inputs(rng, 3000)
    r2, m2, s2 = edge_law_inputs()
    sps = _setpoints(params.g)
    r3, m3 = sps, np.tile(HOVER_MEAS, (len(sps), 1))
    s3 = np.zeros((len(sps), 7))
    s3[:, 3] = 1.0
    refs, meas, states = np.vstack([r1, r2, r3]), np.vstack([m1, m2, m3]), np.vstack([s1, s2, s3])
    return refs, meas, states, np.tile(params.to_vector(), (len(refs), 1))


@pytest.mark.parametrize("real", ["double", "float"])
def test_the_clamps_are_never_active(tmp_path: Path, rng: np.random.Generator, real: str) -> None:
    """The clamps of u_t/|mu| at +-4 (each component is within [-2, 2] on unit quaternions) and
    of q0 at +-2 (a unit quaternion): update's law with them is bit for bit the law without
    them, on random inputs, the edge cases (c = 1 exactly: u_t/|mu| = [2, 0, 0, 0]) and both
    sides of the singular guards."""
    sfx = "_f32" if real == "float" else ""
    text = (design_dir() / f"hqsym_control_law{sfx}.c").read_text()
    stripped, n = _CLAMP.subn("", text)
    assert n == 8 and "{ /* never" not in stripped  # (hq_tanh's own clamps are another form)
    assert len(re.findall(r"> 2\.f?\) \{ /\* never", text)) == 4
    rows = _rows(rng, default_design().default_params())
    a = run_law(compile_shared(tmp_path, "with", text), real, "flat", rows)
    b = run_law(compile_shared(tmp_path, "without", stripped), real, "flat", rows)
    assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("real", ["double", "float"])
def test_jump_test_is_the_symbolic_one_and_no_jump_on_the_singular_set(
    tmp_path: Path, rng: np.random.Generator, real: str
) -> None:
    """The generated jump test equals CasADi's (double: 1e-14, float32: the law's 1e-5 bound
    on h eta1; the same decision wherever h eta1 is not within that bound of -delta); on the
    singular set (|mu| <= HQSYM_MU_MIN or 2 (1 + c) <= U2_MIN, where update rejects the step)
    it returns 1 with h eta1 = 0 and no jump, and 0 everywhere else."""
    from hqsym.bindings.evaluate import evaluate_mapped
    from hqsym.symbolic.controller import build_controller

    sfx = "_f32" if real == "float" else ""
    ctype, dtype = (ctypes.c_float, np.float32) if real == "float" else (ctypes.c_double, float)
    lib = compile_shared(tmp_path, "jump", (design_dir() / f"hqsym_jump_test{sfx}.c").read_text())
    params = default_design().default_params()
    rows = _rows(rng, params)
    P = ctypes.POINTER(ctype)
    fn = getattr(lib, f"hqsym_jump_test{sfx}")
    got = np.zeros((len(rows[0]), 2), dtype=dtype)
    rc = np.zeros(len(rows[0]), dtype=int)
    for i in range(len(rows[0])):
        args = [np.ascontiguousarray(x[i], dtype=dtype) for x in rows]
        res = (P * 2)(*[ctypes.cast(got[i].ctypes.data + got.itemsize * k, P) for k in (0, 1)])
        rc[i] = fn((P * 4)(*[a.ctypes.data_as(P) for a in args]), res)
    diag = law_eval(rows[0], rows[1], rows[2], params, "double", default_design())
    mu, opc = diag["mu_norm"][:, 0], diag["one_plus_c"][:, 0]
    with np.errstate(all="ignore"):
        sym = evaluate_mapped(build_controller().jump_test, rows[0], rows[1], rows[2],
                              params.to_vector())  # fmt: skip
    # classified on the double values, 10 % from either threshold (float32's 2 (1 + c) is within
    # about 1e-6 of the double one there: 1 % of U2_MIN)
    singular = (mu <= 0.9 * step.MU_MIN) | (2 * opc <= 0.9 * float(U2_MIN))
    regular = (mu > 1.1 * step.MU_MIN) & (2 * opc > 1.1 * float(U2_MIN))
    assert singular.sum() > 50 and regular.sum() > 3000
    assert np.all(rc[singular] == 1) and np.all(got[singular] == 0)
    assert np.all(rc[regular] == 0)
    tol = 1e-14 if real == "double" else 1e-5
    h_eta1 = sym["h_eta1"][regular, 0]
    assert np.max(np.abs(got[regular, 0] - h_eta1)) <= tol
    clear = np.abs(h_eta1 + params.delta) > tol
    assert np.array_equal(got[regular, 1][clear], sym["jump"][regular, 0][clear])
    # and the guards are implied by the runtime's rejection: update rejects every singular row
    for i in np.flatnonzero(singular)[:200]:
        out = CController(params, variant="float32" if real == "float" else "double").update(
            rows[0][i], rows[1][i], 0.002)  # fmt: skip
        assert out.status == Status.ERR_SINGULAR, i

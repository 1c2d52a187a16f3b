"""The canonical IR, and the C printed from it, are the same under every recorded CasADi.

``tests/data/ir_versions.json`` (written by ``python -m tests.ir_versions`` under each CasADi
of pyproject.toml's range: 3.6.0 and 3.8.2) keeps per design and function the canonical IR's
fingerprint, its operation counts and the sha256 of each generated ``.c`` file. This CasADi's
snapshot must be its record; and any two versions' records must be identical for every function
of the paper's design, examples/designs/blended_pd.py and lean_embedded.toml but ``plant_step``.

``plant_step`` is another graph, not another spelling: CasADi 3.8 simplifies the RK4 step of the
quaternion to ``2*(-(A/2)) - B/2`` where 3.6 builds ``B/2 + A`` (two ``neg``, two ``twice``, one
``sub`` more, one ``add`` less). Equal in the reals, and in floating point except where ``A/2``
rounds (a subnormal ``A``): no exact rewrite maps one onto the other, so a canonical form that
keeps every value bit for bit cannot unify them.
"""

from __future__ import annotations

import itertools
import json

import casadi as ca
import numpy as np
import pytest

from tests.ir_versions import RECORD, snapshot

RECORDED = json.loads(RECORD.read_text())
DIFFERENT_GRAPH = "plant_step"


def test_this_casadi_gives_its_record() -> None:
    version = str(ca.__version__)
    if version not in RECORDED:
        pytest.skip(f"CasADi {version} has no record (python -m tests.ir_versions)")
    assert snapshot() == RECORDED[version]


def test_every_version_gives_the_same_ir_and_c_but_plant_step() -> None:
    assert {"3.6.0", "3.8.2"} <= set(RECORDED)
    for a, b in itertools.combinations(sorted(RECORDED), 2):
        assert RECORDED[a].keys() == RECORDED[b].keys()
        for key, ra in RECORDED[a].items():
            rb = RECORDED[b][key]
            if key.endswith("/" + DIFFERENT_GRAPH):
                assert ra["ir"] != rb["ir"] and ra["c"] != rb["c"], (a, b, key)
            else:
                assert ra == rb, (a, b, key)


def test_plant_steps_difference_is_the_documented_one() -> None:
    old, new = RECORDED["3.6.0"], RECORDED["3.8.2"]
    for key in old:
        if key.endswith("/" + DIFFERENT_GRAPH):
            a, b = old[key]["operations"], new[key]["operations"]
            delta = {op: b.get(op, 0) - a.get(op, 0) for op in set(a) | set(b)}
            assert {op: n for op, n in delta.items() if n} == {"neg": 2, "twice": 2, "sub": 1,
                                                               "add": -1}, key  # fmt: skip


def test_no_exact_rewrite_unifies_them() -> None:
    """``2*(-(a/2))`` is not ``-a`` in IEEE double for every ``a``: the smallest subnormal halves
    to 0 (ties to even)."""
    a = np.float64(5e-324)
    assert 2 * (-(a / 2)) != -a
    rng = np.random.default_rng(1)
    normal = rng.normal(size=1000) * 10.0 ** rng.uniform(-300, 300, size=1000)
    assert (2 * (-(normal / 2)) == -normal).all()  # elsewhere equal

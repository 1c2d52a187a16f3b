"""What the IR pipeline makes of the three designs under one CasADi: the record
``tests/data/ir_versions.json`` keeps one entry per CasADi version (tests/test_ir_versions.py).

Run under each CasADi of pyproject.toml's range to (re)record its entry::

    PYTHONPATH=. python -m tests.ir_versions

Per design and function: the canonical IR's fingerprint (sha256 of its text, notes left out),
its operation counts, and the sha256 of each generated ``.c`` file as ``hqsym.codegen.render``
prints it (so the printed C, stamps included, is compared too).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import casadi as ca

from hqsym.codegen import VARIANTS, function_ir, function_specs, render
from hqsym.symbolic.canonical import canonical_text
from hqsym.symbolic.ir import op_counts
from tests.test_ir import DESIGNS, _design

RECORD = Path(__file__).resolve().parent / "data" / "ir_versions.json"


def snapshot() -> dict[str, Any]:
    """design/function -> fingerprint, operation counts and the files' sha256, this CasADi."""
    out: dict[str, Any] = {}
    for key in DESIGNS:
        d = _design(key)
        files = {f.name: f.text for f in render(d, Path.cwd())}
        for fs in function_specs(d):
            F = fs.build(d)
            c = {f"{d.prefix}_{fs.name}{VARIANTS[p][1]}.c": hashlib.sha256(
                files[f"{d.prefix}_{fs.name}{VARIANTS[p][1]}.c"].encode()).hexdigest()[:16]
                for p in d.precisions}  # fmt: skip
            out[f"{key}/{fs.name}"] = {
                "ir": hashlib.sha256(canonical_text(F).encode()).hexdigest()[:16],
                "operations": dict(sorted(op_counts(function_ir(F)).items())),
                "c": c,
            }
    return out


def main() -> None:
    """Record this CasADi's snapshot into :data:`RECORD`, keeping the other versions'."""
    data = json.loads(RECORD.read_text()) if RECORD.exists() else {}
    data[str(ca.__version__)] = snapshot()
    RECORD.write_text(json.dumps(dict(sorted(data.items())), indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()

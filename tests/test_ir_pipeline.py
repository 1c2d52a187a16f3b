"""The IR pipeline (hqsym.codegen: canonical IR, law guards, float32, inline tanh, schedule,
hqsym's printer) against the text pipeline it replaced, bit for bit in the outputs.

``tests/data/pre_ir_generated.tar.xz`` holds every generated function file (and the headers they
include) of the paper's design and of examples/designs/blended_pd.py and lean_embedded.toml as the
regular-expression pipeline wrote them (hqsym at commit 21e7fa2, CasADi 3.8.2:
``hqsym generate [--design ...] --out DIR``). For every function, both precisions and every entry
(the pointer tables; the flat law), the file the IR pipeline renders now and the archived one are
compiled with the same flags and run on test_ir's corpus (physical, raw random and special-value
rows): the return codes must be equal, and the outputs too, bit for bit but for NaN payloads
(test_ir.mismatch: GCC may swap the operands of a commutative operation). That covers the guards
(the singular set is in the corpus: return code 1, every output 0) and the clamps (raw rows make
them act). The same operations on the same operands, in another order: nothing to round
otherwise. The flat law is rendered without the shared reciprocals and the cancelled factors
(hqsym.codegen.passes.reciprocal and .cancel, which the text pipeline did not have and which change
the rounding; tests/test_reciprocal.py and tests/test_cancel.py bound them), and the flat law and
the jump test without the clamps of q0 (hqsym.codegen.functions.CLAMP_Q0: never active on unit
quaternions, tests/test_singular_guards.py; the raw rows here make them act): everything else of
the pipeline is compared.
"""

from __future__ import annotations

import io
import tarfile
from pathlib import Path

import numpy as np
import pytest

from hqsym import codegen
from hqsym.codegen import FLAT_FUNCTIONS, VARIANTS, render
from tests.test_ir import DESIGNS, _design, _harness, compile_lib, corpus, functions, mismatch

ROOT = Path(__file__).resolve().parents[1]
ARCHIVE = ROOT / "tests" / "data" / "pre_ir_generated.tar.xz"
CASES = [(k, n, p) for k in DESIGNS for n, _ in functions("paper")
         for p in _design(k).precisions]  # fmt: skip


def _flat_harness(sym: str, real: str, n_in: list[int], n_out: int) -> str:
    """``hq_batch`` (tests/test_ir._harness's) over the flat entry ``sym(in_0, ..., out)``."""
    off = np.cumsum([0, *n_in]).tolist()
    params = ", ".join(f"const {real}*" for _ in n_in)
    args = ", ".join(f"in + (size_t)i * {off[-1]} + {off[j]}" for j in range(len(n_in)))
    return "\n".join([
        "#include <stddef.h>",
        f"int {sym}({params}, {real}* out);",
        f"int hq_batch(int n, const {real}* in, {real}* out, int* rc);",
        f"int hq_batch(int n, const {real}* in, {real}* out, int* rc) {{",
        "  int i;",
        "  for (i = 0; i < n; ++i) {",
        f"    rc[i] = {sym}({args}, out + (size_t)i * {n_out});",
        "  }",
        "  return 0;",
        "}",
        "",
    ])  # fmt: skip


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    """design -> (the archived folder, the folder rendered now)."""
    root = tmp_path_factory.mktemp("pipeline")
    with tarfile.open(fileobj=io.BytesIO(ARCHIVE.read_bytes()), mode="r:xz") as tar:
        tar.extractall(root / "old", filter="data")
    out = {}
    fm = codegen.functions
    saved = (fm.SHARE_RECIPROCALS, fm.CANCEL_FACTORS, fm.CLAMP_Q0)
    try:
        fm.SHARE_RECIPROCALS = fm.CANCEL_FACTORS = fm.CLAMP_Q0 = False
        for key in DESIGNS:
            new = root / "new" / key
            new.mkdir(parents=True)
            for f in render(_design(key), new):
                if "/" not in f.name and f.name.endswith((".c", ".h")):
                    (new / f.name).write_text(f.text)
            out[key] = (root / "old" / key, new)
    finally:
        fm.SHARE_RECIPROCALS, fm.CANCEL_FACTORS, fm.CLAMP_Q0 = saved
    return out


@pytest.mark.parametrize(("key", "name", "precision"), CASES)
def test_ir_pipeline_equals_the_text_pipeline(folders: dict[str, tuple[Path, Path]], key: str,
                                              name: str, precision: str) -> None:  # fmt: skip
    d = _design(key)
    real, suffix = VARIANTS[precision]
    F = dict(functions(key))[name]
    n_in = [int(F.nnz_in(i)) for i in range(F.n_in())]
    n_out = [int(F.nnz_out(i)) for i in range(F.n_out())]
    dtype = np.float32 if real == "float" else np.float64
    with np.errstate(over="ignore"):  # 1e300 -> inf in float32
        rows = corpus(key, name, F).astype(dtype)
    sym = f"{d.prefix}_{name}{suffix}"
    entries = [(sym, _harness(sym, real, n_in, n_out, casadi=False))]
    if name in FLAT_FUNCTIONS:
        flat = f"{d.prefix}_{name}_flat{suffix}"
        entries.append((flat, _flat_harness(flat, real, n_in, sum(n_out))))
    old_dir, new_dir = folders[key]
    for entry, harness in entries:
        results = []
        for label, folder in (("old", old_dir), ("new", new_dir)):
            src = (folder / f"{sym}.c").read_text()
            lib = compile_lib(new_dir.parent, f"{key}_{entry}_{label}",
                              {"f.c": src, "harness.c": harness}, (), real, n_in, n_out,
                              include=folder)  # fmt: skip
            results.append(lib.run(rows))
        (old, rc_old), (new, rc_new) = results
        assert (rc_old == rc_new).all(), entry
        assert (rc_new == 0).sum() >= 0.8 * len(rows), entry  # mostly regular rows
        if name == "jump_test" or entry.endswith(("_flat", "_flat_f32")):
            assert (rc_new == 1).any(), entry  # the singular set is in the corpus
        assert mismatch(new, old, nan_payload=False) == "", entry

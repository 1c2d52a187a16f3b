"""libFuzzer over hqsym_init/hqsym_update (issue 6), with ASan and UBSan. (Eval's CSV parser and
formatter are polars' now; their Python side is fuzzed in tests/test_eval_reader.py.)

Runs the committed regression inputs, then fuzzes each target for ``HQSYM_FUZZ_SECONDS``
(default 10; CI sets 30 per variant). Skipped, with the reason shown, only when clang or its
libFuzzer runtime is missing (``.ci/run`` installs them).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FUZZ = ROOT / "c_runtime" / "tools" / "fuzz"
CLANG = shutil.which("clang")


def _compile(cmd: list[str]) -> None:
    """Run the clang command; skip when only libFuzzer's runtime is missing."""
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 and "libclang_rt.fuzzer" in proc.stderr + proc.stdout:
        pytest.skip("clang's libFuzzer runtime is missing (apt install libclang-rt-14-dev)")
    assert proc.returncode == 0, proc.stderr


def _fuzz_clean(exe: Path, seeds: Path, tmp_path: Path) -> None:
    """Fuzz from ``seeds`` for ``HQSYM_FUZZ_SECONDS``: no crash, no leak, over 1,000 runs."""
    corpus = tmp_path / "corpus"
    shutil.copytree(seeds, corpus)
    seconds = int(os.environ.get("HQSYM_FUZZ_SECONDS", "10"))
    proc = subprocess.run(
        [str(exe), f"-max_total_time={seconds}", "-print_final_stats=1",
         f"-artifact_prefix={tmp_path}/", str(corpus)],
        capture_output=True, text=True, timeout=seconds + 120,
    )  # fmt: skip
    crashes = sorted(tmp_path.glob("crash-*")) + sorted(tmp_path.glob("leak-*"))
    assert proc.returncode == 0 and not crashes, (crashes, proc.stderr[-3000:])
    runs = [
        ln for ln in proc.stderr.splitlines() if ln.startswith("stat::number_of_executed_units")
    ]
    assert runs and int(runs[0].split(":")[-1]) > 1000


def _build(tmp: Path, variant: str) -> Path:
    sfx = "_f32" if variant == "float32" else ""
    exe = tmp / f"fuzz_update{sfx}"
    cmd = [CLANG, "-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Werror", "-pedantic",
           "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
           f"-I{ROOT / 'c_runtime' / 'include'}", f"-I{ROOT / 'generated'}",
           str(FUZZ / "fuzz_update.c"), str(ROOT / "generated" / "hqsym_runtime.c"),
           str(ROOT / "generated" / f"hqsym_control_law{sfx}.c"),
           str(ROOT / "generated" / f"hqsym_params_valid{sfx}.c"),
           "-lm", "-o", str(exe)]  # fmt: skip
    if variant == "float32":
        cmd.insert(1, "-DHQSYM_FLOAT32")
    _compile(cmd)
    return exe


@pytest.mark.skipif(CLANG is None, reason="clang is not installed (.ci/run installs it)")
@pytest.mark.parametrize("variant", ["double", "float32"])
def test_fuzzer_runs_clean(tmp_path: Path, variant: str) -> None:
    exe = _build(tmp_path, variant)
    regressions = sorted((FUZZ / "regressions").iterdir())
    assert regressions, "the regression corpus is empty"
    proc = subprocess.run([str(exe), *map(str, regressions)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _fuzz_clean(exe, FUZZ / "seeds", tmp_path)

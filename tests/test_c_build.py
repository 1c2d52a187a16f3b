"""CMake builds of the runtime: strict warnings, C tests (also under ASan/UBSan), the firmware
loop example against the Python simulation, and a wheel that builds its own C backend
(issue 3, tests 5-7)."""

from __future__ import annotations

import csv
import io
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hqsym.sim import paper_scenario, simulate

ROOT = Path(__file__).resolve().parents[1]
CMAKE = shutil.which("cmake")
pytestmark = pytest.mark.skipif(
    CMAKE is None, reason="cmake is not installed (.ci/run installs it)"
)


def _cmake_build(build: Path, *options: str) -> None:
    cfg = subprocess.run([CMAKE, "-S", str(ROOT / "c_runtime"), "-B", str(build),
                          "-DCMAKE_BUILD_TYPE=Release", *options],
                         capture_output=True, text=True)  # fmt: skip
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    bld = subprocess.run([CMAKE, "--build", str(build), "-j2"], capture_output=True, text=True)
    assert bld.returncode == 0, bld.stdout + bld.stderr
    assert "warning" not in bld.stdout.lower() + bld.stderr.lower()


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cmake")
    _cmake_build(path)
    return path


def test_static_and_shared_libraries_and_c_tests(build: Path) -> None:
    for name in ("libhqsym_runtime.a", "libhqsym_runtime_f32.a", "libhqsym.so",
                 "libhqsym_f32.so"):  # fmt: skip
        assert (build / name).is_file(), name
    for exe in ("hqsym_test_runtime", "hqsym_test_runtime_f32"):
        proc = subprocess.run([str(build / exe)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip().endswith(" 0 failed")


def test_sanitizer_build_runs_clean(tmp_path: Path) -> None:
    build = tmp_path / "asan"
    _cmake_build(build, "-DHQSYM_SANITIZE=ON")
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")  # fmt: skip
    for exe in ("hqsym_test_runtime", "hqsym_test_runtime_f32"):
        proc = subprocess.run([str(build / exe)], capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stderr
        assert "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr
    proc = subprocess.run([str(build / "hqsym_sitl_loop"), "-1", "2"], capture_output=True,
                          text=True, env=env)  # fmt: skip
    assert proc.returncode == 0 and "Sanitizer" not in proc.stderr


def _read_csv(text: str) -> dict[str, np.ndarray]:
    rows = list(csv.reader(io.StringIO(text)))
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    return {name: data[:, i] for i, name in enumerate(rows[0])}


@pytest.mark.parametrize("h0", [1.0, -1.0])
def test_example_loop_matches_python_simulation(build: Path, h0: float) -> None:
    proc = subprocess.run([str(build / "hqsym_sitl_loop"), str(int(h0)), "30"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    c = _read_csv(proc.stdout)
    py = simulate(paper_scenario(h0=h0, duration=30.0), "symbolic")
    assert len(c["t"]) == len(py["t"]) == 15000
    np.testing.assert_allclose(c["t"], py["t"], rtol=0, atol=1e-12)
    for i, axis in enumerate("xyz"):
        assert np.max(np.abs(c[f"p_{axis}"] - py["p"][:, i])) <= 1e-9
        assert np.max(np.abs(c[f"omega_{axis}"] - py["omega"][:, i])) <= 1e-9
    np.testing.assert_array_equal(c["h"], py["h"])
    assert c["jumps"][-1] == 0
    err = np.hypot(np.hypot(c["p_x"] - c["pd_x"], c["p_y"] - c["pd_y"]), c["p_z"] - c["pd_z"])
    assert err[c["t"] == 10.0][0] < 0.01  # notes section 8: about 2-3 mm after 10 s


def test_wheel_carries_sources_and_builds_the_c_backend(tmp_path: Path) -> None:
    """Build a wheel, unpack it outside the checkout, and run the C backend from it."""
    wheel_dir = tmp_path / "wheel"
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                           "--no-build-isolation", "-q", "-w", str(wheel_dir), str(ROOT)],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert not (ROOT / "build" / "lib").exists(), "the wheel build left build/ in the checkout"
    wheel = next(wheel_dir.glob("hqsym-*.whl"))
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        assert "hqsym/_csrc/generated/hqsym_control_law_f32.c" in names
        assert "hqsym/_csrc/generated/hqsym_runtime.c" in names
        assert "hqsym/_csrc/c_runtime/CMakePresets.json" in names
        assert "hqsym/_csrc/c_runtime/cmake/hqsymConfig.cmake.in" in names
        for module in ("codegen/__init__.py", "codegen/passes/schedule.py", "adapters/rotorpy.py",
                       "simulation/studies.py", "tools/embedded.py",
                       "bindings/tableio.py"):  # fmt: skip
            assert f"hqsym/{module}" in names, module
        # exactly this checkout's modules: no flat module of an older layout, no other build's
        ours = {f"hqsym/{p.relative_to(ROOT / 'hqsym').as_posix()}"
                for p in (ROOT / "hqsym").rglob("*.py")}  # fmt: skip
        assert {n for n in names if n.startswith("hqsym/") and n.endswith(".py")} == ours
        assert "hqsym/_csrc/c_runtime/tools/baselines/lee.c" in names
        zf.extractall(site)
    csv_path = str(ROOT / "examples" / "paper_circle.csv")
    code = (
        "import hqsym, hqsym.runtime as r, numpy as np\n"
        f"assert hqsym.__file__.startswith({str(site)!r}), hqsym.__file__\n"
        "gen, rt = r.source_dirs(); assert '_csrc' in str(gen), gen\n"
        "from hqsym import codegen; assert codegen.check(gen) == ''\n"
        "from hqsym.cli import main\n"
        "args = ['eval', '--backend', 'c-f32', '--no-diagnostics']\n"
        f"raise SystemExit(main(args + [{csv_path!r}]))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(site), HQSYM_BUILD_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("T,omega_x,")
    assert len(proc.stdout.splitlines()) == 5
    assert any((tmp_path / "cache").glob("libhqsym_f32-*.so"))

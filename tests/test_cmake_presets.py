"""The README's CMake commands, verbatim, in a fresh folder (issue 10, part 1): the host,
host-sanitize and M4F presets, each optimised, the install and a consumer project that finds the
package with find_package(hqsym)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
needs = [t for t in ("cmake", "cc", "arm-none-eabi-gcc") if shutil.which(t) is None]
pytestmark = pytest.mark.skipif(bool(needs), reason=f"missing {', '.join(needs)}")


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("<!-- readme-cmake: begin -->")[1].split("<!-- readme-cmake: end -->")[0]
    body = block.split("```sh\n")[1].split("```")[0]
    return [ln for ln in body.splitlines() if ln.strip()]


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A fresh folder holding what a checkout holds for C (c_runtime/, generated/), with the
    README's commands run there one by one, verbatim, by bash."""
    work = tmp_path_factory.mktemp("readme")
    for name in ("c_runtime", "generated"):
        shutil.copytree(ROOT / name, work / name)
    log = []
    for cmd in readme_commands():
        proc = subprocess.run(["bash", "-euo", "pipefail", "-c", cmd], cwd=work,
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        log.append(proc.stdout + proc.stderr)
    return work, "\n".join(log)


def _commands(build: Path, source: str) -> list[str]:
    entries = json.loads((build / "compile_commands.json").read_text())
    return [e["command"] for e in entries if e["file"].endswith(source)]


def test_every_readme_command_ran_and_printed_its_flags(fresh: tuple[Path, str]) -> None:
    work, log = fresh
    assert len(readme_commands()) >= 6
    assert "hqsym: build type Release; C flags:" in log
    assert "hqsym: build type RelWithDebInfo; C flags:" in log  # the sanitize preset
    assert log.count("100% tests passed") == 2  # host and host-sanitize ctest
    assert "abi 3, real 8 bytes" in log and "abi 3, real 4 bytes" in log  # the consumer
    assert (work / "build-host" / "run.csv").stat().st_size > 100_000  # the SITL loop's log
    # nothing but the build and install folders beside the sources: no run.csv in the root
    made = {p.name for p in work.iterdir()} - {"c_runtime", "generated"}
    assert made == {"build-host", "build-host-sanitize", "build-m4f", "install", "build-consumer"}


def test_builds_are_optimised_with_the_promised_flags(fresh: tuple[Path, str]) -> None:
    work, _ = fresh
    for build, level in (("build-host", "-O3"), ("build-m4f", "-O2")):
        for cmd in _commands(work / build, "hqsym_runtime.c"):
            flags = cmd.split()
            opt = [f for f in flags if re.fullmatch(r"-O[0-3sz]?", f)]
            assert opt and opt[-1] == level, (build, opt)
            assert "-ffp-contract=off" in flags and "-fno-fast-math" in flags, cmd
    m4 = _commands(work / "build-m4f", "hqsym_runtime.c")
    assert m4 and all("-fPIC" not in c and "-mfpu=fpv4-sp-d16" in c for c in m4)
    assert "-fsanitize=address,undefined" in _commands(work / "build-host-sanitize",
                                                       "hqsym_runtime.c")[0]  # fmt: skip


def test_m4f_libraries_are_arm_objects(fresh: tuple[Path, str]) -> None:
    work, _ = fresh
    lib = work / "build-m4f" / "libhqsym_runtime_f32.a"
    out = subprocess.run(["arm-none-eabi-objdump", "-f", str(lib)], capture_output=True,
                         text=True, check=True).stdout  # fmt: skip
    assert "elf32-littlearm" in out
    syms = subprocess.run(["arm-none-eabi-nm", str(lib)], capture_output=True, text=True,
                          check=True).stdout  # fmt: skip
    assert " T hqsym_update_f32" in syms and " T hqsym_update\n" not in syms


def test_installed_package_has_the_exported_targets(fresh: tuple[Path, str]) -> None:
    work, _ = fresh
    cmake_dir = work / "install" / "lib" / "cmake" / "hqsym"
    targets = (cmake_dir / "hqsymTargets.cmake").read_text()
    for name in ("hqsym::runtime", "hqsym::runtime_f32"):
        assert f"add_library({name} STATIC IMPORTED)" in targets
    assert "HQSYM_FLOAT32" in targets  # the float32 target defines the precision for its users
    assert (work / "install" / "include" / "hqsym_runtime.h").is_file()


FW = os.environ.get("CRAZYFLIE_FIRMWARE_DIR")
HAS_FW = bool(FW) and (Path(str(FW)) / "src/modules/interface/stabilizer_types.h").is_file()


@pytest.mark.skipif(not HAS_FW, reason="set CRAZYFLIE_FIRMWARE_DIR to a firmware checkout")
@pytest.mark.parametrize("preset", ["m4f", "host"])
def test_the_configure_log_names_only_targets_the_build_has(tmp_path: Path, preset: str) -> None:
    """With the firmware found, the configure log of each preset names the Crazyflie targets it
    made, and every one of them is a target of that build (`cmake --build --target help`): the
    cross build has the adapter and no SITL, the host build both."""
    for name in ("c_runtime", "generated"):
        shutil.copytree(ROOT / name, tmp_path / name)
    env = {**os.environ, "CRAZYFLIE_FIRMWARE_DIR": str(FW)}
    cfg = subprocess.run(["cmake", "-S", "c_runtime", "--preset", preset], cwd=tmp_path, env=env,
                         capture_output=True, text=True)  # fmt: skip
    assert cfg.returncode == 0, cfg.stdout[-3000:] + cfg.stderr
    named = set(re.findall(r"\b(hqsym_crazyflie|hqsym_cf_sitl)\b", cfg.stdout))
    help_ = subprocess.run(["cmake", "--build", f"build-{preset}", "--target", "help"],
                           cwd=tmp_path, capture_output=True, text=True,
                           check=True).stdout  # fmt: skip
    targets = set(re.findall(r"\b(hqsym_crazyflie|hqsym_cf_sitl)\b", help_))
    want = {"hqsym_crazyflie"} | ({"hqsym_cf_sitl"} if preset == "host" else set())
    assert named == targets == want, (cfg.stdout, help_)


def test_a_users_design_builds_with_its_c_tests_and_ctest_runs_them(tmp_path: Path) -> None:
    """The README's "Your own design" lines in a fresh folder (generate through this interpreter;
    the CMake line verbatim), then `ctest`: the runtime's validation tests, renamed to the
    design's prefix, run and pass in both precisions (each executable prints its count of checks:
    the same in both, all passed)."""
    import sys

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Your own design")[1].split("```sh\n")[1].split("```")[0]
    lines = [ln.split("  #")[0].strip() for ln in section.splitlines() if ln.strip()]
    gen = next(ln for ln in lines if ln.startswith("hqsym generate"))
    cmake = next(ln for ln in lines if ln.startswith("cmake -S c_runtime"))
    assert "-DHQSYM_GENERATED_DIR=my_controller" in cmake and "build-blend" in cmake
    shutil.copytree(ROOT / "c_runtime", tmp_path / "c_runtime")
    (tmp_path / "examples" / "designs").mkdir(parents=True)
    shutil.copy(ROOT / "examples" / "designs" / "blended_pd.py", tmp_path / "examples" / "designs")
    argv = gen.split()[1:]
    subprocess.run([sys.executable, "-m", "hqsym.cli", *argv], cwd=tmp_path, check=True,
                   capture_output=True)  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "CRAZYFLIE_FIRMWARE_DIR"}
    proc = subprocess.run(["bash", "-euo", "pipefail", "-c", cmake], cwd=tmp_path, env=env,
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr
    assert "hqsym: C tests of design blend: runtime, runtime_f32" in proc.stdout
    ctest = subprocess.run(["ctest", "--test-dir", "build-blend", "-V"], cwd=tmp_path,
                           capture_output=True, text=True)  # fmt: skip
    assert ctest.returncode == 0, ctest.stdout[-3000:]
    assert "100% tests passed, 0 tests failed out of 2" in ctest.stdout
    counts = re.findall(r"(\d+) passed, (\d+) failed", ctest.stdout)
    assert len(counts) == 2 and counts[0] == counts[1] and counts[0][1] == "0", counts
    assert int(counts[0][0]) > 600  # every status path of init and update, each field, each value

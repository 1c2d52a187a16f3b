"""Generated C: stamps, reproducibility, --check, single precision, entry points (issue 3)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hqsym import codegen
from hqsym.controller import ControllerSpec, build_controller
from hqsym.design import default_design

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")


def _other_casadi_files() -> set[str]:
    """The committed files this CasADi cannot reproduce: none under the CasADi the manifest
    records, else those of the functions whose canonical IR it records otherwise, the headers
    and the manifest (hqsym.codegen.check's doc)."""
    import json

    manifest = json.loads((GEN / codegen.MANIFEST).read_text())
    if manifest["casadi"] == codegen.CASADI_VERSION:
        return set()
    fresh = {f.name: f.text for f in codegen.render(None, GEN, crazyflie=True)}
    return codegen._other_casadi(GEN, fresh, default_design(), [])


def test_committed_files_are_fresh_and_check_detects_staleness(tmp_path: Path) -> None:
    assert codegen.check(GEN) == ""
    proc = subprocess.run([sys.executable, "-m", "hqsym.cli", "generate", "--check", "--out",
                           str(GEN)], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    stale = tmp_path / "generated"
    shutil.copytree(GEN, stale)
    law = stale / "hqsym_control_law.c"
    lines = law.read_text().splitlines(keepends=True)
    i = next(k for k, ln in enumerate(lines) if "=tanh(" in ln)
    original = lines[i].rstrip("\n")
    edited = original.replace("=tanh(", "=tanh(2*")
    lines[i] = edited + "\n"
    law.write_text("".join(lines))
    (stale / "hqsym_old_leftover.c").write_text("/* not generated */\n")
    proc = subprocess.run([sys.executable, "-m", "hqsym.cli", "generate", "--check", "--out",
                           str(stale)], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 1
    assert f"-{edited}\n" in proc.stdout and f"+{original}\n" in proc.stdout
    assert "hqsym_old_leftover.c (committed)" in proc.stdout
    assert "is stale" in proc.stderr


def test_output_is_byte_for_byte_reproducible(tmp_path: Path) -> None:
    """A fresh interpreter writes exactly the committed bytes (no dates, paths or hash seeds)."""
    out = tmp_path / "g"
    subprocess.run([sys.executable, "-m", "hqsym.cli", "generate", "--out", str(out),
                    "--crazyflie"], check=True, capture_output=True,
                   env={"PYTHONHASHSEED": "123", "PATH": "/usr/bin:/bin"})  # fmt: skip

    def tree(root: Path) -> list[str]:
        return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                      if p.is_file() and not codegen._copied_by_make_sources(root, p))  # fmt: skip

    names = tree(GEN)
    assert names == tree(out)
    assert "crazyflie/hqsym_crazyflie.c" in names and codegen.MANIFEST in names
    # under an older CasADi, the files of a function whose graph it builds otherwise (plant_step
    # under 3.6.0: tests/test_ir_versions.py) are the newest CasADi's; check() names them
    notes: list[str] = []
    assert codegen.check(GEN, notes=notes) == ""
    other = _other_casadi_files()
    assert bool(notes) == bool(other)
    for name in sorted(set(names) - other):
        assert (out / name).read_bytes() == (GEN / name).read_bytes(), name


def test_the_manifest_records_every_file_and_the_options() -> None:
    """The committed manifest lists the sha256 of every file of the folder, and the option the
    folder was generated with (so --check regenerates the Crazyflie adapter too)."""
    import hashlib
    import json

    data = json.loads((GEN / codegen.MANIFEST).read_text())
    assert data["options"] == {"crazyflie": True, "crazyflie_config": None}
    assert data["prefix"] == "hqsym"
    assert data["design_hash"] == default_design().digest()
    files = {p.relative_to(GEN).as_posix(): p for p in GEN.rglob("*") if p.is_file()
             and p.name != codegen.MANIFEST
             and not codegen._copied_by_make_sources(GEN, p)}  # fmt: skip
    assert set(data["files"]) == set(files)
    for name, path in files.items():
        assert data["files"][name] == hashlib.sha256(path.read_bytes()).hexdigest(), name


def test_regenerating_removes_what_the_design_no_longer_emits(tmp_path: Path) -> None:
    out = tmp_path / "g"
    codegen.generate(out, crazyflie=True)
    assert (out / "crazyflie" / "hqsym_crazyflie.c").is_file()
    assert codegen.check(out) == ""  # the manifest's option is reused
    codegen.generate(out, crazyflie=False)
    assert not (out / "crazyflie" / "hqsym_crazyflie.c").exists()
    assert codegen.check(out) == "" and not codegen.read_options(out)["crazyflie"]


def test_stamps_name_versions_hash_layout_and_operation_counts() -> None:
    import hqsym
    from hqsym.symbolic.ir import Op, from_function

    design = default_design()
    for fs in codegen.function_specs(design):
        F = fs.build(design)
        ops = sum(codegen.operation_counts(F).values())
        # the canonical IR's count: CasADi's instructions but loads, constants and stores (read
        # here from the instruction list), less the operations canonicalisation shares
        raw = sum(isinstance(v, Op) for v in from_function(F).values)
        note = [n for n in codegen.function_ir(F).notes if n.startswith("canonical:")]
        shared = int(re.search(r"(\d+) shared", note[0]).group(1)) if note else 0  # type: ignore[union-attr]
        assert ops == raw - shared
        for suffix in ("", "_f32"):
            if f"hqsym_{fs.name}{suffix}.c" in _other_casadi_files():
                continue  # generated with the newest CasADi, whose graph this one is not
            text = (GEN / f"hqsym_{fs.name}{suffix}.c").read_text()
            head = text[: text.index("*/")]
            assert "DO NOT EDIT" in head
            # the C does not depend on the CasADi version (the canonical IR): none in the stamp
            assert f"generated by hqsym {hqsym.__version__} -- DO NOT EDIT." in head
            assert "CasADi" not in head.split("\n")[1]
            assert f"design hash: {design.digest()}" in head
            assert f"operations: {ops} (" in head
            assert "arg[0]" in head and "res[0]" in head
            assert ("[11] delta -" in head) == any(n == "params" for n, _ in fs.inputs)
    # all files carry the stamp, headers included
    for path in GEN.rglob("*"):
        if path.is_file() and not codegen._copied_by_make_sources(GEN, path):
            assert "DO NOT EDIT" in path.read_text()[:400], path.name


def test_quaternion_form_is_cheaper_than_the_rotation_form() -> None:
    q = sum(codegen.operation_counts(build_controller().control_law).values())
    r = sum(codegen.operation_counts(
        build_controller(ControllerSpec(form="rotation")).control_law).values())  # fmt: skip
    assert q < 0.85 * r  # measured: 896 vs 1118 operations (-20 %)


_DOUBLE_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*|\.\d+|\d+[eE][+-]?\d+)([eE][+-]?\d+)?(?![\w.f])")


C99_DOUBLE_LIBM = ("sqrt", "cbrt", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "pow",
                   "hypot", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh",
                   "tanh", "asinh", "acosh", "atanh", "erf", "erfc", "fabs", "fmin", "fmax",
                   "fmod", "remainder", "copysign", "floor", "ceil", "round", "trunc")  # fmt: skip
"""The double functions of C99's <math.h> a float32 file must not call (their f variants)."""


def test_float32_variant_has_no_double_literal_or_libm_call() -> None:
    for path in GEN.glob("*_f32.c"):
        code = path.read_text()
        code = code[code.index("*/") + 2 :]  # the stamp may mention anything
        assert "double" not in code, path.name
        assert not _DOUBLE_LITERAL.findall(code), (path.name, _DOUBLE_LITERAL.findall(code)[:3])
        calls = set(re.findall(r"\b([a-z0-9_]+)\(", code))
        assert not calls & set(C99_DOUBLE_LIBM), (path.name, calls & set(C99_DOUBLE_LIBM))


@needs_cc
def test_generated_c_compiles_strictly_and_has_one_entry_point(tmp_path: Path) -> None:
    for path in sorted(GEN.glob("*.c")):
        if path.name == "hqsym_runtime.c":
            continue  # the rendered runtime: its API, compiled by the C and binding tests
        obj = tmp_path / (path.stem + ".o")
        flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow",
                 "-Wdouble-promotion", "-Wconversion"]  # fmt: skip
        if path.stem.endswith("_f32"):
            flags.append("-Wfloat-conversion")
        proc = subprocess.run([CC, *flags, "-c", str(path), "-o", str(obj)],
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        nm = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
        defined = [ln.split()[-1] for ln in nm.splitlines() if re.search(r" [TDRB] ", ln)]
        # exactly one global symbol, and the flat entry of the functions that have one
        flat = [f"{path.stem.replace('_f32', '')}_flat" + ("_f32" if path.stem.endswith("_f32")
                else "")] if "control_law" in path.stem else []  # fmt: skip
        assert sorted(defined) == sorted([path.stem, *flat]), (path.name, defined)
        undefined = {ln.split()[-1] for ln in nm.splitlines() if " U " in ln}
        if path.stem.endswith("_f32"):
            assert undefined <= {f + "f" for f in C99_DOUBLE_LIBM}, (path.name, undefined)
        else:
            assert undefined <= set(C99_DOUBLE_LIBM), (path.name, undefined)


def test_required_flags_are_one_list() -> None:
    """The flags the runtime's promises rest on: the Python builds and the CMake targets agree."""
    import re

    from hqsym.runtime import REQUIRED_CFLAGS

    text = (Path(__file__).resolve().parents[1] / "c_runtime" / "cmake" /
            "hqsym_design.cmake").read_text()  # fmt: skip
    m = re.search(r"set\(HQSYM_REQUIRED_FLAGS ([^)]*)\)", text)
    assert m is not None and tuple(m.group(1).split()) == REQUIRED_CFLAGS


def test_the_crazyflie_app_builds_with_the_required_flags_in_their_order() -> None:
    """The app's src/Kbuild gives hqsym's files the same required flags, in the same order
    (``-fno-math-errno`` after ``-fno-fast-math``, which resets it: with it before, gcc calls
    libm's sqrtf, for its errno, where one vsqrt.f32 does), and embedded measures with them."""
    import re

    from hqsym.runtime import REQUIRED_CFLAGS
    from hqsym.tools.embedded import ADAPTER_FP_FLAGS

    kbuild = (Path(__file__).resolve().parents[1] / "generated" / "crazyflie" / "app_hqsym" /
              "src" / "Kbuild").read_text()  # fmt: skip
    m = re.search(r"subdir-ccflags-y \+= ((?:[^\n]*\\\n)*[^\n]*)", kbuild)
    assert m is not None
    flags = tuple(f for f in m.group(1).replace("\\\n", " ").split() if f != "\\")
    assert flags[-len(REQUIRED_CFLAGS) :] == REQUIRED_CFLAGS, flags
    assert ADAPTER_FP_FLAGS == REQUIRED_CFLAGS
    assert REQUIRED_CFLAGS.index("-fno-math-errno") > REQUIRED_CFLAGS.index("-fno-fast-math")


def test_a_switch_is_set_in_the_module_that_reads_it() -> None:
    """hqsym.codegen only re-exports its stages' names; a switch is read in its own module, so
    assigning the package's copy (which would change nothing) is refused, naming that module."""
    assert set(codegen.__all__) <= set(vars(codegen))
    for name, home in (("SCHEDULE", codegen.functions), ("SHARE_RECIPROCALS", codegen.functions),
                       ("TEMPLATES", codegen.runtime_files)):  # fmt: skip
        assert getattr(codegen, name) == getattr(home, name)
        with pytest.raises(AttributeError, match=rf"set {home.__name__}\.{name}$"):
            setattr(codegen, name, getattr(home, name))

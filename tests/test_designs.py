"""A user's own design in a user's folder: generate, build, fly and verify (issue 9)."""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hqsym import codegen
from hqsym.controller import ControllerSpec, build_controller
from hqsym.design import Design, DesignError, default_design, load_design
from hqsym.params import Params
from hqsym.position_law import SaturatedPD
from hqsym.runtime import CController, load_library
from hqsym.step import OPTION_NAMES, RuntimeOptions

ROOT = Path(__file__).resolve().parents[1]
CC = shutil.which("cc") or shutil.which("gcc")
CMAKE = shutil.which("cmake")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
needs_cmake = pytest.mark.skipif(CMAKE is None or CC is None, reason="cmake or cc missing")

# A law that is not one of hqsym's, with one parameter of its own: an algebraic-saturation PD
# with an extra weight "c" on the velocity inside s. (A first draft scaled the kp/2 |v0|^2 term
# by c too; verify's w0_nonnegative row caught it: W0 = (c - 1) kp sigma.v0 + ... has no sign.)
USER_LAW = """
import math
import casadi as ca
from hqsym.controller import ControllerSpec
from hqsym.design import Design
from hqsym.params import Parameter
from hqsym.position_law import PositionLaw


class DampedPD(PositionLaw):
    parameters = (Parameter("c", default=1.2, lower=0.5, upper=3.0, unit="-",
                            doc="extra weight of the velocity in s"),)

    def _s(self, p0, v0, P):
        return P.kp * p0 + P.c * P.kv * v0

    def ubar0(self, p0, v0, P):
        y = self._s(p0, v0, P) / P.L
        return -P.L * y / ca.sqrt(1 + y**2)

    def Vbar0(self, p0, v0, P):
        # grad_p0 = kp sigma, grad_v0 = c kv sigma + kp v0, so W0 = c kv |sigma|^2 >= 0
        y = self._s(p0, v0, P) / P.L
        return ca.sum1(P.L**2 * (ca.sqrt(1 + y**2) - 1)) + P.kp / 2 * ca.dot(v0, v0)

    def ubar0_sup(self, P):
        return math.sqrt(3.0) * P.L
{extra}
DESIGN = {design}
"""


def _write_design(folder: Path, extra: str = "", design: str = "") -> Path:
    path = folder / "my_design.py"
    design = design or 'Design(spec=ControllerSpec(law=DampedPD()), prefix="mine")'
    path.write_text(USER_LAW.format(extra=textwrap.indent(extra, "    "), design=design))
    return path


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hqsym.cli", *args], capture_output=True,
                          text=True, cwd=cwd)  # fmt: skip


@needs_cmake
def test_user_design_goes_through_the_whole_chain(tmp_path: Path) -> None:
    src = _write_design(tmp_path)
    out = tmp_path / "my_controller"
    # 1. generate into the user's folder
    proc = _cli("generate", "--design", str(src), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in out.iterdir())
    assert "mine_runtime.h" in names and "mine_control_law_f32.c" in names
    assert all(n.startswith("mine_") for n in names if n != "hqsym-manifest.json"), names
    text = "".join(p.read_text() for p in out.iterdir())
    assert str(tmp_path) not in text  # no absolute path enters committed C
    assert "source: ../my_design.py (relative to this folder" in text
    header = (out / "mine_runtime.h").read_text()
    assert "mine_real c; /**< extra weight of the velocity in s [-] */" in header
    assert "hqsym_" not in header and "HQSYM_" not in header
    # 2. CMake builds the runtime against it: one library per precision, the design's names
    build = tmp_path / "build"
    cmd = [CMAKE, "-S", str(ROOT / "c_runtime"), "-B", str(build), f"-DHQSYM_GENERATED_DIR={out}"]
    cfg = subprocess.run(cmd, capture_output=True, text=True)
    assert cfg.returncode == 0, cfg.stderr
    bld = subprocess.run([CMAKE, "--build", str(build)], capture_output=True, text=True)
    assert bld.returncode == 0, bld.stdout + bld.stderr
    assert (build / "libmine_runtime.a").is_file() and (build / "libmine_runtime_f32.a").is_file()
    nm = subprocess.run(["nm", str(build / "libmine_runtime.a")], capture_output=True, text=True)
    defined = {ln.split()[-1] for ln in nm.stdout.splitlines() if " T " in ln}
    assert {"mine_update", "mine_init", "mine_params_valid", "mine_control_law"} <= defined
    assert not any(s.startswith("hqsym_") for s in defined)
    # 3. a compiled flight of the paper's circle, the extra parameter retuned at run time
    design = load_design(src)
    from hqsym.experiments import run_paper

    for c in (1.2, 2.0):
        rows, _ = run_paper(tmp_path / f"fly{c}", controller="c", duration=20.0, design=design,
                            params=design.params(c=c))  # fmt: skip
        for row in rows:
            assert row.error_final < 0.05, (c, row)
            assert row.jumps == 0
        assert rows[0].yaw_turn_deg * rows[1].yaw_turn_deg < 0  # opposite turns for +-h(0)
    # 4. verify passes
    proc = _cli("verify", "--design", str(src), "-n", "400")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "PASS: 14 of 14 checks passed" in proc.stdout, proc.stdout


BROKEN = {
    "closed_form_gradient": (
        "def gradients(self, p0, v0, P):\n"
        "    y = self._s(p0, v0, P) / P.L\n"
        "    sig = P.L * y / ca.sqrt(1 + y**2)\n"
        "    return P.kp * sig, 1.01 * P.c * P.kv * sig + P.kp * v0\n",
        'Design(spec=ControllerSpec(law=DampedPD(), gradient="closed_form"), prefix="bad1")',
    ),
    "w0_nonnegative": (
        # ubar0 pushes away from the origin along v0: Vbar0 is no Lyapunov function of it
        "def ubar0(self, p0, v0, P):\n"
        "    y = self._s(p0, v0, P) / P.L\n"
        "    return P.L * y / ca.sqrt(1 + y**2) * 0.5\n",
        'Design(spec=ControllerSpec(law=DampedPD()), prefix="bad2")',
    ),
    "ubar0_within_sup": (
        "def ubar0_sup(self, P):\n    return 0.9 * P.L\n",
        'Design(spec=ControllerSpec(law=DampedPD()), prefix="bad3")',
    ),
}


@pytest.mark.parametrize("row", sorted(BROKEN))
def test_verify_fails_and_names_the_broken_row(tmp_path: Path, row: str) -> None:
    extra, design = BROKEN[row]
    src = _write_design(tmp_path, extra, design)
    json_path = tmp_path / "report.json"
    proc = _cli("verify", "--design", str(src), "-n", "300", "--json", str(json_path))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith(row + " "))
    assert " FAIL " in line
    assert f"(failed: {row}" in proc.stdout or f", {row}" in proc.stdout
    import json

    report = json.loads(json_path.read_text())
    assert report["passed"] is False
    assert row in [r["name"] for r in report["rows"] if not r["passed"]]


def test_identity_is_what_a_design_computes() -> None:
    """Two user subclasses that keep the default name are different designs."""
    from hqsym.position_law import ALGEBRAIC

    class A(SaturatedPD):
        pass

    class B(SaturatedPD):
        def ubar0(self, p0, v0, P):  # type: ignore[no-untyped-def]
            return 0.5 * super().ubar0(p0, v0, P)

    a, b = ControllerSpec(law=A()), ControllerSpec(law=B())
    assert a.law.spec() == b.law.spec()  # same label ...
    assert a != b and a.digest() != b.digest()  # ... different identity
    assert build_controller(a) is not build_controller(b)  # no shared cache entry
    assert a == ControllerSpec() and a.digest() == ControllerSpec().digest()  # same math
    assert ControllerSpec(law=SaturatedPD(ALGEBRAIC)) != ControllerSpec()
    assert Design(prefix="x").digest() != default_design().digest()  # names are identity


@needs_cc
def test_c_defaults_equal_the_python_defaults() -> None:
    """One source of truth: hqsym_params_default is generated from Params() and
    RuntimeOptions(); a design's defaults and own parameters reach C too."""
    designs = [default_design(), load_design(ROOT / "examples" / "designs" / "blended_pd.py")]
    for design in designs:
        lib = load_library("double", design)
        prm = lib.s["params"]()
        lib.c.params_default(ctypes.byref(prm))
        expected = design.default_params()
        for name in design.param_names:
            assert getattr(prm, name) == getattr(expected, name), (design.prefix, name)
        for name in OPTION_NAMES:
            assert getattr(prm, name) == getattr(RuntimeOptions(), name), name
    assert designs[0].default_params() == Params()
    assert designs[1].default_params().kp == 2.5 and designs[1].default_params().blend == 0.5


@needs_cc
def test_parameter_rules_agree_in_python_and_c_at_the_boundary() -> None:
    """<prefix>_params_valid is the rule Python applies: same verdicts at the boundaries of
    Assumption 4 (with the law's own sup) and of an extra parameter's bounds."""
    design = load_design(ROOT / "examples" / "designs" / "blended_pd.py")
    lib = load_library("double", design)
    g = 9.81
    K = 1.0
    L_edge = (g - math.sqrt(3.0) * K) / math.sqrt(3.0)  # sqrt(3) L + sqrt(3) K = g
    cases = [dict(L=x) for x in np.nextafter(L_edge, [0.0, 0.0, 10.0, 10.0]) * [1, 1, 1, 1]]
    cases += [dict(L=L_edge), dict(blend=1.0), dict(blend=np.nextafter(1.0, 2.0)),
              dict(blend=0.0), dict(blend=-1e-300), dict(L=0.8526951547551145,
              K=2.2698545704300996, g=5.408414773181026)]  # fmt: skip
    for case in cases:
        values = design.default_params().as_dict() | {k: float(v) for k, v in case.items()}
        py_ok = True
        try:
            design.params(**values)
        except ValueError:
            py_ok = False
        prm = lib.s["params"]()
        lib.c.params_default(ctypes.byref(prm))
        for k, v in values.items():
            setattr(prm, k, v)
        ctl = lib.s["controller"]()
        c_ok = lib.c.init(ctypes.byref(ctl), ctypes.byref(prm)) == 0
        assert py_ok == c_ok, case
    # both verdicts occur
    assert not _valid(design, L=np.nextafter(L_edge, 10.0)) and _valid(design, L=0.5)


def _valid(design: Design, **kw: float) -> bool:
    try:
        design.params(**kw)
        return True
    except ValueError:
        return False


@needs_cmake
def test_two_designs_link_into_one_program(tmp_path: Path) -> None:
    """Paper's design with prefix alpha, the blended design with prefix blend: one C program,
    both headers in one translation unit, each its own result."""
    alpha = Design(prefix="alpha")
    blend = load_design(ROOT / "examples" / "designs" / "blended_pd.py")
    codegen.generate(tmp_path / "alpha", alpha)
    codegen.generate(tmp_path / "blend", blend)
    (tmp_path / "main.c").write_text(textwrap.dedent("""\
        #include <stdio.h>
        #include "alpha_runtime.h"
        #include "blend_runtime.h"
        int main(void) {
            alpha_controller_t a; alpha_params_t ap; alpha_setpoint_t as = {0};
            alpha_measurement_t am = {0}; alpha_output_t ao;
            blend_controller_t b; blend_params_t bp; blend_setpoint_t bs = {0};
            blend_measurement_t bm = {0}; blend_output_t bo;
            alpha_params_default(&ap); blend_params_default(&bp);
            if (alpha_init(&a, &ap) != ALPHA_OK || blend_init(&b, &bp) != BLEND_OK) return 1;
            as.qd[0] = 1; am.q[0] = 1; am.p[0] = 0.5; am.v[1] = 0.3;
            bs.qd[0] = 1; bm.q[0] = 1; bm.p[0] = 0.5; bm.v[1] = 0.3;
            if (alpha_update(&a, &as, &am, 0.002, &ao) != ALPHA_OK) return 2;
            if (blend_update(&b, &bs, &bm, 0.002, &bo) != BLEND_OK) return 3;
            printf("%.17g %.17g %.17g %.17g\\n", ao.T, ao.omega[1], bo.T, bo.omega[1]);
            return 0;
        }
        """))  # fmt: skip
    (tmp_path / "CMakeLists.txt").write_text(textwrap.dedent(f"""\
        cmake_minimum_required(VERSION 3.16)
        project(two_designs C)
        include("{ROOT / 'c_runtime' / 'cmake' / 'hqsym_design.cmake'}")
        hqsym_add_design("${{CMAKE_SOURCE_DIR}}/alpha")
        hqsym_add_design("${{CMAKE_SOURCE_DIR}}/blend")
        add_executable(two main.c)
        target_link_libraries(two PRIVATE alpha::runtime blend::runtime)
        """))  # fmt: skip
    build = tmp_path / "build"
    for cmd in ([CMAKE, "-S", str(tmp_path), "-B", str(build)], [CMAKE, "--build", str(build)]):
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    out = subprocess.run([str(build / "two")], capture_output=True, text=True, check=True)
    Ta, wa, Tb, wb = map(float, out.stdout.split())
    sp = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
    ms = np.r_[0.5, 0, 0, 0, 0.3, 0, 1.0, 0, 0, 0]
    for design, T, w in ((alpha, Ta, wa), (blend, Tb, wb)):
        o = CController(design=design).update(sp, ms, 0.002)
        assert (o.T, o.omega[1]) == (T, w), design.prefix
    assert Ta != Tb  # the two designs compute different commands


@needs_cc
def test_generate_check_finds_drift_in_a_user_folder(tmp_path: Path) -> None:
    src = _write_design(tmp_path)
    out = tmp_path / "gen"
    assert _cli("generate", "--design", str(src), "--out", str(out)).returncode == 0
    proc = _cli("generate", "--design", str(src), "--out", str(out), "--check")
    assert proc.returncode == 0, proc.stderr
    # a hand edit, a leftover file, and a changed design are each stale
    law = out / "mine_control_law.c"
    law.write_text(law.read_text().replace("sqrt(", "sqrt(1.0001*", 1))
    (out / "mine_old.c").write_text("/* left over */\n")
    proc = _cli("generate", "--design", str(src), "--out", str(out), "--check")
    assert proc.returncode == 1 and "is stale" in proc.stderr
    assert "mine_control_law.c (committed)" in proc.stdout
    assert "mine_old.c (committed)" in proc.stdout
    assert _cli("generate", "--design", str(src), "--out", str(out)).returncode == 0
    (out / "mine_old.c").unlink()
    assert _cli("generate", "--design", str(src), "--out", str(out), "--check").returncode == 0
    src.write_text(src.read_text().replace("default=1.2", "default=1.3"))
    proc = _cli("generate", "--design", str(src), "--out", str(out), "--check")
    assert proc.returncode == 1 and "mine_runtime.c (committed)" in proc.stdout
    # a missing folder is one line, not a diff
    proc = _cli("generate", "--design", str(src), "--out", str(tmp_path / "nope"), "--check")
    assert proc.returncode == 2 and proc.stdout == "" and len(proc.stderr.splitlines()) == 1


BAD_PY = {
    "no_design": ("x = 1\n", "no module-level DESIGN"),
    "wrong_type": ("DESIGN = 3\n", "DESIGN is a int"),
    "missing_method": (
        "from hqsym.controller import ControllerSpec\n"
        "from hqsym.position_law import PositionLaw\n"
        "class L(PositionLaw):\n    def ubar0(self, p0, v0, P): return -p0\n"
        "DESIGN = ControllerSpec(law=L())\n",
        "abstract",
    ),
    "not_sx": (
        "import numpy as np\nfrom hqsym.controller import ControllerSpec\n"
        "from hqsym.position_law import SaturatedPD\n"
        "class L(SaturatedPD):\n    def ubar0(self, p0, v0, P): return np.zeros(3)\n"
        "DESIGN = ControllerSpec(law=L())\n",
        "L.ubar0 returned ndarray, expected a casadi.SX of shape (3, 1)",
    ),
    "wrong_shape": (
        "from hqsym.controller import ControllerSpec\n"
        "from hqsym.position_law import SaturatedPD\n"
        "class L(SaturatedPD):\n    def Vbar0(self, p0, v0, P): return p0\n"
        "DESIGN = ControllerSpec(law=L())\n",
        "L.Vbar0 returned shape (3, 1), expected (1, 1)",
    ),
    "raises": (
        "from hqsym.controller import ControllerSpec\n"
        "from hqsym.position_law import SaturatedPD\n"
        "class L(SaturatedPD):\n    def ubar0(self, p0, v0, P): return P.nope\n"
        "DESIGN = ControllerSpec(law=L())\n",
        "L.ubar0 raised AttributeError: no parameter named 'nope'",
    ),
    "bad_prefix": (
        "from hqsym.design import Design\nDESIGN = Design(prefix='my-ctl')\n",
        "prefix 'my-ctl' is not a C identifier prefix",
    ),
    "syntax": ("DESIGN = (\n", "syntax error on line"),
}
BAD_TOML = {
    "no_table": ("kp = 3\n", "no [design] table"),
    "unknown_key": ("[design]\nlaww = 'x'\n", "[design] key 'laww' unknown"),
    "bad_saturation": ("[design]\nsaturation = 'cubic'\n", "saturation = 'cubic': one of"),
    "bad_prefix": ("[design]\nprefix = '9lives'\n", "prefix '9lives' is not a C identifier"),
    "missing_law_file": ("[design]\nlaw = 'nothere.py:X'\n", "nothere.py is not a .py file"),
    "bad_precision": ("[design]\nprecision = 'half'\n", "precision = 'half'"),
    "malformed": ("[design\n", "malformed TOML"),
    "bad_default": ("[design.defaults]\nkp = -1\n", "defaults: parameter kp = -1.0: must be > 0"),
}


@pytest.mark.parametrize(("suffix", "key"), [(".py", k) for k in sorted(BAD_PY)]
                         + [(".toml", k) for k in sorted(BAD_TOML)])  # fmt: skip
def test_bad_designs_exit_2_with_one_line(tmp_path: Path, suffix: str, key: str) -> None:
    text, message = (BAD_PY if suffix == ".py" else BAD_TOML)[key]
    path = tmp_path / f"design{suffix}"
    path.write_text(text)
    rows = tmp_path / "x.csv"  # a readable input, so the design is what fails
    rows.write_text("p0x\n0\n")
    commands = (["generate", "--out", str(tmp_path / "g")], ["verify"], ["eval", str(rows)],
                ["bench"], ["embedded"], ["study", "rate", "--out", str(tmp_path)])  # fmt: skip
    for cmd in commands:
        proc = _cli(*cmd[:1], "--design", str(path), *cmd[1:])
        assert proc.returncode == 2, (cmd, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert str(path) in lines[0] and message in lines[0], lines[0]


def test_missing_design_file_and_wrong_suffix(tmp_path: Path) -> None:
    for name, message in (("nope.py", "design file not found"), ("d.txt", "a design file is")):
        path = tmp_path / name
        if name.endswith(".txt"):
            path.write_text("x")
        proc = _cli("verify", "--design", str(path))
        assert proc.returncode == 2 and message in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    with pytest.raises(DesignError, match="not found"):
        load_design(tmp_path / "nope.py")


def test_precision_the_design_does_not_emit_is_one_line() -> None:
    toml = str(ROOT / "examples" / "designs" / "lean_embedded.toml")
    csv = str(ROOT / "examples" / "paper_circle.csv")
    for args in (["simulate", "paper", "--design", toml, "--duration", "1"],
                 ["eval", "--design", toml, "--backend", "c", csv]):  # fmt: skip
        proc = _cli(*args)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "emits float32 only, not double" in proc.stderr
    proc = _cli("eval", "--design", toml, "--backend", "c-f32", "--no-diagnostics", csv)
    assert proc.returncode == 0, proc.stderr


def test_design_parameters_reach_the_config(tmp_path: Path) -> None:
    """An extra parameter is a TOML key like the paper's gains, with its bounds applied."""
    from hqsym.config import ConfigError, load_config

    design = load_design(ROOT / "examples" / "designs" / "blended_pd.py")
    cfg = tmp_path / "c.toml"
    cfg.write_text("blend = 0.75\nkp = 2\n")
    params = load_config(cfg, design=design).params
    assert params.blend == 0.75 and params.kp == 2.0
    assert list(design.vector(params)[-1:]) == [0.75]
    cfg.write_text("blend = 1.5\n")
    with pytest.raises(ConfigError, match="blend in \\[0.0, 1.0\\]"):
        load_config(cfg, design=design)
    cfg.write_text("blend = 0.5\n")
    with pytest.raises(ConfigError, match="unknown"):
        load_config(cfg)  # not a key of the paper's design


def test_every_command_takes_a_design() -> None:
    """Every command takes --design but docs (the docs are the committed paper design's: README,
    Your own design)."""
    from hqsym.cli import _parser

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        nested = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        leaves = ({f"{name} {n}": p for a in nested for n, p in a.choices.items()} if nested
                  else {name: parser})  # fmt: skip
        for leaf, cmd in leaves.items():  # a group (hqsym firmware): each of its commands
            flags = {f for a in cmd._actions for f in a.option_strings}
            assert ("--design" in flags) == (leaf != "docs"), leaf


def test_bench_measures_a_user_design(tmp_path: Path) -> None:
    """`hqsym bench --design`: the C harness and Lee are renamed to the design's prefix, and the
    Python rows run the design's law."""
    design = str(ROOT / "examples" / "designs" / "blended_pd.py")
    out = tmp_path / "bench.json"
    proc = _cli("bench", "--design", design, "--json", str(out), "--rounds", "3")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["design"].startswith("blend (") and load_design(design).digest() in data["design"]
    for key in ("update_double_O2", "update_float32_O2", "law_double_O2", "lee_rate_double_O2"):
        assert math.isfinite(data["ns"][key]["median"]) and data["ns"][key]["median"] > 0, key
    assert data["python_ns"]["casadi_function_call"]["median"] > 0
    if shutil.which("valgrind"):
        assert data["ir"]["update"] > data["ir"]["law"] > 0  # the design's own harness
        assert "lean_update_vs_lee_ir" not in data["ratios"]  # the lean variant: paper's only


@pytest.mark.skipif(bool(shutil.which("qemu-system-arm") is None
                         or shutil.which("arm-none-eabi-gcc") is None),
                    reason="missing arm-none-eabi-gcc or qemu-system-arm")  # fmt: skip
def test_embedded_measures_a_user_design(tmp_path: Path) -> None:
    """The float32-only lean design on the emulated M4F: same statuses as its host build, within
    the float32 bound of its own symbolic model."""
    from hqsym import embedded

    design = load_design(ROOT / "examples" / "designs" / "lean_embedded.toml")
    r = embedded.measure(tmp_path, design)
    assert r.design == f"lean ({design.digest()})" and r.options == {}
    assert r.exit_code == 0 and r.statuses_match_host
    assert r.max_rel_error_vs_double < 1e-4  # docs/designs.md: float32 bound ~1e-5
    assert r.double_symbols == [] and r.heap_symbols == []
    # the law's flat entry (its body inlined into lean_control_law_flat_f32 or not)
    assert any(k.startswith("lean_control_law") for k in r.breakdown_typical)
    with pytest.raises(DesignError, match="emits double only"):
        embedded.measure(tmp_path, Design(default_design().spec, prefix="dbl",
                                          precisions=("double",)))  # fmt: skip


def test_studies_fly_the_user_design_in_the_workers(tmp_path: Path) -> None:
    """The global study's worker processes load the design from its file: each row equals the
    same scenario flown in this process with that design, and differs from the paper's."""
    from hqsym import studies
    from hqsym.sim import position_error, simulate

    design = load_design(ROOT / "examples" / "designs" / "blended_pd.py")
    got = studies.global_study(tmp_path, n=3, duration=2.0, workers=2, design=design)
    rows = (tmp_path / "global_study.csv").read_text().splitlines()[1:]
    assert got["n"] == 3 and len(rows) == 3
    for i, line in enumerate(rows):
        final = float(line.split(",")[7])
        mine = position_error(simulate(studies._random_scenario(i, 0, 2.0, design), "c"))[-1]
        paper = position_error(simulate(studies._random_scenario(i, 0, 2.0, None), "c"))[-1]
        assert final == pytest.approx(mine, rel=1e-12, abs=1e-15)
        assert abs(mine - paper) > 1e-6
    api_only = Design(design.spec, prefix="apionly")
    with pytest.raises(ValueError, match="not loaded from a file"):
        studies.global_study(tmp_path, n=1, design=api_only)


@needs_cmake
def test_find_package_by_the_designs_prefix(tmp_path: Path) -> None:
    """An installed user's design is found by its prefix (docs/firmware.md): find_package(mine)
    gives mine::runtime_f32, and a consumer built against it initialises the controller."""
    src = _write_design(tmp_path)
    out = tmp_path / "out"
    assert _cli("generate", "--design", str(src), "--out", str(out)).returncode == 0
    build, inst = tmp_path / "b", tmp_path / "inst"
    for cmd in (["cmake", "-S", str(ROOT / "c_runtime"), "-B", str(build),
                 f"-DHQSYM_GENERATED_DIR={out}", "-DHQSYM_BUILD_SHARED=OFF"],
                ["cmake", "--build", str(build), "-j2"],
                ["cmake", "--install", str(build), "--prefix", str(inst)]):  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr
    cons = tmp_path / "cons"
    cons.mkdir()
    (cons / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.16)\nproject(cons C)\nfind_package(mine REQUIRED)\n"
        "add_executable(cons main.c)\ntarget_link_libraries(cons PRIVATE mine::runtime_f32)\n"
    )
    (cons / "main.c").write_text(
        '#include "mine_runtime.h"\nint main(void) { mine_params_t p; mine_controller_t c;\n'
        "  mine_params_default(&p); return mine_init(&c, &p) == MINE_OK ? 0 : 1; }\n"
    )
    cb = tmp_path / "cb"
    for cmd in (["cmake", "-S", str(cons), "-B", str(cb), f"-DCMAKE_PREFIX_PATH={inst}"],
                ["cmake", "--build", str(cb)]):  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr
    assert subprocess.run([str(cb / "cons")]).returncode == 0

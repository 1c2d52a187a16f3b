"""Trust boundary: what a user writes or points hqsym at cannot make it pass what it did not check,
write where it was not asked to, or generate C that its own float32 runtime rejects."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hqsym import codegen
from hqsym.design import Design, default_design

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hqsym.cli", *args], capture_output=True,
                          text=True, cwd=cwd)  # fmt: skip


def _one_line(proc: subprocess.CompletedProcess[str], code: int = 2) -> str:
    assert proc.returncode == code, (proc.returncode, proc.stdout[-500:], proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def _last_line(proc: subprocess.CompletedProcess[str], code: int = 2) -> str:
    """An error found once the work has started: the last stderr line, after progress lines
    only (``hqsym CMD: ...``, never a traceback or another error)."""
    assert proc.returncode == code, (proc.returncode, proc.stdout[-500:], proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert lines and "Traceback" not in proc.stderr, proc.stderr
    assert all(ln.startswith("hqsym ") and ": error: " not in ln for ln in lines[:-1]), lines
    return lines[-1]


# ---------------------------------------------------------------- design files ------------


@pytest.mark.parametrize(
    "body,expect",
    [("import sys\nsys.exit(0)\n", "sys.exit(0)"),
     ("import sys\nsys.exit()\n", "sys.exit(None)"),
     ("raise KeyboardInterrupt\n", "KeyboardInterrupt"),
     ("raise GeneratorExit('bye')\n", "GeneratorExit: bye")],
)  # fmt: skip
def test_no_exit_while_importing_a_design_passes_for_a_result(
    tmp_path: Path, body: str, expect: str
) -> None:
    """A design that exits or raises a BaseException at import: every command that loads it
    says so in one line, exit 2 (before: verify and generate --check exited 0, silently)."""
    (tmp_path / "d.py").write_text(body)
    (tmp_path / "out").mkdir()
    for args in (["verify", "--design", "d.py"], ["generate", "--design", "d.py", "--check",
                 "--out", "out"], ["generate", "--design", "d.py", "--out", "g"],
                 ["simulate", "paper", "--design", "d.py", "--out", "s"]):  # fmt: skip
        line = _one_line(_cli(*args, cwd=tmp_path))
        assert "d.py" in line and expect in line, (args, line)
    assert not (tmp_path / "g").exists()


def test_a_design_imports_a_module_beside_it(tmp_path: Path) -> None:
    (tmp_path / "mylaws.py").write_text(
        textwrap.dedent("""
        from hqsym.position_law import SaturatedPD
        class MyLaw(SaturatedPD):
            name = "my_law"
    """)
    )
    (tmp_path / "d.py").write_text(
        textwrap.dedent("""
        from mylaws import MyLaw
        from hqsym.controller import ControllerSpec
        from hqsym.design import Design
        DESIGN = Design(spec=ControllerSpec(law=MyLaw()), prefix="mine")
    """)
    )
    proc = _cli("generate", "--design", "d.py", "--out", "out", "--no-verify", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "mylaws" not in sys.modules  # the folder left the import path after loading
    assert str(tmp_path) not in sys.path


# ---------------------------------------------------------------- generate owns its folder -


def test_generate_never_writes_through_a_symlink(tmp_path: Path) -> None:
    outside = tmp_path / "precious.c"
    outside.write_text("/* mine */\n")
    out = tmp_path / "out"
    codegen.generate(out)
    (out / "hqsym_runtime.c").unlink()
    (out / "hqsym_runtime.c").symlink_to(outside)
    line = _one_line(_cli("generate", "--out", str(out), "--no-verify"))
    assert "hqsym_runtime.c" in line and "symbolic link" in line
    assert outside.read_text() == "/* mine */\n"
    # a folder where a file belongs: generate and --check say so, exit 2
    (out / "hqsym_runtime.c").unlink()
    (out / "hqsym_runtime.c").mkdir()
    assert "hqsym_runtime.c" in _one_line(_cli("generate", "--out", str(out), "--no-verify"))
    assert "hqsym_runtime.c" in _one_line(_cli("generate", "--check", "--out", str(out)))


def test_a_users_design_without_out_lands_beside_its_file(tmp_path: Path) -> None:
    (tmp_path / "d.py").write_text(
        'from hqsym.design import Design\nDESIGN = Design(prefix="own")\n'
    )
    before = sorted(p.name for p in (ROOT / "generated").iterdir())
    proc = _cli("generate", "--design", str(tmp_path / "d.py"), "--no-verify", cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "own_generated" / "own_runtime.c").is_file()
    assert sorted(p.name for p in (ROOT / "generated").iterdir()) == before


def test_regenerating_with_fewer_precisions_removes_the_others(tmp_path: Path) -> None:
    both = Design(prefix="prec")
    f32 = Design(prefix="prec", precisions=("float32",))
    out = tmp_path / "out"
    codegen.generate(out, both)
    assert (out / "prec_control_law.c").is_file()
    codegen.generate(out, f32)
    assert not (out / "prec_control_law.c").exists() and (out / "prec_control_law_f32.c").exists()
    assert codegen.check(out, f32) == ""
    # a file the manifest lists that is gone: --check reports it
    (out / "prec_control_law_f32.c").unlink()
    assert "prec_control_law_f32.c" in codegen.check(out, f32)


# ---------------------------------------------------------------- defaults in every precision


@pytest.mark.parametrize(
    "defaults,name",
    [({"b_max": 0.99999999, "z_max": 20.0}, "b_max"), ({"b_max": 1e-300}, "b_max")],
)
def test_defaults_invalid_in_float32_are_refused(
    tmp_path: Path, defaults: dict[str, float], name: str
) -> None:
    """Valid in double, not in float32: generate refuses, naming the parameter (before: the
    first generated, then the float32 init returned ERR_PARAM; the second broke the float32
    build with -Werror=overflow)."""
    (tmp_path / "d.py").write_text(
        f"from hqsym.design import Design\nDESIGN = Design(prefix='f', defaults={defaults!r})\n"
    )
    line = _one_line(_cli("generate", "--design", "d.py", "--out", "o", cwd=tmp_path))
    assert name in line and "float32" in line
    Design(prefix="f", defaults=defaults).check_params(
        Design(prefix="f", defaults=defaults).default_params()
    )  # valid in double
    only_double = Design(prefix="f", defaults=defaults, precisions=("double",))
    assert codegen.render(only_double)  # a double-only design is not held to float32


def test_python_float32_rules_agree_with_the_float32_init() -> None:
    """check_params(precision="float32") accepts exactly what the compiled float32 init accepts,
    on parameter sets placed at the rules' boundaries (where rounding decides)."""
    from hqsym.runtime import CController

    d = default_design()
    rng = np.random.default_rng(7)
    base = d.default_params()
    disagree = []
    n_rejected = 0
    for _ in range(400):
        K = float(rng.choice([1.0, 0.7, 2.5]))
        b_max = float(K * (1 - 10.0 ** rng.uniform(-9, -5)) if rng.random() < 0.5
                      else K * rng.uniform(0, 1))  # fmt: skip
        z_max = float(rng.choice([0.0, 20.0, float(np.arctanh(min(b_max / K, 0.999999)) * K)]))
        b1_max = float(rng.choice([0.0, b_max * (1 + 1e-8), b_max * 2 + 1e-3]))
        p = base.replace(K=K, b_max=b_max, z_max=z_max, b1_max=b1_max)
        try:
            d.check_params(p)
        except ValueError:
            continue  # invalid already in double
        try:
            d.check_params(p, "float32")
            python_ok = True
        except ValueError:
            python_ok = False
            n_rejected += 1
        try:
            CController(p, variant="float32")
            c_ok = True
        except ValueError:
            c_ok = False
        if python_ok != c_ok:
            disagree.append((p.K, p.b_max, p.z_max, p.b1_max, python_ok, c_ok))
    assert disagree == []
    assert n_rejected > 20  # the sample reaches the float32 boundary


# ---------------------------------------------------------------- generate runs verify ----

BROKEN = """
import casadi as ca
from hqsym.controller import ControllerSpec
from hqsym.design import Design
from hqsym.position_law import SaturatedPD


class Broken(SaturatedPD):
    name = "broken"

    def Vbar0(self, p0, v0, P):
        return -super().Vbar0(p0, v0, P)  # not positive definite


DESIGN = Design(spec=ControllerSpec(law=Broken()), prefix="broken")
"""


def test_generate_refuses_a_design_verify_rejects(tmp_path: Path) -> None:
    (tmp_path / "b.py").write_text(BROKEN)
    line = _one_line(_cli("generate", "--design", "b.py", "--out", "o", cwd=tmp_path), code=1)
    assert "fails verify" in line and "--no-verify" in line
    assert not (tmp_path / "o").exists()
    proc = _cli("generate", "--design", "b.py", "--out", "o", "--no-verify", cwd=tmp_path)
    assert proc.returncode == 0 and (tmp_path / "o" / "broken_runtime.c").is_file()


# ---------------------------------------------------------------- verify searches ---------

SUBTLE = ROOT / "tests" / "data" / "subtle_vbar0.py"


def test_verify_searches_and_catches_the_subtle_vbar0_at_small_n() -> None:
    """Vbar0 with kv/2 |v0|^2 where kp/2 belongs: W0 < 0 only in a thin part of the space.
    Sampling alone caught it in 4 of these 40 runs; with the search every run fails
    w0_nonnegative, whatever n and seed."""
    from hqsym.design import load_design
    from hqsym.verify import verify

    d = load_design(SUBTLE)
    for n in (20, 50):
        for seed in range(20):
            assert "w0_nonnegative" in verify(d, n=n, seed=seed, compiled=False).failed(), (n, seed)


def _subtle_w0(p0: np.ndarray, v0: np.ndarray, kp: float, kv: float, L: float) -> float:
    """W0 = -<grad Vbar0, [v0; ubar0]> of the subtle law, in numpy, the gradient by central
    differences: independent of CasADi and of verify."""

    def vbar(x: np.ndarray) -> float:
        s = kp * x[:3] + kv * x[3:]
        y = np.abs(s / L)
        logcosh = y + np.log1p(np.exp(-2 * y)) - np.log(2.0)
        return float(np.sum(L**2 * logcosh) + kv / 2 * x[3:] @ x[3:])

    x = np.r_[p0, v0]
    grad = np.zeros(6)
    for i in range(6):
        h = 1e-6 * max(1.0, abs(x[i]))
        e = np.zeros(6)
        e[i] = h
        grad[i] = (vbar(x + e) - vbar(x - e)) / (2 * h)
    u = -L * np.tanh((kp * p0 + kv * v0) / L)
    return float(-grad @ np.r_[v0, u])


def test_the_counterexample_really_violates_w0(tmp_path: Path) -> None:
    import json

    out = tmp_path / "v.json"
    proc = _cli("verify", "--design", str(SUBTLE), "-n", "50", "--json", str(out))
    assert proc.returncode == 1
    assert "w0_nonnegative" in proc.stdout and "worst at p0 = [" in proc.stdout
    rows = {r["name"]: r for r in json.loads(out.read_text())["rows"]}
    ce = rows["w0_nonnegative"]["counterexample"]
    P = ce["params"]
    w0 = _subtle_w0(np.array(ce["p0"]), np.array(ce["v0"]), P["kp"], P["kv"], P["L"])
    assert w0 < -1e-6, w0
    # every Lyapunov row names its worst state with every input
    for name in ("lyapunov_identity", "lyapunov_boundary"):
        ce = rows[name]["counterexample"]
        assert {"p0", "v0", "z", "h", "b1", "q", "reference", "params"} <= set(ce)


def test_verify_rejects_a_negative_seed() -> None:
    assert "--seed -1" in _one_line(_cli("verify", "--seed", "-1"))


# ---------------------------------------------------------------- the cache ---------------

POISON = """
import os, sys
import numpy as np
from hqsym.design import load_design
from hqsym.runtime import CController, design_dir, build_library
d = load_design(sys.argv[1])
print(design_dir(d))
print(build_library("double", design=d))
ctl = CController(design=d)
sp = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
ms = np.r_[0.1, 0, 0, 0, 0, 0, 1.0, 0, 0, 0]
print(repr(ctl.update(sp, ms, 0.002).T))
"""


def _poison_run(tmp_path: Path, design: Path) -> list[str]:
    import os

    env = dict(os.environ, HQSYM_BUILD_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", POISON, str(design)], capture_output=True,
                          text=True, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split("\n")


def test_a_poisoned_cache_is_regenerated_and_rebuilt(tmp_path: Path) -> None:
    """An edited cached control law (T doubled), a deleted cached .c, a truncated .so: each is
    detected by its sha256 and rebuilt, never used (before: the edited law was compiled and
    used by eval, simulate and CController; the others were exit 3)."""
    design = tmp_path / "d.py"
    design.write_text('from hqsym.design import Design\nDESIGN = Design(prefix="poison")\n')
    folder, lib, thrust = _poison_run(tmp_path, design)[:3]
    law = Path(folder) / "poison_control_law.c"
    text = law.read_text()
    edited = text.replace("out[0]=", "out[0]=2.*", 1)  # the thrust, doubled
    assert edited != text
    law.write_text(edited)
    assert _poison_run(tmp_path, design)[2] == thrust  # regenerated: the same thrust
    assert law.read_text() == text
    (Path(folder) / "poison_runtime.c").unlink()
    assert _poison_run(tmp_path, design)[2] == thrust
    Path(lib).write_bytes(Path(lib).read_bytes()[:1000])  # truncated
    assert _poison_run(tmp_path, design)[2] == thrust
    assert Path(lib).stat().st_size > 1000


def _eval_c(tmp_path: Path, src: Path) -> subprocess.CompletedProcess[str]:
    """``hqsym eval --backend c SRC`` in a fresh process, the build cache in ``tmp_path``."""
    env = dict(os.environ, HQSYM_BUILD_DIR=str(tmp_path / "cache"))
    return subprocess.run([sys.executable, "-m", "hqsym.cli", "eval", "--backend", "c",
                           str(src)], capture_output=True, text=True, env=env)  # fmt: skip


def _reseal(lib: Path, data: bytes) -> None:
    """Write ``data`` as the cached library and its seal (its sha256) to match, as a corrupted
    cache or an attacker would."""
    lib.write_bytes(data)
    Path(f"{lib}.sha256").write_text(hashlib.sha256(data).hexdigest() + "\n")


def _elf_problem(data: bytes) -> str | None:
    try:
        from hqsym.runtime import elf_problem
    except ImportError:  # (before the check existed: the end-to-end part alone)
        return None
    return elf_problem(data)


def test_a_truncated_library_whose_seal_matches_is_rebuilt(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    """A cached runtime cut short (half of it; just short of its end) with its seal rewritten to
    the cut file's sha256, and one whose ELF header names another machine: each is found before
    the loader maps it, rebuilt, and eval's output is the same bytes (before: the cut library was
    mapped and the process died of SIGBUS, exit 135, nothing on stderr)."""
    from hqsym.evaluate import INPUT_COLUMNS
    from tests.conftest import random_law_inputs

    src = tmp_path / "in.csv"
    table = np.hstack(random_law_inputs(rng, 20))
    src.write_text(",".join(INPUT_COLUMNS) + "\n"
                   + "".join(",".join(map(repr, r)) + "\n" for r in table.tolist()))  # fmt: skip
    first = _eval_c(tmp_path, src)
    assert first.returncode == 0 and first.stdout.count("\n") == 21, first.stderr
    (lib,) = (tmp_path / "cache").glob("libhqsym-*.so")
    whole = lib.read_bytes()
    assert _elf_problem(whole) is None
    other_machine = whole[:18] + (40).to_bytes(2, "little") + whole[20:]  # EM_ARM
    assert _elf_problem(other_machine) is None  # whole: the loader refuses it, then a rebuild
    for data in (whole[: len(whole) // 2], whole[:-100], other_machine):
        _reseal(lib, data)
        again = _eval_c(tmp_path, src)
        assert again.returncode == 0, (again.returncode, again.stderr)  # no signal, no error
        assert again.stdout == first.stdout
        rebuilt = lib.read_bytes()  # rebuilt and sealed anew
        assert len(rebuilt) == len(whole) and _elf_problem(rebuilt) is None
        assert Path(f"{lib}.sha256").read_text().strip() == hashlib.sha256(rebuilt).hexdigest()
    # every cut of the file is refused by the check (a stride of 61 bytes, and the last bytes)
    from hqsym.runtime import elf_problem

    cuts = [*range(0, len(whole), 61), *range(len(whole) - 64, len(whole))]
    assert [n for n in cuts if elf_problem(whole[:n]) is None] == []
    assert "truncated" in str(elf_problem(whole[:-100]))


def test_the_casadi_prefix_is_refused(tmp_path: Path) -> None:
    (tmp_path / "d.py").write_text(
        'from hqsym.design import Design\nDESIGN = Design(prefix="casadi")\n'
    )
    line = _one_line(_cli("generate", "--design", "d.py", cwd=tmp_path))
    assert "d.py" in line and "'casadi' is reserved" in line


def test_a_closed_stdout_is_one_line() -> None:
    proc = subprocess.run(f"{sys.executable} -m hqsym.cli verify -n 10 >&-", shell=True,
                          capture_output=True, text=True)  # fmt: skip
    assert "stdout is closed" in _one_line(proc)


def test_a_full_disk_is_one_line(tmp_path: Path) -> None:
    """A file-size limit (``ulimit -f``; a full disk fails the same way): simulate says so in one
    line naming the file, exit 2, and leaves no partial file (before: exit 3, and a truncated
    CSV). Every file is written atomically: a temporary file beside it, renamed when complete."""
    out = tmp_path / "o"
    proc = subprocess.run(f"ulimit -f 8; {sys.executable} -m hqsym.cli simulate paper "
                          f"--duration 1 --out {out}", shell=True, capture_output=True,
                          text=True)  # fmt: skip
    line = _last_line(proc)
    assert "paper_h0_plus.csv" in line and "File too large" in line, line
    assert list(out.iterdir()) == []  # neither the CSV nor its temporary file


@pytest.mark.parametrize("command", [["verify", "-n", "10", "--json"],
                                     ["simulate", "paper", "--duration", "0.5",
                                      "--out"]])  # fmt: skip
def test_named_outputs_replace_their_file_never_write_through_it(
    tmp_path: Path, command: list[str]
) -> None:
    """``--json FILE`` and the files under ``--out``: a symbolic link at the name is replaced by
    the new file, its target left alone; a previous file survives a failed run whole."""
    target = tmp_path / "target.txt"
    target.write_text("keep me\n")
    if command[0] == "verify":
        link = tmp_path / "report.json"
        arg = link
    else:
        (tmp_path / "out").mkdir()
        link = tmp_path / "out" / "paper_h0_plus.csv"
        arg = tmp_path / "out"
    link.symlink_to(target)
    proc = _cli(*command, str(arg))
    assert proc.returncode == 0, proc.stderr
    assert target.read_text() == "keep me\n" and not link.is_symlink() and link.stat().st_size > 100
    before = link.read_bytes()
    proc = subprocess.run(f"ulimit -f 1; {sys.executable} -m hqsym.cli {' '.join(command)} {arg}",
                          shell=True, capture_output=True, text=True)  # fmt: skip
    assert "File too large" in _last_line(proc)
    assert link.read_bytes() == before
    assert not [p for p in link.parent.iterdir() if p.name.startswith(".")]


# ---------------------------------------------------------------- the bindings (child process)

BINDINGS = r"""
import numpy as np
from hqsym.runtime import CController, CLee, law_eval
from hqsym.step import ReferenceController, RuntimeOptions, Status
from hqsym.params import Params

SP = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
MS = np.r_[0.1, 0, 0, 0, 0, 0, 1.0, 0, 0, 0]

def refuses(fn, *words):
    try:
        fn()
    except ValueError as exc:
        for w in words:
            assert w in str(exc), (w, str(exc))
        return
    raise AssertionError(f"accepted: {words}")

# 1. ReferenceController validates exactly as CController does
for make in (CController, ReferenceController):
    c = make()
    refuses(lambda: c.update(SP, MS, "0.002"), "dt")
    refuses(lambda: c.update(SP, MS, True), "dt")
    refuses(lambda: c.update(SP.astype(str), MS, 0.002), "setpoint")
    refuses(lambda: c.update(SP + 0j, MS, 0.002), "setpoint", "complex")
    refuses(lambda: c.update(SP[:5], MS, 0.002), "setpoint", "shape")
    refuses(lambda: c.update(np.ma.masked_array(SP), MS, 0.002), "setpoint", "masked")
    refuses(lambda: c.update(SP, np.ma.masked_array(MS, mask=[1] + [0] * 9), 0.002),
            "measurement", "masked")
    assert c.monitor["n_updates"] == 0  # no refused call counts

# 2. the stale check compares bits: alternating +0.0 / -0.0 is a moving sensor, in both
for make in (CController, ReferenceController):
    c = make(options=RuntimeOptions(stale_time=0.01))
    for k in range(40):
        ms = MS.copy()
        ms[1] = 0.0 if k % 2 else -0.0
        assert c.update(SP, ms, 0.002).status == Status.OK, (make.__name__, k)

# 3. law_eval refuses what the runtime refuses, normalises a near-unit quaternion
ref, meas, state = SP[None, :], MS[None, :], np.r_[0, 0, 0, 1.0, 0, 0, 0][None, :]
p = Params()
base = law_eval(ref, meas, state, p, "double")["T"][0, 0]
for what, r, m, s, words in [
    ("q = 0", ref, np.r_[MS[:6], 0, 0, 0, 0][None, :], state, ("meas", "norm")),
    ("|q| = 2", ref, np.r_[MS[:6], 2.0, 0, 0, 0][None, :], state, ("meas", "norm")),
    ("|qd| = 0.5", np.r_[SP[:12], 0.5, 0, 0, 0, SP[16:]][None, :], meas, state, ("ref", "norm")),
    ("h = 0.5", ref, meas, np.r_[0, 0, 0, 0.5, 0, 0, 0][None, :], ("state", "h = 0.5")),
    ("p = 1e200", ref, np.r_[1e200, MS[1:]][None, :], state, ("meas", "bound")),
    ("z = 1e7", ref, meas, np.r_[1e7, 0, 0, 1.0, 0, 0, 0][None, :], ("state", "bound")),
]:
    refuses(lambda: law_eval(r, m, s, p, "double"), *words)
q = np.r_[MS[:6], 1.05, 0, 0, 0][None, :]
assert law_eval(ref, q, state, p, "double")["T"][0, 0] == base
big = np.r_[MS[:6], 1e308, 1e308, 1e308, 1e308][None, :]
refuses(lambda: law_eval(ref, big, state, p, "double"), "norm")  # 2e308: no overflow, refused

# 4. CLee: a NaN gyro is a rejected measurement; m <= 0 is refused
lee = CLee()
st, T, tau = lee.update_torque(SP, MS, np.array([np.nan, 0, 0]))
assert st == Status.ERR_MEASUREMENT and np.all(np.isfinite(tau))
refuses(lambda: CLee(m=-1.0), "m")
refuses(lambda: CLee(m=0.0), "m")
refuses(lambda: CLee(kx=float("nan")), "kx")

# 5. status_text refuses an unknown status
c = CController()
assert c.status_text(Status.ERR_DT)
refuses(lambda: c.status_text(2**40), "not a hqsym status")
refuses(lambda: c.status_text(-1), "not a hqsym status")
print("OK")
"""


def test_the_bindings_refuse_what_the_runtime_refuses() -> None:
    """In a child process (a binding that misbehaves can crash its interpreter)."""
    proc = subprocess.run([sys.executable, "-c", BINDINGS], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == "OK", proc.stderr[-3000:]


# ---------------------------------------------------------------- eval: what it reads ----------


def _law_rows(n: int, seed: int = 3) -> list[list[float]]:
    from tests.conftest import random_law_inputs

    refs, meas, states = random_law_inputs(np.random.default_rng(seed), n)
    return np.hstack([refs, meas, states]).tolist()


def _eval_bytes(data: bytes, **kw: object) -> bytes:
    import io

    from hqsym import evaluate
    from hqsym.params import Params

    out = io.BytesIO()
    evaluate.eval_file(io.BytesIO(data), out, Params(), backend="c", **kw)  # type: ignore[arg-type]
    return out.getvalue()


def _csv_text(header: list[str], rows: list[list[str]], end: str = "\n") -> str:
    return end.join([",".join(header)] + [",".join(r) for r in rows]) + end


def test_eval_reads_cr_only_line_ends_as_the_csv_module_does(tmp_path: Path) -> None:
    """A file with ``\\r`` alone as its line end (old Mac, some exporters) gives the same output
    as the ``\\n`` file, through the chunked reader and the CLI (before: exit 3)."""
    from hqsym.evaluate import INPUT_COLUMNS

    rows = [[repr(v) for v in r] for r in _law_rows(40)]
    lf = _csv_text(list(INPUT_COLUMNS), rows).encode()
    cr = _csv_text(list(INPUT_COLUMNS), rows, "\r").encode()
    want = _eval_bytes(lf)
    assert want.count(b"\n") == 41
    for chunk in (None, 1_500, 400):
        assert _eval_bytes(cr, chunk_bytes=chunk) == want, chunk
    (tmp_path / "cr.csv").write_bytes(cr)
    proc = subprocess.run([sys.executable, "-m", "hqsym.cli", "eval", "--backend", "c",
                           str(tmp_path / "cr.csv")], capture_output=True)  # fmt: skip
    assert proc.returncode == 0 and proc.stdout == want, proc.stderr


@pytest.mark.parametrize("cell", ["\u0661", "\uff11", "\u00a00.5", "0.5\u00a0", "1\u20095",
                                  "\u06f2.5", "0.5\u3000", "1 5"])  # fmt: skip
def test_eval_refuses_non_ascii_digits_and_spaces_inside_numbers(cell: str) -> None:
    """Python's ``float`` reads ``'\\u0661'`` (Arabic-Indic one) and ``'\\uff11'`` (full-width
    one) and strips a no-break space; the input format is plain ASCII decimals: each is refused,
    naming the row and column, whether the chunk reaches polars or the exact parser. ASCII
    spaces and tabs around a number stay allowed."""
    from hqsym.evaluate import INPUT_COLUMNS, InputError

    rows = [[repr(v) for v in r] for r in _law_rows(5)]
    k = INPUT_COLUMNS.index("v_y")
    rows[3][k] = cell
    data = _csv_text(list(INPUT_COLUMNS), rows).encode()
    with pytest.raises(InputError, match=r"row 4, column v_y: .* not a (plain decimal )?number"):
        _eval_bytes(data)
    padded = [r.copy() for r in rows]
    padded[3][k] = " \t0.5 "
    plain = [r.copy() for r in rows]
    plain[3][k] = "0.5"
    assert _eval_bytes(_csv_text(list(INPUT_COLUMNS), padded).encode()) == _eval_bytes(
        _csv_text(list(INPUT_COLUMNS), plain).encode()
    )


def test_eval_cuts_chunks_at_record_boundaries_not_inside_quotes() -> None:
    """A quoted cell of an ignored column holding line ends (``\\n``, ``\\r\\n``, ``\\r``) and
    doubled quotes: at every chunk size from 60 bytes up, so that a chunk boundary falls at every
    byte of every such cell, the output equals the one-chunk output (before: rejected when the
    boundary fell inside the cell)."""
    from hqsym.evaluate import INPUT_COLUMNS

    header = ["note", *INPUT_COLUMNS]
    notes = ['"one\nline, two"', '"a ""quoted""\r\nword"', "plain", '"cr\ronly"', '""', '"\n"']
    rows = [[notes[i % len(notes)], *(repr(v) for v in r)] for i, r in enumerate(_law_rows(12))]
    data = _csv_text(header, rows).encode()
    want = _eval_bytes(data)
    assert want.count(b"\n") == 13
    for chunk in range(60, 1_400, 7):
        assert _eval_bytes(data, chunk_bytes=chunk) == want, chunk


@pytest.mark.parametrize("scale", [1e308, 1.7976931348623157e308, 1e-300, 5e-324, 3.0])
def test_every_finite_nonzero_quaternion_normalises(scale: float) -> None:
    """``q = scale (1, 1, 1, 1)`` normalises to ``(1, 1, 1, 1)/2`` exactly, for every finite
    ``scale``: the components are scaled by the largest before squaring (before: 1e308 overflowed
    and gave a silently wrong result); the output equals the unit quaternion's bit for bit."""
    from hqsym.evaluate import INPUT_COLUMNS

    rows = _law_rows(4)
    unit = [r.copy() for r in rows]
    big = [r.copy() for r in rows]
    for name in ("qd", "q"):
        k = INPUT_COLUMNS.index(f"{name}_w")
        for r_unit, r_big in zip(unit, big, strict=True):
            r_unit[k : k + 4] = [0.5] * 4
            r_big[k : k + 4] = [scale] * 4
    text = [_csv_text(list(INPUT_COLUMNS), [[repr(v) for v in r] for r in t]) for t in (unit, big)]
    assert _eval_bytes(text[1].encode()) == _eval_bytes(text[0].encode())


def test_eval_refuses_a_stdout_that_is_its_input(tmp_path: Path) -> None:
    """``hqsym eval in.csv 1<>in.csv`` and ``>> in.csv``: exit 2, one line, before anything is
    read or written; the input is unchanged (before: destroyed)."""
    from hqsym.evaluate import INPUT_COLUMNS

    src = tmp_path / "in.csv"
    data = _csv_text(list(INPUT_COLUMNS), [[repr(v) for v in r] for r in _law_rows(3)]).encode()
    src.write_bytes(data)
    for redirect in ("1<>", ">>"):
        proc = subprocess.run(f"{sys.executable} -m hqsym.cli eval {src} {redirect}{src}",
                              shell=True, capture_output=True, text=True)  # fmt: skip
        assert "standard output is the input file" in _one_line(proc)
        assert src.read_bytes() == data


def test_eval_errors_name_the_file_that_failed(tmp_path: Path) -> None:
    """A cache that cannot be written names the cache, not the input (before: the input was
    blamed); an unreadable input names the input; a failed stdout names the standard output."""
    from hqsym.evaluate import INPUT_COLUMNS

    src = tmp_path / "in.csv"
    src.write_text(_csv_text(list(INPUT_COLUMNS), [[repr(v) for v in r] for r in _law_rows(3)]))
    blocker = tmp_path / "cache-is-a-file"
    blocker.write_text("")
    design = ROOT / "tests" / "data" / "subtle_vbar0.py"  # any design not yet in that cache
    proc = subprocess.run([sys.executable, "-m", "hqsym.cli", "eval", "--backend", "c",
                           "--design", str(design), str(src)], capture_output=True, text=True,
                          env={**os.environ, "HQSYM_BUILD_DIR": str(blocker)})  # fmt: skip
    line = _one_line(proc)
    assert str(blocker) in line and "build cache" in line and str(src) not in line, line
    folder = tmp_path / "a-folder.csv"
    folder.mkdir()
    line = _one_line(_cli("eval", str(folder)))
    assert str(folder) in line and "Is a directory" in line, line
    if Path("/dev/full").exists():
        proc = subprocess.run(f"{sys.executable} -m hqsym.cli eval {src} > /dev/full",
                              shell=True, capture_output=True, text=True)  # fmt: skip
        line = _one_line(proc)
        assert "<stdout>" in line and "No space left" in line and str(src) not in line, line

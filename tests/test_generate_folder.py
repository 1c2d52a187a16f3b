"""What `hqsym generate` leaves in its folder, on every path a user takes: concurrent generates into
one folder (the folder lock), and the regenerate command each stamped file carries, from the folder
the file is in."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
from pathlib import Path

from hqsym import codegen

ROOT = Path(__file__).resolve().parents[1]
BLEND = ROOT / "examples" / "designs" / "blended_pd.py"


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hqsym.cli", *args], capture_output=True,
                          text=True, cwd=cwd)  # fmt: skip


# ---- the folder lock -------------------------------------------------------------------------


def _try_lock(folder: Path) -> bool:
    """Whether an exclusive flock on ``folder`` can be taken right now (a separate open file
    description, so it conflicts even with a lock held by this process)."""
    import fcntl

    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True


def test_the_folder_lock_makes_a_second_locker_wait(tmp_path: Path) -> None:
    """While one holder has the lock, a second cannot take it (non-blocking attempt refused) and a
    blocking second locker enters only after the first has left; a shared lock (check's) also
    waits for an exclusive one, and two shared locks coexist."""
    events: list[str] = []
    probes: list[bool] = []

    def second(shared: bool) -> None:
        probes.append(_try_lock(tmp_path))  # the first holds it: refused
        with codegen.folder_lock(tmp_path, shared=shared):
            events.append("second in")

    for shared in (False, True):
        events.clear()
        probes.clear()
        with codegen.folder_lock(tmp_path):
            t = threading.Thread(target=second, args=(shared,))
            t.start()
            t.join(timeout=0.5)  # whatever the scheduling, it cannot be inside yet
            events.append("first out")
        t.join()
        assert probes == [False]
        assert events == ["first out", "second in"]
    assert _try_lock(tmp_path)  # released
    with codegen.folder_lock(tmp_path, shared=True), codegen.folder_lock(tmp_path, shared=True):
        assert not _try_lock(tmp_path)  # two readers at once, a writer kept out


def test_generate_holds_the_lock_for_the_whole_write(tmp_path: Path, monkeypatch) -> None:
    """Every file generate writes, and every file it removes, is written or removed while the
    folder is locked: a probe at each write finds the lock taken."""
    out = tmp_path / "g"
    codegen.generate(out, crazyflie=True)
    seen: list[bool] = []
    write = codegen._write_atomic

    def probing(path: Path, data: bytes) -> None:
        seen.append(_try_lock(out))
        write(path, data)

    monkeypatch.setattr(codegen.files, "_write_atomic", probing)
    unlink = Path.unlink

    def probing_unlink(self: Path, missing_ok: bool = False) -> None:
        if out in self.parents:
            seen.append(_try_lock(out))
        unlink(self, missing_ok=missing_ok)

    monkeypatch.setattr(Path, "unlink", probing_unlink)
    paths = codegen.generate(out, crazyflie=False)  # writes the set, removes the adapter
    assert len(seen) > len(paths) and not any(seen)  # every write and removal under the lock
    assert not (out / "crazyflie").exists()  # the adapter's files and its emptied folders gone
    assert _try_lock(out)


def test_concurrent_generates_into_one_folder_leave_a_consistent_set(tmp_path: Path) -> None:
    """Pairs of `hqsym generate` (one with --crazyflie, one without) started at once into one new
    folder: each pair leaves a folder that `generate --check` passes, with the adapter's files
    there exactly when the manifest records the option. The lock serialises the two runs, so
    either order ends with the adapter (the run without the flag keeps the recorded option when it
    comes second, and finds a new folder when it comes first); the race (one run reading the
    manifest while the other writes) cannot happen by construction, which the lock tests above
    show deterministically. Three pairs are here to show the two processes really do contend
    for one folder and finish, not to sample a race: before the lock, one pair in nine failed."""
    for i in range(3):
        out = tmp_path / f"g{i}"
        cmd = [sys.executable, "-m", "hqsym.cli", "generate", "--no-verify", "--out", str(out)]
        procs = [
            subprocess.Popen(
                [*cmd, *flags], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
            )  # fmt: skip
            for flags in (["--crazyflie"], [])
        ]
        for p in procs:
            _, err = p.communicate(timeout=300)
            assert p.returncode == 0, err
        check = _cli("generate", "--check", "--out", str(out))
        assert check.returncode == 0, check.stdout[-3000:] + check.stderr
        assert codegen.check(out, crazyflie=True) == ""
        manifest = json.loads((out / codegen.MANIFEST).read_text())
        assert manifest["options"]["crazyflie"] is True
        on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
        assert on_disk == set(manifest["files"]) | {codegen.MANIFEST}


# ---- the regenerate command of every stamped file --------------------------------------------


def _regenerate_command(path: Path) -> str | None:
    """The command in ``path``'s stamp (C comment or '#' lines; wrapped lines joined)."""
    head = path.read_text(encoding="utf-8").split("\n")[:40]
    text = " ".join(ln.strip().lstrip("/*# ").strip() for ln in head)
    m = re.search(r"Regenerate with `([^`]*)` from this folder", text)
    return m.group(1) if m else None


def test_every_stamp_regenerates_from_its_own_folder(tmp_path: Path) -> None:
    """A user's design generated with --crazyflie: each stamped file's regenerate command, read
    from the file, names the design file and the generated root relative to the file's own folder
    (crazyflie/, crazyflie/sitl/, crazyflie/app_blend/...); its check form, run from each such
    folder, finds the folder up to date."""
    design = tmp_path / "blended_pd.py"
    shutil.copy(BLEND, design)
    out = tmp_path / "my_controller"
    proc = _cli("generate", "--design", str(design), "--crazyflie", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((out / codegen.MANIFEST).read_text())
    folders: dict[Path, str] = {}
    stamped = 0
    for name in manifest["files"]:
        path = out / name
        cmd = _regenerate_command(path)
        if cmd is None:
            assert path.suffix not in (".c", ".h", ".cmake"), f"{name}: no regenerate command"
            continue
        stamped += 1
        argv = shlex.split(cmd)
        assert argv[:2] == ["hqsym", "generate"], cmd
        here = path.parent
        d = here / argv[argv.index("--design") + 1]
        o = here / argv[argv.index("--out") + 1]
        assert d.is_file() and d.samefile(design), (name, cmd)
        assert o.is_dir() and o.samefile(out), (name, cmd)
        src = re.search(r"source: (\S+) \(relative to this folder", " ".join(
            path.read_text(encoding="utf-8").split()))  # fmt: skip
        assert src is not None and (here / src.group(1)).samefile(design), name
        folders.setdefault(here, cmd)
    assert stamped >= 20
    rel = {f.relative_to(out).as_posix() for f in folders}
    assert {".", "crazyflie", "crazyflie/sitl", "crazyflie/app_blend"} <= rel, rel
    for here, cmd in folders.items():
        argv = shlex.split(cmd)[2:]
        run = _cli("generate", *argv, "--check", cwd=here)
        assert run.returncode == 0, (here, cmd, run.stdout[-2000:], run.stderr)
        assert "is up to date" in run.stderr


# ---- which generated/ `hqsym demo` compares against --------------------------------------------


def _fake_checkout(root: Path) -> Path:
    for rel in ("pyproject.toml", "hqsym/__init__.py", "c_runtime/CMakeLists.txt",
                "generated/hqsym_runtime.c"):  # fmt: skip
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text("")
    return root


def test_demo_compares_against_the_checkout_it_runs_in(tmp_path: Path, monkeypatch) -> None:
    """A non-editable install (its sources in site-packages/hqsym/_csrc) run inside a checkout, or
    any folder below one, compares against the checkout's generated/; outside any checkout it
    says it compares against the installed copy."""
    from hqsym.bindings import runtime

    site = tmp_path / "venv" / "lib" / "site-packages" / "hqsym" / "_csrc"
    (site / "generated").mkdir(parents=True)
    monkeypatch.setattr(runtime, "source_dirs", lambda: (site / "generated", site / "c_runtime"))
    repo = _fake_checkout(tmp_path / "repo")
    (repo / "out" / "demo").mkdir(parents=True)
    for start in (repo, repo / "out" / "demo", repo / "generated"):
        gen, which = runtime.committed_generated(start)
        assert gen == repo.resolve() / "generated" and "checkout" in which, (start, which)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    gen, which = runtime.committed_generated(elsewhere)
    assert gen == site / "generated" and which.startswith("the installed package's copy")
    (repo / "c_runtime" / "CMakeLists.txt").unlink()  # not a checkout any more: a folder of files
    assert runtime.committed_generated(repo)[0] == site / "generated"
    monkeypatch.chdir(repo / "out")  # the default start is the current folder
    assert runtime.committed_generated()[0] == site / "generated"
    (repo / "c_runtime" / "CMakeLists.txt").write_text("")
    assert runtime.committed_generated()[0] == repo.resolve() / "generated"


def test_the_real_checkout_is_found_from_inside_it() -> None:
    from hqsym.bindings import runtime

    gen, which = runtime.committed_generated(ROOT / "docs")
    assert gen == ROOT / "generated" and which == "the checkout's committed generated/"
    assert codegen.check(gen) == ""


def test_a_non_editable_install_run_in_the_checkout_checks_the_checkouts_folder(
    tmp_path: Path,
) -> None:
    """`pip install .` (here into a target folder, so it takes seconds: no dependencies fetched),
    then `hqsym demo` run from inside the checkout: the installed hqsym imports from the target
    folder, yet the demo says it compared the checkout's generated/; from outside any checkout the
    same install names its own copy."""
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                           "--no-build-isolation", "--target", str(site), str(ROOT)],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (site / "hqsym" / "_csrc" / "generated" / "hqsym_runtime.c").is_file()
    env = dict(os.environ, PYTHONPATH=str(site), HQSYM_BUILD_DIR=str(tmp_path / "cache"))
    code = ("import sys, hqsym; assert hqsym.__file__.startswith(sys.argv[1]), hqsym.__file__\n"
            "from hqsym.cli import main; raise SystemExit(main(sys.argv[2:]))\n")  # fmt: skip
    demo = subprocess.run([sys.executable, "-c", code, str(site), "demo", "--out",
                           str(tmp_path / "demo")], cwd=ROOT / "docs", env=env,
                          capture_output=True, text=True)  # fmt: skip
    assert demo.returncode == 0, demo.stderr[-3000:]
    line = next(ln for ln in demo.stderr.splitlines() if "identical to" in ln)
    assert line.endswith(f"identical to the checkout's committed generated/: {ROOT / 'generated'}")
    where = ("import sys; from hqsym.bindings import runtime\n"
             "gen, which = runtime.committed_generated(); print(gen); print(which)\n")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", where], cwd=tmp_path, env=env, check=True,
                         capture_output=True, text=True).stdout.splitlines()  # fmt: skip
    assert Path(out[0]) == (site / "hqsym" / "_csrc" / "generated").resolve()
    assert out[1].startswith("the installed package's copy")


def test_generate_removes_adapter_files_no_manifest_lists(tmp_path: Path) -> None:
    """The state the race used to leave: the adapter's files in crazyflie/ beside a manifest that
    records no adapter. `--check` calls it stale; one `generate` (no options: the manifest's) makes
    it consistent again, removing those files and the folders they leave empty, and keeps a file of
    the user's own there."""
    plain, full = tmp_path / "plain", tmp_path / "full"
    codegen.generate(plain, crazyflie=False)
    codegen.generate(full, crazyflie=True)
    shutil.copytree(full / "crazyflie", plain / "crazyflie")
    (plain / "crazyflie" / "notes.c").write_text("/* the user's own */\n")
    stale = codegen.check(plain)
    assert "crazyflie/hqsym_crazyflie.c (committed)" in stale
    codegen.generate(plain)
    assert codegen.check(plain) == "" and not codegen.read_options(plain)["crazyflie"]
    left = sorted(p.relative_to(plain).as_posix() for p in (plain / "crazyflie").rglob("*"))
    assert left == ["crazyflie/notes.c"]  # the adapter, its sitl/ and app folder all gone

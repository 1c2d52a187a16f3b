"""The package's layout: imports point one way (no cycle, counting imports inside functions and
under ``TYPE_CHECKING``), and every import the README and the docs show keeps working."""

from __future__ import annotations

import ast
import importlib
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "hqsym"


def _module_name(path: Path) -> str:
    parts = list(path.with_suffix("").relative_to(ROOT).parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    """Every hqsym module -> the hqsym modules it imports, anywhere in its source (module level,
    inside functions, under TYPE_CHECKING); ``from pkg import name`` counts ``pkg.name`` when that
    is a module."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                found.add(mod)
                found |= {f"{mod}.{a.name}" for a in node.names}
        found = {_canonical(m) for m in found}
        graph[name] = {m for m in found if m in modules and m != name}
    return graph


def _canonical(module: str) -> str:
    """A flat name (``hqsym.design``) as the module it names (``hqsym.designs.design``)."""
    from hqsym import MOVED

    head, _, rest = module.partition(".")
    first, _, tail = rest.partition(".")
    if head == "hqsym" and first in MOVED:
        return ".".join(["hqsym", MOVED[first], first] + ([tail] if tail else []))
    return module


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_in_the_package() -> None:
    graph = import_graph()
    assert len(graph) > 20 and "hqsym.designs.design" in graph
    assert cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    """The finder itself: a two-module cycle through a function-level import is reported."""
    graph = {"a": {"b"}, "b": {"a"}, "c": {"a"}}
    assert cycles(graph) == [["a", "b"]]
    # and the old knot, as it was: params -> design -> step -> controller -> params
    knot = {"params": {"design"}, "design": {"step"}, "step": {"controller"},
            "controller": {"params"}, "so3": set()}  # fmt: skip
    assert cycles(knot) == [["controller", "design", "params", "step"]]


DOCUMENTED = re.compile(r"(?:from (hqsym(?:\.\w+)*) import ([\w, ]+)|import (hqsym(?:\.\w+)*))")


def _documented_imports() -> set[tuple[str, str]]:
    """(module, name) for every ``from hqsym... import name`` and ``import hqsym...`` line of the
    README, the docs and the examples (name '' for a plain import)."""
    texts = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
             *sorted((ROOT / "examples").rglob("*.py"))]  # fmt: skip
    out: set[tuple[str, str]] = set()
    for path in texts:
        for m in DOCUMENTED.finditer(path.read_text(encoding="utf-8")):
            if m.group(3):
                out.add((m.group(3), ""))
            else:
                for name in m.group(2).split(","):
                    if name.strip():
                        out.add((m.group(1), name.strip()))
    return out


def test_every_documented_import_works() -> None:
    found = _documented_imports()
    assert ("hqsym.design", "Design") in found and len(found) > 5
    for module, name in sorted(found):
        mod = importlib.import_module(module)
        if name:
            assert hasattr(mod, name), f"from {module} import {name}"


DOTTED = re.compile(r"`(hqsym(?:\.\w+)+)")


def test_every_documented_dotted_name_resolves() -> None:
    """`hqsym.runtime.CController`, `hqsym.position_law.PositionLaw`, ... as the docs write them:
    the longest importable module prefix, then attributes."""
    names = set()
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        names |= set(DOTTED.findall(path.read_text(encoding="utf-8")))
    assert "hqsym.runtime.CController" in names and len(names) > 20
    for dotted in sorted(names):
        parts = dotted.split(".")
        obj = None
        for k in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:k]))
            except ModuleNotFoundError:
                continue
            for attr in parts[k:]:
                assert hasattr(obj, attr), dotted
                obj = getattr(obj, attr)
            break
        assert obj is not None, dotted


def test_the_user_facing_names_keep_importing() -> None:
    """The names the README, the docs and user designs use, in a fresh interpreter."""
    code = (
        "from hqsym.position_law import PositionLaw, SaturatedPD, check_assumption4\n"
        "from hqsym.design import Design, load_design, check_disturbance_bound\n"
        "from hqsym.runtime import CController, CLee, load_library\n"
        "from hqsym.step import ReferenceController, RuntimeOptions, OPTION_NAMES, Status\n"
        "from hqsym.params import Params, Parameter, RuntimeOptions as R2\n"
        "from hqsym.controller import ControllerSpec, build_controller\n"
        "from hqsym.codegen import generate, check, render\n"
        "from hqsym.verify import verify\n"
        "from hqsym.sim import simulate, paper_scenario\n"
        "assert RuntimeOptions is R2\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_c_runtime_keeps_firmware_code_apart_from_host_tools() -> None:
    """``c_runtime/``: what a firmware build uses (CMake, the toolchain file, the umbrella header,
    the examples, the licence notice) never refers to ``c_runtime/tools/``, and every C file of
    the host tools lies under ``tools/``. The libraries a design's CMake builds take their sources
    from the generated folder alone."""
    rt = ROOT / "c_runtime"
    firmware = [p for p in rt.rglob("*") if p.is_file() and "tools" not in p.relative_to(rt).parts]
    top = {"CMakeLists.txt", "CMakePresets.json", "cmake", "include", "examples", "integrations"}
    assert firmware and {p.relative_to(rt).parts[0] for p in firmware} <= top
    for path in firmware:  # the code (the top CMakeLists adds the host tests from tools/ itself)
        if path.suffix in (".c", ".h", ".cmake", ".in", ".json"):
            assert "tools/" not in path.read_text(encoding="utf-8"), path
    design_cmake = (rt / "cmake" / "hqsym_design.cmake").read_text(encoding="utf-8")
    assert "tools" not in design_cmake and "${dir}/${f}" in design_cmake
    tools = {p.relative_to(rt / "tools").parts[0] for p in (rt / "tools").rglob("*.c")}
    assert tools == {"baselines", "bench", "crazyflie_sitl", "embedded", "evalio", "fuzz", "sim",
                     "tests"}  # fmt: skip

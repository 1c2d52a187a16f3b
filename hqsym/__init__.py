"""hqsym: the Casau-Sanfelice-Cunha-Cabecinhas-Silvestre hybrid tracking controller, built
symbolically in CasADi, code-generated into C and verified.

The package reads as its pipeline; imports point one way, down this list (tests fail on any
cycle and on any import from a later entry: tests/test_layout.py, tests/test_layers.py):

* :mod:`hqsym.symbolic`: the mathematics (``so3``, ``reference``, ``params``, ``position_law``,
  ``controller``, ``certificate``, ``plant``, ``float32``);
* :mod:`hqsym.designs`: what defines one generated controller (``design``, ``config``,
  ``vehicle``);
* :mod:`hqsym.codegen`: the C code generator and its templates;
* :mod:`hqsym.bindings`: the compiled runtime from Python (``runtime``), its Python mirror
  (``step``) and I/O;
* :mod:`hqsym.verification`: ``verify``, the C against the symbolic model;
* :mod:`hqsym.adapters`: other simulators' controller contracts (``rotorpy``);
* :mod:`hqsym.simulation`: ``sim``, ``experiments``, ``studies``, ``scenario``, ``tune``,
  ``peers``, ``firmware_tree`` (the Crazyflie firmware: where it is, how it is compiled);
* :mod:`hqsym.tools`: ``bench``, ``embedded``, ``firmware`` (``firmware_tree``'s names),
  ``firmware_build``, ``prove``, ``docs``;
* :mod:`hqsym.cli`: the command line.

Every module keeps its flat name too: ``hqsym.position_law``, ``hqsym.design``,
``hqsym.runtime``, ... are the same module objects as ``hqsym.symbolic.position_law``, ... (a
finder maps the names, lazily, so importing :mod:`hqsym` imports nothing else).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from types import ModuleType

__version__ = "0.1.0"

MOVED: dict[str, str] = {
    "so3": "symbolic", "reference": "symbolic", "params": "symbolic", "position_law": "symbolic",
    "controller": "symbolic", "certificate": "symbolic", "plant": "symbolic",
    "fastcall": "symbolic", "float32": "symbolic",
    "design": "designs", "config": "designs", "vehicle": "designs",
    "runtime": "bindings", "step": "bindings", "jsonout": "bindings", "evaluate": "bindings",
    "tableio": "bindings",
    "verify": "verification",
    "sim": "simulation", "studies": "simulation", "experiments": "simulation",
    "tune": "simulation", "scenario": "simulation", "peers": "simulation",
    "embedded": "tools", "firmware": "tools", "bench": "tools", "prove": "tools",
}  # fmt: skip
"""Flat module name -> the subpackage that holds it (``hqsym.<name>`` still imports)."""


class _FlatNames(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``hqsym.<name>`` for a module of :data:`MOVED`: the module ``hqsym.<pkg>.<name>`` itself."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        head, _, name = fullname.partition(".")
        if head == __name__ and name in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        name = spec.name.partition(".")[2]
        return importlib.import_module(f"{__name__}.{MOVED[name]}.{name}")

    def exec_module(self, module: ModuleType) -> None:
        """The module was executed under its own name already."""


if not any(isinstance(f, _FlatNames) for f in sys.meta_path):
    sys.meta_path.append(_FlatNames())

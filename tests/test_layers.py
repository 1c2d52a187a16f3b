"""The package's layers point one way: no module imports from a layer above its own.

The layers are the pipeline's order (hqsym/__init__.py's list): the mathematics, then what defines
a design, the code generator, the compiled runtime's bindings, the checks and adapters built on
them, the simulations, the tools, the command line. Imports are read with :mod:`ast` from every
module's source (:func:`tests.test_layout.import_graph`: module level, inside functions and under
``TYPE_CHECKING``; flat names such as ``hqsym.firmware`` as the modules they name).
"""

from __future__ import annotations

from tests.test_layout import import_graph

LAYERS: tuple[tuple[str, ...], ...] = (
    ("symbolic",),
    ("designs",),
    ("codegen",),
    ("bindings",),
    ("verification", "adapters"),
    ("simulation",),
    ("tools",),
    ("cli",),
)
"""hqsym's subpackages (and ``cli``), lowest first: a module may import from its own layer and
the layers before it, never from a later one. Written here once."""


def layer_of(module: str) -> int:
    """The index in :data:`LAYERS` of an hqsym module (``-1`` for the top package, which every
    layer may import); :class:`KeyError` for a subpackage :data:`LAYERS` does not place."""
    parts = module.split(".")
    if parts == ["hqsym"]:
        return -1
    rank = {name: i for i, names in enumerate(LAYERS) for name in names}
    return rank[parts[1]]


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every ``importer -> imported`` edge of ``graph`` that climbs a layer, sorted."""
    return sorted(f"{src} -> {dst}" for src, dsts in graph.items() for dst in dsts
                  if layer_of(dst) > layer_of(src))  # fmt: skip


def test_every_module_has_a_layer() -> None:
    """A new subpackage must be placed in LAYERS before its imports can be judged."""
    graph = import_graph()
    assert "hqsym.cli" in graph and "hqsym.tools.firmware" in graph and len(graph) > 40
    unplaced = set()
    for module in graph:
        try:
            layer_of(module)
        except KeyError:
            unplaced.add(module)
    assert unplaced == set()


def test_no_import_climbs_a_layer() -> None:
    assert upward_imports(import_graph()) == []


def test_the_checker_finds_an_upward_import() -> None:
    """The checker itself, on a graph of made-up edges: one down, one sideways, two up."""
    graph = {
        "hqsym.tools.prove": {"hqsym.bindings.runtime", "hqsym.tools.firmware"},
        "hqsym.simulation.peers": {"hqsym.tools.firmware", "hqsym"},
        "hqsym.designs.config": {"hqsym.bindings.step", "hqsym.symbolic.params"},
        "hqsym.verification.verify": {"hqsym.adapters.rotorpy"},
    }
    assert upward_imports(graph) == [
        "hqsym.designs.config -> hqsym.bindings.step",
        "hqsym.simulation.peers -> hqsym.tools.firmware",
    ]
    assert layer_of("hqsym.cli") == len(LAYERS) - 1 and layer_of("hqsym") == -1

"""Code generation: a design's controller as stamped, reproducible C in the user's folder.

One :class:`FunctionSpec` per generated function (SymForce style). Each function is read into
hqsym's IR (:mod:`hqsym.symbolic.ir`: CasADi's instruction list in single assignment), put in
canonical form (:mod:`hqsym.symbolic.canonical`: the same graph under every CasADi 3.6-3.8
where the versions' graphs are the same computation), passed through the IR passes (:func:`body_ir`:
the guards on the singular set derived from the graph, float32, hqsym's inline tanh, the schedule
for short live ranges) and printed by :mod:`hqsym.codegen.emit_c`: every value computed by the same
IEEE operations on the same operands as CasADi's own C, bit for bit. Each is emitted in the design's
precisions, ``double`` and a really-single-precision ``float`` variant, with the design's names
(``<prefix>_control_law`` / ``<prefix>_control_law_f32``), and a "do not edit" stamp carrying the
hqsym version, the design hash, the design file (relative to the output folder, with its content
hash), the input/output and parameter layout with units and the operation count (of the canonical
IR). CasADi's runtime boilerplate is not emitted: each file has exactly one entry point. The law's
flat entry, which the runtime's update calls, evaluates ``tanh`` with hqsym's own inline function
(:mod:`hqsym.codegen.tanh`, within 1 ulp; see :func:`~hqsym.codegen.functions._uses_hq_tanh` for
which functions keep libm's).

Beside the generated functions the folder receives the runtime rendered with the design's names
and parameters (``<prefix>_runtime.h`` / ``.c``, from :mod:`hqsym.codegen.templates`), the
generated parameter rule ``<prefix>_params_valid``, a CMake manifest (``<prefix>_sources.cmake``)
and the folder's manifest (:data:`MANIFEST`: the CasADi version, each function's canonical-IR
fingerprint, each file's sha256), so the folder builds on its own.

``generate(out_dir, design)`` writes the files; ``check(out_dir, design)`` regenerates in memory
and returns a unified diff of anything stale (``hqsym generate --check``).

The stages, one module each (this package only re-exports their names):

* :mod:`hqsym.codegen.functions`: the generated functions (:func:`function_specs`), each one's
  canonical IR, guards and passes (:func:`function_ir`, :func:`guard_plans`, :func:`body_ir`,
  the switches ``SCHEDULE`` and ``SHARE_RECIPROCALS``) and its ``.c`` file;
* :mod:`hqsym.codegen.stamps`: the "do not edit" stamp every file carries, and its comments;
* :mod:`hqsym.codegen.headers`: ``<prefix>_generated[_f32].h`` and ``<prefix>_layout.h``;
* :mod:`hqsym.codegen.runtime_files`: the runtime rendered from its templates (``TEMPLATES``,
  :func:`rename`) and ``<prefix>_sources.cmake``;
* :mod:`hqsym.codegen.manifest`: the folder's manifest, written and read back
  (:func:`read_options`);
* :mod:`hqsym.codegen.rendering`: every file of a design in memory (:func:`render`);
* :mod:`hqsym.codegen.files`: writing a folder (:func:`generate`, :func:`folder_lock`, atomic
  writes, safe targets, stale files);
* :mod:`hqsym.codegen.checking`: :func:`check` (``--check``, other CasADi versions) and
  :func:`folder_problems`.

Below them: the C printer (:mod:`~hqsym.codegen.emit_c`), the IR passes
(:mod:`~hqsym.codegen.passes`), the interval analysis (:mod:`~hqsym.codegen.intervals`), the
inline tanh (:mod:`~hqsym.codegen.tanh`) and the Crazyflie adapter
(:mod:`~hqsym.codegen.crazyflie`). A switch is read in the module that holds it: set
``hqsym.codegen.functions.SHARE_RECIPROCALS``, not ``hqsym.codegen.SHARE_RECIPROCALS`` (which
refuses the assignment, as it would change nothing).
"""

from __future__ import annotations

import sys
from types import ModuleType

from hqsym.codegen.checking import _other_casadi as _other_casadi
from hqsym.codegen.checking import check, folder_problems
from hqsym.codegen.files import _copied_by_make_sources as _copied_by_make_sources
from hqsym.codegen.files import _write_atomic as _write_atomic
from hqsym.codegen.files import folder_lock, generate
from hqsym.codegen.files import is_generated_file as is_generated_file
from hqsym.codegen.functions import CANCEL_FACTORS as CANCEL_FACTORS
from hqsym.codegen.functions import CLAMP_Q0 as CLAMP_Q0
from hqsym.codegen.functions import FLAT_FUNCTIONS as FLAT_FUNCTIONS
from hqsym.codegen.functions import (
    GENERATED_FUNCTIONS,
    MU_MIN_LITERAL,
    FunctionSpec,
    as_design,
    body_ir,
    function_ir,
    function_specs,
    guard_plans,
    nonzero_inputs,
    operation_counts,
)
from hqsym.codegen.functions import GUARDED_FUNCTIONS as GUARDED_FUNCTIONS
from hqsym.codegen.functions import LIBM_TANH_FUNCTIONS as LIBM_TANH_FUNCTIONS
from hqsym.codegen.functions import SCHEDULE as SCHEDULE
from hqsym.codegen.functions import SHARE_RECIPROCALS as SHARE_RECIPROCALS
from hqsym.codegen.functions import VARIANTS as VARIANTS
from hqsym.codegen.functions import Layout as Layout
from hqsym.codegen.functions import _c_source as _c_source
from hqsym.codegen.functions import _uses_hq_tanh as _uses_hq_tanh
from hqsym.codegen.manifest import CASADI_VERSION as CASADI_VERSION
from hqsym.codegen.manifest import MANIFEST, read_options, resolve_options
from hqsym.codegen.manifest import OPTIONS as OPTIONS
from hqsym.codegen.passes.guards import MU_MIN, Q0_BOUND, U2_MIN, UT_BOUND
from hqsym.codegen.rendering import GenerateError, render
from hqsym.codegen.runtime_files import RUNTIME_API as RUNTIME_API
from hqsym.codegen.runtime_files import TEMPLATES as TEMPLATES
from hqsym.codegen.runtime_files import _runtime_files as _runtime_files
from hqsym.codegen.runtime_files import rename
from hqsym.codegen.stamps import GeneratedFile
from hqsym.codegen.stamps import _context as _context
from hqsym.codegen.stamps import _stamp as _stamp

__all__ = [
    "FunctionSpec",
    "GENERATED_FUNCTIONS",
    "GenerateError",
    "GeneratedFile",
    "MANIFEST",
    "MU_MIN",
    "MU_MIN_LITERAL",
    "Q0_BOUND",
    "U2_MIN",
    "UT_BOUND",
    "body_ir",
    "function_ir",
    "guard_plans",
    "nonzero_inputs",
    "as_design",
    "check",
    "folder_lock",
    "folder_problems",
    "function_specs",
    "generate",
    "operation_counts",
    "read_options",
    "resolve_options",
    "rename",
    "render",
]

_READ_ELSEWHERE: dict[str, str] = {
    "CANCEL_FACTORS": "hqsym.codegen.functions",
    "CLAMP_Q0": "hqsym.codegen.functions",
    "SCHEDULE": "hqsym.codegen.functions",
    "SHARE_RECIPROCALS": "hqsym.codegen.functions",
    "TEMPLATES": "hqsym.codegen.runtime_files",
}
"""The switches re-exported here that the code reads in their own module, at each call."""


class _Package(ModuleType):
    """This package, refusing an assignment to a switch of :data:`_READ_ELSEWHERE` (it would
    rebind the copy here and change nothing) with the module to set it in."""

    def __setattr__(self, name: str, value: object) -> None:
        home = _READ_ELSEWHERE.get(name)
        if home is not None:
            raise AttributeError(f"hqsym.codegen.{name} is read in {home}: set {home}.{name}")
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

"""hqsym: the Casau-Sanfelice-Cunha-Cabecinhas-Silvestre hybrid tracking controller, built
symbolically in CasADi, code-generated into C and verified.

Public entry points: :class:`hqsym.params.Params`, :func:`hqsym.controller.build_controller`,
:class:`hqsym.controller.ControllerSpec`, the reference sources in :mod:`hqsym.reference` and the
position laws in :mod:`hqsym.position_law`.
"""

__version__ = "0.1.0"

"""The Crazyflie firmware beside hqsym, under its old name: every name of
:mod:`hqsym.simulation.firmware_tree`, which holds them (the SITL of :mod:`hqsym.simulation` builds
the firmware's controllers, so the firmware helpers live in the simulation layer; the tools import
them from there or from here)."""

from __future__ import annotations

from hqsym.simulation import firmware_tree as _tree
from hqsym.simulation.firmware_tree import *  # noqa: F403  (every name, the same objects)

__all__ = list(_tree.__all__)

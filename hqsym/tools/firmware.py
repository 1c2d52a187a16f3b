"""The Crazyflie firmware beside hqsym, under its old name: every name of
:mod:`hqsym.simulation.firmware_tree`, which holds them (the SITL of :mod:`hqsym.simulation` builds
the firmware's controllers, so the firmware helpers live in the simulation layer; the tools import
them from there or from here)."""

from __future__ import annotations

from hqsym.simulation.firmware_tree import (
    AUTOCONF,
    ENV_VAR,
    ESTIMATOR_INCLUDE_DIRS,
    ESTIMATOR_SOURCES,
    HOST_FLAGS,
    INCLUDE_DIRS,
    M4F_FLAGS,
    MARKER,
    PEER_SOURCES,
    SUPERVISOR_DEFINES,
    SUPERVISOR_INCLUDE_DIRS,
    SUPERVISOR_SOURCES,
    FirmwareError,
    Target,
    compile_objects,
    firmware_commit,
    firmware_dir,
    firmware_flags,
    include_flags,
    link_executable,
    require_firmware_dir,
    sources_present,
    target_compiler,
)

__all__ = [
    "AUTOCONF",
    "ENV_VAR",
    "ESTIMATOR_INCLUDE_DIRS",
    "ESTIMATOR_SOURCES",
    "HOST_FLAGS",
    "INCLUDE_DIRS",
    "M4F_FLAGS",
    "MARKER",
    "PEER_SOURCES",
    "SUPERVISOR_DEFINES",
    "SUPERVISOR_INCLUDE_DIRS",
    "SUPERVISOR_SOURCES",
    "FirmwareError",
    "Target",
    "compile_objects",
    "firmware_commit",
    "firmware_dir",
    "firmware_flags",
    "include_flags",
    "link_executable",
    "require_firmware_dir",
    "sources_present",
    "target_compiler",
]

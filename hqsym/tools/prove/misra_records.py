"""MISRA C:2012 deviation records and the triage of cppcheck's other findings: the machine-readable
record ``hqsym prove --misra`` judges its run against (docs/runtime.md, MISRA).

Every violation cppcheck's MISRA addon reports in a design's files must fall under a
:class:`Deviation` (its rule, in one of its files), and every finding of cppcheck's own checks
(``uninitvar``, ``nullPointer``, ...) under a :class:`Triage`; anything else fails the run. A
record says why the code is as it is (``rationale``) and what shows that it is safe (``safety``:
a test, a compile-time assertion, a proof entry), so an assessor can check each one. File names
are written with ``{p}``, the design's prefix.
"""

from __future__ import annotations

from dataclasses import dataclass
from fnmatch import fnmatch

__all__ = ["DEVIATIONS", "TRIAGE", "Deviation", "Triage", "deviation_for", "triage_for"]


@dataclass(frozen=True)
class Deviation:
    """A deviation from one MISRA C:2012 rule in some of a design's files."""

    rule: str
    """the rule, e.g. ``"15.5"``"""
    category: str
    """MISRA's category of the rule: ``required`` or ``advisory`` (no mandatory rule deviates)"""
    files: tuple[str, ...]
    """the files it covers, with ``{p}`` for the design's prefix (fnmatch patterns)"""
    rationale: str
    """why the code deviates"""
    safety: str
    """what shows the deviation is safe (a test, an assertion, a proof entry)"""

    def covers(self, rule: str, file: str, prefix: str) -> bool:
        """Whether this record covers a violation of ``rule`` in ``file``."""
        return rule == self.rule and any(fnmatch(file, f.format(p=prefix)) for f in self.files)


@dataclass(frozen=True)
class Triage:
    """The verdict on one of cppcheck's own (non-MISRA) findings."""

    check: str
    """cppcheck's id, e.g. ``"uninitvar"``"""
    file: str
    """the file, with ``{p}`` for the design's prefix"""
    line_text: str
    """text the reported line contains (so the record follows the code, not a line number)"""
    verdict: str
    """``false positive`` (with the reason) or ``fixed`` is not recorded: a real finding is fixed"""
    reason: str
    """why, and what shows it"""

    def covers(self, check: str, file: str, text: str, prefix: str) -> bool:
        """Whether this record covers the finding ``check`` at a line reading ``text``."""
        return (check == self.check and fnmatch(file, self.file.format(p=prefix))
                and self.line_text in text)  # fmt: skip


DEVIATIONS: tuple[Deviation, ...] = (
    Deviation(
        "2.3",
        "advisory",
        ("{p}_runtime.c",),
        "the layout check is a typedef used as a compile-time assertion (C99 has no "
        "_Static_assert)",
        "the typedef's array size is -1 when the layout is wrong: the build fails "
        "(tests/test_c_build.py builds every design)",
    ),
    Deviation(
        "2.5",
        "advisory",
        (
            "{p}_crazyflie.h",
            "{p}_generated.h",
            "{p}_generated_f32.h",
            "{p}_layout.h",
            "{p}_runtime.h",
        ),
        "the headers define layout, size and bound macros for users; one translation unit "
        "uses a few of them",
        "unused macros generate no code; tests/test_layout.py checks the layout macros "
        "against the Python layouts",
    ),
    Deviation(
        "5.5",
        "required",
        ("{p}_runtime.c",),
        "the float32 build maps {p}_<name> onto {p}_<name>_f32 by macro (precision-suffixed "
        "symbols, so both precisions link into one firmware)",
        "mixing the double header with the float32 library fails to link (tests/test_c_build.py)",
    ),
    Deviation(
        "5.9",
        "advisory",
        (
            "{p}_control_law.c",
            "{p}_control_law_f32.c",
            "{p}_jump_test.c",
            "{p}_jump_test_f32.c",
            "{p}_diagnostics*.c",
            "{p}_plant_step*.c",
        ),
        "each generated file that calls tanh has its own static hq_tanh (self-contained "
        "files, compiled separately)",
        "the functions are static and identical in every file (the generator writes one "
        "source); tests/test_tanh.py checks hq_tanh",
    ),
    Deviation(
        "8.7",
        "advisory",
        ("{p}_crazyflie.c", "{p}_runtime.c"),
        "public API functions that one translation unit here uses, and callers elsewhere",
        "they are the documented API (hqsym_runtime.h, the adapter's header)",
    ),
    Deviation(
        "10.4",
        "required",
        ("{p}_crazyflie.c",),
        "the adapter compares its uint8_t kind with enum constants and uses the firmware's "
        "RATE_DO_EXECUTE macro (mixed essential types in the firmware's own idiom)",
        "the operands are small non-negative integers (enum constants 0-3, the tick): no "
        "conversion changes a value; hqsym prove's cf_update entry finds no UB",
    ),
    Deviation(
        "11.5",
        "advisory",
        ("{p}_crazyflie.c",),
        "the PARAM table returns a float * from an offset into the staged configuration "
        "(void * arithmetic, the firmware's PARAM interface)",
        "the offsets are offsetof() of float members of the struct (tests/test_crazyflie.py "
        "writes every PARAM through the table)",
    ),
    Deviation(
        "15.5",
        "advisory",
        (
            "{p}_control_law.c",
            "{p}_control_law_f32.c",
            "{p}_crazyflie.c",
            "{p}_jump_test.c",
            "{p}_jump_test_f32.c",
            "{p}_runtime.c",
        ),
        "guard clauses: each rejection returns its status at once (the order of "
        "docs/runtime.md), hq_tanh returns per branch, the law and the jump test return "
        "before dividing on the singular set",
        "every early return writes the documented outputs (tests/test_runtime_cases.py, "
        "the fuzzer) and hqsym prove covers each path",
    ),
    Deviation(
        "20.10",
        "advisory",
        ("{p}_runtime.c",),
        "HQ_R(x) x##f pastes the float32 suffix onto literals",
        "the float32 files contain only f literals (tests/test_flags.py, "
        "-Wdouble-promotion -Werror)",
    ),
    Deviation(
        "21.15",
        "required",
        ("{p}_crazyflie.c", "{p}_runtime.c"),
        "memcpy between a real and its bit pattern (the sanctioned type pun of the "
        "bit-compare validation: uint32_t/uint64_t of the same size), and of the stored "
        "measurement (a real[10]) with the measurement struct",
        "the sizes are equal by the layout assertion (sizeof checks that fail the build); "
        "tests/test_runtime_cases.py exercises the stale-measurement check",
    ),
    Deviation(
        "21.16",
        "required",
        ("{p}_crazyflie.c",),
        "memcmp of two {p}_cf_config_t (the staged and the applied configuration, bit "
        "for bit, to count a change of the applied set: the paramSets LOG counter)",
        "the set is applied whatever memcmp says (self->applied = c only skips a copy of "
        "equal bytes); a difference in padding or in -0/+0 can only count a set as changed "
        "once more; tests/test_crazyflie.py checks the parameter lifecycle",
    ),
)
"""Every deviation the project keeps, one record per rule."""


TRIAGE: tuple[Triage, ...] = (
    Triage(
        "uninitvar",
        "{p}_runtime.c",
        "out[0] = law[",
        "false positive",
        "law[] is written by the law's pointer-table entry through res[0..7], which cover "
        "every element read; cppcheck does not follow the call. hqsym prove's law_eval entry "
        "(Frama-C EVA, which tracks initialisation) reports no read of an uninitialised "
        "value",
    ),
)
"""The verdict on each of cppcheck's own findings (a real one is fixed, not recorded)."""


def deviation_for(rule: str, file: str, prefix: str) -> Deviation | None:
    """The record that covers a violation of ``rule`` in ``file``, or None."""
    return next((d for d in DEVIATIONS if d.covers(rule, file, prefix)), None)


def triage_for(check: str, file: str, text: str, prefix: str) -> Triage | None:
    """The record that covers cppcheck's finding ``check`` at a line reading ``text``, or None."""
    return next((t for t in TRIAGE if t.covers(check, file, text, prefix)), None)

"""Frama-C EVA over the generated C: no undefined behaviour, no non-finite value, for every input.

Tests sample; this module gives evidence for *every* input the runtime documents as accepted. It
writes EVA drivers from the runtime's own bounds (the ``<PREFIX>_MAX_*``, ``QUAT_NORM_TOL`` and
``DT_MAX`` defines of the design's generated ``<prefix>_runtime.h``, never narrower), runs Frama-C's
abstract interpreter EVA on the design's generated runtime, law, jump test and parameter rule (and
the Crazyflie adapter's tick when ``$CRAZYFLIE_FIRMWARE_DIR`` names the firmware), and reports per
entry point and precision:

* the alarms by kind: *undefined behaviour* (an invalid memory access, an uninitialised read, an
  integer overflow, a float-to-int conversion out of range, a libc precondition, ...) and
  *non-finite* (an operation that may produce NaN or an infinity);
* the driver's own ``check`` annotations (``+-Inf`` in any one input field is rejected);
* the hypotheses: the code generator's ACSL ``admit``s (only ``hq_tanh``'s and
  ``unit_quaternion``'s, what an interval analysis cannot relate: :data:`ADMITTED_FUNCTIONS`;
  any other fails the run);
* statement coverage: which statements EVA reached, and each unreached statement with why;
* the EVA options (the same list for every entry of a mode, :func:`eva_options`) and the time.

Two kinds of entries (:data:`ENTRIES`):

* ``finite`` entries run EVA with its default ``-warn-special-float non-finite``: every operation
  that may produce NaN or Inf is an alarm, for every input in the accepted set (``update``,
  ``update_params``, ``update_retuned``, ``jump_test``);
* ``ub`` entries run with ``-warn-special-float none``: NaN and Inf propagate silently, and every
  remaining alarm is undefined behaviour, for *any* input bits (``init``, ``set_params``,
  ``params_valid``, ``update_any``, ``set_logic``, ``law_eval``, ``cf_update``).

The verdict (:attr:`ProveReport.passed`, ``hqsym prove`` exits 1 otherwise): no undefined-behaviour
alarm, every check proven, no ``admit`` outside ``hq_tanh`` and ``unit_quaternion``, and every
non-finite alarm inside the justified list of ``docs/runtime.md`` (the fenced ``prove-justified``
block: per entry, precision, file, function, the number of alarms measured there and their
cause; :func:`parse_justified`). The MISRA C:2012 part (:func:`run_misra`) runs cppcheck's MISRA
addon over the same C and counts by rule.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from hqsym.codegen import rename
from hqsym.designs.design import Design, default_design

__all__ = [
    "BOUND_DEFINES",
    "ENTRIES",
    "FRAMA_C",
    "JUSTIFIED_FENCE",
    "Alarm",
    "Bounds",
    "Entry",
    "EntryResult",
    "Justified",
    "MisraReport",
    "ProveError",
    "ProveReport",
    "Unreached",
    "driver_source",
    "entry_names",
    "eva_options",
    "format_report",
    "frama_c_version",
    "justified_path",
    "libm_model_source",
    "missing_tools",
    "parse_justified",
    "prove",
    "run_misra",
    "runtime_bounds",
]

Precision = Literal["double", "float32"]
Mode = Literal["finite", "ub"]

FRAMA_C = "frama-c"
"""The Frama-C executable (Debian: ``apt-get install frama-c-base``; Frama-C 25 Manganese)."""
CPPCHECK = "cppcheck"
"""cppcheck, with its ``misra.py`` addon (Debian: ``apt-get install cppcheck``)."""
EVA_PRECISION = 4
"""``-eva-precision`` of every entry: measured on ``update`` (double), levels 1 to 4 report the
same alarms within 1 % in 10 to 15 s of CPU, level 5 takes 20 times longer for 4 fewer (the
alarms that remain are relational: more states do not remove them; docs/runtime.md)."""
RUN_TIMEOUT = 900.0
"""Seconds one Frama-C run may take before it is an error."""
JUSTIFIED_FENCE = "prove-justified"
"""The info string of the fenced block in docs/runtime.md that lists the justified alarms."""
NON_FINITE_KINDS = frozenset({"is_nan_or_infinite", "is_nan"})
"""EVA's alarm kinds for a value that may be NaN or infinite."""
CONTRACT_KINDS = frozenset({"assigns clause", "from clause", "postcondition", "termination clause",
                            "exit clause", "complete behaviors", "disjoint behaviors",
                            "allocates clause", "frees clause"})  # fmt: skip
"""Properties of library specifications that Frama-C considers without proving: not alarms."""
CHECK_KINDS = frozenset({"user check", "check", "assertion", "user assertion"})
"""The driver's own annotations."""
HYPOTHESIS_KIND = "user hypothesis"
"""The report plugin's kind of an ACSL ``admit``: a property EVA assumes without proving it."""
ADMITTED_FUNCTIONS = re.compile(r"hq_tanh(_[0-9]+)?|unit_quaternion")
"""The functions where the code generator states an ``admit`` (docs/runtime.md, "the generator's
hypotheses": in the inline tanh, ``a = |x|`` bounds ``x`` and is not NaN in its branches, and the
cell bound ``|y| <= 1/16``; in the runtime's ``unit_quaternion``, ``|n - 1| <= tol`` bounds
``n``); an ``admit`` anywhere else fails the run (it would be an unchecked assumption)."""
BOUND_DEFINES: dict[str, str] = {
    "position": "MAX_POSITION",
    "velocity": "MAX_VELOCITY",
    "acceleration": "MAX_ACCELERATION",
    "jerk": "MAX_JERK",
    "rate": "MAX_RATE",
    "quat_norm_tol": "QUAT_NORM_TOL",
    "dt_max": "DT_MAX",
    "max_state": "MAX_STATE",
    "min_param": "MIN_PARAM",
    "max_param": "MAX_PARAM",
    "max_hold_time": "MAX_HOLD_TIME",
}
""":class:`Bounds` field -> the define of the runtime header (``<PREFIX>_<name>``)."""
_PROVE_PREFIX = "prv_"
"""The driver's helper functions (excluded from coverage)."""
_MODEL_FUNCTIONS = frozenset({"fabs", "fabsf", "tanh", "tanhf", "expm1", "expm1f"})


class ProveError(RuntimeError):
    """A missing tool, an unusable design folder or a failed Frama-C run (one line)."""


# ------------------------------------------------------------------------------------------------
# what is analysed


@dataclass(frozen=True)
class Bounds:
    """The runtime's documented input bounds (from its header): every component of ``pd, p``
    within ``position``, ``vd, v`` within ``velocity``, ... ``|q|`` within ``quat_norm_tol`` of
    1, ``0 < dt <= dt_max``; the state bound and the parameter bounds."""

    position: float
    velocity: float
    acceleration: float
    jerk: float
    rate: float
    quat_norm_tol: float
    dt_max: float
    max_state: float
    min_param: float
    max_param: float
    max_hold_time: float


def runtime_bounds(header: Path, prefix: str = "hqsym") -> Bounds:
    """The bounds ``header`` (a design's ``<prefix>_runtime.h``) defines; :class:`ProveError`
    when one is missing or not a finite number."""
    text = header.read_text(encoding="utf-8")
    up = prefix.upper()
    values: dict[str, float] = {}
    for name, define in BOUND_DEFINES.items():
        m = re.search(rf"^#define {up}_{define}\s+([-+0-9.eE]+)\s*$", text, re.MULTILINE)
        if m is None:
            raise ProveError(f"{header}: no #define {up}_{define} (is it a runtime header?)")
        value = float(m.group(1))
        if not math.isfinite(value):
            raise ProveError(f"{header}: {up}_{define} = {m.group(1)} is not finite")
        values[name] = value
    return Bounds(**values)


@dataclass(frozen=True)
class Entry:
    """One EVA entry point of the drivers (:func:`driver_source`)."""

    name: str
    """Its name in the report (``update``, ``init``, ...)."""
    function: str
    """The driver function EVA starts at (``-main``)."""
    mode: Mode
    """``finite``: NaN and Inf are alarms; ``ub``: only undefined behaviour is."""
    inputs: str
    """What it covers, in one sentence."""
    adapter: bool = False
    """The Crazyflie adapter's entry (float32 only; needs the firmware's headers)."""


ENTRIES: tuple[Entry, ...] = (
    Entry("update", "prove_update", "finite",
          "update over every accepted input (each component of pd, p within MAX_POSITION, vd, v "
          "within MAX_VELOCITY, ad within MAX_ACCELERATION, jd within MAX_JERK, wd within "
          "MAX_RATE, quaternion components within 1 + QUAT_NORM_TOL, 0 < dt <= DT_MAX), every "
          "state update can reach (z, b1 in their boxes, h = +-1, either lifting memory), the "
          "default parameters"),
    Entry("update_params", "prove_update_params", "finite",
          "update as above with every parameter an interval: each law parameter over its "
          "rule's interval, thrust_max, rate_max in [0, MAX_PARAM], stale_time, hold_time in "
          "[0, MAX_HOLD_TIME], fallback ratio in [0, 2]; init validates them"),
    Entry("update_retuned", "prove_update_retuned", "finite",
          "update as update_params with each law parameter within a factor RETUNE_FACTOR of "
          "the design's default (inside its rule's interval; delta below 1): every retuning "
          "of the gains by up to that factor"),
    Entry("jump_test", "prove_jump_test", "finite",
          "the generated jump test over the accepted inputs (normalised quaternions), every "
          "reachable state, the default parameters"),
    Entry("init", "prove_init", "ub",
          "init with any parameter bits (NaN, Inf, any value), NULL pointers; then +-Inf in "
          "each parameter in turn (the others any bits) must be rejected"),
    Entry("set_params", "prove_set_params", "ub",
          "set_params on an initialised controller in any reachable state, with any parameter "
          "bits; +-Inf in each parameter in turn must be rejected"),
    Entry("params_valid", "prove_params_valid", "ub",
          "the generated parameter rule with any bits in every entry"),
    Entry("update_any", "prove_update_any", "ub",
          "update with any input bits (out of bounds, NaN, Inf), any state and monitor bits, "
          "initialised or not, NULL pointers; +-Inf in each setpoint, measurement and dt field "
          "in turn (the others any value of magnitude up to 2^510, 2^62 in float32; the state "
          "any bits) must be rejected"),
    Entry("set_logic", "prove_set_logic", "ub",
          "set_logic with any h on any controller state, initialised or not; +-Inf must be "
          "rejected"),
    Entry("law_eval", "prove_law_eval", "ub",
          "law_eval and law_eval_batch (n <= 3 rows) with any input bits, NULL pointers"),
    Entry("cf_update", "prove_cf_update", "ub",
          "the Crazyflie adapter's tick, two ticks in a row, over any setpoint_t, state_t and "
          "sensorData_t bits the firmware can pass (valid enum and bool fields), any tick, any "
          "PARAM write (staged values any bits)", adapter=True),
)  # fmt: skip
"""Every entry point, in report order."""


def entry_names() -> tuple[str, ...]:
    """The names of :data:`ENTRIES`."""
    return tuple(e.name for e in ENTRIES)


def eva_options(mode: Mode) -> list[str]:
    """The EVA options of every entry of ``mode`` (what the report's ``eva_options`` shows)."""
    special = "non-finite" if mode == "finite" else "none"
    return [
        "-eva",
        "-eva-precision", str(EVA_PRECISION),
        "-eva-split-return", "auto",
        "-warn-special-float", special,
        "-kernel-warn-key", "annot:missing-spec=error",
        "-eva-warn-key", "builtins:missing-spec=error",
    ]  # fmt: skip


# ------------------------------------------------------------------------------------------------
# the drivers (hqsym's names; renamed to the design's prefix)

_DRIVER = r"""/* hqsym prove: the Frama-C EVA drivers of one design (hqsym/tools/prove.py writes
 * them; the bounds are the runtime header's). Build with -DHQSYM_FLOAT32 for float32. */
#include <__fc_builtin.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "hqsym_runtime.h"

#ifdef HQSYM_FLOAT32
#include "hqsym_generated_f32.h"
#define RANGE(lo, hi) Frama_C_float_interval((float)(lo), (float)(hi))
#define POS_MIN 0x1p-149f         /* the smallest positive float */
#define BELOW_ONE 0x1.fffffep-1f  /* the largest float below 1 */
#define TIMER_MAX 0x1p24f         /* t + dt with 0 < dt <= 1 stops growing at 2^24 */
#define FIN_MAX 0x1p62f
#define JUMP_TEST hqsym_jump_test_f32
#define PARAMS_VALID hqsym_params_valid_f32
#else
#include "hqsym_generated.h"
#define RANGE(lo, hi) Frama_C_double_interval((double)(lo), (double)(hi))
#define POS_MIN 0x1p-1074
#define BELOW_ONE 0x1.fffffffffffffp-1
#define TIMER_MAX 0x1p53
#define FIN_MAX 0x1p510
#define JUMP_TEST hqsym_jump_test
#define PARAMS_VALID hqsym_params_valid
#endif

typedef hqsym_real real;

/* the documented bounds: hqsym prove copied them from the runtime header */
#define B_POSITION @position@
#define B_VELOCITY @velocity@
#define B_ACCELERATION @acceleration@
#define B_JERK @jerk@
#define B_RATE @rate@
#define B_QUAT (1.0 + @quat_norm_tol@)
#define B_DT @dt_max@
#define B_STATE @max_state@
#define B_PARAM @max_param@
#define B_HOLD @max_hold_time@
#define B_UNIT (1.0 + 1e-6) /* a normalised quaternion's components, with rounding */

#define N_PARAM_FIELDS @n_param_fields@
#define PARAM_FIELDS(p) @param_fields@
#define N_INPUT_FIELDS @n_input_fields@
#define INPUT_FIELDS(sp, ms, dt) @input_fields@

static real prv_within(double b) { return RANGE(-b, b); }

/* any bit pattern: any finite value, NaN or +-Inf */
static real prv_any_real(void) {
    real x;
    Frama_C_make_unknown((char *)&x, sizeof(x));
    return x;
}

static void prv_any_bytes(void *p, size_t n) { Frama_C_make_unknown((char *)p, n); }

static real prv_infinity(int s) { return s == 1 ? (real)INFINITY : (real)-INFINITY; }

/* any finite value whose square is finite (EVA squares an interval around 0 without relating
 * the two factors: beyond this, the sum of squares of a quaternion with one infinite component
 * could be +Inf - Inf for it, and it could not decide the rejection) */
static real prv_finite(void) { return RANGE(-FIN_MAX, FIN_MAX); }

static void prv_within3(real *x, double b) {
    int i;
    for (i = 0; i < 3; ++i) {
        x[i] = prv_within(b);
    }
}

static void prv_within4(real *q, double b) {
    int i;
    for (i = 0; i < 4; ++i) {
        q[i] = prv_within(b);
    }
}

/* a box that holds every setpoint, measurement and dt update accepts */
static void prv_accepted_inputs(hqsym_setpoint_t *sp, hqsym_measurement_t *ms, real *dt) {
    prv_within3(sp->pd, B_POSITION);
    prv_within3(sp->vd, B_VELOCITY);
    prv_within3(sp->ad, B_ACCELERATION);
    prv_within3(sp->jd, B_JERK);
    prv_within3(sp->wd, B_RATE);
    prv_within4(sp->qd, B_QUAT);
    prv_within3(ms->p, B_POSITION);
    prv_within3(ms->v, B_VELOCITY);
    prv_within4(ms->q, B_QUAT);
    *dt = RANGE(POS_MIN, B_DT);
}

/* every state update can reach from init: it commits z and b1 clipped to their boxes (the
 * state bound when a box is off), h = +-1 and the normalised lifting memory; reset and set_params
 * keep that; a rejected call changes the monitor only (its timers add dt <= DT_MAX) */
static void prv_reachable_state(hqsym_controller_t *c) {
    const real zb = c->params.z_max > 0 ? c->params.z_max : (real)B_STATE;
    const real bb = c->params.b1_max > 0 ? c->params.b1_max : (real)B_STATE;
    int i;
    for (i = 0; i < 3; ++i) {
        c->state.z[i] = RANGE(-zb, zb);
        c->state.b1[i] = RANGE(-bb, bb);
    }
    c->state.h = Frama_C_nondet(0, 1) ? (real)1.0 : (real)-1.0;
    c->state.has_prev = Frama_C_nondet(0, 1);
    prv_within4(c->state.q_prev, B_UNIT);
    prv_within4(c->state.qd_prev, B_UNIT);
    c->monitor.n_updates = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.n_accepted = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.n_rejected = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.n_jumps = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.rejection_streak = Frama_C_unsigned_int_interval(0u, 0xffffffffu);
    c->monitor.hold_timer = RANGE(0, TIMER_MAX);
    c->monitor.stale_timer = RANGE(0, TIMER_MAX);
    c->monitor.last_T = prv_within(1e30); /* a finite command, only copied */
    prv_within3(c->monitor.last_omega, 1e30);
    c->monitor.last_dt = RANGE(0, B_DT);
}

/* ---- finite entries: -warn-special-float non-finite ---- */

void prove_update(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    real dt;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_reachable_state(&ctl);
    prv_accepted_inputs(&sp, &ms, &dt);
    (void)hqsym_update(&ctl, &sp, &ms, dt, &out);
}

/* update with the parameters prm holds (their law box set by the caller), every option over its
 * range, once init accepts them */
static void prv_update_with(hqsym_params_t *prm) {
    hqsym_controller_t ctl;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    real dt;
    prm->thrust_max = RANGE(0, B_PARAM);
    prm->rate_max = RANGE(0, B_PARAM);
    prm->stale_time = RANGE(0, B_HOLD);
    prm->hold_time = RANGE(0, B_HOLD);
    prm->fallback_thrust_ratio = RANGE(0, 2);
    if (hqsym_init(&ctl, prm) != HQSYM_OK) {
        return;
    }
    prv_reachable_state(&ctl);
    prv_accepted_inputs(&sp, &ms, &dt);
    (void)hqsym_update(&ctl, &sp, &ms, dt, &out);
}

void prove_update_params(void) {
    hqsym_params_t prm;
    hqsym_params_default(&prm);
@param_box@
    prv_update_with(&prm);
}

void prove_update_retuned(void) {
    hqsym_params_t prm;
    hqsym_params_default(&prm);
@retuned_box@
    prv_update_with(&prm);
}

void prove_jump_test(void) {
    hqsym_params_t prm;
    hqsym_controller_t ctl;
    real ref[HQSYM_N_REF], meas[HQSYM_N_MEAS], state[HQSYM_N_STATE];
    real h_eta1 = 0, jump = 0;
    const real *arg[4];
    real *res[2];
    int i;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_reachable_state(&ctl);
    prv_within3(ref + HQSYM_REF_PD, B_POSITION);
    prv_within3(ref + HQSYM_REF_VD, B_VELOCITY);
    prv_within3(ref + HQSYM_REF_AD, B_ACCELERATION);
    prv_within3(ref + HQSYM_REF_JD, B_JERK);
    prv_within3(ref + HQSYM_REF_WD, B_RATE);
    prv_within4(ref + HQSYM_REF_QD, B_UNIT);
    prv_within3(meas + HQSYM_MEAS_P, B_POSITION);
    prv_within3(meas + HQSYM_MEAS_V, B_VELOCITY);
    prv_within4(meas + HQSYM_MEAS_Q, B_UNIT);
    for (i = 0; i < 3; ++i) {
        state[HQSYM_STATE_Z + i] = ctl.state.z[i];
        state[HQSYM_STATE_B1 + i] = ctl.state.b1[i];
    }
    state[HQSYM_STATE_H] = ctl.state.h;
    arg[0] = ref;
    arg[1] = meas;
    arg[2] = state;
    arg[3] = ctl.law_params;
    res[0] = &h_eta1;
    res[1] = &jump;
    (void)JUMP_TEST(arg, res);
}

/* ---- ub entries: -warn-special-float none (NaN and Inf propagate; any input bits) ---- */

void prove_init(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_status_t st;
    int i, s;
    prv_any_bytes(&prm, sizeof(prm));
    (void)hqsym_init(&ctl, &prm);
    (void)hqsym_init(NULL, &prm);
    (void)hqsym_init(&ctl, NULL);
    /*@ loop unroll @n_param_fields@; */
    for (i = 0; i < N_PARAM_FIELDS; ++i) {
        /*@ loop unroll 2; */
        for (s = 1; s < 3; ++s) {
            real *const fields[N_PARAM_FIELDS] = {PARAM_FIELDS(prm)};
            prv_any_bytes(&prm, sizeof(prm));
            *fields[i] = prv_infinity(s);
            st = hqsym_init(&ctl, &prm);
            /*@ check rejects_infinite_parameter: st == HQSYM_ERR_PARAM; */
        }
    }
}

void prove_set_params(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_status_t st;
    int i, s;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_reachable_state(&ctl);
    prv_any_bytes(&prm, sizeof(prm));
    (void)hqsym_set_params(&ctl, &prm);
    (void)hqsym_set_params(NULL, &prm);
    (void)hqsym_set_params(&ctl, NULL);
    /*@ loop unroll @n_param_fields@; */
    for (i = 0; i < N_PARAM_FIELDS; ++i) {
        /*@ loop unroll 2; */
        for (s = 1; s < 3; ++s) {
            real *const fields[N_PARAM_FIELDS] = {PARAM_FIELDS(prm)};
            prv_any_bytes(&prm, sizeof(prm));
            *fields[i] = prv_infinity(s);
            st = hqsym_set_params(&ctl, &prm);
            /*@ check rejects_infinite_parameter: st == HQSYM_ERR_PARAM; */
        }
    }
}

void prove_params_valid(void) {
    real vec[HQSYM_N_LAW_PARAMS];
    real valid = 0, rule = 0;
    const real *arg[1];
    real *res[2];
    arg[0] = vec;
    res[0] = &valid;
    res[1] = &rule;
    prv_any_bytes(vec, sizeof(vec));
    (void)PARAMS_VALID(arg, res);
}

void prove_update_any(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_setpoint_t sp;
    hqsym_measurement_t ms;
    hqsym_output_t out;
    hqsym_status_t st;
    int i, s;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    /* every +-Inf input field is rejected, whatever finite values the other fields hold (below
     * FIN_MAX) and whatever bits the state holds (EVA abstracts NaN's bits as both signs'
     * patterns, which hold negative finite values' too: with NaN in the other fields it cannot
     * decide the rejection) */
    prv_any_bytes(&ctl.state, sizeof(ctl.state));
    /*@ loop unroll @n_input_fields@; */
    for (i = 0; i < N_INPUT_FIELDS; ++i) {
        /*@ loop unroll 2; */
        for (s = 1; s < 3; ++s) {
            real dt;
            real *const fields[N_INPUT_FIELDS] = {INPUT_FIELDS(sp, ms, dt)};
            int k;
            /*@ loop unroll @n_input_fields@; */
            for (k = 0; k < N_INPUT_FIELDS; ++k) {
                *fields[k] = prv_finite();
            }
            *fields[i] = prv_infinity(s);
            st = hqsym_update(&ctl, &sp, &ms, dt, &out);
            /*@ check rejects_infinite_input: st != HQSYM_OK; */
        }
    }
    /* any input, state and monitor bits (a caller's write), initialised or not */
    prv_any_bytes(&ctl.monitor, sizeof(ctl.monitor));
    ctl.monitor.last_status = (hqsym_status_t)Frama_C_interval(0, HQSYM_N_STATUS - 1);
    if (Frama_C_nondet(0, 1)) {
        ctl.magic = 0u;
    }
    prv_any_bytes(&sp, sizeof(sp));
    prv_any_bytes(&ms, sizeof(ms));
    (void)hqsym_update(&ctl, Frama_C_nondet_ptr(&sp, NULL), Frama_C_nondet_ptr(&ms, NULL),
                       prv_any_real(), &out);
    (void)hqsym_update(NULL, &sp, &ms, prv_any_real(), &out);
    (void)hqsym_update(&ctl, &sp, &ms, prv_any_real(), NULL);
}

void prove_set_logic(void) {
    hqsym_controller_t ctl;
    hqsym_params_t prm;
    hqsym_status_t st;
    int s;
    hqsym_params_default(&prm);
    if (hqsym_init(&ctl, &prm) != HQSYM_OK) {
        return;
    }
    prv_any_bytes(&ctl.state, sizeof(ctl.state));
    /*@ loop unroll 2; */
    for (s = 1; s < 3; ++s) {
        st = hqsym_set_logic(&ctl, prv_infinity(s));
        /*@ check rejects_infinite_h: st == HQSYM_ERR_STATE; */
    }
    if (Frama_C_nondet(0, 1)) {
        ctl.magic = 0u;
    }
    (void)hqsym_set_logic(&ctl, prv_any_real());
    (void)hqsym_set_logic(NULL, prv_any_real());
    (void)hqsym_reset(Frama_C_nondet_ptr(&ctl, NULL));
}

void prove_law_eval(void) {
    real ref[3 * HQSYM_N_REF], meas[3 * HQSYM_N_MEAS], state[3 * HQSYM_N_STATE];
    real params[HQSYM_N_LAW_PARAMS], out[3 * HQSYM_N_LAW_OUT];
    prv_any_bytes(ref, sizeof(ref));
    prv_any_bytes(meas, sizeof(meas));
    prv_any_bytes(state, sizeof(state));
    prv_any_bytes(params, sizeof(params));
    (void)hqsym_law_eval(ref, meas, state, params, out);
    (void)hqsym_law_eval(Frama_C_nondet_ptr(ref, NULL), meas, state, params,
                         Frama_C_nondet_ptr(out, NULL));
    (void)hqsym_law_eval_batch(Frama_C_unsigned_int_interval(0u, 3u), ref, meas, state, params,
                               out);
    (void)hqsym_law_eval_batch(3u, ref, meas, Frama_C_nondet_ptr(state, NULL), params, out);
}
"""

_CF_DRIVER = r"""/* hqsym prove: the EVA driver of the Crazyflie adapter's tick (float32; written by
 * hqsym/tools/prove.py). */
#include <__fc_builtin.h>
#include <stddef.h>
#include <stdint.h>

#include "hqsym_crazyflie.h"

static void prv_any(void *p, size_t n) { Frama_C_make_unknown((char *)p, n); }

static stab_mode_t prv_mode(void) {
    return Frama_C_nondet(0, 1) ? modeDisable : Frama_C_nondet(0, 1) ? modeAbs : modeVelocity;
}

/* any setpoint the firmware's commander can pass: any bits in every number, a valid mode */
static void prv_setpoint(setpoint_t *sp) {
    prv_any(sp, sizeof(*sp));
    sp->velocity_body = Frama_C_nondet(0, 1) != 0;
    sp->mode.x = prv_mode();
    sp->mode.y = prv_mode();
    sp->mode.z = prv_mode();
    sp->mode.roll = prv_mode();
    sp->mode.pitch = prv_mode();
    sp->mode.yaw = prv_mode();
    sp->mode.quat = prv_mode();
}

void prove_cf_update(void) {
    static hqsym_cf_t cf;
    control_t control;
    setpoint_t sp;
    sensorData_t sensors;
    state_t state;
    int k;
    hqsym_cf_defaults(&cf);
    (void)hqsym_cf_init(&cf);
    /*@ loop unroll 2; */
    for (k = 0; k < 2; ++k) {
        if (Frama_C_nondet(0, 1)) { /* a PARAM write of any values since the last tick */
            prv_any(&cf.staged, sizeof(cf.staged));
            hqsym_cf_params_written(&cf);
        }
        prv_setpoint(&sp);
        prv_any(&sensors, sizeof(sensors));
        prv_any(&state, sizeof(state));
        hqsym_cf_update(&cf, &control, &sp, &sensors, &state,
                        Frama_C_unsigned_int_interval(0u, 0xffffffffu));
    }
    hqsym_cf_update(Frama_C_nondet_ptr(&cf, NULL), Frama_C_nondet_ptr(&control, NULL), &sp,
                    &sensors, Frama_C_nondet_ptr(&state, NULL), 0u);
    prv_any(&cf.staged, sizeof(cf.staged));
    (void)hqsym_cf_init(&cf);
    (void)hqsym_cf_check(Frama_C_nondet_ptr(&cf.staged, NULL));
    (void)hqsym_cf_test(Frama_C_nondet_ptr(&cf, NULL));
}
"""

_LIBM_MODEL = r"""/* hqsym prove: models of the libm functions the generated C calls that EVA has no
 * builtin for (sqrt, sqrtf, sin, cos, atan2f, ... are EVA builtins). Each returns a superset
 * of what an IEEE-754 libm returns (the assumption docs/runtime.md states). */
#include <__fc_builtin.h>
#include <math.h>

/* exact: |x| with +0 for +-0, NaN for NaN */
double fabs(double x) { return x < 0.0 ? -x : x == 0.0 ? 0.0 : x; }
float fabsf(float x) { return x < 0.0f ? -x : x == 0.0f ? 0.0f : x; }

/* tanh: within [-1, 1] with the sign of x (+-0 and NaN returned as they are) */
double tanh(double x) {
    if (x > 0.0) {
        return Frama_C_double_interval(0.0, 1.0);
    }
    if (x < 0.0) {
        return Frama_C_double_interval(-1.0, -0.0);
    }
    return x;
}
float tanhf(float x) {
    if (x > 0.0f) {
        return Frama_C_float_interval(0.0f, 1.0f);
    }
    if (x < 0.0f) {
        return Frama_C_float_interval(-1.0f, -0.0f);
    }
    return x;
}

/* expm1: >= -1 with the sign of x; finite below the overflow threshold, +Inf above it */
double expm1(double x) {
    if (x > 0x1.62e42fefa39efp+9) {
        return x * 0x1p1023; /* overflows to +Inf: the real result is not representable */
    }
    if (x > 0.0) {
        return Frama_C_double_interval(0.0, 0x1.fffffffffffffp+1023);
    }
    if (x < 0.0) {
        return Frama_C_double_interval(-1.0, -0.0);
    }
    return x;
}
float expm1f(float x) {
    if (x > 0x1.62e42ep+6f) {
        return x * 0x1p127f;
    }
    if (x > 0.0f) {
        return Frama_C_float_interval(0.0f, 0x1.fffffep+127f);
    }
    if (x < 0.0f) {
        return Frama_C_float_interval(-1.0f, -0.0f);
    }
    return x;
}
"""


def _c_literal(x: float) -> str:
    """``x`` as a C double literal that reads back exactly."""
    return repr(float(x)) if math.isfinite(x) else "0.0"


def _param_box(design: Design) -> list[tuple[str, float, float | None]]:
    """``(name, lower, upper)`` of every law parameter's own rule interval (``None``: below 1,
    for ``delta``); the relational rules (b_max < K, Assumption 4, ...) are left to init."""
    from hqsym.symbolic.params import PARAM_NAMES, param_bounds

    extra = {p.name: (float(p.lower), float(p.upper)) for p in design.extra_parameters}
    out: list[tuple[str, float, float | None]] = []
    for name in design.param_names:
        lo, hi = param_bounds(name) if name in PARAM_NAMES else extra[name]
        out.append((name, lo, None if name == "delta" else hi))
    return out


RETUNE_FACTOR = 30.0
"""``update_retuned``'s box: each law parameter within ``[default / RETUNE_FACTOR, default *
RETUNE_FACTOR]``, inside its rule's interval. The Crazyflie's tuned gains (hqsym/tuned) are
inside it for the paper's defaults (kp 11x, kq 7.9x: ``tests/test_prove.py``)."""


def retuned_box(design: Design) -> list[tuple[str, float, float | None]]:
    """``(name, lower, upper)`` of ``update_retuned``'s box (``None``: below 1, ``delta``): each
    law parameter within a factor :data:`RETUNE_FACTOR` of ``design``'s default, inside its
    rule's interval (:func:`_param_box`); a default of 0 (a box that is off) keeps the rule's
    interval."""
    defaults = design.default_params().to_vector()
    out: list[tuple[str, float, float | None]] = []
    for (name, lo, hi), d in zip(_param_box(design), defaults, strict=True):
        d = float(d)
        if d <= 0.0:
            out.append((name, lo, hi))
            continue
        upper = None if hi is None and d * RETUNE_FACTOR >= 1.0 else d * RETUNE_FACTOR
        if upper is not None and hi is not None:
            upper = min(upper, hi)
        out.append((name, max(lo, d / RETUNE_FACTOR), upper))
    return out


def driver_source(design: Design, bounds: Bounds) -> str:
    """The C of every runtime entry's driver for ``design`` (renamed to its prefix), its bounds
    copied from ``bounds`` (the runtime header's, :func:`runtime_bounds`)."""
    from hqsym.symbolic.params import OPTION_NAMES

    fields = [*design.param_names, *OPTION_NAMES]
    inputs = [f"&(sp).{n}[{i}]" for n, k in (("pd", 3), ("vd", 3), ("ad", 3), ("jd", 3),
                                             ("qd", 4), ("wd", 3)) for i in range(k)]  # fmt: skip
    inputs += [f"&(ms).{n}[{i}]" for n, k in (("p", 3), ("v", 3), ("q", 4)) for i in range(k)]
    inputs.append("&(dt)")

    def ranges(box: list[tuple[str, float, float | None]]) -> str:
        return "\n".join(f"    prm.{name} = RANGE({_c_literal(lo)}, "
                         f"{'BELOW_ONE' if hi is None else _c_literal(hi)});"
                         for name, lo, hi in box)  # fmt: skip

    values: dict[str, str] = {k: _c_literal(v) for k, v in asdict(bounds).items()}
    values.update({
        "n_param_fields": str(len(fields)),
        "param_fields": ", ".join(f"&(p).{n}" for n in fields),
        "n_input_fields": str(len(inputs)),
        "input_fields": ", ".join(inputs),
        "param_box": ranges(_param_box(design)),
        "retuned_box": ranges(retuned_box(design)),
    })  # fmt: skip
    text = _DRIVER
    for key, value in values.items():
        text = text.replace(f"@{key}@", value)
    leftover = re.findall(r"@[a-z_]+@", text)
    if leftover:
        raise AssertionError(f"driver template: {leftover[0]} not replaced")
    return rename(text, design.prefix)


def driver_bounds(source: str) -> dict[str, float]:
    """The ``B_*`` bounds a driver source (:func:`driver_source`) defines, by :class:`Bounds`
    field (what a test compares with the runtime header)."""
    names = {"position": "B_POSITION", "velocity": "B_VELOCITY", "acceleration": "B_ACCELERATION",
             "jerk": "B_JERK", "rate": "B_RATE", "dt_max": "B_DT", "max_state": "B_STATE",
             "max_param": "B_PARAM", "max_hold_time": "B_HOLD"}  # fmt: skip
    out: dict[str, float] = {}
    for key, define in names.items():
        m = re.search(rf"^#define {define} (\S+)$", source, re.MULTILINE)
        if m:
            out[key] = float(m.group(1))
    m = re.search(r"^#define B_QUAT \(1\.0 \+ (\S+)\)$", source, re.MULTILINE)
    if m:
        out["quat_norm_tol"] = float(m.group(1))
    return out


def libm_model_source() -> str:
    """The C models of the libm functions EVA has no builtin for (the libm assumption)."""
    return _LIBM_MODEL


# ------------------------------------------------------------------------------------------------
# results


@dataclass(frozen=True)
class Alarm:
    """One property EVA could not prove."""

    file: str
    line: int
    function: str
    kind: str
    """EVA's kind: ``is_nan_or_infinite``, ``mem_access``, ``initialization``, ``user check``..."""
    klass: str
    """``undefined behaviour``, ``non-finite`` or ``check``."""
    status: str
    property: str


@dataclass(frozen=True)
class Unreached:
    """A statement EVA never reached from the entry."""

    file: str
    line: int
    function: str
    statement: str
    reason: str


@dataclass
class EntryResult:
    """One entry point at one precision."""

    entry: str
    precision: str
    mode: str
    inputs: str
    status: str = "ok"
    """``ok``, ``skipped`` (why in ``reason``) or ``error``."""
    reason: str = ""
    seconds: float = 0.0
    eva_options: list[str] = field(default_factory=list)
    alarms: list[Alarm] = field(default_factory=list)
    checks_proven: int = 0
    statements: int = 0
    statements_reached: int = 0
    unreached: list[Unreached] = field(default_factory=list)
    unreached_functions: list[str] = field(default_factory=list)
    hypotheses: list[Alarm] = field(default_factory=list)
    """The generator's ACSL ``admit``s in the analysed files (class ``hypothesis``): EVA assumes
    each where it reaches it."""

    @property
    def undefined_behaviour(self) -> int:
        """Undefined-behaviour alarms."""
        return sum(a.klass == "undefined behaviour" for a in self.alarms)

    @property
    def non_finite(self) -> int:
        """Non-finite alarms."""
        return sum(a.klass == "non-finite" for a in self.alarms)

    @property
    def checks_unproven(self) -> int:
        """The driver's checks EVA could not prove."""
        return sum(a.klass == "check" for a in self.alarms)

    @property
    def coverage(self) -> float:
        """Reached statements / statements of the functions the entry can call [%]."""
        return 100.0 * self.statements_reached / self.statements if self.statements else 0.0

    def by_kind(self) -> dict[str, int]:
        """Alarm counts by EVA kind."""
        return dict(sorted(Counter(a.kind for a in self.alarms).items()))

    def to_dict(self) -> dict[str, Any]:
        """The JSON form."""
        return {
            "entry": self.entry, "precision": self.precision, "mode": self.mode,
            "inputs": self.inputs, "status": self.status, "reason": self.reason,
            "seconds": round(self.seconds, 1), "eva_options": self.eva_options,
            "alarms": {"undefined_behaviour": self.undefined_behaviour,
                       "non_finite": self.non_finite, "by_kind": self.by_kind(),
                       "list": [asdict(a) for a in self.alarms]},
            "checks": {"proven": self.checks_proven, "unproven": self.checks_unproven},
            "hypotheses": {"count": len(self.hypotheses),
                           "list": [asdict(a) for a in self.hypotheses]},
            "coverage": {"statements": self.statements, "reached": self.statements_reached,
                         "percent": round(self.coverage, 1),
                         "unreached_functions": self.unreached_functions,
                         "unreached": [asdict(u) for u in self.unreached]},
        }  # fmt: skip


@dataclass(frozen=True)
class Justified:
    """One row of the justified list: up to ``count`` non-finite alarms of ``entry`` at
    ``precision`` in ``function`` of ``file``, for ``cause`` (docs/runtime.md explains it)."""

    entry: str
    precision: str
    file: str
    function: str
    count: int
    cause: str


@dataclass
class MisraReport:
    """cppcheck's MISRA C:2012 addon over the generated C, the runtime and the adapter."""

    files: list[str] = field(default_factory=list)
    by_rule: dict[str, int] = field(default_factory=dict)
    by_file: dict[str, dict[str, int]] = field(default_factory=dict)
    seconds: float = 0.0
    version: str = ""
    error: str = ""

    @property
    def total(self) -> int:
        """All violations."""
        return sum(self.by_rule.values())


@dataclass
class ProveReport:
    """Everything ``hqsym prove`` measured."""

    design: str
    frama_c: str
    bounds: Bounds
    entries: list[EntryResult] = field(default_factory=list)
    justified_source: str = ""
    justified: list[Justified] = field(default_factory=list)
    unjustified: list[dict[str, Any]] = field(default_factory=list)
    """Groups ``(entry, precision, file, function)`` with more non-finite alarms than listed."""
    stale: list[dict[str, Any]] = field(default_factory=list)
    """Listed groups that now have fewer alarms than listed (the list can shrink)."""
    misra: MisraReport | None = None
    seconds: float = 0.0

    @property
    def passed(self) -> bool:
        """No undefined behaviour, every check proven, every non-finite alarm justified, no
        entry failed."""
        ok = all(e.status != "error" for e in self.entries)
        ok = ok and all(e.undefined_behaviour == 0 and e.checks_unproven == 0
                        for e in self.entries)  # fmt: skip
        return ok and not self.unjustified

    def to_json(self) -> str:
        """The report as JSON."""
        return json.dumps({
            "design": self.design, "frama_c": self.frama_c, "passed": self.passed,
            "seconds": round(self.seconds, 1), "bounds": asdict(self.bounds),
            "entries": [e.to_dict() for e in self.entries],
            "totals": _totals(self.entries),
            "justified": {"source": self.justified_source, "rows": len(self.justified),
                          "unjustified": self.unjustified, "stale": self.stale},
            "misra": None if self.misra is None else {
                "files": self.misra.files, "total": self.misra.total,
                "by_rule": self.misra.by_rule, "by_file": self.misra.by_file,
                "seconds": round(self.misra.seconds, 1), "cppcheck": self.misra.version,
                "error": self.misra.error},
        }, indent=2)  # fmt: skip


def _totals(entries: Sequence[EntryResult]) -> dict[str, Any]:
    run = [e for e in entries if e.status == "ok"]
    return {"undefined_behaviour": sum(e.undefined_behaviour for e in run),
            "non_finite": sum(e.non_finite for e in run),
            "checks_unproven": sum(e.checks_unproven for e in run),
            "hypotheses": sum(len(e.hypotheses) for e in run),
            "entries_run": len(run),
            "entries_skipped": sum(e.status == "skipped" for e in entries),
            "entries_failed": sum(e.status == "error" for e in entries)}  # fmt: skip


# ------------------------------------------------------------------------------------------------
# the justified list (docs/runtime.md)


def justified_path() -> Path | None:
    """docs/runtime.md of the checkout hqsym runs from (``None`` for an installed wheel)."""
    path = Path(__file__).resolve().parents[2] / "docs" / "runtime.md"
    return path if path.is_file() else None


def parse_justified(text: str) -> list[Justified]:
    """The rows of the fenced ``prove-justified`` blocks of a markdown ``text``: whitespace
    separated ``entry precision file function count cause``, ``#`` comments; a malformed row is
    a :class:`ProveError` naming it."""
    rows: list[Justified] = []
    blocks = re.findall(rf"^```{JUSTIFIED_FENCE}[ \t]*\n(.*?)^```", text, re.S | re.M)
    for block in blocks:
        for number, raw in enumerate(block.splitlines(), 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            parts = line.split()
            if len(parts) != 6 or not parts[4].isdigit():
                raise ProveError(f"{JUSTIFIED_FENCE} row {number} {raw.strip()!r}: expected "
                                 "'entry precision file function count cause'")  # fmt: skip
            if parts[1] not in ("double", "float32"):
                raise ProveError(f"{JUSTIFIED_FENCE} row {number}: precision {parts[1]!r}")
            rows.append(Justified(parts[0], parts[1], parts[2], parts[3], int(parts[4]),
                                  parts[5]))  # fmt: skip
    return rows


def _judge(entries: Sequence[EntryResult], rows: Sequence[Justified],
           prefix: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:  # fmt: skip
    """``(unjustified, stale)``: the groups of non-finite alarms over their row's count (or
    without a row), and the rows whose group now has fewer."""
    allowed = {(r.entry, r.precision, rename(r.file, prefix), rename(r.function, prefix)): r
               for r in rows}  # fmt: skip
    measured: Counter[tuple[str, str, str, str]] = Counter()
    for e in entries:
        if e.status != "ok":
            continue
        for a in e.alarms:
            if a.klass == "non-finite":
                measured[(e.entry, e.precision, a.file, a.function)] += 1
    unjustified = []
    for key, n in sorted(measured.items()):
        row = allowed.get(key)
        if row is None or n > row.count:
            unjustified.append({"entry": key[0], "precision": key[1], "file": key[2],
                                "function": key[3], "alarms": n,
                                "justified": 0 if row is None else row.count})  # fmt: skip
    ran = {(e.entry, e.precision) for e in entries if e.status == "ok"}
    stale = [{"entry": k[0], "precision": k[1], "file": k[2], "function": k[3],
              "alarms": measured.get(k, 0), "justified": r.count}
             for k, r in sorted(allowed.items())
             if (k[0], k[1]) in ran and measured.get(k, 0) < r.count]  # fmt: skip
    return unjustified, stale


# ------------------------------------------------------------------------------------------------
# running Frama-C


def missing_tools(misra: bool = False) -> list[str]:
    """The tools ``hqsym prove`` needs that are not on PATH."""
    need = [FRAMA_C] + ([CPPCHECK] if misra else [])
    return [t for t in need if shutil.which(t) is None]


def frama_c_version() -> str:
    """``frama-c -version`` (e.g. ``25.0-beta (Manganese)``)."""
    proc = subprocess.run([FRAMA_C, "-version"], capture_output=True, text=True, check=False)
    return proc.stdout.strip() or proc.stderr.strip()


@dataclass(frozen=True)
class _Setup:
    design: Design
    folder: Path
    work: Path
    bounds: Bounds
    firmware: Path | None


def _sources(s: _Setup, precision: Precision) -> list[Path]:
    suffix = "_f32" if precision == "float32" else ""
    p = s.design.prefix
    names = [f"{p}_runtime.c", f"{p}_control_law{suffix}.c", f"{p}_jump_test{suffix}.c",
             f"{p}_params_valid{suffix}.c"]  # fmt: skip
    paths = [s.folder / n for n in names]
    missing = [q for q in paths if not q.is_file()]
    if missing:
        raise ProveError(f"{missing[0]}: missing (generate the design with `hqsym generate`)")
    return paths


def _cf_source(s: _Setup) -> Path:
    return s.folder / "crazyflie" / f"{s.design.prefix}_crazyflie.c"


def _cpp_args(s: _Setup, precision: Precision, adapter: bool) -> list[str]:
    args = [f"-I{s.folder}"]
    if precision == "float32":
        args.append(rename("-DHQSYM_FLOAT32", s.design.prefix))  # the runtime's switch
    if adapter and s.firmware is not None:
        from hqsym.tools import firmware

        args += [f"-I{s.folder / 'crazyflie'}", "-include", str(s.firmware / firmware.AUTOCONF),
                 *firmware.include_flags(s.firmware)]  # fmt: skip
    return args


def _frama_c(args: Sequence[str], log: Path, timeout: float = RUN_TIMEOUT) -> int:
    with log.open("w", encoding="utf-8") as out:
        try:
            proc = subprocess.run([FRAMA_C, *args], stdout=out, stderr=subprocess.STDOUT,
                                  timeout=timeout, check=False)  # fmt: skip
        except subprocess.TimeoutExpired:
            raise ProveError(f"frama-c ran longer than {timeout:g} s (log: {log})") from None
    return proc.returncode


def _defined_functions(s: _Setup, files: Sequence[Path], cpp: Sequence[str], work: Path,
                       machdep: str) -> list[str]:  # fmt: skip
    """The functions the files define (Frama-C's own parse: a metrics pre-pass)."""
    out = work / "functions.json"
    log = work / "functions.log"
    rc = _frama_c(["-machdep", machdep, f"-cpp-extra-args={' '.join(cpp)}", *map(str, files),
                   "-metrics", "-metrics-output", str(out)], log)  # fmt: skip
    if rc != 0 or not out.is_file():
        raise ProveError(f"frama-c could not parse the sources: {_first_error(log)} "
                         f"(log: {log})")  # fmt: skip
    data = json.loads(out.read_text(encoding="utf-8"))
    names = [next(iter(d)) for d in data.get("defined-functions", [])]
    return [n for n in names if not n.startswith(("Frama_C_", "__fc_", "__FC_"))]


def _first_error(log: Path) -> str:
    text = log.read_text(encoding="utf-8", errors="replace") if log.is_file() else ""
    for line in text.splitlines():
        if "User Error" in line or "Error:" in line or "fatal" in line.lower():
            return " ".join(line.split())[:300]
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return " ".join(lines[-1].split())[:300] if lines else "no output"


def _machdep(entry: Entry) -> str:
    # the runtime on the hosts the bindings and the SITL run on (LP64); the adapter on the
    # Crazyflie's Cortex-M4F (ILP32)
    return "x86_32" if entry.adapter else "x86_64"


_REASONS: tuple[tuple[str, str, str], ...] = (
    (r"params_valid_body", r".", "a branch of the generated parameter rule that this entry's "
     "parameters do not take (valid parameters: no failure code is assigned)"),
    (r".", r"== NULL|!= NULL|NULL\)|ERR_NULL", "a NULL-pointer guard: this entry passes valid "
     "pointers there"),
    (r".", r"NOT_INITIALIZED|magic", "the uninitialised-controller guard: this entry initialises "
     "the controller"),
    (r".", r"ERR_STATE|has_prev != 0", "a corrupt-state guard: this entry's state is one update "
     "can reach"),
    (r".", r"ERR_STALE|stale_t|last_meas", "the stale-sensor monitor: off (stale_time = 0) in "
     "this entry's parameters"),
    (r".", r"thrust_max|rate_max|LIMITED_THRUST|LIMITED_RATE|clamp", "a command limit: off (0) "
     "in this entry's parameters"),
    (r".", r"ERR_NUMERIC", "reached only through a non-finite law output or state, which this "
     "entry's non-finite alarms stand for (EVA ends a path at its alarm)"),
    (r".", r"ERR_PARAM|valid ==", "a parameter rejection: this entry's parameters are valid"),
    (r".", r"ERR_DT|ERR_SETPOINT|ERR_MEASUREMENT", "an input-bound rejection: this entry's "
     "inputs are within the bounds"),
    (r".", r"default:|case ", "a switch case this entry's values never take"),
)  # fmt: skip
"""``(function pattern, statement pattern, reason)``: the first match explains an unreached
statement; :func:`_reason` has the fallback."""


def _reason(entry: Entry, function: str, statement: str) -> str:
    for fpattern, spattern, text in _REASONS:
        if re.search(fpattern, function) and re.search(spattern, statement):
            if fpattern != "." and entry.name in ("init", "set_params", "params_valid",
                                                  "update_params", "update_retuned"):  # fmt: skip
                continue  # those entries give the rule any parameters
            return text
    if entry.mode == "finite":
        return (f"not reachable from this entry's inputs ({entry.name}); EVA's dead-code "
                "verdict is sound for the set, except behind a non-finite alarm, where EVA "
                "ends the path")  # fmt: skip
    return f"not reachable from this entry's inputs ({entry.name}); EVA's verdict is sound"


def _markers(node: Any, acc: dict[str, None]) -> None:
    """Every ``#sN`` statement marker of a printed function (a tagged-text tree)."""
    if isinstance(node, list):
        if node and isinstance(node[0], str) and node[0].startswith("#s"):
            acc[node[0]] = None
        for child in node:
            _markers(child, acc)


def _parse_metrics(log_text: str) -> tuple[set[str], set[str]]:
    """``(reached, unreached)`` function names of the metrics' Eva coverage section."""
    reached = set(re.findall(r"^\s+(\w+): \d+ stmts out of \d+", log_text, re.M))
    unreached: set[str] = set()
    m = re.search(r"Unreached functions \(\d+\) =\n(.*?)\n\[", log_text, re.S)
    if m:
        for names in re.findall(r">:\s*([^\n]*)", m.group(1)):
            unreached.update(n for n in re.split(r"[;\s]+", names) if n)
    return reached, unreached


def _csv_alarms(path: Path, driver: str, mode: Mode) -> tuple[list[Alarm], int, list[Alarm]]:
    """``(alarms, checks proven, hypotheses)`` from the report plugin's CSV: an ``admit`` of
    the generator (:data:`ADMITTED_FUNCTIONS`) is a hypothesis, any other is an unproven
    check."""
    alarms: list[Alarm] = []
    hypotheses: list[Alarm] = []
    proven = 0
    lines = path.read_text(encoding="utf-8").splitlines()
    for row in lines[1:]:
        cols = row.split("\t")
        if len(cols) < 7:
            continue
        _dir, file, line, function, kind, status, prop = cols[:7]
        base = Path(file).name
        if kind in CHECK_KINDS and base == driver:
            if status.startswith("Valid"):
                proven += 1
            elif status not in ("Dead",):
                alarms.append(Alarm(base, int(line or 0), function, kind, "check", status, prop))
            continue
        if kind == HYPOTHESIS_KIND:
            if status.startswith("Dead"):
                continue
            if ADMITTED_FUNCTIONS.fullmatch(function):
                hypotheses.append(Alarm(base, int(line or 0), function, kind, "hypothesis",
                                        status, prop))  # fmt: skip
            else:
                alarms.append(Alarm(base, int(line or 0), function, kind, "check", status, prop))
            continue
        if (status.startswith(("Valid", "Considered valid")) or status.startswith("Dead")
                or kind in CONTRACT_KINDS):  # fmt: skip
            continue
        # with -warn-special-float none, EVA's is_nan_or_infinite alarms are the conversions
        # of a non-finite value to an integer: undefined behaviour
        finite_mode = mode == "finite"
        klass = "non-finite" if kind in NON_FINITE_KINDS and finite_mode else "undefined behaviour"
        alarms.append(Alarm(base, int(line or 0), function, kind, klass, status, prop))
    return alarms, proven, hypotheses


def _run_entry(s: _Setup, entry: Entry, precision: Precision,
               functions: dict[tuple[str, bool], list[str]]) -> EntryResult:  # fmt: skip
    result = EntryResult(entry.name, precision, entry.mode, entry.inputs,
                         eva_options=eva_options(entry.mode))  # fmt: skip
    if entry.adapter:
        if precision != "float32":
            result.status, result.reason = "skipped", "the adapter is float32 only"
            return result
        if s.firmware is None:
            result.status = "skipped"
            result.reason = ("CRAZYFLIE_FIRMWARE_DIR does not name the firmware: the adapter's "
                             "tick is not analysed")  # fmt: skip
            return result
        if not _cf_source(s).is_file():
            result.status = "skipped"
            result.reason = (
                f"{_cf_source(s)}: no adapter (generate the design with "
                "--crazyflie, or point --generated at the folder that has it)"
            )
            return result
    start = time.perf_counter()
    work = s.work / precision / entry.name
    work.mkdir(parents=True, exist_ok=True)
    driver = s.work / precision / ("prove_cf_driver.c" if entry.adapter else "prove_driver.c")
    files = [driver, s.work / "prove_libm_model.c", *_sources(s, precision)]
    if entry.adapter:
        files.append(_cf_source(s))
    cpp = _cpp_args(s, precision, entry.adapter)
    key = (precision, entry.adapter)
    if key not in functions:
        functions[key] = _defined_functions(s, files, cpp, s.work / precision, _machdep(entry))
    ours = [f for f in functions[key] if not f.startswith((_PROVE_PREFIX, "prove_"))
            and f not in _MODEL_FUNCTIONS]  # fmt: skip
    batch = work / "batch.json"
    requests: list[dict[str, Any]] = []
    for f in ours:
        requests.append({"id": f"dead:{f}", "request": "plugins.eva.general.getDeadCode",
                         "data": f})  # fmt: skip
        requests.append({"id": f"print:{f}", "request": "kernel.ast.printFunction", "data": f})
    requests.append({"id": "markers", "request": "kernel.ast.fetchMarkerInfo", "data": 10**7})
    batch.write_text(json.dumps(requests), encoding="utf-8")
    csv = work / "alarms.csv"
    log = work / "frama-c.log"
    for stale in (csv, work / "batch.out.json"):
        stale.unlink(missing_ok=True)
    args = ["-machdep", _machdep(entry), f"-cpp-extra-args={' '.join(cpp)}", *map(str, files),
            "-main", entry.function, *result.eva_options, "-eva-no-print",
            "-eva-msg-key=-summary", "-then", "-report-csv", str(csv), "-metrics",
            "-metrics-eva-cover", "-then", "-server-batch", str(batch)]  # fmt: skip
    _frama_c(args, log)
    result.seconds = time.perf_counter() - start
    log_text = log.read_text(encoding="utf-8", errors="replace")
    out_json = work / "batch.out.json"
    if not csv.is_file() or not out_json.is_file() or "[eva] done for function" not in log_text:
        result.status = "error"
        result.reason = f"frama-c failed: {_first_error(log)} (log: {log})"
        return result
    if re.search(r"NON TERMINATING FUNCTION|degeneration occurred", log_text):
        result.status = "error"
        result.reason = (f"EVA found no terminating path through {entry.function} or degenerated "
                         f"(log: {log})")  # fmt: skip
        return result
    result.alarms, result.checks_proven, result.hypotheses = _csv_alarms(
        csv, driver.name, entry.mode
    )
    _coverage(result, entry, json.loads(out_json.read_text(encoding="utf-8")), log_text,
              {p.name for p in files[2:]})  # fmt: skip
    return result


def _coverage(result: EntryResult, entry: Entry, answers: list[dict[str, Any]], log_text: str,
              analysed: set[str]) -> None:  # fmt: skip
    reached_fns, unreached_fns = _parse_metrics(log_text)
    info: dict[str, dict[str, Any]] = {}
    dead: dict[str, list[str]] = {}
    printed: dict[str, list[str]] = {}
    for answer in answers:
        ident = str(answer.get("id", ""))
        data = answer.get("data")
        if ident == "markers" and isinstance(data, dict):
            for row in data.get("updated", []):
                info[row["key"]] = row
        elif ident.startswith("dead:") and isinstance(data, dict):
            dead[ident[5:]] = list(data.get("unreachable", []))
        elif ident.startswith("print:") and data is not None:
            acc: dict[str, None] = {}
            _markers(data, acc)
            printed[ident[6:]] = list(acc)
    total = reached = 0
    seen: set[tuple[str, int, str]] = set()
    for fn, stmts in sorted(printed.items()):
        if fn not in reached_fns and fn not in unreached_fns:
            continue  # not callable from this entry
        files = {Path(info[m]["sloc"]["file"]).name for m in stmts if m in info}
        if not files & analysed:
            continue
        gone = set(dead.get(fn, stmts if fn in unreached_fns else []))
        total += len(stmts)
        reached += len(stmts) - len(gone & set(stmts))
        if fn in unreached_fns:
            result.unreached_functions.append(fn)
        for m in stmts:
            if m not in gone or m not in info:
                continue
            row = info[m]
            text = " ".join(str(row.get("descr", "")).split())
            if text.startswith("{") or not text:
                continue  # a block: its statements are listed
            where = (Path(row["sloc"]["file"]).name, int(row["sloc"]["line"]), fn)
            if where in seen:
                continue
            seen.add(where)
            result.unreached.append(Unreached(where[0], where[1], fn, text[:160],
                                              _reason(entry, fn, text)))  # fmt: skip
    result.statements, result.statements_reached = total, reached
    result.unreached.sort(key=lambda u: (u.file, u.line))


def _write_inputs(s: _Setup, precisions: Sequence[Precision]) -> None:
    s.work.mkdir(parents=True, exist_ok=True)
    (s.work / "prove_libm_model.c").write_text(_LIBM_MODEL, encoding="utf-8")
    text = driver_source(s.design, s.bounds)
    for p in precisions:
        (s.work / p).mkdir(parents=True, exist_ok=True)
        (s.work / p / "prove_driver.c").write_text(text, encoding="utf-8")
        (s.work / p / "prove_cf_driver.c").write_text(rename(_CF_DRIVER, s.design.prefix),
                                                      encoding="utf-8")  # fmt: skip


def prove(
    design: Design | None = None,
    precisions: Sequence[Precision] = ("double", "float32"),
    entries: Iterable[str] | None = None,
    *,
    folder: Path | None = None,
    work: Path | None = None,
    justified: Sequence[Justified] | None = None,
    misra: bool = True,
    jobs: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> ProveReport:
    """Run EVA on every entry of :data:`ENTRIES` (or the named ``entries``) at each precision, for
    ``design`` (default: the paper's) from its generated ``folder`` (default:
    :func:`hqsym.runtime.design_dir`); ``justified`` defaults to docs/runtime.md's list; with
    ``misra``, cppcheck's MISRA addon too. ``jobs`` Frama-C runs in parallel (default: the
    cores). :class:`ProveError` for a missing tool or folder, in one line."""
    from hqsym.bindings.runtime import design_dir
    from hqsym.tools import firmware

    started = time.perf_counter()
    d = design if design is not None else default_design()
    missing = missing_tools(misra)
    if missing:
        raise ProveError(f"{', '.join(missing)} not found; on Debian: apt-get install "
                         "frama-c-base cppcheck")  # fmt: skip
    names = entry_names()
    chosen = list(entries) if entries is not None else list(names)
    for name in chosen:
        if name not in names:
            raise ProveError(f"entry {name!r}: one of {', '.join(names)}")
    gen = folder if folder is not None else design_dir(d)
    header = gen / f"{d.prefix}_runtime.h"
    if not header.is_file():
        raise ProveError(f"{header}: missing (generate the design with `hqsym generate`)")
    bounds = runtime_bounds(header, d.prefix)
    say = progress or (lambda _text: None)
    with tempfile.TemporaryDirectory(prefix="hqsym-prove-") as tmp:
        s = _Setup(d, gen, work if work is not None else Path(tmp), bounds,
                   firmware.firmware_dir())  # fmt: skip
        _write_inputs(s, precisions)
        todo = [(e, p) for p in precisions for e in ENTRIES if e.name in chosen]
        functions: dict[tuple[str, bool], list[str]] = {}
        for p in precisions:  # the pre-passes first: the parallel runs share their results
            for adapter in (False, True):
                sample = next((e for e, q in todo if q == p and e.adapter == adapter), None)
                if sample is None or (adapter and (p != "float32" or s.firmware is None
                                                   or not _cf_source(s).is_file())):  # fmt: skip
                    continue
                files = [s.work / p / ("prove_cf_driver.c" if adapter else "prove_driver.c"),
                         s.work / "prove_libm_model.c", *_sources(s, p)]  # fmt: skip
                if adapter:
                    files.append(_cf_source(s))
                cpp = _cpp_args(s, p, adapter)
                functions[(p, adapter)] = _defined_functions(s, files, cpp, s.work / p,
                                                             _machdep(sample))  # fmt: skip
        # the longest runs first, so that the pool ends together
        long_runs = ("update", "update_params", "update_retuned", "update_any", "cf_update")
        order = sorted(todo, key=lambda t: t[0].name not in long_runs)
        results: dict[tuple[str, str], EntryResult] = {}
        workers = max(1, jobs or os.cpu_count() or 1)
        done = 0

        def one(item: tuple[Entry, Precision]) -> EntryResult:
            nonlocal done
            res = _run_entry(s, item[0], item[1], functions)
            done += 1
            say(f"{done}/{len(order)} {item[0].name} ({item[1]}) {res.seconds:.0f} s")
            return res

        with ThreadPoolExecutor(max_workers=workers) as pool:
            for item, res in zip(order, pool.map(one, order), strict=True):
                results[(item[0].name, item[1])] = res
        report = ProveReport(str(d.describe()), frama_c_version(), bounds)
        report.entries = [results[(e.name, p)] for e, p in todo]
        if misra:
            say("MISRA C:2012 (cppcheck)")
            report.misra = run_misra(d, gen, s.firmware)
    if justified is None:
        path = justified_path()
        rows = parse_justified(path.read_text(encoding="utf-8")) if path else []
        report.justified_source = str(path) if path else ""
    else:
        rows = list(justified)
        report.justified_source = "given"
    report.justified = rows
    report.unjustified, report.stale = _judge(report.entries, rows, d.prefix)
    report.seconds = time.perf_counter() - started
    return report


# ------------------------------------------------------------------------------------------------
# MISRA C:2012


_MISRA_LINE = re.compile(
    r"^(?P<file>[^:\n]+):(?P<line>\d+):(?:\d+:)? .*?\[(?P<id>misra-c2012-[\d.]+)\]"
)


def run_misra(design: Design, folder: Path, fw: Path | None = None) -> MisraReport:
    """cppcheck's MISRA C:2012 addon over the design's runtime, law, jump test and parameter
    rule (both precisions) and the Crazyflie adapter (with the firmware's headers when ``fw``
    names them); violations in the design's folder counted by rule and by file (each (file,
    line, rule) once; the firmware's own headers are not counted)."""
    report = MisraReport()
    if shutil.which(CPPCHECK) is None:
        report.error = "cppcheck not found (apt-get install cppcheck)"
        return report
    started = time.perf_counter()
    proc = subprocess.run([CPPCHECK, "--version"], capture_output=True, text=True, check=False)
    report.version = proc.stdout.strip()
    p = design.prefix
    f32 = rename("-DHQSYM_FLOAT32", p)  # the runtime's float32 switch, <PREFIX>_FLOAT32
    groups: list[tuple[list[str], list[Path]]] = [
        ([], [folder / f"{p}_runtime.c", folder / f"{p}_control_law.c",
              folder / f"{p}_jump_test.c", folder / f"{p}_params_valid.c"]),
        ([f32], [folder / f"{p}_runtime.c", folder / f"{p}_control_law_f32.c",
                               folder / f"{p}_jump_test_f32.c",
                               folder / f"{p}_params_valid_f32.c"]),
    ]  # fmt: skip
    cf = folder / "crazyflie" / f"{p}_crazyflie.c"
    if cf.is_file():
        inc = [f"-I{folder / 'crazyflie'}"]
        if fw is not None:
            from hqsym.tools import firmware

            inc += firmware.include_flags(fw)
        groups.append(([f32, *inc], [cf]))
    seen: set[tuple[str, int, str]] = set()
    by_file: dict[str, Counter[str]] = {}
    with tempfile.TemporaryDirectory(prefix="hqsym-misra-") as tmp:
        for i, (flags, files) in enumerate(groups):
            present = [f for f in files if f.is_file()]
            report.files += [f.name for f in present if f.name not in report.files]
            args = [CPPCHECK, "--addon=misra", "--std=c99", "--platform=unix64", "--quiet",
                    f"-I{folder}", *rename(" ".join(flags), p).split(),
                    f"--cppcheck-build-dir={tmp}",
                    "--template={file}:{line}:{column}: {severity} [{id}] {message}",
                    f"-D{p.upper()}_PROVE_MISRA_{i}", *map(str, present)]  # fmt: skip
            proc = subprocess.run(args, capture_output=True, text=True, check=False)
            for line in (proc.stderr + proc.stdout).splitlines():
                m = _MISRA_LINE.match(line)
                if not m:
                    continue
                where = Path(m["file"]).resolve()
                if not where.is_relative_to(folder.resolve()):
                    continue  # the firmware's own headers
                key = (where.name, int(m["line"]), m["id"].removeprefix("misra-c2012-"))
                if key in seen:
                    continue
                seen.add(key)
                by_file.setdefault(key[0], Counter())[key[2]] += 1
    total: Counter[str] = Counter()
    for counts in by_file.values():
        total.update(counts)
    report.by_rule = dict(sorted(total.items(), key=lambda kv: _rule_key(kv[0])))
    report.by_file = {f: dict(sorted(c.items(), key=lambda kv: _rule_key(kv[0])))
                      for f, c in sorted(by_file.items())}  # fmt: skip
    report.seconds = time.perf_counter() - started
    return report


def _rule_key(rule: str) -> tuple[int, ...]:
    return tuple(int(x) for x in rule.split(".") if x.isdigit())


# ------------------------------------------------------------------------------------------------
# the text report


def format_report(report: ProveReport) -> str:
    """The report as text: one row per entry and precision, then the verdict."""
    lines = [f"hqsym prove: {report.design}", f"Frama-C {report.frama_c}; EVA options: "
             f"{' '.join(eva_options('finite'))} (finite entries; ub entries: "
             "-warn-special-float none)", ""]  # fmt: skip
    head = (
        f"{'entry':<14} {'precision':<9} {'mode':<6} {'UB':>4} {'non-fin':>7} "
        f"{'checks':>9} {'coverage':>16} {'time':>7}"
    )
    lines += [head, "-" * len(head)]
    for e in report.entries:
        if e.status != "ok":
            lines.append(f"{e.entry:<14} {e.precision:<9} {e.mode:<6} {e.status}: {e.reason}")
            continue
        checks = f"{e.checks_proven}/{e.checks_proven + e.checks_unproven}"
        cov = f"{e.coverage:5.1f}% of {e.statements}"
        lines.append(f"{e.entry:<14} {e.precision:<9} {e.mode:<6} {e.undefined_behaviour:>4} "
                     f"{e.non_finite:>7} {checks:>9} {cov:>16} {e.seconds:>6.0f}s")  # fmt: skip
    lines.append("")
    for e in report.entries:
        for a in e.alarms:
            if a.klass != "non-finite":
                lines.append(f"{a.klass}: {e.entry} ({e.precision}) {a.file}:{a.line} "
                             f"{a.function}: {a.kind} {a.property}")  # fmt: skip
    for u in report.unjustified:
        lines.append(f"unjustified: {u['entry']} ({u['precision']}) {u['file']} {u['function']}: "
                     f"{u['alarms']} non-finite alarms, {u['justified']} justified")  # fmt: skip
    for u in report.stale:
        lines.append(f"note: {u['entry']} ({u['precision']}) {u['file']} {u['function']}: "
                     f"{u['alarms']} non-finite alarms, the list allows {u['justified']} "
                     "(it can shrink)")  # fmt: skip
    if report.misra is not None:
        m = report.misra
        if m.error:
            lines.append(f"MISRA C:2012: {m.error}")
        else:
            rules = ", ".join(f"{r}: {n}" for r, n in m.by_rule.items())
            lines.append(f"MISRA C:2012 ({m.version}, {len(m.files)} files): {m.total} "
                         f"violations; by rule: {rules or 'none'}")  # fmt: skip
    verdict = "PASSED" if report.passed else "FAILED"
    lines.append(f"{verdict}: {_totals(report.entries)['undefined_behaviour']} undefined-behaviour "
                 f"alarms, {_totals(report.entries)['non_finite']} non-finite alarms "
                 f"({len(report.unjustified)} groups unjustified), "
                 f"{_totals(report.entries)['checks_unproven']} unproven checks, "
                 f"{_totals(report.entries)['hypotheses']} hypotheses of the generator "
                 "(docs/runtime.md); "
                 f"{report.seconds:.0f} s")  # fmt: skip
    return "\n".join(lines) + "\n"

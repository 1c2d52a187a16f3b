"""The Python reference of the C runtime (``hqsym/codegen/templates/runtime.c``, line for line).

:class:`ReferenceController` runs the symbolic law (CasADi, double) inside exactly the validation,
lifting, jump, Euler and fault-monitor logic of ``hqsym_update``, so tests can hold the whole C step
to it, not just the law. :class:`Status`, :class:`Fallback`, the bounds and :class:`StepOutput`
mirror the runtime header ``generated/hqsym_runtime.h`` (a test parses it to keep them in sync).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hqsym.symbolic.controller import RUNTIME_LAW_OUTPUTS, ControllerSpec, build_controller
from hqsym.symbolic.fastcall import FastFunction
from hqsym.symbolic.params import (  # re-exported: their home is hqsym.params
    DT_MAX,
    MAX_ACCELERATION,
    MAX_HOLD_TIME,
    MAX_JERK,
    MAX_PARAM,
    MAX_POSITION,
    MAX_RATE,
    MAX_STATE,
    MAX_VELOCITY,
    MIN_PARAM,
    OPTION_NAMES,
    QUAT_NORM_TOL,
    Params,
    RuntimeOptions,
)

__all__ = [
    "DT_MAX",
    "LIMITED_B1",
    "LIMITED_QUAT",
    "LIMITED_RATE",
    "LIMITED_THRUST",
    "LIMITED_Z",
    "MAX_ACCELERATION",
    "MAX_JERK",
    "MAX_HOLD_TIME",
    "MIN_PARAM",
    "MAX_PARAM",
    "MAX_POSITION",
    "MAX_RATE",
    "MAX_STATE",
    "MAX_VELOCITY",
    "MU_MIN",
    "OPTION_NAMES",
    "ONE_PLUS_C_MIN",
    "QUAT_NORM_TOL",
    "QUAT_NORM_WARN",
    "Fallback",
    "ReferenceController",
    "RuntimeOptions",
    "Status",
    "StepOutput",
]

QUAT_NORM_WARN = 0.01
MU_MIN = 1.0e-3
ONE_PLUS_C_MIN = 1.0e-4
LIMITED_THRUST = 1
LIMITED_RATE = 2
LIMITED_Z = 4
LIMITED_B1 = 8
LIMITED_QUAT = 16


class Status(enum.IntEnum):
    """Status of a runtime call (``hqsym_status_t``); 0 is success."""

    OK = 0
    ERR_NULL = 1
    ERR_PARAM = 2
    ERR_NOT_INITIALIZED = 3
    ERR_DT = 4
    ERR_SETPOINT = 5
    ERR_SETPOINT_QUAT = 6
    ERR_MEASUREMENT = 7
    ERR_MEASUREMENT_QUAT = 8
    ERR_STATE = 9
    ERR_SINGULAR = 10
    ERR_NUMERIC = 11
    ERR_STALE = 12


class Fallback(enum.IntEnum):
    """What a rejected call outputs (``hqsym_fallback_t``)."""

    NONE = 0
    HOLD = 1
    LEVEL = 2


@dataclass
class StepOutput:
    """What one update writes (``hqsym_output_t``); arrays are float64 copies."""

    status: Status
    T: float
    omega: np.ndarray
    eta1: float
    h: float
    zdot: np.ndarray
    b1dot: np.ndarray
    jumped: int
    jump_count: int
    limited: int
    fallback: Fallback


@dataclass
class _State:
    z: np.ndarray = field(default_factory=lambda: np.zeros(3))
    h: float = 1.0
    b1: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q_prev: np.ndarray = field(default_factory=lambda: np.zeros(4))
    qd_prev: np.ndarray = field(default_factory=lambda: np.zeros(4))
    has_prev: int = 0


@dataclass
class _Monitor:
    n_updates: int = 0
    n_accepted: int = 0
    n_rejected: int = 0
    n_jumps: int = 0
    rejection_streak: int = 0
    last_status: Status = Status.OK
    hold_timer: float = 0.0
    last_T: float = 0.0
    last_omega: np.ndarray = field(default_factory=lambda: np.zeros(3))
    last_dt: float = 0.0
    stale_timer: float = 0.0
    last_meas: np.ndarray = field(default_factory=lambda: np.zeros(10))


def _bounded(x: np.ndarray, bound: float) -> bool:
    return all(math.isfinite(v) and abs(v) <= bound for v in x.tolist())


def _unit(q: np.ndarray) -> np.ndarray | None:
    if not all(math.isfinite(v) for v in q.tolist()):
        return None
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not abs(n - 1.0) <= QUAT_NORM_TOL:
        return None
    return np.asarray(q * (1.0 / n))


def _norm_warn(q: np.ndarray) -> bool:
    """``| |q| - 1 | > QUAT_NORM_WARN`` for a quaternion ``_unit`` accepted."""
    return not abs(math.sqrt(float(np.dot(q, q))) - 1.0) <= QUAT_NORM_WARN


def _project(x: float, xdot: float, box: float) -> float:
    """The projection of ``hqsym.controller.project_box`` for one component."""
    return 0.0 if (box > 0 and abs(x) >= box and x * xdot > 0) else xdot


def _lift(q: np.ndarray, q_prev: np.ndarray) -> np.ndarray:
    d = q_prev[0] * q[0] + q_prev[1] * q[1] + q_prev[2] * q[2] + q_prev[3] * q[3]
    return -q if d < 0 else q


def _starts() -> dict[str, int]:
    out, i = {}, 0
    for name, k, _ in RUNTIME_LAW_OUTPUTS:
        out[name] = i
        i += k
    return out


_AT = _starts()
"""Where each of ``control_law``'s outputs starts in the concatenated vector."""
_T, _ETA1, _MU_NORM, _ONE_PLUS_C = (_AT[n] for n in ("T", "eta1", "mu_norm", "one_plus_c"))
_OMEGA_A, _OMEGA_H, _ZDOT, _B1DOT_H = (
    slice(_AT[n], _AT[n] + 3) for n in ("omega_a", "omega_h", "zdot", "b1dot_h")
)


def _clamp(x: float, lim: float) -> tuple[float, bool]:
    if lim > 0:
        if x > lim:
            return lim, True
        if x < -lim:
            return -lim, True
    return x, False


# ---- argument checks, shared by the bindings and this mirror ----


def _real_array(name: str, value: Any, shape: tuple[int, ...], finite: bool) -> np.ndarray:
    """``value`` as a float64 array of exactly ``shape`` (``-1``: any length), else
    :class:`ValueError` naming ``name``. ``finite`` also rejects NaN and Inf (the stateless
    entries); the runtime's ``update`` validates non-finite values itself and reports a status."""
    if isinstance(value, (str, bytes)) or value is None:
        raise ValueError(f"{name}: expected an array of real numbers, got {type(value).__name__}")
    if isinstance(value, np.ma.MaskedArray):
        raise ValueError(f"{name}: a masked array; fill or drop the masked values first (a mask "
                         "is not something the controller can use)")  # fmt: skip
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged nested sequences and the like
        raise ValueError(f"{name}: not an array of real numbers ({exc})") from None
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    if arr.ndim != len(shape) or any(
        s not in (-1, n) for s, n in zip(shape, arr.shape, strict=True)
    ):
        want = " x ".join("N" if s == -1 else str(s) for s in shape)
        got = " x ".join(str(n) for n in arr.shape) or "a scalar"
        raise ValueError(f"{name}: expected shape {want}, got {got}")
    out = arr.astype(float)
    if finite and not np.all(np.isfinite(out)):
        bad = np.argwhere(~np.isfinite(out))[0]
        where = f" (row {bad[0]})" if out.ndim == 2 else ""
        raise ValueError(f"{name}: NaN or Inf at index {tuple(int(i) for i in bad)}{where}")
    return out


def _real_scalar(name: str, value: Any) -> float:
    """A real scalar (numpy scalars accepted; NaN and Inf pass: the runtime rejects them)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ValueError(f"{name}: expected a real number, got {type(value).__name__}")
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


class ReferenceController:
    """The C ``hqsym_update`` in Python, on the symbolic (double) law.

    Same constructor and ``update`` contract as :class:`hqsym.runtime.CController`.
    """

    def __init__(
        self,
        params: Params | None = None,
        options: RuntimeOptions | None = None,
        spec: ControllerSpec | None = None,
    ) -> None:
        self.params = params if params is not None else Params()
        self.options = options if options is not None else RuntimeOptions()
        self._spec = spec
        self._law = FastFunction(build_controller(spec).control_law)
        self._pvec = self.params.to_vector()
        self.reset()

    def reset(self) -> None:
        """z = b1 = 0, h = +1, lifting memory and fault monitor cleared."""
        self._st = _State()
        self._mon = _Monitor()

    def set_params(self, params: Params, options: RuntimeOptions | None = None) -> Status:
        """``hqsym_set_params``: validate (the design's rules) and swap the parameters (and the
        options, kept when ``None``), keeping the state and the fault monitor; z and b1 are
        clipped to boxes that shrank below them. A rejected set returns ``ERR_PARAM`` and
        changes nothing."""
        from hqsym.designs.design import Design

        try:
            Design(spec=self._spec if self._spec is not None else ControllerSpec()).check_params(
                params
            )
        except ValueError:
            return Status.ERR_PARAM
        self.params = params
        self.options = options if options is not None else self.options
        self._pvec = params.to_vector()
        for arr, box in ((self._st.z, params.z_max), (self._st.b1, params.b1_max)):
            lim = box if box > 0 else MAX_STATE
            np.clip(arr, -lim, lim, out=arr)
        return Status.OK

    @property
    def state(self) -> dict[str, np.ndarray | float | int]:
        """The controller state (copies): z, h, b1, q_prev, qd_prev, has_prev."""
        st = self._st
        return {
            "z": st.z.copy(),
            "h": st.h,
            "b1": st.b1.copy(),
            "q_prev": st.q_prev.copy(),
            "qd_prev": st.qd_prev.copy(),
            "has_prev": st.has_prev,
        }

    def state_bytes(self) -> bytes:
        """The state as raw float64 bytes (z, h, b1, q_prev, qd_prev, has_prev)."""
        st = self._st
        raw: bytes = np.r_[st.z, st.h, st.b1, st.q_prev, st.qd_prev, st.has_prev].tobytes()
        return raw

    @property
    def monitor(self) -> dict[str, object]:
        """The fault monitor: counters, streak, hold timer (as :class:`CController.monitor`)."""
        m = self._mon
        return {
            "n_updates": m.n_updates,
            "n_accepted": m.n_accepted,
            "n_rejected": m.n_rejected,
            "n_jumps": m.n_jumps,
            "rejection_streak": m.rejection_streak,
            "last_status": m.last_status,
            "hold_timer": m.hold_timer,
        }

    def set_logic(self, h: float) -> Status:
        """Set the logic variable; anything but +-1 is ``ERR_STATE``."""
        if h not in (1.0, -1.0):
            return Status.ERR_STATE
        self._st.h = float(h)
        return Status.OK

    def _eval(self, ref: np.ndarray, meas: np.ndarray, state: np.ndarray) -> np.ndarray:
        return np.concatenate(self._law(ref, meas, state, self._pvec))

    def _validate(
        self, sp: np.ndarray, ms: np.ndarray, dt: float
    ) -> tuple[Status, np.ndarray, np.ndarray]:
        st = self._st
        ref, meas = np.array(sp, dtype=float), np.array(ms, dtype=float)
        if not (math.isfinite(dt) and dt > 0 and dt <= DT_MAX):
            return Status.ERR_DT, ref, meas
        if not (
            _bounded(ref[0:3], MAX_POSITION)
            and _bounded(ref[3:6], MAX_VELOCITY)
            and _bounded(ref[6:9], MAX_ACCELERATION)
            and _bounded(ref[9:12], MAX_JERK)
            and _bounded(ref[16:19], MAX_RATE)
        ):
            return Status.ERR_SETPOINT, ref, meas
        qd = _unit(ref[12:16])
        if qd is None:
            return Status.ERR_SETPOINT_QUAT, ref, meas
        if not (_bounded(meas[0:3], MAX_POSITION) and _bounded(meas[3:6], MAX_VELOCITY)):
            return Status.ERR_MEASUREMENT, ref, meas
        q = _unit(meas[6:10])
        if q is None:
            return Status.ERR_MEASUREMENT_QUAT, ref, meas
        if (
            st.h not in (1.0, -1.0)
            or not _bounded(st.z, MAX_STATE)
            or not _bounded(st.b1, MAX_STATE)
            or st.has_prev not in (0, 1)
            or (
                st.has_prev == 1
                and not (np.all(np.isfinite(st.q_prev)) and np.all(np.isfinite(st.qd_prev)))
            )
        ):
            return Status.ERR_STATE, ref, meas
        if st.has_prev:
            qd = _lift(qd, st.qd_prev)
            q = _lift(q, st.q_prev)
        ref[12:16], meas[6:10] = qd, q
        return Status.OK, ref, meas

    @staticmethod
    def _guards(law: np.ndarray) -> Status:
        if not math.isfinite(law[_MU_NORM]):
            return Status.ERR_NUMERIC
        if not law[_MU_NORM] > MU_MIN:
            return Status.ERR_SINGULAR
        if not math.isfinite(law[_ONE_PLUS_C]):
            return Status.ERR_NUMERIC
        if not law[_ONE_PLUS_C] > ONE_PLUS_C_MIN:
            return Status.ERR_SINGULAR
        if not math.isfinite(float(np.sum(law))):  # the C sum (NaN or Inf anywhere: not finite)
            return Status.ERR_NUMERIC
        return Status.OK

    def _safe_output(self, ms: np.ndarray | None, dt: float, status: Status) -> StepOutput:
        mon, P, opt = self._mon, self.params, self.options
        omega = np.zeros(3)
        if mon.n_accepted > 0 and mon.hold_timer < opt.hold_time:
            fallback, T = Fallback.HOLD, mon.last_T
            omega = mon.last_omega.copy()
        else:
            fallback = Fallback.LEVEL
            T = opt.fallback_thrust_ratio * P.m * P.g
            q = _unit(np.asarray(ms[6:10], dtype=float)) if ms is not None else None
            if q is not None:
                bx = 2.0 * (q[1] * q[3] - q[0] * q[2])
                by = 2.0 * (q[2] * q[3] + q[0] * q[1])
                bz = q[0] * q[0] - q[1] * q[1] - q[2] * q[2] + q[3] * q[3]
                s = math.sqrt(bx * bx + by * by)
                if not bz < 0:
                    omega = np.array([-P.kq * by, P.kq * bx, 0.0])
                elif s > 1e-6:  # beyond 90 deg: magnitude 2 - s, the same axis
                    gain = P.kq * (2.0 - s) / s
                    omega = np.array([-gain * by, gain * bx, 0.0])
                else:  # exactly inverted: about body x
                    omega = np.array([2.0 * P.kq, 0.0, 0.0])
        ok_dt = math.isfinite(dt) and dt > 0 and dt <= DT_MAX
        mon.hold_timer += dt if ok_dt else mon.last_dt
        z3 = np.zeros(3)
        h = self._st.h if self._st.h in (1.0, -1.0) else 0.0  # a corrupted h is not repeated
        return StepOutput(status, T, omega, 0.0, h, z3, z3.copy(), 0, mon.n_jumps, 0, fallback)

    def _reject(self, ms: np.ndarray | None, dt: float, status: Status) -> StepOutput:
        mon = self._mon
        mon.n_rejected += 1
        mon.rejection_streak += 1
        mon.last_status = status
        return self._safe_output(ms, dt, status)

    def update(self, setpoint: np.ndarray, measurement: np.ndarray, dt: float) -> StepOutput:
        """One control step: ``setpoint[19] = [pd, vd, ad, jd, qd, wd]``, ``measurement[10] =
        [p, v, q]``, ``dt`` [s] the period until the next call."""
        # exactly CController's argument checks: a wrong shape or type is a ValueError
        raw_sp = _real_array("setpoint", setpoint, (19,), finite=False)
        raw_ms = _real_array("measurement", measurement, (10,), finite=False)
        dt = _real_scalar("dt", dt)
        self._mon.n_updates += 1
        st, opt = self._st, self.options
        status, ref, meas = self._validate(raw_sp, raw_ms, dt)
        if status != Status.OK:
            return self._reject(raw_ms, dt, status)
        quat_warn = _norm_warn(raw_sp[12:16]) or _norm_warn(raw_ms[6:10])
        mon = self._mon  # a stuck sensor: the same measurement, bit for bit, for stale_time
        if opt.stale_time > 0:
            # bit for bit, as the C runtime compares (+0.0 and -0.0 differ; NaN repeats)
            if mon.last_meas.tobytes() == raw_ms.tobytes():
                mon.stale_timer += dt
            else:
                mon.last_meas, mon.stale_timer = raw_ms.copy(), 0.0
            if mon.stale_timer >= opt.stale_time:
                return self._reject(raw_ms, dt, Status.ERR_STALE)
        law = self._eval(ref, meas, np.r_[st.z, st.h, st.b1])
        status = self._guards(law)
        if status != Status.OK:
            return self._reject(meas, dt, status)
        # one evaluation: the law is affine in h, so a jump (10c) needs no second one
        h, jumped = st.h, 0
        if h * law[_ETA1] <= -self.params.delta:
            h, jumped = -h, 1
        omega_law = law[_OMEGA_A] + h * law[_OMEGA_H]
        b1dot = np.array([_project(float(st.b1[i]), float(h * law[_B1DOT_H][i]),
                                   self.params.b1_max) for i in range(3)])  # fmt: skip
        zdot = law[_ZDOT]
        limited = LIMITED_QUAT if quat_warn else 0
        z_next, b1_next = np.zeros(3), np.zeros(3)
        # clip to the boxes the law projects onto (HQSYM_MAX_STATE when a box is off): the step
        # never commits a state that validation would reject
        P = self.params
        z_box = P.z_max if P.z_max > 0 else MAX_STATE
        b1_box = P.b1_max if P.b1_max > 0 else MAX_STATE
        for i in range(3):
            z_next[i], hz = _clamp(st.z[i] + dt * zdot[i], z_box)
            b1_next[i], hb = _clamp(st.b1[i] + dt * b1dot[i], b1_box)
            limited |= (LIMITED_Z if hz else 0) | (LIMITED_B1 if hb else 0)
        if not math.isfinite(float(np.sum(z_next) + np.sum(b1_next))):
            return self._reject(meas, dt, Status.ERR_NUMERIC)
        st.z, st.b1, st.h = z_next, b1_next, float(h)
        st.q_prev, st.qd_prev, st.has_prev = meas[6:10].copy(), ref[12:16].copy(), 1
        T = float(law[_T])
        if opt.thrust_max > 0 and T > opt.thrust_max:
            T = opt.thrust_max
            limited |= LIMITED_THRUST
        omega = np.zeros(3)
        for i in range(3):
            omega[i], hr = _clamp(float(omega_law[i]), opt.rate_max)
            limited |= LIMITED_RATE if hr else 0
        mon = self._mon
        mon.n_accepted += 1
        mon.n_jumps += jumped
        mon.rejection_streak = 0
        mon.last_status = Status.OK
        mon.hold_timer = 0.0
        mon.last_T, mon.last_omega, mon.last_dt = T, omega.copy(), dt
        return StepOutput(
            Status.OK,
            T,
            omega,
            float(law[_ETA1]),
            st.h,
            zdot.copy(),
            b1dot.copy(),
            jumped,
            mon.n_jumps,
            limited,
            Fallback.NONE,
        )

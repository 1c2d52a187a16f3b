"""``hqsym verify``: the derivative-correctness certificate of a design.

Every row is one check with a formula, a scale, a tolerance and the worst figure found; the design
passes only when every row does. Each tolerance is justified next to its row (see ``_ROWS``) and
in ``docs/verify.md``. The rows:

* ``lyapunov_identity``: ``dV/dt = -kV0 kz W0 - k kq |eps1|^2`` along the closed loop, ``dV/dt``
  by forward AD, on random flow states;
* ``lyapunov_fd``: the same identity with ``dV/dt`` from central differences of ``V`` along the
  exact closed-loop flow (Richardson-extrapolated), so the first row does not rest on AD alone;
  both rows sample states strictly inside the boxes ``|z_i| < z_max``, ``|b1_i| < b1_max``;
* ``lyapunov_boundary`` (when a box is on): ``dV/dt <= -kV0 kz W0 - k kq |eps1|^2`` on states
  with components of ``z`` and ``b1`` on and beyond their boxes, the true bias within ``b_max``;
* ``vbar0_positive``, ``w0_nonnegative``, ``ubar0_within_sup``, ``assumption4``: a sampled check
  of Assumption 2 for the position law (weak-Lyapunov: it does not prove global stability);
* ``closed_form_gradient`` (when the law supplies one): closed form against AD;
* ``omega01_fd``, ``dvr_fd``: the feed-forward rate and ``D_v0 R(q0)`` against central
  differences of ``q0``; ``q0_optimal``: ``q0`` minimises ``trace(I - R Rd^T)`` over the rotations
  that keep the thrust axis (dense search plus golden section);
* ``c_double``, ``c_float32``, ``c_jump``: the generated C against the symbolic design;
* ``self_test``: the Lyapunov row on a copy with ``omega1*`` sign-flipped must fail.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from hqsym.bindings.evaluate import evaluate_mapped
from hqsym.designs.design import Design, default_design
from hqsym.symbolic import so3
from hqsym.symbolic.certificate import certificate_function, closed_loop_field
from hqsym.symbolic.params import Params, SymbolicParams
from hqsym.symbolic.position_law import assumption4_margin
from hqsym.symbolic.reference import Circle, Figure8, Hover, ReferenceSource

__all__ = ["SAMPLE_REFERENCES", "Report", "Row", "sample_law_inputs", "verify"]

U32 = 2.0**-24
"""float32 unit roundoff."""


@dataclass
class Row:
    """One check of the certificate."""

    name: str
    formula: str
    scale: str
    tolerance: float
    worst: float
    passed: bool
    samples: int
    note: str = ""
    counterexample: dict[str, Any] | None = None
    """the worst input found (sampled or searched): every input of the row, and the parameters"""


def _short(x: Any) -> str:
    if isinstance(x, list):
        return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"
    return f"{x:.4g}" if isinstance(x, float) else str(x)


@dataclass
class Report:
    """The certificate of one design: its rows and what it took."""

    design: str
    design_hash: str
    params: dict[str, float]
    rows: list[Row] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def passed(self) -> bool:
        """True when every row passed."""
        return bool(self.rows) and all(r.passed for r in self.rows)

    def failed(self) -> list[str]:
        """Names of the failing rows."""
        return [r.name for r in self.rows if not r.passed]

    def to_json(self) -> str:
        """Strict JSON (no NaN: a non-finite worst figure is written as null)."""

        def clean(x: Any) -> Any:
            if isinstance(x, float) and not math.isfinite(x):
                return None
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            if isinstance(x, list):
                return [clean(v) for v in x]
            return x

        data = asdict(self)
        data["passed"] = self.passed
        data["rows"] = [{k: clean(v) for k, v in r.items()} for r in data["rows"]]
        return json.dumps(data, indent=2, allow_nan=False)

    def format_table(self) -> str:
        """The report as a plain-text table."""
        lines = [
            f"hqsym verify: design {self.design} ({self.design_hash}), at its default parameters",
            "",
            f"{'check':<22} {'worst':>10} {'tolerance':>10}  {'result':<6} formula [scale]",
        ]
        for r in self.rows:
            worst = f"{r.worst:.3g}" if math.isfinite(r.worst) else str(r.worst)
            lines.append(
                f"{r.name:<22} {worst:>10} {r.tolerance:>10.3g}  "
                f"{'PASS' if r.passed else 'FAIL':<6} {r.formula} [{r.scale}]; n = {r.samples}"
                + (f"; {r.note}" if r.note else "")
            )
            if r.counterexample is not None:
                ce = r.counterexample
                shown = ", ".join(
                    f"{k} = {_short(ce[k])}"
                    for k in ("p0", "v0", "q", "z", "h", "b1", "b")
                    if k in ce
                )
                if shown:  # a row of the parameters alone (assumption4) has no state
                    lines.append(f"{'':<22} worst at {shown}")
        lines += [
            "",
            "The position-law rows sample Assumption 2 (a weak-Lyapunov check): they do not prove "
            "global stability.",
            f"{'PASS' if self.passed else 'FAIL'}: {sum(r.passed for r in self.rows)} of "
            f"{len(self.rows)} checks passed in {self.seconds:.1f} s"
            + ("" if self.passed else f" (failed: {', '.join(self.failed())})"),
        ]
        return "\n".join(lines) + "\n"


SAMPLE_REFERENCES: tuple[ReferenceSource, ...] = (  # circles, figure eights and a hover
    Circle(),
    Circle(radius=2.0, rate=0.8, yaw=0.4),
    Figure8(yaw="phase"),
    Figure8(ax=2.0, ay=1.0, az=0.3, rate=0.7, yaw=-1.0, yaw_rate=0.3),
    Hover(position=(1.0, -2.0, -1.5), yaw=2.0, yaw_rate=-0.5),
)


def sample_law_inputs(
    rng: np.random.Generator, n: int, K: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``n`` random ``(ref, meas, state, b)`` rows: five references at random times, uniform
    attitudes, both ``h``, position errors from 1 cm to 300 m, velocity errors from 1 cm/s to
    10 m/s, ``z`` of a few ``K``, and ``b1``, ``b`` within ``0.9 K`` (Assumption 3)."""
    refs = np.array([SAMPLE_REFERENCES[i % 5].at(float(t)).vector()
                     for i, t in enumerate(rng.uniform(0, 60, n))])  # fmt: skip
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p = refs[:, 0:3] + 10.0 ** rng.uniform(-2, 2.5, (n, 1)) * rng.normal(size=(n, 3))
    v = refs[:, 3:6] + 10.0 ** rng.uniform(-2, 1, (n, 1)) * rng.normal(size=(n, 3))
    h = rng.choice([-1.0, 1.0], size=(n, 1))
    z = 2.0 * K * rng.normal(size=(n, 3))
    b1 = rng.uniform(-0.9 * K, 0.9 * K, (n, 3))
    b = rng.uniform(-0.9 * K, 0.9 * K, (n, 3))
    return refs, np.hstack([p, v, q]), np.hstack([z, h, b1]), b


def _unit_rows(x: np.ndarray, cols: slice) -> np.ndarray:
    y = x.copy()
    y[:, cols] /= np.linalg.norm(y[:, cols], axis=1, keepdims=True)
    return np.asarray(y, dtype=float)


def _moved(X: np.ndarray, dX: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``X + s dX`` per row, with the quaternions qd (ref 12:16) and q (meas 25:29) put back on
    the unit sphere (a smooth retraction: central differences stay second order)."""
    Y = X + s[:, None] * dX
    Y = _unit_rows(Y, slice(12, 16))
    return _unit_rows(Y, slice(25, 29))


def _split(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return X[:, 0:19], X[:, 19:29], X[:, 29:36]


def _richardson(f: Callable[[np.ndarray], np.ndarray], s: np.ndarray) -> np.ndarray:
    """Central difference at step ``s`` and ``s/2``, Richardson-extrapolated (error O(s^4))."""
    d1 = (f(s) - f(-s)) / (2 * s[:, None])
    d2 = (f(s / 2) - f(-s / 2)) / s[:, None]
    return np.asarray((4 * d2 - d1) / 3, dtype=float)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise quaternion product (scalar first)."""
    w1, v1, w2, v2 = a[:, :1], a[:, 1:], b[:, :1], b[:, 1:]
    return np.hstack([w1 * w2 - np.sum(v1 * v2, 1, keepdims=True),
                      w1 * v2 + w2 * v1 + np.cross(v1, v2)])  # fmt: skip


def _conj(q: np.ndarray) -> np.ndarray:
    return np.asarray(q * np.array([1.0, -1, -1, -1]), dtype=float)


SEARCH_STARTS = 24
"""Fixed low-discrepancy starts of every search, beside the worst samples: the search does not
depend on the sample's luck (a small ``-n`` or an unlucky seed)."""
SEARCH_WORST = 8
"""Worst samples each search also starts from."""


def _minimize(
    margin: ca.SX,
    x: ca.SX,
    fixed: list[ca.SX],
    values: list[np.ndarray],
    starts: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    iters: int = 300,
) -> tuple[float, np.ndarray]:
    """The smallest ``margin(x; fixed = values)`` found in the box ``[lo, hi]`` by descent from
    every start at once: each start takes normalised steps along CasADi's exact gradient, its
    step length growing by 1.5 after a decrease and halving otherwise (a derivative-based local
    search, vectorised over the starts); returns the best value and its ``x``."""
    m = len(starts)
    fg = ca.Function("margin", [x, *fixed], [margin, ca.gradient(margin, x)]).map(m)
    vals = [np.tile(np.asarray(v, float).reshape(-1, 1), (1, m)) for v in values]

    def evaluate(Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f, g = fg(Y.T, *vals)
        fv, gv = np.asarray(f, float).ravel(), np.asarray(g, float).T
        bad = ~(np.isfinite(fv) & np.all(np.isfinite(gv), axis=1))
        fv[bad], gv[bad] = np.inf, 0.0
        return fv, gv

    Y = np.clip(np.asarray(starts, float), lo, hi)
    with np.errstate(all="ignore"):
        F, G = evaluate(Y)
        step = 0.1 * (1.0 + np.linalg.norm(Y, axis=1))
        for _ in range(iters):
            gn = np.linalg.norm(G, axis=1, keepdims=True)
            C = np.clip(Y - step[:, None] * G / np.where(gn > 0, gn, 1.0), lo, hi)
            Fc, Gc = evaluate(C)
            better = Fc < F
            Y[better], F[better], G[better] = C[better], Fc[better], Gc[better]
            step = np.where(better, step * 1.5, step * 0.5)
            if np.all(step < 1e-12 * (1.0 + np.linalg.norm(Y, axis=1))):
                break
    k = int(np.argmin(F))
    return float(F[k]), Y[k].copy()


def _halton(n: int, dim: int) -> np.ndarray:
    """The first ``n`` points of the Halton sequence in ``[0, 1)^dim`` (deterministic)."""
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37][:dim]
    out = np.zeros((n, dim))
    for j, b in enumerate(primes):
        for i in range(n):
            f, k, r = 1.0, i + 1, 0.0
            while k > 0:
                f /= b
                r += f * (k % b)
                k //= b
            out[i, j] = r
    return out


def _law_starts(n: int) -> np.ndarray:
    """``n`` fixed ``(p0, v0)`` starts: Halton directions in R^6 at radii 1e-2 to 1e3."""
    u = _halton(n, 7)
    d = np.tan(np.pi * (u[:, :6] - 0.5))  # Cauchy-like: every direction, heavy tails
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(d * 10.0 ** (-2 + 5 * u[:, 6:7]), float)


class _Checker:
    def __init__(self, design: Design, params: Params, n: int, seed: int) -> None:
        self.design = design
        self.spec = design.spec
        self.params = params
        self.pvec = design.vector(params)
        self.F = design.functions()
        self.n = n
        self.rng = np.random.default_rng(seed)
        ref, meas, state, b = sample_law_inputs(self.rng, n, params.K)
        self.ref, self.meas, self.b = ref, meas, b
        # as sampled (z of a few K: inside and beyond the box), for the derivative and C rows
        self.state = self._flow(state)
        # strictly inside the boxes, where the flow identity holds
        inside = state.copy()
        for cols, box in ((slice(0, 3), params.z_max), (slice(4, 7), params.b1_max)):
            if box > 0:
                inside[:, cols] = 0.99 * box * np.tanh(inside[:, cols] / box)
        self.inside = self._flow(inside)
        # on and beyond the boxes (half the components, 1x to 3x), the true bias within b_max
        edge = inside.copy()
        for cols, box in ((slice(0, 3), params.z_max), (slice(4, 7), params.b1_max)):
            if box > 0:
                x = edge[:, cols]
                pick = self.rng.random(x.shape) < 0.5
                scale = np.where(self.rng.random(x.shape) < 0.5, 1.0,
                                 self.rng.uniform(1.0, 3.0, x.shape))  # fmt: skip
                x[pick] = (np.sign(self.rng.normal(size=x.shape)) * box * scale)[pick]
        self.boundary = self._flow(edge)
        self.b_declared = self.rng.uniform(-params.b_max, params.b_max, (n, 3))
        self.cert = certificate_function(self.spec)
        self.field = closed_loop_field(self.spec)
        self._f32_ratio = np.zeros(0)

    def _flow(self, state: np.ndarray) -> np.ndarray:
        """``state`` with ``h`` flipped where ``h eta1 < -delta``: flow-set states (10b)."""
        eta1 = evaluate_mapped(self.F.law, self.ref, self.meas, state, self.pvec)["eta1"][:, 0]
        out: np.ndarray = state.copy()
        out[state[:, 3] * eta1 < -self.params.delta, 3] *= -1
        return out

    def _row(self, name: str, formula: str, scale: str, tol: float, err: np.ndarray,
             note: str = "") -> Row:  # fmt: skip
        err = np.asarray(err, float).ravel()
        worst = float(np.max(err)) if err.size else math.nan
        ok = bool(err.size) and bool(np.all(np.isfinite(err))) and worst <= tol
        if not np.all(np.isfinite(err)):
            worst = math.inf
        return Row(name, formula, scale, tol, worst, ok, int(err.size), note)

    # ---- the Lyapunov rows ----

    def _identity_errors(self, cert: ca.Function) -> np.ndarray:
        r = evaluate_mapped(cert, self.ref, self.meas, self.inside, self.pvec, self.b)
        vdot, rhs = r["Vdot"][:, 0], r["rhs"][:, 0]
        return np.asarray(np.abs(vdot - rhs) / np.maximum(1.0, np.abs(rhs)))

    def lyapunov_identity(self) -> Row:
        # AD of V and the law's own rounding: ~1e-15 relative is measured for the paper's law;
        # 1e-9 leaves six decades for other laws and still fails a sign error (percents)
        err = self._identity_errors(self.cert)
        found, example = self._lyapunov_search(err, self.inside, self.b, identity=True)
        row = self._row("lyapunov_identity", "|Vdot - rhs|, rhs = -kV0 kz W0 - k kq |eps1|^2",
                        "max(1, |rhs|)", 1e-9, np.r_[err, found],
                        "Vdot by forward AD; sampled, then searched")  # fmt: skip
        row.counterexample = example
        return row

    def _example(self, ref: np.ndarray, meas: np.ndarray, state: np.ndarray,
                 b: np.ndarray | None) -> dict[str, Any]:  # fmt: skip
        """One input of the Lyapunov rows, every field named (positions relative to the
        reference as p0, v0, and as given)."""
        names = ("pd", "vd", "ad", "jd", "qd", "wd")
        cuts = (0, 3, 6, 9, 12, 16, 19)
        out: dict[str, Any] = {
            "p0": [float(a) for a in meas[0:3] - ref[0:3]],
            "v0": [float(a) for a in meas[3:6] - ref[3:6]],
            "q": [float(a) for a in meas[6:10] / np.linalg.norm(meas[6:10])],
            "z": [float(a) for a in state[0:3]],
            "h": float(state[3]),
            "b1": [float(a) for a in state[4:7]],
            "reference": {
                k: [float(a) for a in ref[cuts[i] : cuts[i + 1]]] for i, k in enumerate(names)
            },  # fmt: skip
            "params": self.params.as_dict(),
        }
        if b is not None:
            out["b"] = [float(a) for a in b]
        return out

    def _worst_example(self, err: np.ndarray) -> dict[str, Any]:
        """The sampled input (of ``self.ref``, ``self.meas``, ``self.state``) where ``err`` is
        largest."""
        e = np.asarray(err, float)
        k = int(np.nanargmax(e)) if np.any(np.isfinite(e)) else 0
        return self._example(self.ref[k], self.meas[k], self.state[k], None)

    def _lyapunov_search(self, err: np.ndarray, states: np.ndarray, b: np.ndarray,
                         identity: bool) -> tuple[float, dict[str, Any]]:  # fmt: skip
        """Search near the worst samples for a larger identity residual (``identity``) or a
        larger excess of the inequality ``Vdot <= rhs`` on and beyond the boxes; returns the
        worst row value found and the input that gives it (the worst sample's if the search
        found nothing worse)."""
        P = self.params
        i = int(np.argmax(err))
        ref_i, h_i = self.ref[i], float(states[i, 3])
        y = ca.SX.sym("y", 19)  # p, v, q (any norm), z, b1, b
        ref, h = ca.SX.sym("ref", 19), ca.SX.sym("h")
        pvec = ca.SX.sym("p", len(self.pvec))
        meas = ca.vertcat(y[0:6], y[6:10] / ca.norm_2(y[6:10]))
        state = ca.vertcat(y[10:13], h, y[13:16])
        vdot, rhs, _ = self.cert(ref, meas, state, pvec, y[16:19])
        r = (vdot - rhs) / ca.fmax(1, ca.fabs(rhs))
        margin = -r * r if identity else -r
        worst = np.argsort(-err)[:SEARCH_WORST]
        starts = np.hstack([self.meas[worst], states[worst][:, [0, 1, 2, 4, 5, 6]], b[worst]])
        span = 1e3 + np.abs(ref_i[0:6])
        K = P.K
        zb = (0.99 if identity else 3.0) * (P.z_max if P.z_max > 0 else 10 * K)
        bb = (0.99 if identity else 3.0) * (P.b1_max if P.b1_max > 0 else 10 * K)
        bt = 0.9 * K if identity else P.b_max
        hi = np.r_[span, np.full(4, 2.0), np.full(3, zb), np.full(3, bb), np.full(3, bt)]
        lo = np.r_[-span, np.full(4, -2.0), -hi[10:19]]
        best, yb = _minimize(margin, y, [ref, h, pvec], [ref_i, np.array([h_i]), self.pvec],
                             starts, lo, hi, iters=120)  # fmt: skip
        found = math.sqrt(max(0.0, -best)) if identity else max(0.0, -best)
        if found > float(err[i]):
            meas_b = np.r_[yb[0:6], yb[6:10] / np.linalg.norm(yb[6:10])]
            state_b = np.r_[yb[10:13], h_i, yb[13:16]]
            return found, self._example(ref_i, meas_b, state_b, yb[16:19])
        return found, self._example(self.ref[i], self.meas[i], states[i], b[i])

    def self_test(self) -> Row:
        def broken(e: dict[str, ca.SX]) -> tuple[ca.SX, ca.SX]:
            # omega = omega01 + R0^T (-omega1* - kq h eps1) with omega1* sign-flipped
            return e["omega"] + 2 * e["R0"].T @ e["omega1_star"], e["b1dot"]

        err = self._identity_errors(certificate_function(self.spec, override=broken))
        broken_row = self._row("x", "", "", 1e-9, err)
        # the row passes when the broken copy FAILS the identity row
        return Row("self_test", "lyapunov_identity on a copy with omega1* sign-flipped must FAIL",
                   "max(1, |rhs|)", 1e-9, broken_row.worst, not broken_row.passed,
                   broken_row.samples,
                   "worst is the broken copy's; PASS means it was caught")  # fmt: skip

    def lyapunov_fd(self, m: int = 60) -> Row:
        # central differences of V along the exact closed-loop field, Richardson-extrapolated:
        # truncation O(s^4), rounding ~ eps |V| / s; with s = 1e-3 / (1 + |Xdot|) both stay below
        # ~1e-8 relative, so 1e-6 is a safe tolerance that still fails any wrong term
        idx = np.arange(min(m, self.n))
        ref, meas, state, b = self.ref[idx], self.meas[idx], self.inside[idx], self.b[idx]
        field_ = evaluate_mapped(self.field, ref, meas, state, self.pvec, b)
        X = np.hstack([ref, meas, state])
        dX = np.hstack([field_["ref_dot"], field_["meas_dot"], field_["state_dot"]])
        s = 1e-3 / (1 + np.linalg.norm(dX, axis=1))
        lyap = self.F.lyapunov

        def V(t: np.ndarray) -> np.ndarray:
            r_, m_, s_ = _split(_moved(X, dX, t))
            return evaluate_mapped(lyap, r_, m_, s_, self.pvec, b)["V"]

        vdot_fd = _richardson(V, s)[:, 0]
        cert = evaluate_mapped(self.cert, ref, meas, state, self.pvec, b)
        rhs = cert["rhs"][:, 0]
        err = np.abs(vdot_fd - rhs) / np.maximum(1.0, np.abs(rhs))
        row = self._row("lyapunov_fd", "|dV/dt by central differences along the flow - rhs|",
                        "max(1, |rhs|)", 1e-6, err, "Richardson, s = 1e-3/(1+|Xdot|)")  # fmt: skip
        k = int(np.nanargmax(err)) if np.any(np.isfinite(err)) else 0
        row.counterexample = self._example(ref[k], meas[k], state[k], b[k])
        return row

    def lyapunov_boundary(self) -> Row | None:
        # the projection onto the boxes turns the identity into dV/dt <= rhs: the dropped terms
        # are kV0 (Sat_K(z_i) - b_i) z_i' and (b1_i - b_i) b1_i' / kb1, positive where an
        # outward component is removed; same rounding as the identity row, hence the same 1e-9
        P = self.params
        if P.z_max == 0 and P.b1_max == 0:
            return None  # no box: the identity rows cover every state
        r = evaluate_mapped(self.cert, self.ref, self.meas, self.boundary, self.pvec,
                            self.b_declared)  # fmt: skip
        vdot, rhs = r["Vdot"][:, 0], r["rhs"][:, 0]
        scale = np.maximum(1.0, np.abs(rhs))
        excess = np.maximum(0.0, vdot - rhs) / scale
        dropped = int(np.sum(rhs - vdot > 1e-9 * scale))
        signed = (vdot - rhs) / scale
        found, example = self._lyapunov_search(signed, self.boundary, self.b_declared,
                                               identity=False)  # fmt: skip
        row = self._row("lyapunov_boundary", "max(0, Vdot - rhs), z and b1 on and beyond their "
                        "boxes", "max(1, |rhs|)", 1e-9, np.r_[excess, found],
                        f"|b_i| <= b_max = {P.b_max:g}; the projection drops a term in "
                        f"{dropped} of {len(rhs)} states; sampled, then searched")  # fmt: skip
        row.counterexample = example
        return row

    # ---- the position law (Assumption 2, sampled) ----

    def _law_samples(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n
        radius = 10.0 ** self.rng.uniform(-6, 3, n)
        d = self.rng.normal(size=(n, 6))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        x = radius[:, None] * d
        return x[:, :3], x[:, 3:]

    def position_law(self) -> list[Row]:
        law = self.spec.law
        names = self.design.param_names
        p0, v0 = ca.SX.sym("p0", 3), ca.SX.sym("v0", 3)
        p = ca.SX.sym("params", len(names))
        P = SymbolicParams(p, names)
        u, V = law.ubar0(p0, v0, P), law.Vbar0(p0, v0, P)
        grad = ca.gradient(V, ca.vertcat(p0, v0))
        W0 = law.function(self.spec.gradient_used)(p0, v0, p)[3]
        sup = law.ubar0_sup(P)
        F = ca.Function("pl", [p0, v0, p], [u, V, grad, W0, sup])
        P0, V0 = self._law_samples()
        r = evaluate_mapped(F, P0, V0, self.pvec)
        U, Vb, G, W = r["o0"], r["o1"][:, 0], r["o2"], r["o3"][:, 0]
        sup_val = float(r["o4"][0, 0])
        V_origin = float(F(np.zeros(3), np.zeros(3), self.pvec)[1])
        rows = []
        x = ca.vertcat(p0, v0)
        nx2 = ca.dot(x, x)
        G_sym = grad
        scale_sym = 1 + ca.norm_2(G_sym) * ca.norm_2(ca.vertcat(v0, u))
        starts_fixed = _law_starts(SEARCH_STARTS)
        lo, hi = np.full(6, -1e3), np.full(6, 1e3)

        def search(margin: ca.SX, sample_margin: np.ndarray) -> tuple[float, np.ndarray]:
            worst = np.argsort(sample_margin)[:SEARCH_WORST]
            starts = np.vstack([np.hstack([P0, V0])[worst], starts_fixed])
            return _minimize(margin, ca.vertcat(p0, v0), [p], [self.pvec], starts, lo, hi)

        def example(xv: np.ndarray) -> dict[str, Any]:
            return {"p0": [float(a) for a in xv[:3]], "v0": [float(a) for a in xv[3:]],
                    "params": self.params.as_dict()}  # fmt: skip

        # Vbar0 > 0 away from the origin and = 0 at it: a sign test on Vbar0 / |x|^2, sampled
        # and searched (worst = -min Vbar0 / |x|^2)
        X6 = np.hstack([P0, V0])
        m_samples = Vb / np.sum(X6**2, axis=1)
        m_search, x_search = search(V / nx2, m_samples)
        i = int(np.argmin(m_samples))
        worst_x = x_search if m_search < m_samples[i] else X6[i]
        m_min = min(m_search, float(m_samples[i]))
        rows.append(Row("vbar0_positive", "Vbar0(0,0) = 0 and Vbar0 > 0 at every sample and "
                        "search point", "|(p0, v0)|^2", 0.0,
                        max(abs(V_origin), max(0.0, -m_min)),
                        bool(V_origin == 0.0 and m_min > 0), len(Vb) + 1,
                        f"samples log-uniform in 1e-6 <= |(p0, v0)| <= 1e3, then a gradient "
                        f"descent from {SEARCH_WORST + SEARCH_STARTS} starts; min "
                        f"Vbar0/|x|^2 = {m_min:.3g}",
                        example(worst_x)))  # fmt: skip
        # W0 = -<grad Vbar0, [v0; ubar0]> >= 0, up to the rounding of the inner product
        scale = 1 + np.linalg.norm(G, axis=1) * np.linalg.norm(np.hstack([V0, U]), axis=1)
        w_samples = W / scale
        w_search, xw = search(W0 / scale_sym, w_samples)
        i = int(np.argmin(w_samples))
        worst_x = xw if w_search < w_samples[i] else X6[i]
        excess = np.r_[np.maximum(0.0, -w_samples), max(0.0, -w_search)]
        row = self._row("w0_nonnegative", "max(0, -W0) at every sample and search point",
                        "1 + |grad Vbar0| |[v0; ubar0]|", 1e-12, excess,
                        f"min W0/scale = {min(w_search, float(w_samples[i])):.3g}")  # fmt: skip
        row.counterexample = example(worst_x)
        rows.append(row)
        sup_fn = ca.Function("sup", [p], [sup])
        sup_val = float(sup_fn(self.pvec))
        u_samples = (sup_val - np.linalg.norm(U, axis=1)) / max(sup_val, 1e-300)
        u_search, xu = search((sup - ca.norm_2(u)) / ca.fmax(sup, 1e-300), u_samples)
        i = int(np.argmin(u_samples))
        worst_x = xu if u_search < u_samples[i] else X6[i]
        excess = np.r_[np.maximum(0.0, -u_samples), max(0.0, -u_search)]
        row = self._row("ubar0_within_sup", "max(0, |ubar0| - ubar0_sup) at every sample and "
                        "search point", "ubar0_sup", 1e-12, excess,
                        f"ubar0_sup = {sup_val:.6g}")  # fmt: skip
        row.counterexample = example(worst_x)
        rows.append(row)
        Fm = ca.Function("a4", [p], [assumption4_margin(law, P)])
        margin = float(Fm(self.pvec))
        rows.append(Row("assumption4", "ubar0_sup + sqrt(3) K < g (margin = g - lhs)", "g", 0.0,
                        -margin / self.params.g, margin > 0, 1,
                        f"margin {margin:.6g} m/s^2 at the default parameters",
                        {"params": self.params.as_dict()}))  # fmt: skip
        closed = law.gradients(p0, v0, P)
        if closed is not None:
            ad = ca.vertcat(ca.gradient(V, p0), ca.gradient(V, v0))
            Fg = ca.Function("g", [p0, v0, p], [ca.vertcat(*closed), ad])
            rg = evaluate_mapped(Fg, P0, V0, self.pvec)
            err = np.max(np.abs(rg["o0"] - rg["o1"]) / (1 + np.abs(rg["o1"])), axis=1)
            rows.append(self._row("closed_form_gradient", "|closed-form grad Vbar0 - AD|",
                                  "1 + |AD|", 1e-12, err))  # fmt: skip
            rows[-1].counterexample = example(X6[int(np.argmax(err))])
        return rows

    # ---- q0, omega01 and D_v0 R(q0) ----

    def derivatives(self, m: int = 200) -> list[Row]:
        # half as sampled, half on and beyond the boxes: omega01 differentiates q0 along the
        # projected flow
        idx = np.arange(min(m, self.n))
        half = len(idx) // 2
        ref, meas = self.ref[idx], self.meas[idx]
        state = np.vstack([self.state[idx[:half]], self.boundary[idx[half:]]])
        b1 = state[:, 4:7]
        full = evaluate_mapped(self.F.full, ref, meas, state, self.pvec)
        diag = self.F.diagnostics
        # along the controller's vector field (true bias = the estimate b1: omega01's field)
        fld = evaluate_mapped(self.field, ref, meas, state, self.pvec, b1)
        X = np.hstack([ref, meas, state])
        dX = np.hstack([fld["ref_dot"], fld["meas_dot"], fld["state_dot"]])
        s = 1e-3 / (1 + np.linalg.norm(dX, axis=1))

        def q0_at(Xs: np.ndarray) -> np.ndarray:
            r_, m_, s_ = _split(Xs)
            return evaluate_mapped(diag, r_, m_, s_, self.pvec)["q0"]

        q0 = full["q0"]
        dq0 = _richardson(lambda t: q0_at(_moved(X, dX, t)), s)
        w_fd = 2 * _qmul(_conj(q0), dq0)[:, 1:]
        err_w = np.linalg.norm(full["omega01"] - w_fd, axis=1) / (1 + np.linalg.norm(w_fd, axis=1))
        # D_v0 R(q0): central differences of vec R(q0) along each unit direction of v
        DvR = full["DvR"].reshape(-1, 3, 9).transpose(0, 2, 1)  # (n, 9, 3)
        fd = np.zeros_like(DvR)
        h = np.full(len(idx), 1e-4)
        for j in range(3):
            e = np.zeros_like(X)
            e[:, 22 + j] = 1.0  # v0 = v - vd moves with v (meas 3:6)

            def vecR(t: np.ndarray, e: np.ndarray = e) -> np.ndarray:
                Q = q0_at(X + t[:, None] * e)
                return np.array([so3.vec(so3.quat_rot(qq)) for qq in Q])

            fd[:, :, j] = _richardson(vecR, h)
        err_d = np.linalg.norm(DvR - fd, axis=(1, 2)) / (1 + np.linalg.norm(fd, axis=(1, 2)))
        rows = [
            self._row(
                "omega01_fd",
                "|omega01 - 2 vec(q0^-1 dq0/dt)|, dq0/dt by central "
                "differences along the vector field",
                "1 + |fd|",
                1e-6,
                err_w,
                "Richardson, s = 1e-3/(1+|xdot|)",
            ),  # fmt: skip
            self._row(
                "dvr_fd",
                "|D_v0 R(q0) - central differences of vec R(q0) in v0|",
                "1 + |fd|",
                1e-6,
                err_d,
                "Richardson, s = 1e-4",
            ),  # fmt: skip
        ]
        rows.append(self._q0_optimal(ref, full))
        for row, e in zip(rows, (err_w, err_d, None), strict=True):
            if e is not None:
                k = int(np.nanargmax(e)) if np.any(np.isfinite(e)) else 0
                row.counterexample = self._example(ref[k], meas[k], state[k], None)
        return rows

    def _q0_optimal(self, ref: np.ndarray, full: dict[str, np.ndarray]) -> Row:
        phis = np.linspace(-np.pi, np.pi, 36001)
        errs = []
        for i in range(len(ref)):
            Rd = so3.quat_rot(ref[i, 12:16])
            mu = full["mu"][i]
            bax = -mu / np.linalg.norm(mu)
            x = np.cross([0.3, 0.5, 0.7], bax)
            x /= np.linalg.norm(x)
            M = np.column_stack([x, np.cross(bax, x), bax]) @ Rd.T
            Sb = so3.S(bax)
            t0, t1, t2 = np.trace(M), np.trace(Sb @ M), np.trace(Sb @ Sb @ M)

            def cost(phi: Any, t0: float = t0, t1: float = t1, t2: float = t2) -> Any:
                # trace(I - Rot(b, phi) M) by Rodrigues
                return 3 - (t0 + np.sin(phi) * t1 + (1 - np.cos(phi)) * t2)

            k = int(np.argmin(cost(phis)))
            lo, hi = phis[max(k - 1, 0)], phis[min(k + 1, len(phis) - 1)]
            for _ in range(80):  # golden section
                a1, a2 = hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo)
                if cost(a1) < cost(a2):
                    hi = a2
                else:
                    lo = a1
            best = float(cost(0.5 * (lo + hi)))
            R0 = so3.quat_rot(full["q0"][i])
            errs.append(max(0.0, float(np.trace(np.eye(3) - R0 @ Rd.T)) - best))
        return self._row("q0_optimal", "trace(I - R(q0) Rd^T) - min over rotations keeping the "
                         "thrust axis", "-", 1e-10, np.array(errs),
                         "36,001-point search plus golden section")  # fmt: skip

    # ---- the generated C ----

    def compiled(self) -> list[Row]:
        from hqsym.bindings.runtime import law_eval

        names = ("T", "omega", "zdot", "b1dot", "eta1")
        sym = evaluate_mapped(self.F.law, self.ref, self.meas, self.state, self.pvec)
        S = np.hstack([sym[k] for k in names])
        norm = np.linalg.norm(S, axis=1)
        rows = []
        try:
            if "double" in self.design.precisions:
                c = law_eval(self.ref, self.meas, self.state, self.params, "double", self.design)
                C = np.hstack([c[k] for k in names])
                err = np.linalg.norm(C - S, axis=1) / norm
                # same expression graph, same operation order: bit-identical in practice
                rows.append(self._row("c_double", "||C double - symbolic||", "||symbolic||",
                                      1e-12, err))  # fmt: skip
                rows[-1].counterexample = self._worst_example(err)
                jt = evaluate_mapped(self.F.jump_test, self.ref, self.meas, self.state,
                                     self.pvec)["jump"][:, 0]  # fmt: skip
                jc = (self.state[:, 3] * c["eta1"][:, 0] <= -self.params.delta).astype(float)
                rows.append(self._row("c_jump", "jump decisions that differ (C vs symbolic)",
                                      "count", 0.0, np.array([np.sum(jc != jt)])))  # fmt: skip
            if "float32" in self.design.precisions:
                rows.append(self._float32(S))
                rows[-1].counterexample = self._worst_example(self._f32_ratio)
        except RuntimeError as exc:  # no compiler, or the build failed
            rows.append(Row("c_build", "the design's C builds", "-", 0.0, math.inf, False, 0,
                            str(exc).splitlines()[0]))  # fmt: skip
        return rows

    def _float32(self, S: np.ndarray) -> Row:
        from hqsym.bindings.runtime import law_eval

        names = ("T", "omega", "zdot", "b1dot", "eta1")
        f = law_eval(self.ref, self.meas, self.state, self.params, "float32", self.design)
        F32 = np.hstack([f[k] for k in names])
        # bound 2 beta + 32 u: beta = u || |J| |x| || / ||f|| is the first-order effect of
        # rounding the inputs to float32 (J the exact Jacobian); 32 u the ~900 roundings
        npar = len(self.pvec)
        x = ca.SX.sym("x", 36)
        p = ca.SX.sym("p", npar)
        out = ca.vertcat(*self.F.law(x[:19], x[19:29], x[29:36], p))
        X = np.hstack([self.ref, self.meas, self.state])
        J = ca.Function("J", [x, p], [ca.jacobian(out, x)]).map(len(X))
        Jn = np.array(J(X.T, np.tile(self.pvec[:, None], len(X))))
        Jn = Jn.reshape(Jn.shape[0], len(X), 36).transpose(1, 0, 2)
        norm = np.linalg.norm(S, axis=1)
        beta = U32 * np.linalg.norm(np.einsum("nij,nj->ni", np.abs(Jn), np.abs(X)), axis=1) / norm
        err = np.linalg.norm(F32 - S, axis=1) / norm
        ratio = err / (2 * beta + 32 * U32)
        self._f32_ratio = ratio
        return self._row("c_float32", "||C float32 - symbolic|| / (2 beta + 32 u)",
                         "||symbolic||", 1.0, ratio,
                         f"max relative error {np.max(err):.3g}")  # fmt: skip


def verify(
    design: Design | None = None,
    n: int = 2000,
    seed: int = 20261213,
    progress: Callable[[str], None] | None = None,
    compiled: bool = True,
    params: Params | None = None,
) -> Report:
    """Run every check of the certificate on ``design`` (default: the paper's) at ``params``
    (default: its defaults; every row depends on them), ``n`` random states; returns the
    :class:`Report`."""
    d = design if design is not None else default_design()
    if n < 10:
        raise ValueError(f"n = {n}: at least 10 states")
    t0 = time.perf_counter()
    params = params if params is not None else d.default_params()
    d.check_params(params)
    report = Report(d.describe(), d.digest(), params.as_dict())
    say = progress if progress is not None else (lambda _s: None)
    say("sampling states")
    ck = _Checker(d, params, n, seed)
    steps: list[tuple[str, Callable[[], Row | list[Row] | None]]] = [
        ("Lyapunov identity", ck.lyapunov_identity),
        ("Lyapunov identity by finite differences", ck.lyapunov_fd),
        ("Lyapunov inequality on the boxes", ck.lyapunov_boundary),
        ("position law", ck.position_law),
        ("q0, omega01, D_v0 R(q0)", ck.derivatives),
    ]
    if compiled:
        steps.append(("generated C", ck.compiled))
    steps.append(("self-test", ck.self_test))
    for i, (label, fn) in enumerate(steps):
        say(f"[{i + 1}/{len(steps)}] {label}")
        out = fn()
        if out is not None:
            report.rows += out if isinstance(out, list) else [out]
    report.seconds = time.perf_counter() - t0
    return report

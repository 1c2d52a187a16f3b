"""hqsym's inline tanh (``hqsym/codegen/tanh.py``, emitted into the generated law) against the
correctly rounded tanh: at most 1 ulp from it, in double and in float32.

* double, by test: ~45,000 arguments (every table cell's centre and edges and their neighbouring
  doubles, each branch's threshold and its neighbours, log-uniform and uniform samples) against
  ``decimal`` at 60 digits, correctly rounded; every result is the correctly rounded value or its
  neighbour, the error below 1 ulp.
* double, by argument: the same points evaluated in Python's IEEE double arithmetic step by step
  as the C source evaluates them (equal to the C results bit for bit), with a rigorous running
  bound on the rounding error of every step (half an ulp of each result, propagated) plus the
  exact approximation error of the kernel (Pade, Taylor, the table's two-part ``T``): every
  double within that bound of the true value is the correctly rounded value or its neighbour.
* float32, exhaustively: every float in ``[2^-12, 145/16)`` (both signs) against libm's double
  ``tanh``; below ``2^-12`` the function returns ``x`` and from ``145/16`` on ``+-1`` (the
  correctly rounded values there, checked on every 997th float and at the thresholds). Set
  ``HQSYM_TANH_EXHAUSTIVE=all`` to check all 2^32 patterns (about a minute).
"""

from __future__ import annotations

import ctypes
import decimal
import math
import os
import shutil
import struct
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from hqsym.codegen.tanh import tanh_parameters, tanh_source

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off",
         "-fno-fast-math", "-fno-math-errno"]  # fmt: skip
D = decimal.Decimal


@pytest.fixture(scope="module")
def double_tanh(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("tanh")
    src = tmp / "tanh_d.c"
    src.write_text("#include <math.h>\n" + tanh_source("double") +
                   "void many(const double *x, double *y, long n);\n"
                   "void many(const double *x, double *y, long n) {\n"
                   "  long i;\n  for (i = 0; i < n; ++i) y[i] = hq_tanh(x[i]);\n}\n")  # fmt: skip
    lib = tmp / "tanh_d.so"
    assert CC is not None
    proc = subprocess.run([CC, *FLAGS, "-fPIC", "-shared", str(src), "-o", str(lib), "-lm"],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    so = ctypes.CDLL(str(lib))

    def run(x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float64)
        y = np.empty_like(x)
        ptr = ctypes.POINTER(ctypes.c_double)
        so.many(x.ctypes.data_as(ptr), y.ctypes.data_as(ptr), ctypes.c_long(len(x)))
        return y

    return run


def _tanh_exact(x: float) -> D:
    """tanh(x) for x > 0 to about 50 significant digits (60-digit arithmetic; x >= 2^-27 loses
    at most 9 of them to the cancellation in e^2x - 1)."""
    with decimal.localcontext() as ctx:
        ctx.prec = 60
        e = (D(x) * 2).exp()
        return (e - 1) / (e + 1)


def _ulp(t: D) -> D:
    """The spacing of the doubles at t > 0 (in t's binade)."""
    _, e = math.frexp(float(t))
    f = D(2) ** (e - 53)
    if float(t) == 2.0 ** (e - 1) and D(float(t)) > t:  # t just below a power of two
        f /= 2
    return f


def _bits(x: float) -> int:
    return int(struct.unpack("<q", struct.pack("<d", x))[0])


def _points() -> np.ndarray:
    rng = np.random.default_rng(20240611)
    prm = tanh_parameters("double")
    pts: list[float] = []
    for j in range(prm["j0"], prm["j0"] + len(prm["table"])):  # type: ignore[arg-type]
        for c in (j / 8 - 1 / 16, j / 8, j / 8 + 1 / 16):
            x = c
            for _ in range(3):
                pts += [x, np.nextafter(x, 0.0)]
                x = float(np.nextafter(x, np.inf))
    for t in (prm["tiny"], prm["small"], prm["large"]):
        x = t
        for _ in range(4):
            pts += [x]
            x = float(np.nextafter(x, 0.0))
        x = t
        for _ in range(4):
            x = float(np.nextafter(x, np.inf))
            pts += [x]
    pts += list(np.exp(rng.uniform(math.log(2.0**-27), math.log(19.1), 25000)))
    pts += list(rng.uniform(0.5, 3.2, 12000))
    return np.array(sorted({float(p) for p in pts if 2.0**-27 <= p < 19.0625}))


@pytest.fixture(scope="module")
def points() -> np.ndarray:
    return _points()


@pytest.fixture(scope="module")
def reference(points: np.ndarray) -> list[D]:
    return [_tanh_exact(float(x)) for x in points]


def test_double_within_one_ulp_of_the_correctly_rounded_value(double_tanh, points, reference):
    y = double_tanh(points)
    worst, far = 0.0, 0
    for x, r, t in zip(points.tolist(), y.tolist(), reference, strict=True):
        rn = float(t)  # decimal -> double is correctly rounded
        err = float(abs(D(r) - t) / _ulp(t))
        worst = max(worst, err)
        far = max(far, abs(_bits(r) - _bits(rn)))
        assert abs(_bits(r) - _bits(rn)) <= 1, (x, r, rn)
    assert far == 1 and worst < 0.9, worst  # measured: 0.83 ulp (the Pade branch near 9/16)
    # odd, exactly; the special values
    np.testing.assert_array_equal(double_tanh(-points), -y)
    special = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-300, 2.0**-28, 19.0625, 40.0, 1e308,
                        np.inf, -np.inf, np.nan])  # fmt: skip
    got = double_tanh(special)
    assert [_bits(v) for v in got[:6]] == [_bits(v) for v in special[:6]]  # x itself, -0 too
    assert got[6:10].tolist() == [1.0, 1.0, 1.0, 1.0] and got[10] == -1.0 and np.isnan(got[11])


# ---- the argument: a rigorous running error bound of the C evaluation, step by step ----


class _V:
    """A computed double with a bound on its distance from the exact-arithmetic value of the
    same formula: every operation adds half an ulp of its (computed) result, and propagates its
    operands' bounds exactly (no first-order truncation)."""

    def __init__(self, v: float, e: float = 0.0) -> None:
        self.v, self.e = v, e

    @staticmethod
    def _half_ulp(v: float) -> float:
        return math.ulp(v) / 2 if v != 0 else 0.0

    def __add__(self, o: _V) -> _V:
        v = self.v + o.v
        return _V(v, self.e + o.e + self._half_ulp(v))

    def __mul__(self, o: _V) -> _V:
        v = self.v * o.v
        a, b = abs(self.v) + self.e, abs(o.v) + o.e
        return _V(v, a * o.e + b * self.e + self._half_ulp(v))

    def __truediv__(self, o: _V) -> _V:
        # |A/B - a/b| <= (|A - a| + |A/B| |B - b|) / (|B| - |B - b|)
        v = self.v / o.v
        den = abs(o.v) - o.e
        assert den > 0
        return _V(v, (self.e + abs(self.v / o.v) * o.e) / den + self._half_ulp(v))


def _horner(s: _V, coefs: list[float]) -> _V:
    h = _V(coefs[-1])
    for c in reversed(coefs[:-1]):
        h = _V(c) + s * h
    return h


def _poly_exact(s: D, coefs: list[float]) -> D:
    h = D(coefs[-1])
    for c in reversed(coefs[:-1]):
        h = D(c) + s * h
    return h


def _evaluate(x: float, prm: dict) -> tuple[_V, D]:
    """The C evaluation of hq_tanh at 2^-27 <= x < 19.0625 (x > 0) with its rounding bound, and
    the value of the formula it evaluates in exact arithmetic (the rounded coefficients, the
    table as stored; 60 digits, so within 1e-55 relative of it)."""
    p, q, c = prm["p"], prm["q"], prm["c"]
    X = _V(x)
    if x < prm["small"]:
        s = X * X
        ratio = _horner(s, p) / _horner(s, q)
        r = X + X * s * ratio
        sf = D(x) * D(x)
        return r, D(x) + D(x) * sf * _poly_exact(sf, p) / _poly_exact(sf, q)
    j = int(x * 8.0 + 0.5)
    y = x - float(j) * 0.125  # exact (Sterbenz)
    assert Fraction(y) == Fraction(x) - Fraction(j, 8)
    hi, lo, s1 = prm["table"][j - prm["j0"]]
    Y = _V(y)
    y2 = Y * Y
    t = Y + Y * y2 * _horner(y2, c)
    r = _V(hi) + (_V(lo) + _V(s1) * t / (_V(1.0) + _V(hi) * t))
    yd = D(y)
    td = yd + yd * yd * yd * _poly_exact(yd * yd, c)
    return r, D(hi) + (D(lo) + D(s1) * td / (1 + D(hi) * td))


def test_double_error_bound_by_argument(double_tanh, points, reference) -> None:
    """For every point: computed = C result (bit for bit), and every double within (rounding
    bound + |formula - tanh|) of tanh(x) is the correctly rounded value or its neighbour."""
    prm = tanh_parameters("double")
    c_out = double_tanh(points)
    worst = 0.0
    with decimal.localcontext() as ctx:
        ctx.prec = 60
        for x, yc, t in zip(points.tolist(), c_out.tolist(), reference, strict=True):
            r, formula = _evaluate(x, prm)
            assert r.v == yc, x  # the emulation is the C code
            bound = D(r.e) + abs(formula - t) + t * D("1e-50")  # >= |computed - tanh(x)|
            ulp = _ulp(t)
            worst = max(worst, float(bound / ulp))
            rn = float(t)
            lo_d = float(np.nextafter(rn, 0.0))
            hi_d = float(np.nextafter(rn, np.inf))
            # the doubles beyond rn's neighbours are further than the bound from tanh(x)
            assert D(float(np.nextafter(lo_d, 0.0))) < t - bound, x
            assert D(float(np.nextafter(hi_d, np.inf))) > t + bound, x
    assert worst < 1.5, worst  # measured: 1.03 ulp (rounding bound + approximation)


# ---- float32, exhaustively ----

_EXHAUSTIVE = r"""
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>
static float f_of(uint32_t u) { float f; memcpy(&f, &u, 4); return f; }
static uint32_t u_of(float f) { uint32_t u; memcpy(&u, &f, 4); return u; }
/* [lo, hi) of positive patterns; step 1: against double tanh; the sign mirror bit for bit */
static int check(uint32_t lo, uint32_t hi, uint32_t step, double *worst, long *far, long *n) {
    uint64_t u;
    for (u = lo; u < hi; u += step) {
        const float x = f_of((uint32_t)u);
        const float y = hq_tanh(x);
        const double t = tanh((double)x);
        const float rn = (float)t;
        const double ulp = ldexp(1.0, ilogb(rn) - 23);
        double e = fabs((double)y - t) / ((rn == ldexp(1.0, ilogb(rn)) && t < (double)rn)
                                          ? ulp / 2 : ulp);
        const long d = labs((long)u_of(y) - (long)u_of(rn));
        if (u_of(hq_tanh(-x)) != (u_of(y) ^ 0x80000000u)) {
            printf("not odd at %a\n", (double)x);
            return 1;
        }
        if (e > *worst) *worst = e;
        if (d > *far) *far = d;
        ++*n;
    }
    return 0;
}
int main(int argc, char **argv) {
    const uint32_t lo = (uint32_t)strtoul(argv[1], 0, 0), hi = (uint32_t)strtoul(argv[2], 0, 0);
    const uint32_t step = (uint32_t)strtoul(argv[3], 0, 0);
    const uint32_t mid = lo + (hi - lo) / 2;
    double worst = 0;
    long far = 0, n = 0;
    int fd[2], status = 0;
    pid_t pid;
    if (argc != 4 || pipe(fd) != 0) return 2;
    pid = fork();
    if (pid == 0) { /* the upper half in a second process (the machine's other core) */
        char buf[96];
        int bad = check(mid, hi, step, &worst, &far, &n);
        int len = snprintf(buf, sizeof buf, "%d %.17g %ld %ld", bad, worst, far, n);
        if (write(fd[1], buf, (size_t)len + 1) < 0) return 2;
        return 0;
    }
    {
        char buf[96] = {0};
        int bad0, bad1;
        double w1;
        long f1, n1;
        bad0 = check(lo, mid, step, &worst, &far, &n);
        if (read(fd[0], buf, sizeof buf - 1) <= 0) return 2;
        waitpid(pid, &status, 0);
        if (sscanf(buf, "%d %lg %ld %ld", &bad1, &w1, &f1, &n1) != 4) return 2;
        printf("n %ld worst %.6f far %ld bad %d\n", n + n1, worst > w1 ? worst : w1,
               far > f1 ? far : f1, bad0 || bad1);
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def float_checker(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("tanhf")
    src = tmp / "exhaustive.c"
    src.write_text("#define _POSIX_C_SOURCE 200809L\n" + _EXHAUSTIVE.replace(
        "static float f_of", tanh_source("float") + "static float f_of", 1))  # fmt: skip
    exe = tmp / "exhaustive"
    assert CC is not None
    proc = subprocess.run([CC, *FLAGS, "-Wno-unused-result", str(src), "-o", str(exe), "-lm"],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return exe


def _run_checker(exe: Path, lo: int, hi: int, step: int) -> dict[str, float]:
    out = subprocess.run([str(exe), hex(lo), hex(hi), str(step)], capture_output=True, text=True,
                         check=True, timeout=600).stdout.split()  # fmt: skip
    return {out[i]: float(out[i + 1]) for i in range(0, len(out), 2)}


def _f32_bits(x: float) -> int:
    return int(struct.unpack("<I", struct.pack("<f", x))[0])


def test_float32_exhaustive_within_one_ulp(float_checker: Path) -> None:
    prm = tanh_parameters("float")
    lo, hi = _f32_bits(prm["tiny"]), _f32_bits(prm["large"])  # type: ignore[arg-type]
    if os.environ.get("HQSYM_TANH_EXHAUSTIVE") == "all":
        res = _run_checker(float_checker, 0, 0x7F800001, 1)  # every positive float, Inf, a NaN
        assert res["n"] == 0x7F800001
    else:
        res = _run_checker(float_checker, lo, hi, 1)
        assert res["n"] == hi - lo
        for a, b in ((0, lo), (hi, 0x7F800000)):  # returns x below, 1 above: sampled
            r = _run_checker(float_checker, a, b, 997)
            assert r["bad"] == 0 and r["far"] <= 0, r
        for a in (lo - 3, hi - 3):  # the thresholds' neighbours
            r = _run_checker(float_checker, a, a + 6, 1)
            assert r["bad"] == 0 and r["far"] <= 1, r
    assert res["bad"] == 0 and res["far"] <= 1, res
    assert res["worst"] < 1.0, res  # measured: 0.92 ulp (the Pade branch near 9/16)

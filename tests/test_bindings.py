"""Every public Python entry checks its arguments before anything reaches C (issue 12, part 1).

The checks run in a child interpreter: a regression to an out-of-bounds copy would kill the child
(a segfault), which fails the test instead of killing the test suite.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import numpy as np
    from hqsym.params import Params
    from hqsym.runtime import CController, CLee, law_eval
    from hqsym.sim import Scenario, simulate
    from hqsym.step import RuntimeOptions

    SP = np.r_[np.zeros(12), 1.0, 0, 0, 0, np.zeros(3)]
    MS = np.r_[0.1, 0, 0, 0, 0, 0, 1.0, 0, 0, 0]
    failures = []

    def expect(label, fn, *words):
        try:
            fn()
        except ValueError as exc:
            text = str(exc)
            if not all(w in text for w in words) or "\\n" in text:
                failures.append(f"{label}: message {text!r} lacks {words}")
            return
        except Exception as exc:
            failures.append(f"{label}: {type(exc).__name__} instead of ValueError: {exc}")
            return
        failures.append(f"{label}: no error")

    for variant in ("double", "float32"):
        c = CController(variant=variant)
        assert c.update(SP, MS, 0.002).status == 0
        s25 = np.zeros(25); s25[12] = 1
        m10 = np.zeros(10); m10[6] = 1
        expect("setpoint of 25 (the issue's segfault)", lambda: c.update(s25, m10, 0.002),
               "setpoint", "19", "25")
        expect("measurement (2, 10)", lambda: c.update(SP, np.zeros((2, 10)), 0.002),
               "measurement", "2 x 10")
        expect("empty measurement after a valid call", lambda: c.update(SP, [], 0.002),
               "measurement")
        expect("setpoint of strings", lambda: c.update(["a"] * 19, MS, 0.002), "setpoint")
        expect("complex measurement", lambda: c.update(SP, MS.astype(complex), 0.002),
               "measurement", "complex")
        expect("object array", lambda: c.update(np.array([None] * 19), MS, 0.002), "setpoint")
        expect("ragged", lambda: c.update([[1, 2], [3]], MS, 0.002), "setpoint")
        expect("dt as a string", lambda: c.update(SP, MS, "0.002"), "dt")
        expect("dt as an array", lambda: c.update(SP, MS, np.array([0.002, 0.1])), "dt")
        expect("h as a string", lambda: c.set_logic("1"), "h")
        # the state survived every rejected argument, and numpy scalars are accepted
        out = c.update(SP.astype(np.float32), MS, np.float32(0.002))
        assert out.status == 0, out
        assert c.set_logic(np.int64(-1)) == 0 and c.set_logic(np.float32(1.0)) == 0
        # NaN and Inf reach the runtime, which rejects them with its status
        assert c.update(np.r_[np.nan, SP[1:]], MS, 0.002).status == 5
        assert c.update(SP, MS, np.inf).status == 4
        assert c.update(SP, np.r_[MS[:3], 1e300, MS[4:]], 0.002).status == 7

        lee = CLee(variant=variant)
        expect("Lee setpoint of 100", lambda: lee.update(np.ones(100), MS, 0.002), "setpoint")
        expect("Lee torque w of 2", lambda: lee.update_torque(SP, MS, [1, 2]), "w_meas")

        ref, meas, st = np.tile(SP, (3, 1)), np.tile(MS, (3, 1)), np.zeros((3, 7))
        st[:, 3] = 1
        for label, args, word in (
            ("law_eval ref of 18", (ref[:, :18], meas, st), "ref"),
            ("law_eval 1-d meas", (ref, MS, st), "meas"),
            ("law_eval rows differ", (ref, meas, st[:2]), "rows"),
            ("law_eval NaN state", (ref, meas, np.where(st == 0, np.nan, st)), "state"),
        ):
            expect(label, lambda a=args: law_eval(*a, Params(), variant), word)
        assert law_eval(ref, meas, st, Params(), variant)["T"].shape == (3, 1)

    expect("Params kq = 10**400", lambda: Params(kq=10**400), "kq", "finite")
    expect("Params kq = True", lambda: Params(kq=True), "kq")
    assert Params(kq=np.float32(0.5)).kq == 0.5 and Params(kp=np.int64(3)).kp == 3.0
    expect("RuntimeOptions hold_time = '1'", lambda: RuntimeOptions(hold_time="1"), "hold_time")
    assert RuntimeOptions(hold_time=np.float32(0.25)).hold_time == 0.25
    for label, kw, word in (
        ("duration nan", {"duration": float("nan")}, "duration"),
        ("duration 1e9", {"duration": 1e9}, "duration"),
        ("duration 0.0001", {"duration": 0.0001}, "duration"),
        ("duration as a string", {"duration": "3"}, "duration"),
        ("b of 2", {"b": (0.1, 0.2)}, "b"),
        ("b with inf", {"b": (0.1, float("inf"), 0.0)}, "b"),
        ("q0 zero", {"q0": (0.0, 0.0, 0.0, 0.0)}, "q0"),
    ):
        expect(label, lambda k=kw: Scenario(**k), word)
    assert simulate(Scenario(duration=0.01), "c")["t"].size == 5  # logged at 500 Hz
    print("\\n".join(failures) if failures else "ALL OK")
    """
)


def test_every_binding_checks_its_arguments_in_a_child_process() -> None:
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    if proc.returncode < 0:
        pytest.fail(f"the child died from signal {-proc.returncode}: a bad array reached C\n"
                    f"{proc.stderr[-2000:]}")  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("ALL OK"), proc.stdout

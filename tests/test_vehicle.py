"""Vehicles (issue 17, item 1): the presets' values are the firmware's, and the simulated motors
saturate and lag as the vehicle says, against values computed by hand here.

The C chain (``c_runtime/tools/sim/hqsym_vehicle.c``) is called through ctypes from the compiled
tool library: mixer, battery compensation, cap, thrust model, and the RK4 step with the motor lag.
"""

from __future__ import annotations

import ctypes
import math
import os
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hqsym.runtime import fill_vehicle, load_library
from hqsym.vehicle import CRAZYFLIE, PAPER, Vehicle, VehicleError, parse_vehicle, preset

FULL = 65535


@pytest.fixture(scope="module")
def chain() -> tuple[ctypes.CDLL, type[ctypes.Structure]]:
    lib = load_library("double")
    dll = lib.dll
    V = ctypes.POINTER(lib.vehicle)
    F3 = ctypes.c_float * 3
    dll.hqsym_vehicle_motors.argtypes = [V, ctypes.c_float, F3, ctypes.c_double * 4]
    dll.hqsym_vehicle_motors.restype = ctypes.c_int
    dll.hqsym_vehicle_mix.argtypes = [V, ctypes.c_float, F3, ctypes.c_int32 * 4]
    dll.hqsym_vehicle_step.argtypes = [V, ctypes.c_void_p, ctypes.c_double * 4,
                                       ctypes.c_double * 3, ctypes.c_double]  # fmt: skip
    return dll, lib.vehicle


def _motors(chain, v: Vehicle, T: float, tau=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, int]:
    dll, struct = chain
    out = (ctypes.c_double * 4)()
    sat = dll.hqsym_vehicle_motors(ctypes.byref(fill_vehicle(struct(), v)), T,
                                   (ctypes.c_float * 3)(*tau), out)  # fmt: skip
    return np.array(out[:]), int(sat)


LINEAR = Vehicle(name="linear", actuators="motors", thrust_model="linear", thrust_max=0.2,
                 arm_length=0.1, thrust_to_torque=0.01)  # fmt: skip


def test_linear_motors_saturate_as_the_vehicle_says(chain) -> None:
    lsb = 0.2 / FULL  # one step of the 16-bit command [N]
    f, sat = _motors(chain, LINEAR, 0.4)
    assert np.allclose(f, 0.1, atol=lsb) and sat == 0  # 0.4 N over four motors
    # 1 N asks 0.25 N of each motor, 0.05 above its 0.2 N: the cap lowers all by the excess
    f, sat = _motors(chain, LINEAR, 1.0)
    assert np.allclose(f, 0.2, atol=lsb) and sat == 1
    # a roll torque: M1, M2 (right, y < 0) get T/4 - tau_x / (4 a), M3, M4 T/4 + tau_x / (4 a)
    a = 0.707106781 * 0.1
    f, sat = _motors(chain, LINEAR, 0.4, (0.004, 0.0, 0.0))
    d = 0.004 / (4 * a)
    assert np.allclose(f, [0.1 - d, 0.1 - d, 0.1 + d, 0.1 + d], atol=2 * lsb) and sat == 0
    # more roll than thrust: the right motors are cut at 0, the left ones keep theirs
    f, sat = _motors(chain, LINEAR, 0.1, (0.01, 0.0, 0.0))
    d = 0.01 / (4 * a)
    assert np.allclose(f, [0.0, 0.0, 0.025 + d, 0.025 + d], atol=2 * lsb) and sat == 1
    # yaw: the rotor directions (-1, 1, -1, 1), torque per thrust 0.01 m
    f, _ = _motors(chain, LINEAR, 0.4, (0.0, 0.0, 0.0004))
    y = 0.0004 / (4 * 0.01)
    assert np.allclose(f, [0.1 - y, 0.1 + y, 0.1 - y, 0.1 + y], atol=2 * lsb)


def test_battery_compensated_motors(chain) -> None:
    v = CRAZYFLIE
    c = np.array(v.thrust_poly)
    limit = float(np.polyval(c[::-1], 3.7))  # thrust at full PWM on a 3.7 V battery
    assert v.motor_thrust_limit == pytest.approx(limit, rel=1e-12)
    # one PWM step is at most (largest slope of the fit) x 3.7 V / 65535 of thrust
    volts = np.linspace(0.0, 3.7, 1001)
    slope = c[1] + 2 * c[2] * volts + 3 * c[3] * volts**2
    step = float(slope.max()) * 3.7 / FULL
    # compensated: what is asked is delivered, to within the two truncations (command, PWM)
    for per_motor in (0.02, 0.0725, 0.12, 0.18):
        f, sat = _motors(chain, v, 4 * per_motor)
        assert np.all(np.abs(f - per_motor) <= step + 0.12 / FULL), (per_motor, f, step)
        assert sat == 0
    # beyond the battery: every motor at full PWM gives the limit, and the cap says so
    f, sat = _motors(chain, v, 4 * 0.25)
    assert np.allclose(f, limit, rtol=1e-6) and sat == 1
    # below THRUST_MIN the compensation stops the motor (motors.c)
    f, sat = _motors(chain, v, 4 * 0.01)
    assert np.all(f == 0.0) and sat == 1


def test_motor_lag_is_first_order(chain) -> None:
    dll, struct = chain
    tau = 0.03
    v = replace(LINEAR, motor_time_constant=tau, mass=1.0)
    state = (ctypes.c_double * 17)()  # p v q w f
    state[6] = 1.0
    f0, f1 = 0.05, 0.15
    for i in range(4):
        state[13 + i] = f0
    target = (ctypes.c_double * 4)(*([f1] * 4))
    acc = (ctypes.c_double * 3)()
    s = fill_vehicle(struct(), v)
    dt, n = 0.001, 30
    for _ in range(n):
        dll.hqsym_vehicle_step(ctypes.byref(s), ctypes.byref(state), target, acc, dt)
    expected = f1 + (f0 - f1) * math.exp(-n * dt / tau)  # f' = (f_set - f) / tau
    assert np.allclose(state[13:17], expected, rtol=1e-7)  # RK4 at dt / tau = 1/30
    # and the body responds to the lagged thrust, not to the set-point: the velocity is the
    # integral of (4 f(t) / m - g)
    integral = 4 * (f1 * n * dt + (f0 - f1) * tau * (1 - math.exp(-n * dt / tau)))
    assert state[5] == pytest.approx(integral / 1.0 - 9.81 * n * dt, rel=1e-6)


def test_no_lag_means_the_set_point(chain) -> None:
    dll, struct = chain
    state = (ctypes.c_double * 17)()
    state[6] = 1.0
    target = (ctypes.c_double * 4)(0.1, 0.2, 0.3, 0.4)
    dll.hqsym_vehicle_step(ctypes.byref(fill_vehicle(struct(), LINEAR)), ctypes.byref(state),
                           target, (ctypes.c_double * 3)(), 0.001)  # fmt: skip
    assert state[13:17] == [0.1, 0.2, 0.3, 0.4]


def test_python_mixer_inverts_the_allocation() -> None:
    for v in (CRAZYFLIE, LINEAR):
        assert np.allclose(v.mixer() @ v.allocation(), np.eye(4), atol=1e-12)


def _firmware() -> Path | None:
    value = os.environ.get("CRAZYFLIE_FIRMWARE_DIR")
    p = Path(value) if value else None
    return p if p is not None and (p / "src/platform/interface/platform_defaults_cf2.h").is_file() \
        else None  # fmt: skip


@pytest.mark.skipif(_firmware() is None, reason="set CRAZYFLIE_FIRMWARE_DIR to check the "
                    "crazyflie preset against the firmware's values")  # fmt: skip
def test_crazyflie_preset_is_the_firmwares() -> None:
    fw = _firmware()
    assert fw is not None
    text = (fw / "src/platform/interface/platform_defaults_cf2.h").read_text()
    block = text[text.index("CONFIG_CRAZYFLIE_21_PLUS") : text.index("#elif")]  # cf2_defconfig's
    assert "CONFIG_CRAZYFLIE_21_PLUS" in (fw / "build/include/generated/autoconf.h").read_text()

    def define(name: str, src: str = block) -> float:
        m = re.search(rf"#define {name}\s+([-0-9.e]+)f", src)
        assert m is not None, name
        return float(m.group(1))

    v = preset("crazyflie")
    assert v.thrust_poly == tuple(define(f"VMOTOR2THRUST{i}") for i in range(4))
    assert (v.thrust_min, v.thrust_max) == (define("THRUST_MIN"), define("THRUST_MAX"))
    assert v.thrust_to_torque == define("THRUST2TORQUE")
    assert v.arm_length == define("ARM_LENGTH", text)
    assert v.mass == 0.029 and "#define CF_MASS 0.029f" in text
    lee = (fw / "src/modules/src/controller/controller_lee.c").read_text()
    for j in v.inertia:
        assert f"{j * 1e6:.6f}" in lee
    mixer = (fw / "src/modules/src/power_distribution_quadrotor.c").read_text()
    assert "motorForces[0] = thrustPart - rollPart - pitchPart - yawPart;" in mixer
    assert "motorForces[1] = thrustPart - rollPart + pitchPart + yawPart;" in mixer


def test_paper_preset_is_ideal() -> None:
    assert PAPER.actuators == "ideal" and PAPER.max_collective_thrust == math.inf


@pytest.mark.parametrize(
    "table, words",
    [
        ({"preset": "nope"}, ("preset", "nope")),
        ({"preset": "crazyflie", "mass": -1}, ("mass", "-1")),
        ({"preset": "crazyflie", "mass": "heavy"}, ("mass", "number")),
        ({"preset": "crazyflie", "inertia": [1e-5, 1e-5]}, ("inertia", "3 numbers")),
        ({"preset": "crazyflie", "rotor_directions": [1, 1, 1, 1]}, ("rotor_directions",)),
        ({"preset": "crazyflie", "controller_rate": 300}, ("controller_rate", "divide")),
        ({"preset": "crazyflie", "battery_voltage": 0.6}, ("battery_voltage",)),
        ({"preset": "crazyflie", "thrust_poly": [0, 1, 0, 0]}, ("thrust_poly", "cubic")),
        ({"preset": "crazyflie", "wings": 2}, ("wings", "unknown")),
        ({"preset": "crazyflie", "mass": 10**400}, ("mass", "digits")),
        ({"motor_time_constant": float("nan")}, ("motor_time_constant",)),
    ],
)
def test_bad_vehicles_name_the_key(table: dict, words: tuple[str, ...]) -> None:
    with pytest.raises(VehicleError) as exc:
        parse_vehicle(table)
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_a_rate_gain_per_axis_reaches_the_compiled_rate_loop() -> None:
    """``rate_gain`` takes one number or three; the compiled loop's torque about each axis is
    J_i kw_i (omega_i - w_i) + (w x J w)_i with that axis's gain: a flight with the yaw gain
    alone changed has the same roll and pitch torque before the yaw error couples back, and a
    different yaw torque."""
    from hqsym.scenario import builtin, fly

    v = preset("crazyflie")
    assert v.rate_gains == (200.0, 200.0, 200.0)
    three = replace(v, rate_gain=(140.0, 140.0, 12.5))
    assert three.rate_gains == (140.0, 140.0, 12.5)
    for bad in ((1.0, 2.0), (0.5, 1.0, 1.0), (1.0, float("nan"), 1.0)):
        with pytest.raises(VehicleError, match="rate_gain"):
            replace(v, rate_gain=bad)
    sc = replace(builtin("circle-yaw-flip"), duration=0.2)
    a = fly(replace(sc, vehicle=replace(sc.vehicle, rate_gain=(140.0, 140.0, 140.0))))
    b = fly(replace(sc, vehicle=replace(sc.vehicle, rate_gain=(140.0, 140.0, 12.5))))
    # the first command, from the same state: roll/pitch torque equal, yaw torque scaled by kw_z
    np.testing.assert_array_equal(a["torque"][0, :2], b["torque"][0, :2])
    assert a["torque"][0, 2] != b["torque"][0, 2]

"""Shared generators of random and edge-case controller inputs."""

from __future__ import annotations

import numpy as np
import pytest

from hqsym.params import Params
from hqsym.reference import Circle, Hover, ReferenceSource
from hqsym.verify import SAMPLE_REFERENCES


def random_unit_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform on S^3 (normalised Gaussians)."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


REFERENCES: list[ReferenceSource] = list(SAMPLE_REFERENCES)  # the ones hqsym verify samples


def random_law_inputs(
    rng: np.random.Generator, n: int, b_scale: float = 0.9
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` random (ref, meas, state) rows: references at random times, uniform attitudes,
    both ``h``, position errors from centimetres to hundreds of metres, random ``z`` and ``b1``."""
    refs, meas, states = [], [], []
    qs = random_unit_quaternions(rng, n)
    for i in range(n):
        src = REFERENCES[i % len(REFERENCES)]
        r = src.at(float(rng.uniform(0.0, 60.0))).vector()
        scale = 10.0 ** rng.uniform(-2, 2.5)  # 1 cm .. 300 m
        p = r[0:3] + scale * rng.normal(size=3)
        v = r[3:6] + 10.0 ** rng.uniform(-2, 1) * rng.normal(size=3)
        h = rng.choice([-1.0, 1.0])
        z = 2.0 * rng.normal(size=3)
        b1 = rng.uniform(-b_scale, b_scale, size=3)
        refs.append(r)
        meas.append(np.r_[p, v, qs[i]])
        states.append(np.r_[z, h, b1])
    return np.array(refs), np.array(meas), np.array(states)


def edge_law_inputs() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact hover alignment, huge |s|, upside-down attitudes, h eta1 around -delta."""
    refs, meas, states = [], [], []
    hover = Hover().at(0.0).vector()  # Rd = I, ad = 0
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    # exact alignment: p0 = v0 = 0, z = 0, Rd = I, q = qd
    for h in (1.0, -1.0):
        refs.append(hover)
        meas.append(np.r_[np.zeros(6), ident])
        states.append(np.r_[np.zeros(3), h, np.zeros(3)])
    # |s| = 1e4 along each axis and diagonally, both signs
    for d in (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]), np.ones(3)):
        for sgn in (1.0, -1.0):
            p0 = sgn * 1e4 / 3.0 * d / np.linalg.norm(d)  # s = kp p0 with kp = 3
            refs.append(hover)
            meas.append(np.r_[p0, np.zeros(3), ident])
            states.append(np.r_[np.zeros(3), 1.0, np.zeros(3)])
    # 300 m position errors with large velocity errors
    circ = Circle().at(3.0).vector()
    for sgn in (1.0, -1.0):
        refs.append(circ)
        meas.append(
            np.r_[circ[0:3] + sgn * np.array([300.0, -200.0, 100.0]), 20 * np.ones(3), ident]
        )
        states.append(np.r_[5 * np.ones(3), -1.0, 0.5 * np.ones(3)])
    # upside down: rotations by pi about horizontal axes, and 180 deg yaw errors
    for axis in ([1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0], [0, 0, 1.0]):
        a = np.array(axis) / np.linalg.norm(axis)
        q = np.r_[0.0, a]
        for h in (1.0, -1.0):
            refs.append(circ)
            meas.append(np.r_[circ[0:3] + 0.1, circ[3:6], q])
            states.append(np.r_[np.zeros(3), h, np.zeros(3)])
    return np.array(refs), np.array(meas), np.array(states)


@pytest.fixture(scope="session")
def params() -> Params:
    return Params()


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """Say how to run the tests that skipped for want of the Crazyflie firmware: pytest's own
    summary only counts them (``40 skipped``), and their reason is shown with ``-rs`` alone."""
    skipped = terminalreporter.stats.get("skipped", [])
    firmware = [r for r in skipped if "CRAZYFLIE_FIRMWARE_DIR" in str(getattr(r, "longrepr", ""))]
    if firmware:
        terminalreporter.write_line(
            f"{len(firmware)} Crazyflie test(s) skipped: CRAZYFLIE_FIRMWARE_DIR is not set to a "
            "crazyflie-firmware checkout; run them with CRAZYFLIE_FIRMWARE_DIR=/path/to/"
            "crazyflie-firmware python -m pytest (README, Quick start)"
        )

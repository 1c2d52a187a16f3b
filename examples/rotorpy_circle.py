"""Fly rotorpy's Crazyflie model on a circle, starting 179 deg off in yaw, with the hybrid
controller behind rotorpy's cmd_ctbr contract (``pip install 'hqsym[rotorpy]'``).

    python examples/rotorpy_circle.py [--h0 -1] [--yaw phase|const] [--duration 20] [--quiet]

The result is one line on stdout; progress goes to stderr as hqsym's commands report it (one
line per phase, and one per quarter of the flight, when piped; a bar on a terminal; nothing
with ``--quiet``).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

import numpy as np

from hqsym.cli import Progress

Step = Callable[[int, int], None]


def circle(t: float, yaw: str, radius: float = 1.0, rate_deg: float = 20.0) -> dict:
    """rotorpy flat outputs (ENU, z up) of a circle at 0.5 m height."""
    w = math.radians(rate_deg)
    c, s = math.cos(w * t), math.sin(w * t)
    out = {
        "x": np.array([radius * c, radius * s, 0.5]),
        "x_dot": radius * w * np.array([-s, c, 0.0]),
        "x_ddot": -radius * w**2 * np.array([c, s, 0.0]),
        "x_dddot": radius * w**3 * np.array([s, -c, 0.0]),
        "x_ddddot": radius * w**4 * np.array([c, s, 0.0]),
    }
    out["yaw"], out["yaw_dot"] = (w * t, w) if yaw == "phase" else (0.3, 0.0)
    return out


def fly(h0: float = 1.0, yaw: str = "phase", duration: float = 20.0, dt: float = 0.005,
        progress: Step | None = None) -> dict:  # fmt: skip
    """Run rotorpy's Crazyflie with the hybrid controller; returns time, position error, yaw.
    ``progress(done, total)`` hears the steps flown (every 1 % of the flight)."""
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    from hqsym.adapters.rotorpy import HybridCTBR

    ref0 = circle(0.0, yaw)
    yaw0 = ref0["yaw"] + math.radians(179.0)
    state = {"x": ref0["x"].copy(), "v": np.zeros(3),
             "q": np.array([0.0, 0.0, math.sin(yaw0 / 2), math.cos(yaw0 / 2)]),
             "w": np.zeros(3), "wind": np.zeros(3),
             "rotor_speeds": np.full(4, 1788.53)}  # fmt: skip
    vehicle = Multirotor(quad_params, initial_state=state, control_abstraction="cmd_ctbr")
    controller = HybridCTBR(quad_params, h0=h0, dt_default=dt)
    t, ts, errs, yaws = 0.0, [], [], []
    steps = int(round(duration / dt))
    every = max(steps // 100, 1)
    for k in range(1, steps + 1):
        cmd = controller.update(t, state, circle(t, yaw))
        state = vehicle.step(state, cmd, dt)
        t += dt
        q = state["q"]
        ts.append(t)
        errs.append(float(np.linalg.norm(state["x"] - circle(t, yaw)["x"])))
        yaws.append(math.atan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2)))
        if progress is not None and (k % every == 0 or k == steps):
            progress(k, steps)
    return {"t": np.array(ts), "error": np.array(errs), "yaw": np.unwrap(yaws),
            "jumps": controller.last.jump_count, "status": int(controller.last.status)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--h0", type=float, default=1.0)
    ap.add_argument("--yaw", choices=["phase", "const"], default="phase")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    args = ap.parse_args()
    say = Progress("rotorpy_circle", quiet=args.quiet)
    say("importing rotorpy, building its Crazyflie and the hybrid controller")
    dt = 0.005
    say.phase(f"flying {args.duration:g} s ({int(round(args.duration / dt))} steps of "
              f"{dt * 1000:g} ms)", lazy=True)  # fmt: skip
    res = fly(args.h0, args.yaw, args.duration, dt, progress=say.step)
    say.done()
    turn = math.degrees(res["yaw"][-1] - res["yaw"][0])
    print(f"h(0) = {args.h0:+.0f}, yaw {args.yaw}: error after {args.duration:g} s = "
          f"{100 * res['error'][-1]:.2f} cm, max {100 * res['error'].max():.1f} cm, "
          f"jumps {res['jumps']}, vehicle yaw turned {turn:+.0f} deg")  # fmt: skip


if __name__ == "__main__":
    main()

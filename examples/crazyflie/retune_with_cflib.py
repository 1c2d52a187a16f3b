"""Retune hqsym on a flying Crazyflie over the radio, with cflib (``pip install cflib``).

The firmware must be built with hqsym's out-of-tree controller (``hqsym firmware build`` or
``make`` in ``generated/crazyflie/app_hqsym``, docs/firmware.md). This script:

1. selects the out-of-tree controller (``stabilizer.controller``; the firmware's
   ``ControllerTypeOot``, 6 in ``controller.h``'s enum);
2. writes a set of values that are valid only together, the inertia triple, with the
   staging protocol: ``hqsym.staging = 1`` holds the writes in the adapter's staged copy,
   ``hqsym.apply = 1`` commits them as one set on the next 500 Hz tick (each write alone would
   break the rigid-body rule of the set in use and be rejected);
3. reads the decision: ``hqsym.paramStatus`` (0 applied, 2 rejected: the previous values stay),
   ``hqsym.paramSets`` and ``hqsym.paramRejects`` from the ``hqsym`` log group, with the
   controller's ``status``, ``kind``, ``gyroSaturated`` and ``thrust``.

    python examples/crazyflie/retune_with_cflib.py radio://0/80/2M/E7E7E7E7E7 \\
        --inertia 2.0e-5 2.0e-5 3.5e-5

Every parameter and log name used here is in the adapter's generated PARAM and LOG tables
(``generated/crazyflie/controller_hqsym.c``; tests/test_crazyflie.py checks it without a radio).
"""

from __future__ import annotations

import argparse
import sys
import time

CONTROLLER_OOT = 6
"""``stabilizer.controller`` of the out-of-tree controller (the firmware's ControllerTypeOot)."""
LOG_VARIABLES = ("hqsym.paramStatus", "hqsym.paramSets", "hqsym.paramRejects", "hqsym.status",
                 "hqsym.kind", "hqsym.gyroSaturated", "hqsym.thrust")  # fmt: skip
"""What the script logs (group ``hqsym``)."""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("uri", help="the Crazyflie's radio URI")
    ap.add_argument(
        "--inertia",
        nargs=3,
        type=float,
        metavar=("JXX", "JYY", "JZZ"),
        required=True,
        help="principal moments [kg m^2], valid together",
    )
    args = ap.parse_args()
    try:
        import cflib.crtp
        from cflib.crazyflie import Crazyflie
        from cflib.crazyflie.log import LogConfig
        from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
        from cflib.crazyflie.syncLogger import SyncLogger
    except ImportError:
        print("retune_with_cflib: needs cflib (pip install cflib)", file=sys.stderr)
        return 2
    cflib.crtp.init_drivers()
    with SyncCrazyflie(args.uri, cf=Crazyflie(rw_cache="./cache")) as scf:
        param = scf.cf.param
        param.set_value("stabilizer.controller", str(CONTROLLER_OOT))
        param.set_value("hqsym.staging", "1")  # hold the writes ...
        for name, value in zip(("hqsym.Jxx", "hqsym.Jyy", "hqsym.Jzz"), args.inertia,
                               strict=True):  # fmt: skip
            param.set_value(name, repr(value))
        param.set_value("hqsym.apply", "1")  # ... and commit them as one set
        time.sleep(0.1)  # a few 500 Hz ticks: decided
        conf = LogConfig(name="hqsym", period_in_ms=100)
        for name in LOG_VARIABLES:
            conf.add_variable(name)
        with SyncLogger(scf, conf) as logger:
            for _, data, _ in logger:
                print(" ".join(f"{k.split('.')[1]}={v}" for k, v in data.items()))
                status = int(data["hqsym.paramStatus"])
                break
        param.set_value("hqsym.staging", "0")  # back to deciding each write
    print("applied" if status == 0 else f"rejected (paramStatus {status}): the previous "
          "values stay in use")  # fmt: skip
    return 0 if status == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())

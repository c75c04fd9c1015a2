"""Read and change controller gains over the parameter protocol, then fly with them.

Start a vehicle first (``dscquad fly``), then::

    python examples/tune_gains.py [--address udpin:127.0.0.1:14550]
"""

from __future__ import annotations

import argparse
import sys

from missions.api import Drone, DroneError, ParamRejected


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--address", default="udpin:127.0.0.1:14550")
    args = ap.parse_args(argv)
    try:
        with Drone.connect(args.address) as drone:
            drone.wait_ready()
            for name in ("DSC_Z_LAM", "DSC_Z_ETA1", "DSC_X_LAM", "DSC_TAU_THETA", "MIS_TAKEOFF_ALT"):
                print(f"{name} = {drone.get_param(name):g}")
            drone.set_param("DSC_Z_LAM", 4.0)
            drone.set_param("MIS_TAKEOFF_ALT", 2.0)
            try:
                drone.set_param("DSC_TAU_THETA", -1.0)
            except ParamRejected as exc:
                print(f"refused, as it should be: {exc}")
            drone.arm()
            drone.takeoff()  # MIS_TAKEOFF_ALT, just set to 2 m
            print(f"hovering at {drone.telemetry().altitude_m:.2f} m with lambda_z = 4")
            drone.land()
            drone.set_param("DSC_Z_LAM", 3.0)
    except DroneError as exc:
        print(f"tune_gains: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

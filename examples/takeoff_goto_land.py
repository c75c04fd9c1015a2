"""Take off, fly to two points, come back and land.

Start a vehicle first (``dscquad fly``), then::

    python examples/takeoff_goto_land.py [--address udpin:127.0.0.1:14550]
"""

from __future__ import annotations

import argparse
import sys

from missions.api import Drone, DroneError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--address", default="udpin:127.0.0.1:14550")
    args = ap.parse_args(argv)
    try:
        with Drone.connect(args.address) as drone:
            drone.wait_ready()
            drone.arm()
            drone.takeoff(3.0)
            print("at 3 m:", drone.telemetry())
            drone.goto(4.0, 0.0, 3.0)
            drone.goto(4.0, 4.0, 4.0, yaw_deg=90.0)
            drone.goto(0.0, 0.0, 3.0)
            drone.land()
            t = drone.telemetry()
            print(f"landed at {t.north_m:.2f} m N, {t.east_m:.2f} m E, armed={t.armed}")
    except DroneError as exc:
        print(f"takeoff_goto_land: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

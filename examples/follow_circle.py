"""Follow a circle in Offboard mode: the script sends position, velocity and acceleration.

The cascade tracks X_d with its derivatives, so a script can hand it a smooth
trajectory directly.  Start a vehicle first (``dscquad fly``), then::

    python examples/follow_circle.py [--address udpin:127.0.0.1:14550]
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable

from dscquad.types import Reference
from missions.api import Drone, DroneError


def circle(radius_m: float, period_s: float, down_m: float) -> Callable[[float], Reference]:
    w = 2.0 * math.pi / period_s

    def at(t: float) -> Reference:
        # Start at the centre's north edge and ease in with a smooth ramp of the angular rate.
        ramp = min(t / 3.0, 1.0)
        ramp_dot = 1.0 / 3.0 if t < 3.0 else 0.0
        phase = w * (t * ramp / 2.0 if t < 3.0 else t - 1.5)
        rate = w * (ramp if t < 3.0 else 1.0)
        acc_t = w * ramp_dot if t < 3.0 else 0.0
        n, e = radius_m * math.cos(phase) - radius_m, radius_m * math.sin(phase)
        vn, ve = -radius_m * math.sin(phase) * rate, radius_m * math.cos(phase) * rate
        an = -radius_m * (math.cos(phase) * rate * rate + math.sin(phase) * acc_t)
        ae = -radius_m * (math.sin(phase) * rate * rate - math.cos(phase) * acc_t)
        return Reference(n, e, down_m, 0.0, vn, ve, 0.0, 0.0, an, ae, 0.0, 0.0)

    return at


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--address", default="udpin:127.0.0.1:14550")
    ap.add_argument("--radius", type=float, default=2.0)
    ap.add_argument("--period", type=float, default=8.0)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args(argv)
    try:
        with Drone.connect(args.address) as drone:
            drone.wait_ready()
            drone.arm()
            drone.takeoff(3.0)
            t0 = drone.telemetry()
            rel = circle(args.radius, args.period, t0.down_m)

            def traj(t: float) -> Reference:
                r = rel(t)
                return r._replace(north_m=r.north_m + t0.north_m, east_m=r.east_m + t0.east_m)

            drone.follow_trajectory(traj, args.duration)
            t = drone.telemetry()
            print(f"after the circle: {t.north_m:.2f} m N, {t.east_m:.2f} m E, mode {t.mode}")
            drone.land()
    except DroneError as exc:
        print(f"follow_circle: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

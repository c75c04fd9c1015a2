"""The vehicle's own cost per control step (modes, failsafes, the geofence, sticks), without the simulator.

    python benchmarks/vehicle.py [--steps 5000] [--repeat 5]

Times ``Vehicle.control`` (the paper's cascade included, the simulator not) of a
vehicle hovering at 2.5 m: in Hold with no fence, with a 4-zone geofence, and
in Position mode on centred sticks.  Prints the best
of --repeat, in microseconds per step (the step is 2000 us at 500 Hz).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from vehicle_helpers import Bench  # noqa: E402

from autopilot.vehicle.geofence import FenceCircle, FencePolygon, Geofence  # noqa: E402
from autopilot.vehicle.manual import ManualInput  # noqa: E402
from dscquad.vehicle_types import FlightMode  # noqa: E402

FENCE = Geofence(
    (
        FencePolygon(((-50.0, -50.0), (-50.0, 50.0), (50.0, 50.0), (50.0, -50.0))),
        FencePolygon(((-80.0, -80.0), (-80.0, 80.0), (0.0, 90.0), (80.0, 80.0), (80.0, -80.0))),
        FenceCircle(30.0, 30.0, 5.0, inclusion=False),
        FenceCircle(-30.0, 30.0, 5.0, inclusion=False),
    )
)


def time_case(steps: int, case: str) -> float:
    """Microseconds per ``Vehicle.control`` (the controller included) of a vehicle hovering in the case's mode."""
    b = Bench()
    v = b.vehicle
    v.arm()
    v.takeoff()
    b.run(15.0, lambda: v.mode is FlightMode.HOLD)
    if case == "fence":
        v.set_geofence(FENCE)
    if case == "sticks":
        v.manual_input(ManualInput())
        v.set_mode(FlightMode.POSITION)
    spent = 0.0
    for k in range(steps):
        if case == "sticks" and k % 25 == 0:
            v.manual_input(ManualInput())
        s = b.sim.observe()
        t0 = time.perf_counter()
        out = v.control(s)[1]
        spent += time.perf_counter() - t0
        b.sim.advance(out.command)
    assert v.armed and not v.landed
    return spent / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    for case in ("hold", "fence", "sticks"):
        best = min(time_case(args.steps, case) for _ in range(args.repeat))
        print(f"{case:7s} {best:6.1f} us per Vehicle.control step")


if __name__ == "__main__":
    main()

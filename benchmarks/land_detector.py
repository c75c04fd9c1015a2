"""The land detector's cost per control step, flying and on the ground at idle.

    python benchmarks/land_detector.py [--steps 5000] [--repeat 7]

Times ``LandDetector.update`` (autopilot/vehicle/land_detector.py), which the
vehicle calls once per 500 Hz step: flying (hover thrust, the cheap path) and
landing (idle thrust, the motion looked at).  Prints the best of --repeat, in
microseconds per call.
"""

from __future__ import annotations

import argparse
import timeit

from autopilot.vehicle.land_detector import LandDetector
from dscquad.types import VehicleState

WEIGHT_N = 20.0


def state(t_us: int, down_m: float, v_north_m_s: float, v_down_m_s: float) -> VehicleState:
    return VehicleState(t_us, 0.0, 0.0, down_m, 0.0, 0.0, 0.0, v_north_m_s, 0.0, v_down_m_s, 0.0, 0.0, 0.0)


def time_update(thrust_n: float, steps: int, repeat: int) -> float:
    """Best microseconds per update of a detector that has taken off, fed ``steps`` states at ``thrust_n``."""
    ld = LandDetector()
    ld.first_state(state(0, 0.0, 0.0, 0.0))
    ld.armed(state(0, 0.0, 0.0, 0.0))
    ld.update(state(1_000_000, -2.5, 0.0, 0.0), WEIGHT_N, WEIGHT_N, True)
    states = [state(2_000_000 + 2000 * k, -2.5, 0.1, 0.5) for k in range(steps)]  # still descending: never landed

    def run() -> None:
        for s in states:
            ld.update(s, thrust_n, WEIGHT_N, True)

    return min(timeit.repeat(run, number=1, repeat=repeat)) / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    for name, thrust_n in (("flying", 0.98 * WEIGHT_N), ("landing", 0.02 * WEIGHT_N)):
        print(f"{name:8s} {time_update(thrust_n, args.steps, args.repeat):.3f} us per LandDetector.update")


if __name__ == "__main__":
    main()

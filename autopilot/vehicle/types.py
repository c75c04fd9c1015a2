"""The vehicle's own helpers over the kernel's shared types (:mod:`dscquad.vehicle_types`).

What a ground station and the vehicle share (modes, results, home, setpoints)
lives in the kernel; what only the vehicle uses is here.
"""

from __future__ import annotations

import math

from dscquad.vehicle_types import FlightMode

NAN = math.nan

#: The modes flown on sticks (autopilot/vehicle/manual.py); Position also without them (as Hold).
STICK_MODES = (FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.STABILIZED)


def finite(x: float) -> bool:
    """Not NaN and not infinite (NaN means "not given" throughout the vehicle)."""
    return x == x and not math.isinf(x)

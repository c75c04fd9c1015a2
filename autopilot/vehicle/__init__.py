"""The vehicle a ground station flies: commander, navigator, land detector, offboard follower.

``from autopilot.vehicle import Vehicle`` gives the facade and its events; the
types it shares with a ground station (modes, results, home, setpoints) are the
kernel's :mod:`dscquad.vehicle_types`, its mission items :mod:`dscquad.mission_items`.
"""

from autopilot.vehicle.events import CurrentItem, Event, HomeChanged, ItemReached, StatusText
from autopilot.vehicle.vehicle import Vehicle

__all__ = [
    "CurrentItem",
    "Event",
    "HomeChanged",
    "ItemReached",
    "StatusText",
    "Vehicle",
]

"""What each loss or breach does, by its PX4 parameter: the commander's failsafe tables (pure, no state).

========================= ===========================================================
parameter                 action
========================= ===========================================================
``NAV_DLL_ACT``           data link lost in flight: 0 none, 1 Hold, 2 Return, 3 Land
``NAV_RCL_ACT``           sticks lost in flight: as NAV_DLL_ACT, 5 and 6 terminate
``COM_RCL_EXCEPT``        bits of the modes a stick loss spares: 1 Mission, 2 Hold, 4 Offboard
``GF_ACTION``             a geofence breach: none, warn, Hold, Return, terminate, Land
========================= ===========================================================

:class:`autopilot.vehicle.commander.Commander` reads the parameter and acts on the answer.
"""

from __future__ import annotations

from autopilot.vehicle.geofence import GeofenceAction
from dscquad.vehicle_types import FlightMode

#: NAV_DLL_ACT's and NAV_RCL_ACT's modes (PX4's ``link_loss_actions_t``).
_LOSS_MODES = {1: FlightMode.HOLD, 2: FlightMode.RETURN, 3: FlightMode.LAND}
#: NAV_RCL_ACT values that end the flight (PX4: 5 terminate, 6 disarm; both stop the motors here).
RC_LOSS_TERMINATES = (5, 6)
_RC_LOSS_SPARED = ((1, FlightMode.MISSION), (2, FlightMode.HOLD), (4, FlightMode.OFFBOARD))
_GEOFENCE_MODES = {
    GeofenceAction.HOLD: FlightMode.HOLD,
    GeofenceAction.RETURN: FlightMode.RETURN,
    GeofenceAction.LAND: FlightMode.LAND,
}


def loss_mode(act: int) -> FlightMode | None:
    """The mode NAV_DLL_ACT or NAV_RCL_ACT ``act`` switches to (None: no switch).

    >>> loss_mode(2), loss_mode(0)
    (<FlightMode.RETURN: 'Return'>, None)
    """
    return _LOSS_MODES.get(act)


def rc_loss_spares(com_rcl_except: int, mode: FlightMode) -> bool:
    """COM_RCL_EXCEPT's bits spare ``mode`` from the stick-loss failsafe."""
    return any(com_rcl_except & bit and mode is m for bit, m in _RC_LOSS_SPARED)


def geofence_mode(action: GeofenceAction) -> FlightMode | None:
    """The mode GF_ACTION ``action`` switches to (None: no switch; terminate is not a mode)."""
    return _GEOFENCE_MODES.get(action)

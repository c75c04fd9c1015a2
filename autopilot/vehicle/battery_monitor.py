"""The battery failsafe: the pack's state of charge against PX4's thresholds, and each stack's action.

The power module's readings (:class:`dscquad.sensor_types.BatteryReading`, from
the simulator's pack: docs/battery.md) come in through
:meth:`autopilot.vehicle.Vehicle.battery_measured`.  The level is the remaining
charge against ``BAT_LOW_THR``, ``BAT_CRIT_THR`` and ``BAT_EMERGEN_THR`` (PX4's
defaults 0.15, 0.07, 0.05) and, as PX4's ``battery_status.warning``, it only
rises during a flight.  The actions, in the air:

* PX4 ``COM_LOW_BAT_ACT``: 0 warning only (PX4's default); 1 Return at critical
  (older PX4's "Return mode"); 2 Land at critical; 3 Return at critical, Land at
  emergency;
* ArduPilot ``BATT_FS_LOW_ACT`` at low and ``BATT_FS_CRT_ACT`` at critical
  (ArduCopter's ``Failsafe_Action``): 0 none (the default), 1 Land, 2 RTL,
  3 SmartRTL or RTL (RTL: there is no SmartRTL), 4 SmartRTL or Land (Land),
  5 Terminate.

Each dialect shows only its own action parameters; both default to nothing
but the warning, so a vehicle acts only when its user asked.

>>> BatteryMonitor.level_of(0.10, 0.15, 0.07, 0.05)
<BatteryLevel.LOW: 2>
"""

from __future__ import annotations

import enum

from dscquad.vehicle_types import FlightMode


class BatteryLevel(enum.IntEnum):
    """MAV_BATTERY_CHARGE_STATE's values (the message is MAVLink's; the levels are PX4's)."""

    OK = 1
    LOW = 2
    CRITICAL = 3
    EMERGENCY = 4


class BatteryAction(enum.Enum):
    NONE = "none"
    RETURN = "return"
    LAND = "land"
    TERMINATE = "terminate"


#: ArduCopter's Failsafe_Action numbers (BATT_FS_LOW_ACT, BATT_FS_CRT_ACT).
ARDUPILOT_ACTIONS = {
    0: BatteryAction.NONE,
    1: BatteryAction.LAND,
    2: BatteryAction.RETURN,
    3: BatteryAction.RETURN,
    4: BatteryAction.LAND,
    5: BatteryAction.TERMINATE,
}

#: What a mode-changing action switches to.
ACTION_MODES = {BatteryAction.RETURN: FlightMode.RETURN, BatteryAction.LAND: FlightMode.LAND}

#: PX4's STATUSTEXT per level (commander's battery warnings).
TEXTS = {
    BatteryLevel.LOW: "Low battery level! Return advised",
    BatteryLevel.CRITICAL: "Critical battery level! Landing advised",
    BatteryLevel.EMERGENCY: "Emergency battery level! Land now",
}


def px4_action(com_low_bat_act: int, level: BatteryLevel) -> BatteryAction:
    """PX4's COM_LOW_BAT_ACT at ``level``."""
    if level >= BatteryLevel.EMERGENCY and com_low_bat_act == 3:
        return BatteryAction.LAND
    if level >= BatteryLevel.CRITICAL:
        return {1: BatteryAction.RETURN, 2: BatteryAction.LAND, 3: BatteryAction.RETURN}.get(
            com_low_bat_act, BatteryAction.NONE
        )
    return BatteryAction.NONE


def ardupilot_action(low_act: int, crt_act: int, level: BatteryLevel) -> BatteryAction:
    """ArduCopter's BATT_FS_LOW_ACT / BATT_FS_CRT_ACT at ``level`` (critical and beyond: the critical action)."""
    if level >= BatteryLevel.CRITICAL:
        return ARDUPILOT_ACTIONS.get(crt_act, BatteryAction.NONE)
    if level >= BatteryLevel.LOW:
        return ARDUPILOT_ACTIONS.get(low_act, BatteryAction.NONE)
    return BatteryAction.NONE


class BatteryMonitor:
    """The last reading and the level it reached (only rises until :meth:`rearm`)."""

    def __init__(self) -> None:
        self.level = BatteryLevel.OK
        self.voltage_v = float("nan")
        self.current_a = float("nan")
        self.discharged_mah = float("nan")
        self.remaining = float("nan")
        self.measured = False

    @staticmethod
    def level_of(remaining: float, low: float, critical: float, emergency: float) -> BatteryLevel:
        if remaining < emergency:
            return BatteryLevel.EMERGENCY
        if remaining < critical:
            return BatteryLevel.CRITICAL
        if remaining < low:
            return BatteryLevel.LOW
        return BatteryLevel.OK

    def update(
        self,
        voltage_v: float,
        current_a: float,
        discharged_mah: float,
        remaining: float,
        thresholds: tuple[float, float, float],
        armed: bool,
    ) -> BatteryLevel | None:
        """A reading; returns the new level when it rose.  Disarmed, the level may also fall (a fresh pack)."""
        self.voltage_v, self.current_a = voltage_v, current_a
        self.discharged_mah, self.remaining = discharged_mah, remaining
        self.measured = True
        level = self.level_of(remaining, *thresholds)
        if level > self.level:
            self.level = level
            return level
        if not armed:
            self.level = level
        return None

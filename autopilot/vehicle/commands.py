"""What a ground station (or the process carrying the vehicle) tells the vehicle, each handed to its part.

:class:`VehicleCommands` is the command half of :class:`autopilot.vehicle.Vehicle`:
arming, modes, takeoff, land, return, reposition, speeds, home, missions, the
geofence and rally points (to the :class:`~autopilot.vehicle.commander.Commander`
or the :class:`~autopilot.vehicle.navigator.Navigator`), setpoints and sticks,
and the events the carrier reports (telemetry, datalink, input faults, battery
readings, navigation validity).  Each acts at the time of the last state and
returns a :class:`~dscquad.vehicle_types.CommandResult` where it is a command.
The control step is :mod:`autopilot.vehicle.vehicle`'s.
"""

from __future__ import annotations

from autopilot.vehicle.battery_monitor import (
    ACTION_MODES,
    TEXTS,
    BatteryAction,
    BatteryLevel,
    BatteryMonitor,
    ardupilot_action,
    px4_action,
)
from autopilot.vehicle.commander import Commander
from autopilot.vehicle.events import EventQueue
from autopilot.vehicle.geofence import Breach, Geofence, RallyPoint
from autopilot.vehicle.land_detector import LandDetector
from autopilot.vehicle.manual import ManualFollower, ManualInput
from autopilot.vehicle.navigator import Navigator
from autopilot.vehicle.param_registry import VehicleParams
from autopilot.vehicle.types import NAN
from dscquad.mission_items import Mission, SpeedKind
from dscquad.sensor_types import BatteryReading
from dscquad.vehicle_types import ACCEPTED, CommandResult, FlightMode, OffboardSetpoint, Severity, denied


class VehicleCommands:
    """The commands and reports a vehicle takes; :class:`autopilot.vehicle.Vehicle` builds the parts they go to."""

    params: VehicleParams
    commander: Commander
    battery: BatteryMonitor
    controller_name: str
    controller_failure: str
    _nav: Navigator
    _land: LandDetector
    _manual: ManualFollower
    _events: EventQueue
    _rehome: bool

    def arm(self, force: bool = False) -> CommandResult:
        if self.controller_failure and not force:
            return denied(f"Arming denied: controller {self.controller_name} failed ({self.controller_failure})")
        if self.battery.level >= BatteryLevel.CRITICAL and not force and not self.commander.armed:
            b = self.battery
            return denied(f"Arming denied: battery {b.level.name.lower()} ({100.0 * b.remaining:.0f} % left)")
        return self.commander.arm(force)

    def disarm(self, force: bool = False) -> CommandResult:
        return self.commander.disarm(force)

    def kill(self) -> CommandResult:
        """Flight termination: motors stop at once, in the air or not."""
        return self.commander.kill()

    def set_mode(self, mode: FlightMode, *, user: bool = True) -> CommandResult:
        """``user=False``: a switch the user did not ask for by name (not returned to after a disarm)."""
        return self.commander.set_mode(mode, user=user)

    def takeoff(self, down_m: float = NAN, yaw_rad: float = NAN) -> CommandResult:
        """Take off to ``down_m`` (NaN: MIS_TAKEOFF_ALT above home), then hold."""
        return self.commander.takeoff(down_m, yaw_rad)

    def land(self, north_m: float = NAN, east_m: float = NAN, yaw_rad: float = NAN) -> CommandResult:
        return self.commander.land(north_m, east_m, yaw_rad)

    def return_to_launch(self) -> CommandResult:
        return self.commander.return_to_launch()

    def hold(self) -> CommandResult:
        return self.commander.set_mode(FlightMode.HOLD)

    def reposition(
        self, north_m: float, east_m: float, down_m: float, yaw_rad: float = NAN, speed_m_s: float = -1.0
    ) -> CommandResult:
        """Fly to a point and hold there (DO_REPOSITION); NaN keeps the current value."""
        return self.commander.reposition(north_m, east_m, down_m, yaw_rad, speed_m_s)

    def change_speed(self, kind: SpeedKind, speed_m_s: float) -> CommandResult:
        return self.commander.change_speed(kind, speed_m_s)

    def set_home(self, north_m: float = NAN, east_m: float = NAN, down_m: float = NAN) -> CommandResult:
        """Set home there (NaN everywhere: here)."""
        return self.commander.set_home(north_m, east_m, down_m)

    def set_mission(self, mission: Mission) -> CommandResult:
        """Replace the mission; a running mission restarts at its start item."""
        return self.commander.set_mission(mission)

    def clear_mission(self) -> CommandResult:
        return self.commander.set_mission(Mission())

    def set_mission_current(self, seq: int) -> CommandResult:
        return self.commander.set_mission_current(seq)

    # -- geofence and rally points (docs/geofence.md) ----------------------------------
    @property
    def geofence(self) -> Geofence:
        return self._nav.geofence.fence

    @property
    def rally_points(self) -> tuple[RallyPoint, ...]:
        return self._nav.geofence.rally

    @property
    def geofence_breach(self) -> Breach | None:
        """The rule the vehicle breaks now (checked in flight), None when inside."""
        return self._nav.geofence.breached

    def set_geofence(self, fence: Geofence) -> CommandResult:
        """Replace the fence (an empty one clears it); checked from the next state on."""
        self._nav.geofence.fence = fence
        return ACCEPTED

    def set_rally_points(self, points: tuple[RallyPoint, ...]) -> CommandResult:
        """Replace the rally points: Return lands at the closest of them and home."""
        self._nav.geofence.rally = tuple(points)
        return ACCEPTED

    def start_mission(self, first: int = 0) -> CommandResult:
        return self.commander.start_mission(first)

    def pause_mission(self) -> CommandResult:
        return self.commander.pause_mission()

    def continue_mission(self) -> CommandResult:
        return self.commander.continue_mission()

    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        """A setpoint arrived (stamped with the time of the last state)."""
        self.commander.offboard_setpoint(sp)

    def manual_input(self, sticks: ManualInput) -> None:
        """Sticks arrived (MANUAL_CONTROL, RC_CHANNELS_OVERRIDE), stamped with the time of the last state."""
        s = self._nav.last_state
        self._manual.receive(sticks, s.time_us if s is not None else 0)

    @property
    def sticks(self) -> ManualInput | None:
        """The last sticks received (None: never)."""
        return self._manual.sticks

    @property
    def rc_ok(self) -> bool:
        return self.commander.rc_ok

    def telemetry_lost(self) -> None:
        """The state stream stopped (told by whoever carries it)."""
        self.commander.telemetry_lost()

    def input_fault(self, reason: str) -> None:
        """The process carrying the states or sensors says they are unusable (``reason`` names the fault):
        a CRITICAL STATUSTEXT, and the state-telemetry-lost failsafe (Land once usable states come back)."""
        self._events.say(Severity.CRITICAL, f"Input fault: {reason}")
        self.commander.telemetry_lost()

    def datalink_lost(self) -> None:
        """The ground station went silent for COM_DL_LOSS_T (told by the endpoint)."""
        self.commander.datalink_lost()

    def datalink_regained(self) -> None:
        self.commander.datalink_regained()

    def battery_measured(self, reading: BatteryReading) -> None:
        """The power module's reading: a level that rose is announced and, in the air, acted on.

        PX4's ``COM_LOW_BAT_ACT`` and ArduCopter's ``BATT_FS_LOW_ACT`` / ``BATT_FS_CRT_ACT``
        (:mod:`autopilot.vehicle.battery_monitor`); the most severe of their actions wins.
        """
        p = self.params
        thresholds = (p["BAT_LOW_THR"], p["BAT_CRIT_THR"], p["BAT_EMERGEN_THR"])
        level = self.battery.update(
            reading.voltage_v,
            reading.current_a,
            reading.discharged_mah,
            reading.remaining,
            thresholds,
            self.commander.armed,
        )
        if level is None:
            return
        self._events.say(Severity.WARNING if level is BatteryLevel.LOW else Severity.CRITICAL, TEXTS[level])
        if not self.commander.armed or self._land.landed:
            return
        actions = (
            px4_action(int(p["COM_LOW_BAT_ACT"]), level),
            ardupilot_action(int(p["BATT_FS_LOW_ACT"]), int(p["BATT_FS_CRT_ACT"]), level),
        )
        order = (BatteryAction.NONE, BatteryAction.RETURN, BatteryAction.LAND, BatteryAction.TERMINATE)
        action = max(actions, key=order.index)
        why = f"battery {level.name.lower()} ({100.0 * reading.remaining:.0f} % left)"
        if action is BatteryAction.TERMINATE:
            self._events.say(Severity.CRITICAL, f"Failsafe: {why}, flight termination")
            self.commander.kill()
            return
        mode = ACTION_MODES.get(action)
        if mode is None or self.commander.mode is FlightMode.LAND or self.commander.mode is mode:
            return
        s = self._nav.last_state
        now_us = s.time_us if s is not None else reading.time_us
        self.commander.failsafe_to(mode, why, now_us * 1e-6)

    def navigation_changed(self, ok: bool, reason: str = "") -> None:
        """Sensor level: the estimator's position estimate became (in)valid; lost in the air means Land.

        Becoming valid on the ground, disarmed, moves home to the estimate (as PX4's
        commander sets home once the global position is valid): before the first
        fix the estimate is held at the origin, so the first state's home is not
        where the vehicle stands.
        """
        if ok and not self.commander.navigation_ok and not self.commander.armed:
            self._rehome = True
        self.commander.navigation_changed(ok, reason)

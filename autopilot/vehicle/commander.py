"""The commander: arming, the mode, pre-arm checks and failsafes (PX4's Commander).

Every command a ground station can give the vehicle ends here and returns a
:class:`dscquad.vehicle_types.CommandResult` whose reason is what the
ground station shows.  Commands act at the time of the last state received.
The commander decides *which* mode the vehicle is in; the
:class:`autopilot.vehicle.navigator.Navigator` flies it.  What each loss or
breach switches to is :mod:`autopilot.vehicle.failsafe_table`'s.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from autopilot.vehicle.events import EventQueue
from autopilot.vehicle.failsafe_table import RC_LOSS_TERMINATES, geofence_mode, loss_mode, rc_loss_spares
from autopilot.vehicle.geofence import Breach, GeofenceAction, check
from autopilot.vehicle.land_detector import LandDetector
from autopilot.vehicle.manual import ManualFollower, StickMode, StickScaling
from autopilot.vehicle.navigator import Navigator
from autopilot.vehicle.offboard import OffboardFollower
from autopilot.vehicle.param_registry import VehicleParams
from autopilot.vehicle.steps import (
    GoToStep,
    HoldStep,
    LandProgram,
    Program,
    RepositionProgram,
    TakeoffProgram,
    TakeoffStep,
)
from autopilot.vehicle.types import NAN, STICK_MODES, finite
from dscquad.mission_items import Mission, SpeedKind
from dscquad.vehicle_types import ACCEPTED, CommandResult, FlightMode, Home, OffboardSetpoint, Result, Severity, denied

_STICK_MODE = {m: StickMode(m.value) for m in STICK_MODES}

#: Modes that do not allow arming (PX4's ``mode_req_prevent_arming``: Return, Land, Descend, Termination).
PREVENT_ARMING = (FlightMode.LAND, FlightMode.RETURN)


class Commander:
    def __init__(
        self,
        params: VehicleParams,
        nav: Navigator,
        land: LandDetector,
        offboard: OffboardFollower,
        events: EventQueue,
        on_disarm: Callable[[], None],
        manual: ManualFollower | None = None,
    ) -> None:
        self.params = params
        self._nav = nav
        self._land = land
        self._offboard = offboard
        self._events = events
        self._on_disarm = on_disarm
        self._manual = manual if manual is not None else ManualFollower()
        self.rc_ok = True
        """Sticks arrive (or never did); False after COM_RC_LOSS_T without them."""
        self._scaling: tuple[int, StickScaling] | None = None
        self.armed = False
        self.mode = FlightMode.HOLD
        self.failsafe = ""
        """Why the vehicle is in failsafe ("" when it is not)."""
        self.telemetry_ok = False
        self.datalink_ok = True
        self.navigation_ok = True
        """The position estimate can be flown on (always at state level; at sensor level the estimator says)."""
        self.navigation_reason = ""
        self._navigation_was_ok = False
        self.mode_after_disarm = FlightMode.HOLD
        """The last mode a user selected that allows arming and is not a takeoff (PX4's
        ``UserModeIntention``): where any disarm returns to, so that the vehicle can be armed again."""

    # ------------------------------------------------------------------ info
    def _now_us(self) -> int | None:
        s = self._nav.last_state
        return None if s is None else s.time_us

    def _now(self) -> float:
        s = self._nav.last_state
        return 0.0 if s is None else s.time_us * 1e-6

    def offboard_fresh(self) -> bool:
        return self._offboard.fresh(self._now_us(), self.params["COM_OF_LOSS_T"])

    def prearm_failures(self) -> list[str]:
        """Why arming would be refused now (empty: armable)."""
        out: list[str] = []
        s = self._nav.last_state
        if s is None or not self.telemetry_ok:
            out.append("no state telemetry")
        elif not all(math.isfinite(x) for x in s[1:]):
            out.append("state estimate not finite")
        else:
            if not self._land.landed:
                out.append("vehicle not landed")
            if math.degrees(max(abs(s.roll_rad), abs(s.pitch_rad))) > 30.0:
                out.append("attitude not level")
        if not self.navigation_ok:
            out.append(f"no position estimate ({self.navigation_reason})")
        if self.mode in PREVENT_ARMING:
            out.append(f"{self.mode.value} mode does not allow arming")
        if self.mode is FlightMode.MISSION and not self._nav.mission.items:
            out.append("no mission uploaded")
        if self.mode is FlightMode.OFFBOARD and not self.offboard_fresh():
            out.append("offboard setpoints not streaming")
        if s is not None and self.geofence_refusal(NAN, NAN, NAN):
            out.append("vehicle outside the geofence")  # PX4's arming check, when GF_ACTION acts
        return out

    # ------------------------------------------------------------------ mode switching
    def enter(self, mode: FlightMode, t: float, program: Program | None = None, then: FlightMode | None = None) -> None:
        """Switch mode and set its program (started now when armed); ``then``: the mode after it."""
        was_offboard = self.mode is FlightMode.OFFBOARD
        if self._manual.active and mode is not self.mode:
            self._manual.hand_over(self._nav.trajectory, t)
        self.mode = mode
        nav = self._nav
        if was_offboard and mode is not FlightMode.OFFBOARD:
            self._offboard.hand_over(nav.trajectory, t)
        nav.set_program(mode, program, then)
        if mode is FlightMode.OFFBOARD:
            self._offboard.begin(nav.trajectory, t)
        if self.armed:
            nav.start(t)

    def failsafe_to(self, mode: FlightMode, why: str, t: float) -> None:
        if self.mode is mode:
            return
        self.failsafe = why
        self._events.say(Severity.CRITICAL, f"Failsafe: {why}, switching to {mode.value}")
        self.enter(mode, t)

    def _user_selected(self, mode: FlightMode) -> None:
        """A user chose ``mode``: remember it for after a disarm when it allows arming (PX4's onDisarm)."""
        if mode not in PREVENT_ARMING and mode is not FlightMode.TAKEOFF:
            self.mode_after_disarm = mode

    def _disarm(self, text: str) -> None:
        """Disarm, and go back to the last user-selected armable mode, as PX4's commander does on any disarm."""
        self.armed = False
        self._on_disarm()
        self._nav.stop()
        self.failsafe = ""
        self._events.say(Severity.INFO, text)
        if self.mode is not self.mode_after_disarm:
            self.enter(self.mode_after_disarm, self._now())

    def auto_disarm(self, t_us: int) -> None:
        """Disarm after COM_DISARM_LAND on the ground (COM_DISARM_PRFLT if it never took off)."""
        land = self._land
        if not land.landed:
            return
        step = self._nav.current_step
        if self.mode is FlightMode.OFFBOARD:
            if self._nav.last_state is not None and self._offboard.wants_air(land.landed, land.ground_down_m):
                return
        elif self.stick_mode() is not None and self._manual.wants_air(True, self.scaling()):
            return
        elif step is not None and step.airborne:
            return
        timeout = self.params["COM_DISARM_LAND"] if land.took_off else self.params["COM_DISARM_PRFLT"]
        if timeout < 0.0:
            return
        if (t_us - land.landed_since_us) * 1e-6 >= timeout:
            why = "after landing" if land.took_off else "no takeoff"
            self._disarm(f"Disarmed by auto disarm ({why})")

    def check_offboard(self, t: float) -> None:
        """In Offboard, setpoints that stop for COM_OF_LOSS_T switch to Hold."""
        if self.armed and self.mode is FlightMode.OFFBOARD and not self.offboard_fresh():
            why = "offboard setpoints lost"
            self.failsafe = why
            self._events.say(Severity.WARNING, f"Failsafe: {why}, switching to Hold")
            self.enter(FlightMode.HOLD, t)

    # ============================================================== commands
    def arm(self, force: bool = False) -> CommandResult:
        if self.armed:
            return CommandResult(Result.ACCEPTED, "already armed")
        if not force:
            reasons = self.prearm_failures()
            if reasons:
                return denied("Arming denied: " + "; ".join(reasons))
        s = self._nav.last_state
        if s is None:
            return denied("Arming denied: no state telemetry")
        t = s.time_us * 1e-6
        self.armed = True
        self._land.armed(s)
        self.failsafe = ""
        self._events.say(Severity.INFO, "Armed by external command")
        nav = self._nav
        if self._land.landed:
            nav.rest_at(t, s)
            nav.set_home(Home(s.north_m, s.east_m, s.down_m, s.yaw_rad))
        if self.mode is FlightMode.MISSION and nav.mission_finished:
            nav.mission_current = 0
        pending = nav.program
        if self.mode is FlightMode.TAKEOFF and pending is not None and not pending.started:
            self.enter(self.mode, t, pending, nav.then)
        else:
            self.enter(self.mode, t)
        return ACCEPTED

    def disarm(self, force: bool = False) -> CommandResult:
        if not self.armed:
            return CommandResult(Result.ACCEPTED, "already disarmed")
        if not self._land.landed and not force:
            return denied("Disarming denied: not landed")
        self._disarm("Disarmed by external command" if not force else "Motors killed by external command")
        return ACCEPTED

    def kill(self) -> CommandResult:
        """Flight termination: motors stop at once, in the air or not."""
        if self.armed:
            self._disarm("Flight termination: motors stopped")
        return ACCEPTED

    def set_mode(self, mode: FlightMode, *, user: bool = True) -> CommandResult:
        """Switch to ``mode``; ``user``: a user's choice, remembered as the mode to return to after a disarm."""
        nav = self._nav
        if nav.last_state is None:
            return denied("Mode change denied: no state telemetry")
        if mode is not FlightMode.LAND and not self.navigation_ok:
            return denied(f"Switching to {mode.value} denied: no position estimate ({self.navigation_reason})")
        if mode is FlightMode.OFFBOARD and not self.offboard_fresh():
            return denied("Switching to Offboard denied: offboard setpoints not streaming")
        if mode is FlightMode.MISSION and not nav.mission.items:
            return denied("Switching to Mission denied: no mission uploaded")
        if mode in (FlightMode.ALTITUDE, FlightMode.STABILIZED) and not self.sticks_fresh():
            return denied(f"Switching to {mode.value} denied: no manual control input (RC)")
        running = nav.program is not None and nav.program.started
        if mode is self.mode and (mode is FlightMode.OFFBOARD or running):
            if mode is FlightMode.OFFBOARD or nav.runs(mode):
                return ACCEPTED
        if mode is FlightMode.MISSION and nav.mission_finished:
            nav.mission_current = 0
        self.failsafe = ""
        if user:
            self._user_selected(mode)
        self.enter(mode, self._now())
        return ACCEPTED

    def takeoff(self, down_m: float = NAN, yaw_rad: float = NAN) -> CommandResult:
        """Take off to ``down_m`` (NaN: MIS_TAKEOFF_ALT above home), then hold."""
        home = self._nav.home
        if self._nav.last_state is None or home is None:
            return denied("Takeoff denied: no state telemetry")
        if not self.navigation_ok:
            return denied(f"Takeoff denied: no position estimate ({self.navigation_reason})")
        if not finite(down_m):
            down_m = home.down_m - self.params["MIS_TAKEOFF_ALT"]
        if down_m > home.down_m - 0.5:
            return denied(f"Takeoff denied: altitude {home.down_m - down_m:.2f} m is less than 0.5 m above home")
        self.enter(FlightMode.TAKEOFF, self._now(), TakeoffProgram([TakeoffStep(down_m, yaw_rad)]), FlightMode.HOLD)
        return ACCEPTED

    def land(self, north_m: float = NAN, east_m: float = NAN, yaw_rad: float = NAN) -> CommandResult:
        if self._nav.last_state is None:
            return denied("Land denied: no state telemetry")
        self.enter(FlightMode.LAND, self._now(), LandProgram(self._nav.land_steps(north_m, east_m, yaw_rad)))
        return ACCEPTED

    def return_to_launch(self) -> CommandResult:
        if self._nav.last_state is None or self._nav.home is None:
            return denied("Return denied: no home position")
        if not self.navigation_ok:
            return denied(f"Return denied: no position estimate ({self.navigation_reason})")
        self.enter(FlightMode.RETURN, self._now())
        return ACCEPTED

    def reposition(
        self, north_m: float, east_m: float, down_m: float, yaw_rad: float = NAN, speed_m_s: float = -1.0
    ) -> CommandResult:
        """Fly to a point and hold there (DO_REPOSITION); NaN keeps the current value."""
        if not self.armed or self._land.landed:
            return denied("Reposition denied: vehicle not flying")
        if not self.navigation_ok:
            return denied(f"Reposition denied: no position estimate ({self.navigation_reason})")
        if speed_m_s > 0.0:
            result = self.change_speed(SpeedKind.GROUND, speed_m_s)
            if not result.ok:
                return result
        why = self.geofence_refusal(north_m, east_m, down_m)
        if why:
            return denied(f"Reposition denied: {why}")
        program = RepositionProgram([GoToStep(north_m, east_m, down_m, yaw_rad), HoldStep()])
        self._user_selected(FlightMode.HOLD)
        self.enter(FlightMode.HOLD, self._now(), program)
        return ACCEPTED

    def change_speed(self, kind: SpeedKind, speed_m_s: float) -> CommandResult:
        if not finite(speed_m_s):
            return denied("Change speed denied: speed not finite")
        if speed_m_s > 0.0:
            name = {
                SpeedKind.GROUND: "MPC_XY_VEL_MAX",
                SpeedKind.AIR: "MPC_XY_VEL_MAX",
                SpeedKind.CLIMB: "MPC_Z_V_AUTO_UP",
                SpeedKind.DESCENT: "MPC_Z_V_AUTO_DN",
            }[kind]
            top = self.params[name] if kind in (SpeedKind.GROUND, SpeedKind.AIR) else self.params.spec(name).hi
            if speed_m_s > top:
                return denied(f"Change speed denied: {speed_m_s:g} m/s above {top:g} m/s ({name})")
        self._nav.apply_speed(kind, speed_m_s)
        if self.armed:
            self._nav.replan(self._now())
        return ACCEPTED

    def set_home(self, north_m: float = NAN, east_m: float = NAN, down_m: float = NAN) -> CommandResult:
        """Set home there (NaN everywhere: here)."""
        s = self._nav.last_state
        if s is None:
            return denied("Set home denied: no state telemetry")
        if not (finite(north_m) and finite(east_m) and finite(down_m)):
            north_m, east_m, down_m = s.north_m, s.east_m, s.down_m
        self._nav.set_home(Home(north_m, east_m, down_m, s.yaw_rad))
        return ACCEPTED

    # -- mission ---------------------------------------------------------------
    def set_mission(self, mission: Mission) -> CommandResult:
        """Replace the mission; a running mission restarts at its start item."""
        self._nav.set_mission(mission)
        if self.mode is FlightMode.MISSION:
            if not mission.items:
                self.enter(FlightMode.HOLD, self._now())
            elif self.armed:
                self.enter(FlightMode.MISSION, self._now())
        return ACCEPTED

    def set_mission_current(self, seq: int) -> CommandResult:
        nav = self._nav
        if not 0 <= seq < max(len(nav.mission.items), 1):
            return denied(f"Set current denied: item {seq} not in the mission of {len(nav.mission.items)}")
        nav.set_current(seq)
        if self.mode is FlightMode.MISSION and self.armed:
            self.enter(FlightMode.MISSION, self._now(), nav.mission_program(seq))
        return ACCEPTED

    def start_mission(self, first: int = 0) -> CommandResult:
        nav = self._nav
        if not nav.mission.items:
            return denied("Mission start denied: no mission uploaded")
        if not self.navigation_ok:
            return denied(f"Mission start denied: no position estimate ({self.navigation_reason})")
        if not 0 <= first < len(nav.mission.items):
            return denied(f"Mission start denied: item {first} not in the mission")
        nav.mission_current = first
        nav.mission_finished = False
        self._user_selected(FlightMode.MISSION)
        self.enter(FlightMode.MISSION, self._now())
        return ACCEPTED

    def pause_mission(self) -> CommandResult:
        if self.mode is not FlightMode.MISSION:
            return denied("Pause denied: not in Mission")
        return self.set_mode(FlightMode.HOLD)

    def continue_mission(self) -> CommandResult:
        nav = self._nav
        if not nav.mission.items:
            return denied("Continue denied: no mission uploaded")
        if self.mode is FlightMode.MISSION:
            return ACCEPTED
        self._user_selected(FlightMode.MISSION)
        self.enter(FlightMode.MISSION, self._now(), nav.mission_program(nav.mission_current))
        return ACCEPTED

    # -- offboard and links -------------------------------------------------------
    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        """A setpoint arrived (stamped with the time of the last state)."""
        now = self._now_us()
        self._offboard.receive(sp, now if now is not None else 0)

    def telemetry_lost(self) -> None:
        """The state stream stopped (told by whoever carries it)."""
        if self.telemetry_ok:
            self.telemetry_ok = False
            self._events.say(Severity.CRITICAL, "State telemetry lost")

    def datalink_lost(self) -> None:
        """The ground station went silent for COM_DL_LOSS_T (told by the endpoint)."""
        if not self.datalink_ok:
            return
        self.datalink_ok = False
        mode = loss_mode(int(self.params["NAV_DLL_ACT"]))  # None for 0 (none)
        self._events.say(Severity.WARNING, "Data link lost")
        if mode is not None and self.armed and not self._land.landed:
            self.failsafe_to(mode, "data link lost", self._now())

    def navigation_changed(self, ok: bool, reason: str) -> None:
        """The estimator's verdict on the position estimate changed (sensor level).

        Lost in the air in any mode but Land: failsafe to Land (PX4's
        ``COM_POSCTL_NAVL`` = 1, Land/Descend, the action without RC), announced
        as a critical STATUSTEXT.  Position modes, takeoff and arming are refused
        while it is lost; regaining it does not leave Land (as PX4).
        """
        self.navigation_reason = reason
        if ok == self.navigation_ok:
            return
        self.navigation_ok = ok
        if ok:
            if self._navigation_was_ok:
                self._events.say(Severity.INFO, "Position estimate regained")
            self._navigation_was_ok = True
            return
        if not self._navigation_was_ok:
            return  # not yet valid (waiting for the first fix): nothing was lost
        self._events.say(Severity.WARNING, f"Position estimate lost: {reason}")
        if self.armed and not self._land.landed and self.mode is not FlightMode.LAND:
            self.failsafe_to(FlightMode.LAND, f"position estimate lost ({reason})", self._now())

    def datalink_regained(self) -> None:
        if not self.datalink_ok:
            self.datalink_ok = True
            self._events.say(Severity.INFO, "Data link regained")

    # -- geofence (docs/geofence.md) ------------------------------------------------
    def geofence_refusal(self, north_m: float, east_m: float, down_m: float) -> str:
        """Why a target breaks the fence ("" : it does not), checked when GF_ACTION acts (PX4's
        ``Navigator::geofence_allows_position``: not for none or warn); NaN components: where the vehicle is."""
        action = GeofenceAction(int(self.params["GF_ACTION"]))
        s = self._nav.last_state
        if action in (GeofenceAction.NONE, GeofenceAction.WARN) or s is None:
            return ""
        n = north_m if finite(north_m) else s.north_m
        e = east_m if finite(east_m) else s.east_m
        d = down_m if finite(down_m) else s.down_m
        p = self.params
        breach = check(self._nav.geofence.fence, n, e, d, self._nav.home, p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"])
        return "" if breach is None else f"the target is {breach.kind.value}"

    def geofence_breached(self, breach: Breach, t: float) -> None:
        """The vehicle entered a breach in flight: a STATUSTEXT, then GF_ACTION (PX4's numbering)."""
        action = GeofenceAction(int(self.params["GF_ACTION"]))
        if action is GeofenceAction.NONE:
            return
        mode = geofence_mode(action)
        if mode is not None:
            then = f", switching to {mode.value}"
        else:
            then = ", flight termination" if action is GeofenceAction.TERMINATE else ""
        self._events.say(Severity.CRITICAL, breach.text + then)
        if action is GeofenceAction.TERMINATE:
            self.kill()
        elif mode is not None and (mode is not self.mode or mode is FlightMode.HOLD):
            self.failsafe = breach.text
            self.enter(mode, t)

    # -- sticks (docs/sticks.md) ------------------------------------------------------
    def sticks_fresh(self) -> bool:
        return self._manual.fresh(self._now_us(), self.params["COM_RC_LOSS_T"])

    def scaling(self) -> StickScaling:
        """The stick scaling of the current parameters (made again only after a parameter changed)."""
        version = self.params.version
        if self._scaling is None or self._scaling[0] != version:
            self._scaling = (version, StickScaling.from_params(self.params))
        return self._scaling[1]

    def stick_mode(self) -> StickMode | None:
        """The stick mode flown now (Position only with sticks: without them it is Hold)."""
        if self._manual.sticks_us is None:
            return None
        return _STICK_MODE.get(self.mode)

    def check_rc(self, t: float) -> None:
        """Sticks lost for COM_RC_LOSS_T (once seen): NAV_RCL_ACT in flight, unless COM_RCL_EXCEPT spares the mode."""
        if self._manual.sticks_us is None:
            return
        fresh = self.sticks_fresh()
        if fresh:
            if not self.rc_ok:
                self.rc_ok = True
                self._events.say(Severity.INFO, "Manual control regained")
            return
        if not self.rc_ok:
            return
        self.rc_ok = False
        self._events.say(Severity.WARNING, "Manual control lost")
        if not self.armed or self._land.landed:
            return
        if rc_loss_spares(int(self.params["COM_RCL_EXCEPT"]), self.mode):
            return
        act = int(self.params["NAV_RCL_ACT"])
        if act in RC_LOSS_TERMINATES:
            self._events.say(Severity.CRITICAL, "Failsafe: manual control lost, flight termination")
            self.kill()
            return
        target = loss_mode(act)
        if target is not None:
            self.failsafe_to(target, "manual control lost", t)

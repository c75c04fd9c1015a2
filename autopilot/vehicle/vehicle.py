"""The vehicle a ground station flies: arming, modes, missions, offboard, failsafes.

Pure: no I/O, no wall clock.  Time is the ``time_us`` of the measured states
given to :meth:`Vehicle.control`, which has the same signature as
:meth:`autopilot.flight.FlightCore.control`.  Commands (``arm``, ``takeoff``,
``set_mode``...) act at the time of the last state received and return a
:class:`CommandResult`; what the vehicle wants to tell a ground station comes
out of :meth:`Vehicle.drain_events`.  ``mavlink_bridge.gcs`` maps both onto
MAVLink; nothing here knows MAVLink.

The vehicle is a facade over its parts, as PX4 splits its vehicle logic
(the commands it takes are :mod:`autopilot.vehicle.commands`):
:class:`~autopilot.vehicle.commander.Commander` (arming, modes, failsafes),
:class:`~autopilot.vehicle.navigator.Navigator` (the reference and mission
items), :class:`~autopilot.vehicle.land_detector.LandDetector` and
:class:`~autopilot.vehicle.offboard.OffboardFollower`.  :meth:`Vehicle.control`
runs them in order once per state, then the controller.

Modes follow PX4 (the identity :mod:`mavlink_bridge.px4` announces):

========== ====================================================================
mode       behaviour
========== ====================================================================
Hold       brake to rest and hold (AUTO_LOITER); DO_REPOSITION flies to a point
Position   on sticks (MANUAL_CONTROL, RC_CHANNELS_OVERRIDE); without any, as Hold
Altitude   on sticks: tilt and climb rate (ALTCTL); Stabilized: tilt and thrust
Takeoff    climb to the takeoff altitude, then Hold (AUTO_TAKEOFF)
Land       descend at MPC_LAND_SPEED until landed, then disarm (AUTO_LAND)
Return     climb to RTL_RETURN_ALT, fly home, land (AUTO_RTL)
Mission    fly the mission items (AUTO_MISSION), taking off first if landed
Offboard   follow SET_POSITION_TARGET setpoints; they must stream before the
           switch, and when they stop for COM_OF_LOSS_T the vehicle holds
========== ====================================================================

On the ground and armed, with nothing to fly, the motors idle (omega_min).
Disarmed, every motor is stopped (a zero command).  Every leg is a
jerk-limited reference from :mod:`autopilot.trajectory`.

The controller is any :class:`autopilot.control.base.Controller` (the paper's
cascade unless told otherwise); its gains are vehicle parameters
(:mod:`autopilot.vehicle.gain_params`).  A controller that raises, answers
with a non-finite command (:func:`autopilot.control.registry.checked_step`)
or, as the process that owns the wall clock reports with
:meth:`Vehicle.controller_overrun`, cannot keep up with real time, ends the
flight: a CRITICAL status text naming it, flight termination (motors stopped,
disarmed, as PX4's failure detector does), and arming refused until restart.
"""

from __future__ import annotations

import math
from typing import Any

from autopilot.control.base import Controller, ControlOutput
from autopilot.control.dsc import DscController, DscGains
from autopilot.control.registry import ControllerCallError, ControllerStepError, checked_step, contained
from autopilot.trajectory import Limits
from autopilot.vehicle.battery_monitor import (
    BatteryLevel,
    BatteryMonitor,
)
from autopilot.vehicle.commander import Commander
from autopilot.vehicle.commands import VehicleCommands
from autopilot.vehicle.events import Event, EventQueue
from autopilot.vehicle.gain_params import prefix_for
from autopilot.vehicle.land_detector import LandDetector, Transition
from autopilot.vehicle.manual import ManualFollower
from autopilot.vehicle.navigator import Navigator
from autopilot.vehicle.offboard import OffboardFollower
from autopilot.vehicle.param_registry import VehicleParams
from dscquad.conventions import wrap_pi
from dscquad.mission_items import Mission
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState
from dscquad.vehicle_types import (
    FlightMode,
    Home,
    LandedState,
    Severity,
)


class Vehicle(VehicleCommands):
    """Autopilot logic around the controller: modes, arming, missions, offboard, failsafes.

    The commands it takes are :class:`~autopilot.vehicle.commands.VehicleCommands`'; here the parts are built,
    read and run once per state.
    """

    def __init__(
        self,
        controller: Controller | QuadrotorParams,
        gains: Any = None,
        *,
        params: VehicleParams | None = None,
        name: str | None = None,
    ) -> None:
        """``Vehicle(controller)``; ``Vehicle(nominal, dsc_gains)`` is flown by the paper's cascade.

        ``params`` (optional) are the vehicle's parameters, for that controller's Gains; ``name``
        names the controller in status texts (default its ``kind``).
        """
        if isinstance(controller, QuadrotorParams):  # the form from before controllers were chosen
            model, dsc_gains = controller, gains if gains is not None else DscGains()
            if params is not None:
                model, dsc_gains = params.nominal, params.gains
            controller = DscController(model, dsc_gains)
        ctl_type = type(controller)
        if params is None:
            params = VehicleParams(controller.model, controller.gains, prefix=prefix_for(ctl_type))
        else:
            who = name if name is not None else str(getattr(controller, "kind", ctl_type.__name__))
            contained(who, "set_gains(gains)", controller.set_gains, params.gains)
            contained(who, "set_model(model)", controller.set_model, params.nominal)
        self.params = params
        self.controller: Controller = controller
        self.controller_name = name if name is not None else controller.kind
        self._step = checked_step(controller, self.controller_name)
        self.controller_failure = ""
        """Why the controller was stopped ("" while it flies): a failed step or a real-time overrun."""
        self._reference_order = int(getattr(ctl_type, "reference_order", 2))
        self._warned_offboard = False
        self._params_version = self.params.version
        self._events = EventQueue()
        self._land = LandDetector()
        self._offboard = OffboardFollower()
        self._manual = ManualFollower()
        self._nav = Navigator(self.params, self._land, self._events, self._navigator_reset)
        self.commander = Commander(
            self.params, self._nav, self._land, self._offboard, self._events, self._idle_off, self._manual
        )
        self.last_output: ControlOutput | None = None
        self.last_reference: Reference | None = None
        self._active = False
        """The controller is flying (not idling on the ground, not stopped)."""
        self.battery = BatteryMonitor()
        """The flight pack as the power module measures it (:meth:`battery_measured`; none without a battery)."""
        self._rehome = False
        """Sensor level: the position estimate became valid on the ground; home moves there at the next state."""

    def _idle_off(self) -> None:
        self._active = False

    # ------------------------------------------------------------------ what a ground station reads
    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def mode(self) -> FlightMode:
        return self.commander.mode

    @property
    def failsafe(self) -> str:
        return self.commander.failsafe

    @property
    def telemetry_ok(self) -> bool:
        return self.commander.telemetry_ok

    @property
    def datalink_ok(self) -> bool:
        return self.commander.datalink_ok

    @property
    def position_ok(self) -> bool:
        """The position estimate can be flown on (always at state level; see :meth:`navigation_changed`)."""
        return self.commander.navigation_ok

    @property
    def landed(self) -> bool:
        return self._land.landed

    @property
    def at_rest(self) -> bool:
        """Landed with the motors not flying (disarmed or idling): what the estimator is told (sensor level)."""
        return self._land.landed and not self._active

    @property
    def home(self) -> Home | None:
        return self._nav.home

    @property
    def mission(self) -> Mission:
        return self._nav.mission

    @property
    def mission_current(self) -> int:
        return self._nav.mission_current

    @property
    def mission_finished(self) -> bool:
        return self._nav.mission_finished

    @property
    def last_state(self) -> VehicleState | None:
        return self._nav.last_state

    @property
    def now_us(self) -> int | None:
        s = self._nav.last_state
        return None if s is None else s.time_us

    @property
    def landed_state(self) -> LandedState:
        if self._nav.last_state is None:
            return LandedState.UNDEFINED
        if self._land.landed:
            return LandedState.ON_GROUND
        step = self._nav.current_step
        if step is not None and step.taking_off:
            return LandedState.TAKEOFF
        if step is not None and step.landing:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def trajectory_finished(self) -> bool:
        """The reference has come to rest (the current leg is flown)."""
        s = self._nav.last_state
        return s is not None and self._nav.trajectory.finished(s.time_us * 1e-6)

    def prearm_failures(self) -> list[str]:
        """Why arming would be refused now (empty: armable)."""
        failed = [f"controller {self.controller_name} failed"] if self.controller_failure else []
        if self.battery.level >= BatteryLevel.CRITICAL:  # PX4's preflight check refuses below critical
            failed.append(f"battery {self.battery.level.name.lower()} ({100.0 * self.battery.remaining:.0f} % left)")
        return failed + self.commander.prearm_failures()

    def drain_events(self) -> list[Event]:
        return self._events.drain()

    def limits(self, *, climb: float | None = None) -> Limits:
        return self._nav.limits(climb=climb)

    # --------------------------------------------------------------- control
    def control(self, measured: VehicleState) -> tuple[Reference, ControlOutput]:
        """One control step: the reference and the motor command for ``measured``.

        In order: the state is received (telemetry checks, home), checked, the
        parameters synced, the parts run (land detector, commander, geofence,
        navigator), then the mode's reference is flown.
        """
        t_us = measured.time_us
        t = t_us * 1e-6
        self._receive(measured, t)
        if not all(math.isfinite(x) for x in measured[1:]):
            out = self.last_output if (self.commander.armed and self.last_output is not None) else self._stopped(t_us)
            return self.last_reference or Reference(0.0, 0.0, 0.0, 0.0), out
        if self.params.version != self._params_version and not self._sync_params():
            return self.last_reference or Reference(0.0, 0.0, 0.0, 0.0), self._stopped(t_us)
        cmd = self.commander  # the parts, once per state (inline: the 500 Hz loop)
        self._detect_land(measured, t)
        if cmd.armed:
            cmd.auto_disarm(t_us)
        cmd.check_offboard(t)
        cmd.check_rc(t)
        if cmd.armed and not self._land.landed:
            self._check_geofence(measured, t)
        if cmd.armed:
            then = self._nav.run(t)
            if then is not None:
                cmd.enter(then, t)
        ref, out = self._fly(measured, t, t_us)
        self.last_output = out
        self.last_reference = ref
        return ref, out

    def _receive(self, measured: VehicleState, t: float) -> None:
        """A state arrived: the telemetry-loss failsafes, home at the first state (or once navigation is valid)."""
        cmd, nav, land = self.commander, self._nav, self._land
        prev = nav.last_state
        if prev is not None and cmd.armed and not land.landed:
            gap = (measured.time_us - prev.time_us) * 1e-6
            if gap > self.params["DSC_TEL_LOSS_T"]:
                cmd.failsafe_to(FlightMode.LAND, f"state telemetry lost for {gap:.2f} s", t)
        if prev is None:
            nav.rest_at(t, measured)
            nav.set_home(Home(measured.north_m, measured.east_m, measured.down_m, measured.yaw_rad))
            land.first_state(measured)
        if not cmd.telemetry_ok and prev is not None and cmd.armed and not land.landed:
            cmd.failsafe_to(FlightMode.LAND, "state telemetry lost", t)
        cmd.telemetry_ok = True
        nav.observe(measured)
        if self._rehome:
            self._rehome = False
            if not cmd.armed and land.landed:
                nav.set_home(Home(measured.north_m, measured.east_m, measured.down_m, measured.yaw_rad))

    def _sync_params(self) -> bool:
        """The parameters changed: hand the controller its gains and model; False when it refused (and is stopped)."""
        self._params_version = self.params.version
        try:
            contained(self.controller_name, "set_gains(gains)", self.controller.set_gains, self.params.gains)
            contained(self.controller_name, "set_model(model)", self.controller.set_model, self.params.nominal)
        except ControllerCallError as exc:  # e.g. a station's PARAM_SET: the controller stops, not the process
            self.controller_failed(str(exc))
            return False
        return True

    def _fly(self, measured: VehicleState, t: float, t_us: int) -> tuple[Reference, ControlOutput]:
        """The mode's reference and its motor command: stopped disarmed, else offboard, sticks or the navigator's."""
        cmd = self.commander
        if cmd.mode is not FlightMode.OFFBOARD:
            self._warned_offboard = False
        if not cmd.armed:
            self._active = False
            return Reference(measured.north_m, measured.east_m, measured.down_m, measured.yaw_rad), self._stopped(t_us)
        if cmd.mode is FlightMode.OFFBOARD:
            return self._fly_offboard(measured, t_us)
        if cmd.stick_mode() is not None:
            return self._fly_sticks(measured, t, t_us)
        nav, land = self._nav, self._land  # the navigator's (Hold, Takeoff, Land, Return, Mission)
        ref = nav.reference(t)
        step = nav.current_step
        wants_air = step is not None and step.airborne
        if land.landed and not wants_air:  # rest on the ground unless it flies
            nav.rest_at(t, measured)
            ref = nav.reference(t)
        touching = land.maybe_landed and step is not None and step.landing  # PX4: thrust cut on ground contact
        out = self._fly_or_idle(measured, ref, wants_air, t_us, touching)
        return ref._replace(yaw_rad=measured.yaw_rad + wrap_pi(ref.yaw_rad - measured.yaw_rad)), out

    def _fly_offboard(self, measured: VehicleState, t_us: int) -> tuple[Reference, ControlOutput]:
        if self._reference_order > 2 and not self._warned_offboard:
            self._warned_offboard = True
            self._events.say(
                Severity.WARNING,
                f"Offboard setpoints carry no jerk or snap: {self.controller_name} flies with them 0",
            )
        ob, land = self._offboard, self._land
        ref = ob.reference(measured, t_us, land.landed, land.ground_down_m)
        return ref, self._fly_or_idle(measured, ref, ob.wants_air(land.landed, land.ground_down_m), t_us)

    def _detect_land(self, s: VehicleState, t: float) -> None:
        m = self.params.nominal
        out = self.last_output
        thrust = out.u1_n if (out is not None and self.commander.armed) else 0.0
        cmd = self.commander
        change = self._land.update(s, thrust, m.mass_kg * m.g_m_s2, cmd.armed and self._active, cmd.navigation_ok)
        if change is Transition.TAKEOFF:
            self._events.say(Severity.INFO, "Takeoff detected")
        elif change is Transition.LANDING:
            self._nav.rest_at(t, s)
            self._events.say(Severity.INFO, "Landing detected")

    def _fly_sticks(self, measured: VehicleState, t: float, t_us: int) -> tuple[Reference, ControlOutput]:
        """A stick mode (autopilot/vehicle/manual.py): the sticks' reference, flown or idled on the ground."""
        mode = self.commander.stick_mode()
        assert mode is not None
        man, land = self._manual, self._land
        if not man.active:
            man.begin(self._nav.trajectory, t)
        sc = self.commander.scaling()
        wants_air = man.wants_air(land.landed, sc)
        ref = man.reference(measured, t_us, mode, sc, self.params.nominal.g_m_s2, land.landed and not wants_air)
        return ref, self._fly_or_idle(measured, ref, wants_air, t_us)

    def _check_geofence(self, s: VehicleState, t: float) -> None:
        p = self.params
        breach = self._nav.geofence.update(
            s.north_m, s.east_m, s.down_m, self._nav.home, p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"]
        )
        if breach is not None:
            self.commander.geofence_breached(breach, t)

    def _fly_or_idle(
        self, measured: VehicleState, ref: Reference, wants_air: bool, t_us: int, touching: bool = False
    ) -> ControlOutput:
        if (self._land.landed or touching) and not wants_air:
            self._active = False
            return self._idle(t_us)
        if not self._active:
            if not self._reset_controller():
                return self._stopped(t_us)
            self._active = True
        ref = ref._replace(yaw_rad=measured.yaw_rad + wrap_pi(ref.yaw_rad - measured.yaw_rad))
        try:
            return self._step(measured, ref)
        except ControllerStepError as exc:
            self.controller_failed(str(exc))
            return self._stopped(t_us)

    def _reset_controller(self) -> bool:
        """``controller.reset()``, contained: one that raises is stopped (False), as a failed step is."""
        try:
            contained(self.controller_name, "reset()", self.controller.reset)
        except ControllerCallError as exc:
            self.controller_failed(str(exc))
            return False
        return True

    def _navigator_reset(self) -> None:
        self._reset_controller()

    # --------------------------------------------------------------- a controller that fails
    def controller_failed(self, reason: str) -> None:
        """Stop a controller that failed (``reason`` names it): flight termination, arming refused from now on."""
        if not self.controller_failure:
            self.controller_failure = reason
            self._events.say(Severity.CRITICAL, f"Controller failed: {reason}; flight termination")
        self._active = False
        self.commander.kill()

    def controller_overrun(self, detail: str) -> None:
        """The process that owns the wall clock says the controller cannot keep up with real time."""
        self.controller_failed(f"controller {self.controller_name!r}: {detail}")

    def _stopped(self, t_us: int) -> ControlOutput:
        return ControlOutput(MotorCommand(t_us, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)

    def _idle(self, t_us: int) -> ControlOutput:
        m = self.params.nominal
        w = m.omega_min_rad_s
        u1 = 4.0 * m.k_f_n_s2 * w * w
        return ControlOutput(MotorCommand(t_us, w, w, w, w), u1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)

"""The navigator: the reference trajectory, each automatic mode's program, and the mission's progress (PX4's Navigator).

It owns the jerk-limited :class:`autopilot.trajectory.Trajectory` the cascade
tracks and the running :class:`autopilot.vehicle.steps.Program`, and turns
mission items into steps, item by item, announcing progress (current item,
item reached) on the vehicle's event queue.  It is the :class:`NavContext`
its steps see.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from autopilot.trajectory import Limits, Trajectory
from autopilot.vehicle.events import CurrentItem, EventQueue, HomeChanged, ItemReached
from autopilot.vehicle.geofence import GeofenceMonitor
from autopilot.vehicle.land_detector import LandDetector
from autopilot.vehicle.param_registry import VehicleParams
from autopilot.vehicle.steps import (
    ClimbStep,
    DescendStep,
    GoToStep,
    HoldProgram,
    HoldStep,
    LandProgram,
    MissionProgram,
    Program,
    ReturnProgram,
    SetSpeedStep,
    Step,
    TakeoffProgram,
    TakeoffStep,
    WaitStep,
)
from autopilot.vehicle.types import NAN, finite
from dscquad.mission_items import (
    ChangeSpeed,
    Delay,
    Land,
    LoiterTime,
    Mission,
    MissionItem,
    ReturnToLaunch,
    SpeedKind,
    Takeoff,
    Waypoint,
)
from dscquad.types import Reference, VehicleState
from dscquad.vehicle_types import FlightMode, Home, Severity

#: The program each mode runs when nothing more specific was asked for.
DEFAULT_PROGRAM: dict[FlightMode, type[Program]] = {
    FlightMode.HOLD: HoldProgram,
    FlightMode.POSITION: HoldProgram,
    FlightMode.ALTITUDE: HoldProgram,
    FlightMode.STABILIZED: HoldProgram,
    FlightMode.TAKEOFF: TakeoffProgram,
    FlightMode.LAND: LandProgram,
    FlightMode.RETURN: ReturnProgram,
    FlightMode.MISSION: MissionProgram,
}


class Navigator:
    def __init__(
        self,
        params: VehicleParams,
        land: LandDetector,
        events: EventQueue,
        reset_controller: Callable[[], None],
    ) -> None:
        self.params = params
        self._land = land
        self._events = events
        self._reset_controller = reset_controller
        self._trajectory = Trajectory(0.0, (0.0, 0.0, 0.0), 0.0)
        self.last_state: VehicleState | None = None
        self.program: Program | None = None
        self.then: FlightMode | None = None
        """The mode to switch to when the program is done (None: stay)."""
        self.mission = Mission()
        self.mission_current = 0
        self.mission_finished = False
        self._mission_steps_item = -1
        self._speed_h: float | None = None
        self._speed_up: float | None = None
        self._speed_dn: float | None = None
        self.home: Home | None = None
        """Where Return flies back to (set when arming on the ground, or by DO_SET_HOME)."""
        self.geofence = GeofenceMonitor()
        """The uploaded fence and rally points (docs/geofence.md); Return goes to the closest safe point."""

    # ------------------------------------------------------------ NavContext
    @property
    def trajectory(self) -> Trajectory:
        return self._trajectory

    @property
    def state(self) -> VehicleState:
        assert self.last_state is not None, "steps run only once a state has arrived"
        return self.last_state

    @property
    def landed(self) -> bool:
        return self._land.landed

    def param(self, name: str) -> float:
        return self.params[name]

    def limits(self, *, climb: float | None = None) -> Limits:
        p = self.params
        return Limits(
            v_h_m_s=self._speed_h if self._speed_h is not None else p["MPC_XY_CRUISE"],
            v_up_m_s=climb if climb is not None else (self._speed_up or p["MPC_Z_V_AUTO_UP"]),
            v_down_m_s=self._speed_dn or p["MPC_Z_V_AUTO_DN"],
            a_h_m_s2=p["MPC_ACC_HOR"],
            a_up_m_s2=p["MPC_ACC_UP_MAX"],
            a_down_m_s2=p["MPC_ACC_DOWN_MAX"],
            jerk_m_s3=p["MPC_JERK_AUTO"],
            yaw_rate_rad_s=math.radians(p["MPC_YAWRAUTO_MAX"]),
            yaw_accel_rad_s2=2.0 * math.radians(p["MPC_YAWRAUTO_MAX"]),
            yaw_jerk_rad_s3=8.0 * math.radians(p["MPC_YAWRAUTO_MAX"]),
        )

    def apply_speed(self, kind: SpeedKind, speed_m_s: float) -> None:
        """A speed for the following legs (-1: no change; <= 0 otherwise: back to the parameter)."""
        if speed_m_s == -1.0:
            return
        value = speed_m_s if speed_m_s > 0.0 else None
        if kind in (SpeedKind.GROUND, SpeedKind.AIR):
            self._speed_h = value
        elif kind is SpeedKind.CLIMB:
            self._speed_up = value
        else:
            self._speed_dn = value

    def reset_controller(self) -> None:
        self._reset_controller()

    # ------------------------------------------------------------ the reference
    def observe(self, s: VehicleState) -> None:
        self.last_state = s

    def set_home(self, home: Home) -> None:
        self.home = home
        self._events.put(HomeChanged())

    def rest_at(self, t: float, s: VehicleState) -> None:
        """Put the reference at rest where the vehicle is (a hard reset)."""
        self._trajectory.reset(t, (s.north_m, s.east_m, s.down_m), s.yaw_rad)

    def reference(self, t: float) -> Reference:
        return self._trajectory.sample(t)

    @property
    def current_step(self) -> Step | None:
        if self.program is None or not self.program.started:
            return None
        return self.program.step

    # ------------------------------------------------------------ programs
    def set_program(self, mode: FlightMode, program: Program | None, then: FlightMode | None) -> None:
        """The program the mode runs (its default when None); started by :meth:`start`."""
        self.then = then
        if program is None:
            program = self._default_program(mode)
        self.program = program

    def start(self, t: float) -> None:
        if self.program is None:
            return
        self.program.start(self, t)
        if isinstance(self.program, MissionProgram):
            self._run_mission(t)

    def stop(self) -> None:
        """Disarmed: the program will start again from its first step when armed."""
        if self.program is not None:
            self.program.started = False

    def runs(self, mode: FlightMode) -> bool:
        """The running program is the mode's default one (and, in Mission, the mission is not over)."""
        kind = DEFAULT_PROGRAM.get(mode)
        return kind is not None and type(self.program) is kind and not self.mission_finished

    def run(self, t: float) -> FlightMode | None:
        """Advance the program; returns the mode to switch to when it is done and says what comes next."""
        prog = self.program
        if prog is None:
            return None
        if not prog.started:
            prog.start(self, t)
        if isinstance(prog, MissionProgram):
            self._run_mission(t)
            return None
        if prog.advance(self, t):
            then = self.then
            self.program = None
            return then
        return None

    def replan(self, t: float) -> None:
        step = self.current_step
        if step is not None:
            step.replan(self, t)

    def _default_program(self, mode: FlightMode) -> Program | None:
        if mode in (FlightMode.HOLD, FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.STABILIZED):
            return HoldProgram([HoldStep()])
        if mode is FlightMode.LAND:
            return LandProgram(self.land_steps(NAN, NAN, NAN))
        if mode is FlightMode.RETURN:
            return ReturnProgram(self._rtl_steps())
        if mode is FlightMode.TAKEOFF:
            home_d = self.home.down_m if self.home is not None else 0.0
            self.then = FlightMode.HOLD
            return TakeoffProgram([TakeoffStep(home_d - self.params["MIS_TAKEOFF_ALT"])])
        if mode is FlightMode.MISSION:
            return self.mission_program(self.mission_current)
        return None

    def land_steps(self, n: float, e: float, yaw: float) -> list[Step]:
        steps: list[Step] = []
        if finite(n) or finite(e) or finite(yaw):
            steps.append(GoToStep(n, e, NAN, yaw))
        steps.append(DescendStep())
        return steps

    def _rtl_steps(self) -> list[Step]:
        if self.landed:
            return [HoldStep()]
        h = self.home or Home(0.0, 0.0, 0.0, 0.0)
        n, e = self.return_point()
        return [
            ClimbStep(h.down_m - self.params["RTL_RETURN_ALT"]),
            GoToStep(n, e, NAN),
            DescendStep(),
        ]

    def return_point(self) -> tuple[float, float]:
        """Where Return lands: the closest of home and the rally points (PX4's RTL_TYPE 0, "closest safe point")."""
        h = self.home or Home(0.0, 0.0, 0.0, 0.0)
        s = self.last_state
        if s is None or not self.geofence.rally:
            return h.north_m, h.east_m
        candidates = [(h.north_m, h.east_m)] + [(r.north_m, r.east_m) for r in self.geofence.rally]
        return min(candidates, key=lambda p: math.hypot(p[0] - s.north_m, p[1] - s.east_m))

    # ------------------------------------------------------------ the mission
    def set_mission(self, mission: Mission) -> None:
        self.mission = mission
        self.mission_current = mission.start_index if mission.items else 0
        self.mission_finished = False
        self._events.put(CurrentItem(self.mission_current))

    def set_current(self, seq: int) -> None:
        self.mission_current = seq
        self.mission_finished = False
        self._events.put(CurrentItem(seq))

    def mission_program(self, start: int) -> MissionProgram:
        self.mission_current = max(0, min(start, max(len(self.mission.items) - 1, 0)))
        self.mission_finished = False
        self._mission_steps_item = -1
        return MissionProgram()

    def _item_steps(self, item: MissionItem) -> list[Step]:
        if isinstance(item, Waypoint):
            steps: list[Step] = [
                GoToStep(
                    item.north_m, item.east_m, item.down_m, item.yaw_rad, face=True, acc_h=item.acceptance_radius_m
                )
            ]
            if item.hold_s > 0.0:
                steps.append(WaitStep(item.hold_s))
            return steps
        if isinstance(item, Takeoff):
            if self.landed:
                steps = [TakeoffStep(item.down_m, item.yaw_rad)]
            else:
                steps = [GoToStep(NAN, NAN, item.down_m, item.yaw_rad)]
            if finite(item.north_m) or finite(item.east_m):
                steps.append(GoToStep(item.north_m, item.east_m, item.down_m, item.yaw_rad, face=True))
            return steps
        if isinstance(item, Land):
            return self.land_steps(item.north_m, item.east_m, item.yaw_rad)
        if isinstance(item, ReturnToLaunch):
            return self._rtl_steps()
        if isinstance(item, LoiterTime):
            return [GoToStep(item.north_m, item.east_m, item.down_m, item.yaw_rad), WaitStep(item.duration_s)]
        if isinstance(item, Delay):
            return [WaitStep(item.duration_s)]
        if isinstance(item, ChangeSpeed):
            return [SetSpeedStep(item)]
        raise AssertionError(f"unknown mission item {item!r}")  # pragma: no cover

    def _run_mission(self, t: float) -> None:
        prog = self.program
        assert prog is not None
        items = self.mission.items
        for _ in range(len(items) + 2):
            if self.mission_finished:
                return
            if self._mission_steps_item != self.mission_current:
                if self.mission_current >= len(items):
                    self._finish_mission(t)
                    return
                steps = self._item_steps(items[self.mission_current])
                if self.landed and self._mission_steps_item == -1:
                    item = items[self.mission_current]
                    if not isinstance(item, (Takeoff, ChangeSpeed, Land, ReturnToLaunch)):
                        steps.insert(0, TakeoffStep(self._implicit_takeoff_down()))
                self._mission_steps_item = self.mission_current
                prog.replace_steps(steps, self, t)
            if not prog.advance(self, t):
                return
            self._events.put(ItemReached(self.mission_current))
            self.mission_current += 1
            if self.mission_current < len(items):
                self._events.put(CurrentItem(self.mission_current))

    def _implicit_takeoff_down(self) -> float:
        home_d = self.home.down_m if self.home is not None else 0.0
        first = self.mission.first_altitude_down()
        target = home_d - self.params["MIS_TAKEOFF_ALT"]
        return min(target, first) if finite(first) else target

    def _finish_mission(self, t: float) -> None:
        self.mission_finished = True
        self.mission_current = max(len(self.mission.items) - 1, 0)
        self._events.say(Severity.INFO, "Mission finished, holding")
        prog = self.program
        assert prog is not None
        prog.replace_steps([HoldStep()], self, t)

"""The steps an automatic mode's program is made of, and the programs (a sequence of steps, chosen by type).

A step plans motions on the reference :class:`autopilot.trajectory.Trajectory`
and says when it is done.  It sees the vehicle only through the narrow
:class:`NavContext` (the trajectory, the last state, whether it is landed, the
parameters and speed limits), never the whole vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

from autopilot.trajectory import Limits, Trajectory
from autopilot.vehicle.types import NAN, finite
from dscquad.mission_items import ChangeSpeed, SpeedKind
from dscquad.types import VehicleState


class NavContext(Protocol):
    """What a step may see and do."""

    @property
    def trajectory(self) -> Trajectory: ...

    @property
    def state(self) -> VehicleState:
        """The last state received (steps only run once one has)."""
        ...

    @property
    def landed(self) -> bool: ...

    def param(self, name: str) -> float: ...

    def limits(self, *, climb: float | None = None) -> Limits: ...

    def apply_speed(self, kind: SpeedKind, speed_m_s: float) -> None: ...

    def reset_controller(self) -> None:
        """The controller starts afresh (a takeoff from the ground)."""


class Step:
    airborne = True
    """The step needs the vehicle in the air (on the ground it spins up and flies)."""
    landing = False
    taking_off = False

    def start(self, nav: NavContext, t: float) -> None:
        pass

    def done(self, nav: NavContext, t: float) -> bool:
        return False

    def replan(self, nav: NavContext, t: float) -> None:
        """The speed limits changed."""


class HoldStep(Step):
    airborne = False

    def start(self, nav: NavContext, t: float) -> None:
        lim = nav.limits()
        nav.trajectory.hold(t, lim)
        nav.trajectory.yaw_hold(t, lim)


class GoToStep(Step):
    """Fly to a point (NaN components: stay where the reference is) and stop there."""

    def __init__(
        self, n: float, e: float, d: float, yaw: float = NAN, *, face: bool = False, acc_h: float = NAN
    ) -> None:
        self.want = (n, e, d)
        self.yaw, self.face, self.acc_h = yaw, face, acc_h
        self.target = (n, e, d)

    def start(self, nav: NavContext, t: float) -> None:
        p, _, _ = nav.trajectory.state(t)
        w = self.want
        self.target = (
            w[0] if finite(w[0]) else p[0],
            w[1] if finite(w[1]) else p[1],
            w[2] if finite(w[2]) else p[2],
        )
        lim = nav.limits()
        traj = nav.trajectory
        traj.go_to(t, self.target, lim)
        dn, de = self.target[0] - p[0], self.target[1] - p[1]
        if finite(self.yaw):
            traj.yaw_to(t, self.yaw, lim)
        elif self.face and math.hypot(dn, de) > 1.0:
            traj.yaw_to(t, math.atan2(de, dn), lim)
        else:
            traj.yaw_hold(t, lim)

    def replan(self, nav: NavContext, t: float) -> None:
        nav.trajectory.go_to(t, self.target, nav.limits())

    def done(self, nav: NavContext, t: float) -> bool:
        if not nav.trajectory.finished(t):
            return False
        s = nav.state
        acc_h = self.acc_h if finite(self.acc_h) else nav.param("NAV_ACC_RAD")
        dh = math.hypot(s.north_m - self.target[0], s.east_m - self.target[1])
        return dh <= acc_h and abs(s.down_m - self.target[2]) <= nav.param("NAV_MC_ALT_RAD")


class TakeoffStep(Step):
    taking_off = True

    def __init__(self, down_m: float, yaw: float = NAN) -> None:
        self.down_m, self.yaw = down_m, yaw

    def start(self, nav: NavContext, t: float) -> None:
        s = nav.state
        traj = nav.trajectory
        if nav.landed:
            traj.reset(t, (s.north_m, s.east_m, s.down_m), s.yaw_rad)
            nav.reset_controller()
        p, _, _ = traj.state(t)
        lim = nav.limits(climb=nav.param("MPC_TKO_SPEED"))
        traj.go_to(t, (p[0], p[1], self.down_m), lim)
        if finite(self.yaw):
            traj.yaw_to(t, self.yaw, lim)
        else:
            traj.yaw_hold(t, lim)

    def done(self, nav: NavContext, t: float) -> bool:
        s = nav.state
        tolerance = max(nav.param("NAV_MC_ALT_RAD"), 0.3)
        return not nav.landed and nav.trajectory.finished(t) and abs(s.down_m - self.down_m) <= tolerance


class ClimbStep(Step):
    """Climb to ``down_m`` if lower than it; otherwise nothing."""

    def __init__(self, down_m: float) -> None:
        self.down_m = down_m

    def start(self, nav: NavContext, t: float) -> None:
        traj = nav.trajectory
        p, _, _ = traj.state(t)
        lim = nav.limits()
        if p[2] > self.down_m:
            traj.go_to(t, (p[0], p[1], self.down_m), lim)
        else:
            traj.hold(t, lim)
        traj.yaw_hold(t, lim)

    def done(self, nav: NavContext, t: float) -> bool:
        return nav.trajectory.finished(t)


class DescendStep(Step):
    """Sink at MPC_LAND_SPEED until the land detector says landed."""

    landing = True
    airborne = False

    def start(self, nav: NavContext, t: float) -> None:
        lim = nav.limits()
        nav.trajectory.descend(t, nav.param("MPC_LAND_SPEED"), lim)
        nav.trajectory.yaw_hold(t, lim)

    def done(self, nav: NavContext, t: float) -> bool:
        return nav.landed


class WaitStep(Step):
    airborne = False

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s
        self.t0 = 0.0

    def start(self, nav: NavContext, t: float) -> None:
        self.t0 = t
        if not nav.trajectory.finished(t):
            lim = nav.limits()
            nav.trajectory.hold(t, lim)
            nav.trajectory.yaw_hold(t, lim)

    def done(self, nav: NavContext, t: float) -> bool:
        return t - self.t0 >= self.duration_s


class SetSpeedStep(Step):
    airborne = False

    def __init__(self, item: ChangeSpeed) -> None:
        self.item = item

    def start(self, nav: NavContext, t: float) -> None:
        nav.apply_speed(self.item.kind, self.item.speed_m_s)

    def done(self, nav: NavContext, t: float) -> bool:
        return True


# ----------------------------------------------------------------------------------------------- programs
class Program:
    """A sequence of steps run one after the other; the type says which mode's program it is."""

    def __init__(self, steps: Sequence[Step] = ()) -> None:
        self.steps: list[Step] = list(steps)
        self.i = 0
        self.started = False

    @property
    def step(self) -> Step | None:
        return self.steps[self.i] if self.i < len(self.steps) else None

    def start(self, nav: NavContext, t: float) -> None:
        self.started = True
        self.i = 0
        if self.steps:
            self.steps[0].start(nav, t)

    def replace_steps(self, steps: Sequence[Step], nav: NavContext, t: float) -> None:
        """Run these steps from now on (a mission's next item)."""
        self.steps, self.i = list(steps), 0
        if self.steps:
            self.steps[0].start(nav, t)

    def advance(self, nav: NavContext, t: float) -> bool:
        """Step forward through finished steps; True when the whole program is done."""
        for _ in range(len(self.steps) + 1):
            step = self.step
            if step is None:
                return True
            if not step.done(nav, t):
                return False
            self.i += 1
            nxt = self.step
            if nxt is None:
                return True
            nxt.start(nav, t)
        return self.step is None


class HoldProgram(Program):
    """Hold and Position: brake to rest and stay."""


class TakeoffProgram(Program):
    pass


class LandProgram(Program):
    pass


class ReturnProgram(Program):
    pass


class RepositionProgram(Program):
    """DO_REPOSITION: fly to a point, then hold (in Hold mode)."""


class MissionProgram(Program):
    """Mission mode: its steps are the current item's, set by the navigator item by item."""

"""The offboard follower: streamed setpoints (SET_POSITION_TARGET_*) turned into the cascade's reference.

A setpoint's NaN fields are ignored (the type mask): a position holds or is
integrated from a velocity, yaw holds or is integrated from a yaw rate.
Setpoints older than COM_OF_LOSS_T are lost (the commander then holds).  On
leaving Offboard the follower's last reference is handed over to the
trajectory, so the next plan starts from it without a step.
"""

from __future__ import annotations

from autopilot.trajectory import Trajectory, Vec3
from autopilot.vehicle.types import finite
from dscquad.conventions import wrap_pi
from dscquad.types import Reference, VehicleState
from dscquad.vehicle_types import OffboardSetpoint


class OffboardFollower:
    def __init__(self) -> None:
        self.setpoint: OffboardSetpoint | None = None
        self.setpoint_us: int | None = None
        """The time of the state that was current when the last setpoint arrived."""
        self._p = [0.0, 0.0, 0.0]
        self._yaw = 0.0
        self._v: Vec3 = (0.0, 0.0, 0.0)
        self._a: Vec3 = (0.0, 0.0, 0.0)
        self._yaw_rate = 0.0
        self._last_us = 0

    def receive(self, sp: OffboardSetpoint, now_us: int) -> None:
        self.setpoint = sp
        self.setpoint_us = now_us

    def fresh(self, now_us: int | None, loss_s: float) -> bool:
        """A setpoint arrived within ``loss_s`` of ``now_us``."""
        if self.setpoint_us is None or now_us is None:
            return False
        return (now_us - self.setpoint_us) * 1e-6 <= loss_s

    def wants_air(self, landed: bool, ground_down_m: float) -> bool:
        """The setpoint asks to fly (in the air it always does; on the ground it must ask to climb)."""
        sp = self.setpoint
        if sp is None:
            return False
        if not landed:
            return True
        up_pos = finite(sp.down_m) and sp.down_m < ground_down_m - 0.1
        up_vel = finite(sp.v_down_m_s) and sp.v_down_m_s < -0.05
        return up_pos or up_vel

    def begin(self, traj: Trajectory, t: float) -> None:
        """Entering Offboard: start from where the trajectory's reference is."""
        p, _, _ = traj.state(t)
        self._p = list(p)
        self._yaw = traj.yaw_state(t).p
        self._last_us = round(t * 1e6)

    def reference(self, s: VehicleState, t_us: int, landed: bool, ground_down_m: float) -> Reference:
        sp = self.setpoint
        dt = max((t_us - self._last_us) * 1e-6, 0.0)
        self._last_us = t_us
        if sp is None:
            return Reference(self._p[0], self._p[1], self._p[2], self._yaw)
        if landed and not self.wants_air(landed, ground_down_m):
            self._p = [s.north_m, s.east_m, s.down_m]
            self._yaw = s.yaw_rad
        pos = (sp.north_m, sp.east_m, sp.down_m)
        vel = (sp.v_north_m_s, sp.v_east_m_s, sp.v_down_m_s)
        acc = (sp.a_north_m_s2, sp.a_east_m_s2, sp.a_down_m_s2)
        for i in range(3):
            if finite(pos[i]):
                self._p[i] = pos[i]
            elif finite(vel[i]):
                self._p[i] += vel[i] * dt
        v = (_or0(vel[0]), _or0(vel[1]), _or0(vel[2]))
        a = (_or0(acc[0]), _or0(acc[1]), _or0(acc[2]))
        if finite(sp.yaw_rad):
            self._yaw = self._yaw + wrap_pi(sp.yaw_rad - self._yaw)
        elif finite(sp.yaw_rate_rad_s):
            self._yaw += sp.yaw_rate_rad_s * dt
        rate = _or0(sp.yaw_rate_rad_s)
        self._v, self._a, self._yaw_rate = v, a, rate
        return Reference(self._p[0], self._p[1], self._p[2], self._yaw, v[0], v[1], v[2], rate, a[0], a[1], a[2], 0.0)

    def hand_over(self, traj: Trajectory, t: float) -> None:
        """Leaving Offboard: the trajectory continues from the follower's last reference."""
        p = (self._p[0], self._p[1], self._p[2])
        traj.hand_over(t, p, self._v, self._a, self._yaw, self._yaw_rate, 0.0)


def _or0(x: float) -> float:
    return x if finite(x) else 0.0

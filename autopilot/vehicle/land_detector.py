"""The land detector: whether the vehicle is on the ground, from its motion and its thrust (PX4's land_detector).

Landed is declared when the vehicle is nearly still with a thrust under 35 %
of its weight for :attr:`LandDetector.TRIGGER_S`.  Still: |v_down| < 0.3 m/s,
or the down position's low-passed rate under it (PX4's ``z_deriv``, for a
velocity estimate held off zero by its own error), and a horizontal speed under
1.5 m/s (PX4's ``LNDMC_XY_VEL_MAX``: an estimate slides at up to 0.9 m/s just
after a touchdown, docs/sensor_level.md).  Take-off when, armed and flying, it has risen
0.2 m above the ground it last stood on.

Without a valid velocity estimate (sensor level, position aiding lost: the
estimate is dead-reckoned and the accelerometer never felt the touchdown's
stop), the motion is not looked at, as PX4's land detector ignores an invalid
``v_xy``: landed is then a thrust under 35 % of the weight for
:attr:`LandDetector.DEAD_RECKONING_TRIGGER_S`, which a flying vehicle never
commands that long (it would be falling).

While the conditions hold but the trigger time has not passed (``maybe_landed``),
a landing vehicle cuts its thrust to idle, as PX4's position controller does
on ground contact and maybe-landed (``limit_thrust_during_landing``): pressing on
the ground with the attitude loop at full authority would only rock it.
"""

from __future__ import annotations

import enum
import math

from dscquad.types import VehicleState


class Transition(enum.Enum):
    TAKEOFF = "takeoff"
    LANDING = "landing"


class LandDetector:
    #: How long the landed conditions must hold, s.
    TRIGGER_S = 0.5
    #: Rise above the ground that counts as a takeoff, m.
    TAKEOFF_RISE_M = 0.2
    #: Thrust below this fraction of the weight (with the vehicle still) counts towards landed.
    LANDED_THRUST_FRACTION = 0.35
    #: Without a valid velocity estimate: how long the low thrust alone must hold (chosen, 2 x TRIGGER_S).
    DEAD_RECKONING_TRIGGER_S = 1.0
    #: |v_down| below this counts as not moving vertically, m/s.
    VERTICAL_SPEED_MAX_M_S = 0.3
    #: Horizontal speed below this counts as not moving horizontally, m/s (PX4 LNDMC_XY_VEL_MAX, default 1.5).
    HORIZONTAL_SPEED_MAX_M_S = 1.5
    #: Time constant of the low-passed rate of the down position (PX4's ``z_deriv``), s (chosen: 0.2 s spreads a
    #: fusion's position step over the trigger time without hiding a real descent, 0.6 g at idle thrust).
    DOWN_RATE_TAU_S = 0.2

    def __init__(self) -> None:
        self.landed = True
        self.ground_down_m = 0.0
        """Where the vehicle last stood (NED down, m)."""
        self.landed_since_us = 0
        self.took_off = False
        """A takeoff was detected since arming."""
        self._maybe_landed_us: int | None = None
        self._last_time_us: int | None = None
        self._last_down_m = 0.0
        self.down_rate_m_s = 0.0
        """The estimate's down position, differentiated and low-passed (PX4's ``z_deriv``), m/s."""

    @property
    def maybe_landed(self) -> bool:
        """The landed conditions hold but not yet for the trigger time (PX4's ``maybe_landed``)."""
        return not self.landed and self._maybe_landed_us is not None

    def first_state(self, s: VehicleState) -> None:
        """The first state ever received: landed if (nearly) at rest there."""
        self.ground_down_m = s.down_m
        self.landed = math.sqrt(s.v_north_m_s**2 + s.v_east_m_s**2 + s.v_down_m_s**2) < 0.2

    def armed(self, s: VehicleState) -> None:
        """The vehicle was armed at state ``s``."""
        self.took_off = False
        self.landed_since_us = s.time_us
        if self.landed:
            self.ground_down_m = s.down_m

    def update(
        self, s: VehicleState, thrust_n: float, weight_n: float, flying: bool, velocity_valid: bool = True
    ) -> Transition | None:
        """One state; ``flying``: armed with the controller active.  Returns a transition when one happens."""
        t_us, down_m, last_us = s.time_us, s.down_m, self._last_time_us
        if last_us is not None and t_us > last_us:  # the down rate, low-passed (plain floats: 500 Hz)
            dt = (t_us - last_us) * 1e-6
            k = dt / self.DOWN_RATE_TAU_S
            self.down_rate_m_s += ((down_m - self._last_down_m) / dt - self.down_rate_m_s) * (k if k < 1.0 else 1.0)
        self._last_time_us, self._last_down_m = t_us, down_m
        if self.landed:
            self._maybe_landed_us = None
            if flying and self.ground_down_m - s.down_m > self.TAKEOFF_RISE_M:
                self.landed = False
                self.took_off = True
                return Transition.TAKEOFF
            return None
        if thrust_n >= self.LANDED_THRUST_FRACTION * weight_n or (velocity_valid and not self._still(s)):
            self._maybe_landed_us = None
            return None
        trigger_s = self.TRIGGER_S if velocity_valid else self.DEAD_RECKONING_TRIGGER_S
        if self._maybe_landed_us is None:
            self._maybe_landed_us = s.time_us
            return None
        if (s.time_us - self._maybe_landed_us) * 1e-6 < trigger_s:
            return None
        self.landed = True
        self._maybe_landed_us = None
        self.landed_since_us = s.time_us
        self.ground_down_m = s.down_m
        return Transition.LANDING

    def _still(self, s: VehicleState) -> bool:
        """Not moving: horizontally by the velocity, vertically by the velocity or by the position's rate.

        PX4's ``_get_ground_contact_state``: the down position's derivative (``z_deriv``) "is less affected by
        biased velocity measurements": a velocity estimate held away from zero by its own error while the position
        stays put (an estimate run off on the ground, the corrections pulling its position back) still lands.
        """
        if math.hypot(s.v_north_m_s, s.v_east_m_s) >= self.HORIZONTAL_SPEED_MAX_M_S:
            return False
        limit = self.VERTICAL_SPEED_MAX_M_S
        return abs(s.v_down_m_s) < limit or abs(self.down_rate_m_s) < limit

"""Script a flight against a running vehicle, synchronously, with timeouts and clear errors.

::

    from missions.api import Drone, Waypoint

    with Drone.connect("udpin:127.0.0.1:14550") as drone:
        drone.wait_ready()
        drone.arm()
        drone.takeoff(3.0)
        drone.goto(5.0, 0.0, 3.0)
        drone.run_mission([Waypoint(5, 5, -3), Waypoint(0, 5, -3)])
        drone.land()

Positions are local NED metres from the vehicle's origin (:mod:`dscquad.conventions`);
altitudes are metres above home.  Every call that waits has a ``timeout_s`` and
raises a :class:`DroneError` subclass: :class:`ConnectTimeout`,
:class:`CommandRejected` (with the vehicle's STATUSTEXT reason),
:class:`ParamRejected`, :class:`MissionRejected` or :class:`FlightTimeout`.
:meth:`Drone.telemetry` gives :class:`Telemetry` snapshots whose ``mode`` is a
:class:`FlightMode` and ``landed_state`` a :class:`LandedState`.  Built on
:class:`mavlink_bridge.vehicle_client.VehicleClient`: no MAVLink here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

from dscquad.geo import GeoOrigin
from dscquad.mission_items import (
    ChangeSpeed,
    Delay,
    Land,
    LoiterTime,
    MissionItem,
    ReturnToLaunch,
    SpeedKind,
    Takeoff,
    Waypoint,
)
from dscquad.types import PositionNedYaw, Reference
from dscquad.vehicle_types import CommandResult, FlightMode, Home, LandedState, Result
from mavlink_bridge.vehicle_client import ClientError, ClientTimeout, ParamRefused, Telemetry, VehicleClient

__all__ = [
    "ChangeSpeed",
    "CommandRejected",
    "ConnectTimeout",
    "Delay",
    "Drone",
    "DroneError",
    "FlightMode",
    "FlightTimeout",
    "Land",
    "LandedState",
    "LoiterTime",
    "MissionItem",
    "MissionRejected",
    "ParamRejected",
    "ReturnToLaunch",
    "SpeedKind",
    "Takeoff",
    "Telemetry",
    "Waypoint",
]


class DroneError(RuntimeError):
    """Base of every error this API raises."""


class ConnectTimeout(DroneError, TimeoutError):
    """No vehicle answered, or it never became ready, in time."""


class CommandRejected(DroneError):
    """The vehicle refused a command; ``result`` is how, ``reason`` what it said."""

    def __init__(self, what: str, result: Result, reason: str = "") -> None:
        super().__init__(f"{what}: {result.value}" + (f" ({reason})" if reason else ""))
        self.result = result
        self.reason = reason


class ParamRejected(DroneError):
    """A parameter set was refused; the value is unchanged."""


class MissionRejected(DroneError):
    """The vehicle refused a mission upload."""


class FlightTimeout(DroneError, TimeoutError):
    """The vehicle did not get where it was asked to in time."""


def _on_ground(t: Telemetry) -> bool:
    return t.landed_state is LandedState.ON_GROUND and not t.armed


class Drone:
    """A connection to one vehicle."""

    def __init__(self, client: VehicleClient) -> None:
        self.client = client
        self.origin: GeoOrigin | None = None
        self.home: Home | None = None

    # -- connection ------------------------------------------------------------
    @classmethod
    def connect(
        cls,
        address: str = "udpin:127.0.0.1:14550",
        *,
        timeout_s: float = 10.0,
        signing_key: bytes | None = None,
        sysid: int | None = None,
    ) -> Drone:
        """Listen on ``address`` until the vehicle's HEARTBEAT arrives.

        The vehicle is system ``sysid``, or the first autopilot heard (signed, with ``signing_key``); its address
        is pinned then, and nothing from another system or address is taken or commanded
        (docs/reliability.md, "Client signing").
        """
        try:
            client = VehicleClient.open(address, signing_key=signing_key, target_system=sysid)
        except (OSError, ValueError) as exc:
            raise DroneError(f"cannot open {address}: {exc}") from None
        try:
            client.wait_heartbeat(timeout_s)
        except ClientTimeout:
            client.close()
            raise ConnectTimeout(f"no vehicle heartbeat on {address} within {timeout_s:g} s") from None
        return cls(client)

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> Drone:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_ready(self, timeout_s: float = 15.0) -> None:
        """Until the vehicle's telemetry (position, attitude, landed state), origin and home have arrived and it
        passes its pre-arm checks; :meth:`telemetry` has a snapshot from then on."""
        deadline = time.monotonic() + timeout_s

        def left() -> float:
            return max(deadline - time.monotonic(), 0.1)

        try:
            self.client.wait_telemetry(timeout_s)
            self._origin(left())
            self._home(left())
            self.client.wait_armable(left())
        except ClientError as exc:
            raise ConnectTimeout(f"vehicle not ready within {timeout_s:g} s: {exc}") from None

    def _origin(self, timeout_s: float) -> GeoOrigin:
        if self.origin is None:
            self.origin = self.client.origin(timeout_s)
        return self.origin

    def _home(self, timeout_s: float = 5.0) -> Home:
        self.home = self.client.home(timeout_s)
        return self.home

    # -- telemetry -------------------------------------------------------------
    def telemetry(self) -> Telemetry:
        t = self.client.telemetry()
        if t is None:
            raise DroneError("no telemetry yet (call wait_ready first)")
        return t

    # -- commands --------------------------------------------------------------
    def _check(self, what: str, call: Callable[[], CommandResult]) -> None:
        try:
            reply = call()
        except ClientError as exc:
            raise DroneError(f"{what}: {exc}") from None
        if not reply.ok:
            raise CommandRejected(what, reply.result, reply.reason)

    def _wait_until(self, what: str, pred: Callable[[Telemetry], bool], timeout_s: float) -> Telemetry:
        deadline = time.monotonic() + timeout_s
        while True:
            t = self.client.telemetry()
            if t is not None and pred(t):
                return t
            if time.monotonic() >= deadline:
                raise FlightTimeout(f"{what}: not done within {timeout_s:g} s (last: {t})")
            time.sleep(0.05)

    def arm(self, timeout_s: float = 5.0) -> None:
        self._check("arm", self.client.arm)
        self._wait_until("arm", lambda t: t.armed, timeout_s)

    def disarm(self, timeout_s: float = 5.0) -> None:
        self._check("disarm", self.client.disarm)
        self._wait_until("disarm", lambda t: not t.armed, timeout_s)

    def takeoff(self, altitude_m: float | None = None, *, wait: bool = True, timeout_s: float = 30.0) -> None:
        """Take off to ``altitude_m`` above home (None: the vehicle's MIS_TAKEOFF_ALT)."""
        if altitude_m is None:
            amsl = math.nan
            target = self.get_param("MIS_TAKEOFF_ALT")
        else:
            origin = self._origin(5.0)
            home = self._home()
            amsl = origin.alt_amsl_m - home.down_m + altitude_m
            target = altitude_m
        self._check("takeoff", lambda: self.client.takeoff(amsl))
        if wait:
            self._wait_until(
                "takeoff", lambda t: t.mode is FlightMode.HOLD and abs(t.altitude_m - target) < 0.3, timeout_s
            )

    def hold(self) -> None:
        self._check("hold", lambda: self.client.set_mode(FlightMode.HOLD))

    def goto(
        self,
        north_m: float,
        east_m: float,
        altitude_m: float,
        *,
        yaw_deg: float | None = None,
        speed_m_s: float | None = None,
        wait: bool = True,
        tolerance_m: float = 0.3,
        timeout_s: float = 60.0,
    ) -> None:
        """Fly to a local point (DO_REPOSITION) and hold there."""
        origin = self._origin(5.0)
        home = self._home()
        lat, lon = origin.to_global(north_m, east_m)
        amsl = origin.alt_amsl_m - home.down_m + altitude_m
        yaw = math.radians(yaw_deg) if yaw_deg is not None else math.nan
        speed = speed_m_s if speed_m_s is not None else -1.0
        self._check("goto", lambda: self.client.reposition(lat, lon, amsl, yaw, speed))
        if wait:
            target = (north_m, east_m, home.down_m - altitude_m)
            self._wait_until(
                "goto",
                lambda t: (
                    math.dist((t.north_m, t.east_m, t.down_m), target) < tolerance_m
                    and math.hypot(t.v_north_m_s, t.v_east_m_s) < 0.2
                ),
                timeout_s,
            )

    def land(self, *, wait: bool = True, timeout_s: float = 60.0) -> None:
        """Land here; with ``wait``, until on the ground and disarmed (the vehicle disarms by itself)."""
        self._check("land", self.client.land)
        if wait:
            self._wait_until("land", _on_ground, timeout_s)

    def wait_landed(self, timeout_s: float = 60.0) -> Telemetry:
        """Until the vehicle is on the ground and has disarmed itself."""
        return self._wait_until("landing", _on_ground, timeout_s)

    def return_to_launch(self, *, wait: bool = True, timeout_s: float = 120.0) -> None:
        self._check("return to launch", self.client.return_to_launch)
        if wait:
            self._wait_until("return", _on_ground, timeout_s)

    # -- missions --------------------------------------------------------------
    def upload_mission(self, items: Sequence[MissionItem], timeout_s: float = 5.0) -> None:
        origin = self._origin(timeout_s)
        home = self._home(timeout_s)
        try:
            up = self.client.upload_mission(items, origin, home, timeout_s)
        except ClientError as exc:
            raise MissionRejected(f"mission upload: {exc}") from None
        if not up.accepted:
            raise MissionRejected(f"mission upload refused ({up.result})" + (f": {up.reason}" if up.reason else ""))

    def run_mission(self, items: Sequence[MissionItem] | None = None, *, timeout_s: float = 180.0) -> None:
        """Upload ``items`` (if given), start the mission and wait until its last item is reached."""
        if items is not None:
            self.upload_mission(items)
        try:
            count = self.client.mission_count() if items is None else len(items)
        except ClientError as exc:
            raise MissionRejected(f"mission download: {exc}") from None
        if count == 0:
            raise MissionRejected("no mission on the vehicle")
        mark = self.client.mark()
        self._check("start mission", lambda: self.client.set_mode(FlightMode.MISSION))
        try:
            self.client.wait_item_reached(count - 1, mark, timeout_s)
        except ClientTimeout:
            raise FlightTimeout(f"mission: item {count - 1} not reached within {timeout_s:g} s") from None

    # -- offboard --------------------------------------------------------------
    def follow_trajectory(
        self,
        trajectory: Callable[[float], Reference | PositionNedYaw],
        duration_s: float,
        *,
        rate_hz: float = 20.0,
    ) -> None:
        """Stream offboard setpoints ``trajectory(t)`` for ``duration_s`` seconds, then hold.

        ``trajectory`` returns a :class:`~dscquad.types.Reference` (position,
        velocity, acceleration and yaw are all sent: the cascade tracks them) or
        a :class:`~dscquad.types.PositionNedYaw`.  Setpoints start streaming
        before the switch to Offboard, as PX4 requires.
        """
        if not (duration_s > 0 and rate_hz > 0):
            raise ValueError("duration_s and rate_hz must be positive")
        period = 1.0 / rate_hz

        def send(t: float) -> None:
            sp = trajectory(t)
            ms = int(t * 1000)
            if isinstance(sp, Reference):
                self.client.send_setpoint(
                    ms, (sp.north_m, sp.east_m, sp.down_m), (sp.v_north_m_s, sp.v_east_m_s, sp.v_down_m_s),
                    (sp.a_north_m_s2, sp.a_east_m_s2, sp.a_down_m_s2), sp.yaw_rad, sp.yaw_rate_rad_s,
                )  # fmt: skip
            else:
                self.client.send_setpoint(ms, (sp.north_m, sp.east_m, sp.down_m), yaw_rad=math.radians(sp.yaw_deg))

        for _ in range(5):
            send(0.0)
            time.sleep(period)
        self._check("offboard", lambda: self.client.set_mode(FlightMode.OFFBOARD))
        t0 = time.monotonic()
        while True:
            t = time.monotonic() - t0
            if t >= duration_s:
                break
            send(t)
            time.sleep(max(period - ((time.monotonic() - t0) - t), 0.0))
        self.hold()

    # -- parameters ------------------------------------------------------------
    def get_param(self, name: str, timeout_s: float = 5.0) -> float:
        """The value; :class:`DroneError` at once when the vehicle answers PARAM_ERROR (naming the error)."""
        try:
            return self.client.get_param(name, timeout_s)
        except ParamRefused as exc:
            raise DroneError(f"parameter {name}: {exc.error}") from None
        except ClientTimeout:
            raise DroneError(f"parameter {name}: no answer (does it exist?)") from None

    def set_param(self, name: str, value: float, timeout_s: float = 5.0) -> None:
        """Set it; :class:`ParamRejected` at once when the vehicle answers PARAM_ERROR, with its reason."""
        try:
            got, reason = self.client.set_param(name, value, timeout_s)
        except ParamRefused as exc:
            if exc.error.startswith("DOES_NOT_EXIST"):
                raise DroneError(f"parameter {name}: {exc.error}") from None
            raise ParamRejected(f"{name} = {value:g} refused: {exc.error}") from None
        except ClientTimeout:
            raise DroneError(f"parameter {name}: no answer (does it exist?)") from None
        if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-9):
            raise ParamRejected(f"{name} = {value:g} refused, still {got:g}" + (f": {reason}" if reason else ""))

"""A vehicle's telemetry and commands in dscquad's own value types (what :mod:`missions.api` is built on).

:class:`VehicleClient` turns the MAVLink of :class:`mavlink_bridge.client.VehicleLink`
into :class:`Telemetry` snapshots (modes as :class:`~dscquad.vehicle_types.FlightMode`,
landed states as :class:`~dscquad.vehicle_types.LandedState`), command replies as
:class:`~dscquad.vehicle_types.CommandResult` (with the vehicle's STATUSTEXT reason),
mission items from :mod:`dscquad.mission_items`, geodetic origins and homes.
Nothing above this module needs a MAVLink constant.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from dscquad.geo import GeoOrigin
from dscquad.mission_items import MissionItem
from dscquad.vehicle_types import CommandResult, FlightMode, Home, LandedState, Result
from mavlink_bridge import mavlink
from mavlink_bridge.client import RETRY_S, ClientError, ClientTimeout, ParamRefused, VehicleLink
from mavlink_bridge.mission_codec import encode
from mavlink_bridge.px4 import ModeError, custom_mode, decode_custom_mode, mode_from_px4

M = mavlink

_RESULTS = {
    M.MAV_RESULT_ACCEPTED: Result.ACCEPTED,
    M.MAV_RESULT_TEMPORARILY_REJECTED: Result.TEMPORARILY_REJECTED,
    M.MAV_RESULT_DENIED: Result.DENIED,
    M.MAV_RESULT_UNSUPPORTED: Result.UNSUPPORTED,
    M.MAV_RESULT_FAILED: Result.FAILED,
}
#: What a :class:`Telemetry` snapshot is built from (SYS_STATUS only for ``armable``: it is waited for apart).
TELEMETRY_MESSAGES = ("HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE", "EXTENDED_SYS_STATE")
#: How long a refusal's STATUSTEXT may trail its COMMAND_ACK or PARAM_ERROR, s: a bound, not a sleep (the wait
#: ends at the first STATUSTEXT); a fixed 0.1 s sleep lost the reason when the reader thread ran late.
REASON_WAIT_S = 1.0


@dataclass(frozen=True)
class Telemetry:
    """One snapshot of what the vehicle reports (local NED from its origin; altitude above home)."""

    time_s: float
    north_m: float
    east_m: float
    down_m: float
    altitude_m: float
    """Above home."""
    latitude_deg: float
    longitude_deg: float
    v_north_m_s: float
    v_east_m_s: float
    v_down_m_s: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    armed: bool
    mode: FlightMode | None
    """None: a mode this client does not know."""
    landed_state: LandedState
    armable: bool


@dataclass(frozen=True)
class MissionUpload:
    """How a mission upload ended."""

    accepted: bool
    result: str
    """The MAV_MISSION_RESULT's name (``"MAV_MISSION_ACCEPTED"``...)."""
    reason: str = ""


class VehicleClient:
    """Telemetry, commands, missions, offboard setpoints and parameters of one vehicle."""

    def __init__(self, link: VehicleLink) -> None:
        self.link = link

    @classmethod
    def open(cls, address: str, *, signing_key: bytes | None = None, target_system: int | None = None) -> VehicleClient:
        """Listen on ``address`` (``udpin:127.0.0.1:PORT``); raises ValueError or OSError if it cannot.

        ``target_system``: the vehicle's system id (None: the first autopilot HEARTBEAT's)."""
        return cls(VehicleLink(address, signing_key=signing_key, target_system=target_system))

    def close(self) -> None:
        self.link.close()

    # -- waiting for the vehicle -------------------------------------------------------
    def wait_heartbeat(self, timeout_s: float) -> None:
        """Until an autopilot's HEARTBEAT arrives (ClientTimeout otherwise)."""
        self.link.wait("HEARTBEAT", timeout_s, lambda m: m.autopilot != M.MAV_AUTOPILOT_INVALID, fresh=False)

    def wait_telemetry(self, timeout_s: float) -> None:
        """Until every message a :meth:`telemetry` snapshot is built from has arrived once (ClientTimeout names
        the first one missing).  The vehicle's streams run at their own rates and phases, so one position
        message says nothing of the others: the first GLOBAL_POSITION_INT can come 50 ms before the first
        ATTITUDE."""
        deadline = time.monotonic() + timeout_s
        for name in TELEMETRY_MESSAGES:
            self.link.wait(name, max(deadline - time.monotonic(), 0.0), fresh=False)

    def wait_armable(self, timeout_s: float) -> None:
        """Until SYS_STATUS says the pre-arm checks pass."""
        self.link.wait(
            "SYS_STATUS",
            timeout_s,
            lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK,
            fresh=False,
        )

    def origin(self, timeout_s: float) -> GeoOrigin:
        """The vehicle's local origin (GPS_GLOBAL_ORIGIN, requested if not yet heard)."""
        msg = self._requested("GPS_GLOBAL_ORIGIN", M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, "request origin", timeout_s)
        return GeoOrigin(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)

    def home(self, timeout_s: float) -> Home:
        """The vehicle's home (HOME_POSITION, requested if not yet heard), in its local NED frame."""
        msg = self._requested("HOME_POSITION", M.MAVLINK_MSG_ID_HOME_POSITION, "request home", timeout_s)
        return Home(msg.x, msg.y, msg.z, 0.0)

    def _requested(self, name: str, msg_id: int, what: str, timeout_s: float) -> Any:
        """The latest ``name``, or REQUEST_MESSAGE for it until it comes (the request or the reply may be lost)."""
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.link.latest(name)
            if msg is not None:
                return msg
            mark = self.link.mark()
            reply = self._command(M.MAV_CMD_REQUEST_MESSAGE, [msg_id], max(deadline - time.monotonic(), 0.5))
            if not reply.ok:
                raise ClientError(f"{what}: {reply.result.value}" + (f" ({reply.reason})" if reply.reason else ""))
            try:
                return self.link.wait_after(name, max(min(RETRY_S, deadline - time.monotonic()), 0.0), mark)[1]
            except ClientTimeout:
                if time.monotonic() >= deadline:
                    raise ClientTimeout(f"no {name} within {timeout_s:g} s") from None

    # -- telemetry ---------------------------------------------------------------------
    def telemetry(self) -> Telemetry | None:
        """The latest snapshot, or None before the first position and attitude have arrived (see
        :meth:`wait_telemetry`)."""
        latest = self.link.latest
        hb, lp, gp, att = (
            latest("HEARTBEAT"),
            latest("LOCAL_POSITION_NED"),
            latest("GLOBAL_POSITION_INT"),
            latest("ATTITUDE"),
        )
        if hb is None or lp is None or gp is None or att is None:
            return None
        ext, st = latest("EXTENDED_SYS_STATE"), latest("SYS_STATUS")
        return Telemetry(
            time_s=lp.time_boot_ms * 1e-3,
            north_m=lp.x,
            east_m=lp.y,
            down_m=lp.z,
            altitude_m=gp.relative_alt * 1e-3,
            latitude_deg=gp.lat * 1e-7,
            longitude_deg=gp.lon * 1e-7,
            v_north_m_s=lp.vx,
            v_east_m_s=lp.vy,
            v_down_m_s=lp.vz,
            roll_deg=math.degrees(att.roll),
            pitch_deg=math.degrees(att.pitch),
            yaw_deg=math.degrees(att.yaw),
            armed=bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
            mode=_mode(hb),
            landed_state=_landed(ext),
            armable=bool(st is not None and st.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK),
        )

    # -- commands ----------------------------------------------------------------------
    def _command(self, command: int, params: Sequence[float] = (), timeout_s: float = 5.0) -> CommandResult:
        mark = self.link.text_mark()
        result = self.link.command(command, params, timeout_s=timeout_s)
        return self._reply(result, mark)

    def _reply(self, mav_result: int, mark: int) -> CommandResult:
        result = _RESULTS.get(mav_result, Result.FAILED)
        if result in (Result.ACCEPTED, Result.UNSUPPORTED):  # an unsupported command has no reason to give
            return CommandResult(result)
        texts = self.link.texts_after(mark, REASON_WAIT_S)  # the reason follows the COMMAND_ACK
        return CommandResult(result, texts[-1] if texts else "")

    def arm(self) -> CommandResult:
        return self._command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1])

    def disarm(self) -> CommandResult:
        return self._command(M.MAV_CMD_COMPONENT_ARM_DISARM, [0])

    def takeoff(self, altitude_amsl_m: float) -> CommandResult:
        """NAV_TAKEOFF to an altitude AMSL (NaN: the vehicle's default takeoff altitude)."""
        nan = math.nan
        return self._command(M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, nan, nan, nan, altitude_amsl_m])

    def land(self) -> CommandResult:
        nan = math.nan
        return self._command(M.MAV_CMD_NAV_LAND, [0, 0, 0, nan, nan, nan, nan])

    def return_to_launch(self) -> CommandResult:
        return self._command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def set_mode(self, mode: FlightMode) -> CommandResult:
        main, sub = decode_custom_mode(custom_mode(mode))
        return self._command(M.MAV_CMD_DO_SET_MODE, [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub])

    def reposition(
        self, lat_deg: float, lon_deg: float, altitude_amsl_m: float, yaw_rad: float, speed_m_s: float
    ) -> CommandResult:
        """DO_REPOSITION there (switching to Hold), at ``speed_m_s`` (-1: unchanged); yaw NaN: unchanged."""
        mark = self.link.text_mark()
        result = self.link.command_int(
            M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT,
            [speed_m_s, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, yaw_rad],
            round(lat_deg * 1e7), round(lon_deg * 1e7), altitude_amsl_m,
        )  # fmt: skip
        return self._reply(result, mark)

    # -- missions ----------------------------------------------------------------------
    def upload_mission(
        self, items: Sequence[MissionItem], origin: GeoOrigin, home: Home, timeout_s: float
    ) -> MissionUpload:
        raw = [encode(i, item, origin, home) for i, item in enumerate(items)]
        mark = self.link.text_mark()
        code = self.link.upload_mission(raw, timeout_s)
        name = _mission_result_name(code)
        if code == M.MAV_MISSION_ACCEPTED:
            return MissionUpload(True, name)
        texts = self.link.texts_after(mark, REASON_WAIT_S)
        return MissionUpload(False, name, texts[-1] if texts else "")

    def mission_count(self, timeout_s: float = 5.0) -> int:
        return len(self.link.download_mission(timeout_s))

    def mark(self) -> int:
        """Where the message history stands now (for :meth:`wait_item_reached`)."""
        return self.link.mark()

    def wait_item_reached(self, seq: int, since: int, timeout_s: float) -> None:
        """Until MISSION_ITEM_REACHED for ``seq`` arrives after ``since`` (from :meth:`mark`).

        If every copy of it was lost (the vehicle repeats it), MISSION_CURRENT tells the same: once it has
        said the mission is active, a MISSION_CURRENT saying it is complete with ``seq`` as its last item
        (``total == seq + 1``) counts as reached.
        """
        deadline = time.monotonic() + timeout_s
        active = False

        def done(m: Any) -> bool:
            nonlocal active
            if m.get_type() == "MISSION_ITEM_REACHED":
                return bool(m.seq == seq)
            state = getattr(m, "mission_state", M.MISSION_STATE_UNKNOWN)
            if state == M.MISSION_STATE_ACTIVE:
                active = True
            return active and state == M.MISSION_STATE_COMPLETE and getattr(m, "total", 0) == seq + 1

        mark = since
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ClientTimeout(f"item {seq} not reached within {timeout_s:g} s")
            n, msg = self.link.wait_after(["MISSION_ITEM_REACHED", "MISSION_CURRENT"], left, mark)
            mark = n
            if done(msg):
                return

    # -- offboard ----------------------------------------------------------------------
    def send_setpoint(
        self,
        time_ms: int,
        position_ned_m: Sequence[float],
        velocity_ned_m_s: Sequence[float] = (math.nan,) * 3,
        accel_ned_m_s2: Sequence[float] = (math.nan,) * 3,
        yaw_rad: float = math.nan,
        yaw_rate_rad_s: float = math.nan,
    ) -> None:
        """One local NED setpoint (NaN components are ignored by the vehicle)."""
        self.link.position_target(time_ms, position_ned_m, velocity_ned_m_s, accel_ned_m_s2, yaw_rad, yaw_rate_rad_s)

    # -- parameters --------------------------------------------------------------------
    def get_param(self, name: str, timeout_s: float) -> float:
        return self.link.get_param(name, timeout_s)

    def set_param(self, name: str, value: float, timeout_s: float) -> tuple[float, str]:
        """(the value the vehicle now holds, the reason it gave if it refused)."""
        mark = self.link.text_mark()
        try:
            got = self.link.set_param(name, value, timeout_s)
        except ParamRefused as exc:  # PARAM_ERROR: refused at once; the STATUSTEXT that says why follows it
            texts = self.link.texts_after(mark, REASON_WAIT_S)
            raise ParamRefused(name, f"{exc.error}: {texts[-1]}" if texts else exc.error) from None
        if math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-9):
            return got, ""
        texts = self.link.texts_after(mark, REASON_WAIT_S)
        return got, texts[-1] if texts else ""


def _mode(hb: Any) -> FlightMode | None:
    try:
        return mode_from_px4(*decode_custom_mode(hb.custom_mode))
    except ModeError:
        return None


def _landed(ext: Any) -> LandedState:
    try:
        return LandedState(ext.landed_state if ext is not None else 0)
    except ValueError:
        return LandedState.UNDEFINED


def _mission_result_name(code: int) -> str:
    entry = M.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {code}"


__all__ = ["ClientError", "ClientTimeout", "MissionUpload", "ParamRefused", "Telemetry", "VehicleClient"]

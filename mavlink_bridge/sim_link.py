"""The simulator's side of dscquad's private MAVLink link: :class:`sitl.loop.CommandLink` over UDP.

Each step goes to the autopilot as ODOMETRY (state level) or as what the sensors delivered (sensor level:
HIL_GPS or VISION_POSITION_ESTIMATE first when due, then HIL_SENSOR, the tick the command must echo;
:mod:`mavlink_bridge.sensor_codec`), after the pack's BATTERY_STATUS at 10 Hz (docs/battery.md).  The
answer is HIL_ACTUATOR_CONTROLS (:mod:`mavlink_bridge.codec`); a HEARTBEAT saying POWEROFF ends the run.
Only the autopilot's address may command the motors or stop the run; bad packets are counted and dropped,
they never stall lockstep.  ``mirror`` addresses get the truth as a ground station's telemetry.
"""

from __future__ import annotations

from collections.abc import Iterator

from dscquad.types import MotorCommand, RunOutcome, VehicleState
from mavlink_bridge import codec
from mavlink_bridge.battery_codec import battery_status
from mavlink_bridge.link import SIM_COMPID, SIM_SYSID, Address, UdpLink
from mavlink_bridge.link import mavlink as _mav
from mavlink_bridge.sensor_codec import SensorFramer
from mavlink_bridge.tlog_view import GcsTlogRecorder
from sitl.battery import BATTERY_PERIOD_S
from sitl.loop import PeerLost
from sitl.simulator import Simulator

HEARTBEAT = _mav.MAVLINK_MSG_ID_HEARTBEAT
POWEROFF = _mav.MAV_STATE_POWEROFF


class SimLink:
    """The simulator's link to dscquad's autopilot at ``autopilot`` (a :class:`sitl.loop.CommandLink`)."""

    def __init__(
        self,
        link: UdpLink,
        autopilot: Address,
        sim: Simulator,
        codec_cmd: codec.CommandCodec,
        *,
        resend_s: float = 0.05,
        mirror: list[Address] | None = None,
        gcs_tlog: GcsTlogRecorder | None = None,
    ) -> None:
        """``gcs_tlog``: also record the vehicle's ground-station telemetry there (mavlink_bridge.tlog_view)."""
        self.link = link
        self.autopilot = autopilot
        self.peer_name = f"{autopilot[0]}:{autopilot[1]}"
        self.sim = sim
        self.mirror = mirror or []
        self.gcs_tlog = gcs_tlog
        self._to = (autopilot,)
        self._scale = codec_cmd.full_scale_rad_s
        self._last_hb_us = -(10**12)
        self._last: list[bytes] = []
        self.framer = codec.FastFramer(SIM_SYSID, SIM_COMPID)
        self.sensor_framer = SensorFramer(SIM_SYSID, SIM_COMPID) if sim.suite is not None else None
        if self.sensor_framer is not None:
            self.framer = self.sensor_framer  # one sequence number on the link
        # The pack, as the autopilot's power module would measure it: BATTERY_STATUS at 10 Hz (docs/battery.md).
        self._battery_every = max(1, round(BATTERY_PERIOD_S / sim.model.dt_s))
        link.set_wait_timeout(resend_s)  # a lockstep receive blocks at most this long after its spin

    # -- sending -------------------------------------------------------------
    def _send_battery(self) -> None:
        """Every ``BATTERY_PERIOD_S``, before the step's tick: the autopilot reads it before it answers."""
        battery = self.sim.battery
        if battery is not None and self.sim.steps % self._battery_every == 0:
            self.link.send(battery_status(battery.reading(self.sim.time_us)), self.autopilot)

    def send_state(self, measured: VehicleState, throttle_pct: int) -> None:
        self._send_battery()
        self.link.tlog_time_us = measured.time_us
        data = self.framer.state(measured)
        self.link.send_bytes(data, self._to)
        self._last = [data]
        if self.mirror:
            self._mirror(measured, data)
        if self.gcs_tlog is not None:
            self.gcs_tlog.record(measured, throttle_pct)

    def send_sensors(self, sim: Simulator, throttle_pct: int) -> None:
        """This step's samples (position source first, the HIL_SENSOR tick last); mirrors get the truth."""
        framer = self.sensor_framer
        assert framer is not None
        self._send_battery()
        t = sim.time_us
        self.link.tlog_time_us = t
        datagrams = framer.step(t, sim.sample())
        for data in datagrams:
            self.link.send_bytes(data, self._to)
        self._last = datagrams
        if self.mirror:
            truth = sim.truth
            self._mirror(truth, self.framer.state(truth))
        if self.gcs_tlog is not None:
            self.gcs_tlog.record(sim.truth, throttle_pct)  # the simulator knows only the truth

    def resend(self) -> None:
        for data in self._last:
            self.link.send_bytes(data, self._to)

    def _mirror(self, measured: VehicleState, odometry: bytes) -> None:
        out = self.mirror
        if measured.time_us - self._last_hb_us >= 1_000_000:
            self._last_hb_us = measured.time_us
            self.link.send(codec.heartbeat(_mav.MAV_STATE_ACTIVE), *out)
        self.link.send_bytes(odometry, out)
        for msg in codec.gcs_view(measured):
            self.link.send(msg, *out)

    # -- receiving -----------------------------------------------------------
    def receive(self, wait_s: float) -> MotorCommand | None:
        got = self.link.recv_raw_spin(wait_s)
        return self._dispatch(*got) if got is not None else None

    def drain(self) -> Iterator[MotorCommand]:
        recv_raw = self.link.recv_raw
        while (got := recv_raw()) is not None:
            command = self._dispatch(*got)
            if command is not None:
                yield command

    def count_stale(self) -> None:
        self.link.stats.stale += 1

    def _dispatch(self, data: bytes, addr: Address) -> MotorCommand | None:
        """A received datagram: the command it carries, or None (heartbeats handled, junk counted).

        Only the autopilot's address may command the motors or stop the run.
        """
        link = self.link
        if addr != self.autopilot:
            link.stats.foreign += 1
            return None
        if codec.frame_msgid(data) == codec.HIL_ACTUATOR_CONTROLS_ID:
            command = codec.decode_command(data, self._scale)
            if command is None:
                link.stats.malformed += 1
            else:
                link.record(data)
            return command
        msg = link.decode(data)
        if msg is None:
            link.stats.malformed += 1
        elif msg.get_msgId() == HEARTBEAT:
            link.record(data)
            if msg.system_status == POWEROFF:
                raise PeerLost(f"autopilot at {self.peer_name} stopped at step {self.sim.steps}")
        else:
            link.count_unexpected()
        return None

    # -- the end -------------------------------------------------------------
    def goodbye(self, outcome: RunOutcome) -> None:
        hb = codec.heartbeat(POWEROFF)
        hb.custom_mode = outcome.wire_code
        for _ in range(3):  # UDP is lossy; the peer ignores repeats
            self.link.send(hb, self.autopilot, *self.mirror)

    def stats(self) -> dict[str, int]:
        return self.link.stats.report()

"""dscquad's plant as a simulator of PX4's protocol: Gazebo's part for PX4 (or any flight stack of it).

``dscquad sitl SCENARIO --protocol px4 --listen tcp:127.0.0.1:4560`` waits for the flight stack to connect,
then per step of the scenario:

1. HIL_STATE_QUATERNION (the truth: attitude body->NED, body FRD rates, lat/lon 1e-7 deg, alt mm AMSL,
   velocity cm/s NED, specific force mG);
2. HIL_GPS when the receiver delivers a fix (its own rate and latency; 1e-7 deg, mm, cm/s, eph/epv cm);
3. HIL_SENSOR when any of IMU, magnetometer or barometer sampled, ``fields_updated`` naming exactly those
   (IMU bits 0-5, mag 6-8, baro 9, 11, 12; units m/s^2, rad/s, gauss, hPa, m, degC), ``id`` 0;
4. on an IMU tick, lockstep: it steps only once the HIL_ACTUATOR_CONTROLS that answers it has come;
   between IMU ticks (an IMU slower than the step) the last command is held.

Controls: the first four of ``controls[]`` are the motors in the airframe's order, u in [0, 1]; the
airframe's ``command`` maps them to rotor speeds (``speed``: w = u w_max; ``thrust``: T = u T_max).  Without
MAV_MODE_FLAG_SAFETY_ARMED in ``mode`` the motors stop.  A message whose motor controls are not finite or
outside [0, 1] is refused (counted in ``refused``) and the last good command is held for the step.  A
flight stack that is silent for ``timeout_s`` or closes the connection ends the run (PEER_LOST, named).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from dscquad.conventions import euler_to_quaternion
from dscquad.geo import GeoOrigin
from dscquad.sensor_types import SensorSamples
from dscquad.types import MotorCommand, RunOutcome, VehicleState
from mavlink_bridge import mavlink
from mavlink_bridge.px4_sim import messages
from mavlink_bridge.px4_sim.stream import MavStream, PeerGone
from mavlink_bridge.sensor_codec import SensorFramer
from sitl.loop import PeerLost, TruthLog, run_steps, step_plant, unit_speeds
from sitl.simulator import Simulator

MG_PER_M_S2 = 1000.0 / 9.80665


@dataclass
class SimulatorRun:
    outcome: RunOutcome
    detail: str
    steps: int
    stats: dict[str, int] = field(default_factory=dict)


def state_quaternion_message(truth: VehicleState, origin: GeoOrigin, specific_force_body: tuple[float, ...]) -> Any:
    """HIL_STATE_QUATERNION of the truth (Gazebo's mavlink_interface sends the same fields)."""
    q = euler_to_quaternion(truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
    lat, lon = origin.to_global(truth.north_m, truth.east_m)
    alt_m = origin.alt_amsl_m - truth.down_m
    speed = math.sqrt(truth.v_north_m_s**2 + truth.v_east_m_s**2 + truth.v_down_m_s**2)
    fx, fy, fz = (max(-32768, min(32767, round(a * MG_PER_M_S2))) for a in specific_force_body)
    return mavlink.MAVLink_hil_state_quaternion_message(
        truth.time_us,
        list(q),
        truth.omega_x_rad_s,
        truth.omega_y_rad_s,
        truth.omega_z_rad_s,
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt_m * 1000.0),
        round(truth.v_north_m_s * 100.0),
        round(truth.v_east_m_s * 100.0),
        round(truth.v_down_m_s * 100.0),
        min(65535, round(speed * 100.0)),
        min(65535, round(speed * 100.0)),
        fx,
        fy,
        fz,
    )


class Px4SimulatorSide:
    def __init__(
        self,
        sim: Simulator,
        stream: MavStream,
        origin: GeoOrigin,
        steps: int | None,
        *,
        timeout_s: float = 10.0,
        should_stop: Callable[[], bool] = lambda: False,
        record: bool = True,
    ) -> None:
        if sim.suite is None:
            raise ValueError("the PX4 protocol sends HIL_SENSOR: the simulator needs a sensor suite")
        self.sim = sim
        self.stream = stream
        self.origin = origin
        self.steps = steps
        self.timeout_s = timeout_s
        self.should_stop = should_stop
        self.framer = SensorFramer(1, mavlink.MAV_COMP_ID_PERIPHERAL)
        self.command: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.stats = {"controls": 0, "refused": 0, "disarmed": 0, "not_lockstep": 0, "extra": 0, "other": 0}
        self.log = TruthLog(record)
        self.rows = self.log.rows
        self._pending: list[Any] = []

    def run(self) -> SimulatorRun:
        outcome, detail, k = run_steps(self.steps, self.should_stop, self._next)
        return self._end(outcome, detail, k)

    def _next(self, k: int) -> bool:
        """One step (the loop is :func:`sitl.loop.run_steps`); the flight stack gone or silent is PeerLost."""
        try:
            self._step()
        except PeerGone as exc:
            raise PeerLost(f"the flight stack went away at step {k}: {exc}") from None
        except TimeoutError as exc:
            raise PeerLost(f"{exc} at step {k}") from None
        return True

    def _end(self, outcome: RunOutcome, detail: str, steps: int) -> SimulatorRun:
        stats = dict(self.stats, malformed=self.stream.malformed, received=self.stream.received, sent=self.stream.sent)
        return SimulatorRun(outcome, detail, steps, stats)

    def _step(self) -> None:
        sim = self.sim
        truth = sim.truth
        samples: SensorSamples = sim.sample()
        self.stream.send(state_quaternion_message(truth, self.origin, sim.model.specific_force_body()))
        if samples.gnss is not None:
            self.stream.send_bytes(self.framer.hil_gps(samples.gnss))
        if samples.imu is not None or samples.baro is not None or samples.mag is not None:
            self.stream.send_bytes(self.framer.hil_sensor(truth.time_us, samples))
        if samples.imu is not None:
            self._await_controls()
        step_plant(sim, MotorCommand(truth.time_us, *self.command), self.log)

    def _await_controls(self) -> None:
        """Lockstep: block (bounded) until one HIL_ACTUATOR_CONTROLS answers the tick just sent."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            while self._pending:
                m = self._pending.pop(0)
                if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                    self._take(m)
                    if self._pending:  # more than one answer to one tick: the rest are counted, not applied
                        extra = [x for x in self._pending if x.get_type() == "HIL_ACTUATOR_CONTROLS"]
                        self.stats["extra"] += len(extra)
                        self._pending = [x for x in self._pending if x.get_type() != "HIL_ACTUATOR_CONTROLS"]
                    return
                self.stats["other"] += 1
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise TimeoutError(f"no HIL_ACTUATOR_CONTROLS from the flight stack for {self.timeout_s:g} s")
            self._pending.extend(self.stream.recv(min(left, 0.5)))

    def _take(self, m: Any) -> None:
        self.stats["controls"] += 1
        u = tuple(float(c) for c in m.controls[:4])
        if not all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in u):
            self.stats["refused"] += 1  # not a motor command: hold the last good one
            return
        if not int(m.flags) & messages.LOCKSTEP_FLAG:
            self.stats["not_lockstep"] += 1
        if not int(m.mode) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
            self.stats["disarmed"] += 1
            self.command = (0.0, 0.0, 0.0, 0.0)
            return
        self.command = unit_speeds(self.sim, u)

"""A flight's per-step columns as PX4 topics in a ULog file: which value goes into which field.

:class:`FlightLog` takes blocks of rows whose columns are named as in
:mod:`dscquad.log_schema` (``t``, the 12 states, the reference, the command...)
and writes the topics Flight Review plots, each at PX4's logging interval
(:data:`missions.ulog.px4_topics.INTERVAL_MS`: the first sample of each
interval is logged).  The sources (docs/logs.md):

* vehicle_attitude, vehicle_local_position: what the controller flew on (the
  estimate ``*_est`` at sensor level, else the state columns); with an estimate
  the state columns are the truth and go to ``*_groundtruth`` (as PX4 SITL logs);
* vehicle_local_position_setpoint: the reference (x_d, y_d, z_d, psi_d; the
  rest NaN, "not controlled", as PX4 writes it);
* vehicle_attitude_setpoint: the cascade's desired roll/pitch (phi_d, theta_d)
  and the reference yaw, its thrust u1 normalised by the nominal model's
  full thrust; vehicle_rates_setpoint: that thrust, rates NaN (the paper's
  cascade commands torques, not rates);
* actuator_outputs: the four commanded motor speeds (rad/s, dscquad's motor numbering);
* sensor_combined: an ideal IMU of the logged state: the body rates and the
  specific force ``R^T (dv/dt - g)`` from the velocity's backward difference;
* vehicle_status: armed, nav_state, failsafe (columns ``armed``, ``nav_state``,
  ``failsafe`` when the source has them; a scenario run is armed in Offboard);
* estimator_status: when there is an estimator (column ``aiding_lost``);
* battery_status: when the source has a battery (columns :data:`dscquad.log_schema.BATTERY_COLUMNS`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np

from dscquad.log_schema import BATTERY_COLUMNS
from missions.ulog import px4_topics as px4
from missions.ulog.encoder import Topic, ULogWriter

STATE = ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")
ESTIMATE = tuple(f"{c}_est" for c in STATE)
#: estimator_status.solution_status_flags: attitude, horizontal/vertical velocity, relative/absolute
#: horizontal position, absolute vertical position (bits 0-5); without position aiding only the attitude,
#: the vertical velocity and the (baro) height stay good.
SOLUTION_AIDED = 0b111111
SOLUTION_AIDING_LOST = 0b100101
#: estimator_status.control_mode_flags: tilt and yaw aligned (CS_TILT_ALIGN, CS_YAW_ALIGN), position fused.
CONTROL_MODE_ALIGNED = 0b11
CS_GNSS_POS = 1 << 2


@dataclass(frozen=True)
class VehicleConstants:
    """What the mapping needs besides the rows: full thrust (normalises u1), gravity, the local origin."""

    full_thrust_n: float
    g_m_s2: float
    ref_lat_deg: float
    ref_lon_deg: float
    ref_alt_m: float
    system_id: int = 1


def quaternion(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Hamilton quaternions (w, x, y, z) FRD body -> NED of Z-Y-X Euler angles, one row per sample.

    >>> quaternion(np.array([0.0]), np.array([0.0]), np.array([np.pi / 2])).round(6).tolist()
    [[0.707107, 0.0, 0.0, 0.707107]]
    """
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )


def ned_to_body(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R^T v``: NED vectors (rows) in the FRD body frame of Z-Y-X Euler angles."""
    cr, sr, cp, sp, cy, sy = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    n, e, d = v[:, 0], v[:, 1], v[:, 2]
    x = cp * cy * n + cp * sy * e - sp * d
    y = (sr * sp * cy - cr * sy) * n + (sr * sp * sy + cr * cy) * e + sr * cp * d
    z = (cr * sp * cy + sr * sy) * n + (cr * sp * sy - sr * cy) * e + cr * cp * d
    return np.stack([x, y, z], axis=1)


class FlightLog:
    """Rows of named columns in, PX4 topics out, block by block (:meth:`write`); a ULog stream in ``fh``."""

    def __init__(
        self,
        fh: BinaryIO,
        columns: Sequence[str],
        constants: VehicleConstants,
        *,
        info: Mapping[str, str | int | float | bool],
        params: Mapping[str, int | float],
        start_us: int = 0,
    ) -> None:
        self.columns = tuple(columns)
        self.col = {name: i for i, name in enumerate(self.columns)}
        self.k = constants
        missing = [
            c for c in ("t", *STATE, "x_d", "y_d", "z_d", "psi_d", "u1", "phi_d", "theta_d") if c not in self.col
        ]
        if missing:
            raise ValueError(f"a flight log needs the columns {missing}")
        self.estimated = all(c in self.col for c in ESTIMATE)
        self.has_estimator = "aiding_lost" in self.col
        self.has_battery = all(c in self.col for c in BATTERY_COLUMNS)
        self.topics: list[Topic] = [
            px4.VEHICLE_ATTITUDE,
            px4.VEHICLE_LOCAL_POSITION,
            px4.VEHICLE_ATTITUDE_SETPOINT,
            px4.VEHICLE_LOCAL_POSITION_SETPOINT,
            px4.VEHICLE_RATES_SETPOINT,
            px4.ACTUATOR_OUTPUTS,
            px4.SENSOR_COMBINED,
            px4.VEHICLE_STATUS,
        ]
        if self.estimated:
            self.topics += [px4.VEHICLE_ATTITUDE_GROUNDTRUTH, px4.VEHICLE_LOCAL_POSITION_GROUNDTRUTH]
        if self.has_estimator:
            self.topics.append(px4.ESTIMATOR_STATUS)
        if self.has_battery:
            self.topics.append(px4.BATTERY_STATUS)
        self.writer = ULogWriter(fh, start_us)
        self.writer.definitions(self.topics, info, params)
        self.ids = {t.name: self.writer.subscribe(t) for t in self.topics}
        self._last_bucket = {t.name: -1 for t in self.topics}
        self._prev: np.ndarray | None = None  # the last row of the previous block (backward differences)
        self._prev_states: dict[str, np.ndarray] = {}
        self._status: tuple[float, ...] | None = None
        self._status_us = -(10**18)
        self._armed_us = 0
        self.samples = 0

    # -- helpers ----------------------------------------------------------------------------------------
    def _c(self, block: np.ndarray, name: str) -> np.ndarray:
        return block[:, self.col[name]]

    def _pick(self, name: str, t_us: np.ndarray) -> np.ndarray:
        """Rows to log: the first of each of PX4's logging intervals not logged yet (all at interval 0)."""
        interval = px4.INTERVAL_MS[name] * 1000
        if interval == 0:
            return np.arange(len(t_us))
        bucket = t_us // interval
        first = np.ones(len(t_us), bool)
        first[1:] = bucket[1:] != bucket[:-1]
        first &= bucket > self._last_bucket[name]
        idx = np.flatnonzero(first)
        if len(idx):
            self._last_bucket[name] = int(bucket[idx[-1]])
        return idx

    def _attitude(self, topic: Topic, t_us: np.ndarray, e: np.ndarray) -> np.ndarray:
        idx = self._pick(topic.name, t_us)
        rec = topic.records(len(idx))
        rec["timestamp"] = rec["timestamp_sample"] = t_us[idx]
        rec["q"] = quaternion(e[idx, 3], e[idx, 4], e[idx, 5])
        return rec

    def _position(
        self, topic: Topic, t_us: np.ndarray, s: np.ndarray, accel: np.ndarray, valid: np.ndarray
    ) -> np.ndarray:
        idx = self._pick(topic.name, t_us)
        rec = topic.records(len(idx))
        rec["timestamp"] = rec["timestamp_sample"] = t_us[idx]
        ok = valid[idx]
        rec["xy_valid"] = rec["v_xy_valid"] = ok
        rec["z_valid"] = rec["v_z_valid"] = True
        rec["x"], rec["y"], rec["z"] = s[idx, 0], s[idx, 1], s[idx, 2]
        rec["vx"], rec["vy"], rec["vz"] = s[idx, 6], s[idx, 7], s[idx, 8]
        rec["z_deriv"] = s[idx, 8]
        rec["ax"], rec["ay"], rec["az"] = accel[idx, 0], accel[idx, 1], accel[idx, 2]
        rec["heading"] = rec["unaided_heading"] = s[idx, 5]
        rec["heading_good_for_control"] = True
        rec["xy_global"] = rec["z_global"] = True
        rec["ref_lat"], rec["ref_lon"], rec["ref_alt"] = self.k.ref_lat_deg, self.k.ref_lon_deg, self.k.ref_alt_m
        rec["dist_bottom"] = -s[idx, 2]
        rec["dead_reckoning"] = ~ok
        return rec

    # -- the mapping ------------------------------------------------------------------------------------
    def write(self, block: np.ndarray) -> None:
        """Log a block of rows (in time order, after the previous block's)."""
        if len(block) == 0:
            return
        c = self._c
        t_us = np.rint(c(block, "t") * 1e6).astype(np.int64)
        truth = block[:, [self.col[n] for n in STATE]]
        flown = block[:, [self.col[n] for n in ESTIMATE]] if self.estimated else truth
        aided = c(block, "aiding_lost") < 0.5 if self.has_estimator else np.ones(len(block), bool)
        # Accelerations by backward differences (the first row of a flight: none, i.e. zero).
        prev = self._prev if self._prev is not None else block[:1]
        t_all = np.concatenate([prev[:, self.col["t"]], c(block, "t")])
        accel = {}
        for name, states in (("flown", flown), ("truth", truth)):
            prev_s = flown[:1] if self._prev is None else self._prev_states[name]
            v = np.concatenate([prev_s[:, 6:9], states[:, 6:9]])
            dt = np.diff(t_all)[:, None]
            accel[name] = np.divide(np.diff(v, axis=0), dt, out=np.zeros((len(block), 3)), where=dt > 0)
        self._prev = block[-1:]
        self._prev_states = {"flown": flown[-1:], "truth": truth[-1:]}

        out: list[tuple[int, np.ndarray]] = []
        ids = self.ids
        out.append((ids["vehicle_attitude"], self._attitude(px4.VEHICLE_ATTITUDE, t_us, flown)))
        out.append(
            (
                ids["vehicle_local_position"],
                self._position(px4.VEHICLE_LOCAL_POSITION, t_us, flown, accel["flown"], aided),
            )
        )
        if self.estimated:
            out.append(
                (ids["vehicle_attitude_groundtruth"], self._attitude(px4.VEHICLE_ATTITUDE_GROUNDTRUTH, t_us, truth))
            )
            topic = px4.VEHICLE_LOCAL_POSITION_GROUNDTRUTH
            valid = np.ones(len(block), bool)
            out.append((ids[topic.name], self._position(topic, t_us, truth, accel["truth"], valid)))
        thrust = -c(block, "u1") / self.k.full_thrust_n

        topic = px4.VEHICLE_ATTITUDE_SETPOINT
        idx = self._pick(topic.name, t_us)
        rec = topic.records(len(idx))
        rec["timestamp"] = t_us[idx]
        phi_d, theta_d, psi_d = c(block, "phi_d")[idx], c(block, "theta_d")[idx], c(block, "psi_d")[idx]
        rec["roll_body"], rec["pitch_body"], rec["yaw_body"] = phi_d, theta_d, psi_d
        rec["q_d"] = quaternion(phi_d, theta_d, psi_d)
        rec["thrust_body"][:, 2] = thrust[idx]
        out.append((ids[topic.name], rec))

        topic = px4.VEHICLE_LOCAL_POSITION_SETPOINT
        idx = self._pick(topic.name, t_us)
        rec = topic.records(len(idx))
        rec["timestamp"] = t_us[idx]
        rec["x"], rec["y"], rec["z"], rec["yaw"] = (c(block, n)[idx] for n in ("x_d", "y_d", "z_d", "psi_d"))
        for name in ("yawspeed", "vx", "vy", "vz", "acceleration", "jerk", "thrust"):
            rec[name] = np.nan
        out.append((ids[topic.name], rec))

        topic = px4.VEHICLE_RATES_SETPOINT
        idx = self._pick(topic.name, t_us)
        rec = topic.records(len(idx))
        rec["timestamp"] = t_us[idx]
        rec["roll"] = rec["pitch"] = rec["yaw"] = np.nan
        rec["thrust_body"][:, 2] = thrust[idx]
        out.append((ids[topic.name], rec))

        topic = px4.ACTUATOR_OUTPUTS
        idx = self._pick(topic.name, t_us)
        rec = topic.records(len(idx))
        rec["timestamp"] = t_us[idx]
        rec["noutputs"] = 4
        rec["output"][:, :4] = block[idx][:, [self.col[f"omega{i}"] for i in range(1, 5)]]
        out.append((ids[topic.name], rec))

        topic = px4.SENSOR_COMBINED
        rec = topic.records(len(block))
        rec["timestamp"] = t_us
        rec["gyro_rad"] = flown[:, 9:12]
        g = np.array([0.0, 0.0, self.k.g_m_s2])
        rec["accelerometer_m_s2"] = ned_to_body(flown[:, 3], flown[:, 4], flown[:, 5], accel["flown"] - g)
        step_us = np.diff(np.concatenate([prev[:, self.col["t"]], c(block, "t")])) * 1e6
        rec["gyro_integral_dt"] = rec["accelerometer_integral_dt"] = np.rint(step_us)
        out.append((ids[topic.name], rec))

        out.append((ids["vehicle_status"], self._vehicle_status(block, t_us)))
        if self.has_estimator:
            topic = px4.ESTIMATOR_STATUS
            idx = self._pick(topic.name, t_us)
            rec = topic.records(len(idx))
            rec["timestamp"] = rec["timestamp_sample"] = t_us[idx]
            ok = aided[idx]
            rec["solution_status_flags"] = np.where(ok, SOLUTION_AIDED, SOLUTION_AIDING_LOST)
            rec["control_mode_flags"] = CONTROL_MODE_ALIGNED | np.where(ok, CS_GNSS_POS, 0)
            if self.estimated:
                err = flown[idx] - truth[idx]
                rec["output_tracking_error"][:, 2] = np.sqrt((err[:, :3] ** 2).sum(axis=1))
            out.append((ids[topic.name], rec))
        if self.has_battery:
            topic = px4.BATTERY_STATUS
            idx = self._pick(topic.name, t_us)
            rec = topic.records(len(idx))
            rec["timestamp"] = t_us[idx]
            rec["connected"] = True
            v, a, rem, mah = (c(block, n)[idx] for n in BATTERY_COLUMNS)
            rec["voltage_v"] = rec["voltage_filtered_v"] = v
            rec["current_a"] = rec["current_filtered_a"] = rec["current_average_a"] = a
            rec["remaining"], rec["discharged_mah"] = rem, mah
            rec["scale"], rec["time_remaining_s"], rec["temperature"] = 1.0, np.nan, np.nan
            rec["id"] = 1
            out.append((ids[topic.name], rec))
        self.writer.data_interleaved(out)
        self.samples += len(block)

    def _vehicle_status(self, block: np.ndarray, t_us: np.ndarray) -> np.ndarray:
        """On every change of (armed, nav_state, failsafe) and at least every STATUS_INTERVAL_MS."""
        n = len(block)
        armed = self._c(block, "armed") if "armed" in self.col else np.ones(n)
        nav = self._c(block, "nav_state") if "nav_state" in self.col else np.full(n, px4.NAV_STATE["Offboard"])
        fs = self._c(block, "failsafe") if "failsafe" in self.col else np.zeros(n)
        rows, armed_at = [], []
        for i in range(n):  # a plain loop: a few comparisons a step, a record every 0.5 s
            key = (armed[i], nav[i], fs[i])
            if key != self._status or t_us[i] - self._status_us >= px4.STATUS_INTERVAL_MS * 1000:
                if armed[i] > 0.5 and (self._status is None or self._status[0] < 0.5):
                    self._armed_us = int(t_us[i])
                self._status, self._status_us = key, int(t_us[i])
                rows.append(i)
                armed_at.append(self._armed_us)
        topic = px4.VEHICLE_STATUS
        rec = topic.records(len(rows))
        idx = np.array(rows, dtype=np.int64)
        rec["timestamp"] = rec["nav_state_timestamp"] = t_us[idx]
        on = armed[idx] > 0.5
        rec["arming_state"] = np.where(on, px4.ARMING_STATE_ARMED, px4.ARMING_STATE_DISARMED)
        rec["armed_time"] = np.where(on, np.array(armed_at, dtype=np.int64), 0)
        rec["nav_state"] = rec["nav_state_user_intention"] = nav[idx]
        rec["failsafe"] = fs[idx] > 0.5
        rec["vehicle_type"] = px4.VEHICLE_TYPE_ROTARY_WING
        rec["system_type"] = px4.MAV_TYPE_QUADROTOR
        rec["system_id"], rec["component_id"] = self.k.system_id, 1
        rec["power_input_valid"] = rec["pre_flight_checks_pass"] = rec["safety_off"] = True
        return rec

    def log(self, level: int, timestamp_us: int, text: str) -> None:
        """A logging message (an event, a STATUSTEXT) at ``timestamp_us``."""
        self.writer.log(level, timestamp_us, text)

"""An error-state extended Kalman filter: attitude, velocity, position, IMU biases, baro offset.

Pure, like the controller: samples go in with their own time stamps, the
estimate comes out as a :class:`dscquad.types.VehicleState`.  This module
fuses the measurements (and the ground-contact constraints); the prediction
(nominal state, strapdown, covariance) is :mod:`autopilot.estimator.strapdown`.
Equations, choices and measured cost: docs/estimator.md.  In short:

* **Nominal state**, propagated by strapdown at the IMU rate in plain float
  math: quaternion q of R_B->W, v and p in NED, gyro bias b_g, accelerometer
  bias b_a (body), baro offset b_b.  Per IMU interval [t_k, t_k+1]: rotation
  vector from the trapezoidal rate plus the coning term; velocity increment
  from the *newer* sample's specific force (it describes the interval: the
  motors' inputs are held over it) rotated by the mid-interval attitude.
* **Error state** (16): dtheta (world frame, R_true = Exp(dtheta) R), dv, dp,
  db_g, db_a, db_b, covariance P predicted every ``predict_period_s`` (EKF2's
  10 ms) with the accumulated interval.
* **Measurements** fused in small groups of independent scalar rows with an innovation gate: GNSS
  position and velocity, vision position, yaw and velocity, baro altitude,
  magnetic heading.
* **Latency**: a measurement valid at t_m < now is predicted from the nominal
  state buffered at t_m (shifted by the corrections made since), and its
  sensitivity to the current error uses Phi(now, t_m)^-1 to first order
  (dp(t_m) = dp - (now - t_m) dv).
* **Outage**: no position or velocity fused for ``aiding_timeout_s``: the
  status says so (``position_aiding_lost``); after ``dead_reckoning_limit_s``
  the horizontal position is declared invalid.  Measurements rejected for
  ``reset_timeout_s`` reset position and velocity to them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from autopilot.estimator.at_rest import gravity_rows, hold_position_rows, zero_velocity_rows
from autopilot.estimator.attitude import Quat, Vec3, dcm, heading_from_mag, normalise, quat_exp, yaw_jacobian
from autopilot.estimator.fusion import Row, fuse_rows
from autopilot.estimator.params import EstimatorParams
from autopilot.estimator.status import EstimatorStatus
from autopilot.estimator.strapdown import ATT, BB, BG, N_STATES, POS, STATE_NAMES, VEL, Strapdown
from dscquad.conventions import quat_mul, unit_quaternion_to_euler, wrap_pi
from dscquad.geo import GeoOrigin
from dscquad.sensor_types import BaroSample, GnssFix, MagSample, SensorSamples, VisionPose
from dscquad.types import VehicleState

__all__ = ["N_STATES", "STATE_NAMES", "Estimator", "EstimatorStatus"]


class Estimator(Strapdown):
    """The navigation filter.  Feed samples in time order; read :meth:`state` and :meth:`status`.

    ``initial``: the state to start from (attitude, velocity, position, and the
    rates are ignored); its time is the filter's start.  Without it, the attitude
    is aligned from the first IMU sample whose specific force is near 1 g
    (at rest), yaw from the first magnetometer sample, position and velocity from
    the first position fix; until then velocity and position are held at zero.
    The prediction (nominal state, strapdown, covariance) is
    :class:`~autopilot.estimator.strapdown.Strapdown`; this class fuses the
    measurements into it.
    """

    def __init__(self, params: EstimatorParams, origin: GeoOrigin, initial: VehicleState | None = None) -> None:
        super().__init__(params, origin)
        p = params
        # Aiding diagnostics.
        self._last_aid_us: int | None = None
        self._gnss_rejected_since: int | None = None
        self._vision_rejected_since: int | None = None
        self._ratios = {"gnss_pos": 0.0, "gnss_vel": 0.0, "vis_pos": 0.0, "vis_yaw": 0.0, "baro": 0.0, "heading": 0.0}
        self._gnss_fix_ok = False
        self.position_resets = 0
        self.rejected_stale = 0
        # On the ground (set_at_rest): the position held and the specific force summed since the last fusion.
        self.at_rest = False
        self._rest_anchor: Vec3 | None = None
        self._rest_last_us: int | None = None
        self._rest_f = [0.0, 0.0, 0.0]
        self._rest_n = 0
        self._rest_period_us = round(p.rest_period_s * 1e6)
        if initial is not None:
            self.initialise(initial)

    # ------------------------------------------------------------------ set-up

    def initialise(self, state: VehicleState) -> None:
        """Start from ``state`` (biases zero, covariance from the ``init_*`` SDs)."""
        super().initialise(state)
        self._last_aid_us = state.time_us

    # ------------------------------------------------------------------ at rest (ground contact)

    def set_at_rest(self, at_rest: bool) -> None:
        """The land detector's verdict: landed and still (EKF2's ``set_in_air_status`` / ``set_vehicle_at_rest``).

        While at rest the filter fuses zero velocity, holds the position it had
        when the rest began and levels its tilt on the accelerometer's gravity
        direction, every ``rest_period_s`` (:mod:`autopilot.estimator.at_rest`);
        leaving the rest releases them.  Both edges keep the estimate continuous.
        """
        if at_rest == self.at_rest:
            return
        self.at_rest = at_rest
        pos = self._p  # the hold keeps the position the rest began at (None until there is one)
        self._rest_anchor = (pos[0], pos[1], pos[2]) if at_rest and self.position_initialised else None
        self._rest_last_us = self._time_us
        self._rest_f = [0.0, 0.0, 0.0]
        self._rest_n = 0

    def _fuse_at_rest(self) -> None:
        """At rest, every ``rest_period_s``: zero velocity, position hold, gravity direction (ungated, as EKF2)."""
        now = self._time_us
        assert now is not None
        if self._rest_last_us is None:
            self._rest_last_us = now
        if now - self._rest_last_us < self._rest_period_us:
            return
        self._rest_last_us = now
        p = self.params
        v, pos = self._v, self._p
        here = (pos[0], pos[1], pos[2])
        if self._rest_anchor is None:
            self._rest_anchor = here
        n = max(self._rest_n, 1)
        f = (self._rest_f[0] / n, self._rest_f[1] / n, self._rest_f[2] / n)
        self._rest_f = [0.0, 0.0, 0.0]
        self._rest_n = 0
        rows = zero_velocity_rows((v[0], v[1], v[2]), p.rest_velocity_noise_m_s**2)
        rows += hold_position_rows(here, self._rest_anchor, p.rest_position_noise_m**2)
        rows += gravity_rows(dcm(self._q), f, p.rest_gravity_noise**2, self._g)
        self._fuse_group(rows, math.inf)

    def update(self, samples: SensorSamples) -> None:
        """Feed one step's samples: the IMU first (it advances the time), then the aiding sensors."""
        if samples.imu is not None:
            self.feed_imu(samples.imu)
            if self.at_rest and self.position_initialised:
                imu, ba, f = samples.imu, self._ba, self._rest_f
                f[0] += imu.accel_x_m_s2 - ba[0]
                f[1] += imu.accel_y_m_s2 - ba[1]
                f[2] += imu.accel_z_m_s2 - ba[2]
                self._rest_n += 1
                self._fuse_at_rest()
        if samples.gnss is not None:
            self.feed_gnss(samples.gnss)
        if samples.vision is not None:
            self.feed_vision(samples.vision)
        if samples.baro is not None:
            self.feed_baro(samples.baro)
        if samples.mag is not None:
            self.feed_mag(samples.mag)

    # ------------------------------------------------------------------ fusion

    def _fuse_group(self, rows: Sequence[Row], gate_sd: float) -> tuple[bool, float]:
        """Gate and fuse a group of scalar measurements (:func:`autopilot.estimator.fusion.fuse_rows`).

        Returns (accepted, worst test ratio); an accepted group's correction is applied.
        """
        accepted, ratio, P, dx = fuse_rows(self.P, rows, gate_sd)
        if accepted:
            self.P = P
            self._apply(dx)
        return accepted, ratio

    def _fuse_position(
        self, past: tuple[Quat, Vec3, Vec3, float], ned: Vec3, var_h: float, var_v: float, gate: float
    ) -> tuple[bool, float]:
        _, _, p, age = past
        rows = []
        for axis, var in ((0, var_h), (1, var_h), (2, var_v)):
            h: tuple[tuple[int, float], ...] = ((POS + axis, 1.0),)
            if age > 0.0:
                h = ((POS + axis, 1.0), (VEL + axis, -age))  # dp(t_m) = dp - age dv
            rows.append((h, ned[axis] - p[axis], var))
        return self._fuse_group(rows, gate)

    def _fuse_velocity(
        self, past: tuple[Quat, Vec3, Vec3, float], vel: Vec3, var: float, gate: float
    ) -> tuple[bool, float]:
        _, v, _, _ = past
        rows = [(((VEL + i, 1.0),), vel[i] - v[i], var) for i in range(3)]
        return self._fuse_group(rows, gate)

    def _fuse_yaw(self, q: Quat, yaw_meas: float, var: float) -> tuple[bool, float]:
        jx, jy, jz = yaw_jacobian(q)
        innov = wrap_pi(yaw_meas - unit_quaternion_to_euler(*q)[2])
        h = ((ATT, jx), (ATT + 1, jy), (ATT + 2, jz))
        return self._fuse_group([(h, innov, var)], self.params.heading_gate_sd)

    def _aided(self) -> None:
        self._last_aid_us = self._time_us

    def _reset_to(self, ned: Vec3, vel: Vec3 | None, var_p: float, var_v: float) -> None:
        """Position (and velocity) to the measurement; their covariance rows cleared."""
        p, v = self._p, self._v
        dp = (ned[0] - p[0], ned[1] - p[1], ned[2] - p[2])
        dv = (vel[0] - v[0], vel[1] - v[1], vel[2] - v[2]) if vel is not None else (0.0, 0.0, 0.0)
        self._p = [ned[0], ned[1], ned[2]]
        if vel is not None:
            self._v = [vel[0], vel[1], vel[2]]
        self._history.moved(dp, dv, (0.0, 0.0, 0.0))
        idx = list(range(POS, BG)) + (list(range(VEL, POS)) if vel is not None else [])
        if self.at_rest:  # a hold moves to where the reset put the position
            self._rest_anchor = (ned[0], ned[1], ned[2])
        self.P[idx, :] = 0.0
        self.P[:, idx] = 0.0
        for i in range(POS, BG):
            self.P[i, i] = var_p
        if vel is not None:
            for i in range(VEL, POS):
                self.P[i, i] = var_v

    def _initialise_position(self, ned: Vec3, vel: Vec3 | None, age_s: float) -> None:
        v = vel if vel is not None else (0.0, 0.0, 0.0)
        now = (ned[0] + v[0] * age_s, ned[1] + v[1] * age_s, ned[2] + v[2] * age_s)
        p = self.params
        self._reset_to(now, v, p.init_position_sd_m**2, p.init_velocity_sd_m_s**2)
        self.position_initialised = True
        self._history.clear()
        assert self._time_us is not None
        self._push_buffer(self._time_us)
        self._aided()

    def _set_yaw(self, dyaw: float) -> None:
        """Turn the attitude about world z by ``dyaw`` (yaw alignment); the buffer follows."""
        dyaw = wrap_pi(dyaw)
        self._q = normalise(quat_mul(quat_exp(0.0, 0.0, dyaw), self._q))
        self._history.moved((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, dyaw))
        self.yaw_aligned = True

    def feed_gnss(self, fix: GnssFix) -> None:
        """Fuse a GNSS fix (position and velocity); a fix without a 3D fix is counted, not fused."""
        ok = fix.fix_type.has_3d_position and all(
            math.isfinite(x)
            for x in (fix.lat_deg, fix.lon_deg, fix.alt_amsl_m, fix.v_north_m_s, fix.v_east_m_s, fix.v_down_m_s)
        )
        self._gnss_fix_ok = ok
        if not ok or not self.params.use_gnss or not self.initialised:
            return
        past = self._past(fix.time_us)
        if past is None:
            self.rejected_stale += 1
            return
        north, east = self.origin.to_local(fix.lat_deg, fix.lon_deg)
        ned = (north, east, self.origin.alt_amsl_m - fix.alt_amsl_m)
        vel = (fix.v_north_m_s, fix.v_east_m_s, fix.v_down_m_s)
        p = self.params
        if not self.position_initialised:
            self._initialise_position(ned, vel, past[3])
            return
        sd_h = max(fix.h_acc_m, p.gnss_position_noise_m)
        sd_v = max(fix.v_acc_m, 1.5 * p.gnss_position_noise_m)  # EKF2's GNSS height noise is 1.5 x EKF2_GPS_P_NOISE
        var_vel = max(fix.speed_acc_m_s, p.gnss_velocity_noise_m_s) ** 2
        ok_v, self._ratios["gnss_vel"] = self._fuse_velocity(past, vel, var_vel, p.gnss_velocity_gate_sd)
        past = self._past(fix.time_us)
        assert past is not None
        ok_p, self._ratios["gnss_pos"] = self._fuse_position(
            past, ned, sd_h * sd_h, sd_v * sd_v, p.gnss_position_gate_sd
        )
        if ok_p or ok_v:
            self._aided()
        self._gnss_rejected_since = self._check_reset(ok_p, self._gnss_rejected_since, ned, vel, sd_h * sd_h, var_vel)

    def _check_reset(
        self, accepted: bool, since: int | None, ned: Vec3, vel: Vec3 | None, var_p: float, var_v: float
    ) -> int | None:
        """Track position rejections; after ``reset_timeout_s`` of them reset to the measurement.  Returns 'since'."""
        assert self._time_us is not None
        if accepted:
            return None
        if since is None:
            return self._time_us
        if (self._time_us - since) * 1e-6 >= self.params.reset_timeout_s:
            self._reset_to(ned, vel, var_p, var_v)
            self.position_resets += 1
            self._aided()
            return None
        return since

    def feed_vision(self, pose: VisionPose) -> None:
        """Fuse an external-vision pose: position, yaw, and velocity when it has one."""
        if not self._finite(pose[1:10]) or not self._finite(pose.velocity_ned_m_s or ()):
            return
        if not self.params.use_vision or not self.initialised:
            return
        past = self._past(pose.time_us)
        if past is None:
            self.rejected_stale += 1
            return
        p = self.params
        ned = (pose.north_m, pose.east_m, pose.down_m)
        vel = pose.velocity_ned_m_s
        if not self.position_initialised:
            self._initialise_position(ned, vel, past[3])
            return
        yaw = unit_quaternion_to_euler(pose.q_w, pose.q_x, pose.q_y, pose.q_z)[2]
        if not self.yaw_aligned:  # take the vision yaw as it is, keep roll and pitch
            self._set_yaw(yaw - unit_quaternion_to_euler(*past[0])[2])
        var_yaw = max(pose.attitude_sd_rad, p.vision_yaw_noise_rad) ** 2
        _, self._ratios["vis_yaw"] = self._fuse_yaw(past[0], yaw, var_yaw)
        ok_v = False
        var_v = p.vision_velocity_noise_m_s**2
        if vel is not None:
            past = self._past(pose.time_us)
            assert past is not None
            ok_v, _ = self._fuse_velocity(past, vel, var_v, p.vision_velocity_gate_sd)
        past = self._past(pose.time_us)
        assert past is not None
        var_p = max(pose.position_sd_m, p.vision_position_noise_m) ** 2
        ok_p, self._ratios["vis_pos"] = self._fuse_position(past, ned, var_p, var_p, p.vision_position_gate_sd)
        if ok_p or ok_v:
            self._aided()
        self._vision_rejected_since = self._check_reset(ok_p, self._vision_rejected_since, ned, vel, var_p, var_v)

    def feed_baro(self, s: BaroSample) -> None:
        """Fuse the baro's pressure altitude: alt0 - down + b_b (its offset is estimated)."""
        if not self._finite((s.pressure_altitude_m,)):
            return
        if not self.params.use_baro or not self.initialised or not self.position_initialised:
            return
        past = self._past(s.time_us)
        if past is None:
            self.rejected_stale += 1
            return
        alt0 = self.origin.alt_amsl_m
        if not self._baro_initialised:
            self._bb = s.pressure_altitude_m - (alt0 - past[2][2])
            self._baro_initialised = True
            return
        innov = s.pressure_altitude_m - (alt0 - past[2][2] + self._bb)
        age = past[3]
        h: tuple[tuple[int, float], ...] = ((POS + 2, -1.0), (BB, 1.0))
        if age > 0.0:
            h = ((POS + 2, -1.0), (VEL + 2, age), (BB, 1.0))
        _, self._ratios["baro"] = self._fuse_group([(h, innov, self.params.baro_noise_m**2)], self.params.baro_gate_sd)

    def feed_mag(self, s: MagSample) -> None:
        """Fuse the magnetic heading (tilt-compensated with the estimated roll and pitch)."""
        if not self._finite(s[1:]):
            return
        if not self.params.use_mag or not self.initialised:
            return
        past = self._past(s.time_us)
        if past is None:
            self.rejected_stale += 1
            return
        q = past[0]
        roll, pitch, yaw = unit_quaternion_to_euler(*q)
        heading = heading_from_mag(
            (s.field_x_gauss, s.field_y_gauss, s.field_z_gauss), roll, pitch, self.params.mag_declination_rad
        )
        if not self.yaw_aligned:  # set yaw from the first heading, keep roll and pitch
            self._set_yaw(heading - yaw)
            return
        _, self._ratios["heading"] = self._fuse_yaw(q, heading, self.params.mag_heading_noise_rad**2)

    # ------------------------------------------------------------------ output

    @property
    def position_aiding_lost(self) -> bool:
        """No position or velocity fused for longer than ``aiding_timeout_s`` (cheap; for failsafes)."""
        if self._time_us is None or self._last_aid_us is None:
            return True
        return (self._time_us - self._last_aid_us) * 1e-6 > self.params.aiding_timeout_s

    def status(self) -> EstimatorStatus:
        t = self._time_us if self._time_us is not None else 0
        since = math.inf if self._last_aid_us is None or self._time_us is None else (t - self._last_aid_us) * 1e-6
        lost = self.position_aiding_lost
        r = self._ratios
        return EstimatorStatus(
            time_us=t,
            initialised=self.initialised,
            yaw_aligned=self.yaw_aligned,
            position_initialised=self.position_initialised,
            position_aiding_lost=lost,
            horizontal_position_valid=self.position_initialised and since <= self.params.dead_reckoning_limit_s,
            time_since_aiding_s=since,
            gyro_bias_rad_s=(self._bg[0], self._bg[1], self._bg[2]),
            accel_bias_m_s2=(self._ba[0], self._ba[1], self._ba[2]),
            baro_bias_m=self._bb,
            covariance_diagonal=tuple(np.diag(self.P).tolist()),
            gnss_position_test_ratio=r["gnss_pos"],
            gnss_velocity_test_ratio=r["gnss_vel"],
            vision_position_test_ratio=r["vis_pos"],
            vision_yaw_test_ratio=r["vis_yaw"],
            baro_test_ratio=r["baro"],
            heading_test_ratio=r["heading"],
            gnss_fix_ok=self._gnss_fix_ok,
            position_resets=self.position_resets,
            rejected_stale=self.rejected_stale,
        )

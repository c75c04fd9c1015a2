"""The error-state EKF's prediction: the nominal state, its strapdown propagation and the covariance prediction.

Plain float math at the IMU rate (numpy only for the 16 x 16 covariance, once
per ``predict_period_s``).  :class:`Strapdown` holds the nominal state (q of
R_B->W, v and p in NED, the IMU biases, the baro offset), the error-state
covariance P and the buffer of past states; it integrates the IMU
(:meth:`Strapdown.feed_imu`), injects corrections (:meth:`Strapdown._apply`)
and reads the estimate out (:meth:`Strapdown.state`).  The measurements that
correct it are fused by :class:`autopilot.estimator.ekf.Estimator`, its
subclass.  Equations: docs/estimator.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from autopilot.estimator.attitude import Quat, Vec3, dcm, normalise, quat_exp
from autopilot.estimator.history import StateHistory
from autopilot.estimator.params import EstimatorParams
from dscquad.conventions import euler_to_quaternion, quat_mul, unit_quaternion_to_euler
from dscquad.geo import GeoOrigin
from dscquad.sensor_types import ImuSample
from dscquad.types import VehicleState

N_STATES = 16
ATT, VEL, POS, BG, BA, BB = 0, 3, 6, 9, 12, 15
STATE_NAMES: tuple[str, ...] = (
    "att_x",
    "att_y",
    "att_z",
    "v_north",
    "v_east",
    "v_down",
    "north",
    "east",
    "down",
    "gyro_bias_x",
    "gyro_bias_y",
    "gyro_bias_z",
    "accel_bias_x",
    "accel_bias_y",
    "accel_bias_z",
    "baro_bias",
)
"""The error states, in covariance order (attitude error in the world frame, rad)."""

_MAX_IMU_GAP_US = 100_000
"""A longer gap between IMU samples is not integrated (the filter re-anchors)."""


class Strapdown:
    """The nominal state and its covariance, propagated on the IMU; corrected by the subclass's fusion."""

    def __init__(self, params: EstimatorParams, origin: GeoOrigin) -> None:
        self.params = params
        self.origin = origin
        self._g = params.gravity_m_s2
        p = params
        self._q_att = p.gyro_noise_rad_s_rt_hz**2
        self._q_vel = p.accel_noise_m_s2_rt_hz**2
        self._q_bg = p.gyro_bias_noise_rad_s2_rt_hz**2
        self._q_ba = p.accel_bias_noise_m_s3_rt_hz**2
        self._q_bb = p.baro_bias_noise_m_rt_s**2
        self._max_delay_us = round(p.max_delay_s * 1e6)
        self._predict_us = round(p.predict_period_s * 1e6)
        self._phi = np.eye(N_STATES)
        self._diag = np.arange(N_STATES)
        self.P = np.zeros((N_STATES, N_STATES))
        # Nominal state.
        self._q: Quat = (1.0, 0.0, 0.0, 0.0)
        self._v = [0.0, 0.0, 0.0]
        self._p = [0.0, 0.0, 0.0]
        self._bg = [0.0, 0.0, 0.0]
        self._ba = [0.0, 0.0, 0.0]
        self._bb = 0.0
        self._baro_initialised = False
        # IMU bookkeeping.
        self._time_us: int | None = None
        self._gyro_prev: Vec3 = (0.0, 0.0, 0.0)
        self._accel_last: Vec3 = (0.0, 0.0, 0.0)
        self._acc_dt_us = 0
        self._acc_dv = [0.0, 0.0, 0.0]
        # Corrections applied so far (p, v, theta), so buffered past states can be brought up to date.
        self._history = StateHistory(self._max_delay_us)
        # What the nominal state has been initialised from (the aiding sensors' fusion sets the last two).
        self.initialised = False
        self.yaw_aligned = False
        self.position_initialised = False
        self.rejected_nonfinite = 0
        """Samples with a non-finite measurement, dropped at the entry (docs/reliability.md, "Non-finite input")."""

    # ------------------------------------------------------------------ set-up

    def _reset_covariance(self) -> None:
        p = self.params
        sd = (
            [p.init_attitude_sd_rad] * 3
            + [p.init_velocity_sd_m_s] * 3
            + [p.init_position_sd_m] * 3
            + [p.init_gyro_bias_sd_rad_s] * 3
            + [p.init_accel_bias_sd_m_s2] * 3
            + [p.init_baro_bias_sd_m]
        )
        self.P = np.diag(np.square(sd))

    def initialise(self, state: VehicleState) -> None:
        """Start from ``state`` (biases zero, covariance from the ``init_*`` SDs)."""
        self._q = normalise(euler_to_quaternion(state.roll_rad, state.pitch_rad, state.yaw_rad))
        self._v = [state.v_north_m_s, state.v_east_m_s, state.v_down_m_s]
        self._p = [state.north_m, state.east_m, state.down_m]
        self._bg = [0.0, 0.0, 0.0]
        self._ba = [0.0, 0.0, 0.0]
        self._bb = 0.0
        self._baro_initialised = False
        self._reset_covariance()
        self._time_us = state.time_us
        self._gyro_prev = (state.omega_x_rad_s, state.omega_y_rad_s, state.omega_z_rad_s)
        r = dcm(self._q)  # until the first IMU sample: the specific force of an unaccelerated vehicle
        self._accel_last = (-self._g * r[6], -self._g * r[7], -self._g * r[8])
        self._history.clear()
        self._push_buffer(state.time_us)
        self.initialised = self.yaw_aligned = self.position_initialised = True

    # ------------------------------------------------------------------ IMU

    def feed_imu(self, s: ImuSample) -> None:
        """Propagate the nominal state to ``s.time_us`` (strapdown) and, every predict period, the covariance."""
        if not self._finite(s[1:]):
            return
        gyro = (s.gyro_x_rad_s, s.gyro_y_rad_s, s.gyro_z_rad_s)
        accel = (s.accel_x_m_s2, s.accel_y_m_s2, s.accel_z_m_s2)
        if not self.initialised:
            self._align_tilt(s.time_us, gyro, accel)
            return
        assert self._time_us is not None
        dt_us = s.time_us - self._time_us
        if dt_us <= 0:
            return  # not newer: nothing to integrate
        self._accel_last = accel
        if dt_us > _MAX_IMU_GAP_US:
            self._time_us, self._gyro_prev = s.time_us, gyro
            self._push_buffer(s.time_us)
            return
        dt = dt_us * 1e-6
        bgx, bgy, bgz = self._bg
        g0, g1 = self._gyro_prev, gyro
        w0x, w0y, w0z = g0[0] - bgx, g0[1] - bgy, g0[2] - bgz
        w1x, w1y, w1z = g1[0] - bgx, g1[1] - bgy, g1[2] - bgz
        wx, wy, wz = 0.5 * (w0x + w1x), 0.5 * (w0y + w1y), 0.5 * (w0z + w1z)
        # Rotation vector: trapezoidal rate + coning correction (1/12) w0 x w1 dt^2.
        c = dt * dt / 12.0
        rx = wx * dt + c * (w0y * w1z - w0z * w1y)
        ry = wy * dt + c * (w0z * w1x - w0x * w1z)
        rz = wz * dt + c * (w0x * w1y - w0y * w1x)
        ba = self._ba
        fx, fy, fz = accel[0] - ba[0], accel[1] - ba[1], accel[2] - ba[2]
        # Velocity increment in the start frame: f dt + (dt^2 / 2) w x f (attitude change within the interval).
        h = 0.5 * dt
        ux = (fx + h * (wy * fz - wz * fy)) * dt
        uy = (fy + h * (wz * fx - wx * fz)) * dt
        uz = (fz + h * (wx * fy - wy * fx)) * dt
        r = dcm(self._q)
        dvn = r[0] * ux + r[1] * uy + r[2] * uz
        dve = r[3] * ux + r[4] * uy + r[5] * uz
        dvd = r[6] * ux + r[7] * uy + r[8] * uz
        self._q = normalise(quat_mul(self._q, quat_exp(rx, ry, rz)))
        v, pos = self._v, self._p
        gdt = self._g * dt
        if self.position_initialised:
            pos[0] += (v[0] + 0.5 * dvn) * dt
            pos[1] += (v[1] + 0.5 * dve) * dt
            pos[2] += (v[2] + 0.5 * (dvd + gdt)) * dt
            v[0] += dvn
            v[1] += dve
            v[2] += dvd + gdt
        acc = self._acc_dv
        acc[0] += dvn
        acc[1] += dve
        acc[2] += dvd
        self._acc_dt_us += dt_us
        self._time_us = s.time_us
        self._gyro_prev = gyro
        if self._acc_dt_us >= self._predict_us:
            self._predict_covariance()
        self._push_buffer(s.time_us)

    def _finite(self, values: Sequence[float]) -> bool:
        """The entry guard of every measurement: all finite, else counted in ``rejected_nonfinite`` (the gate's
        ``ratio > 1`` is false for NaN, so one NaN sample would otherwise poison the state for good)."""
        total = sum(values)
        if total - total == 0.0 or all(map(math.isfinite, values)):  # (the sum of finite values may overflow)
            return True
        self.rejected_nonfinite += 1
        return False

    def _align_tilt(self, time_us: int, gyro: Vec3, accel: Vec3) -> None:
        fx, fy, fz = accel
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if not 0.5 * self._g <= norm <= 1.5 * self._g:
            return  # not at rest (or in free fall): wait for a usable sample
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.hypot(fy, fz))
        self._q = normalise(euler_to_quaternion(roll, pitch, 0.0))
        self._reset_covariance()
        self._time_us, self._gyro_prev, self._accel_last = time_us, gyro, accel
        self._history.clear()
        self._push_buffer(time_us)
        self.initialised = True

    def _push_buffer(self, time_us: int) -> None:
        v, p = self._v, self._p
        self._history.push(time_us, self._q, (v[0], v[1], v[2]), (p[0], p[1], p[2]))

    def _predict_covariance(self) -> None:
        """P <- Phi P Phi^T + Q over the accumulated interval T (first order in T, plus the T^2 couplings)."""
        t = self._acc_dt_us * 1e-6
        an, ae, ad = (x / t for x in self._acc_dv)  # mean specific force, world frame
        r = np.array(dcm(self._q)).reshape(3, 3)
        ax = np.array([[0.0, -ad, ae], [ad, 0.0, -an], [-ae, an, 0.0]])  # [a]x
        phi = self._phi
        rt = r * t
        axt = ax * t
        phi[ATT:VEL, BG:BA] = -rt
        phi[VEL:POS, ATT:VEL] = -axt
        phi[VEL:POS, BG:BA] = 0.5 * (axt @ rt)
        phi[VEL:POS, BA:BB] = -rt
        phi[POS:BG, VEL:POS] = np.eye(3) * t
        phi[POS:BG, ATT:VEL] = -0.5 * t * axt
        phi[POS:BG, BA:BB] = -0.5 * t * rt
        P = phi @ self.P @ phi.T
        q = P[self._diag, self._diag]
        q[ATT:VEL] += self._q_att * t
        q[VEL:POS] += self._q_vel * t
        q[POS:BG] += self._q_vel * t * t * t / 3.0
        q[BG:BA] += self._q_bg * t
        q[BA:BB] += self._q_ba * t
        q[BB] += self._q_bb * t
        P[self._diag, self._diag] = q
        self.P = 0.5 * (P + P.T)
        self._acc_dt_us = 0
        self._acc_dv = [0.0, 0.0, 0.0]

    # ------------------------------------------------------------------ corrections

    def _past(self, time_us: int) -> tuple[Quat, Vec3, Vec3, float] | None:
        """(q, v, p, now - t) of the buffered state at ``time_us``, brought up to date; None if too old."""
        assert self._time_us is not None
        age_us = self._time_us - time_us
        if age_us <= 0:
            return self._q, (self._v[0], self._v[1], self._v[2]), (self._p[0], self._p[1], self._p[2]), 0.0
        if age_us > self._max_delay_us:
            return None
        past = self._history.at(time_us)
        if past is None:
            return None
        t, q, v, p = past
        return q, v, p, (self._time_us - t) * 1e-6

    def _apply(self, dx: np.ndarray) -> None:
        """Inject an error-state correction into the nominal state (and remember it for the buffer)."""
        d = dx.tolist()
        p, v = self._p, self._v
        for i in range(3):
            p[i] += d[POS + i]
            v[i] += d[VEL + i]
        self._history.moved(
            (d[POS], d[POS + 1], d[POS + 2]), (d[VEL], d[VEL + 1], d[VEL + 2]), (d[ATT], d[ATT + 1], d[ATT + 2])
        )
        self._q = normalise(quat_mul(quat_exp(d[ATT], d[ATT + 1], d[ATT + 2]), self._q))
        lg, la = self.params.gyro_bias_limit_rad_s, self.params.accel_bias_limit_m_s2
        for i in range(3):
            self._bg[i] = min(max(self._bg[i] + d[BG + i], -lg), lg)
            self._ba[i] = min(max(self._ba[i] + d[BA + i], -la), la)
        self._bb += d[BB]

    # ------------------------------------------------------------------ output

    @property
    def time_us(self) -> int | None:
        """Time of the last IMU sample integrated (None before the first)."""
        return self._time_us

    def state(self, time_us: int | None = None) -> VehicleState:
        """The estimate as the paper's 12 states; body rates are the last gyro sample minus the bias.

        ``time_us`` later than the last IMU sample extrapolates (for a control
        step between IMU samples): rates held, attitude turned by them, velocity
        and position with the last specific force.  The IMU should run at the
        control rate (docs/estimator.md has the figures when it does not).
        """
        t0 = self._time_us if self._time_us is not None else 0
        t = t0 if time_us is None else time_us
        g, bg = self._gyro_prev, self._bg
        w = (g[0] - bg[0], g[1] - bg[1], g[2] - bg[2])
        q, v, p = self._q, self._v, self._p
        dt = (t - t0) * 1e-6
        if dt > 0.0 and self.initialised:
            a, ba = self._accel_last, self._ba
            f = (a[0] - ba[0], a[1] - ba[1], a[2] - ba[2])
            r = dcm(q)
            acc = (
                r[0] * f[0] + r[1] * f[1] + r[2] * f[2],
                r[3] * f[0] + r[4] * f[1] + r[5] * f[2],
                r[6] * f[0] + r[7] * f[1] + r[8] * f[2] + self._g,
            )
            if self.position_initialised:
                p = [p[i] + (v[i] + 0.5 * acc[i] * dt) * dt for i in range(3)]
                v = [v[i] + acc[i] * dt for i in range(3)]
            q = normalise(quat_mul(q, quat_exp(w[0] * dt, w[1] * dt, w[2] * dt)))
        roll, pitch, yaw = unit_quaternion_to_euler(*q)
        return VehicleState(t, p[0], p[1], p[2], roll, pitch, yaw, v[0], v[1], v[2], w[0], w[1], w[2])

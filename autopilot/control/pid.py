"""A PX4-style PID cascade (mc_pos_control -> mc_att_control -> mc_rate_control) as a pure object.

The structure and the saturation logic follow PX4 v1.14 line by line
(sources in docs/controllers.md); the units are physical (N, N m, rad/s^2)
instead of PX4's normalised thrust and torque, and the gains are scaled to this
airframe and tuned for eq. 15 (:class:`PidGains`, docs/controllers.md)::

    position P (+ velocity feed-forward)          PositionControl::_positionControl
    velocity PID (+ acceleration feed-forward)    PositionControl::_velocityControl
    acceleration -> thrust vector, tilt limit     PositionControl::_accelerationControl
    vertical-priority thrust saturation, ARW      PositionControl::_velocityControl
    thrust vector + yaw -> attitude setpoint      ControlMath::bodyzToAttitude
    quaternion attitude P, yaw weight, yaw FF     AttitudeControl::update
    body-rate PID, I anti-windup                  RateControl::update / updateIntegral
    torque = I * angular-acceleration demand; U2 = tau_x / l, U3 = tau_y / l, U4 = tau_z -> allocate

Departures from PX4, each because this SITL has no such part: the velocity and
body-rate derivatives are first-order low-passed finite differences of the
measured state (PX4's BlockDerivative; PX4 filters the gyro derivative with a
second-order filter), the hover thrust is the nominal model's m g (no hover
thrust estimator), and all loops run at the control rate (500 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from autopilot.control.base import ControlOutput, allocate, applied_u
from autopilot.control.declaration import ControllerDeclaration, builtin
from autopilot.control.filters import butterworth2_coefficients, butterworth2_rest, butterworth2_step
from autopilot.control.hover_thrust import HoverThrustEstimator, HteParams
from autopilot.control.pid_stages import attitude_setpoint, rate_setpoint, thrust_setpoint
from autopilot.control.px4_math import constrain_xy
from dscquad.parameters import check, param
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState

#: RateControl::updateIntegral: the I term fades with the rate error (400 deg/s gives zero).
_I_FACTOR_RATE_RAD_S = math.radians(400.0)


@dataclass(frozen=True)
class PidGains:
    """Gains and limits of the cascade; the PX4 parameter each comes from is in docs/controllers.md.

    Defaults: PX4's defaults scaled to this airframe with PX4's filters and hover-thrust estimator,
    then tuned loop by loop for stability margins (docs/controllers.md, ``docs/tune_pid_margins.py``);
    ``PidController.presets["eq15-k2.75"]`` is the first tuning (``docs/tune_pid.py``).
    """

    # mc_pos_control: position P, velocity PID (PX4: MPC_XY_P, MPC_Z_P, MPC_*_VEL_*_ACC, MPC_VELD_LP)
    pos_xy_p: float = param("1/s", 0.0, 50.0, "horizontal position P (MPC_XY_P)", 1.853)
    pos_z_p: float = param("1/s", 0.0, 50.0, "vertical position P (MPC_Z_P)", 1.95)
    vel_xy_p: float = param("1/s", 0.0, 100.0, "horizontal velocity P (MPC_XY_VEL_P_ACC)", 5.04, lo_open=True)
    vel_xy_i: float = param("1/s^2", 0.0, 1000.0, "horizontal velocity I (MPC_XY_VEL_I_ACC)", 3.136)
    vel_xy_d: float = param("-", 0.0, 10.0, "horizontal velocity D, on the acceleration (MPC_XY_VEL_D_ACC)", 0.2)
    vel_z_p: float = param("1/s", 0.0, 100.0, "vertical velocity P (MPC_Z_VEL_P_ACC)", 11.2)
    vel_z_i: float = param("1/s^2", 0.0, 1000.0, "vertical velocity I (MPC_Z_VEL_I_ACC)", 15.68)
    vel_z_d: float = param("-", 0.0, 10.0, "vertical velocity D (MPC_Z_VEL_D_ACC)", 0.0)
    vel_deriv_lp_hz: float = param(
        "Hz", 0.0, 250.0, "low-pass cut-off of the velocity derivative (MPC_VELD_LP)", 5.0, lo_open=True
    )
    vel_xy_max_m_s: float = param("m/s", 0.0, 100.0, "horizontal speed limit (MPC_XY_VEL_MAX)", 12.0, lo_open=True)
    vel_up_max_m_s: float = param("m/s", 0.0, 100.0, "climb-rate limit (MPC_Z_VEL_MAX_UP)", 3.0, lo_open=True)
    vel_down_max_m_s: float = param("m/s", 0.0, 100.0, "descent-rate limit (MPC_Z_VEL_MAX_DN)", 1.5, lo_open=True)
    # Thrust vector (MPC_TILTMAX_AIR, MPC_THR_MIN, MPC_THR_MAX, MPC_THR_XY_MARG, MPC_ACC_DECOUPLE)
    tilt_max_rad: float = param("rad", 0.0, 1.55, "tilt limit (MPC_TILTMAX_AIR)", math.radians(45.0), lo_open=True)
    thrust_min_frac: float = param("of 4 k_f w_max^2", 0.0, 1.0, "least collective thrust (MPC_THR_MIN)", 0.12)
    thrust_max_frac: float = param(
        "of 4 k_f w_max^2", 0.0, 1.0, "greatest collective thrust (MPC_THR_MAX)", 1.0, lo_open=True
    )
    thrust_xy_margin_frac: float = param(
        "of 4 k_f w_max^2", 0.0, 1.0, "horizontal thrust kept when the vertical saturates (MPC_THR_XY_MARG)", 0.3
    )
    acc_decouple: bool = field(
        default=True, metadata={"doc": "tilt from the horizontal acceleration with 1 g vertical (MPC_ACC_DECOUPLE)"}
    )
    """MPC_ACC_DECOUPLE: tilt from the horizontal acceleration with 1 g vertical (PX4 default true)."""
    # mc_att_control (MC_ROLL_P, MC_PITCH_P, MC_YAW_P, MC_YAW_WEIGHT, MC_*RATE_MAX)
    att_roll_p: float = param("1/s", 0.0, 200.0, "roll attitude P (MC_ROLL_P)", 12.68)
    att_pitch_p: float = param("1/s", 0.0, 200.0, "pitch attitude P (MC_PITCH_P)", 12.68)
    att_yaw_p: float = param("1/s", 0.0, 200.0, "yaw attitude P (MC_YAW_P)", 5.46)
    att_yaw_weight: float = param("-", 0.0, 1.0, "yaw weight of the attitude error (MC_YAW_WEIGHT)", 0.4, lo_open=True)
    rate_roll_max_rad_s: float = param(
        "rad/s", 0.0, 100.0, "roll-rate setpoint limit (MC_ROLLRATE_MAX)", math.radians(220.0), lo_open=True
    )
    rate_pitch_max_rad_s: float = param(
        "rad/s", 0.0, 100.0, "pitch-rate setpoint limit (MC_PITCHRATE_MAX)", math.radians(220.0), lo_open=True
    )
    rate_yaw_max_rad_s: float = param(
        "rad/s", 0.0, 100.0, "yaw-rate setpoint limit (MC_YAWRATE_MAX)", math.radians(200.0), lo_open=True
    )
    # mc_rate_control, in angular acceleration (rad/s^2) = PX4's normalised torque x this airframe's
    # torque authority / inertia (MC_*RATE_P/I/D, MC_*R_INT_LIM, IMU_DGYRO_CUTOFF)
    rate_roll_p: float = param("1/s", 0.0, 2000.0, "roll-rate P (MC_ROLLRATE_P)", 45.91)
    rate_roll_i: float = param("1/s^2", 0.0, 1e5, "roll-rate I (MC_ROLLRATE_I)", 116.3)
    rate_roll_d: float = param("-", 0.0, 10.0, "roll-rate D, on the angular acceleration (MC_ROLLRATE_D)", 0.4832)
    rate_roll_int_lim_rad_s2: float = param("rad/s^2", 0.0, 1e4, "roll-rate integrator limit (MC_RR_INT_LIM)", 48.32)
    rate_pitch_p: float = param("1/s", 0.0, 2000.0, "pitch-rate P (MC_PITCHRATE_P)", 45.91)
    rate_pitch_i: float = param("1/s^2", 0.0, 1e5, "pitch-rate I (MC_PITCHRATE_I)", 116.3)
    rate_pitch_d: float = param("-", 0.0, 10.0, "pitch-rate D (MC_PITCHRATE_D)", 0.4832)
    rate_pitch_int_lim_rad_s2: float = param("rad/s^2", 0.0, 1e4, "pitch-rate integrator limit (MC_PR_INT_LIM)", 48.32)
    rate_yaw_p: float = param("1/s", 0.0, 2000.0, "yaw-rate P (MC_YAWRATE_P)", 30.61)
    rate_yaw_i: float = param("1/s^2", 0.0, 1e5, "yaw-rate I (MC_YAWRATE_I)", 29.08)
    rate_yaw_d: float = param("-", 0.0, 10.0, "yaw-rate D (MC_YAWRATE_D)", 0.0)
    rate_yaw_int_lim_rad_s2: float = param("rad/s^2", 0.0, 1e4, "yaw-rate integrator limit (MC_YR_INT_LIM)", 24.16)
    rate_deriv_lp_hz: float = param(
        "Hz", 0.0, 250.0, "low-pass cut-off of the body-rate derivative (IMU_DGYRO_CUTOFF)", 30.0, lo_open=True
    )
    dgyro_butterworth: bool = field(
        default=True,
        metadata={
            "doc": "D-term filter: PX4's 2nd-order Butterworth (1) or the first-order one of preset eq15-k2.75 (0)"
        },
    )
    """The D-term filter: PX4's second-order Butterworth (True) or a first-order low-pass (the old tuning)."""
    # The gyro filter and the hover-thrust estimator (sensors / mc_hover_thrust_estimator; docs/controllers.md)
    gyro_cutoff_hz: float = param(
        "Hz", 0.0, 1000.0, "gyro low-pass cut-off, 2nd-order Butterworth, 0 = off (IMU_GYRO_CUTOFF)", 40.0
    )
    use_hte: bool = field(default=True, metadata={"doc": "use the hover-thrust estimator's estimate (MPC_USE_HTE)"})
    """MPC_USE_HTE: the position controller's hover thrust from the estimator (PX4 default 1)."""
    hte_ht_noise: float = param("1/s", 0.0001, 1.0, "hover thrust process noise (HTE_HT_NOISE)", 0.0036)
    hte_acc_gate: float = param("SD", 1.0, 10.0, "gate of the acceleration fusion (HTE_ACC_GATE)", 3.0)
    hte_ht_err_init: float = param("-", 0.0, 1.0, "initial 1-sigma hover thrust error (HTE_HT_ERR_INIT)", 0.1)
    hte_thr_range: float = param("-", 0.01, 0.4, "range of the estimate about the nominal (HTE_THR_RANGE)", 0.2)
    hte_vxy_thr_m_s: float = param("m/s", 1.0, 20.0, "speed above which R grows (HTE_VXY_THR)", 10.0)
    hte_vz_thr_m_s: float = param("m/s", 1.0, 10.0, "climb rate above which R grows (HTE_VZ_THR)", 2.0)

    def __post_init__(self) -> None:
        check(self)
        for name in ("acc_decouple", "dgyro_butterworth", "use_hte"):
            if not isinstance(getattr(self, name), bool):
                from dscquad.parameters import ParamError

                raise ParamError(f"{name} = {getattr(self, name)!r}: expected true or false")


def _lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """BlockLowPass: y <- a x + (1 - a) y with a = b / (1 + b), b = 2 pi f dt."""
    b = 2.0 * math.pi * cutoff_hz * dt
    return b / (1.0 + b)


@builtin(
    ControllerDeclaration(
        kind="pid",
        title="PX4 v1.14's cascade (position P, velocity PID, attitude P, rate PID), tuned for eq. 15",
        colour="tab:orange",
        param_prefix="PID",
        order=40,
        terms="- (no model inversion)",
    )
)
class PidController:
    """PX4's multicopter position -> attitude -> rate cascade on this vehicle (docs/controllers.md)."""

    kind: ClassVar[str] = "pid"
    Gains: ClassVar[type] = PidGains
    #: Named gain sets (``[controller] preset = "eq15-k2.75"``): the default (margins) and the first
    #: tuning, which the figures made before the hover-thrust estimator and the filters were flown with.
    presets: ClassVar[dict[str, PidGains]] = {}
    signal_names: ClassVar[tuple[str, ...]] = (
        "vel_sp_north_m_s",
        "vel_sp_east_m_s",
        "vel_sp_down_m_s",
        "acc_sp_north_m_s2",
        "acc_sp_east_m_s2",
        "acc_sp_down_m_s2",
        "rate_sp_x_rad_s",
        "rate_sp_y_rad_s",
        "rate_sp_z_rad_s",
        "vel_int_north_m_s2",
        "vel_int_east_m_s2",
        "vel_int_down_m_s2",
        "rate_int_x_rad_s2",
        "rate_int_y_rad_s2",
        "rate_int_z_rad_s2",
        "rate_filt_x_rad_s",
        "rate_filt_y_rad_s",
        "rate_filt_z_rad_s",
        "hover_thrust_frac",
    )

    def __init__(self, model: QuadrotorParams, gains: PidGains) -> None:
        self.model = model
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        """Integrators and derivative filters to zero, no previous step, no saturation."""
        self._last_time_us: int | None = None
        # Integrators as used by the current step, and as updated with its errors: PX4 integrates after
        # the output; here the update is committed when the next, newer state arrives, so that a state
        # answered twice gets the same answer and an older one is not integrated.
        self._vel_int = self._vel_int_next = (0.0, 0.0, 0.0)
        self._rate_int = self._rate_int_next = (0.0, 0.0, 0.0)
        self._vel_prev = (0.0, 0.0, 0.0)
        self._vel_dot = [0.0, 0.0, 0.0]
        self._rate_prev = (0.0, 0.0, 0.0)
        self._rate_dot = [0.0, 0.0, 0.0]
        self._sat_pos = (False, False, False)
        self._sat_neg = (False, False, False)
        self._make_filters()

    def _make_filters(self) -> None:
        """The gyro and D-term filters (IMU_GYRO_CUTOFF, IMU_DGYRO_CUTOFF) and the hover-thrust estimator."""
        g, m = self.gains, self.model
        # The Butterworth filters' delay elements (d1, d2) per axis, plain floats (a linearizer finds them),
        # set to the first rates' rest state once the first interval gives the coefficients.
        self._gyro_z: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._dgyro_z: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._filters_started = False
        self._coeffs: dict[tuple[float, float], tuple[float, float, float, float, float] | None] = {}
        self._rate_filt = (0.0, 0.0, 0.0)
        u1_full = 4.0 * m.k_f_n_s2 * m.omega_max_rad_s**2
        params = HteParams(
            g.hte_ht_noise, g.hte_acc_gate, g.hte_ht_err_init, g.hte_thr_range, g.hte_vxy_thr_m_s, g.hte_vz_thr_m_s
        )
        self._hte = HoverThrustEstimator(params, m.mass_kg * m.g_m_s2 / u1_full)
        self._thrust_applied_n = m.mass_kg * m.g_m_s2  # the collective thrust the last command gave
        self._t_hover_n = m.mass_kg * m.g_m_s2  # the hover thrust the position controller uses
        self._acc_sp_down = 0.0

    def set_gains(self, gains: PidGains) -> None:
        """Takes effect on the next step; integrators are kept, the filters and the estimator restart
        when their parameters change (PX4 rebuilds them on a parameter update)."""
        old, self.gains = self.gains, gains
        keys = ("gyro_cutoff_hz", "rate_deriv_lp_hz", "hte_ht_noise", "hte_acc_gate", "hte_ht_err_init")
        if any(getattr(old, k) != getattr(gains, k) for k in keys + ("hte_thr_range", "hte_vxy_thr_m_s")):
            self._make_filters()

    def set_model(self, model: QuadrotorParams) -> None:
        """A new nominal model (hover thrust, inertia, thrust limits); takes effect on the next step."""
        self.model = model

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        m = self.model
        g = self.gains
        grav = m.g_m_s2
        (_, n, e, d, phi, th, psi, vn, ve, vd, p, q, r) = state
        last = self._last_time_us
        dt = (state.time_us - last) * 1e-6 if last is not None and state.time_us > last else 0.0
        advance = last is None or dt > 0.0
        if advance:
            self._last_time_us = state.time_us
        if dt > 0.0:
            self._vel_int, self._rate_int = self._vel_int_next, self._rate_int_next
            self._update_hover_thrust(state, dt)

        # --- PositionControl::_positionControl: P on position plus the velocity feed-forward.
        pv_n = g.pos_xy_p * (ref.north_m - n)
        pv_e = g.pos_xy_p * (ref.east_m - e)
        vs_n, vs_e = constrain_xy(pv_n, pv_e, ref.v_north_m_s, ref.v_east_m_s, g.vel_xy_max_m_s)
        vs_d = ref.v_down_m_s + g.pos_z_p * (ref.down_m - d)
        vs_d = min(max(vs_d, -g.vel_up_max_m_s), g.vel_down_max_m_s)
        vdot = self._velocity_derivative(dt, advance, vn, ve, vd)

        # --- PositionControl::_velocityControl: PID on velocity plus the acceleration feed-forward.
        vi = self._vel_int
        ac_n = ref.a_north_m_s2 + g.vel_xy_p * (vs_n - vn) + vi[0] - g.vel_xy_d * vdot[0]
        ac_e = ref.a_east_m_s2 + g.vel_xy_p * (vs_e - ve) + vi[1] - g.vel_xy_d * vdot[1]
        ac_d = ref.a_down_m_s2 + g.vel_z_p * (vs_d - vd) + vi[2] - g.vel_z_d * vdot[2]

        # --- PositionControl::_accelerationControl and the saturations: the thrust vector.
        u1_full = 4.0 * m.k_f_n_s2 * m.omega_max_rad_s**2
        tx, ty, tz, raw, limited, ev_n, ev_e, ev_d = thrust_setpoint(
            g, u1_full, self._t_hover_n, grav, ac_n, ac_e, ac_d, vs_n - vn, vs_e - ve, vs_d - vd
        )
        if advance:
            self._acc_sp_down = ac_d
            vz = min(max(vi[2] + ev_d * g.vel_z_i * dt, -grav), grav)  # limit thrust integral
            self._vel_int_next = (vi[0] + ev_n * g.vel_xy_i * dt, vi[1] + ev_e * g.vel_xy_i * dt, vz)

        # --- ControlMath::thrustToAttitude, then AttitudeControl::update: the body-rate setpoint.
        u1, bzd, qd, theta_d, phi_d, theta_bar, phi_bar = attitude_setpoint(tx, ty, tz, raw, limited, ref.yaw_rad)
        rs_x, rs_y, rs_z = rate_setpoint(g, phi, th, psi, bzd, qd, ref.yaw_rate_rad_s)

        # --- RateControl::update: PID on the body rates, D on the measured angular acceleration.
        wdot = self._filter_rates(dt, last is None, p, q, r)
        if advance:
            self._rate_prev = (p, q, r)
        pf, qf, rf = self._rate_filt
        ri = self._rate_int
        er = (rs_x - pf, rs_y - qf, rs_z - rf)
        al_x = g.rate_roll_p * er[0] + ri[0] - g.rate_roll_d * wdot[0]
        al_y = g.rate_pitch_p * er[1] + ri[1] - g.rate_pitch_d * wdot[1]
        al_z = g.rate_yaw_p * er[2] + ri[2] - g.rate_yaw_d * wdot[2]
        if advance:
            self._integrate_rates(er, ri, dt)

        # Torque = I alpha on the nominal model; eq. 2 takes [U2 l, U3 l, U4].
        arm = m.arm_m
        u2 = m.ixx_kg_m2 * al_x / arm
        u3 = m.iyy_kg_m2 * al_y / arm
        u4 = m.izz_kg_m2 * al_z
        speeds, clipped = allocate(m, u1, u2, u3, u4)
        if advance:
            self._after_allocation(speeds, clipped, u2, u3, u4)

        return ControlOutput(
            MotorCommand(state.time_us, *speeds),
            u1,
            u2,
            u3,
            u4,
            theta_bar,
            phi_bar,
            theta_d,
            phi_d,
            clipped,
            (vs_n, vs_e, vs_d, ac_n, ac_e, ac_d, rs_x, rs_y, rs_z, vi[0], vi[1], vi[2], ri[0], ri[1], ri[2])
            + (pf, qf, rf, self._hte.hover_thrust),
        )

    def _velocity_derivative(self, dt: float, advance: bool, vn: float, ve: float, vd: float) -> list[float]:
        """BlockDerivative: a low-passed finite difference of the velocity, 0 on the first sample."""
        vdot = self._vel_dot
        if dt > 0.0:
            a = _lowpass_alpha(self.gains.vel_deriv_lp_hz, dt)
            pn, pe, pd = self._vel_prev
            vdot[0] += a * ((vn - pn) / dt - vdot[0])
            vdot[1] += a * ((ve - pe) / dt - vdot[1])
            vdot[2] += a * ((vd - pd) / dt - vdot[2])
        if advance:
            self._vel_prev = (vn, ve, vd)
        return vdot

    def _filter_rates(self, dt: float, first: bool, p: float, q: float, r: float) -> list[float]:
        """The gyro low-passed (IMU_GYRO_CUTOFF) into ``_rate_filt``, as VehicleAngularVelocity publishes it
        for P and I, and the D term's angular acceleration: the raw gyro's derivative, low-passed
        (IMU_DGYRO_CUTOFF), returned."""
        wdot = self._rate_dot
        if dt > 0.0:
            g = self.gains
            pp, pq, pr = self._rate_prev
            raw = ((p - pp) / dt, (q - pq) / dt, (r - pr) / dt)
            cg, cd = self._coefficients(g.gyro_cutoff_hz, dt), self._coefficients(g.rate_deriv_lp_hz, dt)
            z0, z1, z2, z3, z4, z5 = self._gyro_z
            if not self._filters_started:  # the gyro filter starts at rest at the first rates, the D term at 0
                self._filters_started = True
                f0, f1, f2 = self._rate_filt
                z0 = z1 = butterworth2_rest(cg, f0)
                z2 = z3 = butterworth2_rest(cg, f1)
                z4 = z5 = butterworth2_rest(cg, f2)
            f0, z0, z1 = butterworth2_step(cg, z0, z1, p)
            f1, z2, z3 = butterworth2_step(cg, z2, z3, q)
            f2, z4, z5 = butterworth2_step(cg, z4, z5, r)
            self._gyro_z = (z0, z1, z2, z3, z4, z5)
            if g.dgyro_butterworth:
                d0, d1, d2, d3, d4, d5 = self._dgyro_z
                wdot[0], d0, d1 = butterworth2_step(cd, d0, d1, raw[0])
                wdot[1], d2, d3 = butterworth2_step(cd, d2, d3, raw[1])
                wdot[2], d4, d5 = butterworth2_step(cd, d4, d5, raw[2])
                self._dgyro_z = (d0, d1, d2, d3, d4, d5)
            else:
                a = _lowpass_alpha(g.rate_deriv_lp_hz, dt)
                for i in range(3):
                    wdot[i] += a * (raw[i] - wdot[i])
            self._rate_filt = (f0, f1, f2)
        elif first:
            self._rate_filt = (p, q, r)
        return wdot

    def _integrate_rates(self, er: tuple[float, float, float], ri: tuple[float, float, float], dt: float) -> None:
        """RateControl::updateIntegral: the next rate integrators, fading with the error, not winding an
        axis the allocation saturated, within the integrator limits."""
        g = self.gains
        ki = (g.rate_roll_i, g.rate_pitch_i, g.rate_yaw_i)
        lim = (g.rate_roll_int_lim_rad_s2, g.rate_pitch_int_lim_rad_s2, g.rate_yaw_int_lim_rad_s2)
        nxt = [0.0, 0.0, 0.0]
        for i in range(3):
            err = er[i]
            if self._sat_pos[i]:  # the allocation could not give more: do not wind further
                err = min(err, 0.0)
            if self._sat_neg[i]:
                err = max(err, 0.0)
            f = err / _I_FACTOR_RATE_RAD_S
            f = max(0.0, 1.0 - f * f)
            nxt[i] = min(max(ri[i] + f * ki[i] * err * dt, -lim[i]), lim[i])
        self._rate_int_next = (nxt[0], nxt[1], nxt[2])

    def _after_allocation(
        self, speeds: tuple[float, float, float, float], clipped: bool, u2: float, u3: float, u4: float
    ) -> None:
        """The collective thrust this command gives (the estimator's next measurement model) and the per-axis
        saturation for the next integration, as the control allocator reports it."""
        m = self.model
        w1, w2, w3, w4 = speeds
        self._thrust_applied_n = m.k_f_n_s2 * (w1 * w1 + w2 * w2 + w3 * w3 + w4 * w4)  # = sum(), unrolled
        if clipped:
            a2, a3, a4 = applied_u(m, speeds)
            un = (u2 - a2, u3 - a3, u4 - a4)
            eps = 1e-9
            self._sat_pos = (un[0] > eps, un[1] > eps, un[2] > eps)
            self._sat_neg = (un[0] < -eps, un[1] < -eps, un[2] < -eps)
        else:
            self._sat_pos = self._sat_neg = (False, False, False)

    def _coefficients(self, cutoff_hz: float, dt: float) -> tuple[float, float, float, float, float] | None:
        key = (cutoff_hz, dt)
        if key not in self._coeffs:
            self._coeffs[key] = butterworth2_coefficients(cutoff_hz, dt)
        return self._coeffs[key]

    def _update_hover_thrust(self, state: VehicleState, dt: float) -> None:
        """mc_hover_thrust_estimator for the interval that just ended, then PositionControl::updateHoverThrust.

        Measurement: the vertical acceleration (up) over the interval, from the velocity derivative this
        cascade already filters (PX4: the EKF's), and the vertical part of the thrust the last command gave.
        """
        m, g = self.model, self.gains
        grav = m.g_m_s2
        if not g.use_hte:
            self._t_hover_n = m.mass_kg * grav
            return
        u1_full = 4.0 * m.k_f_n_s2 * m.omega_max_rad_s**2
        pn, pe, pd = self._vel_prev
        acc_up = -(state.v_down_m_s - pd) / dt
        thrust_up = self._thrust_applied_n * math.cos(state.roll_rad) * math.cos(state.pitch_rad) / u1_full
        v_xy = math.hypot(state.v_north_m_s, state.v_east_m_s)
        self._hte.update(dt, acc_up, thrust_up, v_xy, abs(state.v_down_m_s), grav)
        if not self._hte.valid:
            return
        t_new = self._hte.hover_thrust * u1_full
        t_old = self._t_hover_n
        if t_new != t_old:  # keep the thrust continuous: the z integrator absorbs the change
            a = self._acc_sp_down
            vi = self._vel_int
            self._vel_int = (vi[0], vi[1], vi[2] + (a - grav) * t_old / t_new + grav - a)
            self._t_hover_n = t_new


PidController.presets.update(
    {
        "margins": PidGains(),
        "eq15-k2.75": PidGains(
            pos_xy_p=2.6125, pos_z_p=2.75, vel_xy_p=4.95, vel_xy_i=3.025, vel_z_p=11.0, vel_z_i=15.125,
            vel_deriv_lp_hz=13.75, att_roll_p=17.875, att_pitch_p=17.875, att_yaw_p=7.7, rate_roll_p=66.45,
            rate_roll_i=243.6, rate_pitch_p=66.45, rate_pitch_i=243.6, rate_yaw_p=44.30, rate_yaw_i=60.91,
            rate_deriv_lp_hz=82.5, dgyro_butterworth=False, gyro_cutoff_hz=0.0, use_hte=False,
        ),
    }
)  # fmt: skip

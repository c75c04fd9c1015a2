"""The paper's full quadrotor model (eq. 1-2) as a pure, clock-free object.

One step is a pipeline, as in PX4's SIH::

    read_motors -> forces_and_torques -> equations_of_motion (RK4) -> truth

``read_motors`` clips the commanded speeds to the motor limits and applies
eq. 1 to what the clipped motors give; the resulting U and the rotor speed sum
Omega are held over the step (zero-order hold), as they are across the MAVLink
link.  ``equations_of_motion`` is eq. 2 with three departures from the print,
each explained in docs/model.md:

* Euler's rigid-body term is ``-omega x (I omega)`` (the print has ``+``);
* rotational drag is ``-c_r omega|omega|`` so that it opposes the rotation;
* translational drag acts on the airspeed, ``-c_t (V - V_wind)``.

Frames and motor numbering: :mod:`dscquad.conventions`.  Sensors (noise) are
in :mod:`sitl.sensors`; this module only knows the ground truth.

The hot loop uses plain float math: numpy on 3-vectors is ~20x slower here.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, VehicleState

State12 = tuple[float, ...]
"""The 12 states of eq. 2 in its order (X, Theta, V, omega), as plain floats for the hot loop."""


class MotorInputs(NamedTuple):
    """What the motors deliver over one step (eq. 1), after clipping."""

    u1_n: float
    """Total thrust U1, N (along -z_B)."""
    u2_n: float
    """Roll force U2, N; roll torque is U2 * l."""
    u3_n: float
    """Pitch force U3, N; pitch torque is U3 * l."""
    u4_nm: float
    """Yaw torque U4, N m."""
    rotor_sum_rad_s: float
    """Omega = -w1 + w2 - w3 + w4, rad/s (signed about +z_B)."""
    clipped: bool
    """True if any commanded speed was outside [omega_min, omega_max]."""


class PlantConstants(NamedTuple):
    """The plant's constants of eq. 1-2 as the RK4 stages use them, computed once per plant.

    The one copy: :class:`QuadrotorModel` unpacks its own, and the batch twin
    (:class:`sitl.batch.BatchSimulator`) stacks one per vehicle, so the two cannot drift.
    """

    ct_m: float
    """c_t / m."""
    inv_m: float
    """1 / m."""
    g_m_s2: float
    ix: float
    iy: float
    iz: float
    cr: float
    arm: float
    rotor_inertia: float

    @classmethod
    def of(cls, p: QuadrotorParams) -> PlantConstants:
        return cls(
            p.c_t_n_s_m / p.mass_kg,
            1.0 / p.mass_kg,
            p.g_m_s2,
            p.ixx_kg_m2,
            p.iyy_kg_m2,
            p.izz_kg_m2,
            p.c_r_nm_s2,
            p.arm_m,
            p.rotor_inertia_kg_m2,
        )


class ModelDiverged(RuntimeError):
    """The state became non-finite or left the sane envelope."""


def rotation_body_to_world(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list[list[float]]:
    """R_B->W, the matrix printed under eq. 2 (Z-Y-X Euler)."""
    sf, cf = math.sin(roll_rad), math.cos(roll_rad)
    st, ct = math.sin(pitch_rad), math.cos(pitch_rad)
    sp, cp = math.sin(yaw_rad), math.cos(yaw_rad)
    return [
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ]


def euler_rate_matrix(roll_rad: float, pitch_rad: float) -> list[list[float]]:
    """R_v of eq. 2: omega_body = R_v Theta_dot."""
    sf, cf = math.sin(roll_rad), math.cos(roll_rad)
    st, ct = math.sin(pitch_rad), math.cos(pitch_rad)
    return [[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]]


def euler_rates(roll_rad: float, pitch_rad: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """Theta_dot = R_v^-1 omega (eq. 2, second line)."""
    sf, cf = math.sin(roll_rad), math.cos(roll_rad)
    ct = math.cos(pitch_rad)
    a = sf * q + cf * r
    return p + a * math.tan(pitch_rad), cf * q - sf * r, a / ct


def _clip_motor(w: float, lo: float, hi: float) -> tuple[float, bool]:
    """A commanded speed <= 0 stops the motor (disarmed, ESC timeout); NaN stops it and counts as clipped."""
    if w != w:
        return 0.0, True
    if w <= 0.0:
        return 0.0, False
    if w < lo:
        return lo, True
    if w > hi:
        return hi, True
    return w, False


def read_motors(params: QuadrotorParams, command: MotorCommand) -> MotorInputs:
    """Clip the commanded speeds to the motor limits and apply eq. 1 (for ``params.airframe``; the paper's by default).

    A speed inside [omega_min, omega_max] is applied as it is; one outside is
    clipped to the nearer limit and the step is flagged ``clipped``.  A speed of
    zero or below means the motor is stopped (not clipping).

    >>> p = QuadrotorParams()
    >>> read_motors(p, MotorCommand(0, 500.0, 500.0, 500.0, 500.0)).u1_n  # 4 k_f w^2
    10.0
    >>> read_motors(p, MotorCommand(0, 2000.0, 500.0, 500.0, 500.0)).clipped  # beyond omega_max
    True
    """
    lo, hi = params.omega_min_rad_s, params.omega_max_rad_s
    w1, w2, w3, w4 = command.speeds()
    clipped = False
    if not (lo <= w1 <= hi and lo <= w2 <= hi and lo <= w3 <= hi and lo <= w4 <= hi):
        w1, c1 = _clip_motor(w1, lo, hi)
        w2, c2 = _clip_motor(w2, lo, hi)
        w3, c3 = _clip_motor(w3, lo, hi)
        w4, c4 = _clip_motor(w4, lo, hi)
        clipped = c1 or c2 or c3 or c4
    kf, km = params.k_f_n_s2, params.k_m_nm_s2
    if not params.airframe.is_paper:  # eq. 1 for the scenario's [airframe] (dscquad/airframe.py)
        m = params.airframe.mix(kf, km, (w1, w2, w3, w4))
        return MotorInputs(m.u1_n, m.u2_n, m.u3_n, m.u4_nm, m.rotor_sum_rad_s, clipped)
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    return MotorInputs(
        u1_n=kf * (s1 + s2 + s3 + s4),  # eq. 1, row 1
        u2_n=kf * (s2 - s4),  # eq. 1, row 2
        u3_n=kf * (s1 - s3),  # eq. 1, row 3
        u4_nm=km * (s1 - s2 + s3 - s4),  # eq. 1, row 4
        rotor_sum_rad_s=-w1 + w2 - w3 + w4,  # Omega, Section III
        clipped=clipped,
    )


class QuadrotorModel:
    """Ground-truth rigid-body state stepped by fixed-step RK4.

    Pure: no I/O, no wall clock.  Time advances only through :meth:`step`.
    """

    #: Beyond these the run is declared diverged (a NaN, or a state no real flight reaches).
    MAX_POSITION_M = 1e4
    MAX_SPEED_M_S = 1e3
    MAX_RATE_RAD_S = 1e3
    MAX_TILT_RAD = math.radians(89.0)

    def __init__(
        self, params: QuadrotorParams, dt_s: float, initial: VehicleState, ground_down_m: float | None = None
    ) -> None:
        """``ground_down_m``: a ground plane at that down coordinate (None: the paper's model, no ground)."""
        if not (0.0 < dt_s <= 0.1):
            raise ValueError(f"dt_s = {dt_s!r}: expected a step in (0, 0.1] s")
        self.dt_s = dt_s
        self.dt_us = round(dt_s * 1e6)
        if abs(self.dt_us * 1e-6 - dt_s) > 1e-12:
            raise ValueError(f"dt_s = {dt_s!r}: expected a whole number of microseconds")
        self.time_us = initial.time_us
        self._x: State12 = initial.values()
        self.set_params(params)
        self.last_inputs: MotorInputs | None = None
        #: (U1, tau_x, tau_y, tau_z, h, wind) held over the last step: the inputs at the current time's left limit.
        self._held: tuple[float, float, float, float, float, tuple[float, float, float]] = (
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            (0.0, 0.0, 0.0),
        )
        self.ground_down_m = ground_down_m
        self.on_ground = ground_down_m is not None and self._x[2] >= ground_down_m
        self._contact_accel_ned = (0.0, 0.0, 0.0)
        """On the ground: the mean acceleration over the last step, (v_after - v_before) / dt (the touchdown's stop)."""

    def set_params(self, params: QuadrotorParams) -> None:
        """The plant from the next step on (a payload step changes its mass and inertia mid-flight)."""
        self.params = p = params
        # The hot loop's constants, unpacked once (the batch twin stacks the same), as a plain tuple: CPython
        # unpacks an exact tuple on its fast path, a NamedTuple on the generic one (4 unpacks per step).
        self._c: tuple[float, ...] = tuple(PlantConstants.of(p))

    @property
    def state(self) -> VehicleState:
        return VehicleState(self.time_us, *self._x)

    def forces_and_torques(self, inputs: MotorInputs) -> tuple[float, float, float, float, float]:
        """Body thrust, body torques and rotor momentum held over the step.

        Returns (U1 N, tau_x N m, tau_y N m, tau_z N m, h = I_r Omega N m s).
        """
        arm = self._c[7]
        return (
            inputs.u1_n,
            inputs.u2_n * arm,  # eq. 2: [U2 l, U3 l, U4]
            inputs.u3_n * arm,
            inputs.u4_nm,
            self._c[8] * inputs.rotor_sum_rad_s,
        )

    def step(self, command: MotorCommand, wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> MotorInputs:
        """Advance one dt with the command and wind held over the step (ZOH)."""
        inputs = read_motors(self.params, command)
        u1, tx, ty, tz, h = self.forces_and_torques(inputs)
        before = self._x
        self._x = self.equations_of_motion(before, u1, tx, ty, tz, h, wind_ned_m_s)
        if self.ground_down_m is not None:
            self._x = self.ground_contact(self._x)
            if self.on_ground:  # the contact stopped the vehicle within this step (v after = 0)
                k = 1.0 / self.dt_s
                self._contact_accel_ned = (-before[6] * k, -before[7] * k, -before[8] * k)
        self.time_us += self.dt_us
        self.last_inputs = inputs
        self._held = (u1, tx, ty, tz, h, wind_ned_m_s)
        return inputs

    def derivative(
        self, x: State12, inputs: MotorInputs, wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> State12:
        """Eq. 2's right-hand side at ``x`` with ``inputs`` and the wind held (what each RK4 stage evaluates)."""
        u1, tx, ty, tz, h = self.forces_and_torques(inputs)
        return self._derivative(x, u1, tx, ty, tz, h, *wind_ned_m_s, self._c)

    def acceleration_ned(self) -> tuple[float, float, float]:
        """V_dot (eq. 2, line 3) now, with the inputs and wind held over the step that ended now.

        This is the left limit at the current time: the command for the next step
        is not known yet when the sensors sample this state (the autopilot computes
        it from them).  Before any step the motors have delivered nothing (U = 0).

        On the ground (``on_ground``) the contact is rigid: it stops the vehicle within
        the step, so the acceleration is the step's mean, (v_after - v_before) / dt,
        with v_after = 0.  Resting, that is zero (the accelerometer reads +g up); at
        touchdown it is the stop itself (-v_touchdown / dt), which an accelerometer
        feels as the impact and a strapdown integrating the sample over the step
        turns into exactly the velocity lost (docs/sensors.md, "Ground contact").
        """
        if self.on_ground:
            return self._contact_accel_ned
        u1, tx, ty, tz, h, (wn, we, wd) = self._held
        d = self._derivative(self._x, u1, tx, ty, tz, h, wn, we, wd, self._c)
        return (d[6], d[7], d[8])

    def specific_force_body(self) -> tuple[float, float, float]:
        """What an ideal accelerometer at the CG reads now: R_B->W^T (V_dot - g), body frame FRD, m/s^2.

        At rest and level (0, 0, -g); in free fall (0, 0, 0).  See :meth:`acceleration_ned`
        for which inputs are held.
        """
        an, ae, ad = self.acceleration_ned()
        _, _, _, phi, th, psi = self._x[:6]
        r = rotation_body_to_world(phi, th, psi)
        ad -= self._c[2]
        return (
            r[0][0] * an + r[1][0] * ae + r[2][0] * ad,
            r[0][1] * an + r[1][1] * ae + r[2][1] * ad,
            r[0][2] * an + r[1][2] * ae + r[2][2] * ad,
        )

    def ground_contact(self, x: State12) -> State12:
        """Not part of the paper: a ground plane the vehicle rests on and never passes.

        Below the plane the vehicle is put back on it at rest, level, keeping
        its heading (a rigid, fully damped contact, as PX4's SIH does).  Thrust
        that exceeds the weight lifts it off on the next step.
        """
        g = self.ground_down_m
        assert g is not None
        if x[2] < g:
            self.on_ground = False
            return x
        self.on_ground = True
        return (x[0], x[1], g, 0.0, 0.0, x[5], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def equations_of_motion(
        self,
        x: State12,
        u1: float,
        tx: float,
        ty: float,
        tz: float,
        h: float,
        wind_ned_m_s: tuple[float, float, float],
    ) -> State12:
        """One classical RK4 step of eq. 2 with the inputs held constant."""
        dt = self.dt_s
        f = self._derivative
        c = self._c
        wn, we, wd = wind_ned_m_s
        k1 = f(x, u1, tx, ty, tz, h, wn, we, wd, c)
        hd = 0.5 * dt
        x2 = tuple([a + hd * b for a, b in zip(x, k1)])
        k2 = f(x2, u1, tx, ty, tz, h, wn, we, wd, c)
        x3 = tuple([a + hd * b for a, b in zip(x, k2)])
        k3 = f(x3, u1, tx, ty, tz, h, wn, we, wd, c)
        x4 = tuple([a + dt * b for a, b in zip(x, k3)])
        k4 = f(x4, u1, tx, ty, tz, h, wn, we, wd, c)
        d6 = dt / 6.0
        return tuple([a + d6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)])

    @staticmethod
    def _derivative(
        x: tuple[float, ...],
        u1: float,
        tx: float,
        ty: float,
        tz: float,
        h: float,
        wn: float,
        we: float,
        wd: float,
        c: tuple[float, ...],
    ) -> tuple[float, ...]:
        """Eq. 2 (with the departures listed in the module docstring)."""
        _, _, _, phi, th, psi, vn, ve, vd, p, q, r = x
        ct_m, inv_m, g, ix, iy, iz, cr, _, _ = c
        sf, cf = math.sin(phi), math.cos(phi)
        st, cth = math.sin(th), math.cos(th)
        sp, cp = math.sin(psi), math.cos(psi)
        a_thrust = u1 * inv_m
        # eq. 2, line 3: V_dot = g + (1/m)(-c_t (V - V_wind) - R_B->W [0 0 U1]^T)
        an = -ct_m * (vn - wn) - (cf * st * cp + sf * sp) * a_thrust
        ae = -ct_m * (ve - we) - (cf * st * sp - sf * cp) * a_thrust
        ad = g - ct_m * (vd - wd) - (cf * cth) * a_thrust
        # eq. 2, line 2: Theta_dot = R_v^-1 omega
        b = sf * q + cf * r
        # eq. 2, line 4, with Euler's term -omega x (I omega) (docs/model.md, D1)
        # and rotational drag -c_r omega|omega| (D2); gyro term -omega x (I_r Omega z_B).
        return (
            vn,
            ve,
            vd,
            p + b * st / cth,
            cf * q - sf * r,
            b / cth,
            an,
            ae,
            ad,
            ((iy - iz) * q * r - h * q - cr * p * abs(p) + tx) / ix,
            ((iz - ix) * p * r + h * p - cr * q * abs(q) + ty) / iy,
            ((ix - iy) * p * q - cr * r * abs(r) + tz) / iz,
        )

    def check_sane(self) -> None:
        """Raise ModelDiverged if the truth is non-finite or beyond sane bounds."""
        x = self._x
        if not all(math.isfinite(v) for v in x):
            raise ModelDiverged(f"non-finite state at t = {self.time_us * 1e-6:.3f} s: {x}")
        if max(abs(x[0]), abs(x[1]), abs(x[2])) > self.MAX_POSITION_M:
            raise ModelDiverged(f"position beyond {self.MAX_POSITION_M} m at t = {self.time_us * 1e-6:.3f} s")
        if max(abs(x[6]), abs(x[7]), abs(x[8])) > self.MAX_SPEED_M_S:
            raise ModelDiverged(f"speed beyond {self.MAX_SPEED_M_S} m/s at t = {self.time_us * 1e-6:.3f} s")
        if max(abs(x[9]), abs(x[10]), abs(x[11])) > self.MAX_RATE_RAD_S:
            raise ModelDiverged(f"body rate beyond {self.MAX_RATE_RAD_S} rad/s at t = {self.time_us * 1e-6:.3f} s")
        if abs(x[4]) > self.MAX_TILT_RAD:
            raise ModelDiverged(f"pitch beyond 89 deg (Euler singularity) at t = {self.time_us * 1e-6:.3f} s")

"""Integrator backstepping for the horizontal loop: the design DSC is meant to improve on.

The same cascade, model, gains (eq. 16) and sliding surfaces as
:class:`~autopilot.control.dsc.DscController`, without the DSC filters
(eq. 9/11): the attitude loop tracks the horizontal loop's virtual controls
theta_bar, phi_bar themselves, and their first and second time derivatives are
derived analytically through the model (eq. 2/17), the altitude and yaw loops'
designed closed loops and the reference's derivatives up to the fourth (snap).
That is the differentiation the paper says leads to the "explosion of terms";
:data:`TERM_COUNTS` says how many (docs/controllers.md; ``docs/controller_terms.py``
re-derives them with sympy)::

    U1 (eq. 5), U4 (eq. 5), as DscController
    X_d, Y_d --SM (eq. 6)--> nu = (tan theta_bar, tan phi_bar / cos theta_bar)   exact inversion, no small angle
             --d/dt, d2/dt2 analytically--> theta_bar, theta_bar', theta_bar''  (no filter)
             --SM on S = e' + lam e--> U3, U2 --(eq. 1 inverted)--> motor speeds

Choices (argued in docs/controllers.md):

* Altitude and yaw use eq. 5 exactly as DscController does (a test pins U1 and
  U4 equal bit for bit), so that the two controllers differ only where the
  paper's claim is.
* The horizontal inversion is written with the vertical thrust
  T_z = U1 c(phi) c(theta) instead of U1: then nu needs no small-angle
  approximation, and its derivatives do not contain the roll/pitch
  accelerations (which would hold U2, U3: an algebraic loop).  T_z and its
  derivatives follow from the altitude loop alone.
* The attitude surface is the tracking surface S = e' + lam e with
  e = theta - theta_bar (the paper's S_theta = theta' + lam e_theta only
  follows theta_d with a 1/lam lag, which DSC tolerates and backstepping does
  not need).  Its Sdot needs theta_bar'', hence the reference's snap.
* The paper's approximations are kept where DscController makes them:
  theta'' ~ omega_y', phi'' ~ omega_x' (eq. 10), psi'' ~ omega_z' (eq. 4),
  Omega from the previous command (C3), signs D2-D5 (docs/model.md).
* Saturation: with U1 clamped (C4) the derivatives are those of the
  unsaturated design; a virtual control clipped to ``max_tilt_rad`` (C1) has
  zero derivatives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from autopilot.control.base import ControlOutput, allocate, rotor_sum
from autopilot.control.declaration import ControllerDeclaration, Role, builtin
from autopilot.control.dsc import AxisGains, DscGains, smoothed_signum
from dscquad.conventions import wrap_pi
from dscquad.parameters import check, param
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState

#: Smallest vertical thrust the inversion divides by (as DscController's U1 floor).
_TZ_FLOOR_N = 1e-3

#: Additive terms after full expansion in the primitives (docs/controllers.md, "Counting the terms"),
#: as ``docs/controller_terms.py`` derives them with sympy; a test re-derives them when sympy is there.
#: ``dsc/*``: eq. 8 and eq. 11 (all DSC needs); ``paper/*``: eq. 8 differentiated along eq. 2/17;
#: ``backstepping/*``: this controller's nu1 = tan(theta_bar) and the two derivatives it evaluates.
TERM_COUNTS: dict[str, int] = {
    "dsc/theta_bar": 18,
    "dsc/theta_d_dot": 19,
    "paper/theta_bar_dot": 896,
    "paper/theta_bar_ddot": 21336,
    "backstepping/nu1": 18,
    "backstepping/nu1_dot": 806,
    "backstepping/nu1_ddot": 17096,
}


#: Eq. 16 and C1 as DscGains holds them: the one place their values are written.
_EQ16 = DscGains()

#: The factor on the horizontal gains that gives backstepping DSC's horizontal-loop bandwidth
#: (docs/controllers.md, "Matched to DSC's bandwidth"): the sensitivity bandwidth omega_B, where |S(jw)|
#: first reaches -3 dB, of DSC's linearised loop with its 10 rad/s filter and 50 rad/s attitude lag
#: is 4.885 rad/s; backstepping's with eq. 16 is 8.937 rad/s.  ``docs/match_backstepping.py`` derives it,
#: a test recomputes it.
DSC_BANDWIDTH_SCALE = 0.5466


def horizontal_scaled(axis: AxisGains, k: float) -> AxisGains:
    """An X/Y axis k times slower or faster: lambda and eq. 13's eta_1, eta_2 times k (c kept).

    The horizontal closed loop s' = -f(s), e' = -lambda e + s then has its poles times k
    (f's slope eta_1 c / 2 + eta_2 is times k) and its saturation level eta_1 too.
    """
    return AxisGains(lam=axis.lam * k, eta1=axis.eta1 * k, eta2=axis.eta2 * k, c=axis.c)


#: The default horizontal gains: eq. 16's scaled to DSC's bandwidth, rounded to 4 digits (a test pins them).
_MATCHED = AxisGains(lam=1.093, eta1=1.640, eta2=0.5466, c=5.0)


@dataclass(frozen=True)
class BacksteppingGains:
    """Sliding gains (no DSC time constants: there are no filters) and the tilt limit C1: eq. 16's, with
    the horizontal ones scaled to DSC's bandwidth (:data:`DSC_BANDWIDTH_SCALE`; preset ``eq16`` keeps them
    as printed, what backstepping flew before)."""

    x: AxisGains = field(default_factory=lambda: _MATCHED)
    y: AxisGains = field(default_factory=lambda: _MATCHED)
    z: AxisGains = field(default_factory=lambda: _EQ16.z)
    roll: AxisGains = field(default_factory=lambda: _EQ16.roll)
    pitch: AxisGains = field(default_factory=lambda: _EQ16.pitch)
    yaw: AxisGains = field(default_factory=lambda: _EQ16.yaw)
    max_tilt_rad: float = param(
        "rad",
        0.0,
        1.4,
        "limit on the virtual controls |theta_bar|, |phi_bar| (docs/model.md, C1)",
        _EQ16.max_tilt_rad,
        lo_open=True,
    )

    def __post_init__(self) -> None:
        check(self)


def _sig(s: float, g: AxisGains) -> tuple[float, float, float]:
    """Eq. 13 and its first two derivatives in S: (f, f', f'')."""
    th = math.tanh(0.5 * g.c * s)
    sech2 = 1.0 - th * th
    return (
        g.eta1 * th + g.eta2 * s,
        0.5 * g.eta1 * g.c * sech2 + g.eta2,
        -0.5 * g.eta1 * g.c * g.c * th * sech2,
    )


def euler_rates(phi: float, th: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """Theta_dot = R_v^-1 omega (eq. 2 / eq. 17): (phi', theta', psi') from the body rates."""
    sf, cf = math.sin(phi), math.cos(phi)
    b = sf * q + cf * r
    return p + b * math.tan(th), cf * q - sf * r, b / math.cos(th)


def yaw_eq5(
    m: QuadrotorParams, gy: AxisGains, state: VehicleState, ref: Reference, psi_dot: float
) -> tuple[float, float]:
    """Eq. 5's U4 with D2, as DscController evaluates it, and the yaw loop's designed psi'' (eq. 4)."""
    ix, iy, iz, cr = m.ixx_kg_m2, m.iyy_kg_m2, m.izz_kg_m2, m.c_r_nm_s2
    p, q, r = state.omega_x_rad_s, state.omega_y_rad_s, state.omega_z_rad_s
    epsi = wrap_pi(state.yaw_rad - ref.yaw_rad)  # the short way round (C5)
    epsi1 = psi_dot - ref.yaw_rate_rad_s
    s_psi = epsi1 + gy.lam * epsi  # eq. 3
    f_psi = smoothed_signum(s_psi, gy)
    u4 = iz * (-(ix - iy) / iz * p * q + cr / iz * r * abs(r) + ref.yaw_accel_rad_s2 - gy.lam * epsi1 - f_psi)
    return u4, ref.yaw_accel_rad_s2 - gy.lam * epsi1 - f_psi


def attitude_forces(
    m: QuadrotorParams, qdot: float, pdot: float, p: float, q: float, r: float, omega_r: float
) -> tuple[float, float]:
    """(U3, U2) that give the body accelerations (omega_y', omega_x') = (qdot, pdot): eq. 12's cancellations
    (D2, D5) with Omega from the previous command (C3)."""
    ix, iy, iz = m.ixx_kg_m2, m.iyy_kg_m2, m.izz_kg_m2
    cr, arm, ir = m.c_r_nm_s2, m.arm_m, m.rotor_inertia_kg_m2
    u3 = iy / arm * (qdot - (iz - ix) / iy * p * r - ir / iy * omega_r * p + cr / iy * q * abs(q))
    u2 = ix / arm * (pdot - (iy - iz) / ix * q * r + ir / ix * omega_r * q + cr / ix * p * abs(p))
    return u3, u2


@builtin(
    ControllerDeclaration(
        kind="backstepping",
        title="integrator backstepping: the same cascade, the virtual controls differentiated analytically",
        colour="tab:blue",
        param_prefix="BS",
        order=20,
        terms=f"{TERM_COUNTS['backstepping/nu1_dot']} / {TERM_COUNTS['backstepping/nu1_ddot']:,} "
        "(first / second derivative of the virtual control)",
        role=Role.TERMS_BASELINE,
    )
)
class BacksteppingController:
    """Eq. 5 altitude/yaw; SM horizontal virtual controls tracked with analytic derivatives (no DSC filter)."""

    kind: ClassVar[str] = "backstepping"
    Gains: ClassVar[type] = BacksteppingGains
    #: The highest derivative of the reference position it uses (the snap): a vehicle warns where a
    #: reference cannot give it (offboard setpoints).  Optional in the interface; 2 when absent.
    reference_order: ClassVar[int] = 4
    #: Named gain sets (``[controller] preset = "eq16"``): the default, and eq. 16 as printed (the gains
    #: of the figures made before the bandwidth matching).
    presets: ClassVar[dict[str, BacksteppingGains]] = {
        "dsc-bandwidth": BacksteppingGains(),
        "eq16": BacksteppingGains(x=_EQ16.x, y=_EQ16.y),
    }
    signal_names: ClassVar[tuple[str, ...]] = (
        "theta_bar_dot_rad_s",
        "theta_bar_ddot_rad_s2",
        "phi_bar_dot_rad_s",
        "phi_bar_ddot_rad_s2",
    )

    def __init__(self, model: QuadrotorParams, gains: BacksteppingGains) -> None:
        self.model = model
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        """No previous command: rotors balanced (Omega = 0, C3)."""
        self._rotor_sum_rad_s = 0.0

    def set_gains(self, gains: BacksteppingGains) -> None:
        """Takes effect on the next step."""
        self.gains = gains

    def set_model(self, model: QuadrotorParams) -> None:
        """Change the nominal model; takes effect on the next step."""
        self.model = model

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        m = self.model
        g = self.gains
        mass = m.mass_kg
        ct = m.c_t_n_s_m
        kt = ct / mass
        (_, n, e, d, phi, th, psi, vn, ve, vd, p, q, r) = state

        sf, cf = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(th), math.cos(th)
        sp, cp = math.sin(psi), math.cos(psi)
        phi_dot, th_dot, psi_dot = euler_rates(phi, th, p, q, r)

        # Tracking errors and their rates (Section IV).
        ez, ez1 = d - ref.down_m, vd - ref.v_down_m_s
        ex, ex1 = n - ref.north_m, vn - ref.v_north_m_s
        ey, ey1 = e - ref.east_m, ve - ref.v_east_m_s

        # Altitude, eq. 5 with D3, as DscController: U1 = m/(c phi c theta) w.
        gz = g.z
        s_z = ez1 + gz.lam * ez  # eq. 3
        fz, fz1, fz2 = _sig(s_z, gz)
        w = m.g_m_s2 - ct / mass * vd - ref.a_down_m_s2 + gz.lam * ez1 + fz
        u1 = mass / (cf * cth) * w
        u1_min = 4.0 * m.k_f_n_s2 * m.omega_min_rad_s**2  # eq. 1 limits (C4)
        u1_max = 4.0 * m.k_f_n_s2 * m.omega_max_rad_s**2
        u1 = min(max(u1, u1_min), u1_max)

        # Yaw, eq. 5 with D2, as DscController, and the yaw loop's designed closed loop (eq. 4,
        # psi'' ~ omega_z'): the psi'' the horizontal loop sees.
        u4, psi_ddot = yaw_eq5(m, g.yaw, state, ref, psi_dot)

        # Vertical thrust T_z = U1 c(phi) c(theta) and, along the altitude loop's designed closed loop,
        # T_z' = m w', T_z'' = m w'' (w depends on Z states and Z references only).
        tz = u1 * cf * cth
        if tz < _TZ_FLOOR_N:
            tz = _TZ_FLOOR_N
        acc_d = m.g_m_s2 - kt * vd - tz / mass  # V_Z' (eq. 2)
        ez2 = acc_d - ref.a_down_m_s2
        sz1 = ez2 + gz.lam * ez1  # S_Z'
        w1 = -kt * acc_d - ref.j_down_m_s3 + gz.lam * ez2 + fz1 * sz1
        jerk_d = -kt * acc_d - w1  # V_Z''
        ez3 = jerk_d - ref.j_down_m_s3
        sz2 = ez3 + gz.lam * ez2  # S_Z''
        w2 = -kt * jerk_d - ref.snap_down_m_s4 + gz.lam * ez3 + fz2 * sz1 * sz1 + fz1 * sz2
        rho1 = mass * w1 / tz  # T_z' / T_z
        rho2 = mass * w2 / tz  # T_z'' / T_z

        # Horizontal acceleration and jerk of the vehicle (eq. 2): a = -k_t V - r U1/m, r = R_B->W e_z (rows 1, 2).
        rn = cf * sth * cp + sf * sp
        re = cf * sth * sp - sf * cp
        acc_n = -kt * vn - rn * u1 / mass
        acc_e = -kt * ve - re * u1 / mass
        u1_dot = (mass * w1 + tz * (sf / cf * phi_dot + sth / cth * th_dot)) / (cf * cth)
        rn_dot = (cf * sp - sf * sth * cp) * phi_dot + cf * cth * cp * th_dot - re * psi_dot
        re_dot = -(sf * sth * sp + cf * cp) * phi_dot + cf * cth * sp * th_dot + rn * psi_dot
        jerk_n = -kt * acc_n - (u1_dot * rn + u1 * rn_dot) / mass
        jerk_e = -kt * acc_e - (u1_dot * re + u1 * re_dot) / mass

        # Eq. 6: the acceleration each horizontal sliding loop asks for, plus the drag it must overcome,
        # b = X_d'' - lam e' - sgn(S) + k_t V, and b', b'' along the trajectory.
        gx_, gy_ = g.x, g.y
        s_x = ex1 + gx_.lam * ex
        fx, fx1, fx2 = _sig(s_x, gx_)
        ex2 = acc_n - ref.a_north_m_s2
        sx1 = ex2 + gx_.lam * ex1
        ex3 = jerk_n - ref.j_north_m_s3
        sx2 = ex3 + gx_.lam * ex2
        bx = ref.a_north_m_s2 - gx_.lam * ex1 - fx + kt * vn
        bx1 = ref.j_north_m_s3 - gx_.lam * ex2 - fx1 * sx1 + kt * acc_n
        bx2 = ref.snap_north_m_s4 - gx_.lam * ex3 - fx2 * sx1 * sx1 - fx1 * sx2 + kt * jerk_n
        s_y = ey1 + gy_.lam * ey
        fy, fy1, fy2 = _sig(s_y, gy_)
        ey2 = acc_e - ref.a_east_m_s2
        sy1 = ey2 + gy_.lam * ey1
        ey3 = jerk_e - ref.j_east_m_s3
        sy2 = ey3 + gy_.lam * ey2
        by = ref.a_east_m_s2 - gy_.lam * ey1 - fy + kt * ve
        by1 = ref.j_east_m_s3 - gy_.lam * ey2 - fy1 * sy1 + kt * acc_e
        by2 = ref.snap_east_m_s4 - gy_.lam * ey3 - fy2 * sy1 * sy1 - fy1 * sy2 + kt * jerk_e

        # Exact inversion (eq. 7 without the small angles): a_h + k_t V_h = -(T_z/m) R(psi) nu with
        # nu = (tan theta, tan phi / cos theta), so nu = -(m/T_z) R(psi) b.  beta = R(psi) b, and
        # R' = psi' [[-s, c], [c, s]] maps beta to psi' (-beta2, beta1).
        be1, be2 = cp * bx + sp * by, sp * bx - cp * by
        ga1, ga2 = cp * bx1 + sp * by1, sp * bx1 - cp * by1
        de1, de2 = cp * bx2 + sp * by2, sp * bx2 - cp * by2
        bd1 = ga1 - psi_dot * be2
        bd2 = ga2 + psi_dot * be1
        pd2 = psi_dot * psi_dot
        bdd1 = de1 - psi_ddot * be2 - pd2 * be1 - 2.0 * psi_dot * ga2
        bdd2 = de2 + psi_ddot * be1 - pd2 * be2 + 2.0 * psi_dot * ga1
        u = mass / tz
        cu = 2.0 * rho1 * rho1 - rho2
        nu1, nu2 = -u * be1, -u * be2
        nd1, nd2 = -u * (bd1 - rho1 * be1), -u * (bd2 - rho1 * be2)
        ndd1 = -u * (cu * be1 - 2.0 * rho1 * bd1 + bdd1)
        ndd2 = -u * (cu * be2 - 2.0 * rho1 * bd2 + bdd2)

        # theta_bar = atan(nu1), phi_bar = atan(nu2 cos theta_bar), with their derivatives.
        k1 = 1.0 / (1.0 + nu1 * nu1)
        theta_bar = math.atan(nu1)
        tb1 = nd1 * k1
        tb2 = ndd1 * k1 - 2.0 * nu1 * tb1 * tb1
        ch = math.sqrt(k1)  # cos theta_bar
        sh = nu1 * ch  # sin theta_bar
        mu = nu2 * ch
        mu1 = nd2 * ch - nu2 * sh * tb1
        mu2 = ndd2 * ch - 2.0 * nd2 * sh * tb1 - nu2 * (ch * tb1 * tb1 + sh * tb2)
        k2 = 1.0 / (1.0 + mu * mu)
        phi_bar = math.atan(mu)
        pb1 = mu1 * k2
        pb2 = mu2 * k2 - 2.0 * mu * pb1 * pb1
        lim = g.max_tilt_rad  # C1: a clipped virtual control is held, with zero derivatives
        if theta_bar > lim or theta_bar < -lim:
            theta_bar, tb1, tb2 = (lim if theta_bar > 0.0 else -lim), 0.0, 0.0
        if phi_bar > lim or phi_bar < -lim:
            phi_bar, pb1, pb2 = (lim if phi_bar > 0.0 else -lim), 0.0, 0.0

        # Attitude on the tracking surfaces S = e' + lam e, Sdot = -sgn(S), theta'' ~ omega_y' (eq. 10),
        # with eq. 12's cancellations (D2, D5) and Omega from the previous command (C3).
        omega_r = self._rotor_sum_rad_s
        gp, gr = g.pitch, g.roll
        e_th, e_th1 = th - theta_bar, th_dot - tb1
        e_ph, e_ph1 = phi - phi_bar, phi_dot - pb1
        qdot = tb2 - gp.lam * e_th1 - smoothed_signum(e_th1 + gp.lam * e_th, gp)
        pdot = pb2 - gr.lam * e_ph1 - smoothed_signum(e_ph1 + gr.lam * e_ph, gr)
        u3, u2 = attitude_forces(m, qdot, pdot, p, q, r, omega_r)

        speeds, clipped = allocate(m, u1, u2, u3, u4)
        self._rotor_sum_rad_s = rotor_sum(m, speeds)
        return ControlOutput(
            MotorCommand(state.time_us, *speeds),
            u1,
            u2,
            u3,
            u4,
            theta_bar,
            phi_bar,
            theta_bar,
            phi_bar,
            clipped,
            (tb1, tb2, pb1, pb2),
        )

"""Command-filtered backstepping (Farrell, Polycarpou, Sharma & Dong, IEEE TAC 54(6), 2009) for the
horizontal loop: the design the paper's "explosion of terms" argument should be judged against.

Like DSC (:mod:`autopilot.control.dsc`) it never differentiates a virtual control: the horizontal
loop's virtual attitude goes through a *command filter* that gives the attitude loop its command and
the command's first and second derivatives from the filter's own states.  Unlike DSC it carries
*compensated tracking errors* (Farrell et al.'s xi): the part of the horizontal tracking error that
is due to the filter (its lag, and the tilt limit C1 inside it) is integrated separately and removed
from the error the horizontal law acts on, so that the compensated error obeys the designed closed
loop (docs/controllers.md, "Command-filtered backstepping", derives it)::

    U1 (eq. 5), U4 (eq. 5), as DscController
    X_d, Y_d --SM on v = s - xi--> nu0 = -(m/T_z) R(psi) b      (exact inversion, as backstepping)
             --> theta0, phi0 --C1 limit, 2nd-order command filter (zeta 1, omega_n 2/tau)-->
             theta_c, theta_c', theta_c''  (filter states: no derivative taken)
             xi' = -k_xi xi + (a_c - a0)                         (the filter's acceleration deficit)
             --SM on S = e' + lam e, e = theta - theta_c--> U3, U2 --(eq. 1 inverted)--> motor speeds

Choices (argued in docs/controllers.md):

* Altitude and yaw are eq. 5 exactly as DscController evaluates them (a test pins U1 and U4 equal
  bit for bit): the controllers differ only in the horizontal loop.
* The filter is Farrell's second-order command filter, critically damped, with natural frequency
  2 / tau: its low-frequency lag is tau, DSC's filter constant (eq. 9, tau_theta, tau_phi), and it
  gives theta_c'' which the tracking surface's Sdot needs.  Exact ZOH (C2, as DscController): the
  filter input of the previous step is held over the interval; a state that is not newer than the
  last one does not advance the filter or xi.
* xi's decay rate k_xi is the slope of eq. 13 at S = 0 (eta_1 c / 2 + eta_2): where eq. 13 is
  linear the horizontal law is then Farrell's alpha = -k x~ exactly.
* Farrell's coupling term -g_{i-1} v_{i-1} is not added to the attitude stage (its derivative would
  need another filter; the attitude loop is 5x faster than the horizontal one, the cascade argument).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from autopilot.control.backstepping import attitude_forces, euler_rates, yaw_eq5
from autopilot.control.base import ControlOutput, allocate, rotor_sum
from autopilot.control.declaration import ControllerDeclaration, builtin
from autopilot.control.dsc import AxisGains, DscGains, smoothed_signum
from dscquad.parameters import check, param
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState

#: Smallest vertical thrust the inversion divides by (as DscController's U1 floor).
_TZ_FLOOR_N = 1e-3
#: Eq. 16, the DSC time constants and C1 as DscGains holds them: the one place their values are written.
_EQ16 = DscGains()


@dataclass(frozen=True)
class CfBacksteppingGains:
    """Eq. 16's sliding gains, DSC's filter constants (the command filter's lag) and the tilt limit C1."""

    x: AxisGains = field(default_factory=lambda: _EQ16.x)
    y: AxisGains = field(default_factory=lambda: _EQ16.y)
    z: AxisGains = field(default_factory=lambda: _EQ16.z)
    roll: AxisGains = field(default_factory=lambda: _EQ16.roll)
    pitch: AxisGains = field(default_factory=lambda: _EQ16.pitch)
    yaw: AxisGains = field(default_factory=lambda: _EQ16.yaw)
    tau_theta_s: float = param(
        "s", 0.0, 10.0, "command filter lag tau_theta (DSC's eq. 9): omega_n = 2/tau", _EQ16.tau_theta_s, lo_open=True
    )
    tau_phi_s: float = param(
        "s", 0.0, 10.0, "command filter lag tau_phi (DSC's eq. 9): omega_n = 2/tau", _EQ16.tau_phi_s, lo_open=True
    )
    max_tilt_rad: float = param(
        "rad",
        0.0,
        1.4,
        "limit on the filter's input |theta0|, |phi0| (docs/model.md, C1)",
        _EQ16.max_tilt_rad,
        lo_open=True,
    )

    def __post_init__(self) -> None:
        check(self)


def filter_step(y: float, y1: float, u: float, omega_n: float, dt_s: float) -> tuple[float, float]:
    """The critically damped command filter y'' = omega_n^2 (u - y) - 2 omega_n y' over dt with u held.

    Exact (zero-order hold): with delta = y - u and the repeated pole -omega_n,
    e^{A t} = e^{-w t} [[1 + w t, t], [-w^2 t, 1 - w t]].  A step settles to u:

    >>> y, y1 = 0.0, 0.0
    >>> for _ in range(2000):
    ...     y, y1 = filter_step(y, y1, 1.0, 20.0, 0.002)
    >>> round(y, 12), round(y1, 12)
    (1.0, 0.0)
    """
    wt = omega_n * dt_s
    ex = math.exp(-wt)
    delta = y - u
    return u + ex * ((1.0 + wt) * delta + dt_s * y1), ex * (-omega_n * wt * delta + (1.0 - wt) * y1)


def _slope(g: AxisGains) -> float:
    """Eq. 13's slope at S = 0: d/dS [eta_1 tanh(c S / 2) + eta_2 S] = eta_1 c / 2 + eta_2."""
    return 0.5 * g.eta1 * g.c + g.eta2


@builtin(
    ControllerDeclaration(
        kind="cf-backstepping",
        title="command-filtered backstepping (Farrell et al. 2009): DSC's filter lag, compensated errors",
        colour="tab:green",
        param_prefix="CFB",
        order=30,
        terms="- (the command filter's states: no derivative taken)",
    )
)
class CfBacksteppingController:
    """Eq. 5 altitude/yaw; SM horizontal law on compensated errors, command-filtered attitude commands."""

    kind: ClassVar[str] = "cf-backstepping"
    Gains: ClassVar[type] = CfBacksteppingGains
    signal_names: ClassVar[tuple[str, ...]] = (
        "theta_c_dot_rad_s",
        "theta_c_ddot_rad_s2",
        "phi_c_dot_rad_s",
        "phi_c_ddot_rad_s2",
        "xi_north_m_s",
        "xi_east_m_s",
    )

    def __init__(self, model: QuadrotorParams, gains: CfBacksteppingGains) -> None:
        self.model = model
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        """Filters and compensation at zero (as DSC's theta_d(0) = 0), no previous step, rotors balanced."""
        # (theta_c, theta_c', phi_c, phi_c'), (xi_north, xi_east)
        self._filter = (0.0, 0.0, 0.0, 0.0)
        self._xi = (0.0, 0.0)
        # What the last committed step holds over the next interval: filter inputs, xi's forcing.
        self._held = (0.0, 0.0, 0.0, 0.0)
        self._last_time_us: int | None = None
        self._rotor_sum_rad_s = 0.0

    def set_gains(self, gains: CfBacksteppingGains) -> None:
        """Takes effect on the next step; the filter and compensation states are kept."""
        self.gains = gains

    def set_model(self, model: QuadrotorParams) -> None:
        """Change the nominal model; takes effect on the next step."""
        self.model = model

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        m = self.model
        g = self.gains
        mass = m.mass_kg
        kt = m.c_t_n_s_m / mass
        (t_us, n, e, d, phi, th, psi, vn, ve, vd, p, q, r) = state

        cf, cth = math.cos(phi), math.cos(th)
        sp, cp = math.sin(psi), math.cos(psi)
        phi_dot, th_dot, psi_dot = euler_rates(phi, th, p, q, r)
        ez, ez1 = d - ref.down_m, vd - ref.v_down_m_s
        ex, ex1 = n - ref.north_m, vn - ref.v_north_m_s
        ey, ey1 = e - ref.east_m, ve - ref.v_east_m_s

        # Altitude and yaw: eq. 5 (D2, D3) as DscController and BacksteppingController.
        gz = g.z
        s_z = ez1 + gz.lam * ez
        u1 = mass / (cf * cth) * (m.g_m_s2 - kt * vd - ref.a_down_m_s2 + gz.lam * ez1 + smoothed_signum(s_z, gz))
        u1_min = 4.0 * m.k_f_n_s2 * m.omega_min_rad_s**2  # eq. 1 limits (C4)
        u1_max = 4.0 * m.k_f_n_s2 * m.omega_max_rad_s**2
        u1 = min(max(u1, u1_min), u1_max)
        u4, _ = yaw_eq5(m, g.yaw, state, ref, psi_dot)

        # Advance the command filter and xi over the last interval, the previous step's inputs held (C2).
        th_c, th_c1, ph_c, ph_c1 = self._filter
        xi_n, xi_e = self._xi
        last = self._last_time_us
        newer = last is None or t_us > last
        gx_, gy_ = g.x, g.y
        k_xi_n, k_xi_e = _slope(gx_), _slope(gy_)
        if last is not None and t_us > last:
            dt = (t_us - last) * 1e-6
            h_th, h_ph, f_n, f_e = self._held
            th_c, th_c1 = filter_step(th_c, th_c1, h_th, 2.0 / g.tau_theta_s, dt)
            ph_c, ph_c1 = filter_step(ph_c, ph_c1, h_ph, 2.0 / g.tau_phi_s, dt)
            a_n, a_e = math.exp(-k_xi_n * dt), math.exp(-k_xi_e * dt)
            xi_n = xi_n * a_n + (1.0 - a_n) / k_xi_n * f_n
            xi_e = xi_e * a_e + (1.0 - a_e) / k_xi_e * f_e

        # Horizontal law on the compensated errors v = s - xi: the acceleration (plus the drag to overcome)
        # b = X_d'' - lam e' - f(v) - k_xi xi + k_t V, inverted exactly: nu0 = -(m/T_z) R(psi) b.
        s_x = ex1 + gx_.lam * ex
        s_y = ey1 + gy_.lam * ey
        bx = ref.a_north_m_s2 - gx_.lam * ex1 - smoothed_signum(s_x - xi_n, gx_) - k_xi_n * xi_n + kt * vn
        by = ref.a_east_m_s2 - gy_.lam * ey1 - smoothed_signum(s_y - xi_e, gy_) - k_xi_e * xi_e + kt * ve
        tz = u1 * cf * cth
        if tz < _TZ_FLOOR_N:
            tz = _TZ_FLOOR_N
        k = mass / tz
        nu1 = -k * (cp * bx + sp * by)
        nu2 = -k * (sp * bx - cp * by)
        theta0 = math.atan(nu1)
        phi0 = math.atan(nu2 * math.cos(theta0))
        lim = g.max_tilt_rad  # C1: the magnitude limit inside the command filter
        theta0 = min(max(theta0, -lim), lim)
        phi0 = min(max(phi0, -lim), lim)

        # The filter's outputs: the command, its rate (a state) and its acceleration (from the states).
        w_th, w_ph = 2.0 / g.tau_theta_s, 2.0 / g.tau_phi_s
        th_c2 = w_th * w_th * (theta0 - th_c) - 2.0 * w_th * th_c1
        ph_c2 = w_ph * w_ph * (phi0 - ph_c) - 2.0 * w_ph * ph_c1

        # xi' = -k_xi xi + (a_c - a0): the horizontal acceleration the filtered command gives, -(T_z/m) R nu_c,
        # minus the one the law asked for, -(T_z/m) R nu0 = b (both less the drag).
        nc1 = math.tan(th_c)
        nc2 = math.tan(ph_c) / math.cos(th_c)
        kz = tz / mass
        f_n = -kz * (cp * nc1 + sp * nc2) - bx
        f_e = -kz * (sp * nc1 - cp * nc2) - by
        if newer:
            self._filter = (th_c, th_c1, ph_c, ph_c1)
            self._xi = (xi_n, xi_e)
            self._held = (theta0, phi0, f_n, f_e)
            self._last_time_us = t_us

        # Attitude on the tracking surfaces S = e' + lam e, e = theta - theta_c, theta'' ~ omega_y' (eq. 10),
        # eq. 12's cancellations (D2, D5) and Omega from the previous command (C3), as backstepping.
        gp, gr = g.pitch, g.roll
        e_th, e_th1 = th - th_c, th_dot - th_c1
        e_ph, e_ph1 = phi - ph_c, phi_dot - ph_c1
        qdot = th_c2 - gp.lam * e_th1 - smoothed_signum(e_th1 + gp.lam * e_th, gp)
        pdot = ph_c2 - gr.lam * e_ph1 - smoothed_signum(e_ph1 + gr.lam * e_ph, gr)
        u3, u2 = attitude_forces(m, qdot, pdot, p, q, r, self._rotor_sum_rad_s)

        speeds, clipped = allocate(m, u1, u2, u3, u4)
        if newer:
            self._rotor_sum_rad_s = rotor_sum(m, speeds)
        return ControlOutput(
            MotorCommand(t_us, *speeds),
            u1,
            u2,
            u3,
            u4,
            theta0,
            phi0,
            th_c,
            ph_c,
            clipped,
            (th_c1, th_c2, ph_c1, ph_c2, xi_n, xi_e),
        )

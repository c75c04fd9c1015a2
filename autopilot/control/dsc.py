"""The paper's sliding-mode / DSC cascade (Section IV) as a pure object.

State estimate and reference go in, a motor command comes out.  No I/O, no
wall clock: time is the ``time_us`` of the state.  One call per control step;
the command is held by the plant until the next call (zero-order hold).

Cascade, in the order :meth:`DscController.step` evaluates it::

    U1 (eq. 5)  U4 (eq. 5)
    X_d, Y_d --SM (eq. 8)--> theta_bar, phi_bar --DSC (eq. 9/11)--> theta_d, phi_d
             --SM (eq. 12)--> U3, U2 --(eq. 1 inverted)--> motor speeds

Departures from the printed equations (derivations in docs/model.md):

* D3: eq. 5's U1 is the negative of the print (the print assumes thrust along
  +z_B; eq. 2 puts it along -z_B, so hover needs U1 = +m g).
* D4: eq. 8's bracket is the negative of the print.  The print is consistent
  with the printed (negative) U1; with a positive U1 its sign must flip too.
  Fixing only one of D3/D4 inverts the horizontal loop and diverges.
* D5: eq. 12's gyroscopic term in U3 is ``-I_r Omega omega_x`` (print ``+``),
  the term eq. 2 actually puts in omega_y_dot.
* D2: rotational drag is cancelled as ``c_r omega|omega|`` (print ``omega^2``).
* C1: the synthetic controls are limited to ``max_tilt_rad`` (the paper's
  small-angle law has no bound); C2: the DSC filter is discretised exactly
  (zero-order hold): over each control interval the synthetic control of the
  previous step is held and theta_d <- theta_bar + (theta_d - theta_bar) e^{-dt/tau}.
  A state that is not newer than the last one does not advance the filters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple, cast

from autopilot.control.allocation import Allocation
from autopilot.control.base import ControlOutput, rotor_sum
from autopilot.control.declaration import ControllerDeclaration, Role, builtin
from dscquad.conventions import wrap_pi
from dscquad.parameters import check, param
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState

#: Smallest thrust eq. 8 divides by: with omega_min = 0 the clamped U1 can be 0.
_U1_FLOOR_N = 1e-3


@dataclass(frozen=True)
class AxisGains:
    """Sliding surface slope and smoothed-signum gains of one axis (eq. 3, 13)."""

    lam: float = param("1/s", 0.0, 1e4, "sliding surface slope lambda (eq. 3)", lo_open=True)
    eta1: float = param("per axis, see docs", 0.0, 1e5, "logistic robustness gain eta_1 (eq. 13)")
    eta2: float = param("1/s", 0.0, 1e5, "linear robustness gain eta_2 (eq. 13)")
    c: float = param("per axis, see docs", 0.0, 1e5, "logistic slope c (eq. 13)", lo_open=True)

    def __post_init__(self) -> None:
        check(self)


def _axis(lam: float, eta1: float, eta2: float, c: float) -> AxisGains:
    return AxisGains(lam=lam, eta1=eta1, eta2=eta2, c=c)


@dataclass(frozen=True)
class DscGains:
    """Eq. 16 as printed, plus the tilt limit the paper does not need (docs/model.md)."""

    x: AxisGains = field(default_factory=lambda: _axis(2.0, 3.0, 1.0, 5.0))
    y: AxisGains = field(default_factory=lambda: _axis(2.0, 3.0, 1.0, 5.0))
    z: AxisGains = field(default_factory=lambda: _axis(3.0, 4.0, 5.0, 50.0))
    roll: AxisGains = field(default_factory=lambda: _axis(50.0, 20.0, 50.0, 80.0))
    pitch: AxisGains = field(default_factory=lambda: _axis(50.0, 20.0, 50.0, 80.0))
    yaw: AxisGains = field(default_factory=lambda: _axis(10.0, 10.0, 10.0, 10.0))
    tau_theta_s: float = param("s", 0.0, 10.0, "DSC filter time constant tau_theta (eq. 9)", 0.1, lo_open=True)
    tau_phi_s: float = param("s", 0.0, 10.0, "DSC filter time constant tau_phi (eq. 9)", 0.1, lo_open=True)
    max_tilt_rad: float = param(
        "rad",
        0.0,
        1.4,
        "limit on the synthetic controls |theta_bar|, |phi_bar| (docs/model.md)",
        math.radians(35.0),
        lo_open=True,
    )

    def __post_init__(self) -> None:
        check(self)


def smoothed_signum(s: float, gains: AxisGains) -> float:
    """Eq. 13: eta_1 (2 / (1 + e^{-c S}) - 1) + eta_2 S.

    Written with tanh (2/(1+e^{-x}) - 1 = tanh(x/2)), which cannot overflow.
    It is odd in S, and far from the surface it is eta_1 sgn(S) + eta_2 S:

    >>> g = AxisGains(lam=2.0, eta1=3.0, eta2=1.0, c=5.0)
    >>> smoothed_signum(0.0, g), smoothed_signum(-0.1, g) == -smoothed_signum(0.1, g)
    (0.0, True)
    >>> round(smoothed_signum(1e3, g) - (3.0 + 1e3), 12)
    0.0
    """
    return gains.eta1 * math.tanh(0.5 * gains.c * s) + gains.eta2 * s


class AxisConstants(NamedTuple):
    """One axis's gains as the cascade uses them: eq. 13 is eta_1 tanh(c S / 2) + eta_2 S."""

    lam: float
    eta1: float
    half_c: float
    """c / 2."""
    eta2: float

    @classmethod
    def of(cls, a: AxisGains) -> AxisConstants:
        return cls(a.lam, a.eta1, 0.5 * a.c, a.eta2)


class ModelConstants(NamedTuple):
    """The nominal model's constants of the cascade, in the order :meth:`DscController.step` unpacks them.

    Each is the left-most part of an expression of the step as written before it was
    hoisted (``-(ix - iy) / iz`` of ``-(ix - iy) / iz * p * q``), so the step computes
    the same floating-point operations in the same order: its results are bit for bit
    those of the expressions in full (the replay's outputs and the batch twin depend on that).
    """

    k_u1: float
    """eq. 5 U1's m, with D3's sign."""
    g_m_s2: float
    ct_m: float
    """c_t / m."""
    u1_min: float
    """4 k_f omega_min^2: eq. 1's limits of U1."""
    u1_max: float
    iz: float
    k_pq: float
    """-(I_x - I_y) / I_z of eq. 5's U4."""
    cr_iz: float
    k_eq8: float
    """eq. 8's m, with D4's sign."""
    nct_m: float
    """-c_t / m."""
    iy_arm: float
    """I_y / l of eq. 12's U3."""
    k_pr: float
    """-(I_z - I_x) / I_y."""
    k_gyro3: float
    """I_r / I_y with D5's sign."""
    cr_iy: float
    ix_arm: float
    """I_x / l of eq. 12's U2."""
    k_qr: float
    """-(I_y - I_z) / I_x."""
    ir_ix: float
    cr_ix: float
    allocation: Allocation
    """Eq. 1 inverted (autopilot/control/allocation.py)."""


class DscConstants(NamedTuple):
    """Every constant of the cascade, from the nominal model and the gains, computed once.

    The one copy: :class:`DscController` and the batch twin
    (:class:`autopilot.control.dsc_batch.DscBatchController`, which stacks one per vehicle)
    both read it, so they cannot drift apart.
    """

    model: ModelConstants
    z: AxisConstants
    yaw: AxisConstants
    x: AxisConstants
    y: AxisConstants
    pitch: AxisConstants
    roll: AxisConstants
    max_tilt_rad: float
    tau_theta_s: float
    tau_phi_s: float

    @classmethod
    def of(cls, m: QuadrotorParams, g: DscGains, printed_signs: frozenset[str] = frozenset()) -> DscConstants:
        """The constants for model ``m`` and gains ``g``; ``printed_signs`` as :class:`DscController` takes it."""
        sign_u1 = -1.0 if "D3" in printed_signs else 1.0
        sign_eq8 = -1.0 if "D4" in printed_signs else 1.0
        sign_gyro_u3 = 1.0 if "D5" in printed_signs else -1.0
        mass, ix, iy, iz = m.mass_kg, m.ixx_kg_m2, m.iyy_kg_m2, m.izz_kg_m2
        ct, cr, arm, ir = m.c_t_n_s_m, m.c_r_nm_s2, m.arm_m, m.rotor_inertia_kg_m2
        model = ModelConstants(
            sign_u1 * mass,
            m.g_m_s2,
            ct / mass,
            4.0 * m.k_f_n_s2 * m.omega_min_rad_s**2,
            4.0 * m.k_f_n_s2 * m.omega_max_rad_s**2,
            iz,
            -(ix - iy) / iz,
            cr / iz,
            sign_eq8 * mass,
            -ct / mass,
            iy / arm,
            -(iz - ix) / iy,
            sign_gyro_u3 * ir / iy,
            cr / iy,
            ix / arm,
            -(iy - iz) / ix,
            ir / ix,
            cr / ix,
            Allocation.of(m),
        )
        ax = AxisConstants.of
        return cls(
            model,
            ax(g.z),
            ax(g.yaw),
            ax(g.x),
            ax(g.y),
            ax(g.pitch),
            ax(g.roll),
            g.max_tilt_rad,
            g.tau_theta_s,
            g.tau_phi_s,
        )


_Axis = tuple[float, float, float, float]
_StepConsts = tuple[
    tuple[
        float, float, float, float, float, float, float, float, float, float, float, float, float, float, float,
        float, float, float, Allocation,
    ],
    _Axis, _Axis, _Axis, _Axis, _Axis, _Axis, float, float, float,
]  # fmt: skip
""":class:`DscConstants` as plain tuples, as :meth:`DscController.step` unpacks it."""


#: The paper's cascade: the controller the claims are about, the one with a batch twin (dsc_batch.py);
#: its sweep paths are the scenario's ``[gains]`` (``gains.x.lam``, missions/sweep/paths.py).
@builtin(
    ControllerDeclaration(
        kind="dsc",
        title="the paper's SMC/DSC cascade (eq. 5, 8, 9/11, 12, 13; gains eq. 16)",
        colour="black",
        param_prefix="DSC",
        order=10,
        terms="19 (theta_d_dot, eq. 11)",  # TERM_COUNTS["dsc/theta_d_dot"] (backstepping.py); a test pins it
        role=Role.SUBJECT,
        batch_twin=True,
        sweep_section="gains",
    )
)
class DscController:
    """Sliding-mode altitude/yaw, SM + DSC horizontal, SM attitude (Section IV)."""

    kind: ClassVar[str] = "dsc"
    Gains: ClassVar[type] = DscGains
    #: No extra signals: theta_bar, phi_bar, theta_d, phi_d already are the cascade's internals.
    signal_names: ClassVar[tuple[str, ...]] = ()
    #: Departures that :data:`printed_signs` can undo, to show why they are needed.
    DEPARTURES = ("D3", "D4", "D5")

    def __init__(self, model: QuadrotorParams, gains: DscGains, printed_signs: frozenset[str] = frozenset()) -> None:
        """``printed_signs`` names departures (D3, D4, D5) to *undo*, using the sign as printed.

        Only for tests and docs that demonstrate why the departures are needed.
        """
        unknown = set(printed_signs) - set(self.DEPARTURES)
        if unknown:
            raise ValueError(f"printed_signs: unknown {sorted(unknown)}; expected some of {self.DEPARTURES}")
        self._signs = frozenset(printed_signs)
        self.model = model
        self.gains = gains
        self._prepare()
        self.reset()

    def reset(self) -> None:
        """DSC filters to zero (eq. 9), no previous step, rotors balanced."""
        self.theta_d_rad = 0.0  # eq. 9: theta_d(0) = 0
        self.phi_d_rad = 0.0  # eq. 9: phi_d(0) = 0
        self._last_time_us: int | None = None
        self._bar_prev = (0.0, 0.0)
        self._rotor_sum_rad_s = 0.0
        self._alpha_cache: tuple[float, float, float] = (-1.0, 0.0, 0.0)

    def set_gains(self, gains: DscGains) -> None:
        """Takes effect on the next step; the filter states are kept."""
        self.gains = gains
        self._alpha_cache = (-1.0, 0.0, 0.0)
        self._prepare()

    def set_model(self, model: QuadrotorParams) -> None:
        """Change the nominal model; takes effect on the next step."""
        self.model = model
        self._prepare()

    def _prepare(self) -> None:
        """The step's constants, computed once per model and gains (:class:`DscConstants`, shared with the batch)."""
        self._airframe_alloc = not self.model.airframe.is_paper
        # The cascade's constants, public: the batch twin builds the same per vehicle.
        self.constants = c = DscConstants.of(self.model, self.gains, self._signs)
        # The same values as plain tuples for the step: CPython unpacks an exact tuple on its fast path.
        self._step_consts = cast(_StepConsts, (tuple(c.model), *(tuple(a) for a in c[1:7]), *c[7:]))

    def _alphas(self, dt: float) -> tuple[float, float]:
        cached_dt, a_th, a_ph = self._alpha_cache
        if dt != cached_dt:
            a_th = math.exp(-dt / self.gains.tau_theta_s)
            a_ph = math.exp(-dt / self.gains.tau_phi_s)
            self._alpha_cache = (dt, a_th, a_ph)
        return a_th, a_ph

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        mc, gz, gy, gx_, gy_, gp, gr, lim, tau_th, tau_ph = self._step_consts
        (
            k_u1, g_m_s2, ct_m, u1_min, u1_max, iz, k_pq, cr_iz, k_eq8, nct_m, iy_arm, k_pr, k_gyro3, cr_iy,
            ix_arm, k_qr, ir_ix, cr_ix, alloc,
        ) = mc  # fmt: skip
        tanh = math.tanh
        (_, n, e, d, phi, th, psi, vn, ve, vd, p, q, r) = state
        # The reference's first twelve fields in one unpack (twelve attribute reads cost 4 % of the step).
        (n_ref, e_ref, d_ref, yaw_ref, vn_ref, ve_ref, vd_ref, yaw_rate_ref, an_ref, ae_ref, ad_ref, yaw_acc_ref) = ref[
            :12
        ]

        # Euler rates from body rates, Theta_dot = R_v^-1 omega (eq. 2 / eq. 17).
        sf, cf = math.sin(phi), math.cos(phi)
        cth = math.cos(th)
        b = sf * q + cf * r
        phi_dot = p + b * math.tan(th)
        th_dot = cf * q - sf * r
        psi_dot = b / cth

        # Tracking errors and their rates (Section IV).
        ez, ez_dot = d - d_ref, vd - vd_ref
        ex, ex_dot = n - n_ref, vn - vn_ref
        ey, ey_dot = e - e_ref, ve - ve_ref
        epsi = wrap_pi(psi - yaw_ref)  # the short way round the +-180 deg seam
        epsi_dot = psi_dot - yaw_rate_ref

        # The gains of each axis are (lambda, eta1, c / 2, eta2): eq. 13 is eta1 tanh(c S / 2) + eta2 S
        # (smoothed_signum, written out here: a call per axis is a tenth of this step).
        # Altitude, eq. 5 with the sign of D3: U1 = m/(c phi c theta)[g - c_t V_Z/m - Zdd_d + lam e_Z' + eta sgn S_Z].
        lam, eta1, half_c, eta2 = gz
        s_z = ez_dot + lam * ez  # eq. 3
        u1 = k_u1 / (cf * cth) * (g_m_s2 - ct_m * vd - ad_ref + lam * ez_dot + (eta1 * tanh(half_c * s_z) + eta2 * s_z))
        u1 = min(max(u1, u1_min), u1_max)

        # Yaw, eq. 5 as printed, with rotational drag as omega|omega| (D2).
        lam, eta1, half_c, eta2 = gy
        s_psi = epsi_dot + lam * epsi  # eq. 3
        u4 = iz * (
            k_pq * p * q
            + cr_iz * r * abs(r)
            + yaw_acc_ref
            - lam * epsi_dot
            - (eta1 * tanh(half_c * s_psi) + eta2 * s_psi)
        )

        # Horizontal synthetic controls, eq. 8 with the sign of D4.
        lam, eta1, half_c, eta2 = gx_
        s_x = ex_dot + lam * ex  # eq. 3
        k = k_eq8 / (u1 if u1 > _U1_FLOOR_N else _U1_FLOOR_N)  # omega_min may be 0
        ax = k * (nct_m * vn - an_ref + lam * ex_dot + (eta1 * tanh(half_c * s_x) + eta2 * s_x))
        lam, eta1, half_c, eta2 = gy_
        s_y = ey_dot + lam * ey
        ay = k * (nct_m * ve - ae_ref + lam * ey_dot + (eta1 * tanh(half_c * s_y) + eta2 * s_y))
        sp, cp = math.sin(psi), math.cos(psi)
        theta_bar = cp * ax + sp * ay  # R(psi) = [[c psi, s psi], [s psi, -c psi]] (eq. 8)
        phi_bar = sp * ax - cp * ay
        theta_bar = min(max(theta_bar, -lim), lim)  # C1
        phi_bar = min(max(phi_bar, -lim), lim)

        # DSC filters: eq. 9 advanced over the last interval with the previous
        # synthetic control held (exact ZOH, C2), then eq. 11 for the rates.
        theta_d, phi_d = self.theta_d_rad, self.phi_d_rad
        last = self._last_time_us
        t_us = state[0]
        if last is not None and t_us > last:
            a_th, a_ph = self._alphas((t_us - last) * 1e-6)
            prev_th, prev_ph = self._bar_prev
            theta_d = prev_th + (theta_d - prev_th) * a_th
            phi_d = prev_ph + (phi_d - prev_ph) * a_ph
        if last is None or t_us > last:
            self.theta_d_rad, self.phi_d_rad = theta_d, phi_d
            self._bar_prev = (theta_bar, phi_bar)
            self._last_time_us = t_us
        theta_d_dot = (theta_bar - theta_d) / tau_th  # eq. 11
        phi_d_dot = (phi_bar - phi_d) / tau_ph

        # Attitude, eq. 12 (D5 for the gyro sign in U3, D2 for the drag).
        omega_r = self._rotor_sum_rad_s
        lam, eta1, half_c, eta2 = gp
        s_th = th_dot + lam * (th - theta_d)  # eq. 3: S_theta = theta_dot + lam e_theta
        u3 = iy_arm * (
            k_pr * p * r
            + k_gyro3 * omega_r * p
            + cr_iy * q * abs(q)
            - lam * (th_dot - theta_d_dot)
            - (eta1 * tanh(half_c * s_th) + eta2 * s_th)
        )
        lam, eta1, half_c, eta2 = gr
        s_ph = phi_dot + lam * (phi - phi_d)
        u2 = ix_arm * (
            k_qr * q * r
            + ir_ix * omega_r * q
            + cr_ix * p * abs(p)
            - lam * (phi_dot - phi_d_dot)
            - (eta1 * tanh(half_c * s_ph) + eta2 * s_ph)
        )

        # Eq. 1 inverted and clipped to the motor limits: the one allocation (autopilot/control/allocation.py).
        speeds, clipped = alloc.speeds(u1, u2, u3, u4)
        w1, w2, w3, w4 = speeds
        # Omega of eq. 2's gyro term: the paper's -w1 + w2 - w3 + w4, another airframe's from its rotors.
        self._rotor_sum_rad_s = rotor_sum(self.model, speeds) if self._airframe_alloc else -w1 + w2 - w3 + w4
        return ControlOutput(
            MotorCommand(t_us, w1, w2, w3, w4), u1, u2, u3, u4, theta_bar, phi_bar, theta_d, phi_d, clipped
        )

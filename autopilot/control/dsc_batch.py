"""N copies of the paper's cascade stepped together: the batch twin of :class:`autopilot.control.dsc.DscController`.

Every quantity is one numpy array over the N vehicles (the state is (12, N), in
eq. 2's order); what may differ per vehicle is the nominal model and the gains
(tau included).  The vehicles share the clock and the reference.

The arithmetic is :meth:`DscController.step`'s, operation for operation and in
the same order (eq. 3, 5, 8, 9/11, 12, 13 and the allocation of eq. 1), with the
departures D2-D5 and C1-C2 of docs/model.md as the scalar controller has them.
Its constants are not re-derived: each vehicle's
:class:`autopilot.control.dsc.DscConstants` (the scalar controller's own) is stacked
into arrays, and the allocation is :class:`autopilot.control.allocation.Allocation`'s
batch method on the same constants.  tests/test_laws.py checks the two cascades bit for
bit over random models, gains and states.
The transcendental functions come from :mod:`dscquad.vecmath`, which gives
``math``'s bits, so the two controllers give the same bits for the same input.
Only the paper's signs are supported (no ``printed_signs``).

Pairs are stacked in the state's order, roll first: ``tilt_bar`` and ``tilt_d``
are (2, N) arrays of (phi, theta).

Failures are values: :attr:`BatchControlOutput.faults` holds, by vehicle index,
the exception the scalar controller would have raised (``math.sin`` and friends
raise ValueError for an infinite angle, where numpy gives NaN).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from autopilot.control.allocation import Allocation
from autopilot.control.dsc import _U1_FLOOR_N, DscConstants, DscGains
from dscquad import vecmath
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import Reference

_TWO_PI = 2.0 * math.pi


class BatchControlOutput(NamedTuple):
    """One step of the cascade for every vehicle: the batch :class:`autopilot.control.base.ControlOutput`."""

    speeds_rad_s: np.ndarray
    """(4, N) commanded motor speeds."""
    u_n: np.ndarray
    """(4, N): the demanded U1 N, U2 N, U3 N, U4 N m (eq. 5, 12)."""
    tilt_bar_rad: np.ndarray
    """(2, N): phi_bar, theta_bar, eq. 8's synthetic controls (limited, C1)."""
    tilt_d_rad: np.ndarray
    """(2, N): phi_d, theta_d, the DSC filter outputs (eq. 9)."""
    allocation_clipped: np.ndarray
    """(N,) bool: the allocation clipped a motor speed."""
    faults: dict[int, Exception]
    """By vehicle index: what the scalar controller would have raised (the row is then not meaningful)."""


def _axes(consts: Sequence[DscConstants], axes: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lam, eta1, half_c, eta2), each (len(axes), N): one row per axis of the vehicles' constants."""
    per_axis = [[getattr(c, a) for c in consts] for a in axes]
    lam, eta1, half_c, eta2 = (np.array([[ac[k] for ac in row] for row in per_axis], dtype=float) for k in range(4))
    return lam, eta1, half_c, eta2


class DscBatchController:
    """Sliding-mode altitude/yaw, SM + DSC horizontal, SM attitude (Section IV), for N vehicles at once."""

    #: Axes of the first smoothed-signum group (their surfaces need only the state and the reference) ...
    _AXES_A = ("x", "y", "z", "yaw")
    #: ... and of the second (they need the DSC filter outputs): roll then pitch, the state's order.
    _AXES_B = ("roll", "pitch")

    def __init__(self, models: Sequence[QuadrotorParams], gains: Sequence[DscGains]) -> None:
        n = len(models)
        if not n or len(gains) != n:
            raise ValueError("expected the same number (>= 1) of nominal models and gains")
        self.models = list(models)
        if not all(m.airframe.is_paper for m in self.models):
            raise ValueError("the batch cascade allocates for the paper's '+' airframe only")
        self.gains = list(gains)
        self._unpack()
        self.reset()

    def _unpack(self) -> None:
        """Per-vehicle constants: each vehicle's :class:`DscConstants` (the scalar controller's), stacked."""
        consts = [DscConstants.of(m, g) for m, g in zip(self.models, self.gains)]
        self.n = len(consts)
        mc = [c.model for c in consts]

        def col(name: str) -> np.ndarray:
            return np.array([getattr(c, name) for c in mc], dtype=float)

        def rows(*names: str) -> np.ndarray:
            return np.array([[getattr(c, name) for c in mc] for name in names], dtype=float)

        self.k_u1 = col("k_u1")
        self.k_eq8 = col("k_eq8")
        self.g_m_s2 = col("g_m_s2")
        self.ct_m = col("ct_m")
        self.neg_ct_m = col("nct_m")
        self.iz = col("iz")
        self.yaw_pq = col("k_pq")
        self.yaw_drag = col("cr_iz")
        self.u1_lo = col("u1_min")
        self.u1_hi = col("u1_max")
        # Attitude (eq. 12), rows (roll -> U2, pitch -> U3).
        self.att_scale = rows("ix_arm", "iy_arm")
        self.att_euler = rows("k_qr", "k_pr")
        self.att_gyro = rows("ir_ix", "k_gyro3")  # D5: +I_r/I_x in U2, -I_r/I_y in U3
        self.att_drag = rows("cr_ix", "cr_iy")
        self.allocation = Allocation.stack([c.allocation for c in mc])
        # Gains: group A rows (x, y, z, yaw), group B rows (roll, pitch).
        self.lam_a, self.eta1_a, self.half_c_a, self.eta2_a = _axes(consts, self._AXES_A)
        self.lam_b, self.eta1_b, self.half_c_b, self.eta2_b = _axes(consts, self._AXES_B)
        self.tau = np.array([[c.tau_phi_s for c in consts], [c.tau_theta_s for c in consts]])
        self.tilt_lim = np.array([c.max_tilt_rad for c in consts], dtype=float)
        self.neg_tilt_lim = -self.tilt_lim
        self._alpha_dt = -1.0
        self._alpha = np.zeros((2, self.n))

    def reset(self) -> None:
        """DSC filters to zero (eq. 9), no previous step, rotors balanced."""
        self.tilt_d = np.zeros((2, self.n))  # eq. 9: phi_d(0) = theta_d(0) = 0
        self._bar_prev = np.zeros((2, self.n))
        self._last_time_us: int | None = None
        self._rotor_sum = np.zeros(self.n)

    def _alphas(self, dt: float) -> np.ndarray:
        """(2, N) e^{-dt/tau} for (phi, theta): math.exp per vehicle, as the scalar controller."""
        if dt != self._alpha_dt:
            self._alpha = np.array([[math.exp(-dt / t) for t in row] for row in self.tau.tolist()])
            self._alpha_dt = dt
        return self._alpha

    @staticmethod
    def _smoothed_signum(s: np.ndarray, eta1: np.ndarray, half_c: np.ndarray, eta2: np.ndarray) -> np.ndarray:
        """Eq. 13 over stacked surfaces: eta_1 tanh(c S / 2) + eta_2 S (autopilot.control.dsc.smoothed_signum)."""
        out = vecmath.tanh(half_c * s)
        out *= eta1
        out += eta2 * s
        return out

    def step(self, time_us: int, state: np.ndarray, ref: Reference) -> BatchControlOutput:
        """One control step for the (12, N) ``state`` (measured or estimated) at ``time_us``, all vehicles."""
        n = self.n
        faults: dict[int, Exception] = {}
        angles = state[3:6]
        if not np.isfinite(angles).all():
            for i in np.flatnonzero(np.isinf(angles).any(axis=0)).tolist():
                faults[i] = ValueError("math domain error")  # what math.sin/cos/tan raise for an infinity
        with np.errstate(all="ignore"):  # the faulty vehicles' numbers are thrown away
            return self._step(time_us, state, ref, n, faults)

    def _step(
        self, time_us: int, x: np.ndarray, ref: Reference, n: int, faults: dict[int, Exception]
    ) -> BatchControlOutput:
        th, psi = x[4], x[5]
        vd = x[8]
        p, q, r = x[9], x[10], x[11]

        # Euler rates from body rates, Theta_dot = R_v^-1 omega (eq. 2 / eq. 17).
        s_fp = vecmath.sin(x[3:6:2])  # sin(phi), sin(psi)
        c3 = vecmath.cos(x[3:6])  # cos(phi), cos(theta), cos(psi)
        sf, sp = s_fp
        cf, cth, cp = c3
        b = sf * q
        b += cf * r
        rates = np.empty((2, n))  # (phi_dot, theta_dot)
        np.multiply(b, vecmath.tan(th), out=rates[0])
        rates[0] += p
        np.multiply(cf, q, out=rates[1])
        rates[1] -= sf * r
        psi_dot = b / cth

        # Tracking errors and their rates (Section IV), rows (x, y, z).
        e = x[0:3] - np.array([[ref.north_m], [ref.east_m], [ref.down_m]])
        e_dot = x[6:9] - np.array([[ref.v_north_m_s], [ref.v_east_m_s], [ref.v_down_m_s]])
        e_psi = psi - ref.yaw_rad
        e_psi += math.pi
        np.mod(e_psi, _TWO_PI, out=e_psi)
        e_psi -= math.pi  # the short way round the +-180 deg seam
        e_psi_dot = psi_dot - ref.yaw_rate_rad_s

        # Sliding surfaces of group A (eq. 3) and their smoothed signum (eq. 13).
        lam = self.lam_a
        s_a = np.empty((4, n))
        np.multiply(lam[0:3], e, out=s_a[0:3])
        s_a[0:3] += e_dot
        np.multiply(lam[3], e_psi, out=s_a[3])
        s_a[3] += e_psi_dot
        sgn_a = self._smoothed_signum(s_a, self.eta1_a, self.half_c_a, self.eta2_a)

        # Altitude, eq. 5 with the sign of D3.
        u = np.empty((4, n))
        u1 = u[0]
        bracket = self.g_m_s2 - self.ct_m * vd
        bracket -= ref.a_down_m_s2
        bracket += lam[2] * e_dot[2]
        bracket += sgn_a[2]
        np.multiply(cf, cth, out=u1)
        np.divide(self.k_u1, u1, out=u1)
        u1 *= bracket
        np.maximum(u1, self.u1_lo, out=u1)  # eq. 1 limits
        np.minimum(u1, self.u1_hi, out=u1)

        # Yaw, eq. 5 as printed, with rotational drag as omega|omega| (D2).
        u4 = u[3]
        np.multiply(self.yaw_pq, p, out=u4)
        u4 *= q
        drag = self.yaw_drag * r
        drag *= np.abs(r)
        u4 += drag
        u4 += ref.yaw_accel_rad_s2
        u4 -= lam[3] * e_psi_dot
        u4 -= sgn_a[3]
        u4 *= self.iz

        # Horizontal synthetic controls, eq. 8 with the sign of D4, rows (x, y).
        k = self.k_eq8 / np.where(u1 > _U1_FLOOR_N, u1, _U1_FLOOR_N)  # omega_min may be 0
        a_xy = self.neg_ct_m * x[6:8]
        a_xy -= np.array([[ref.a_north_m_s2], [ref.a_east_m_s2]])
        a_xy += lam[0:2] * e_dot[0:2]
        a_xy += sgn_a[0:2]
        a_xy *= k
        ax, ay = a_xy
        tilt_bar = np.empty((2, n))  # R(psi) = [[c psi, s psi], [s psi, -c psi]] (eq. 8), rows (phi, theta)
        np.multiply(sp, ax, out=tilt_bar[0])
        tilt_bar[0] -= cp * ay
        np.multiply(cp, ax, out=tilt_bar[1])
        tilt_bar[1] += sp * ay
        np.maximum(tilt_bar, self.neg_tilt_lim, out=tilt_bar)  # C1
        np.minimum(tilt_bar, self.tilt_lim, out=tilt_bar)

        # DSC filters: eq. 9 advanced over the last interval with the previous synthetic control held
        # (exact ZOH, C2), then eq. 11 for the rates.  A state not newer than the last one does not advance them.
        tilt_d = self.tilt_d
        last = self._last_time_us
        if last is not None and time_us > last:
            prev = self._bar_prev
            tilt_d = tilt_d - prev
            tilt_d *= self._alphas((time_us - last) * 1e-6)
            tilt_d += prev
        if last is None or time_us > last:
            self.tilt_d = tilt_d
            self._bar_prev = tilt_bar
            self._last_time_us = time_us
        tilt_d_dot = tilt_bar - tilt_d
        tilt_d_dot /= self.tau  # eq. 11

        # Attitude, eq. 12 (D5 for the gyro sign in U3, D2 for the drag), rows (roll -> U2, pitch -> U3).
        s_b = x[3:5] - tilt_d  # eq. 3: S = angle_dot + lam (angle - angle_d)
        s_b *= self.lam_b
        s_b += rates
        sgn_b = self._smoothed_signum(s_b, self.eta1_b, self.half_c_b, self.eta2_b)
        qp = x[10:8:-1]  # (q, p)
        pq = x[9:11]  # (p, q)
        u23 = u[1:3]
        np.multiply(self.att_euler, qp, out=u23)
        u23 *= r
        gyro = self.att_gyro * self._rotor_sum
        gyro *= qp
        u23 += gyro
        drag2 = self.att_drag * pq
        drag2 *= np.abs(pq)
        u23 += drag2
        tilt_rates = rates - tilt_d_dot
        tilt_rates *= self.lam_b
        u23 -= tilt_rates
        u23 -= sgn_b
        u23 *= self.att_scale

        speeds, clipped = self.allocation.speeds_batch(u)  # eq. 1 inverted: the one allocation
        w1, w2, w3, w4 = speeds
        rotor = w2 - w1  # -w1 + w2 - w3 + w4
        rotor -= w3
        rotor += w4
        self._rotor_sum = rotor
        return BatchControlOutput(speeds, u, tilt_bar, tilt_d, clipped, faults)

    def keep(self, mask: np.ndarray) -> None:
        """Go on with the vehicles where ``mask`` (N,) is True only (indices renumber in order)."""
        idx = np.flatnonzero(mask).tolist()
        tilt_d, bar_prev, rotor = self.tilt_d[:, idx], self._bar_prev[:, idx], self._rotor_sum[idx]
        last = self._last_time_us
        self.models = [self.models[i] for i in idx]
        self.gains = [self.gains[i] for i in idx]
        self._unpack()
        self.tilt_d, self._bar_prev, self._rotor_sum, self._last_time_us = tilt_d, bar_prev, rotor, last


__all__ = ["BatchControlOutput", "DscBatchController"]

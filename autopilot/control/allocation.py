"""Eq. 1 inverted: the one allocation from U to motor speeds, for every controller and airframe.

:class:`Allocation` holds the constants of eq. 1's inverse for one nominal model,
computed once (:meth:`Allocation.of`).  Its law, :meth:`Allocation.squared`, is
written over "float or (N,) array": the batch twin (:mod:`autopilot.control.dsc_batch`)
calls :meth:`Allocation.speeds_batch` on :meth:`Allocation.stack` of its vehicles'
allocations, which evaluates it on (N,) arrays; the scalar controllers call
:attr:`Allocation.speeds` (plain floats, the 500 Hz loop), which has the same four
lines written out (a second method call costs a fifth of it) and the clip as ``if``
where the batch has ``np.maximum``/``np.minimum`` (the same result for every input,
NaN included: both keep a NaN).  ``tests/test_allocation.py`` checks the two bit for
bit over random models and demands, and against the airframe's own inverse.

The paper's "+" in its own numbering is eq. 1 as printed; any other airframe
(dscquad/airframe.py) inverts its own rows (:meth:`dscquad.airframe.Airframe.squared_speeds`),
on the scalar path only (the batch refuses it, as :func:`missions.sweep.batch.batch_key` does).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple, TypeVar

import numpy as np

from dscquad.airframe import Airframe
from dscquad.quadrotor import QuadrotorParams

_F = TypeVar("_F", float, np.ndarray)
Speeds = tuple[float, float, float, float]


class Allocation(NamedTuple):
    """Eq. 1's inverse for one nominal model (fields floats) or N of them (fields (N,) arrays, :meth:`stack`)."""

    kf4: float | np.ndarray
    """4 k_f: U1 / (4 k_f) is each motor's share of the thrust, rad^2/s^2."""
    kf2: float | np.ndarray
    """2 k_f: U2 / (2 k_f), U3 / (2 k_f) the roll and pitch shares."""
    km4: float | np.ndarray
    """4 k_m: U4 / (4 k_m) the yaw share."""
    sq_lo: float | np.ndarray
    """omega_min^2: the smallest squared speed a motor gives."""
    sq_hi: float | np.ndarray
    """omega_max^2."""
    airframe: Airframe | None
    """None for the paper's "+" (eq. 1 as printed); another airframe inverts its own rows."""
    k_f: float
    k_m: float
    speeds: Callable[[float, float, float, float], tuple[Speeds, bool]]
    """(U1, U2, U3, U4) -> (motor speeds rad/s in the airframe's motor order clipped to the limits, whether any was).

    Plain float math for the 500 Hz loop: a closure over the constants (:func:`_scalar_law`),
    a fifth cheaper to call than a method.  Hover (U1 = m g, no torque) is sqrt(m g / (4 k_f)) on all four:

    >>> p = QuadrotorParams()
    >>> speeds, clipped = Allocation.of(p).speeds(p.mass_kg * p.g_m_s2, 0.0, 0.0, 0.0)
    >>> [round(w, 3) for w in speeds], clipped
    ([700.357, 700.357, 700.357, 700.357], False)
    """

    @classmethod
    def of(cls, model: QuadrotorParams) -> Allocation:
        """The allocation of ``model`` (its k_f, k_m, motor limits and airframe), computed once."""
        kf, km = model.k_f_n_s2, model.k_m_nm_s2
        kf4, kf2, km4 = 4.0 * kf, 2.0 * kf, 4.0 * km
        lo = model.omega_min_rad_s * model.omega_min_rad_s
        hi = model.omega_max_rad_s * model.omega_max_rad_s
        airframe = None if model.airframe.is_paper else model.airframe
        law = _scalar_law(kf4, kf2, km4, lo, hi, airframe, kf, km)
        return cls(kf4, kf2, km4, lo, hi, airframe, kf, km, law)

    @classmethod
    def stack(cls, allocations: Sequence[Allocation]) -> Allocation:
        """N allocations of the paper's airframe as one, each constant an (N,) array (for the batch twin)."""
        if not allocations or any(a.airframe is not None for a in allocations):
            raise ValueError("the batch allocation is the paper's '+' airframe's, for one or more vehicles")

        def col(i: int) -> np.ndarray:
            return np.array([a[i] for a in allocations], dtype=float)

        return cls(col(0), col(1), col(2), col(3), col(4), None, math.nan, math.nan, _batch_only)

    def squared(self, u1: _F, u2: _F, u3: _F, u4: _F) -> tuple[_F, _F, _F, _F]:
        """Eq. 1 inverted for the paper's "+": the four squared speeds, unclipped (floats or (N,) arrays).

        >>> al = Allocation.of(QuadrotorParams())
        >>> [round(v, 3) for v in al.squared(10.0, 0.0, 0.0, 0.0)]  # U1 / (4 k_f) on every motor
        [250000.0, 250000.0, 250000.0, 250000.0]
        """
        a = u1 / self.kf4
        b2 = u2 / self.kf2
        b3 = u3 / self.kf2
        d = u4 / self.km4
        return (a + b3 + d, a + b2 - d, a - b3 + d, a - b2 - d)

    def speeds_batch(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(4, N) U -> ((4, N) speeds clipped to the limits, (N,) bool clipped), over :meth:`stack`'s vehicles."""
        sq = np.array(self.squared(u[0], u[1], u[2], u[3]))
        lo, hi = self.sq_lo, self.sq_hi
        clipped = np.asarray(((sq < lo) | (sq > hi)).any(axis=0))
        np.maximum(sq, lo, out=sq)
        np.minimum(sq, hi, out=sq)
        return np.sqrt(sq, out=sq), clipped


def _scalar_law(
    kf4: float, kf2: float, km4: float, lo: float, hi: float, airframe: Airframe | None, k_f: float, k_m: float
) -> Callable[[float, float, float, float], tuple[Speeds, bool]]:
    """:attr:`Allocation.speeds` for one model: :meth:`Allocation.squared` on floats, then the clip."""
    sqrt = math.sqrt

    def speeds(u1: float, u2: float, u3: float, u4: float) -> tuple[Speeds, bool]:
        if airframe is None:  # squared(), written out: a call is a fifth of this function (tests pin them equal)
            a = u1 / kf4
            b2 = u2 / kf2
            b3 = u3 / kf2
            d = u4 / km4
            v1, v2, v3, v4 = a + b3 + d, a + b2 - d, a - b3 + d, a - b2 - d
        else:
            v1, v2, v3, v4 = airframe.squared_speeds(k_f, k_m, u1, u2, u3, u4)
        if lo <= v1 <= hi and lo <= v2 <= hi and lo <= v3 <= hi and lo <= v4 <= hi:
            return (sqrt(v1), sqrt(v2), sqrt(v3), sqrt(v4)), False
        clipped = False
        out = []
        for v in (v1, v2, v3, v4):
            if v < lo:
                v, clipped = lo, True
            elif v > hi:
                v, clipped = hi, True
            out.append(sqrt(v))
        return (out[0], out[1], out[2], out[3]), clipped

    return speeds


def _batch_only(u1: float, u2: float, u3: float, u4: float) -> tuple[Speeds, bool]:
    raise TypeError("a stacked Allocation allocates (4, N) arrays: call speeds_batch")


__all__ = ["Allocation", "Speeds"]

"""Jerk-limited motion along one axis: the timing of every leg the vehicle flies (:mod:`autopilot.trajectory`).

* :class:`Profile1D`: constant-jerk pieces from an initial (p, v, a); after its
  last piece it holds its end point (or coasts at its end velocity).
* :func:`velocity_change`: the jerk pieces that take (v0, a0) to (v1, 0).
* :func:`rest_to_rest`: the time-optimal profile over a distance, from rest to rest.
* :func:`plan_1d`: the time-optimal-ish jerk-limited profile from any (p, v, a)
  to rest at a target: a velocity change to a cruise speed, a cruise, and a
  stop; from a state that cannot stop in time it brakes first and comes back.

Pure and clock-free (time is an argument); the 3D shapes built from these are
:mod:`autopilot.trajectory`'s.
"""

from __future__ import annotations

import math
from typing import NamedTuple


class State1D(NamedTuple):
    p: float
    v: float
    a: float


Pieces = list[tuple[float, float]]
"""(duration s, jerk) pairs."""


def _advance(s: State1D, dt: float, j: float) -> State1D:
    return State1D(
        s.p + s.v * dt + 0.5 * s.a * dt * dt + j * dt * dt * dt / 6.0,
        s.v + s.a * dt + 0.5 * j * dt * dt,
        s.a + j * dt,
    )


def _integrate(s: State1D, pieces: Pieces) -> State1D:
    for dt, j in pieces:
        s = _advance(s, dt, j)
    return s


class Profile1D:
    """Constant-jerk pieces from ``start``.

    After the last piece the profile holds ``final_p`` at rest (``coast=False``)
    or keeps its end velocity with zero acceleration (``coast=True``).
    """

    def __init__(self, start: State1D, pieces: Pieces, *, coast: bool = False, final_p: float | None = None) -> None:
        self.start = start
        self.pieces = [(dt, j) for dt, j in pieces if dt > 1e-12]
        self.coast = coast
        self._t0: list[float] = []
        self._s0: list[State1D] = []
        t, s = 0.0, start
        for dt, j in self.pieces:
            self._t0.append(t)
            self._s0.append(s)
            s = _advance(s, dt, j)
            t += dt
        self.duration = t
        if coast:
            self.end = State1D(s.p, s.v, 0.0)
        else:
            self.end = State1D(s.p if final_p is None else final_p, 0.0, 0.0)

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(p, v, a, jerk) at ``t`` seconds after the start."""
        if t <= 0.0 and not self.pieces:
            return self.end.p, self.end.v, 0.0, 0.0
        if t >= self.duration:
            e = self.end
            if self.coast:
                return e.p + e.v * (t - self.duration), e.v, 0.0, 0.0
            return e.p, 0.0, 0.0, 0.0
        t = max(t, 0.0)
        k = len(self._t0) - 1
        while k > 0 and self._t0[k] > t:
            k -= 1
        dt, j = t - self._t0[k], self.pieces[k][1]
        s = _advance(self._s0[k], dt, j)
        return s.p, s.v, s.a, j


def velocity_change(v0: float, a0: float, v1: float, a_max: float, j_max: float) -> Pieces:
    """Pieces that take (v0, a0) to (v1, 0) with |a| <= max(a_max, |a0|), |j| <= j_max."""
    a_max = max(a_max, abs(a0))
    v_if_zeroed = v0 + a0 * abs(a0) / (2.0 * j_max)
    if abs(v_if_zeroed - v1) < 1e-12:
        return [(abs(a0) / j_max, -math.copysign(j_max, a0))] if abs(a0) > 0.0 else []
    s = 1.0 if v1 > v_if_zeroed else -1.0
    # Work in the direction s: ramp a to s*x, hold, ramp to zero.
    a0s, dv = s * a0, s * (v1 - v0)
    x2 = j_max * dv + 0.5 * a0s * a0s
    x = math.sqrt(max(x2, 0.0))
    hold = 0.0
    if x > a_max:
        x = a_max
        hold = max((dv - (2.0 * a_max * a_max - a0s * a0s) / (2.0 * j_max)) / a_max, 0.0)
    ramp1 = abs(x - a0s) / j_max
    j1 = s * math.copysign(j_max, x - a0s)
    return [(ramp1, j1), (hold, 0.0), (x / j_max, -s * j_max)]


def rest_to_rest(distance: float, v_max: float, a_max: float, j_max: float) -> Pieces:
    """The 7-phase jerk-limited profile over ``distance`` >= 0 from rest to rest."""
    if distance <= 0.0:
        return []
    v = v_max
    if v * v_accel_time(v, a_max, j_max) > distance:
        # Cannot reach v_max: find the peak speed whose accel+decel covers the distance.
        v_tri = (distance * math.sqrt(j_max) / 2.0) ** (2.0 / 3.0)
        if v_tri <= a_max * a_max / j_max:
            v = v_tri
        else:
            r = a_max / j_max
            v = 0.5 * a_max * (-r + math.sqrt(r * r + 4.0 * distance / a_max))
        v = min(v, v_max)
    up = velocity_change(0.0, 0.0, v, a_max, j_max)
    down = velocity_change(v, 0.0, 0.0, a_max, j_max)
    covered = _integrate(State1D(0.0, 0.0, 0.0), up + down).p
    cruise = max(distance - covered, 0.0) / v if v > 0.0 else 0.0
    return up + [(cruise, 0.0)] + down


def v_accel_time(v: float, a_max: float, j_max: float) -> float:
    """Duration of the jerk-limited ramp from rest to speed ``v``."""
    if v * j_max >= a_max * a_max:
        return v / a_max + a_max / j_max
    return 2.0 * math.sqrt(v / j_max)


def plan_1d(start: State1D, target: float, v_max: float, a_max: float, j_max: float) -> Pieces:
    """Pieces from any ``start`` to rest at ``target`` within the bounds."""
    d = target - start.p
    if d < 0.0:
        flipped = plan_1d(State1D(-start.p, -start.v, -start.a), -target, v_max, a_max, j_max)
        return [(dt, -j) for dt, j in flipped]
    a0 = max(min(start.a, a_max), -a_max)
    s0 = State1D(start.p, start.v, a0)
    if abs(s0.v) < 1e-12 and abs(s0.a) < 1e-12:
        return rest_to_rest(d, v_max, a_max, j_max)
    stop = velocity_change(s0.v, s0.a, 0.0, a_max, j_max)
    stop_end = _integrate(s0, stop)
    v_zeroed = s0.v + s0.a * abs(s0.a) / (2.0 * j_max)
    if stop_end.p > target + 1e-9 or v_zeroed < 0.0:
        # Overshoot is unavoidable (or we move away): stop, then come back from rest.
        rest = rest_to_rest(abs(target - stop_end.p), v_max, a_max, j_max)
        if target < stop_end.p:
            rest = [(dt, -j) for dt, j in rest]
        return stop + rest

    def plan(vc: float) -> tuple[Pieces, Pieces, float]:
        change = velocity_change(s0.v, s0.a, vc, a_max, j_max)
        decel = velocity_change(vc, 0.0, 0.0, a_max, j_max)
        covered = _integrate(s0, change + decel).p - s0.p
        return change, decel, covered

    vc = v_max
    change, decel, covered = plan(vc)
    if covered > d:
        lo, hi = 0.0, v_max  # f(0) is the stopping distance, which fits
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if plan(mid)[2] > d:
                hi = mid
            else:
                lo = mid
        vc = lo
        if vc < 0.05 * v_max:
            # Barely more than the stopping distance: stop, then creep the rest from rest.
            return stop + rest_to_rest(max(target - stop_end.p, 0.0), v_max, a_max, j_max)
        change, decel, covered = plan(vc)
    cruise = (d - covered) / vc if vc > 1e-9 else 0.0
    return change + [(max(cruise, 0.0), 0.0)] + decel

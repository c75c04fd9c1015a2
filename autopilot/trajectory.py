"""Smooth references for the cascade: jerk-limited motion with bounded v, a and j.

The cascade needs X_d with its first two derivatives and psi_d with its first
two (Section IV); integrator backstepping also the jerk and snap of X_d.  The
jerk is piecewise constant here and given exactly; the snap is zero between
the jerk's switching instants (an impulse at each, which a sampled reference
cannot carry), so it is given as 0.  Every leg the vehicle flies (takeoff, mission leg, hold,
reposition, return, land) is turned here into a reference whose position,
velocity and acceleration are continuous and whose velocity, acceleration and
jerk stay within :class:`Limits`: the reference never steps.

Building blocks, all pure and clock-free (time is an argument):

* the timing along one axis, :mod:`autopilot.jerk_profile` (:class:`Profile1D`
  and :func:`plan_1d`: constant-jerk pieces and the plan to rest at a target);
* the shapes in 3D, here: a rest, a straight line, per-axis braking, a chain of
  them, free flight;
* :class:`Trajectory`: the vehicle's reference in NED + yaw.  ``go_to`` flies a
  straight line to a point (braking first when the current motion is not
  along that line), ``hold`` brakes to rest, ``descend`` ramps to a constant
  sink rate and keeps sinking (landing ends when the land detector says so),
  ``yaw_to`` turns by the shorter way.  Re-planning at any instant starts from
  the reference's own state at that instant, so continuity holds across plans.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.jerk_profile import Profile1D, State1D, plan_1d, rest_to_rest, velocity_change
from dscquad.conventions import wrap_pi
from dscquad.types import Reference

Vec3 = tuple[float, float, float]
_EPS = 1e-9


@dataclass(frozen=True)
class Limits:
    """Bounds on the reference: horizontal, vertical (up/down) and yaw."""

    v_h_m_s: float = 2.0
    v_up_m_s: float = 1.0
    v_down_m_s: float = 1.0
    a_h_m_s2: float = 2.0
    a_up_m_s2: float = 2.0
    a_down_m_s2: float = 1.5
    jerk_m_s3: float = 4.0
    yaw_rate_rad_s: float = math.radians(45.0)
    yaw_accel_rad_s2: float = math.radians(90.0)
    yaw_jerk_rad_s3: float = math.radians(360.0)

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"Limits.{name} = {value!r}: expected a positive finite number")

    def along(self, u: Vec3) -> tuple[float, float, float]:
        """Path-speed, path-acceleration and path-jerk bounds along unit vector ``u`` (NED)."""
        h = math.hypot(u[0], u[1])
        dz = u[2]
        v = a = j = math.inf
        if h > _EPS:
            v, a, j = self.v_h_m_s / h, self.a_h_m_s2 / h, self.jerk_m_s3 / h
        if abs(dz) > _EPS:
            vz = self.v_down_m_s if dz > 0 else self.v_up_m_s
            az = self.a_down_m_s2 if dz > 0 else self.a_up_m_s2
            v, a, j = min(v, vz / abs(dz)), min(a, az / abs(dz)), min(j, self.jerk_m_s3 / abs(dz))
        return v, a, j


class _Motion:
    """A 3D motion relative to its start time."""

    duration: float = 0.0

    def at(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        raise NotImplementedError

    def jerk(self, t: float) -> Vec3:
        """The third derivative at ``t`` (piecewise constant; 0 when at rest or extrapolated)."""
        return (0.0, 0.0, 0.0)


class _Rest(_Motion):
    def __init__(self, p: Vec3) -> None:
        self.p = p

    def at(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        return self.p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


class _Line(_Motion):
    def __init__(self, origin: Vec3, u: Vec3, profile: Profile1D) -> None:
        self.origin, self.u, self.profile = origin, u, profile
        self.duration = profile.duration

    def at(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        s, v, a, _ = self.profile.at(t)
        o, u = self.origin, self.u
        return (
            (o[0] + u[0] * s, o[1] + u[1] * s, o[2] + u[2] * s),
            (u[0] * v, u[1] * v, u[2] * v),
            (u[0] * a, u[1] * a, u[2] * a),
        )

    def jerk(self, t: float) -> Vec3:
        j = self.profile.at(t)[3]
        u = self.u
        return (u[0] * j, u[1] * j, u[2] * j)


class _PerAxis(_Motion):
    def __init__(self, profiles: Sequence[Profile1D]) -> None:
        self.profiles = list(profiles)
        self.duration = max(p.duration for p in self.profiles) if not any(p.coast for p in profiles) else math.inf

    def at(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        n, e, d = (p.at(t) for p in self.profiles)
        return (n[0], e[0], d[0]), (n[1], e[1], d[1]), (n[2], e[2], d[2])

    def jerk(self, t: float) -> Vec3:
        n, e, d = (p.at(t)[3] for p in self.profiles)
        return (n, e, d)

    def end_point(self) -> Vec3:
        n, e, d = (p.end.p for p in self.profiles)
        return (n, e, d)


class _Chain(_Motion):
    def __init__(self, parts: Sequence[_Motion]) -> None:
        self.parts = list(parts)
        self.duration = sum(p.duration for p in self.parts)

    def at(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        for part in self.parts[:-1]:
            if t < part.duration:
                return part.at(t)
            t -= part.duration
        return self.parts[-1].at(t)

    def jerk(self, t: float) -> Vec3:
        for part in self.parts[:-1]:
            if t < part.duration:
                return part.jerk(t)
            t -= part.duration
        return self.parts[-1].jerk(t)


class _Free(_Motion):
    """A state handed over from outside (offboard): extrapolated at constant acceleration until re-planned."""

    def __init__(self, p: Vec3, v: Vec3, a: Vec3) -> None:
        self.p, self.v, self.a = p, v, a
        self.duration = math.inf

    def at(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        p, v, a = self.p, self.v, self.a
        h = 0.5 * t * t
        return (
            (p[0] + v[0] * t + a[0] * h, p[1] + v[1] * t + a[1] * h, p[2] + v[2] * t + a[2] * h),
            (v[0] + a[0] * t, v[1] + a[1] * t, v[2] + a[2] * t),
            a,
        )


class Trajectory:
    """The vehicle's reference: position NED and yaw, each a jerk-limited plan."""

    def __init__(self, time_s: float, position_ned: Vec3, yaw_rad: float) -> None:
        self.reset(time_s, position_ned, yaw_rad)

    # -- state ---------------------------------------------------------------
    def reset(self, time_s: float, position_ned: Vec3, yaw_rad: float) -> None:
        """Put the reference at rest at ``position_ned``, ``yaw_rad`` (a hard reset: not continuous)."""
        self._t0 = time_s
        p = (float(position_ned[0]), float(position_ned[1]), float(position_ned[2]))
        self._motion: _Motion = _Rest(p)
        self._yaw_t0 = time_s
        self._yaw = Profile1D(State1D(yaw_rad, 0.0, 0.0), [])
        self.target: Vec3 = p

    def hand_over(self, time_s: float, p: Vec3, v: Vec3, a: Vec3, yaw: float, yaw_rate: float, yaw_acc: float) -> None:
        """Continue from a reference made elsewhere (offboard) so the next plan starts from it."""
        self._t0 = time_s
        self._motion = _Free(p, v, a)
        self._yaw_t0 = time_s
        self._yaw = Profile1D(State1D(yaw, yaw_rate, yaw_acc), [], coast=True)
        self.target = p

    def state(self, time_s: float) -> tuple[Vec3, Vec3, Vec3]:
        return self._motion.at(time_s - self._t0)

    def yaw_state(self, time_s: float) -> State1D:
        p, v, a, _ = self._yaw.at(time_s - self._yaw_t0)
        return State1D(p, v, a)

    def finished(self, time_s: float) -> bool:
        """True when both position and yaw plans have come to rest."""
        return time_s - self._t0 >= self._motion.duration - 1e-9 and time_s - self._yaw_t0 >= self._yaw.duration - 1e-9

    def end_time(self) -> float:
        return max(self._t0 + self._motion.duration, self._yaw_t0 + self._yaw.duration)

    def sample(self, time_s: float) -> Reference:
        """The reference at ``time_s``: position, velocity, acceleration and jerk (the snap is 0, see above)."""
        p, v, a = self.state(time_s)
        j = self._motion.jerk(time_s - self._t0)
        y = self._yaw.at(time_s - self._yaw_t0)
        return Reference(p[0], p[1], p[2], y[0], v[0], v[1], v[2], y[1], a[0], a[1], a[2], y[2], j[0], j[1], j[2])

    # -- plans ---------------------------------------------------------------
    def go_to(self, time_s: float, target: Vec3, limits: Limits) -> float:
        """Fly a straight line to ``target`` and stop there; returns the time of arrival."""
        p, v, a = self.state(time_s)
        target = (float(target[0]), float(target[1]), float(target[2]))
        delta = (target[0] - p[0], target[1] - p[1], target[2] - p[2])
        dist = math.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
        moving = max(abs(x) for x in v + a) > 1e-9
        self.target = target
        if dist < 1e-9 and not moving:
            self._set(time_s, _Rest(target))
            return time_s
        if dist >= 1e-9:
            u = (delta[0] / dist, delta[1] / dist, delta[2] / dist)
        else:
            u = _unit(v) if max(abs(x) for x in v) > 1e-9 else _unit(a)
        if _parallel(v, u) and _parallel(a, u):
            vmax, amax, jmax = limits.along(u)
            s0 = State1D(0.0, _dot(v, u), _dot(a, u))
            pieces = plan_1d(s0, dist, vmax, amax, jmax)
            self._set(time_s, _Line(p, u, Profile1D(s0, pieces, final_p=dist)))
        else:
            brake, stop = self._stop(p, v, a, limits)
            line = self._line(stop, target, limits)
            self._set(time_s, _Chain([brake, line]))
        return self._t0 + self._motion.duration

    def hold(self, time_s: float, limits: Limits) -> Vec3:
        """Brake to rest as soon as the limits allow; returns where the reference stops."""
        p, v, a = self.state(time_s)
        if max(abs(x) for x in v + a) <= 1e-9:
            self._set(time_s, _Rest(p))
            self.target = p
            return p
        motion, end = self._stop(p, v, a, limits)
        self._set(time_s, motion)
        self.target = end
        return end

    def descend(self, time_s: float, sink_m_s: float, limits: Limits) -> None:
        """Brake horizontally and ramp to a steady sink rate, then keep sinking (landing)."""
        p, v, a = self.state(time_s)
        vh, ah = (v[0], v[1], 0.0), (a[0], a[1], 0.0)
        if max(abs(x) for x in vh) > 1e-9:
            u, colinear = _unit(vh), _parallel(ah, _unit(vh))
        else:
            u, colinear = _unit(ah), True
        profiles: list[Profile1D] = []
        if colinear:
            sv, sa = _dot(vh, u), max(min(_dot(ah, u), limits.a_h_m_s2), -limits.a_h_m_s2)
            pieces = velocity_change(sv, sa, 0.0, limits.a_h_m_s2, limits.jerk_m_s3)
            for i in (0, 1):
                c = u[i]
                profiles.append(Profile1D(State1D(p[i], c * sv, c * sa), [(dt, c * j) for dt, j in pieces]))
        else:
            ah_axis, jh = limits.a_h_m_s2 / math.sqrt(2.0), limits.jerk_m_s3 / math.sqrt(3.0)
            for i in (0, 1):
                s0 = State1D(p[i], v[i], max(min(a[i], ah_axis), -ah_axis))
                profiles.append(Profile1D(s0, velocity_change(s0.v, s0.a, 0.0, ah_axis, jh)))
        ad = max(limits.a_down_m_s2, limits.a_up_m_s2)
        s0 = State1D(p[2], v[2], max(min(a[2], ad), -ad))
        pieces = velocity_change(s0.v, s0.a, abs(sink_m_s), min(limits.a_down_m_s2, limits.a_up_m_s2), limits.jerk_m_s3)
        profiles.append(Profile1D(s0, pieces, coast=True))
        self._set(time_s, _PerAxis(profiles))
        self.target = (profiles[0].end.p, profiles[1].end.p, math.inf)

    def yaw_to(self, time_s: float, yaw_rad: float, limits: Limits) -> None:
        """Turn to ``yaw_rad`` by the shorter way (the reference yaw is not wrapped)."""
        s = self.yaw_state(time_s)
        target = s.p + wrap_pi(yaw_rad - s.p)
        pieces = plan_1d(s, target, limits.yaw_rate_rad_s, limits.yaw_accel_rad_s2, limits.yaw_jerk_rad_s3)
        self._yaw_t0 = time_s
        self._yaw = Profile1D(s, pieces, final_p=target)

    def yaw_hold(self, time_s: float, limits: Limits) -> None:
        """Stop turning as soon as the limits allow."""
        s = self.yaw_state(time_s)
        a = max(min(s.a, limits.yaw_accel_rad_s2), -limits.yaw_accel_rad_s2)
        pieces = velocity_change(s.v, a, 0.0, limits.yaw_accel_rad_s2, limits.yaw_jerk_rad_s3)
        self._yaw_t0 = time_s
        self._yaw = Profile1D(State1D(s.p, s.v, a), pieces)

    # -- helpers -------------------------------------------------------------
    def _set(self, time_s: float, motion: _Motion) -> None:
        self._t0 = time_s
        self._motion = motion

    @classmethod
    def _stop(cls, p: Vec3, v: Vec3, a: Vec3, limits: Limits) -> tuple[_Motion, Vec3]:
        """The quickest stop: along the line of motion when v and a share it, else per axis."""
        if max(abs(x) for x in v) > 1e-9:
            u, colinear = _unit(v), _parallel(a, _unit(v))
        else:
            u, colinear = _unit(a), True
        if colinear:
            vmax, amax, jmax = limits.along(u)
            s0 = State1D(0.0, _dot(v, u), max(min(_dot(a, u), amax), -amax))
            prof = Profile1D(s0, velocity_change(s0.v, s0.a, 0.0, amax, jmax))
            line = _Line(p, u, prof)
            return line, line.at(prof.duration)[0]
        brake = cls._brake(p, v, a, limits)
        return brake, brake.end_point()

    @staticmethod
    def _brake(p: Vec3, v: Vec3, a: Vec3, limits: Limits) -> _PerAxis:
        """Per-axis braking, with per-axis bounds scaled so the vector bounds hold."""
        ah, jh = limits.a_h_m_s2 / math.sqrt(2.0), limits.jerk_m_s3 / math.sqrt(3.0)
        ad = min(limits.a_down_m_s2, limits.a_up_m_s2)
        profiles = []
        for i, amax in ((0, ah), (1, ah), (2, ad)):
            s0 = State1D(p[i], v[i], max(min(a[i], amax), -amax))
            profiles.append(Profile1D(s0, velocity_change(s0.v, s0.a, 0.0, amax, jh)))
        return _PerAxis(profiles)

    @staticmethod
    def _line(start: Vec3, target: Vec3, limits: Limits) -> _Motion:
        delta = (target[0] - start[0], target[1] - start[1], target[2] - start[2])
        dist = math.sqrt(sum(x * x for x in delta))
        if dist < 1e-9:
            return _Rest(target)
        u = (delta[0] / dist, delta[1] / dist, delta[2] / dist)
        vmax, amax, jmax = limits.along(u)
        prof = Profile1D(State1D(0.0, 0.0, 0.0), rest_to_rest(dist, vmax, amax, jmax), final_p=dist)
        return _Line(start, u, prof)


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(a: Vec3) -> Vec3:
    n = math.sqrt(_dot(a, a))
    if n < 1e-12:
        return (1.0, 0.0, 0.0)
    return (a[0] / n, a[1] / n, a[2] / n)


def _parallel(x: Vec3, u: Vec3) -> bool:
    """``x`` lies along unit ``u`` (either sign), or is zero."""
    k = _dot(x, u)
    r = (x[0] - k * u[0], x[1] - k * u[1], x[2] - k * u[2])
    return math.sqrt(_dot(r, r)) <= 1e-6 * max(1.0, abs(k))

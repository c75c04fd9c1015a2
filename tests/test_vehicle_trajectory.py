"""The reference generator: bounds on v, a, j and continuity across re-plans."""

from __future__ import annotations

import math
import random

import pytest

from autopilot.jerk_profile import Profile1D, State1D, plan_1d, rest_to_rest, velocity_change
from autopilot.trajectory import Limits, Trajectory


def _end(s: State1D, pieces: list[tuple[float, float]]) -> State1D:
    prof = Profile1D(s, pieces)
    p, v, a = s
    for dt, j in prof.pieces:
        p, v, a = p + v * dt + a * dt * dt / 2 + j * dt**3 / 6, v + a * dt + j * dt * dt / 2, a + j * dt
    return State1D(p, v, a)


def test_rest_to_rest_reaches_target_within_bounds() -> None:
    for dist in (0.01, 0.3, 2.0, 50.0):
        pieces = rest_to_rest(dist, 2.0, 1.5, 3.0)
        end = _end(State1D(0.0, 0.0, 0.0), pieces)
        assert end.p == pytest.approx(dist, abs=1e-9)
        assert abs(end.v) < 1e-9 and abs(end.a) < 1e-9
        prof = Profile1D(State1D(0.0, 0.0, 0.0), pieces)
        for k in range(501):
            _, v, a, j = prof.at(prof.duration * k / 500)
            assert abs(v) <= 2.0 + 1e-9 and abs(a) <= 1.5 + 1e-9 and abs(j) <= 3.0 + 1e-9


def test_velocity_change_lands_on_target_velocity() -> None:
    for v0, a0, v1 in ((0.0, 0.0, 2.0), (1.0, 0.5, -1.0), (-2.0, -1.0, 0.0), (0.3, 1.0, 0.3)):
        end = _end(State1D(0.0, v0, a0), velocity_change(v0, a0, v1, 1.5, 3.0))
        assert end.v == pytest.approx(v1, abs=1e-9) and abs(end.a) < 1e-9


def test_plan_from_any_state_reaches_rest_at_target() -> None:
    rng = random.Random(7)
    for _ in range(2000):
        vmax, amax, jmax = rng.uniform(0.2, 5), rng.uniform(0.2, 5), rng.uniform(0.5, 10)
        s = State1D(rng.uniform(-5, 5), rng.uniform(-vmax, vmax), rng.uniform(-amax, amax))
        target = rng.uniform(-10, 10)
        pieces = plan_1d(s, target, vmax, amax, jmax)
        end = _end(s, pieces)
        assert end.p == pytest.approx(target, abs=1e-6)
        assert abs(end.v) < 1e-6 and abs(end.a) < 1e-6
        prof = Profile1D(s, pieces)
        coast = abs(s.v + s.a * abs(s.a) / (2 * jmax))
        for k in range(101):
            _, v, a, j = prof.at(prof.duration * k / 100)
            assert abs(a) <= amax * (1 + 1e-9) and abs(j) <= jmax * (1 + 1e-9)
            assert abs(v) <= max(vmax, coast) * (1 + 1e-9) + 1e-9


def _check_series(traj: Trajectory, t0: float, t1: float, lim: Limits, dt: float = 0.002) -> None:
    prev = traj.sample(t0)
    t = t0 + dt
    vmax = max(lim.v_h_m_s, lim.v_up_m_s, lim.v_down_m_s)
    amax = max(lim.a_h_m_s2, lim.a_up_m_s2, lim.a_down_m_s2)
    while t <= t1:
        r = traj.sample(t)
        p0, p1 = (prev.north_m, prev.east_m, prev.down_m), (r.north_m, r.east_m, r.down_m)
        v0, v1 = (prev.v_north_m_s, prev.v_east_m_s, prev.v_down_m_s), (r.v_north_m_s, r.v_east_m_s, r.v_down_m_s)
        a0, a1 = (prev.a_north_m_s2, prev.a_east_m_s2, prev.a_down_m_s2), (r.a_north_m_s2, r.a_east_m_s2, r.a_down_m_s2)
        assert math.dist(p0, p1) <= vmax * 1.75 * dt + 1e-9
        assert math.dist(v0, v1) <= amax * 1.75 * dt + 1e-9
        assert math.dist(a0, a1) <= lim.jerk_m_s3 * 1.75 * dt + 1e-9
        assert math.hypot(r.v_north_m_s, r.v_east_m_s) <= lim.v_h_m_s * 1.001
        assert math.hypot(r.a_north_m_s2, r.a_east_m_s2) <= lim.a_h_m_s2 * 1.001
        assert abs(r.yaw_rate_rad_s) <= lim.yaw_rate_rad_s * 1.001
        assert abs(r.yaw_rate_rad_s - prev.yaw_rate_rad_s) <= lim.yaw_accel_rad_s2 * 1.01 * dt + 1e-9
        prev = r
        t += dt


def test_trajectory_continuous_and_bounded_across_replans() -> None:
    lim = Limits()
    rng = random.Random(3)
    traj = Trajectory(0.0, (0.0, 0.0, 0.0), 0.0)
    t = 0.0
    traj.go_to(t, (0.0, 0.0, -3.0), lim)
    for _ in range(25):
        dt = rng.uniform(0.05, 3.0)
        _check_series(traj, t, t + dt, lim)
        t += dt
        choice = rng.random()
        if choice < 0.6:
            traj.go_to(t, (rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-8, -1)), lim)
        elif choice < 0.8:
            traj.hold(t, lim)
        else:
            traj.descend(t, 0.7, lim)
        traj.yaw_to(t, rng.uniform(-math.pi, math.pi), lim)
    _check_series(traj, t, t + 10.0, lim)


def test_trajectory_ends_at_target_and_at_rest() -> None:
    lim = Limits()
    traj = Trajectory(0.0, (0.0, 0.0, 0.0), 0.0)
    arrive = traj.go_to(0.0, (5.0, -2.0, -3.0), lim)
    traj.yaw_to(0.0, 3.0, lim)
    assert not traj.finished(arrive - 0.1)
    r = traj.sample(max(arrive, traj.end_time()) + 0.01)
    assert (r.north_m, r.east_m, r.down_m) == pytest.approx((5.0, -2.0, -3.0), abs=1e-9)
    assert r.yaw_rad == pytest.approx(3.0, abs=1e-9)
    assert traj.finished(traj.end_time())


def test_yaw_turns_the_short_way() -> None:
    lim = Limits()
    traj = Trajectory(0.0, (0.0, 0.0, 0.0), 3.0)
    traj.yaw_to(0.0, -3.0, lim)  # 0.28 rad through +-pi, not 6 rad the long way
    end = traj.sample(traj.end_time() + 1.0).yaw_rad
    assert end == pytest.approx(3.0 + (2 * math.pi - 6.0), abs=1e-9)


def test_limits_refuse_nonpositive() -> None:
    with pytest.raises(ValueError):
        Limits(v_h_m_s=0.0)

"""The land detector (autopilot/vehicle/land_detector.py) on hand-made estimates: which motion counts as still."""

from __future__ import annotations

import pytest

from autopilot.vehicle.land_detector import LandDetector, Transition
from dscquad.types import VehicleState

WEIGHT_N = 20.0
IDLE_N = 0.4


def at(t_s: float, down_m: float, v_north_m_s: float = 0.0, v_down_m_s: float = 0.0) -> VehicleState:
    return VehicleState(round(t_s * 1e6), 0.0, 0.0, down_m, 0.0, 0.0, 0.0, v_north_m_s, 0.0, v_down_m_s, 0, 0, 0)


def flying_detector() -> LandDetector:
    """Armed on the ground at 0 m, risen 1 m (flying), back down at 0 m and hovering there for 1 s (at 500 Hz)."""
    ld = LandDetector()
    ld.first_state(at(0.0, 0.0))
    ld.armed(at(0.0, 0.0))
    assert ld.update(at(1.0, -1.0), WEIGHT_N, WEIGHT_N, flying=True) is Transition.TAKEOFF
    for k in range(500):
        assert ld.update(at(1.0 + k * 0.002, 0.0), WEIGHT_N, WEIGHT_N, flying=True) is None
    return ld


def first_landing_s(
    ld: LandDetector, v_north_m_s: float, v_down_m_s: float = 0.0, down_rate_m_s: float | None = None
) -> float | None:
    """Idle thrust for 3 s (500 Hz) with the estimate's velocity as given and its position moving at
    ``down_rate_m_s`` (None: at ``v_down_m_s``, a consistent estimate); when landed was declared."""
    rate = v_down_m_s if down_rate_m_s is None else down_rate_m_s
    for k in range(1500):
        t = 2.0 + k * 0.002
        s = at(t, rate * (t - 2.0), v_north_m_s, v_down_m_s)
        if ld.update(s, IDLE_N, WEIGHT_N, flying=True) is Transition.LANDING:
            return t - 2.0
    return None


@pytest.mark.parametrize("v_north_m_s", [0.0, 0.6, 0.9, 1.4])
def test_on_the_ground_at_idle_an_estimate_sliding_slower_than_px4s_1_5_m_s_is_landed_after_the_trigger_time(
    v_north_m_s: float,
) -> None:
    """After a touchdown the estimate's horizontal velocity wanders (0.3-0.9 m/s seen at sensor level: the rigid
    contact levels the airframe without the gyro feeling it, and the tilt left in the estimate turns gravity into a
    sideways acceleration until the rest constraints level it).  PX4 calls that still (LNDMC_XY_VEL_MAX 1.5 m/s); a
    0.5 m/s limit kept resetting maybe-landed, handing the airframe back to the controller on the ground."""
    landed_after_s = first_landing_s(flying_detector(), v_north_m_s)
    assert landed_after_s == pytest.approx(LandDetector.TRIGGER_S, abs=0.003)


@pytest.mark.parametrize(("v_north_m_s", "v_down_m_s"), [(1.6, 0.0), (0.0, 0.35), (0.0, -0.35)])
def test_an_estimate_moving_faster_than_the_thresholds_is_never_landed(v_north_m_s: float, v_down_m_s: float) -> None:
    assert first_landing_s(flying_detector(), v_north_m_s, v_down_m_s) is None


def test_a_velocity_estimate_held_off_zero_while_the_position_stays_put_still_lands_on_the_down_rate() -> None:
    """PX4's z_deriv: an estimate run off on the ground says 3 m/s down while its position, pulled back by every
    fusion, stays put; the down position's rate says still, so the vehicle lands (and the estimator is then told
    it rests, which zeroes the velocity)."""
    landed_after_s = first_landing_s(flying_detector(), 0.0, v_down_m_s=3.0, down_rate_m_s=0.0)
    assert landed_after_s == pytest.approx(LandDetector.TRIGGER_S, abs=0.003)


def test_a_vehicle_really_descending_at_idle_is_not_landed_by_its_down_rate() -> None:
    """Sinking 0.5 m/s in both the velocity and the position (a descent, not a biased velocity): never landed."""
    ld = flying_detector()
    assert first_landing_s(ld, 0.0, v_down_m_s=0.5) is None
    assert ld.down_rate_m_s == pytest.approx(0.5)

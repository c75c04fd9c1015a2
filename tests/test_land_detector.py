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
    """Armed on the ground at 0 m, then risen 1 m: flying."""
    ld = LandDetector()
    ld.first_state(at(0.0, 0.0))
    ld.armed(at(0.0, 0.0))
    assert ld.update(at(1.0, -1.0), WEIGHT_N, WEIGHT_N, flying=True) is Transition.TAKEOFF
    return ld


def first_landing_s(ld: LandDetector, v_north_m_s: float, v_down_m_s: float = 0.0) -> float | None:
    """Idle thrust on the ground for 3 s (500 Hz) with the estimate moving as given; when landed was declared."""
    for k in range(1500):
        t = 2.0 + k * 0.002
        if ld.update(at(t, 0.0, v_north_m_s, v_down_m_s), IDLE_N, WEIGHT_N, flying=True) is Transition.LANDING:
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

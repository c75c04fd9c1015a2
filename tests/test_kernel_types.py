"""The types a ground station and the vehicle share live in the kernel, and the angle wrap is one.

A ground station's client (:mod:`mavlink_bridge.vehicle_client`) speaks
:mod:`dscquad.vehicle_types` and :mod:`dscquad.mission_items` without loading
flight code; the vehicle answers in the same objects.  The magnetometer's
heading (SITL) and the estimator's (autopilot) wrap with
:func:`dscquad.conventions.wrap_pi`, so they agree bit for bit.
"""

from __future__ import annotations

import math
import os
import random
import subprocess
import sys

import pytest
from vehicle_helpers import Bench

from autopilot.estimator.attitude import heading_from_mag
from dscquad import mission_items, vehicle_types
from dscquad.conventions import wrap_pi
from dscquad.vehicle_types import FlightMode, LandedState, Result
from mavlink_bridge.px4 import custom_mode, decode_custom_mode, mode_from_px4
from sitl.magnetometer import heading_from_field


@pytest.mark.parametrize("module", ["mavlink_bridge.vehicle_client", "missions.api"])
def test_a_ground_station_client_loads_no_flight_code(module: str) -> None:
    code = (
        f"import sys, {module}\n"
        "print(' '.join(sorted(m for m in sys.modules if m == 'autopilot' or m.startswith('autopilot.'))))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=dict(os.environ), check=True
    )
    assert done.stdout.strip() == "", f"{module} imported {done.stdout.strip()}"


def test_the_vehicle_answers_in_the_kernels_types() -> None:
    b = Bench()
    b.step()
    v = b.vehicle
    assert type(v.mode) is vehicle_types.FlightMode
    assert type(v.landed_state) is vehicle_types.LandedState and v.landed_state is LandedState.ON_GROUND
    assert type(v.home) is vehicle_types.Home
    result = v.arm()
    assert type(result) is vehicle_types.CommandResult and result.result is Result.ACCEPTED
    assert v.set_mission(mission_items.Mission((mission_items.Takeoff(-2.0),))).ok


@pytest.mark.parametrize("mode", list(FlightMode))
def test_every_mode_survives_the_px4_custom_mode_a_client_decodes(mode: FlightMode) -> None:
    assert mode_from_px4(*decode_custom_mode(custom_mode(mode))) is mode


@pytest.mark.parametrize("seed", range(4))
def test_the_sitl_and_the_estimator_read_the_same_heading_bit_for_bit(seed: int) -> None:
    rng = random.Random(seed)
    for _ in range(500):
        field = (rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6))
        roll, pitch = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2)
        declination = rng.uniform(-math.pi, math.pi)
        sitl_yaw = heading_from_field(field, roll, pitch, declination)
        est_yaw = heading_from_mag(field, roll, pitch, declination)
        assert sitl_yaw == est_yaw
        assert -math.pi <= sitl_yaw < math.pi


@pytest.mark.parametrize(
    ("angle", "wrapped"),
    [(math.pi, -math.pi), (-math.pi, -math.pi), (3.0 * math.pi, -math.pi), (0.5, 0.5), (2.0 * math.pi + 0.25, 0.25)],
)
def test_wrap_pi_wraps_to_the_half_open_interval(angle: float, wrapped: float) -> None:
    assert wrap_pi(angle) == pytest.approx(wrapped, abs=1e-12)
    assert -math.pi <= wrap_pi(angle) < math.pi

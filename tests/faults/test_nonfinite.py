"""Non-finite input is a data error, never a crash (docs/reliability.md, "Non-finite input").

The campaign's reproductions: after good states, one ODOMETRY with north = NaN killed the autopilot in
telemetry; one NaN barometer or vision sample poisoned the estimator for good (its gate test ``ratio > 1`` is
false for NaN).  Here a fake simulator bound to the port the autopilot is pinned to sends the states, so the
autopilot is the real process; the estimator is driven directly with the sensor suite's samples.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from vehicle_helpers import Gcs, free_instance, free_udp_port

from autopilot.estimator import Estimator, EstimatorParams
from dscquad.geo import GeoOrigin
from dscquad.sensor_types import SensorSamples
from faults.fakesim import DT_US, REST, FakeSimulator, log_stats, start_autopilot, stop, vehicle_options
from mavlink_bridge.link import SIM_PORT
from mavlink_bridge.services import telemetry
from sitl.sensor_suite import PositionSource, SensorSuite, SensorSuiteParams


@pytest.mark.parametrize("field", ["north_m", "v_down_m_s", "omega_z_rad_s"])
def test_one_non_finite_state_among_good_ones_is_dropped_counted_and_the_vehicle_serves_on(
    tmp_path: Path, field: str
) -> None:
    """Issue 20: 999 good states, one with NaN, and the autopilot died in telemetry._i32 (GcsEndpoint.tick)."""
    n = free_instance()
    gcs_port, api_port = free_udp_port(), free_udp_port()
    sim = FakeSimulator(SIM_PORT + n)
    gcs = Gcs(gcs_port)
    proc, err = start_autopilot(tmp_path, sim, *vehicle_options(n, gcs_port, api_port))
    try:
        sim.send(999)
        bad: dict[str, Any] = {field: math.nan}
        sim.send(1, **bad)
        sim.send(300)
        gcs.wait("GLOBAL_POSITION_INT", 10)  # telemetry flows after the bad state
        assert proc.poll() is None, err.read_text()
        assert gcs.command(400, 1.0).result is not None  # MAV_CMD_COMPONENT_ARM_DISARM is answered
    finally:
        code = stop(proc)
        sim.close()
        gcs.close()
    text = err.read_text()
    assert code == 4 and "Traceback" not in text, text
    assert log_stats(tmp_path)["nonfinite"] == 1


def test_persistent_non_finite_states_send_the_vehicle_into_failsafe_naming_the_field(tmp_path: Path) -> None:
    n = free_instance()
    gcs_port, api_port = free_udp_port(), free_udp_port()
    sim = FakeSimulator(SIM_PORT + n)
    gcs = Gcs(gcs_port)
    proc, err = start_autopilot(tmp_path, sim, "--clock", "realtime", *vehicle_options(n, gcs_port, api_port))
    try:
        sim.send(500)
        gcs.wait("HEARTBEAT", 10)
        sim.send(100, east_m=math.inf)
        gcs.wait("STATUSTEXT", 10, lambda m: "non-finite" in m.text)
        text = "".join(m.text for m in gcs.collect(1.0) if m.get_type() == "STATUSTEXT")  # the later chunks
        assert "east_m = inf" in text, text
        sim.send(100)
        assert proc.poll() is None, err.read_text()
    finally:
        code = stop(proc)
        sim.close()
        gcs.close()
    assert code == 4 and "Traceback" not in err.read_text(), err.read_text()
    assert log_stats(tmp_path)["nonfinite"] == 100


def test_persistent_non_finite_states_end_a_scenario_run_failed_naming_the_field(tmp_path: Path) -> None:
    ap_port = free_udp_port()
    sim = FakeSimulator(ap_port)
    proc, err = start_autopilot(tmp_path, sim, "--port", str(ap_port))
    try:
        sim.send(200)
        first_bad = sim.time_us + DT_US
        sim.send(100, down_m=math.nan)
        code = proc.wait(30)
        assert sim.wait_answered(first_bad, 2.0)  # in lockstep a bad state is answered too (the last command held)
    finally:
        stop(proc)
        sim.close()
    text = err.read_text()
    assert code == 2 and "Traceback" not in text, text
    assert "non-finite input from the simulator (ODOMETRY down_m = nan)" in text, text


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_telemetry_never_encodes_a_non_finite_number(value: float) -> None:
    assert telemetry._i32(value) in (0, 2**31 - 1, -(2**31))
    assert telemetry._i16(value) in (0, 32767, -32768)
    assert telemetry._i32(1e300) == 2**31 - 1 and telemetry._i16(-1e300) == -32768


def _hover_samples(source: PositionSource, seconds: float) -> list[SensorSamples]:
    """The samples of a vehicle at rest on the ground (perfect sensors), one list entry a step."""
    suite = SensorSuite(SensorSuiteParams(position_source=source), GeoOrigin(), DT_US * 1e-6)
    g = EstimatorParams().gravity_m_s2
    steps = round(seconds / (DT_US * 1e-6))
    return [suite.step(REST._replace(time_us=k * DT_US), (0.0, 0.0, -g)) for k in range(1, steps + 1)]


@pytest.mark.parametrize(
    ("source", "sensor", "field"),
    [
        (PositionSource.GPS, "baro", "pressure_altitude_m"),
        (PositionSource.MOCAP, "vision", "north_m"),
        (PositionSource.MOCAP, "imu", "accel_z_m_s2"),
        (PositionSource.GPS, "mag", "field_x_gauss"),
    ],
)
def test_the_estimator_drops_a_non_finite_sample_counts_it_and_stays_healthy(
    source: PositionSource, sensor: str, field: str
) -> None:
    """Issue 20: one NaN baro or vision sample poisoned the filter for good (``ratio > 1`` is false for NaN)."""
    samples = _hover_samples(source, 4.0)
    k = next(i for i, s in enumerate(samples) if i > 1000 and getattr(s, sensor) is not None)
    est, twin = Estimator(EstimatorParams(), GeoOrigin(), REST), Estimator(EstimatorParams(), GeoOrigin(), REST)
    for i, s in enumerate(samples):
        if i == k:
            est.update(s._replace(**{sensor: getattr(s, sensor)._replace(**{field: math.nan})}))
            twin.update(s._replace(**{sensor: None}))  # the twin never had the sample
        else:
            est.update(s)
            twin.update(s)
    state = est.state()
    assert all(math.isfinite(x) for x in state[1:]), state
    assert state == twin.state()  # dropped at the entry: as if it had never come
    assert est.rejected_nonfinite == 1 and twin.rejected_nonfinite == 0
    status = est.status()
    assert all(math.isfinite(x) for x in status.covariance_diagonal)
    assert not status.position_aiding_lost

"""Sensor-level SITL, integrated: scenarios, the two processes, the ESC, the vehicle's failsafe, the CLI.

The cores (sensor models, estimator) have their own tests (test_sensor_models.py,
test_estimator.py); these fly them together through the public interfaces:
scenario files, ``run_in_process`` / ``run_two_process``, the vehicle, the
``dscquad`` command.  Two-process runs use free loopback ports and bounded waits.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from autopilot.vehicle import StatusText
from dscquad.log_schema import COLUMNS, ESTIMATE_COLUMNS, HIL_COLUMNS
from dscquad.parameters import ParamError
from dscquad.types import MotorCommand, RunOutcome, SensorLevel, VehicleState
from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink, mavutil
from mavlink_bridge.gcs import GcsEndpoint
from mavlink_bridge.sensor_codec import SensorWire
from mavlink_bridge.services import telemetry
from missions.build import estimated_vehicle, simulator, vehicle
from missions.runner import read_timeseries, run_in_process
from missions.scenario import ScenarioError, load_scenario
from missions.two_process import free_udp_port, run_two_process
from sitl.esc import ActuatorParams, Esc

M = mavlink
POS = ("x", "y", "z")


def write(tmp_path: Path, name: str, body: str, duration_s: float = 20.0, reference: str = "paper") -> Path:
    path = tmp_path / f"{name}.toml"
    head = f'[scenario]\nname = "{name}"\nduration_s = {duration_s}\n\n[reference]\nkind = "{reference}"\n\n'
    path.write_text(head + body, encoding="utf-8")
    return path


PERFECT_NO_LATENCY = """
[sensors]
level = "hil"
position_source = "{source}"
noise_free = true

[sensors.gps]
latency_s = 0.0

[sensors.rtk]
latency_s = 0.0

[sensors.mocap]
latency_s = 0.0
"""

EVERYTHING = """
[sensors]
level = "hil"
position_source = "mocap"

[sensors.mocap]
provides_velocity = true

[estimator]
vision_position_noise_m = 0.005

[actuators]
motor_time_constant_up_s = 0.0125
motor_time_constant_down_s = 0.025
link_delay_steps = 2
"""

GPS_OUTAGE = """
[sensors]
level = "hil"
position_source = "gps"

[sensors.gps]
outage_start_s = {start}
outage_duration_s = {duration}
"""


def steps_table(record, names) -> np.ndarray:
    return np.column_stack([record.column(n) for n in names])


# ------------------------------------------------------------------ the closed loop against the state level


@pytest.mark.slow  # two 20 s flights per source
@pytest.mark.parametrize("source", ["gps", "rtk", "mocap"])
def test_with_perfect_sensors_and_no_latency_the_sensor_level_loop_flies_the_state_level_run(tmp_path, source):
    """Zero noise, zero latency: the true trajectory stays within 1e-4 m, rad and m/s of the state-level run.

    The bound is the estimator's (docs/estimator.md: the strapdown's discretisation of instantaneous
    samples, a few 1e-6 over eq. 15); the closed loop adds nothing on top of it.
    """
    state = run_in_process(load_scenario("nominal"))
    hil = run_in_process(load_scenario(write(tmp_path, "perfect", PERFECT_NO_LATENCY.format(source=source))))
    assert state.outcome is hil.outcome is RunOutcome.COMPLETED
    assert hil.columns == HIL_COLUMNS and state.columns == COLUMNS
    for names, bound in ((POS, 1e-4), (("phi", "theta", "psi"), 1e-4), (("vx", "vy", "vz"), 1e-4)):
        d = np.abs(steps_table(hil, names) - steps_table(state, names)).max()
        assert d < bound, (names, d)
    est = np.abs(steps_table(hil, [f"{n}_est" for n in POS]) - steps_table(hil, POS)).max()
    assert est < 5e-5  # the controller flew an estimate within 50 um of the truth


def test_a_sensor_level_run_records_estimate_and_truth_side_by_side_and_the_estimation_error(tmp_path):
    path = write(tmp_path, "mocap", EVERYTHING, duration_s=6.0)
    rec = run_in_process(load_scenario(path))
    assert rec.outcome is RunOutcome.COMPLETED and rec.table.shape == (3000, len(HIL_COLUMNS))
    from missions.runner import write_outputs

    metrics = write_outputs(rec, tmp_path / "out")
    ts = read_timeseries(tmp_path / "out" / "timeseries.csv")
    assert tuple(ts) == HIL_COLUMNS and set(ESTIMATE_COLUMNS) <= set(ts)
    e = metrics["estimation_error"]
    err = np.sqrt(sum((ts[f"{n}_est"] - ts[n]) ** 2 for n in POS))[ts["t"] >= 3.0]
    assert e["position_m"]["max"] == pytest.approx(err.max(), rel=1e-6)
    assert e["position_m"]["rms"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-6)
    assert 0.0 < e["position_m"]["rms"] < 0.01  # motion capture: millimetres
    assert 0.0 < e["attitude_deg"]["rms"] < 1.0 and e["velocity_m_s"]["max"] < 0.1
    assert e["aiding_lost_s"] == 0.0


def test_a_gps_outage_in_a_scenario_flight_is_flagged_for_as_long_as_no_fix_is_fused(tmp_path):
    """Outage of fixes valid in [3 s, 6 s): the last fix before it (valid 2.8 s, 120 ms late) is fused at
    2.92 s, aiding is lost 1 s later (EKF2's timeout); the first fix after it (valid 6.0 s) is fused at 6.12 s."""
    path = write(tmp_path, "outage", GPS_OUTAGE.format(start=3.0, duration=3.0), duration_s=8.0)
    rec = run_in_process(load_scenario(path))
    t, lost = rec.column("t"), rec.column("aiding_lost") > 0.5
    assert not lost[t < 3.9].any() and not lost[t > 6.13].any()
    assert lost[(t > 3.93) & (t < 6.11)].all()
    from missions.metrics import compute_metrics

    table = compute_metrics(rec).table
    assert table is not None and table.estimation_error is not None
    assert table.estimation_error.aiding_lost_s == pytest.approx(6.12 - 3.922, abs=0.01)


# ------------------------------------------------------------------ two processes


@pytest.mark.slow
@pytest.mark.parametrize("body", [EVERYTHING, GPS_OUTAGE.format(start=1.0, duration=1.5)], ids=["mocap", "gps"])
def test_a_two_process_sensor_level_run_is_bit_identical_to_its_in_process_twin(tmp_path, monkeypatch, body):
    """Every sample through HIL_SENSOR, HIL_GPS or VISION_*, the command back, motor lag and link delay on."""
    monkeypatch.chdir(tmp_path)
    sc = load_scenario(write(tmp_path, "twin", body, duration_s=4.0))
    two = run_two_process(sc, timeout_s=20.0, wall_timeout_s=180.0)
    assert two.outcome is RunOutcome.COMPLETED, two.detail
    one = run_in_process(sc, wire=SensorWire(sc.nominal.omega_max_rad_s))
    assert two.columns == one.columns == HIL_COLUMNS
    assert two.table.shape == one.table.shape == (2000, len(HIL_COLUMNS))
    assert np.array_equal(two.table, one.table)
    plain = run_in_process(sc)  # without the wire: float64 samples, a different (valid) flight
    assert not np.array_equal(plain.table, one.table)


def _tlog_messages(path: Path) -> list[mavlink.MAVLink_message]:
    log = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while (m := log.recv_match(blocking=False)) is not None:
            out.append(m)
    finally:
        log.close()
    return out


@pytest.mark.slow
@pytest.mark.parametrize("source, message, period_us", [("gps", "HIL_GPS", 200_000),
                                                          ("mocap", "VISION_POSITION_ESTIMATE", 10_000)])  # fmt: skip
def test_the_tlog_shows_hil_sensor_at_the_imu_rate_and_the_position_source_at_its_own(
    tmp_path, monkeypatch, source, message, period_us
):
    monkeypatch.chdir(tmp_path)
    sc = load_scenario(write(tmp_path, source, f'[sensors]\nlevel = "hil"\nposition_source = "{source}"\n', 2.0))
    tlog = tmp_path / "run.tlog"
    rec = run_two_process(sc, timeout_s=20.0, wall_timeout_s=120.0, tlog_path=tlog)
    assert rec.outcome is RunOutcome.COMPLETED, rec.detail
    msgs = _tlog_messages(tlog)
    hil = sorted({m.time_usec for m in msgs if m.get_type() == "HIL_SENSOR"})
    assert hil == [k * 2_000 for k in range(sc.steps)]  # 500 Hz: every step, the tick
    imu_bits = 0b111111
    first = {m.time_usec: m.fields_updated for m in msgs if m.get_type() == "HIL_SENSOR"}
    assert all(f & imu_bits == imu_bits for f in first.values())  # the IMU at 500 Hz
    baro = [t for t, f in first.items() if f & M.HIL_SENSOR_UPDATED_ABS_PRESSURE]
    mag = [t for t, f in first.items() if f & M.HIL_SENSOR_UPDATED_XMAG]
    assert np.all(np.diff(baro) == 20_000) and np.all(np.diff(mag) == 50_000)  # 50 Hz, 20 Hz
    src = sorted({int(getattr(m, "time_usec", getattr(m, "usec", -1))) for m in msgs if m.get_type() == message})
    assert len(src) >= 2 and np.all(np.diff(src) == period_us)  # 5 Hz GPS, 100 Hz motion capture
    controls = {m.time_usec for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"}
    assert controls == set(hil)  # one command per tick, echoing its time


@pytest.mark.slow
def test_processes_at_different_levels_refuse_each_other_naming_both(tmp_path):
    port = str(free_udp_port())
    base = [load_scenario("nominal").source, "--port", port, "--timeout", "20"]
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", *base, "--sensors", "state"], cwd=tmp_path,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    sim = subprocess.Popen([sys.executable, "-m", "sitl", *base, "--sensors", "hil", "--duration", "1"],
                           cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    try:
        _, ap_err = ap.communicate(timeout=60)
        _, sim_err = sim.communicate(timeout=60)
    finally:
        for p in (ap, sim):
            if p.poll() is None:
                p.kill()
                p.wait(5)
    assert ap.returncode == RunOutcome.FAILED.exit_code
    assert "sends hil level (HIL_SENSOR) but this autopilot runs --sensors state" in ap_err.decode()
    assert sim.returncode == RunOutcome.PEER_LOST.exit_code, sim_err.decode()


# ------------------------------------------------------------------ the command line


def _dscquad(*args: str, cwd: Path, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "missions.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


@pytest.mark.parametrize("two_process", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["in-process", "two"])
def test_dscquad_run_nominal_at_sensor_level_completes_with_the_estimate_in_its_outputs(tmp_path, two_process):
    args = ["run", "nominal", "--sensors", "hil", "--out", str(tmp_path / "out")]
    done = _dscquad(*args, *([] if two_process else ["--in-process"]), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "estimation error" in done.stdout
    ts = read_timeseries(tmp_path / "out" / "timeseries.csv")
    assert tuple(ts) == HIL_COLUMNS and ts["t"].size == 10_000
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["outcome"] == "completed" and metrics["position_source"] == "gps"
    assert 0.1 < metrics["estimation_error"]["position_m"]["rms"] < 5.0  # GPS: metres, not millimetres


@pytest.mark.parametrize("program", ["run nominal --out x", "sitl nominal", "autopilot nominal", "replay", "fly"])
def test_every_command_refuses_a_bad_sensor_level(tmp_path, program):
    done = _dscquad(*program.split(), "--sensors", "sensor", cwd=tmp_path, timeout=60)
    assert done.returncode == 2
    assert "--sensors" in done.stderr and "'sensor'" in done.stderr and "state" in done.stderr


# ------------------------------------------------------------------ scenario files


@pytest.mark.parametrize(
    "body, expected",
    [
        ('[sensors]\nlevel = "sensor"\n', "[sensors] level: expected one of ['state', 'hil'], got 'sensor'"),
        ('[sensors]\nposition_source = "rtk"\n', "[sensors] position_source: used only with level = 'hil'"),
        ('[sensors]\nlevel = "hil"\nposition_source = "lidar"\n', "position_source"),
        (
            '[sensors]\nlevel = "hil"\n[sensors.imu]\nrate_hz = 1000.0\n',
            "imu rate_hz = 1000: expected at most the step",
        ),
        ('[sensors]\nlevel = "hil"\n[sensors.imu]\nnoise = 1.0\n', "[sensors] imu: unknown key 'noise'"),
        ('[sensors]\nlevel = "hil"\nnoise_free = "yes"\n', "noise_free: expected true or false"),
        ('[sensors]\nlevel = "hil"\n[sensors.gps]\nlatency_s = -0.1\n', "latency_s = -0.1"),
        ("[estimator]\nbaro_noise_m = 1.0\n", "[estimator]: used only with [sensors] level = 'hil'"),
        ('[sensors]\nlevel = "hil"\n[estimator]\nbaro_noise_m = 0.0\n', "baro_noise_m = 0.0"),
        ('[sensors]\nlevel = "hil"\n[noise]\nenabled = true\nnorth_m = 0.1\n', "the state-level noise is not applied"),
        ("[actuators]\nlink_delay_steps = 1.5\n", "link_delay_steps = 1.5: expected a whole number of steps"),
        ("[actuators]\nlink_delay_steps = 51\n", "link_delay_steps = 51"),
        ("[actuators]\nmotor_time_constant_up_s = -0.01\n", "motor_time_constant_up_s = -0.01"),
        ("[actuators]\nmotor_lag = true\n", "[actuators]: unknown key 'motor_lag'"),
    ],
)
def test_bad_sensor_estimator_and_actuator_tables_are_refused_naming_the_key(tmp_path, body, expected):
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, "bad", body))
    assert expected in str(err.value) and "bad.toml" in str(err.value)


def test_noise_free_keeps_rates_and_latencies_and_lays_the_tables_on_top(tmp_path):
    body = '[sensors]\nlevel = "hil"\nposition_source = "rtk"\nnoise_free = true\n[sensors.rtk]\nlatency_s = 0.2\n'
    sc = load_scenario(write(tmp_path, "quiet", body))
    rtk, imu = sc.sensors.suite.rtk, sc.sensors.suite.imu
    assert (rtk.horizontal_error_sd_m, rtk.horizontal_velocity_sd_m_s, rtk.latency_s, rtk.rate_hz) == (
        0.0,
        0.0,
        0.2,
        10.0,
    )
    assert imu.gyro_noise_density_rad_s_rt_hz == imu.accel_turn_on_bias_sd_m_s2 == 0.0 and imu.rate_hz == 500.0
    assert sc.sensors.suite.mocap.latency_s == 0.01 and sc.sensors.suite.baro.pressure_noise_sd_pa == 0.0


def test_the_sensors_option_overrides_the_level_and_says_what_it_ignores():
    noise = load_scenario("noise")
    assert noise.level is SensorLevel.STATE and noise.ignored() == []
    hil = noise.with_level("hil")
    assert hil.level is SensorLevel.HIL and hil.sensors.suite == noise.sensors.suite
    assert "[noise]" in hil.ignored()[0]
    assert hil.with_level(None) is hil and hil.with_level(SensorLevel.HIL) is hil


# ------------------------------------------------------------------ actuators: link delay and motor lag


def test_the_link_delay_applies_command_k_at_step_k_plus_d_and_holds_the_first_until_then():
    esc = Esc(ActuatorParams(link_delay_steps=3), 0.002)
    applied = [esc.apply(MotorCommand(k * 2000, *(100.0 + k,) * 4)) for k in range(8)]
    assert [a.omega_1_rad_s for a in applied] == [100.0, 100.0, 100.0, 100.0, 101.0, 102.0, 103.0, 104.0]
    assert [a.time_us for a in applied] == [k * 2000 for k in range(8)]


def test_the_motor_lag_follows_the_exact_mean_of_the_first_order_response():
    esc = Esc(ActuatorParams(motor_time_constant_up_s=0.02, motor_time_constant_down_s=0.04), 0.002)
    assert esc.apply(MotorCommand(0, *(500.0,) * 4)).omega_1_rad_s == 500.0  # starts at the first command
    up = esc.apply(MotorCommand(2000, *(600.0,) * 4)).omega_1_rad_s
    tau, dt = 0.02, 0.002
    assert up == pytest.approx(600.0 - 100.0 * tau / dt * (1 - math.exp(-dt / tau)), rel=1e-12)
    assert esc.motor_speeds_rad_s == pytest.approx((600.0 - 100.0 * math.exp(-dt / tau),) * 4, rel=1e-12)


def test_a_link_delay_of_d_steps_flies_exactly_as_a_hand_made_delay_line(tmp_path):
    delayed = load_scenario(write(tmp_path, "delay", "[actuators]\nlink_delay_steps = 2\n", duration_s=3.0))
    rec = run_in_process(delayed)
    plain = dataclasses.replace(delayed, actuators=ActuatorParams())
    sim = simulator(plain)
    from missions.build import flight_core

    flight = flight_core(plain)
    sent: list[MotorCommand] = []
    truth = []
    for _ in range(plain.steps):
        truth.append(sim.truth.values())
        _, out = flight.control(sim.truth)
        sent.append(out.command)
        sim.advance(sent[max(0, len(sent) - 3)]._replace(time_us=sim.time_us))
    names = ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")
    assert np.array_equal(steps_table(rec, names), np.array(truth))


def test_ideal_actuators_build_no_esc_and_the_state_level_run_is_unchanged():
    sc = load_scenario("nominal")
    assert sc.actuators == ActuatorParams() and sc.actuators.ideal
    assert simulator(sc).esc is None and simulator(sc).suite is None
    with pytest.raises(ParamError):
        ActuatorParams(link_delay_steps=-1)


# ------------------------------------------------------------------ the vehicle's failsafe on a GPS outage


def _gps_status_bits(ep: GcsEndpoint) -> tuple[bool, bool]:
    """SYS_STATUS's GPS bit (present, healthy); GPS_RAW_INT agrees (a 3D fix exactly when healthy)."""
    msg = telemetry.build(ep, M.MAVLINK_MSG_ID_SYS_STATUS, ep.vehicle.last_state, 0.0)
    raw = telemetry.build(ep, M.MAVLINK_MSG_ID_GPS_RAW_INT, ep.vehicle.last_state, 0.0)
    assert msg is not None and raw is not None
    gps = M.MAV_SYS_STATUS_SENSOR_GPS
    healthy = bool(msg.onboard_control_sensors_health & gps)
    assert raw.fix_type == (M.GPS_FIX_TYPE_3D_FIX if healthy else M.GPS_FIX_TYPE_NO_FIX)
    return bool(msg.onboard_control_sensors_present & gps), healthy


def test_a_gps_outage_in_flight_makes_the_vehicle_land_says_so_and_clears_the_gps_health(tmp_path):
    """Hovering on GPS at 2.5 m, fixes stop at 14 s: aiding is lost 1 s after the last fused fix; the vehicle
    announces it, switches to Land (PX4's COM_POSCTL_NAVL = 1 without RC), lands on its dead-reckoned estimate
    and disarms; SYS_STATUS reports the GPS unhealthy; it refuses to arm without a position estimate."""
    sc = load_scenario(write(tmp_path, "outage", GPS_OUTAGE.format(start=14.0, duration=100.0), reference="hold"))
    sim = simulator(sc, ground_down_m=0.0)
    v = vehicle(sc)
    nav = estimated_vehicle(sc, v)
    events: list[str] = []

    def fly(seconds: float) -> None:
        for _ in range(round(seconds / sc.run.dt_s)):
            _, _, out = nav.step(sim.time_us, sim.sample())
            sim.advance(out.command)
            events.extend(e.text for e in v.drain_events() if isinstance(e, StatusText))

    with GcsEndpoint(v, gcs_port=free_udp_port(), api_port=free_udp_port(), gcs_local_port=0, api_local_port=0) as ep:
        fly(0.05)
        assert not v.position_ok and "no position estimate (no position fix yet)" in v.prearm_failures()
        assert _gps_status_bits(ep) == (True, False)
        fly(1.95)  # aligned on the ground, first fixes fused
        assert v.position_ok and v.prearm_failures() == [] and _gps_status_bits(ep) == (True, True)
        assert v.arm().ok and v.takeoff().ok
        fly(12.0)  # t = 14 s: hovering at MIS_TAKEOFF_ALT (on the estimate)
        assert v.mode is FlightMode.HOLD and not v.landed and sim.truth.down_m < -1.0
        fly(0.9)  # the last fix before the outage was fused at 14.0 - 0.2 + 0.12 s: not lost yet
        assert v.mode is FlightMode.HOLD and v.position_ok
        fly(0.2)
        assert v.mode is FlightMode.LAND and not v.position_ok
        assert v.failsafe == "position estimate lost (no position fix fused for 1 s)"
        assert "Failsafe: position estimate lost (no position fix fused for 1 s), switching to Land" in events
        assert _gps_status_bits(ep) == (True, False)
        fly(15.0)
        assert v.landed and not v.armed and abs(sim.truth.down_m) < 1e-9
        assert events.index("Landing detected") < events.index("Disarmed by auto disarm (after landing)")
        assert not v.arm().ok and "no position estimate" in v.arm().reason
        assert not v.set_mode(FlightMode.HOLD).ok


def test_three_sensor_level_sorties_in_a_row_each_land_within_2_s_of_touchdown_and_stay_put_on_the_ground():
    """The vehicle on its estimate (default GPS noise), three times: take off, hold, land.  Each touchdown is
    detected within 2 s (the estimator feels the stop and, told by the land detector, holds still on the
    ground); the vehicle disarms by itself; the estimate neither sinks nor slides while it stands; before the
    first arming it reports home and zero altitude."""
    sc = load_scenario("nominal").with_level("hil")
    sim = simulator(sc, ground_down_m=0.0)
    v = vehicle(sc)
    nav = estimated_vehicle(sc, v)
    dt = sc.run.dt_s

    def fly(seconds: float, until=None) -> bool:
        for _ in range(round(seconds / dt)):
            nav.step(sim.time_us, sim.sample())
            sim.advance(v.last_output.command)  # type: ignore[union-attr]
            v.drain_events()
            if until is not None and until():
                return True
        return until is None

    fly(2.0)
    e, home = nav.last_estimate, v.home
    assert e is not None and home is not None and v.position_ok
    assert abs(e.down_m - home.down_m) < 0.01 and math.hypot(e.north_m - home.north_m, e.east_m - home.east_m) < 0.01
    for sortie in range(3):
        assert v.arm().ok and v.takeoff().ok, v.prearm_failures()
        assert fly(10.0, lambda: not v.landed)  # took off
        fly(8.0)
        assert v.land().ok
        assert fly(30.0, lambda: sim.model.on_ground), f"sortie {sortie}: no touchdown"
        touchdown_s = sim.time_us * 1e-6
        assert fly(2.0, lambda: v.landed), f"sortie {sortie}: not landed 2 s after touchdown"
        landed = nav.last_estimate
        assert landed is not None
        assert fly(10.0, lambda: not v.armed), f"sortie {sortie}: not disarmed"
        fly(3.0)
        e = nav.last_estimate
        assert e is not None and v.position_ok, f"sortie {sortie} at {touchdown_s:.1f} s: position lost on the ground"
        assert abs(e.down_m - landed.down_m) < 0.05 and math.hypot(e.v_north_m_s, e.v_east_m_s, e.v_down_m_s) < 0.05
        assert math.hypot(e.north_m - landed.north_m, e.east_m - landed.east_m) < 0.05


def test_three_sensor_level_sorties_at_a_ground_stations_pace_each_land_within_2_s_of_touchdown() -> None:
    """The sorties as MAVSDK flies them (tests/test_gcs_clients.py), in lockstep: wait until armable, arm, take off,
    land once 2.2 m is passed, each after a pause (a client's latency on a loaded machine, in simulation time).  At
    this pace a land detector that called 0.5 m/s of horizontal estimate motion "moving" never landed the second
    sortie: after the touchdown the estimate slid at up to 0.9 m/s, maybe-landed kept resetting, the controller took
    the airframe back on the ground and rocked it (the rigid contact levelling it unfelt by the gyro), and the
    estimate ran off below the ground at 2-3 m/s (as MAVSDK saw it in real time).  Each touchdown must be detected
    within 2 s and the estimate be still on the ground after the vehicle disarmed itself.  The mechanism itself is
    pinned in tests/test_land_detector.py; this flight shows it end to end."""
    first_arm_s, arm_after_s, takeoff_after_s, land_after_s = 4.052, 1.740, 0.347, 1.105
    sc = load_scenario("nominal").with_level("hil")
    sim = simulator(sc, ground_down_m=0.0)
    v = vehicle(sc)
    nav = estimated_vehicle(sc, v)
    dt = sc.run.dt_s

    def fly(seconds: float, until: Callable[[], bool] | None = None) -> bool:
        for _ in range(round(seconds / dt)):
            nav.step(sim.time_us, sim.sample())
            sim.advance(v.last_output.command)  # type: ignore[union-attr]
            v.drain_events()
            if until is not None and until():
                return True
        return until is None

    def estimate() -> VehicleState:
        e = nav.last_estimate
        assert e is not None
        return e

    fly(first_arm_s)
    delays = []
    for sortie in range(3):
        assert fly(20.0, lambda: v.position_ok and not v.prearm_failures()), f"sortie {sortie}: not armable"
        fly(arm_after_s)
        assert v.arm().ok, v.prearm_failures()
        fly(takeoff_after_s)
        assert v.takeoff().ok
        home = v.home
        assert home is not None

        def climbed(above_m: float = home.down_m - 2.2) -> bool:
            return estimate().down_m < above_m

        assert fly(20.0, climbed), f"sortie {sortie}: no climb"
        fly(land_after_s)
        assert v.land().ok
        assert fly(30.0, lambda: sim.model.on_ground), f"sortie {sortie}: no touchdown"
        touchdown_us = sim.time_us
        landed = fly(10.0, lambda: v.landed)
        e = estimate()
        ran_off = f"estimate down {e.down_m:+.2f} m, {e.v_down_m_s:+.2f} m/s"
        assert landed, f"sortie {sortie}: not landed 10 s after touchdown, {ran_off}"
        delays.append((sim.time_us - touchdown_us) * 1e-6)
        assert fly(10.0, lambda: not v.armed), f"sortie {sortie}: not disarmed"
        fly(3.0)
        e = estimate()
        assert math.hypot(e.v_north_m_s, e.v_east_m_s, e.v_down_m_s) < 0.05, f"sortie {sortie}: estimate moving"
    assert all(d < 2.0 for d in delays), delays


# ------------------------------------------------------------------ dscquad fly at sensor level, flown by MAVSDK


@pytest.mark.slow
def test_dscquad_fly_at_sensor_level_flies_a_mavsdk_mission_on_its_estimate(tmp_path):
    """Two processes (SITL sending HIL_SENSOR/HIL_GPS, the vehicle estimating), free ports, MAVSDK's mission API."""
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed (pip install -e '.[clients]')")
    import asyncio

    from mavsdk.mission import MissionItem, MissionPlan
    from test_fly_two_process import fly
    from vehicle_helpers import deg_offset

    api, grpc_port = free_udp_port(), free_udp_port()
    log: list[str] = []

    async def script() -> None:
        drone = mavsdk.System(port=grpc_port)
        await drone.connect(system_address=f"udpin://127.0.0.1:{api}")
        try:
            async for st in drone.core.connection_state():
                if st.is_connected:
                    break
            async for health in drone.telemetry.health():  # the estimator aligned and the first fixes fused
                if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
                    break
            log.append("healthy")
            await drone.action.arm()
            home = None
            async for h in drone.telemetry.home():
                home = h
                break
            assert home is not None
            items = []
            for dn, de in ((4.0, 0.0), (4.0, 4.0)):
                dlat, dlon = deg_offset(home.latitude_deg, dn, de)
                items.append(MissionItem(home.latitude_deg + dlat, home.longitude_deg + dlon, 3.0, 2.0, False,
                                         math.nan, math.nan, MissionItem.CameraAction.NONE, math.nan, math.nan,
                                         math.nan, math.nan, math.nan, MissionItem.VehicleAction.NONE))  # fmt: skip
            await drone.mission.upload_mission(MissionPlan(items))
            log.append("uploaded")
            await drone.mission.start_mission()  # from the ground: the vehicle takes off first
            async for progress in drone.mission.mission_progress():
                if progress.current == progress.total == 2:
                    break
            assert await drone.mission.is_mission_finished()
            log.append("mission finished")
            async for pos in drone.telemetry.position_velocity_ned():  # the estimate, as PX4 reports it
                assert math.hypot(pos.position.north_m - 4.0, pos.position.east_m - 4.0) < 1.5
                break
            await drone.action.land()
            async for in_air in drone.telemetry.in_air():
                if not in_air:
                    break
            async for armed in drone.telemetry.armed():
                if not armed:
                    break
            log.append("landed and disarmed")
        finally:
            drone._stop_mavsdk_server()

    with fly(tmp_path, "--speed", "2", "--sensors", "hil", api_port=api) as (proc, _):
        try:
            asyncio.run(asyncio.wait_for(script(), timeout=150))
        except TimeoutError:
            pytest.fail(f"MAVSDK flight at sensor level timed out after {log}")
        assert proc.poll() is None, "fly stopped by itself"
    assert log == ["healthy", "uploaded", "mission finished", "landed and disarmed"]

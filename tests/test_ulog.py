"""ULog: dscquad's flights read back by pyulog (PX4's reader) and its command-line tools, value for value.

Every ``run``, replay flight and ``fly`` session writes a ULog (missions/ulog/, docs/logs.md); the values
in it are those of the run's timeseries.csv after the float32 the format stores.
"""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dscquad.log_schema import BATTERY_COLUMNS
from missions.runner import read_timeseries
from missions.ulog import encoder
from missions.ulog.flight_log import STATE, FlightLog, VehicleConstants, quaternion

pyulog = pytest.importorskip("pyulog", reason="pyulog not installed (pip install -e '.[test]')")
BIN = Path(sys.executable).parent


def _read(path: Path) -> Any:
    return pyulog.ULog(str(path))


def _topic(log: Any, name: str) -> dict[str, np.ndarray]:
    data: dict[str, np.ndarray] = log.get_dataset(name).data
    return data


def _at(ts: dict[str, np.ndarray], t_us: np.ndarray) -> np.ndarray:
    """The CSV rows whose time is each logged timestamp."""
    rows = np.searchsorted(np.rint(ts["t"] * 1e6).astype(np.int64), t_us)
    assert np.array_equal(np.rint(ts["t"][rows] * 1e6), t_us), "a logged timestamp that is not a step of the run"
    return rows


def _f32(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)


def _eq32(logged: np.ndarray, csv: np.ndarray, what: str = "") -> None:
    """The logged float32 is the CSV's value in float32, within one float32 rounding step.

    The CSV keeps 10 significant digits, so its value and the run's float64 can round to adjacent floats.
    """
    np.testing.assert_allclose(logged, _f32(csv), rtol=1.2e-7, atol=1e-30, err_msg=what)


def test_encoder_round_trips_through_pyulog_with_formats_info_params_and_messages() -> None:
    topic = encoder.Topic(
        "demo", (("uint64_t", "timestamp", 1), ("float", "x", 1), ("double", "d", 1), ("uint8_t", "k", 1))
    )
    other = encoder.Topic("other", (("uint64_t", "timestamp", 1), ("int32_t", "v", 3)))
    fh = io.BytesIO()
    w = encoder.ULogWriter(fh, start_us=5)
    w.definitions([topic, other], info={"sys_name": "dscquad", "n": 3}, params={"P_INT": 7, "P_FLOAT": 0.25})
    a, b = w.subscribe(topic), w.subscribe(other)
    rec = topic.records(3)
    rec["timestamp"], rec["x"], rec["d"], rec["k"] = [10, 30, 50], [1.5, -2.0, 3.25], [1e-300, 2.0, 3.0], [1, 2, 255]
    rec2 = other.records(2)
    rec2["timestamp"], rec2["v"] = [20, 40], [[1, -2, 3], [4, 5, -6]]
    w.data_interleaved([(a, rec), (b, rec2)])
    w.log(encoder.LEVEL_WARNING, 45, "careful")
    assert w.bytes_written == len(fh.getvalue())
    log = pyulog.ULog(io.BytesIO(fh.getvalue()))
    d = _topic(log, "demo")
    assert d["timestamp"].tolist() == [10, 30, 50] and d["x"].tolist() == [1.5, -2.0, 3.25]
    assert d["d"].tolist() == [1e-300, 2.0, 3.0] and d["k"].tolist() == [1, 2, 255]
    o = _topic(log, "other")
    assert o["v[0]"].tolist() == [1, 4] and o["v[2]"].tolist() == [3, -6]
    assert log.msg_info_dict["sys_name"] == "dscquad" and log.msg_info_dict["n"] == 3
    assert log.initial_parameters == {"P_INT": 7, "P_FLOAT": 0.25}
    assert [(m.log_level_str(), m.timestamp, m.message) for m in log.logged_messages] == [("WARNING", 45, "careful")]
    assert log.start_timestamp == 5


def test_a_topic_without_a_leading_timestamp_is_refused() -> None:
    with pytest.raises(encoder.ULogError, match="first field must be 'uint64_t timestamp'"):
        encoder.Topic("bad", (("float", "x", 1),))


def test_quaternion_of_euler_angles_rotates_as_the_zyx_matrix() -> None:
    rng = np.random.default_rng(1)
    phi, theta, psi = rng.uniform(-1, 1, 5), rng.uniform(-1, 1, 5), rng.uniform(-3, 3, 5)
    from missions.ulog.flight_log import ned_to_body

    for i in range(5):
        w, x, y, z = quaternion(phi[i : i + 1], theta[i : i + 1], psi[i : i + 1])[0]
        r = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        v = rng.normal(size=3)
        body = ned_to_body(phi[i : i + 1], theta[i : i + 1], psi[i : i + 1], v[None, :])[0]
        np.testing.assert_allclose(r.T @ v, body, atol=1e-12)


def _run(tmp_path: Path, *extra: str) -> Path:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "missions.cli", "run", "nominal", "--in-process", "--out", str(out), *extra]
    subprocess.run(cmd, check=True, capture_output=True, timeout=240)
    return out


@pytest.mark.parametrize("level", ["state", "hil"])
def test_run_writes_a_ulog_whose_values_are_the_csv_after_float32(tmp_path: Path, level: str) -> None:
    out = _run(tmp_path, "--sensors", level)
    path = out / "flight.ulg"
    info = subprocess.run([BIN / "ulog_info", str(path)], check=True, capture_output=True, text=True, timeout=60)
    for name in ("vehicle_attitude", "vehicle_local_position", "vehicle_local_position_setpoint", "sensor_combined"):
        assert name in info.stdout
    csv_dir = tmp_path / "csv"
    csv_dir.mkdir()
    subprocess.run([BIN / "ulog2csv", "-o", str(csv_dir), str(path)], check=True, capture_output=True, timeout=60)
    assert (csv_dir / "flight_vehicle_local_position_0.csv").exists()

    ts = read_timeseries(out / "timeseries.csv")
    log = _read(path)
    hil = level == "hil"
    flown = [f"{c}_est" for c in STATE] if hil else list(STATE)
    pos = _topic(log, "vehicle_local_position")
    rows = _at(ts, pos["timestamp"])
    assert len(rows) == 200  # PX4's 100 ms interval over 20 s
    for field, k in zip(("x", "y", "z", "vx", "vy", "vz"), (0, 1, 2, 6, 7, 8)):
        _eq32(pos[field], ts[flown[k]][rows], field)
    _eq32(pos["heading"], ts[flown[5]][rows])

    att = _topic(log, "vehicle_attitude")
    rows = _at(ts, att["timestamp"])
    q = quaternion(ts[flown[3]][rows], ts[flown[4]][rows], ts[flown[5]][rows])
    for i in range(4):
        np.testing.assert_allclose(att[f"q[{i}]"], q[:, i], atol=1e-6)

    sp = _topic(log, "vehicle_local_position_setpoint")
    rows = _at(ts, sp["timestamp"])
    for field, name in (("x", "x_d"), ("y", "y_d"), ("z", "z_d"), ("yaw", "psi_d")):
        _eq32(sp[field], ts[name][rows], field)
    assert np.isnan(sp["vx"]).all()

    act = _topic(log, "actuator_outputs")
    rows = _at(ts, act["timestamp"])
    assert (act["noutputs"] == 4).all()
    for i in range(4):
        _eq32(act[f"output[{i}]"], ts[f"omega{i + 1}"][rows])

    imu = _topic(log, "sensor_combined")
    assert len(imu["timestamp"]) == len(ts["t"])  # every step, as PX4 logs sensor_combined
    for i, name in enumerate(flown[9:12]):
        _eq32(imu[f"gyro_rad[{i}]"], ts[name])
    if not hil:  # the ideal IMU's specific force along body z is the applied thrust over the true mass (eq. 2)
        from missions.scenario import load_scenario

        thrust = ts["u1_applied"] / load_scenario("nominal").plant.mass_kg
        assert np.median(np.abs(imu["accelerometer_m_s2[2]"][1:] + thrust[:-1])) < 0.02

    att_sp = _topic(log, "vehicle_attitude_setpoint")
    rows = _at(ts, att_sp["timestamp"])
    _eq32(att_sp["roll_body"], ts["phi_d"][rows])
    _eq32(att_sp["pitch_body"], ts["theta_d"][rows])

    status = _topic(log, "vehicle_status")
    assert (status["arming_state"] == 2).all() and (status["nav_state"] == 14).all()
    names = {d.name for d in log.data_list}
    assert ("estimator_status" in names) is hil
    assert ("vehicle_local_position_groundtruth" in names) is hil
    if hil:
        gt = _topic(log, "vehicle_local_position_groundtruth")
        rows = _at(ts, gt["timestamp"])
        _eq32(gt["x"], ts["x"][rows])
    assert "battery_status" not in names  # no battery in the paper's scenarios
    assert log.initial_parameters["DSC_X_LAM"] > 0 and "SIM_MASS" in log.initial_parameters
    assert log.initial_parameters["MAV_TYPE"] == 2 and log.initial_parameters["SYS_AUTOSTART"] == 5001
    assert log.msg_info_dict["sys_name"] == "dscquad" and log.msg_info_dict["ver_hw"] == "SITL"
    texts = [m.message for m in log.logged_messages]
    assert texts[0].startswith("dscquad: nominal") and texts[-1] == "run completed"


def _table(n: int, columns: tuple[str, ...]) -> np.ndarray:
    t = np.arange(n) * 0.002
    block = np.zeros((n, len(columns)))
    block[:, 0] = t
    return block


def test_a_source_with_battery_columns_logs_battery_status_every_200_ms() -> None:
    columns: tuple[str, ...] = ("t", *STATE, "x_d", "y_d", "z_d", "psi_d", "u1", "phi_d", "theta_d")
    columns += tuple(f"omega{i}" for i in range(1, 5)) + BATTERY_COLUMNS
    block = _table(1000, columns)
    volts = 16.8 - 0.001 * np.arange(1000)
    block[:, columns.index("battery_voltage_v")] = volts
    block[:, columns.index("battery_remaining")] = 0.9
    fh = io.BytesIO()
    k = VehicleConstants(40.0, 9.81, 47.0, 8.0, 488.0)
    log = FlightLog(fh, columns, k, info={"sys_name": "dscquad"}, params={})
    log.write(block[:600])
    log.write(block[600:])  # in two blocks: the interval carries across
    bat = _topic(pyulog.ULog(io.BytesIO(fh.getvalue())), "battery_status")
    assert bat["timestamp"].tolist() == list(range(0, 2_000_000, 200_000))
    _eq32(bat["voltage_v"], volts[::100])
    assert (bat["remaining"] == np.float32(0.9)).all() and (bat["connected"] == 1).all()


def test_a_failed_run_says_why_as_an_error_message(tmp_path: Path) -> None:
    from dscquad.types import RunOutcome
    from missions.record import RunRecord
    from missions.runner import run_in_process
    from missions.scenario import load_scenario
    from missions.ulog.run_log import write_run_ulog

    record = run_in_process(load_scenario("nominal"))
    short = RunRecord(record.scenario, record.table[:500], RunOutcome.DIVERGED, "state not finite at step 500")
    log = _read(write_run_ulog(short, tmp_path / "f.ulg"))
    last = log.logged_messages[-1]
    assert last.log_level_str() == "ERROR" and last.message == "run diverged: state not finite at step 500"
    assert last.timestamp == 998_000
    assert not list(tmp_path.glob(".f.ulg.*"))  # no temporary left behind


def test_replay_writes_a_ulog_beside_each_flight(tmp_path: Path) -> None:
    from missions.replay.flights import in_process_transport, replay

    replay(["nominal"], tmp_path, in_process_transport(), progress=False)
    log = _read(tmp_path / "nominal" / "flight.ulg")
    ts = read_timeseries(tmp_path / "nominal" / "timeseries.csv")
    pos = _topic(log, "vehicle_local_position")
    _eq32(pos["x"], ts["x"][_at(ts, pos["timestamp"])])


def test_an_in_process_fly_session_logs_the_vehicle_its_modes_and_status_texts(tmp_path: Path) -> None:
    from vehicle_helpers import free_udp_port

    from missions.vehicle_loop import VehicleLoop

    path = tmp_path / "fly.ulg"
    loop = VehicleLoop(
        "nominal",
        gcs_port=free_udp_port(),
        api_port=free_udp_port(),
        gcs_local_port=0,
        api_local_port=0,
        ulog_path=path,
    )
    seen = []
    try:
        for _ in range(100):
            loop.step()
        assert loop.vehicle.arm().ok
        assert loop.vehicle.takeoff().ok
        for _ in range(2500):
            loop.step()
            seen.append(loop.vehicle.last_state)
    finally:
        loop.stop()
    log = _read(path)
    status = _topic(log, "vehicle_status")
    assert status["arming_state"][0] == 1 and 2 in status["arming_state"]
    assert 17 in status["nav_state"]  # Takeoff
    texts = [m.message for m in log.logged_messages]
    assert "Takeoff detected" in texts
    pos = _topic(log, "vehicle_local_position")
    by_time = {s.time_us: s for s in seen if s is not None}
    logged = [(t, z) for t, z in zip(pos["timestamp"], pos["z"]) if int(t) in by_time]
    assert len(logged) > 40
    for t, z in logged:
        assert z == np.float32(by_time[int(t)].down_m)
    assert min(pos["z"]) < -1.0  # it climbed


@pytest.mark.slow
def test_a_two_process_fly_session_writes_its_ulog_in_the_log_dir(tmp_path: Path) -> None:
    import math
    import time

    from test_fly_two_process import fly
    from vehicle_helpers import Gcs

    from mavlink_bridge import mavlink as M

    with fly(tmp_path, "--speed", "2") as (proc, gcs_port):
        gcs = Gcs(gcs_port)
        try:
            # Bounded but generous waits: a loaded 2-core machine starts the two processes slowly.
            gcs.wait("EXTENDED_SYS_STATE", 60, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
            deadline = time.monotonic() + 40
            while gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result != M.MAV_RESULT_ACCEPTED:
                assert time.monotonic() < deadline, "arming refused"
                time.sleep(0.5)
            nan = math.nan
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan).result == M.MAV_RESULT_ACCEPTED
            gcs.wait("GLOBAL_POSITION_INT", 60, lambda m: m.relative_alt > 2000)
        finally:
            gcs.close()
    assert proc.returncode == 0
    (path,) = (tmp_path / "logs").glob("*/*.ulg")  # PX4 SITL's layout: log/<date>/<time>.ulg
    log = _read(path)
    status = _topic(log, "vehicle_status")
    assert 2 in status["arming_state"] and 17 in status["nav_state"]
    assert min(_topic(log, "vehicle_local_position")["z"]) < -1.5
    texts = [m.message for m in log.logged_messages]
    # Why it ended: interrupted, or the simulator stopped first (both get SIGTERM; whichever hears it first).
    assert "Takeoff detected" in texts and texts[-1].startswith("session ended: ")
    info = subprocess.run([BIN / "ulog_info", str(path)], check=True, capture_output=True, text=True, timeout=60)
    assert "vehicle_status" in info.stdout


def test_the_fly_recorder_logs_a_battery_when_given_one(tmp_path: Path) -> None:
    from dscquad.types import VehicleState
    from missions.build import vehicle
    from missions.scenario import load_scenario
    from missions.ulog.session import VehicleRecorder

    sc = load_scenario("nominal")
    v = vehicle(sc)
    pack = [16.8, 0.5, 1.0, 0.0]

    def battery() -> tuple[float, float, float, float]:
        pack[2] -= 0.0001
        return pack[0], pack[1], pack[2], pack[3]

    rec = VehicleRecorder(tmp_path / "b.ulg", v, sc, battery=battery)
    for k in range(600):
        s = VehicleState(k * 2000, *([0.0] * 12))
        v.control(s)
        rec.step(s)
    rec.close()
    bat = _topic(_read(tmp_path / "b.ulg"), "battery_status")
    assert bat["timestamp"].tolist() == [0, 200_000, 400_000, 600_000, 800_000, 1_000_000]
    _eq32(bat["remaining"], 1.0 - 0.0001 * (1 + np.arange(0, 600, 100)))
    assert (bat["voltage_v"] == np.float32(16.8)).all()
    status = _topic(_read(tmp_path / "b.ulg"), "vehicle_status")
    assert (status["arming_state"] == 1).all()  # on the ground, disarmed


def test_a_fly_session_with_a_battery_logs_the_pack_the_vehicle_measures(tmp_path: Path) -> None:
    import dataclasses

    from vehicle_helpers import free_udp_port

    from missions.scenario import load_scenario
    from missions.vehicle_loop import VehicleLoop
    from sitl.battery import BatteryParams

    sc = dataclasses.replace(load_scenario("nominal"), battery=BatteryParams(enabled=True))
    path = tmp_path / "bat.ulg"
    loop = VehicleLoop(
        sc, ulog_path=path, gcs_port=free_udp_port(), api_port=free_udp_port(), gcs_local_port=0, api_local_port=0
    )
    try:
        for _ in range(100):
            loop.step()
        assert loop.vehicle.arm().ok and loop.vehicle.takeoff().ok
        for _ in range(1500):
            loop.step()
        held = loop.vehicle.battery
    finally:
        loop.stop()
    bat = _topic(_read(path), "battery_status")
    assert len(bat["timestamp"]) == 16  # 3.2 s at PX4's 200 ms
    v = bat["voltage_v"][1:]  # the first reading comes with the power module's first sample
    assert (v > 14.0).all() and (v < 17.0).all()  # a 4S pack
    assert bat["current_a"][-1] > 5.0  # flying draws current
    assert abs(bat["remaining"][-1] - held.remaining) < 1e-3


def test_every_flight_mode_has_its_px4_navigation_state() -> None:
    """A fly session logs vehicle_status.nav_state in every mode a station can set (a fuzzed MANUAL_CONTROL put
    the vehicle in Altitude, which the table lacked, and the autopilot died on the KeyError)."""
    from dscquad.vehicle_types import FlightMode
    from missions.ulog.px4_topics import NAV_STATE

    assert set(NAV_STATE) == {m.value for m in FlightMode}
    assert (NAV_STATE["Altitude"], NAV_STATE["Position"], NAV_STATE["Stabilized"]) == (1, 2, 15)  # PX4's numbers

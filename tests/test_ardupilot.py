"""The ArduCopter dialect (``--dialect ardupilot``): identity, modes, parameters and missions over bare
pymavlink, then DroneKit's and MAVProxy's flows end to end (free loopback ports, bounded waits)."""

from __future__ import annotations

import math
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from vehicle_helpers import Gcs, live_vehicle, wait_for

from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink as M
from mavlink_bridge.ardupilot import MODES

GUIDED, LOITER, AUTO, RTL = MODES["GUIDED"], MODES["LOITER"], MODES["AUTO"], MODES["RTL"]


@pytest.fixture()
def copter():
    with live_vehicle(speed=2.0, dialect="ardupilot") as loop:
        gcs = Gcs(loop.gcs_port, compid=230)
        try:
            yield loop, gcs
        finally:
            gcs.close()


def _mode(gcs: Gcs, number: int) -> Any:
    return gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)


def test_identity_is_arducopter(copter) -> None:
    loop, gcs = copter
    hb = gcs.wait("HEARTBEAT", 5, lambda m: m.get_srcComponent() == 1)
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == LOITER and hb.system_status == M.MAV_STATE_STANDBY
    assert hb.base_mode == 89  # custom | stabilize | manual input | guided, disarmed (ArduCopter's value)
    gcs.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    ver = gcs.wait("AUTOPILOT_VERSION", 3)
    v = ver.flight_sw_version
    assert (v >> 24, (v >> 16) & 0xFF, (v >> 8) & 0xFF) == (4, 5, 7)
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP
    ekf = gcs.wait("EKF_STATUS_REPORT", 5, lambda m: m.flags != 0)
    assert ekf.flags & 512  # EKF_PRED_POS_HORIZ_ABS: DroneKit's is_armable


def test_arducopter_mode_numbers_and_refusals(copter) -> None:
    loop, gcs = copter
    gcs.wait("HEARTBEAT")
    assert _mode(gcs, MODES["STABILIZE"]).result == M.MAV_RESULT_FAILED  # flown on sticks, and none came yet
    assert "no manual control" in gcs.wait("STATUSTEXT", 3, lambda m: "Stabilized" in m.text).text  # 50-char chunk
    assert _mode(gcs, MODES["ACRO"]).result == M.MAV_RESULT_FAILED
    assert "this vehicle does not" in gcs.wait("STATUSTEXT", 3, lambda m: "ACRO" in m.text).text
    assert _mode(gcs, AUTO).result == M.MAV_RESULT_FAILED  # no mission
    ack = _mode(gcs, GUIDED)
    assert ack.result == M.MAV_RESULT_ACCEPTED, [m.text for m in gcs.collect(0.5) if m.get_type() == "STATUSTEXT"]
    gcs.wait("HEARTBEAT", 3, lambda m: m.custom_mode == GUIDED and m.get_srcComponent() == 1)
    assert loop.vehicle.mode is FlightMode.HOLD
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3).result == M.MAV_RESULT_FAILED  # not armed
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3).result == M.MAV_RESULT_ACCEPTED
    g = gcs.wait("GLOBAL_POSITION_INT", 20, lambda m: m.relative_alt > 2800)  # param7 is above home
    assert g.relative_alt < 3300
    hb = gcs.wait("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1)
    assert hb.custom_mode == GUIDED and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_parameters_under_arducopter_names_and_units(copter) -> None:
    loop, gcs = copter
    gcs.wait("HEARTBEAT")
    gcs.mav.param_request_list_send(1, 0)
    seen: dict[str, Any] = {}
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (not seen or len(seen) < next(iter(seen.values())).param_count):
        pv = gcs.wait("PARAM_VALUE", 5)
        seen[pv.param_id] = pv
    assert "_HASH_CHECK" not in seen and "MPC_XY_CRUISE" not in seen
    assert sorted(p.param_index for p in seen.values()) == list(range(len(seen)))
    assert seen["WPNAV_SPEED"].param_value == pytest.approx(100 * loop.vehicle.params["MPC_XY_CRUISE"])
    assert seen["RTL_ALT"].param_value == 100 * loop.vehicle.params["RTL_RETURN_ALT"]  # C-cast: the number
    assert seen["RTL_ALT"].param_type == M.MAV_PARAM_TYPE_INT32
    assert seen["PILOT_TKOFF_ALT"].param_value == pytest.approx(250.0)
    assert seen["SYSID_THISMAV"].param_value == 1.0
    assert "DSC_X_LAM" in seen  # no ArduCopter counterpart: the vehicle's own name
    gcs.mav.param_set_send(1, 0, b"WPNAV_SPEED", 350.0, M.MAV_PARAM_TYPE_REAL32)  # as DroneKit and MAVProxy send
    assert gcs.wait("PARAM_VALUE", 3, lambda m: m.param_id == "WPNAV_SPEED").param_value == pytest.approx(350.0)
    assert loop.vehicle.params["MPC_XY_CRUISE"] == pytest.approx(3.5)
    gcs.mav.param_set_send(1, 0, b"RTL_ALT", 1200.0, M.MAV_PARAM_TYPE_REAL32)
    gcs.wait("PARAM_VALUE", 3, lambda m: m.param_id == "RTL_ALT" and m.param_value == 1200.0)
    assert loop.vehicle.params["RTL_RETURN_ALT"] == 12.0


@pytest.mark.parametrize(
    "name, wire_value, says",
    [
        ("WPNAV_SPEED", 5000.0, "WPNAV_SPEED = 5000: out of range [10, 1000] cm/s"),
        ("RTL_ALT", -100.0, "RTL_ALT = -100: out of range"),
        ("ANGLE_MAX", 9000.0, "ANGLE_MAX = 9000: out of range (0, 8021.41] cdeg"),
    ],
)
def test_refusals_speak_arducopter_names_and_units(copter, name, wire_value, says) -> None:
    """A refused set names the ArduCopter parameter and its range in ArduCopter's units, not the PX4 name."""
    loop, gcs = copter
    gcs.wait("HEARTBEAT")
    gcs.mav.param_set_send(1, 0, name.encode("ascii"), wire_value, M.MAV_PARAM_TYPE_REAL32)
    err = gcs.wait("PARAM_ERROR", 3, lambda m: m.param_id == name)
    assert err.error == M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
    first = gcs.wait("STATUSTEXT", 3, lambda m: name in m.text)
    rest = [m for m in gcs.collect(0.3) if m.get_type() == "STATUSTEXT" and first.id and m.id == first.id]
    text = first.text + "".join(m.text for m in sorted(rest, key=lambda m: m.chunk_seq))  # 50-character chunks
    assert says in text and "MPC_" not in text and "RTL_RETURN_ALT" not in text and "DSC_" not in text


def test_missions_keep_home_at_seq_0(copter) -> None:
    loop, gcs = copter
    gcs.wait("HEARTBEAT")
    gcs.mav.mission_request_list_send(1, 0, M.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_COUNT", 3).count == 1  # only home
    gcs.mav.mission_request_send(1, 0, 0, M.MAV_MISSION_TYPE_MISSION)
    home = gcs.wait("MISSION_ITEM", 3, lambda m: m.seq == 0)
    assert home.frame == M.MAV_FRAME_GLOBAL and home.command == M.MAV_CMD_NAV_WAYPOINT
    assert home.x == pytest.approx(47.397742, abs=5e-6) and home.z == pytest.approx(488.0)  # float32 degrees
    lat, lon = home.x, home.y
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    items = [
        (M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0),  # home: replaced, not flown
        (rel, M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 3.0),
        (rel, M.MAV_CMD_NAV_WAYPOINT, lat + 4 / 111195, lon, 3.0),
    ]
    gcs.mav.mission_count_send(1, 0, len(items), M.MAV_MISSION_TYPE_MISSION)
    for seq in range(len(items)):
        req = gcs.wait(["MISSION_REQUEST", "MISSION_REQUEST_INT"], 3)
        assert req.get_type() == "MISSION_REQUEST" and req.seq == seq  # what DroneKit answers
        assert (req.target_system, req.target_component) == (255, 230)  # to the uploader (MAVProxy drops others)
        frame, cmd, x, y, z = items[seq]
        gcs.mav.mission_item_send(1, 0, seq, frame, cmd, 0, 1, 0, 0, 0, 0, x, y, z, M.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_ACK", 3).type == M.MAV_MISSION_ACCEPTED
    assert len(loop.vehicle.mission.items) == 2
    gcs.mav.mission_request_list_send(1, 0, M.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_COUNT", 3).count == 3
    gcs.mav.mission_request_int_send(1, 0, 2, M.MAV_MISSION_TYPE_MISSION)
    wp = gcs.wait("MISSION_ITEM_INT", 3, lambda m: m.seq == 2)
    assert wp.command == M.MAV_CMD_NAV_WAYPOINT and wp.x == pytest.approx((lat + 4 / 111195) * 1e7, abs=40)


def test_guided_goto_needs_guided_and_flight(copter) -> None:
    loop, gcs = copter
    gcs.wait("HEARTBEAT")
    lat, lon = 47.397742 + 3 / 111195, 8.545594
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    gcs.mav.mission_item_send(0, 0, 0, rel, M.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0, lat, lon, 3.0, 0)
    assert gcs.wait("MISSION_ACK", 3).type == M.MAV_MISSION_ERROR  # on the ground, in LOITER
    _mode(gcs, GUIDED)
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3)
    wait_for(lambda: loop.vehicle.mode is FlightMode.HOLD and not loop.vehicle.landed, 20, "took off")
    while gcs.m.recv_match(blocking=False) is not None:
        pass  # what queued up while we watched the takeoff (a full socket buffer would drop the ACK)
    gcs.mav.mission_item_send(0, 0, 0, rel, M.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0, lat, lon, 3.0, 0)
    assert gcs.wait("MISSION_ACK", 3).type == M.MAV_MISSION_ACCEPTED
    wait_for(lambda: abs(loop.sim.truth.north_m - 3.0) < 0.2, 20, "at the guided target")
    assert not loop.vehicle.mission.items  # a goto is no mission
    while gcs.m.recv_match(blocking=False) is not None:
        pass
    gcs.mav.mission_item_send(0, 0, 0, rel, M.MAV_CMD_NAV_WAYPOINT, 3, 0, 0, 0, 0, 0, 0, 0, 4.0, 0)  # altitude only
    assert gcs.wait("MISSION_ACK", 3).type == M.MAV_MISSION_ACCEPTED
    wait_for(lambda: abs(loop.sim.truth.down_m + 4.0) < 0.2, 20, "at the new altitude")
    assert abs(loop.sim.truth.north_m - 3.0) < 0.3


# -- DroneKit --------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_dronekit_flies_guided_then_a_mission_then_returns() -> None:
    dronekit = pytest.importorskip("dronekit", reason="DroneKit not installed (pip install dronekit2)")
    from dronekit import Command, LocationGlobalRelative, VehicleMode

    def until(pred: Any, timeout_s: float, what: str) -> None:
        wait_for(pred, timeout_s, what, poll_s=0.1)

    with live_vehicle(speed=1.0, dialect="ardupilot") as loop:
        v = dronekit.connect(f"udpin:127.0.0.1:{loop.gcs_port}", wait_ready=True, timeout=60)
        try:
            until(lambda: v.is_armable, 20, "is_armable")
            until(lambda: v.version.major is not None, 20, "AUTOPILOT_VERSION")
            assert str(v.version).startswith("APM:Copter-4.5.7")
            v.mode = VehicleMode("GUIDED")
            v.wait_for_mode("GUIDED", timeout=15)
            v.arm(wait=True, timeout=15)
            v.simple_takeoff(3.0)
            until(lambda: v.location.global_relative_frame.alt > 2.8, 30, "takeoff to 3 m")
            here = v.location.global_frame
            v.simple_goto(LocationGlobalRelative(here.lat + 4 / 111195, here.lon, 3.0))
            until(lambda: abs(loop.sim.truth.north_m - 4.0) < 0.3, 30, "simple_goto 4 m north")
            assert v.mode.name == "GUIDED"
            cmds = v.commands
            cmds.download()
            cmds.wait_ready(timeout=30)  # used to hang: no home at seq 0
            assert v.home_location is not None and v.home_location.alt == pytest.approx(488.0)
            cmds.clear()
            lat0, lon0 = v.home_location.lat, v.home_location.lon
            dlon = 4 / (111195 * math.cos(math.radians(lat0)))
            rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
            for cmd, lat, lon in ((M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0), (M.MAV_CMD_NAV_WAYPOINT, lat0, lon0 + dlon),
                                  (M.MAV_CMD_NAV_WAYPOINT, lat0 + 4 / 111195, lon0 + dlon)):  # fmt: skip
                cmds.add(Command(0, 0, 0, rel, cmd, 0, 0, 0, 0, 0, 0, lat, lon, 3.0))
            cmds.upload()
            until(lambda: len(loop.vehicle.mission.items) == 3, 10, "three items stored")
            v.mode = VehicleMode("AUTO")
            v.wait_for_mode("AUTO", timeout=15)
            until(lambda: loop.vehicle.mission_finished, 60, "the mission flown")
            assert v.commands.next == 3
            v.mode = VehicleMode("RTL")
            v.wait_for_mode("RTL", timeout=15)
            until(lambda: not v.armed, 90, "back home, landed and disarmed")
            s = loop.sim.truth
            assert math.hypot(s.north_m, s.east_m) < 0.5 and s.down_m == 0.0
        finally:
            v.close()


# -- MAVProxy ----------------------------------------------------------------------------------------------------
class _Lines:
    """Lines of a process's output, read by a thread, awaited with a bound."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._q: queue.Queue[str] = queue.Queue()
        assert proc.stdout is not None
        threading.Thread(target=self._read, args=(proc.stdout,), daemon=True).start()

    def _read(self, stream: Any) -> None:
        for line in stream:
            self._q.put(line.rstrip("\n"))

    def wait(self, needle: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._q.get(timeout=0.2)
            except queue.Empty:
                continue
            self.lines.append(line)
            if needle in line:
                return line
        raise AssertionError(f"MAVProxy never printed {needle!r} within {timeout_s} s; output: {self.lines[-30:]}")


@pytest.mark.slow
def test_mavproxy_guided_takeoff_wp_load_auto_rtl(tmp_path: Path) -> None:
    pytest.importorskip("MAVProxy", reason="MAVProxy not installed (its own extra)")
    exe = Path(sys.executable).with_name("mavproxy.py")
    if not exe.exists():
        pytest.skip("mavproxy.py script not found next to the interpreter")
    lat, lon, alt = 47.397742, 8.545594, 488.0
    dlat, dlon = 4 / 111195, 4 / (111195 * math.cos(math.radians(lat)))
    rows = [(0, 1, 0, lat, lon, alt), (1, 0, 3, lat + dlat, lon, 3), (2, 0, 3, lat + dlat, lon + dlon, 3)]
    mission = tmp_path / "mission.txt"
    mission.write_text("QGC WPL 110\n" + "".join(f"{s}\t{c}\t{f}\t16\t0\t0\t0\t0\t{x:.7f}\t{y:.7f}\t{z}\t1\n"
                                                  for s, c, f, x, y, z in rows))  # fmt: skip
    with live_vehicle(speed=1.0, dialect="ardupilot") as loop:
        proc = subprocess.Popen(
            [sys.executable, str(exe), f"--master=udpin:127.0.0.1:{loop.gcs_port}", "--nowait",
             f"--state-basedir={tmp_path}", "--default-modules=link,wp,param,arm,mode,cmdlong,misc"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
            env=dict(os.environ, MAVLINK20="1"),
        )  # fmt: skip
        out = _Lines(proc)

        def say(line: str) -> None:
            assert proc.stdin is not None
            proc.stdin.write(line + "\n")
            proc.stdin.flush()

        try:
            out.wait("online system 1", 30)
            out.wait("Mode LOITER", 10)
            say("mode GUIDED")
            out.wait("Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
            out.wait("Mode GUIDED", 10)
            say("arm throttle")
            out.wait("ARMED", 15)
            say("takeoff 3")
            out.wait("Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", 10)
            wait_for(lambda: -loop.sim.truth.down_m > 2.8, 30, "takeoff to 3 m")
            say(f"wp load {mission}")
            out.wait("Sent all 3 waypoints", 15)
            out.wait("Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 10)
            assert len(loop.vehicle.mission.items) == 2
            say("mode AUTO")
            out.wait("Mode AUTO", 10)
            out.wait("waypoint 2", 30)
            wait_for(lambda: loop.vehicle.mission_finished, 40, "the mission flown")
            say("mode RTL")
            out.wait("Mode RTL", 10)
            out.wait("DISARMED", 90)
            s = loop.sim.truth
            assert math.hypot(s.north_m, s.east_m) < 0.5 and s.down_m == 0.0
        finally:
            try:
                say("exit")
            except (BrokenPipeError, OSError, AssertionError):
                pass
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


@pytest.mark.slow
def test_dscquad_fly_dialect_ardupilot_runs_the_two_processes_as_arducopter(tmp_path: Path) -> None:
    from vehicle_helpers import free_udp_port

    gcs_port, api_port = free_udp_port(), free_udp_port()
    instance = 60 + gcs_port % 30
    cmd = [sys.executable, "-m", "missions.fly", "--dialect", "ardupilot", "--instance", str(instance),
           "--gcs-port", str(gcs_port), "--api-port", str(api_port - instance), "--duration", "60"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    gcs = Gcs(gcs_port, compid=230)
    try:
        hb = gcs.wait("HEARTBEAT", 30, lambda m: m.get_srcComponent() == 1)
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == LOITER
        assert hb.get_srcSystem() == instance + 1
        gcs.wait("EKF_STATUS_REPORT", 20, lambda m: m.flags & 512)  # 0 until the first state arrives
    finally:
        gcs.close()
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)

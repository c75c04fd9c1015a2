"""Real clients fly the live vehicle on loopback: a pymavlink script, MAVSDK-Python, MAVProxy.

Each test starts the in-process harness (Simulator with ground + Vehicle +
GcsEndpoint), drives a full flight with the unmodified client and bounds every
wait.  MAVSDK and MAVProxy are optional extras: their tests skip when the
package is not installed.
"""

from __future__ import annotations

import asyncio
import importlib.util
import math
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

import pytest
from vehicle_helpers import Gcs, deg_offset, free_udp_port, live_vehicle, upload_waypoints

from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink as M
from mavlink_bridge.px4 import AutoSubMode, MainMode
from missions.vehicle_loop import VehicleLoop

pytestmark = pytest.mark.slow


def test_pymavlink_script_flies_mission_and_lands() -> None:
    with live_vehicle(speed=2.0) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            hb = gcs.wait("HEARTBEAT", 5)
            assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            gcs.wait("HEARTBEAT", 3, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            nan = math.nan
            ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)  # altitude from MIS_TAKEOFF_ALT
            assert ack.result == M.MAV_RESULT_ACCEPTED
            gcs.wait("GLOBAL_POSITION_INT", 20, lambda m: m.relative_alt > 2300)
            home = gcs.wait("HOME_POSITION", 20)
            wps = upload_waypoints(gcs, home, [(5.0, 0.0), (5.0, 5.0)])
            ack = gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MainMode.AUTO,
                              AutoSubMode.MISSION)  # fmt: skip
            assert ack.result == M.MAV_RESULT_ACCEPTED
            reached = gcs.wait("MISSION_ITEM_REACHED", 40, lambda m: m.seq == len(wps) - 1)
            assert reached.seq == 1
            g = gcs.wait("GLOBAL_POSITION_INT", 3)
            assert abs(g.lat - wps[-1][0]) < 60 and abs(g.lon - wps[-1][1]) < 90 and abs(g.relative_alt - 3000) < 400
            assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
            gcs.wait("EXTENDED_SYS_STATE", 20, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
            gcs.wait("HEARTBEAT", 10, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            assert loop.sim.truth.down_m == 0.0
        finally:
            gcs.close()


def test_mavsdk_flies_mission_and_lands() -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed (pip install 'mavsdk<4')")
    from mavsdk.mission import MissionItem, MissionPlan
    from mavsdk.offboard import PositionNedYaw

    grpc_port = free_udp_port()  # a free number; mavsdk_server listens on TCP there
    log: list[str] = []

    async def fly() -> None:
        drone = mavsdk.System(port=grpc_port)
        await drone.connect(system_address="udpin://127.0.0.1:14540")
        try:
            async for st in drone.core.connection_state():
                if st.is_connected:
                    break
            async for health in drone.telemetry.health():
                if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
                    break
            log.append("healthy")
            assert await drone.action.get_takeoff_altitude() == pytest.approx(2.5)
            await drone.action.arm()
            async for armed in drone.telemetry.armed():
                if armed:
                    break
            log.append("armed")
            await drone.action.takeoff()
            async for in_air in drone.telemetry.in_air():
                if in_air:
                    break
            async for pos in drone.telemetry.position():
                if pos.relative_altitude_m > 2.2:
                    break
            log.append("took off")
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
            downloaded = await drone.mission.download_mission()
            assert len(downloaded.mission_items) == 2
            log.append("uploaded")
            await drone.mission.start_mission()
            async for progress in drone.mission.mission_progress():
                if progress.current == progress.total == 2:
                    break
            assert await drone.mission.is_mission_finished()
            log.append("mission finished")
            # Offboard, PX4 style: a setpoint first, then start; stop goes to Hold.
            await drone.offboard.set_position_ned(PositionNedYaw(1.0, 1.0, -3.0, 0.0))
            await drone.offboard.start()
            async for pv in drone.telemetry.position_velocity_ned():
                p = pv.position
                if math.dist((p.north_m, p.east_m, p.down_m), (1.0, 1.0, -3.0)) < 0.2:
                    break
            await drone.offboard.stop()
            log.append("offboard")
            dlat, dlon = deg_offset(home.latitude_deg, 2.0, 0.0)
            target = (home.latitude_deg + dlat, home.longitude_deg + dlon)
            await drone.action.goto_location(*target, home.absolute_altitude_m + 2.5, 0.0)
            async for pos in drone.telemetry.position():
                if abs(pos.latitude_deg - target[0]) < 2e-6 and abs(pos.relative_altitude_m - 2.5) < 0.2:
                    break
            log.append("goto")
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

    with live_vehicle(speed=2.0, api_port=14540) as loop:
        try:
            asyncio.run(asyncio.wait_for(fly(), 120))
        except TimeoutError:
            pytest.fail(f"MAVSDK flight timed out after {log}")
        assert log[-1] == "landed and disarmed"
        assert loop.vehicle.mission_finished and not loop.vehicle.armed
        assert loop.endpoint.stats.by_type.get("MISSION_ITEM_INT", 0) >= 4  # 2 waypoints + 2 speed items


def test_mavsdk_flies_twice_over_one_connection_with_an_explicit_disarm() -> None:
    """arm -> takeoff -> land -> disarm -> arm -> takeoff -> land: the second arm used to be refused in Land."""
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed (pip install 'mavsdk<4')")
    log: list[str] = []

    async def fly() -> None:
        drone = mavsdk.System(port=free_udp_port())
        await drone.connect(system_address="udpin://127.0.0.1:14540")
        try:
            async for st in drone.core.connection_state():
                if st.is_connected:
                    break
            await drone.param.set_param_float("COM_DISARM_LAND", -1.0)  # the user disarms, not a timer
            for flight in (1, 2):
                async for health in drone.telemetry.health():
                    if health.is_armable:
                        break
                await drone.action.arm()
                await drone.action.takeoff()
                async for pos in drone.telemetry.position():
                    if pos.relative_altitude_m > 2.2:
                        break
                await drone.action.land()
                async for in_air in drone.telemetry.in_air():
                    if not in_air:
                        break
                async for landed in drone.telemetry.landed_state():
                    if landed == mavsdk.telemetry.LandedState.ON_GROUND:
                        break
                if flight == 1:
                    await drone.action.disarm()
                    async for armed in drone.telemetry.armed():
                        if not armed:
                            break
                log.append(f"flight {flight}")
        finally:
            drone._stop_mavsdk_server()

    with live_vehicle(speed=2.0, api_port=14540) as loop:
        try:
            asyncio.run(asyncio.wait_for(fly(), 120))
        except TimeoutError:
            pytest.fail(f"MAVSDK flights timed out after {log}")
        assert log == ["flight 1", "flight 2"]
        assert loop.vehicle.armed and loop.vehicle.landed  # landed after the second flight, not yet disarmed


def _watch_touchdowns(loop: VehicleLoop, touchdowns_s: list[float], detected_s: list[float]) -> Callable[[], None]:
    """Append, in simulation time, each touchdown of the truth (which MAVSDK never sees) to ``touchdowns_s`` and
    each of the vehicle's own landing detections to ``detected_s``; returns what stops the watching.

    The loop's own thread records them, after each of its steps: a watcher thread polling the loop was stamped
    late when the GIL passed it over, and then seemed to see the landing after MAVSDK did."""
    step = loop.step
    was = [False, False]  # airborne, flying

    def step_and_watch() -> None:
        step()
        on_ground, landed, t = loop.sim.model.on_ground, loop.vehicle.landed, loop.sim_time_s
        if was[0] and on_ground:
            touchdowns_s.append(t)
        if was[1] and landed:
            detected_s.append(t)
        was[:] = [not on_ground, not landed]

    loop.step = step_and_watch  # type: ignore[method-assign]

    def unwatch() -> None:
        loop.step = step  # type: ignore[method-assign]

    return unwatch


def test_mavsdk_flies_three_sensor_level_sorties_each_landed_within_2_s_of_touchdown_and_auto_disarmed() -> None:
    """At sensor level (the vehicle flies and reports its estimate, default GPS noise): arm, take off, land, three
    times over one connection.  Each time MAVSDK sees the vehicle on the ground within 2 s (simulation time) of the
    true touchdown, then disarmed by the vehicle itself (COM_DISARM_LAND), and armable again."""
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed (pip install -e '.[clients]')")
    from missions.scenario import load_scenario

    log: list[str] = []
    touchdowns_s: list[float] = []
    api = free_udp_port()

    with live_vehicle(speed=2.0, api_port=api, scenario=load_scenario("nominal").with_level("hil")) as loop:
        detected_s: list[float] = []

        async def fly() -> None:
            drone = mavsdk.System(port=free_udp_port())
            await drone.connect(system_address=f"udpin://127.0.0.1:{api}")
            try:
                async for st in drone.core.connection_state():
                    if st.is_connected:
                        break
                for sortie in (1, 2, 3):
                    async for health in drone.telemetry.health():
                        if health.is_armable and health.is_global_position_ok:
                            break
                    await drone.action.arm()
                    await drone.action.takeoff()
                    async for pos in drone.telemetry.position():
                        if pos.relative_altitude_m > 2.2:
                            break
                    await drone.action.land()
                    async for in_air in drone.telemetry.in_air():
                        if not in_air:
                            break
                    landed_s = loop.sim_time_s
                    async for armed in drone.telemetry.armed():
                        if not armed:
                            break
                    assert touchdowns_s and detected_s, f"sortie {sortie}: MAVSDK says landed before any touchdown"
                    # The vehicle's detection (the 2 s) and when MAVSDK saw it (its telemetry's latency, in
                    # wall time, stretched by the 2x speed on a loaded machine: reported, not bounded).
                    log.append(
                        f"sortie {sortie}: detected {detected_s[-1] - touchdowns_s[-1]:.2f} s after touchdown, "
                        f"MAVSDK saw it {landed_s - touchdowns_s[-1]:.2f} s after"
                    )
            finally:
                drone._stop_mavsdk_server()

        unwatch = _watch_touchdowns(loop, touchdowns_s, detected_s)
        try:
            asyncio.run(asyncio.wait_for(fly(), 240))
        except TimeoutError:
            v = loop.vehicle  # what the vehicle itself said: MAVSDK only relays EXTENDED_SYS_STATE's landed_state
            pytest.fail(f"MAVSDK sensor-level sorties timed out after {log}; the vehicle: {v.landed_state.name}, "
                        f"armed {v.armed}")  # fmt: skip
        finally:
            unwatch()
        print(log)  # the figures (pytest -s)
        assert len(log) == 3 and not loop.vehicle.armed, log
        delays = [float(line.split()[3]) for line in log]
        assert all(0.0 <= d < 2.0 for d in delays), log
        assert all(float(line.split()[-3]) >= float(line.split()[3]) for line in log), log  # MAVSDK sees it after


#: MAVSDK 4's native binding, as tested (PyPI ``mavsdk`` 4.1.0: the C++ library through ctypes, no mavsdk_server).
MAVSDK_NATIVE = "mavsdk==4.1.0"


@pytest.fixture(scope="session")
def mavsdk_native(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding MAVSDK 4's native binding, installed for this session with a bounded ``pip --target``.

    It installs the module ``mavsdk``, as MAVSDK-Python 3 does, so it lives outside the test environment and its
    client runs in its own process with the folder first on its path."""
    target = tmp_path_factory.mktemp("mavsdk-native")
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), MAVSDK_NATIVE]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except subprocess.TimeoutExpired:
        pytest.skip(f"pip install {MAVSDK_NATIVE} took over 300 s")
    if done.returncode != 0:
        pytest.skip(f"pip install {MAVSDK_NATIVE} failed: {done.stderr.strip().splitlines()[-1:]}")
    return target


@pytest.mark.parametrize("api", ["grpc", "native"])
def test_mavsdk4_flies_three_sensor_level_sorties_each_landed_within_2_s_and_auto_disarmed(
    api: str, request: pytest.FixtureRequest
) -> None:
    """MAVSDK 4 (``grpc``: MAVSDK-Python 4, PyPI mavsdk-grpc; ``native``: MAVSDK 4.1's native binding, its asyncio
    API), its client tests/mavsdk4_sorties.py in its own process, flies the three sensor-level sorties: each
    touchdown detected by the vehicle within 2 s (simulation time), seen by MAVSDK as not in air after it, then
    disarmed by the vehicle itself (COM_DISARM_LAND)."""
    from missions.scenario import load_scenario

    env = dict(os.environ)
    if api == "grpc":
        if importlib.util.find_spec("mavsdk_grpc") is None:
            pytest.skip("MAVSDK-Python 4 not installed (pip install -e '.[clients]': mavsdk-grpc)")
        extra = [str(free_udp_port())]  # its mavsdk_server's gRPC port
    else:
        env["PYTHONPATH"] = str(request.getfixturevalue("mavsdk_native"))  # the binding first: it is `mavsdk` too
        extra = []

    port = free_udp_port()
    touchdowns_s: list[float] = []
    detected_s: list[float] = []
    seen: list[tuple[str, float]] = []  # (the client's line, simulation time when it came)
    script = Path(__file__).with_name("mavsdk4_sorties.py")
    with live_vehicle(speed=2.0, api_port=port, scenario=load_scenario("nominal").with_level("hil")) as loop:
        unwatch = _watch_touchdowns(loop, touchdowns_s, detected_s)
        client = subprocess.Popen(
            [sys.executable, str(script), api, str(port), *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=env,
        )
        out = client.stdout
        assert out is not None

        def read_client() -> None:  # each line stamped with the simulation time it came at
            for line in out:
                seen.append((line.strip(), loop.sim_time_s))

        reader = threading.Thread(target=read_client, daemon=True)
        reader.start()
        try:
            client.wait(timeout=400)  # the client bounds each of its waits (60 s) and exits; this bounds the rest
        except subprocess.TimeoutExpired:
            pass
        finally:
            if client.poll() is None:
                client.kill()
                client.wait(timeout=10)
            reader.join(5)
            unwatch()
        v = loop.vehicle
        lines = [line for line, _ in seen]
        vehicle_said = f"the vehicle: {v.landed_state.name}, armed {v.armed}"  # MAVSDK only relays it
        assert client.returncode == 0, f"client exit {client.returncode}: {lines}; {vehicle_said}"
        assert lines == ["landed 1", "disarmed 1", "landed 2", "disarmed 2", "landed 3", "disarmed 3"], lines
        assert len(detected_s) == 3 and not v.armed, (touchdowns_s, detected_s)
        landed_seen_s = [t for line, t in seen if line.startswith("landed")]
        delays = []
        for detected, landed in zip(detected_s, landed_seen_s, strict=True):
            touchdown = max((t for t in touchdowns_s if t <= detected), default=math.nan)  # the last contact before
            delays.append(detected - touchdown)
            assert landed >= detected, (detected_s, landed_seen_s)  # MAVSDK relays the vehicle's detection
        print([f"detected {d:.2f} s after touchdown" for d in delays])  # the figures (pytest -s)
        assert all(0.0 <= d < 2.0 for d in delays), (touchdowns_s, detected_s)


def test_mavsdk_reads_integer_parameters_and_sees_refused_sets_as_errors() -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed (pip install 'mavsdk<4')")
    from mavsdk.param import ParamError

    results: dict[str, object] = {}

    async def run() -> None:
        drone = mavsdk.System(port=free_udp_port())
        await drone.connect(system_address="udpin://127.0.0.1:14540")
        try:
            async for st in drone.core.connection_state():
                if st.is_connected:
                    break
            results["NAV_DLL_ACT"] = await drone.param.get_param_int("NAV_DLL_ACT")
            results["SYS_AUTOSTART"] = await drone.param.get_param_int("SYS_AUTOSTART")
            await drone.param.set_param_int("NAV_DLL_ACT", 2)
            results["set int"] = await drone.param.get_param_int("NAV_DLL_ACT")
            for name, value in (("DSC_X_LAM", -3.0), ("SYS_AUTOSTART", 4001)):
                try:
                    if name == "SYS_AUTOSTART":
                        await drone.param.set_param_int(name, int(value))
                    else:
                        await drone.param.set_param_float(name, value)
                except ParamError as exc:
                    results[f"refused {name}"] = exc._result.result
        finally:
            drone._stop_mavsdk_server()

    with live_vehicle(speed=1.0, api_port=14540) as loop:
        asyncio.run(asyncio.wait_for(run(), 60))
        assert loop.vehicle.params["NAV_DLL_ACT"] == 2.0
    Result = mavsdk.param.ParamResult.Result
    assert results["NAV_DLL_ACT"] == 0 and results["SYS_AUTOSTART"] == 10040 and results["set int"] == 2
    assert results["refused DSC_X_LAM"] == Result.VALUE_OUT_OF_RANGE  # not TIMEOUT
    assert results["refused SYS_AUTOSTART"] == Result.READ_ONLY


def _mavproxy() -> list[str]:
    pytest.importorskip("MAVProxy", reason="MAVProxy not installed (its own extra: pip install MAVProxy)")
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    if not Path(exe).exists():
        pytest.skip("mavproxy.py script not found next to the interpreter")
    return [sys.executable, exe]


class _Lines:
    """Lines of a process's output, read by a thread, awaited with a bound."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._q: queue.Queue[str] = queue.Queue()
        assert proc.stdout is not None
        self._t = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._t.start()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            self._q.put(line.rstrip("\n"))

    def wait(self, needle: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        for line in self.lines:
            if needle in line:
                return line
        while time.monotonic() < deadline:
            try:
                line = self._q.get(timeout=0.2)
            except queue.Empty:
                continue
            self.lines.append(line)
            if needle in line:
                return line
        raise AssertionError(f"MAVProxy never printed {needle!r} within {timeout_s} s; output: {self.lines[-30:]}")


def test_mavproxy_shows_vehicle_loads_params_and_arms(tmp_path: Path) -> None:
    cmd = _mavproxy()
    with live_vehicle(speed=1.0) as loop:
        env = dict(os.environ, MAVLINK20="1")
        proc = subprocess.Popen(
            [*cmd, f"--master=udpin:127.0.0.1:{loop.gcs_port}", "--nowait", f"--state-basedir={tmp_path}"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=tmp_path,
            env=env,
        )
        out = _Lines(proc)
        assert proc.stdin is not None

        def say(line: str) -> None:
            assert proc.stdin is not None
            proc.stdin.write(line + "\n")
            proc.stdin.flush()

        try:
            out.wait("Detected vehicle 1:1", 30)
            out.wait("Mode LOITER", 10)  # PX4 AUTO_LOITER, as MAVProxy names it
            say("param fetch")
            received = out.wait("Received", 30)
            n = int(received.split()[1])
            assert n == len(loop.endpoint.dialect.table)  # MAVProxy does not count _HASH_CHECK
            say("param show MIS_TAKEOFF_ALT")
            out.wait("MIS_TAKEOFF_ALT", 10)
            say("param set MIS_TAKEOFF_ALT 3")
            deadline = time.monotonic() + 10
            while loop.vehicle.params["MIS_TAKEOFF_ALT"] != 3.0 and time.monotonic() < deadline:
                time.sleep(0.1)
            assert loop.vehicle.params["MIS_TAKEOFF_ALT"] == 3.0
            say("arm throttle")
            out.wait("ARMED", 15)
            assert loop.vehicle.armed
            say("disarm")
            out.wait("DISARMED", 15)
            assert not loop.vehicle.armed
            assert loop.vehicle.mode is FlightMode.HOLD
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

"""Sticks: PX4's stick scaling, the Position / Altitude / Stabilized references flown by the cascade, stick loss,
and MANUAL_CONTROL / RC_CHANNELS_OVERRIDE / RC_CHANNELS over MAVLink in both dialects."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
from vehicle_helpers import Bench, Gcs, live_vehicle

from autopilot.vehicle.manual import ManualInput, StickScaling, expo_deadzone
from autopilot.vehicle.param_registry import VehicleParams
from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink as M
from mavlink_bridge.px4 import MainMode
from missions.vehicle_loop import VehicleLoop


@pytest.mark.parametrize(
    ("stick", "expo", "dz", "out"),
    [
        (0.0, 0.6, 0.1, 0.0),
        (0.1, 0.6, 0.1, 0.0),  # inside MAN_DEADZONE
        (-1.0, 0.6, 0.1, -1.0),
        (0.55, 0.0, 0.1, 0.5),  # linear past the dead zone: (0.55 - 0.1) / 0.9
        (0.5, 1.0, 0.0, 0.125),  # cubic
        (0.5, 0.6, 0.1, 0.4 * 4 / 9 + 0.6 * (4 / 9) ** 3),
        (3.0, 0.6, 0.1, 1.0),  # clipped
    ],
)
def test_expo_deadzone_as_px4(stick: float, expo: float, dz: float, out: float) -> None:
    assert expo_deadzone(stick, expo, dz) == pytest.approx(out)


def _hovering() -> Bench:
    b = Bench()
    assert b.vehicle.arm().ok and b.vehicle.takeoff().ok
    assert b.run(15, lambda: b.vehicle.mode is FlightMode.HOLD)
    return b


def _sticks(b: Bench, sticks: ManualInput, seconds: float, every: int = 25) -> None:
    for _ in range(int(seconds * 500)):
        if b.sim.steps % every == 0:
            b.vehicle.manual_input(sticks)
        b.step()


def test_position_mode_flies_the_stick_velocity_then_brakes_and_holds() -> None:
    b = _hovering()
    v = b.vehicle
    v.manual_input(ManualInput())
    assert v.set_mode(FlightMode.POSITION).ok
    _sticks(b, ManualInput(pitch=0.5), 3.0)
    want = expo_deadzone(0.5, 0.6, 0.1) * 10.0  # MPC_VEL_MANUAL 10 m/s, MPC_XY_MAN_EXPO 0.6, MAN_DEADZONE 0.1
    assert b.truth.v_north_m_s == pytest.approx(want, abs=0.1) and abs(b.truth.v_east_m_s) < 0.05
    assert abs(b.truth.down_m + 2.5) < 0.1  # centred throttle holds the altitude
    _sticks(b, ManualInput(), 3.0)
    n = b.truth.north_m
    _sticks(b, ManualInput(), 3.0)
    assert abs(b.truth.north_m - n) < 0.05 and abs(b.truth.v_north_m_s) < 0.02
    _sticks(b, ManualInput(throttle=1.0), 2.0)
    assert b.truth.v_down_m_s == pytest.approx(-3.0, abs=0.1)  # MPC_Z_VEL_MAX_UP at full throttle
    _sticks(b, ManualInput(yaw=1.0), 1.0)
    yaw0 = b.truth.yaw_rad
    _sticks(b, ManualInput(yaw=1.0), 1.0)
    rate = math.remainder(b.truth.yaw_rad - yaw0, 2 * math.pi)  # one second at MPC_MAN_Y_MAX 150 deg/s
    assert math.degrees(rate) == pytest.approx(150.0, abs=8.0)


def test_altitude_needs_sticks_and_stabilized_tilts_as_the_stick_says() -> None:
    b = _hovering()
    v = b.vehicle
    r = v.set_mode(FlightMode.ALTITUDE)
    assert not r.ok and "no manual control input" in r.reason
    v.manual_input(ManualInput())
    assert v.set_mode(FlightMode.ALTITUDE).ok
    _sticks(b, ManualInput(), 2.0)
    assert abs(b.truth.v_down_m_s) < 0.05 and abs(b.truth.pitch_rad) < 0.01
    assert v.set_mode(FlightMode.STABILIZED).ok
    _sticks(b, ManualInput(pitch=1.0), 0.6)
    # Full stick: MPC_MAN_TILT_MAX 35 deg nose down (forward), through the cascade's feed-forward path.
    assert math.degrees(-b.truth.pitch_rad) == pytest.approx(35.0, abs=2.0)
    _sticks(b, ManualInput(), 2.0)
    assert abs(b.truth.pitch_rad) < math.radians(3.0)
    assert b.truth.v_north_m_s > 2.0  # no position hold: it drifts on


def test_stick_loss_returns_after_com_rc_loss_t() -> None:
    b = _hovering()
    v = b.vehicle
    v.manual_input(ManualInput())
    assert v.set_mode(FlightMode.POSITION).ok
    _sticks(b, ManualInput(), 1.0)
    t0 = b.t
    assert b.run(2.0, lambda: v.mode is FlightMode.RETURN)
    assert b.t - t0 == pytest.approx(0.5, abs=0.06)  # COM_RC_LOSS_T 0.5 s after the last sticks
    assert "Failsafe: manual control lost, switching to Return" in b.texts()


def test_stick_loss_ignored_in_hold_with_com_rcl_except_and_never_without_sticks() -> None:
    b = _hovering()
    b.run(3.0)
    assert b.vehicle.mode is FlightMode.HOLD and b.vehicle.rc_ok  # no sticks ever: nothing to lose
    b.vehicle.params.set("COM_RCL_EXCEPT", 2)
    _sticks(b, ManualInput(), 0.5)
    b.run(2.0)
    assert b.vehicle.mode is FlightMode.HOLD and not b.vehicle.rc_ok


def test_ardupilot_stick_defaults() -> None:
    from mavlink_bridge.ardupilot import ArduCopterDialect

    params = VehicleParams()
    table = ArduCopterDialect(params, 1).table
    sc = StickScaling.from_params(params)
    assert (sc.vel_xy_m_s, sc.vel_up_m_s, sc.deadzone, sc.expo_xy) == (12.5, 2.5, 0.0, 0.0)
    assert table.value(table.index("LOIT_SPEED")) == 1250.0
    assert table.value(table.index("PILOT_SPEED_UP")) == 250.0
    assert (table.value(table.index("THR_DZ")), table.value(table.index("RC2_DZ"))) == (100.0, 20.0)
    assert table.value(table.index("FS_THR_ENABLE")) == 1.0 and params["NAV_RCL_ACT"] == 2
    table.set(table.index("FS_THR_ENABLE"), 3)
    assert params["NAV_RCL_ACT"] == 3


def _stream(gcs: Gcs, send: object, loop: VehicleLoop, sim_s: float, timeout_s: float = 60.0) -> None:
    """Send sticks (every 50 ms of wall time, as a joystick does) for ``sim_s`` of the vehicle's time: a loaded
    machine runs the loop slower than its speed, so a wall-clock duration flew less than the test meant."""
    until, deadline = loop.sim_time_s + sim_s, time.monotonic() + timeout_s
    while loop.sim_time_s < until:
        assert time.monotonic() < deadline, f"the vehicle's clock did not run {sim_s} s within {timeout_s} s"
        send()  # type: ignore[operator]
        gcs.m.recv_match(blocking=True, timeout=0.05)


def test_manual_control_flies_position_mode_over_mavlink() -> None:
    with live_vehicle(speed=2.0) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            gcs.wait("HEARTBEAT", 5)
            rc = gcs.wait("RC_CHANNELS", 5)
            assert rc.chancount == 0 and rc.rssi == 255  # no sticks yet
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == 0
            gcs.wait("GLOBAL_POSITION_INT", 20, lambda m: m.relative_alt > 2300)
            centred = lambda: gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)  # noqa: E731
            centred()
            ack = gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MainMode.POSCTL, 0)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            n0 = loop.vehicle.last_state.north_m  # type: ignore[union-attr]
            _stream(gcs, lambda: gcs.mav.manual_control_send(1, 600, 0, 500, 0, 0), loop, 6.0)  # pitch forward
            assert loop.vehicle.mode is FlightMode.POSITION
            s = loop.vehicle.last_state
            assert s is not None and s.v_north_m_s > 1.5 and s.north_m - n0 > 2.0 and abs(s.east_m) < 0.3
            rc = gcs.wait("RC_CHANNELS", 3)
            assert rc.chancount == 4 and rc.chan2_raw == 1800 and rc.chan3_raw == 1500
            _stream(gcs, centred, loop, 6.0)
            s = loop.vehicle.last_state
            assert s is not None and abs(s.v_north_m_s) < 0.1 and abs(s.down_m + 2.5) < 0.2
            # The sticks stop: COM_RC_LOSS_T later, NAV_RCL_ACT 2 returns.
            gcs.wait("STATUSTEXT", 5, lambda m: "manual control lost" in m.text)
            gcs.wait("HEARTBEAT", 3, lambda m: (m.custom_mode >> 24) & 0xFF == 5)  # AUTO_RTL
        finally:
            gcs.close()


def test_rc_override_climbs_in_alt_hold_in_the_ardupilot_dialect() -> None:
    from mavlink_bridge.ardupilot import MODES

    with live_vehicle(speed=2.0, dialect="ardupilot") as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            gcs.wait("HEARTBEAT", 5)
            mode = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert gcs.command(M.MAV_CMD_DO_SET_MODE, mode, MODES["GUIDED"]).result == M.MAV_RESULT_ACCEPTED
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3).result == M.MAV_RESULT_ACCEPTED
            gcs.wait("GLOBAL_POSITION_INT", 20, lambda m: m.relative_alt > 2800)
            keep = 2**16 - 1
            # MAVProxy's "rc 3 1500" then "rc 3 1900": only channel 3, the others left as they are.
            gcs.mav.rc_channels_override_send(1, 1, keep, keep, 1500, keep, keep, keep, keep, keep)
            assert gcs.command(M.MAV_CMD_DO_SET_MODE, mode, MODES["ALT_HOLD"]).result == M.MAV_RESULT_ACCEPTED
            assert loop.vehicle.mode is FlightMode.ALTITUDE
            up = lambda: gcs.mav.rc_channels_override_send(1, 1, keep, keep, 1900, keep, keep, keep, keep, keep)  # noqa: E731
            _stream(gcs, up, loop, 6.0)
            s = loop.vehicle.last_state
            # (1900 - 1500 - THR_DZ 100) / (500 - 100) = 0.75 of PILOT_SPEED_UP 250 cm/s
            assert s is not None and s.v_down_m_s == pytest.approx(-1.875, abs=0.15)
            hb = gcs.wait("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1)
            assert hb.custom_mode == MODES["ALT_HOLD"]
            rc = gcs.wait("RC_CHANNELS", 3)
            assert rc.chan3_raw == 1900 and rc.chan1_raw == 1500
        finally:
            gcs.close()


@pytest.mark.slow
def test_mavsdk_manual_control_flies_position_mode() -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed")
    import asyncio

    from vehicle_helpers import free_udp_port, mavsdk_take_off, sim_sleep

    api_port = free_udp_port()
    seen: dict[str, float] = {}

    async def fly() -> None:
        drone = mavsdk.System(port=free_udp_port())
        await drone.connect(system_address=f"udpin://127.0.0.1:{api_port}")
        try:
            await mavsdk_take_off(drone)
            await drone.manual_control.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
            await drone.manual_control.start_position_control()

            async def half_stick_right() -> None:  # at 10 Hz, as QGroundControl's virtual joystick sends
                while True:
                    await drone.manual_control.set_manual_control_input(0.0, 0.5, 0.5, 0.0)
                    await asyncio.sleep(0.1)

            sticks = asyncio.ensure_future(half_stick_right())
            try:
                await sim_sleep(loop, 4.0)
                async for pv in drone.telemetry.position_velocity_ned():
                    seen["v_east"], seen["east"] = pv.velocity.east_m_s, pv.position.east_m
                    break
                async for mode in drone.telemetry.flight_mode():
                    seen["posctl"] = float(mode == mavsdk.telemetry.FlightMode.POSCTL)
                    break
            finally:
                sticks.cancel()
        finally:
            drone._stop_mavsdk_server()

    with live_vehicle(speed=1.0, api_port=api_port) as loop:
        asyncio.run(asyncio.wait_for(fly(), 90))
    assert seen["posctl"] == 1.0
    assert seen["v_east"] == pytest.approx(expo_deadzone(0.5, 0.6, 0.1) * 10.0, abs=0.3) and seen["east"] > 4.0


@pytest.mark.slow
def test_mavproxy_rc_3_1900_climbs_in_alt_hold(tmp_path: Any) -> None:
    """MAVProxy's own ``rc`` module: ``rc 3 1900`` in ALT_HOLD climbs, ``rc 3 1500`` holds (ArduPilot dialect)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from test_ardupilot import _Lines
    from vehicle_helpers import wait_for

    pytest.importorskip("MAVProxy", reason="MAVProxy not installed (its own extra)")
    exe = Path(sys.executable).with_name("mavproxy.py")
    if not exe.exists():
        pytest.skip("mavproxy.py script not found next to the interpreter")
    with live_vehicle(speed=1.0, dialect="ardupilot") as loop:
        proc = subprocess.Popen(
            [sys.executable, str(exe), f"--master=udpin:127.0.0.1:{loop.gcs_port}", "--nowait",
             f"--state-basedir={tmp_path}", "--default-modules=link,param,arm,mode,cmdlong,rc,misc"],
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
            say("mode GUIDED")
            out.wait("Mode GUIDED", 10)
            say("arm throttle")
            out.wait("ARMED", 15)
            say("takeoff 3")
            wait_for(lambda: -loop.sim.truth.down_m > 2.8, 30, "takeoff to 3 m")
            say("rc 3 1500")
            wait_for(lambda: loop.vehicle.sticks is not None, 5, "the first override")
            say("mode ALT_HOLD")
            out.wait("Mode ALT_HOLD", 10)
            say("rc 3 1900")
            wait_for(lambda: -loop.sim.truth.down_m > 5.0, 20, "the climb to 5 m on rc 3 1900")
            say("rc 3 1500")
            wait_for(lambda: abs(loop.sim.truth.v_down_m_s) < 0.05, 10, "the climb stopped on rc 3 1500")
            held = -loop.sim.truth.down_m
            time.sleep(4.0)  # longer than RC_OVERRIDE_TIME: MAVProxy repeats its overrides
            assert loop.vehicle.mode is FlightMode.ALTITUDE and abs(-loop.sim.truth.down_m - held) < 0.3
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
def test_dronekit_channel_overrides_climb_in_alt_hold_and_its_channels_read_back() -> None:
    dronekit = pytest.importorskip("dronekit", reason="DroneKit not installed (pip install dronekit2)")
    from dronekit import VehicleMode
    from vehicle_helpers import wait_for

    with live_vehicle(speed=1.0, dialect="ardupilot") as loop:
        v = dronekit.connect(f"udpin:127.0.0.1:{loop.gcs_port}", wait_ready=True, timeout=60)
        try:
            wait_for(lambda: v.is_armable, 20, "is_armable", poll_s=0.1)
            v.mode = VehicleMode("GUIDED")
            v.wait_for_mode("GUIDED", timeout=15)
            v.arm(wait=True, timeout=15)
            v.simple_takeoff(3.0)
            wait_for(lambda: v.location.global_relative_frame.alt > 2.8, 30, "takeoff to 3 m", poll_s=0.1)
            v.channels.overrides = {"3": 1500}
            v.mode = VehicleMode("ALT_HOLD")
            v.wait_for_mode("ALT_HOLD", timeout=15)
            deadline = time.monotonic() + 20
            while -loop.sim.truth.down_m < 5.0 and time.monotonic() < deadline:
                v.channels.overrides = {"3": 1900}  # sent again before RC_OVERRIDE_TIME (3 s) runs out
                time.sleep(0.5)
            assert -loop.sim.truth.down_m >= 5.0, "no climb on channel 3 at 1900"
            wait_for(lambda: v.channels["3"] == 1900, 5, "RC_CHANNELS channel 3 read back", poll_s=0.1)
            assert v.mode.name == "ALT_HOLD"
        finally:
            v.close()

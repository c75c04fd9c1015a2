"""Every controller through the two processes and as a `dscquad fly` vehicle; faulty ones end the run or fail safe.

All slow: each test starts `python -m autopilot` and `python -m sitl` (or
`dscquad fly`, which starts both) on free loopback ports.  The MAVSDK flight
skips without MAVSDK (pip install -e '.[clients]').
"""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_fly_two_process import fly
from vehicle_helpers import Gcs, free_udp_port, live_vehicle, upload_waypoints

from autopilot.control.pid import PidGains
from dscquad.types import RunOutcome
from mavlink_bridge import mavlink as M
from mavlink_bridge.px4 import AutoSubMode, MainMode
from missions.runner import run_in_process
from missions.scenario import load_scenario, with_controller
from missions.two_process import run_two_process

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
FAULTY = f"python:{Path(__file__).resolve().parent / 'faulty_controllers.py'}"
MY_SCENARIO = ROOT / "examples" / "scenarios" / "my-controller.toml"


def _short(name: str, kind: str | None, seconds: float) -> Any:
    import dataclasses

    sc = with_controller(load_scenario(name), kind)
    return dataclasses.replace(sc, run=dataclasses.replace(sc.run, duration_s=seconds))


# ----------------------------------------------------------------------------- two processes in lockstep


@pytest.mark.parametrize("kind", ["backstepping", "pid"])
def test_a_baseline_flies_the_two_processes_as_it_flies_in_process(kind: str) -> None:
    sc = _short("nominal", kind, 6.0)
    two = run_two_process(sc, extra_autopilot_args=["--time-steps"])
    one = run_in_process(sc)
    assert two.outcome is RunOutcome.COMPLETED, two.detail
    assert two.table.shape == one.table.shape
    c = two.column
    err = np.hypot(c("x") - c("x_d"), c("y") - c("y_d"))[c("t") >= 3.0]
    # The margin-tuned PID tracks eq. 15 to about 22 mm (docs/controllers.md, "A fair PID"), backstepping far closer.
    assert err.max() < (0.03 if kind == "pid" else 0.02)
    # Over the link the states are float32: the flights agree to far better than the tracking error.
    assert np.max(np.abs(two.column("x") - one.column("x"))) < 1e-4
    link = two.extra["link"]
    assert link["autopilot_ctl_steps_timed"] == sc.steps and link["autopilot_ctl_step_median_ns"] > 0
    assert "autopilot_ctl_steps_timed" not in run_two_process(_short("nominal", kind, 0.5)).extra["link"]


def test_a_users_controller_from_a_file_flies_the_two_processes() -> None:
    sc = load_scenario(MY_SCENARIO)
    rec = run_two_process(sc)
    assert rec.outcome is RunOutcome.COMPLETED, rec.detail
    c = rec.column
    assert np.hypot(c("x") - c("x_d"), c("y") - c("y_d"))[c("t") >= 3.0].max() < 0.05


@pytest.mark.parametrize(
    "cls, says",
    [("RaisesAt", "raised: ZeroDivisionError"), ("NanAt", "non_finite_command: omega_2_rad_s = nan")],
)
def test_a_controller_that_fails_ends_the_lockstep_run_failed_naming_it_with_the_log_kept(cls: str, says: str) -> None:
    rec = run_two_process(_short("nominal", f"{FAULTY}:{cls}", 3.0))
    assert rec.outcome is RunOutcome.FAILED
    assert rec.detail.startswith("autopilot: at step 250: controller 'python:faulty_controllers.py:")
    assert says in rec.detail
    assert rec.table.shape[0] >= 250 and np.isfinite(rec.table[:250]).all()


def test_a_controller_slower_than_the_step_ends_a_run_with_a_real_time_budget() -> None:
    sc = _short("nominal", f"{FAULTY}:SlowFrom", 2.0)
    rec = run_two_process(sc, extra_autopilot_args=["--step-budget", "0.002"])
    assert rec.outcome is RunOutcome.FAILED
    assert "SlowFrom" in rec.detail and "took longer than the 2 ms step" in rec.detail and "real time" in rec.detail
    assert run_two_process(sc).outcome is RunOutcome.COMPLETED  # lockstep without a budget: slow is allowed


# ----------------------------------------------------------------------------- dscquad fly


def _fly_mission(gcs_port: int) -> None:
    """The pymavlink flight of tests/test_fly_two_process.py: arm, take off, two waypoints, land."""
    gcs = Gcs(gcs_port)
    try:
        gcs.wait("HEARTBEAT", 20)
        gcs.wait("EXTENDED_SYS_STATE", 10, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
        deadline = time.monotonic() + 20
        while True:
            ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if ack.result == M.MAV_RESULT_ACCEPTED or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        nan = math.nan
        assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan).result == M.MAV_RESULT_ACCEPTED
        gcs.wait("GLOBAL_POSITION_INT", 30, lambda m: m.relative_alt > 2300)
        home = gcs.wait("HOME_POSITION", 20)
        wps = upload_waypoints(gcs, home, [(4.0, 0.0), (4.0, 4.0)])
        mode = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MainMode.AUTO, AutoSubMode.MISSION)
        ack = gcs.command(M.MAV_CMD_DO_SET_MODE, *mode)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert gcs.wait("MISSION_ITEM_REACHED", 60, lambda m: m.seq == len(wps) - 1).seq == 1
        assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
        gcs.wait("EXTENDED_SYS_STATE", 40, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
        gcs.wait("HEARTBEAT", 20, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    finally:
        gcs.close()


@pytest.mark.parametrize("how", [["--controller", "pid"], ["--controller", "backstepping"], [str(MY_SCENARIO)]],
                         ids=["pid", "backstepping", "my-controller-file"])  # fmt: skip
def test_pymavlink_flies_the_same_mission_with_every_controller(tmp_path: Path, how: list[str]) -> None:
    with fly(tmp_path, "--speed", "2", *how) as (proc, gcs_port):
        _fly_mission(gcs_port)
        assert proc.poll() is None, "fly stopped by itself"


def test_mavsdk_flies_the_pid_vehicle(tmp_path: Path) -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed (pip install -e '.[clients]')")
    api, grpc_port = free_udp_port(), free_udp_port()
    seen: list[str] = []

    async def script() -> None:
        drone = mavsdk.System(port=grpc_port)
        await drone.connect(system_address=f"udpin://127.0.0.1:{api}")
        try:
            async for health in drone.telemetry.health():
                if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
                    break
            seen.append("healthy")
            assert await drone.param.get_param_float("MC_ROLLRATE_P") == pytest.approx(PidGains().rate_roll_p)
            await drone.param.set_param_float("MPC_XY_P", 2.0)
            assert await drone.param.get_param_float("MPC_XY_P") == pytest.approx(2.0)
            seen.append("tuned")
            await drone.action.arm()
            await drone.action.takeoff()
            async for pos in drone.telemetry.position():
                if pos.relative_altitude_m > 2.2:
                    break
            seen.append("took off")
            await drone.action.land()
            async for armed in drone.telemetry.armed():
                if not armed:
                    break
            seen.append("landed and disarmed")
        finally:
            drone._stop_mavsdk_server()

    with fly(tmp_path, "--speed", "2", "--controller", "pid", api_port=api):
        asyncio.run(asyncio.wait_for(script(), timeout=120))
    assert seen == ["healthy", "tuned", "took off", "landed and disarmed"]


def _statustexts(gcs: Gcs, seconds: float, needle: str) -> list[str]:
    texts: list[str] = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = gcs.m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
        if msg is not None:
            texts.append(msg.text)
            if needle in "".join(texts):
                break
    return texts


@pytest.mark.parametrize("cls, says", [("RaisesAt", "ZeroDivisionError"), ("SlowFrom", "took longer than")])
def test_a_fly_vehicle_whose_controller_fails_sends_statustext_stops_its_motors_and_keeps_running(
    tmp_path: Path, cls: str, says: str
) -> None:
    with fly(tmp_path, "--controller", f"{FAULTY}:{cls}") as (proc, gcs_port):
        gcs = Gcs(gcs_port)
        try:
            gcs.wait("HEARTBEAT", 20)
            gcs.wait("EXTENDED_SYS_STATE", 10, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
            gcs.mav.param_set_send(1, 1, b"FAULTY_FAIL_AT", 0.0, M.MAV_PARAM_TYPE_REAL32)
            gcs.wait("PARAM_VALUE", 5, lambda m: m.param_id == "FAULTY_FAIL_AT")
            deadline = time.monotonic() + 20
            while gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result != M.MAV_RESULT_ACCEPTED:
                assert time.monotonic() < deadline, "never armable"
                time.sleep(0.5)
            nan = math.nan
            gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)
            text = "".join(_statustexts(gcs, 20, "flight termination"))
            assert "Controller failed" in text and f"faulty_controllers.py:{cls}" in text and says in text
            gcs.wait("HEARTBEAT", 10, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result != M.MAV_RESULT_ACCEPTED  # refused until restart
            assert gcs.wait("HEARTBEAT", 5) is not None  # still serving ground stations
        finally:
            gcs.close()
        assert proc.poll() is None, "fly stopped by itself"


def test_pid_gains_are_tuned_live_over_mavlink_in_process() -> None:
    with live_vehicle(speed=1.0, scenario=with_controller(load_scenario("nominal"), "pid")) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            gcs.wait("HEARTBEAT", 5)
            gcs.mav.param_request_read_send(1, 1, b"MC_PITCHRATE_P", -1)
            got = gcs.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MC_PITCHRATE_P")
            assert got.param_value == pytest.approx(PidGains().rate_pitch_p) and got.param_count == len(
                loop.endpoint.dialect.table
            )  # the vehicle's and the dialect's own
            gcs.mav.param_set_send(1, 1, b"MC_PITCHRATE_P", 40.0, M.MAV_PARAM_TYPE_REAL32)
            gcs.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MC_PITCHRATE_P" and m.param_value == 40.0)
            deadline = time.monotonic() + 5
            while loop.vehicle.controller.gains.rate_pitch_p != 40.0 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert loop.vehicle.controller.gains.rate_pitch_p == 40.0
            gcs.mav.param_set_send(1, 1, b"MC_PITCHRATE_P", -3.0, M.MAV_PARAM_TYPE_REAL32)
            refused = gcs.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MC_PITCHRATE_P")
            assert refused.param_value == 40.0
        finally:
            gcs.close()

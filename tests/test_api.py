"""The Python scripting API (missions.api) and the examples/ scripts, against a live vehicle."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from vehicle_helpers import live_vehicle, wait_for

from dscquad.types import PositionNedYaw
from missions.api import (
    ChangeSpeed,
    CommandRejected,
    ConnectTimeout,
    Drone,
    DroneError,
    FlightMode,
    Land,
    LandedState,
    MissionRejected,
    ParamRejected,
    Waypoint,
)

ROOT = Path(__file__).resolve().parents[1]


def test_connect_times_out_without_vehicle() -> None:
    from vehicle_helpers import free_udp_port

    with pytest.raises(ConnectTimeout):
        Drone.connect(f"udpin:127.0.0.1:{free_udp_port()}", timeout_s=0.5)


def test_param_error_answers_at_once_naming_the_error_and_the_vehicles_reason() -> None:
    """PARAM_ERROR ends the wait: with a 30 s timeout, a refusal can only name DOES_NOT_EXIST or
    VALUE_OUT_OF_RANGE (and the STATUSTEXT's reason) if the client read the PARAM_ERROR, not its own timeout."""
    with live_vehicle(speed=1.0) as loop:
        with Drone.connect(f"udpin:127.0.0.1:{loop.gcs_port}") as drone:
            drone.wait_ready(10)
            with pytest.raises(DroneError, match="NO_SUCH_PARAM: DOES_NOT_EXIST"):
                drone.get_param("NO_SUCH_PARAM", timeout_s=30.0)
            with pytest.raises(DroneError, match="NO_SUCH_PARAM: DOES_NOT_EXIST"):
                drone.set_param("NO_SUCH_PARAM", 1.0, timeout_s=30.0)
            with pytest.raises(ParamRejected, match="VALUE_OUT_OF_RANGE: .*out of range"):
                drone.set_param("DSC_X_LAM", -1.0, timeout_s=30.0)
            assert loop.vehicle.params["DSC_X_LAM"] == 2.0


def test_a_refusal_names_its_reason_after_the_client_has_kept_200_texts() -> None:
    """The client keeps its last 200 STATUSTEXTs; the reason of a refusal was looked up by the history's length,
    which stops growing at 200, so from the 201st text on every refusal came without its reason."""
    with live_vehicle(speed=1.0) as loop:
        with Drone.connect(f"udpin:127.0.0.1:{loop.gcs_port}") as drone:
            drone.wait_ready(10)
            for _ in range(205):
                with pytest.raises(ParamRejected, match="VALUE_OUT_OF_RANGE: Param refused: DSC_X_LAM"):
                    drone.set_param("DSC_X_LAM", -1.0, timeout_s=30.0)


def test_wait_ready_waits_for_every_message_a_telemetry_snapshot_needs() -> None:
    """wait_ready used to return on the first GLOBAL_POSITION_INT; the first ATTITUDE and LOCAL_POSITION_NED can
    trail it (their streams have their own phases), and telemetry() then had no snapshot (a CI failure).  With
    the vehicle's ATTITUDE stream off, wait_ready must time out naming ATTITUDE; once it is on again, a snapshot
    is there as soon as wait_ready returns."""
    from mavlink_bridge import mavlink as M

    with live_vehicle(speed=1.0) as loop:
        address = f"udpin:127.0.0.1:{loop.gcs_port}"
        with Drone.connect(address) as drone:
            off = drone.client.link.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, [M.MAVLINK_MSG_ID_ATTITUDE, -1])
            assert off == M.MAV_RESULT_ACCEPTED
        with Drone.connect(address) as drone:  # a new listener: nothing heard yet
            with pytest.raises(ConnectTimeout, match="no ATTITUDE within"):
                drone.wait_ready(2.0)
            assert drone.client.telemetry() is None
            on = drone.client.link.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, [M.MAVLINK_MSG_ID_ATTITUDE, 0])
            assert on == M.MAV_RESULT_ACCEPTED
            drone.wait_ready(10)
            assert drone.telemetry().landed_state is LandedState.ON_GROUND


@pytest.mark.slow
def test_api_flight() -> None:
    with live_vehicle(speed=2.0) as loop:
        with Drone.connect(f"udpin:127.0.0.1:{loop.gcs_port}") as drone:
            drone.wait_ready(10)
            t = drone.telemetry()
            assert t.landed_state is LandedState.ON_GROUND and not t.armed and t.mode is FlightMode.HOLD and t.armable
            assert drone.get_param("MIS_TAKEOFF_ALT") == 2.5
            with pytest.raises(ParamRejected, match="out of range"):
                drone.set_param("DSC_X_LAM", -1.0)
            drone.set_param("MPC_XY_CRUISE", 2.5)
            assert loop.vehicle.params["MPC_XY_CRUISE"] == 2.5
            drone.set_param("MPC_XY_CRUISE", 2.0)
            with pytest.raises(CommandRejected, match="not flying"):
                drone.goto(1.0, 1.0, 2.0)
            drone.arm()
            drone.takeoff(3.0)
            assert abs(drone.telemetry().altitude_m - 3.0) < 0.3
            drone.goto(3.0, -2.0, 3.5)
            t = drone.telemetry()
            assert math.dist((t.north_m, t.east_m, -t.down_m), (3.0, -2.0, 3.5)) < 0.3
            with pytest.raises(MissionRejected):
                drone.upload_mission([Waypoint(1e6, 0.0, -3.0)])
            drone.follow_trajectory(lambda s: PositionNedYaw(3.0, -2.0 + min(s, 2.0), -3.5, 0.0), 3.0)
            # The trajectory's time is the script's (wall) time; a loaded machine runs the vehicle slower, so the
            # hold that follows is given time to settle on the last setpoint (bounded).
            wait_for(lambda: abs(drone.telemetry().east_m) < 0.4, 20, "holding at the trajectory's end")
            drone.run_mission([Waypoint(0.0, 0.0, -3.0), ChangeSpeed(1.5), Waypoint(2.0, 2.0, -3.0), Land()])
            drone.land()  # already landing/landed: waits until disarmed
            t = drone.telemetry()
            assert t.landed_state is LandedState.ON_GROUND and not t.armed
            assert math.hypot(t.north_m - 2.0, t.east_m - 2.0) < 0.5


#: The scripts that fly a vehicle through the API (examples/rotorpy_simulator.py is a simulator, flown by
#: tests/test_rotorpy.py).
EXAMPLES = sorted(p.name for p in (ROOT / "examples").glob("*.py") if p.name != "rotorpy_simulator.py")


@pytest.mark.slow
@pytest.mark.parametrize("script", EXAMPLES)
def test_example_runs_against_live_vehicle(script: str) -> None:
    with live_vehicle(speed=2.0) as loop:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.run(
            [sys.executable, str(ROOT / "examples" / script), "--address", f"udpin:127.0.0.1:{loop.gcs_port}"],
            capture_output=True,
            text=True,
            timeout=240,
            env=env,
            cwd=ROOT,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert not loop.vehicle.armed
        assert loop.vehicle.landed


def test_fly_command_runs_and_stops(capsys: pytest.CaptureFixture[str]) -> None:
    from vehicle_helpers import free_udp_port

    from missions.fly import main

    port = free_udp_port()
    assert main(["--duration", "0.5", "--instance", "13", "--gcs-port", str(port)]) == 0
    out = capsys.readouterr().out
    assert f"udpin:127.0.0.1:{port}" in out and "udpin://127.0.0.1:14553" in out
    assert main(["--home", "1,2"]) == 2
    assert main(["no-such-scenario", "--duration", "0.1"]) == 2

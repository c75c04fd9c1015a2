"""The live view: flights saved as Rerun recordings (``--rrd``) read back with their entities by Rerun's own
reader (``rerun rrd print -v``), and a view that changes nothing of the flight it shows (docs/logs.md)."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install -e '.[view]')")
RERUN = Path(sys.executable).parent / "rerun"
CHUNK = re.compile(r"with (\d+) rows .* - (/\S+) - data columns")


def entities(rrd: Path) -> Counter[str]:
    """Rows per entity of a recording, as Rerun's CLI reads the file."""
    out = subprocess.run(
        [RERUN, "rrd", "print", "-v", str(rrd)], check=True, capture_output=True, text=True, timeout=120
    )
    rows: Counter[str] = Counter()
    for n, path in CHUNK.findall(out.stdout):
        rows[path] += int(n)
    return rows


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "missions.cli", *args]
    return subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.mark.parametrize("level", ["state", "hil"])
def test_run_rrd_saves_a_recording_with_the_pose_path_reference_setpoints_and_motors(
    tmp_path: Path, level: str
) -> None:
    rrd = tmp_path / "run.rrd"
    _cli("run", "nominal", "--in-process", "--sensors", level, "--out", str(tmp_path / "run"), "--rrd", str(rrd))
    rows = entities(rrd)
    samples = 2000  # 20 s at the view's 100 Hz
    assert rows["/world/vehicle"] == samples and rows["/world/reference"] == samples
    assert rows["/world/path"] == 1 and rows["/world/reference_path"] == 1 and rows["/world/vehicle/airframe"] == 1
    for axis in "xyz":
        assert rows[f"/position/{axis}/truth"] >= samples and rows[f"/position/{axis}/reference"] >= samples
    for angle in ("roll", "pitch", "yaw"):
        assert rows[f"/attitude/{angle}/setpoint"] >= samples
    for i in range(1, 5):
        assert rows[f"/motors/omega{i}"] >= samples
    hil = level == "hil"
    assert (rows["/estimate_error/position_m"] >= samples) is hil
    assert ("/position/x/estimate" in rows) is hil


def test_the_view_does_not_change_the_run(tmp_path: Path) -> None:
    _cli("run", "nominal", "--in-process", "--out", str(tmp_path / "plain"))
    _cli("run", "nominal", "--in-process", "--out", str(tmp_path / "viewed"), "--rrd", str(tmp_path / "v.rrd"))
    for name in ("timeseries.csv", "metrics.json"):
        assert (tmp_path / "plain" / name).read_bytes() == (tmp_path / "viewed" / name).read_bytes()


def test_view_replays_a_finished_run_and_a_replay_folder_as_tabs(tmp_path: Path) -> None:
    from missions.replay.flights import in_process_transport, replay

    replay(["nominal", "wind"], tmp_path / "replay", in_process_transport(), progress=False)
    rrd = tmp_path / "all.rrd"
    out = _cli("view", str(tmp_path / "replay"), "--rrd", str(rrd))
    assert "2 flight(s)" in out.stdout
    rows = entities(rrd)
    assert rows["/nominal/world/vehicle"] == 2000 and rows["/wind/world/vehicle"] == 2000
    one = tmp_path / "one.rrd"
    _cli("view", str(tmp_path / "replay" / "nominal"), "--rrd", str(one))
    assert entities(one)["/world/vehicle"] == 2000


def test_view_of_a_folder_without_a_run_is_a_one_line_error(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "missions.cli", "view", str(tmp_path)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0 and "no timeseries.csv" in p.stderr


def test_replay_rrd_sends_each_flight_as_it_completes(tmp_path: Path) -> None:
    from missions.replay.cli import main

    rrd = tmp_path / "replay.rrd"
    assert main(["nominal", "--in-process", "--quiet", "--out", str(tmp_path / "r"), "--rrd", str(rrd)]) == 0
    assert entities(rrd)["/nominal/world/vehicle"] == 2000


def test_a_live_view_of_the_vehicle_changes_nothing_of_its_flight(tmp_path: Path) -> None:
    from vehicle_helpers import free_udp_port

    from dscquad.types import VehicleState
    from missions.vehicle_loop import VehicleLoop
    from missions.view.recording import LiveView, open_recording

    def fly(view: LiveView | None) -> list[VehicleState]:
        loop = VehicleLoop(
            "nominal", view=view, gcs_port=free_udp_port(), api_port=free_udp_port(), gcs_local_port=0, api_local_port=0
        )
        try:
            for _ in range(50):
                loop.step()
            assert loop.vehicle.arm().ok and loop.vehicle.takeoff().ok
            states = []
            for _ in range(1500):
                loop.step()
                states.append(loop.sim.truth)
        finally:
            loop.stop()
        return states

    rrd = tmp_path / "live.rrd"
    view = LiveView(open_recording("live", rrd))
    viewed = fly(view)
    viewed_samples = view.samples
    assert fly(None) == viewed  # bit for bit
    rows = entities(rrd)
    assert rows["/world/vehicle"] == viewed_samples == 78  # 1550 steps (3.1 s) at 25 Hz: t = 0, 40 ms, ..., 3.08 s
    for series in ("/motors/omega1", "/position/z/truth", "/position/z/reference"):
        assert rows[series] == 78 + 1, series  # a sample each, and the series' static name and colour
    assert rows["/world/path"] >= 2  # re-sent as it grows


@pytest.mark.slow
def test_a_two_process_fly_session_saves_its_recording_with_rrd(tmp_path: Path) -> None:
    from test_fly_two_process import fly
    from vehicle_helpers import Gcs

    rrd = tmp_path / "fly.rrd"
    with fly(tmp_path, "--speed", "2", "--rrd", str(rrd)) as (proc, gcs_port):
        gcs = Gcs(gcs_port)
        try:
            gcs.wait("EXTENDED_SYS_STATE", 60)  # states flow (importing rerun may take seconds on a busy machine)
            first = gcs.wait("GLOBAL_POSITION_INT", 10).time_boot_ms
            # 1.5 s of the vehicle's time (a loaded machine runs it slower than --speed 2: not a wall-clock wait)
            gcs.wait("GLOBAL_POSITION_INT", 60, lambda m: m.time_boot_ms >= first + 1500)
        finally:
            gcs.close()
    assert proc.returncode == 0
    rows = entities(rrd)
    assert rows["/world/vehicle"] >= 25  # at least a second of simulated time at 25 Hz
    assert rows["/motors/omega1"] == rows["/world/vehicle"] + 1 and rows["/world/path"] >= 1
    assert "/position/x/estimate" not in rows  # the autopilot flies on the state: no estimate


@pytest.mark.slow
def test_a_lockstep_two_process_run_is_the_same_with_and_without_the_view(tmp_path: Path) -> None:
    _cli("run", "nominal", "--out", str(tmp_path / "plain"))
    _cli("run", "nominal", "--out", str(tmp_path / "viewed"), "--rrd", str(tmp_path / "v.rrd"))
    assert (tmp_path / "plain" / "timeseries.csv").read_bytes() == (tmp_path / "viewed" / "timeseries.csv").read_bytes()
    assert entities(tmp_path / "v.rrd")["/world/vehicle"] == 2000

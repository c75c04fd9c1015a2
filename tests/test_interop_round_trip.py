"""The round trip: ``dscquad autopilot --simulator px4`` flies ``dscquad sitl --protocol px4`` (two processes).

A quad-X in PX4's motor order, eq. 15, over PX4's simulator protocol (TCP, lockstep, HIL_SENSOR +
HIL_STATE_QUATERNION with its 1e-7 deg positions): the SITL's own truth stays within 2 cm of eq. 15.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.references import PaperTrajectory
from dscquad.log_schema import TRUTH_COLUMNS
from missions.metrics import WINDOW_START_S
from missions.two_process import free_udp_port

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "examples" / "scenarios" / "quadx-px4.toml"


def round_trip(tmp: Path, *extra: str) -> tuple[dict, np.ndarray]:
    """Both processes on a free port; the autopilot's metrics and the SITL's truth, max |e| per axis over 3 s-end."""
    port = free_udp_port()
    log = tmp / "truth.npz"
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl", str(SCENARIO), "--protocol", "px4", "--listen", f"tcp:127.0.0.1:{port}"]
        + ["--log", str(log), "--connect-timeout", "60", *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ap = subprocess.run(
            [sys.executable, "-m", "autopilot", str(SCENARIO), "--simulator", "px4", *extra]
            + ["--connect", f"tcp:127.0.0.1:{port}", "--out", str(tmp / "run"), "--connect-timeout", "60"],
            capture_output=True,
            text=True,
            timeout=600,
        )
        _, sitl_err = sitl.communicate(timeout=60)
    finally:
        if sitl.poll() is None:
            sitl.kill()
            sitl.wait()
    assert ap.returncode == 0, ap.stderr
    assert sitl.returncode == 0, sitl_err
    metrics = json.loads((tmp / "run" / "metrics.json").read_text())
    assert metrics["outcome"] == "completed" and metrics["steps"] == metrics["planned_steps"]
    truth = np.load(log)["truth"]
    t = truth[:, 0]
    ref = PaperTrajectory()
    w = t >= WINDOW_START_S
    worst = []
    for i, axis in enumerate(("north_m", "east_m", "down_m")):
        column = 1 + TRUTH_COLUMNS.index("xyz"[i])
        err = truth[w, column] - np.array([getattr(ref.sample(s), axis) for s in t[w]])
        worst.append(float(np.max(np.abs(err))))
    return metrics, np.array(worst)


@pytest.mark.slow
def test_autopilot_on_the_px4_protocol_sitl_flies_eq15_within_2_cm(tmp_path: Path) -> None:
    _, worst = round_trip(tmp_path)
    assert np.all(worst < 0.02), worst


@pytest.mark.slow
def test_the_sensor_level_round_trip_flies_as_the_in_process_sensor_level_run(tmp_path: Path) -> None:
    """HIL_SENSOR + HIL_GPS over PX4's protocol, the estimator in the loop: the flight of the private link's twin."""
    from missions.metrics import compute_metrics
    from missions.scenario import load_scenario
    from missions.sensor_run import run_sensor_level

    metrics, _ = round_trip(tmp_path, "--sensors", "hil", "--home", "47.397742,8.545594,488")
    local = compute_metrics(run_sensor_level(load_scenario(SCENARIO).with_level("hil"))).core
    assert local is not None and local.tracking is not None
    for axis in ("x", "y", "z"):  # GPS-level errors (about a metre), the same to the wire's rounding
        assert metrics["max_error_m"][axis] == pytest.approx(getattr(local.tracking.max_error_m, axis), abs=0.02)

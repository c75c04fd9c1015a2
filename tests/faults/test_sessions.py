"""Sessions on the control link (docs/reliability.md, "Sessions"): a restarted simulator starts every time base
again; a stale frame of the running session is dropped and counted, never taken for a restart.

The campaign's reproductions: ten HIL_SENSOR frames stamped 1 s in the past gave two sessions, "state telemetry
lost" and Land; a simulator restarted at sensor level left the estimator and the sensor assembler on the old
time (the estimate read 3.23 m up on the ground).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dscquad.log_schema import CONTROL_COLUMNS
from faults.fakesim import DT_US, FakeSimulator, log_stats, start_autopilot, stop
from missions.two_process import free_udp_port


@pytest.mark.parametrize("hil", [False, True], ids=["state", "sensor"])
@pytest.mark.parametrize("in_the_past_s", [1.0, 3.5])
def test_stale_frames_of_the_running_session_are_dropped_and_counted_not_taken_for_a_restart(
    tmp_path: Path, hil: bool, in_the_past_s: float
) -> None:
    ap_port = free_udp_port()
    sim = FakeSimulator(ap_port, hil=hil)
    proc, err = start_autopilot(tmp_path, sim, "--port", str(ap_port), *(["--sensors", "hil"] if hil else []))
    try:
        sim.send(2000)  # t = 4 s
        stale_us = sim.time_us - round(in_the_past_s * 1e6)
        sim.send(10, stamped_us=stale_us)  # ten frames from the past, as the campaign sent
        sim.send(200)
        assert sim.wait_answered(sim.time_us)  # the session went on
    finally:
        code = stop(proc)
        sim.close()
    text = err.read_text()
    assert code == 4 and "restarted" not in text, text
    stats = log_stats(tmp_path)
    assert stats["restarts"] == 0 and stats["stale"] >= 10


@pytest.mark.parametrize("hil", [False, True], ids=["state", "sensor"])
def test_a_clock_that_starts_again_at_zero_is_a_new_session_and_the_log_keeps_only_it(
    tmp_path: Path, hil: bool
) -> None:
    ap_port = free_udp_port()
    sim = FakeSimulator(ap_port, hil=hil)
    proc, err = start_autopilot(tmp_path, sim, "--port", str(ap_port), *(["--sensors", "hil"] if hil else []))
    try:
        sim.send(1500)  # t = 3 s
        sim.time_us = 0  # a restarted simulator: its time begins again
        sim.send(300)
        assert sim.wait_answered(300 * DT_US)
    finally:
        code = stop(proc)
        sim.close()
    assert code == 4 and "new session" in err.read_text(), err.read_text()
    assert log_stats(tmp_path)["restarts"] == 1
    with np.load(tmp_path / "autopilot.npz") as log:
        t = log["control"][:, 0]
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(300 * DT_US * 1e-6)  # this session's time only
    assert t[0] <= 5 * DT_US * 1e-6


def _start(tmp_path: Path, name: str, *args: object) -> tuple[subprocess.Popen[bytes], Path]:
    err = tmp_path / f"{name}.stderr"
    with open(err, "wb") as fh:
        p = subprocess.Popen([sys.executable, "-m", *map(str, args)], cwd=tmp_path, stderr=fh)
    return p, err


@pytest.mark.slow
def test_a_simulator_restarted_at_sensor_level_is_estimated_afresh_and_the_run_completes(tmp_path: Path) -> None:
    """Issue 20: the estimator and the assembler kept the old time base; the second session diverged (12 m)."""
    ap_port, sitl_port = free_udp_port(), free_udp_port()
    procs: list[subprocess.Popen[bytes]] = []
    try:
        ap, ap_err = _start(tmp_path, "autopilot", "autopilot", "nominal", "--sensors", "hil", "--port", ap_port,
                            "--sitl-port", sitl_port, "--timeout", 20, "--log", tmp_path / "autopilot.npz")  # fmt: skip
        procs.append(ap)
        deadline = time.monotonic() + 60
        while "listening on" not in ap_err.read_text():
            assert ap.poll() is None and time.monotonic() < deadline, ap_err.read_text()
            time.sleep(0.05)
        first, first_err = _start(tmp_path, "sitl-1", "sitl", "nominal", "--sensors", "hil", "--port", ap_port,
                                  "--bind-port", sitl_port, "--speed", 1, "--duration", 20)  # fmt: skip
        procs.append(first)
        while "autopilot at" not in first_err.read_text():  # its run begins (a loaded machine imports slowly)
            assert first.poll() is None and time.monotonic() < deadline + 60, first_err.read_text()
            time.sleep(0.05)
        time.sleep(1.5)  # part of the run
        assert first.poll() is None, first_err.read_text()
        first.kill()
        first.wait(10)
        second, second_err = _start(tmp_path, "sitl-2", "sitl", "nominal", "--sensors", "hil", "--port", ap_port,
                                    "--bind-port", sitl_port, "--duration", 3, "--log",
                                    tmp_path / "sitl.npz")  # fmt: skip
        procs.append(second)
        assert second.wait(120) == 0, second_err.read_text()
        assert ap.wait(60) == 0, ap_err.read_text()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
    assert log_stats(tmp_path)["restarts"] == 1
    with np.load(tmp_path / "autopilot.npz") as a, np.load(tmp_path / "sitl.npz") as s:
        control, truth = a["control"], s["truth"]
    assert len(control) == len(truth) and np.array_equal(control[:, 0], truth[:, 0])  # the second session only
    est = 1 + len(CONTROL_COLUMNS)
    error_m = np.abs(control[:, est : est + 3] - truth[:, 1:4]).max()
    assert error_m < 1.0, error_m  # 0.44 m measured (GPS); 12 m and a divergence before

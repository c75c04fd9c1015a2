"""dscquad's autopilot flies a simulator no one here wrote: RotorPy's PX4Multirotor (px4_sihsim_quadx).

The simulator is ``examples/rotorpy_simulator.py`` (RotorPy's own class, its quirks kept, docs/interop.md);
the autopilot is ``python -m autopilot SCENARIO --simulator px4 --connect tcp:...``, two processes on
127.0.0.1 with bounded waits.  The scenarios are examples/scenarios/rotorpy-*.toml with their gains (the
paper's are not enough on this vehicle: docs/interop.md says why and what is).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from missions.two_process import free_udp_port

pytest.importorskip("rotorpy")

ROOT = Path(__file__).resolve().parent.parent
FLIGHT_S = 10.0
#: The tests fly RotorPy in lockstep (the wrapper's --answer-wait): with RotorPy's own 10 ms of wall time a
#: loaded machine's late answers fly zero-motor steps, and the accuracy measured would be the machine's.
ANSWER_WAIT_S = 10.0


def _scenario(tmp: Path, name: str, duration_s: float) -> Path:
    """The example scenario with a shorter flight (RotorPy steps at about 60 steps per wall second here)."""
    text = (ROOT / "examples" / "scenarios" / f"{name}.toml").read_text(encoding="utf-8")
    doc = tomllib.loads(text)
    old = f"duration_s = {doc['scenario']['duration_s']}"
    assert old in text
    path = tmp / f"{name}.toml"
    path.write_text(text.replace(old, f"duration_s = {duration_s}"), encoding="utf-8")
    return path


def fly_rotorpy(tmp: Path, name: str, duration_s: float = FLIGHT_S) -> tuple[dict, str, str]:
    port = free_udp_port()  # the same number is free on TCP nearly always; a clash fails loudly below
    sim = subprocess.Popen(
        [sys.executable, str(ROOT / "examples" / "rotorpy_simulator.py"), "--port", str(port)]
        + ["--duration", str(duration_s), "--wait", "60", "--answer-wait", str(ANSWER_WAIT_S)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    out = tmp / "run"
    try:
        ap = subprocess.run(
            [sys.executable, "-m", "autopilot", str(_scenario(tmp, name, duration_s)), "--simulator", "px4"]
            + ["--connect", f"tcp:127.0.0.1:{port}", "--out", str(out), "--connect-timeout", "60"],
            capture_output=True,
            text=True,
            timeout=900,
        )
        sim_out, _ = sim.communicate(timeout=120)
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    assert ap.returncode == 0, ap.stderr
    late = re.search(r"late (\d+)", sim_out)
    assert late is not None, sim_out
    # In lockstep no step flies on zero motors (RotorPy's own 10 ms wait would, once for each late answer)
    assert int(late.group(1)) == 0, f"RotorPy flew {late.group(1)} steps without an answer: {sim_out}"
    return json.loads((out / "metrics.json").read_text()), ap.stderr, sim_out


@pytest.mark.slow
def test_rotorpy_quad_x_holds_1_m_within_two_latitude_quanta(tmp_path: Path) -> None:
    m, log, sim = fly_rotorpy(tmp_path, "rotorpy-hold")
    assert m["outcome"] == "completed", log
    for axis in ("x", "y", "z"):  # HIL_STATE_QUATERNION's 1e-7 deg is 1.1 cm of latitude: the position seen
        assert m["max_error_m"][axis] < 0.022, (m["max_error_m"], sim)


@pytest.mark.slow
def test_rotorpy_quad_x_flies_eq15_within_3_cm(tmp_path: Path) -> None:
    m, log, sim = fly_rotorpy(tmp_path, "rotorpy-eq15")
    assert m["outcome"] == "completed", log
    assert m["steps"] == m["planned_steps"]
    for axis in ("x", "y", "z"):  # `sim` says how many steps RotorPy flew on zero motors (late answers)
        assert m["max_error_m"][axis] < 0.03, (m["max_error_m"], sim)
        assert m["rms_error_m"][axis] < 0.015, (m["rms_error_m"], sim)


@pytest.mark.slow
def test_compare_on_rotorpys_vehicle_writes_its_report(tmp_path: Path) -> None:
    port = free_udp_port()
    scenario = _scenario(tmp_path, "rotorpy-eq15", 4.0)
    sim = subprocess.Popen(
        [sys.executable, str(ROOT / "examples" / "rotorpy_simulator.py"), "--port", str(port)]
        + ["--duration", "4", "--flights", "2", "--wait", "60", "--answer-wait", str(ANSWER_WAIT_S)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    out = tmp_path / "compare"
    try:
        cmp = subprocess.run(
            [sys.executable, "-m", "missions.compare", str(scenario), "--simulator", "px4"]
            + ["--connect", f"tcp:127.0.0.1:{port}", "--controller", "dsc", "--controller", "pid", "--out", str(out)],
            capture_output=True,
            text=True,
            timeout=900,
        )
        sim_out, _ = sim.communicate(timeout=120)
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    assert cmp.returncode == 0, cmp.stdout + cmp.stderr
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "--simulator px4" in report
    assert "| rotorpy-eq15 | dsc | completed |" in report and "| rotorpy-eq15 | pid | completed |" in report
    dsc = json.loads((out / "dsc" / "rotorpy-eq15" / "metrics.json").read_text())
    late = sum(int(n) for n in re.findall(r"late (\d+)", sim_out))
    assert late == 0, f"RotorPy flew {late} steps without an answer (in lockstep): {sim_out}"
    assert max(dsc["max_error_m"].values()) < 0.05, sim_out

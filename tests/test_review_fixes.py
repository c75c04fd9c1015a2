"""Regressions for defects found in review: each test failed before its fix."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from autopilot import process as ap_process
from dscquad.types import RunOutcome, VehicleState
from mavlink_bridge.link import parse_address
from missions.runner import run_in_process
from missions.scenario import ScenarioError, load_scenario

BASE = """
[scenario]
name = "t"
duration_s = 1.0

[reference]
kind = "hold"
"""


def _write(tmp_path: Path, extra: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(BASE + extra, encoding="utf-8")
    return p


@pytest.mark.parametrize(
    "extra, key",
    [
        ("[wind]\nnorth_m_s = 10.0\n", "north_m_s"),  # no kind: the wind would be silently ignored
        ('[wind]\nkind = "constant"\nnorth_m_s = 1.0\nonset_s = 2.0\n', "onset_s"),
        ('[wind]\nkind = "step"\nnorth_m_s = 1.0\ngust_duration_s = 2.0\n', "gust_duration_s"),
        ("[noise]\nnorth_m = 0.5\n", "north_m"),  # levels without enabled = true
        ("[noise]\nenabled = true\n", "enabled"),  # enabled with no level
    ],
)
def test_half_configured_sections_are_refused(tmp_path: Path, extra: str, key: str) -> None:
    path = _write(tmp_path, extra)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert str(path) in msg and key in msg and "expected" in msg


def test_zero_idle_speed_and_a_demand_for_no_thrust_do_not_divide_by_zero(tmp_path: Path) -> None:
    """omega_min = 0 is in range; then U1 can clamp to 0 and eq. 8 must not divide by it."""
    path = _write(tmp_path, "[nominal]\nomega_min_rad_s = 0.0\n\n[initial]\nv_down_m_s = -20.0\n")
    rec = run_in_process(load_scenario(path))
    assert rec.outcome is RunOutcome.COMPLETED
    assert rec.table.shape[0] == 500


@pytest.mark.parametrize("text", ["192.168.1.10:14550", "10.0.0.1:1", "0.0.0.0:14550", "example.org:14550"])
def test_mirror_outputs_must_be_loopback(text: str) -> None:
    with pytest.raises(ValueError, match="loopback|IPv4"):
        parse_address(text)
    assert parse_address("localhost:14550") == ("127.0.0.1", 14550)
    assert parse_address("127.0.0.2:14550") == ("127.0.0.2", 14550)


def test_sitl_refuses_a_non_loopback_mirror_cleanly(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "sitl", "nominal", "--out", "192.168.1.10:14550", "--timeout", "1"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == RunOutcome.FAILED.exit_code
    assert "192.168.1.10" in r.stderr and "loopback" in r.stderr
    assert "Traceback" not in r.stderr


def test_services_clock_runs_on_when_the_simulator_is_silent(monkeypatch: pytest.MonkeyPatch) -> None:
    """Ground-station streams and watchdogs must not freeze with the simulation clock; nor go backwards."""
    now = [100.0]
    monkeypatch.setattr(ap_process.time, "monotonic", lambda: now[0])
    proc = ap_process.AutopilotProcess.__new__(ap_process.AutopilotProcess)
    proc._last_state = VehicleState(5_000_000, *([0.0] * 12))
    proc._last_state_wall = 100.0
    proc._svc_offset_s = 0.0
    proc._frozen_s = 0.0
    assert proc._now_s() == pytest.approx(5.0)
    now[0] = 102.1  # two seconds of silence beyond the grace period
    assert proc._now_s() == pytest.approx(7.0)
    # The simulator resumes one step later in its own time: the services' clock keeps its lead.
    proc._note_state(VehicleState(5_002_000, *([0.0] * 12)))
    assert proc._now_s() == pytest.approx(7.002)
    now[0] = 102.15  # states flowing again (within the grace period): simulation time plus the lead
    assert proc._now_s() == pytest.approx(7.002)


def test_realtime_autopilot_answers_only_the_newest_queued_state() -> None:
    """After a stall the socket holds a burst: the newest state is answered, other datagrams kept in order."""
    import socket
    import time

    from mavlink_bridge import codec
    from mavlink_bridge.link import UdpLink

    link = UdpLink(("127.0.0.1", 0), 1, 1)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.bind(("127.0.0.1", 0))
    try:
        proc = ap_process.AutopilotProcess(
            None,  # type: ignore[arg-type]  # the flight is not needed to pick the state
            link,
            codec.CommandCodec(1000.0),
            ap_process.AutopilotConfig(clock="realtime"),
        )
        framer = codec.FastFramer(1, 158)
        states = [framer.state(VehicleState(k * 2000, *([0.0] * 12))) for k in range(4)]
        other = b"junk"
        for data in (states[0], states[1], other, states[2], states[3]):
            sender.sendto(data, link.address)
        time.sleep(0.2)
        first = link.recv_raw()
        assert first is not None
        newest = proc._newest(first)
        assert newest is not None and newest[0] == states[3]
        assert link.stats.stale == 3
        assert [d for d, _ in proc._backlog] == [other]
    finally:
        sender.close()
        link.close()

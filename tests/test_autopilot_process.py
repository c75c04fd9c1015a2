"""The autopilot process's own policies, through its public helpers: the services' clock and the realtime receive."""

from __future__ import annotations

import socket
import time

import pytest

from autopilot.loop import ServicesClock
from dscquad.types import VehicleState
from mavlink_bridge import codec
from mavlink_bridge.autopilot_link import newest_state
from mavlink_bridge.link import UdpLink


def test_services_clock_runs_on_when_the_simulator_is_silent() -> None:
    """Ground-station streams and watchdogs must not freeze with the simulation clock; nor go backwards."""
    now = [100.0]
    clock = ServicesClock(lambda: now[0])
    clock.note_state(5_000_000)
    assert clock.now_s() == pytest.approx(5.0)
    now[0] = 102.1  # two seconds of silence beyond the grace period
    assert clock.now_s() == pytest.approx(7.0)
    # The simulator resumes one step later in its own time: the services' clock keeps its lead.
    clock.note_state(5_002_000)
    assert clock.now_s() == pytest.approx(7.002)
    now[0] = 102.15  # states flowing again (within the grace period): simulation time plus the lead
    assert clock.now_s() == pytest.approx(7.002)


def test_realtime_autopilot_answers_only_the_newest_queued_state() -> None:
    """After a stall the socket holds a burst: the newest state is answered, other datagrams kept in order."""
    link = UdpLink(("127.0.0.1", 0), 1, 1)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.bind(("127.0.0.1", 0))
    try:
        framer = codec.FastFramer(1, 158)
        states = [framer.state(VehicleState(k * 2000, *([0.0] * 12))) for k in range(4)]
        other = b"junk"
        for data in (states[0], states[1], other, states[2], states[3]):
            sender.sendto(data, link.address)
        deadline = time.monotonic() + 5.0
        first = None
        while first is None and time.monotonic() < deadline:
            first = link.recv_raw()
        assert first is not None
        time.sleep(0.2)  # the rest of the burst is queued behind it
        backlog: list[tuple[bytes, tuple[str, int]]] = []
        newest = newest_state(link, first, backlog)
        assert newest is not None and newest[0] == states[3]
        assert link.stats.stale == 3
        assert [d for d, _ in backlog] == [other]
    finally:
        sender.close()
        link.close()

"""The simulator and the autopilot as two processes over UDP MAVLink (issue 3).

Everything runs on 127.0.0.1 on free ports; every process a test starts is
stopped by the ``procs`` fixture, and every wait is bounded.  Timeouts are
generous: in lockstep both processes spin 0.5 ms before they block, so on a
loaded 2-core machine they compete with each other and with the test.  No
test asserts a speed; real-time tests assert only that things happened.

Bad packets from a third party are counted as ``foreign`` (only the locked
peer may feed either side); the ``malformed``/``unexpected``/``stale`` paths
are driven from the peer's own address by in-test fake peers.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dscquad.log_schema import COLUMNS, CONTROL_COLUMNS, ESTIMATE_COLUMNS, TRUTH_COLUMNS, truth_row
from dscquad.types import MotorCommand, RunOutcome, VehicleState
from mavlink_bridge import codec, mavlink, mavutil
from mavlink_bridge.link import (
    AUTOPILOT_COMPID,
    AUTOPILOT_SYSID,
    SIM_COMPID,
    SIM_PORT,
    SIM_SYSID,
    UdpLink,
    default_sitl_port,
)
from missions.build import flight_core, simulator
from missions.runner import run_in_process
from missions.scenario import Scenario, load_scenario
from missions.two_process import free_udp_port, run_two_process

HOST = "127.0.0.1"
N_TRUTH = 1 + len(TRUTH_COLUMNS)  # t + truth columns: the SITL's log
CONTROL_IDX = [0, *range(N_TRUTH, len(COLUMNS))]  # t + control columns: the autopilot's log
POS = [COLUMNS.index(c) for c in ("x", "y", "z")]
#: Bound on any single process wait (s); generous for a slow, noisy machine.
WAIT_S = 60.0


# -- helpers ------------------------------------------------------------------------


def scenario(name: str, duration_s: float | None = None) -> Scenario:
    sc = load_scenario(name)
    if duration_s is not None:
        sc = dataclasses.replace(sc, run=dataclasses.replace(sc.run, duration_s=duration_s))
    return sc


@functools.cache
def in_process(name: str, duration_s: float | None = None, f32: bool = True) -> np.ndarray:
    """The in-process table, with the float32 wire (bit-identical target) or without (float64)."""
    sc = scenario(name, duration_s)
    wire = codec.Float32Wire(sc.nominal.omega_max_rad_s) if f32 else None
    rec = run_in_process(sc, wire=wire)
    assert rec.outcome is RunOutcome.COMPLETED, rec.detail
    return rec.table


def load_log(path: Path) -> dict:
    with np.load(path) as z:
        log = {k: z[k] for k in z.files}
    log["outcome"] = str(log["outcome"])
    log["detail"] = str(log["detail"])
    log["stats"] = {str(k): int(v) for k, v in zip(log.pop("stats_keys"), log["stats"])}
    return log


class Proc:
    """A started ``python -m MODULE`` with its stderr in a file."""

    def __init__(self, popen: subprocess.Popen, err_path: Path, name: str) -> None:
        self.popen, self.err_path, self.name = popen, err_path, name

    @property
    def pid(self) -> int:
        return self.popen.pid

    def wait(self, timeout: float = WAIT_S) -> int:
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} still running after {timeout:g} s; stderr:\n{self.stderr()}")

    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace") if self.err_path.exists() else ""

    def wait_for_text(self, text: str, timeout: float = WAIT_S) -> None:
        """Wait (bounded) until the process has written ``text`` to stderr."""
        end = time.monotonic() + timeout
        while text not in self.stderr():
            if self.popen.poll() is not None:
                pytest.fail(f"{self.name} exited {self.popen.returncode} before printing {text!r}:\n{self.stderr()}")
            if time.monotonic() > end:
                pytest.fail(f"{self.name} did not print {text!r} within {timeout:g} s:\n{self.stderr()}")
            time.sleep(0.01)

    def signal(self, signum: int) -> None:
        if self.popen.poll() is None:
            os.kill(self.popen.pid, signum)


class Procs:
    def __init__(self, cwd: Path) -> None:
        self.cwd = cwd
        self.started: list[Proc] = []

    def start(self, module: str, *args: object) -> Proc:
        name = f"{module}-{len(self.started)}"
        err = self.cwd / f"{name}.stderr"
        with open(err, "wb") as fh:
            popen = subprocess.Popen(
                [sys.executable, "-m", module, *map(str, args)],
                cwd=self.cwd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=fh,
            )
        p = Proc(popen, err, name)
        self.started.append(p)
        return p

    def stop_all(self) -> None:
        for p in self.started:
            if p.popen.poll() is None:
                try:
                    os.kill(p.popen.pid, signal.SIGCONT)  # a SIGSTOPped process cannot act on SIGTERM
                    p.popen.terminate()
                    p.popen.wait(5.0)
                except (subprocess.TimeoutExpired, ProcessLookupError):
                    p.popen.kill()
                    p.popen.wait(5.0)


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.stop_all()


class Listener:
    """A ground station on a free port: collects every datagram in a thread."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind((HOST, 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.address = f"{HOST}:{self.port}"
        self.datagrams: list[bytes] = []
        self.last_time_us = -1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except (TimeoutError, OSError):
                continue
            self._take(data)

    def _take(self, data: bytes) -> None:
        self.datagrams.append(data)
        if codec.frame_msgid(data) == codec.ODOMETRY_ID:
            s = codec.decode_state(data)
            if s is not None:
                self.last_time_us = max(self.last_time_us, s.time_us)

    def wait_sim_time(self, t_s: float, proc: Proc | None = None, timeout: float = WAIT_S) -> int:
        """Wait (bounded) until the mirrored stream has reached simulation time ``t_s``."""
        end = time.monotonic() + timeout
        while self.last_time_us < t_s * 1e6:
            if proc is not None and proc.popen.poll() is not None:
                pytest.fail(f"{proc.name} exited {proc.popen.returncode} early:\n{proc.stderr()}")
            if time.monotonic() > end:
                pytest.fail(f"the stream did not reach t = {t_s} s within {timeout:g} s")
            time.sleep(0.005)
        return self.last_time_us

    def close(self) -> list[bytes]:
        """Every datagram: the thread stops, then what is still queued is read until 0.2 s pass without one (a
        reader thread behind the two children on a loaded machine left the last ones, the POWEROFF among them)."""
        self._stop.set()
        self._thread.join(5.0)
        self.sock.settimeout(0.2)
        while True:
            try:
                data = self.sock.recv(4096)
            except (TimeoutError, OSError):
                break
            self._take(data)
        self.sock.close()
        return self.datagrams


@pytest.fixture
def listener():
    lis = Listener()
    try:
        yield lis
    finally:
        if not lis._stop.is_set():
            lis.close()


def decode_all(datagrams: list[bytes]) -> list[mavlink.MAVLink_message]:
    dec = mavlink.MAVLink(None)
    return [dec.decode(bytearray(d)) for d in datagrams]


def last_step(text: str) -> int:
    m = re.search(r"last step (\d+)", text)
    assert m, text
    return int(m.group(1))


# -- 5. the same answer as in process ----------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", ["nominal", "wind"])
def test_lockstep_run_is_identical_to_the_float32_in_process_run(name, tmp_path, monkeypatch):
    """Full 20 s: bit-identical to in-process with the float32 wire, within 1e-6 m of plain float64."""
    monkeypatch.chdir(tmp_path)  # run_two_process starts its processes in the current folder
    sc = load_scenario(name)
    rec = run_two_process(sc, port=free_udp_port(), timeout_s=20.0, wall_timeout_s=300.0)
    assert rec.outcome is RunOutcome.COMPLETED, rec.detail
    assert rec.table.shape == (sc.steps, len(COLUMNS)) == (10_000, len(COLUMNS))
    f32, f64 = in_process(name), in_process(name, f32=False)
    assert np.array_equal(rec.table, f32)
    assert np.max(np.abs(rec.table[:, POS] - f64[:, POS])) <= 1e-6
    assert not np.array_equal(rec.table, f64)  # the wire does quantise: the comparison above is not vacuous
    link = rec.extra["link"]
    assert link["sitl_received"] >= sc.steps and link["autopilot_received"] >= sc.steps
    for side in ("sitl", "autopilot"):
        assert link[f"{side}_malformed"] == link[f"{side}_unexpected"] == link[f"{side}_foreign"] == 0


def _close(a: object, b: object, where: str, dt: float) -> None:
    """Metrics of the two runs agree: error metrics within 1e-6 m, the rest within 0.1 % (times within dt)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) <= set(b), where
        for k in a:
            _close(a[k], b[k], f"{where}.{k}", dt)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{where}[{i}]", dt)
    elif isinstance(a, float) and isinstance(b, float):
        if "_error_m" in where:
            assert abs(a - b) <= 1e-6, where
        elif where.endswith("_s"):
            assert abs(a - b) <= dt + 1e-9, where
        else:
            assert math.isclose(a, b, rel_tol=1e-3, abs_tol=1e-6), (where, a, b)
    else:
        assert a == b, where


@pytest.mark.slow
def test_cli_two_process_run_writes_the_same_outputs_as_in_process(tmp_path):
    outs = {}
    for mode, extra in (("in-process", ["--in-process"]), ("two-process", [])):
        out = tmp_path / mode
        r = subprocess.run(
            [sys.executable, "-m", "missions.cli", "run", "nominal", "--out", str(out), *extra],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        header = (out / "timeseries.csv").read_text().split("\n", 1)[0].split(",")
        data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
        outs[mode] = header, data, json.loads((out / "metrics.json").read_text())
    (h1, d1, m1), (h2, d2, m2) = outs["in-process"], outs["two-process"]
    assert h1 == h2 == list(COLUMNS)
    assert d1.shape == d2.shape == (10_000, len(COLUMNS))
    assert np.array_equal(d1[:, 0], d2[:, 0])
    assert np.max(np.abs(d1[:, POS] - d2[:, POS])) <= 1e-6
    for i, col in enumerate(COLUMNS):  # every other column: float32 wire vs float64, a tiny fraction of its scale
        assert np.max(np.abs(d1[:, i] - d2[:, i])) <= 1e-6 + 1e-3 * np.max(np.abs(d1[:, i])), col
    assert m1["outcome"] == m2["outcome"] == "completed"
    _close(m1, m2, "metrics", 0.002)  # the two-process run adds its link statistics ("link", "mode")


# -- 7. bad packets ------------------------------------------------------------------------

GARBAGE_STATE = VehicleState(0, 5.0, 5.0, -5.0, 0.5, 0.5, 0.5, 9.0, 9.0, 9.0, 3.0, 3.0, 3.0)


def garbage_command(time_us: int) -> MotorCommand:
    return MotorCommand(time_us, 838.0, 0.0, 838.0, 0.0)  # would flip the vehicle if it were applied


def odometry_with_frame(frame_id: int) -> bytes:
    msg = codec.state_message(GARBAGE_STATE._replace(time_us=2_000))
    msg.frame_id = msg.child_frame_id = frame_id
    frame: bytes = msg.pack(mavlink.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID))
    return frame


def heartbeat(status: int, outcome: RunOutcome = RunOutcome.COMPLETED) -> bytes:
    hb = codec.heartbeat(status)
    hb.custom_mode = outcome.wire_code
    frame: bytes = hb.pack(mavlink.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID))
    return frame


def junk_frames(full_scale: float) -> dict[str, bytes]:
    """Datagrams that must be counted and dropped wherever they come from (none can lock a peer)."""
    rng = random.Random(7)
    mav = mavlink.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
    odo = codec.FastFramer(SIM_SYSID, SIM_COMPID).state(GARBAGE_STATE._replace(time_us=2_000))
    hil = codec.FastFramer(AUTOPILOT_SYSID, AUTOPILOT_COMPID).command(garbage_command(2_000), full_scale)
    return {
        "random bytes": bytes(rng.randrange(256) for _ in range(60)),
        "empty": b"",
        "one byte": b"\xfd",
        "truncated odometry": odo[:-7],
        "truncated command": hil[:-3],
        "wrong CRC odometry": odo[:-1] + bytes([odo[-1] ^ 0xFF]),
        "wrong CRC command": hil[:-2] + bytes([hil[-2] ^ 0x55]) + hil[-1:],
        "wrong length byte": odo[:1] + bytes([odo[1] - 4]) + odo[2:],
        "MAVLink 1 heartbeat": codec.heartbeat(mavlink.MAV_STATE_ACTIVE).pack(mav, force_mavlink1=True),
        "ATTITUDE": mavlink.MAVLink_attitude_message(2, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav),
        "ODOMETRY in the body frame": odometry_with_frame(mavlink.MAV_FRAME_BODY_FRD),
        "HEARTBEAT active": heartbeat(mavlink.MAV_STATE_ACTIVE),
    }


def two_free_ports() -> tuple[int, int]:
    a = free_udp_port()
    b = free_udp_port()
    while b == a:
        b = free_udp_port()
    return a, b


@pytest.mark.slow
def test_bad_packets_sent_during_a_run_change_nothing(listener, tmp_path, monkeypatch):
    """A third party floods both processes during a lockstep run; the trajectory is bit-identical.

    Malformed, truncated, wrong-CRC and wrong-length datagrams, MAVLink 1, wrong message ids (ATTITUDE),
    a wrong-frame ODOMETRY; once the run is going also valid states and commands of the very step being
    waited on, stale and out-of-order ones, and "I am stopping" heartbeats.
    """
    monkeypatch.chdir(tmp_path)
    sc = scenario("nominal", 4.0)
    fs = sc.nominal.omega_max_rad_s
    ap_port, sitl_port = two_free_ports()
    junk = list(junk_frames(fs).values())
    stop = threading.Event()
    sent = {"junk": 0, "timed": 0}
    ap_framer, sitl_framer = codec.FastFramer(SIM_SYSID, SIM_COMPID), codec.FastFramer(1, 1)

    def flood() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:

            def send(data: bytes, port: int) -> None:
                try:
                    sock.sendto(data, (HOST, port))
                except OSError:  # the port is not bound yet (ICMP refused): UDP, carry on
                    pass

            tick = 0
            while not stop.is_set():
                t = listener.last_time_us
                # Both ports get junk from the start: junk neither stalls the start-up re-send nor the run.
                ports = (ap_port, sitl_port)
                for data in junk[tick % 4 :: 4]:  # a quarter of the kinds each tick, all of them every 4 ticks
                    for port in ports:
                        send(data, port)
                        sent["junk"] += 1
                tick += 1
                if t > 0:
                    for tt in (t, t + 2_000, t - 2_000, 0):  # the step being waited on, next, stale, first
                        send(ap_framer.state(GARBAGE_STATE._replace(time_us=max(tt, 0))), ap_port)
                        send(sitl_framer.command(garbage_command(max(tt, 0)), fs), sitl_port)
                    send(heartbeat(mavlink.MAV_STATE_POWEROFF), ap_port)
                    send(heartbeat(mavlink.MAV_STATE_POWEROFF, RunOutcome.INTERRUPTED), sitl_port)
                    sent["timed"] += 10
                time.sleep(0.01)

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    try:
        rec = run_two_process(
            sc,
            port=ap_port,
            timeout_s=20.0,
            wall_timeout_s=240.0,
            sitl_port=sitl_port,
            extra_sitl_args=["--out", listener.address],
        )
    finally:
        stop.set()
        thread.join(10.0)
    assert rec.outcome is RunOutcome.COMPLETED, rec.detail
    assert sent["timed"] > 0
    assert np.array_equal(rec.table, in_process("nominal", 4.0))
    link = rec.extra["link"]
    # Only the locked peer may feed either side: everything from the third party is counted as foreign.
    assert link["sitl_foreign"] > 0 and link["autopilot_foreign"] > 0
    for side in ("sitl", "autopilot"):
        assert link[f"{side}_malformed"] + link[f"{side}_unexpected"] + link[f"{side}_foreign"] > 0


class FakeAutopilot(threading.Thread):
    """An in-test autopilot on the autopilot port, built from the real FlightCore and the fast codec.

    Each new state is answered first by a command echoing an older time (and, every 10th step, one for a
    future time plus junk from the same address), then by the right command; a re-sent state gets the
    same answer again, as the real autopilot does.
    """

    def __init__(self, sc: Scenario, port: int) -> None:
        super().__init__(daemon=True)
        self.link = UdpLink((HOST, port), AUTOPILOT_SYSID, AUTOPILOT_COMPID)
        self.link.set_wait_timeout(0.1)
        self.flight = flight_core(sc)
        self.fs = sc.nominal.omega_max_rad_s
        self.framer = codec.FastFramer(AUTOPILOT_SYSID, AUTOPILOT_COMPID)
        self.junk = [v for k, v in junk_frames(self.fs).items() if k != "HEARTBEAT active"] + [
            codec.FastFramer(SIM_SYSID, SIM_COMPID).state(GARBAGE_STATE)
        ]
        self.stop = threading.Event()
        self.stale_sent = self.junk_sent = self.steps = 0
        self.goodbye: int | None = None
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # reported by the test
            self.error = exc
        finally:
            self.link.close()

    def _loop(self) -> None:
        last: int | None = None
        reply = b""
        end = time.monotonic() + 2 * WAIT_S
        while not self.stop.is_set() and time.monotonic() < end:
            got = self.link.recv_raw(wait=True)
            if got is None:
                continue
            data, addr = got
            mid = codec.frame_msgid(data)
            if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                msg = self.link.decode(data)
                if msg is not None and msg.system_status == mavlink.MAV_STATE_POWEROFF:
                    self.goodbye = msg.custom_mode
                    return
                continue
            assert mid == codec.ODOMETRY_ID, mid
            state = codec.decode_state(data)
            assert state is not None
            if state.time_us == last:
                self.link.send_bytes(reply, (addr,))  # the simulator re-sent: same answer
                continue
            assert last is None or state.time_us > last
            _, out = self.flight.control(state)
            if last is not None:
                self.link.send_bytes(self.framer.command(garbage_command(last), self.fs), (addr,))
                self.stale_sent += 1
                if self.steps % 10 == 5:
                    self.link.send_bytes(self.framer.command(garbage_command(state.time_us + 2_000), self.fs), (addr,))
                    self.stale_sent += 1
                    self.link.send_bytes(self.junk[self.steps // 10 % len(self.junk)], (addr,))
                    self.junk_sent += 1
            reply = self.framer.command(out.command, self.fs)
            self.link.send_bytes(reply, (addr,))
            last = state.time_us
            self.steps += 1


@pytest.mark.slow
def test_stale_commands_from_the_autopilot_are_counted_and_dropped(procs, tmp_path):
    sc = scenario("nominal", 2.0)
    port = free_udp_port()
    fake = FakeAutopilot(sc, port)
    fake.start()
    try:
        log = tmp_path / "sitl.npz"
        sitl = procs.start("sitl", "nominal", "--port", port, "--duration", 2.0, "--timeout", 20, "--log", log)
        assert sitl.wait() == 0, sitl.stderr()
    finally:
        fake.stop.set()
        fake.join(10.0)
    assert fake.error is None, repr(fake.error)
    assert fake.goodbye == RunOutcome.COMPLETED.wire_code
    assert fake.steps == sc.steps and fake.stale_sent >= sc.steps - 1 and fake.junk_sent > 0
    s = load_log(log)
    assert s["outcome"] == "completed"
    assert np.array_equal(s["truth"], in_process("nominal", 2.0)[:, :N_TRUTH])
    stats = s["stats"]
    assert stats["stale"] >= fake.stale_sent
    assert stats["malformed"] > 0 and stats["unexpected"] > 0
    assert stats["foreign"] == 0


@pytest.mark.slow
def test_bad_packets_from_the_simulator_address_are_counted_and_dropped(procs, tmp_path):
    """An in-test simulator (the real Simulator core) feeds the real autopilot junk, stale and out-of-order
    states from its own address; the autopilot's log equals the in-process run."""
    sc = scenario("nominal", 1.0)
    fs = sc.nominal.omega_max_rad_s
    port = free_udp_port()
    log = tmp_path / "autopilot.npz"
    sim = simulator(sc)
    framer = codec.FastFramer(SIM_SYSID, SIM_COMPID)
    junk = list(junk_frames(fs).values()) + [
        codec.FastFramer(AUTOPILOT_SYSID, AUTOPILOT_COMPID).command(garbage_command(0), fs)
    ]
    rows = []
    with UdpLink((HOST, 0), SIM_SYSID, SIM_COMPID) as link:
        sim_port = link.address[1]  # the simulator's address: pinned, as a launcher pins it
        ap = procs.start("autopilot", "nominal", "--port", port, "--sitl-port", sim_port, "--timeout", 20, "--log", log)
        link.set_wait_timeout(0.2)
        target = (HOST, port)
        for k in range(sc.steps):
            truth = sim.truth
            measured = sim.sensors.measure(truth)
            data = framer.state(measured)
            if k >= 2:
                stale = framer.state(GARBAGE_STATE._replace(time_us=measured.time_us - 4_000))
                link.send_bytes(stale, [target])
                link.send_bytes(junk[k % len(junk)], [target])
            link.send_bytes(data, [target])
            end = time.monotonic() + WAIT_S
            while True:
                got = link.recv_raw(wait=True)
                if got is None:
                    assert time.monotonic() < end, f"no command for step {k}:\n{ap.stderr()}"
                    link.send_bytes(data, [target])  # not up yet (or lost): re-send, as the SITL does
                    continue
                command = (
                    codec.decode_command(got[0], fs)
                    if codec.frame_msgid(got[0]) == codec.HIL_ACTUATOR_CONTROLS_ID
                    else None
                )
                if command is not None and command.time_us == measured.time_us:
                    break
            inputs = sim.advance(command)
            rows.append(truth_row(truth.time_us, truth, inputs))
        for _ in range(3):
            link.send_bytes(heartbeat(mavlink.MAV_STATE_POWEROFF, RunOutcome.COMPLETED), [target])
        assert ap.wait() == 0, ap.stderr()
    a = load_log(log)
    expected = in_process("nominal", 1.0)
    assert np.array_equal(np.array(rows), expected[:, :N_TRUTH])
    assert a["outcome"] == "completed"
    assert np.array_equal(a["control"], expected[:, CONTROL_IDX])
    stats = a["stats"]
    assert stats["stale"] >= sc.steps - 2
    assert stats["malformed"] > 0 and stats["unexpected"] > 0
    assert stats["foreign"] == 0


@pytest.mark.slow
def test_junk_does_not_defeat_the_silent_peer_timeout(procs):
    port = free_udp_port()
    ap = procs.start("autopilot", "nominal", "--port", port, "--connect-timeout", 1)
    ap.wait_for_text("listening on")
    stop = threading.Event()

    def flood() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            end = time.monotonic() + 8.0
            while not stop.is_set() and time.monotonic() < end:
                try:
                    sock.sendto(b"not mavlink", (HOST, port))
                except OSError:
                    pass
                time.sleep(0.01)  # 100 Hz, far below the 0.2 s receive timeout

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    try:
        try:
            rc = ap.popen.wait(7.0)  # no simulator: it must give up after about 1 s, junk (for 8 s) or not
        except subprocess.TimeoutExpired:
            rc = None
    finally:
        stop.set()
        thread.join(10.0)
    assert rc == RunOutcome.PEER_LOST.exit_code, "still waiting for the simulator 7 s into a 1 s connect timeout"


# -- 7. a silent or lost peer (lockstep) ---------------------------------------------------


def test_sitl_without_autopilot_exits_peer_lost_naming_the_peer(procs, tmp_path):
    port = free_udp_port()
    log = tmp_path / "sitl.npz"
    t0 = time.monotonic()
    sitl = procs.start("sitl", "nominal", "--port", port, "--timeout", 1, "--log", log)
    assert sitl.wait(30.0) == RunOutcome.PEER_LOST.exit_code == 3
    assert time.monotonic() - t0 < 30.0
    err = sitl.stderr()
    assert "autopilot" in err and f"{HOST}:{port}" in err and last_step(err) == 0
    s = load_log(log)
    assert s["outcome"] == "peer_lost" and f"{HOST}:{port}" in s["detail"] and "last step 0" in s["detail"]
    assert s["truth"].shape == (0, N_TRUTH)


def test_autopilot_without_simulator_exits_peer_lost_naming_the_port(procs, tmp_path):
    port = free_udp_port()
    log = tmp_path / "autopilot.npz"
    ap = procs.start("autopilot", "nominal", "--port", port, "--connect-timeout", 1, "--log", log)
    assert ap.wait(30.0) == 3
    err = ap.stderr()
    assert "no simulator" in err and f"port {port}" in err and last_step(err) == 0
    a = load_log(log)
    assert a["outcome"] == "peer_lost" and f"port {port}" in a["detail"]


def start_pair(procs: Procs, tmp_path: Path, port: int, sitl_args=(), ap_args=(), clock: str = "lockstep"):
    """The autopilot (once it listens), then the SITL; both log to tmp_path."""
    ap = procs.start(
        "autopilot", "nominal", "--port", port, "--clock", clock, "--log", tmp_path / "autopilot.npz", *ap_args
    )
    ap.wait_for_text("listening on")
    sitl = procs.start("sitl", "nominal", "--port", port, "--clock", clock, "--log", tmp_path / "sitl.npz", *sitl_args)
    return ap, sitl


@pytest.mark.slow
def test_autopilot_killed_mid_run_makes_the_sitl_exit_peer_lost(procs, tmp_path, listener):
    port = free_udp_port()
    ap, sitl = start_pair(
        procs, tmp_path, port, sitl_args=["--speed", 1, "--timeout", 1, "--duration", 20, "--out", listener.address]
    )
    listener.wait_sim_time(0.5, sitl)
    ap.signal(signal.SIGKILL)
    assert ap.wait() == -signal.SIGKILL
    assert sitl.wait() == 3
    err = sitl.stderr()
    assert f"no command from the autopilot at {HOST}:{port}" in err
    n = last_step(err)
    assert n >= 250
    s = load_log(tmp_path / "sitl.npz")
    assert s["outcome"] == "peer_lost" and f"last step {n}" in s["detail"]
    assert s["truth"].shape == (n, N_TRUTH)  # every step flown before the loss is in the log
    assert np.array_equal(s["truth"], in_process("nominal")[:n, :N_TRUTH])


# -- 6. SIGINT / SIGTERM -----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("target", ["sitl", "autopilot"])
def test_a_signal_stops_either_process_cleanly_and_the_other_notices(procs, tmp_path, listener, target, signum):
    port = free_udp_port()
    ap, sitl = start_pair(procs, tmp_path, port, sitl_args=["--speed", 1, "--duration", 20, "--out", listener.address])
    listener.wait_sim_time(0.3, sitl)
    stopped, other = (sitl, ap) if target == "sitl" else (ap, sitl)
    stopped.signal(signum)
    assert stopped.wait() == RunOutcome.INTERRUPTED.exit_code == 4, stopped.stderr()
    assert other.wait() == RunOutcome.PEER_LOST.exit_code == 3, other.stderr()
    logs = {"sitl": load_log(tmp_path / "sitl.npz"), "autopilot": load_log(tmp_path / "autopilot.npz")}
    mine, theirs = logs[target], logs["autopilot" if target == "sitl" else "sitl"]
    assert mine["outcome"] == "interrupted" and mine["detail"] == f"stopped by {signal.Signals(signum).name}"
    assert theirs["outcome"] == "peer_lost"
    if target == "sitl":
        assert "simulator stopped: interrupted" in ap.stderr()
    else:
        assert f"autopilot at {HOST}:{port} stopped at step" in sitl.stderr()
    assert logs["sitl"]["truth"].shape[0] >= 150 and logs["autopilot"]["control"].shape[0] >= 150


# -- 6. start-up and ports ---------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("first", ["sitl", "autopilot"])
def test_either_process_may_start_first(procs, tmp_path, first):
    port = free_udp_port()
    args = {
        "sitl": ("sitl", "nominal", "--port", port, "--duration", 1.0, "--timeout", 30, "--log", tmp_path / "s.npz"),
        "autopilot": ("autopilot", "nominal", "--port", port, "--log", tmp_path / "a.npz"),
    }
    second = "autopilot" if first == "sitl" else "sitl"
    p1 = procs.start(*args[first])
    p1.wait_for_text(f"{HOST}:{port}")  # it is up (bound and sending or listening)
    time.sleep(1.0)
    p2 = procs.start(*args[second])
    for p in (p1, p2):
        assert p.wait() == 0, p.stderr()
    expected = in_process("nominal", 1.0)
    assert np.array_equal(load_log(tmp_path / "s.npz")["truth"], expected[:, :N_TRUTH])
    assert np.array_equal(load_log(tmp_path / "a.npz")["control"], expected[:, CONTROL_IDX])


def _port_is_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((HOST, port))
        except OSError:
            return False
    return True


@pytest.mark.slow
def test_instance_offsets_the_simulator_port(procs, tmp_path):
    # an instance whose 4560 + n and 4660 + n (the simulator's default own port) are free now
    n = next(k for k in range(5, 100) if _port_is_free(SIM_PORT + k) and _port_is_free(default_sitl_port(SIM_PORT + k)))
    ap = procs.start("autopilot", "nominal", "--instance", n)
    ap.wait_for_text("listening on")
    sitl = procs.start("sitl", "nominal", "--instance", n, "--duration", 0.5, "--log", tmp_path / "s.npz")
    assert sitl.wait() == 0, sitl.stderr()
    assert ap.wait() == 0, ap.stderr()
    assert f"listening on {HOST}:{SIM_PORT + n}" in ap.stderr()
    assert f"autopilot at {HOST}:{SIM_PORT + n}" in sitl.stderr()
    assert load_log(tmp_path / "s.npz")["truth"].shape == (250, N_TRUTH)


def test_bad_arguments_fail_cleanly(procs, tmp_path):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind((HOST, 0))
    try:
        port = taken.getsockname()[1]
        cases = [
            (("sitl", "nominal", "--out", "nowhere"), "expected HOST:PORT"),
            (("sitl", "nominal", "--out", f"{HOST}:70000"), "out of range"),
            (("sitl", "no-such-scenario"), "no-such-scenario"),
            (("autopilot", "nominal", "--port", port), f"cannot bind UDP {HOST}:{port}"),
            (("sitl", "nominal", "--bind-port", port), f"cannot bind UDP {HOST}:{port}"),
        ]
        started = [(procs.start(*args), text) for args, text in cases]
        for p, text in started:
            assert p.wait() == RunOutcome.FAILED.exit_code == 2, p.stderr()
            assert text in p.stderr()
    finally:
        taken.close()


# -- 1. the telemetry stream: --out mirrors and the tlog ----------------------------------------


@pytest.mark.slow
def test_out_mirrors_the_stream_to_ground_stations(procs, tmp_path, listener):
    second = Listener()
    try:
        port = free_udp_port()
        ap, sitl = start_pair(
            procs, tmp_path, port, sitl_args=["--duration", 1.0, "--out", listener.address, "--out", second.address]
        )
        assert sitl.wait() == 0 and ap.wait() == 0, sitl.stderr() + ap.stderr()
    finally:
        other = second.close()
    steps = 500
    for datagrams in (listener.close(), other):
        msgs = decode_all(datagrams)  # pymavlink reads every datagram
        by_type: dict[str, list] = {}
        for m in msgs:
            by_type.setdefault(m.get_type(), []).append(m)
        assert {"ODOMETRY", "ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT"} <= set(by_type)
        odo = by_type["ODOMETRY"]
        assert 0.9 * steps <= len(odo) <= steps  # one per step (UDP may drop a few)
        times = [m.time_usec for m in odo]
        assert times == sorted(set(times)) and all(t % 2_000 == 0 for t in times) and times[-1] <= 998_000
        assert 0.9 * steps <= len(by_type["ATTITUDE"]) <= steps
        assert 0.9 * steps <= len(by_type["LOCAL_POSITION_NED"]) <= steps
        assert any(h.system_status == mavlink.MAV_STATE_POWEROFF for h in by_type["HEARTBEAT"])
        # ATTITUDE says what ODOMETRY says.
        odo_at = {m.time_usec // 1000: codec.state_from_message(m) for m in odo}
        for a in by_type["ATTITUDE"][::50]:
            s = odo_at.get(a.time_boot_ms)
            if s is not None:
                assert (a.roll, a.pitch, a.yaw) == pytest.approx((s.roll_rad, s.pitch_rad, s.yaw_rad), abs=1e-6)
    # Mirroring does not change the run.
    assert np.array_equal(load_log(tmp_path / "sitl.npz")["truth"], in_process("nominal", 1.0)[:, :N_TRUTH])


@pytest.mark.slow
def test_tlog_is_readable_by_pymavlink_with_one_odometry_per_step(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sc = scenario("nominal", 1.0)
    tlog = tmp_path / "run.tlog"
    rec = run_two_process(sc, port=free_udp_port(), timeout_s=20.0, wall_timeout_s=120.0, tlog_path=tlog)
    assert rec.outcome is RunOutcome.COMPLETED, rec.detail
    mlog = mavutil.mavlink_connection(str(tlog))
    try:
        msgs = []
        while (m := mlog.recv_match(blocking=False)) is not None:
            msgs.append(m)
    finally:
        mlog.close()
    odo = [m for m in msgs if m.get_type() == "ODOMETRY"]
    hil = [m for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert sorted({m.time_usec for m in odo}) == [k * 2_000 for k in range(sc.steps)]
    assert len(odo) >= sc.steps  # plus any re-sends while the autopilot was slow
    assert {m.time_usec for m in hil} == {k * 2_000 for k in range(sc.steps)}
    for m in odo:
        assert m._timestamp == pytest.approx(m.time_usec * 1e-6, abs=1e-6)  # tlog stamps are simulation time
    assert any(m.get_type() == "HEARTBEAT" and m.system_status == mavlink.MAV_STATE_POWEROFF for m in msgs)


# -- 4. real time ----------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("level", ["state", "hil"])
def test_realtime_run_completes(procs, tmp_path, level):
    # At sensor level too: HIL_SENSOR at the wall clock's pace, the estimator in the loop, no lockstep.
    port = free_udp_port()
    lv = ["--sensors", level]
    # --esc-timeout 1: a loaded machine's 100 ms stall of the autopilot must not cut the motors here (that cut
    # has its own test below); the run measures the one-step lag of real time, not the machine's stalls.
    sitl_args = ["--duration", 2.0, "--esc-timeout", 1.0, *lv]
    ap, sitl = start_pair(procs, tmp_path, port, sitl_args=sitl_args, ap_args=lv, clock="realtime")
    assert sitl.wait() == 0, sitl.stderr()
    assert ap.wait() == 0, ap.stderr()
    s, a = load_log(tmp_path / "sitl.npz"), load_log(tmp_path / "autopilot.npz")
    assert s["outcome"] == a["outcome"] == "completed"
    assert s["truth"].shape == (1000, N_TRUTH)
    assert s["stats"]["received"] > 0 and a["control"].shape[0] > 0
    estimated = a["control"].shape[1] == 1 + len(CONTROL_COLUMNS) + len(ESTIMATE_COLUMNS)
    assert estimated == (level == "hil")  # the autopilot flew its estimate at sensor level, the states otherwise
    # One step late, as on hardware: close to the lockstep answer, not equal (loose bound).
    ref = in_process("nominal", 2.0, f32=False)
    assert np.max(np.abs(s["truth"][:, 1:4] - ref[:, 1:4])) < 0.5, s["stats"]


@pytest.mark.slow
def test_esc_timeout_stops_the_motors_when_the_autopilot_freezes(procs, tmp_path, listener):
    port = free_udp_port()
    ap, sitl = start_pair(
        procs,
        tmp_path,
        port,
        sitl_args=["--duration", 4.0, "--esc-timeout", 0.1, "--timeout", 60, "--out", listener.address],
        ap_args=["--timeout", 60],
        clock="realtime",
    )
    t_stop = listener.wait_sim_time(1.0, sitl) * 1e-6
    ap.signal(signal.SIGSTOP)
    try:
        assert sitl.wait() == 0, sitl.stderr()
    finally:
        ap.signal(signal.SIGKILL)
    s = load_log(tmp_path / "sitl.npz")
    assert s["stats"]["esc_timeouts"] >= 1
    t, z, vz = s["truth"][:, 0], s["truth"][:, 3], s["truth"][:, 9]
    k = int(np.searchsorted(t, t_stop))
    assert t[-1] - t[k] > 1.5
    # Motors stopped: the vehicle falls (NED: down and its rate grow).
    assert vz[-1] - vz[k] > 5.0
    assert z[-1] - z[k] > 2.0


@pytest.mark.slow
def test_autopilot_failsafe_when_the_simulator_freezes(procs, tmp_path, listener):
    port = free_udp_port()
    ap, sitl = start_pair(
        procs,
        tmp_path,
        port,
        sitl_args=["--duration", 0, "--timeout", 60, "--out", listener.address],
        ap_args=["--failsafe-timeout", 0.3, "--timeout", 2],
        clock="realtime",
    )
    listener.wait_sim_time(0.5, sitl)
    sitl.signal(signal.SIGSTOP)
    try:
        assert ap.wait() == 3, ap.stderr()
    finally:
        sitl.signal(signal.SIGCONT)
    a = load_log(tmp_path / "autopilot.npz")
    assert a["stats"]["failsafes"] >= 1
    assert a["outcome"] == "peer_lost" and "silent" in a["detail"] and f"port {port}" in a["detail"]
    assert "failsafe" in ap.stderr()
    # Once it runs again, the simulator reads the autopilot's goodbye and stops too.
    assert sitl.wait() == 3, sitl.stderr()
    assert f"autopilot at {HOST}:{port} stopped" in sitl.stderr()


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

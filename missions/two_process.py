"""Run a scenario through the two MAVLink processes and collect it as a RunRecord.

Starts ``python -m autopilot`` and ``python -m sitl`` on free loopback ports (bound here, inherited)
in lockstep, at the scenario's sensor level (``--sensors``, passed to both),
waits for both (bounded), joins their logs on ``t`` and returns
the same :class:`missions.runner.RunRecord` as an in-process run.  Every
process it starts is stopped before it returns, whatever happens (an
exception, :class:`dscquad.runtime.Interrupted`, or, on Linux, even a SIGKILL
of this process: the children then get SIGTERM).  The children's output goes
to files in the run's temporary folder, never to pipes that nobody reads
while the run lasts (a child blocked on a full pipe would stall the run).
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from dscquad.log_schema import BATTERY_COLUMNS, CONTROL_COLUMNS, ESTIMATE_COLUMNS, TRUTH_COLUMNS, table_columns
from dscquad.runtime import die_with_parent, run_folder
from dscquad.step_timer import LOCKSTEP_WALL_MARGIN_S
from dscquad.types import RunOutcome
from mavlink_bridge.link import bound_udp_socket
from missions.record import RunRecord
from missions.scenario import Scenario


class TwoProcessError(RuntimeError):
    """The processes could not be started or did not leave usable logs."""


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on ``host`` that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _tail(path: Path, limit: int = 2000) -> str:
    """The end of a child's output file (what it said last)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, 2)
            fh.seek(max(fh.tell() - limit, 0))
            return fh.read().decode(errors="replace")
    except OSError:
        return ""


def _wait_sitl(sitl: subprocess.Popen[bytes], ap: subprocess.Popen[bytes], budget_s: float) -> None:
    """Until the SITL ends (TimeoutExpired after ``budget_s``); sooner if the autopilot fails first.

    An autopilot that exits with an error before the SITL is done (it could not bind its port...) will
    never answer: the SITL is stopped at once instead of waiting out its peer timeout.
    """
    deadline = time.monotonic() + budget_s
    while True:
        try:
            sitl.wait(timeout=min(0.2, max(deadline - time.monotonic(), 0.0)))
            return
        except subprocess.TimeoutExpired:
            if time.monotonic() >= deadline:
                raise
        code = ap.poll()
        if code is not None and code != 0:
            try:
                sitl.wait(timeout=1.0)  # it said goodbye if it ran at all: the SITL ends by itself, with why
            except subprocess.TimeoutExpired:
                _stop(sitl)
            return


def _stop(proc: subprocess.Popen[bytes], grace_s: float = 3.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(grace_s)


def join_logs(truth: np.ndarray, control: np.ndarray, n_control: int = len(CONTROL_COLUMNS)) -> np.ndarray:
    """Join truth rows with the control row for the same t (or the latest before it).

    ``n_control``: the control log's columns after t (more at sensor level: the estimate).
    """
    n_c = 1 + n_control
    if truth.shape[0] == 0:
        return np.zeros((0, 1 + len(TRUTH_COLUMNS) + n_control))
    if control.shape[0] == 0:
        ctrl = np.full((truth.shape[0], n_c - 1), np.nan)
    else:
        idx = np.searchsorted(control[:, 0], truth[:, 0] + 1e-9, side="right") - 1
        ctrl = np.where((idx >= 0)[:, None], control[np.clip(idx, 0, None), 1:], np.nan)
    return np.hstack([truth, ctrl])


def _commands(
    scenario: Scenario, port: int, sitl_port: int, timeout_s: float, tmp: Path, tlog_path: Path | None
) -> tuple[list[str], list[str]]:
    """The autopilot's and the simulator's command lines (without the inherited sockets and the extras)."""
    common = [scenario.source, "--port", str(port), "--timeout", str(timeout_s), "--sensors", scenario.level]
    common += ["--duration", repr(scenario.run.duration_s)]
    ap_cmd = [sys.executable, "-m", "autopilot", scenario.source, "--port", str(port)]
    ap_cmd += ["--timeout", str(timeout_s), "--connect-timeout", str(max(timeout_s, 30.0))]
    ap_cmd += ["--log", str(tmp / "autopilot.npz"), "--sensors", scenario.level]
    ap_cmd += ["--controller", scenario.controller.kind]  # the file's own, or a --controller override
    ap_cmd += ["--sitl-port", str(sitl_port)]
    sitl_cmd = [sys.executable, "-m", "sitl", *common, "--bind-port", str(sitl_port), "--log", str(tmp / "sitl.npz")]
    if tlog_path is not None:
        sitl_cmd += ["--tlog", str(tlog_path)]
    return ap_cmd, sitl_cmd


def _popen(cmd: list[str], out: BinaryIO, sock: socket.socket | None, preexec: Any) -> subprocess.Popen[bytes]:
    """Start one child, its output to ``out``, inheriting ``sock`` (closed here once the child holds its copy)."""
    try:
        return subprocess.Popen(
            cmd + (["--bind-fd", str(sock.fileno())] if sock is not None else []),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=out,
            preexec_fn=preexec,
            pass_fds=(sock.fileno(),) if sock is not None else (),
        )
    finally:
        if sock is not None:
            sock.close()  # the child holds its own copy


def _start(
    ap_cmd: list[str], sitl_cmd: list[str], socks: tuple[socket.socket | None, socket.socket | None], tmp: Path
) -> tuple[subprocess.Popen[bytes], subprocess.Popen[bytes]]:
    """Start the autopilot, then the simulator; the autopilot is stopped if the simulator cannot start."""
    ap_sock, sitl_sock = socks
    preexec = die_with_parent()
    with open(tmp / "autopilot.stderr", "wb") as ap_fh, open(tmp / "sitl.stderr", "wb") as sitl_fh:
        try:
            ap = _popen(ap_cmd, ap_fh, ap_sock, preexec)
        except BaseException:
            if sitl_sock is not None:
                sitl_sock.close()
            raise
        try:
            sitl = _popen(sitl_cmd, sitl_fh, sitl_sock, preexec)
        except BaseException:
            _stop(ap)
            raise
    return ap, sitl


def _outcome(
    s: Any, a: Any | None, ap: subprocess.Popen[bytes], tmp: Path, stats: dict[str, int]
) -> tuple[RunOutcome, str]:
    """The run's outcome from the simulator's log ``s`` and the autopilot's ``a`` (None: it left none)."""
    outcome = RunOutcome(str(s["outcome"]))
    detail = str(s["detail"])
    if a is not None:
        stats.update({f"autopilot_{k}": int(v) for k, v in zip(a["stats_keys"], a["stats"])})
        ap_outcome = str(a["outcome"])
        if outcome is RunOutcome.COMPLETED and ap_outcome != RunOutcome.COMPLETED.value:
            outcome, detail = RunOutcome(ap_outcome), f"autopilot: {a['detail']}"
        elif outcome is RunOutcome.PEER_LOST and ap_outcome == RunOutcome.FAILED.value:
            # The autopilot stopped the run (its controller failed) and the simulator only saw it go.
            outcome, detail = RunOutcome.FAILED, f"autopilot: {a['detail']}"
    elif outcome is RunOutcome.COMPLETED or ap.returncode not in (0, None, -signal.SIGTERM):
        # No log: it never ran (a bad option, a port taken...): what it said is the reason, not the SITL's.
        said = _tail(tmp / "autopilot.stderr", 300).strip().splitlines()
        outcome = RunOutcome.FAILED
        detail = f"autopilot exited {ap.returncode} without a log: {said[-1] if said else ''}"
    return outcome, detail


def _collect(scenario: Scenario, tmp: Path, sitl: subprocess.Popen[bytes], ap: subprocess.Popen[bytes]) -> RunRecord:
    """The two logs joined on ``t``, with the run's outcome and both processes' link counters."""
    hil = scenario.sensors.hil
    columns = table_columns(hil, scenario.battery.enabled)
    n_control = len(CONTROL_COLUMNS) + (len(ESTIMATE_COLUMNS) if hil else 0)
    sitl_log, ap_log = tmp / "sitl.npz", tmp / "autopilot.npz"
    if not sitl_log.exists():
        msg = _tail(tmp / "sitl.stderr").strip().splitlines()
        raise TwoProcessError(f"sitl exited {sitl.returncode} without a log: {msg[-1] if msg else ''}")
    s = np.load(sitl_log)
    truth = s["truth"]
    a = np.load(ap_log) if ap_log.exists() else None
    control = a["control"] if a is not None else np.zeros((0, 1 + n_control))
    stats = {f"sitl_{k}": int(v) for k, v in zip(s["stats_keys"], s["stats"])}
    outcome, detail = _outcome(s, a, ap, tmp, stats)
    n_truth = 1 + len(TRUTH_COLUMNS)  # then the pack's, with a [battery]: they go last in the table
    n_pack = len(BATTERY_COLUMNS) if scenario.battery.enabled else 0
    if truth.shape[1] != n_truth + n_pack:
        raise TwoProcessError(f"sitl's truth log has {truth.shape[1]} columns, expected {n_truth + n_pack}")
    table = np.hstack([join_logs(truth[:, :n_truth], control, n_control), truth[:, n_truth:]])
    extra: dict[str, object] = {"link": stats, "mode": "two-process lockstep"}
    if hil:
        extra.update(sensors="hil", position_source=scenario.sensors.suite.position_source.value)
    return RunRecord(scenario, table, outcome, detail, extra=extra, columns=columns)


def run_two_process(
    scenario: Scenario,
    *,
    instance: int = 0,
    timeout_s: float = 10.0,
    tlog_path: Path | None = None,
    port: int | None = None,
    wall_timeout_s: float | None = None,
    extra_sitl_args: list[str] | None = None,
    extra_autopilot_args: list[str] | None = None,
    sitl_port: int | None = None,
) -> RunRecord:
    """Fly ``scenario`` through SITL + autopilot in lockstep.

    ``port`` (the autopilot's) defaults to a free loopback port (``instance`` is
    then unused); ``sitl_port`` (the simulator's, the only one the autopilot
    accepts states from) to another free one.  Each defaulted port is bound
    here and its socket handed to the child (``--bind-fd``), so no other process
    can take it before the child runs.  ``wall_timeout_s`` bounds the whole
    run (default: generous for the duration).
    """
    if not scenario.source:
        raise TwoProcessError(f"scenario {scenario.name!r} has no source file to hand to the processes")
    # Both sockets are bound here and inherited: no other process can take either port in between.
    ap_sock = bound_udp_socket() if port is None else None
    if ap_sock is not None:
        port = int(ap_sock.getsockname()[1])
    sitl_sock = bound_udp_socket() if sitl_port is None else None
    if sitl_sock is not None:
        sitl_port = int(sitl_sock.getsockname()[1])
    assert port is not None and sitl_port is not None
    budget = wall_timeout_s if wall_timeout_s is not None else LOCKSTEP_WALL_MARGIN_S + 2.0 * scenario.run.duration_s
    with run_folder() as tmp:
        ap_cmd, sitl_cmd = _commands(scenario, port, sitl_port, timeout_s, tmp, tlog_path)
        ap_cmd += extra_autopilot_args or []
        sitl_cmd += extra_sitl_args or []
        ap, sitl = _start(ap_cmd, sitl_cmd, (ap_sock, sitl_sock), tmp)
        try:
            try:
                _wait_sitl(sitl, ap, budget)
                ap.wait(timeout=timeout_s + 5.0)
            except subprocess.TimeoutExpired:
                _stop(sitl)
                _stop(ap)
                columns = table_columns(scenario.sensors.hil, scenario.battery.enabled)
                return RunRecord(
                    scenario,
                    np.zeros((0, len(columns))),
                    RunOutcome.FAILED,
                    f"two-process run exceeded {budget:g} s and was stopped",
                    columns=columns,
                )
        finally:
            _stop(sitl)
            _stop(ap)
        return _collect(scenario, tmp, sitl, ap)

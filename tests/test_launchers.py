"""The launchers (`dscquad run`, `dscquad replay`, `dscquad fly`) and their children: no deadlock, no orphans,
no leftovers, no tracebacks, a defined state when a child dies (docs/reliability.md, "Processes").

Children are found by the unique scenario path (or instance) on their command line, in /proc: the tests
never depend on process names that another test could share.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from dscquad.types import RunOutcome
from missions.scenario import load_scenario
from missions.two_process import run_two_process

pytestmark = pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs Linux /proc")

NOMINAL = Path(load_scenario("nominal").source).read_text()


def scenario_file(folder: Path, *, name: str = "nominal", description: str = "", duration_s: float = 20.0) -> Path:
    """The nominal scenario with another name, description and duration, in ``folder``."""
    text = NOMINAL.replace('name = "nominal"', f"name = {name!r}")
    text = text.replace("duration_s = 20.0", f"duration_s = {duration_s}")
    text = text.replace('description = "eq. 15 references', f'description = "{description}eq. 15 references')
    path = folder / f"{name[:40]}.toml"
    path.write_text(text)
    return path


def processes_mentioning(marker: str) -> list[int]:
    """Live processes (not zombies: their command line is empty) whose command line contains ``marker``."""
    found = []
    me = os.getpid()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            cmdline = (d / "cmdline").read_bytes()
        except OSError:
            continue
        if marker.encode() in cmdline:
            found.append(int(d.name))
    return found


def wait_until(pred: Callable[[], object], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)


# -- item 5: a child's output never stalls the run ---------------------------------------------------------------


@pytest.mark.slow
def test_two_process_run_is_not_stalled_by_a_child_that_writes_a_lot(tmp_path: Path, monkeypatch) -> None:
    """A 70,000-character scenario name is printed by both children; their stderr must not fill a pipe."""
    monkeypatch.chdir(tmp_path)
    sc = load_scenario(str(scenario_file(tmp_path, name="n" * 70_000, duration_s=0.5)))
    rec = run_two_process(sc, timeout_s=5.0, wall_timeout_s=120.0)
    assert rec.outcome is RunOutcome.COMPLETED, rec.detail
    assert rec.table.shape[0] == 250


# -- item 6: interrupted launchers ---------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT", "timeout"])
@pytest.mark.parametrize("program", ["run", "replay"])
def test_an_interrupted_launcher_leaves_no_processes_no_temp_files_and_no_traceback(
    program: str, how: str, tmp_path: Path
) -> None:
    scenario = scenario_file(tmp_path, name=f"long-{program}-{how}", duration_s=600.0)
    marker = str(scenario)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "missions.cli", program, marker, "--out", str(out)]
    cmd += ["--quiet"] if program == "replay" else []
    if how == "timeout":
        cmd = ["timeout", "20", *cmd]  # past the launcher's start-up and its children's on a loaded machine
    err = tmp_path / "stderr.txt"
    with open(err, "wb") as fh:
        launcher = subprocess.Popen(cmd, cwd=tmp_path, env=dict(os.environ, TMPDIR=str(tmp)), stderr=fh)
    try:
        wait_until(lambda: len(processes_mentioning(marker)) >= 3, 60, "the launcher and its two children")
        if how != "timeout":
            time.sleep(1.0)
            launcher.send_signal(getattr(signal, how))
        rc = launcher.wait(60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    wait_until(lambda: not processes_mentioning(marker), 15, "every child to be gone")
    text = err.read_text(errors="replace")
    assert "Traceback" not in text, text
    assert rc == (124 if how == "timeout" else RunOutcome.INTERRUPTED.exit_code), text
    assert "interrupted" in text.strip().splitlines()[-1], text
    assert list(tmp.iterdir()) == []
    leftovers = [p for p in out.rglob("*")] if out.exists() else []
    assert [p for p in leftovers if p.name.startswith(".")] == []


@pytest.mark.slow
def test_a_killed_launcher_takes_its_children_with_it(tmp_path: Path) -> None:
    scenario = scenario_file(tmp_path, name="killed-launcher", duration_s=600.0)
    marker = str(scenario)
    launcher = subprocess.Popen(
        [sys.executable, "-m", "missions.cli", "run", marker, "--out", str(tmp_path / "out")],
        cwd=tmp_path,
        env=dict(os.environ, TMPDIR=str(tmp_path)),
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_until(lambda: len(processes_mentioning(marker)) >= 3, 60, "the launcher and its two children")
        launcher.kill()
        launcher.wait(30)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    wait_until(lambda: not processes_mentioning(marker), 15, "the orphaned children to stop")
    # SIGKILL ran no clean-up: the folder, named for the dead launcher, is left; the next launcher clears it.
    left = [p.name for p in tmp_path.iterdir() if p.name.startswith(f"dscquad-{launcher.pid}-")]
    assert len(left) == 1 and (tmp_path / left[0]).is_dir()


def test_the_next_launcher_clears_the_folders_of_dead_launchers_and_only_those(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    gone = subprocess.Popen(["true"])
    gone.wait(timeout=10)
    dead = tmp_path / f"dscquad-{gone.pid}-abc123"
    (dead / "sub").mkdir(parents=True)
    (dead / "sub" / "sitl.npz").write_bytes(b"x" * 1000)
    alive = tmp_path / f"dscquad-{os.getpid()}-def456"  # a running launcher's (this one's)
    alive.mkdir()
    others = [tmp_path / "dscquad-fixed-ports.lock", tmp_path / "dscquad-notapid-x", tmp_path / "other-1-x"]
    others[0].touch()
    others[1].mkdir()
    others[2].mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    sc = load_scenario(scenario_file(tmp_path, name="short", duration_s=1.0))
    assert run_two_process(sc).outcome is RunOutcome.COMPLETED
    assert not dead.exists()
    assert alive.is_dir() and all(p.exists() for p in others)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("dscquad-")) == sorted(
        [alive.name, others[0].name, others[1].name]
    )  # and the run's own folder is gone


def test_an_in_process_run_hands_its_rows_on_block_by_block_and_the_csv_is_the_same(tmp_path: Path) -> None:
    from dscquad.runtime import RowLog
    from missions.runner import CsvStream, run_in_process, write_outputs

    sc = load_scenario("nominal")
    blocks: list[np.ndarray] = []
    with CsvStream(tmp_path / "streamed" / "timeseries.csv") as csv:

        def on_block(block: np.ndarray) -> None:
            blocks.append(block)
            csv.write(block)

        record = run_in_process(sc, on_block=on_block)
        write_outputs(record, tmp_path / "streamed", csv=csv)
    assert [len(b) for b in blocks] == [RowLog.BLOCK_ROWS, RowLog.BLOCK_ROWS, sc.steps - 2 * RowLog.BLOCK_ROWS]
    assert np.array_equal(np.concatenate(blocks), record.table)
    write_outputs(record, tmp_path / "whole")
    streamed = (tmp_path / "streamed" / "timeseries.csv").read_bytes()
    assert streamed == (tmp_path / "whole" / "timeseries.csv").read_bytes()
    assert sorted(p.name for p in (tmp_path / "streamed").iterdir()) == ["metrics.json", "timeseries.csv"]


@pytest.mark.slow
def test_a_long_run_streams_its_csv_and_an_interrupt_removes_it(tmp_path: Path) -> None:
    """The CSV grows under a temporary name while the run goes; SIGTERM removes it, nothing half-written stays."""
    scenario = scenario_file(tmp_path, name="long-in-process", duration_s=600.0)
    out = tmp_path / "out"
    err = tmp_path / "stderr.txt"
    with open(err, "wb") as fh:
        run = subprocess.Popen(
            [sys.executable, "-m", "missions.cli", "run", str(scenario), "--in-process", "--out", str(out)],
            cwd=tmp_path,
            stderr=fh,
        )
    try:

        def partial_csv() -> list[Path]:
            return [p for p in out.glob(".timeseries.csv.*") if p.stat().st_size > 1_000_000] if out.exists() else []

        wait_until(partial_csv, 120, "a growing temporary timeseries.csv")
        assert run.poll() is None
        run.send_signal(signal.SIGTERM)
        assert run.wait(60) == RunOutcome.INTERRUPTED.exit_code, err.read_text()
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert list(out.iterdir()) == [], "nothing written, nothing left behind"
    assert "Traceback" not in err.read_text()


# -- crash and restart of dscquad fly ------------------------------------------------------------------------------


def children_of(pid: int) -> list[int]:
    """Live processes whose parent is ``pid`` (from /proc/*/stat)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}") / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _fly(tmp_path: Path, n: int, gcs_port: int, api_port: int, name: str) -> tuple[subprocess.Popen[bytes], Path]:
    err = tmp_path / f"{name}.stderr"
    with open(err, "wb") as fh:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "missions.fly",
                "--instance",
                str(n),
                "--gcs-port",
                str(gcs_port),
                "--api-port",
                str(api_port - n),
            ],  # fmt: skip
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=fh,
        )
    return proc, err


@pytest.mark.slow
@pytest.mark.parametrize("victim", ["simulator", "autopilot"])
def test_killing_either_process_of_fly_leaves_a_defined_state_and_the_same_ports_work_again(
    victim: str, tmp_path: Path
) -> None:
    from vehicle_helpers import Gcs, free_instance, free_udp_port

    from mavlink_bridge import mavlink as M

    n, gcs_port, api_port = free_instance(), free_udp_port(), free_udp_port()
    fly, err = _fly(tmp_path, n, gcs_port, api_port, "fly-1")
    gcs = Gcs(gcs_port)
    try:
        gcs.wait("HEARTBEAT", 60)
        gcs.wait("SYS_STATUS", 10, lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        kids = {pid: (Path(f"/proc/{pid}/cmdline").read_bytes()) for pid in children_of(fly.pid)}
        assert len(kids) == 2, kids
        target = next(
            pid for pid, cmd in kids.items() if (b"-m\0sitl" if victim == "simulator" else b"-m\0autopilot") in cmd
        )
        if victim == "simulator":
            # The launcher stops the survivor SURVIVOR_GRACE_S (2 s) after the death: a slow autopilot must say
            # "telemetry lost" well within that, so its loss time goes from 0.5 s to 0.1 s first.
            gcs.mav.param_set_send(n + 1, 1, b"DSC_TEL_LOSS_T", 0.1, M.MAV_PARAM_TYPE_REAL32)  # sysid: instance + 1
            echo = gcs.wait("PARAM_VALUE", 10, lambda m: m.param_id == "DSC_TEL_LOSS_T")
            assert abs(echo.param_value - 0.1) < 1e-6
        os.kill(target, signal.SIGKILL)
        if victim == "simulator":
            # The autopilot says so to the ground station (failsafe), then stops cleanly.
            text = gcs.wait("STATUSTEXT", 10, lambda m: "telemetry lost" in m.text)
            assert text.severity <= M.MAV_SEVERITY_CRITICAL
            gcs.wait("STATUSTEXT", 15, lambda m: "Autopilot stopped" in m.text)
        assert fly.wait(30) == 1
    finally:
        gcs.close()
        if fly.poll() is None:
            fly.kill()
            fly.wait(10)
    text = err.read_text(errors="replace")
    assert f"the {victim} ended by itself (killed by SIGKILL)" in text, text
    other = "autopilot" if victim == "simulator" else "simulator"
    assert f"the {other} then stopped (exit code {RunOutcome.INTERRUPTED.exit_code})" in text, text
    assert "Traceback" not in text, text
    wait_until(
        lambda: not any(Path(f"/proc/{pid}").exists() and children_of(fly.pid) for pid in kids), 10, "no orphans"
    )
    # The same ports, at once.
    again, err2 = _fly(tmp_path, n, gcs_port, api_port, "fly-2")
    gcs = Gcs(gcs_port)
    try:
        gcs.wait("HEARTBEAT", 60)
        again.send_signal(signal.SIGINT)
        assert again.wait(30) == 0, err2.read_text()
    finally:
        gcs.close()
        if again.poll() is None:
            again.kill()
            again.wait(10)

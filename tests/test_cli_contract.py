"""What every program promises at its command line: bad values are one-line usage errors, busy ports are named,
a failed child is a failed exit code (docs/reliability.md, "Exit codes").

Most cases call the programs' ``main`` in this process (argparse's usage errors are ``SystemExit(2)``); the
cases that need a child process start one.  Nothing here binds a fixed port: the "busy" ports are taken by the
test itself on a free instance.
"""

from __future__ import annotations

import contextlib
import importlib
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from vehicle_helpers import free_instance, free_udp_port

from mavlink_bridge.gcs import API_LOCAL_PORT, GCS_LOCAL_PORT
from mavlink_bridge.link import SIM_PORT

ROOT = Path(__file__).resolve().parents[1]

PROGRAMS = {
    "run": "missions.cli",
    "fly": "missions.fly",
    "sitl": "missions.processes.sitl_main",
    "autopilot": "missions.processes.autopilot_main",
    "replay": "missions.replay.cli",
    "sweep": "missions.sweep.cli",
}


def call(program: str, *args: str) -> int:
    """``dscquad PROGRAM ARGS`` in this process; argparse's exit becomes the return code."""
    main = importlib.import_module(PROGRAMS[program]).main
    argv = ["run", *args] if program == "run" else list(args)
    try:
        return int(main(argv) or 0)
    except SystemExit as exc:
        return int(exc.code or 0)


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if "error" in ln]
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    return lines[0]


OUT_OF_RANGE = [
    ("fly", "--instance", "70000"),
    ("fly", "--instance", "-1"),
    ("fly", "--gcs-port", "70000"),
    ("fly", "--api-port", "0"),
    ("autopilot", "nominal", "--connect-timeout", "1", "--port", "70000"),
    ("autopilot", "nominal", "--connect-timeout", "1", "--gcs", "--gcs-port", "70000"),
    ("autopilot", "nominal", "--connect-timeout", "1", "--instance", "70000"),
    ("autopilot", "nominal", "--connect-timeout", "1", "--sitl-port", "70000"),
    ("sitl", "nominal", "--timeout", "1", "--port", "70000"),
    ("sitl", "nominal", "--timeout", "1", "--instance", "70000"),
    ("sitl", "nominal", "--timeout", "1", "--bind-port", "70000"),
    ("run", "nominal", "--out", "x", "--timeout", "1", "--instance", "70000"),
    ("replay", "nominal", "--timeout", "1", "--instance", "70000"),
]


@pytest.mark.parametrize("argv", OUT_OF_RANGE, ids=" ".join)
def test_out_of_range_ports_and_instances_are_usage_errors(argv: tuple[str, ...], capsys) -> None:
    assert call(*argv) == 2
    line = one_line_error(capsys.readouterr().err)
    assert argv[-1] in line


NONSENSE = [
    ("fly", "--duration", "1", "--speed", "0"),
    ("fly", "--duration", "1", "--speed", "-1"),
    ("fly", "--duration", "1", "--speed", "nan"),
    ("fly", "--duration", "-1"),
    ("fly", "--duration", "inf"),
    ("sitl", "nominal", "--timeout", "1", "--speed", "0"),
    ("sitl", "nominal", "--timeout", "-1"),
    ("sitl", "nominal", "--timeout", "1", "--duration", "-1"),
    ("sitl", "nominal", "--timeout", "1", "--esc-timeout", "nan"),
    ("autopilot", "nominal", "--connect-timeout", "1", "--timeout", "-1"),
    ("autopilot", "nominal", "--connect-timeout", "0"),
    ("autopilot", "nominal", "--connect-timeout", "1", "--failsafe-timeout", "nan"),
    ("run", "nominal", "--out", "x", "--timeout", "-1"),
    ("run", "nominal", "--in-process", "--out", ""),
    ("replay", "nominal", "--in-process", "--quiet", "--out", ""),
    ("replay", "nominal", "--in-process", "--quiet", "--timeout", "0"),
]


@pytest.mark.parametrize("argv", NONSENSE, ids=lambda a: " ".join(a) or "''")
def test_nonsense_durations_speeds_and_paths_are_usage_errors(argv: tuple[str, ...], capsys) -> None:
    assert call(*argv) == 2
    one_line_error(capsys.readouterr().err)


@pytest.mark.parametrize("program", ["replay", "sweep"])
def test_an_output_folder_that_is_a_file_is_refused_in_one_line(program: str, tmp_path: Path, capsys) -> None:
    taken = tmp_path / "results"
    taken.write_text("not a folder")
    spec = "nominal" if program == "replay" else "ci-small"
    extra = ["--quiet", "--in-process"] if program == "replay" else ["--no-progress", "--workers", "1"]
    assert call(program, spec, "--out", str(taken), *extra) == 2
    assert str(taken) in one_line_error(capsys.readouterr().err)
    assert taken.read_text() == "not a folder"


@contextlib.contextmanager
def occupied(port: int) -> Iterator[None]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        yield


@pytest.mark.slow
@pytest.mark.parametrize("where", ["simulator", "ground station", "API"])
@pytest.mark.parametrize("how", ["two processes", "in process"])
def test_fly_on_a_busy_port_fails_and_names_the_port(where: str, how: str, tmp_path: Path) -> None:
    """Even with --duration, a child that could not start is a failed run, and the message says which port."""
    n = free_instance()
    port = {"simulator": SIM_PORT, "ground station": GCS_LOCAL_PORT, "API": API_LOCAL_PORT}[where] + n
    if where == "simulator" and how == "in process":
        pytest.skip("the in-process vehicle has no simulator port")
    extra = ["--in-process"] if how == "in process" else []
    cmd = [sys.executable, "-m", "missions.fly", "--instance", str(n), "--gcs-port", str(free_udp_port())]
    cmd += ["--api-port", str(free_udp_port() - n), "--duration", "30", *extra]  # fly ends early when a child fails
    with occupied(port):
        r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0, r.stdout + r.stderr
    assert f"127.0.0.1:{port}" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("program", ["run", "sitl", "autopilot", "fly"])
def test_a_deeply_nested_scenario_is_refused_in_one_line_naming_the_file(
    program: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """500 nested arrays (about 1 KB) used to exhaust the recursion limit in the TOML parser: a traceback."""
    deep = tmp_path / "deep.toml"
    deep.write_text('[scenario]\nname = "deep"\nduration_s = 1.0\nx = ' + "[" * 500 + "]" * 500 + "\n")
    extra = {"run": ["--out", str(tmp_path / "out"), "--in-process"], "fly": ["--duration", "1"]}.get(program, [])
    assert call(program, str(deep), *extra) == 2
    assert str(deep) in one_line_error(capsys.readouterr().err)


@pytest.mark.slow
def test_a_run_whose_autopilot_port_is_busy_fails_naming_the_port(tmp_path: Path) -> None:
    n = free_instance()
    port = SIM_PORT + n
    cmd = [sys.executable, "-m", "missions.cli", "run", "nominal", "--instance", str(n), "--out", str(tmp_path / "o")]
    with occupied(port):
        r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0, r.stdout + r.stderr
    assert f"cannot bind UDP 127.0.0.1:{port}" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr, r.stderr

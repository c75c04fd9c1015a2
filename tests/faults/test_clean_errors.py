"""Clean errors where the campaign found tracebacks (docs/reliability.md, "Exit codes"): one line naming what
was wrong, exit 2, nothing half-written."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from mavlink_bridge.gcs import api_port_problem

PROGRAMS = {
    "run": "missions.cli",
    "fly": "missions.fly",
    "sitl": "missions.processes.sitl_main",
    "autopilot": "missions.processes.autopilot_main",
}


def call(program: str, *args: str) -> int:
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


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (("fly", "--api-port", "65500", "--instance", "47"), "65547: not a UDP port"),
        (("fly", "--instance", "40", "--count", "2"), "is instance 0's own API port"),
        (("fly", "--step-budget", "nan"), "--step-budget: nan: expected a finite number >= 0"),
        (("fly", "--step-budget", "-1"), "--step-budget: -1: expected a finite number >= 0"),
        (("autopilot", "nominal", "--step-budget", "nan"), "--step-budget: nan"),
        (("autopilot", "nominal", "--step-budget", "-0.5"), "--step-budget: -0.5"),
        (("autopilot", "nominal", "--log", "/proc/x.npz"), "--log: /proc/x.npz: cannot write in /proc"),
        (("sitl", "nominal", "--log", "/proc/x.npz"), "--log: /proc/x.npz: cannot write in /proc"),
        (("sitl", "nominal", "--tlog", "/proc/x"), "--tlog: /proc/x: cannot write in /proc"),
        (("autopilot", "nominal", "--gcs", "--api-port", "65500", "--instance", "47"), "65547: not a UDP port"),
    ],
)
def test_the_campaigns_tracebacks_are_one_line_errors(
    args: tuple[str, ...], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert call(*args) == 2
    assert says in one_line_error(capsys.readouterr().err)


@pytest.mark.parametrize("program", ["run", "sitl", "autopilot"])
def test_a_sensor_rate_too_low_to_have_a_period_is_refused_naming_it(
    tmp_path: Path, program: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 20: ``[sensors.gps] rate_hz = 5e-324`` was an OverflowError in sensor_suite, in all five commands."""
    path = tmp_path / "slow-gps.toml"
    path.write_text(
        '[scenario]\nname = "slow-gps"\nduration_s = 1.0\n[reference]\nkind = "paper"\n'
        '[sensors]\nlevel = "hil"\n[sensors.gps]\nrate_hz = 5e-324\n'
    )
    args = {"run": (str(path), "--in-process", "--out", str(tmp_path / "o")), "sitl": (str(path), "--timeout", "1"),
            "autopilot": (str(path), "--connect-timeout", "1")}[program]  # fmt: skip
    assert call(program, *args) == 2
    assert "rate_hz = 4.94066e-324: too low" in one_line_error(capsys.readouterr().err)
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_no_instance_sends_its_api_link_to_another_instances_socket() -> None:
    """Issue 20: with the default --api-port, instance i >= 40 sent to 14540 + i, instance i - 40's API socket."""
    assert [i for i in range(100) if api_port_problem(14540, i)] == list(range(40, 100))
    assert all(not api_port_problem(14540, i) for i in range(40))
    assert "instance 7's own API port" in api_port_problem(14540, 47)

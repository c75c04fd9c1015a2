"""The realism ladder (missions/replay/realism.py): its rungs as scenarios, and the report it writes."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from dscquad.tomlfile import dumps, parse_toml
from dscquad.types import SensorLevel
from missions.replay.flights import in_process_transport
from missions.replay.realism import run_ladder
from missions.replay.realism_rungs import LINK_DELAY_STEPS, MOTOR_LAG, RUNGS, rung_documents
from missions.scenario import load_scenario, parse
from sitl.sensor_suite import PositionSource


@pytest.mark.parametrize("base", ["nominal", "noise"])
def test_each_rung_is_a_valid_scenario_that_adds_one_thing_to_the_rung_below(base):
    docs = {r.key: parse(parse_toml(dumps(d), r.key), r.key) for r, d in rung_documents(base)}
    paper = load_scenario(base)
    one, lag, mocap, rtk, gps, delay = (docs[r.key] for r in RUNGS)
    assert (one.reference, one.gains, one.noise, one.level) == (
        paper.reference,
        paper.gains,
        paper.noise,
        SensorLevel.STATE,
    )
    assert one.actuators.ideal and lag.level is SensorLevel.STATE
    assert (lag.actuators.motor_time_constant_up_s, lag.actuators.motor_time_constant_down_s) == (
        MOTOR_LAG.time_constant_up_s, MOTOR_LAG.time_constant_down_s)  # fmt: skip
    assert mocap.level is SensorLevel.HIL and mocap.sensors.suite.position_source is PositionSource.MOCAP
    assert mocap.actuators == lag.actuators and not mocap.noise.enabled
    assert mocap.sensors.noise_free is (not paper.noise.enabled)  # nominal: perfect sensors; noise: real ones
    assert rtk.sensors.suite.position_source is PositionSource.RTK and rtk.estimator.gnss_position_noise_m == 0.01
    assert gps.sensors.suite.position_source is PositionSource.GPS and gps.estimator == type(gps.estimator)()
    assert delay.actuators.link_delay_steps == LINK_DELAY_STEPS and delay.sensors == rtk.sensors
    assert rtk.actuators == lag.actuators and not rtk.actuators.delayed


@pytest.mark.slow  # six 20 s flights and a small sweep per rung
def test_the_ladder_writes_a_report_with_a_row_and_a_finding_per_rung_and_its_sweeps(tmp_path):
    ladder = run_ladder(tmp_path, in_process_transport(), taus=3, bases=("noise",), progress=False)
    assert ladder.complete, ladder.summary()
    folder = tmp_path / "realism"
    md = (folder / "report.md").read_text()
    for r in RUNGS:
        key = f"noise-{r.key}"
        assert f"| {key} |" in md and f"**{key}**" in md
        assert (folder / key / "timeseries.csv").is_file() and (folder / key / "metrics.json").is_file()
        load_scenario(folder / "scenarios" / f"{key}.toml")  # the rung's file loads as it was flown
        with open(folder / "sweeps" / key / "results.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert sorted(float(row["gains.tau_s"]) for row in rows) == pytest.approx([0.001, 0.0316227766, 1.0])
    gps = next(r for r in ladder.results if r.rung.key == "4b-gps")
    assert gps.breaks and "BREAKS the paper's gains" in md  # metres of GPS error: a finding, not a failure
    # The sweep flies the rung it is for: every tau of the GPS rung carries the GPS's error (the state-level
    # rung's best is millimetres), so no tau repairs it.
    assert gps.sweep is not None and gps.sweep.max_xy_m
    assert min(m for m in gps.sweep.max_xy_m if m is not None) > 0.1
    for name in ("realism-tracking", "realism-estimation", "realism-tau"):
        assert (folder / "figures" / f"{name}.png").stat().st_size > 10_000
    assert "data:image/png;base64," in (folder / "report.html").read_text()


def test_realism_refuses_scenario_names_and_a_sensor_level(tmp_path: Path) -> None:
    for extra in (["nominal"], ["--sensors", "hil"]):
        done = subprocess.run([sys.executable, "-m", "missions.cli", "replay", "--realism", "--out", str(tmp_path),
                               *extra], capture_output=True, text=True, timeout=60)  # fmt: skip
        assert done.returncode == 2 and "--realism runs its own scenarios" in done.stderr

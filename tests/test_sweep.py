"""Robustness campaigns (issue 6): spec validation, executors, resume, divergence, report."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dscquad.types import RunOutcome
from missions.judge.criteria import Criterion
from missions.sweep import ResultsError, SweepSpecError, load_spec, loads_spec, read_results, run_sweep
from missions.sweep.cli import main
from missions.sweep.paths import PARAMS, apply
from missions.sweep.report import margin, write_report
from missions.sweep.rows import TABLE_ONLY_COLUMNS
from missions.sweep.spec import Engine
from missions.sweep.store import RESULTS, ResultsTable
from missions.sweep.worker import columns

REPO = Path(__file__).resolve().parent.parent

SMALL = """
[sweep]
name = "test-small"
base = "noise"
seed = 3
samples = 2

[fixed]
scenario.duration_s = 4.0

[[axis]]
param = "plant.mass_scale"
values = [1.0, 1.35]

[[axis]]
param = "gains.tau_s"
values = [0.05, 0.1]

[[axis]]
param = "noise.seed"
dist = "integers"
low = 0
high = 1000
"""


def _spec_file(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _rows(out: Path) -> list[list[str]]:
    with open(out / RESULTS, encoding="utf-8", newline="") as fh:
        return list(csv.reader(fh))


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local")
    result = run_sweep(loads_spec(SMALL, "small"), out, workers=2, progress=False)
    assert result.computed == 8 and result.executor == "local"
    return out


# -- spec -----------------------------------------------------------------------------------------------------------


def test_expansion_is_a_grid_times_seeded_draws() -> None:
    spec = loads_spec(SMALL, "small")
    assert len(spec.runs) == 2 * 2 * 2
    seeds = [dict(t.values)["noise.seed"] for t in spec.runs]
    # The same draws at every grid point (common random numbers) and reproducible.
    assert seeds[0:2] == seeds[2:4] == seeds[6:8]
    again = loads_spec(SMALL, "small")
    assert [t.run_id for t in again.runs] == [t.run_id for t in spec.runs]
    assert [t.values for t in again.runs] == [t.values for t in spec.runs]
    first = spec.runs[0]
    assert first.scenario.steps == 2000 and first.scenario.noise.enabled
    assert dict(spec.runs[5].values)["plant.mass_scale"] == 1.35
    assert spec.runs[5].scenario.plant_uncertainty.mass_scale == 1.35
    # Another seed gives other draws and so other run ids.
    other = loads_spec(SMALL.replace("seed = 3", "seed = 4"), "small")
    assert other.runs[0].run_id != first.run_id


def test_derived_parameters_apply() -> None:
    base = load_spec(REPO / "missions/sweeps/ci-small.toml").base
    sc = apply(base, {"wind.kind": "step", "wind.speed_m_s": 10.0, "wind.direction_deg": 90.0})
    assert sc.wind.north_m_s == pytest.approx(0.0, abs=1e-12) and sc.wind.east_m_s == pytest.approx(10.0)
    sc = apply(base, {"gains.tau_s": 0.2, "gains.xy.lam": 3.0, "noise.scale": 2.0, "initial.offset_m": 1.0})
    assert sc.gains.tau_theta_s == sc.gains.tau_phi_s == 0.2
    assert sc.gains.x.lam == sc.gains.y.lam == 3.0 and sc.gains.z.lam == base.gains.z.lam
    assert sc.noise.north_m == 2.0 * base.noise.north_m
    assert sc.initial.north_m == pytest.approx(1.0) and sc.initial.east_m == pytest.approx(0.0)
    assert "gains.pitch.eta2" in PARAMS and "wind.onset_s" in PARAMS and "initial.offset_m" in PARAMS


@pytest.mark.parametrize(
    ("change", "needles"),
    [
        (('param = "plant.mass_scale"', 'param = "plant.mas_scale"'), ["plant.mas_scale", "expected one of"]),
        (("values = [1.0, 1.35]", "values = [1.0, 20.0]"), ["plant.mass_scale", "values[1]", "expected a number in"]),
        (("values = [1.0, 1.35]", 'values = [1.0, "heavy"]'), ["values[1]", "expected a number", "'heavy'"]),
        (("values = [1.0, 1.35]", "valuez = [1.0, 1.35]"), ["'valuez'", "expected some of"]),
        (('dist = "integers"', 'dist = "gaussian"'), ["dist", "'gaussian'", "expected one of"]),
        (("samples = 2", "samples = 2.5"), ["samples", "expected an integer"]),
        (('base = "noise"', 'base = "no-such-scenario"'), ["base", "no-such-scenario"]),
        (("scenario.duration_s = 4.0", "scenario.duration_s = -4.0"), ["duration_s", "expected a number in"]),
        (("low = 0\n", "low = 2000\n"), ["low < high", "low = 2000"]),
        (("[fixed]", "[fixd]"), ["unknown section [fixd]", "expected some of"]),
        (("seed = 3", 'seed = 3\nengine = "gpu"'), ["[sweep] engine", "'gpu'", "expected one of", "'scalar'"]),
    ],
)
def test_bad_spec_is_refused_naming_the_key(tmp_path: Path, change: tuple[str, str], needles: list[str]) -> None:
    assert change[0] in SMALL
    path = _spec_file(tmp_path, SMALL.replace(change[0], change[1], 1))
    with pytest.raises(SweepSpecError) as err:
        load_spec(path)
    msg = str(err.value)
    assert str(path) in msg
    for needle in needles:
        assert needle in msg, msg


def test_spec_consistency_checks() -> None:
    with pytest.raises(SweepSpecError, match="samples = 3: expected 1 when no"):
        loads_spec('[sweep]\nname="a"\nbase="nominal"\nsamples=3\n[[axis]]\nparam="plant.mass_scale"\nvalues=[1.0]')
    with pytest.raises(SweepSpecError, match="wind kind is 'none'.*expected wind.kind"):
        loads_spec('[sweep]\nname="a"\nbase="nominal"\n[[axis]]\nparam="wind.speed_m_s"\nvalues=[1.0, 2.0]')
    with pytest.raises(SweepSpecError, match="'gains.tau_s' and 'gains.tau_phi_s' set the same thing"):
        loads_spec(
            '[sweep]\nname="a"\nbase="nominal"\n[fixed]\ngains.tau_phi_s=0.1\n'
            '[[axis]]\nparam="gains.tau_s"\nvalues=[0.1, 0.2]'
        )
    with pytest.raises(SweepSpecError, match="cannot vary between runs; set it in \\[fixed\\]"):
        loads_spec('[sweep]\nname="a"\nbase="nominal"\n[[axis]]\nparam="scenario.dt_s"\nvalues=[0.001, 0.002]')
    with pytest.raises(SweepSpecError, match="appears twice"):
        loads_spec('[sweep]\nname="a"\nbase="nominal"\n[[axis]]\nparam="plant.mass_scale"\nvalues=[1.0, 1.0]')


def test_example_specs_load() -> None:
    for path in sorted((REPO / "missions/sweeps").glob("*.toml")):
        spec = load_spec(path)
        assert spec.runs, path


# -- executors ------------------------------------------------------------------------------------------------------


def test_local_and_serial_rows_are_identical(local_run: Path, tmp_path: Path) -> None:
    rows = _rows(local_run)
    assert rows[0] == list(columns(("plant.mass_scale", "gains.tau_s", "noise.seed")))
    assert len(rows) == 9 and [r[1] for r in rows[1:]] == [str(i) for i in range(8)]
    assert {r[rows[0].index("outcome")] for r in rows[1:]} == {"completed"}
    result = run_sweep(loads_spec(SMALL, "small"), tmp_path, workers=1, progress=False)
    assert result.executor == "serial" and result.computed == 8
    assert (tmp_path / RESULTS).read_bytes() == (local_run / RESULTS).read_bytes()


def test_dask_local_cluster_gives_identical_rows(local_run: Path, tmp_path: Path) -> None:
    pytest.importorskip("distributed", reason="Dask is the optional extra: pip install 'dscquad[cluster]'")
    result = run_sweep(loads_spec(SMALL, "small"), tmp_path, workers=2, dask="local", progress=False)
    assert result.executor == "dask" and result.computed == 8
    assert (tmp_path / RESULTS).read_bytes() == (local_run / RESULTS).read_bytes()
    assert _rows(tmp_path) == _rows(local_run)


# -- resume ---------------------------------------------------------------------------------------------------------


def test_resume_of_a_complete_sweep_recomputes_nothing(local_run: Path) -> None:
    before = (local_run / RESULTS).read_bytes()
    result = run_sweep(loads_spec(SMALL, "small"), local_run, workers=2, progress=False)
    assert (result.computed, result.skipped) == (0, 8)
    assert (local_run / RESULTS).read_bytes() == before


def test_torn_last_line_is_cut_and_only_missing_runs_run(local_run: Path, tmp_path: Path) -> None:
    lines = (local_run / RESULTS).read_text(encoding="utf-8").splitlines(keepends=True)
    # As a kill would leave it: 5 runs committed, the 6th half written.
    (tmp_path / RESULTS).write_text("".join(lines[:6]) + lines[6][:40], encoding="utf-8")
    table = ResultsTable(tmp_path, lines[0].strip().split(","))
    assert len(table.done) == 5 and table.torn_bytes == 40
    table.close()
    result = run_sweep(loads_spec(SMALL, "small"), tmp_path, workers=1, progress=False)
    assert (result.computed, result.skipped) == (3, 5)
    assert (tmp_path / RESULTS).read_bytes() == (local_run / RESULTS).read_bytes()


def test_resume_refuses_a_table_from_other_code(local_run: Path, tmp_path: Path) -> None:
    shutil.copytree(local_run, tmp_path, dirs_exist_ok=True)
    manifest = json.loads((tmp_path / "sweep.json").read_text(encoding="utf-8"))
    manifest["code"]["code"] = "0123456789abcdef"
    (tmp_path / "sweep.json").write_text(json.dumps(manifest), encoding="utf-8")
    with pytest.raises(ResultsError, match="other simulation code .*0123456789abcdef"):
        run_sweep(loads_spec(SMALL, "small"), tmp_path, workers=1, progress=False)
    result = run_sweep(loads_spec(SMALL, "small"), tmp_path, workers=1, progress=False, allow_code_change=True)
    assert result.computed == 0


def test_the_scalar_engine_gives_the_rows_of_the_batch_engine(local_run: Path, tmp_path: Path) -> None:
    spec = loads_spec(SMALL.replace("seed = 3", 'seed = 3\nengine = "scalar"'), "small")
    result = run_sweep(spec, tmp_path, workers=2, progress=False)
    assert result.engine is Engine.SCALAR and result.computed == 8
    batch, scalar = read_results(local_run, {}), read_results(tmp_path, {})
    assert [r.run_id for r in batch] == [r.run_id for r in scalar]
    for row_b, row_s in zip(batch, scalar):
        b = row_b.cells()
        for key, value in row_s.cells().items():
            if key in TABLE_ONLY_COLUMNS:  # the judge's effort and limit cycle need the per-step table
                assert b[key] is None
            elif isinstance(value, float):
                assert b[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
            else:
                assert b[key] == value, key
    # One table, one engine: the RMS sums may differ in the last bits between the engines.
    with pytest.raises(ResultsError, match="computed by the batch engine, now scalar"):
        shutil.copytree(local_run, tmp_path / "copy")
        run_sweep(spec, tmp_path / "copy", workers=1, progress=False)


def test_resume_after_kill_recomputes_nothing(tmp_path: Path) -> None:
    many = SMALL.replace("samples = 2", "samples = 12").replace("duration_s = 4.0", "duration_s = 6.0")
    spec_path = _spec_file(tmp_path, many)
    out = tmp_path / "out"
    # Batches of 4 runs (the batch engine commits a batch's rows together), so that the kill lands mid-sweep.
    cmd = [
        sys.executable,
        "-m",
        "missions.sweep",
        str(spec_path),
        "--out",
        str(out),
        "--workers",
        "1",
        "--chunk-size",
        "4",
    ]
    proc = subprocess.Popen([*cmd, "--no-progress", "--no-report"], cwd=REPO, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 120.0
    try:
        while time.monotonic() < deadline:
            if (out / RESULTS).exists() and len(_rows(out)) >= 4:
                break
            if proc.poll() is not None:
                break
            time.sleep(0.01)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    before = (out / RESULTS).read_text(encoding="utf-8").splitlines(keepends=True)
    committed = [ln for ln in before[1:] if ln.endswith("\n")]
    spec = load_spec(spec_path)
    result = run_sweep(spec, out, workers=1, progress=False)
    assert 3 <= len(committed) < len(spec.runs)
    assert result.skipped == len(committed) and result.computed == len(spec.runs) - len(committed)
    after = (out / RESULTS).read_text(encoding="utf-8").splitlines(keepends=True)
    assert len(after) == len(spec.runs) + 1
    assert set(committed) <= set(after)  # the rows from before the kill were kept, not recomputed
    again = run_sweep(spec, out, workers=1, progress=False)
    assert again.computed == 0


# -- outcomes -------------------------------------------------------------------------------------------------------


def test_divergent_runs_are_result_rows(tmp_path: Path) -> None:
    text = """
[sweep]
name = "diverge"
base = "nominal"
trace_hz = 0.0

[fixed]
scenario.duration_s = 4.0
initial.pitch_deg = 60.0

[criteria]
diverged_error_m = 5.0

[[axis]]
param = "plant.mass_scale"
values = [1.0, 10.0]

[[axis]]
param = "initial.omega_y_deg_s"
values = [0.0, 1000.0]
"""
    spec = loads_spec(text, "diverge")
    result = run_sweep(spec, tmp_path, workers=1, progress=False)
    assert result.computed == 4 and result.diverged == 3
    rows = {(r.param("plant.mass_scale"), r.param("initial.omega_y_deg_s")): r for r in read_results(tmp_path, {})}
    ok = rows[(1.0, 0.0)]
    assert ok.outcome is RunOutcome.COMPLETED and ok.metrics.max_xy_m is not None and ok.metrics.max_xy_m < 0.02
    # a 60 deg start saturates the motors on more than the judge's 5 % of steps: completed, not passed
    assert ok.passed is False and ok.failed == (Criterion.SATURATION,), ok.failed
    assert ok["failed"] == "saturation" and ok["outcome"] == "completed"  # the table's cells
    tumble = rows[(1.0, 1000.0)]
    assert tumble.outcome is RunOutcome.DIVERGED and "pitch beyond 89 deg" in tumble.detail
    assert tumble.passed is False and tumble.t_end_s is not None and tumble.t_end_s < 1.0
    heavy = rows[(10.0, 0.0)]
    assert heavy.outcome is RunOutcome.DIVERGED and "beyond [criteria] diverged_error_m = 5 m" in heavy.detail
    assert heavy.metrics.max_z_m is not None and heavy.metrics.max_z_m > 5.0
    stable = margin(spec, read_results(tmp_path, {}), "plant.mass_scale", lambda r: r.completed)
    assert (stable.lo, stable.hi, stable.above) == (1.0, 1.0, 10.0)


# -- report and command line ----------------------------------------------------------------------------------------


def test_report_writes_figures(local_run: Path) -> None:
    report = write_report(loads_spec(SMALL, "small"), local_run)
    text = report.read_text(encoding="utf-8")
    for png in ("errors.png", "map.png", "tau.png", "envelope.png"):
        assert (local_run / png).stat().st_size > 10_000, png
        assert f"]({png})" in text
    assert "## Margins" in text and "Stable (no run diverged)" in text


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = REPO / "missions/sweeps/ci-small.toml"
    assert main([str(spec), "--dry-run"]) == 0
    assert "8 runs" in capsys.readouterr().out
    assert main(["--list-params"]) == 0
    assert "plant.mass_scale" in capsys.readouterr().out
    bad = _spec_file(tmp_path, SMALL.replace("values = [1.0, 1.35]", "values = [1.0, 99.0]"))
    assert main([str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "plant.mass_scale" in err and "expected a number in [0.1, 10]" in err


def test_an_actuator_axis_flies_as_the_scenario_with_that_actuators_table(tmp_path: Path) -> None:
    from missions.scenario import load_scenario
    from missions.sweep.worker import run_one, run_tasks

    spec = loads_spec(
        '[sweep]\nname="act"\nbase="nominal"\n[fixed]\nscenario.duration_s=4.0\nactuators.link_delay_steps=2\n'
        '[[axis]]\nparam="actuators.motor_time_constant_s"\nvalues=[0.0, 0.025]'
    )
    ideal_motors, lagged = spec.runs
    assert lagged.scenario.actuators.motor_time_constant_up_s == lagged.scenario.actuators.motor_time_constant_down_s
    by_hand = tmp_path / "lagged.toml"
    nominal = (REPO / "missions/scenarios/nominal.toml").read_text()
    assert "duration_s = 20.0" in nominal
    by_hand.write_text(
        nominal.replace("duration_s = 20.0", "duration_s = 4.0")
        + "\n[actuators]\nmotor_time_constant_up_s = 0.025\nmotor_time_constant_down_s = 0.025\nlink_delay_steps = 2\n"
    )
    results = run_tasks(spec.runs)
    assert repr(results[1]) == repr(run_one(dataclasses.replace(lagged, scenario=load_scenario(by_hand))))
    assert results[0][0].metrics.max_xy_m != results[1][0].metrics.max_xy_m  # the lag is felt
    with pytest.raises(SweepSpecError, match="actuators.link_delay_steps.*expected an integer in \\[0, 50\\]"):
        loads_spec('[sweep]\nname="a"\nbase="nominal"\n[[axis]]\nparam="actuators.link_delay_steps"\nvalues=[0, 51]')
    with pytest.raises(SweepSpecError, match="set the same thing"):
        loads_spec(
            '[sweep]\nname="a"\nbase="nominal"\n[fixed]\nactuators.motor_time_constant_up_s=0.01\n'
            '[[axis]]\nparam="actuators.motor_time_constant_s"\nvalues=[0.0, 0.02]'
        )


def _hil_base(folder: Path, extra: str = "") -> Path:
    nominal = (REPO / "missions/scenarios/nominal.toml").read_text()
    path = folder / "hil-rtk.toml"
    path.write_text(
        nominal.replace("duration_s = 20.0", "duration_s = 4.0")
        + '\n[sensors]\nlevel = "hil"\nposition_source = "rtk"\n'
        + extra
    )
    return path


def test_a_sensor_axis_flies_as_the_scenario_whose_sensor_table_says_the_same(tmp_path: Path) -> None:
    from missions.scenario import load_scenario
    from missions.sweep.worker import run_one, run_tasks

    _hil_base(tmp_path)
    spec = loads_spec(
        '[sweep]\nname="rtk"\nbase="hil-rtk.toml"\n[fixed]\nestimator.gnss_position_noise_m=0.01\n'
        '[[axis]]\nparam="sensors.rtk.horizontal_error_sd_m"\nvalues=[0.01, 0.3]',
        base_dir=tmp_path,
    )
    precise, rough = spec.runs
    assert rough.scenario.sensors.suite.rtk.horizontal_error_sd_m == 0.3
    assert rough.scenario.estimator.gnss_position_noise_m == 0.01
    (tmp_path / "hand").mkdir()
    by_hand = _hil_base(
        tmp_path / "hand", "[sensors.rtk]\nhorizontal_error_sd_m = 0.3\n[estimator]\ngnss_position_noise_m = 0.01\n"
    )
    results = run_tasks(spec.runs)
    assert repr(results[1]) == repr(run_one(dataclasses.replace(rough, scenario=load_scenario(by_hand))))
    rough_xy, precise_xy = results[1][0].metrics.max_xy_m, results[0][0].metrics.max_xy_m  # a 30 cm RTK error ...
    assert rough_xy is not None and precise_xy is not None and rough_xy > 3 * precise_xy  # ... is flown on


@pytest.mark.parametrize(
    "axis",
    [
        'param="sensors.rtk.horizontal_error_sd_m"\nvalues=[0.01, 0.02]',
        'param="estimator.baro_gate_sd"\nvalues=[3.0, 5.0]',
    ],
)
def test_a_sensor_path_on_a_state_level_base_is_refused(axis: str) -> None:
    with pytest.raises(SweepSpecError, match="used only at sensor level but the base scenario flies at the state"):
        loads_spec(f'[sweep]\nname="a"\nbase="nominal"\n[[axis]]\n{axis}')


@pytest.mark.parametrize(
    ("axis", "says"),
    [
        ('param="sensors.imu.rate_hz"\nvalues=[250.0, 1000.0]', "imu rate_hz = 1000: expected at most the step rate"),
        ('param="sensors.position_source"\nvalues=["gps", "lidar"]', "expected one of \\['gps', 'rtk', 'mocap'\\]"),
        ('param="sensors.gps.latency_s"\nvalues=[0.1, -1.0]', "sensors.gps.latency_s.*expected a number in"),
    ],
)
def test_a_bad_sensor_value_is_refused_naming_it(tmp_path: Path, axis: str, says: str) -> None:
    _hil_base(tmp_path)
    with pytest.raises(SweepSpecError, match=says):
        loads_spec(f'[sweep]\nname="a"\nbase="hil-rtk.toml"\n[[axis]]\n{axis}', base_dir=tmp_path)

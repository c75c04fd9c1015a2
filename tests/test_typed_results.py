"""Typed results (issue 18 §4): a run's metrics and a sweep's rows are frozen dataclasses in memory, and the files
(metrics.json, results.csv) are what they were, written and read through one function each."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dscquad.types import RunOutcome
from missions.judge.criteria import Criterion
from missions.metrics import WINDOW_START_S, compute_metrics, metrics_document
from missions.record import RunRecord
from missions.runner import run_in_process, write_outputs
from missions.scenario import load_scenario
from missions.sweep import ResultsError, loads_spec, read_results
from missions.sweep.paths import apply
from missions.sweep.rows import METRIC_COLUMNS, SweepRow, columns, failed_row
from missions.sweep.store import RESULTS, ResultsTable
from missions.sweep.worker import run_one

#: metrics.json's keys, in the file's order, for a state-level run (the format the replay's files have).
STATE_LEVEL_KEYS = [
    "scenario", "outcome", "detail", "steps", "planned_steps", "dt_s", "window_s", "rms_error_m", "max_error_m",
    "mean_abs_error_m", "max_yaw_error_deg", "settle_time_xy_s", "max_abs_u", "clipped_fraction",
    "clipped_fraction_by_side", "effort_fraction", "oscillation", "dsc_lag_rms_rad", "dsc_smoothing_ratio",
]  # fmt: skip

SPEC = """
[sweep]
name = "typed"
base = "nominal"

[fixed]
scenario.duration_s = 4.0

[[axis]]
param = "wind.kind"
values = ["none", "constant"]

[[axis]]
param = "noise.enabled"
values = [false, true]
"""


@pytest.fixture(scope="module")
def offset_start() -> RunRecord:
    return run_in_process(apply(load_scenario("offset-start"), {"scenario.duration_s": 5.0}))


def test_the_metrics_are_the_means_and_maxima_of_the_table_to_the_bit(offset_start: RunRecord) -> None:
    """The shared formulas (sums over the window, then divided) give np.mean's and np.max's bits."""
    rec = offset_start
    m = compute_metrics(rec)
    assert m.core is not None and m.core.tracking is not None and m.outcome is RunOutcome.COMPLETED
    t = rec.column("t")
    w = t >= WINDOW_START_S - 1e-9
    for axis in ("x", "y", "z"):
        e = rec.column(axis) - rec.column(f"{axis}_d")
        assert getattr(m.core.tracking.rms_error_m, axis) == float(np.sqrt(np.mean(e[w] ** 2)))
        assert getattr(m.core.tracking.mean_abs_error_m, axis) == float(np.mean(np.abs(e[w])))
        assert getattr(m.core.tracking.max_error_m, axis) == float(np.max(np.abs(e[w])))
    clipped = (rec.column("clipped") > 0.5) | (rec.column("alloc_clipped") > 0.5)
    assert m.core.clipped_fraction == float(np.mean(clipped))
    lag = rec.column("theta_d") - rec.column("theta_bar")
    assert m.core.dsc_lag_rms_rad.theta == float(np.sqrt(np.mean(lag**2)))
    assert m.core.settle_time_xy_s is not None and 0.5 < m.core.settle_time_xy_s <= 3.0  # it starts 0.7 m off


def test_metrics_json_is_the_document_of_the_typed_metrics_in_the_files_order(
    offset_start: RunRecord, tmp_path: Path
) -> None:
    written = write_outputs(offset_start, tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text(encoding="utf-8"))
    assert on_disk == written == json.loads(json.dumps(metrics_document(compute_metrics(offset_start))))
    assert list(on_disk) == STATE_LEVEL_KEYS
    assert on_disk["outcome"] == "completed" and list(on_disk["max_abs_u"]) == ["u1", "u2", "u3", "u4"]


def test_a_run_that_logged_no_step_has_only_its_header() -> None:
    rec = run_in_process(apply(load_scenario("nominal"), {"scenario.duration_s": 1.0}))
    empty = RunRecord(rec.scenario, rec.table[:0], RunOutcome.DIVERGED, "at once")
    m = compute_metrics(empty)
    assert m.core is None and m.table is None
    assert list(metrics_document(m)) == STATE_LEVEL_KEYS[:7]


def test_a_sweep_row_reads_back_from_the_table_as_it_was_written(tmp_path: Path) -> None:
    spec = loads_spec(SPEC, "typed")
    rows = [run_one(t)[0] for t in spec.runs]
    rows.append(failed_row(spec.runs[0], ZeroDivisionError("a\nb")))  # a detail on two lines is one cell
    with ResultsTable(tmp_path, columns(spec.params)) as table:
        table.append_many([(r, None) for r in rows[:-1]])
    back = read_results(tmp_path, {p: spec.info(p) for p in spec.params})
    assert back == rows[:-1]  # every field, typed: str and bool parameters, the outcome, the failed criteria
    assert {type(r.param("wind.kind")) for r in back} == {str} and {r.param("noise.enabled") for r in back} == {
        False,
        True,
    }
    assert all(r.completed and isinstance(r.outcome, RunOutcome) for r in back)
    assert all(isinstance(c, Criterion) for r in back for c in r.failed)
    assert rows[-1].cells()["failed"] == "completed" and rows[-1].metrics.max_xy_m is None
    # The accessors a report reads rows with: a cell by column, as results.csv holds it.
    r = back[0]
    assert r["outcome"] == "completed" and r["wind.kind"] == "none" and r["max_xy_m"] == r.metrics.max_xy_m
    assert r.get("no such column") is None and list(r.cells()) == list(columns(spec.params))
    assert tuple(r.cells())[-len(METRIC_COLUMNS) - 2 : -2] == METRIC_COLUMNS


def test_a_results_table_with_an_unknown_outcome_is_refused_naming_the_line(tmp_path: Path) -> None:
    spec = loads_spec(SPEC, "typed")
    row = run_one(spec.runs[0])[0]
    with ResultsTable(tmp_path, columns(spec.params)) as table:
        table.append(row)
    path = tmp_path / RESULTS
    path.write_text(path.read_text(encoding="utf-8").replace(",completed,", ",exploded,"), encoding="utf-8")
    with pytest.raises(ResultsError, match=r"line 2: .*'exploded' is not a valid RunOutcome"):
        read_results(tmp_path, {p: spec.info(p) for p in spec.params})


def test_a_sweep_row_is_frozen() -> None:
    row = failed_row(loads_spec(SPEC, "typed").runs[0], ValueError("x"))
    assert isinstance(row, SweepRow)
    with pytest.raises(AttributeError):
        row.passed = True  # type: ignore[misc]


def test_a_rows_cell_accessor_gives_every_cell_of_the_table() -> None:
    spec = loads_spec(SPEC, "typed")
    row = run_one(spec.runs[3])[0]
    assert {c: row[c] for c in columns(spec.params)} == row.cells()
    with pytest.raises(KeyError):
        row["no such column"]

"""A run's row of the results table and its stored trajectory, whichever engine flew it.

Both engines (the scalar :func:`missions.sweep.worker.run_one` and the batch
:func:`missions.sweep.batch.run_batch`) hand their metrics here as
:class:`missions.metrics.CoreMetrics` (and the judge's table-only measures when
they have the table), and get the row back, a frozen :class:`SweepRow`: the
outcome rules (the ``[criteria] diverged_error_m`` runaway, ``passed``), the
column set and the number formats live in one place.  A row becomes the cells
of results.csv through :meth:`SweepRow.cells` and comes back through
:meth:`SweepRow.from_cells` (missions.sweep.store), nowhere else.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from dscquad.types import RunOutcome
from missions.judge.criteria import Criterion
from missions.metrics import CoreMetrics, JudgeMeasures, Number
from missions.sweep.axes import Value
from missions.sweep.spec import Criteria, RunTask

#: A parameter's value in a row (missions.sweep.paths.ParamInfo's kinds).
ParamValue = Value
#: A cell of results.csv, typed (None: empty).
Cell = ParamValue | None
_T = TypeVar("_T")


@dataclass(frozen=True, slots=True)
class RowMetrics:
    """The metric columns of the results table (None where not measured or not finite), in the table's order."""

    max_xy_m: Number = None
    rms_x_m: Number = None
    rms_y_m: Number = None
    rms_z_m: Number = None
    max_x_m: Number = None
    max_y_m: Number = None
    max_z_m: Number = None
    mean_abs_x_m: Number = None
    mean_abs_y_m: Number = None
    mean_abs_z_m: Number = None
    max_yaw_error_deg: Number = None
    settle_time_xy_s: Number = None
    clipped_fraction: Number = None
    dsc_lag_rms_theta_rad: Number = None
    dsc_lag_rms_phi_rad: Number = None
    effort_fraction: Number = None
    """Needs the run's per-step table (as the next two): the scalar engine fills it, the batch engine cannot."""
    limit_cycle_hz: Number = None
    limit_cycle_motor_rad_s: Number = None

    def value(self, column: str) -> Number:
        v: Number = getattr(self, column)
        return v


#: Metric columns of the results table, in order.
METRIC_COLUMNS = tuple(f.name for f in dataclasses.fields(RowMetrics))
#: The metric columns that need the run's per-step table: the scalar engine fills them, the batch engine leaves them
#: empty (it keeps no table).
TABLE_ONLY_COLUMNS = ("effort_fraction", "limit_cycle_hz", "limit_cycle_motor_rad_s")
HEAD_COLUMNS = ("run_id", "index", "sample")
OUTCOME_COLUMNS = ("outcome", "passed", "t_end_s")
TAIL_COLUMNS = ("failed", "detail")
"""``failed``: the judge's criteria (missions.judge.Criterion values) the run failed, ``; ``-separated."""
#: Series of a stored trajectory (position and tracking error).
TRACE_SERIES = ("x", "y", "z", "ex", "ey", "ez")


_PLAIN_COLUMNS = frozenset(("run_id", "index", "sample", "passed", "t_end_s", "detail"))
_METRIC_SET = frozenset(METRIC_COLUMNS)


class RowError(ValueError):
    """A results table's line cannot be a row (a cell of the wrong kind)."""


@dataclass(frozen=True, slots=True)
class SweepRow:
    """One run of a sweep: its task's identity and parameter values, how it ended, its metrics and verdict."""

    run_id: str
    index: int
    sample: int
    values: tuple[tuple[str, ParamValue], ...]
    """The varied parameters (path, value), in the spec's order."""
    outcome: RunOutcome
    passed: bool
    t_end_s: float | None
    metrics: RowMetrics
    failed: tuple[Criterion, ...]
    detail: str

    @property
    def completed(self) -> bool:
        return self.outcome is RunOutcome.COMPLETED

    def param(self, path: str) -> ParamValue | None:
        """The value of a varied parameter (None: not an axis of this sweep)."""
        return next((v for k, v in self.values if k == path), None)

    def metric(self, column: str) -> Number:
        return self.metrics.value(column)

    def cells(self) -> dict[str, Cell]:
        """The row as results.csv's cells, by column, in the table's order (the one serialisation)."""
        out: dict[str, Cell] = {"run_id": self.run_id, "index": self.index, "sample": self.sample}
        out.update(self.values)
        out.update({"outcome": self.outcome.value, "passed": self.passed, "t_end_s": self.t_end_s})
        out.update({c: self.metrics.value(c) for c in METRIC_COLUMNS})
        out["failed"] = "; ".join(c.value for c in self.failed)
        out["detail"] = self.detail
        return out

    @classmethod
    def from_cells(cls, cells: Mapping[str, Cell], params: Sequence[str]) -> SweepRow:
        """The row of results.csv's typed cells (:meth:`cells` read back); RowError naming a cell of the wrong
        kind."""

        need = functools.partial(_cell_of, cells)

        def number(column: str) -> Number:
            v = cells.get(column)
            return None if v is None else float(v)

        try:
            outcome = RunOutcome(need("outcome", str))
            failed = tuple(Criterion(c) for c in str(cells.get("failed") or "").split("; ") if c)
        except ValueError as exc:
            raise RowError(str(exc)) from None
        values = []
        for p in params:
            v = cells.get(p)
            if v is None:
                raise RowError(f"column {p!r}: expected the parameter's value, got an empty cell")
            values.append((p, v))
        return cls(
            run_id=need("run_id", str),
            index=need("index", int),
            sample=need("sample", int),
            values=tuple(values),
            outcome=outcome,
            passed=need("passed", bool),
            t_end_s=number("t_end_s"),
            metrics=RowMetrics(**{c: number(c) for c in METRIC_COLUMNS}),
            failed=failed,
            detail=str(cells.get("detail") or ""),
        )

    def cell(self, column: str) -> Cell:
        """One cell of :meth:`cells` (KeyError: not a column of this row's table)."""
        if column == "outcome":
            return self.outcome.value
        if column == "failed":
            return "; ".join(c.value for c in self.failed)
        if column in _PLAIN_COLUMNS:
            v: Cell = getattr(self, column)
            return v
        if column in _METRIC_SET:
            return self.metrics.value(column)
        for k, v in self.values:
            if k == column:
                return v
        raise KeyError(column)

    # A cell by column name, as the table holds it (outcome and failed as their strings): for code that reads
    # rows as table records (the reports).  New code reads the typed fields.
    def __getitem__(self, column: str) -> Any:
        return self.cell(column)

    def get(self, column: str, default: Cell = None) -> Any:
        try:
            return self.cell(column)
        except KeyError:
            return default


def _cell_of(cells: Mapping[str, Cell], column: str, kind: type[_T]) -> _T:
    v = cells.get(column)
    if not isinstance(v, kind):
        raise RowError(f"column {column!r}: expected {kind.__name__}, got {v!r}")
    return v


Trace = dict[str, Any]
"""A stored trajectory: run_id, t0_s, dt_s and the TRACE_SERIES (traces.jsonl's object)."""
RunResult = tuple[SweepRow, Trace | None]
#: What a worker sends back: the row and the trace already encoded as its line of traces.jsonl (the
#: encoding is then done in parallel by the workers, and a string pickles faster than a dict of floats).
EncodedResult = tuple[SweepRow, str | None]
#: The row type (kept for readers that name it).
Row = SweepRow


def columns(params: Sequence[str]) -> tuple[str, ...]:
    """All columns of a results table whose varied parameters are ``params``."""
    return (*HEAD_COLUMNS, *params, *OUTCOME_COLUMNS, *METRIC_COLUMNS, *TAIL_COLUMNS)


def _finite(v: Number) -> Number:
    return None if v is None or not math.isfinite(v) else float(v)


def metric_values(core: CoreMetrics | None, judge: JudgeMeasures | None = None) -> RowMetrics:
    """The metric columns from a run's metrics (None where missing or not finite)."""
    if core is None:
        return RowMetrics()
    tr = core.tracking
    cycle = judge is not None and judge.oscillation.detected
    m = RowMetrics(
        max_xy_m=max(tr.max_error_m.x, tr.max_error_m.y)
        if tr is not None and tr.max_error_m.x is not None and tr.max_error_m.y is not None
        else None,
        rms_x_m=tr.rms_error_m.x if tr else None,
        rms_y_m=tr.rms_error_m.y if tr else None,
        rms_z_m=tr.rms_error_m.z if tr else None,
        max_x_m=tr.max_error_m.x if tr else None,
        max_y_m=tr.max_error_m.y if tr else None,
        max_z_m=tr.max_error_m.z if tr else None,
        mean_abs_x_m=tr.mean_abs_error_m.x if tr else None,
        mean_abs_y_m=tr.mean_abs_error_m.y if tr else None,
        mean_abs_z_m=tr.mean_abs_error_m.z if tr else None,
        max_yaw_error_deg=tr.max_yaw_error_deg if tr else None,
        settle_time_xy_s=core.settle_time_xy_s,
        clipped_fraction=core.clipped_fraction,
        dsc_lag_rms_theta_rad=core.dsc_lag_rms_rad.theta,
        dsc_lag_rms_phi_rad=core.dsc_lag_rms_rad.phi,
        effort_fraction=judge.effort_fraction if judge is not None else None,
        limit_cycle_hz=judge.oscillation.frequency_hz if judge is not None and cycle else None,
        limit_cycle_motor_rad_s=judge.oscillation.motor_amplitude_rad_s if judge is not None and cycle else None,
    )
    return RowMetrics(**{c: _finite(m.value(c)) for c in METRIC_COLUMNS})


def failed_criteria(criteria: Criteria, values: RowMetrics, judge: JudgeMeasures | None) -> list[Criterion]:
    """The judge's criteria that a completed run's metrics fail under ``[criteria]``; a criterion that could not
    be measured (a missing number, or no limit-cycle answer: the batch engine) fails."""

    def over(v: Number, bound: float) -> bool:
        return v is None or v > bound

    c = criteria
    out = []
    if over(values.max_x_m, c.pass_max_error_xy_m):
        out.append(Criterion.TRACKING_X)
    if over(values.max_y_m, c.pass_max_error_xy_m):
        out.append(Criterion.TRACKING_Y)
    if over(values.max_z_m, c.pass_max_error_z_m):
        out.append(Criterion.TRACKING_Z)
    if over(values.max_yaw_error_deg, c.pass_max_yaw_error_deg):
        out.append(Criterion.TRACKING_YAW)
    if over(values.clipped_fraction, c.pass_max_clipped_fraction):
        out.append(Criterion.SATURATION)
    if c.pass_max_effort_fraction < 10.0 and over(values.effort_fraction, c.pass_max_effort_fraction):
        out.append(Criterion.EFFORT)
    if c.pass_no_limit_cycle and (judge is None or judge.oscillation.detected):
        out.append(Criterion.OSCILLATION)
    return out


def make_row(
    task: RunTask,
    outcome: RunOutcome,
    detail: str,
    metrics: CoreMetrics | None,
    judge: JudgeMeasures | None,
    rows: int,
    last_time_s: float,
    runaway: tuple[float, float] | None,
) -> SweepRow:
    """The row of a run that flew ``rows`` steps, the last logged at ``last_time_s``; ``judge``: the judge's
    table-only measures, when the engine has the table.

    ``runaway``: (time, |error|) of the first sample after 3 s with a tracking error beyond
    ``[criteria] diverged_error_m``: a completed run with one is diverged.
    """
    values = metric_values(metrics, judge)
    why = detail
    if outcome is RunOutcome.COMPLETED and runaway is not None:
        outcome = RunOutcome.DIVERGED
        why = (
            f"tracking error {runaway[1]:.4g} m beyond [criteria] diverged_error_m = "
            f"{task.criteria.diverged_error_m:g} m at t = {runaway[0]:.3f} s"
        )
    failed = failed_criteria(task.criteria, values, judge)
    passed = outcome is RunOutcome.COMPLETED and not failed
    t_end = last_time_s + task.scenario.run.dt_s if rows else 0.0
    if outcome is not RunOutcome.COMPLETED:
        failed = [Criterion.COMPLETED, *failed]
    return SweepRow(
        task.run_id, task.index, task.sample, task.values, outcome, passed, round(t_end, 9), values, tuple(failed), why
    )


def failed_row(task: RunTask, exc: BaseException) -> SweepRow:
    """The row of a run that raised an arithmetic error (outcome ``failed``, no metrics)."""
    return SweepRow(
        task.run_id,
        task.index,
        task.sample,
        task.values,
        RunOutcome.FAILED,
        False,
        None,
        RowMetrics(),
        (Criterion.COMPLETED,),
        f"{type(exc).__name__}: {exc}",
    )


def make_trace(task: RunTask, t0_s: float, series: dict[str, Sequence[float]]) -> Trace:
    """A stored trajectory: the TRACE_SERIES sampled every ``task.trace_every`` steps from ``t0_s``."""
    trace: Trace = {"run_id": task.run_id, "t0_s": t0_s, "dt_s": task.trace_every * task.scenario.run.dt_s}
    for k in TRACE_SERIES:
        trace[k] = [float(f"{x:.7g}") if math.isfinite(x) else None for x in series[k]]
    return trace


def encode_trace(trace: Trace) -> str:
    """The trace as its line of traces.jsonl."""
    return json.dumps(trace, separators=(",", ":"), allow_nan=False) + "\n"


def encode(results: Sequence[RunResult]) -> list[EncodedResult]:
    return [(row, None if trace is None else encode_trace(trace)) for row, trace in results]


__all__ = [
    "HEAD_COLUMNS",
    "METRIC_COLUMNS",
    "OUTCOME_COLUMNS",
    "TABLE_ONLY_COLUMNS",
    "TAIL_COLUMNS",
    "TRACE_SERIES",
    "Cell",
    "EncodedResult",
    "ParamValue",
    "Row",
    "RowError",
    "RowMetrics",
    "RunResult",
    "SweepRow",
    "Trace",
    "columns",
    "encode",
    "encode_trace",
    "failed_criteria",
    "failed_row",
    "make_row",
    "make_trace",
    "metric_values",
]

"""How the sweep's report and its figures read a results row: the few accessors they use, and only these.

A row is what :func:`missions.sweep.store.read_results` returns; the report
never indexes one itself, so a change of the row's type changes this module.
"""

from __future__ import annotations

from dscquad.types import RunOutcome
from missions.sweep.rows import ParamValue, Row

COMPLETED = RunOutcome.COMPLETED
DIVERGED = RunOutcome.DIVERGED
FAILED = RunOutcome.FAILED
#: The outcomes the report counts, in its table's order.
OUTCOMES = (COMPLETED, DIVERGED, FAILED)


def run_id(r: Row) -> str:
    return r.run_id


def outcome(r: Row) -> RunOutcome:
    """How the run ended: one of :data:`OUTCOMES`."""
    return r.outcome


def completed(r: Row) -> bool:
    """The run flew to its end (it may still fail the pass criteria)."""
    return r.completed


def passed(r: Row) -> bool:
    """The run completed and met every pass criterion of the spec."""
    return r.passed


def value(r: Row, path: str) -> ParamValue | None:
    """The run's value of the swept parameter ``path`` (None when the row has none)."""
    return r.param(path)


def metric(r: Row, name: str) -> float | None:
    """One of the row's metric columns (missions.sweep.rows.METRIC_COLUMNS), None when not measured."""
    return r.metric(name)


def failed_criteria(r: Row) -> list[str]:
    """The judge's criteria the run failed (missions.judge.Criterion values)."""
    return [c.value for c in r.failed]


def detail(r: Row) -> str:
    """Why the run ended as it did, in words."""
    return r.detail

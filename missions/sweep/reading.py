"""How the sweep's report and its figures read a results row: the few accessors they use, and only these.

A row is what :func:`missions.sweep.store.read_results` returns; the report
never indexes one itself, so a change of the row's type changes this module.
"""

from __future__ import annotations

from typing import Any

from missions.sweep.rows import Row

COMPLETED = "completed"
DIVERGED = "diverged"
FAILED = "failed"
#: The outcomes the report counts, in its table's order.
OUTCOMES = (COMPLETED, DIVERGED, FAILED)


def run_id(r: Row) -> str:
    return str(r["run_id"])


def outcome(r: Row) -> str:
    """How the run ended: one of :data:`OUTCOMES`."""
    return str(r["outcome"])


def completed(r: Row) -> bool:
    """The run flew to its end (it may still fail the pass criteria)."""
    return outcome(r) == COMPLETED


def passed(r: Row) -> bool:
    """The run completed and met every pass criterion of the spec."""
    return bool(r["passed"])


def value(r: Row, path: str) -> Any:
    """The run's value of the swept parameter ``path`` (None when the row has none)."""
    return r.get(path)


def metric(r: Row, name: str) -> float | None:
    """One of the row's metric columns (missions.sweep.rows.METRIC_COLUMNS), None when not measured."""
    v = r.get(name)
    return None if v is None else float(v)


def failed_criteria(r: Row) -> list[str]:
    """The judge's criteria the run failed (missions.judge.Criterion values)."""
    return [c for c in str(r.get("failed") or "").split("; ") if c]


def detail(r: Row) -> str:
    """Why the run ended as it did, in words."""
    return str(r["detail"])

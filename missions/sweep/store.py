"""The results table: one CSV row per finished run, appended as it finishes.

Why CSV and not Parquet (docs/sweeps.md): a row is appended and flushed the
moment its run finishes, so a kill loses at most the runs in flight.  A CSV
line is that unit; a Parquet file is written whole (a footer at the end), so
appending per run means either rewriting the file or one file per run.  A
sweep of thousands of runs is a few MB of CSV; pandas/polars/pyarrow read it
directly.  No new dependency.

Crash safety: the rows of the runs that finish together (one chunk: one batch
of the batch engine) are written as whole lines, then flushed and fsync'ed
once.  A kill during the write leaves at most one torn last line (no newline);
reopening the table cuts it off, so that run is simply run again.  Numbers are
written with ``repr``, which reads back to the same float.

Trajectories go to ``traces.jsonl`` (one JSON object per run), written
*before* the row: the row is the commit mark, a trace without a row is
ignored and rewritten.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from dscquad.parameters import ValueKind
from missions.sweep.paths import BOOL, FLOAT, INT, STR, ParamInfo
from missions.sweep.rows import (
    HEAD_COLUMNS,
    METRIC_COLUMNS,
    OUTCOME_COLUMNS,
    TAIL_COLUMNS,
    Cell,
    RowError,
    SweepRow,
    Trace,
    columns,
    encode_trace,
)

RESULTS = "results.csv"
TRACES = "traces.jsonl"


class ResultsError(RuntimeError):
    """A results folder cannot be used: another sweep's table, or an unreadable one."""


def _cell(v: Cell) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return " ".join(str(v).splitlines())  # one run, one line


def _cut_torn_tail(path: Path) -> int:
    """Cut a last line that has no newline (a write interrupted by a kill); return the bytes cut."""
    with open(path, "rb+") as fh:
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        if size == 0:
            return 0
        fh.seek(size - 1)
        if fh.read(1) == b"\n":
            return 0
        pos = size - 1
        while pos > 0:
            step = min(4096, pos)
            fh.seek(pos - step)
            chunk = fh.read(step)
            nl = chunk.rfind(b"\n")
            if nl >= 0:
                keep = pos - step + nl + 1
                fh.truncate(keep)
                return size - keep
            pos -= step
        fh.truncate(0)
        return size


class ResultsTable:
    """``DIR/results.csv`` opened for appending; knows which runs it holds."""

    def __init__(self, out_dir: str | Path, columns: Sequence[str]) -> None:
        self.dir = Path(out_dir)
        self.path = self.dir / RESULTS
        self.traces_path = self.dir / TRACES
        self.columns = tuple(columns)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.torn_bytes = 0
        self.done: set[str] = set()
        if self.path.exists():
            self.torn_bytes = _cut_torn_tail(self.path)
        if self.traces_path.exists():
            _cut_torn_tail(self.traces_path)
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, encoding="utf-8", newline="") as fh:
                reader = csv.reader(fh)
                header = tuple(next(reader))
                if header != self.columns:
                    raise ResultsError(
                        f"{self.path}: its columns {list(header)} are not this sweep's {list(self.columns)}; "
                        "expected the same spec's results (use another --out)"
                    )
                for rec in reader:
                    if len(rec) != len(header):
                        raise ResultsError(
                            f"{self.path}: line {reader.line_num} has {len(rec)} cells, expected {len(header)}"
                        )
                    self.done.add(rec[0])
        else:
            self._write_line(self.columns, self.path)
        self._fh = open(self.path, "a", encoding="utf-8", newline="")
        self._tfh = open(self.traces_path, "a", encoding="utf-8")

    @staticmethod
    def _line(values: Iterable[Cell]) -> str:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_cell(v) for v in values])
        return buf.getvalue()

    def _write_line(self, values: Iterable[Cell], path: Path) -> None:
        with open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(self._line(values))
            fh.flush()
            os.fsync(fh.fileno())

    def append(self, row: SweepRow, trace: Trace | str | None = None) -> None:
        """Write the run's trace, then its row (flushed and synced): the row commits the run."""
        self.append_many([(row, trace)])

    def append_many(self, results: Sequence[tuple[SweepRow, Trace | str | None]]) -> None:
        """Write the runs' traces, then their rows, flushed and synced once: each row commits its run.

        A trace is a dict or its line already encoded (:func:`missions.sweep.rows.encode_trace`).
        """
        if not results:
            return
        traces = [t if isinstance(t, str) else encode_trace(t) for _, t in results if t is not None]
        if traces:
            self._tfh.write("".join(traces))
            self._tfh.flush()
        lines = []
        for row, _ in results:
            cells = row.cells()
            lines.append(self._line(cells.get(c) for c in self.columns))
        self._fh.write("".join(lines))
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.done.update(row.run_id for row, _ in results)

    def close(self) -> None:
        self._fh.close()
        self._tfh.close()

    def __enter__(self) -> ResultsTable:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def sort(self) -> None:
        """Rewrite the table in run order (atomically): the file no longer depends on completion order."""
        self._fh.flush()
        with open(self.path, encoding="utf-8", newline="") as fh:
            lines = fh.readlines()
        head, body = lines[0], lines[1:]
        body.sort(key=lambda line: line.split(",", 1)[0])
        tmp = self.path.with_name(f".{RESULTS}.tmp")
        try:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(head)
                fh.writelines(body)
                fh.flush()
                os.fsync(fh.fileno())
        except BaseException:
            tmp.unlink(missing_ok=True)  # the table stays as it was (every run in it), no temporary left
            raise
        self._fh.close()
        os.replace(tmp, self.path)
        self._fh = open(self.path, "a", encoding="utf-8", newline="")


def _parse(value: str, kind: ValueKind) -> Cell:
    if value == "":
        return None
    if kind == BOOL:
        return value == "true"
    if kind == INT:
        return int(value)
    if kind == STR:
        return value
    return float(value)


#: The kind of each column that is not a parameter's or a metric's (those are floats).
_KINDS = {"run_id": STR, "index": INT, "sample": INT, "outcome": STR, "passed": BOOL, "failed": STR, "detail": STR}


def _params_of(header: Sequence[str], path: Path) -> tuple[str, ...]:
    """The varied parameters a results table's header names (between the head and the outcome columns)."""
    n_fixed = len(OUTCOME_COLUMNS) + len(METRIC_COLUMNS) + len(TAIL_COLUMNS)
    params = tuple(header[len(HEAD_COLUMNS) : len(header) - n_fixed])
    if tuple(header) != columns(params):
        raise ResultsError(f"{path}: its columns {list(header)} are not a results table's")
    return params


def read_results(out_dir: str | Path, params: dict[str, ParamInfo]) -> list[SweepRow]:
    """The rows of ``DIR/results.csv``, typed, in run order (one per run id); ``params``: the kinds of the varied
    parameters (a parameter not in it reads as a float)."""
    path = Path(out_dir) / RESULTS
    if not path.is_file():
        raise ResultsError(f"{path}: no results table (run the sweep first)")
    kinds = dict(_KINDS)
    kinds.update({p: info.kind for p, info in params.items()})
    rows: dict[str, SweepRow] = {}
    with open(path, encoding="utf-8", newline="") as fh:
        reader = csv.DictReader(fh)
        varied = _params_of(reader.fieldnames or (), path)
        for rec in reader:
            if None in rec or any(v is None for v in rec.values()):
                continue  # a torn last line not yet repaired
            try:
                row = SweepRow.from_cells({k: _parse(v, kinds.get(k, FLOAT)) for k, v in rec.items()}, varied)
            except (RowError, ValueError) as exc:
                raise ResultsError(f"{path}: line {reader.line_num}: {exc}") from None
            rows[row.run_id] = row
    return sorted(rows.values(), key=lambda r: r.run_id)


def read_traces(out_dir: str | Path, run_ids: set[str] | None = None) -> dict[str, Trace]:
    """Stored trajectories by run id (the last one written wins)."""
    path = Path(out_dir) / TRACES
    out: dict[str, Trace] = {}
    if not path.is_file():
        return out
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if not line.endswith("\n"):
                break
            tr = json.loads(line)
            if run_ids is None or tr["run_id"] in run_ids:
                out[tr["run_id"]] = tr
    return out


__all__ = ["HEAD_COLUMNS", "METRIC_COLUMNS", "ResultsError", "ResultsTable", "read_results", "read_traces"]

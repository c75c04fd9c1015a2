"""Run a scenario in one process, record it, and write timeseries.csv + metrics.json.

The in-process run is the reference ("truth") for the two-process run: the
same :class:`sitl.simulator.Simulator` and :class:`autopilot.flight.FlightCore`
objects, with the transport replaced by an optional :class:`Wire` that applies
the same float32 quantisation as the MAVLink link.  A sensor-level scenario
runs through :func:`missions.sensor_run.run_sensor_level` (the estimator in
the loop; its table has the estimate columns too, ``HIL_COLUMNS``).

The table is kept as compact float64 blocks (:class:`dscquad.runtime.RowLog`)
and timeseries.csv can be written block by block as the run goes
(:class:`CsvStream`, ``run_in_process(..., on_block=csv.write)``), under a
temporary name that is renamed when the run is done and removed if it is
interrupted: a long run neither holds its CSV nor leaves half of it behind.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol, TextIO

import numpy as np

from autopilot.control.base import ControlOutput
from autopilot.control.registry import ControllerError
from dscquad.log_schema import COLUMNS, battery_row, control_row, table_columns, truth_row
from dscquad.runtime import RowLog, atomic_write_text, publish
from dscquad.step_timer import LOCKSTEP_BUDGET_WHY, StepTimer, lockstep_budget_s
from dscquad.types import MotorCommand, Reference, RunOutcome, VehicleState
from missions.build import flight_core, simulator
from missions.metrics import Document, compute_metrics, metrics_document
from missions.record import RunRecord
from missions.scenario import Scenario, with_controller
from sitl.model import ModelDiverged


class Wire(Protocol):
    """What a transport does to the values it carries (e.g. float32 quantisation)."""

    def state(self, state: VehicleState) -> VehicleState: ...

    def command(self, command: MotorCommand) -> MotorCommand: ...


def run_in_process(
    scenario: Scenario,
    wire: Wire | None = None,
    *,
    controller: str | None = None,
    step_budget_s: float | None = None,
    timed: bool = False,
    on_block: Callable[[np.ndarray], None] | None = None,
) -> RunRecord:
    """Fly the scenario with simulator and autopilot cores in this process.

    ``controller`` replaces the scenario's (``--controller``).  A controller that raises or answers with a
    non-finite command ends the run FAILED, the steps before it kept; with ``step_budget_s``, so does one
    whose control calls take longer than that in wall time (:class:`dscquad.step_timer.StepTimer`).
    With a budget or ``timed``, every control call is timed and the statistics are in
    ``record.extra["controller_timing"]`` (state level only; a sensor-level run is not timed).
    ``on_block`` receives the table's rows block by block as the run goes (e.g. :meth:`CsvStream.write`;
    state level only).
    """
    scenario = with_controller(scenario, controller)
    if scenario.sensors.hil:
        from missions.sensor_run import run_sensor_level

        return run_sensor_level(scenario, wire)
    sim = simulator(scenario)
    flight = flight_core(scenario)
    report = bool(step_budget_s or timed)
    # No budget given: the lockstep default, as the autopilot process has it (dscquad.step_timer.lockstep_budget_s).
    budget = step_budget_s if step_budget_s else lockstep_budget_s(scenario.run.duration_s, scenario.run.dt_s)
    timer = StepTimer(budget)
    control = _timed(flight.control, timer, flight.name, "real time" if step_budget_s else LOCKSTEP_BUDGET_WHY)
    pack = sim.battery  # with a [battery], each row ends with the pack after the step (BATTERY_COLUMNS)
    columns = table_columns(False, pack is not None)
    log = RowLog(len(columns), on_block)
    append = log.append
    outcome, detail = RunOutcome.COMPLETED, ""
    try:
        for _ in range(scenario.steps):
            truth = sim.truth
            measured = sim.sensors.measure(truth)
            if wire is not None:
                measured = wire.state(measured)
            ref, out = control(measured)
            command = out.command if wire is None else wire.command(out.command)
            inputs = sim.advance(command)
            row = truth_row(truth.time_us, truth, inputs) + control_row(ref, out)
            append(row if pack is None else row + battery_row(pack.reading(truth.time_us)))
        sim.model.check_sane()
    except ModelDiverged as exc:
        outcome, detail = RunOutcome.DIVERGED, str(exc)
    except ControllerError as exc:  # raised, NaN or too slow: the message names the controller
        outcome, detail = RunOutcome.FAILED, f"at step {len(log)}: {exc}"
    log.close()
    extra = {"controller_timing": timer.stats()} if report else {}
    return RunRecord(scenario, log.table(), outcome, detail, extra=extra, columns=columns)


_Control = Callable[[VehicleState], tuple[Reference, ControlOutput]]


def _timed(control: _Control, timer: StepTimer, name: str, why: str = "real time") -> _Control:
    """``control``, raising ControllerError when a call takes longer than the timer's budget."""
    perf = time.perf_counter_ns

    def timed(measured: VehicleState) -> tuple[Reference, ControlOutput]:
        t0 = perf()
        result = control(measured)
        if timer.add(perf() - t0):
            raise ControllerError(name, f"{timer.describe_overrun()} ({why})")
        return result

    return timed


#: Format of every number in timeseries.csv.
CSV_FORMAT = "%.10g"


class CsvStream:
    """timeseries.csv written block by block under a temporary name beside it; :meth:`commit` renames it."""

    def __init__(self, path: str | Path, columns: Sequence[str] = COLUMNS) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
        self._fh = os.fdopen(fd, "w", encoding="utf-8", newline="")
        self._fh.write(",".join(columns) + "\n")
        self.rows = 0

    def write(self, block: np.ndarray) -> None:
        np.savetxt(self._fh, block, delimiter=",", fmt=CSV_FORMAT)
        self.rows += len(block)

    def commit(self) -> None:
        try:
            self._fh.close()  # the last flush may fail (ENOSPC): then nothing is published and nothing left
            publish(self._tmp, self.path)
        except BaseException:
            Path(self._tmp).unlink(missing_ok=True)
            raise

    def discard(self) -> None:
        """Remove the temporary file (an interrupted or failed run), even if closing it fails."""
        try:
            self._fh.close()
        finally:
            Path(self._tmp).unlink(missing_ok=True)

    def __enter__(self) -> CsvStream:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if not self._fh.closed:
            self.discard()  # not committed: whatever happened, leave nothing half-written


def write_outputs(record: RunRecord, out_dir: str | Path, *, csv: CsvStream | None = None) -> Document:
    """Write DIR/timeseries.csv and DIR/metrics.json; return metrics.json's document.

    With ``csv`` the rows streamed into it during the run are kept, the rest written, and it is committed.
    """
    out = Path(out_dir)
    metrics = metrics_document(compute_metrics(record))

    def js(fh: TextIO) -> None:
        json.dump(metrics, fh, indent=2, allow_nan=False, default=_json_default)
        fh.write("\n")

    if csv is None:
        with CsvStream(out / "timeseries.csv", record.columns) as stream:
            _write_rows(stream, record.table)
            stream.commit()
    else:
        _write_rows(csv, record.table[csv.rows :])  # a run that did not stream (sensor level) writes here
        csv.commit()
    atomic_write_text(out / "metrics.json", js)
    return metrics


def _write_rows(stream: CsvStream, table: np.ndarray) -> None:
    for start in range(0, len(table), RowLog.BLOCK_ROWS):
        stream.write(table[start : start + RowLog.BLOCK_ROWS])


def _json_default(o: object) -> float | int:
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.integer):
        return int(o)
    raise TypeError(f"not JSON-serialisable: {o!r}")


def read_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """Read a timeseries.csv back into named columns."""
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}

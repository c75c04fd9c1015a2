"""A sensor-level scenario flown in one process: sensors -> estimator -> cascade -> ESC -> plant.

The same cores as the two processes (``python -m sitl --sensors hil`` and
``python -m autopilot --sensors hil``), in the same order per step:

1. the sensor suite samples the truth (``Simulator.sample``);
2. the estimator fuses what was delivered, and the cascade flies the
   estimate at the step's time (:class:`autopilot.navigation.EstimatedFlight`);
3. the command goes through the ESC (link delay, motor lag) into the plant.

With ``wire`` (a :class:`mavlink_bridge.sensor_codec.SensorWire`) the samples
and the command take exactly the values the MAVLink link gives them, and the
table is bit-identical to the two-process run's (tests/test_sensor_level.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autopilot.control.registry import ControllerError
from dscquad.log_schema import battery_row, control_row, estimate_row, table_columns, truth_row
from dscquad.types import RunOutcome
from missions.build import estimated_flight, simulator
from missions.record import RunRecord
from missions.scenario import Scenario
from sitl.model import ModelDiverged


def run_sensor_level(scenario: Scenario, wire: Any = None) -> RunRecord:
    """Fly a sensor-level scenario in this process (``wire``: the sensor link's value round trip, or None)."""
    if not scenario.sensors.hil:
        raise ValueError(f"scenario {scenario.name!r} is state level; use missions.runner.run_in_process")
    samples_of = getattr(wire, "samples", None) if wire is not None else None
    if wire is not None and samples_of is None:
        raise TypeError("a sensor-level run needs a wire with samples() (mavlink_bridge.sensor_codec.SensorWire)")
    sim = simulator(scenario)
    nav = estimated_flight(scenario)
    pack = sim.battery  # with a [battery], each row ends with the pack after the step (BATTERY_COLUMNS)
    columns = table_columns(True, pack is not None)
    rows: list[tuple[float, ...]] = []
    append = rows.append
    outcome, detail = RunOutcome.COMPLETED, ""
    try:
        for _ in range(scenario.steps):
            truth = sim.truth
            samples = sim.sample()
            if samples_of is not None:
                samples = samples_of(samples, truth.time_us)
            estimate, ref, out = nav.step(truth.time_us, samples)
            command = out.command if wire is None else wire.command(out.command)
            inputs = sim.advance(command)
            row = (
                truth_row(truth.time_us, truth, inputs)
                + control_row(ref, out)
                + estimate_row(estimate, nav.aiding_lost)
            )
            append(row if pack is None else row + battery_row(pack.reading(truth.time_us)))
        sim.model.check_sane()
    except ModelDiverged as exc:
        outcome, detail = RunOutcome.DIVERGED, str(exc)
    except ControllerError as exc:  # raised or NaN: the message names the controller
        outcome, detail = RunOutcome.FAILED, f"at step {len(rows)}: {exc}"
    table = np.array(rows, dtype=float) if rows else np.zeros((0, len(columns)))
    extra = {"sensors": "hil", "position_source": scenario.sensors.suite.position_source.value}
    return RunRecord(scenario, table, outcome, detail, extra=extra, columns=columns)

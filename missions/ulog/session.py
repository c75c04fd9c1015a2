"""A vehicle's ULog as it flies (``dscquad fly``): a row per control step, written a second at a time.

:class:`VehicleRecorder` is fed once per step with the state the vehicle
flew on (at sensor level its estimate: the autopilot has no truth) and reads
the rest from the vehicle: the reference, the command, armed, the mode and the
failsafe.  Every :attr:`VehicleRecorder.FLUSH_ROWS` rows it hands a block to
:class:`missions.ulog.flight_log.FlightLog` (numpy, one write), so the
per-step cost is one tuple appended.  The vehicle's status texts (what ground
stations see as STATUSTEXT) are logged as ULog logging messages:
:func:`tee_status_texts` passes each drained event on unchanged.

:class:`ULogService` is the same recorder as a service of the autopilot
process (``python -m autopilot --gcs --ulog FILE``), ticked after every state.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.vehicle import Vehicle
from autopilot.vehicle.events import StatusText
from dscquad.geo import GeoOrigin
from dscquad.log_schema import BATTERY_COLUMNS
from dscquad.types import VehicleState
from missions.scenario import Scenario
from missions.ulog import encoder
from missions.ulog.flight_log import STATE, FlightLog
from missions.ulog.px4_topics import NAV_STATE
from missions.ulog.run_log import constants, info, vehicle_params

COLUMNS: tuple[str, ...] = ("t", *STATE, "x_d", "y_d", "z_d", "psi_d", "u1", "theta_d", "phi_d")
COLUMNS += ("omega1", "omega2", "omega3", "omega4", "armed", "nav_state", "failsafe")


def tee_status_texts(vehicle: Vehicle, on_text: Callable[[int, str], None]) -> None:
    """Call ``on_text(severity, text)`` for each status text the vehicle's events carry, as they are drained."""
    drain = vehicle.drain_events

    def drain_and_tee() -> list[Any]:
        events = drain()
        for e in events:
            if isinstance(e, StatusText):
                on_text(int(e.severity), e.text)
        return events

    vehicle.drain_events = drain_and_tee  # type: ignore[method-assign]


class VehicleRecorder:
    """The vehicle's flight into a ULog file at ``path``, streamed."""

    FLUSH_ROWS = 500

    def __init__(
        self,
        path: str | Path,
        vehicle: Vehicle,
        scenario: Scenario,
        *,
        origin: GeoOrigin | None = None,
        aiding_lost: Callable[[], bool] | None = None,
        battery: Callable[[], tuple[float, float, float, float]] | None = None,
        system_id: int = 1,
    ) -> None:
        """``aiding_lost``: sensor level, whether position aiding is lost now (adds estimator_status);
        ``battery``: the pack now, (volts, amperes, remaining 0..1, discharged mAh) (adds battery_status); by
        default the vehicle's power-module readings when the scenario has a ``[battery]`` (docs/battery.md)."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.vehicle = vehicle
        self._aiding = aiding_lost
        if battery is None and scenario.battery.enabled:  # the pack as the vehicle's power module measures it
            pack = vehicle.battery

            def battery() -> tuple[float, float, float, float]:
                return pack.voltage_v, pack.current_a, pack.remaining, pack.discharged_mah

        self._battery = battery
        self.columns = COLUMNS + (("aiding_lost",) if aiding_lost is not None else ())
        self.columns += BATTERY_COLUMNS if battery is not None else ()
        self._fh = open(self.path, "wb")  # noqa: SIM115 - open for the session, closed by close()
        self.log = FlightLog(
            self._fh,
            self.columns,
            constants(vehicle.params.nominal, origin, system_id),
            info=info(scenario, dscquad_session="fly"),
            params=vehicle_params(vehicle.params),
        )
        self._rows: list[tuple[float, ...]] = []
        self._last_us: int | None = None
        self.closed = False
        tee_status_texts(vehicle, self._text)

    def _text(self, severity: int, text: str) -> None:
        self._flush()  # the rows before it first: the file stays in time order
        self.log.log(encoder.LEVEL_EMERGENCY + severity, self._last_us or 0, text)

    def step(self, measured: VehicleState) -> None:
        """One control step's row (a repeated time is skipped)."""
        if measured.time_us == self._last_us or self.closed:
            return
        self._last_us = measured.time_us
        v = self.vehicle
        ref, out = v.last_reference, v.last_output
        if ref is None or out is None:
            return
        c = out.command
        row: tuple[float, ...] = (measured.time_us * 1e-6, *measured[1:])
        row += (ref.north_m, ref.east_m, ref.down_m, ref.yaw_rad, out.u1_n)
        row += (out.theta_d_rad, out.phi_d_rad, c.omega_1_rad_s, c.omega_2_rad_s, c.omega_3_rad_s, c.omega_4_rad_s)
        row += (1.0 if v.armed else 0.0, float(NAV_STATE[v.mode.value]), 1.0 if v.failsafe else 0.0)
        if self._aiding is not None:
            row += (1.0 if self._aiding() else 0.0,)
        if self._battery is not None:
            row += tuple(self._battery())
        self._rows.append(row)
        if len(self._rows) >= self.FLUSH_ROWS:
            self._flush()

    def _flush(self) -> None:
        if self._rows:
            self.log.write(np.array(self._rows, dtype=np.float64))
            self._rows.clear()
            self._fh.flush()

    def note(self, level: int, text: str) -> None:
        """A logging message of the session itself (started, stopped and why)."""
        self._flush()
        self.log.log(level, self._last_us or 0, text)

    def close(self) -> None:
        if not self.closed:
            self._flush()
            self.closed = True
            self._fh.close()


class ULogService:
    """The recorder as a service of the autopilot process: no sockets, a row per answered state."""

    def __init__(self, recorder: VehicleRecorder) -> None:
        self.recorder = recorder

    def sockets(self) -> list[socket.socket]:
        return []

    def on_readable(self, sock: socket.socket, now_s: float) -> None:  # pragma: no cover - it has no socket
        pass

    def tick(self, now_s: float, measured: VehicleState | None) -> None:
        if measured is not None:
            self.recorder.step(measured)

    def farewell(self, reason: str) -> None:
        self.recorder.note(encoder.LEVEL_INFO, f"session ended: {reason}")

    def close(self) -> None:
        self.recorder.close()

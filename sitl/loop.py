"""The simulator's two clock loops, transport-free (PX4 SIH's ``lockstep_loop`` and ``realtime_loop``).

They step :class:`sitl.simulator.Simulator` and talk to the autopilot only through a :class:`CommandLink`
(send the step, receive commands, say goodbye) and a :class:`dscquad.clock.Clock`; the MAVLink side of
the link is :class:`mavlink_bridge.sim_link.SimLink`.

Clock modes
    ``lockstep`` (default): the simulator owns the clock.  It sends the step k, waits for the command that
    echoes that step's time, then steps.  The step is re-sent every ``resend_s`` while it waits (so either
    process may start first); after ``peer_timeout_s`` of silence the run ends with PEER_LOST, naming the
    peer and the last step.  ``speed`` paces it at N x real time; without it, it runs as fast as it can.

    ``realtime``: free-runs at 1/dt by the clock, applying whichever command arrived last (one step late, as
    real hardware is).  With no command for ``esc_timeout_s`` the motors stop, as a real ESC does.  A late
    tick is caught up at once; beyond ``max_lag_s`` behind (the machine was suspended) the missed ticks are
    dropped and counted in ``lag_resets``.

At sensor level (the simulator has a sensor suite) each step sends what the sensors delivered instead of
the measured state; the truth stays in this process's log.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from dscquad.clock import Clock
from dscquad.log_schema import BATTERY_COLUMNS, TRUTH_COLUMNS, battery_row, truth_row
from dscquad.runtime import ProcessResult, RowLog, StopSignal, save_run_log
from dscquad.types import ClockMode, MotorCommand, RunOutcome, VehicleState
from sitl.battery import Battery
from sitl.model import ModelDiverged, MotorInputs
from sitl.simulator import Simulator


class PeerLost(RuntimeError):
    """The autopilot went silent or said it stopped."""


class CommandLink(Protocol):
    """What the simulator's loops need of a transport to the autopilot."""

    peer_name: str
    """How messages name the autopilot (``HOST:PORT``)."""

    def send_state(self, measured: VehicleState, throttle_pct: int) -> None:
        """State level: send the step's measured state (``throttle_pct``: for a ground station's view)."""

    def send_sensors(self, sim: Simulator, throttle_pct: int) -> None:
        """Sensor level: send what the sensors deliver at this step (call once per step, before advancing)."""

    def resend(self) -> None:
        """Send the last step again (lockstep: the autopilot may have started late, or lost a datagram)."""

    def receive(self, wait_s: float) -> MotorCommand | None:
        """The command of the next datagram, waiting up to about ``wait_s`` for one; None if it carried none.

        Raises :class:`PeerLost` when the autopilot says it stopped.
        """

    def drain(self) -> Iterator[MotorCommand]:
        """Real time: the commands of every datagram already queued, oldest first, without waiting."""

    def count_stale(self) -> None:
        """A command that answers no step we wait for (an older one)."""

    def goodbye(self, outcome: RunOutcome) -> None:
        """Tell the autopilot (and whoever else listens) that the run ended, and how."""

    def stats(self) -> dict[str, int]:
        """The transport's counters (received, malformed, ...), in the order the report prints them."""


class TruthLog:
    """The plant's truth and inputs, a row a step: what every simulator loop keeps for its log (``record``).

    With ``battery`` (the simulator's pack) each row ends with the pack after the step's draw
    (``BATTERY_COLUMNS``, docs/battery.md).
    """

    def __init__(self, record: bool = True, battery: Battery | None = None) -> None:
        self.width = 1 + len(TRUTH_COLUMNS) + (len(BATTERY_COLUMNS) if battery is not None else 0)
        self.rows = RowLog(self.width, block_rows=RowLog.LOOP_BLOCK_ROWS)
        self.record = record
        self.battery = battery

    def add(self, truth: VehicleState, inputs: MotorInputs) -> None:
        if self.record:
            row = truth_row(truth.time_us, truth, inputs)
            if self.battery is not None:
                row += battery_row(self.battery.reading(truth.time_us))
            self.rows.append(row)

    def save(self, path: Path, result: ProcessResult) -> None:
        save_run_log(path, "truth", self.rows, self.width, result)


def step_plant(sim: Simulator, command: MotorCommand, log: TruthLog) -> MotorInputs:
    """One step of the plant under ``command``, logged with the truth it started from."""
    truth = sim.truth
    inputs = sim.advance(command)
    log.add(truth, inputs)
    return inputs


def unit_speeds(sim: Simulator, units: Sequence[float]) -> tuple[float, float, float, float]:
    """The rotor speeds of four motor outputs u in [0, 1], by the airframe's command map (``speed``, ``thrust``)."""
    p = sim.model.params
    w, top = p.airframe.speed_from_normalized, p.omega_max_rad_s
    return (w(units[0], top), w(units[1], top), w(units[2], top), w(units[3], top))


def run_steps(
    steps: int | None, should_stop: Callable[[], bool], step: Callable[[int], bool]
) -> tuple[RunOutcome, str, int]:
    """The loop of a simulator driven by another flight stack: ``step(k)`` until ``steps`` of them stepped.

    ``step`` returns whether it stepped the plant (an answer to a repeated frame does not); it raises
    :class:`PeerLost` (the flight stack went) or :class:`sitl.model.ModelDiverged`.  The outcome, why,
    and the steps done.
    """
    k = 0
    try:
        while steps is None or k < steps:
            if should_stop():
                return RunOutcome.INTERRUPTED, "stopped by a signal", k
            if step(k):
                k += 1
    except ModelDiverged as exc:
        return RunOutcome.DIVERGED, str(exc), k
    except PeerLost as exc:
        return RunOutcome.PEER_LOST, str(exc), k
    return RunOutcome.COMPLETED, "", k


@dataclass
class SitlConfig:
    clock: ClockMode = ClockMode.LOCKSTEP
    speed: float | None = None
    peer_timeout_s: float = 10.0
    resend_s: float = 0.05
    esc_timeout_s: float = 0.1
    spin_s: float = 0.0005
    max_lag_s: float = 0.25


_STOPPED = MotorCommand(0, 0.0, 0.0, 0.0, 0.0)


class SimulatorLoop:
    """The simulator's loop; the link and the clock are injected, the simulator is the pure core."""

    def __init__(
        self,
        sim: Simulator,
        link: CommandLink,
        steps: int | None,
        config: SitlConfig,
        clock: Clock,
        stop: StopSignal | None = None,
    ) -> None:
        self.sim = sim
        self.link = link
        self.steps = steps
        self.config = config
        self.clock = clock
        self.stop = stop
        self.log = TruthLog(battery=sim.battery)  # its ``record``: off for open-ended runs without --log
        self.esc_timeouts = 0
        self.lag_resets = 0
        self.throttle_pct = 0
        p = sim.model.params
        self._u1_max_n = 4.0 * p.k_f_n_s2 * p.omega_max_rad_s**2

    def _send(self, measured: VehicleState | None) -> None:
        """The step to the autopilot: ``measured`` at state level, the sensors' samples at sensor level."""
        if measured is None:
            self.link.send_sensors(self.sim, self.throttle_pct)
        else:
            self.link.send_state(measured, self.throttle_pct)

    def _record(self, truth: VehicleState, inputs: MotorInputs) -> None:
        if self._u1_max_n > 0.0:
            self.throttle_pct = int(max(0.0, min(100.0, 100.0 * inputs.u1_n / self._u1_max_n)))
        self.log.add(truth, inputs)

    def _stopping(self) -> bool:
        return self.stop is not None and self.stop.requested

    def run(self) -> ProcessResult:
        outcome, detail = RunOutcome.COMPLETED, ""
        t0 = self.clock.now_s()
        try:
            if self.config.clock is ClockMode.LOCKSTEP:
                self._lockstep()
            else:
                self._realtime()
            if self.stop is not None and self.stop.requested:
                outcome, detail = RunOutcome.INTERRUPTED, f"stopped by {self.stop.describe()}"
        except ModelDiverged as exc:
            outcome, detail = RunOutcome.DIVERGED, str(exc)
        except PeerLost as exc:
            outcome, detail = RunOutcome.PEER_LOST, str(exc)
        except (OSError, ArithmeticError, ValueError) as exc:  # the peer still hears why we stop
            outcome, detail = RunOutcome.FAILED, f"{type(exc).__name__}: {exc}"
        loop_us = round((self.clock.now_s() - t0) * 1e6)
        self.link.goodbye(outcome)
        stats = {
            **self.link.stats(),
            "esc_timeouts": self.esc_timeouts,
            "lag_resets": self.lag_resets,
            "clipped_steps": self.sim.clipped_steps,
            "loop_wall_us": loop_us,
        }
        return ProcessResult(outcome, detail, self.sim.steps, stats)

    def _lockstep(self) -> None:
        sim, cfg = self.sim, self.config
        sensors = sim.suite is not None
        start = self.clock.now_s()
        k = 0
        pending: tuple[VehicleState, MotorInputs] | None = None
        try:
            while (self.steps is None or k < self.steps) and not self._stopping():
                truth = sim.truth
                if cfg.speed:
                    self.clock.sleep_until(start + truth.time_us * 1e-6 / cfg.speed)
                self._send(None if sensors else sim.sensors.measure(truth))
                if pending is not None:  # bookkeeping while the autopilot computes
                    self._record(*pending)
                    pending = None
                command = self._await_command(truth.time_us)
                if command is None:
                    return
                inputs = sim.advance(command)
                pending = (truth, inputs)
                k += 1
        finally:
            if pending is not None:
                self._record(*pending)
        sim.model.check_sane()

    def _await_command(self, time_us: int) -> MotorCommand | None:
        """The command answering the step of ``time_us``; re-sends the step while waiting.

        The silence watchdog and the re-send run on every datagram that is not
        the answer, so a stream of junk cannot keep a silent autopilot alive.
        """
        link, cfg, now_s = self.link, self.config, self.clock.now_s
        now = now_s()
        deadline, resend_at = now + cfg.peer_timeout_s, now + cfg.resend_s
        while True:
            command = link.receive(cfg.spin_s)
            if command is not None:
                if command.time_us == time_us:
                    return command
                link.count_stale()
            if self._stopping():
                return None
            now = now_s()
            if now >= deadline:
                raise PeerLost(
                    f"no command from the autopilot at {link.peer_name} "
                    f"for {cfg.peer_timeout_s:g} s; last step {self.sim.steps} "
                    f"(t = {time_us * 1e-6:.3f} s)"
                )
            if now >= resend_at:
                link.resend()  # the autopilot may have started late
                resend_at = now + cfg.resend_s

    def _newest_command(self, command: MotorCommand) -> tuple[MotorCommand, bool]:
        """Real time: the newest of ``command`` and what has arrived since; True if anything newer came."""
        came = False
        for received in self.link.drain():
            if received.time_us < command.time_us:
                self.link.count_stale()  # older than the command we hold: out of order
                continue
            command, came = received, True
        return command, came

    def _realtime(self) -> None:
        sim, cfg, now_s = self.sim, self.config, self.clock.now_s
        sensors = sim.suite is not None
        dt = sim.model.dt_s
        command = _STOPPED
        last_command_at = -math.inf
        next_tick = now_s()
        k = 0
        silent_since = next_tick
        while (self.steps is None or k < self.steps) and not self._stopping():
            command, came = self._newest_command(command)
            now = now_s()
            if came:
                last_command_at = now
            applied = command
            if now - last_command_at > cfg.esc_timeout_s:
                applied = _STOPPED  # ESC timeout: motors stop
                if command is not _STOPPED:
                    self.esc_timeouts += 1
                    command = _STOPPED
                if now - silent_since > cfg.peer_timeout_s:
                    raise PeerLost(
                        f"no command from the autopilot at {self.link.peer_name} "
                        f"for {cfg.peer_timeout_s:g} s; last step {sim.steps}"
                    )
            else:
                silent_since = now
            truth = sim.truth
            inputs = sim.advance(applied)
            self._record(truth, inputs)
            self._send(None if sensors else sim.observe())
            k += 1
            next_tick += dt
            behind = now_s() - next_tick
            if behind > cfg.max_lag_s:
                next_tick = now_s()  # far behind (suspended?): give up on those ticks
                self.lag_resets += 1
            elif behind < 0.0:
                self.clock.sleep_until(next_tick)
            # else: late by less than max_lag_s; step at once to catch up with the wall clock

    def save(self, path: Path, result: ProcessResult) -> None:
        self.log.save(path, result)

"""The autopilot's loop, transport-free: answer each state (or sensor tick) with the command, watch for silence.

Like flight hardware, it runs the cascade on every state that arrives and answers with the motor command,
echoing the state's time.  A repeated state (the simulator re-sent it) gets the same command again without
re-running the controller; an older one is counted as stale and dropped.  It hears the simulator through a
:class:`StateLink` (what arrived, already decoded, and the answer back); the MAVLink side is
:class:`mavlink_bridge.autopilot_link.AutopilotLink`, the clock a :class:`dscquad.clock.Clock`.

Sensor level (``nav`` given): each :class:`SensorTick` ends a step; the estimator
(:class:`autopilot.navigation.EstimatedFlight`) fuses what came with it and the cascade flies the estimate.

The control law sees only the simulation time carried by the states; the clock is used only as a watchdog
for a silent simulator: in lockstep the run ends with PEER_LOST after ``peer_timeout_s``; in real time the
autopilot first enters failsafe after ``failsafe_timeout_s`` (it stops commanding and says so), then gives
up after ``peer_timeout_s``.  A simulator restarted on the same port starts its time over: after
:data:`RESTART_AFTER_STALE` states in a row older than the last one answered, the autopilot takes them as a
new session (counted in ``restarts``) instead of dropping them as stale for ever (docs/reliability.md).

A controller that raises or answers with a non-finite command ends the run FAILED, naming it; so does one
that takes longer than its step budget (``timer``).  A vehicle (a flight with ``controller_overrun`` /
``input_fault``) goes into failsafe instead and the process keeps serving ground stations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Protocol

from autopilot.control.base import ControlOutput
from autopilot.control.registry import ControllerError
from autopilot.navigation import EstimatedFlight
from dscquad.clock import Clock
from dscquad.log_schema import CONTROL_COLUMNS, ESTIMATE_COLUMNS, control_row, estimate_row
from dscquad.runtime import ProcessResult, RowLog, StopSignal, save_run_log
from dscquad.sensor_types import BatteryReading, SensorSamples
from dscquad.step_timer import StepTimer
from dscquad.types import ClockMode, MotorCommand, Reference, RunOutcome, VehicleState

#: Older states in a row (none newer between them) that mean the simulator restarted, not a stray datagram.
#: A restarted simulator re-sends its first state every 50 ms (lockstep) or sends one a step (real time).
RESTART_AFTER_STALE = 5
#: A restarted simulator's time begins again at 0: older states count towards a restart only if the first of
#: them is within this of 0 and each is within this of the one before (a stale datagram of the running
#: session, delayed or replayed, is dropped and counted, never taken for a restart; docs/reliability.md).
RESTART_WITHIN_US = 100_000
#: Non-finite states in a row that make a persistent fault: the run fails, or a vehicle goes into failsafe.
#: One bad datagram is dropped and counted; 25 states are 50 ms at 500 Hz (docs/reliability.md, "Non-finite input").
NONFINITE_FAULT_AFTER = 25


class Flight(Protocol):
    """What the loop flies: FlightCore (a scenario's reference) or a GCS-driven vehicle."""

    def control(self, measured: VehicleState) -> tuple[Reference, ControlOutput]: ...


class SensorTick(NamedTuple):
    """Sensor level: the message that ends a step (its time), its samples assembled by the link on demand."""

    time_us: int
    message: object


class BatteryHeard(NamedTuple):
    """The simulator's pack, as the power module measures it: the reading, stamped with a given time."""

    reading: Callable[[int], BatteryReading]


class PeerStopped(NamedTuple):
    """The simulator said it stopped, and how its run ended."""

    outcome: RunOutcome


class Refused(NamedTuple):
    """The simulator cannot be flown (e.g. it sends the other sensor level): the run ends FAILED, why."""

    detail: str


Heard = VehicleState | SensorTick | BatteryHeard | PeerStopped | Refused
End = tuple[RunOutcome, str]


class StateLink(Protocol):
    """What the autopilot's loop needs of a transport to the simulator (and to whoever else it serves)."""

    port: int
    """The local port, for messages."""

    def peer_name(self) -> str | None:
        """``HOST:PORT`` of the simulator heard (None: none yet)."""

    def receive(self) -> Heard | None:
        """What the next datagram said (waiting a little for one); None when it said nothing for the loop."""

    def samples(self, tick: SensorTick) -> SensorSamples:
        """The step's samples: what came since the last tick, with the tick's own."""

    def answer(self, command: MotorCommand) -> None:
        """Send the step's command to the simulator (kept for :meth:`resend`)."""

    def hold(self, command: MotorCommand) -> None:
        """Send a command that answers a step that was not flown (not kept)."""

    def resend(self) -> None:
        """Send the last answer again (the simulator re-sent its step)."""

    def serve(self, now_s: Callable[[], float], measured: VehicleState | None) -> None:
        """Serve whoever else is served (ground stations...) once, at ``now_s()``: after a step, or in a pass
        that answered none."""

    def new_session(self) -> None:
        """The simulator restarted: every time base of the link starts again."""

    def count_stale(self) -> None: ...

    def goodbye(self, outcome: RunOutcome) -> None:
        """Tell the simulator that the run ended, and how."""

    def stats(self) -> dict[str, int]:
        """The transport's counters (received, malformed, ...), in the order the report prints them."""

    def sensor_stats(self) -> dict[str, int]:
        """Sensor level: the link's own counters (duplicate samples...)."""


@dataclass
class AutopilotConfig:
    clock: ClockMode = ClockMode.LOCKSTEP
    connect_timeout_s: float = 30.0
    peer_timeout_s: float = 10.0
    failsafe_timeout_s: float = 0.5


class ServicesClock:
    """The ground-station services' clock: the simulation time of the last state while states flow.

    When the simulator falls silent the simulation clock stops, which would
    also stop every ground-station stream and watchdog (HEARTBEAT, telemetry
    and data-link loss).  So after :attr:`FROZEN_AFTER_S` of silence this clock
    runs on at wall-clock rate from where the simulation stopped, and keeps
    that lead when states resume: it never goes backwards.
    """

    #: Silence (wall s) after which the clock runs on by itself.
    FROZEN_AFTER_S = 0.1

    def __init__(self, wall: Callable[[], float]) -> None:
        self._wall = wall
        self._sim_s = 0.0
        self._last_state_wall = wall()
        self._offset_s = 0.0
        self._frozen_s = 0.0

    def note_state(self, time_us: int) -> None:
        """A new state arrived: follow the simulation again, keeping any lead."""
        sim_s = time_us * 1e-6
        if sim_s < self._sim_s:
            self._offset_s += self._sim_s - sim_s  # a restarted simulator: this clock still never goes backwards
        self._sim_s = sim_s
        self._last_state_wall = self._wall()
        if self._frozen_s:
            self._offset_s += self._frozen_s  # the time it ran alone is kept: it never goes backwards
            self._frozen_s = 0.0

    def now_s(self) -> float:
        silent = self._wall() - self._last_state_wall - self.FROZEN_AFTER_S
        self._frozen_s = silent if silent > 0.0 else 0.0
        return self._sim_s + self._offset_s + self._frozen_s


class AutopilotLoop:
    def __init__(
        self,
        flight: Flight,
        link: StateLink,
        config: AutopilotConfig,
        clock: Clock,
        services_clock: ServicesClock,
        stop: StopSignal | None = None,
        nav: EstimatedFlight | None = None,
        *,
        timer: StepTimer | None = None,
        controller_name: str = "controller",
    ) -> None:
        """``nav``: sensor level, the estimator in front of ``flight`` (which is then ``nav.flight``)."""
        self.timer = timer
        """Times every control call (None: no timing); its budget (if any) is the real-time step."""
        self.report_timing = True
        """The timer's statistics go to the stats (not for the lockstep default budget alone)."""
        self.budget_why = "real time"
        """What the budget is, for the failure's message."""
        self.controller_name = controller_name
        self.flight = flight
        self.nav = nav
        self.link = link
        self.config = config
        self.clock = clock
        self.stop = stop
        self.say: Callable[[str], None] = lambda text: None
        """Where the loop's notes go (failsafe, a restarted simulator): the process prints them."""
        width = 1 + len(CONTROL_COLUMNS) + (len(ESTIMATE_COLUMNS) if nav is not None else 0)
        self.rows = RowLog(width, block_rows=RowLog.LOOP_BLOCK_ROWS)
        self.record = True  # keep the per-step log (off for open-ended interactive flights without --log)
        self.steps = 0
        self.failsafes = 0
        self.restarts = 0
        self.connected = False  # a state has arrived
        self._older_in_a_row = 0
        self._older_last_us = 0
        self.nonfinite = 0  # states with a non-finite field: dropped and counted, never flown
        self._nonfinite_in_a_row = 0
        self._last_time_us: int | None = None
        self._last_state: VehicleState | None = None
        self._last_output: ControlOutput | None = None
        self.services_clock = services_clock
        self._services_now = services_clock.now_s
        self._perf_ns = clock.now_ns

    def _stopping(self) -> bool:
        return self.stop is not None and self.stop.requested

    def run(self) -> ProcessResult:
        outcome, detail = self._loop()
        self.link.goodbye(outcome)
        stats = {
            **self.link.stats(),
            "failsafes": self.failsafes,
            "restarts": self.restarts,
            "nonfinite": self.nonfinite,
            **(self.timer.stats() if self.timer is not None and self.report_timing else {}),
        }
        if self.nav is not None:
            stats["aiding_lost_steps"] = self.nav.aiding_lost_steps
            stats.update(self.link.sensor_stats())
        return ProcessResult(outcome, detail, self.steps, stats)

    def _loop(self) -> End:
        link, now_s = self.link, self.clock.now_s
        heard = now_s()
        in_failsafe = False
        while not self._stopping():
            got = link.receive()
            if got is not None:
                handled = self._guarded(got)
                if handled is True:
                    heard = now_s()
                    in_failsafe = False
                    continue
                if handled:
                    return handled
            # No state from the simulator: the watchdog runs, whatever else arrived.
            silent = now_s() - heard
            ended = self._watchdog(silent)
            if ended is not None:
                return ended
            if self.config.clock is ClockMode.REALTIME and self.connected and silent >= self.config.failsafe_timeout_s:
                if not in_failsafe:
                    in_failsafe = True
                    self.failsafes += 1
                    self.say(f"failsafe: no telemetry for {silent:.2f} s")
            # No state answered in this pass (nothing came, or something else did: junk, a stale state, a
            # foreign sender...): the services still run, so no load on any socket can starve them.
            link.serve(self._services_now, self._last_state)
        return RunOutcome.INTERRUPTED, f"stopped by {self.stop.describe() if self.stop else 'request'}"

    def _watchdog(self, silent: float) -> End | None:
        """PEER_LOST after the connect or peer timeout of silence."""
        cfg = self.config
        limit = cfg.peer_timeout_s if self.connected else cfg.connect_timeout_s
        if silent < limit:
            return None
        peer = self.link.peer_name()
        who = f"simulator {peer} silent" if self.connected and peer else "no simulator"
        when = f" (t = {self._last_time_us * 1e-6:.3f} s)" if self._last_time_us is not None else ""
        return RunOutcome.PEER_LOST, f"{who} for {limit:g} s on port {self.link.port}; last step {self.steps}{when}"

    def _guarded(self, got: Heard) -> bool | End:
        try:
            return self._handle(got)
        except ControllerError as exc:  # it raised or answered NaN: the message names it
            return RunOutcome.FAILED, f"at step {self.steps}: {exc}"
        except (ArithmeticError, ValueError, OverflowError) as exc:
            # A state the cascade cannot answer (e.g. non-finite): stop cleanly, the simulator hears why.
            return RunOutcome.FAILED, f"controller failed at step {self.steps}: {type(exc).__name__}: {exc}"

    def _handle(self, got: Heard) -> bool | End:
        """What arrived.  True: a step (answered); a tuple: the run ends; False: neither."""
        if isinstance(got, VehicleState):
            return self._state(got)
        if isinstance(got, SensorTick):
            return self._tick(got)
        if isinstance(got, BatteryHeard):
            self._battery(got)
            return False
        if isinstance(got, PeerStopped):
            if got.outcome is RunOutcome.COMPLETED:
                return RunOutcome.COMPLETED, ""
            return RunOutcome.PEER_LOST, f"simulator stopped: {got.outcome.value} at step {self.steps}"
        return RunOutcome.FAILED, got.detail

    def _state(self, state: VehicleState) -> bool | End:
        """State level: fly the state, answer."""
        self.connected = True
        bad = _non_finite_field(state)
        if bad:
            return self._non_finite(state.time_us, f"ODOMETRY {bad}")
        self._nonfinite_in_a_row = 0
        if self._not_newer(state.time_us):
            return True
        if self.timer is None:
            ref, out = self.flight.control(state)
        else:
            t0 = self._perf_ns()
            ref, out = self.flight.control(state)
            ended = self._overrun(self._perf_ns() - t0)
            if ended is not None:
                return ended
        self._answer(state.time_us, state, ref, out, ())
        return True

    def _battery(self, heard: BatteryHeard) -> None:
        """The simulator's pack: to the vehicle's power-module input, stamped with its last step."""
        measured = getattr(self.flight, "battery_measured", None)
        if measured is not None:
            now_us = getattr(self.flight, "now_us", None)
            measured(heard.reading(now_us if now_us is not None else 0))

    def _non_finite(self, time_us: int, what: str) -> bool | End:
        """A state with a non-finite field: dropped and counted, never flown; the last command is held
        (re-stamped, so a lockstep simulator goes on)."""
        out = self._last_output
        held = out.command._replace(time_us=time_us) if out is not None else MotorCommand(time_us, 0.0, 0.0, 0.0, 0.0)
        self.link.hold(held)
        ended = self._count_non_finite(what)
        if ended is not None:
            return ended
        self.link.serve(self._services_now, self._last_state)
        return True

    def _count_non_finite(self, what: str) -> End | None:
        """One more step with non-finite input; :data:`NONFINITE_FAULT_AFTER` in a row are a persistent fault:
        the run ends FAILED, or a vehicle goes into failsafe with a STATUSTEXT naming it."""
        self.nonfinite += 1
        self._nonfinite_in_a_row += 1
        if self._nonfinite_in_a_row != NONFINITE_FAULT_AFTER:
            return None
        reason = f"non-finite input from the simulator ({what}), {NONFINITE_FAULT_AFTER} steps in a row"
        on_fault = getattr(self.flight, "input_fault", None)
        if on_fault is None:
            return RunOutcome.FAILED, f"at step {self.steps}: {reason}"
        on_fault(reason)
        return None

    def _overrun(self, elapsed_ns: int) -> End | None:
        """Time one control call; too many over budget end the run, or send a vehicle into failsafe."""
        timer = self.timer
        if timer is None or not timer.add(elapsed_ns):
            return None
        on_overrun = getattr(self.flight, "controller_overrun", None)
        if on_overrun is None:
            overrun = f"controller {self.controller_name!r}: {timer.describe_overrun()}"
            return RunOutcome.FAILED, f"at step {self.steps}: {overrun} ({self.budget_why})"
        on_overrun(timer.describe_overrun())  # a vehicle: failsafe, and keep serving
        return None

    def _tick(self, tick: SensorTick) -> bool | End:
        """Sensor level: a tick ends a step: fuse what came with it, fly the estimate, answer."""
        nav = self.nav
        assert nav is not None
        self.connected = True
        if self._not_newer(tick.time_us):
            return True
        samples = self.link.samples(tick)
        rejected = nav.estimator.rejected_nonfinite
        if self.timer is None:
            estimate, ref, out = nav.step(tick.time_us, samples)
        else:
            t0 = self._perf_ns()
            estimate, ref, out = nav.step(tick.time_us, samples)
            ended = self._overrun(self._perf_ns() - t0)
            if ended is not None:
                return ended
        if nav.estimator.rejected_nonfinite != rejected:  # the estimator dropped a sample: count it, and a streak
            ended = self._count_non_finite(_non_finite_sample(samples))
            if ended is not None:
                return ended
        else:
            self._nonfinite_in_a_row = 0
        self._answer(tick.time_us, estimate, ref, out, estimate_row(estimate, nav.aiding_lost) if self.record else ())
        return True

    def _not_newer(self, time_us: int) -> bool:
        """A step not newer than the last one answered: re-sent (answered again) or stale (dropped): True.

        A long run of older ones is a restarted simulator: a new session
        (:meth:`_new_session`), and this step is answered (False).
        """
        last = self._last_time_us
        if last is None or time_us > last:
            self._older_in_a_row = 0
            return False
        if time_us == last:
            self._older_in_a_row = 0
            self.link.resend()  # the simulator re-sent: same answer
            return True
        # Older: stale (dropped, counted), unless it looks like a restarted simulator's first steps: its time
        # begins again at 0, so older states that start within RESTART_WITHIN_US and never go back in time.
        if time_us > RESTART_WITHIN_US + (self._older_last_us if self._older_in_a_row else 0) or (
            self._older_in_a_row and time_us < self._older_last_us
        ):
            self._older_in_a_row = 0
            self.link.count_stale()
            return True
        self._older_in_a_row += 1
        self._older_last_us = time_us
        if self._older_in_a_row < RESTART_AFTER_STALE:
            self.link.count_stale()
            return True
        self._new_session(time_us)
        self._older_in_a_row = 0
        return False

    def _answer(
        self, time_us: int, seen: VehicleState, ref: Reference, out: ControlOutput, extra_row: tuple[float, ...]
    ) -> None:
        """Send the step's command and keep its books: the log row, the services' clock and their tick."""
        self._last_output = out
        self.link.answer(out.command)
        self._last_time_us = time_us
        self.steps += 1
        self._last_state = seen
        self.services_clock.note_state(time_us)
        if self.record:
            self.rows.append((time_us * 1e-6, *control_row(ref, out)) + extra_row)
        self.link.serve(self._services_now, seen)

    def _new_session(self, time_us: int) -> None:
        """The simulator restarted (its time began again): answer its states from now on."""
        self.restarts += 1
        last = self._last_time_us or 0
        self.say(f"simulator restarted (t = {time_us * 1e-6:.3f} s after {last * 1e-6:.3f} s); new session")
        self._last_time_us = None
        # Every time base starts again: the estimator's and the link's (both drop samples not newer than the
        # last), and the log's (it keeps this session only, so its time never goes back).
        if self.nav is not None:
            self.nav.new_session()
        self.link.new_session()
        self.rows = RowLog(self.rows.width, block_rows=RowLog.LOOP_BLOCK_ROWS)
        self._nonfinite_in_a_row = 0

    def save(self, path: Path, result: ProcessResult) -> None:
        width = 1 + len(CONTROL_COLUMNS) + (len(ESTIMATE_COLUMNS) if self.nav is not None else 0)
        save_run_log(path, "control", self.rows, width, result)


def _non_finite_field(state: VehicleState) -> str:
    """``name = value`` of the first non-finite field of ``state`` ('' when all are finite)."""
    total = sum(state[1:])
    if total - total == 0.0:  # finite (inf - inf and nan - nan are nan): one sum on the 500 Hz path
        return ""
    for name, value in zip(state._fields[1:], state[1:]):
        if not math.isfinite(value):
            return f"{name} = {value!r}"
    return ""  # finite values whose sum overflows


def _non_finite_sample(samples: SensorSamples) -> str:
    """``sensor field = value`` of the first non-finite field of a step's samples (the rare path)."""
    for sensor, sample in zip(samples._fields, samples):
        for name, value in zip(sample._fields[1:], sample[1:]) if sample is not None else ():
            for x in value if isinstance(value, tuple) else (value,):
                if isinstance(x, float) and not math.isfinite(x):
                    return f"{sensor} {name} = {x!r}"
    return "a sample the estimator refused"

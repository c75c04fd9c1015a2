"""The two process loops are transport-free: flown here over in-memory links and a clock the test turns.

No socket and no wall clock: each fake link plays the peer, and the fake clock moves only when a loop reads
it, so the peer timeouts are reached in simulated seconds, not waited out (PX4 SIH keeps its loops apart
from uORB the same way).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from autopilot.loop import AutopilotConfig, AutopilotLoop, Heard, SensorTick, ServicesClock
from dscquad.runtime import ProcessResult
from dscquad.sensor_types import SensorSamples
from dscquad.types import ClockMode, MotorCommand, RunOutcome, VehicleState
from missions.build import flight_core, simulator
from missions.scenario import load_scenario
from sitl.loop import SimulatorLoop, SitlConfig
from sitl.simulator import Simulator


class TurnedClock:
    """A clock that moves ``tick_s`` each time it is read (a loop that polls it makes time pass)."""

    def __init__(self, tick_s: float) -> None:
        self.t = 0.0
        self.tick_s = tick_s

    def now_s(self) -> float:
        self.t += self.tick_s
        return self.t

    def now_ns(self) -> int:
        return round(self.now_s() * 1e9)

    def sleep_until(self, deadline_s: float) -> None:
        self.t = max(self.t, deadline_s)


class EchoAutopilot:
    """The simulator's link, with an autopilot that answers every step it is sent (or falls silent)."""

    peer_name = "test:0"

    def __init__(self, answer_steps: int) -> None:
        self.answer_steps = answer_steps
        self.sent: list[int] = []
        self.resent = 0
        self.stale = 0
        self.ended: RunOutcome | None = None
        self._due: MotorCommand | None = None

    def send_state(self, measured: VehicleState, throttle_pct: int) -> None:
        self.sent.append(measured.time_us)
        if len(self.sent) <= self.answer_steps:
            self._due = MotorCommand(measured.time_us, 500.0, 500.0, 500.0, 500.0)

    def send_sensors(self, sim: Simulator, throttle_pct: int) -> None:
        raise AssertionError("a state-level scenario sends states")

    def resend(self) -> None:
        self.resent += 1

    def receive(self, wait_s: float) -> MotorCommand | None:
        due, self._due = self._due, None
        return due

    def drain(self) -> Iterator[MotorCommand]:
        return iter(())

    def count_stale(self) -> None:
        self.stale += 1

    def goodbye(self, outcome: RunOutcome) -> None:
        self.ended = outcome

    def stats(self) -> dict[str, int]:
        return {"stale": self.stale}


def _simulator_run(answer_steps: int, steps: int) -> tuple[ProcessResult, EchoAutopilot]:
    sim = simulator(load_scenario("nominal"))
    link = EchoAutopilot(answer_steps)
    loop = SimulatorLoop(sim, link, steps, SitlConfig(peer_timeout_s=1.0, resend_s=0.05), TurnedClock(0.001))
    return loop.run(), link


def test_lockstep_simulator_steps_once_per_answered_step_and_says_goodbye() -> None:
    result, link = _simulator_run(answer_steps=10, steps=10)
    assert result.outcome is RunOutcome.COMPLETED and result.steps == 10
    assert link.sent == [k * 2000 for k in range(10)]  # each step's state once: every one was answered at once
    assert link.resent == 0 and link.ended is RunOutcome.COMPLETED


def test_lockstep_simulator_resends_to_a_silent_autopilot_then_ends_peer_lost_naming_it() -> None:
    result, link = _simulator_run(answer_steps=3, steps=10)
    assert result.outcome is RunOutcome.PEER_LOST and result.steps == 3
    assert result.detail.startswith("no command from the autopilot at test:0 for 1 s; last step 3")
    assert link.resent >= 15  # every resend_s of the 1 s it waited (on the loop's own clock)
    assert link.ended is RunOutcome.PEER_LOST


class ScriptedSimulator:
    """The autopilot's link, with a simulator that sends the states of a script, then falls silent."""

    port = 0

    def __init__(self, script: list[Heard]) -> None:
        self.script = list(script)
        self.answers: list[MotorCommand] = []
        self.resent = 0
        self.stale = 0
        self.ended: RunOutcome | None = None

    def peer_name(self) -> str | None:
        return "sim:1"

    def receive(self) -> Heard | None:
        return self.script.pop(0) if self.script else None

    def samples(self, tick: SensorTick) -> SensorSamples:
        raise AssertionError("a state-level run has no sensor ticks")

    def answer(self, command: MotorCommand) -> None:
        self.answers.append(command)

    def hold(self, command: MotorCommand) -> None:
        self.answers.append(command)

    def resend(self) -> None:
        self.resent += 1

    def serve(self, now_s: Callable[[], float], measured: VehicleState | None) -> None:
        pass

    def new_session(self) -> None:
        pass

    def count_stale(self) -> None:
        self.stale += 1

    def goodbye(self, outcome: RunOutcome) -> None:
        self.ended = outcome

    def stats(self) -> dict[str, int]:
        return {"stale": self.stale}

    def sensor_stats(self) -> dict[str, int]:
        return {}


def _state(time_us: int) -> VehicleState:
    return VehicleState(time_us, *([0.0] * 12))


def test_autopilot_answers_each_new_state_resends_a_repeat_and_drops_an_older_one() -> None:
    flight = flight_core(load_scenario("nominal"))
    calls: list[int] = []
    control = flight.control

    def counted(measured: VehicleState) -> object:
        calls.append(measured.time_us)
        return control(measured)

    flight.control = counted  # type: ignore[method-assign,assignment]
    link = ScriptedSimulator([_state(0), _state(2000), _state(2000), _state(4000), _state(2000)])
    clock = TurnedClock(0.01)
    config = AutopilotConfig(clock=ClockMode.LOCKSTEP, peer_timeout_s=1.0)
    result = AutopilotLoop(flight, link, config, clock, ServicesClock(clock.now_s)).run()
    assert calls == [0, 2000, 4000]  # the repeat is answered again without flying it; the older one dropped
    assert [c.time_us for c in link.answers] == [0, 2000, 4000]
    assert link.resent == 1 and link.stale == 1
    assert result.outcome is RunOutcome.PEER_LOST and result.steps == 3
    assert result.detail.startswith("simulator sim:1 silent for 1 s on port 0; last step 3 (t = 0.004 s)")
    assert link.ended is RunOutcome.PEER_LOST

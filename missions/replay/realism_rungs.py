"""The realism ladder's rungs (each a scenario document that adds one thing to the rung below) and their results.

docs/sensor_level.md tells what each rung adds and where its defaults come from;
:mod:`missions.replay.realism` flies them.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dscquad.types import RunOutcome
from missions.judge import Bounds, Verdict, bounds_for
from missions.metrics import WINDOW_START_S
from missions.replay.runs import ScenarioRun
from missions.scenario import load_scenario
from sitl.actuators import MotorLagParams
from sitl.gnss import RtkParams
from sitl.mocap import MocapParams

REALISM_DIR = "realism"
BASES = ("nominal", "noise")

#: The motor lag of rung 2 on: PX4's Gazebo x500 (sitl.actuators.MotorLagParams, docs/sensors.md).
MOTOR_LAG = MotorLagParams()
#: The control-link delay of rung 5 (chosen, docs/sensor_level.md): one 400 Hz PWM frame (2.5 ms, PX4's
#: default PWM_MAIN_RATE) plus the ESC's input stage, rounded up to whole 2 ms steps.
LINK_DELAY_STEPS = 2
#: The estimator's measurement floors for the precise sources, as a PX4 user lowers EKF2_EVP_NOISE and
#: EKF2_GPS_P_NOISE for them (EKF2's defaults, 0.1 m and 0.5 m, are for vision odometry and plain GPS): the
#: source's own 1-sigma error (docs/sensors.md), so that the filter weighs each fix by what the source reports.
MOCAP_FLOOR_M = MocapParams().position_noise_sd_m
RTK_FLOOR_M = RtkParams().horizontal_error_sd_m
#: The tau sweep's range, log-spaced: with 13 values (the default) a quarter decade apart, the paper's
#: tau = 0.1 s is one of them; missions/sweeps/tau.toml starts at 1 ms too.
TAU_RANGE_S = (0.001, 1.0)
#: A sweep run whose error exceeds this after 3 s is counted diverged (flown away, not merely GPS-sized).
SWEEP_DIVERGED_M = 5.0


@dataclass(frozen=True)
class Rung:
    key: str
    title: str
    adds: str
    on: str | None
    """The rung this one adds to (None: the base scenario)."""
    branch: bool = False
    """A side branch: the next rung does not build on it."""


RUNGS: tuple[Rung, ...] = (
    Rung("1-state", "ideal state", "the paper's run: the 12 states each step (state level)", None),
    Rung(
        "2-motor-lag",
        "+ motor lag",
        f"first-order motors, tau {MOTOR_LAG.time_constant_up_s * 1e3:g} ms up / "
        f"{MOTOR_LAG.time_constant_down_s * 1e3:g} ms down (PX4 Gazebo x500)",
        "1-state",
    ),
    Rung(
        "3-mocap",
        "+ IMU, estimator, motion capture",
        "sensor level: 500 Hz IMU, 50 Hz baro, 20 Hz mag, 100 Hz motion capture 10 ms late; the cascade flies "
        f"the EKF's estimate (vision floor {MOCAP_FLOOR_M * 1e3:g} mm)",
        "2-motor-lag",
    ),
    Rung(
        "4-rtk",
        "RTK instead of motion capture",
        f"10 Hz RTK fixes 50 ms late, 1 cm (GNSS floor {RTK_FLOOR_M * 1e2:g} cm)",
        "3-mocap",
    ),
    Rung(
        "4b-gps",
        "GPS instead of RTK (side branch)",
        "5 Hz GPS fixes 120 ms late, 1 m / 2 m Gauss-Markov error (EKF2's floors)",
        "4-rtk",
        branch=True,
    ),
    Rung(
        "5-link-delay",
        "+ control-link delay (on RTK)",
        f"the command of step k applied at step k + {LINK_DELAY_STEPS} ({LINK_DELAY_STEPS * 2} ms)",
        "4-rtk",
    ),
)


def _set(doc: dict[str, Any], section: str, **values: Any) -> None:
    doc.setdefault(section, {}).update(values)


def rung_documents(base: str) -> list[tuple[Rung, dict[str, Any]]]:
    """The scenario document of every rung for the built-in scenario ``base`` (the paper's file, then additions)."""
    sc = load_scenario(base)
    docs: dict[str, dict[str, Any]] = {}
    out = []
    for rung in RUNGS:
        doc = copy.deepcopy(docs[rung.on] if rung.on else sc.raw)
        if rung.key == "2-motor-lag":
            _set(
                doc,
                "actuators",
                motor_time_constant_up_s=MOTOR_LAG.time_constant_up_s,
                motor_time_constant_down_s=MOTOR_LAG.time_constant_down_s,
            )
        elif rung.key == "3-mocap":
            doc.pop("noise", None)  # state-level noise; at sensor level the sensors' own errors (noise_free or not)
            sensors: dict[str, Any] = {"level": "hil", "position_source": "mocap"}
            if not sc.noise.enabled:
                sensors["noise_free"] = True
            doc["sensors"] = sensors
            _set(doc, "estimator", vision_position_noise_m=MOCAP_FLOOR_M)
        elif rung.key == "4-rtk":
            doc["sensors"]["position_source"] = "rtk"
            doc["estimator"] = {"gnss_position_noise_m": RTK_FLOOR_M}
        elif rung.key == "4b-gps":
            doc["sensors"]["position_source"] = "gps"
            doc.pop("estimator", None)
        elif rung.key == "5-link-delay":
            _set(doc, "actuators", link_delay_steps=LINK_DELAY_STEPS)
        name = f"{base}-{rung.key}"
        doc["scenario"] = {
            **doc["scenario"],
            "name": name,
            "description": f"{base}, realism rung {rung.key}: {rung.title}",
        }
        docs[rung.key] = doc
        out.append((rung, doc))
    return out


# ------------------------------------------------------------------------------------------- results
@dataclass
class TauSweep:
    spec_path: str
    taus: list[float] = field(default_factory=list)
    max_xy_m: list[float | None] = field(default_factory=list)
    rms_xy_m: list[float | None] = field(default_factory=list)
    outcomes: list[RunOutcome] = field(default_factory=list)
    passed: list[bool] = field(default_factory=list)
    """Whether the run passed every criterion of the judge under the rung's bounds (the spec's [criteria])."""
    failed: list[str] = field(default_factory=list)
    error: str = ""

    def passing(self) -> list[float]:
        """The taus that pass every criterion."""
        return [t for t, p in zip(self.taus, self.passed) if p]

    def best(self) -> tuple[float, float, float] | None:
        """(tau, max |e_xy|, RMS |e_xy|) of the run with the smallest largest |e_X|, |e_Y| among those that pass
        every criterion, or when none does among those that completed."""
        done = [
            (m, r, t, p)
            for t, m, r, o, p in zip(self.taus, self.max_xy_m, self.rms_xy_m, self.outcomes, self.passed)
            if o is RunOutcome.COMPLETED and m is not None and r is not None
        ]
        cands = [(m, r, t) for m, r, t, p in done if p] or [(m, r, t) for m, r, t, _ in done]
        if not cands:
            return None
        m, r, t = min(cands)
        return t, m, r


@dataclass
class RungResult:
    base: str
    rung: Rung
    run: ScenarioRun
    sweep: TauSweep | None = None
    threshold_m: float = math.nan
    verdict: Verdict | None = None
    """The judge's verdict on the rung's run (missions.judge; None: not flown)."""
    twin: Twin | None = None
    """A sensor-level rung's state-level twin (same actuators, ideal state): where a cycle comes from."""

    @property
    def key(self) -> str:
        return f"{self.base}-{self.rung.key}"

    def horizontal_error(self) -> np.ndarray:
        r = self.run
        error: np.ndarray = np.hypot(r.col("x") - r.col("x_d"), r.col("y") - r.col("y_d"))
        return error

    def window(self) -> np.ndarray:
        return self.run.col("t") >= WINDOW_START_S - 1e-9

    def max_xy_m(self) -> float:
        r, w = self.run, self.window()
        return float(max(np.max(np.abs((r.col(a) - r.col(f"{a}_d"))[w])) for a in ("x", "y")))

    def rms_xy_m(self) -> float:
        e = self.horizontal_error()[self.window()]
        return float(np.sqrt(np.mean(e**2)))

    @property
    def breaks(self) -> bool:
        """The paper's gains do not fly this rung: it failed, or a criterion of the judge failed (docs/judging.md)."""
        return not self.run.ok or self.verdict is None or not self.verdict.holds

    @property
    def word(self) -> str:
        return "FAILED" if not self.run.ok else "holds" if not self.breaks else "fails"

    def why(self) -> str:
        """The failed criteria, with their numbers and bounds ('' when the rung holds)."""
        if not self.run.ok:
            return self.run.why()
        return self.verdict.why() if self.verdict is not None else "not judged"

    def cycle_hz(self) -> float | None:
        """The limit cycle's frequency (None: no cycle detected)."""
        v = self.verdict
        return v.oscillation.frequency_hz if v is not None and v.oscillation.detected else None


def rung_bounds(result: RungResult) -> Bounds:
    """The judge's bounds for a rung: tracking within the replay's 'almost perfect' (1 % of the reference's
    peak-to-peak), widened to the position source's stated accuracy on a noisy sensor-level rung."""
    base = Bounds(tracking_xy_m=result.threshold_m, basis="the replay's 'almost perfect tracking' (1 % of 2 m)")
    assert result.run.scenario is not None
    return bounds_for(result.run.scenario, base)


def state_twin(doc: dict[str, Any]) -> dict[str, Any] | None:
    """The rung's actuators on the ideal state (its sensors and estimator taken out), or None when the rung is at
    state level already: where the twin has the rung's limit cycle, the actuators make it, not the estimator."""
    if "sensors" not in doc:
        return None
    twin = copy.deepcopy(doc)
    twin.pop("sensors")
    twin.pop("estimator", None)
    twin["scenario"] = {**twin["scenario"], "name": twin["scenario"]["name"] + "-state-twin"}
    return twin


@dataclass(frozen=True)
class Twin:
    """The state-level twin's verdict (its actuators, the ideal state) beside the rung's."""

    verdict: Verdict
    actuators: str

    def attribution(self, rung_hz: float | None) -> str:
        osc = self.verdict.oscillation
        if rung_hz is None:
            return ""
        if osc.detected and abs(osc.frequency_hz - rung_hz) <= max(1.0, 0.1 * rung_hz):
            return (
                f"The same cycle ({osc.frequency_hz:.3g} Hz) appears at state level with the rung's actuators "
                f"({self.actuators}) and ideal state: it comes from the actuators, not from the sensors or the "
                "estimator."
            )
        if osc.detected:
            return (
                f"At state level the rung's actuators ({self.actuators}) cycle at {osc.frequency_hz:.3g} Hz: the "
                "sensors and the estimator move the cycle."
            )
        return (
            f"At state level the rung's actuators ({self.actuators}) do not cycle: the sensors and the estimator "
            "make it."
        )

"""A comparison over seeds: each scenario's seeded copies, and every figure as a mean with its 95 % interval.

Seed 0 is the scenario as written; seed k > 0 adds k to the state-level noise's
seed (``[noise] seed``) and 100 k to each sensor's own (``[sensors.<name>] seed``,
sitl's defaults 1 to 5), so that every seed draws every noise stream afresh
and the seeded files are scenario files a reader can fly (``OUT/scenarios/``).

The interval is Student's t over the seeds (``scipy.stats.t``): mean +- t(0.975, n - 1) s / sqrt(n).
"""

from __future__ import annotations

import copy
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from missions.compare.measures import Measures
from missions.judge.criteria import Criterion

#: The sensors whose streams a seed moves, and sitl's default seed of each (sitl/imu.py, gnss.py, mocap.py,
#: barometer.py, magnetometer.py).
SENSOR_SEEDS = {"imu": 1, "gps": 2, "rtk": 2, "mocap": 3, "baro": 4, "mag": 5}
#: The state-level noise's default seed (sitl.sensors.NoiseParams).
NOISE_SEED = 0


def seeded(doc: dict[str, Any], seed: int) -> dict[str, Any]:
    """The scenario document ``doc`` at ``seed`` (0: itself), named ``<name>-s<seed>``."""
    if seed == 0:
        return doc
    out = copy.deepcopy(doc)
    noise = out.setdefault("noise", {})
    noise["seed"] = int(noise.get("seed", NOISE_SEED)) + seed
    sensors = out.get("sensors")
    if sensors is not None:
        for name, default in SENSOR_SEEDS.items():
            table = sensors.setdefault(name, {})
            table["seed"] = int(table.get("seed", default)) + 100 * seed
    out["scenario"] = {**out["scenario"], "name": f"{out['scenario']['name']}-s{seed}"}
    return out


@dataclass(frozen=True)
class Stat:
    """A mean over seeds with its 95 % interval (half-width; nan with one seed), and how many seeds had a value."""

    mean: float
    half: float
    n: int

    def text(self, fmt: str = ".3g", scale: float = 1.0) -> str:
        if self.n == 0 or not math.isfinite(self.mean):
            return "-"
        m = format(self.mean * scale, fmt)
        return m if self.n < 2 or not math.isfinite(self.half) else f"{m} +- {format(self.half * scale, fmt)}"


def mean_ci(values: Sequence[float]) -> Stat:
    """The mean of the finite ``values`` and its 95 % Student-t half-width.

    >>> s = mean_ci([1.0, 2.0, 3.0])
    >>> round(s.mean, 6), round(s.half, 3), s.n
    (2.0, 2.484, 3)
    """
    v = np.array([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return Stat(math.nan, math.nan, 0)
    if v.size == 1:
        return Stat(float(v[0]), math.nan, 1)
    half = float(stats.t.ppf(0.975, v.size - 1) * np.std(v, ddof=1) / math.sqrt(v.size))
    return Stat(float(np.mean(v)), half, int(v.size))


@dataclass(frozen=True)
class Summary:
    """One controller on one scenario over its seeds: how many held, why the others failed."""

    controller: str
    scenario: str
    seeds: int
    completed: int
    held: int
    failed: tuple[tuple[str, int], ...]
    """(criterion, on how many seeds it failed), most frequent first."""
    example: str
    """The first failing seed's why (its numbers and bounds)."""

    @property
    def word(self) -> str:
        if self.held == self.seeds:
            return "holds"
        return "fails" if self.held == 0 else "holds on some seeds"

    def held_text(self) -> str:
        return f"{self.held} of {self.seeds}"

    def failed_text(self) -> str:
        return ", ".join(f"{c} ({n} of {self.seeds})" for c, n in self.failed) or "-"


def summarize(measures: Sequence[Measures], controller: str, scenario: str) -> Summary:
    ms = sorted((m for m in measures if m.controller == controller and m.scenario == scenario), key=lambda m: m.seed)
    held, fails, example = 0, Counter[str](), ""
    for m in ms:
        if not m.ok or m.verdict is None:
            fails[Criterion.COMPLETED.value] += 1
            example = example or f"seed {m.seed}: did not complete ({m.why})"
            continue
        if m.verdict.holds:
            held += 1
            continue
        fails.update(c.criterion.value for c in m.verdict.failed)
        example = example or f"seed {m.seed}: {m.verdict.why()}"
    return Summary(controller, scenario, len(ms), sum(m.ok for m in ms), held, tuple(fails.most_common()), example)


def stat(measures: Sequence[Measures], controller: str, scenario: str, get: Any) -> Stat:
    """The mean and interval over seeds of ``get(m)`` for the completed flights of one controller on one scenario."""
    return mean_ci([float(get(m)) for m in measures if m.controller == controller and m.scenario == scenario and m.ok])

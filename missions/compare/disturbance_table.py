"""``dscquad compare --disturbances``: the disturbance scenarios flown by every controller, and their table.

The four scenarios of ``missions/scenarios/disturbances/`` (a 1-cosine gust, Dryden turbulence, a
payload step, a weak motor; docs/scenarios.md "[disturbance]") join the comparison's scenarios.  Every
flight of a scenario with a disturbance carries its response (missions.disturbance_response: peak
deviation after the onset, recovery time, residual, peak within the paper's 2 cm), measured once in
missions.compare.flights; this module only lays them out beside the judge's verdict (missions.judge).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from autopilot.control.registry import label
from missions.compare.flights import Flight
from missions.compare.seeds import summarize
from missions.disturbance_response import PAPER_BOUND_M, RECOVERY_FLOOR_M, RECOVERY_FRACTION, has_disturbance
from missions.report import Block, Heading, Paragraph, Table
from missions.scenario import SCENARIO_DIR

#: The disturbance scenarios' folder and files, in the order the table lists them.
DISTURBANCE_DIR = SCENARIO_DIR / "disturbances"
DISTURBANCE_KEYS = ("gust", "turbulence", "payload-step", "motor-weak")


def disturbance_paths() -> list[str]:
    """The scenario files ``--disturbances`` adds to the comparison."""
    return [str(Path(DISTURBANCE_DIR) / f"{k}.toml") for k in DISTURBANCE_KEYS]


def _mm(x: float) -> str:
    return f"{x * 1e3:.3g}" if math.isfinite(x) else "-"


HEADERS = [
    "scenario",
    "controller",
    "onset (s)",
    "peak deviation (mm)",
    "recovery (s)",
    "residual (mm)",
    f"peak within {PAPER_BOUND_M * 100:g} cm",
    "judge (seed 0)",
    "judge held on seeds",
    "failed criteria (seed 0)",
]


def disturbance_rows(flights: Sequence[Flight]) -> list[list[str]]:
    """One row per disturbance scenario and controller (seed 0's response; the judge over every seed)."""
    measures = [f.measures for f in flights]
    rows = []
    order = {k: i for i, k in enumerate(dict.fromkeys(f.run.key for f in flights))}
    for f in sorted(flights, key=lambda f: order[f.run.key]):  # by scenario, the controllers in their order
        if f.seed != 0 or f.run.scenario is None or not has_disturbance(f.run.scenario):
            continue
        d = f.disturbance
        s = summarize(measures, f.controller, f.run.key)
        v = f.measures.verdict
        if d is None:
            rows.append([f.run.key, label(f.controller), "-", "-", "-", "-", "-", "FAILED", s.held_text(),
                         f.run.why() or "did not complete"])  # fmt: skip
            continue
        rec = "not recovered" if d.recovery_s is None else f"{d.recovery_s:.2f}"
        rows.append(
            [
                f.run.key,
                label(f.controller),
                f"{d.onset_s:g}",
                _mm(d.peak_deviation_m),
                rec,
                _mm(d.residual_m),
                "yes" if d.holds else "no",
                v.word if v is not None else "-",
                s.held_text(),
                ", ".join(c.criterion.value for c in v.failed) if v is not None and v.failed else "-",
            ]
        )
    return rows


def disturbance_blocks(flights: Sequence[Flight]) -> list[Block]:
    """The report's section (empty when no flight had a disturbance)."""
    rows = disturbance_rows(flights)
    if not rows:
        return []
    return [
        Heading(2, "Disturbances"),
        Paragraph(
            "Each controller's response to the disturbance scenarios (missions/scenarios/disturbances/, "
            "missions.disturbance_response): the peak 3-D deviation of the true position from the reference after "
            "the onset; the recovery time from the onset to the last instant the error is farther than "
            f"max({RECOVERY_FRACTION:g} x peak, {RECOVERY_FLOOR_M * 1e3:g} mm) from its residual ('not recovered' "
            "when it still is in the last second, as under turbulence, which never stops); the residual, the mean "
            f"error over the last second; whether the peak stays within the paper's {PAPER_BOUND_M * 100:g} cm; "
            "and the judge's verdict on every criterion (docs/judging.md)."
        ),
        Table(HEADERS, rows),
    ]


def disturbance_json(flights: Sequence[Flight]) -> list[dict[str, Any]]:
    """The table's rows for comparison.json."""
    return [dict(zip(HEADERS, r)) for r in disturbance_rows(flights)]

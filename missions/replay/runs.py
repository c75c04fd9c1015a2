"""A replay's runs: the scenarios the paper's figures and claims are made of, and what became of each.

:class:`ScenarioRun` is one scenario of a replay, whatever became of it;
only a completed run (:attr:`ScenarioRun.ok`) feeds a figure or a claim
(:func:`need`).  :func:`inspect_tlog` reads a run's telemetry log as
pymavlink does.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dscquad.types import RunOutcome
from missions.scenario import Scenario

# --- the scenarios the paper's figures and claims are made of (missions/scenarios/*.toml) -------------
NOMINAL = "nominal"
OFFSET = "offset-start"
WIND = "wind"
UNCERTAIN = ("mass20-inertia10", "mass35-inertia15")
NOISE = "noise"
#: The paper's order of the scenarios (Fig. 3, 4a, 4b, 4c).
PAPER_ORDER = (NOMINAL, OFFSET, WIND, *UNCERTAIN, NOISE)


@dataclass
class TlogInfo:
    """What a telemetry log holds, as pymavlink reads it."""

    path: str
    size_bytes: int
    messages: int = 0
    bad_messages: int = 0
    types: dict[str, int] = field(default_factory=dict)
    span_s: float = 0.0
    error: str = ""


class NotFlown(enum.Enum):
    """Why a replay's scenario has no run outcome."""

    NOT_RUN = "not run"
    INVALID = "invalid"
    """The scenario did not load."""
    ERROR = "error"
    """The run raised an exception."""


@dataclass
class ScenarioRun:
    """One scenario of a replay, whatever became of it."""

    key: str
    """The run's folder name under the output folder."""
    source: str
    scenario: Scenario | None = None
    outcome: RunOutcome | NotFlown = NotFlown.NOT_RUN
    detail: str = ""
    data: dict[str, np.ndarray] | None = None
    metrics: dict[str, Any] | None = None
    files: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    tlog: TlogInfo | None = None
    problems: list[str] = field(default_factory=list)
    """Why a run whose outcome is ``completed`` is still not accepted (missing steps, no tlog, ...)."""

    @property
    def ok(self) -> bool:
        return self.outcome is RunOutcome.COMPLETED and not self.problems and self.data is not None

    @property
    def status(self) -> str:
        return RunOutcome.COMPLETED.value if self.ok else "FAILED"

    def why(self) -> str:
        parts = [] if self.outcome is RunOutcome.COMPLETED else [f"{self.outcome.value}: {self.detail}".rstrip(": ")]
        return "; ".join(parts + self.problems)

    def col(self, name: str) -> np.ndarray:
        assert self.data is not None
        return self.data[name]


@dataclass
class ReplaySettings:
    transport: str
    command: str = ""
    started_utc: str = ""
    wall_s: float = 0.0
    controller: str = ""
    """The --controller every scenario was flown with ("": each scenario's own)."""


class MissingRun(Exception):
    """A figure or claim cannot be made: an input run is missing or failed."""


def need(runs: dict[str, ScenarioRun], *keys: str) -> list[ScenarioRun]:
    out = []
    for k in keys:
        r = runs.get(k)
        if r is None:
            raise MissingRun(f"scenario {k!r} was not part of this replay")
        if not r.ok:
            raise MissingRun(f"scenario {k!r} FAILED ({r.why()})")
        out.append(r)
    return out


def inspect_tlog(path: Path) -> TlogInfo:
    """Read a .tlog through pymavlink (as mavlogdump.py does) and count its messages."""
    info = TlogInfo(path=path.name, size_bytes=path.stat().st_size if path.exists() else 0)
    if not path.exists():
        info.error = "no telemetry log written"
        return info
    if info.size_bytes == 0:
        info.error = "telemetry log is empty"
        return info
    try:
        from pymavlink import mavutil

        log = mavutil.mavlink_connection(str(path), notimestamps=False, robust_parsing=True)
        first = last = None
        try:
            while True:
                msg = log.recv_match(blocking=False)
                if msg is None:
                    break
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    info.bad_messages += 1
                    continue
                info.messages += 1
                info.types[kind] = info.types.get(kind, 0) + 1
                stamp = getattr(msg, "_timestamp", None)
                if stamp is not None:
                    first = stamp if first is None else first
                    last = stamp
        finally:
            log.close()
        info.span_s = float(last - first) if first is not None and last is not None else 0.0
    except Exception as exc:  # noqa: BLE001 - pymavlink raises assorted types on a corrupt log
        info.error = f"unreadable telemetry log: {type(exc).__name__}: {exc}"
        return info
    if info.messages == 0:
        info.error = "telemetry log holds no valid MAVLink message"
    return info


def uncertainty_label(sc: Scenario) -> str:
    """How the plant differs from the nominal model, as the paper words it (mass %, RI %)."""
    u = sc.plant_uncertainty
    return f"mass {100 * (u.mass_scale - 1):+.0f} %, RI {100 * (u.inertia_scale - 1):+.0f} %"

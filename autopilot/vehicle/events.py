"""What the vehicle tells a ground station: status texts, mission progress, home changes, in a bounded queue."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from dscquad.vehicle_types import Severity


@dataclass(frozen=True)
class StatusText:
    severity: Severity
    text: str


@dataclass(frozen=True)
class ItemReached:
    seq: int


@dataclass(frozen=True)
class CurrentItem:
    seq: int


@dataclass(frozen=True)
class HomeChanged:
    pass


Event = StatusText | ItemReached | CurrentItem | HomeChanged


class EventQueue:
    """The events of the vehicle's parts, oldest first; bounded (the oldest are dropped when full)."""

    MAX_EVENTS = 256

    def __init__(self) -> None:
        self._events: deque[Event] = deque(maxlen=self.MAX_EVENTS)

    def put(self, event: Event) -> None:
        self._events.append(event)

    def say(self, severity: Severity, text: str) -> None:
        """A status text for the ground station."""
        self._events.append(StatusText(severity, text))

    def drain(self) -> list[Event]:
        out = list(self._events)
        self._events.clear()
        return out

"""The wall clock the process loops are handed (sitl.loop, autopilot.loop): seconds, monotonic, and a deadline.

The loops themselves are transport-free and clock-free, as PX4 SIH keeps its ``lockstep_loop`` and
``realtime_loop`` apart from uORB: a process hands them :class:`WallClock`; a test may hand them its own.
"""

from __future__ import annotations

import time
from typing import Protocol

from dscquad.runtime import sleep_until


class Clock(Protocol):
    """Monotonic seconds (and nanoseconds), and a wait until one of them."""

    def now_s(self) -> float: ...

    def now_ns(self) -> int:
        """The same clock in integer nanoseconds (for timing a call)."""

    def sleep_until(self, deadline_s: float) -> None: ...


class WallClock:
    """The machine's monotonic clock (``time.perf_counter``), with :func:`dscquad.runtime.sleep_until`."""

    now_s = staticmethod(time.perf_counter)
    now_ns = staticmethod(time.perf_counter_ns)

    @staticmethod
    def sleep_until(deadline_s: float) -> None:
        sleep_until(deadline_s)

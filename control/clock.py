"""Clocks: the wall clock for live use and a simulated clock for fast, deterministic runs.

The runtime and the simulated rig both take a clock, so the same code path runs live
(``WallClock``) or as fast as the CPU allows (``SimClock``).
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """What the runtime and the simulated rig need from a clock."""

    def now(self) -> float:
        """Seconds since an arbitrary, fixed origin."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return once ``now() >= t_s`` (at once if that time has passed)."""
        ...


class SimClock:
    """A clock that jumps: ``sleep_until`` sets the time, nothing waits."""

    def __init__(self, t0_s: float = 0.0) -> None:
        self._t_s = float(t0_s)

    def now(self) -> float:
        return self._t_s

    def sleep_until(self, t_s: float) -> None:
        if t_s > self._t_s:
            self._t_s = float(t_s)


class WallClock:
    """``time.perf_counter`` with a sleep that wakes early and spins the last stretch.

    A virtual CPU that has gone idle wakes slowly (milliseconds late), so the clock
    sleeps only until ``spin_s`` before the deadline and spins from there.
    """

    def __init__(self, spin_s: float = 0.0015) -> None:
        self.spin_s = spin_s

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t_s: float) -> None:
        remaining = t_s - time.perf_counter()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.perf_counter() < t_s:
            pass

"""Clocks handed to the engine.

Nothing in the engine reads the system time itself: every node that measures time
calls ``ctx.clock()``, a function returning seconds as a float. The ROS executor
passes the node's ROS clock (so ``use_sim_time`` works), tests and ``bt_ros tick``
pass a :class:`ManualClock`, and ``--realtime`` passes :func:`monotonic`.
"""
from __future__ import annotations

import time
from typing import Callable

Clock = Callable[[], float]
"""Returns the current time in seconds. Only differences matter."""


#: Timers treat deadlines this close as reached, so that float sums of periods
#: (0.1 added eight times is 0.7999999999999999) do not cost an extra tick.
EPSILON = 1e-9


class ManualClock:
    """A clock that moves only when told to; makes timing tests exact and fast.

    Time is kept in integer nanoseconds (like ROS time), so advancing by 0.1 ten
    times lands exactly on 1.0.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._ns = round(start * 1e9)

    @property
    def now(self) -> float:
        return self._ns / 1e9

    def __call__(self) -> float:
        return self._ns / 1e9

    def advance(self, seconds: float) -> float:
        """Move time forward by ``seconds`` and return the new time."""
        if not seconds >= 0:
            raise ValueError("a clock cannot go backwards")
        self._ns += round(seconds * 1e9)
        return self._ns / 1e9


def monotonic() -> float:
    """Wall-clock seconds that never jump backwards (for ``--realtime`` runs)."""
    return time.monotonic()

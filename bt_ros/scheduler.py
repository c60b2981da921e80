"""When a driver ticks its tree: periodic ticks, early ticks on request (rate
limited), and ticks at deadlines nodes asked for. Pure code with injected clocks, so
the rules are tested without ROS; the ROS executor only turns the answers into timers.

The rate limit (``min_interval``) is the shortest gap between two EARLY ticks (requests
and deadlines): a periodic tick neither delays an early one nor counts toward the limit,
so a message that lands just after a periodic tick is answered at once. The limit only
has to bound the early ticks; the periodic ones are bounded by the period.

Two clocks: the rate limit is measured on a steady clock (``steady``), deadlines are
in the tree's clock (``tree_clock``, ROS time, maybe simulated).

Deadlines belong to an owner (the node that asked). An owner has at most one: a new
request replaces the previous one (a node asks at the start of an activation or of a
phase of it, such as waiting for a server, then for the acknowledgement, then for the
result, so an older request belongs to a wait that is over), and a deadline whose
owner is no longer waiting when it falls due (halted, finished) brings no tick. Without this, a node
restarted on every tick leaves a deadline behind each time, each of those deadlines
brings a tick that restarts it again, and the tick rate grows without bound.
"""
from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Hashable

#: Live deadlines kept at most (more are dropped: they only cost latency, never a tick).
MAX_DEADLINES = 10_000


def _always(owner: object) -> bool:
    return True


class _Anonymous:
    """The owner of a deadline asked for without one: never replaced, always due."""

    __slots__ = ()


class TickScheduler:
    """The tick decisions of one driver (not thread-safe: one thread calls it)."""

    def __init__(
        self,
        steady: Callable[[], float],
        tree_clock: Callable[[], float],
        period: float,
        min_interval: float = 0.002,
        early_enabled: bool = True,
        still_waiting: Callable[[object], bool] = _always,
    ) -> None:
        self.steady = steady
        self.tree_clock = tree_clock
        self.period = period
        self.min_interval = min_interval
        self.early_enabled = early_enabled
        #: Is this owner still waiting for its deadline? (the executor: node RUNNING)
        self.still_waiting = still_waiting
        self.early_wanted = False
        self.last_early_tick = -1e18  # steady time of the last early tick (the rate limit's start)
        self._heap: list[tuple[float, int, Hashable]] = []
        self._live: dict[Hashable, tuple[float, int]] = {}
        self._seq = itertools.count()

    # -- early ticks -------------------------------------------------------------------
    def request(self) -> float | None:
        """An early tick is wanted: None (early ticks off), 0.0 (tick now) or the
        seconds to wait for the rate limit (the request stays pending until a tick)."""
        if not self.early_enabled:
            return None
        wait = self.min_interval - (self.steady() - self.last_early_tick)
        if wait <= 0:
            return 0.0
        self.early_wanted = True
        return wait

    def early_delay(self) -> float | None:
        """Seconds until a pending early tick may run (0 = now), or None if none pending."""
        if not self.early_wanted:
            return None
        return max(0.0, self.min_interval - (self.steady() - self.last_early_tick))

    def ticked(self, early: bool) -> None:
        """A tick ran: it answers every pending request. ``early``: it was an early tick
        (request or deadline), which starts the rate limit; a periodic tick does not."""
        if early:
            self.last_early_tick = self.steady()
        self.early_wanted = False

    # -- deadlines ---------------------------------------------------------------------
    def at(self, when: float, owner: Hashable | None = None) -> None:
        """Ask for a tick at tree-clock time ``when`` (replaces ``owner``'s previous one)."""
        if not self.early_enabled:
            return
        key: Hashable = owner if owner is not None else _Anonymous()
        if key not in self._live and len(self._live) >= MAX_DEADLINES:
            return
        seq = next(self._seq)
        self._live[key] = (when, seq)
        heapq.heappush(self._heap, (when, seq, key))
        if len(self._heap) > 2 * len(self._live) + 64:
            self._compact()

    def next_deadline(self) -> float | None:
        """Tree-clock time of the soonest deadline still asked for, or None."""
        heap = self._heap
        while heap:
            when, seq, key = heap[0]
            if self._live.get(key) == (when, seq):
                return when
            heapq.heappop(heap)  # replaced by a later request of the same owner
        return None

    def take_due(self, slack: float = 1e-6) -> bool:
        """Drop the deadlines that have come; True if one of them justifies a tick."""
        now = self.tree_clock()
        due = False
        while (when := self.next_deadline()) is not None and when <= now + slack:
            _, _, key = heapq.heappop(self._heap)
            del self._live[key]
            if isinstance(key, _Anonymous) or self.still_waiting(key):
                due = True
        return due

    def forget_deadlines(self) -> None:
        """Drop every deadline (a new tree is installed: the old nodes wait for nothing)."""
        self._heap.clear()
        self._live.clear()

    @property
    def deadline_count(self) -> int:
        return len(self._live)

    def _compact(self) -> None:
        self._heap = [(when, seq, key) for key, (when, seq) in self._live.items()]
        heapq.heapify(self._heap)

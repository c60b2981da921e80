"""Control nodes: sequences, fallbacks and the parallel.

Semantics follow BehaviorTree.CPP v4 (which Nav2 users know); the docstring of each
class gives its row of the README's semantics table. The loops are written for
speed: statuses are compared with ``is`` against module globals and every tick
touches only the children it needs. ``sequence_with_memory`` takes ``btcpp: true``
for BehaviorTree.CPP's timing (RUNNING after each child that succeeds at once; the
XML importer sets it; :mod:`bt_ros.decorators` says the same for repeat and retry).
"""
from __future__ import annotations

from typing import Any
from typing import Sequence as Seq

from bt_ros.blackboard import FIXED, Stamps
from bt_ros.fields import BOOLEAN, INTEGER, Field
from bt_ros.leaves import UNSETTLED, memo_watches, own_tick
from bt_ros.node import Context, Control, Node
from bt_ros.spec import NodeKind, Problem, specs_of
from bt_ros.status import FAILURE, RUNNING, SKIPPED, SUCCESS, Status, skipped


def _position(children: Seq[Node], child: Node, start: int = 0) -> int:
    """The index of ``child`` (tuple.index, in C; it compares with ``==`` after ``is``,
    so a node class with its own ``__eq__`` gets the plain search). The last child,
    a reactive node's usual RUNNING action, without a search."""
    if children[-1] is child:
        return len(children) - 1
    i = children.index(child, start)
    if children[i] is not child:
        i = next(j for j in range(start, len(children)) if children[j] is child)
    return i


#: The fewest consecutive memoisable children a control ticks as one run (checking a
#: run's memo costs about what ticking two such leaves does).
MIN_RUN = 8


class _Run:
    """Consecutive children whose ticks are pure functions of the blackboard keys they
    stamp (:func:`~bt_ros.leaves.memo_watches`: ``check``, ``set``, ``always_*``).

    When one pass over them wrote nothing and left every leaf's memo set, a pass
    while none of their keys changed since (``watch.rev <= settled``) would hit every
    memo again: it changes no status, reason or value and ends the same way, so the
    run's last outcome is returned without ticking them (1000 such leaves: one check
    instead of 1000 calls). Never RUNNING, never SKIPPED.
    """

    __slots__ = ("start", "children", "watch", "board", "settled", "stop", "status")

    def __init__(self, start: int, children: tuple[Node, ...], watch: object, board: object) -> None:
        self.start = start
        self.children = children
        self.watch: Any = watch
        self.board: Any = board
        #: The blackboard revision the last pass began at, when it settled; else -1.
        self.settled = -1
        #: The child index the last pass stopped at (-1: it went through) and its status.
        self.stop = -1
        self.status: Status = SUCCESS

    def tick(self, go_on: Status) -> int:
        """Tick the run in order until a child returns something other than ``go_on``:
        that child's index (and ``self.status``), or -1."""
        settled = self.settled
        if settled >= 0 and self.watch.rev <= settled:
            return self.stop
        board = self.board
        rev, unsettled = board.rev, UNSETTLED.n
        stop, status = -1, go_on
        for child in self.children:
            status = child.tick()
            if status is not go_on:
                stop = _position(self.children, child) + self.start
                break
        self.stop, self.status = stop, status
        self.settled = rev if board.rev == rev and UNSETTLED.n == unsettled else -1
        return stop


def _plan(control: Control) -> tuple[Any, ...]:
    """The children as entries, each a child's index or a :class:`_Run` of at least
    :data:`MIN_RUN` memoisable children; () when there is no such run. Sets the
    control's ``may_run`` (a run's leaves are never RUNNING)."""
    children = control.children
    board = control.ctx.blackboard
    if not board.memo or not own_tick(control):
        return ()
    entries: list[Any] = []
    run: list[int] = []
    stamps: dict[int, Any] = {}

    def close() -> None:
        if len(run) >= MIN_RUN:
            found = list(dict.fromkeys(stamps.values()))
            watch = FIXED if not found else found[0] if len(found) == 1 else Stamps(tuple(found))
            entries.append(_Run(run[0], tuple(children[i] for i in run), watch, board))
        else:
            entries.extend(run)
        run.clear()
        stamps.clear()

    for i, child in enumerate(children):
        pure = memo_watches(child)
        if pure is not None and (pure[0] is None or pure[0] is board):
            run.append(i)
            for stamp in pure[1]:
                stamps.setdefault(id(stamp), stamp)
        else:
            close()
            entries.append(i)
    close()
    if not any(entry.__class__ is _Run for entry in entries):
        return ()
    control.may_run = tuple(children[e] for e in entries if e.__class__ is int)
    return tuple(entries)


class _Planned(Control):
    """A control whose runs of memoisable children are ticked as one (see _Run)."""

    #: The entries (see _plan), built at the first tick after bind; () for none.
    _entries: tuple[Any, ...] | None = None
    #: For each child index that is an entry of its own, its place in ``_entries``.
    _entry_at: dict[int, int]

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._entries = None  # the children bind after this: planned at the first tick
        self.may_run = None

    def _planned(self) -> tuple[Any, ...]:
        """The entries, or () when the plain loop must run (none, or a shadowed tick:
        a tracer or recorder sees every child's tick)."""
        entries = self._entries
        if entries is None:
            if not own_tick(self) or getattr(self, "ctx", None) is None:
                return ()
            entries = self._entries = _plan(self)
            self._entry_at = {e: k for k, e in enumerate(entries) if e.__class__ is int}
        elif entries and not own_tick(self):
            return ()
        return entries


class _Ordered(_Planned):
    """Ticks children in order and resumes at a RUNNING child (memory while running).

    ``GO_ON`` is the status that moves on to the next child (SUCCESS for a sequence,
    FAILURE for a fallback); any other status ends the tick with it, and when every
    child returned ``GO_ON`` the node returns ``GO_ON`` too.
    """

    GO_ON: Status = SUCCESS
    #: Resume after a failure or a halt at the child where it stopped (sequence_with_memory).
    KEEP_PLACE = False
    #: Children SKIPPED in this activation before the RUNNING child (all skipped: SKIPPED).
    n_skipped = 0

    def tick(self) -> Status:
        go_on = self.GO_ON
        children = self.children
        if self.KEEP_PLACE:
            i = 0 if self.status is go_on else max(self.index, 0)
            n_skip = self.n_skipped if self.status is RUNNING else 0
        else:
            i = self.index if self.status is RUNNING else 0
            n_skip = self.n_skipped if i else 0  # resuming: the skips before the running child
            entries = self._entries
            if entries is None or entries:  # () (no run): the loop below, at no more cost
                entries = self._planned()
                if entries:
                    return self._tick_planned(entries, i, n_skip)
        # A for loop over the tuple (a copy of its tail when resuming) costs less per
        # child than indexing, at 5 children as at 1000; the index is looked up on exit.
        for child in children[i:] if i else children:
            status = child.tick()
            if status is go_on:
                continue
            if status is SKIPPED:
                n_skip += 1
                continue
            self.index = _position(children, child, i)
            self.n_skipped = n_skip
            self.status = status
            return status
        n = len(children)
        if n_skip == n:
            self.index = -1
            return skipped(self)
        self.index = n - 1
        self.status = go_on
        return go_on

    def _tick_planned(self, entries: tuple[Any, ...], i: int, n_skip: int) -> Status:
        """The loop above over entries: a run as one (resuming only at a child of its own)."""
        go_on = self.GO_ON
        children = self.children
        if i:
            at = self._entry_at.get(i)
            if at is None:  # not at an entry of its own (cannot happen): child by child from now on
                self._entries = ()
                return self.tick()
            entries = entries[at:]
        for entry in entries:
            if entry.__class__ is int:
                status = children[entry].tick()
                if status is go_on:
                    continue
                if status is SKIPPED:
                    n_skip += 1
                    continue
                self.index = entry
            else:
                stop = entry.tick(go_on)
                if stop < 0:
                    continue
                status = entry.status
                self.index = stop
            self.n_skipped = n_skip
            self.status = status
            return status
        n = len(children)
        if n_skip == n:
            self.index = -1
            return skipped(self)
        self.index = n - 1
        self.status = go_on
        return go_on


class _Reactive(_Planned):
    """Ticks children from the first on every tick; a later RUNNING child is halted
    as soon as an earlier one returns something other than ``GO_ON``."""

    GO_ON: Status = SUCCESS

    def tick(self) -> Status:
        entries = self._entries
        if entries is None or entries:  # () (no run): the loop below, at no more cost
            entries = self._planned()
            if entries:
                return self._tick_planned(entries)
        go_on = self.GO_ON
        children = self.children
        n = len(children)
        n_skipped = 0
        for child in children:
            status = child.tick()
            if status is not go_on:
                if status is SKIPPED:
                    n_skipped += 1
                    continue
                i = _position(children, child)
                for j in range(i + 1, n):
                    if children[j].status is RUNNING:
                        children[j].halt()
                self.index = i
                self.status = status
                return status
        if n_skipped == n:
            self.index = -1
            return skipped(self)
        self.index = n - 1
        self.status = go_on
        return go_on

    def _tick_planned(self, entries: tuple[Any, ...]) -> Status:
        """The loop above over entries: a run as one."""
        go_on = self.GO_ON
        children = self.children
        n = len(children)
        n_skipped = 0
        for entry in entries:
            if entry.__class__ is int:
                status = children[entry].tick()
                if status is go_on:
                    continue
                if status is SKIPPED:
                    n_skipped += 1
                    continue
                i = entry
            else:
                i = entry.tick(go_on)
                if i < 0:
                    continue
                status = entry.status
            for later in self.may_run or ():  # a run's leaves are never RUNNING
                if later.status is RUNNING and _position(children, later) > i:
                    later.halt()
            self.index = i
            self.status = status
            return status
        if n_skipped == n:
            self.index = -1
            return skipped(self)
        self.index = n - 1
        self.status = go_on
        return go_on


class Sequence(_Ordered):
    """Ticks children in order; "→" in the seed paper.

    FAILURE or RUNNING as soon as a child returns it, SUCCESS when all succeed.
    While a child is RUNNING the next tick resumes at that child (earlier children
    are not re-checked; use :class:`ReactiveSequence` for that). After the sequence
    finishes, either way, its next tick starts again from the first child.
    """

    KIND = "sequence"


class SequenceWithMemory(_Ordered):
    """A sequence that does not start over after a failure.

    Like :class:`Sequence`, but after a child FAILS (or the sequence is halted) the
    next activation resumes at that child instead of the first; the earlier children
    are not run again. Only a SUCCESS sends it back to the first child. Use it for
    missions that must not repeat completed steps after a recovery.
    """

    KIND = "sequence_with_memory"
    KEEP_PLACE = True
    FIELDS = (
        Field(
            "btcpp", BOOLEAN,
            "BehaviorTree.CPP timing: RUNNING after each child that succeeded on its first tick.",
            default=False,
        ),
    )

    def __init__(self, name: str, children: Seq[Node], btcpp: bool = False) -> None:
        super().__init__(name, children)
        self.btcpp = btcpp
        #: With ``btcpp``: the child the next tick starts at, after a RUNNING pause.
        self.resume: int | None = None

    def tick(self) -> Status:
        if not self.btcpp:
            return _Ordered.tick(self)
        # BehaviorTree.CPP 4: a child that succeeds on its first tick ends the tick
        # with RUNNING when more children follow; the next tick starts at the next one.
        children = self.children
        n = len(children)
        if self.status is not RUNNING:
            self.n_skipped = 0
        if self.resume is not None:
            i, self.resume = self.resume, None
        else:
            i = 0 if self.status is SUCCESS else max(self.index, 0)
        while i < n:
            child = children[i]
            was_running = child.status is RUNNING
            status = child.tick()
            if status is SUCCESS:
                i += 1
                if not was_running and i < n:
                    self.index = i - 1
                    self.resume = i
                    self.status = RUNNING
                    return RUNNING
                continue
            if status is SKIPPED:
                self.n_skipped += 1
                i += 1
                continue
            self.index = i
            self.status = status
            return status
        if self.n_skipped == n:
            self.index = -1
            return skipped(self)
        self.index = n - 1
        self.status = SUCCESS
        return SUCCESS


class ReactiveSequence(_Reactive):
    """A sequence that re-checks every child from the first on every tick.

    The seed paper's Algorithm 1 (py_trees: ``Sequence(memory=False)``). When an
    earlier child fails or returns RUNNING, a later child that was RUNNING is halted
    in the same tick, so a condition placed first guards the actions after it.
    """

    KIND = "reactive_sequence"


class Fallback(_Ordered):
    """Tries children in order until one does not fail; "?" in the seed paper.

    SUCCESS or RUNNING as soon as a child returns it, FAILURE when all fail. While a
    child is RUNNING the next tick resumes at that child; after the fallback
    finishes its next tick starts from the first child again.
    """

    KIND = "fallback"
    ALIASES = ("selector",)
    GO_ON = FAILURE


class ReactiveFallback(_Reactive):
    """A fallback that re-checks higher-priority children on every tick.

    The seed paper's Algorithm 2. When a higher-priority child succeeds or returns
    RUNNING, a lower-priority child that was RUNNING is halted in the same tick.
    """

    KIND = "reactive_fallback"
    GO_ON = FAILURE


class Parallel(Control):
    """Ticks all children; "⇒" in the seed paper (its Algorithm 3).

    Each tick, the children that have not finished in this activation are ticked in
    order, and the parallel decides as soon as the outcome is certain, like
    BehaviorTree.CPP: right after a child makes ``success_threshold`` (M) successes it
    returns SUCCESS, right after a child makes ``failure_threshold`` failures (or makes
    M successes impossible) it returns FAILURE; the children still RUNNING are halted
    and the later ones are not ticked (a goal is never sent only to be cancelled).
    Otherwise RUNNING. The defaults (M = N, failure threshold N - M + 1) make it fail
    as soon as success becomes impossible.
    """

    KIND = "parallel"
    FIELDS = (
        Field("success_threshold", INTEGER, "Successes needed (default: all; -1 = all)."),
        Field("failure_threshold", INTEGER, "Failures that fail it (default: N - M + 1; -1 = all)."),
    )

    @classmethod
    def check(cls, values: dict, n_children: int) -> list[Problem]:
        found = threshold_problems(
            n_children, values.get("success_threshold"), values.get("failure_threshold")
        )
        return [Problem(message) for message in found]

    def __init__(
        self,
        name: str,
        children: Seq[Node],
        success_threshold: int | None = None,
        failure_threshold: int | None = None,
    ) -> None:
        super().__init__(name, children)
        n = len(self.children)
        m = n if success_threshold is None else _absolute(success_threshold, n)
        f = n - m + 1 if failure_threshold is None else _absolute(failure_threshold, n)
        self.success_threshold = m
        self.failure_threshold = f
        #: BT.CPP: with "all" (-1) as success threshold, SKIPPED children count as successes.
        self.skips_succeed = success_threshold is None or success_threshold < 0
        self._done = [False] * n
        self.successes = 0
        self.failures = 0

    def tick(self) -> Status:
        children = self.children
        done = self._done
        if self.status is not RUNNING:
            for i in range(len(done)):
                done[i] = False
            self.successes = self.failures = 0
            self.reason = None
        successes = self.successes
        failures = self.failures
        n = len(children)
        need, fail_at = self.success_threshold, self.failure_threshold
        n_skipped = 0
        for i in range(n):
            if done[i]:
                continue
            status = children[i].tick()
            if status is SUCCESS:
                done[i] = True
                successes += 1
                # decided: the children after i are not started (BT.CPP: with "all",
                # the children SKIPPED in this tick count as successes)
                if successes >= need or (self.skips_succeed and successes + n_skipped >= need):
                    return self._decide(SUCCESS, i, successes, failures)
            elif status is FAILURE:
                done[i] = True
                failures += 1
                if failures >= fail_at or n - failures < need:
                    return self._decide(FAILURE, i, successes, failures)
            elif status is SKIPPED:  # not done: ticked again next time
                n_skipped += 1
                if self.skips_succeed and successes + n_skipped >= need:
                    return self._decide(SUCCESS, i, successes, failures)
        self.successes = successes
        self.failures = failures
        self.index = n - 1
        if n_skipped == n:
            return skipped(self)
        self.status = RUNNING
        return RUNNING

    def _decide(self, result: Status, i: int, successes: int, failures: int) -> Status:
        """End the activation at child ``i``: halt the children still RUNNING from this
        or an earlier tick, and leave the rest unticked."""
        self.successes = successes
        self.failures = failures
        self.index = i
        if result is FAILURE:
            self.reason = (
                f"{failures} of {len(self.children)} children failed "
                f"(failure_threshold {self.failure_threshold})"
            )
        self.halt_running_children()
        self.status = result
        return result

    def child_active(self, index: int) -> bool:
        """Ticked in this activation: finished, or still RUNNING. A child after the one
        that decided was never started, whatever it returned in an earlier activation."""
        return self._done[index] or self.children[index].status is RUNNING

    def details(self) -> str:
        return f"{self.success_threshold}/{len(self.children)}"


def _absolute(threshold: int, n: int) -> int:
    """Negative thresholds count from the end like Python indices: -1 means all N."""
    return n + 1 + threshold if threshold < 0 else threshold


def threshold_problems(n: int, success: int | None, failure: int | None) -> list[str]:
    """Why a parallel's thresholds are unusable (empty when they are fine).

    Both thresholds must lie in 1..N (after negative counting), and
    M + F <= N + 1, else some run of the children meets neither and the parallel
    would stay RUNNING with nothing left to tick.
    """
    problems: list[str] = []
    m = n if success is None else _absolute(success, n)
    if not 1 <= m <= n:
        problems.append(
            f"success_threshold {success} is out of range for {n} children (1..{n}, or -1 for all)"
        )
    if problems and failure is None:
        return problems
    f = n - m + 1 if failure is None else _absolute(failure, n)
    if not 1 <= f <= n:
        problems.append(
            f"failure_threshold {failure} is out of range for {n} children (1..{n}, or -1 for all)"
        )
    if not problems and m + f > n + 1:
        problems.append(
            f"success_threshold {m} and failure_threshold {f} can both stay unmet with "
            f"{n} children ({m - 1} successes and {n - m + 1} failures meet neither); "
            f"use a failure_threshold of at most {n - m + 1}"
        )
    return problems


CONTROLS: tuple[type[Control], ...] = (
    Sequence,
    SequenceWithMemory,
    ReactiveSequence,
    Fallback,
    ReactiveFallback,
    Parallel,
)

#: The specs the registry takes (see :mod:`bt_ros.spec`).
KINDS: tuple[NodeKind, ...] = specs_of(CONTROLS)

"""Control nodes: sequences, fallbacks and the parallel.

Semantics follow BehaviorTree.CPP v4 (which Nav2 users know); the docstring of each
class gives its row of the README's semantics table. The loops are written for
speed: statuses are compared with ``is`` against module globals and every tick
touches only the children it needs. ``sequence_with_memory`` takes ``btcpp: true``
for BehaviorTree.CPP's timing (RUNNING after each child that succeeds at once; the
XML importer sets it; :mod:`bt_ros.decorators` says the same for repeat and retry).
"""
from __future__ import annotations

from typing import Sequence as Seq

from bt_ros.fields import BOOLEAN, INTEGER, Field
from bt_ros.node import Control, Node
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


class _Ordered(Control):
    """Ticks children in order and resumes at a RUNNING child (memory while running).

    ``GO_ON`` is the status that moves on to the next child (SUCCESS for a sequence,
    FAILURE for a fallback); any other status ends the tick with it, and when every
    child returned ``GO_ON`` the node returns ``GO_ON`` too.
    """

    GO_ON: Status = SUCCESS
    RUNNING_FROM_CHILDREN = True  # it returns a child's status, GO_ON or SKIPPED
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


class _Reactive(Control):
    """Ticks children from the first on every tick; a later RUNNING child is halted
    as soon as an earlier one returns something other than ``GO_ON``."""

    GO_ON: Status = SUCCESS
    RUNNING_FROM_CHILDREN = True  # it returns a child's status, GO_ON or SKIPPED

    def tick(self) -> Status:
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

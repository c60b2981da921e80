"""Decorators: nodes with exactly one child that change how it runs or what it returns.

Time-based decorators read ``ctx.clock`` (ROS time in the executor), never the
system clock. Repeat and retry start each new run of their child on a later tick
than the one in which the previous run ended: the work of one tick stays bounded
even around a child that finishes at once, and reactive ancestors get to re-check
their conditions between runs (BehaviorTree.CPP loops inside one tick instead).

BehaviorTree.CPP-compatible timing: ``repeat`` and ``retry`` take ``btcpp: true``
(the XML importer sets it on every node whose kind has a ``btcpp`` field; composites
have one too). Then, as in BehaviorTree.CPP 4, a run that ended after being RUNNING is
followed by the next run in the same tick; a run that ended on its first tick still
gives one RUNNING tick before the next run. The differential tests
(test/test_btcpp_differential.py) pin both timings against BehaviorTree.CPP 4.8.
"""
from __future__ import annotations

from bt_ros.blackboard import Held
from bt_ros.clock import EPSILON
from bt_ros.expressions import Expression
from bt_ros.fields import BOOLEAN, EXPRESSION, INTEGER, SECONDS, Field
from bt_ros.node import Context, Decorator, Node
from bt_ros.spec import NodeKind, specs_of
from bt_ros.status import FAILURE, RUNNING, SKIPPED, SUCCESS, Status, skipped

#: The BehaviorTree.CPP-compatible timing option (see the module docstring).
BTCPP = Field(
    "btcpp", BOOLEAN,
    "BehaviorTree.CPP timing: a run that ended after RUNNING is followed by the next in the same tick.",
    default=False,
)


class Inverter(Decorator):
    """SUCCESS becomes FAILURE and FAILURE becomes SUCCESS; RUNNING passes through."""

    KIND = "inverter"
    RUNNING_FROM_CHILDREN = True

    def tick(self) -> Status:
        status = self.child.tick()
        if status is SUCCESS:
            self.reason = f"{self.child.name} succeeded (inverted)"
            status = FAILURE
        elif status is FAILURE:
            status = SUCCESS
        elif status is SKIPPED:
            return skipped(self)
        self.status = status
        return status


class ForceSuccess(Decorator):
    """SUCCESS whenever the child finishes; RUNNING passes through."""

    KIND = "force_success"
    RUNNING_FROM_CHILDREN = True

    def tick(self) -> Status:
        status = self.child.tick()
        if status is not RUNNING:
            if status is SKIPPED:
                return skipped(self)
            status = SUCCESS
        self.status = status
        return status


class ForceFailure(Decorator):
    """FAILURE whenever the child finishes; RUNNING passes through."""

    KIND = "force_failure"
    RUNNING_FROM_CHILDREN = True

    def tick(self) -> Status:
        status = self.child.tick()
        if status is not RUNNING:
            if status is SKIPPED:
                return skipped(self)
            self.reason = f"forced failure after {self.child.name} returned {status.name}"
            status = FAILURE
        self.status = status
        return status


class Repeat(Decorator):
    """Runs the child ``count`` times while it succeeds (-1: forever).

    FAILURE as soon as a run fails. Between runs it returns RUNNING; the next run
    starts on the next tick.
    """

    KIND = "repeat"
    FIELDS = (
        Field("count", INTEGER, "Successful runs to complete (-1: forever).", required=True, minimum=1, special=(-1,)),
        BTCPP,
    )

    def __init__(self, name: str, child: Node, count: int = -1, btcpp: bool = False) -> None:
        super().__init__(name, child)
        self.count = count
        self.btcpp = btcpp
        self.completed = 0

    def tick(self) -> Status:
        if self.status is not RUNNING:
            self.completed = 0
            self.reason = None
        child = self.child
        was_running = child.status is RUNNING
        status = child.tick()
        while status is SUCCESS:
            self.completed += 1
            if 0 <= self.count <= self.completed:
                break
            if not (self.btcpp and was_running):
                status = RUNNING  # the next run starts on the next tick
                break
            was_running = False  # BT.CPP: the next run now (at most one more in this tick)
            status = child.tick()
        if status is SKIPPED:
            return skipped(self)
        if status is FAILURE:
            self.reason = f"run {self.completed + 1} of {self._of()} failed"
        self.status = status
        return status

    def _of(self) -> str:
        return "∞" if self.count < 0 else str(self.count)

    def details(self) -> str:
        times = "forever" if self.count < 0 else f"{self.count} times"
        return f"{times}, {self.completed} done" if self.completed else times


class Retry(Decorator):
    """Runs the child again after it fails, up to ``attempts`` runs in all (-1: forever).

    SUCCESS as soon as a run succeeds; FAILURE when the last attempt fails. Between
    attempts it returns RUNNING; the next attempt starts on the next tick.
    """

    KIND = "retry"
    FIELDS = (
        Field("attempts", INTEGER, "Runs in all before giving up (-1: forever).", required=True, minimum=1, special=(-1,)),
        BTCPP,
    )

    def __init__(self, name: str, child: Node, attempts: int = -1, btcpp: bool = False) -> None:
        super().__init__(name, child)
        self.attempts = attempts
        self.btcpp = btcpp
        self.failed = 0

    def tick(self) -> Status:
        if self.status is not RUNNING:
            self.failed = 0
            self.reason = None
        child = self.child
        was_running = child.status is RUNNING
        status = child.tick()
        while status is FAILURE:
            self.failed += 1
            if 0 <= self.attempts <= self.failed:
                self.reason = f"all {self.attempts} attempts failed"
                break
            if not (self.btcpp and was_running):
                status = RUNNING  # the next attempt starts on the next tick
                break
            was_running = False  # BT.CPP: the next attempt now (at most one more in this tick)
            status = child.tick()
        if status is SKIPPED:
            return skipped(self)
        self.status = status
        return status

    def details(self) -> str:
        tries = "forever" if self.attempts < 0 else f"{self.attempts} attempts"
        return f"{tries}, {self.failed} failed" if self.failed else tries


class Timeout(Decorator):
    """FAILURE, and the child halted, once the activation has lasted ``seconds``.

    The deadline is checked before the child is ticked, so an expired child is not
    given one more tick (as in BehaviorTree.CPP, unlike py_trees).
    """

    KIND = "timeout"
    FIELDS = (SECONDS,)

    def __init__(self, name: str, child: Node, seconds: float) -> None:
        super().__init__(name, child)
        self.seconds = seconds
        self.deadline = 0.0
        self.expired = False

    def tick(self) -> Status:
        now = self.ctx.clock()
        if self.status is not RUNNING:
            self.deadline = now + self.seconds - EPSILON
            self.ctx.request_tick_at(self.deadline)
            self.expired = False
            self.reason = None
        elif now >= self.deadline:
            self.child.halt()
            self.expired = True
            self.reason = f"timed out after {self.seconds:g} s"
            self.status = FAILURE
            return FAILURE
        status = self.child.tick()
        if status is SKIPPED:
            return skipped(self)
        self.status = status
        return status

    def child_active(self, index: int) -> bool:
        return not self.expired

    def details(self) -> str:
        return f"{self.seconds:g} s"


class Delay(Decorator):
    """RUNNING for ``seconds`` after activation, then ticks the child."""

    KIND = "delay"
    FIELDS = (SECONDS,)

    def __init__(self, name: str, child: Node, seconds: float) -> None:
        super().__init__(name, child)
        self.seconds = seconds
        self.until = 0.0
        self.waiting = False

    def tick(self) -> Status:
        if self.status is not RUNNING:
            self.until = self.ctx.clock() + self.seconds - EPSILON
            self.ctx.request_tick_at(self.until)
            self.waiting = True
        if self.waiting:
            if self.ctx.clock() < self.until:
                self.status = RUNNING
                return RUNNING
            self.waiting = False
        status = self.child.tick()
        if status is SKIPPED:
            return skipped(self)
        self.status = status
        return status

    def child_active(self, index: int) -> bool:
        return not self.waiting

    def details(self) -> str:
        return f"{self.seconds:g} s"


class RunOnce(Decorator):
    """Runs the child to completion once; later activations return that result."""

    KIND = "run_once"
    RUNNING_FROM_CHILDREN = True

    def __init__(self, name: str, child: Node) -> None:
        super().__init__(name, child)
        self.result: Status | None = None

    def tick(self) -> Status:
        result = self.result
        if result is None:
            result = self.child.tick()
            if result is SKIPPED:  # BT.CPP keeps only a SUCCESS or FAILURE
                return skipped(self)
            if result is not RUNNING:
                self.result = result
        self.status = result
        return result

    def details(self) -> str:
        return "done" if self.result is not None else ""


class Guard(Decorator):
    """Ticks the child only while ``expr`` holds, re-checked on every tick.

    Like py_trees' EternalGuard or BehaviorTree.CPP's ``_while``: when the
    expression turns false (or cannot be evaluated) while the child runs, the
    child is halted and the guard returns FAILURE.
    """

    KIND = "guard"
    RUNNING_FROM_CHILDREN = True
    FIELDS = (Field("expr", EXPRESSION, "Condition over the blackboard, checked every tick.", required=True),)

    def __init__(self, name: str, child: Node, expr: Expression) -> None:
        super().__init__(name, child)
        self.expr = expr
        self.blocked = False

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._holds = Held(self.expr, ctx.blackboard)  # evaluated again only after an input changed
        self._false = f"guard {self.expr.source!r} is false"

    def tick(self) -> Status:
        held = self._holds()
        if held is not True:
            self.child.halt()
            self.blocked = True
            self.reason = held if isinstance(held, str) else self._false
            self.status = FAILURE
            return FAILURE
        self.blocked = False
        self.reason = None
        status = self.child.tick()
        if status is SKIPPED:
            return skipped(self)
        self.status = status
        return status

    def child_active(self, index: int) -> bool:
        return not self.blocked

    def details(self) -> str:
        return self.expr.source


DECORATORS: tuple[type[Decorator], ...] = (
    Inverter,
    ForceSuccess,
    ForceFailure,
    Repeat,
    Retry,
    Timeout,
    Delay,
    RunOnce,
    Guard,
)

#: The specs the registry takes (see :mod:`bt_ros.spec`).
KINDS: tuple[NodeKind, ...] = specs_of(DECORATORS)

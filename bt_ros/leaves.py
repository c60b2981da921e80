"""Leaves that need no ROS: constants, timers, blackboard reads and writes, logging,
and the scripted ``status_queue`` used by examples and tests."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

from bt_ros.blackboard import (
    INT_HIGH,
    INT_LOW,
    MISSING,
    SCALARS,
    BlackboardValueError,
    Stamp,
    Watch,
    refused,
    same_value,
)
from bt_ros.bounds import encodable
from bt_ros.clock import EPSILON
from bt_ros.expressions import EvaluationError, Expression
from bt_ros.fields import ASSIGNMENTS, EXPRESSION, SECONDS, STATUS, STATUS_LIST, STRING, TEMPLATE, Field
from bt_ros.node import Context, Leaf, Node
from bt_ros.spec import NodeKind, Problem, specs_of
from bt_ros.status import FAILURE, RUNNING, SUCCESS, Status
from bt_ros.templates import MAX_LOG_LENGTH, Template, shown

#: Newer than every revision: a ``set`` that watches it runs on every tick (it
#: remembers the blackboard's revision, never this).
_EVERY_TIME = Stamp(2**62)


class AlwaysSuccess(Node):
    """Returns SUCCESS."""

    KIND = "always_success"
    NEVER_RUNNING = True

    def tick(self) -> Status:
        self.status = SUCCESS
        return SUCCESS


class AlwaysFailure(Node):
    """Returns FAILURE."""

    KIND = "always_failure"
    NEVER_RUNNING = True

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.reason = "always_failure"  # set once: nothing else ever changes it

    def tick(self) -> Status:
        self.status = FAILURE
        return FAILURE


class Wait(Leaf):
    """RUNNING until ``seconds`` have passed since activation, then SUCCESS."""

    KIND = "wait"
    FIELDS = (SECONDS,)

    def __init__(self, name: str, seconds: float) -> None:
        super().__init__(name)
        self.seconds = seconds
        self.until = 0.0

    def on_start(self) -> Status:
        self.until = self.ctx.clock() + self.seconds - EPSILON
        self.ctx.request_tick_at(self.until)
        return self.on_running()

    def on_running(self) -> Status:
        return SUCCESS if self.ctx.clock() >= self.until else RUNNING

    def details(self) -> str:
        return f"{self.seconds:g} s"


class Check(Node):
    """SUCCESS when ``expr`` holds over the blackboard, else FAILURE; never RUNNING.

    Expressions are pure (no clock, no randomness, the same error for the same
    values), so while no key the expression reads has changed since the last
    evaluation (their :class:`~bt_ros.blackboard.Stamp`) the outcome, status and
    reason, is the last one and the expression is not evaluated again.
    """

    KIND = "check"
    NEVER_RUNNING = True
    FIELDS = (Field("expr", EXPRESSION, "Condition over the blackboard.", required=True),)

    def __init__(self, name: str, expr: Expression) -> None:
        super().__init__(name)
        self.expr = expr

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._bb = bb = ctx.blackboard
        self._data = bb.data
        self._fn = self.expr.compiled  # Expression.holds without its frame
        self._false = f"{self.expr.source!r} is false"
        #: The memo: what it watches, the revision of the newest change of the keys
        #: read when it last evaluated, and the outcome then.
        self._stamp = bb.stamp_of(self.expr.names)
        self._seen = -1
        self._outcome = FAILURE
        self._why: str | None = None

    def tick(self) -> Status:
        changed = self._stamp.rev
        if changed > self._seen:  # a key read changed: Expression.holds, inline
            self._seen = changed
            try:
                ok = self._fn(self._data)
                if ok is not True and ok is not False:
                    ok = bool(ok)  # a value without a truth value (numpy array) raises: FAILURE
            except Exception as exc:  # noqa: BLE001 - as Expression.holds: every failure is an EvaluationError
                self.reason = self._why = str(self.expr.failure(exc))
                self.status = self._outcome = FAILURE
                if isinstance(exc, (MemoryError, RecursionError)):  # not a function of the values
                    self._seen = -1
                return FAILURE
            if ok:
                self.reason = self._why = None
                self.status = self._outcome = SUCCESS
                return SUCCESS
            self.reason = self._why = self._false
            self.status = self._outcome = FAILURE
            return FAILURE
        self.reason = self._why
        status = self.status = self._outcome
        return status

    def details(self) -> str:
        return self.expr.source


class SetValues(Node):
    """Writes blackboard keys; each value is an expression or a literal.

    All values are computed before any is written, so ``{a: "b", b: "a"}`` swaps.
    FAILURE (and nothing written) if one cannot be evaluated.
    """

    KIND = "set"
    NEVER_RUNNING = True
    FIELDS = (
        Field("values", ASSIGNMENTS, "key: expression (strings) or literal (other values).", required=True),
    )

    @classmethod
    def writes(cls, values: dict) -> set[str]:
        return set(values.get("values", {}))

    def __init__(self, name: str, values: Mapping[str, Expression | Any]) -> None:
        super().__init__(name)
        self.values = dict(values)
        self._one = next(iter(self.values.items())) if len(self.values) == 1 else None
        one = self._one[1] if self._one is not None else None
        #: The one value's bare evaluator (None: a literal or several values).
        self._one_fn = one.compiled if one.__class__ is Expression else None
        self._key = self._one[0] if self._one is not None else ""

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._bb = bb = ctx.blackboard
        self._data = bb.data
        reads: set[str] = set()
        for value in self.values.values():
            if isinstance(value, Expression):
                reads |= value.names
        # The memo watches the keys read and the keys written (as in Check). ``x: "x + 1"``
        # changes x on every run: it runs every time.
        self._stamp: Watch
        self._key_stamp: Watch
        if reads & self.values.keys():
            self._stamp = self._key_stamp = _EVERY_TIME
        else:
            self._stamp = bb.stamp_of(reads)
            self._key_stamp = bb.stamp_of(self.values)
        #: The stamp of the one key (what Blackboard.set moves, inline below).
        self._written = bb.stamp(self._key) if self._one is not None else Stamp()
        self._seen = -1
        self._outcome = FAILURE
        self._why: str | None = None

    def tick(self) -> Status:
        """While no key read or written changed since the last run, running again
        would write the values the keys already hold (a no-op, see
        :func:`~bt_ros.blackboard.same_value`) or fail the same way: the last outcome
        is returned without evaluating."""
        seen = self._seen
        if self._stamp.rev > seen or self._key_stamp.rev > seen:
            fn = self._one_fn
            if fn is None:
                return self._run()
            # the commonest case: one key, an expression; no dict, no extra frames
            key = self._key
            data = self._data
            try:
                result = fn(data)
            except Exception as exc:  # noqa: BLE001 - as Expression.evaluate
                self.reason = f"cannot set {key!r}: {self._one[1].failure(exc)}"  # type: ignore[index]
                return self._done(FAILURE, not isinstance(exc, (MemoryError, RecursionError)))
            cls = result.__class__
            # The bounds Blackboard.set enforces; a small int (a counter) needs no call.
            if cls is not int or not INT_LOW < result < INT_HIGH:
                error = refused(key, result)
                if error is not None:
                    self.reason = f"cannot set {key!r}: its value {error.problem}"
                    return self._done(FAILURE, True)
            # Blackboard.set's write, inline: a value same_value as the current one is
            # no change, and a rerun would find the same: remembered. After a change it
            # is remembered when writing it again would be none (not a NaN, a list).
            bb = self._bb
            try:
                old = data[key]
            except KeyError:
                old = MISSING
            if old.__class__ is cls and cls in SCALARS and old == result and (
                cls is not float or same_value(old, result)
            ):
                self._seen = bb.rev
            else:
                data[key] = result
                bb.rev = self._written.rev = revision = bb.rev + 1
                self._seen = revision if same_value(result, result) else -1  # not a NaN, a list
            # (self._why is self.reason already: a success leaves the reason as it was)
            self.status = self._outcome = SUCCESS
            return SUCCESS
        self.reason = self._why
        status = self.status = self._outcome
        return status

    def _done(self, status: Status, repeatable: bool) -> Status:
        """Set and return ``status``; remember it when a rerun would repeat it."""
        self._seen = self._bb.rev if repeatable else -1
        self._why = self.reason
        self.status = self._outcome = status
        return status

    def _run(self) -> Status:
        """Several values or one literal: through Blackboard.set / update."""
        bb = self._bb
        key = ""
        try:
            if self._one is not None:  # one literal value, without building a dict
                key, value = self._one
                bb.set(key, value)
                repeatable = same_value(value, value)
            else:
                results = {}
                for key, value in self.values.items():
                    results[key] = value.evaluate(self._data) if isinstance(value, Expression) else value
                bb.update(results)
                repeatable = all(same_value(value, value) for value in results.values())
        except BlackboardValueError as exc:
            self.reason = f"cannot set {exc.key!r}: its value {exc.problem}"
            return self._done(FAILURE, True)
        except EvaluationError as exc:
            self.reason = f"cannot set {key!r}: {exc}"
            return self._done(FAILURE, not isinstance(exc.__cause__, (MemoryError, RecursionError)))
        return self._done(SUCCESS, repeatable)

    def details(self) -> str:
        return ", ".join(
            f"{k} = {v.source if isinstance(v, Expression) else repr(v)}"
            for k, v in self.values.items()
        )


class Log(Node):
    """Writes ``message`` (``${expr}`` substituted) to the logger; SUCCESS."""

    KIND = "log"
    NEVER_RUNNING = True
    LEVELS = ("debug", "info", "warning", "error")
    FIELDS = (
        Field("message", TEMPLATE, "Text; ${expr} is replaced by its value.", required=True),
        Field("level", STRING, "Log level.", default="info", choices=LEVELS),
    )

    def __init__(self, name: str, message: Template, level: str = "info") -> None:
        super().__init__(name)
        self.message = message
        self.level = level

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._data = ctx.blackboard.data
        self._emit = getattr(ctx.logger, self.level)

    def tick(self) -> Status:
        try:
            text = self.message.render_text(self._data, limit=MAX_LOG_LENGTH)
        except EvaluationError as exc:
            text = shown(f"{self.message.text} (cannot substitute: {exc})", MAX_LOG_LENGTH)
        self._emit(encodable(text))  # a surrogate from a plugin's write: loggers refuse it
        self.status = SUCCESS
        return SUCCESS

    def details(self) -> str:
        return self.message.text


class StatusQueue(Node):
    """Returns the statuses of ``queue`` one per tick, then ``eventually`` forever.

    The position carries over across activations (like py_trees' StatusQueue), so a
    test can script "fail twice, then succeed" under a retry.
    """

    KIND = "status_queue"
    FIELDS = (
        Field("queue", STATUS_LIST, "Statuses returned one per tick.", required=True),
        Field("eventually", STATUS, "Returned once the queue is used up (default: its last)."),
    )

    @classmethod
    def check(cls, values: dict, n_children: int) -> list[Problem]:
        if not values.get("queue") and values.get("eventually") is None:
            return [Problem("an empty queue needs 'eventually'", "queue")]
        return []

    def __init__(
        self, name: str, queue: Sequence[Status], eventually: Status | None = None
    ) -> None:
        super().__init__(name)
        self.queue = tuple(queue)
        self.eventually = eventually if eventually is not None else self.queue[-1]
        self.position = 0

    def tick(self) -> Status:
        if self.position < len(self.queue):
            status = self.queue[self.position]
            self.position += 1
        else:
            status = self.eventually
        if status is FAILURE:
            self.reason = f"scripted FAILURE (tick {self.position})"
        self.status = status
        return status

    def details(self) -> str:
        return " ".join(s.name[0] for s in self.queue) + f" then {self.eventually.name}"


LEAVES: tuple[type[Node], ...] = (
    AlwaysSuccess,
    AlwaysFailure,
    Wait,
    Check,
    SetValues,
    Log,
    StatusQueue,
)

#: The specs the registry takes (see :mod:`bt_ros.spec`).
KINDS: tuple[NodeKind, ...] = specs_of(LEAVES)

"""Leaves that need no ROS: constants, timers, blackboard reads and writes, logging,
and the scripted ``status_queue`` used by examples and tests."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

from bt_ros.blackboard import BlackboardValueError, refused
from bt_ros.bounds import MAX_INT_BITS, encodable
from bt_ros.clock import EPSILON
from bt_ros.expressions import EvaluationError, Expression
from bt_ros.fields import ASSIGNMENTS, EXPRESSION, SECONDS, STATUS, STATUS_LIST, STRING, TEMPLATE, Field
from bt_ros.node import Context, Leaf, Node
from bt_ros.spec import NodeKind, Problem, specs_of
from bt_ros.status import FAILURE, RUNNING, SUCCESS, Status
from bt_ros.templates import MAX_LOG_LENGTH, Template, shown


class AlwaysSuccess(Node):
    """Returns SUCCESS."""

    KIND = "always_success"

    def tick(self) -> Status:
        self.status = SUCCESS
        return SUCCESS


class AlwaysFailure(Node):
    """Returns FAILURE."""

    KIND = "always_failure"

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
    """SUCCESS when ``expr`` holds over the blackboard, else FAILURE; never RUNNING."""

    KIND = "check"
    FIELDS = (Field("expr", EXPRESSION, "Condition over the blackboard.", required=True),)

    def __init__(self, name: str, expr: Expression) -> None:
        super().__init__(name)
        self.expr = expr

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._data = ctx.blackboard.data
        self._fn = self.expr.compiled  # Expression.holds without its frame

    def tick(self) -> Status:
        try:
            ok = self._fn(self._data)
            if ok is not True and ok is not False:
                ok = bool(ok)  # a value without a truth value (numpy array) raises: FAILURE
        except Exception as exc:  # noqa: BLE001 - as Expression.holds: every failure is an EvaluationError
            self.reason = str(self.expr.failure(exc))
            self.status = FAILURE
            return FAILURE
        if ok:
            self.reason = None
            self.status = SUCCESS
            return SUCCESS
        self.reason = f"{self.expr.source!r} is false"
        self.status = FAILURE
        return FAILURE

    def details(self) -> str:
        return self.expr.source


class SetValues(Node):
    """Writes blackboard keys; each value is an expression or a literal.

    All values are computed before any is written, so ``{a: "b", b: "a"}`` swaps.
    FAILURE (and nothing written) if one cannot be evaluated.
    """

    KIND = "set"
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

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._bb = ctx.blackboard

    def tick(self) -> Status:
        bb = self._bb
        data = bb.data
        fn = self._one_fn
        if fn is not None:  # the commonest case: one key, an expression; no dict, no extra frames
            key, expr = self._one  # type: ignore[misc]
            try:
                result = fn(data)
            except Exception as exc:  # noqa: BLE001 - as Expression.evaluate
                self.reason = f"cannot set {key!r}: {expr.failure(exc)}"
                self.status = FAILURE
                return FAILURE
            # The bounds Blackboard.set enforces; a small int (a counter) needs no call.
            if result.__class__ is not int or result.bit_length() > MAX_INT_BITS:
                error = refused(key, result)
                if error is not None:
                    self.reason = f"cannot set {key!r}: its value {error.problem}"
                    self.status = FAILURE
                    return FAILURE
            data[key] = result
            bb.revision += 1
            self.status = SUCCESS
            return SUCCESS
        key = ""
        try:
            if self._one is not None:  # one literal value, without building a dict
                key, value = self._one
                error = refused(key, value)  # the bounds Blackboard.set enforces, inline
                if error is not None:
                    raise error
                data[key] = value
                bb.revision += 1
            else:
                results = {}
                for key, value in self.values.items():
                    results[key] = value.evaluate(data) if isinstance(value, Expression) else value
                bb.update(results)
        except BlackboardValueError as exc:
            self.reason = f"cannot set {exc.key!r}: its value {exc.problem}"
            self.status = FAILURE
            return FAILURE
        except EvaluationError as exc:
            self.reason = f"cannot set {key!r}: {exc}"
            self.status = FAILURE
            return FAILURE
        self.status = SUCCESS
        return SUCCESS

    def details(self) -> str:
        return ", ".join(
            f"{k} = {v.source if isinstance(v, Expression) else repr(v)}"
            for k, v in self.values.items()
        )


class Log(Node):
    """Writes ``message`` (``${expr}`` substituted) to the logger; SUCCESS."""

    KIND = "log"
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

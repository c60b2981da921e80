"""Ordered blackboard assignments: the ``script`` leaf and its ``steps`` field type.

``set`` computes every value before it writes any (so ``{a: "b", b: "a"}`` swaps);
a BehaviorTree.CPP ``Script`` (``a := 1; b := a + 1``) needs each statement to see
the ones before it. ``script`` runs its steps in order, each written at once:

.. code-block:: yaml

    script: {steps: [{a: "1"}, {b: "a + 1"}]}   # b is 2

API: :data:`STEPS` (the field type, also used by the ``pre_post`` kind's ``on_success``
etc.), :class:`Steps` (the converted value: ``items``, ``names``, ``keys``, ``run``),
:class:`Script` (the kind ``script``) and :data:`KINDS`.
"""
from __future__ import annotations

from typing import Any

from bt_ros.blackboard import Blackboard, BlackboardValueError, Stamp, Watch, same_value
from bt_ros.expressions import EvaluationError, Expression, ExpressionError, compile_expression
from bt_ros.fields import Field, FieldError, FieldType, check_key
from bt_ros.node import Context, Node
from bt_ros.spec import NodeKind, specs_of
from bt_ros.status import FAILURE, SUCCESS, Status

#: Steps in one list: a script is a few statements, not a program.
MAX_STEPS = 100
#: Newer than every revision: a script that watches it runs on every tick.
_EVERY_TIME = Stamp(2**62)


class Steps:
    """Checked steps: ``(key, Expression or literal)`` pairs, run in order."""

    __slots__ = ("items", "names", "keys")

    def __init__(self, items: list[tuple[str, Any]]) -> None:
        self.items = tuple(items)
        self.keys = frozenset(key for key, _ in items)
        # Names read before this list writes them (the loader checks these against the
        # blackboard and other nodes' writes; a key written by an earlier step is known).
        names: set[str] = set()
        written: set[str] = set()
        for key, value in items:
            if isinstance(value, Expression):
                names |= value.names - written
            written.add(key)
        self.names = frozenset(names)

    def run(self, blackboard: Blackboard) -> str | None:
        """Write each step in order; None, or why a step failed (the ones before it stay
        written, as in BehaviorTree.CPP)."""
        return self.attempt(blackboard)[0]

    def attempt(self, blackboard: Blackboard) -> tuple[str | None, bool]:
        """:meth:`run`, and whether its outcome is a function of the values (False
        after running out of memory or stack)."""
        data = blackboard.data
        for key, value in self.items:
            try:
                result = value.evaluate(data) if isinstance(value, Expression) else value
                blackboard.set(key, result)
            except BlackboardValueError as exc:
                return f"cannot set {key!r}: its value {exc.problem}", True
            except EvaluationError as exc:
                return f"cannot set {key!r}: {exc}", not isinstance(exc.__cause__, (MemoryError, RecursionError))
        return None, True

    def text(self) -> str:
        return "; ".join(
            f"{key} = {value.source if isinstance(value, Expression) else repr(value)}"
            for key, value in self.items
        )


def _steps(value: Any) -> Steps:
    """``[{key: value}, ...]``: strings are expressions, other values literals."""
    if not isinstance(value, list) or not value:
        raise FieldError("expected a non-empty list of {key: value} steps")
    if len(value) > MAX_STEPS:
        raise FieldError(f"more than {MAX_STEPS} steps")
    items: list[tuple[str, Any]] = []
    for index, step in enumerate(value):
        if not isinstance(step, dict) or len(step) != 1:
            raise FieldError(f"step {index + 1}: expected one {{key: value}} mapping")
        ((key, item),) = step.items()
        try:
            check_key(key)
        except FieldError as exc:
            raise FieldError(f"step {index + 1}: {exc.message}") from None
        if isinstance(item, str):
            try:
                item = compile_expression(item)
            except ExpressionError as exc:
                raise FieldError(f"step {index + 1} ({key!r}): {exc}") from None
        items.append((key, item))
    return Steps(items)


STEPS = FieldType(
    "steps",
    _steps,
    {
        "type": "array",
        "minItems": 1,
        "maxItems": MAX_STEPS,
        "items": {
            "type": "object", "minProperties": 1, "maxProperties": 1,
            "propertyNames": {"pattern": "^[A-Za-z][A-Za-z0-9_]*$"},
        },
    },
)


class Script(Node):
    """Writes blackboard keys in order, each step seeing the ones before; SUCCESS.

    FAILURE with the reason when a step cannot be evaluated or written; the steps
    before it stay written (BehaviorTree.CPP's ``Script`` behaves the same way).
    """

    KIND = "script"
    NEVER_RUNNING = True
    FIELDS = (Field("steps", STEPS, "[{key: value}, ...] written in order (strings are expressions).", required=True),)

    @classmethod
    def writes(cls, values: dict) -> set[str]:
        steps = values.get("steps")
        return set(steps.keys) if isinstance(steps, Steps) else set()

    def __init__(self, name: str, steps: Steps) -> None:
        super().__init__(name)
        self.steps = steps

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._bb = bb = ctx.blackboard
        # The memo of ``set``: while no key read or written changed, a rerun would write
        # what the keys hold and fail (or not) the same way. Only for steps whose values
        # read no key the script writes, each key written once.
        reads: set[str] = set()
        for _, value in self.steps.items:
            if isinstance(value, Expression):
                reads |= value.names
        self._stamp: Watch
        self._key_stamp: Watch
        if reads & self.steps.keys or len(self.steps.keys) < len(self.steps.items):
            self._stamp = self._key_stamp = _EVERY_TIME
        else:
            self._stamp = bb.stamp_of(reads)
            self._key_stamp = bb.stamp_of(self.steps.keys)
        self._seen = -1
        self._outcome = FAILURE
        self._why: str | None = None

    def tick(self) -> Status:
        seen = self._seen
        if self._stamp.rev > seen or self._key_stamp.rev > seen:
            bb = self._bb
            problem, repeatable = self.steps.attempt(bb)
            status = SUCCESS if problem is None else FAILURE
            self.reason = self._why = problem
            self.status = self._outcome = status
            data = bb.data
            # Remembered when writing the same values again would change nothing.
            repeatable = repeatable and all(
                key not in data or same_value(data[key], data[key]) for key in self.steps.keys
            )
            self._seen = bb.rev if repeatable else -1
            return status
        self.reason = self._why
        status = self.status = self._outcome
        return status

    def details(self) -> str:
        return self.steps.text()


#: The specs the registry takes (see :mod:`bt_ros.spec`).
KINDS: tuple[NodeKind, ...] = specs_of((Script,))

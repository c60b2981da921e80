"""Controls that choose a branch: ``switch``, ``if_then_else`` and ``while_do_else``.

Each follows BehaviorTree.CPP 4.8's node of the same name (``Switch2``..``Switch6``,
``IfThenElse``, ``WhileDoElse``) tick by tick; the differential tests in
``test/test_btcpp_kinds.py`` run both engines side by side. API: the classes and
:data:`KINDS` (their specs, registered as built-ins).

.. code-block:: yaml

    switch: {variable: "mode", cases: [dock, "explore"], children: [a, b, otherwise]}
    if_then_else: [{check: "door_open"}, {subtree: go_through}, {subtree: open_door}]
    while_do_else: [{check: "battery > 0.2"}, {subtree: work}, {subtree: recharge}]
"""
from __future__ import annotations

import math
import re
from typing import Any
from typing import Sequence as Seq

from bt_ros.expressions import EvaluationError, Expression
from bt_ros.fields import EXPRESSION, Field, FieldError, FieldType
from bt_ros.node import Context, Control, Node
from bt_ros.spec import NodeKind, Problem, specs_of
from bt_ros.status import FAILURE, RUNNING, SKIPPED, SUCCESS, Status, skipped

#: BehaviorTree.CPP has Switch2..Switch6; more cases are allowed here, within reason.
MAX_CASES = 100


def _cases(value: Any) -> tuple[Any, ...]:
    if not isinstance(value, list) or not value:
        raise FieldError("expected a non-empty list of case values")
    if len(value) > MAX_CASES:
        raise FieldError(f"more than {MAX_CASES} cases")
    for index, case in enumerate(value):
        if not isinstance(case, (str, int, float)) or (isinstance(case, float) and not math.isfinite(case)):
            raise FieldError(f"case {index + 1}: expected a string, number or boolean")
    return tuple(value)


CASES = FieldType(
    "cases", _cases,
    {"type": "array", "minItems": 1, "maxItems": MAX_CASES,
     "items": {"type": ["string", "number", "boolean"]}},
)

_INTEGER = re.compile(r"[+-]?\d+")
_REAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return value if isinstance(value, str) else str(value)


def _number(text: str, pattern: re.Pattern[str]) -> float | None:
    return float(text) if len(text) < 400 and pattern.fullmatch(text.strip()) else None


def matches(value: Any, case: Any) -> bool:
    """BehaviorTree.CPP's ``CheckStringEquality``: equal as text, else as integers,
    else as real numbers (``2``, ``"2"`` and ``2.0`` match each other)."""
    left, right = _text(value), _text(case)
    if left == right:
        return True
    for pattern in (_INTEGER, _REAL):
        a, b = _number(left, pattern), _number(right, pattern)
        if a is not None and b is not None:
            return a == b
    return False


class Switch(Control):
    """Ticks the child whose case equals ``variable``, else the last child (the default).

    ``cases`` holds N values for the first N children; a switch has N + 1 children.
    The variable is read on every tick: when it changes while a case runs, that child
    is halted and the new case ticked. A variable that cannot be read picks the default.
    """

    KIND = "switch"
    RUNNING_FROM_CHILDREN = True
    FIELDS = (
        Field("variable", EXPRESSION, "The value to match (an expression, usually a key).", required=True),
        Field("cases", CASES, "Case values, one per child before the default.", required=True),
    )

    @classmethod
    def check(cls, values: dict, n_children: int) -> list[Problem]:
        cases = values.get("cases")
        if cases is not None and n_children != len(cases) + 1:
            return [Problem(f"a switch with {len(cases)} cases needs {len(cases) + 1} children "
                            f"(one per case, then the default), got {n_children}")]
        return []

    def __init__(self, name: str, children: Seq[Node], variable: Expression, cases: tuple[Any, ...]) -> None:
        super().__init__(name, children)
        self.variable = variable
        self.cases = tuple(cases)
        self.running: int | None = None

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._data = ctx.blackboard.data
        # The memo of ``check``: the case is chosen again only after a key the variable reads changed.
        self._stamp = ctx.blackboard.stamp_of(self.variable.names)
        self._seen = -1
        self._chosen = len(self.cases)

    def choose(self) -> int:
        changed = self._stamp.rev
        if changed <= self._seen:
            return self._chosen
        self._seen = changed
        try:
            value = self.variable.evaluate(self._data)
        except EvaluationError as exc:
            if isinstance(exc.__cause__, (MemoryError, RecursionError)):  # not a function of the values
                self._seen = -1
            self._chosen = len(self.cases)  # BT.CPP: no variable, the default
            return self._chosen
        self._chosen = next((i for i, case in enumerate(self.cases) if matches(value, case)), len(self.cases))
        return self._chosen

    def tick(self) -> Status:
        match = self.choose()
        if self.running is not None and self.running != match:
            self.children[self.running].halt()
        self.index = match
        status = self.children[match].tick()
        self.running = match if status is RUNNING else None
        if status is SKIPPED:
            return skipped(self)
        self.status = status
        return status

    def on_halt(self) -> None:
        self.running = None

    def child_active(self, index: int) -> bool:
        return index == self.index

    def details(self) -> str:
        return f"{self.variable.source}: " + ", ".join(repr(c) for c in self.cases) + ", default"


def _two_or_three(kind: str, branch: str, n_children: int) -> list[Problem]:
    if n_children in (2, 3):
        return []
    return [Problem(f"{kind} takes 2 or 3 children (condition, {branch}, optional else), got {n_children}")]


class IfThenElse(Control):
    """Ticks the first child; SUCCESS runs the second, FAILURE the third (or fails).

    The condition is ticked once per activation: while the chosen branch runs, later
    ticks go to that branch only. Without a third child a failed condition fails.
    """

    KIND = "if_then_else"

    @classmethod
    def check(cls, values: dict, n_children: int) -> list[Problem]:
        return _two_or_three(cls.KIND, "then", n_children)

    def __init__(self, name: str, children: Seq[Node]) -> None:
        super().__init__(name, children)
        self.branch = 0  # 0 while the condition decides, then 1 or 2

    def tick(self) -> Status:
        if self.status is not RUNNING:
            self.branch = 0
            self.reason = None
        if self.branch == 0:
            self.index = 0
            condition = self.children[0].tick()
            if condition is RUNNING:
                self.status = RUNNING
                return RUNNING
            if condition is SUCCESS:
                self.branch = 1
            elif condition is FAILURE and len(self.children) == 3:
                self.branch = 2
            elif condition is FAILURE:
                self.reason = f"condition {self.children[0].name} failed (no else branch)"
                self.status = FAILURE
                return FAILURE
            else:  # BT.CPP raises "Something unexpected happened in IfThenElseNode"
                self.reason = f"condition {self.children[0].name} was skipped"
                self.status = FAILURE
                return FAILURE
        self.index = self.branch
        status = self.children[self.branch].tick()
        if status is SKIPPED:
            return skipped(self)
        self.status = status
        return status

    def child_active(self, index: int) -> bool:
        return index == 0 or index == self.index

    def details(self) -> str:
        return ("then", "else")[self.branch - 1] if self.branch and self.status is RUNNING else ""


class WhileDoElse(Control):
    """Ticks the first child on every tick; while it succeeds the second child runs,
    while it fails the third (or FAILURE); switching halts the other branch.

    A RUNNING condition returns RUNNING and leaves a running branch as it is.
    """

    KIND = "while_do_else"

    @classmethod
    def check(cls, values: dict, n_children: int) -> list[Problem]:
        return _two_or_three(cls.KIND, "do", n_children)

    def __init__(self, name: str, children: Seq[Node]) -> None:
        super().__init__(name, children)
        self.branch = 0

    def tick(self) -> Status:
        children = self.children
        self.reason = None
        self.index = 0
        condition = children[0].tick()
        if condition is RUNNING:
            self.status = RUNNING
            return RUNNING
        if condition is SUCCESS:
            if len(children) == 3 and children[2].status is RUNNING:
                children[2].halt()
            self.index = self.branch = 1
            status = children[1].tick()
        elif condition is FAILURE and len(children) == 3:
            if children[1].status is RUNNING:
                children[1].halt()
            self.index = self.branch = 2
            status = children[2].tick()
        elif condition is FAILURE:
            if children[1].status is RUNNING:  # BT.CPP: resetChildren() halts it
                children[1].halt()
            self.branch = 0
            self.reason = f"condition {children[0].name} failed (no else branch)"
            status = FAILURE
        else:  # BT.CPP returns IDLE here, which its parents refuse
            self.halt_running_children(1)
            self.branch = 0
            self.reason = f"condition {children[0].name} was skipped"
            status = FAILURE
        if status is SKIPPED:
            return skipped(self)
        self.status = status
        return status

    def child_active(self, index: int) -> bool:
        return index == 0 or index == self.branch

    def details(self) -> str:
        return ("do", "else")[self.branch - 1] if self.branch and self.status is RUNNING else ""


CONDITIONALS: tuple[type[Control], ...] = (Switch, IfThenElse, WhileDoElse)

#: The specs the registry takes (see :mod:`bt_ros.spec`).
KINDS: tuple[NodeKind, ...] = specs_of(CONDITIONALS)

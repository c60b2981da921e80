"""Conditions in front of and scripts behind a node: ``precondition`` and ``pre_post``.

``pre_post`` is how bt_ros writes BehaviorTree.CPP's pre/post-condition attributes,
which BT.CPP allows on any node (``_failureIf``, ``_successIf``, ``_skipIf``,
``_while``, ``_onSuccess``, ``_onFailure``, ``_post``, ``_onHalted``): a decorator
around that node, with BT.CPP 4.8's order and semantics (``TreeNode::executeTick``).
Skipping returns :data:`~bt_ros.status.SKIPPED`, which parents do not count.

.. code-block:: yaml

    pre_post:
      skip_if: "battery > 0.9"          # _skipIf
      on_success: [{charged: "true"}]   # _onSuccess (ordered steps, like ``script``)
      child: {subtree: recharge}
    precondition: {if: "door_open", else: FAILURE, child: {subtree: go_through}}

API: :class:`Precondition`, :class:`PrePost`, :data:`KINDS` (registered as built-ins).
"""
from __future__ import annotations

from typing import Any

from bt_ros.blackboard import Held
from bt_ros.expressions import Expression
from bt_ros.fields import BOOLEAN, EXPRESSION, STRING, Field
from bt_ros.node import Context, Decorator, Node
from bt_ros.scripts import STEPS, Steps
from bt_ros.spec import NodeKind, Problem, specs_of
from bt_ros.status import BY_NAME, FAILURE, RUNNING, SKIPPED, SUCCESS, Status, skipped

_ELSE = ("FAILURE", "SUCCESS", "RUNNING", "SKIPPED")


class Precondition(Decorator):
    """Ticks the child only if ``if`` holds when it starts; else returns ``else``.

    As BehaviorTree.CPP's ``Precondition``: once the child runs, later ticks go on
    with it without checking again until it finishes. After a halt the condition is
    checked again; BT.CPP 4.8 goes on without checking (its flag survives the halt),
    which ``btcpp: true`` reproduces.
    """

    KIND = "precondition"
    FIELDS = (
        Field("if", EXPRESSION, "Checked before the child starts.", required=True, argument="condition"),
        Field("else", STRING, "Returned when it does not hold.", default="FAILURE", choices=_ELSE,
              argument="otherwise"),
        Field("btcpp", BOOLEAN, "BehaviorTree.CPP 4.8: after a halt, go on without checking.", default=False),
    )

    def __init__(self, name: str, child: Node, condition: Expression, otherwise: str = "FAILURE",
                 btcpp: bool = False) -> None:
        super().__init__(name, child)
        self.btcpp = btcpp
        self.condition = condition
        self.otherwise = BY_NAME[otherwise]
        self.started = False  # the child runs: no check until it finishes
        self.ticked = False

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._holds = Held(self.condition, ctx.blackboard)  # evaluated again only after an input changed

    def tick(self) -> Status:
        if not self.started:
            self.reason = None
            self.ticked = False
            held = self._holds()
            if isinstance(held, str):
                self.reason = held
                self.status = FAILURE
                return FAILURE
            self.started = held
            if not self.started:
                if self.otherwise is SKIPPED:
                    return skipped(self)
                if self.otherwise is FAILURE:
                    self.reason = f"precondition {self.condition.source!r} is false"
                self.status = self.otherwise
                return self.otherwise
        self.ticked = True
        status = self.child.tick()
        if status is SUCCESS or status is FAILURE:
            self.started = False
        if status is SKIPPED:
            return skipped(self)
        self.status = status
        return status

    def on_halt(self) -> None:
        if not self.btcpp:
            self.started = False

    def child_active(self, index: int) -> bool:
        return self.ticked

    def details(self) -> str:
        return f"if {self.condition.source}, else {self.otherwise.name}"


#: BT.CPP's order of evaluation (PreCond and PostCond enums).
_PRE = (("failure_if", "failure_if"), ("success_if", "success_if"), ("skip_if", "skip_if"), ("while", "while_"))
_POST = ("on_success", "on_failure", "post", "on_halted")


class PrePost(Decorator):
    """BehaviorTree.CPP's pre/post conditions on the child (``_skipIf`` and the rest).

    When the child is not running, in this order: ``failure_if`` true gives FAILURE,
    ``success_if`` true SUCCESS, ``skip_if`` true or ``while`` false SKIPPED, and the
    child is not ticked. While the child runs, ``while`` is checked before each tick
    and when false the child is halted (``on_halted`` runs) and it is SKIPPED.
    After a SUCCESS (the child's or ``success_if``'s) ``on_success`` runs, after a
    FAILURE ``on_failure``, then ``post`` after either. A condition or step that cannot
    be evaluated fails the node with the reason (BT.CPP throws).
    """

    KIND = "pre_post"
    FIELDS = (
        Field("failure_if", EXPRESSION, "_failureIf: FAILURE without ticking the child when it holds."),
        Field("success_if", EXPRESSION, "_successIf: SUCCESS without ticking the child when it holds."),
        Field("skip_if", EXPRESSION, "_skipIf: SKIPPED (not counted by the parent) when it holds."),
        Field("while", EXPRESSION, "_while: SKIPPED when false; halts a running child when it turns false.",
              argument="while_"),
        Field("on_success", STEPS, "_onSuccess: steps run after a SUCCESS."),
        Field("on_failure", STEPS, "_onFailure: steps run after a FAILURE."),
        Field("post", STEPS, "_post: steps run after SUCCESS or FAILURE."),
        Field("on_halted", STEPS, "_onHalted: steps run when the running child is halted."),
    )

    @classmethod
    def check(cls, values: dict, n_children: int) -> list[Problem]:
        if not values:
            return [Problem("pre_post needs at least one of " + ", ".join(f.name for f in cls.FIELDS))]
        return []

    @classmethod
    def writes(cls, values: dict) -> set[str]:
        return set().union(*(v.keys for v in values.values() if isinstance(v, Steps)))

    def __init__(
        self, name: str, child: Node, failure_if: Expression | None = None,
        success_if: Expression | None = None, skip_if: Expression | None = None,
        while_: Expression | None = None, on_success: Steps | None = None,
        on_failure: Steps | None = None, post: Steps | None = None, on_halted: Steps | None = None,
    ) -> None:
        super().__init__(name, child)
        self.failure_if, self.success_if, self.skip_if, self.while_ = failure_if, success_if, skip_if, while_
        self.on_success, self.on_failure, self.post, self.on_halted = on_success, on_failure, post, on_halted
        #: Whether the child was ticked in the current (or last) activation.
        self.ticked = False

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self._bb = bb = ctx.blackboard
        #: The preconditions given, in BT.CPP's order: (field, its memoised condition).
        self._checks = tuple(
            (field, Held(expression, bb)) for field, attribute in _PRE
            if (expression := getattr(self, attribute)) is not None
        )
        self._while = next((holds for field, holds in self._checks if field == "while"), None)

    def _pre(self) -> Status | str | None:
        """The status the preconditions decide (None: tick the child), or a reason."""
        for field, holds in self._checks:
            held = holds()
            if isinstance(held, str):
                return f"{field}: {held}"
            if field == "while":
                if not held:
                    return SKIPPED
            elif held:
                return {"failure_if": FAILURE, "success_if": SUCCESS, "skip_if": SKIPPED}[field]
        return None

    def tick(self) -> Status:
        result: Status | str | None
        if self.status is RUNNING:
            result = None
            if self._while is not None:
                held = self._while()
                if held is not True:
                    self.child.halt()
                    problem = self._run(self.on_halted)
                    if isinstance(held, str):
                        result = f"while: {held}"
                    else:
                        result = SKIPPED if problem is None else f"on_halted: {problem}"
        else:
            self.reason = None
            self.ticked = False
            result = self._pre()
        if result is None:
            self.ticked = True
            result = self.child.tick()
        if isinstance(result, str):
            return self._fail(result)
        if result is SUCCESS or result is FAILURE:
            problem = self._run(self.on_success if result is SUCCESS else self.on_failure) or self._run(self.post)
            if problem is not None:
                return self._fail(problem)
            if result is FAILURE and not self.ticked:
                self.reason = "failure_if holds"
        elif result is SKIPPED:
            return skipped(self)
        self.status = result
        return result

    def _fail(self, reason: str) -> Status:
        if self.child.status is RUNNING:
            self.child.halt()
        self.reason = reason
        self.status = FAILURE
        return FAILURE

    def _run(self, steps: Steps | None) -> str | None:
        return None if steps is None else steps.run(self._bb)

    def on_halt(self) -> None:
        problem = self._run(self.on_halted)
        if problem is not None:
            self.ctx.logger.warning(f"{self.path}: on_halted: {problem}")

    def child_active(self, index: int) -> bool:
        return self.ticked

    def details(self) -> str:
        parts: list[str] = []
        for field, attribute in _PRE:
            expression = getattr(self, attribute)
            if expression is not None:
                parts.append(f"{field} {expression.source}")
        for field in _POST:
            steps: Any = getattr(self, field)
            if steps is not None:
                parts.append(f"{field}: {steps.text()}")
        return "; ".join(parts)


CONDITIONS: tuple[type[Decorator], ...] = (Precondition, PrePost)

#: The specs the registry takes (see :mod:`bt_ros.spec`).
KINDS: tuple[NodeKind, ...] = specs_of(CONDITIONS)

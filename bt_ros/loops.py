"""``keep_running_until_failure``: BehaviorTree.CPP's KeepRunningUntilFailure decorator.

API: :class:`KeepRunningUntilFailure` and :data:`KINDS` (registered as a built-in).
"""
from __future__ import annotations

from bt_ros.node import Decorator
from bt_ros.spec import NodeKind, specs_of
from bt_ros.status import FAILURE, RUNNING, Status


class KeepRunningUntilFailure(Decorator):
    """RUNNING while the child succeeds or runs; FAILURE as soon as it fails.

    Each success starts a new run of the child on the next tick (as in
    BehaviorTree.CPP 4.8, and like ``repeat: {count: -1}`` until a failure). A
    skipped child leaves it RUNNING, as BT.CPP does.
    """

    KIND = "keep_running_until_failure"

    def tick(self) -> Status:
        status = self.child.tick()
        if status is FAILURE:
            self.reason = f"{self.child.name} failed"
            self.status = FAILURE
            return FAILURE
        self.reason = None  # SUCCESS, RUNNING or SKIPPED: keep going
        self.status = RUNNING
        return RUNNING


#: The specs the registry takes (see :mod:`bt_ros.spec`).
KINDS: tuple[NodeKind, ...] = specs_of((KeepRunningUntilFailure,))

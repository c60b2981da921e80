"""Node statuses.

``Status`` is an ``IntEnum`` so it prints nicely and serialises by name, but the hot
path never looks members up on the class: the members are bound to module globals
(``SUCCESS``, ``FAILURE``, ...) and compared with ``is``, which on CPython 3.11 is
about five times cheaper than ``Status.SUCCESS`` in a tight loop.
"""
from __future__ import annotations

from enum import IntEnum
from typing import Protocol


class Status(IntEnum):
    """The result of ticking a node (BehaviorTree.CPP v4 names)."""

    IDLE = 0
    """Not ticked in the current activation of its parent, or halted."""
    RUNNING = 1
    SUCCESS = 2
    FAILURE = 3
    SKIPPED = 4
    """Returned, never kept: a node whose ``skip_if``/``while`` (``pre_post``) skipped it,
    or a control all of whose children were skipped (BehaviorTree.CPP 4). Parents do not
    count a skipped child; the skipped node's own status stays IDLE."""

    def __str__(self) -> str:
        return self.name


IDLE = Status.IDLE
RUNNING = Status.RUNNING
SUCCESS = Status.SUCCESS
FAILURE = Status.FAILURE
SKIPPED = Status.SKIPPED

#: Statuses a leaf's tick may return (never IDLE; SKIPPED comes only from ``pre_post``
#: and passes up through the controls and decorators above it).
RESULTS = (RUNNING, SUCCESS, FAILURE)


def skipped(node: _HasStatus) -> Status:
    """``return skipped(self)``: keep the node IDLE, tell the parent SKIPPED."""
    node.status = IDLE
    return SKIPPED


class _HasStatus(Protocol):
    status: Status


#: Accepted spellings in tree files, mapped to members.
BY_NAME = {s.name: s for s in Status}


def parse_status(text: str, allowed: tuple[Status, ...] = RESULTS) -> Status:
    """Return the status spelled ``text`` (case-insensitive) or raise ``ValueError``."""
    status = BY_NAME.get(str(text).upper()) if isinstance(text, str) else None
    if status is None or status not in allowed:
        names = ", ".join(s.name for s in allowed)
        raise ValueError(f"{text!r} is not a status (expected one of {names})")
    return status

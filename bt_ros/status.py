"""Node statuses.

``Status`` is an ``IntEnum`` so it prints nicely and serialises by name, but the hot
path never looks members up on the class: the members are bound to module globals
(``SUCCESS``, ``FAILURE``, ...) and compared with ``is``, which on CPython 3.11 is
about five times cheaper than ``Status.SUCCESS`` in a tight loop.
"""
from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """The result of ticking a node (BehaviorTree.CPP v4 names)."""

    IDLE = 0
    """Not ticked in the current activation of its parent, or halted."""
    RUNNING = 1
    SUCCESS = 2
    FAILURE = 3

    def __str__(self) -> str:
        return self.name


IDLE = Status.IDLE
RUNNING = Status.RUNNING
SUCCESS = Status.SUCCESS
FAILURE = Status.FAILURE

#: Statuses a tick may return (never IDLE).
RESULTS = (RUNNING, SUCCESS, FAILURE)

#: Accepted spellings in tree files, mapped to members.
BY_NAME = {s.name: s for s in Status}


def parse_status(text: str, allowed: tuple[Status, ...] = RESULTS) -> Status:
    """Return the status spelled ``text`` (case-insensitive) or raise ``ValueError``."""
    status = BY_NAME.get(str(text).upper()) if isinstance(text, str) else None
    if status is None or status not in allowed:
        names = ", ".join(s.name for s in allowed)
        raise ValueError(f"{text!r} is not a status (expected one of {names})")
    return status

"""The blackboard: one key/value store per tree.

Unlike py_trees' process-global blackboard, each tree owns its own, so two trees in
one process (or a tree and its hot-reloaded successor) never share state by accident.
Reads are plain dict lookups (expressions evaluate against :attr:`Blackboard.data`
directly, and that dict keeps its identity for the tree's lifetime); writes go through
:meth:`Blackboard.set` / :meth:`Blackboard.update`, so observers can tell that
something changed without diffing, and so every value written is bounded
(:mod:`bt_ros.bounds`): a tree that feeds a value back into itself each tick fails
with a reason instead of exhausting memory.
"""
from __future__ import annotations

import copy
from typing import Any, Iterator, Mapping

from bt_ros.bounds import MAX_INT_BITS, MAX_TEXT_LENGTH, value_problem
from bt_ros.expressions import EvaluationError

__all__ = ["Blackboard", "BlackboardValueError"]

_PLAIN = frozenset({bool, float, type(None)})  # never over a limit: skip the call


class BlackboardValueError(EvaluationError):
    """A write refused: the value is over a limit or holds unencodable text.

    An EvaluationError, so every node that catches failed expressions (``set``,
    ``store:`` of ROS leaves) turns it into FAILURE with this reason.
    """

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"value of {key!r} {problem}", None)
        self.key = key
        self.problem = problem


def refused(key: str, value: Any) -> BlackboardValueError | None:
    """The error writing ``value`` to ``key`` would raise, or None when it may be written."""
    cls = value.__class__
    if cls in _PLAIN:
        return None
    if cls is int:  # the commonest writes (counters), without a call
        if value.bit_length() <= MAX_INT_BITS:
            return None
    elif cls is str and value.isascii() and len(value) <= MAX_TEXT_LENGTH:
        return None
    problem = value_problem(value)
    return None if problem is None else BlackboardValueError(key, problem)


class Blackboard:
    """Named values shared by the nodes of one tree."""

    __slots__ = ("data", "revision", "_initial")

    def __init__(self, initial: Mapping[str, Any] | None = None) -> None:
        self._initial = dict(initial or {})
        for key, value in self._initial.items():
            error = refused(key, value)
            if error is not None:  # the loader reports these with a position first
                raise ValueError(f"initial blackboard {error}")
        self.data: dict[str, Any] = copy.deepcopy(self._initial)
        #: Incremented on every write; lets publishers send snapshots only on change.
        self.revision = 0

    def get(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def set(self, key: str, value: Any) -> None:
        """Write one value; raises BlackboardValueError (nothing written) when refused."""
        if value.__class__ not in _PLAIN:
            error = refused(key, value)
            if error is not None:
                raise error
        self.data[key] = value
        self.revision += 1

    def update(self, values: Mapping[str, Any]) -> None:
        """Write several values at once: all of them, or (BlackboardValueError) none."""
        if values:
            for key, value in values.items():
                if value.__class__ not in _PLAIN:
                    error = refused(key, value)
                    if error is not None:
                        raise error
            self.data.update(values)
            self.revision += 1

    def reset(self) -> None:
        """Return to the values the tree file declared."""
        self.data.clear()  # keep the dict's identity: nodes hold on to it
        self.data.update(copy.deepcopy(self._initial))
        self.revision += 1

    def __contains__(self, key: object) -> bool:
        return key in self.data

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    def __repr__(self) -> str:
        return f"Blackboard({self.data!r})"

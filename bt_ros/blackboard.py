"""The blackboard: one key/value store per tree.

Unlike py_trees' process-global blackboard, each tree owns its own, so two trees in
one process (or a tree and its hot-reloaded successor) never share state by accident.
Reads are plain dict lookups (expressions evaluate against :attr:`Blackboard.data`
directly, and that dict keeps its identity for the tree's lifetime); writes go through :meth:`Blackboard.set` so observers can tell that
something changed without diffing.
"""
from __future__ import annotations

import copy
from typing import Any, Iterator, Mapping


class Blackboard:
    """Named values shared by the nodes of one tree."""

    __slots__ = ("data", "revision", "_initial")

    def __init__(self, initial: Mapping[str, Any] | None = None) -> None:
        self._initial = dict(initial or {})
        self.data: dict[str, Any] = copy.deepcopy(self._initial)
        #: Incremented on every write; lets publishers send snapshots only on change.
        self.revision = 0

    def get(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def set(self, key: str, value: Any) -> None:
        self.data[key] = value
        self.revision += 1

    def update(self, values: Mapping[str, Any]) -> None:
        if values:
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

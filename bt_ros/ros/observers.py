"""Observers: what watches a running tree from inside the executor (recording, Groot2).

The executor calls each observer at four moments. An observer must be cheap and must
never block (hand work to a thread of its own); whatever it raises is logged once per
observer and the observer is dropped, so a broken recorder cannot stop the robot.
"""
from __future__ import annotations

from typing import Any, Protocol

from bt_ros.status import Status
from bt_ros.tree import Tree


class TreeObserver(Protocol):
    """What the executor calls; every method is optional to implement usefully."""

    def tree_installed(self, tree: Tree, path: str) -> None:
        """A tree was bound and will be ticked from now on (start-up or hot reload)."""

    def ticked(self, tree: Tree, status: Status) -> None:
        """One tick of ``tree`` ended with ``status`` (also after an error halted it)."""

    def halted(self, tree: Tree, why: str) -> None:
        """``tree`` was halted from outside (~/stop, shutdown, error); ``why`` says which."""

    def close(self) -> None:
        """The executor is shutting down: flush and release everything."""


class Observers:
    """The executor's list of observers, each call guarded."""

    def __init__(self, logger: Any) -> None:
        self._items: list[Any] = []
        self._log = logger

    def add(self, observer: Any) -> None:
        self._items.append(observer)

    def remove(self, observer: Any) -> None:
        if observer in self._items:
            self._items.remove(observer)

    def __bool__(self) -> bool:
        return bool(self._items)

    def __iter__(self) -> Any:
        return iter(list(self._items))

    def notify(self, method: str, *args: Any) -> None:
        for observer in list(self._items):
            hook = getattr(observer, method, None)
            if hook is None:
                continue
            try:
                hook(*args)
            except Exception as exc:  # noqa: BLE001 - an observer must never take the node down
                self._log.error(f"{type(observer).__name__}.{method} raised {type(exc).__name__}: {exc}; "
                                "it is switched off")
                self.remove(observer)

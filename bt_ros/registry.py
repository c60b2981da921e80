"""Which node kinds a tree file may use.

The loader looks every kind up here. Built-in kinds are always present; other
modules (the ROS leaves) and teams' own leaf classes add theirs, the latter through
the ``bt_ros.leaves`` entry-point group. A tree file can only name registered
kinds: it can never import Python by itself.
"""
from __future__ import annotations

import difflib
import logging
from importlib.metadata import entry_points
from typing import Iterable

from bt_ros.fields import Field
from bt_ros.node import Node

ENTRY_POINT_GROUP = "bt_ros.leaves"
_log = logging.getLogger("bt_ros")

#: Keys with a structural meaning; no kind may take them.
RESERVED = frozenset({"subtree", "children", "child", "name"})


class RegistryError(ValueError):
    """A node class that cannot be registered (bad KIND, FIELDS or category)."""


class Registry:
    """A mapping of kind names (and aliases) to node classes."""

    def __init__(self, classes: Iterable[type[Node]] = ()) -> None:
        self._kinds: dict[str, type[Node]] = {}
        self._aliases: dict[str, str] = {}
        for cls in classes:
            self.register(cls)

    def register(self, cls: type[Node], replace: bool = False) -> type[Node]:
        """Add ``cls`` under ``cls.KIND`` (and its ALIASES); usable as a decorator."""
        if not (isinstance(cls, type) and issubclass(cls, Node)):
            raise RegistryError(f"{cls!r} is not a bt_ros Node class")
        kind = cls.KIND
        if not isinstance(kind, str) or not kind.isidentifier() or kind in RESERVED or cls.KIND == Node.KIND:
            raise RegistryError(f"{cls.__qualname__}.KIND must be a new identifier, got {kind!r}")
        if cls.CATEGORY not in ("control", "decorator", "leaf"):
            raise RegistryError(f"{cls.__qualname__}.CATEGORY must be control, decorator or leaf")
        if not isinstance(cls.FIELDS, tuple) or not all(isinstance(f, Field) for f in cls.FIELDS):
            raise RegistryError(f"{cls.__qualname__}.FIELDS must be a tuple of bt_ros.fields.Field")
        names = [f.name for f in cls.FIELDS]
        if len(set(names)) != len(names):
            raise RegistryError(f"{cls.__qualname__}.FIELDS has a name twice")
        if RESERVED & set(names):
            raise RegistryError(f"{cls.__qualname__}.FIELDS may not use {sorted(RESERVED & set(names))}")
        for name in (kind, *cls.ALIASES):
            taken = self._kinds.get(self._aliases.get(name, name))
            if taken is not None and taken is not cls and not replace:
                raise RegistryError(f"kind {name!r} is already registered by {taken.__qualname__}")
        self._kinds[kind] = cls
        for alias in cls.ALIASES:
            self._aliases[alias] = kind
        return cls

    def get(self, kind: str) -> type[Node] | None:
        return self._kinds.get(self._aliases.get(kind, kind))

    def kinds(self) -> list[str]:
        return sorted(self._kinds)

    def names(self) -> list[str]:
        """Kinds and aliases: everything a file may write."""
        return sorted([*self._kinds, *self._aliases])

    def classes(self) -> list[type[Node]]:
        return [self._kinds[k] for k in self.kinds()]

    def suggest(self, kind: str) -> str | None:
        close = difflib.get_close_matches(str(kind), [*self.names(), "subtree"], n=1, cutoff=0.6)
        return close[0] if close else None

    def copy(self) -> "Registry":
        other = Registry()
        other._kinds = dict(self._kinds)
        other._aliases = dict(self._aliases)
        return other

    def load_entry_points(self) -> list[str]:
        """Register the leaf classes that installed packages offer; returns problems.

        An entry point names a Node subclass or an iterable of them. A plugin that
        fails to import or register is reported and skipped, never fatal.
        """
        problems: list[str] = []
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            try:
                obj = ep.load()
                for cls in obj if isinstance(obj, (list, tuple)) else [obj]:
                    if cls.CATEGORY != "leaf":
                        raise RegistryError(f"{cls.__qualname__} is not a leaf")
                    if self.get(cls.KIND) is not cls:
                        self.register(cls)
            except Exception as exc:  # noqa: BLE001 - a broken plugin must not break loading
                msg = f"entry point {ep.name!r} ({ep.value}) of {ENTRY_POINT_GROUP}: {exc}"
                _log.warning(msg)
                problems.append(msg)
        return problems


def builtin_classes() -> list[type[Node]]:
    from bt_ros.composites import CONTROLS
    from bt_ros.decorators import DECORATORS
    from bt_ros.leaves import LEAVES
    from bt_ros.state_machine import StateMachine

    return [*CONTROLS, StateMachine, *DECORATORS, *LEAVES]


_default: Registry | None = None


def default_registry() -> Registry:
    """Built-in kinds, the ROS kinds, and installed plugins."""
    global _default
    if _default is None:
        from bt_ros.ros.kinds import ros_classes  # imports no rclpy: types load lazily

        registry = Registry([*builtin_classes(), *ros_classes()])
        registry.load_entry_points()
        _default = registry
    return _default

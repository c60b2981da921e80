"""Which node kinds a tree file may use.

The loader looks every kind up here, as a :class:`~bt_ros.spec.NodeKind`. Built-in
kinds are always present; everything else arrives through the ``bt_ros.leaves``
entry-point group: the ROS kinds (bt_ros's own ``ros`` entry point) exactly like
teams' own leaves. A tree file can only name registered kinds: it can never import
Python by itself. This module imports nothing from :mod:`bt_ros.ros`.
"""
from __future__ import annotations

import logging
from dataclasses import replace as replace_field
from importlib.metadata import entry_points
from typing import Any, Iterable, Union

from bt_ros.fields import Field
from bt_ros.node import Node
from bt_ros.spec import Category, CreateFn, NodeKind, ParseFn, cannot_create, guard, spec_of
from bt_ros.suggest import closest

ENTRY_POINT_GROUP = "bt_ros.leaves"
_log = logging.getLogger("bt_ros")

#: Keys with a structural meaning; no kind may take them.
RESERVED = frozenset({"subtree", "children", "child", "name"})

#: What may be registered: a spec, or a Node subclass declared with class attributes.
KindSource = Union[NodeKind, "type[Node]"]


class RegistryError(ValueError):
    """A kind that cannot be registered (bad kind name, fields or category)."""


def as_spec(obj: Any, trusted: bool = False) -> NodeKind:
    """A NodeKind as is, or the spec of a Node subclass (see :func:`bt_ros.spec.spec_of`)."""
    if isinstance(obj, NodeKind):
        return obj
    if not (isinstance(obj, type) and issubclass(obj, Node)):
        raise RegistryError(f"{obj!r} is not a bt_ros NodeKind or Node class")
    try:
        return spec_of(obj, trusted=trusted)
    except TypeError as exc:
        raise RegistryError(str(exc)) from None


class Registry:
    """A mapping of kind names (and aliases) to node-kind specs."""

    def __init__(self, kinds: Iterable[KindSource] = ()) -> None:
        self._kinds: dict[str, NodeKind] = {}
        self._aliases: dict[str, str] = {}
        #: What each kind was registered from, so offering the same one twice is no clash.
        self._sources: dict[str, object] = {}
        for item in kinds:
            self.register(item, trusted=True)

    def register(self, item: KindSource, replace: bool = False, trusted: bool = False) -> NodeKind:
        """Add a kind under its name (and aliases); returns its spec.

        ``trusted`` is for bt_ros's own kinds; any other kind's nodes are built
        through :func:`bt_ros.spec.guard`, so a plugin node that raises or returns
        a non-status in ``tick`` fails instead of breaking ``Tree.tick()``.
        """
        spec = as_spec(item, trusted)
        what = spec.node_class.__qualname__ if spec.node_class is not None else f"kind {spec.kind!r}"
        kind = spec.kind
        if not isinstance(kind, str) or not kind.isidentifier() or kind in RESERVED or kind == Node.KIND:
            raise RegistryError(f"{what}: KIND must be a new identifier, got {kind!r}")
        if not isinstance(spec.category, Category):
            raise RegistryError(f"{what}: CATEGORY must be control, decorator or leaf")
        if not isinstance(spec.fields, tuple) or not all(isinstance(f, Field) for f in spec.fields):
            raise RegistryError(f"{what}: FIELDS must be a tuple of bt_ros.fields.Field")
        names = [f.name for f in spec.fields]
        if len(set(names)) != len(names):
            raise RegistryError(f"{what}: FIELDS has a name twice")
        if RESERVED & set(names):
            raise RegistryError(f"{what}: FIELDS may not use {sorted(RESERVED & set(names))}")
        if spec.parse is None and spec.create is cannot_create:
            raise RegistryError(f"{what} needs a create hook (or parse, for a kind that reads its own body)")
        for name in (kind, *spec.aliases):
            taken = self._kinds.get(self._aliases.get(name, name))
            if taken is not None and not self._offered_again(taken, item) and not replace:
                owner = taken.node_class.__qualname__ if taken.node_class is not None else "another spec"
                raise RegistryError(f"kind {name!r} is already registered by {owner}")
        if not trusted and isinstance(item, NodeKind):
            spec = replace_field(spec, create=_guarded_create(spec.create),
                                 parse=_guarded_parse(spec.parse) if spec.parse is not None else None)
        self._kinds[kind] = spec
        self._sources[kind] = item
        for alias in spec.aliases:
            self._aliases[alias] = kind
        return spec

    def _offered_again(self, taken: NodeKind, item: KindSource) -> bool:
        """The same kind offered twice (one class listed by two entry points) is no clash."""
        return self._sources.get(taken.kind) is item or (taken.node_class is not None and taken.node_class is item)

    def get(self, kind: str) -> NodeKind | None:
        return self._kinds.get(self._aliases.get(kind, kind))

    def kinds(self) -> list[str]:
        return sorted(self._kinds)

    def names(self) -> list[str]:
        """Kinds and aliases: everything a file may write."""
        return sorted([*self._kinds, *self._aliases])

    def specs(self) -> list[NodeKind]:
        return [self._kinds[k] for k in self.kinds()]

    def suggest(self, kind: str) -> str | None:
        return closest(kind, [*self.names(), "subtree"])

    def copy(self) -> Registry:
        other = Registry()
        other._kinds = dict(self._kinds)
        other._aliases = dict(self._aliases)
        other._sources = dict(self._sources)
        return other

    def load_entry_points(self, only: str | None = None) -> list[str]:
        """Register the kinds that installed packages offer; returns problems.

        An entry point names a NodeKind, a Node subclass, or an iterable of them
        (only leaves). A plugin that fails to import or register is reported and
        skipped, never fatal; the other kinds of the same entry point still count.
        ``only`` keeps the entry points of one distribution (``"bt_ros"``).
        """
        problems: list[str] = []
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            if only is not None and getattr(getattr(ep, "dist", None), "name", None) != only:
                continue
            try:
                obj = ep.load()
                items = list(obj) if isinstance(obj, (list, tuple, set, frozenset)) else [obj]
            except Exception as exc:  # noqa: BLE001 - a broken plugin must not break loading
                problems.append(self._plugin_problem(ep, exc))
                continue
            own = getattr(getattr(ep, "dist", None), "name", None) == "bt_ros"  # the ROS kinds
            for item in items:
                try:
                    spec = as_spec(item, trusted=own)
                    if spec.category is not Category.LEAF:
                        raise RegistryError(f"{spec.kind!r} is not a leaf")
                    self.register(item, trusted=own)
                except Exception as exc:  # noqa: BLE001
                    problems.append(self._plugin_problem(ep, exc))
        return problems

    @staticmethod
    def _plugin_problem(ep: Any, exc: Exception) -> str:
        msg = f"entry point {ep.name!r} ({ep.value}) of {ENTRY_POINT_GROUP}: {exc}"
        _log.warning(msg)
        return msg


def _guarded_parse(parse: ParseFn) -> ParseFn:
    def guarded(builder: Any, name: str, body: Any, mark: Any) -> Node | None:
        node = parse(builder, name, body, mark)
        return guard(node) if node is not None else None

    return guarded


def _guarded_create(create: CreateFn) -> CreateFn:
    def guarded(name: str, values: dict[str, Any], children: list[Node]) -> Node:
        return guard(create(name, values, children))

    return guarded


def builtin_kinds() -> list[NodeKind]:
    """The kinds that need nothing installed: controls, the state machine, decorators, leaves."""
    from bt_ros.composites import KINDS as CONTROLS
    from bt_ros.conditionals import KINDS as CONDITIONALS
    from bt_ros.conditions import KINDS as CONDITIONS
    from bt_ros.decorators import KINDS as DECORATORS
    from bt_ros.leaves import KINDS as LEAVES
    from bt_ros.loops import KINDS as LOOPS
    from bt_ros.scripts import KINDS as SCRIPTS
    from bt_ros.state_machine import KINDS as MACHINES

    return [*CONTROLS, *CONDITIONALS, *MACHINES, *DECORATORS, *CONDITIONS, *LOOPS, *LEAVES, *SCRIPTS]


#: Older name of :func:`builtin_kinds` (a Registry takes specs and classes alike).
builtin_classes = builtin_kinds

def shipped_registry() -> Registry:
    """bt_ros's own kinds (built-ins and its ``ros`` entry point), no third-party
    plugins: what the shipped tree.schema.json describes."""
    registry = Registry(builtin_kinds())
    registry.load_entry_points(only="bt_ros")
    return registry


_default: Registry | None = None


def default_registry() -> Registry:
    """Built-in kinds and every installed entry point (the ROS kinds among them)."""
    global _default
    if _default is None:
        registry = Registry(builtin_kinds())
        registry.load_entry_points()
        _default = registry
    return _default

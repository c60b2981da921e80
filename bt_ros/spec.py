"""What a node kind *is* for the loader, separate from the node that runs.

Every source of kinds (the built-ins, the state machine, the ROS kinds and teams'
plugins) reaches the :class:`~bt_ros.registry.Registry` as one :class:`NodeKind`:
its tree-file key, category, typed fields, the names its own expressions may use
besides the blackboard (``locals``), and the hooks that check field values, build
the runtime node and say which blackboard keys it writes. Structured kinds (the
state machine) read their own body with ``parse`` and give their JSON-schema body.

Node classes written the older way (``KIND``/``FIELDS``/``check``/``create`` class
attributes on a :class:`~bt_ros.node.Node` subclass) become a spec through
:func:`spec_of`, the one conversion; a plugin's node that does not subclass
:class:`~bt_ros.node.Leaf` gets a guarded ``tick`` so it cannot take the tree down.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any, Callable, Iterable

from bt_ros.fields import Field
from bt_ros.node import Leaf, Node
from bt_ros.status import FAILURE, RESULTS, RUNNING, Status

if TYPE_CHECKING:  # the loader imports the registry, which imports this module
    from bt_ros.loader import NodeBuilder
    from bt_ros.yaml_source import Mark, MarkedDict


class Category(str, Enum):
    """Where a kind sits in a tree; the value is the tree-file word ("control", ...)."""

    CONTROL = "control"
    DECORATOR = "decorator"
    LEAF = "leaf"


@dataclass(frozen=True)
class Problem:
    """One problem with a combination of field values, found by a kind's ``check``.

    ``field`` names the field to point at (None: the node's kind key), ``inner`` the
    path inside that field's value (mapping keys, list indices), as deep as it exists.
    """

    message: str
    field: str | None = None
    inner: tuple[str | int, ...] = ()


CheckFn = Callable[[dict[str, Any], int], "list[Problem]"]
CreateFn = Callable[[str, dict[str, Any], "list[Node]"], Node]
WritesFn = Callable[[dict[str, Any]], "set[str]"]
ParseFn = Callable[["NodeBuilder", str, "MarkedDict", "Mark"], "Node | None"]


def no_problems(values: dict[str, Any], n_children: int) -> list[Problem]:
    return []


def writes_nothing(values: dict[str, Any]) -> set[str]:
    return set()


def cannot_create(name: str, values: dict[str, Any], children: list[Node]) -> Node:
    """The default ``create``: structured kinds build their node in ``parse`` instead."""
    raise TypeError("this kind is built by its parse hook")


@dataclass(frozen=True)
class NodeKind:
    """The load-time description of one node kind (see the module docstring)."""

    kind: str
    category: Category
    create: CreateFn = cannot_create
    fields: tuple[Field, ...] = ()
    aliases: tuple[str, ...] = ()
    #: True for kinds that need a ROS node to run (``bt_ros tick`` refuses them).
    needs_ros: bool = False
    #: Names the kind's own expressions may read besides the blackboard (``msg``).
    locals: frozenset[str] = frozenset()
    doc: str = ""
    check: CheckFn = no_problems
    writes: WritesFn = writes_nothing
    #: Structured kinds read their own body (and then ``create`` is not used).
    parse: ParseFn | None = None
    #: The JSON schema of a structured kind's body.
    schema_body: Callable[[], dict[str, Any]] | None = None
    #: The runtime class, when the spec was made from one (introspection only).
    node_class: type[Node] | None = field(default=None, compare=False)

    @property
    def structured(self) -> bool:
        return self.parse is not None

    def field_named(self, name: str) -> Field | None:
        return next((f for f in self.fields if f.name == name), None)


def first_paragraph(text: str | None) -> str:
    """A docstring's first paragraph on one line: the kind's description in the schema."""
    return " ".join((text or "").strip().split("\n\n")[0].split())


def problems_of(raw: Iterable[Any]) -> list[Problem]:
    """Accept the older check results too: a message, or (field, inner path, message)."""
    out: list[Problem] = []
    for item in raw:
        if isinstance(item, Problem):
            out.append(item)
        elif isinstance(item, tuple) and len(item) == 3:
            name, inner, message = item
            out.append(Problem(str(message), name, tuple(inner)))
        else:
            out.append(Problem(str(item)))
    return out


def spec_of(cls: type[Node], trusted: bool = False) -> NodeKind:
    """The spec of a Node subclass declared with KIND/FIELDS/ALIASES/... class attributes.

    ``trusted`` is for bt_ros's own classes; any other class (a plugin's) whose
    nodes do not subclass :class:`Leaf` is built with a guarded ``tick``.
    """
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise TypeError(f"{cls!r} is not a bt_ros Node class")
    try:
        category = Category(cls.CATEGORY)
    except ValueError:
        raise TypeError(f"{cls.__qualname__}.CATEGORY must be control, decorator or leaf") from None
    doc = first_paragraph(cls.__doc__)

    def create(name: str, values: dict[str, Any], children: list[Node]) -> Node:
        node = cls.create(name, values, children)
        return node if trusted else guard(node)

    def writes(values: dict[str, Any]) -> set[str]:
        return set(cls.writes(values))

    # Hooks the class does not override become the shared no-op ones and a trusted class
    # that keeps Node.create a DirectCreate, so the loader can tell they need no call.
    return NodeKind(
        kind=cls.KIND,
        category=category,
        create=DirectCreate(cls) if trusted and _inherited(cls, "create") else create,
        fields=cls.FIELDS,
        aliases=tuple(cls.ALIASES),
        needs_ros=bool(cls.NEEDS_ROS),
        locals=frozenset(cls.LOCALS),
        doc=doc,
        check=no_problems if _inherited(cls, "check") else ClassCheck(cls),
        writes=writes_nothing if _inherited(cls, "writes") else writes,
        node_class=cls,
    )


class DirectCreate:
    """``create`` of a trusted class that keeps :meth:`Node.create`: the class's own constructor.

    Calling it is ``cls.create(name, values, children)``; the loader, seeing one, calls
    the constructor itself (two calls fewer for each of a large tree's nodes).
    """

    __slots__ = ("cls",)

    def __init__(self, cls: type[Node]) -> None:
        self.cls = cls

    def __call__(self, name: str, values: dict[str, Any], children: list[Node]) -> Node:
        return self.cls.create(name, values, children)


class ClassCheck:
    """``check`` of a class that declares its own: the class's, its results as Problems.

    The loader, seeing one, calls the class's check itself and takes an empty list as
    no problems (anything else goes to the general path, which calls this).
    """

    __slots__ = ("cls",)

    def __init__(self, cls: type[Node]) -> None:
        self.cls = cls

    def __call__(self, values: dict[str, Any], n_children: int) -> list[Problem]:
        return problems_of(self.cls.check(values, n_children))


def _inherited(cls: type[Node], hook: str) -> bool:
    """Whether ``cls`` keeps Node's own classmethod ``hook`` (check, create, writes)."""
    return getattr(getattr(cls, hook, None), "__func__", None) is getattr(Node, hook).__func__


def specs_of(classes: Iterable[type[Node]]) -> tuple[NodeKind, ...]:
    """Specs of bt_ros's own classes (trusted: their ticks need no guard)."""
    return tuple(spec_of(cls, trusted=True) for cls in classes)


# -- guarding plugin nodes -------------------------------------------------------------
def guard(node: Node) -> Node:
    """Make ``node`` (a plugin's) fail instead of raising or returning a non-status.

    :class:`Leaf` already guards its tick. Any other node gets, once per class, a
    subclass whose ``tick`` turns an exception or a bad return value into FAILURE
    with ``reason`` set (logged), giving the node ``on_halt`` first when it was
    RUNNING. A subclass, not an instance attribute: tracing shadows instance ticks.
    """
    if not isinstance(node, Node):
        raise TypeError(f"create returned {type(node).__name__}, not a bt_ros Node")
    if isinstance(node, Leaf) or getattr(type(node), "_bt_guarded", False):
        return node
    cls = type(node)
    guarded = _GUARDED.get(cls)
    if guarded is None:  # a race only makes a second, equal subclass
        guarded = _GUARDED.setdefault(cls, _guarded_class(cls))
    node.__class__ = guarded
    return node


#: Each plugin class's guarded subclass, made once.
_GUARDED: dict[type[Node], type[Node]] = {}


def _guarded_class(cls: type[Node]) -> type[Node]:
    inner = cls.tick

    def tick(self: Node) -> Status:
        was_running = self.status is RUNNING
        try:
            status = inner(self)
        except Exception as exc:  # noqa: BLE001 - a plugin must never take the tree down
            reason = f"raised {type(exc).__name__}: {exc}"
        else:
            if isinstance(status, Status) and status in RESULTS:
                self.status = status
                return status
            reason = f"returned {status!r}, not RUNNING, SUCCESS or FAILURE"
        if was_running or self.status is RUNNING:
            try:
                self.on_halt()
            except Exception:  # noqa: BLE001 - already failing; the reason says why
                pass
        self.reason = reason
        logger = getattr(getattr(self, "ctx", None), "logger", None) or logging.getLogger("bt_ros")
        logger.error(f"{self.path}: {reason}")
        self.status = FAILURE
        return FAILURE

    return type(cls.__name__, (cls,), {
        "tick": tick, "_bt_guarded": True, "__module__": cls.__module__,
        "__qualname__": cls.__qualname__, "__doc__": cls.__doc__,
    })


__all__ = ["Category", "ClassCheck", "DirectCreate", "NodeKind", "Problem", "first_paragraph", "guard", "problems_of", "spec_of", "specs_of"]

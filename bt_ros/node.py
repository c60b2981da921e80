"""The node base classes and the context every node runs in.

Design rules, which every node kind in bt_ros follows:

* ``tick()`` returns RUNNING, SUCCESS or FAILURE and stores it in ``self.status``.
  A node whose status is not RUNNING when it is ticked starts a fresh activation.
* ``halt()`` acts only on a RUNNING node: it halts its RUNNING children first
  (deepest first), then calls the node's ``on_halt`` hook (cancel what it started),
  then sets the status to IDLE. Halting a node that is not RUNNING does nothing, so
  every RUNNING node is halted exactly once.
* A node that returns SUCCESS or FAILURE leaves no RUNNING descendant behind.
* Finished children are *not* reset when their parent finishes (that would double
  the work of every tick). Which children count as part of a parent's current
  activation is answered by :meth:`Node.child_active`; displays use it to show
  the children that were not ticked as IDLE.
"""
from __future__ import annotations

import logging
from types import MethodType
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Iterator, Sequence

from bt_ros.blackboard import Blackboard
from bt_ros.clock import Clock, ManualClock
from bt_ros.fields import Field
from bt_ros.status import FAILURE, IDLE, RESULTS, RUNNING, SUCCESS, Status

if TYPE_CHECKING:
    from bt_ros.spec import Problem


class Context:
    """What nodes may use while they run; one per tree.

    ``request_tick`` asks the driver for an early tick (a reply arrived, a
    condition flipped) and ``request_tick_at(t)`` for a tick at clock time ``t`` (a
    timer or timeout ends then), so deadlines are met to the millisecond instead of
    at the next periodic tick; the engine's defaults do nothing. ``extras`` carries what a
    driver adds for its own leaves (the ROS executor puts its rclpy node there).
    """

    def __init__(
        self,
        clock: Clock | None = None,
        blackboard: Blackboard | None = None,
        logger: Any = None,
        request_tick: Callable[[], None] | None = None,
        request_tick_at: Callable[[float], None] | None = None,
        **extras: Any,
    ) -> None:
        self.clock: Clock = clock if clock is not None else ManualClock()
        self.blackboard = blackboard if blackboard is not None else Blackboard()
        self.logger = logger if logger is not None else logging.getLogger("bt_ros")
        self.request_tick: Callable[[], None] = request_tick or _nothing
        self.request_tick_at: Callable[[float], None] = request_tick_at or _nothing_at
        self.extras: dict[str, Any] = extras


def _nothing() -> None:
    return None


def _nothing_at(when: float) -> None:
    return None


_NO_CHILDREN: tuple[Node, ...] = ()


class Node:
    """Base of every node. Subclasses implement :meth:`tick`.

    The class attributes and the ``check``/``create``/``writes`` class methods below
    declare a node kind the older way; :func:`bt_ros.spec.spec_of` turns them into the
    :class:`~bt_ros.spec.NodeKind` the registry stores (a kind may also be declared as
    a NodeKind directly). At run time ``KIND``, ``CATEGORY`` and ``NEEDS_ROS`` still
    tell displays and ``Tree.needs_ros()`` what a node is.
    """

    #: The tree-file key of the kind ("sequence", "retry", "check", ...).
    KIND: ClassVar[str] = "node"
    #: "control", "decorator" or "leaf".
    CATEGORY: ClassVar[str] = "leaf"
    #: True for kinds that need a ROS node to run (``bt_ros tick`` refuses them).
    NEEDS_ROS: ClassVar[bool] = False
    #: The fields a tree file may give this kind (``name`` is always allowed).
    FIELDS: ClassVar[tuple[Field, ...]] = ()
    #: Other spellings of the kind accepted in tree files.
    ALIASES: ClassVar[tuple[str, ...]] = ()
    #: Names the kind's expressions may read besides the blackboard (``msg``, ``response``).
    LOCALS: ClassVar[frozenset[str]] = frozenset()

    children: Sequence[Node]
    ctx: Context
    # Class-level defaults: most nodes keep them, so a node costs no store for them (a
    # load builds thousands). An assignment shadows them on the instance, as before.
    #: Why the node last failed, when it was the one that decided to fail.
    reason: str | None = None
    parent: Node | None = None
    #: True on a kind whose tick never leaves it RUNNING (it returns SUCCESS, FAILURE or
    #: SKIPPED only, whatever its fields and the blackboard say). Believed only for the
    #: class that sets it and subclasses that keep its tick (see :func:`can_run`).
    NEVER_RUNNING: ClassVar[bool] = False
    #: True on a control or decorator that is RUNNING only when a child just returned
    #: RUNNING (it passes a child's status up, never makes a RUNNING of its own): it can
    #: run only if one of its children can. Believed as ``NEVER_RUNNING`` is.
    RUNNING_FROM_CHILDREN: ClassVar[bool] = False
    #: The children that can ever be RUNNING, when fewer than all can (:func:`can_run`,
    #: set by :func:`mark_may_run` when the tree is bound); None: all of them.
    #: ``Tree.running_leaves`` reads only these.
    may_run: Sequence[Node] | None = None

    def __init__(self, name: str) -> None:
        self.name = name
        self.path = name
        self.status: Status = IDLE
        self.children = _NO_CHILDREN  # an instance's own: read at every status walk

    # -- loading ---------------------------------------------------------------
    @classmethod
    def check(cls, values: dict[str, Any], n_children: int) -> list[Problem]:
        """Problems with a combination of field values (each field is checked alone first).

        Older plugins may return messages (str) or (field, inner path, message) tuples.
        """
        return []

    @classmethod
    def create(cls, name: str, values: dict[str, Any], children: list[Node]) -> Node:
        """Build an instance from checked field values (keyed by argument name)."""
        if cls.CATEGORY == "control":
            return cls(name, children, **values)  # type: ignore[call-arg]
        if cls.CATEGORY == "decorator":
            return cls(name, children[0], **values)  # type: ignore[call-arg]
        return cls(name, **values)

    @classmethod
    def writes(cls, values: dict[str, Any]) -> set[str]:
        """Blackboard keys an instance with these values may write."""
        return set()

    # -- running ---------------------------------------------------------------
    def bind(self, ctx: Context) -> None:
        """Attach the node to the context it will run in (called once, before ticks)."""
        self.ctx = ctx

    def tick(self) -> Status:  # pragma: no cover - abstract
        raise NotImplementedError

    def halt(self) -> None:
        """Stop a RUNNING node and everything it started; no-op otherwise."""
        if self.status is RUNNING:
            for child in self.children:
                if child.status is RUNNING:
                    child.halt()
            try:
                self.on_halt()
            except Exception as exc:  # noqa: BLE001 - the rest of the tree must still halt
                logger = getattr(getattr(self, "ctx", None), "logger", None) or logging.getLogger("bt_ros")
                logger.error(f"{self.path}: on_halt raised {type(exc).__name__}: {exc}")
            self.status = IDLE

    def on_halt(self) -> None:
        """Hook: cancel work this node started (goals, requests). Must not block."""

    def unbind(self) -> None:
        """Hook: release what :meth:`bind` created (publishers, clients)."""

    # -- introspection ---------------------------------------------------------
    def child_active(self, index: int) -> bool:
        """Whether child ``index`` was ticked in this node's current (or last) activation."""
        return True

    def details(self) -> str:
        """A short human summary of the node's options, for displays."""
        return ""

    def extra_status(self) -> dict[str, str]:
        """Named facts for status reports beyond the status (a state machine's state)."""
        return {}

    def iterate(self) -> Iterator[Node]:
        """This node and all its descendants, parents before children.

        Listed first, then iterated: a loaded tree lists its nodes with this, and a
        list is made faster than a generator resumes once per node.
        """
        out: list[Node] = []
        stack: list[Node] = [self]
        while stack:
            node = stack.pop()
            out.append(node)
            children = node.children
            if children:
                stack.extend(reversed(children))
        return iter(out)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.path} {self.status.name}>"


_MAY_RUN, _NEVER, _FROM_CHILDREN = 0, 1, 2
#: The tick and the hooks a tick calls: a subclass that changes one of them is not
#: believed its base's ``NEVER_RUNNING``/``RUNNING_FROM_CHILDREN``.
_TICK_HOOKS = ("tick", "on_start", "on_running")


#: Each class's (mode, tick function), asked once (classes are few: a plugin's guarded
#: subclass is made once per plugin class).
_MODES: dict[type, tuple[int, Any]] = {}


def _run_mode(cls: type[Node]) -> tuple[int, Any]:
    """What ``cls`` says about RUNNING, from the nearest class in its MRO that sets one
    of the two markers, and only if ``cls`` keeps that class's tick and hooks (a plugin's
    guarded subclass, a subclass with its own tick: may run); with ``cls.tick``."""
    mode = _MAY_RUN
    for klass in cls.__mro__:
        if "NEVER_RUNNING" in vars(klass) or "RUNNING_FROM_CHILDREN" in vars(klass):
            if all(getattr(cls, hook, None) is getattr(klass, hook, None) for hook in _TICK_HOOKS):
                if getattr(klass, "NEVER_RUNNING", False):
                    mode = _NEVER
                elif getattr(klass, "RUNNING_FROM_CHILDREN", False):
                    mode = _FROM_CHILDREN
            break
    known = _MODES[cls] = (mode, cls.tick)
    return known


def _never_running(nodes: Sequence[Node], mark: bool = False) -> set[int]:
    """The ids of those of ``nodes`` (a whole subtree, parents before children, as
    ``Node.iterate`` lists it) that a tick can never leave RUNNING: ``NEVER_RUNNING``, or
    ``RUNNING_FROM_CHILDREN`` with no child that can run. Worked out from the leaves up,
    each node once. Unsure means it may run: a plugin's kind, a tick shadowed on the
    instance, a class whose tick was replaced since it was asked. ``mark``: also set each
    node's ``may_run`` (its children are decided by the time it is reached)."""
    never: set[int] = set()
    modes = _MODES.get
    for node in reversed(nodes):
        children = node.children
        if mark and len(children) > 1:  # fixed once built (one child: nothing to save)
            if never.isdisjoint(map(id, children)):
                node.may_run = None
            else:
                node.may_run = tuple(child for child in children if id(child) not in never)
        cls = node.__class__
        known = modes(cls)
        if known is None:
            known = _run_mode(cls)
        mode = known[0]
        if mode == _MAY_RUN:
            continue
        tick = node.tick
        if tick.__class__ is not MethodType or tick.__func__ is not known[1]:
            continue  # shadowed on the instance, or the class's tick replaced: unsure
        if mode == _NEVER or never.issuperset(map(id, children)):
            never.add(id(node))
    return never


def can_run(node: Node) -> bool:
    """Whether a tick can ever leave ``node`` RUNNING, from the kinds of its subtree
    (see _never_running). A shadow installed after this is asked must return what the
    class's tick does (tracers and recorders pass it through)."""
    return id(node) not in _never_running(list(node.iterate()))


def mark_may_run(nodes: Sequence[Node]) -> None:
    """Set ``may_run`` on every node of a tree just bound (``nodes``: all of them, parents
    before children, as ``Tree.nodes``): the children that :func:`can_run`, decided for
    the whole tree in one pass (asking can_run of each child would walk every subtree
    once per ancestor)."""
    _never_running(nodes, mark=True)


class Leaf(Node):
    """Base for leaves that keep work across ticks (what BehaviorTree.CPP calls a
    StatefulActionNode): override :meth:`on_start`, :meth:`on_running` and
    :meth:`on_halt`.

    ``tick`` guards against misbehaving leaves (plugins included): an exception or
    a return value that is not RUNNING/SUCCESS/FAILURE becomes FAILURE with the
    reason, so one bad leaf cannot crash the executor.
    """

    def tick(self) -> Status:
        try:
            if self.status is RUNNING:
                status = self.on_running()
            else:
                self.reason = None
                status = self.on_start()
        except Exception as exc:  # noqa: BLE001 - a leaf must never take the tree down
            self._abandon()
            self.reason = f"raised {type(exc).__name__}: {exc}"
            self.ctx.logger.error(f"{self.path}: {self.reason}")
            status = FAILURE
        else:
            if status not in RESULTS or not isinstance(status, Status):
                self._abandon()
                self.reason = f"returned {status!r}, not RUNNING, SUCCESS or FAILURE"
                status = FAILURE
        self.status = status
        return status

    def _abandon(self) -> None:
        """After an error while RUNNING, still give the leaf its chance to cancel."""
        if self.status is RUNNING:
            try:
                self.on_halt()
            except Exception:  # noqa: BLE001
                pass

    def on_start(self) -> Status:
        """First tick of an activation. Default: same as a later tick."""
        return self.on_running()

    def on_running(self) -> Status:  # pragma: no cover - abstract
        raise NotImplementedError

    def fail(self, reason: str) -> Status:
        """Record why and return FAILURE: ``return self.fail("no server")``."""
        self.reason = reason
        return FAILURE


class Decorator(Node):
    """A node with exactly one child."""

    CATEGORY = "decorator"

    def __init__(self, name: str, child: Node) -> None:
        super().__init__(name)
        self.child = child
        self.children = (child,)
        child.parent = self


class Control(Node):
    """A node with one or more children, ticked in order."""

    CATEGORY = "control"

    def __init__(self, name: str, children: Sequence[Node]) -> None:
        super().__init__(name)
        self.children = tuple(children)
        for child in self.children:
            child.parent = self
        #: Index of the last child ticked in the current activation.
        self.index = -1

    def child_active(self, index: int) -> bool:
        return index <= self.index

    def halt_running_children(self, start: int = 0) -> None:
        """Halt every RUNNING child from ``start`` on."""
        children = self.children
        for i in range(start, len(children)):
            if children[i].status is RUNNING:
                children[i].halt()


__all__ = [
    "Context",
    "Control",
    "Decorator",
    "FAILURE",
    "IDLE",
    "Leaf",
    "Node",
    "RUNNING",
    "SUCCESS",
    "Status",
]

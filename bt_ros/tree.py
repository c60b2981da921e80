"""A loaded tree: its root, its blackboard, and views of its state.

A :class:`Tree` is what the loader returns (the *load* phase: nothing bound yet).
Drivers then call :meth:`Tree.bind` with their clock and logger, and tick it.
"""
from __future__ import annotations

from contextlib import contextmanager
from itertools import repeat
from typing import Any, Callable, Iterator

from bt_ros.blackboard import Blackboard
from bt_ros.diagnostics import Diagnostic
from bt_ros.node import Context, Control, Node, mark_may_run
from bt_ros.status import FAILURE, IDLE, RUNNING, Status


class Tree:
    """The root node plus everything that belongs to one tree file."""

    def __init__(
        self,
        root: Node,
        blackboard: dict[str, Any] | None = None,
        source: str = "<memory>",
        warnings: list[Diagnostic] | None = None,
    ) -> None:
        self.root = root
        self.blackboard = Blackboard(blackboard)
        self.source = source
        self.warnings = list(warnings or [])
        self.nodes: list[Node] = list(root.iterate())
        self.by_path: dict[str, Node] = {n.path: n for n in self.nodes}
        self.ctx: Context | None = None
        self.tick_count = 0

    # -- phases -------------------------------------------------------------------
    def bind(self, ctx: Context | None = None, **kwargs: Any) -> Context:
        """Attach every node to a context (made from ``kwargs`` when not given)."""
        if ctx is None:
            ctx = Context(blackboard=self.blackboard, **kwargs)
        elif ctx.blackboard is not self.blackboard:
            raise ValueError("the context must use the tree's own blackboard")
        for node in self.nodes:
            node.bind(ctx)
        mark_may_run(self.nodes)
        self.ctx = ctx
        return ctx

    def unbind(self) -> None:
        """Halt, then let nodes release what they created (publishers, clients)."""
        self.halt()
        for node in reversed(self.nodes):
            node.unbind()

    def tick(self) -> Status:
        self.tick_count += 1
        return self.root.tick()

    def halt(self) -> None:
        self.root.halt()

    @property
    def status(self) -> Status:
        return self.root.status

    def needs_ros(self) -> list[Node]:
        return [n for n in self.nodes if n.NEEDS_ROS]

    # -- views --------------------------------------------------------------------
    def statuses(self) -> dict[str, Status]:
        """Every node's status in the current (or last) run, by path.

        A node that its parent did not tick in the parent's current activation is
        shown as IDLE, whatever it returned in an earlier one.
        """
        out: dict[str, Status] = {}
        stack: list[tuple[Node, bool]] = [(self.root, True)]
        pop, extend = stack.pop, stack.extend
        every, ordered = Node.child_active, Control.child_active
        while stack:  # _walk's order; the children of the common kinds pushed in C (1000: ~3x faster)
            node, active = pop()
            status = node.status if active else IDLE
            out[node.path] = status
            children = node.children
            if not children:
                continue
            if status is IDLE:
                extend(zip(reversed(children), repeat(False)))
                continue
            child_active = type(node).child_active
            if child_active is every:
                extend(zip(reversed(children), repeat(True)))
            elif child_active is ordered:  # active: the children up to node.index
                last = node.index + 1  # type: ignore[attr-defined]
                extend(zip(reversed(children[last:]), repeat(False)))
                extend(zip(reversed(children[:last]), repeat(True)))
            else:
                for i in range(len(children) - 1, -1, -1):
                    stack.append((children[i], node.child_active(i)))
        return out

    def _walk(self, visit: Callable[[Node, Status], None]) -> None:
        stack: list[tuple[Node, bool]] = [(self.root, True)]
        while stack:
            node, active = stack.pop()
            status = node.status if active else IDLE
            visit(node, status)
            children = node.children
            for i in range(len(children) - 1, -1, -1):
                stack.append((children[i], status is not IDLE and node.child_active(i)))

    def running_leaves(self) -> list[Node]:
        """The deepest RUNNING nodes (several under a parallel), in tree order.

        Descends through RUNNING nodes only (a node that is not RUNNING has no RUNNING
        descendant), so it costs the depth of the tree, not its size; of a control's
        children it reads only those that can be RUNNING (``Node.may_run``).
        """
        out: list[Node] = []
        stack = [self.root] if self.root.status is RUNNING else []
        while stack:
            node = stack.pop()
            kids = node.may_run
            running = [c for c in (node.children if kids is None else kids) if c.status is RUNNING]
            if running:
                stack.extend(reversed(running))
            else:
                out.append(node)
        return out

    def failure(self) -> tuple[str, str] | None:
        """(path, reason) of the node that made the last run fail, or None."""
        node = self.root
        if node.status is not FAILURE:
            return None
        while True:
            if node.reason:
                return node.path, node.reason
            failed = [
                c
                for i, c in enumerate(node.children)
                if c.status is FAILURE and node.child_active(i)
            ]
            if not failed:
                return node.path, "failed"
            node = failed[-1]

    def snapshot(self, statuses: dict[str, Status] | None = None) -> dict[str, Any]:
        """A JSON-ready description of structure, statuses, reasons and blackboard
        (``statuses``: a result of :meth:`statuses` the caller already has)."""
        if statuses is None:
            statuses = self.statuses()

        def describe(node: Node) -> dict[str, Any]:
            item: dict[str, Any] = {
                "name": node.name,
                "path": node.path,
                "kind": node.KIND,
                "status": statuses[node.path].name,
            }
            details = node.details()
            if details:
                item["details"] = details
            if node.reason and statuses[node.path] is FAILURE:
                item["reason"] = node.reason
            extra = node.extra_status()
            if extra:
                item["extra"] = extra
            if node.children:
                item["children"] = [describe(c) for c in node.children]
            return item

        return {
            "source": self.source,
            "tick": self.tick_count,
            "status": self.root.status.name,
            "root": describe(self.root),
            "blackboard": _jsonable(self.blackboard.data),
        }

    # -- tracing ------------------------------------------------------------------
    @contextmanager
    def traced(
        self,
        on_tick: Callable[[Node], None],
        on_halt: Callable[[Node], None] | None = None,
    ) -> Iterator[None]:
        """Report every tick (before it runs) and every halt of a RUNNING node.

        Costs nothing when not in use: it shadows ``tick``/``halt`` on each instance
        for the duration and removes the shadows afterwards.
        """
        for node in self.nodes:
            node.tick = _traced_tick(node, on_tick)  # type: ignore[method-assign]
            if on_halt is not None:
                node.halt = _traced_halt(node, on_halt)  # type: ignore[method-assign]
        try:
            yield
        finally:
            for node in self.nodes:
                node.__dict__.pop("tick", None)
                node.__dict__.pop("halt", None)


def _traced_tick(node: Node, report: Callable[[Node], None]) -> Callable[[], Status]:
    inner = type(node).tick.__get__(node)

    def tick() -> Status:
        report(node)
        return inner()

    return tick


def _traced_halt(node: Node, report: Callable[[Node], None]) -> Callable[[], None]:
    inner = type(node).halt.__get__(node)

    def halt() -> None:
        was_running = node.status is RUNNING
        inner()
        if was_running:  # after the children: reports come deepest first
            report(node)

    return halt


def _jsonable(value: Any, depth: int = 0) -> Any:
    """Blackboard values as JSON: containers walked, messages and others as text."""
    if isinstance(value, Status):
        return value.name
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if depth > 20:
        return repr(value)
    if isinstance(value, dict):
        return {str(k): _jsonable(v, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, depth + 1) for v in value[:1000]]
    tolist = getattr(value, "tolist", None)  # array.array, numpy arrays (ROS sequences)
    if callable(tolist):
        return _jsonable(tolist(), depth + 1)
    fields = getattr(value, "get_fields_and_field_types", None)  # ROS messages, duck-typed
    if callable(fields):
        return {name: _jsonable(getattr(value, name, None), depth + 1) for name in fields()}
    return repr(value)

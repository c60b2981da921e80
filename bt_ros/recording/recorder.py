"""Capturing a running tree for a recording, at the cost of one small call per node call.

Why wrappers: a node can go IDLE -> RUNNING -> SUCCESS, or be halted and started
again, between two ticks' ends, and a finished node ticked again (a ``repeat``'s body)
ends as it did before; comparing statuses at the end of each tick would miss all of
these. So each node's ``tick`` and ``halt`` are shadowed on the instance (nothing is
added to the classes, nothing is paid by trees that are not recorded) by a closure
that appends one precomputed integer (``4 * index + status``) to a list, and the
node's reason when it failed. At the end of each tick the list goes, as one item, to
the :class:`~bt_ros.recording.store.Store`'s queue; the writer thread does the rest.

Also at the end of each tick (cheap checks, no walk over the tree): blackboard keys
whose value changed (only when the blackboard's revision moved), state machines
whose transition count moved (their new transitions and ``extra_status``), other
nodes with an ``extra_status``, and the ``details()`` text of a few nodes in turn
(so a ``repeat``'s "3 done" reaches the recording within a few hundred ticks).
"""
from __future__ import annotations

from typing import Any, Callable

from bt_ros.display import describe
from bt_ros.node import Node
from bt_ros.recording.format import BLACKBOARD, DETAILS, DROPPED, EXTRA, HALT, HALTED, RESYNC, STATE, TICK
from bt_ros.recording.store import REMOVED, Store
from bt_ros.status import FAILURE, IDLE, RUNNING, SUCCESS, Status
from bt_ros.tree import Tree

#: ``details()`` of this many nodes (round robin) every DETAILS_EVERY ticks.
DETAILS_PER_TICK = 4
DETAILS_EVERY = 4
#: Seconds the last step may wait for room in the queue when the executor shuts down.
CLOSE_WAIT = 2.0
_MISSING = object()


class Recorder:
    """Records one tree at a time into ``store``; an executor observer (observers.py)."""

    def __init__(self, store: Store, clock: Callable[[], float], logger: Any = None) -> None:
        self.store = store
        self.clock = clock
        self.log = logger
        self.tree: Tree | None = None
        self._codes: list[int] = []
        self._reasons: list[str | None] = []
        self._shadowed: list[tuple[Node, Any, Any, Any, Any]] = []
        self._lost = 0
        self._bb_rev = -1
        self._bb_prev: dict[str, Any] = {}
        self._machines: list[tuple[Node, int]] = []
        self._extras: list[tuple[Node, dict[str, Any]]] = []
        self._details: list[tuple[Node, Any]] = []
        self._details_at = 0
        self._polls = 0

    # -- observer hooks -----------------------------------------------------------
    def tree_installed(self, tree: Tree, path: str) -> None:
        if self.store.failed:
            return
        if self.tree is not None:
            self._flush(HALT, [(HALTED, "", "replaced by a new tree")])
            self._unshadow()
        self.tree = tree
        self._shadow(tree)
        structure = describe(tree)["root"]
        self.store.put(("load", self.clock(), tree.tick_count, path, tree.source, structure, dict(tree.blackboard.data)))
        self._bb_rev = tree.blackboard.revision
        self._bb_prev = dict(tree.blackboard.data)
        self._machines = [(n, getattr(n, "transition_count", 0)) for n in tree.nodes if hasattr(n, "transition_count")]
        self._extras = [(n, _safe_extra(n)) for n in tree.nodes
                        if type(n).extra_status is not Node.extra_status and not hasattr(n, "transition_count")]
        self._details = [(n, _safe_details(n)) for n in tree.nodes if type(n).details is not Node.details]
        self._details_at = 0

    def ticked(self, tree: Tree, status: Status) -> None:
        if tree is self.tree:
            self._flush(TICK, [])

    def halted(self, tree: Tree, why: str) -> None:
        if tree is self.tree:
            self._flush(HALT, [(HALTED, "", why)])

    def close(self) -> None:
        if self.tree is not None:
            if self._codes or self._lost:  # the last steps, and the resync after drops, may wait
                self._flush(HALT, [(HALTED, "", "executor shutting down")], wait=CLOSE_WAIT)
            self._unshadow()
            self.tree = None
        self.store.close()

    # -- capture --------------------------------------------------------------------
    def _shadow(self, tree: Tree) -> None:
        codes, reasons = self._codes, self._reasons
        codes.clear()
        reasons.clear()
        for i, node in enumerate(tree.nodes):
            own = node.__dict__
            self._shadowed.append((node, own.get("tick", _MISSING), own.get("halt", _MISSING), None, None))
            tick, halt = _shadows(node, (4 * i, 4 * i + 1, 4 * i + 2, 4 * i + 3), codes.append, reasons.append)
            node.tick = tick  # type: ignore[method-assign]
            node.halt = halt  # type: ignore[method-assign]
            self._shadowed[-1] = (node, self._shadowed[-1][1], self._shadowed[-1][2], tick, halt)

    def _unshadow(self) -> None:
        for node, old_tick, old_halt, tick, halt in self._shadowed:
            own = node.__dict__
            if own.get("tick") is tick:
                if old_tick is _MISSING:
                    del own["tick"]
                else:
                    own["tick"] = old_tick
            if own.get("halt") is halt:
                if old_halt is _MISSING:
                    del own["halt"]
                else:
                    own["halt"] = old_halt
        self._shadowed.clear()

    def _flush(self, kind: int, notes: list[tuple[str, str, Any]], wait: float = 0.0) -> None:
        tree = self.tree
        if tree is None:
            return
        if self.store.failed:  # the writer stopped (it logged why): stop paying for the capture too
            self._unshadow()
            self.tree = None
            return
        codes = self._codes.copy()
        self._codes.clear()
        failures: list[str | None] | None = None
        if self._reasons:
            failures = [r if r is None else str(r) for r in self._reasons]
            self._reasons.clear()
        full = self._lost > 0
        if full:
            kind = RESYNC
            shown = tree.statuses()  # a walk of the whole tree, once after losing steps
            codes = [int(n.status) | (4 if shown[n.path] is not IDLE or n.status is IDLE else 0) for n in tree.nodes]
            failures = [None if n.reason is None else str(n.reason) for n in tree.nodes if n.status is FAILURE]
            notes = [(DROPPED, "", self._lost), *notes]
            self._bb_rev = -1
            self._bb_prev = {}
        if tree.blackboard.revision != self._bb_rev:
            self._blackboard(tree, notes)
        self._polls += 1
        if self._machines or self._extras or full or (self._details and self._polls % DETAILS_EVERY == 0):
            self._watch(notes, full)
        if self.store.put(("step", self.clock(), tree.tick_count, kind, codes, failures, notes), wait):
            self._lost = 0
        else:
            self._lost += 1

    def _blackboard(self, tree: Tree, notes: list[tuple[str, str, Any]]) -> None:
        board = tree.blackboard
        if board.revision == self._bb_rev:
            return
        self._bb_rev = board.revision
        prev, data = self._bb_prev, board.data
        for key, value in data.items():
            if prev.get(key, _MISSING) is not value:
                notes.append((BLACKBOARD, key, value))
        if len(prev) > len(data) or any(k not in data for k in prev):
            notes.extend((BLACKBOARD, key, REMOVED) for key in prev if key not in data)
        self._bb_prev = data.copy()

    def _watch(self, notes: list[tuple[str, str, Any]], full: bool) -> None:
        for j, (machine, seen) in enumerate(self._machines):
            count = getattr(machine, "transition_count", 0)
            if count != seen or full:
                history = list(getattr(machine, "history", ()))
                for fired in history[max(0, len(history) - (count - seen)):] if count > seen else ():
                    notes.append((STATE, machine.path, {"t": getattr(fired, "time", None),
                                                        "from": str(getattr(fired, "source", "")),
                                                        "to": str(getattr(fired, "target", "")),
                                                        "trigger": str(getattr(fired, "trigger", ""))}))
                notes.append((EXTRA, machine.path, _safe_extra(machine)))
                notes.append((DETAILS, machine.path, _safe_details(machine)))  # "in <state>": at once
                self._machines[j] = (machine, count)
        for j, (node, last) in enumerate(self._extras):
            extra = _safe_extra(node)
            if extra != last or full:
                notes.append((EXTRA, node.path, extra))
                self._extras[j] = (node, extra)
        details = self._details
        if details and (full or self._polls % DETAILS_EVERY == 0):
            n = len(details) if full else min(DETAILS_PER_TICK, len(details))
            for _ in range(n):
                j = self._details_at = (self._details_at + 1) % len(details)
                node, last = details[j]
                text = _safe_details(node)
                if text != last:
                    notes.append((DETAILS, node.path, text))
                    details[j] = (node, text)


def _shadows(node: Node, codes: tuple[int, int, int, int], record: Callable[[int], None],
             record_reason: Callable[[Any], None]) -> tuple[Callable[[], Status], Callable[[], None]]:
    """The recording ``tick`` and ``halt`` of one node (calling whatever was there before)."""
    inner_tick = node.tick
    inner_halt = node.halt
    running, success, failure = codes[1], codes[2], codes[3]

    def tick() -> Status:
        # Identity tests, not codes[new]: a tuple indexed by an IntEnum takes the slow path.
        new = inner_tick()
        if new is SUCCESS:
            record(success)
        elif new is RUNNING:
            record(running)
        elif new is FAILURE:
            record(failure)
            record_reason(node.reason)
        return new  # anything else is not a status: the caller deals with it

    def halt() -> None:
        was = node.status
        inner_halt()
        if was is RUNNING:
            record(codes[node.status])

    return tick, halt


def _safe_extra(node: Node) -> dict[str, Any]:
    try:
        return dict(node.extra_status())
    except Exception:  # noqa: BLE001 - a plugin's view must not stop the recording
        return {}


def _safe_details(node: Node) -> Any:
    try:
        return node.details()
    except Exception:  # noqa: BLE001
        return None

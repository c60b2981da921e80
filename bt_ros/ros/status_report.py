"""What the executor tells the world: a DiagnosticStatus for /diagnostics and a
JSON snapshot for ~/tree.

Kept apart from the node so the wording (what a person reads in
``ros2 topic echo /diagnostics``) is in one place and testable without ROS traffic.
"""
from __future__ import annotations

import time
import weakref
from dataclasses import dataclass
from typing import Any

from bt_ros.node import Node
from bt_ros.status import FAILURE, RUNNING, SUCCESS, Status
from bt_ros.tree import Tree

OK, WARN, ERROR = b"\x00", b"\x01", b"\x02"


@dataclass
class TickStats:
    """Tick timing, updated by the executor after every tick."""

    count: int = 0
    early: int = 0
    overruns: int = 0
    last_ms: float = 0.0
    worst_ms: float = 0.0
    window_start: float = 0.0  # ROS time the achieved-rate window began
    window_ticks: int = 0
    achieved_hz: float = 0.0

    def record(self, duration_s: float, period_s: float, early: bool) -> None:
        self.count += 1
        self.window_ticks += 1
        if early:
            self.early += 1
        ms = duration_s * 1000.0
        self.last_ms = ms
        self.worst_ms = max(self.worst_ms, ms)
        if duration_s > period_s:
            self.overruns += 1

    def roll_window(self, now: float) -> None:
        """Turn the ticks counted since the last call into an achieved rate."""
        elapsed = now - self.window_start
        if elapsed > 0:
            self.achieved_hz = self.window_ticks / elapsed
        elif self.window_ticks == 0:  # ROS time stands still (use_sim_time, no /clock): nothing ticks
            self.achieved_hz = 0.0
        self.window_start, self.window_ticks = now, 0


@dataclass
class ExecutorState:
    """Everything the status report needs besides the tree."""

    name: str
    tree_file: str
    running: bool
    tick_rate_hz: float
    stats: TickStats
    last_result: str = ""  # "SUCCESS" / "FAILURE at path: reason" of the last finished run
    refused: str = ""  # why the last tree change was refused
    refused_file: str = ""  # the file that change named
    stopped_by: str = ""  # "by ~/stop" (holds: new trees wait for ~/start too), "for shutdown"
    runs: int = 0
    error: str = ""  # what escaped the tick that ended the last run ("" when none did)
    loading: str = ""  # the tree file being loaded in the background
    waiting: str = ""  # what the first tick of a new tree waits for
    clock_wait: str = ""  # use_sim_time is true and ROS time stands still
    loaded_at: float = 0.0  # wall time (time.time()) the running tree was installed


def clock_text(when: float, now: float | None = None) -> str:
    """A wall time as a person compares it with the log: HH:MM:SS, with the date when
    it is not today."""
    now = time.time() if now is None else now
    local, today = time.localtime(when), time.localtime(now)
    same_day = local[:3] == today[:3]
    return time.strftime("%H:%M:%S" if same_day else "%Y-%m-%d %H:%M:%S", local)


class RepeatFilter:
    """Identical log lines in a row (a tree that fails at once, restarted on every
    tick): the first goes out, then at most one per ``interval`` seconds saying how
    many came meanwhile, so the log stays readable and no repeat goes uncounted.
    Lines are (level, text); the caller passes a steady time."""

    def __init__(self, interval: float = 10.0) -> None:
        self.interval = interval
        self._last: tuple[str, str] | None = None
        self._since = 0.0  # when the last line about _last went out
        self._held = 0  # repeats of _last since then

    def offer(self, level: str, text: str, now: float) -> list[tuple[str, str]]:
        """The lines to log now for this one."""
        if self._last == (level, text):
            self._held += 1
            return self.flush(now)
        out = self.flush(now, force=True)
        self._last, self._since, self._held = (level, text), now, 0
        out.append((level, text))
        return out

    def flush(self, now: float, force: bool = False) -> list[tuple[str, str]]:
        """The count of held-back repeats, once ``interval`` has passed (or ``force``)."""
        if self._last is None or self._held == 0 or (not force and now - self._since < self.interval):
            return []
        level, text = self._last
        took = now - self._since
        span = f"{took:.0f} s" if took >= 10 else f"{took:.1f} s"
        times = "time" if self._held == 1 else "times"
        line = f"{text} (again {self._held} {times} in the last {span})"
        self._since, self._held = now, 0
        return [(level, line)]

    def reset(self, now: float) -> list[tuple[str, str]]:
        """Say what is held back and forget the line: the next one goes out whatever it is
        (a person asked for a new run: its outcome must reach the log)."""
        out = self.flush(now, force=True)
        self._last = None
        return out


def running_paths(tree: Tree) -> list[str]:
    """Paths of the deepest RUNNING nodes."""
    return [node.path for node in tree.running_leaves()]


def headline(tree: Tree | None, state: ExecutorState) -> tuple[bytes, str]:
    """(level, message): the one line a person reads first."""
    if tree is None:
        loading = f"; loading {state.loading}" if state.loading else ""
        if state.refused:
            return ERROR, f"no tree: {no_tree_reason(state)}; set tree_file to load one{loading}"
        return ERROR, f"no tree loaded (set the tree_file parameter){loading}"
    status = tree.root.status
    suffix = f"; refused a new tree: {state.refused}" if state.refused else ""
    if state.error and not state.running:
        return ERROR, f"ERROR: {state.error} (stopped){suffix}"
    if state.clock_wait and state.running:
        return WARN, f"{state.clock_wait}{suffix}"
    if state.waiting and state.running:
        return WARN, f"{state.waiting}{suffix}"
    if not state.running and state.stopped_by:
        return WARN, f"stopped {state.stopped_by}{suffix}"
    if not state.running and status is not RUNNING and not state.last_result:
        return WARN, f"waiting for ~/start{suffix}"
    if status is RUNNING:
        paths = running_paths(tree)
        level = WARN if state.refused else OK
        return level, f"RUNNING: {', '.join(paths)}{suffix}"
    if status is SUCCESS:
        return (WARN if state.refused else OK), f"SUCCESS{suffix}"
    if status is FAILURE:
        cause = tree.failure()
        where = f" at {cause[0]}: {cause[1]}" if cause else ""
        return ERROR, f"FAILURE{where}{suffix}"
    if state.last_result:
        level = ERROR if state.last_result.startswith("FAILURE") else OK
        return level, f"{state.last_result} (stopped){suffix}"
    return WARN, f"IDLE{suffix}"


def no_tree_reason(state: ExecutorState) -> str:
    """The "FILE refused: errors" of a node with no tree (its start-up file was refused)."""
    prefix = f"tree_file {state.refused_file!r}: "
    detail = state.refused[len(prefix):] if state.refused.startswith(prefix) else state.refused
    return f"{state.refused_file} refused: {detail}" if state.refused_file else detail


def diagnostic_values(tree: Tree | None, state: ExecutorState, node_statuses: bool,
                      statuses: dict[str, Status] | None = None) -> list[tuple[str, str]]:
    """The /diagnostics values; ``statuses``: ``tree.statuses()`` if the caller has it."""
    stats = state.stats
    values = [
        ("tree_file", state.tree_file),
        ("loaded_at", clock_text(state.loaded_at) if state.loaded_at else ""),
        ("state", "running" if state.running else "stopped"),
        ("root", tree.root.status.name if tree is not None else "none"),
        ("running", ", ".join(running_paths(tree)) if tree is not None else ""),
        ("last_result", state.last_result),
        ("runs", str(state.runs)),
        ("ticks", str(stats.count)),
        ("early_ticks", str(stats.early)),
        ("tick_rate_hz", f"{state.tick_rate_hz:g}"),
        ("achieved_rate_hz", f"{stats.achieved_hz:.2f}"),
        ("tick_ms_last", f"{stats.last_ms:.3f}"),
        ("tick_ms_worst", f"{stats.worst_ms:.3f}"),
        ("overruns", str(stats.overruns)),
    ]
    if state.refused:
        values.append(("refused", state.refused))
    if state.error:
        values.append(("error", state.error))
    if state.loading:
        values.append(("loading", state.loading))
    if state.waiting:
        values.append(("waiting", state.waiting))
    if state.clock_wait:
        values.append(("clock", state.clock_wait))
    if tree is not None:
        for node in _with_extra_status(tree):
            for key, value in node.extra_status().items():
                values.append((f"{node.path}.{key}", value))
    if tree is not None and node_statuses:
        names, by_path = _NAMES, tree.by_path
        for path, status in (tree.statuses() if statuses is None else statuses).items():
            if status is FAILURE:
                reason = by_path[path].reason
                values.append((path, f"FAILURE: {reason}" if reason else "FAILURE"))
            else:
                values.append((path, names[status]))
    return values


#: Each status's name (``Status.name`` is a property of the enum, looked up per node).
_NAMES = {status: status.name for status in Status}
#: Per tree, the nodes that can have an extra_status (a report of 1000 nodes called the
#: base method, which returns {}, 1000 times).
_EXTRA: weakref.WeakKeyDictionary[Tree, list[Node]] = weakref.WeakKeyDictionary()


def _with_extra_status(tree: Tree) -> list[Node]:
    nodes = _EXTRA.get(tree)
    if nodes is None:
        nodes = _EXTRA[tree] = [n for n in tree.nodes
                                if type(n).extra_status is not Node.extra_status or "extra_status" in getattr(n, "__dict__", ())]
    return nodes


def snapshot(tree: Tree | None, state: ExecutorState, statuses: dict[str, Status] | None = None) -> dict[str, Any]:
    """The ~/tree document: structure, statuses, reasons, blackboard, and executor state."""
    doc: dict[str, Any] = {
        "node": state.name,
        "tree_file": state.tree_file,
        "state": "running" if state.running else "stopped",
        "last_result": state.last_result,
        "refused": state.refused,
        "refused_file": state.refused_file,
        "error": state.error,
        "loading": state.loading,
        "stopped_by": state.stopped_by,
        "clock_wait": state.clock_wait,
        "loaded_at": state.loaded_at or None,  # wall time (s since the epoch) the tree was installed
    }
    if tree is not None:
        doc.update(tree.snapshot(statuses))
        doc["running"] = running_paths(tree)
    return doc

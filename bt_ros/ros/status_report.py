"""What the executor tells the world: a DiagnosticStatus for /diagnostics and a
JSON snapshot for ~/tree.

Kept apart from the node so the wording (what a person reads in
``ros2 topic echo /diagnostics``) is in one place and testable without ROS traffic.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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
    stopped_by: str = ""
    runs: int = 0
    error: str = ""  # what escaped the tick that ended the last run ("" when none did)
    loading: str = ""  # the tree file being loaded in the background
    waiting: str = ""  # what the first tick of a new tree waits for


def running_paths(tree: Tree) -> list[str]:
    """Paths of the deepest RUNNING nodes."""
    return [node.path for node in tree.running_leaves()]


def headline(tree: Tree | None, state: ExecutorState) -> tuple[bytes, str]:
    """(level, message): the one line a person reads first."""
    if tree is None:
        why = state.refused or "no tree loaded (set the tree_file parameter)"
        return ERROR, why
    status = tree.root.status
    suffix = f"; refused a new tree: {state.refused}" if state.refused else ""
    if state.error and not state.running:
        return ERROR, f"ERROR: {state.error} (stopped){suffix}"
    if state.waiting and state.running:
        return WARN, f"{state.waiting}{suffix}"
    if not state.running and status is not RUNNING and not state.last_result:
        return WARN, f"stopped{f' ({state.stopped_by})' if state.stopped_by else ''}{suffix}"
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


def diagnostic_values(tree: Tree | None, state: ExecutorState, node_statuses: bool) -> list[tuple[str, str]]:
    stats = state.stats
    values = [
        ("tree_file", state.tree_file),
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
    if tree is not None:
        for node in tree.nodes:
            for key, value in node.extra_status().items():
                values.append((f"{node.path}.{key}", value))
    if tree is not None and node_statuses:
        for path, status in tree.statuses().items():
            node = tree.by_path[path]
            text = status.name
            if status is FAILURE and node.reason:
                text += f": {node.reason}"
            values.append((path, text))
    return values


def snapshot(tree: Tree | None, state: ExecutorState, statuses: dict[str, Status] | None = None) -> dict[str, Any]:
    """The ~/tree document: structure, statuses, reasons, blackboard, and executor state."""
    doc: dict[str, Any] = {
        "node": state.name,
        "tree_file": state.tree_file,
        "state": "running" if state.running else "stopped",
        "last_result": state.last_result,
        "refused": state.refused,
        "error": state.error,
        "loading": state.loading,
    }
    if tree is not None:
        doc.update(tree.snapshot(statuses))
        doc["running"] = running_paths(tree)
    return doc

"""Drawing trees: indented text with the seed paper's symbols, and Graphviz DOT."""
from __future__ import annotations

import json
from typing import Any

from bt_ros.node import Node
from bt_ros.status import Status
from bt_ros.tree import Tree

#: The seed paper's symbols (→ sequence, ? fallback, ⇒ parallel); decorators by name.
SYMBOLS = {
    "sequence": "→",
    "reactive_sequence": "→ reactive",
    "sequence_with_memory": "→ memory",
    "fallback": "?",
    "reactive_fallback": "? reactive",
    "parallel": "⇒",
}
ASCII_SYMBOLS = {
    "sequence": "->",
    "reactive_sequence": "-> reactive",
    "sequence_with_memory": "-> memory",
    "fallback": "?",
    "reactive_fallback": "? reactive",
    "parallel": "=>",
}
STATUS_MARKS = {"IDLE": "-", "RUNNING": "*", "SUCCESS": "✓", "FAILURE": "✗"}
ASCII_STATUS_MARKS = {"IDLE": "-", "RUNNING": "*", "SUCCESS": "+", "FAILURE": "x"}


def label(node: Node, unicode: bool = True) -> str:
    """``symbol name (details)`` for one node."""
    symbols = SYMBOLS if unicode else ASCII_SYMBOLS
    head = symbols.get(node.KIND, node.KIND)
    details = node.details()
    if node.KIND == "parallel":
        head = f"{head} {details}"
        details = ""
    default = node.name == node.KIND or node.name.startswith(node.KIND + "_")
    text = head if default else f"{head} {node.name}"
    if details:
        text += f" ({details})" if node.CATEGORY != "leaf" or not default else f": {details}"
    return text


def render_text(tree: Tree, statuses: dict[str, Status] | None = None, unicode: bool = True) -> str:
    """The tree as indented lines; with ``statuses``, each line starts with a mark."""
    marks = STATUS_MARKS if unicode else ASCII_STATUS_MARKS
    branch, last, pipe, blank = ("├── ", "└── ", "│   ", "    ") if unicode else ("|-- ", "`-- ", "|   ", "    ")
    lines: list[str] = []

    def walk(node: Node, prefix: str, connector: str) -> None:
        mark = ""
        if statuses is not None:
            status = statuses.get(node.path, Status.IDLE)
            mark = marks[status.name] + " "
            if status is Status.FAILURE and node.reason:
                lines.append(f"{prefix}{connector}{mark}{label(node, unicode)}  <- {node.reason}")
            else:
                lines.append(f"{prefix}{connector}{mark}{label(node, unicode)}")
        else:
            lines.append(f"{prefix}{connector}{label(node, unicode)}")
        kids = node.children
        child_prefix = prefix + (blank if connector in (last, "") else pipe)
        for i, child in enumerate(kids):
            walk(child, child_prefix, last if i == len(kids) - 1 else branch)

    walk(tree.root, "", "")
    return "\n".join(lines)


def render_dot(tree: Tree, statuses: dict[str, Status] | None = None) -> str:
    """Graphviz DOT: controls as boxes with their symbol, conditions as ellipses."""
    colours = {"RUNNING": "#f0c040", "SUCCESS": "#60c060", "FAILURE": "#e06060", "IDLE": "#ffffff"}
    out = [
        "digraph tree {",
        '  graph [rankdir=TB, fontname="Helvetica", ordering=out];',
        '  node [fontname="Helvetica", style=filled, fillcolor="#ffffff"];',
    ]
    ids: dict[int, str] = {}
    for i, node in enumerate(tree.nodes):
        ids[id(node)] = f"n{i}"
        named = not (node.name == node.KIND or node.name.startswith(node.KIND + "_"))
        details = node.details()
        if node.CATEGORY == "control":
            shape = "box"
            text = SYMBOLS.get(node.KIND, node.KIND) + (f" {details}" if node.KIND == "parallel" else "")
            if named:
                text += f"\n{node.name}"
        elif node.CATEGORY == "decorator":
            shape = "hexagon"
            text = node.KIND + (f"\n{details}" if details else "")
        else:
            shape = "ellipse" if node.KIND in ("check", "condition") else "box"
            text = node.name + (f"\n{details}" if details else "")
        attrs = [f"label={_dot_quote(text)}", f"shape={shape}"]
        if node.CATEGORY == "leaf" and shape == "box":
            attrs.append('style="filled,rounded"')
        if statuses is not None:
            attrs.append(f'fillcolor="{colours[statuses.get(node.path, Status.IDLE).name]}"')
        out.append(f"  {ids[id(node)]} [{', '.join(attrs)}];")
    for node in tree.nodes:
        for child in node.children:
            out.append(f"  {ids[id(node)]} -> {ids[id(child)]};")
    out.append("}")
    return "\n".join(out) + "\n"


def _dot_quote(text: str) -> str:
    """A DOT string literal; newlines become DOT's centred line breaks."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def tick_record(tree: Tree, index: int, status: Status, ticked: list[str], halted: list[str]) -> dict[str, Any]:
    """One line of ``bt_ros tick --json`` (a stable, documented format)."""
    return {
        "tick": index,
        "status": status.name,
        "ticked": ticked,
        "halted": halted,
        "statuses": {path: s.name for path, s in tree.statuses().items()},
    }

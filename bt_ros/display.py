"""Drawing trees: indented text with the seed paper's symbols, and Graphviz DOT."""
from __future__ import annotations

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


def label(node: Node, unicode: bool = True, show_name: bool = True) -> str:
    """``symbol name (details)`` for one node."""
    symbols = SYMBOLS if unicode else ASCII_SYMBOLS
    head = symbols.get(node.KIND, node.KIND)
    details = node.details()
    if node.KIND == "parallel":
        head = f"{head} {details}"
        details = ""
    default = not show_name or node.name == node.KIND or node.name.startswith(node.KIND + "_")
    text = head if default else f"{head} {node.name}"
    if details:
        text += f" ({details})" if node.CATEGORY != "leaf" or not default else f": {details}"
    return text


def _role(node: Node) -> str:
    """How a node hangs under a state machine: ``[state] `` or ``when a -> b: ``."""
    parent = node.parent
    states = getattr(parent, "states", None)
    if not isinstance(states, dict):
        return ""
    for state, body in states.items():
        if body is node:
            return f"[{state}] "
    for t in getattr(parent, "transitions", ()):
        if t.when is node:
            return f"when {t.source} -> {t.target}: "
    return ""


def _machine_lines(node: Node) -> list[str]:
    """The transitions of a state machine, as lines under it."""
    lines = []
    for t in getattr(node, "transitions", ()):
        if t.on is not None:
            lines.append(f"on {t.on.name}: {t.source} -> {t.target}")
    for state, status in getattr(node, "final", {}).items():
        lines.append(f"final {state}: {status.name}")
    return lines


def render_text(tree: Tree, statuses: dict[str, Status] | None = None, unicode: bool = True) -> str:
    """The tree as indented lines; with ``statuses``, each line starts with a mark."""
    marks = STATUS_MARKS if unicode else ASCII_STATUS_MARKS
    branch, last, pipe, blank = ("├── ", "└── ", "│   ", "    ") if unicode else ("|-- ", "`-- ", "|   ", "    ")
    lines: list[str] = []

    def walk(node: Node, prefix: str, connector: str) -> None:
        mark = ""
        role = _role(node)
        text = role + label(node, unicode, show_name=role != f"[{node.name}] ")
        if statuses is not None:
            status = statuses.get(node.path, Status.IDLE)
            mark = marks[status.name] + " "
            if status is Status.FAILURE and node.reason:
                text += f"  <- {node.reason}"
        lines.append(f"{prefix}{connector}{mark}{text}")
        kids = node.children
        notes = _machine_lines(node)
        child_prefix = prefix + (blank if connector in (last, "") else pipe)
        for i, note in enumerate(notes):
            lines.append(f"{child_prefix}{last if i == len(notes) - 1 and not kids else branch}{note}")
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
        '  edge [fontname="Helvetica", fontsize=10];',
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
            text = node.KIND + (f" {node.name}" if named else "") + (f"\n{details}" if details else "")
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
        states = getattr(node, "states", None)
        if isinstance(states, dict):
            out.extend(_dot_machine(node, ids))
            continue
        for child in node.children:
            out.append(f"  {ids[id(node)]} -> {ids[id(child)]};")
    out.append("}")
    return "\n".join(out) + "\n"


def _dot_machine(node: Node, ids: dict[int, str]) -> list[str]:
    """States as boxes in a cluster, transitions as labelled edges, bodies below."""
    me = ids[id(node)]
    state_id = {name: f"{me}_s{i}" for i, name in enumerate([*node.states, *node.final])}  # type: ignore[attr-defined]
    lines = [f"  subgraph cluster_{me} {{", f"    label={_dot_quote(node.name)}; style=rounded;"]
    for name, sid in state_id.items():
        final = node.final.get(name)  # type: ignore[attr-defined]
        text = f"{name}" + (f"\n({final.name})" if final is not None else "")
        extra = ", peripheries=2" if final is not None else ""
        if name == node.initial:  # type: ignore[attr-defined]
            extra += ", penwidth=2"
        lines.append(f"    {sid} [label={_dot_quote(text)}, shape=box, style=\"rounded,filled\", fillcolor=\"#eef3ff\"{extra}];")
    lines.append("  }")
    lines.append(f"  {me} -> {state_id[node.initial]} [style=dashed, label=\"initial\"];")  # type: ignore[attr-defined]
    for t in node.transitions:  # type: ignore[attr-defined]
        sources = [s for s in node.states if t.applies(s)] if t.source == "*" else [t.source]  # type: ignore[attr-defined]
        if t.when is not None:
            text = f"when {t.when.name}" + (f"\n{t.when.details()}" if t.when.details() else "")
        else:
            text = f"on {t.on.name}"
        for source in sources:
            lines.append(f"  {state_id[source]} -> {state_id[t.target]} [label={_dot_quote(text)}, constraint=false];")
        if t.when is not None:
            lines.append(f"  {state_id[sources[0]] if sources else me} -> {ids[id(t.when)]} [style=dotted, arrowhead=none];")
    for name, body in node.states.items():  # type: ignore[attr-defined]
        lines.append(f"  {state_id[name]} -> {ids[id(body)]};")
    return lines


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

"""Drawing trees: indented text with the seed paper's symbols, and Graphviz DOT."""
from __future__ import annotations

from typing import Any, Callable, Mapping

from bt_ros.node import Node
from bt_ros.state_machine import StateMachine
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
#: One mark per status, in front of each line of ``bt_ros tick`` and ``bt_ros watch``.
#: (SKIPPED is returned, not kept, but a state machine whose state was skipped keeps it.)
STATUS_MARKS = {"IDLE": "·", "RUNNING": "*", "SUCCESS": "✓", "FAILURE": "✗", "SKIPPED": "↷"}
ASCII_STATUS_MARKS = {"IDLE": "-", "RUNNING": "*", "SUCCESS": "+", "FAILURE": "x", "SKIPPED": "~"}
_UNICODE_LINES = ("├── ", "└── ", "│   ", "    ")
_ASCII_LINES = ("|-- ", "`-- ", "|   ", "    ")

#: ``paint(text, item)``: how a viewer dresses one rendered line (colours, bold).
Painter = Callable[[str, Mapping[str, Any]], str]


def label(item: Mapping[str, Any], unicode: bool = True, show_name: bool = True) -> str:
    """``symbol name (details)`` for one snapshot item; a leaf with a made-up name is ``kind: details``."""
    kind, name = item.get("kind", "?"), item.get("name", "?")
    head = (SYMBOLS if unicode else ASCII_SYMBOLS).get(kind, kind)
    details = item.get("details", "")
    if kind == "parallel":
        head, details = f"{head} {details}", ""
    default = not show_name or name == kind or name.startswith(kind + "_")
    text = head if default else f"{head} {name}"
    if details:
        leaf = not item.get("children")  # controls and decorators always have children
        text += f": {details}" if leaf and default else f" ({details})"
    return text


def _roles(item: Mapping[str, Any]) -> dict[str, str]:
    """How each child hangs under a state machine, by path: ``[state] `` or ``when a -> b: ``."""
    path = item.get("path", "")
    roles: dict[str, str] = {}
    for child in item.get("children") or ():
        cpath = child.get("path", "")
        if cpath.startswith(path + "[") and cpath.endswith("]"):
            roles[cpath] = f"[{cpath[len(path) + 1:-1]}] "
    for t in item.get("transitions") or ():
        if "when" in t:
            roles.setdefault(t["when"], f"when {t['from']} -> {t['to']}: ")
    return roles


def _notes(item: Mapping[str, Any]) -> list[str]:
    """A state machine's result transitions and final states, as lines above its children."""
    lines = [f"on {t['on']}: {t['from']} -> {t['to']}" for t in item.get("transitions") or () if "on" in t]
    lines += [f"final {state}: {status}" for state, status in (item.get("final") or {}).items()]
    return lines


def render_lines(root: Mapping[str, Any], marks: bool = True, unicode: bool = True,
                 width: int | None = None, paint: Painter | None = None) -> list[str]:
    """The one renderer of a tree as indented lines, from ``Tree.snapshot()``'s ``root``.

    ``bt_ros show``/``tick`` and ``bt_ros watch`` (which only has the JSON of the
    executor's ``~/tree``) both draw with it, so they cannot drift apart. ``marks``
    puts each item's status mark first; ``width`` cuts lines to less than ``width``
    characters, ending them with "…";
    ``paint`` dresses each line. Optional keys ``transitions`` and ``final`` on a
    state machine's item add its result transitions and the roles of its ``when``
    conditions (see :func:`describe`).
    """
    status_marks = STATUS_MARKS if unicode else ASCII_STATUS_MARKS
    branch, last, pipe, blank = _UNICODE_LINES if unicode else _ASCII_LINES
    lines: list[str] = []

    def walk(item: Mapping[str, Any], prefix: str, connector: str, role: str) -> None:
        status = item.get("status", "IDLE")
        text = role + label(item, unicode, show_name=role != f"[{item.get('name')}] ")
        if marks:
            text = f"{status_marks.get(status, '?')} {text}"
        extra = item.get("extra") or {}
        if "state" in extra and extra["state"] not in item.get("details", ""):
            text += f"  [state: {extra['state']}]"
        if status == "FAILURE" and item.get("reason"):
            text += f"  <- {item['reason']}"
        if width is not None and len(prefix) + len(connector) + len(text) >= width:  # stay within the terminal
            text = text[: max(10, width - len(prefix) - len(connector) - 2)] + "…"
        lines.append(prefix + connector + (paint(text, item) if paint else text))
        kids = item.get("children") or []
        notes = _notes(item)
        roles = _roles(item)
        child_prefix = prefix + (blank if connector in (last, "") else pipe)
        for i, note in enumerate(notes):
            lines.append(f"{child_prefix}{last if i == len(notes) - 1 and not kids else branch}{note}")
        for i, child in enumerate(kids):
            walk(child, child_prefix, last if i == len(kids) - 1 else branch, roles.get(child.get("path", ""), ""))

    walk(root, "", "", "")
    return lines


def describe(tree: Tree, statuses: dict[str, Status] | None = None) -> dict[str, Any]:
    """``tree.snapshot(statuses)`` plus each state machine's ``transitions`` and ``final``.

    The extra keys hold structure only the loaded tree knows; the renderer uses them
    when they are present and draws without them otherwise.
    """
    doc = tree.snapshot(statuses)
    items: dict[str, dict[str, Any]] = {}
    stack = [doc["root"]]
    while stack:
        item = stack.pop()
        items[item["path"]] = item
        stack.extend(item.get("children") or ())
    for node in tree.nodes:
        if isinstance(node, StateMachine):
            item = items[node.path]
            item["transitions"] = [
                {"from": t.source, "to": t.target, **({"when": t.when.path} if t.when is not None else {}),
                 **({"on": t.on.name} if t.on is not None else {})}
                for t in node.transitions
            ]
            if node.final:
                item["final"] = {state: status.name for state, status in node.final.items()}
    return doc


def render_text(tree: Tree, statuses: dict[str, Status] | None = None, unicode: bool = True) -> str:
    """The tree as indented lines; with ``statuses``, each line starts with a status mark."""
    return "\n".join(render_lines(describe(tree, statuses)["root"], marks=statuses is not None, unicode=unicode))


def render_dot(tree: Tree, statuses: dict[str, Status] | None = None) -> str:
    """Graphviz DOT: controls as boxes with their symbol, conditions as ellipses."""
    colours = {"RUNNING": "#f0c040", "SUCCESS": "#60c060", "FAILURE": "#e06060", "IDLE": "#ffffff",
               "SKIPPED": "#d0d0d0"}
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

"""Node library files: which bt_ros leaf each custom BehaviorTree.CPP node ID becomes.

A BT.CPP tree names its own leaves (``<MoveBase goal="{target}"/>``); their C++ code is
not part of the XML. A node library (YAML, read like a tree file: safe, bounded,
positioned) says for each ID which bt_ros leaf it is, with the fields it always has,
and what each of its ports does::

    nodes:
      TriggerService:               # <TriggerService service_name="dock" message="{m}"/>
        kind: action                # default; or condition, wait_for, or a plugin leaf kind
        type: std_srvs/srv/Trigger  # any field of the kind, fixed for every use
        ports:
          service_name: {in: service}            # the port's text fills the field
          message: {out: response.message}       # output: store {key: expression}
      FibonacciAction:
        ros_action: fibonacci
        type: test_msgs/action/Fibonacci
        ports:
          order: {in: goal.order, default: "5"}  # a path inside goal/request/msg
      BatteryAbove:
        kind: condition
        topic: battery
        type: sensor_msgs/msg/BatteryState
        expr: "msg.percentage > {threshold}"     # a port used inside an expression
        ports:
          threshold: {default: "0.2"}

Port rules: ``in: FIELD`` or ``in: FIELD.path.in.it`` (for a mapping field such as
``goal``) takes the attribute's text (a literal; ``{key}`` becomes ``${key}``, the
blackboard value, where the field is a template); ``out: EXPR`` writes the blackboard
key the attribute names (``{key}``) with ``EXPR`` over ``result``/``response``/``msg``
(the leaf's ``store``); a port with neither is substituted where ``{port}`` appears in
the node's expression fields (``expr``, ``success``): a literal as a literal, ``{key}``
as the blackboard name. ``default:`` is BT.CPP's default (text); an input port without
one must be given unless it is ``optional: true`` (then it fills nothing when left out). The bundled ``ros_std.yaml`` is always available; libraries named
by a tree's load (``--library``, ``node_libraries``) come after it and may redefine its
IDs; two of those defining one ID is an error.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from typing import Any, Callable

from bt_ros.suggest import did_you_mean
from bt_ros.yaml_source import Mark, MarkedDict, NotATreeFile, YamlProblem, parse, plain

BUNDLED_DIR = os.path.join(os.path.dirname(__file__), "libraries")
#: Always loaded first.
BUNDLED = (os.path.join(BUNDLED_DIR, "ros_std.yaml"),)
NODE_KEYS = ("kind", "ports", "description")
PORT_KEYS = ("in", "out", "default", "optional", "doc", "type")
#: Fields whose text may hold ``{port}`` placeholders.
EXPRESSION_FIELDS = ("expr", "success")
#: Mapping fields an ``in:`` path may go into, per kind ("" = any mapping field of the kind).
_STORE_KINDS = ("action", "wait_for")
#: Fields an ``in:`` path may name, the field of the leaf included (messages nest, not that deep).
MAX_PATH_PARTS = 20
_PLACEHOLDER = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")

Report = Callable[[str, Mark, str], None]
"""(file, mark, message): an error in a library file."""


@dataclass
class LibraryPort:
    name: str
    direction: str  # "input" | "output" | "placeholder"
    target: str  # input: the field path; output: the expression; placeholder: ""
    default: str | None
    doc: str
    mark: Mark
    type: str = ""
    optional: bool = False  # may be left out, and then fills nothing (Nav2's "start", for example)

    @property
    def required(self) -> bool:
        return self.direction != "output" and self.default is None and not self.optional


@dataclass
class LibraryNode:
    """One custom node ID and the leaf it becomes."""

    node_id: str
    kind: str
    fields: dict[str, Any]  # fixed fields (plain data)
    ports: dict[str, LibraryPort]
    file: str
    mark: Mark
    description: str = ""
    category: str = "action"  # BT.CPP's node type for TreeNodesModel: action or condition


@dataclass
class Libraries:
    """Every node library of one load, by node ID."""

    nodes: dict[str, LibraryNode] = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    #: IDs whose library entry has errors (reported there) -> that library file: a tree
    #: using one hears about the entry, not "unknown node ID".
    broken: dict[str, str] = field(default_factory=dict)

    def get(self, node_id: str) -> LibraryNode | None:
        return self.nodes.get(node_id)


def load_libraries(paths: tuple[str, ...] | list[str], report: Report, registry: Any,
                   read: Callable[[str], str], refusal: Callable[[str], str | None] | None = None) -> Libraries:
    """The bundled library, then ``paths`` in order. ``read`` returns a file's text
    (raising ``tree_files.ReadProblem``); ``refusal`` says why a path may not be read."""
    from bt_ros.tree_files import ReadProblem

    out = Libraries()
    owner: dict[str, str] = {}
    for path, bundled in [*((p, True) for p in BUNDLED), *((p, False) for p in paths)]:
        refused = refusal(path) if refusal is not None and not bundled else None
        if refused:
            report(path, Mark(1, 1), f"node library: {refused}")
            continue
        try:
            text = read(path)
        except ReadProblem as exc:
            report(path, exc.mark or Mark(1, 1), f"node library: {exc.message}")
            continue
        broken: set[str] = set()
        for node in parse_library(text, path, report, registry, broken):
            previous = owner.get(node.node_id)
            if previous is not None and previous != path and not _is_bundled(previous):
                report(path, node.mark, f"node {node.node_id!r} is defined in two node libraries "
                                        f"({previous} and {path})")
                continue
            out.nodes[node.node_id] = node
            owner[node.node_id] = path
        for node_id in broken - set(out.nodes):
            out.broken.setdefault(node_id, path)
        out.files.append(path)
    return out


def _is_bundled(path: str) -> bool:
    return path in BUNDLED


def parse_library(text: str, file: str, report: Report, registry: Any,
                  broken: set[str] | None = None) -> list[LibraryNode]:
    """The nodes of one library file; every problem reported at its place (the IDs of
    entries refused for them added to ``broken``)."""
    try:
        data, duplicates = parse(text, ("nodes",))
    except NotATreeFile:
        report(file, Mark(1, 1), f"{file} is not a node library: a node library is a mapping with 'nodes:'")
        return []
    except YamlProblem as exc:
        report(file, exc.mark if exc.mark.line else Mark(1, 1), exc.message)
        return []
    for message, mark in duplicates:
        report(file, mark, message)
    if not isinstance(data, MarkedDict):
        return []
    for key in data:
        if key != "nodes":
            report(file, data.key_mark(key), f"unknown top-level key {key!r} in a node library (expected 'nodes')")
    nodes = data.get("nodes")
    if not isinstance(nodes, MarkedDict):
        report(file, data.value_mark("nodes"), "'nodes' must be a mapping of node ID: leaf")
        return []
    out = []
    for node_id, body in nodes.items():
        node = _node(node_id, body, nodes.key_mark(node_id), nodes.value_mark(node_id), file, report, registry)
        if node is not None:
            out.append(node)
        elif broken is not None and isinstance(node_id, str):
            broken.add(node_id)
    return out


def _node(node_id: Any, body: Any, mark: Mark, vmark: Mark, file: str, report: Report,
          registry: Any) -> LibraryNode | None:
    if not isinstance(node_id, str) or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", node_id):
        report(file, mark, f"node ID {node_id!r} must be an identifier (letters, digits, _)")
        return None
    if not isinstance(body, MarkedDict):
        report(file, vmark, f"node {node_id!r} must be a mapping (kind, the leaf's fields, ports)")
        return None
    kind = body.get("kind", "action")
    spec = registry.get(kind) if isinstance(kind, str) else None
    if spec is None:
        hint = registry.suggest(kind) if isinstance(kind, str) else None
        report(file, body.value_mark("kind"), f"node {node_id!r}: unknown leaf kind {kind!r}"
                                              + (f" (did you mean {hint!r}?)" if hint else ""))
        return None
    if spec.category.name != "LEAF":
        report(file, body.value_mark("kind"), f"node {node_id!r}: {kind!r} is not a leaf kind")
        return None
    by_name = {f.name: f for f in spec.fields}
    ok = True
    fixed: dict[str, Any] = {}
    for key in body:
        if key in NODE_KEYS:
            continue
        if key not in by_name:
            allowed = [*sorted(by_name), *NODE_KEYS]
            report(file, body.key_mark(key), f"node {node_id!r}: {kind} has no field {key!r}"
                                             f"{did_you_mean(key, allowed)} (fields: {', '.join(allowed)})")
            ok = False
            continue
        fixed[key] = plain(body[key])
    ports: dict[str, LibraryPort] = {}
    raw_ports = body.get("ports")
    if raw_ports is not None and not isinstance(raw_ports, MarkedDict):
        report(file, body.value_mark("ports"), f"node {node_id!r}: 'ports' must be a mapping of port name: "
                                               "{in: FIELD} / {out: EXPRESSION} / {default: TEXT}")
        return None
    for name, pbody in (raw_ports or {}).items():
        port = _port(node_id, kind, name, pbody, raw_ports, by_name, file, report)  # type: ignore[arg-type]
        if port is None:
            ok = False
        else:
            ports[name] = port
    for key in EXPRESSION_FIELDS:
        text = fixed.get(key)
        if isinstance(text, str):
            for match in _PLACEHOLDER.finditer(text):
                if match.group(1) not in ports:
                    report(file, body.value_mark(key), f"node {node_id!r}: {key} uses {{{match.group(1)}}}, which is "
                                                       f"not one of its ports{did_you_mean(match.group(1), ports)}")
                    ok = False
    description = body.get("description", "")
    if not isinstance(description, str):
        report(file, body.value_mark("description"), f"node {node_id!r}: 'description' must be text")
        ok = False
    if not ok:
        return None
    category = "condition" if kind == "condition" else "action"
    return LibraryNode(node_id, kind, fixed, ports, file, mark, description, category)


def _port(node_id: str, kind: str, name: Any, body: Any, container: MarkedDict, by_name: dict[str, Any],
          file: str, report: Report) -> LibraryPort | None:
    mark = container.key_mark(name)
    if not isinstance(name, str) or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", name) or name.startswith("_"):
        report(file, mark, f"node {node_id!r}: port name {name!r} must be an identifier not starting with _")
        return None
    if body is None:
        body = MarkedDict()
    if not isinstance(body, MarkedDict):
        report(file, container.value_mark(name), f"node {node_id!r}, port {name!r}: expected a mapping "
                                                 "({in: FIELD}, {out: EXPRESSION} or {default: TEXT})")
        return None
    for key in body:
        if key not in PORT_KEYS:
            report(file, body.key_mark(key), f"node {node_id!r}, port {name!r}: unknown key {key!r}"
                                             f"{did_you_mean(key, PORT_KEYS)} (keys: {', '.join(PORT_KEYS)})")
            return None
    for key in ("in", "out", "doc", "type"):
        if key in body and not isinstance(body[key], str):
            report(file, body.value_mark(key), f"node {node_id!r}, port {name!r}: {key!r} must be text")
            return None
    default = body.get("default")
    if default is not None and not isinstance(default, (str, int, float, bool)):
        report(file, body.value_mark("default"), f"node {node_id!r}, port {name!r}: 'default' must be a value")
        return None
    if isinstance(default, bool):
        default = "true" if default else "false"
    elif default is not None:
        default = str(default)
    optional = body.get("optional", False)
    if not isinstance(optional, bool):
        report(file, body.value_mark("optional"), f"node {node_id!r}, port {name!r}: 'optional' is true or false")
        return None
    if "in" in body and "out" in body:
        report(file, body.key_mark("out"), f"node {node_id!r}, port {name!r}: a port is 'in' or 'out', not both")
        return None
    doc = body.get("doc", "")
    if "out" in body:
        if kind not in _STORE_KINDS and "store" not in by_name:
            report(file, body.key_mark("out"), f"node {node_id!r}, port {name!r}: a {kind} leaf writes nothing "
                                               "to the blackboard, so it has no output ports")
            return None
        return LibraryPort(name, "output", body["out"], default, doc, mark, body.get("type", ""))
    if "in" in body:
        target = body["in"]
        first = target.split(".", 1)[0]
        spec = by_name.get(first)
        if spec is None:
            report(file, body.value_mark("in"), f"node {node_id!r}, port {name!r}: {kind} has no field {first!r}"
                                                f"{did_you_mean(first, by_name)}")
            return None
        if "." in target and spec.type.name != "mapping":
            report(file, body.value_mark("in"), f"node {node_id!r}, port {name!r}: {first!r} is not a mapping, "
                                                "so it has no fields to fill")
            return None
        if len(target.split(".")) > MAX_PATH_PARTS:
            report(file, body.value_mark("in"), f"node {node_id!r}, port {name!r}: 'in' goes deeper than "
                                                f"{MAX_PATH_PARTS} fields")
            return None
        if any(not part.isidentifier() for part in target.split(".")):
            report(file, body.value_mark("in"), f"node {node_id!r}, port {name!r}: 'in' is a field or a "
                                                "dotted path of field names")
            return None
        return LibraryPort(name, "input", target, default, doc, mark, body.get("type", ""), optional)
    if optional:
        report(file, body.key_mark("optional"), f"node {node_id!r}, port {name!r}: a port used in an expression "
                                                "needs a value: give it a default instead")
        return None
    return LibraryPort(name, "placeholder", "", default, doc, mark, body.get("type", ""))



"""``BtRos*`` node IDs: bt_ros kinds with no BehaviorTree.CPP built-in, in XML and back.

The export (:mod:`bt_ros.btcpp.export`) writes a node whose kind has no faithful BT.CPP
form (``check``, ``log``, ``action``, a ``repeat`` with bt_ros's own timing, a state
machine ...) as a custom node whose ID names the kind (``log`` -> ``BtRosLog``,
``status_queue`` -> ``BtRosStatusQueue``) and whose ports are the kind's fields. The
import reads those IDs back with no node library (:func:`import_node`, called by
:mod:`bt_ros.btcpp.importer`), so an exported file loads back as it was written.

Port values: a text field (string, expression, template, status) is the attribute's
text as it is; any other value is JSON (``goal='{"order":5}'``, ``queue='["RUNNING",
"SUCCESS"]'``), which is YAML flow syntax too. A structured kind (``state_machine``,
whose body is not fields plus children) has one port, ``yaml``: its whole body as
JSON. Blackboard keys inside these values are bt_ros's own names: a native node keeps
them as written, also inside a remapped ``<SubTree>`` (the export writes every SubTree
with ``_autoremap="true"``, so the names are the tree's anyway).

The tree's initial ``blackboard:`` has no XML form either; it is written as JSON in
the ``_bt_ros_blackboard`` attribute of the main ``<BehaviorTree>`` (BT.CPP ignores
attributes of BehaviorTree it does not know).
"""
from __future__ import annotations

import json
import re
from typing import Any

PREFIX = "BtRos"
#: Field types whose value is written as the attribute's text, not as JSON.
TEXT_TYPES = frozenset({"string", "expression", "template", "status"})
#: The one port of a structured kind: its whole body, as JSON.
BODY_PORT = "yaml"
#: Attribute of the main <BehaviorTree> holding the initial blackboard (JSON).
BLACKBOARD_ATTRIBUTE = "_bt_ros_blackboard"
#: Leaf kinds Groot2 shows as conditions (the rest are actions).
CONDITION_KINDS = frozenset({"check", "condition"})
#: JSON nesting accepted in one attribute (deeper is refused, not a RecursionError).
MAX_JSON_DEPTH = 100


def native_id(kind: str) -> str:
    """``status_queue`` -> ``BtRosStatusQueue`` (any character not allowed in an ID: ``_``)."""
    parts = re.split(r"[^A-Za-z0-9]+", kind)
    return PREFIX + "".join(p[:1].upper() + p[1:] for p in parts if p)


def native_kind(node_id: str, registry: Any) -> str | None:
    """The bt_ros kind a ``BtRos*`` ID names in ``registry``, or None."""
    if not node_id.startswith(PREFIX):
        return None
    for kind in _kinds(registry):
        if native_id(kind) == node_id:
            return kind
    return None


def _kinds(registry: Any) -> list[str]:
    kinds = getattr(registry, "kinds", None)
    if callable(kinds):
        return list(kinds())
    return list(getattr(registry, "_specs", {}))


def encode(value: Any, field_type: str | None) -> str:
    """A field value as attribute text (see the module docstring)."""
    if isinstance(value, str) and (field_type in TEXT_TYPES):
        return value
    return json.dumps(_plain(value), ensure_ascii=False, separators=(",", ":"), default=str)


class ValueProblem(ValueError):
    """An attribute's text is not the JSON its field needs."""


def decode(text: str, field_type: str | None) -> Any:
    """Attribute text -> the field value (:func:`encode`'s inverse)."""
    if field_type in TEXT_TYPES:
        return text
    if _depth(text) > MAX_JSON_DEPTH:
        raise ValueProblem(f"nested deeper than {MAX_JSON_DEPTH} levels")
    try:
        return json.loads(text)
    except ValueError as exc:
        raise ValueProblem(f"expected JSON (a number, true/false, [list] or {{mapping}}): {exc}") from None


def _depth(text: str) -> int:
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


# -- import ------------------------------------------------------------------------------
def import_node(imp: Any, kind: str, el: Any, attrs: dict[str, str], file: str, scope: Any,
                stack: tuple[str, ...]) -> Any:
    """A ``BtRos*`` element as a document node (``imp``: the importer's state), or None
    with every problem reported at its attribute."""
    from bt_ros.btcpp.importer import _node_of, _put
    from bt_ros.suggest import did_you_mean
    from bt_ros.yaml_source import MarkedDict

    spec = imp.registry.get(kind)
    node_id = native_id(kind)
    body = MarkedDict()
    body.mark = el.mark
    ok = True
    if spec.parse is not None:  # structured: the whole body in one port
        for attr in attrs:
            if attr != BODY_PORT:
                imp.report(file, el.name_mark(attr), f"{node_id} has no port {attr!r} (its body is port {BODY_PORT!r})")
                ok = False
        if BODY_PORT not in attrs:
            imp.report(file, el.mark, f"{node_id} needs port {BODY_PORT!r} (its body, as JSON)")
            return None
        try:
            value = decode(attrs[BODY_PORT], None)
        except ValueProblem as exc:
            imp.report(file, el.value_mark(BODY_PORT), f"{node_id}: port {BODY_PORT!r}: {exc}")
            return None
        if not isinstance(value, dict):
            imp.report(file, el.value_mark(BODY_PORT), f"{node_id}: port {BODY_PORT!r} must be a JSON mapping")
            return None
        if el.children:
            imp.report(file, el.children[0].mark, f"{node_id} takes no child elements (its body is in {BODY_PORT!r})")
            return None
        marked = _marked(value, el.value_mark(BODY_PORT))
        return _node_of(kind, marked, el.mark) if ok else None
    by_name = {f.name: f for f in spec.fields}
    for attr, text in attrs.items():
        field = by_name.get(attr)
        if field is None:
            imp.report(file, el.name_mark(attr), f"{node_id} has no port {attr!r}{did_you_mean(attr, by_name)} "
                                                 f"(ports: {', '.join(by_name) or 'none'})")
            ok = False
            continue
        try:
            value = decode(text, field.type.name)
        except ValueProblem as exc:
            imp.report(file, el.value_mark(attr), f"{node_id}: port {attr!r}: {exc}")
            ok = False
            continue
        _put(body, attr, _marked(value, el.value_mark(attr)), el.name_mark(attr), el.value_mark(attr))
    attached = imp.attach_children(el, file, scope, stack, body, node_id, spec.category.value)
    if attached is None:
        return None
    ok = ok and attached
    return _node_of(kind, body, el.mark) if ok else None


def _marked(value: Any, mark: Any) -> Any:
    """Plain JSON data as Marked containers (the loader wants marks to point at)."""
    from bt_ros.yaml_source import MarkedDict, MarkedList

    if isinstance(value, dict):
        out = MarkedDict()
        out.mark = mark
        for k, v in value.items():
            out[k] = _marked(v, mark)
            out.key_marks[k] = mark
            out.value_marks[k] = mark
        return out
    if isinstance(value, list):
        items = MarkedList()
        items.mark = mark
        for v in value:
            items.append(_marked(v, mark))
            items.item_marks.append(mark)
        return items
    return value


def import_blackboard(imp: Any, element: Any, file: str) -> dict[str, Any] | None:
    """The ``_bt_ros_blackboard`` of a <BehaviorTree> (reported and None when it is not a JSON mapping)."""
    text = element.attrs.get(BLACKBOARD_ATTRIBUTE)
    if text is None:
        return None
    try:
        value = decode(text, None)
    except ValueProblem as exc:
        imp.report(file, element.value_mark(BLACKBOARD_ATTRIBUTE), f"{BLACKBOARD_ATTRIBUTE}: {exc}")
        return None
    if not isinstance(value, dict):
        imp.report(file, element.value_mark(BLACKBOARD_ATTRIBUTE), f"{BLACKBOARD_ATTRIBUTE} must be a JSON mapping")
        return None
    return value

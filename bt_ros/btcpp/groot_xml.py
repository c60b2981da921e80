"""A tree's shape as BT.CPP v4 XML with ``_uid`` attributes: what Groot2 shows.

Groot2 draws a monitored tree (Groot2Publisher's FULLTREE) or a replayed one (a
``.btlog``'s header) from XML whose every node carries a ``_uid``; statuses then come
by uid. This module writes that XML from a structure document (``display.describe``'s
``root``: name, path, kind, children), which is what both a live tree and a recording
have. Built-in kinds get their BT.CPP IDs (:data:`bt_ros.btcpp.mapping.KIND_TO_ID`);
other kinds the ``BtRos<Kind>`` IDs of :mod:`bt_ros.btcpp.native`, declared in a
``<TreeNodesModel>``. It carries no ports: it is for watching, not for editing
(``bt_ros convert`` writes the full file). Uids are 1, 2, ... in tree order (parents
before children), as BT.CPP numbers the nodes it creates.
"""
from __future__ import annotations

import re
from typing import Any
from xml.sax.saxutils import quoteattr

from bt_ros.btcpp.mapping import BUILTINS, KIND_TO_ID

__all__ = ["MAIN_TREE_ID", "node_id", "structure_xml", "tree_xml"]

MAIN_TREE_ID = "MainTree"
#: Characters XML 1.0 cannot hold (a node name is the tree author's text).
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")
_CONDITION_KINDS = frozenset({"check", "condition", "topic_condition", "expression"})


def node_id(kind: str) -> str:
    """The BT.CPP node ID a bt_ros kind is shown as."""
    builtin = KIND_TO_ID.get(kind)
    if builtin is not None:
        return builtin
    return "BtRos" + "".join(part[:1].upper() + part[1:] for part in re.split(r"[^0-9A-Za-z]+", kind) if part)


def _category(node_id_: str, kind: str, children: int) -> str:
    builtin = BUILTINS.get(node_id_)
    if builtin is not None:
        return builtin.category.capitalize()
    if children == 0:
        return "Condition" if kind in _CONDITION_KINDS or kind.endswith("condition") else "Action"
    return "Decorator" if children == 1 and kind not in ("sequence", "fallback", "parallel") else "Control"


def _attr(text: Any) -> str:
    return quoteattr(_NOT_XML.sub("\ufffd", str(text)))


def structure_xml(root: dict[str, Any], tree_id: str = MAIN_TREE_ID) -> tuple[str, dict[str, int]]:
    """(XML text, {node path: uid}) for a structure document; iterative (any depth)."""
    uids: dict[str, int] = {}
    models: dict[str, str] = {}
    lines = ['<root BTCPP_format="4">', f'    <BehaviorTree ID={_attr(tree_id)} _fullpath="">']
    # (document, depth) to open, or (None, depth, closing tag) to close
    stack: list[tuple[Any, int, str]] = [(root, 2, "")]
    while stack:
        doc, depth, closing = stack.pop()
        pad = "    " * depth
        if doc is None:
            lines.append(f"{pad}</{closing}>")
            continue
        kind = str(doc.get("kind", ""))
        children = [c for c in doc.get("children", ()) if isinstance(c, dict)]
        nid = node_id(kind)
        uid = len(uids) + 1
        uids[str(doc.get("path", uid))] = uid
        if nid not in BUILTINS:
            models.setdefault(nid, _category(nid, kind, len(children)))
        head = f"{pad}<{nid} name={_attr(doc.get('name', ''))} _uid=\"{uid}\""
        if not children:
            lines.append(head + "/>")
            continue
        lines.append(head + ">")
        stack.append((None, depth, nid))
        stack.extend((c, depth + 1, "") for c in reversed(children))
    lines.append("    </BehaviorTree>")
    lines.append("    <TreeNodesModel>")
    for nid, category in sorted(models.items()):
        lines.append(f"        <{category} ID={_attr(nid)}/>")
    lines.append("    </TreeNodesModel>")
    lines.append("</root>")
    return "\n".join(lines) + "\n", uids


def tree_xml(tree: Any, uids: bool = True) -> tuple[str, dict[str, int]]:
    """A live :class:`bt_ros.tree.Tree` as :func:`structure_xml` writes it."""
    from bt_ros.display import describe

    return structure_xml(describe(tree)["root"])


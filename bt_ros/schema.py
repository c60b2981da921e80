"""JSON Schema of the tree format, generated from the registered node kinds.

Editors (VS Code's YAML extension, for one) use it for completion and checks while
typing. It describes shapes only; the loader's errors remain the authority (it also
checks expressions, thresholds and subtree names, which a schema cannot).
"""
from __future__ import annotations

import json
from typing import Any

from bt_ros.registry import Registry, default_registry
from bt_ros.spec import Category, NodeKind

SCHEMA_ID = "https://github.com/bt-ros/bt_ros/tree.schema.json"


def _kind_schema(spec: NodeKind, name: str) -> dict[str, Any]:
    props: dict[str, Any] = {"name": {"type": "string", "description": "Node name in status paths."}}
    required: list[str] = []
    for f in spec.fields:
        props[f.name] = f.json_schema()
        if f.required:
            required.append(f.name)
    body: dict[str, Any]
    if spec.schema_body is not None:
        body = spec.schema_body()
    elif spec.category is Category.CONTROL:
        props["children"] = {"$ref": "#/$defs/children"}
        body = {
            "oneOf": [
                {"$ref": "#/$defs/children"},
                {"type": "object", "properties": props, "required": ["children", *required], "additionalProperties": False},
            ]
        }
    elif spec.category is Category.DECORATOR:
        props["child"] = {"$ref": "#/$defs/node"}
        body = {"type": "object", "properties": props, "required": ["child", *required], "additionalProperties": False}
    else:
        obj = {"type": "object", "properties": props, "additionalProperties": False}
        if required:
            obj["required"] = required
        options: list[dict[str, Any]] = [obj]
        if not required:
            options.append({"type": "null"})
        if len(required) == 1:
            options.append(props[required[0]] or {})
        body = {"anyOf": options} if len(options) > 1 else obj
    return {
        "type": "object",
        "description": spec.doc,
        "properties": {name: body},
        "required": [name],
        "additionalProperties": False,
    }


def tree_schema(registry: Registry | None = None) -> dict[str, Any]:
    registry = registry or default_registry()
    kinds = []
    for name in registry.names():
        spec = registry.get(name)
        assert spec is not None  # names() lists registered kinds only
        kinds.append(_kind_schema(spec, name))
    kinds.append(
        {
            "type": "object",
            "description": "Use a tree defined under 'subtrees:'.",
            "properties": {
                "subtree": {
                    "anyOf": [
                        {"type": "string"},
                        {
                            "type": "object",
                            "properties": {"tree": {"type": "string"}, "name": {"type": "string"}},
                            "required": ["tree"],
                            "additionalProperties": False,
                        },
                    ]
                }
            },
            "required": ["subtree"],
            "additionalProperties": False,
        }
    )
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "bt_ros behavior tree file",
        "type": "object",
        "properties": {
            "blackboard": {"type": ["object", "null"], "description": "Initial blackboard values."},
            "include": {
                "description": "Files whose subtrees become available (relative to this file).",
                "anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}],
            },
            "subtrees": {
                "type": ["object", "null"],
                "additionalProperties": {"$ref": "#/$defs/node"},
                "description": "Named trees, used with {subtree: NAME}.",
            },
            "root": {"$ref": "#/$defs/node"},
        },
        "additionalProperties": False,
        "$defs": {
            "node": {"oneOf": kinds},
            "children": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/node"}},
        },
    }


def schema_text(registry: Registry | None = None) -> str:
    return json.dumps(tree_schema(registry), indent=2, ensure_ascii=False) + "\n"

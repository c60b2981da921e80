"""The JSON Schema for editors: shipped, current, and in agreement with the loader."""
from __future__ import annotations

import json
import os

import jsonschema
import pytest
import yaml

import bt_ros
from bt_ros.registry import Registry, builtin_classes
from bt_ros.schema import tree_schema
from bt_ros.yaml_source import parse

from conftest import TREES

SHIPPED = os.path.join(os.path.dirname(bt_ros.__file__), "tree.schema.json")


@pytest.fixture(scope="module")
def validator():
    with open(SHIPPED, encoding="utf-8") as f:
        schema = json.load(f)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_the_shipped_schema_matches_the_built_in_and_ros_kinds():
    # Regenerate with: bt_ros schema -o bt_ros/tree.schema.json
    with open(SHIPPED, encoding="utf-8") as f:
        shipped = json.load(f)
    from bt_ros.ros.kinds import ros_classes

    expected = tree_schema(Registry([*builtin_classes(), *ros_classes()]))
    assert shipped == expected, "bt_ros/tree.schema.json is stale"


def test_the_example_trees_satisfy_the_schema(validator):
    for folder, _, files in os.walk(TREES):
        for name in files:
            if name.endswith(".yaml") and name != "bad.yaml":  # bad.yaml is the README's invalid sample
                with open(os.path.join(folder, name), encoding="utf-8") as f:
                    data = json.loads(json.dumps(parse(f.read())[0], default=str))  # YAML 1.2 booleans, as the loader reads it
                errors = list(validator.iter_errors(data))
                assert not errors, (name, [e.message for e in errors[:3]])


@pytest.mark.parametrize(
    "text",
    [
        "root: {sequence: [{chek: {expr: x}}]}",
        "root: {retry: {attemps: 2, child: {always_success: {}}}}",
        "root: {inverter: {children: [{always_success: {}}]}}",
        "root: {wait: {seconds: fast}}",
        "rot: {always_success: {}}",
        "root: {status_queue: {queue: [DONE]}}",
    ],
)
def test_the_schema_rejects_what_the_loader_rejects(validator, text):
    assert list(validator.iter_errors(yaml.safe_load(text)))
    with pytest.raises(bt_ros.TreeLoadError):
        bt_ros.load_string(text)

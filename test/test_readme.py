"""The README's tree snippets are real: every one loads (subtrees it only names are
stubbed), so the documentation cannot drift from the format."""
from __future__ import annotations

import os
import re

import pytest

from bt_ros import TreeLoadError, load_string
from bt_ros.yaml_source import parse

from conftest import REPO

with open(os.path.join(REPO, "README.md"), encoding="utf-8") as f:
    README = f.read()

BLOCKS = re.findall(r"```yaml\n(.*?)```", README, re.S)
BLACKBOARD = "blackboard: {battery: 1, picked: 0, goal: 3, door_open: false, estop: false, attempts: 0, goal_x: 1.0}\n"


def _stubs(text: str) -> str:
    names = sorted(set(re.findall(r"\"?subtree\"?: \"?(\w+)", text)) - set(re.findall(r"^  (\w+):", text, re.M)))
    return "subtrees: {" + ", ".join(f"{n}: {{always_success: {{}}}}" for n in names) + "}\n" if names else ""


def _nodes(block: str) -> list[str]:
    """The nodes of a snippet block: one per top-level key, or one per list item, as YAML."""
    import json

    data, _ = parse(block)
    items = data if isinstance(data, list) else [{k: v} for k, v in data.items()]
    return [json.dumps(item) for item in items]


WHOLE = [b for b in BLOCKS if "root:" in b]
# Snippets of nodes; the format overview with placeholders ("child, child", "{...}") is not one.
LINES = [n for b in BLOCKS if "root:" not in b and "{...}" not in b for n in _nodes(b)]


def test_the_readme_has_snippets_to_check():
    assert len(WHOLE) >= 2 and len(LINES) >= 20


@pytest.mark.parametrize("block", WHOLE, ids=lambda b: b.strip().splitlines()[0][:40])
def test_every_whole_tree_in_the_readme_loads(block):
    text = block if "subtrees:" in block else _stubs(block) + block
    if "blackboard:" not in text:
        text = BLACKBOARD + text
    try:
        load_string(text, filename="README.md")
    except TreeLoadError as exc:
        if "nav2_msgs" in str(exc):  # an example for Nav2 users; nav2 is not installed here
            pytest.skip("needs nav2_msgs")
        raise


@pytest.mark.parametrize("line", LINES)
def test_every_one_line_node_in_the_readme_loads(line):
    text = BLACKBOARD + _stubs(line) + "root: " + line + "\n"
    try:
        load_string(text, filename="README.md")
    except TreeLoadError as exc:
        if "nav2_msgs" in str(exc):
            pytest.skip("needs nav2_msgs")
        raise

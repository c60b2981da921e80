"""One renderer: ``bt_ros show``/``tick`` and ``bt_ros watch`` draw a tree with the same
function, from ``Tree.snapshot()``-shaped data (watch only has the executor's JSON)."""
from __future__ import annotations

import json
import textwrap
from typing import Any

from bt_ros import ManualClock, Tree, load_string
from bt_ros.display import ASCII_STATUS_MARKS, STATUS_MARKS, describe, label, render_lines, render_text
from bt_ros.watch import render_snapshot

MIXED = """
blackboard: {battery: 0.1}
root:
  sequence:
    name: main
    children:
      - always_success: {}
      - parallel: {success_threshold: 1, children: [{wait: 1}, {wait: {name: slow, seconds: 2}}]}
      - fallback: [{check: {name: charged, expr: "battery > 0.5"}}, {check: "battery > 0.2"}]
      - wait: 3
"""

MACHINE = """
blackboard: {low: false}
root:
  state_machine:
    name: robot
    initial: work
    states:
      work: {wait: {name: work, seconds: 5}}
      charge: {sequence: [{set: {values: {low: false}}}, {always_success: {}}]}
    transitions:
      - {from: work, to: charge, when: {check: {name: battery_low, expr: "low"}}}
      - {from: charge, to: done, on: SUCCESS}
    final: {done: SUCCESS}
"""


def _run(text: str, ticks: int) -> Tree:
    tree = load_string(textwrap.dedent(text))
    clock = ManualClock()
    tree.bind(clock=clock)
    for _ in range(ticks):
        tree.tick()
        clock.advance(0.5)
    return tree


def _watch_tree_lines(doc: dict[str, Any]) -> list[str]:
    """The tree part of watch's plain view: between the header's blank line and the blackboard."""
    lines = render_snapshot({"node": "/bt", **json.loads(json.dumps(doc))}).splitlines()
    body = lines[lines.index("") + 1:]
    return body[: body.index("")] if "" in body else body


def test_one_renderer_watch_draws_exactly_what_tick_draws():
    tree = _run(MIXED, 3)
    statuses = tree.statuses()
    assert _watch_tree_lines(tree.snapshot(statuses)) == render_text(tree, statuses).splitlines()
    lines = render_text(tree, statuses).splitlines()
    assert lines[0] == "✗ → main"
    assert "always_success" in lines[1] and lines[1].startswith("    ├── ✓ ")
    assert "✓ ⇒ 1/2" in lines[2]
    assert lines[4] == "    │   └── · wait slow (2 s)"
    assert lines[6].endswith("✗ check charged (battery > 0.5)  <- 'battery > 0.5' is false")
    assert lines[7].endswith("✗ check: battery > 0.2  <- 'battery > 0.2' is false")
    assert lines[8] == "    └── · wait: 3 s"


def test_one_renderer_idle_has_one_mark_in_tick_and_watch():
    tree = _run(MIXED, 0)
    statuses = tree.statuses()
    assert STATUS_MARKS["IDLE"] == "·" and ASCII_STATUS_MARKS["IDLE"] == "-"
    for lines in (render_text(tree, statuses).splitlines(), _watch_tree_lines(tree.snapshot(statuses))):
        assert lines[0] == "· → main"
        assert all("· " in line for line in lines)
    ascii_lines = render_text(tree, statuses, unicode=False).splitlines()
    assert ascii_lines[0] == "- -> main" and ascii_lines[-1] == "    `-- - wait: 3 s"


def test_one_renderer_leaf_labels_follow_one_rule():
    leaf = {"kind": "check", "name": "check_2", "path": "a/check_2", "details": "x > 1"}
    assert label(leaf) == "check: x > 1"
    assert label({**leaf, "name": "ok"}) == "check ok (x > 1)"
    assert label({**leaf, "name": "ok"}, show_name=False) == "check: x > 1"
    control = {"kind": "repeat", "name": "repeat_1", "details": "3 times", "children": [leaf]}
    assert label(control) == "repeat (3 times)"
    assert label({"kind": "parallel", "name": "p", "details": "1/2", "children": [leaf, leaf]}, unicode=False) == "=> 1/2 p"
    assert label({"kind": "my_plugin", "name": "mine"}) == "my_plugin mine"


def test_one_renderer_state_machine_roles_and_transitions_in_show_and_watch():
    tree = _run(MACHINE, 0)
    assert render_text(tree).splitlines() == [
        "state_machine robot (in work)",
        "    ├── on SUCCESS: charge -> done",
        "    ├── final done: SUCCESS",
        "    ├── [work] wait: 5 s",
        "    ├── [charge] →",
        "    │   ├── set: low = False",
        "    │   └── always_success",
        "    └── when work -> charge: check battery_low (low)",
    ]
    tree.blackboard.set("low", True)
    tree.tick()
    statuses = tree.statuses()
    shown = render_text(tree, statuses).splitlines()
    assert shown[0] == "✓ state_machine robot (in done)"
    # watch with the extra structure draws the same; with the executor's plain snapshot it
    # still names each state's body, and leaves out what the snapshot does not carry.
    assert _watch_tree_lines(describe(tree, statuses)) == shown
    plain = _watch_tree_lines(tree.snapshot(statuses))
    assert plain == [line for line in shown if "on SUCCESS" not in line and "final " not in line][:-1] + [
        "    └── ✓ check battery_low (low)"]


def test_one_renderer_cuts_long_lines_and_lets_watch_paint_each_item():
    tree = _run(MIXED, 1)
    root = tree.snapshot()["root"]
    painted: list[str] = []
    lines = render_lines(root, width=30, paint=lambda text, item: painted.append(item["path"]) or f"<{text}>")
    assert painted == [n.path for n in tree.nodes]
    assert all(len(line) - 2 < 30 for line in lines)  # the whole line, "<" and ">" aside
    assert any(line.endswith("…>") for line in lines)
    assert render_lines(root, marks=False)[0] == "→ main"

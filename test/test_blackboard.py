"""The blackboard: one key/value store per tree, initialised from the tree file."""
from __future__ import annotations

import pytest

from bt_ros import Blackboard, Context, Tree
from bt_ros.leaves import AlwaysSuccess

from engine_helpers import Harness, control, leaf, load, load_errors

TEXT = """\
blackboard:
  battery: 0.9
  name: robot
  waypoints: [[0, 0], [1, 2]]
  limits: {speed: 1.5}
  armed: false
  nothing: null
root:
  sequence:
    name: main
    children:
      - check: "battery > 0.5"
      - set: {values: {battery: "battery - 0.1", visits: 1}}
"""

INITIAL = {
    "battery": 0.9,
    "name": "robot",
    "waypoints": [[0, 0], [1, 2]],
    "limits": {"speed": 1.5},
    "armed": False,
    "nothing": None,
}


def test_the_blackboard_starts_with_the_values_the_tree_file_declares():
    tree = load(TEXT)
    assert tree.blackboard.data == INITIAL
    assert type(tree.blackboard.data["waypoints"]) is list  # plain data, not YAML bookkeeping
    assert type(tree.blackboard.data["limits"]) is dict
    assert tree.blackboard.revision == 0


def test_a_tree_without_a_blackboard_section_starts_empty():
    tree = load("root: {always_success: {}}")
    assert tree.blackboard.data == {}
    assert len(tree.blackboard) == 0


def test_values_can_be_set_and_read_back():
    board = load(TEXT).blackboard
    board.set("armed", True)
    board.set("goal", {"x": 1})
    assert board.get("armed") is True
    assert board["goal"] == {"x": 1}
    assert board.get("absent") is None
    assert board.get("absent", 7) == 7
    assert "goal" in board and "absent" not in board
    with pytest.raises(KeyError):
        board["absent"]
    assert set(board) == set(INITIAL) | {"goal"}


def test_the_revision_increments_on_every_write_that_changes_a_value():
    board = load(TEXT).blackboard
    board.set("armed", True)
    assert board.revision == 1
    board.set("armed", True)  # the value it holds: no change (test_memo.py has the cases)
    assert board.revision == 1
    board.update({"a": 1, "b": 2})
    assert board.revision == 2
    board.update({})  # nothing written
    assert board.revision == 2


def test_reading_does_not_change_the_revision():
    board = load(TEXT).blackboard
    board.get("battery")
    board["name"]
    _ = "armed" in board
    list(board)
    assert board.revision == 0


def test_nodes_write_through_the_blackboard_so_the_revision_counts_their_writes():
    h = Harness(text=TEXT)
    assert h.tick() == "S S S"
    assert h.tree.blackboard.revision == 1
    assert h.tree.blackboard.data["battery"] == pytest.approx(0.8)
    assert h.tree.blackboard.data["visits"] == 1


def test_nodes_see_a_value_set_from_outside_the_tree_on_their_next_tick():
    h = Harness(text=TEXT)
    h.tree.blackboard.set("battery", 0.1)
    assert h.tick() == "F F -"


def test_reset_restores_the_initial_values_and_keeps_the_dict_identity():
    h = Harness(text=TEXT)
    board = h.tree.blackboard
    data = board.data
    h.tick()
    board.set("extra", 1)
    data["waypoints"].append([9, 9])  # mutate a nested initial value in place
    data["limits"]["speed"] = 0.0
    revision = board.revision
    board.reset()
    assert board.data is data
    assert data == INITIAL
    assert board.revision > revision
    # the nodes still read and write the same dict
    board.set("battery", 0.3)
    assert h.tick() == "F F -"


def test_reset_can_be_repeated_and_always_gives_the_initial_values():
    board = load(TEXT).blackboard
    for _ in range(3):
        board.data["waypoints"].clear()
        board.reset()
        assert board.data == INITIAL


def test_two_trees_loaded_from_the_same_text_do_not_share_a_blackboard():
    first, second = load(TEXT), load(TEXT)
    assert first.blackboard is not second.blackboard
    assert first.blackboard.data is not second.blackboard.data
    first.blackboard.set("battery", 0.0)
    first.blackboard.data["waypoints"].append([5, 5])
    first.blackboard.data["limits"]["speed"] = 9.0
    assert second.blackboard.data == INITIAL
    h1, h2 = Harness(tree=first), Harness(tree=second)
    assert h1.tick() == "F F -"
    assert h2.tick() == "S S S"
    assert first.blackboard.data["battery"] == 0.0


def test_a_blackboard_copies_the_initial_mapping_it_is_given():
    initial = {"items": [1, 2]}
    board = Blackboard(initial)
    board.data["items"].append(3)
    board.set("new", 1)
    assert initial == {"items": [1, 2]}
    board.reset()
    assert board.data == {"items": [1, 2]}


def test_the_context_bind_creates_uses_the_trees_own_blackboard():
    tree = load(TEXT)
    ctx = tree.bind()
    assert ctx.blackboard is tree.blackboard


def test_binding_a_context_with_another_blackboard_is_refused():
    tree = Tree(AlwaysSuccess("a"))
    with pytest.raises(ValueError):
        tree.bind(Context(blackboard=Blackboard()))


def test_set_writes_are_visible_to_a_later_check_in_the_same_tick():
    h = Harness(
        control("sequence", "main", leaf("set", "s", values={"count": "count + 1"}),
                leaf("check", "c", expr="count == 1")),
        blackboard={"count": 0},
    )
    assert h.tick() == "S S S"
    assert h.tick() == "F S F"


@pytest.mark.parametrize("key", ["1st", "_private", "has space", "a-b"])
def test_blackboard_keys_must_be_identifiers(key):
    errors = load_errors(f'blackboard: {{"{key}": 1}}\nroot: {{always_success: {{}}}}')
    assert key in errors[0].message


def test_a_blackboard_section_that_is_not_a_mapping_is_a_load_error():
    errors = load_errors("blackboard: [1, 2]\nroot: {always_success: {}}")
    assert "blackboard" in errors[0].message

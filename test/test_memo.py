"""The memo of ``check`` and ``set`` (skip an evaluation whose inputs did not change)
and the blackboard rule it rests on: a write of the value a key already holds is no
change. Pure engine, no ROS.

The memo must be invisible: the differential test at the end runs seeded random trees
twice, with the memo and with ``Blackboard.memo`` off (every node evaluates on every
tick), under random writes from outside between ticks, and compares every tick.
"""
from __future__ import annotations

import copy
import json
import math
import random
from typing import Any

import pytest

from bt_ros import FAILURE, SUCCESS, Tree
from bt_ros.blackboard import Blackboard, BlackboardValueError, same_value
from bt_ros.composites import Sequence
from bt_ros.leaves import AlwaysFailure, AlwaysSuccess, Check
from bt_ros.node import Node

from engine_helpers import Harness, control, decorator, leaf, load, queue, tree_text


class Counted:
    """A blackboard value that counts the comparisons made with it (a plugin may
    store any object): how a test sees whether an expression was evaluated."""

    def __init__(self, value: int) -> None:
        self.value = value
        self.compared = 0

    def __gt__(self, other: Any) -> bool:
        self.compared += 1
        return self.value > other

    def __add__(self, other: Any) -> int:
        self.compared += 1
        return self.value + other


def bound(text: str, memo: bool = True) -> Tree:
    tree = load(text)
    tree.blackboard.memo = memo
    tree.bind()
    return tree


# -- the blackboard: no-op writes ----------------------------------------------------

@pytest.mark.parametrize("old, new", [
    (1, 1), ("a", "a"), (True, True), (None, None), (2.5, 2.5), (0.0, 0.0), (-0.0, -0.0),
    (b"x", b"x"), (10**30, 10**30), ("é" * 3, "é" * 3),
])
def test_a_write_of_the_value_a_key_holds_does_not_move_the_revision(old, new):
    board = Blackboard({"k": old})
    held = board.data["k"]
    board.set("k", new)
    board.update({"k": new})
    assert board.revision == 0 and board.revision_of("k") == 0
    assert board.data["k"] is held  # nothing written: the key keeps its object
    assert same_value(old, new)


@pytest.mark.parametrize("old, new", [
    (1, 2), (1, 1.0), (1, True), (1.0, True), (0, False), (0.0, -0.0), (-0.0, 0.0),
    (math.nan, math.nan), ("a", "b"), (None, 0), ([1], [1]), ([1], [True]), ((1,), (1,)),
    ({"a": 1}, {"a": 1}),
])
def test_a_write_of_another_value_moves_the_revision_and_the_keys_stamp(old, new):
    board = Blackboard({"k": old, "other": 0})
    board.set("k", new)
    assert board.revision == 1 and board.revision_of("k") == 1 and board.revision_of("other") == 0
    assert repr(board.data["k"]) == repr(new) and type(board.data["k"]) is type(new)
    board.update({"k": old, "other": 0})  # one change among the two: one revision
    assert board.revision == 2 and board.revision_of("k") == 2 and board.revision_of("other") == 0
    assert not same_value(old, new)


def test_the_same_nan_object_and_the_same_list_object_still_count_as_changes():
    nan = float("nan")
    board = Blackboard({"f": nan, "l": [1]})
    board.set("f", nan)
    assert board.revision == 1
    items = board.data["l"]
    items.append(2)  # changed in place, then written back
    board.set("l", items)
    assert board.revision == 2 and board.revision_of("l") == 2


def test_a_refused_value_is_refused_even_when_it_equals_what_the_key_holds():
    board = Blackboard({"s": "ok"})
    board.data["s"] = "x" * 1_000_001  # around the API, as a plugin could
    with pytest.raises(BlackboardValueError):
        board.set("s", "x" * 1_000_001)


def test_reset_and_writes_around_the_api_count_as_changes_of_every_key():
    board = Blackboard({"a": 1})
    board.set("b", 2)
    board.reset()
    assert board.revision == 2 and board.revision_of("a") == 2 and board.revision_of("b") == 2
    board.data["a"] = 5
    board.revision += 1  # what code that writes data directly must do
    assert board.revision == 3 and board.revision_of("a") == 3 and board.revision_of("never") == 3
    board.revision = 0  # never back: later writes must stay newer than what nodes saw
    assert board.revision == 4


# -- check ---------------------------------------------------------------------------

def test_a_check_evaluates_again_only_when_a_key_it_reads_changed():
    tree = bound(tree_text(control("sequence", "s", leaf("check", "c", expr="n > 0"),
                                   leaf("set", "busy", values={"other": "other + 1"})),
                           {"other": 0, "n": 0}))
    counted = Counted(1)
    tree.blackboard.set("n", counted)
    for _ in range(5):  # "busy" moves the revision on every tick; n does not change
        assert tree.tick() is SUCCESS
    assert counted.compared == 1 and tree.blackboard["other"] == 5
    tree.blackboard.set("n", Counted(-1))
    assert tree.tick() is FAILURE
    assert tree.failure() == ("s/c", "'n > 0' is false")
    tree.blackboard.set("unrelated", 1)
    assert tree.tick() is FAILURE and tree.failure() == ("s/c", "'n > 0' is false")


def test_a_check_flips_on_every_kind_of_change_of_its_input():
    h = Harness(leaf("check", "c", expr="x > 0"), blackboard={"x": 1})
    board = h.tree.blackboard
    steps = [
        (lambda: None, "S"),
        (lambda: board.set("x", 0), "F"),
        (lambda: board.update({"x": 2, "y": 1}), "S"),
        (lambda: board.set("x", -1), "F"),
        (board.reset, "S"),  # back to x: 1
        (lambda: (board.data.__setitem__("x", -5), setattr(board, "revision", board.revision + 1)), "F"),
        (lambda: board.set("x", 3), "S"),
    ]
    for change, row in steps:
        change()
        assert h.tick() == row
        assert h.ticked == ["c"]  # the memo answers from inside tick(): still ticked and traced


def test_a_failed_evaluation_is_remembered_with_its_reason_and_redone_when_the_input_comes():
    h = Harness(leaf("check", "c", expr="missing > 1"), blackboard={"x": 1})
    for _ in range(2):
        assert h.tick() == "F"
        assert h.tree.failure() == ("c", "name 'missing' is not defined (expression 'missing > 1')")
    h.tree.blackboard.set("missing", 2)
    assert h.tick() == "S" and h.tree.root.reason is None


def test_a_check_with_several_names_watches_all_of_them():
    h = Harness(leaf("check", "c", expr="a < b and not c"), blackboard={"a": 1, "b": 2, "c": False})
    board = h.tree.blackboard
    assert h.tick() == "S"
    for key, value, row in [("c", True, "F"), ("c", False, "S"), ("a", 5, "F"), ("b", 9, "S")]:
        board.set(key, value)
        assert h.tick() == row


def test_a_guard_evaluates_its_condition_again_only_when_a_key_it_reads_changed():
    h = Harness(decorator("guard", "g", queue("work", "R"), expr="n > 0"), blackboard={"n": 0, "t": 0})
    counted = Counted(1)
    board = h.tree.blackboard
    board.set("n", counted)
    for i in range(4):
        board.set("t", i + 1)  # the revision moves; n does not
        assert h.tick() == "R R"
    assert counted.compared == 1
    board.set("n", Counted(-1))
    assert h.tick() == "F -" and h.halted == ["work"]
    assert h.tree.failure() == ("g", "guard 'n > 0' is false")
    board.set("n", "text")
    assert h.tick() == "F -"
    assert h.tree.failure() == ("g", "TypeError: '>' not supported between instances of 'str' and 'int' "
                                     "(expression 'n > 0')")


def test_a_check_of_a_constant_is_evaluated_once():
    tree = bound(tree_text(leaf("check", "c", expr="1 > 2")))
    for _ in range(3):
        assert tree.tick() is FAILURE
        assert tree.failure() == ("c", "'1 > 2' is false")


def test_with_the_memo_off_every_tick_evaluates():
    for memo, expected in [(True, 1), (False, 4)]:
        tree = bound(tree_text(leaf("check", "c", expr="n > 0"), {"n": 0}), memo=memo)
        counted = Counted(1)
        tree.blackboard.set("n", counted)
        for _ in range(4):
            assert tree.tick() is SUCCESS
        assert counted.compared == expected


# -- set -----------------------------------------------------------------------------

def test_a_set_that_reads_its_own_key_runs_on_every_tick():
    tree = bound(tree_text(decorator("repeat", "r", leaf("set", "count", values={"x": "x + 1"}), count=-1),
                           {"x": 0}))
    for i in range(1, 8):
        tree.tick()
        assert tree.blackboard["x"] == i and tree.blackboard.revision == i


def test_a_set_is_skipped_while_its_input_and_its_key_hold_and_runs_again_when_one_changes():
    tree = bound(tree_text(leaf("set", "s", values={"y": "n + 1"}), {"n": 0, "y": 0}))
    counted = Counted(1)
    board = tree.blackboard
    board.set("n", counted)
    for _ in range(4):
        assert tree.tick() is SUCCESS
    assert counted.compared == 1 and board["y"] == 2 and board.revision == 2  # n, then y once
    board.set("y", 7)  # someone else writes the key: the next run writes it back
    assert tree.tick() is SUCCESS and board["y"] == 2 and counted.compared == 2
    board.set("n", Counted(5))
    assert tree.tick() is SUCCESS and board["y"] == 6


def test_a_set_whose_value_is_a_container_writes_it_on_every_tick():
    tree = bound(tree_text(leaf("set", "s", values={"pair": "[a, a]"}), {"a": 1, "pair": None}))
    for i in range(1, 4):
        tree.tick()
        assert tree.blackboard["pair"] == [1, 1] and tree.blackboard.revision == i


def test_a_refused_value_fails_on_every_tick_and_is_never_written():
    h = Harness(leaf("set", "grow", values={"s": "t + 'b'"}), blackboard={"t": "a", "s": ""})
    board = h.tree.blackboard
    board.data["t"] = "a\ud800"  # around the API, as a plugin could
    board.revision += 1
    for _ in range(3):
        assert h.tick() == "F"
        assert h.tree.failure() == ("grow", "cannot set 's': its value holds a lone surrogate (U+D800) "
                                            "at character 2, which cannot be encoded as UTF-8")
        assert board["s"] == ""
    board.set("t", "a")
    assert h.tick() == "S" and board["s"] == "ab"


def test_a_set_that_writes_a_nan_writes_it_on_every_tick():
    h = Harness(leaf("set", "s", values={"e": "min(a, b)"}), blackboard={"a": 0.0, "b": 1.0})
    h.tree.blackboard.set("a", math.nan)
    for i in range(2, 5):
        assert h.tick() == "S" and h.tree.blackboard.revision == i


def test_set_with_several_values_and_literals_keeps_its_swap_and_its_one_revision():
    h = Harness(leaf("set", "swap", values={"a": "b", "b": "a"}), blackboard={"a": 1, "b": 2})
    for expected in ({"a": 2, "b": 1}, {"a": 1, "b": 2}, {"a": 2, "b": 1}):
        assert h.tick() == "S" and h.tree.blackboard.data == expected
    assert h.tree.blackboard.revision == 3
    lit = Harness(leaf("set", "lit", values={"mode": 2, "on": True}), blackboard={"mode": 0, "on": False})
    for _ in range(3):
        assert lit.tick() == "S"
    assert lit.tree.blackboard.revision == 1


def test_a_script_is_skipped_while_its_inputs_and_keys_hold_unless_it_reads_what_it_writes():
    board = {"n": 0, "a": 0, "b": 0, "c": 0}
    tree = bound(tree_text(control("sequence", "s", leaf("script", "copy", steps=[{"a": "n + 1"}, {"b": "n + 2"}]),
                                   leaf("script", "count", steps=[{"c": "c + 1"}])), board))
    counted = Counted(1)
    tree.blackboard.set("n", counted)
    for i in range(1, 5):
        assert tree.tick() is SUCCESS
        assert tree.blackboard["c"] == i  # reads what it writes: runs every tick
    assert counted.compared == 2 and (tree.blackboard["a"], tree.blackboard["b"]) == (2, 3)
    tree.blackboard.set("b", 0)  # a key it writes changed: it runs again
    assert tree.tick() is SUCCESS and tree.blackboard["b"] == 3 and counted.compared == 4


# -- composites ----------------------------------------------------------------------

class AnyEqual(AlwaysSuccess):
    """A node class that claims to equal everything (its own __eq__): the sequence's
    index lookup must not be fooled by it."""

    def __eq__(self, other: object) -> bool:
        return True

    __hash__ = Node.__hash__


def test_a_sequence_finds_the_child_that_stopped_it_even_past_a_node_with_its_own_eq():
    children = [AnyEqual("e0"), AnyEqual("e1"), AlwaysFailure("f"), AlwaysSuccess("s")]
    root = Sequence("seq", children)
    tree = Tree(root)
    tree.bind()
    assert tree.tick() is FAILURE
    assert root.index == 2 and [root.child_active(i) for i in range(4)] == [True, True, True, False]


# -- the memo is invisible: random trees, with and without it ------------------------

KEYS = ("a", "b", "c", "d")
VALUES: list[Any] = [0, 1, 2, -1, 1.0, 0.0, -0.0, 2.5, True, False, None, "s", "", [1], [True], [],
                     10**20, math.nan, math.inf]
EXPRESSIONS = [
    "a > 0", "a == b", "a < b and c", "not c", "b", "a + 1", "a + b", "a * 2", "c if a else b",
    "a is b", "len(d) > 0", "d", "[a, b]", "missing + 1", "a > 0 or e", "abs(a) >= 1", "min(a, b)",
    "1 > 2", "true", "e",
]


def _leaf(rng: random.Random) -> dict[str, Any]:
    pick = rng.random()
    if pick < 0.3:
        return {"check": {"expr": rng.choice(EXPRESSIONS)}}
    if pick < 0.6:
        n = rng.choice((1, 1, 1, 2))
        values: dict[str, Any] = {}
        for key in rng.sample(KEYS + ("e",), n):
            values[key] = rng.choice(EXPRESSIONS) if rng.random() < 0.8 else rng.choice([0, 1, True, 2.5])
        return {"set": {"values": values}}
    if pick < 0.75:
        steps = [{rng.choice(KEYS): rng.choice(EXPRESSIONS)} for _ in range(rng.randint(1, 3))]
        return {"script": {"steps": steps}}
    if pick < 0.85:
        queue = [rng.choice(("SUCCESS", "FAILURE", "RUNNING")) for _ in range(rng.randint(1, 4))]
        return {"status_queue": {"queue": queue}}
    return {rng.choice(("always_success", "always_failure")): {}}


def _node(rng: random.Random, depth: int) -> dict[str, Any]:
    if depth >= 3 or rng.random() < 0.35:
        return _leaf(rng)
    if rng.random() < 0.3:
        kind = rng.choice(("inverter", "force_success", "force_failure", "guard", "guard", "pre_post", "pre_post",
                           "precondition", "precondition"))
        options: dict[str, Any] = {}
        if kind == "guard":
            options["expr"] = rng.choice(EXPRESSIONS)
        elif kind == "precondition":
            options["if"] = rng.choice(EXPRESSIONS)
            options["else"] = rng.choice(("FAILURE", "SUCCESS", "RUNNING", "SKIPPED"))
        elif kind == "pre_post":
            for field in rng.sample(("failure_if", "success_if", "skip_if", "while", "on_success", "post"), 2):
                if field in ("on_success", "post"):
                    options[field] = [{rng.choice(KEYS): rng.choice(EXPRESSIONS)}]
                else:
                    options[field] = rng.choice(EXPRESSIONS)
        return {kind: {"child": _node(rng, depth + 1), **options}}
    if rng.random() < 0.15:
        cases = rng.sample([0, 1, 2, "s", True, 1.0, "1"], rng.randint(1, 3))
        children = [_node(rng, depth + 1) for _ in range(len(cases) + 1)]
        return {"switch": {"variable": rng.choice(("a", "b", "d", "e", "a + 1")), "cases": cases,
                           "children": children}}
    kind = rng.choice(("sequence", "fallback", "reactive_sequence", "reactive_fallback"))
    return {kind: {"children": [_node(rng, depth + 1) for _ in range(rng.randint(1, 5))]}}


def _initial(rng: random.Random) -> dict[str, Any]:
    finite = [v for v in VALUES if not (isinstance(v, float) and not math.isfinite(v))]
    return {key: rng.choice(finite) for key in KEYS}


def _outside(rng: random.Random, boards: list[Blackboard]) -> None:
    """The same random writes from outside the tree to every board."""
    for _ in range(rng.choice((0, 0, 1, 1, 2))):
        what = rng.random()
        key, second = rng.choice(KEYS + ("e",)), rng.choice(KEYS)
        value = rng.choice(VALUES)
        for board in boards:
            mine = copy.deepcopy(value)  # each board its own list (they may be changed in place)
            if what < 0.5:
                board.set(key, mine)
            elif what < 0.7:
                board.update({key: mine, second: 1})
            elif what < 0.8:
                board.reset()  # a reload keeping the tree's state
            elif what < 0.9:
                board.data[key] = mine  # around the API, then the revision moved by hand
                board.revision += 1
            else:
                held = board.data.get("d")
                if isinstance(held, list):  # changed in place and written back
                    held.append(1)
                    board.set("d", held)


def _state(tree: Tree) -> tuple[Any, ...]:
    board = tree.blackboard
    nodes = [(n.path, n.status, n.reason) for n in tree.nodes]
    stamps = {key: board.revision_of(key) for key in (*KEYS, "e")}
    values = {key: (type(value).__name__, repr(value)) for key, value in board.data.items()}
    return tree.root.status, nodes, values, board.revision, stamps, tree.statuses()


def test_the_memo_is_invisible_on_random_trees_under_random_writes():
    compared = 0
    for seed in range(400):
        rng = random.Random(seed)
        text = json.dumps({"blackboard": _initial(rng), "root": _node(rng, 0)})
        fast, plain = bound(text), bound(text, memo=False)
        assert _state(fast) == _state(plain)
        for tick in range(25):
            _outside(rng, [fast.blackboard, plain.blackboard])
            assert fast.tick() is plain.tick()
            assert _state(fast) == _state(plain), f"seed {seed}, tick {tick}: {text}"
            compared += 1
    assert compared == 400 * 25


def test_the_random_trees_do_exercise_the_memo():
    """The differential test above means something only if the memo does skip work
    in those trees (and evaluations do fail and writes do happen)."""
    hits = evaluations = failures = 0
    for seed in range(100):
        rng = random.Random(seed)
        text = json.dumps({"blackboard": _initial(rng), "root": _node(rng, 0)})
        tree = bound(text)
        checks = [n for n in tree.nodes if isinstance(n, Check)]
        for _ in range(25):
            _outside(rng, [tree.blackboard])
            seen = {c.path: c._seen for c in checks}
            ticked: list[Node] = []
            with tree.traced(on_tick=ticked.append):
                tree.tick()
            for node in ticked:
                if isinstance(node, Check):
                    if node._seen == seen[node.path]:
                        hits += 1
                    else:
                        evaluations += 1
                        failures += node.status is FAILURE and "is false" not in (node.reason or "")
    assert hits > 300 and evaluations > 200 and failures > 20, (hits, evaluations, failures)

"""The running-leaves walk that reads only the children that can be RUNNING
(``Node.may_run``, decided at bind from the kinds: ``NEVER_RUNNING`` leaves and
``RUNNING_FROM_CHILDREN`` controls/decorators over them) and ``Tree.statuses``, which
pushes the common kinds' children in C. Pure engine, no ROS.

Both must be invisible, and ``may_run`` must be exact: a child left out of it is never
RUNNING. Seeded random trees over every engine kind (controls, decorators, leaves,
state machines, subtrees; bt_ros and BehaviorTree.CPP timing) are ticked under random
writes from outside, clock steps, resets, halts and traced ticks, with the memo on and
off; after every tick the running leaves and the statuses equal a walk of every child,
and no node that ``can_run`` calls never-running is RUNNING.
"""
from __future__ import annotations

import copy
import json
import random
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import btcpp_diff as d

from bt_ros import RUNNING, SUCCESS, ManualClock, Tree, load_string
from bt_ros.blackboard import Blackboard
from bt_ros.composites import Parallel, ReactiveSequence, SequenceWithMemory
from bt_ros.leaves import AlwaysSuccess, StatusQueue, Wait
from bt_ros.node import Node, can_run
from bt_ros.spec import guard
from bt_ros.status import Status

from engine_helpers import load

KEYS = ("a", "b", "c", "d")
VALUES: list[Any] = [0, 1, 2, -1, 1.0, 0.0, 2.5, True, False, None, "s", "", [1], [], float("nan")]
EXPRESSIONS = [
    "a > 0", "a == b", "a < b and c", "not c", "b", "a + 1", "a + b", "c if a else b", "len(d) > 0",
    "missing + 1", "a > 0 or e", "min(a, b)", "1 > 2", "true", "e", "f > 0",
]
STATUSES = ("SUCCESS", "FAILURE", "RUNNING", "RUNNING")


class Flaky:
    """A blackboard value (a plugin may store any object) whose comparisons run out of
    stack the first ``left`` times."""

    def __init__(self, left: int) -> None:
        self.left = left

    def __gt__(self, other: Any) -> bool:
        if self.left > 0:
            self.left -= 1
            raise RecursionError("maximum recursion depth exceeded")
        return True

    def __repr__(self) -> str:
        return f"Flaky({self.left})"


class _Gen:
    """Random trees over every engine kind; never-running leaves are common so that
    whole subtrees can be left out of their parent's ``may_run``."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.subtrees: dict[str, Any] = {}

    def pure(self) -> dict[str, Any]:
        rng = self.rng
        pick = rng.random()
        if pick < 0.35:
            return {"check": {"expr": rng.choice(EXPRESSIONS)}}
        if pick < 0.6:
            values: dict[str, Any] = {}
            for key in rng.sample(KEYS + ("e",), rng.choice((1, 1, 1, 2))):
                values[key] = rng.choice(EXPRESSIONS) if rng.random() < 0.8 else rng.choice([0, 1, True, 2.5, [1]])
            return {"set": {"values": values}}
        if pick < 0.7:
            return {"script": {"steps": [{rng.choice(KEYS): rng.choice(EXPRESSIONS)}]}}
        if pick < 0.75:
            return {"log": {"message": "a is ${a}", "level": "debug"}}
        return {rng.choice(("always_success", "always_success", "always_failure")): {}}

    def running(self) -> dict[str, Any]:
        rng = self.rng
        if rng.random() < 0.8:
            queue = [rng.choice(STATUSES) for _ in range(rng.randint(1, 5))]
            return {"status_queue": {"queue": queue}}
        return {"wait": {"seconds": rng.choice((0, 0.5, 2))}}

    def leaf(self) -> dict[str, Any]:
        return self.pure() if self.rng.random() < 0.6 else self.running()

    def child(self, depth: int) -> dict[str, Any]:
        rng = self.rng
        pick = rng.random()
        if depth < 3 and pick < 0.25:
            return self.control(depth + 1)
        if depth < 3 and pick < 0.45:
            return self.decorator(depth + 1)
        if depth < 3 and pick < 0.5:
            return self.subtree(depth + 1)
        return self.leaf()

    def decorator(self, depth: int) -> dict[str, Any]:
        rng = self.rng
        kind = rng.choice((
            "inverter", "force_success", "force_failure", "repeat", "retry", "timeout", "delay", "run_once",
            "guard", "precondition", "pre_post", "keep_running_until_failure"))
        options: dict[str, Any] = {}
        if kind == "repeat":
            options = {"count": rng.choice((1, 2, -1)), "btcpp": rng.random() < 0.5}
        elif kind == "retry":
            options = {"attempts": rng.choice((1, 2, 3)), "btcpp": rng.random() < 0.5}
        elif kind in ("timeout", "delay"):
            options = {"seconds": rng.choice((0.5, 1, 3))}
        elif kind == "guard":
            options = {"expr": rng.choice(EXPRESSIONS)}
        elif kind == "precondition":
            options = {"if": rng.choice(EXPRESSIONS), "else": rng.choice(("FAILURE", "SUCCESS", "SKIPPED")),
                       "btcpp": rng.random() < 0.5}
        elif kind == "pre_post":
            field = rng.choice(("failure_if", "success_if", "skip_if", "while"))
            options = {field: rng.choice(EXPRESSIONS)}
            if rng.random() < 0.5:
                options["post"] = [{"e": "a + 1"}]
        return {kind: {"child": self.child(depth), **options}}

    def control(self, depth: int) -> dict[str, Any]:
        rng = self.rng
        kind = rng.choice(("sequence", "fallback", "reactive_sequence", "reactive_fallback", "sequence_with_memory",
                           "parallel", "switch", "if_then_else", "while_do_else", "state_machine"))
        if kind in ("if_then_else", "while_do_else"):
            return {kind: {"children": [self.child(depth) for _ in range(rng.choice((2, 3)))]}}
        if kind == "state_machine":
            return {"state_machine": {
                "initial": "one",
                "states": {"one": self.child(depth), "two": self.child(depth)},
                "transitions": [
                    {"from": "one", "to": "two", "on": rng.choice(("SUCCESS", "FAILURE"))},
                    {"from": "two", "to": "one", "when": {"check": {"expr": rng.choice(EXPRESSIONS)}}},
                ],
            }}
        children = [self.child(depth) for _ in range(rng.randint(1, 12))]
        options: dict[str, Any] = {}
        if kind == "switch":
            children = children[:4] if len(children) > 1 else children + [self.leaf()]
            options = {"variable": "a", "cases": list(range(len(children) - 1))}
        elif kind == "sequence_with_memory":
            options = {"btcpp": rng.random() < 0.5}
        elif kind == "parallel" and rng.random() < 0.5:
            options = {"success_threshold": rng.randint(1, len(children))}
        return {kind: {"children": children, **options}}

    def subtree(self, depth: int) -> dict[str, Any]:
        name = f"sub{len(self.subtrees)}"
        self.subtrees[name] = None  # taken before its body makes subtrees of its own
        self.subtrees[name] = self.control(depth) if self.rng.random() < 0.7 else self.leaf()
        return {"subtree": {"tree": name, "name": name + "_use"}}


def _text(seed: int) -> str:
    rng = random.Random(seed)
    gen = _Gen(rng)
    root = gen.control(0) if rng.random() < 0.8 else {"repeat": {"count": -1, "child": gen.control(0)}}
    doc: dict[str, Any] = {"blackboard": {k: rng.choice([0, 1, 2, True, "s"]) for k in KEYS}, "root": root}
    if gen.subtrees:
        doc["subtrees"] = gen.subtrees
    return json.dumps(doc)


def _outside(rng: random.Random, boards: list[Blackboard]) -> None:
    """The same random writes from outside the tree to every board."""
    for _ in range(rng.choice((0, 0, 0, 1, 1, 2))):
        what = rng.random()
        key = rng.choice(KEYS + ("e", "z"))
        value, other = rng.choice(VALUES), rng.random()
        for board in boards:
            mine = copy.deepcopy(value)
            if what < 0.6:
                board.set(key, mine)
            elif what < 0.7:
                board.update({key: mine, "z": other})
            elif what < 0.8:
                board.reset()
            elif what < 0.9:
                board.data[key] = mine  # around the API, then the revision moved by hand
                board.revision += 1
            else:
                board.set("f", Flaky(2))  # two evaluations that raise, then it holds


def _walked_running_leaves(tree: Tree) -> list[Node]:
    """Tree.running_leaves as it was: every child of every RUNNING node read."""
    out: list[Node] = []
    stack = [tree.root] if tree.root.status is RUNNING else []
    while stack:
        node = stack.pop()
        running = [c for c in node.children if c.status is RUNNING]
        if running:
            stack.extend(reversed(running))
        else:
            out.append(node)
    return out


def _walked_statuses(tree: Tree) -> list[tuple[str, Any]]:
    """Tree.statuses as it was: a visit per node, child_active asked of every child."""
    out: list[tuple[str, Any]] = []
    tree._walk(lambda node, status: out.append((node.path, status)))
    return out


def _state(tree: Tree) -> tuple[Any, ...]:
    board = tree.blackboard
    nodes = [(n.path, n.status, n.reason, getattr(n, "index", None)) for n in tree.nodes]
    values = {key: (type(value).__name__, repr(value)) for key, value in board.data.items()}
    return tree.root.status, nodes, values, tree.statuses()


class _Exact:
    """The never-running nodes of a bound tree, asked once, and the checks after a tick."""

    def __init__(self, tree: Tree) -> None:
        self.tree = tree
        self.never = [n for n in tree.nodes if not can_run(n)]
        self.left_out = [(n, [c for c in n.children if c not in n.may_run]) for n in tree.nodes
                         if n.may_run is not None]
        for node, out in self.left_out:
            assert out and all(c in self.never for c in out), node
        self.reads_saved = 0

    def check(self, where: str) -> None:
        tree = self.tree
        assert [n.path for n in self.never if n.status is RUNNING] == [], where
        for node, out in self.left_out:
            assert not any(c.status is RUNNING for c in out), (node.path, where)
            if node.status is RUNNING:
                self.reads_saved += len(out)
        assert tree.running_leaves() == _walked_running_leaves(tree), where
        assert list(tree.statuses().items()) == _walked_statuses(tree), where


def _bound(text: str, clock: ManualClock, memo: bool = True) -> Tree:
    tree = load_string(text, filename="<random>", limits=d.limits())
    tree.blackboard.memo = memo
    tree.bind(clock=clock)
    return tree


def test_may_run_is_exact_and_running_leaves_and_statuses_equal_a_full_walk_on_random_trees():
    seen: Counter[str] = Counter()
    left_out_kinds: Counter[str] = Counter()
    for seed in range(300):
        rng = random.Random(seed)
        text = _text(seed)
        clock = ManualClock()
        trees = (_bound(text, clock), _bound(text, clock, memo=False))
        exact = [_Exact(t) for t in trees]
        for node in exact[0].never:
            left_out_kinds[node.KIND] += 1
        for step in range(30):
            _outside(rng, [t.blackboard for t in trees])
            if rng.random() < 0.3:
                clock.advance(rng.choice((0.25, 0.5, 1.0, 3.0)))
            where = f"seed {seed}, tick {step}: {text}"
            action = rng.random()
            if action < 0.08:
                for t in trees:
                    t.halt()
            elif action < 0.2:  # traced: the shadows pass every status through
                reports = []
                for t in trees:
                    ticked: list[str] = []
                    with t.traced(on_tick=lambda n, out=ticked: out.append(n.path)):
                        t.tick()
                    reports.append(ticked)
                assert reports[0] == reports[1], where
            else:
                assert trees[0].tick() is trees[1].tick(), where
            assert _state(trees[0]) == _state(trees[1]), where
            for e in exact:
                e.check(where)
            seen["compared"] += 1
            seen["running"] += sum(n.status is RUNNING for n in trees[0].nodes)
        seen["reads_saved"] += exact[0].reads_saved
    assert seen["compared"] == 300 * 30
    # the comparison means something only if nodes ran and were left out of reads
    assert seen["running"] > 6000 and seen["reads_saved"] > 5000, seen
    never_kinds = {"check", "set", "script", "log", "always_success", "always_failure"}
    from_children = {"sequence", "fallback", "reactive_sequence", "reactive_fallback", "inverter", "force_success",
                     "force_failure", "run_once", "guard", "switch"}
    assert set(left_out_kinds) == never_kinds | from_children, left_out_kinds


def test_may_run_is_exact_on_btcpp_differential_trees():
    """The BehaviorTree.CPP comparison's random trees (subtrees with remapping, the
    extra kinds, BT.CPP timing on every kind that has it), both timings."""
    checked = 0
    for seed in range(120):
        doc = d.random_tree(seed, extra=seed % 2 == 0)
        for btcpp in (True, False):
            tree = load_string(d.to_yaml(doc, btcpp), filename="<generated>", limits=d.limits())
            tree.blackboard.update(doc.blackboard)
            clock = ManualClock()
            tree.bind(clock=clock)
            exact = _Exact(tree)
            for step, action in enumerate(d.random_plan(seed, doc, ticks=10)):
                if action == "halt":
                    tree.halt()
                else:
                    tree.tick()
                clock.advance(0.01)
                exact.check(f"seed {seed}, btcpp {btcpp}, step {step}")
                checked += 1
    assert checked >= 120 * 2 * 10


def test_the_benchmark_trees_read_only_the_children_that_can_run():
    """bench_executor's 1000-node trees (always_success in place of the ROS tick leaf):
    the reactive root reads only its wait, the repeat's body none of its 999 leaves."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
    import bench_trees

    for shape in ("repeat", "reactive"):
        tree = load(bench_trees.generated_tree(1000, shape, bench_trees.PURE_TICK_LEAF))
        tree.bind()
        exact = _Exact(tree)
        for i in range(5):
            tree.blackboard.set("x", 1 + (i & 1))
            assert tree.tick() is RUNNING
            exact.check(shape)
        root = tree.root
        if shape == "reactive":
            assert [c.KIND for c in root.may_run] == ["wait"]
            assert tree.running_leaves() == [root.children[-1]]
        else:
            body = root.children[0]  # the repeat's one child is read (nothing to save)
            assert root.may_run is None and not can_run(body) and body.may_run == ()
            assert tree.running_leaves() == [root]


class _RunningSuccess(AlwaysSuccess):
    """A subclass with a tick of its own: the base's NEVER_RUNNING does not hold."""

    def tick(self) -> Status:
        self.status = RUNNING
        return RUNNING


class _Wrapped:
    def __init__(self, node: Node) -> None:
        self.node = node

    def tick(self) -> Status:
        self.node.status = RUNNING
        return RUNNING


def _reactive(*children: Node) -> Tree:
    return Tree(ReactiveSequence("root", list(children)))


def test_a_kind_is_believed_never_running_only_with_its_own_tick():
    plain, sub, shadowed = AlwaysSuccess("plain"), _RunningSuccess("sub"), AlwaysSuccess("shadowed")
    shadowed.tick = _Wrapped(shadowed).tick  # type: ignore[method-assign]  # before bind: unsure
    tree = Tree(Parallel("root", [plain, sub, shadowed]))
    tree.bind()
    assert list(tree.root.may_run) == [sub, shadowed]
    tree.tick()
    assert sub.status is RUNNING and tree.running_leaves() == [sub, shadowed] == _walked_running_leaves(tree)


def test_a_guarded_plugin_kind_and_kinds_that_make_their_own_running_may_run():
    class Plugin(Node):
        NEVER_RUNNING = True  # its author says so, but its guarded subclass has another tick

        def tick(self) -> Status:
            self.status = SUCCESS
            return SUCCESS

    plugin = guard(Plugin("p"))
    assert type(plugin) is not Plugin and can_run(plugin)
    # sequence_with_memory with BT.CPP timing and a parallel make a RUNNING of their own
    btcpp = SequenceWithMemory("m", [AlwaysSuccess("x"), AlwaysSuccess("y")], btcpp=True)
    tree = _reactive(AlwaysSuccess("first"), btcpp, plugin)
    tree.bind()
    assert list(tree.root.may_run) == [btcpp, plugin] and btcpp.may_run == ()
    assert tree.tick() is RUNNING and btcpp.status is RUNNING
    assert tree.running_leaves() == [btcpp] == _walked_running_leaves(tree)
    text = """
    root:
      reactive_sequence:
        children:
          - parallel:
              success_threshold: 2
              children:
                - always_success: {}
                - pre_post: {skip_if: "true", child: {always_success: {}}}
                - pre_post: {skip_if: "true", child: {always_success: {}}}
          - always_success: {}
    """
    tree = load(text)
    tree.bind()
    parallel = tree.root.children[0]
    assert can_run(parallel) and tree.root.may_run == (parallel,)
    assert tree.tick() is RUNNING and parallel.status is RUNNING
    assert tree.running_leaves() == [parallel] == _walked_running_leaves(tree)


def test_a_rebind_decides_again_and_a_wait_or_queue_always_may_run():
    tree = _reactive(AlwaysSuccess("a"), Wait("w", 1.0), StatusQueue("q", [SUCCESS]))
    tree.bind()
    first = tree.root.may_run
    tree.bind()
    assert tree.root.may_run == first and [n.name for n in first] == ["w", "q"]

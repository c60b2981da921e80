"""A control's run of memoisable children ticked as one (composites.py ``_Run``) and the
running-leaves walk that reads only the children that can be RUNNING (``Node.may_run``).
Pure engine, no ROS.

Both must be invisible. The differential test runs seeded random trees (wide controls:
runs of ``check``/``set``/``always_*`` between leaves that are not memoisable) three ways,
with runs of any length ticked as one, with no run (``MIN_RUN`` out of reach) and with the
memo off, under random writes from outside, resets, halts and traced ticks, and compares
every node's status and reason, the blackboard and its stamps, and the running leaves
and the statuses (``Tree.statuses``, which pushes the common kinds' children in C)
against a walk of every child, after every tick.
"""
from __future__ import annotations

import copy
import json
import random
from typing import Any

import pytest

from bt_ros import RUNNING, Tree, composites
from bt_ros.blackboard import Blackboard
from bt_ros.composites import _Run
from bt_ros.leaves import Check
from bt_ros.node import Node

from engine_helpers import load

KEYS = ("a", "b", "c", "d")
VALUES: list[Any] = [0, 1, 2, -1, 1.0, 0.0, 2.5, True, False, None, "s", "", [1], [], float("nan")]
EXPRESSIONS = [
    "a > 0", "a == b", "a < b and c", "not c", "b", "a + 1", "a + b", "c if a else b", "len(d) > 0",
    "missing + 1", "a > 0 or e", "min(a, b)", "1 > 2", "true", "e", "f > 0",
]


class Flaky:
    """A blackboard value (a plugin may store any object) whose comparisons run out of
    stack the first ``left`` times: a check over it must evaluate again on the next tick
    although nothing was written (its memo stays unset: leaves.UNSETTLED)."""

    def __init__(self, left: int) -> None:
        self.left = left

    def __gt__(self, other: Any) -> bool:
        if self.left > 0:
            self.left -= 1
            raise RecursionError("maximum recursion depth exceeded")
        return True

    def __repr__(self) -> str:
        return f"Flaky({self.left})"


def _pure(rng: random.Random) -> dict[str, Any]:
    pick = rng.random()
    if pick < 0.45:
        return {"check": {"expr": rng.choice(EXPRESSIONS)}}
    if pick < 0.8:
        values: dict[str, Any] = {}
        for key in rng.sample(KEYS + ("e",), rng.choice((1, 1, 1, 2))):
            values[key] = rng.choice(EXPRESSIONS) if rng.random() < 0.8 else rng.choice([0, 1, True, 2.5, [1]])
        return {"set": {"values": values}}
    return {rng.choice(("always_success", "always_success", "always_failure")): {}}


def _other(rng: random.Random, depth: int) -> dict[str, Any]:
    pick = rng.random()
    if depth < 2 and pick < 0.45:
        return _node(rng, depth + 1)
    if pick < 0.75:
        queue = [rng.choice(("SUCCESS", "FAILURE", "RUNNING", "RUNNING")) for _ in range(rng.randint(1, 5))]
        return {"status_queue": {"queue": queue}}
    if pick < 0.85:
        return {"script": {"steps": [{rng.choice(KEYS): rng.choice(EXPRESSIONS)}]}}
    kind = rng.choice(("inverter", "force_success", "retry", "repeat"))
    options = {"attempts": 2} if kind == "retry" else {"count": 2} if kind == "repeat" else {}
    return {kind: {"child": _node(rng, depth + 1) if depth < 2 and rng.random() < 0.5 else _pure(rng), **options}}


def _node(rng: random.Random, depth: int) -> dict[str, Any]:
    kind = rng.choice(("sequence", "fallback", "reactive_sequence", "reactive_fallback", "sequence_with_memory",
                       "parallel"))
    children = [_pure(rng) if rng.random() < 0.7 else _other(rng, depth) for _ in range(rng.randint(1, 14))]
    return {kind: {"children": children}}


def _root(rng: random.Random) -> dict[str, Any]:
    if rng.random() < 0.3:
        return {"repeat": {"count": -1, "child": _node(rng, 0)}}
    return _node(rng, 0)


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
    stamps = {key: board.revision_of(key) for key in (*KEYS, "e", "f", "z")}
    values = {key: (type(value).__name__, repr(value)) for key, value in board.data.items()}
    return tree.root.status, nodes, values, board.revision, stamps, tree.statuses()


def _bound(text: str, memo: bool = True) -> Tree:
    tree = load(text)
    tree.blackboard.memo = memo
    tree.bind()
    return tree


def _runs(tree: Tree) -> list[_Run]:
    return [e for n in tree.nodes for e in (getattr(n, "_entries", None) or ()) if e.__class__ is _Run]


def _differential(seeds: range, ticks: int, monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    seen = {"compared": 0, "run_hits": 0, "runs": 0, "running_reads_saved": 0}
    for seed in seeds:
        rng = random.Random(seed)
        text = json.dumps({"blackboard": {k: rng.choice([0, 1, 2, True, "s"]) for k in KEYS}, "root": _root(rng)})
        fast, plain, off = trees = (_bound(text), _bound(text), _bound(text, memo=False))
        # controls plan their runs at their first tick: MIN_RUN as each tree has it then
        min_runs = {id(fast): rng.choice((1, 1, 2, 3)), id(plain): 10**9, id(off): 1}

        def tick(tree: Tree, min_runs: dict[int, int] = min_runs) -> Any:
            monkeypatch.setattr(composites, "MIN_RUN", min_runs[id(tree)])
            return tree.tick()

        for step in range(ticks):
            _outside(rng, [t.blackboard for t in trees])
            where = f"seed {seed}, tick {step}: {text}"
            action = rng.random()
            if action < 0.08:
                for t in trees:
                    t.halt()
            elif action < 0.2:  # traced: every child's tick is seen, the same ones in each tree
                reports = []
                for t in trees:
                    ticked: list[str] = []
                    with t.traced(on_tick=lambda n, out=ticked: out.append(n.path)):
                        tick(t)
                    reports.append(ticked)
                assert reports[0] == reports[1] == reports[2], where
            else:
                runs = _runs(fast)
                seen["run_hits"] += sum(r.settled >= 0 and r.watch.rev <= r.settled for r in runs)
                assert tick(fast) is tick(plain) is tick(off), where
            state = _state(fast)
            assert state == _state(plain) == _state(off), where
            for t in trees:
                assert t.running_leaves() == _walked_running_leaves(t), where
                assert list(t.statuses().items()) == _walked_statuses(t), where
            seen["running_reads_saved"] += sum(
                len(n.children) - len(n.may_run) for n in fast.nodes if n.may_run is not None and n.status is RUNNING)
            seen["compared"] += 1
        seen["runs"] += len(_runs(fast))
        assert not _runs(plain) and not _runs(off)
    return seen


def test_runs_ticked_as_one_are_invisible_on_random_trees(monkeypatch):
    seen = _differential(range(300), 30, monkeypatch)
    assert seen["compared"] == 300 * 30
    # the comparison means something only if runs formed, were skipped and spared reads
    assert seen["runs"] > 500 and seen["run_hits"] > 2000 and seen["running_reads_saved"] > 500, seen


def test_a_check_that_ran_out_of_stack_is_evaluated_again_inside_a_run(monkeypatch):
    monkeypatch.setattr(composites, "MIN_RUN", 2)
    text = json.dumps({"blackboard": {"n": 1}, "root": {"sequence": {"children": [
        {"check": {"expr": "f > 0"}}, {"check": {"expr": "n > 0"}}, {"status_queue": {"queue": ["RUNNING"]}}]}}})
    tree = _bound(text)
    tree.blackboard.set("f", Flaky(2))
    reasons = []
    for _ in range(4):
        tree.tick()
        reasons.append(tree.nodes[1].reason)
    assert [r is not None and "RecursionError" in r for r in reasons] == [True, True, False, False], reasons
    assert tree.blackboard.data["f"].left == 0


def test_the_benchmark_trees_skip_their_runs_and_stay_exact():
    """bench_executor's 1000-node trees (always_success in place of the ROS tick leaf):
    quiet, the run is ticked once; with the input every leaf reads changing before every
    tick, never skipped; both give the plain loop's statuses."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
    import bench_trees

    for shape in ("repeat", "reactive"):
        text = bench_trees.generated_tree(1000, shape, bench_trees.PURE_TICK_LEAF)
        fast = _bound(text)
        plain = _bound(text, memo=False)
        checks = [n for n in fast.nodes if isinstance(n, Check)]
        for i in range(12):
            key = "x" if i >= 6 else "z"
            for t in (fast, plain):
                t.blackboard.set(key, 1 + (i & 1))
            before = [c._seen for c in checks]
            assert fast.tick() is plain.tick()
            assert _state(fast)[1:] == _state(plain)[1:]
            assert fast.running_leaves() == _walked_running_leaves(fast)
            evaluated = sum(c._seen != s for c, s in zip(checks, before))
            if i in (3, 4, 5):  # only z changes: the run is settled
                assert evaluated == 0
            if i >= 7:  # x flips before every tick: every check evaluates
                assert evaluated == len(checks)
        run = _runs(fast)
        assert len(run) == 1 and len(run[0].children) == 998  # the tick leaf and the 997 fillers


class _Spy:
    """Counts the ticks of the node whose tick it shadows with one of its own bound
    methods (a MethodType, like a class's tick)."""

    def __init__(self, node: Node) -> None:
        self.inner = type(node).tick.__get__(node)
        self.ticks = 0

    def tick(self) -> Any:
        self.ticks += 1
        return self.inner()


def test_a_shadowed_tick_is_never_part_of_a_run_and_a_traced_control_ticks_every_child():
    children = [{"check": {"expr": "a > 0"}} for _ in range(20)]
    tree = _bound(json.dumps({"blackboard": {"a": 1}, "root": {"sequence": {"children": children}}}))
    spied = tree.nodes[5]
    spy = _Spy(spied)
    spied.tick = spy.tick  # type: ignore[method-assign]  # before the first tick: planned without it
    for _ in range(3):
        tree.tick()
    assert spy.ticks == 3
    runs = _runs(tree)
    assert [len(r.children) for r in runs] == [15]  # the 4 before it: fewer than MIN_RUN
    assert spied not in runs[0].children and runs[0].settled >= 0  # settled: the 15 are skipped
    ticked: list[str] = []
    with tree.traced(on_tick=lambda n: ticked.append(n.path)):  # shadows every node, the control too
        tree.tick()
    assert ticked == [n.path for n in tree.nodes]  # (traced's shadow replaced the spy's)

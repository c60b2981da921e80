"""Halting: halt reaches every RUNNING descendant exactly once, deepest first, and
only RUNNING nodes; afterwards they are IDLE, and their next activation is fresh.

Trees here are built in Python so that Probe leaves (see engine_helpers) can record
their on_start / on_running / on_halt calls.
"""
from __future__ import annotations

import pytest

from bt_ros import FAILURE, IDLE, RUNNING, SUCCESS, ManualClock, Tree
from bt_ros.composites import Fallback, Parallel, ReactiveSequence, Sequence, SequenceWithMemory
from bt_ros.decorators import Guard, Inverter, Retry, Timeout
from bt_ros.expressions import compile_expression

from engine_helpers import Harness, Probe, control, programmatic, queue


def mission(events: list) -> tuple[Harness, dict[str, Probe]]:
    """parallel p: [sequence s1: [a (S), b (R)], sequence s2: [c (R)], d (S), e (R)]"""
    probes = {
        "a": Probe("a", "S", events),
        "b": Probe("b", "R", events),
        "c": Probe("c", "R", events),
        "d": Probe("d", "S", events),
        "e": Probe("e", "R", events),
    }
    root = Parallel(
        "p",
        [
            Sequence("s1", [probes["a"], probes["b"]]),
            Sequence("s2", [probes["c"]]),
            probes["d"],
            Inverter("inv", probes["e"]),
        ],
    )
    return programmatic(root), probes


def test_halting_the_whole_tree_mid_run_halts_only_running_nodes_deepest_first_exactly_once():
    events: list = []
    h, probes = mission(events)
    #  tick | p | s1 | a | b | s2 | c | d | inv | e
    #    1  | R | R  | S | R | R  | R | S |  R  | R
    #  halt | - | -  | - | - | -  | - | - |  -  | -
    assert h.tick() == "R R S R R R S R R"
    events.clear()
    assert h.halt() == "- - - - - - - - -"
    assert h.halted == ["b", "s1", "c", "s2", "e", "inv", "p"]
    assert events == [("b", "halt"), ("c", "halt"), ("e", "halt")]
    assert probes["a"].calls == ["start"] and probes["d"].calls == ["start"]
    assert all(n.status is not RUNNING for n in h.tree.nodes)
    assert all(h.tree.by_path[path].status is IDLE for path in ["p", "s1", "b", "s2", "c", "inv", "e"])


def test_halting_twice_is_a_no_op():
    events: list = []
    h, _ = mission(events)
    h.tick()
    h.halt()
    events.clear()
    assert h.halt() == "- - - - - - - - -"
    assert h.halted == []
    assert events == []


def test_halting_a_tree_that_never_ran_or_already_finished_does_nothing():
    events: list = []
    a = Probe("a", "R S", events)
    h = programmatic(Sequence("main", [a]))
    assert h.halt() == "- -"
    assert h.halted == [] and events == []
    h.tick()
    h.tick()
    assert h.status is SUCCESS
    events.clear()
    assert h.halt() == "S S"  # a finished node is not RUNNING: nothing to halt
    assert h.halted == [] and events == []


def test_a_halted_leaf_starts_a_fresh_activation_on_its_next_tick():
    a = Probe("a", "R")
    h = programmatic(Sequence("main", [a]))
    h.tick()
    h.tick()
    h.halt()
    h.tick()
    assert a.calls == ["start", "running", "halt", "start"]


def test_the_tree_ticks_normally_after_a_halt():
    events: list = []
    h, probes = mission(events)
    h.tick()
    h.halt()
    events.clear()
    assert h.tick() == "R R S R R R S R R"
    assert h.ticked == ["p", "s1", "a", "b", "s2", "c", "d", "inv", "e"]
    assert [e for e in events if e[1] != "start"] == []  # every probe started afresh


def test_unbinding_a_tree_halts_what_is_running():
    events: list = []
    h, _ = mission(events)
    h.tick()
    events.clear()
    h.tree.unbind()
    assert events == [("b", "halt"), ("c", "halt"), ("e", "halt")]


# ---------------------------------------------------------------------------------
# Every way a running leaf can be stopped gives it its on_halt, exactly once
# ---------------------------------------------------------------------------------

def test_a_reactive_sequence_gives_the_running_leaf_it_halts_its_on_halt():
    events: list = []
    cond = Probe("cond", "S F", events)
    act = Probe("act", "R", events)
    h = programmatic(ReactiveSequence("main", [cond, act]))
    h.tick()
    h.tick()
    assert act.calls == ["start", "halt"]
    assert h.halted == ["act"]


def test_a_parallel_that_decides_gives_each_running_leaf_its_on_halt():
    events: list = []
    leaves = [Probe("a", "R F", events), Probe("b", "R", events), Probe("c", "R", events)]
    h = programmatic(Parallel("p", leaves))
    h.tick()
    h.tick()
    assert h.status is FAILURE
    assert [e for e in events if e[1] == "halt"] == [("b", "halt"), ("c", "halt")]
    assert h.halted == ["b", "c"]


def test_a_timeout_that_expires_gives_the_running_leaf_its_on_halt():
    clock = ManualClock()
    slow = Probe("slow", "R")
    h = programmatic(Timeout("t", slow, seconds=1.0), clock=clock)
    h.tick_at(0)
    h.tick_at(1)
    assert h.status is FAILURE
    assert slow.calls == ["start", "halt"]


def test_a_guard_that_turns_false_gives_the_running_leaf_its_on_halt():
    slow = Probe("slow", "R")
    h = programmatic(Guard("g", slow, compile_expression("go")))
    h.tree.blackboard.set("go", True)
    h.tick()
    h.tree.blackboard.set("go", False)
    h.tick()
    h.tick()
    assert slow.calls == ["start", "halt"]


def test_halting_a_sequence_with_memory_halts_its_running_child_and_keeps_its_place():
    events: list = []
    a, b, c = Probe("a", "S", events), Probe("b", "R R S", events), Probe("c", "S", events)
    h = programmatic(SequenceWithMemory("main", [a, b, c]))
    h.tick()
    h.halt()
    assert h.halted == ["b", "main"]
    h.tick()
    assert h.ticked == ["main", "b"]
    assert b.calls == ["start", "halt", "start"]
    assert a.calls == ["start"]


def test_a_retry_halted_between_attempts_is_halted_but_its_finished_child_is_not():
    child = Probe("child", "F")
    h = programmatic(Retry("r", child, attempts=3))
    h.tick()
    h.halt()
    assert h.halted == ["r"]
    assert "halt" not in child.calls


def test_halt_reports_come_after_the_children_even_through_a_fallback_and_decorators():
    events: list = []
    leaf = Probe("leaf", "R", events)
    root = Fallback("f", [Probe("first", "F", events),
                          Inverter("inv", Retry("r", Sequence("s", [leaf]), attempts=2))])
    h = programmatic(root)
    assert h.tick() == "R F R R R R"
    h.halt()
    assert h.halted == ["leaf", "s", "r", "inv", "f"]


def test_no_node_is_left_running_under_a_finished_parent_in_a_long_run():
    # A tree mixing every control; the harness checks the invariant after each tick.
    h = Harness(
        control(
            "reactive_fallback", "root",
            queue("stop", "F F F S F F F F S", then="F"),
            control(
                "parallel", "par",
                control("sequence", "seq", queue("a", "S R"), queue("b", "R R F S")),
                control("sequence_with_memory", "mem", queue("c", "R F S"), queue("d", "R S")),
                control("reactive_sequence", "rs", queue("e", "S S F"), queue("f", "R")),
                success_threshold=2,
            ),
        )
    )
    for _ in range(30):
        h.tick()  # check_invariants runs inside
        halted = h.halted
        assert len(halted) == len(set(halted)), f"a node was halted twice: {halted}"


@pytest.mark.parametrize("ticks", [1, 2, 3])
def test_after_halt_every_node_is_idle_in_the_statuses_view(ticks):
    events: list = []
    h, _ = mission(events)
    for _ in range(ticks):
        h.tick()
    h.halt()
    assert set(h.tree.statuses().values()) == {IDLE}


def test_a_tree_built_in_python_uses_node_names_as_paths():
    tree = Tree(Sequence("main", [Probe("a", "R")]))
    assert set(tree.by_path) == {"main", "a"}


def test_a_leaf_whose_on_halt_raises_does_not_stop_the_halt_reaching_the_other_nodes():
    class BadHalt(Probe):
        def on_halt(self):
            super().on_halt()
            raise RuntimeError("cancel failed")

    events: list = []
    bad, good = BadHalt("bad", "R", events), Probe("good", "R", events)
    h = programmatic(Parallel("p", [bad, good]))
    h.tick()
    try:
        h.tree.halt()
    except Exception:  # whether halt reports the error is not pinned here
        pass
    assert good.calls == ["start", "halt"]
    assert all(n.status is IDLE for n in h.tree.nodes)

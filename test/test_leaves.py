"""The built-in leaves that need no ROS: always_success, always_failure, wait, check,
set, log and status_queue; and what the Leaf base class does with a misbehaving leaf.

Tables: per tick, every node's status as tree.statuses() shows it (S/F/R, "-" for
IDLE) in tree order; timing tests use the ManualClock handed to bind (column "t").
"""
from __future__ import annotations

import logging
import time

import pytest

import bt_ros
from bt_ros import FAILURE, IDLE, RUNNING, SUCCESS, Tree
from bt_ros.composites import Sequence

from engine_helpers import Harness, Probe, control, decorator, leaf, load, load_errors, programmatic, queue

# ---------------------------------------------------------------------------------
# always_success / always_failure
# ---------------------------------------------------------------------------------

def test_always_success_and_always_failure_return_their_status_on_every_tick():
    h = Harness(control("sequence", "main", "{always_success: {}}",
                        decorator("inverter", "inv", "{always_failure: {}}")))
    #  tick | main | always_success_0 | inv | always_failure
    #    1  |  S   |        S         |  S  |       F
    for _ in range(3):
        assert h.tick() == "S S S F"
        assert h.ticked == ["main", "always_success_0", "inv", "always_failure"]


def test_always_failure_gives_a_reason():
    tree = load("root: {always_failure: {name: nope}}")
    tree.bind()
    assert tree.tick() is FAILURE
    path, reason = tree.failure()
    assert path == "nope" and reason


def test_constant_leaves_may_be_written_without_a_body():
    h = Harness(text="root: {sequence: [{always_success: }, {always_success: null}]}")
    assert h.tick() == "S S S"


# ---------------------------------------------------------------------------------
# wait
# ---------------------------------------------------------------------------------

def test_wait_runs_until_its_seconds_have_passed_on_the_bound_clock_then_succeeds():
    h = Harness(leaf("wait", "w", seconds=1.5))
    #   t   | w
    #  0.0  | R
    #  1.0  | R
    #  1.49 | R
    #  1.5  | S     exactly at the boundary
    assert h.tick_at(0.0) == "R"
    assert h.tick_at(1.0) == "R"
    assert h.tick_at(1.49) == "R"
    assert h.tick_at(1.5) == "S"


def test_wait_measures_from_its_activation_not_from_the_start_of_the_clock():
    h = Harness(leaf("wait", "w", seconds=1))
    h.clock.advance(100)
    assert h.tick() == "R"
    assert h.tick_at(100.5) == "R"
    assert h.tick_at(101) == "S"


def test_wait_restarts_its_timer_when_activated_again_after_success():
    h = Harness(leaf("wait", "w", seconds=1))
    assert h.tick_at(0) == "R"
    assert h.tick_at(1) == "S"
    assert h.tick_at(1.2) == "R"  # fresh: until 2.2
    assert h.tick_at(2.1) == "R"
    assert h.tick_at(2.2) == "S"


def test_wait_restarts_its_timer_after_being_halted():
    h = Harness(leaf("wait", "w", seconds=1))
    assert h.tick_at(0) == "R"
    h.halt()
    assert h.halted == ["w"]
    assert h.row() == "-"
    assert h.tick_at(0.8) == "R"
    assert h.tick_at(1.2) == "R"
    assert h.tick_at(1.8) == "S"


def test_wait_of_zero_seconds_succeeds_on_its_first_tick():
    h = Harness(leaf("wait", "w", seconds=0))
    assert h.tick() == "S"


def test_wait_may_be_written_in_short_form():
    h = Harness(text="root: {wait: 2}")
    assert h.tree.root.name == "wait"
    assert h.tick_at(0) == "R"
    assert h.tick_at(2) == "S"


def test_wait_never_reads_the_system_clock(monkeypatch):
    def forbidden() -> float:
        raise AssertionError("the engine read the system clock")

    h = Harness(leaf("wait", "w", seconds=1))
    for name in ("time", "monotonic", "perf_counter", "time_ns", "monotonic_ns"):
        monkeypatch.setattr(time, name, forbidden)
    assert h.tick_at(0) == "R"
    assert h.tick_at(1) == "S"


@pytest.mark.parametrize("seconds", [-1, "soon", None])
def test_wait_with_seconds_that_are_not_a_non_negative_number_is_a_load_error(seconds):
    errors = load_errors(f"root: {leaf('wait', 'w', seconds=seconds)}")
    assert "seconds" in errors[0].message


# ---------------------------------------------------------------------------------
# check
# ---------------------------------------------------------------------------------

def test_check_succeeds_or_fails_with_the_expression_on_each_tick():
    h = Harness(leaf("check", "c", expr="x > 1"), blackboard={"x": 0})
    #  tick | x | c
    #    1  | 0 | F
    #    2  | 2 | S
    #    3  | 1 | F
    assert h.tick() == "F"
    path, reason = h.tree.failure()
    assert path == "c" and "x > 1" in reason
    h.tree.blackboard.set("x", 2)
    assert h.tick() == "S"
    h.tree.blackboard.set("x", 1)
    assert h.tick() == "F"


def test_check_may_be_written_in_short_form():
    h = Harness(text='blackboard: {x: 3}\nroot: {check: "x > 1"}')
    assert h.tree.root.name == "check"
    assert h.tick() == "S"


def test_check_sees_values_written_earlier_in_the_same_tick():
    h = Harness(control("sequence", "main", leaf("set", "s", values={"x": 5}),
                        leaf("check", "c", expr="x == 5")), blackboard={"x": 0})
    assert h.tick() == "S S S"


@pytest.mark.parametrize(
    "expr, names_in_reason",
    [
        ("missing > 1", ["missing"]),
        ("x + 'a' == 1", []),
        ("1 / zero > 0", []),
        ("d.nokey == 1", ["nokey"]),
        ("items[10] == 1", []),
    ],
)
def test_check_whose_expression_fails_at_runtime_fails_with_a_reason_and_never_raises(expr, names_in_reason):
    h = Harness(leaf("check", "c", expr=expr),
                blackboard={"x": 1, "zero": 0, "d": {"a": 1}, "items": [1, 2]})
    for _ in range(2):  # and the tree keeps working
        assert h.tick() == "F"
        path, reason = h.tree.failure()
        assert path == "c"
        assert reason
        for name in names_in_reason:
            assert name in reason


def test_check_with_an_expression_that_does_not_parse_is_a_load_error():
    errors = load_errors('root: {check: "x >"}')
    assert errors[0].message


# ---------------------------------------------------------------------------------
# set
# ---------------------------------------------------------------------------------

def test_set_writes_literals_and_expression_results_and_succeeds():
    h = Harness(leaf("set", "s", values={"x": "x + 1", "label": "'hello'", "n": 3,
                                         "flag": True, "items": [1, 2], "nothing": None}),
                blackboard={"x": 1})
    assert h.tick() == "S"
    data = h.tree.blackboard.data
    assert data == {"x": 2, "label": "hello", "n": 3, "flag": True, "items": [1, 2], "nothing": None}
    assert h.tick() == "S"
    assert data["x"] == 3


def test_set_computes_every_value_before_writing_any_so_two_keys_can_be_swapped():
    h = Harness(leaf("set", "s", values={"a": "b", "b": "a"}), blackboard={"a": 1, "b": 2})
    h.tick()
    assert h.tree.blackboard.data == {"a": 2, "b": 1}
    h.tick()
    assert h.tree.blackboard.data == {"a": 1, "b": 2}


def test_set_that_cannot_evaluate_a_value_fails_with_a_reason_and_writes_nothing():
    h = Harness(leaf("set", "s", values={"a": "1", "b": "missing + 1", "c": "2"}),
                blackboard={"a": 0, "c": 0})
    revision = h.tree.blackboard.revision
    assert h.tick() == "F"
    path, reason = h.tree.failure()
    assert path == "s"
    assert "missing" in reason
    assert h.tree.blackboard.data == {"a": 0, "c": 0}
    assert h.tree.blackboard.revision == revision


def test_set_counts_as_one_blackboard_write():
    h = Harness(leaf("set", "s", values={"a": 1, "b": 2}))
    before = h.tree.blackboard.revision
    h.tick()
    assert h.tree.blackboard.revision == before + 1


@pytest.mark.parametrize("values", [{}, {"1bad": 1}, {"_hidden": 1}, "x"])
def test_set_with_no_values_or_a_bad_key_is_a_load_error(values):
    errors = load_errors(f"root: {leaf('set', 's', values=values)}")
    assert errors[0].message


# ---------------------------------------------------------------------------------
# log
# ---------------------------------------------------------------------------------

def test_log_writes_its_message_with_substitutions_to_the_bt_ros_logger_and_succeeds(caplog):
    h = Harness(leaf("log", "l", message="x is ${x}, twice ${x * 2}"), blackboard={"x": 21})
    with caplog.at_level(logging.DEBUG, logger="bt_ros"):
        assert h.tick() == "S"
    records = [r for r in caplog.records if r.name == "bt_ros"]
    assert [r.getMessage() for r in records] == ["x is 21, twice 42"]
    assert records[0].levelno == logging.INFO


def test_log_substitutes_the_current_blackboard_values_on_each_tick(caplog):
    h = Harness(leaf("log", "l", message="x=${x}"), blackboard={"x": 1})
    with caplog.at_level(logging.INFO, logger="bt_ros"):
        h.tick()
        h.tree.blackboard.set("x", 2)
        h.tick()
    assert [r.getMessage() for r in caplog.records if r.name == "bt_ros"] == ["x=1", "x=2"]


@pytest.mark.parametrize("level, number", [("debug", logging.DEBUG), ("warning", logging.WARNING),
                                           ("error", logging.ERROR)])
def test_log_uses_the_level_it_is_given(caplog, level, number):
    h = Harness(leaf("log", "l", message="hello", level=level))
    with caplog.at_level(logging.DEBUG, logger="bt_ros"):
        h.tick()
    assert [(r.levelno, r.getMessage()) for r in caplog.records if r.name == "bt_ros"] == [(number, "hello")]


def test_log_that_cannot_substitute_still_logs_and_succeeds(caplog):
    h = Harness(leaf("log", "l", message="value ${missing}"))
    with caplog.at_level(logging.INFO, logger="bt_ros"):
        assert h.tick() == "S"
    messages = [r.getMessage() for r in caplog.records if r.name == "bt_ros"]
    assert len(messages) == 1
    assert "missing" in messages[0]


def test_log_may_be_written_in_short_form(caplog):
    h = Harness(text='root: {log: "plain text"}')
    with caplog.at_level(logging.INFO, logger="bt_ros"):
        h.tick()
    assert [r.getMessage() for r in caplog.records if r.name == "bt_ros"] == ["plain text"]


def test_log_with_an_unknown_level_is_a_load_error():
    errors = load_errors(f"root: {leaf('log', 'l', message='x', level='loud')}")
    assert "level" in errors[0].message


# ---------------------------------------------------------------------------------
# status_queue
# ---------------------------------------------------------------------------------

def test_status_queue_returns_its_statuses_one_per_tick_then_eventually_forever():
    h = Harness(queue("q", "R S", then="F"))
    assert [h.tick() for _ in range(5)] == ["R", "S", "F", "F", "F"]


def test_status_queue_repeats_its_last_status_when_eventually_is_not_given():
    h = Harness(queue("q", "F R S"))
    assert [h.tick() for _ in range(5)] == ["F", "R", "S", "S", "S"]


def test_status_queue_keeps_its_position_across_activations_of_its_parent():
    h = Harness(control("sequence", "main", queue("a", "S F S"), queue("b", "S")))
    #  tick | main | a | b
    #    1  |  S   | S | S
    #    2  |  F   | F | -     a's second status
    #    3  |  S   | S | S     a's third
    assert [h.tick() for _ in range(3)] == ["S S S", "F F -", "S S S"]


def test_status_queue_keeps_its_position_across_a_halt():
    h = Harness(queue("q", "R S"))
    assert h.tick() == "R"
    h.halt()
    assert h.halted == ["q"]
    assert h.tick() == "S"


def test_status_queue_with_an_empty_queue_needs_eventually():
    errors = load_errors("root: {status_queue: {queue: []}}")
    assert "eventually" in errors[0].message
    h = Harness(text="root: {status_queue: {queue: [], eventually: RUNNING}}")
    assert h.tick() == "R"


def test_status_queue_rejects_idle_and_unknown_statuses():
    assert load_errors("root: {status_queue: {queue: [IDLE]}}")
    assert load_errors("root: {status_queue: {queue: [DONE]}}")


def test_status_queue_accepts_statuses_in_any_case():
    h = Harness(text="root: {status_queue: {queue: [running, Success]}}")
    assert [h.tick() for _ in range(2)] == ["R", "S"]


# ---------------------------------------------------------------------------------
# The Leaf base class: on_start / on_running, and leaves that misbehave
# ---------------------------------------------------------------------------------

def test_a_leaf_gets_on_start_on_the_first_tick_of_each_activation_and_on_running_after():
    probe = Probe("p", "R R S R S")
    h = programmatic(probe)
    assert [h.tick() for _ in range(5)] == ["R", "R", "S", "R", "S"]
    assert probe.calls == ["start", "running", "running", "start", "running"]


class Raising(bt_ros.Leaf):
    KIND = "raising"

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.calls: list[str] = []
        self.explode = True

    def on_start(self):
        self.calls.append("start")
        return RUNNING

    def on_running(self):
        self.calls.append("running")
        if self.explode:
            raise ValueError("sensor unplugged")
        return SUCCESS

    def on_halt(self):
        self.calls.append("halt")


def test_a_leaf_that_raises_fails_with_a_reason_gets_on_halt_and_the_tree_keeps_working(caplog):
    bad = Raising("bad")
    h = programmatic(Sequence("main", [bad, Probe("after", "S")]))
    assert h.tick() == "R R -"
    with caplog.at_level(logging.ERROR, logger="bt_ros"):
        assert h.tick() == "F F -"
    assert bad.reason is not None
    assert "ValueError" in bad.reason and "sensor unplugged" in bad.reason
    assert h.tree.failure() == ("bad", bad.reason)
    assert bad.calls == ["start", "running", "halt"]  # it may cancel what it started
    assert any("sensor unplugged" in r.getMessage() for r in caplog.records if r.name == "bt_ros")
    bad.explode = False
    assert h.tick() == "R R -"  # a fresh activation
    assert bad.reason is None
    assert h.tick() == "S S S"


def test_a_leaf_that_raises_in_on_start_fails_without_on_halt():
    class RaisesAtOnce(bt_ros.Leaf):
        halted = 0

        def on_start(self):
            raise RuntimeError("no server")

        def on_halt(self):
            self.halted += 1

    node = RaisesAtOnce("x")
    h = programmatic(node)
    assert h.tick() == "F"
    assert "no server" in node.reason
    assert node.halted == 0  # it was not running


class Returns(bt_ros.Leaf):
    def __init__(self, name: str, value) -> None:
        super().__init__(name)
        self.value = value

    def on_running(self):
        return self.value


@pytest.mark.parametrize("value", [None, "SUCCESS", 2, True, IDLE, object()])
def test_a_leaf_that_returns_something_other_than_a_result_status_fails_with_a_reason(value):
    node = Returns("odd", value)
    h = programmatic(Sequence("main", [node, Probe("after", "S")]))
    for _ in range(2):
        assert h.tick() == "F F -"
        assert node.reason and "returned" in node.reason
        assert h.tree.failure()[0] == "odd"
    node.value = SUCCESS
    assert h.tick() == "S S S"
    assert node.reason is None


def test_a_running_leaf_that_then_returns_garbage_gets_on_halt():
    events: list = []

    class Flaky(Probe):
        def on_running(self):
            self._record("running")
            return "done"

    node = Flaky("flaky", "R", events)
    h = programmatic(node)
    assert h.tick() == "R"
    assert h.tick() == "F"
    assert node.calls == ["start", "running", "halt"]


def test_leaves_built_in_python_run_in_a_tree_built_in_python():
    tree = Tree(Sequence("main", [Probe("a", "S"), Probe("b", "R S")]))
    clock = bt_ros.ManualClock()
    tree.bind(clock=clock)
    assert tree.tick() is RUNNING
    assert tree.tick() is SUCCESS
    assert tree.statuses() == {"main": SUCCESS, "a": SUCCESS, "b": SUCCESS}


def test_wait_ends_on_the_tick_whose_clock_reaches_it_after_many_small_steps():
    h = Harness(leaf("wait", "w", seconds=0.8))
    assert h.tick() == "R"
    rows = []
    for _ in range(8):
        h.clock.advance(0.1)
        rows.append(h.tick())
    assert rows == ["R"] * 7 + ["S"]


def test_a_check_whose_value_has_no_truth_value_fails_with_a_reason():
    class Ambiguous:
        def __bool__(self):
            raise ValueError("truth value is ambiguous")

    tree = bt_ros.load_string("root: {sequence: [{check: {name: c, expr: 'v'}}, {guard: {expr: 'v', child: {always_success: {}}}}]}")
    tree.bind()
    tree.blackboard.set("v", Ambiguous())
    assert tree.tick() is bt_ros.FAILURE
    assert "neither true nor false" in tree.by_path["sequence/c"].reason

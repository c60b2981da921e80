"""Decorators: inverter, force_success, force_failure, repeat, retry, timeout, delay,
run_once and guard.

Tables: per tick, every node's status as tree.statuses() shows it (S/F/R, "-" for
IDLE) in tree order; then the ticked and halted nodes in order. Timing tests use the
ManualClock handed to bind (column "t"): nothing reads the system clock.
"""
from __future__ import annotations

import pytest

from bt_ros import FAILURE, IDLE, RUNNING, SUCCESS

from engine_helpers import Harness, control, decorator, leaf, load_errors, queue


def deco(kind: str, child: str, **options) -> Harness:
    return Harness(decorator(kind, "d", child, **options))


# ---------------------------------------------------------------------------------
# Shape: exactly one child
# ---------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "kind, options",
    [
        ("inverter", {}),
        ("force_success", {}),
        ("force_failure", {}),
        ("repeat", {"count": 2}),
        ("retry", {"attempts": 2}),
        ("timeout", {"seconds": 1}),
        ("delay", {"seconds": 1}),
        ("run_once", {}),
        ("guard", {"expr": "true"}),
    ],
)
class TestEveryDecoratorTakesExactlyOneChild:
    def test_a_decorator_with_two_children_is_a_load_error(self, kind, options):
        body = ", ".join([*(f"{k}: {v!r}" for k, v in options.items()),
                          f"children: [{queue('a', 'S')}, {queue('b', 'S')}]"])
        errors = load_errors(f"root: {{{kind}: {{{body}}}}}")
        assert "child" in errors[0].message
        assert "exactly one" in errors[0].message

    def test_a_decorator_without_a_child_is_a_load_error(self, kind, options):
        body = ", ".join(f"{k}: {v!r}" for k, v in options.items())
        errors = load_errors(f"root: {{{kind}: {{{body}}}}}")
        assert "child" in errors[0].message

    def test_a_decorator_with_one_child_loads_and_names_it_after_its_kind(self, kind, options):
        h = Harness(decorator(kind, None, queue("a", "S"), **options))
        assert [n.path for n in h.tree.nodes] == [kind, f"{kind}/a"]
        unnamed = Harness(decorator(kind, None, "{always_success: {}}", **options))
        assert [n.path for n in unnamed.tree.nodes] == [kind, f"{kind}/always_success"]


# ---------------------------------------------------------------------------------
# inverter, force_success, force_failure
# ---------------------------------------------------------------------------------

def test_inverter_swaps_success_and_failure_and_passes_running_through():
    h = deco("inverter", queue("a", "R S F"))
    #  tick | d | a
    #    1  | R | R
    #    2  | F | S
    #    3  | S | F
    assert h.tick() == "R R"
    assert h.tick() == "F S"
    assert h.ticked == ["d", "a"]
    path, reason = h.tree.failure()
    assert path == "d" and reason  # the inverter decided to fail
    assert h.tick() == "S F"
    assert h.tree.failure() is None


def test_force_success_turns_every_finished_result_into_success_and_passes_running_through():
    h = deco("force_success", queue("a", "R F S"))
    #  tick | d | a
    #    1  | R | R
    #    2  | S | F
    #    3  | S | S
    assert h.tick() == "R R"
    assert h.tick() == "S F"
    assert h.tick() == "S S"
    assert h.ticked == ["d", "a"]


def test_force_failure_turns_every_finished_result_into_failure_and_passes_running_through():
    h = deco("force_failure", queue("a", "R S F"))
    #  tick | d | a
    #    1  | R | R
    #    2  | F | S
    #    3  | F | F
    assert h.tick() == "R R"
    assert h.tick() == "F S"
    path, reason = h.tree.failure()
    assert path == "d" and reason
    assert h.tick() == "F F"


# ---------------------------------------------------------------------------------
# repeat
# ---------------------------------------------------------------------------------

def test_repeat_starts_at_most_one_new_run_per_tick_with_a_child_that_finishes_at_once():
    h = deco("repeat", queue("a", "S"), count=3)
    #  tick | d | a
    #    1  | R | S
    #    2  | R | S
    #    3  | S | S
    assert h.tick() == "R S"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "R S"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "S S"
    assert h.ticked == ["d", "a"]


def test_repeat_starts_the_next_run_on_the_tick_after_the_running_child_finishes():
    # So reactive ancestors re-check their conditions between runs (README, Semantics).
    h = deco("repeat", queue("a", "R S R S"), count=2)
    #  tick | d | a | a ticked
    #    1  | R | R | once
    #    2  | R | S | once: run 1 ends; run 2 waits for the next tick
    #    3  | R | R | once: run 2 starts
    #    4  | S | S | once
    assert h.tick() == "R R"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "R S"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "R R"
    assert h.tick() == "S S"
    assert h.ticked == ["d", "a"]


def test_repeat_runs_a_child_that_is_slow_then_quick_one_run_per_tick():
    h = deco("repeat", queue("a", "R S S S"), count=3)
    #  tick | d | a | a ticked
    #    1  | R | R | once
    #    2  | R | S | once: run 1 ends
    #    3  | R | S | once: run 2 starts and ends
    #    4  | S | S | once: run 3
    assert h.tick() == "R R"
    assert h.tick() == "R S"
    assert h.tick() == "R S"
    assert h.tick() == "S S"
    assert h.ticked == ["d", "a"]

def test_retry_runs_a_child_that_is_slow_then_quick_one_attempt_per_tick():
    h = deco("retry", queue("a", "R F F S"), attempts=4)
    #  tick | d | a | a ticked
    #    1  | R | R | once
    #    2  | R | F | once: attempt 1 fails
    #    3  | R | F | once: attempt 2 starts and fails
    #    4  | S | S | once: attempt 3
    assert h.tick() == "R R"
    assert h.tick() == "R F"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "R F"
    assert h.tick() == "S S"
    assert h.ticked == ["d", "a"]

def test_repeat_fails_as_soon_as_a_run_fails():
    h = deco("repeat", queue("a", "S S F"), count=5)
    #  tick | d | a
    #    1  | R | S
    #    2  | R | S
    #    3  | F | F
    assert h.tick() == "R S"
    assert h.tick() == "R S"
    assert h.tick() == "F F"
    assert h.tree.failure() is not None
    assert h.tree.root.reason  # names the run that failed


def test_repeat_count_one_is_just_the_child():
    h = deco("repeat", queue("a", "R S"), count=1)
    assert h.tick() == "R R"
    assert h.tick() == "S S"


def test_repeat_minus_one_repeats_forever_one_run_per_tick():
    h = deco("repeat", queue("a", "S"), count=-1)
    for _ in range(50):
        assert h.tick() == "R S"
        assert h.ticked == ["d", "a"]


def test_repeat_resets_its_count_when_activated_again_after_success():
    h = deco("repeat", queue("a", "S"), count=2)
    #  tick | d | a
    #    1  | R | S
    #    2  | S | S
    #    3  | R | S     fresh activation: counts from 0 again
    #    4  | S | S
    assert [h.tick() for _ in range(4)] == ["R S", "S S", "R S", "S S"]


def test_repeat_resets_its_count_when_activated_again_after_failure():
    h = deco("repeat", queue("a", "S F S S S"), count=2)
    #  tick | d | a
    #    1  | R | S
    #    2  | F | F
    #    3  | R | S     fresh: 1 of 2
    #    4  | S | S
    assert [h.tick() for _ in range(4)] == ["R S", "F F", "R S", "S S"]


def test_repeat_resets_its_count_after_being_halted():
    h = deco("repeat", queue("a", "S"), count=3)
    assert [h.tick() for _ in range(2)] == ["R S", "R S"]
    h.halt()
    assert h.halted == ["d"]  # the child was not running
    assert [h.tick() for _ in range(3)] == ["R S", "R S", "S S"]


@pytest.mark.parametrize("count", [0, -2])
def test_repeat_count_below_one_other_than_minus_one_is_a_load_error(count):
    errors = load_errors(f"root: {decorator('repeat', 'd', queue('a', 'S'), count=count)}")
    assert "count" in errors[0].message


def test_repeat_needs_a_count():
    errors = load_errors(f"root: {decorator('repeat', 'd', queue('a', 'S'))}")
    assert "count" in errors[0].message


# ---------------------------------------------------------------------------------
# retry
# ---------------------------------------------------------------------------------

def test_retry_starts_at_most_one_new_attempt_per_tick_and_succeeds_when_one_does():
    h = deco("retry", queue("a", "F F S"), attempts=3)
    #  tick | d | a
    #    1  | R | F
    #    2  | R | F
    #    3  | S | S
    assert h.tick() == "R F"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "R F"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "S S"
    assert h.ticked == ["d", "a"]


def test_retry_fails_when_the_last_of_its_attempts_fails():
    h = deco("retry", queue("a", "F"), attempts=3)
    #  tick | d | a
    #    1  | R | F
    #    2  | R | F
    #    3  | F | F
    assert [h.tick() for _ in range(3)] == ["R F", "R F", "F F"]
    path, reason = h.tree.failure()
    assert path == "d"
    assert "3" in reason


def test_retry_attempts_counts_all_runs_so_one_attempt_never_retries():
    h = deco("retry", queue("a", "F S"), attempts=1)
    assert h.tick() == "F F"


def test_retry_starts_the_next_attempt_on_the_tick_after_the_running_child_fails():
    h = deco("retry", queue("a", "R F R S"), attempts=2)
    #  tick | d | a | a ticked
    #    1  | R | R | once
    #    2  | R | F | once: attempt 1 fails; attempt 2 waits for the next tick
    #    3  | R | R | once: attempt 2 starts
    #    4  | S | S | once
    assert h.tick() == "R R"
    assert h.tick() == "R F"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "R R"
    assert h.tick() == "S S"
    assert h.ticked == ["d", "a"]


def test_retry_minus_one_retries_forever_one_attempt_per_tick():
    h = deco("retry", queue("a", "F"), attempts=-1)
    for _ in range(50):
        assert h.tick() == "R F"
        assert h.ticked == ["d", "a"]


def test_retry_resets_its_attempts_when_activated_again():
    h = deco("retry", queue("a", "F S F S F F"), attempts=2)
    #  tick | d | a
    #    1  | R | F
    #    2  | S | S
    #    3  | R | F     fresh activation: attempt 1 of 2
    #    4  | S | S
    #    5  | R | F
    #    6  | F | F
    #    7  | R | F     fresh again after FAILURE
    assert [h.tick() for _ in range(7)] == ["R F", "S S", "R F", "S S", "R F", "F F", "R F"]


def test_retry_passes_running_through_without_counting_it():
    h = deco("retry", queue("a", "R R R S"), attempts=1)
    assert [h.tick() for _ in range(4)] == ["R R", "R R", "R R", "S S"]


@pytest.mark.parametrize("attempts", [0, -3])
def test_retry_attempts_below_one_other_than_minus_one_is_a_load_error(attempts):
    errors = load_errors(f"root: {decorator('retry', 'd', queue('a', 'S'), attempts=attempts)}")
    assert "attempts" in errors[0].message


# ---------------------------------------------------------------------------------
# timeout
# ---------------------------------------------------------------------------------

def test_timeout_fails_and_halts_the_child_exactly_when_the_time_is_up_without_ticking_it():
    h = deco("timeout", queue("a", "R"), seconds=1)
    #   t   | d | a
    #  0.0  | R | R
    #  0.5  | R | R
    #  0.99 | R | R
    #  1.0  | F | -     not ticked; halted
    assert h.tick_at(0.0) == "R R"
    assert h.ticked == ["d", "a"]
    assert h.tick_at(0.5) == "R R"
    assert h.tick_at(0.99) == "R R"
    assert h.ticked == ["d", "a"]
    assert h.tick_at(1.0) == "F -"
    assert h.ticked == ["d"]
    assert h.halted == ["a"]
    path, reason = h.tree.failure()
    assert path == "d"
    assert "1" in reason


def test_timeout_checks_the_deadline_before_ticking_the_child_even_if_it_would_now_succeed():
    h = deco("timeout", queue("a", "R S"), seconds=2)
    assert h.tick_at(0) == "R R"
    assert h.tick_at(5) == "F -"
    assert h.ticked == ["d"]
    assert h.tree.by_path["d/a"].position == 1  # the queue was never asked again


def test_timeout_returns_the_childs_result_when_it_finishes_in_time():
    h = deco("timeout", queue("a", "R R S F"), seconds=1)
    #   t   | d | a
    #  0.0  | R | R
    #  0.5  | R | R
    #  0.9  | S | S
    #  5.0  | F | F     new activation, child fails at once
    assert h.tick_at(0.0) == "R R"
    assert h.tick_at(0.5) == "R R"
    assert h.tick_at(0.9) == "S S"
    assert h.tick_at(5.0) == "F F"
    assert h.tree.failure()[0] == "d/a"


def test_timeout_restarts_its_timer_when_activated_again():
    h = deco("timeout", queue("a", "R S R"), seconds=1)
    #   t   | d | a
    #  0.0  | R | R
    #  0.5  | S | S
    #  0.8  | R | R     new activation: deadline 1.8
    #  1.5  | R | R     past the first deadline, still in time
    #  1.8  | F | -
    assert h.tick_at(0.0) == "R R"
    assert h.tick_at(0.5) == "S S"
    assert h.tick_at(0.8) == "R R"
    assert h.tick_at(1.5) == "R R"
    assert h.tick_at(1.8) == "F -"
    assert h.halted == ["a"]


def test_timeout_restarts_its_timer_after_it_expired():
    h = deco("timeout", queue("a", "R"), seconds=1)
    assert h.tick_at(0) == "R R"
    assert h.tick_at(1) == "F -"
    assert h.tick_at(1.5) == "R R"  # fresh activation at t = 1.5
    assert h.tick_at(2.4) == "R R"
    assert h.tick_at(2.5) == "F -"


def test_timeout_restarts_its_timer_after_being_halted():
    h = deco("timeout", queue("a", "R"), seconds=1)
    assert h.tick_at(0) == "R R"
    h.halt()
    assert h.halted == ["a", "d"]
    assert h.tick_at(0.9) == "R R"
    assert h.tick_at(1.5) == "R R"
    assert h.tick_at(1.9) == "F -"


def test_timeout_halts_a_running_subtree_deepest_first():
    h = deco("timeout", control("sequence", "s", queue("a", "S"), queue("b", "R")), seconds=1)
    #   t  | d | s | a | b
    #   0  | R | R | S | R
    #   1  | F | - | - | -     halted: b, s
    assert h.tick_at(0) == "R R S R"
    assert h.tick_at(1) == "F - - -"
    assert h.halted == ["b", "s"]


def test_timeout_reads_only_the_clock_given_to_bind():
    h = deco("timeout", queue("a", "R"), seconds=0.001)
    for _ in range(20):  # however long this takes in wall time, the manual clock stands still
        assert h.tick() == "R R"


# ---------------------------------------------------------------------------------
# delay
# ---------------------------------------------------------------------------------

def test_delay_returns_running_without_ticking_the_child_until_the_time_is_up():
    h = deco("delay", queue("a", "S"), seconds=1)
    #   t   | d | a
    #  0.0  | R | -
    #  0.5  | R | -
    #  1.0  | S | S     first tick of the child exactly at the boundary
    assert h.tick_at(0.0) == "R -"
    assert h.ticked == ["d"]
    assert h.tick_at(0.5) == "R -"
    assert h.ticked == ["d"]
    assert h.tick_at(1.0) == "S S"
    assert h.ticked == ["d", "a"]


def test_delay_keeps_ticking_a_running_child_without_waiting_again():
    h = deco("delay", queue("a", "R R F"), seconds=2)
    #   t   | d | a
    #   0   | R | -
    #   2   | R | R
    #   2   | R | R     no clock advance needed any more
    #   2   | F | F
    assert h.tick_at(0) == "R -"
    assert h.tick_at(2) == "R R"
    assert h.tick() == "R R"
    assert h.ticked == ["d", "a"]
    assert h.tick() == "F F"


def test_delay_waits_again_when_activated_again():
    h = deco("delay", queue("a", "S"), seconds=1)
    assert h.tick_at(0) == "R -"
    assert h.tick_at(1) == "S S"
    #   t   | d | a     new activation at t = 1.5: waits until 2.5
    assert h.tick_at(1.5) == "R -"
    assert h.ticked == ["d"]
    assert h.tick_at(2.4) == "R -"
    assert h.tick_at(2.5) == "S S"


def test_delay_waits_again_after_being_halted():
    h = deco("delay", queue("a", "S"), seconds=1)
    assert h.tick_at(0) == "R -"
    h.halt()
    assert h.halted == ["d"]
    assert h.tick_at(0.9) == "R -"
    assert h.tick_at(1.5) == "R -"
    assert h.tick_at(1.9) == "S S"


def test_delay_of_zero_seconds_ticks_the_child_at_once():
    h = deco("delay", queue("a", "S"), seconds=0)
    assert h.tick() == "S S"


@pytest.mark.parametrize("kind", ["delay", "timeout"])
def test_negative_seconds_are_a_load_error(kind):
    errors = load_errors(f"root: {decorator(kind, 'd', queue('a', 'S'), seconds=-1)}")
    assert "seconds" in errors[0].message


# ---------------------------------------------------------------------------------
# run_once
# ---------------------------------------------------------------------------------

def test_run_once_runs_its_child_to_completion_then_returns_that_result_without_ticking_it():
    h = Harness(control("sequence", "main", decorator("run_once", "once", queue("a", "R S F")),
                        queue("b", "S")))
    #  tick | main | once | a | b
    #    1  |  R   |  R   | R | -
    #    2  |  S   |  S   | S | S
    #    3  |  S   |  S   | . | S     a not ticked: latched SUCCESS
    #    4  |  S   |  S   | . | S
    assert h.tick() == "R R R -"
    assert h.tick() == "S S S S"
    for _ in range(2):
        h.tick()
        assert h.status is SUCCESS
        assert h.ticked == ["main", "once", "b"]
    assert h.tree.by_path["main/once/a"].position == 2


def test_run_once_latches_a_failure_too():
    h = deco("run_once", queue("a", "F S"))
    h.tick()
    assert h.status is FAILURE
    for _ in range(3):
        h.tick()
        assert h.status is FAILURE
        assert h.ticked == ["d"]


def test_run_once_runs_its_child_again_when_halted_before_it_completed():
    h = deco("run_once", queue("a", "R R S"))
    assert h.tick() == "R R"
    h.halt()
    assert h.halted == ["a", "d"]
    assert h.tick() == "R R"
    assert h.tick() == "S S"
    h.tick()
    assert h.ticked == ["d"]


def test_run_once_keeps_showing_the_result_its_child_latched():
    # By design (README, "Semantics"): the child's one run is what run_once returns.
    h = deco("run_once", queue("a", "S"))
    #  tick | d | a
    #    1  | S | S
    #    2  | S | S     a not ticked again; its one result is still shown
    assert h.tick() == "S S"
    assert h.tick() == "S S"
    assert h.ticked == ["d"]


# ---------------------------------------------------------------------------------
# guard
# ---------------------------------------------------------------------------------

def test_guard_halts_its_running_child_and_fails_when_the_blackboard_value_flips():
    h = Harness(decorator("guard", "d", queue("a", "R"), expr="ok"), blackboard={"ok": True})
    #  tick | d | a     (ok set to false after tick 2)
    #    1  | R | R
    #    2  | R | R     re-checked while the child runs
    #    3  | F | -     a halted, not ticked
    assert h.tick() == "R R"
    assert h.tick() == "R R"
    assert h.ticked == ["d", "a"]
    h.tree.blackboard.set("ok", False)
    assert h.tick() == "F -"
    assert h.ticked == ["d"]
    assert h.halted == ["a"]
    path, reason = h.tree.failure()
    assert path == "d"
    assert "ok" in reason


def test_guard_never_ticks_its_child_while_the_expression_is_false():
    h = Harness(decorator("guard", "d", queue("a", "S"), expr="x > 1"), blackboard={"x": 0})
    assert h.tick() == "F -"
    assert h.ticked == ["d"]
    assert h.halted == []
    h.tree.blackboard.set("x", 2)
    assert h.tick() == "S S"
    assert h.ticked == ["d", "a"]


def test_guard_starts_its_child_fresh_after_the_expression_holds_again():
    h = Harness(decorator("guard", "d", decorator("timeout", "t", queue("a", "R"), seconds=1),
                          expr="ok"), blackboard={"ok": True})
    assert h.tick_at(0) == "R R R"
    h.tree.blackboard.set("ok", False)
    assert h.tick_at(0.5) == "F - -"
    assert h.halted == ["a", "t"]
    h.tree.blackboard.set("ok", True)
    assert h.tick_at(0.9) == "R R R"  # the timeout's deadline is now 1.9
    assert h.tick_at(1.5) == "R R R"


def test_guard_with_an_expression_that_cannot_be_evaluated_fails_with_a_reason():
    h = Harness(decorator("guard", "d", queue("a", "R"), expr="missing > 1"))
    assert h.tick() == "F -"
    path, reason = h.tree.failure()
    assert path == "d"
    assert "missing" in reason


def test_guard_that_lets_its_child_run_does_not_keep_an_old_reason():
    h = Harness(decorator("guard", "d", queue("a", "F"), expr="ok"), blackboard={"ok": False})
    assert h.tick() == "F -"
    h.tree.blackboard.set("ok", True)
    assert h.tick() == "F F"
    assert h.tree.failure()[0] == "d/a"


def test_guard_passes_its_childs_result_through_while_the_expression_holds():
    h = Harness(decorator("guard", "d", queue("a", "R S F"), expr="true"))
    assert [h.tick() for _ in range(3)] == ["R R", "S S", "F F"]


def test_guard_with_an_invalid_expression_is_a_load_error():
    errors = load_errors(f"root: {decorator('guard', 'd', queue('a', 'S'), expr='ok >')}")
    assert "expr" in errors[0].message


# ---------------------------------------------------------------------------------
# Decorators inside controls: a finished decorator leaves nothing running
# ---------------------------------------------------------------------------------

def test_decorators_under_a_reactive_sequence_are_halted_with_their_children():
    h = Harness(
        control(
            "reactive_sequence", "main",
            leaf("check", "ok", expr="ok"),
            decorator("retry", "r", decorator("inverter", "inv", queue("a", "R")), attempts=3),
        ),
        blackboard={"ok": True},
    )
    #  tick | main | ok | r | inv | a
    #    1  |  R   | S  | R |  R  | R
    #    2  |  F   | F  | - |  -  | -     halted: a, inv, r
    assert h.tick() == "R S R R R"
    h.tree.blackboard.set("ok", False)
    assert h.tick() == "F F - - -"
    assert h.halted == ["a", "inv", "r"]
    assert h.tree.by_path["main/r"].status is IDLE
    assert h.tree.by_path["main/r/inv/a"].status is not RUNNING


def test_timeout_expires_on_the_tick_whose_clock_reaches_it_after_many_small_steps():
    h = deco("timeout", queue("a", "R"), seconds=0.3)
    assert h.tick() == "R R"
    rows = []
    for _ in range(3):
        h.clock.advance(0.1)
        rows.append(h.tick())
    assert rows == ["R R", "R R", "F -"]

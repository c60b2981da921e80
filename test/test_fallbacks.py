"""fallback (alias selector) and reactive_fallback: the duals of the sequences.

Tables: per tick, every node's status as tree.statuses() shows it (S/F/R, "-" for
IDLE) in tree order; then the ticked and halted nodes in order.
"""
from __future__ import annotations

import pytest

from bt_ros import IDLE, SUCCESS

from engine_helpers import Harness, control, leaf, queue


def fb(kind: str, *children: str) -> Harness:
    return Harness(control(kind, "main", *children))


ALL_KINDS = ["fallback", "selector", "reactive_fallback"]


# ---------------------------------------------------------------------------------
# Common to all
# ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ALL_KINDS)
def test_a_fallback_succeeds_at_the_first_child_that_succeeds_and_never_ticks_the_later_ones(kind):
    h = fb(kind, queue("a", "F"), queue("b", "S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  S   | F | S | -
    assert h.tick() == "S F S -"
    assert h.ticked == ["main", "a", "b"]
    assert h.halted == []
    assert h.tree.failure() is None


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_a_fallback_fails_when_every_child_fails_after_ticking_each_once_left_to_right(kind):
    h = fb(kind, queue("a", "F"), queue("b", "F"), queue("c", "F"))
    #  tick | main | a | b | c
    #    1  |  F   | F | F | F
    assert h.tick() == "F F F F"
    assert h.ticked == ["main", "a", "b", "c"]
    path, reason = h.tree.failure()
    assert path == "main/c"  # the last child tried is the one that made it fail
    assert reason


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_a_fallback_returns_running_as_soon_as_a_child_runs_without_ticking_the_later_ones(kind):
    h = fb(kind, queue("a", "F"), queue("b", "R"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | F | R | -
    assert h.tick() == "R F R -"
    assert h.ticked == ["main", "a", "b"]


def test_selector_is_another_name_for_fallback():
    h = fb("selector", queue("a", "F"), queue("b", "R R S"))
    assert type(h.tree.root).__name__ == type(fb("fallback", queue("a", "F")).tree.root).__name__
    assert h.tick() == "R F R"
    assert h.tick() == "R F R"
    assert h.ticked == ["main", "b"]  # memory while running, like fallback


# ---------------------------------------------------------------------------------
# fallback
# ---------------------------------------------------------------------------------

def test_fallback_resumes_at_the_running_child_without_re_ticking_earlier_ones():
    h = fb("fallback", queue("a", "F"), queue("b", "R R F"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | F | R | -
    #    2  |  R   | F | R | -     a not ticked again
    #    3  |  S   | F | F | S
    assert h.tick() == "R F R -"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "R F R -"
    assert h.ticked == ["main", "b"]
    assert h.tick() == "S F F S"
    assert h.ticked == ["main", "b", "c"]
    assert h.halted == []


def test_fallback_starts_again_from_the_first_child_after_succeeding():
    h = fb("fallback", queue("a", "F"), queue("b", "R S R S"))
    #  tick | main | a | b
    #    1  |  R   | F | R
    #    2  |  S   | F | S
    #    3  |  R   | F | R     new activation: a ticked again
    assert h.tick() == "R F R"
    assert h.tick() == "S F S"
    assert h.ticked == ["main", "b"]
    assert h.tick() == "R F R"
    assert h.ticked == ["main", "a", "b"]


def test_fallback_starts_again_from_the_first_child_after_failing():
    h = fb("fallback", queue("a", "F S"), queue("b", "R F"))
    #  tick | main | a | b
    #    1  |  R   | F | R
    #    2  |  F   | F | F
    #    3  |  S   | S | -     new activation: a ticked first and succeeds
    assert h.tick() == "R F R"
    assert h.tick() == "F F F"
    assert h.ticked == ["main", "b"]
    assert h.tick() == "S S -"
    assert h.ticked == ["main", "a"]
    assert h.tree.by_path["main/b"].status is not IDLE  # keeps its last result ...
    assert h.tree.statuses()["main/b"] is IDLE  # ... but is not part of this run


def test_fallback_starts_again_from_the_first_child_after_being_halted():
    h = fb("fallback", queue("a", "F"), queue("b", "R"))
    assert h.tick() == "R F R"
    #  halt |  -   | - | -     halted: b, main
    assert h.halt() == "- - -"
    assert h.halted == ["b", "main"]
    assert h.tick() == "R F R"
    assert h.ticked == ["main", "a", "b"]


def test_fallback_does_not_notice_a_higher_priority_child_that_would_now_succeed():
    h = Harness(
        control("fallback", "main", leaf("check", "done", expr="done"), queue("work", "R R S")),
        blackboard={"done": False},
    )
    #  tick | main | done | work     (done set to true after tick 1)
    #    1  |  R   |  F   |  R
    #    2  |  R   |  F   |  R       done is not re-checked
    assert h.tick() == "R F R"
    h.tree.blackboard.set("done", True)
    assert h.tick() == "R F R"
    assert h.ticked == ["main", "work"]


# ---------------------------------------------------------------------------------
# reactive_fallback
# ---------------------------------------------------------------------------------

def test_reactive_fallback_re_ticks_every_higher_priority_child_on_every_tick():
    h = fb("reactive_fallback", queue("a", "F"), queue("b", "R R F"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | F | R | -
    #    2  |  R   | F | R | -     a ticked again
    #    3  |  S   | F | F | S
    assert h.tick() == "R F R -"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "R F R -"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "S F F S"
    assert h.ticked == ["main", "a", "b", "c"]
    assert h.halted == []


def test_reactive_fallback_halts_a_running_lower_priority_child_when_a_higher_one_succeeds():
    h = fb("reactive_fallback", queue("a", "F S"), queue("b", "R"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | F | R | -
    #    2  |  S   | S | - | -     b halted in the same tick
    assert h.tick() == "R F R -"
    assert h.tick() == "S S - -"
    assert h.ticked == ["main", "a"]
    assert h.halted == ["b"]


def test_reactive_fallback_halts_a_running_lower_priority_child_when_a_higher_one_runs():
    h = fb("reactive_fallback", queue("a", "F R"), queue("b", "R"))
    #  tick | main | a | b
    #    1  |  R   | F | R
    #    2  |  R   | R | -     b halted
    assert h.tick() == "R F R"
    assert h.tick() == "R R -"
    assert h.ticked == ["main", "a"]
    assert h.halted == ["b"]
    assert [n.name for n in h.tree.running_leaves()] == ["a"]


def test_reactive_fallback_halts_the_whole_running_subtree_of_a_lower_child_deepest_first():
    h = fb(
        "reactive_fallback",
        queue("a", "F S"),
        control("sequence", "b", queue("b1", "S"), queue("b2", "R")),
    )
    #  tick | main | a | b | b1 | b2
    #    1  |  R   | F | R | S  | R
    #    2  |  S   | S | - | -  | -     halted: b2, then b
    assert h.tick() == "R F R S R"
    assert h.tick() == "S S - - -"
    assert h.halted == ["b2", "b"]


def test_reactive_fallback_with_a_check_first_stops_the_recovery_once_the_goal_holds():
    h = Harness(
        control("reactive_fallback", "main", leaf("check", "done", expr="done"), queue("work", "R")),
        blackboard={"done": False},
    )
    #  tick | main | done | work     (done set to true after tick 2)
    #    1  |  R   |  F   |  R
    #    2  |  R   |  F   |  R
    #    3  |  S   |  S   |  -       work halted
    assert h.tick() == "R F R"
    assert h.tick() == "R F R"
    h.tree.blackboard.set("done", True)
    assert h.tick() == "S S -"
    assert h.ticked == ["main", "done"]
    assert h.halted == ["work"]


def test_reactive_fallback_starts_from_the_first_child_after_succeeding_and_after_failing():
    h = fb("reactive_fallback", queue("a", "F F S F"), queue("b", "S F F"))
    #  tick | main | a | b
    #    1  |  S   | F | S
    #    2  |  F   | F | F
    #    3  |  S   | S | -
    #    4  |  F   | F | F
    assert h.tick() == "S F S"
    assert h.tick() == "F F F"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "S S -"
    assert h.ticked == ["main", "a"]
    assert h.tick() == "F F F"
    assert h.ticked == ["main", "a", "b"]
    assert h.tree.root.status is not SUCCESS

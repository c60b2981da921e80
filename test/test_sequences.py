"""sequence, reactive_sequence and sequence_with_memory.

Each test's table gives, per tick, the status of every node as tree.statuses()
shows it (S/F/R, "-" for IDLE), in tree order; then which nodes were ticked and
halted, in order. Leaves are status_queues (one scripted status per tick they get).
"""
from __future__ import annotations

import pytest

from bt_ros import FAILURE, IDLE, RUNNING, SUCCESS

from engine_helpers import Harness, control, leaf, queue


def seq(kind: str, *children: str) -> Harness:
    return Harness(control(kind, "main", *children))


ALL_KINDS = ["sequence", "reactive_sequence", "sequence_with_memory"]


# ---------------------------------------------------------------------------------
# What all three have in common
# ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ALL_KINDS)
def test_a_sequence_succeeds_when_every_child_succeeds_ticking_each_once_left_to_right(kind):
    h = seq(kind, queue("a", "S"), queue("b", "S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  S   | S | S | S
    assert h.tick() == "S S S S"
    assert h.ticked == ["main", "a", "b", "c"]
    assert h.halted == []
    assert h.tree.failure() is None


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_a_sequence_fails_at_the_first_failing_child_and_never_ticks_the_later_ones(kind):
    h = seq(kind, queue("a", "S"), queue("b", "F"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  F   | S | F | -
    assert h.tick() == "F S F -"
    assert h.ticked == ["main", "a", "b"]
    assert h.halted == []
    path, reason = h.tree.failure()
    assert path == "main/b"
    assert reason


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_a_sequence_returns_running_as_soon_as_a_child_runs_without_ticking_the_later_ones(kind):
    h = seq(kind, queue("a", "S"), queue("b", "R"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | S | R | -
    assert h.tick() == "R S R -"
    assert h.ticked == ["main", "a", "b"]
    assert [n.name for n in h.tree.running_leaves()] == ["b"]


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_a_sequence_with_a_single_child_returns_that_childs_status(kind):
    h = seq(kind, queue("a", "R S F"))
    assert h.tick() == "R R"
    assert h.tick() == "S S"
    assert h.tick() == "F F"


# ---------------------------------------------------------------------------------
# sequence (memory while RUNNING, starts over after finishing)
# ---------------------------------------------------------------------------------

def test_sequence_resumes_at_the_running_child_without_re_ticking_earlier_ones():
    h = seq("sequence", queue("a", "S"), queue("b", "R R S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | S | R | -
    #    2  |  R   | S | R | -     (a not ticked again)
    #    3  |  S   | S | S | S
    assert h.tick() == "R S R -"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "R S R -"
    assert h.ticked == ["main", "b"]
    assert h.tick() == "S S S S"
    assert h.ticked == ["main", "b", "c"]
    assert h.halted == []


def test_sequence_does_not_notice_an_earlier_child_turning_false_while_a_later_one_runs():
    h = Harness(
        control("sequence", "main", leaf("check", "ok", expr="ok"), queue("b", "R R S")),
        blackboard={"ok": True},
    )
    #  tick | main | ok | b        (ok flips to false after tick 1)
    #    1  |  R   | S  | R
    #    2  |  R   | S  | R        ok is not re-checked
    #    3  |  S   | S  | S
    assert h.tick() == "R S R"
    h.tree.blackboard.set("ok", False)
    assert h.tick() == "R S R"
    assert h.ticked == ["main", "b"]
    assert h.tick() == "S S S"


def test_sequence_starts_again_from_the_first_child_after_succeeding():
    h = seq("sequence", queue("a", "S"), queue("b", "R S R S"))
    #  tick | main | a | b
    #    1  |  R   | S | R
    #    2  |  S   | S | S
    #    3  |  R   | S | R     new activation: a ticked again
    #    4  |  S   | S | S
    assert h.tick() == "R S R"
    assert h.tick() == "S S S"
    assert h.ticked == ["main", "b"]
    assert h.tick() == "R S R"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "S S S"
    assert h.ticked == ["main", "b"]


def test_sequence_starts_again_from_the_first_child_after_failing():
    h = seq("sequence", queue("a", "S"), queue("b", "R F S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | S | R | -
    #    2  |  F   | S | F | -
    #    3  |  S   | S | S | S     new activation from a
    assert h.tick() == "R S R -"
    assert h.tick() == "F S F -"
    assert h.ticked == ["main", "b"]
    assert h.tick() == "S S S S"
    assert h.ticked == ["main", "a", "b", "c"]


def test_sequence_starts_again_from_the_first_child_after_being_halted():
    h = seq("sequence", queue("a", "S"), queue("b", "R R S"))
    #  tick | main | a | b
    #    1  |  R   | S | R
    #  halt |  -   | - | -     halted: b, main
    #    2  |  R   | S | R     fresh activation: a ticked again
    assert h.tick() == "R S R"
    assert h.halt() == "- - -"
    assert h.halted == ["b", "main"]
    assert h.tick() == "R S R"
    assert h.ticked == ["main", "a", "b"]


def test_sequence_shows_the_children_it_did_not_reach_in_this_activation_as_idle():
    h = seq("sequence", queue("a", "S F"), queue("b", "S"))
    #  tick | main | a | b
    #    1  |  S   | S | S
    #    2  |  F   | F | -     b succeeded in tick 1, but is not part of this run
    assert h.tick() == "S S S"
    assert h.tick() == "F F -"
    assert h.tree.by_path["main/b"].status is SUCCESS  # the node keeps its last result
    assert h.tree.statuses()["main/b"] is IDLE


# ---------------------------------------------------------------------------------
# reactive_sequence (re-checks from the first child every tick)
# ---------------------------------------------------------------------------------

def test_reactive_sequence_re_ticks_every_earlier_child_on_every_tick_while_a_later_one_runs():
    h = seq("reactive_sequence", queue("a", "S"), queue("b", "R R S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | S | R | -
    #    2  |  R   | S | R | -     a ticked again
    #    3  |  S   | S | S | S
    assert h.tick() == "R S R -"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "R S R -"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "S S S S"
    assert h.ticked == ["main", "a", "b", "c"]
    assert h.halted == []


def test_reactive_sequence_halts_a_running_later_child_when_an_earlier_child_fails():
    h = seq("reactive_sequence", queue("a", "S F"), queue("b", "R"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | S | R | -
    #    2  |  F   | F | - | -     b halted in the same tick
    assert h.tick() == "R S R -"
    assert h.tick() == "F F - -"
    assert h.ticked == ["main", "a"]
    assert h.halted == ["b"]
    assert h.tree.failure()[0] == "main/a"


def test_reactive_sequence_halts_a_running_later_child_when_an_earlier_child_returns_running():
    h = seq("reactive_sequence", queue("a", "S R"), queue("b", "R"))
    #  tick | main | a | b
    #    1  |  R   | S | R
    #    2  |  R   | R | -     b halted: a is running again
    assert h.tick() == "R S R"
    assert h.tick() == "R R -"
    assert h.ticked == ["main", "a"]
    assert h.halted == ["b"]
    assert [n.name for n in h.tree.running_leaves()] == ["a"]


def test_reactive_sequence_halts_the_whole_running_subtree_of_a_later_child_deepest_first():
    h = seq(
        "reactive_sequence",
        queue("a", "S F"),
        control("sequence", "b", queue("b1", "S"), queue("b2", "R")),
    )
    #  tick | main | a | b | b1 | b2
    #    1  |  R   | S | R | S  | R
    #    2  |  F   | F | - | -  | -     halted: b2, then b
    assert h.tick() == "R S R S R"
    assert h.tick() == "F F - - -"
    assert h.ticked == ["main", "a"]
    assert h.halted == ["b2", "b"]


def test_reactive_sequence_with_a_check_first_stops_the_action_when_the_blackboard_flips():
    h = Harness(
        control("reactive_sequence", "main", leaf("check", "ok", expr="ok"), queue("act", "R")),
        blackboard={"ok": True},
    )
    #  tick | main | ok | act     (ok set to false after tick 2)
    #    1  |  R   | S  | R
    #    2  |  R   | S  | R
    #    3  |  F   | F  | -       act halted
    assert h.tick() == "R S R"
    assert h.tick() == "R S R"
    h.tree.blackboard.set("ok", False)
    assert h.tick() == "F F -"
    assert h.ticked == ["main", "ok"]
    assert h.halted == ["act"]


def test_reactive_sequence_starts_from_the_first_child_after_succeeding_and_after_failing():
    h = seq("reactive_sequence", queue("a", "S S F S"), queue("b", "S F S"))
    #  tick | main | a | b
    #    1  |  S   | S | S
    #    2  |  F   | S | F
    #    3  |  F   | F | -
    #    4  |  S   | S | S
    assert h.tick() == "S S S"
    assert h.tick() == "F S F"
    assert h.ticked == ["main", "a", "b"]
    assert h.tick() == "F F -"
    assert h.ticked == ["main", "a"]
    assert h.tick() == "S S S"
    assert h.ticked == ["main", "a", "b"]


# ---------------------------------------------------------------------------------
# sequence_with_memory (resumes at the failed / halted child)
# ---------------------------------------------------------------------------------

def test_sequence_with_memory_resumes_at_the_running_child_without_re_ticking_earlier_ones():
    h = seq("sequence_with_memory", queue("a", "S"), queue("b", "R R S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | S | R | -
    #    2  |  R   | S | R | -
    #    3  |  S   | S | S | S
    assert h.tick() == "R S R -"
    assert h.tick() == "R S R -"
    assert h.ticked == ["main", "b"]
    assert h.tick() == "S S S S"
    assert h.ticked == ["main", "b", "c"]


def test_sequence_with_memory_resumes_at_the_failed_child_instead_of_the_first():
    h = seq("sequence_with_memory", queue("a", "S"), queue("b", "F S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  F   | S | F | -
    #    2  |  S   | . | S | S     a is not ticked (see the IDLE-display test below)
    assert h.tick() == "F S F -"
    assert h.ticked == ["main", "a", "b"]
    h.tick()
    assert h.status is SUCCESS
    assert h.ticked == ["main", "b", "c"]
    statuses = h.tree.statuses()
    assert (statuses["main"], statuses["main/b"], statuses["main/c"]) == (SUCCESS,) * 3


def test_sequence_with_memory_keeps_resuming_at_a_child_that_fails_again_and_again():
    h = seq("sequence_with_memory", queue("a", "S"), queue("b", "F F F S"), queue("c", "S"))
    for _ in range(3):
        h.tick()
        assert h.status is FAILURE
    assert h.ticked == ["main", "b"]
    h.tick()
    assert h.status is SUCCESS
    assert h.ticked == ["main", "b", "c"]
    assert h.tree.by_path["main/a"].status is SUCCESS


def test_sequence_with_memory_resumes_at_the_running_child_after_being_halted():
    h = seq("sequence_with_memory", queue("a", "S"), queue("b", "R R S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  R   | S | R | -
    #  halt |  -   | - | - | -     halted: b, main
    #    2  |  R   | . | R | -     resumes at b: a not ticked
    #    3  |  S   | . | S | S
    assert h.tick() == "R S R -"
    assert h.halt() == "- - - -"
    assert h.halted == ["b", "main"]
    h.tick()
    assert h.ticked == ["main", "b"]
    statuses = h.tree.statuses()
    assert (statuses["main"], statuses["main/b"], statuses["main/c"]) == (RUNNING, RUNNING, IDLE)
    h.tick()
    assert h.status is SUCCESS
    assert h.ticked == ["main", "b", "c"]


def test_sequence_with_memory_starts_over_at_the_first_child_only_after_succeeding():
    h = seq("sequence_with_memory", queue("a", "S"), queue("b", "F S S"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  F   | S | F | -
    #    2  |  S   | . | S | S     resumed at b
    #    3  |  S   | S | S | S     after SUCCESS: starts at a again
    h.tick()
    h.tick()
    assert h.ticked == ["main", "b", "c"]
    assert h.tick() == "S S S S"
    assert h.ticked == ["main", "a", "b", "c"]


def test_sequence_with_memory_shows_the_children_it_completed_earlier_as_succeeded():
    # By design (README, "Semantics"): the steps a resumed sequence_with_memory skips
    # are done, and a status view shows them as done rather than IDLE.
    h = seq("sequence_with_memory", queue("a", "S"), queue("b", "F R"), queue("c", "S"))
    #  tick | main | a | b | c
    #    1  |  F   | S | F | -
    #    2  |  R   | S | R | -     a not ticked again, still shown as done
    assert h.tick() == "F S F -"
    assert h.tick() == "R S R -"
    assert h.ticked == ["main", "b"]


# ---------------------------------------------------------------------------------
# Names and paths of the children
# ---------------------------------------------------------------------------------

def test_unnamed_children_of_a_sequence_are_named_after_their_kind_and_index():
    h = Harness(text="""
        root:
          sequence:
            - always_success: {}
            - reactive_sequence:
                - always_success: {}
                - sequence_with_memory: {name: mem, children: [{always_success: {}}]}
        """)
    assert [n.path for n in h.tree.nodes] == [
        "sequence",
        "sequence/always_success_0",
        "sequence/reactive_sequence_1",
        "sequence/reactive_sequence_1/always_success_0",
        "sequence/reactive_sequence_1/mem",
        "sequence/reactive_sequence_1/mem/always_success_0",
    ]
    assert h.tick() == "S S S S S S"


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_a_sequence_without_children_is_a_load_error(kind):
    from engine_helpers import load_errors

    assert load_errors(f"root: {{{kind}: []}}")
    assert load_errors(f"root: {{{kind}: {{name: x, children: []}}}}")

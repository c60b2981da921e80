"""parallel: success_threshold M (default N), failure_threshold F (default N - M + 1).

Each tick the children that have not finished in this activation are ticked in
order, and the parallel decides right after the child that makes the outcome certain
(like BehaviorTree.CPP): SUCCESS once M succeeded, FAILURE once F failed; on a
decision the children still RUNNING are halted and the later ones are not ticked.
Otherwise RUNNING.

Tables: per tick, every node's status as tree.statuses() shows it (S/F/R, "-" for
IDLE) in tree order; then the ticked and halted nodes in order.
"""
from __future__ import annotations

import pytest

from bt_ros import FAILURE, RUNNING, SUCCESS

from engine_helpers import Harness, ScriptedBtcpp, control, load_errors, queue


def par(*children: str, **thresholds) -> Harness:
    return Harness(control("parallel", "p", *children, **thresholds))


def test_parallel_by_default_succeeds_when_all_children_succeed_and_does_not_re_tick_finished_ones():
    h = par(queue("a", "S"), queue("b", "R S"), queue("c", "R R S"))
    #  tick | p | a | b | c
    #    1  | R | S | R | R
    #    2  | R | S | S | R     a not ticked again
    #    3  | S | S | S | S     only c ticked
    assert h.tick() == "R S R R"
    assert h.ticked == ["p", "a", "b", "c"]
    assert h.tick() == "R S S R"
    assert h.ticked == ["p", "b", "c"]
    assert h.tick() == "S S S S"
    assert h.ticked == ["p", "c"]
    assert h.halted == []


def test_parallel_keeps_ticking_after_a_failure_that_does_not_decide():
    h = par(queue("a", "F"), queue("b", "S"), queue("c", "S"), success_threshold=1)
    #  tick | p | a | b | c     M = 1, F = 3: a's failure decides nothing, b's success does
    #    1  | S | F | S | -     c is not ticked
    assert h.tick() == "S F S -"
    assert h.ticked == ["p", "a", "b"]
    assert h.halted == []


def test_semantics_parallel_decides_early_the_third_child_is_never_started():
    h = par(queue("a", "S"), queue("b", "S"), queue("c", "R"), success_threshold=2)
    #  tick | p | a | b | c     M = 2 of 3: decided by b, in child order
    #    1  | S | S | S | -     c never ticked, so never halted (no goal sent and cancelled)
    assert h.tick() == "S S S -"
    assert h.ticked == ["p", "a", "b"]
    assert h.halted == []
    c = h.tree.by_path["p/c"]
    assert c.position == 0  # its scripted queue was never consumed
    assert h.tick() == "S S S -"  # a fresh activation decides the same way
    assert c.position == 0


def test_parallel_by_default_fails_as_soon_as_one_child_fails_and_halts_the_running_ones():
    h = par(queue("a", "R"), queue("b", "R F"), queue("c", "R"))
    #  tick | p | a | b | c     default M = 3, F = 1
    #    1  | R | R | R | R
    #    2  | F | - | F | -     a and c halted, in order
    assert h.tick() == "R R R R"
    assert h.tick() == "F - F -"
    assert h.ticked == ["p", "a", "b"]  # b decides: c is halted without a last tick
    assert h.halted == ["a", "c"]
    path, reason = h.tree.failure()
    assert path == "p"
    assert "1" in reason and "fail" in reason


def test_parallel_with_m_of_n_succeeds_once_m_children_succeed_and_halts_the_rest():
    h = par(queue("a", "S"), queue("b", "R S"), queue("c", "R"), success_threshold=2)
    #  tick | p | a | b | c     M = 2 of 3
    #    1  | R | S | R | R
    #    2  | S | S | S | -     b decides: c halted, not ticked
    assert h.tick() == "R S R R"
    assert h.tick() == "S S S -"
    assert h.ticked == ["p", "b"]
    assert h.halted == ["c"]


def test_parallel_with_m_of_n_by_default_fails_once_success_becomes_impossible():
    h = par(queue("a", "F"), queue("b", "R F"), queue("c", "R"), success_threshold=2)
    #  tick | p | a | b | c     M = 2, default F = 3 - 2 + 1 = 2
    #    1  | R | F | R | R     one failure: success still possible
    #    2  | F | F | F | -     two failures: c halted
    assert h.tick() == "R F R R"
    assert h.tick() == "F F F -"
    assert h.ticked == ["p", "b"]
    assert h.halted == ["c"]


def test_parallel_fails_when_the_explicit_failure_threshold_is_reached():
    h = par(
        queue("a", "F"), queue("b", "R F"), queue("c", "R"), queue("d", "R"),
        success_threshold=1, failure_threshold=2,
    )
    #  tick | p | a | b | c | d     M = 1, F = 2 of 4
    #    1  | R | F | R | R | R
    #    2  | F | F | F | - | -     c, d halted
    assert h.tick() == "R F R R R"
    assert h.tick() == "F F F - -"
    assert h.ticked == ["p", "b"]
    assert h.halted == ["c", "d"]


def test_parallel_decides_by_the_threshold_reached_first_in_child_order():
    h = par(queue("a", "F"), queue("b", "S"), success_threshold=1, failure_threshold=1)
    #  tick | p | a | b
    #    1  | F | F | -     a's failure decides before b is ticked
    assert h.tick() == "F F -"
    assert h.ticked == ["p", "a"]
    h = par(queue("a", "S"), queue("b", "F"), success_threshold=1, failure_threshold=1)
    assert h.tick() == "S S -"
    assert h.ticked == ["p", "a"]


def test_parallel_success_threshold_minus_one_means_all_children():
    h = par(queue("a", "S"), queue("b", "R S"), success_threshold=-1)
    #  tick | p | a | b
    #    1  | R | S | R
    #    2  | S | S | S
    assert h.tick() == "R S R"
    assert h.tick() == "S S S"
    assert h.tree.root.success_threshold == 2
    assert h.tree.root.failure_threshold == 1


def test_parallel_negative_thresholds_count_from_the_end_like_python_indices():
    h = par(queue("a", "S"), queue("b", "R S"), queue("c", "R"), success_threshold=-2)
    #  tick | p | a | b | c     -2 of 3 = 2
    #    1  | R | S | R | R
    #    2  | S | S | S | -
    assert h.tick() == "R S R R"
    assert h.tick() == "S S S -"
    assert h.halted == ["c"]


def test_parallel_with_one_success_and_failure_threshold_minus_one_fails_only_when_all_fail():
    h = par(
        queue("a", "F"), queue("b", "R F"), queue("c", "R R F"),
        success_threshold=1, failure_threshold=-1,
    )
    #  tick | p | a | b | c     M = 1, F = 3
    #    1  | R | F | R | R
    #    2  | R | F | F | R
    #    3  | F | F | F | F
    assert h.tick() == "R F R R"
    assert h.tick() == "R F F R"
    assert h.ticked == ["p", "b", "c"]
    assert h.tick() == "F F F F"
    assert h.ticked == ["p", "c"]
    assert h.halted == []


def test_parallel_starts_a_fresh_activation_after_succeeding():
    h = par(queue("a", "S"), queue("b", "R S R S"))
    #  tick | p | a | b
    #    1  | R | S | R
    #    2  | S | S | S
    #    3  | R | S | R     new activation: a ticked again
    #    4  | S | S | S
    assert h.tick() == "R S R"
    assert h.tick() == "S S S"
    assert h.ticked == ["p", "b"]
    assert h.tick() == "R S R"
    assert h.ticked == ["p", "a", "b"]
    assert h.tick() == "S S S"
    assert h.ticked == ["p", "b"]


def test_parallel_starts_a_fresh_activation_after_failing():
    h = par(queue("a", "F S"), queue("b", "S"))
    #  tick | p | a | b
    #    1  | F | F | -     a decides: b never ticked
    #    2  | S | S | S     fresh: both ticked, earlier failure forgotten
    assert h.tick() == "F F -"
    assert h.ticked == ["p", "a"]
    assert h.halted == []
    assert h.tick() == "S S S"
    assert h.ticked == ["p", "a", "b"]
    assert h.tree.root.reason is None


def test_parallel_starts_a_fresh_activation_after_being_halted():
    h = par(queue("a", "S"), queue("b", "R"), queue("c", "R"))
    assert h.tick() == "R S R R"
    #  halt | - | - | - | -     halted: b, c, p
    assert h.halt() == "- - - -"
    assert h.halted == ["b", "c", "p"]
    assert h.tick() == "R S R R"
    assert h.ticked == ["p", "a", "b", "c"]


def test_parallel_halts_running_subtrees_deepest_first_when_it_decides():
    h = par(
        control("sequence", "s1", queue("a", "S"), queue("b", "R")),
        control("sequence", "s2", queue("c", "R")),
        queue("d", "R F"),
    )
    #  tick | p | s1 | a | b | s2 | c | d
    #    1  | R | R  | S | R | R  | R | R
    #    2  | F | -  | - | - | -  | - | F     halted: b, s1, c, s2
    assert h.tick() == "R R S R R R R"
    assert h.tick() == "F - - - - - F"
    assert h.halted == ["b", "s1", "c", "s2"]


def test_parallel_with_a_single_child_returns_its_status():
    h = par(queue("a", "R S F"))
    assert h.tick() == "R R"
    assert h.tick() == "S S"
    assert h.tick() == "F F"


# ---------------------------------------------------------------------------------
# Thresholds that cannot work are load errors
# ---------------------------------------------------------------------------------

THREE = (queue("a", "S"), queue("b", "S"), queue("c", "S"))


@pytest.mark.parametrize(
    "thresholds, field, value",
    [
        ({"success_threshold": 0}, "success_threshold", "0"),
        ({"success_threshold": 4}, "success_threshold", "4"),
        ({"success_threshold": -4}, "success_threshold", "-4"),
        ({"success_threshold": 1, "failure_threshold": 0}, "failure_threshold", "0"),
        ({"success_threshold": 1, "failure_threshold": 4}, "failure_threshold", "4"),
        ({"success_threshold": 1, "failure_threshold": -5}, "failure_threshold", "-5"),
    ],
)
def test_parallel_thresholds_out_of_range_are_load_errors_that_name_the_threshold(thresholds, field, value):
    errors = load_errors(f"root: {control('parallel', 'p', *THREE, **thresholds)}")
    assert len(errors) == 1
    message = errors[0].message
    assert field in message
    assert value in message
    assert "3" in message  # the number of children the range depends on
    assert "range" in message
    assert errors[0].path == "p"
    assert errors[0].line == 1


@pytest.mark.parametrize("m, f", [(2, 3), (3, 2), (-1, -1), (3, 3)])
def test_parallel_thresholds_that_some_run_could_meet_neither_of_are_load_errors(m, f):
    # M + F > N + 1: with M - 1 successes and N - M + 1 failures, neither is met.
    errors = load_errors(
        f"root: {control('parallel', 'p', *THREE, success_threshold=m, failure_threshold=f)}"
    )
    assert len(errors) == 1
    message = errors[0].message
    assert "success_threshold" in message and "failure_threshold" in message
    assert errors[0].path == "p"


@pytest.mark.parametrize("m, f", [(1, 1), (1, 3), (2, 2), (3, 1), (-1, 1), (1, -1), (-2, -2)])
def test_parallel_accepts_every_pair_of_thresholds_with_m_plus_f_at_most_n_plus_one(m, f):
    h = par(*THREE, success_threshold=m, failure_threshold=f)
    needed = m if m > 0 else 3 + 1 + m
    # the first M children succeed, which decides; the others are not ticked
    assert h.tick() == "S " + " ".join(["S"] * needed + ["-"] * (3 - needed))


def test_parallel_threshold_must_be_a_whole_number():
    errors = load_errors(f"root: {control('parallel', 'p', *THREE, success_threshold='two')}")
    assert "success_threshold" in errors[0].message


def test_parallel_default_thresholds_are_all_and_n_minus_m_plus_one():
    root = par(*THREE).tree.root
    assert (root.success_threshold, root.failure_threshold) == (3, 1)
    root = par(*THREE, success_threshold=1).tree.root
    assert (root.success_threshold, root.failure_threshold) == (1, 3)


def test_parallel_is_running_until_a_threshold_is_met_with_children_still_running():
    h = par(queue("a", "R"), queue("b", "R"))
    for _ in range(5):
        assert h.tick() == "R R R"
        assert h.ticked == ["p", "a", "b"]
    assert h.status is RUNNING
    assert {n.name for n in h.tree.running_leaves()} == {"a", "b"}
    assert h.tree.root.status not in (SUCCESS, FAILURE)


# ---------------------------------------------------------------------------------
# Differential test against BehaviorTree.CPP 4 (behaviortreepy): the same scripted
# children under both parallels; per tick the root status, the children ticked and
# the children halted, in order, must be the same.
# ---------------------------------------------------------------------------------

def _btcpp_run(scripts: list[str], m: int, f: int, ticks: int) -> list[tuple[str, list[str], list[str]]]:
    pytest.importorskip("behaviortreepy")
    names = [f"c{i}" for i in range(len(scripts))]
    bt = ScriptedBtcpp({name: script.split() for name, script in zip(names, scripts)})
    factory, ticked, halted, letter = bt.factory, bt.ticked, bt.halted, bt.letter
    leaves = "".join(f"<Q_{name}/>" for name in names)
    tree = factory.create_tree_from_text(
        '<root BTCPP_format="4"><BehaviorTree ID="Main">'
        f'<Parallel success_count="{m}" failure_count="{f}">{leaves}</Parallel>'
        "</BehaviorTree></root>"
    )
    rows = []
    for _ in range(ticks):
        ticked.clear()
        halted.clear()
        status = tree.tick_exactly_once()
        rows.append((letter[status], list(ticked), list(halted)))
    return rows


def _bt_ros_run(scripts: list[str], m: int, f: int, ticks: int) -> list[tuple[str, list[str], list[str]]]:
    h = par(*(queue(f"c{i}", script) for i, script in enumerate(scripts)),
            success_threshold=m, failure_threshold=f)
    rows = []
    for _ in range(ticks):
        row = h.tick()
        rows.append((row[0], [name for name in h.ticked if name != "p"], list(h.halted)))
    return rows


def _parallel_cases(count: int) -> list[tuple[list[str], int, int]]:
    import random

    rng = random.Random(20261214)
    cases = []
    while len(cases) < count:
        n = rng.randint(1, 4)
        m = rng.randint(1, n)
        f = rng.randint(1, n - m + 1)  # the load-time rule M + F <= N + 1
        m = m - n - 1 if rng.random() < 0.2 else m  # negative: counted from the end
        f = f - n - 1 if rng.random() < 0.2 else f
        scripts = [" ".join(rng.choice("SFRRR") for _ in range(rng.randint(1, 4))) for _ in range(n)]
        cases.append((scripts, m, f))
    return cases


@pytest.mark.parametrize("scripts, m, f", _parallel_cases(150))
def test_semantics_parallel_matches_behaviortree_cpp_tick_by_tick(scripts, m, f):
    assert _bt_ros_run(scripts, m, f, 6) == _btcpp_run(scripts, m, f, 6)

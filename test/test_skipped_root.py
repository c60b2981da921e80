"""A tree whose root is skipped (BT.CPP's _skipIf/_while on the root): every driver says
SKIPPED instead of treating it as an error, RUNNING or SUCCESS."""
from __future__ import annotations

import textwrap

from bt_ros.cli import EXIT_SKIPPED, main
from bt_ros.loader import load_string
from bt_ros.status import RUNNING, SKIPPED

SKIPPED_ROOT = """
blackboard: {done: true}
root:
  pre_post:
    skip_if: "done"
    child: {log: "never"}
"""

SKIPPED_STATE = """
blackboard: {idle: true, n: 0}
root:
  state_machine:
    initial: rest
    states:
      rest:
        pre_post: {skip_if: "idle", child: {set: {values: {n: "n + 1"}}}}
      done: {always_success: {}}
    transitions:
      - {from: rest, to: done, when: {check: "not idle"}}
"""


def test_bt_ros_tick_exits_with_the_skipped_code(tmp_path, capsys):
    path = tmp_path / "skip.yaml"
    path.write_text(textwrap.dedent(SKIPPED_ROOT))
    assert main(["tick", str(path), "--ticks", "3"]) == EXIT_SKIPPED
    assert "tick 1: SKIPPED" in capsys.readouterr().out


def test_a_state_whose_body_is_skipped_keeps_the_machine_running_in_it():
    tree = load_string(textwrap.dedent(SKIPPED_STATE))
    tree.bind()
    assert tree.tick() is RUNNING
    assert tree.root.status is RUNNING and tree.root.current == "rest"
    assert tree.blackboard["n"] == 0
    tree.blackboard.set("idle", False)
    assert tree.tick().name == "SUCCESS"
    assert tree.root.current == "done"


def test_the_executor_reports_a_skipped_root_as_a_finished_run():
    from ros_helpers import RosHarness

    with RosHarness(SKIPPED_ROOT, tick_rate_hz=50.0) as h:
        h.spin_until(lambda: h.bt.state.runs >= 1, 5.0)
        assert h.bt.state.last_result == "SKIPPED"
        assert h.bt.state.error == ""
        assert h.tree.root.status is not SKIPPED  # returned, never kept

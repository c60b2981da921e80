"""Changing the tree of a running executor: the old tree's goals are cancelled at
the swap, a refused tree leaves the old one running, and reload re-reads the file."""
from __future__ import annotations

import textwrap

from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from bt_ros import RUNNING

from ros_helpers import GOAL_TREE, PatientServer, RosHarness


def test_a_valid_new_tree_file_cancels_the_old_goal_and_starts_at_a_tick_boundary(tmp_path):
    new = tmp_path / "new.yaml"
    new.write_text("root: {wait: {name: fresh, seconds: 100}}\n")
    with RosHarness(GOAL_TREE, tick_rate_hz=20.0) as h:
        server = PatientServer(h.peer)
        h.spin_until(lambda: server.goals and h.tree.by_path["old/work"].state.value == "running")
        old_tree = h.tree
        result = h.bt.set_parameters([Parameter("tree_file", value=str(new))])[0]
        assert result.successful, result.reason
        assert h.tree is old_tree  # swapped at the next tick, not inside the parameter callback
        h.spin_until(lambda: h.tree is not old_tree and h.tree.tick_count > 0)
        assert all(n.status is not RUNNING for n in old_tree.nodes)
        h.spin_until(lambda: server.cancels, timeout=3)
        assert server.cancels == [bytes(server.goals[0].goal_id.uuid)]
        assert h.tree.root.name == "fresh" and h.tree.root.status is RUNNING


def test_an_invalid_new_tree_file_is_refused_and_the_goal_keeps_running(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("root: {action: {ros_action: work, type: test_msgs/action/Fibonaci}}\n")
    with RosHarness(GOAL_TREE, tick_rate_hz=20.0) as h:
        server = PatientServer(h.peer)
        h.spin_until(lambda: server.goals)
        # The load runs in the background: set_parameters accepts, the refusal follows.
        result = h.bt.set_parameters([Parameter("tree_file", value=str(bad))])[0]
        assert result.successful, result.reason
        h.spin_until(lambda: h.bt.state.refused, timeout=5)
        assert "test_msgs/action/Fibonaci is not an action type of test_msgs (did you mean 'Fibonacci'?)" in h.bt.state.refused
        assert h.bt.state.refused.startswith(f"tree_file {str(bad)!r}")
        # tree_file is put back to the file still running, so ros2 param get tells the truth
        assert h.bt.get_parameter("tree_file").value == h.tree_path
        assert not h.bt.slot.loading  # putting it back did not start another load
        h.spin(0.3)
        assert server.cancels == []
        assert h.tree.root.status is RUNNING


def test_hardening_cheap_refusals_answer_in_the_set_parameters_reply(tmp_path):
    """Item 1: names that cannot be a tree file are refused at once, nothing is loaded."""
    import os
    fifo = tmp_path / "tree.fifo"
    os.mkfifo(fifo)
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (9 * 1024 * 1024))
    with RosHarness("root: {wait: {name: old, seconds: 100}}\n", tick_rate_hz=20.0) as h:
        h.spin_until(lambda: h.tree.tick_count > 0)
        cases = {"": "the name is empty", "bad\x01name.yaml": "control characters",
                 str(tmp_path / "nothere.yaml"): "file not found", str(fifo): "a FIFO, not a regular file",
                 "/dev/zero": "outside allowed_tree_dirs", str(tmp_path): "a directory, not a regular file",
                 str(big): "more than the"}
        for value, expected in cases.items():
            result = h.bt.set_parameters([Parameter("tree_file", value=value)])[0]
            assert not result.successful and expected in result.reason, (value, result.reason)
            assert h.bt.slot.loading is None
        assert h.tree.root.name == "old" and h.bt.get_parameter("tree_file").value == h.tree_path


def test_reload_rereads_the_same_file(tmp_path):
    with RosHarness("root: {wait: {name: before, seconds: 100}}\n", tick_rate_hz=20.0) as h:
        h.spin_until(lambda: h.tree.tick_count > 0)
        with open(h.tree_path, "w") as f:
            f.write(textwrap.dedent("""
                blackboard: {x: 1}
                root: {wait: {name: after, seconds: 100}}
            """))
        client = h.peer.create_client(Trigger, "/bt_executor/reload")
        h.spin_until(client.service_is_ready)
        future = client.call_async(Trigger.Request())
        h.spin_until(future.done)
        response = future.result()
        assert response.success, response.message
        assert response.message.startswith("loading ")  # answered at once; the load runs in the background
        h.spin_until(lambda: h.tree.root.name == "after" and h.tree.tick_count > 0)
        assert h.tree.blackboard.data == {"x": 1}


def test_timers_and_timeouts_end_on_time_even_at_a_low_tick_rate():
    from std_msgs.msg import String
    tree = """
        root:
          sequence:
            - wait: {name: pause, seconds: 0.3}
            - action: {name: say, topic: done, type: std_msgs/msg/String, msg: {data: "waited"}}
            - timeout: {seconds: 0.2, child: {wait: {name: too_long, seconds: 5}}}
    """
    import time
    with RosHarness(tree, tick_rate_hz=1.0) as h:
        heard: list = []
        assert h.tree.tick_count == 0
        h.peer.create_subscription(String, "done", lambda m: heard.append(time.monotonic()), 10)
        started = time.monotonic()
        h.spin_until(lambda: h.tree.root.status is not RUNNING and h.tree.tick_count > 0, timeout=5)
        elapsed = time.monotonic() - started
        # The first tick comes one period after loading (subscriptions get their first
        # messages meanwhile). Then, at 1 Hz, the periodic ticks alone would end the wait
        # at 2 s and the timeout at 3 s; the deadlines ask for ticks at 1.3 s and 1.5 s.
        assert heard and heard[0] - started < 1.6, heard[0] - started if heard else None
        assert elapsed < 2.0, elapsed
        assert h.tree.failure() == ("sequence/timeout_2", "timed out after 0.2 s")

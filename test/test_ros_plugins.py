"""Plugin leaves that talk to ROS: ActionLeaf and ServiceLeaf subclasses from a real
(tiny) distribution found through the ``bt_ros.leaves`` entry point, run by a real
BtExecutor against real servers (the Fibonacci servers of test_ros_leaves).

The executor loads trees with the process-wide default registry, built once; each
test starts a fresh one, so it sees the plugin distribution on sys.path.
"""
from __future__ import annotations

import os
import re
import sys
import time

import pytest
from std_srvs.srv import SetBool
from test_ros_leaves import FibServer, fib, halt_before_acceptance_expecting_one_cancel, halt_mid_goal_expecting_one_cancel

import bt_ros.registry
from bt_ros import TreeLoadError, load_string
from bt_ros.status import FAILURE, SUCCESS

from conftest import REPO
from engine_helpers import install_distribution
from ros_helpers import RosHarness

PLUGIN = '''
from bt_ros import Field
from bt_ros.fields import NUMBER
from bt_ros.ros.plugin_leaves import ActionLeaf, ServiceLeaf
from bt_ros.status import FAILURE, SUCCESS


class Fib(ActionLeaf):
    """Fibonacci numbers from the fib server."""
    KIND = "fib"
    ACTION_TYPE = "test_msgs/action/Fibonacci"
    ACTION_NAME = "fib"
    WAIT_TIMEOUT = 3.0
    FIELDS = ActionLeaf.FIELDS + (
        Field("order", NUMBER, "How many numbers.", required=True, minimum=1),
        Field("stop_at", NUMBER, "Succeed (and cancel) once feedback reports this goal index."),
    )
    WRITES = frozenset({"fib_last", "fib_progress"})
    failures = []

    def make_goal(self, blackboard):
        return self.action_type.Goal(order=int(self.fields["order"]))

    def on_feedback(self, feedback):
        self.blackboard.set("fib_progress", feedback.sequence[0])
        if self.fields.get("stop_at") is not None and feedback.sequence[1] >= self.fields["stop_at"]:
            return SUCCESS
        return None

    def on_result(self, result):
        if len(result.sequence) != self.fields["order"]:
            return self.fail(f"got {len(result.sequence)} numbers")
        self.blackboard.set("fib_last", result.sequence[-1])
        return SUCCESS

    def on_failure(self, reason):
        type(self).failures.append(reason)


class Switch(ServiceLeaf):
    """Turns something on or off through std_srvs/srv/SetBool."""
    KIND = "power_switch"
    SERVICE_TYPE = "std_srvs/srv/SetBool"
    SERVICE_NAME = "switch"
    WAIT_TIMEOUT = 3.0
    FIELDS = ServiceLeaf.FIELDS + (Field("on", NUMBER, "1 for on, 0 for off.", required=True),)

    def make_request(self, blackboard):
        return self.srv_type.Request(data=bool(self.fields["on"]))

    def on_response(self, response):
        return SUCCESS if response.success else self.fail(f"switch refused: {response.message}")


class Unknown(ActionLeaf):
    KIND = "unknown_action"
    ACTION_TYPE = "test_msgs/action/Fibonaci"
    ACTION_NAME = "x"

    def make_goal(self, blackboard):
        return None
'''

#: The README's example plugin, word for word (read from README.md, so the two cannot drift).
with open(os.path.join(REPO, "README.md"), encoding="utf-8") as _readme:
    README_EXAMPLE = next(block for block in re.findall(r"```python\n(.*?)```", _readme.read(), re.S)
                          if "class Fibonacci(ActionLeaf)" in block)


@pytest.fixture()
def plugin(tmp_path, monkeypatch):
    install_distribution(tmp_path, "my-ros-leaves", {"my_ros_leaves": PLUGIN, "readme_example": README_EXAMPLE}, {
        "fib": "my_ros_leaves:Fib", "power_switch": "my_ros_leaves:Switch",
        "unknown_action": "my_ros_leaves:Unknown", "fibonacci": "readme_example:Fibonacci"})
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(bt_ros.registry, "_default", None)  # rebuilt with this distribution
    yield sys.modules.setdefault("my_ros_leaves", __import__("my_ros_leaves"))
    sys.modules.pop("my_ros_leaves", None)
    sys.modules.pop("readme_example", None)


def _finished(h: RosHarness, timeout: float = 5.0):
    h.spin_until(lambda: h.bt.state.runs >= 1, timeout)
    return h.tree.root.status


def test_plugins_action_leaf_succeeds_with_its_goal_feedback_and_result_hooks(plugin):
    with FibServer(run_time=0.3) as server, RosHarness("root: {fib: {name: f, order: 6}}", tick_rate_hz=20.0) as h:
        assert _finished(h) is SUCCESS
        assert server.goal_requests[0][1] == 6
        assert h.tree.blackboard["fib_last"] == fib(6)[-1]
        assert h.tree.blackboard["fib_progress"] == 6  # feedback is [order, goal index]
        assert server.cancels == [] and plugin.Fib.failures == []


def test_plugins_action_leaf_fails_through_on_failure_when_the_goal_is_aborted(plugin):
    plugin.Fib.failures.clear()
    with FibServer(outcome="abort", run_time=0.05), RosHarness("root: {fib: {name: f, order: 3}}", tick_rate_hz=20.0) as h:
        assert _finished(h) is FAILURE
        assert h.tree.failure()[1] == "goal aborted by fib"
        assert plugin.Fib.failures == ["goal aborted by fib"]


def test_plugins_action_leaf_without_a_server_fails_after_its_wait_timeout(plugin):
    plugin.Fib.failures.clear()
    tree = "root: {fib: {name: f, order: 3, ros_action: nobody, wait_timeout: 0.3}}"
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        assert _finished(h) is FAILURE
        assert plugin.Fib.failures == ["action server /nobody not available after 0.3 s"]


def test_plugins_halting_an_action_leaf_mid_goal_sends_the_server_one_cancel(plugin):
    with FibServer(outcome="hold") as server, RosHarness("root: {fib: {name: f, order: 4}}", tick_rate_hz=20.0) as h:
        halt_mid_goal_expecting_one_cancel(h, server, h.tree.by_path["f"])


def test_plugins_halting_an_action_leaf_before_acceptance_cancels_the_goal_once_it_is_accepted(plugin):
    with FibServer(goal_delay=0.5, outcome="hold") as server, \
            RosHarness("root: {fib: {name: f, order: 4, ack_timeout: 5}}", tick_rate_hz=20.0) as h:
        halt_before_acceptance_expecting_one_cancel(h, server, h.tree.by_path["f"])


def test_plugins_on_feedback_returning_success_ends_the_leaf_and_cancels_the_goal(plugin):
    with FibServer(outcome="hold") as server, \
            RosHarness("root: {fib: {name: f, order: 4, stop_at: 0}}", tick_rate_hz=20.0) as h:
        assert _finished(h) is SUCCESS
        h.spin_until(lambda: server.endings, 3.0)
        assert len(server.cancels) == 1 and [how for _, how in server.endings] == ["canceled"]
        assert "fib_last" not in h.tree.blackboard


def test_plugins_service_leaf_judges_the_response_with_on_response(plugin):
    answers = []

    def serve(request, response):
        answers.append(request.data)
        response.success = request.data
        response.message = "it is stuck"
        return response

    tree = """
root:
  sequence:
    name: main
    children:
      - power_switch: {name: on, on: 1}
      - power_switch: {name: off, on: 0, timeout: 2}
"""
    with RosHarness(tree, tick_rate_hz=20.0, autostart=False) as h:
        h.peer.create_service(SetBool, "switch", serve)
        h.start()
        assert _finished(h) is FAILURE
        assert answers == [True, False]
        assert h.tree.failure() == ("main/off", "switch refused: it is stuck")


def test_plugins_service_leaf_fails_through_on_failure_without_a_server(plugin):
    tree = "root: {power_switch: {name: s, on: 1, service: nobody, wait_timeout: 0.2}}"
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        started = time.monotonic()
        assert _finished(h) is FAILURE
        assert time.monotonic() - started < 3.0
        assert h.tree.failure()[1] == "service /nobody not available after 0.2 s"


def test_plugins_ros_leaf_fields_and_interface_are_checked_at_load_time(plugin):
    with pytest.raises(TreeLoadError) as info:
        load_string("root: {sequence: [{fib: {order: 0}}, {fib: {order: 1, ros_action: '9lives'}}, {unknown_action: }]}")
    messages = [d.message for d in info.value.errors]
    assert any("'order': must be at least 1" in m for m in messages), messages
    assert any("'9lives'" in m and "not a valid ROS name" in m for m in messages), messages
    assert any("Unknown.ACTION_TYPE" in m and "Fibonacci" in m for m in messages), messages
    tree = load_string("root: {power_switch: {on: 1}}")
    assert tree.root.service == "switch" and tree.root.timeout == 30.0


def test_plugins_the_readme_example_runs_against_a_real_server(plugin):
    with FibServer("fibonacci", run_time=0.2), \
            RosHarness("root: {fibonacci: {name: f, order: 10, timeout: 30}}", tick_rate_hz=20.0) as h:
        assert _finished(h) is SUCCESS
        assert h.tree.blackboard["last_number"] == fib(10)[-1]
        assert h.tree.blackboard["progress"] == 2  # the test server's feedback is [order, index]

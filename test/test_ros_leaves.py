"""The ROS leaves against real rclpy: publishers, service servers and action servers.

Every server here is real. Servers that must block (a service callback that never
answers, a goal_callback that accepts late, goals that run until told) live in a
node of their own rclpy Context, spun by a MultiThreadedExecutor on a thread these
tests control (ServerThread), so they never block the harness' executor; the
crashing server is a subprocess that is killed with SIGKILL. Every wait is bounded
(spin_until with a timeout, Event.wait with a timeout), and every server stops by
itself.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from typing import Any

import pytest
import rclpy
from action_msgs.srv import CancelGoal
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import NavSatFix, Range
from std_msgs.msg import Bool, Int32, String
from std_srvs.srv import SetBool, Trigger
from test_msgs.action import Fibonacci

from bt_ros.ros.leaves import GoalPhase
from bt_ros.status import FAILURE, IDLE, RUNNING, SUCCESS

from ros_helpers import RosHarness

# ---------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------

def finished(h: RosHarness, timeout: float = 5.0, runs: int = 1):
    """Spin until the tree has finished ``runs`` runs; returns the root status."""
    h.spin_until(lambda: h.bt.state.runs >= runs, timeout)
    return h.tree.root.status




def leaf(h: RosHarness, path: str):
    return h.tree.by_path[path]


def reason(h: RosHarness) -> str:
    failure = h.tree.failure()
    assert failure is not None, "the tree did not fail"
    return failure[1]


def fib(order: int) -> list[int]:
    seq = [0, 1]
    while len(seq) < order:
        seq.append(seq[-1] + seq[-2])
    return seq[:order]


class ServerThread:
    """A node in its own rclpy Context, spun on a thread by a MultiThreadedExecutor,
    so its callbacks may block (boundedly) without blocking the harness."""

    def __init__(self, name: str) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.context)
        self.executor.add_node(self.node)
        self.group = ReentrantCallbackGroup()
        self.stop = threading.Event()
        self.errors: list[BaseException] = []
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def start(self) -> ServerThread:
        self._thread.start()
        return self

    def _spin(self) -> None:
        while not self.stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception as exc:  # noqa: BLE001 - e.g. answering on a destroyed service
                self.errors.append(exc)

    def close(self) -> None:
        self.stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=2.0)
        self.before_destroy()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def before_destroy(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SlowService(ServerThread):
    """A Trigger/SetBool server whose callback answers only when ``answer`` is set
    (or the server stops), recording what it received and when it answered."""

    def __init__(self, name: str, srv_type=Trigger, message: str = "late") -> None:
        super().__init__("slow_server")
        self.requests: list = []
        self.answered: list[float] = []
        self.answer = threading.Event()
        self.message = message
        self.service = self.node.create_service(srv_type, name, self._callback, callback_group=self.group)
        self.start()

    def _callback(self, request, response):
        self.requests.append((time.monotonic(), request))
        self.answer.wait(timeout=5.0) or self.stop.wait(timeout=0.0)
        response.success = True
        response.message = self.message
        self.answered.append(time.monotonic())
        return response


class FibServer(ServerThread):
    """A test_msgs/action/Fibonacci server.

    goal_delay: seconds goal_callback waits before answering; accept: accept or reject;
    outcome: 'succeed' or 'abort' after run_time seconds, or 'hold' (run until
    release[i] is set, cancelled, or 10 s); honour_cancel: accept cancel requests.
    Feedback every feedback_period s is [order, index] (which goal sent it); the
    result is the first ``order`` Fibonacci numbers.
    """

    def __init__(self, name: str = "fib", *, goal_delay: float = 0.0, accept: bool = True,
                 outcome: str = "succeed", run_time: float = 0.2, honour_cancel: bool = True,
                 feedback_period: float = 0.03) -> None:
        super().__init__("fib_server")
        self.goal_delay, self.accept, self.outcome = goal_delay, accept, outcome
        self.run_time, self.honour_cancel, self.feedback_period = run_time, honour_cancel, feedback_period
        self.goal_requests: list[tuple[float, int]] = []
        self.goals: list[bytes] = []
        self.cancels: list[tuple[float, bytes]] = []
        self.endings: list[tuple[bytes, str]] = []
        self.release = [threading.Event() for _ in range(8)]
        self.server = ActionServer(self.node, Fibonacci, name, execute_callback=self._execute,
                                   goal_callback=self._goal, cancel_callback=self._cancel,
                                   callback_group=self.group)
        self.start()

    def _goal(self, goal_request) -> GoalResponse:
        self.goal_requests.append((time.monotonic(), goal_request.order))
        if self.goal_delay:
            self.stop.wait(self.goal_delay)
        return GoalResponse.ACCEPT if self.accept else GoalResponse.REJECT

    def _cancel(self, goal_handle) -> CancelResponse:
        self.cancels.append((time.monotonic(), bytes(goal_handle.goal_id.uuid)))
        return CancelResponse.ACCEPT if self.honour_cancel else CancelResponse.REJECT

    def _execute(self, goal_handle):
        goal_id = bytes(goal_handle.goal_id.uuid)
        index = len(self.goals)
        self.goals.append(goal_id)
        order = goal_handle.request.order
        release = self.release[index]
        limit = 10.0 if self.outcome == "hold" else self.run_time
        deadline = time.monotonic() + limit
        while True:
            if self.stop.is_set():
                goal_handle.abort()
                self.endings.append((goal_id, "stopped"))
                return Fibonacci.Result()
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
                self.endings.append((goal_id, "canceled"))
                return Fibonacci.Result()
            if release.is_set() or time.monotonic() >= deadline:
                break
            goal_handle.publish_feedback(Fibonacci.Feedback(sequence=[order, index]))
            self.stop.wait(self.feedback_period)
        if self.outcome == "abort":
            goal_handle.abort()
            self.endings.append((goal_id, "aborted"))
        else:
            goal_handle.succeed()
            self.endings.append((goal_id, "succeeded"))
        return Fibonacci.Result(sequence=fib(order))

    def destroy_server(self) -> None:
        """The server goes away (its node stays)."""
        if self.server is not None:
            server, self.server = self.server, None
            server.destroy()

    def before_destroy(self) -> None:
        self.destroy_server()


def fib_tree(extra: str = "", goal: str = "{order: 5}", blackboard: str = "{}") -> str:
    return f"""
blackboard: {blackboard}
root:
  action:
    name: fib
    ros_action: fib
    type: test_msgs/action/Fibonacci
    goal: {goal}
    wait_timeout: 3
{extra}
"""


# ---------------------------------------------------------------------------------
# action with topic: publish
# ---------------------------------------------------------------------------------

def test_topic_action_publishes_its_message_with_typed_blackboard_values_and_succeeds_on_the_same_tick():
    tree = """
blackboard: {frame: base_link, kind: 1, dist: 2.5, who: world}
root:
  sequence:
    name: main
    children:
      - action:
          name: range
          topic: range
          type: sensor_msgs/msg/Range
          msg: {header: {frame_id: "${frame}"}, radiation_type: "${kind}", range: "${dist}"}
      - action:
          name: hello
          topic: chatter
          type: std_msgs/msg/String
          msg: {data: "hello ${who}"}
"""
    with RosHarness(tree, tick_rate_hz=10.0, autostart=False) as h:
        ranges: list = []
        texts: list = []
        h.peer.create_subscription(Range, "range", ranges.append, 10)
        h.peer.create_subscription(String, "chatter", texts.append, 10)
        h.spin_until(lambda: h.bt.count_subscribers("/range") >= 1 and h.bt.count_subscribers("/chatter") >= 1)
        h.start()
        assert finished(h) is SUCCESS
        assert h.tree.tick_count == 1  # both published and succeeded on the first tick
        h.spin_until(lambda: ranges and texts, 3.0)
        msg = ranges[0]
        assert msg.header.frame_id == "base_link"
        assert msg.radiation_type == 1 and isinstance(msg.radiation_type, int)  # ${kind} stays an int
        assert msg.range == pytest.approx(2.5)
        assert texts[0].data == "hello world"


def test_topic_action_with_latched_qos_reaches_a_subscriber_that_joins_later():
    tree = """
root: {action: {name: mode, topic: mode, type: std_msgs/msg/String, msg: {data: docked}, qos: latched}}
"""
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        assert finished(h) is SUCCESS
        h.spin(0.1)
        got: list = []
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        h.peer.create_subscription(String, "mode", got.append, latched)
        h.spin_until(lambda: got, 3.0)
        assert [m.data for m in got] == ["docked"]


# ---------------------------------------------------------------------------------
# action with service
# ---------------------------------------------------------------------------------

def _trigger_server(h: RosHarness, name: str, success: bool, message: str, calls: list | None = None):
    def callback(request, response):
        if calls is not None:
            calls.append(request)
        response.success, response.message = success, message
        return response

    return h.peer.create_service(Trigger, name, callback)


def test_service_action_succeeds_when_response_success_is_true():
    with RosHarness("root: {action: {name: dock, service: dock, type: std_srvs/srv/Trigger, wait_timeout: 3}}",
                    tick_rate_hz=20.0) as h:
        calls: list = []
        _trigger_server(h, "dock", True, "docked", calls)
        assert finished(h) is SUCCESS
        assert len(calls) == 1


def test_service_action_fails_with_the_response_message_when_success_is_false():
    with RosHarness("root: {action: {name: dock, service: dock, type: std_srvs/srv/Trigger, wait_timeout: 3}}",
                    tick_rate_hz=20.0) as h:
        _trigger_server(h, "dock", False, "battery too low to dock")
        assert finished(h) is FAILURE
        why = reason(h)
        assert "response.success is false" in why and "battery too low to dock" in why


def test_service_action_success_expression_over_response_decides_and_store_writes_the_blackboard():
    tree = """
root:
  sequence:
    name: main
    children:
      - action:
          name: dock
          service: dock
          type: std_srvs/srv/Trigger
          success: "response.message == 'already docked'"
          store: {dock_text: "response.message", dock_ok: "response.success"}
          wait_timeout: 3
      - action:
          name: strict
          service: dock
          type: std_srvs/srv/Trigger
          success: "response.message == 'docked'"
"""
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        _trigger_server(h, "dock", False, "already docked")
        assert finished(h) is FAILURE  # the first succeeded in spite of success: false
        assert h.status("main/dock") is SUCCESS and h.status("main/strict") is FAILURE
        assert h.tree.failure()[0] == "main/strict"
        assert reason(h) == 'dock: "response.message == \'docked\'" is false (already docked)'
        assert h.tree.blackboard["dock_text"] == "already docked"
        assert h.tree.blackboard["dock_ok"] is False


def test_service_action_request_fields_take_blackboard_values():
    tree = """
blackboard: {enable: true}
root: {action: {name: motors, service: motors, type: std_srvs/srv/SetBool, request: {data: "${enable}"}, wait_timeout: 3}}
"""
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        seen: list = []

        def callback(request, response):
            seen.append(request.data)
            response.success, response.message = request.data, "ok"
            return response

        h.peer.create_service(SetBool, "motors", callback)
        assert finished(h) is SUCCESS
        assert seen == [True]


def test_service_action_with_no_server_fails_after_wait_timeout_naming_the_service():
    with RosHarness("root: {action: {name: dock, service: nothing_here, type: std_srvs/srv/Trigger, wait_timeout: 0.3}}",
                    tick_rate_hz=20.0) as h:
        t0 = h.bt.now_s()
        assert finished(h) is FAILURE
        assert h.bt.now_s() - t0 >= 0.3
        why = reason(h)
        assert "/nothing_here" in why and "not available" in why


def test_service_action_fails_when_the_server_does_not_answer_within_timeout_and_ignores_the_late_answer():
    tree = """
root:
  action:
    name: slow
    service: slow
    type: std_srvs/srv/Trigger
    timeout: 0.4
    wait_timeout: 3
    store: {text: "response.message"}
"""
    with SlowService("slow") as server, RosHarness(tree, tick_rate_hz=20.0) as h:
        node = leaf(h, "slow")
        h.spin_until(lambda: server.requests, 5.0)
        sent = time.monotonic()
        assert finished(h) is FAILURE
        assert 0.3 <= time.monotonic() - sent < 1.5
        why = reason(h)
        assert "no response from /slow within 0.4 s" in why
        assert node.client._pending_requests == {}  # withdrawn
        server.answer.set()
        h.spin_until(lambda: server.answered, 3.0)
        h.spin(0.3)
        assert node.status is FAILURE and "text" not in h.tree.blackboard


CRASHING_SERVER = r"""
import sys, time
import rclpy
from std_srvs.srv import Trigger

rclpy.init()
node = rclpy.create_node("fragile_server")

def callback(request, response):
    print("GOT", flush=True)
    time.sleep(20)  # killed long before
    return response

node.create_service(Trigger, "fragile", callback)
print("READY", flush=True)
end = time.monotonic() + 30  # stops by itself if the test forgets it
while rclpy.ok() and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


def test_service_action_fails_and_does_not_hang_when_the_server_process_is_killed_mid_call():
    proc = subprocess.Popen([sys.executable, "-c", CRASHING_SERVER], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, env=os.environ.copy(), text=True, cwd="/tmp")
    lines: list[str] = []
    reader = threading.Thread(target=lambda: [lines.append(line.strip()) for line in proc.stdout], daemon=True)
    reader.start()
    try:
        tree = "root: {action: {name: call, service: fragile, type: std_srvs/srv/Trigger, timeout: 1.0, wait_timeout: 15}}"
        with RosHarness(tree, tick_rate_hz=20.0) as h:
            h.spin_until(lambda: "GOT" in lines, 20.0)
            proc.kill()
            killed = time.monotonic()
            assert finished(h, timeout=5.0) is FAILURE
            assert time.monotonic() - killed < 2.0
            why = reason(h)
            assert "no response from /fragile" in why or "is gone from the ROS graph" in why
    finally:
        proc.kill()
        proc.wait(timeout=5)
        reader.join(timeout=2)


def test_service_action_fails_with_went_away_when_the_server_withdraws_its_service_mid_call():
    tree = "root: {action: {name: call, service: leaving, type: std_srvs/srv/Trigger, timeout: 8, wait_timeout: 3}}"
    with SlowService("leaving") as server, RosHarness(tree, tick_rate_hz=20.0) as h:
        h.spin_until(lambda: server.requests, 5.0)
        server.node.destroy_service(server.service)
        gone = time.monotonic()
        assert finished(h, timeout=5.0) is FAILURE
        assert time.monotonic() - gone < 3.0
        assert "service /leaving is gone from the ROS graph while a request was in flight" in reason(h)


def test_halting_a_service_action_withdraws_the_request_and_the_late_response_changes_nothing():
    tree = """
root:
  action:
    name: call
    service: slow
    type: std_srvs/srv/Trigger
    timeout: 5
    wait_timeout: 3
    store: {text: "response.message"}
"""
    with SlowService("slow") as server, RosHarness(tree, tick_rate_hz=20.0) as h:
        node = leaf(h, "call")
        h.spin_until(lambda: server.requests and node.status is RUNNING, 5.0)
        h.bt.halt("test")
        assert node.status is IDLE
        assert node.client._pending_requests == {}
        server.answer.set()
        h.spin_until(lambda: server.answered, 3.0)
        h.spin(0.3)
        assert node.status is IDLE
        assert node.future is None
        assert "text" not in h.tree.blackboard
        assert h.bt.state.runs == 0


# ---------------------------------------------------------------------------------
# action with ros_action
# ---------------------------------------------------------------------------------

def test_ros_action_runs_with_goal_from_blackboard_stores_feedback_and_result_and_succeeds():
    extra = """    success: "len(result.sequence) == n"
    store: {last: "result.sequence[-1]", count: "len(result.sequence)"}
    feedback: {progress: "feedback.sequence[0]"}"""
    with FibServer(run_time=0.4) as server, \
            RosHarness(fib_tree(extra, goal='{order: "${n}"}', blackboard="{n: 7}"), tick_rate_hz=20.0) as h:
        node = leaf(h, "fib")
        h.spin_until(lambda: node.state is GoalPhase.RUNNING, 5.0)
        assert server.goal_requests[0][1] == 7
        h.spin_until(lambda: h.tree.blackboard.get("progress") == 7, 3.0)
        assert node.status is RUNNING and h.bt.state.runs == 0
        assert finished(h, timeout=3.0) is SUCCESS
        assert h.tree.blackboard["last"] == 8 and h.tree.blackboard["count"] == 7
        assert server.cancels == []


def test_ros_action_success_expression_false_is_failure():
    with FibServer(run_time=0.05) as server, \
            RosHarness(fib_tree('    success: "len(result.sequence) > 10"'), tick_rate_hz=20.0) as h:
        assert finished(h, timeout=5.0) is FAILURE
        assert "'len(result.sequence) > 10' is false" in reason(h)
        assert server.endings[0][1] == "succeeded"


def test_ros_action_rejected_goal_is_failure_rejected():
    with FibServer(accept=False) as server, RosHarness(fib_tree(), tick_rate_hz=20.0) as h:
        assert finished(h, timeout=5.0) is FAILURE
        assert "rejected" in reason(h)
        assert len(server.goal_requests) == 1 and server.goals == []


def test_ros_action_aborted_goal_is_failure_aborted():
    with FibServer(outcome="abort", run_time=0.05) as server, RosHarness(fib_tree(), tick_rate_hz=20.0) as h:
        assert finished(h, timeout=5.0) is FAILURE
        assert "aborted" in reason(h)
        assert server.cancels == []


def test_ros_action_goal_canceled_by_someone_else_is_failure():
    with FibServer(outcome="hold") as server, RosHarness(fib_tree(), tick_rate_hz=20.0) as h:
        node = leaf(h, "fib")
        h.spin_until(lambda: node.state is GoalPhase.RUNNING and server.goals, 5.0)
        client = h.peer.create_client(CancelGoal, "/fib/_action/cancel_goal")
        h.spin_until(client.service_is_ready, 3.0)
        client.call_async(CancelGoal.Request())  # zero id and stamp: cancel every goal
        assert finished(h, timeout=5.0) is FAILURE
        assert "canceled by fib (not by this tree)" in reason(h)
        assert len(server.cancels) == 1  # the other node's; the leaf sent none
        assert not node.cancelled


def test_ros_action_ack_timeout_fails_and_the_late_accepted_goal_is_cancelled():
    extra = "    ack_timeout: 0.2"
    with FibServer(goal_delay=0.7, outcome="hold") as server, RosHarness(fib_tree(extra), tick_rate_hz=20.0) as h:
        h.spin_until(lambda: server.goal_requests, 5.0)
        asked = time.monotonic()
        assert finished(h, timeout=3.0) is FAILURE
        assert time.monotonic() - asked < 0.6  # failed before the server accepted
        assert "not acknowledged within 0.2 s" in reason(h)
        assert server.cancels == []
        h.spin_until(lambda: server.cancels, 3.0)
        assert server.cancels[0][0] >= server.goal_requests[0][0] + 0.7
        h.spin_until(lambda: server.endings, 3.0)
        h.spin(0.2)
        assert [how for _, how in server.endings] == ["canceled"]
        assert len(server.cancels) == 1


def test_ros_action_result_timeout_fails_and_cancels_the_goal():
    with FibServer(outcome="hold") as server, RosHarness(fib_tree("    timeout: 0.3"), tick_rate_hz=20.0) as h:
        assert finished(h, timeout=5.0) is FAILURE
        assert "no result from fib within 0.3 s (goal cancelled)" in reason(h)
        h.spin_until(lambda: server.endings, 3.0)
        h.spin(0.2)
        assert len(server.cancels) == 1 and server.cancels[0][1] == server.goals[0]
        assert [how for _, how in server.endings] == ["canceled"]


def halt_mid_goal_expecting_one_cancel(h: RosHarness, server: FibServer, node: Any) -> None:
    """Halt ``node`` once its goal runs at ``server`` (outcome "hold"): the leaf is IDLE at
    once and the server sees exactly one cancel, of that goal, which ends it canceled.
    Shared by the tree-file action and the plugin ActionLeaf (one goal machinery)."""
    h.spin_until(lambda: node.state is GoalPhase.RUNNING and server.goals, 5.0)
    h.bt.halt("test")
    assert node.status is IDLE
    h.spin_until(lambda: server.endings, 3.0)
    h.spin(0.3)
    assert len(server.cancels) == 1 and server.cancels[0][1] == server.goals[0]
    assert [how for _, how in server.endings] == ["canceled"]


def halt_before_acceptance_expecting_one_cancel(h: RosHarness, server: FibServer, node: Any,
                                                goal_delay: float = 0.5) -> None:
    """Halt ``node`` while ``server`` (goal_delay, outcome "hold") has not yet accepted its
    goal: the cancel follows the late acceptance within a few ms, exactly once, and the goal
    ends canceled (no orphan)."""
    h.spin_until(lambda: server.goal_requests and node.state is GoalPhase.SENT, 5.0)
    h.bt.halt("test")
    assert node.status is IDLE
    h.spin_until(lambda: server.cancels, 3.0)
    # as soon as it accepts: the cancel follows the acceptance within a few ms
    assert server.cancels[0][0] - server.goal_requests[0][0] < goal_delay + 0.3
    h.spin_until(lambda: server.endings, 3.0)
    h.spin(0.3)
    assert len(server.cancels) == 1
    assert [how for _, how in server.endings] == ["canceled"]  # no orphaned goal


def test_halting_a_running_goal_sends_exactly_one_cancel_request():
    with FibServer(outcome="hold") as server, RosHarness(fib_tree(), tick_rate_hz=20.0) as h:
        halt_mid_goal_expecting_one_cancel(h, server, leaf(h, "fib"))
        h.tree.halt()  # halting again does nothing
        h.spin(0.1)
        assert len(server.cancels) == 1


def test_halting_before_the_goal_is_acknowledged_cancels_it_once_as_soon_as_it_is_accepted():
    with FibServer(goal_delay=0.5, outcome="hold") as server, \
            RosHarness(fib_tree("    ack_timeout: 5"), tick_rate_hz=20.0) as h:
        halt_before_acceptance_expecting_one_cancel(h, server, leaf(h, "fib"))


def test_a_reactivated_goal_ignores_the_late_result_and_feedback_of_the_halted_one():
    extra = """    store: {count: "len(result.sequence)"}
    feedback: {from_goal: "feedback.sequence[0]"}"""
    with FibServer(outcome="hold", honour_cancel=False) as server, \
            RosHarness(fib_tree(extra, goal='{order: "${n}"}', blackboard="{n: 3}"), tick_rate_hz=20.0) as h:
        node = leaf(h, "fib")
        h.spin_until(lambda: node.state is GoalPhase.RUNNING and len(server.goals) == 1, 5.0)
        h.tree.blackboard.set("n", 6)
        h.tree.halt()  # the executor keeps ticking: the root starts again with a new goal
        h.spin_until(lambda: node.state is GoalPhase.RUNNING and len(server.goals) == 2, 5.0)
        assert len(server.cancels) == 1  # the server refused it: goal 0 runs on
        h.tree.blackboard.set("from_goal", None)
        seen = set()
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            h.spin(0.02)
            seen.add(h.tree.blackboard.get("from_goal"))
        server.release[0].set()  # the old goal succeeds now, with 3 numbers
        h.spin_until(lambda: len(server.endings) == 1, 3.0)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            h.spin(0.02)
            seen.add(h.tree.blackboard.get("from_goal"))
        assert node.status is RUNNING and "count" not in h.tree.blackboard
        assert seen <= {None, 6} and 6 in seen
        server.release[1].set()
        assert finished(h, timeout=3.0) is SUCCESS
        assert h.tree.blackboard["count"] == 6


# ---------------------------------------------------------------------------------
# condition
# ---------------------------------------------------------------------------------

def test_condition_fails_before_the_first_message_saying_no_message_yet():
    # The executor holds the first tick for a condition's topic (state=True) up to
    # startup_timeout; past it the tree starts and the condition says why it fails.
    with RosHarness("root: {condition: {name: ok, topic: ok, type: std_msgs/msg/Bool, expr: msg.data}}",
                    tick_rate_hz=20.0, startup_timeout=0.3) as h:
        assert finished(h) is FAILURE
        assert reason(h) == "no message on /ok yet"


def test_startup_race_a_condition_topic_holds_the_first_tick_until_its_first_message():
    """Issue 8 item 4 (leaf side): conditions subscribe with state=True."""
    with RosHarness("root: {condition: {name: ok, topic: ok, type: std_msgs/msg/Bool, expr: msg.data}}",
                    tick_rate_hz=20.0, startup_timeout=10.0) as h:
        assert [k for k in h.bt.binding._state_keys if k[1] == "ok"]
        h.spin(0.5)
        assert h.bt.state.stats.count == 0 and h.tree.root.status is IDLE
        pub = h.peer.create_publisher(Bool, "ok", 10)
        _publish_until(h, pub, Bool(data=True), _cache(h, "ok"))
        assert finished(h) is SUCCESS


def _publish_until(h: RosHarness, pub, msg, cache, timeout: float = 3.0) -> None:
    """Publish ``msg`` until the executor's cache holds a message at least as new."""
    before = cache.count
    end = time.monotonic() + timeout
    while cache.count == before:
        assert time.monotonic() < end, "the executor did not receive the message"
        pub.publish(msg)
        wait = time.monotonic() + 0.1
        while cache.count == before and time.monotonic() < wait:
            h.executor.spin_once(timeout_sec=0.005)


def _cache(h: RosHarness, topic: str):
    caches = [e for k, e in h.bt.binding._entities.items() if k[0] == "sub" and k[1] == topic]
    assert len(caches) == 1
    return caches[0]


def test_condition_judges_expr_over_the_latest_message_and_the_blackboard_and_is_never_running():
    tree = """
blackboard: {limit: 5}
root: {condition: {name: big, topic: level, type: std_msgs/msg/Int32, expr: "msg.data > limit"}}
"""
    with RosHarness(tree, tick_rate_hz=50.0, on_finish="restart") as h:
        pub = h.peer.create_publisher(Int32, "level", 10)
        cache = _cache(h, "level")
        seen = set()

        def status_is(wanted):
            seen.add(h.tree.root.status)
            return h.tree.root.status is wanted and h.tree.root.reason != "no message on /level yet"

        _publish_until(h, pub, Int32(data=9), cache)
        h.spin_until(lambda: status_is(SUCCESS), 2.0)
        _publish_until(h, pub, Int32(data=2), cache)
        h.spin_until(lambda: status_is(FAILURE), 2.0)
        assert h.tree.root.reason == "'msg.data > limit' is false"
        h.tree.blackboard.set("limit", 1)
        h.spin_until(lambda: status_is(SUCCESS), 2.0)
        assert RUNNING not in seen


def test_condition_fails_when_the_latest_message_is_older_than_max_age():
    tree = "root: {condition: {name: fresh, topic: beat, type: std_msgs/msg/Bool, expr: msg.data, max_age: 0.3}}"
    with RosHarness(tree, tick_rate_hz=50.0, on_finish="restart") as h:
        pub = h.peer.create_publisher(Bool, "beat", 10)
        cache = _cache(h, "beat")
        _publish_until(h, pub, Bool(data=True), cache)
        h.spin_until(lambda: h.tree.root.status is SUCCESS, 1.0)
        h.spin_until(lambda: h.tree.root.status is FAILURE, 2.0)
        assert h.bt.now_s() - cache.stamp >= 0.3  # the ROS clock the leaf reads
        assert "old (max_age 0.3 s)" in h.tree.root.reason


BIG_PUBLISHER = """
import sys, time
import rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node("big_publisher")
pub = node.create_publisher(Float64MultiArray, "big", 10)
msg = Float64MultiArray(data=[float(i % 7) for i in range(1_000_000)])
print("READY", flush=True)
end = time.monotonic() + float(sys.argv[1])  # stops by itself if the test forgets it
while rclpy.ok() and time.monotonic() < end:
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.5)  # 2 messages a second
"""


def _ticks_per_second(h: RosHarness, seconds: float) -> float:
    stats = h.bt.state.stats
    before, start = stats.count, time.monotonic()
    h.spin(seconds)
    return (stats.count - before) / (time.monotonic() - start)


def test_cost_a_condition_over_msg_alone_is_judged_once_per_message_not_every_tick():
    """Issue 8: max(msg.data) over a 10^6-element array used to cost every tick."""
    proc = subprocess.Popen([sys.executable, "-c", BIG_PUBLISHER, "40"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=os.environ.copy(), cwd="/tmp")
    tree = "root: {condition: {name: big, topic: big, type: std_msgs/msg/Float64MultiArray, expr: 'max(msg.data) < 10'}}"
    try:
        with RosHarness(tree, tick_rate_hz=200.0, on_finish="restart") as h:
            node, cache = leaf(h, "big"), _cache(h, "big")
            assert node.msg_only
            h.spin_until(lambda: cache.count >= 2 and h.tree.root.status is SUCCESS, 20.0)
            cached = _ticks_per_second(h, 2.0)
            assert node.judged_count == cache.count  # judged once, on arrival or the tick after
            node.msg_only = False  # the old way: judged on every tick
            every_tick = _ticks_per_second(h, 2.0)
            node.msg_only = True
            print(f"ticks/s with a 10^6-element condition: judged per message {cached:.0f}, "
                  f"judged every tick {every_tick:.0f}")
            assert h.tree.root.status is SUCCESS
            assert cached > 2 * every_tick
    finally:
        proc.kill()
        proc.wait(timeout=5)


def test_cost_a_condition_that_reads_the_blackboard_is_still_judged_every_tick():
    tree = """
blackboard: {limit: 5}
root: {condition: {name: c, topic: level, type: std_msgs/msg/Int32, expr: "msg.data > limit"}}
"""
    with RosHarness(tree, tick_rate_hz=50.0, on_finish="restart") as h:
        node = leaf(h, "c")
        assert not node.msg_only
        pub = h.peer.create_publisher(Int32, "level", 10)
        _publish_until(h, pub, Int32(data=9), _cache(h, "level"))
        h.spin_until(lambda: h.tree.root.status is SUCCESS, 2.0)
        h.tree.blackboard.set("limit", 20)  # same message, new answer
        h.spin_until(lambda: h.tree.root.status is FAILURE, 2.0)


def test_cost_a_msg_only_condition_with_a_bad_expression_keeps_failing_with_its_reason_from_the_cache():
    tree = "root: {condition: {name: c, topic: level, type: std_msgs/msg/Int32, expr: 'msg.data / 0 > 1'}}"
    with RosHarness(tree, tick_rate_hz=50.0, on_finish="restart") as h:
        node, cache = leaf(h, "c"), _cache(h, "level")
        pub = h.peer.create_publisher(Int32, "level", 10)
        _publish_until(h, pub, Int32(data=9), cache)
        runs = h.bt.state.runs
        h.spin_until(lambda: h.bt.state.runs > runs + 3, 2.0)
        assert node.judged_count == cache.count
        assert h.tree.root.status is FAILURE and "division by zero" in h.tree.root.reason.lower()


def test_two_conditions_on_the_same_topic_and_type_share_one_subscription():
    tree = """
root:
  sequence:
    name: main
    children:
      - condition: {name: a, topic: shared, type: std_msgs/msg/Int32, expr: "msg.data > 0"}
      - condition: {name: b, topic: shared, type: std_msgs/msg/Int32, expr: "msg.data < 10"}
"""
    with RosHarness(tree, tick_rate_hz=50.0, on_finish="restart") as h:
        subs = [k for k in h.bt.binding._entities if k[0] == "sub"]
        assert len(subs) == 1
        h.spin(0.2)
        infos = [i for i in h.bt.get_subscriptions_info_by_topic("/shared") if i.node_name == "bt_executor"]
        assert len(infos) == 1
        pub = h.peer.create_publisher(Int32, "shared", 10)
        _publish_until(h, pub, Int32(data=5), _cache(h, "shared"))
        h.spin_until(lambda: h.status("main/a") is SUCCESS and h.status("main/b") is SUCCESS, 2.0)


def test_a_message_that_flips_a_condition_halts_the_guarded_goal_within_milliseconds_at_1_hz():
    tree = """
root:
  reactive_sequence:
    name: main
    children:
      - condition: {name: ok, topic: ok, type: std_msgs/msg/Bool, expr: msg.data}
      - action: {name: fib, ros_action: fib, type: test_msgs/action/Fibonacci, goal: {order: 5}, wait_timeout: 3}
"""
    with FibServer(outcome="hold") as server, RosHarness(tree, tick_rate_hz=1.0) as h:
        pub = h.peer.create_publisher(Bool, "ok", 10)
        _publish_until(h, pub, Bool(data=True), _cache(h, "ok"), timeout=3.0)
        node = leaf(h, "main/fib")
        h.spin_until(lambda: node.state is GoalPhase.RUNNING, 3.0)
        # Publish right after a periodic tick, so the next periodic one is ~1 s away.
        stats = h.bt.state.stats
        periodic = stats.count - stats.early
        h.spin_until(lambda: stats.count - stats.early > periodic, 2.5)
        published = time.monotonic()
        pub.publish(Bool(data=False))
        h.spin_until(lambda: server.cancels, 0.8)
        reaction = server.cancels[0][0] - published
        print(f"flip-to-cancel reaction: {reaction * 1000:.1f} ms")
        assert reaction < 0.1
        assert h.tree.root.status is FAILURE and node.status is IDLE
        h.spin_until(lambda: server.endings, 2.0)
        assert len(server.cancels) == 1


# ---------------------------------------------------------------------------------
# wait_for
# ---------------------------------------------------------------------------------

def test_wait_for_runs_until_a_message_after_activation_satisfies_expr_and_stores_from_it():
    tree = """
root:
  sequence:
    name: main
    children:
      - wait: {name: first, seconds: 1.0}
      - wait_for: {name: big, topic: level, type: std_msgs/msg/Int32, expr: "msg.data > 10", store: {seen: msg.data}, timeout: 5}
"""
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        node = leaf(h, "main/big")
        pub = h.peer.create_publisher(Int32, "level", 10)
        _publish_until(h, pub, Int32(data=42), _cache(h, "level"))  # satisfies, but too early
        assert node.status is IDLE
        h.spin_until(lambda: node.status is RUNNING, 2.0)
        h.spin(0.2)
        assert node.status is RUNNING
        _publish_until(h, pub, Int32(data=5), _cache(h, "level"))
        h.spin(0.1)
        assert node.status is RUNNING
        pub.publish(Int32(data=11))
        assert finished(h, timeout=2.0) is SUCCESS
        assert h.tree.blackboard["seen"] == 11


def test_wait_for_fails_after_its_timeout():
    tree = "root: {wait_for: {name: w, topic: never, type: std_msgs/msg/Int32, expr: 'msg.data > 0', timeout: 0.3}}"
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        t0 = h.bt.now_s()
        assert finished(h) is FAILURE
        assert h.bt.now_s() - t0 >= 0.3
        assert "no message on /never satisfied 'msg.data > 0' within 0.3 s" in reason(h)


# ---------------------------------------------------------------------------------
# robustness: a bad expression fails its node, never the executor
# ---------------------------------------------------------------------------------

def test_a_condition_whose_expr_has_no_truth_value_fails_with_a_reason_instead_of_crashing_the_executor():
    # A fixed-size array field is a numpy array: ``array > 0`` has no single truth value.
    tree = "root: {condition: {name: fix, topic: fix, type: sensor_msgs/msg/NavSatFix, expr: 'msg.position_covariance > 0'}}"
    with RosHarness(tree, tick_rate_hz=50.0, on_finish="restart") as h:
        pub = h.peer.create_publisher(NavSatFix, "fix", 10)
        cache = _cache(h, "fix")
        _publish_until(h, pub, NavSatFix(), cache)  # the early-tick check evaluates it too
        runs = h.bt.state.runs
        h.spin_until(lambda: h.bt.state.runs > runs + 2, 2.0)  # still ticking
        assert h.tree.root.status is FAILURE
        assert "position_covariance > 0" in h.tree.root.reason and "true nor false" in h.tree.root.reason


def test_a_wait_for_whose_expr_has_no_truth_value_times_out_instead_of_crashing_the_executor():
    tree = "root: {wait_for: {name: fix, topic: fix, type: sensor_msgs/msg/NavSatFix, expr: 'msg.position_covariance > 0', timeout: 0.5}}"
    with RosHarness(tree, tick_rate_hz=50.0) as h:
        pub = h.peer.create_publisher(NavSatFix, "fix", 10)
        h.spin_until(lambda: leaf(h, "fix").status is RUNNING, 2.0)
        _publish_until(h, pub, NavSatFix(), _cache(h, "fix"))
        assert finished(h, timeout=2.0) is FAILURE
        assert "within 0.5 s" in reason(h)


# ---------------------------------------------------------------------------------
# long runs: nothing piles up in the shared action client
# ---------------------------------------------------------------------------------

FEEDBACK = '    feedback: {f: "feedback.sequence[0]"}'


def test_goals_rejected_over_and_over_leave_no_feedback_callbacks_behind_in_the_shared_client():
    with FibServer(accept=False) as server, \
            RosHarness(fib_tree(FEEDBACK), tick_rate_hz=50.0, on_finish="restart") as h:
        h.spin_until(lambda: len(server.goal_requests) >= 10, 5.0)
        h.bt.halt("test")
        h.spin(0.1)
        assert leaf(h, "fib").client._feedback_callbacks == {}


def test_goals_halted_before_acknowledgement_leave_no_feedback_callbacks_behind():
    with FibServer(goal_delay=0.05, outcome="hold") as server, \
            RosHarness(fib_tree(FEEDBACK), tick_rate_hz=20.0) as h:
        node = leaf(h, "fib")
        for _ in range(3):
            before = len(server.goal_requests)
            h.spin_until(lambda before=before: node.state is GoalPhase.SENT and len(server.goal_requests) > before, 3.0)
            h.tree.halt()  # ticking goes on: the root starts a new goal
        h.bt.halt("test")
        h.spin_until(lambda: len(server.endings) == 3, 3.0)
        h.spin(0.2)
        assert len(server.cancels) == 3 and [how for _, how in server.endings] == ["canceled"] * 3
        assert node.client._feedback_callbacks == {}


def test_ros_action_fails_with_went_away_when_the_action_server_is_destroyed_mid_goal():
    with FibServer(outcome="hold") as server, RosHarness(fib_tree(), tick_rate_hz=20.0) as h:
        node = leaf(h, "fib")
        h.spin_until(lambda: node.state is GoalPhase.RUNNING, 5.0)
        server.destroy_server()
        gone = time.monotonic()
        assert finished(h, timeout=5.0) is FAILURE
        assert time.monotonic() - gone < 3.0
        why = reason(h)
        assert "action server /fib is gone from the ROS graph while goal " in why and "was active" in why
        assert why.split("goal ")[1][:8] == bytes(server.goals[0]).hex()[:8]


def test_a_check_over_an_array_that_a_ros_leaf_stored_fails_instead_of_crashing_the_executor():
    tree = """
root:
  sequence:
    name: main
    children:
      - wait_for: {name: fix, topic: fix, type: sensor_msgs/msg/NavSatFix, expr: "true", store: {cov: msg.position_covariance}, timeout: 3}
      - check: {name: cov_ok, expr: "cov > 0"}
"""
    with RosHarness(tree, tick_rate_hz=50.0) as h:
        pub = h.peer.create_publisher(NavSatFix, "fix", 10)
        h.spin_until(lambda: leaf(h, "main/fix").status is RUNNING, 2.0)
        _publish_until(h, pub, NavSatFix(), _cache(h, "fix"))
        assert finished(h, timeout=2.0) is FAILURE
        assert h.tree.failure()[0] == "main/cov_ok"
        assert "neither true nor false" in h.tree.failure()[1]

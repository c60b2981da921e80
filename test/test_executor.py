"""The bt_executor node as users run it: a subprocess started with --ros-args,
watched from a probe node over real DDS (localhost only)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import textwrap
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.action import ActionServer, CancelResponse
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_msgs.action import Fibonacci

from ros_helpers import BT_EXECUTOR, LATCHED, ExecutorProcess, Peer

TALKER = """
blackboard: {n: 0}
root:
  repeat:
    count: -1
    child:
      sequence:
        name: loop
        children:
          - action: {name: say, topic: chatter, type: std_msgs/msg/String, msg: {data: "n=${n}"}}
          - set: {name: count, values: {n: "n + 1"}}
          - wait: {name: pause, seconds: 0.2}
"""

LONG_GOAL = """
root:
  sequence:
    name: main
    children:
      - action: {name: fib, ros_action: fibonacci, type: test_msgs/action/Fibonacci, goal: {order: 3}, timeout: 60}
"""


@pytest.fixture()
def write_tree(tmp_path):
    def write(text: str, name: str = "tree.yaml") -> str:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text))
        return str(path)
    return write


class Executor(ExecutorProcess):
    """A bt_executor subprocess; stopped with SIGINT (and checked) at the end."""

    def __init__(self, tree_path: str, *ros_args: str, log_dir: str) -> None:
        super().__init__(log_dir, tree_path, *ros_args)

    interrupt = ExecutorProcess.stop


@pytest.fixture()
def executors(tmp_path):
    started: list[Executor] = []

    def start(tree_path: str, *ros_args: str) -> Executor:
        ex = Executor(tree_path, *ros_args, log_dir=str(tmp_path))
        started.append(ex)
        return ex

    yield start
    for ex in started:
        if ex.proc.poll() is None:
            ex.interrupt()


@pytest.fixture()
def peer():
    with Peer() as p:
        yield p


def diagnostics_of(peer: Peer, name: str) -> list:
    got: list = []

    def on_msg(msg: DiagnosticArray) -> None:
        got.extend(s for s in msg.status if s.name == name)

    peer.node.create_subscription(DiagnosticArray, "/diagnostics", on_msg, 50)
    return got


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def set_parameter(peer: Peer, node: str, name: str, value: str):
    request = SetParameters.Request()
    request.parameters = [ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))]
    return peer.call(SetParameters, f"{node}/set_parameters", request).results[0]


def test_diagnostics_and_tree_snapshots_describe_the_running_tree(write_tree, executors, peer):
    path = write_tree(TALKER)
    ex = executors(path, "-p", "tick_rate_hz:=20.0")
    diags = diagnostics_of(peer, "/bt_executor")
    trees: list = []
    peer.node.create_subscription(String, "/bt_executor/tree", lambda m: trees.append(json.loads(m.data)), LATCHED)
    peer.spin_until(lambda: len(diags) >= 3 and trees and trees[-1]["blackboard"]["n"] >= 2, timeout=15)
    # Between two runs of the repeat (one tick) the repeat itself is the deepest RUNNING
    # node; take the latest report from inside a run.
    status = peer.spin_until(lambda: next((d for d in reversed(diags) if "/loop/" in d.message), None), timeout=10)
    assert status.level == b"\x00"
    assert status.message.startswith("RUNNING: repeat/loop/")
    v = values(status)
    assert v["tree_file"] == path
    assert v["tick_rate_hz"] == "20" and v["state"] == "running"
    assert int(v["ticks"]) > 0 and float(v["tick_ms_worst"]) >= float(v["tick_ms_last"]) >= 0
    assert v["repeat/loop/say"] in ("SUCCESS", "IDLE") and v["repeat"] == "RUNNING"
    doc = trees[-1]
    assert doc["node"] == "/bt_executor" and doc["status"] == "RUNNING"
    assert doc["root"]["children"][0]["name"] == "loop"
    assert doc["blackboard"]["n"] >= 1
    assert ex.interrupt() == 0


def test_status_is_published_at_least_every_status_period_even_when_nothing_changes(write_tree, executors, peer):
    path = write_tree("root: {wait: 1000}\n")
    executors(path, "-p", "status_period:=0.2")
    diags = diagnostics_of(peer, "/bt_executor")
    peer.spin_until(lambda: diags, timeout=15)
    start, count = time.monotonic(), len(diags)
    peer.spin(1.5)
    rate = (len(diags) - count) / (time.monotonic() - start)
    assert rate >= 3.5, rate  # nominally 5 per second


def test_stop_cancels_the_running_goal_and_start_runs_the_tree_again(write_tree, executors, peer):
    goals, cancels = [], []

    def execute(handle):
        goals.append(handle.goal_id)
        end = time.monotonic() + 30
        while time.monotonic() < end and not handle.is_cancel_requested:
            time.sleep(0.01)
        if handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.succeed()
        return Fibonacci.Result()

    def on_cancel(_request):
        cancels.append(time.monotonic())
        return CancelResponse.ACCEPT

    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.executors import MultiThreadedExecutor
    server_peer = Peer("fib_server")
    server_peer.executor = MultiThreadedExecutor(context=server_peer.context)
    server_peer.executor.add_node(server_peer.node)
    ActionServer(server_peer.node, Fibonacci, "fibonacci", execute, cancel_callback=on_cancel,
                 callback_group=ReentrantCallbackGroup())
    import threading
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [server_peer.executor.spin_once(timeout_sec=0.05) for _ in iter(lambda: stop.is_set(), True)], daemon=True)
    spinner.start()
    try:
        path = write_tree(LONG_GOAL)
        ex = executors(path)
        diags = diagnostics_of(peer, "/bt_executor")
        peer.spin_until(lambda: goals, timeout=15)
        response = peer.call(Trigger, "/bt_executor/stop")
        assert response.success and "halted" in response.message
        peer.spin_until(lambda: cancels, timeout=5)
        peer.spin_until(lambda: diags and diags[-1].message == "stopped by ~/stop", timeout=5)
        assert len(cancels) == 1
        response = peer.call(Trigger, "/bt_executor/start")
        assert response.success
        peer.spin_until(lambda: len(goals) == 2, timeout=10)
        assert ex.interrupt() == 0
        peer.spin(0.5)
        assert len(cancels) == 2, "SIGINT must cancel the running goal before exiting"
    finally:
        stop.set()
        spinner.join(timeout=5)
        server_peer.close()


def test_reload_swaps_in_a_valid_tree_and_refuses_an_invalid_one(write_tree, executors, peer):
    path = write_tree("root: {wait: {name: first, seconds: 1000}}\n")
    executors(path)
    diags = diagnostics_of(peer, "/bt_executor")
    peer.spin_until(lambda: diags and "first" in diags[-1].message, timeout=15)

    with open(path, "w") as f:
        f.write("root: {wiat: {name: second, seconds: 1000}}\n")
    response = peer.call(Trigger, "/bt_executor/reload")
    assert response.success and response.message.startswith("loading ")  # the load runs in the background
    peer.spin_until(lambda: "refused" in diags[-1].message, timeout=5)
    assert "unknown node kind 'wiat' (did you mean 'wait'?)" in diags[-1].message
    assert diags[-1].message.startswith("RUNNING: first")  # the old tree keeps running
    assert diags[-1].level == b"\x01"

    with open(path, "w") as f:
        f.write("root: {wait: {name: second, seconds: 1000}}\n")
    response = peer.call(Trigger, "/bt_executor/reload")
    assert response.success, response.message
    peer.spin_until(lambda: diags[-1].message == "RUNNING: second", timeout=5)
    assert diags[-1].level == b"\x00"


def test_setting_tree_file_loads_a_valid_tree_and_refuses_an_invalid_one_with_the_errors(write_tree, executors, peer):
    first = write_tree("root: {wait: {name: first, seconds: 1000}}\n", "first.yaml")
    bad = write_tree("root: {sequence: [{wait: {seconds: x}}]}\n", "bad.yaml")
    good = write_tree("root: {wait: {name: third, seconds: 1000}}\n", "good.yaml")
    executors(first)
    diags = diagnostics_of(peer, "/bt_executor")
    peer.spin_until(lambda: diags and "first" in diags[-1].message, timeout=15)

    result = set_parameter(peer, "/bt_executor", "tree_file", bad)
    assert result.successful, result.reason  # accepted: loading in the background
    peer.spin_until(lambda: "refused" in diags[-1].message, timeout=5)
    assert f"{bad}:1:36" in diags[-1].message and "'seconds': expected a number" in diags[-1].message
    assert diags[-1].message.startswith("RUNNING: first")
    assert values(diags[-1])["tree_file"] == first
    got = peer.call(GetParameters, "/bt_executor/get_parameters", GetParameters.Request(names=["tree_file"]))
    assert got.values[0].string_value == first  # put back to the file still running

    result = set_parameter(peer, "/bt_executor", "tree_file", good)
    assert result.successful, result.reason
    peer.spin_until(lambda: diags[-1].message == "RUNNING: third", timeout=5)
    assert values(diags[-1])["tree_file"] == good


def test_namespace_and_remapping_apply_to_the_tree_topics(write_tree, executors, peer):
    path = write_tree(TALKER)
    executors(path, "-r", "__ns:=/robot1", "-r", "__node:=brain", "-r", "chatter:=talk")
    heard: list = []
    peer.node.create_subscription(String, "/robot1/talk", lambda m: heard.append(m.data), 10)
    diags = diagnostics_of(peer, "/robot1/brain")
    peer.spin_until(lambda: len(heard) >= 2 and diags, timeout=15)
    assert heard[0].startswith("n=")
    response = peer.call(Trigger, "/robot1/brain/stop")
    assert response.success


def test_parameters_are_described_with_their_ranges(write_tree, executors, peer):
    executors(write_tree("root: {wait: 1000}\n"))
    request = DescribeParameters.Request(names=["tree_file", "tick_rate_hz", "on_finish", "status_period"])
    response = peer.call(DescribeParameters, "/bt_executor/describe_parameters", request, timeout=15)
    by_name = {d.name: d for d in response.descriptors}
    assert "package://" in by_name["tree_file"].description
    rate = by_name["tick_rate_hz"].floating_point_range[0]
    assert (rate.from_value, rate.to_value) == (0.1, 1000.0)
    assert "restart" in by_name["on_finish"].description


def test_params_file_sets_the_parameters(write_tree, executors, peer, tmp_path):
    tree = write_tree("root: {wait: {name: from_file, seconds: 1000}}\n")
    params = tmp_path / "params.yaml"
    params.write_text(f"bt_executor:\n  ros__parameters:\n    tree_file: {tree}\n    tick_rate_hz: 50.0\n")
    proc_log = tmp_path / "p.log"
    with open(proc_log, "w") as log:
        proc = subprocess.Popen([BT_EXECUTOR, "--ros-args", "--params-file", str(params)], stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())
    try:
        diags = diagnostics_of(peer, "/bt_executor")
        peer.spin_until(lambda: diags and diags[-1].message == "RUNNING: from_file", timeout=15)
        assert values(diags[-1])["tick_rate_hz"] == "50"
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0


def test_a_missing_tree_file_is_reported_and_the_node_keeps_running(write_tree, executors, peer, tmp_path):
    ex = executors(str(tmp_path / "nothere.yaml"))
    diags = diagnostics_of(peer, "/bt_executor")
    peer.spin_until(lambda: diags, timeout=15)
    assert diags[-1].level == b"\x02"
    missing = tmp_path / "nothere.yaml"
    assert diags[-1].message == (f"no tree: {missing} refused: 1 error(s): {missing}: file not found; "
                                 "set tree_file to load one")
    good = write_tree("root: {wait: {name: later, seconds: 1000}}\n")
    assert set_parameter(peer, "/bt_executor", "tree_file", good).successful
    peer.spin_until(lambda: diags[-1].message == "RUNNING: later", timeout=5)
    assert ex.interrupt() == 0


def test_package_urls_resolve_after_a_pip_install(executors, peer):
    executors("package://bt_ros/trees/examples/mission.yaml")
    diags = diagnostics_of(peer, "/bt_executor")
    peer.spin_until(lambda: diags and diags[-1].message.startswith(("RUNNING", "SUCCESS")), timeout=15)

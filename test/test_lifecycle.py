"""bt_lifecycle_executor, driven through every lifecycle transition by real
lifecycle_msgs service calls from another node, against real action servers: the
executor runs as a subprocess, as ``ros2 run bt_ros bt_lifecycle_executor`` runs it."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("test_msgs")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ros_helpers import GOAL_TREE, LATCHED, ExecutorProcess, PatientServer, Peer  # noqa: E402

BT_LIFECYCLE_EXECUTOR = (shutil.which("bt_lifecycle_executor")
                         or os.path.join(os.path.dirname(sys.executable), "bt_lifecycle_executor"))
#: Same shape as GOAL_TREE, another goal: the server can tell the two trees apart.
SECOND_GOAL_TREE = GOAL_TREE.replace("order: 2", "order: 7").replace("name: old", "name: new")


class LifecycleProcess(ExecutorProcess):
    """bt_lifecycle_executor as a subprocess (ExecutorProcess runs bt_executor)."""

    def __init__(self, log_dir: str, tree_path: str, *ros_args: str) -> None:
        self.log_path = os.path.join(log_dir, f"lifecycle-{time.monotonic_ns()}.log")
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [BT_LIFECYCLE_EXECUTOR, "--ros-args", "-p", f"tree_file:={tree_path}", "-p", "status_period:=0.2", *ros_args],
            stdout=self.log, stderr=subprocess.STDOUT, env=os.environ.copy())
        self.stop_seconds = 0.0


class Manager:
    """What a lifecycle manager (or ``ros2 lifecycle``) does, from a Peer."""

    def __init__(self, peer: Peer, node: str) -> None:
        self.peer, self.node = peer, node
        self.diagnostics: list = []
        peer.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.tree_msgs: list = []
        peer.node.create_subscription(String, f"{node}/tree", self.tree_msgs.append, LATCHED)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.diagnostics += [s for s in msg.status if s.name == self.node]

    def state(self) -> str:
        return self.peer.call(GetState, f"{self.node}/get_state").current_state.label

    def change(self, transition_id: int) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self.peer.call(ChangeState, f"{self.node}/change_state", request).success

    def available(self) -> set[str]:
        response = self.peer.call(GetAvailableTransitions, f"{self.node}/get_available_transitions")
        return {t.transition.label for t in response.available_transitions}

    def trigger(self, verb: str):
        return self.peer.call(Trigger, f"{self.node}/{verb}")

    def set_tree_file(self, path: str):
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=path)
        request = SetParameters.Request(parameters=[ParameterMsg(name="tree_file", value=value)])
        return self.peer.call(SetParameters, f"{self.node}/set_parameters", request).results[0]

    def diag_saying(self, text: str, timeout: float = 5.0):
        """The first /diagnostics status received from now on whose message holds ``text``."""
        start = len(self.diagnostics)
        return self.peer.spin_until(
            lambda: next((s for s in self.diagnostics[start:] if text in s.message), None), timeout)


def write(tmp_path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_a_failing_configure_leaves_it_unconfigured_and_says_why_then_a_good_tree_file_configures(tmp_path):
    bad = write(tmp_path, "bad.yaml", "root:\n  sequence:\n    children:\n      - wiat: 1\n")
    good = write(tmp_path, "good.yaml", "root: {wait: 100}\n")
    recording = tmp_path / "runs.sqlite"
    process = LifecycleProcess(str(tmp_path), bad, "-r", "__ns:=/lc_bad", "-p", f"record_file:={recording}")
    try:
        with Peer("lc_manager") as peer:
            m = Manager(peer, "/lc_bad/bt_executor")
            assert m.state() == "unconfigured"
            assert {"configure", "shutdown"} <= m.available()
            waiting = m.diag_saying("unconfigured")
            assert waiting.message == "unconfigured: waiting for configure"
            refused = m.trigger("start")
            assert not refused.success
            assert refused.message.startswith("~/start refused: /lc_bad/bt_executor is unconfigured (lifecycle)")

            assert m.change(Transition.TRANSITION_CONFIGURE) is False
            assert m.state() == "unconfigured"
            failed = m.diag_saying("configure failed")
            assert failed.level == b"\x02"
            assert f"{bad}:4" in failed.message and "wiat" in failed.message, failed.message
            assert any(kv.key == "lifecycle_state" and kv.value == "unconfigured" for kv in failed.values)

            # Unconfigured: a bad name is refused at once, a good one kept for configure.
            outside = m.set_tree_file("/etc/hostname")
            assert not outside.successful and "outside allowed_tree_dirs" in outside.reason
            assert m.set_tree_file(good).successful
            assert m.change(Transition.TRANSITION_CONFIGURE) is True
            assert m.state() == "inactive"
            inactive = m.diag_saying("inactive")
            assert inactive.message == f"inactive: {good} loaded, waiting for activate"
            refused = m.trigger("start")
            assert not refused.success and "is inactive (lifecycle); activate it first" in refused.message

            assert m.change(Transition.TRANSITION_ACTIVATE) is True
            assert m.diag_saying("RUNNING").message == "RUNNING: wait"
        # A signal in the active state takes the shutdown transition (halting first).
        assert process.stop() == 0
    finally:
        if process.proc.poll() is None:
            process.stop()
    out = process.output()
    assert f"{bad}:4" in out and "configure failed" in out
    assert "shutting down from active: halting 1 running node(s)" in out and "finalized: exiting" in out
    from bt_ros.recording.reader import Recording

    with Recording.open(str(recording)) as runs:  # record_file works as in bt_executor: the configured tree is in it
        assert [load.tree_file for load in runs.runs()] == [good]


def test_every_transition_with_a_goal_on_a_real_action_server(tmp_path):
    tree = write(tmp_path, "goal.yaml", GOAL_TREE)
    second = write(tmp_path, "second.yaml", SECOND_GOAL_TREE)
    process = LifecycleProcess(str(tmp_path), tree, "-r", "__ns:=/lc")
    try:
        with Peer("lc_manager") as peer:
            server = PatientServer(peer.node, "/lc/work")
            m = Manager(peer, "/lc/bt_executor")
            assert m.state() == "unconfigured"

            # configure: the tree is loaded and bound (its action client exists), nothing ticks.
            assert m.change(Transition.TRANSITION_CONFIGURE) is True
            assert m.state() == "inactive"
            assert {"activate", "cleanup", "shutdown"} <= m.available()
            peer.spin(0.5)
            assert server.goals == []

            # activate: the goal reaches the server.
            assert m.change(Transition.TRANSITION_ACTIVATE) is True
            assert m.state() == "active"
            assert {"deactivate", "shutdown"} <= m.available()
            peer.spin_until(lambda: len(server.goals) == 1)
            assert server.goals[0].request.order == 2

            # deactivate while the goal runs: the server sees the cancel.
            assert m.change(Transition.TRANSITION_DEACTIVATE) is True
            assert m.state() == "inactive"
            peer.spin_until(lambda: bytes(server.goals[0].goal_id.uuid) in server.cancels)
            assert m.diag_saying("inactive").message.startswith(f"inactive: {tree} loaded, waiting for activate")
            refused = m.trigger("stop")
            assert not refused.success and "inactive" in refused.message
            peer.spin(0.3)
            assert len(server.goals) == 1  # nothing ticks while inactive

            # activate again: the tree runs again from the start (a new goal).
            assert m.change(Transition.TRANSITION_ACTIVATE) is True
            peer.spin_until(lambda: len(server.goals) == 2)
            assert server.goals[1].request.order == 2

            # A new tree_file while inactive is loaded at once and runs on activate.
            assert m.change(Transition.TRANSITION_DEACTIVATE) is True
            assert m.set_tree_file(second).successful
            m.diag_saying(f"inactive: {second} loaded, waiting for activate")
            peer.spin(0.3)
            assert len(server.goals) == 2
            assert m.change(Transition.TRANSITION_ACTIVATE) is True
            peer.spin_until(lambda: len(server.goals) == 3)
            assert server.goals[2].request.order == 7

            # Hot reload while active: the old goal is cancelled, the new tree's goal sent.
            assert m.set_tree_file(tree).successful
            peer.spin_until(lambda: len(server.goals) == 4, 10.0)
            assert server.goals[3].request.order == 2
            assert bytes(server.goals[2].goal_id.uuid) in server.cancels
            assert m.trigger("stop").success  # ~/stop and ~/start keep working while active
            peer.spin_until(lambda: bytes(server.goals[3].goal_id.uuid) in server.cancels)
            assert m.trigger("start").success
            peer.spin_until(lambda: len(server.goals) == 5)

            # deactivate + cleanup: the tree and its ROS entities are gone.
            assert m.change(Transition.TRANSITION_DEACTIVATE) is True
            peer.spin_until(lambda: bytes(server.goals[4].goal_id.uuid) in server.cancels)
            assert m.change(Transition.TRANSITION_CLEANUP) is True
            assert m.state() == "unconfigured"
            from rclpy.action import get_action_client_names_and_types_by_node

            peer.spin_until(lambda: get_action_client_names_and_types_by_node(peer.node, "bt_executor", "/lc") == [])
            m.diag_saying("unconfigured: waiting for configure")
            assert peer.node.count_publishers("/lc/bt_executor/tree") == 1  # status topics stay
            assert not m.trigger("reload").success

            # configure again (tree_file kept from the cleanup), activate, shut down from active.
            assert m.set_tree_file(second).successful
            assert m.change(Transition.TRANSITION_CONFIGURE) is True
            assert m.change(Transition.TRANSITION_ACTIVATE) is True
            peer.spin_until(lambda: len(server.goals) == 6)
            assert server.goals[5].request.order == 7
            assert m.change(Transition.TRANSITION_ACTIVE_SHUTDOWN) is True
            peer.spin_until(lambda: bytes(server.goals[5].goal_id.uuid) in server.cancels)
            # Finalized: the program ends by itself.
            process.proc.wait(timeout=10)
            assert process.proc.returncode == 0
            last = m.tree_msgs[-1].data if m.tree_msgs else ""
            assert '"state": "stopped"' in last, last
    finally:
        if process.proc.poll() is None:
            process.stop()
        else:
            process.log.close()
    out = process.output()
    assert "shutting down from active: halting 2 running node(s)" in out and "finalized: exiting" in out


def test_help_says_how_to_bring_it_up_and_bad_parameters_exit_2(tmp_path):
    shown = subprocess.run([BT_LIFECYCLE_EXECUTOR, "--help"], capture_output=True, text=True, timeout=30)
    assert shown.returncode == 0
    assert shown.stdout.startswith("usage: bt_lifecycle_executor --ros-args -p tree_file:=TREE.yaml")
    assert "ros2 lifecycle set /bt_executor configure" in shown.stdout
    bad = subprocess.run([BT_LIFECYCLE_EXECUTOR, "--ros-args", "-p", "tick_rate_hz:=0"],
                         capture_output=True, text=True, timeout=30, env=os.environ.copy())
    assert bad.returncode == 2
    assert (bad.stdout + bad.stderr).strip() == (
        "bt_lifecycle_executor: bad parameter: tick_rate_hz must be a number from 0.1 to 1000, got 0.0")


class SlowAcceptingServer:
    """A Fibonacci server in its own Context and thread that takes ``delay`` seconds
    to accept each goal (a busy server), then runs it until cancelled."""

    def __init__(self, name: str, delay: float) -> None:
        import threading

        import rclpy
        from rclpy.action import ActionServer, CancelResponse, GoalResponse
        from rclpy.context import Context
        from rclpy.executors import MultiThreadedExecutor
        from test_msgs.action import Fibonacci

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("slow_server", context=self.context)
        self.accepted: list[bytes] = []
        self.cancels: list[bytes] = []
        #: Goal requests received (the acceptance comes ``delay`` later).
        self.requested: list[float] = []
        self._done: dict = {}

        def on_goal(request):
            self.requested.append(time.monotonic())
            time.sleep(delay)  # this server's own thread: the executor under test is another process
            return GoalResponse.ACCEPT

        async def execute(handle):
            from rclpy.task import Future

            done = self._done[bytes(handle.goal_id.uuid)] = Future()
            self.accepted.append(bytes(handle.goal_id.uuid))
            await done
            handle.canceled()
            return Fibonacci.Result()

        def on_cancel(handle):
            self.cancels.append(bytes(handle.goal_id.uuid))
            waiting = self._done.pop(bytes(handle.goal_id.uuid), None)
            if waiting is not None:
                waiting.set_result(True)
            return CancelResponse.ACCEPT

        self.server = ActionServer(self.node, Fibonacci, name, execute, goal_callback=on_goal, cancel_callback=on_cancel)
        self.executor = MultiThreadedExecutor(num_threads=3, context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        for waiting in list(self._done.values()):
            waiting.set_result(True)
        self._stop.set()
        self._thread.join(timeout=5)
        self.executor.shutdown(timeout_sec=1.0)
        self.server.destroy()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def test_a_cleanup_right_after_deactivate_still_cancels_a_goal_accepted_after_the_halt(tmp_path):
    """Nav2's lifecycle manager deactivates and cleans up back to back: a goal sent just
    before, whose acceptance arrives after both, must still be cancelled."""
    tree = write(tmp_path, "goal.yaml", GOAL_TREE)
    process = LifecycleProcess(str(tmp_path), tree, "-r", "__ns:=/lc_slow")
    server = SlowAcceptingServer("/lc_slow/work", delay=2.0)
    try:
        with Peer("lc_manager") as peer:
            m = Manager(peer, "/lc_slow/bt_executor")
            assert m.change(Transition.TRANSITION_CONFIGURE) is True
            assert m.change(Transition.TRANSITION_ACTIVATE) is True
            # The goal request has reached the server (discovery can take a while on a busy
            # machine), which now takes 2 s to accept it: deactivate and cleanup come first.
            peer.spin_until(lambda: server.requested, 10.0)
            assert m.change(Transition.TRANSITION_DEACTIVATE) is True
            assert m.change(Transition.TRANSITION_CLEANUP) is True
            assert server.accepted == []  # still deciding: both transitions came first
            peer.spin_until(lambda: len(server.accepted) == 1, 5.0)
            peer.spin_until(lambda: server.accepted[0] in server.cancels, 5.0)
            assert m.state() == "unconfigured"
    finally:
        server.close()
        if process.proc.poll() is None:
            process.stop()

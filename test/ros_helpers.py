"""Real rclpy plumbing for the ROS tests: an in-process BtExecutor, peer nodes that
play servers and publishers, and spinning with deadlines (never an unbounded wait).

Each harness uses its own rclpy Context, so tests cannot leak nodes into each other;
DDS stays on localhost and on this run's domain (see conftest.py).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from typing import Any, Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile

from bt_ros.ros.executor import BtExecutor

#: The installed console script, as users run it.
BT_EXECUTOR = shutil.which("bt_executor") or os.path.join(os.path.dirname(sys.executable), "bt_executor")
#: A tree whose one goal (test_msgs Fibonacci on ``work``) runs until halted, for reload tests.
GOAL_TREE = """
root:
  sequence:
    name: old
    children:
      - action: {name: work, ros_action: work, type: test_msgs/action/Fibonacci, goal: {order: 2}, timeout: 60}
"""

#: How tools subscribe to an executor's latched ~/tree.
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class ExecutorProcess:
    """bt_executor as a subprocess, as users run it (it inherits the whole environment:
    the ROS wheels re-exec Python with their library path), its output in a file."""

    def __init__(self, log_dir: str, tree_path: str, *ros_args: str) -> None:
        self.log_path = os.path.join(log_dir, f"executor-{time.monotonic_ns()}.log")
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen([BT_EXECUTOR, "--ros-args", "-p", f"tree_file:={tree_path}", *ros_args],
                                     stdout=self.log, stderr=subprocess.STDOUT, env=os.environ.copy())
        #: How long the last stop() took to see the process exit.
        self.stop_seconds = 0.0

    def output(self) -> str:
        if not self.log.closed:
            self.log.flush()
        with open(self.log_path) as f:
            return f.read()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        """Send ``sig`` and wait for the exit status; SIGKILL and fail after ``timeout``."""
        started = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            code = self.proc.wait(timeout=timeout)
            self.stop_seconds = time.monotonic() - started
            return code
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)
            raise AssertionError(f"bt_executor did not exit within {timeout} s of signal {sig}:\n" + self.output()) from None
        finally:
            self.log.close()


def destroy_waitables(node) -> None:
    """Destroy a node's action servers and clients: destroy_node() leaves them (and so
    the node and its DDS participant) alive, and a ghost server from an earlier test
    would then still be discovered by the next one."""
    for waitable in list(node.waitables):
        destroy = getattr(waitable, "destroy", None)
        if destroy is not None:
            destroy()


def spin_until(executor: Any, predicate: Callable[[], Any], timeout: float, step: float) -> Any:
    """Spin ``executor`` (waits of at most ``step`` s) until ``predicate()`` is truthy and
    return that value; fail after ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        executor.spin_once(timeout_sec=step)
    value = predicate()
    assert value, f"condition not met within {timeout} s"
    return value


class LeanRig:
    """One node in its own context, spun by a LeanExecutor (the executor's own tests:
    test_spin, test_tick_alarms, test_wait_set)."""

    def __init__(self, name: str = "lean", service_period: float = 0.0, **node_kwargs: Any) -> None:
        from bt_ros.ros.spin import LeanExecutor

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"{name}_{time.monotonic_ns()}", context=self.context, **node_kwargs)
        self.executor = LeanExecutor(context=self.context, service_period=service_period)
        self.executor.add_node(self.node)

    def spin_until(self, predicate: Callable[[], Any], timeout: float = 5.0) -> Any:
        return spin_until(self.executor, predicate, timeout, 0.05)

    def spin_for(self, seconds: float, step: float = 0.02) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=step)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)


class RosHarness:
    """A BtExecutor running ``tree`` plus a ``peer`` node, spun by the test itself."""

    def __init__(self, tree: str, name: str = "bt_executor", namespace: str = "", spin_with: str = "single",
                 **params: Any) -> None:
        """``spin_with``: ``single`` (rclpy's SingleThreadedExecutor) or ``lean`` (LeanExecutor)."""
        self.context = Context()
        rclpy.init(context=self.context)
        fd, self.tree_path = tempfile.mkstemp(suffix=".yaml", prefix="bt_ros_test_")
        with os.fdopen(fd, "w") as f:
            f.write(textwrap.dedent(tree))
        overrides = [Parameter("tree_file", value=self.tree_path)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        if spin_with == "lean":
            from bt_ros.ros.spin import LeanExecutor

            self.executor: Any = LeanExecutor(context=self.context)
        else:
            self.executor = SingleThreadedExecutor(context=self.context)
        self.peer = rclpy.create_node("peer", namespace=namespace or None, context=self.context)
        self.executor.add_node(self.peer)
        self.bt = BtExecutor(name, namespace=namespace, parameter_overrides=overrides, context=self.context)
        self.executor.add_node(self.bt)

    @property
    def tree(self):
        return self.bt.tree

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], Any], timeout: float = 5.0) -> Any:
        return spin_until(self.executor, predicate, timeout, 0.005)

    def trigger(self, service: str) -> Any:
        """Call one of the executor's Trigger services (``start``, ``stop``, ``reload``)
        from the peer, as a user would; returns the response."""
        from std_srvs.srv import Trigger

        client = self.peer.create_client(Trigger, f"{self.bt.get_fully_qualified_name()}/{service}")
        try:
            self.spin_until(client.service_is_ready, 5.0)
            future = client.call_async(Trigger.Request())
            self.spin_until(future.done, 5.0)
            return future.result()
        finally:
            self.peer.destroy_client(client)

    def start(self) -> None:
        """Start a tree loaded with autostart:=false through the executor's ~/start service."""
        assert self.trigger("start").success

    def status(self, path: str):
        return self.tree.statuses()[path]

    def close(self) -> None:
        try:
            self.bt.shutdown_tree(self.executor, grace=0.2)
        finally:
            self.executor.shutdown(timeout_sec=1.0)
            destroy_waitables(self.peer)
            self.bt.destroy_node()
            self.peer.destroy_node()
            rclpy.shutdown(context=self.context)
            os.unlink(self.tree_path)

    def __enter__(self) -> RosHarness:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class PatientServer:
    """A test_msgs Fibonacci action server (``name``) that runs each goal until it is
    cancelled; never blocks its executor, so a single-threaded spin serves it."""

    def __init__(self, node, name: str = "work") -> None:
        from rclpy.action import ActionServer, CancelResponse
        from test_msgs.action import Fibonacci

        self._accept, self._result = CancelResponse.ACCEPT, Fibonacci.Result
        self.goals: list = []
        self.cancels: list = []
        self._waiting: dict = {}
        self.server = ActionServer(node, Fibonacci, name, self._execute, cancel_callback=self._cancel)

    async def _execute(self, handle):
        from rclpy.task import Future

        done = Future()
        self._waiting[bytes(handle.goal_id.uuid)] = done
        self.goals.append(handle)
        await done
        handle.canceled()
        return self._result()

    def _cancel(self, handle):
        self.cancels.append(bytes(handle.goal_id.uuid))
        waiting = self._waiting.pop(bytes(handle.goal_id.uuid), None)
        if waiting is not None:
            waiting.set_result(True)
        return self._accept


class Peer:
    """A plain rclpy node in its own Context, for talking to executors in subprocesses."""

    def __init__(self, name: str = "probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, predicate: Callable[[], Any], timeout: float = 10.0) -> Any:
        return spin_until(self.executor, predicate, timeout, 0.01)

    def call(self, srv_type: Any, name: str, request: Any = None, timeout: float = 10.0) -> Any:
        """Call a service (waiting for it first) with a deadline; returns the response."""
        client = self.node.create_client(srv_type, name)
        try:
            self.spin_until(client.service_is_ready, timeout)
            future = client.call_async(request if request is not None else srv_type.Request())
            self.spin_until(future.done, timeout)
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        destroy_waitables(self.node)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def __enter__(self) -> Peer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class SimInThread:
    """bt_ros_sim in its own Context and MultiThreadedExecutor, spun by a thread
    (the simulator's motion services wait for their motion, so it needs threads)."""

    def __init__(self, **params: Any) -> None:
        import threading

        from rclpy.executors import MultiThreadedExecutor

        from bt_ros.sim.robot import SimRobot

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = SimRobot(context=self.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.executor = MultiThreadedExecutor(num_threads=6, context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    @property
    def events(self) -> list:
        with self.node.lock:
            return list(self.node.events)

    def close(self) -> None:
        from bt_ros.sim.robot import finish

        self._stop.set()
        self.node.release()  # any call still waiting for a motion answers now
        self._thread.join(timeout=5)
        finish(self.executor, self.node)  # the simulator's own clean shutdown (no callbacks left behind)

    def __enter__(self) -> SimInThread:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

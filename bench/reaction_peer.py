#!/usr/bin/env python
"""The reaction benchmark's peer: the same job as bt_executor's reaction tree, in bare rclpy.

Why: the reaction latency (bench_executor.py, part 1) runs through two DDS hops between
processes and two Python dispatches; the part bt_ros can change is only its own. This
node does what the tree ``reactive_sequence: [condition estop_ok "msg.data", action work]``
does, with no tree, no scheduler and no early tick: it subscribes ``estop_ok``
(std_msgs/Bool, the tree's default QoS: reliable, volatile, keep last 10), sends a
Fibonacci goal to ``work`` when a True arrives and no goal is active, and on a False
calls ``cancel_goal_async`` in the subscription callback itself. Run by the same driver
with the same stamps (``bench_executor.py --only reaction --peer``), it is this machine's
floor for the chain; bt_executor's rows are read against it.

It takes bt_executor's command line (``--ros-args -r __ns:=... -p executor:=lean ...``);
of the parameters it reads only ``executor`` (lean: bt_ros's LeanExecutor, which has no
tree in it; single: rclpy's SingleThreadedExecutor; events: rclpy's EventsExecutor), so
each row can be compared with the bt_executor row on the same executor. Like
stamped_executor.py it appends its time stamps (``monotonic_ns`` on entry to the estop_ok
callback, before and after each ``cancel_goal_async``) as one JSON line to
``$BT_ROS_STAMPS`` (default ``stamps.jsonl``) at exit, so ``stamped_executor.py --split``
reads its rows like the executor's. SIGINT or SIGTERM stops it (exit 0); a goal still
active is cancelled first.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, os.environ.get("BT_ROS_STAMPED_ROOT") or str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))


class Reactor:
    """estop_ok subscriber and work action client; the goal follows the latest message."""

    def __init__(self, node: Any) -> None:
        from rclpy.action import ActionClient
        from std_msgs.msg import Bool
        from test_msgs.action import Fibonacci

        self.node = node
        self.goal_type = Fibonacci.Goal
        self.client = ActionClient(node, Fibonacci, "work")
        self.ok = False  # the latest estop_ok
        self.sending = False  # a goal request is on its way
        self.handle: Any = None  # the accepted goal that is not cancelled yet
        self.subs: list[int] = []
        self.cancels: list[int] = []
        self.sent: list[int] = []
        self.returns: list[int] = []
        node.create_subscription(Bool, "estop_ok", self._on_estop, 10)

    def _on_estop(self, msg: Any) -> None:
        self.subs.append(time.monotonic_ns())
        try:
            self._react(msg)
        finally:
            self.returns.append(time.monotonic_ns())

    def _react(self, msg: Any) -> None:
        self.ok = msg.data
        if not self.ok:
            if self.handle is not None:
                self._cancel()
        elif self.handle is None and not self.sending and self.client.server_is_ready():
            self.sending = True
            self.client.send_goal_async(self.goal_type(order=1)).add_done_callback(self._on_response)

    def _cancel(self) -> None:
        handle, self.handle = self.handle, None
        self.cancels.append(time.monotonic_ns())
        handle.cancel_goal_async()
        self.sent.append(time.monotonic_ns())

    def _on_response(self, future: Any) -> None:
        self.sending = False
        handle = future.result()
        if handle is None or not handle.accepted:
            return
        self.handle = handle
        if not self.ok:  # the False came while the goal request was on its way
            self._cancel()

    def stop(self) -> None:
        if self.handle is not None:
            self._cancel()


def make_executor(kind: str) -> Any:
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    from bt_ros.ros.spin import LeanExecutor

    return LeanExecutor()


def main() -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    from stamped_executor import record_gc  # beside this script

    gcs = record_gc()
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("reaction_peer", automatically_declare_parameters_from_overrides=True)
    kind = node.get_parameter("executor").value if node.has_parameter("executor") else "lean"
    reactor = Reactor(node)
    executor = make_executor(kind)
    executor.add_node(node)
    node.get_logger().info(f"reaction peer on executor {kind!r}")
    try:
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.2)
        reactor.stop()
        executor.spin_once(timeout_sec=0.05)  # let the last cancel request leave
    finally:
        with open(os.environ.get("BT_ROS_STAMPS", "stamps.jsonl"), "a", encoding="utf-8") as f:
            f.write(json.dumps({"subs": reactor.subs, "cancels": reactor.cancels, "sent": reactor.sent, "returns": reactor.returns,
                                "gcs": gcs, "peer": kind}) + "\n")
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
"""The CPU benchmark's peer: bt_executor's fixed job at 100 Hz in bare rclpy, with no tree.

Why: bench_executor.py's CPU rows (part 2) time a bt_executor that publishes
``std_msgs/Empty`` on ``tick`` at ``tick_rate_hz`` (the tree's first leaf) and reports on
/diagnostics once a second. Part of that cost is the machine's: waking up 100 times a
second and writing one message to a subscriber in another process. This program does only
that job, so its row is the floor the executor's rows are read against, measured in the
same run by the same probe (``--executor bench/stamped_executor.py,bench/cpu_peer.py``).

It takes bt_executor's command line (``--ros-args -r __ns:=... -p tick_rate_hz:=100
-p executor:=lean ...``) and reads ``tick_rate_hz`` and ``executor``:
- ``single``: rclpy's SingleThreadedExecutor and an rcl timer (what a plain rclpy node does);
- ``events``: rclpy's EventsExecutor and an rcl timer;
- ``lean``: bt_ros's LeanExecutor with an alarm, i.e. bt_executor's loop without the tree;
- with ``BT_ROS_CPU_PEER=loop`` in the environment, whatever ``executor`` says: no executor
  at all, ``time.sleep`` to the next period and a publish (the least a Python process can
  do to publish at that rate; it does not serve parameters or anything else).
Once a second it publishes a DiagnosticArray whose status is named like bt_executor's,
with ``ticks`` and ``achieved_rate_hz``, which is what the probe reads. SIGINT or SIGTERM
stops it (exit 0).
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, os.environ.get("BT_ROS_STAMPED_ROOT") or str(Path(__file__).resolve().parent.parent))


def main() -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Empty

    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bt_executor", automatically_declare_parameters_from_overrides=True)
    rate = float(node.get_parameter_or("tick_rate_hz", rclpy.Parameter("tick_rate_hz", value=10.0)).value)
    kind = str(node.get_parameter_or("executor", rclpy.Parameter("executor", value="lean")).value)
    if os.environ.get("BT_ROS_CPU_PEER") == "loop":
        kind = "loop"
    pub = node.create_publisher(Empty, "tick", 10)
    diag = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
    name = node.get_fully_qualified_name()
    message = Empty()
    ticks = [0]
    started = time.monotonic()
    stop = [False]

    def on_signal(_signum: int, _frame: Any) -> None:
        stop[0] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    def tick() -> None:
        pub.publish(message)
        ticks[0] += 1

    def report() -> None:
        elapsed = time.monotonic() - started
        values = [KeyValue(key="ticks", value=str(ticks[0])),
                  KeyValue(key="achieved_rate_hz", value=f"{ticks[0] / elapsed:.2f}" if elapsed > 0 else "0")]
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=name, message=f"peer ({kind})",
                                  hardware_id=name, values=values)
        array = DiagnosticArray(status=[status])
        array.header.stamp = node.get_clock().now().to_msg()
        diag.publish(array)

    period = 1.0 / rate
    if kind == "loop":
        next_tick = next_report = time.monotonic()
        while not stop[0]:
            now = time.monotonic()
            if now >= next_report:
                report()
                next_report += 1.0
            tick()
            next_tick += period
            if next_tick < now:  # missed periods are skipped, as a timer does
                next_tick = now + period
            time.sleep(max(0.0, next_tick - time.monotonic()))
    else:
        if kind == "lean":
            from bt_ros.ros.spin import LeanExecutor

            executor: Any = LeanExecutor()
            executor.add_alarm(period, tick)
            executor.add_alarm(1.0, report, 0.0)
        else:
            if kind == "events":
                from rclpy.experimental import EventsExecutor

                executor = EventsExecutor()
            else:
                executor = rclpy.executors.SingleThreadedExecutor()
            node.create_timer(period, tick)
            node.create_timer(1.0, report)
            report()
        executor.add_node(node)
        while not stop[0] and rclpy.ok():
            executor.spin_once(timeout_sec=0.2)
        executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

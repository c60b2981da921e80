"""``bt_ros demo``: the simulated robot and a bt_executor on ``trees/demo.yaml``, with the
live tree in the terminal, and a summary when the mission ends.

Both run as child processes, exactly as a user would start them; this process only
watches (``~/tree``, ``battery``, the simulator's ``sim/events``). DDS stays on this
machine unless ROS_AUTOMATIC_DISCOVERY_RANGE is already set.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

from bt_ros.paths import resolve_package_url

#: Simulator settings at speed 1: about twenty seconds, one charge, corrections and a retry.
SIM_PARAMS = {
    "motion_time": 1.0,
    "gripper_time": 0.3,
    "battery_initial": 0.55,
    "battery_drain_rate": 0.09,
    "battery_idle_drain": 0.0,
    "battery_charge_rate": 0.4,
    "pregrasp_miss_every": 2,
    "fail_grasp_every": 3,
}
EXTRA = os.environ.get("BT_ROS_DEMO_EXTRA", "").split()
_TIMES = ("motion_time", "gripper_time")
_RATES = ("battery_drain_rate", "battery_charge_rate")


def sim_arguments(speed: float) -> list[str]:
    args = []
    for key, value in SIM_PARAMS.items():
        if key in _TIMES:
            value = value / speed
        elif key in _RATES:
            value = value * speed
        args += ["-p", f"{key}:={value!r}" if isinstance(value, float) else f"{key}:={value}"]
    return args


class Child:
    """A child process with its output in a log file; stopped with SIGINT, then killed."""

    def __init__(self, name: str, argv: list[str], log_dir: str, env: dict[str, str]) -> None:
        self.name = name
        self.log_path = os.path.join(log_dir, f"{name}.log")
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(argv, stdout=self.log, stderr=subprocess.STDOUT, env=env)

    def stop(self, timeout: float = 10.0) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.log.close()
        return self.proc.returncode

    def tail(self, lines: int = 15) -> str:
        self.log.flush()
        with open(self.log_path, errors="replace") as f:
            return "".join(f.readlines()[-lines:])


def run_demo(headless: bool = False, speed: float = 1.0, timeout: float = 180.0,
             tree: str = "package://bt_ros/trees/demo.yaml", out: Any = sys.stdout) -> int:
    """Run the mission; 0 when it succeeds."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env = os.environ.copy()
    tree_path = resolve_package_url(tree) if tree.startswith("package://") else os.path.abspath(tree)
    log_dir = tempfile.mkdtemp(prefix="bt_ros_demo_")
    python = sys.executable
    sim = Child("bt_ros_sim", [python, "-m", "bt_ros.sim.robot", "--ros-args", *sim_arguments(speed)], log_dir, env)
    executor = Child("bt_executor", [python, "-m", "bt_ros.ros.executor", "--ros-args",
                                     "-p", f"tree_file:={tree_path}", "-p", "tick_rate_hz:=10.0",
                                     "-p", "tree_topic_period:=0.0", *EXTRA], log_dir, env)
    try:
        return _watch(sim, executor, headless, timeout, out, tree_path, log_dir)
    finally:
        executor.stop()
        sim.stop()


def _watch(sim: Child, executor: Child, headless: bool, timeout: float, out: Any, tree_path: str,
           log_dir: str) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import BatteryState
    from std_msgs.msg import String

    from bt_ros.ros.process import close
    from bt_ros.ros.qos import latched_profile
    from bt_ros.watch import Screen

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"bt_ros_demo_{os.getpid()}")
    spinner = SingleThreadedExecutor()
    spinner.add_node(node)
    docs: list[dict[str, Any]] = []
    events: list[str] = []
    battery: list[float] = []
    latched = latched_profile()

    def on_tree(msg: Any) -> None:
        docs.append(json.loads(msg.data))

    def on_event(msg: Any) -> None:
        events.append(msg.data)

    def on_battery(msg: Any) -> None:
        battery.append(msg.percentage)

    node.create_subscription(String, "/bt_executor/tree", on_tree, latched)
    node.create_subscription(String, "/sim/events", on_event, 50)
    node.create_subscription(BatteryState, "/battery", on_battery, 10)
    screen = None if headless else Screen(out)
    started = time.monotonic()
    failures: list[tuple[str, str]] = []
    previous: dict[str, str] = {}
    last_line = ""
    result: dict[str, Any] | None = None
    try:
        if headless:
            print(f"bt_ros demo: simulated robot + bt_executor on {tree_path} (logs in {log_dir})", file=out, flush=True)
        while time.monotonic() - started < timeout:
            spinner.spin_once(timeout_sec=0.05)
            for child in (sim, executor):
                if child.proc.poll() is not None:
                    print(f"{child.name} exited early (status {child.proc.returncode}):\n{child.tail()}", file=sys.stderr)
                    return 1
            if not docs:
                continue
            doc = docs[-1]
            docs.clear()
            if doc.get("status") == "RUNNING":
                _collect_failures(doc.get("root"), previous, failures)
            elapsed = time.monotonic() - started
            level = f"{battery[-1]:.0%}" if battery else "--"
            if screen is not None:
                footer = [f"battery {level}   elapsed {elapsed:.1f} s   (Ctrl-C stops the demo)",
                          "robot: " + " | ".join(events[-4:])]
                screen.show(doc, footer)
            else:
                line = _status_line(doc)
                if line != last_line:
                    print(f"[{elapsed:5.1f} s] battery {level:>4}  {line}", file=out, flush=True)
                    last_line = line
            if doc.get("state") == "stopped" and doc.get("last_result"):
                result = doc
                break
    except KeyboardInterrupt:
        if screen is not None:
            screen.close()
        print("demo interrupted", file=out)
        return 130
    finally:
        if screen is not None:
            screen.close()
        close(spinner, node)
    if result is None:
        print(f"the mission did not finish within {timeout:g} s; executor log:\n{executor.tail()}", file=out)
        return 1
    print(_summary(result, time.monotonic() - started, failures, events), file=out, flush=True)
    return 0 if result.get("status") == "SUCCESS" else 1


def _status_line(doc: dict[str, Any]) -> str:
    running = doc.get("running") or []
    state = _machine_state(doc.get("root"))
    where = ", ".join(running) if running else doc.get("status", "")
    return (f"state {state}: " if state else "") + where


def _machine_state(item: dict[str, Any] | None) -> str:
    if not item:
        return ""
    return (item.get("extra") or {}).get("state", "")


#: Leaves whose FAILURE is an answer (a condition), not something that went wrong.
_CONDITIONS = ("check", "condition", "always_failure", "status_queue")


def _collect_failures(item: dict[str, Any] | None, previous: dict[str, str], out: list[tuple[str, str]]) -> None:
    """Actions that failed while the mission kept going: the failures it recovered from."""
    if not item:
        return
    path, status = item.get("path", ""), item.get("status", "")
    if (status == "FAILURE" and previous.get(path) != "FAILURE" and not item.get("children")
            and item.get("kind") not in _CONDITIONS):
        out.append((path, item.get("reason", "")))
    previous[path] = status
    for child in item.get("children") or []:
        _collect_failures(child, previous, out)


def _transitions(item: dict[str, Any] | None) -> list[str]:
    if not item:
        return []
    extra = item.get("extra") or {}
    text = extra.get("last_transitions", "")
    return [t.split(" at ")[0] for t in reversed(text.split("; "))] if text else []


def _why(reason: str) -> str:
    """The server's own words when a reason carries them ("... is false (grasp failed)")."""
    if reason.endswith(")") and " (" in reason:
        return reason[reason.rindex(" (") + 2:-1]
    return reason or "failed"


def _summary(doc: dict[str, Any], seconds: float, failures: list[tuple[str, str]], events: list[str]) -> str:
    status = doc.get("status")
    board = doc.get("blackboard") or {}
    transitions = _transitions(doc.get("root"))
    charged = sum(1 for t in transitions if t.startswith("nominal -> charging"))
    recovered = [f"{path.rsplit('/', 1)[-1]}: {_why(reason)}" for path, reason in failures]
    parts = [
        f"Mission {'complete' if status == 'SUCCESS' else 'FAILED'}: {doc.get('last_result')}.",
        f"The robot picked {board.get('picked', '?')} of {board.get('goal', '?')} objects in {seconds:.1f} s",
        f"and went to charge {charged} time{'s' if charged != 1 else ''} mid-mission.",
        f"State transitions: {', '.join(transitions) if transitions else 'none'}.",
        f"Failures recovered: {len(recovered)}" + (f" ({'; '.join(recovered)})." if recovered else "."),
    ]
    misses = sum(1 for e in events if e.startswith("grasp"))
    if misses:
        parts.append(f"The simulator reported {misses} missed or slipped grasp{'s' if misses != 1 else ''}.")
    return " ".join(parts)

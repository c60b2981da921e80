"""``bt_ros demo``: the simulated robot and a bt_executor on ``trees/demo.yaml``, with the
live tree in the terminal, and a summary when the mission ends.

Both run as child processes, exactly as a user would start them; this process only
watches (``~/tree``, ``battery``, the simulator's ``sim/events``). DDS stays on this
machine unless ROS_AUTOMATIC_DISCOVERY_RANGE is already set.

Isolation: the three processes share a namespace of their own, ``/bt_ros_demo_<pid>``
(the demo tree and the simulator use relative names only), so whatever else runs on
the domain, a leftover ``bt_executor`` or ``bt_ros_sim`` or another demo, neither
answers the demo's calls nor is watched in its place. A namespace rather than a domain
of its own: the demo stays on the user's domain, where ``bt_ros watch``, rqt and the
``ros2`` tools see it without any setting, and no domain ID has to be guessed free
(domains are few, and another one may be a robot's). Only ``/diagnostics`` is shared,
as it is meant to be.

The children run in their own process group, so a terminal's Ctrl-C reaches this
process only, which stops them in order; SIGINT, SIGTERM and SIGHUP all do that
(each child gets SIGINT or SIGTERM, which it handles cleanly; SIGKILL after a grace
period), and on Linux a child also gets SIGTERM if this process dies without doing so.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from types import FrameType
from typing import Any

from bt_ros.paths import PackagePathError, resolve_package_url

DEFAULT_TREE = "package://bt_ros/trees/demo.yaml"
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
#: Exit statuses (as bt_ros's other commands).
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
#: Seconds a child has to stop after its signal before it is killed.
GRACE = 10.0
#: How many ~/tree snapshots the demo's subscription holds until it takes them (it takes
#: every one, in order: under load the log would otherwise skip short states).
TREE_DEPTH = 1000


def sim_arguments(speed: float) -> list[str]:
    args = []
    for key, value in SIM_PARAMS.items():
        if key in _TIMES:
            value = value / speed
        elif key in _RATES:
            value = value * speed
        args += ["-p", f"{key}:={value!r}" if isinstance(value, float) else f"{key}:={value}"]
    return args


def demo_namespace() -> str:
    """The namespace of this run's simulator, executor and viewer node."""
    return f"/bt_ros_demo_{os.getpid()}"


def watch_command(namespace: str) -> str:
    """What a user types in another terminal to watch this run."""
    return f"bt_ros watch {namespace}/bt_executor"


def _own_group_and_parent_death() -> None:  # pragma: no cover - runs in the child, before exec
    """In the child: a process group of its own (a terminal's Ctrl-C reaches only the demo,
    which stops the children in order), and on Linux SIGTERM when the demo dies."""
    os.setpgid(0, 0)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


class Child:
    """A child process with its output in a log file; stopped with a signal, then killed."""

    def __init__(self, name: str, argv: list[str], log_dir: str, env: dict[str, str]) -> None:
        self.name = name
        self.log_path = os.path.join(log_dir, f"{name}.log")
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(argv, stdout=self.log, stderr=subprocess.STDOUT, env=env,
                                     preexec_fn=_own_group_and_parent_death)

    def signal(self, signum: int) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signum)
            except ProcessLookupError:
                pass

    def wait(self, deadline: float) -> int | None:
        """Wait until ``deadline`` (monotonic), then kill; the exit status."""
        try:
            self.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)
        self.log.close()
        return self.proc.returncode

    def tail(self, lines: int = 15) -> str:
        self.log.flush()
        with open(self.log_path, errors="replace") as f:
            return "".join(f.readlines()[-lines:])


def stop_children(children: list[Child], signum: int = signal.SIGINT, grace: float = GRACE) -> None:
    """Signal every child at once, then wait for all of them (SIGKILL after ``grace`` s).

    The children stop cleanly on SIGINT and SIGTERM only, so SIGHUP is passed on as SIGTERM.
    """
    forward = signal.SIGTERM if signum == signal.SIGHUP else signum
    for child in children:
        child.signal(forward)
    deadline = time.monotonic() + grace
    for child in children:
        child.wait(deadline)


class Signals:
    """SIGINT, SIGTERM and SIGHUP noted (not raised) while the demo runs; restored after."""

    HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, Any] = {}

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self.received is None:
            self.received = signum

    def __enter__(self) -> Signals:
        for s in self.HANDLED:
            try:
                self._previous[s] = signal.signal(s, self._on_signal)
            except ValueError:  # not the main thread: the caller handles signals
                break
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def check_tree(tree: str) -> tuple[str | None, int]:
    """The tree's path, or (None, exit status) after saying on stderr why it cannot run.

    Checked before anything starts, so a typo does not wait out the mission's timeout.
    """
    from bt_ros.diagnostics import TreeLoadError
    from bt_ros.loader import load_file

    try:
        path = resolve_package_url(tree) if tree.startswith("package://") else os.path.abspath(tree)
    except PackagePathError as exc:
        print(f"bt_ros demo: {exc}", file=sys.stderr)
        return None, EXIT_USAGE
    if not os.path.isfile(path):
        print(f"bt_ros demo: no tree file {tree}" + ("" if os.path.exists(path) else " (no such file)"),
              file=sys.stderr)
        return None, EXIT_USAGE
    try:
        loaded = load_file(path, library=True)
    except TreeLoadError as exc:
        for d in exc.errors:
            print(" ".join(str(d).split()), file=sys.stderr)
        return None, EXIT_FAILED
    if loaded is None:
        print(f"{path}: a library of subtrees (for include:), with no 'root:' to run", file=sys.stderr)
        return None, EXIT_FAILED
    return path, EXIT_OK


def run_demo(headless: bool = False, speed: float = 1.0, timeout: float = 180.0,
             tree: str = DEFAULT_TREE, out: Any = sys.stdout, keep_logs: bool = False, web: bool = False) -> int:
    """Run the mission; 0 when it succeeds, 1 when it fails, 2 for a tree that is not there,
    128 + N when signal N stopped it. ``web``: also serve the live page (bt_ros web) and say where."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    tree_path, status = check_tree(tree)
    if tree_path is None:
        return status
    env = os.environ.copy()
    namespace = demo_namespace()
    ns_args = ["-r", f"__ns:={namespace}"]
    log_dir = tempfile.mkdtemp(prefix="bt_ros_demo_")
    python = sys.executable
    children: list[Child] = []
    try:
        with Signals() as signals:
            children.append(Child("bt_ros_sim", [python, "-m", "bt_ros.sim.robot", "--ros-args", *ns_args,
                                                 *sim_arguments(speed)], log_dir, env))
            children.append(Child("bt_executor", [python, "-m", "bt_ros.ros.executor", "--ros-args", *ns_args,
                                                  "-p", f"tree_file:={tree_path}", "-p", "tick_rate_hz:=10.0",
                                                  "-p", "tree_topic_period:=0.0", "-p", "autostart:=false",
                                                  *EXTRA], log_dir, env))
            view = None
            try:
                if web:
                    from bt_ros.web.server import Background

                    view = Background([f"{namespace}/bt_executor"])
                status = _watch(children[0], children[1], signals, headless, timeout, out, tree_path,
                                namespace, log_dir if keep_logs else None, view.url if view is not None else None)
            finally:
                if view is not None:
                    view.close()
                stop_children(children, signals.received or signal.SIGINT)
        if signals.received is not None:
            name = signal.Signals(signals.received).name
            print("demo interrupted" if signals.received == signal.SIGINT else f"demo stopped by {name}",
                  file=out, flush=True)
            status = 128 + signals.received
    finally:
        for child in children:
            if not child.log.closed:  # only if stopping itself failed
                child.log.close()
        if keep_logs:
            print(f"logs kept in {log_dir}", file=out, flush=True)
        else:
            shutil.rmtree(log_dir, ignore_errors=True)
    return status


def _watch(sim: Child, executor: Child, signals: Signals, headless: bool, timeout: float, out: Any,
           tree_path: str, namespace: str, kept_logs: str | None, web_url: str | None = None) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import BatteryState
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from bt_ros.ros.process import close
    from bt_ros.ros.qos import latched_profile
    from bt_ros.watch import Screen

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"bt_ros_demo_{os.getpid()}", namespace=namespace)
    spinner = SingleThreadedExecutor()
    spinner.add_node(node)
    docs: list[dict[str, Any]] = []
    events: list[str] = []
    battery: list[float] = []

    taken = [0]  # messages taken so far, to drain what is waiting without blocking

    def on_tree(msg: Any) -> None:
        taken[0] += 1
        docs.append(json.loads(msg.data))

    def on_event(msg: Any) -> None:
        taken[0] += 1
        events.append(msg.data)

    def on_battery(msg: Any) -> None:
        taken[0] += 1
        battery.append(msg.percentage)

    # Relative names: the demo's own simulator and executor, never another one on the domain.
    node.create_subscription(String, "bt_executor/tree", on_tree, latched_profile(depth=TREE_DEPTH))
    node.create_subscription(String, "sim/events", on_event, 50)
    node.create_subscription(BatteryState, "battery", on_battery, 10)
    # The executor waits for ~/start (autostart:=false) until this process hears both children,
    # so the log and the summary see the whole mission, however slow discovery is.
    start = node.create_client(Trigger, "bt_executor/start")
    start_call: Any = None
    screen = None if headless else Screen(out)
    begun = started = time.monotonic()  # the demo; the mission, from ~/start
    failures: list[tuple[str, str]] = []
    previous: dict[str, str] = {}
    last_line = ""
    result: dict[str, Any] | None = None
    watch_hint = f"watch it from another terminal: {watch_command(namespace)}"
    if web_url:
        watch_hint += f", or in the browser: {web_url}"
    try:
        if headless:
            where = f"; logs in {kept_logs}" if kept_logs else ""
            print(f"bt_ros demo: simulated robot + bt_executor on {tree_path} in namespace {namespace}{where}",
                  file=out, flush=True)
            print(watch_hint, file=out, flush=True)
        while time.monotonic() - begun < timeout and signals.received is None:
            spinner.spin_once(timeout_sec=0.05)
            if start_call is None and docs and battery and start.service_is_ready():
                start_call = start.call_async(Trigger.Request())
                started = time.monotonic()
            elif start_call is not None and start_call.done() and not start_call.result().success:
                print(f"bt_executor did not start: {start_call.result().message}", file=sys.stderr)
                return EXIT_FAILED
            for _ in range(100):  # take whatever else is waiting, without blocking
                before = taken[0]
                spinner.spin_once(timeout_sec=0.0)
                if taken[0] == before:
                    break
            batch, docs[:] = list(docs), []
            for doc in batch:  # every snapshot, in order: the log must not depend on the load
                if doc.get("status") == "RUNNING":
                    _collect_failures(doc.get("root"), previous, failures)
                if headless:
                    line = _status_line(doc)
                    if line != last_line:
                        elapsed = time.monotonic() - started
                        level = f"{battery[-1]:.0%}" if battery else "--"
                        print(f"[{elapsed:5.1f} s] battery {level:>4}  {line}", file=out, flush=True)
                        last_line = line
                if doc.get("state") == "stopped" and doc.get("last_result"):
                    result = doc
                    break
            if screen is not None and batch:
                level = f"{battery[-1]:.0%}" if battery else "--"
                footer = [f"battery {level}   elapsed {time.monotonic() - started:.1f} s   (Ctrl-C stops the demo)",
                          "robot: " + " | ".join(events[-4:]), watch_hint]
                screen.show(result or batch[-1], footer)
            if result is not None:
                break
            for child in (sim, executor):
                if child.proc.poll() is not None:
                    print(f"{child.name} exited early (status {child.proc.returncode}):\n{child.tail()}"
                          + ("" if kept_logs else "(rerun with --keep-logs to keep the full logs)"), file=sys.stderr)
                    return EXIT_FAILED
    finally:
        if screen is not None:
            screen.close()
        close(spinner, node)
    if signals.received is not None:
        return 128 + signals.received
    if result is None:
        print(f"the mission did not finish within {timeout:g} s; executor log:\n{executor.tail()}", file=out)
        return EXIT_FAILED
    print(_summary(result, time.monotonic() - started, failures, events), file=out, flush=True)
    return EXIT_OK if result.get("status") == "SUCCESS" else EXIT_FAILED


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

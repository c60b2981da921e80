"""The bt_executor ROS node under load: reaction latency, CPU at 100 Hz, memory.

What it measures
    The executor runs as users run it, a subprocess
    ``bt_executor --ros-args -p tree_file:=FILE -p tick_rate_hz:=RATE ...``; the
    driver (publisher, action server, probes) is a node in this script's process.

    1. Reaction latency. Tree (wrapped in ``retry: {attempts: -1}`` so a failed run
       starts again instead of finishing the tree)::

           reactive_sequence:
             - condition: {topic: estop_ok, type: std_msgs/msg/Bool, expr: "msg.data"}
             - action: {ros_action: work, type: test_msgs/action/Fibonacci,
                        goal: {order: 1}, timeout: 600}

       The driver runs the Fibonacci action server. It publishes estop_ok=True at
       ~20 Hz until a goal is accepted, waits a random 30-130 ms (so the False
       message lands at a random phase of the tick period), takes
       ``time.monotonic_ns()`` and publishes False. The server's ``cancel_callback``
       takes ``monotonic_ns()`` first thing. The latency is the difference: one
       pub->sub hop, the executor's wake-up and tick, the cancel request hop and the
       driver's own dispatch of it. Repeated N times (3 unrecorded warm-up
       repetitions first) for
         (a) tick_rate_hz 10, early ticks on (the default),
         (b) tick_rate_hz 10, ``-p early_ticks:=false`` (periodic ticking alone),
         (c) tick_rate_hz 100, early ticks on.
       Also recorded: "re-arm", the time from the first estop_ok=True of a
       repetition to the goal's acceptance at the server (a reaction too: a
       subscription hop, a tick and the goal request). In (b) it is phase-locked to
       the tick (the True follows a cancel sent at a tick), so it reads ~100 ms.

       Server designs (--server, a comma list runs each in turn): ``fast`` (default)
       spins bt_ros's LeanExecutor and skips rclpy's eager debug formatting of the
       cancel request (see quiet_cancel_server: the stamps are the same, the driver
       spends ~0.45 instead of ~0.9 ms of Python between its wake-up and the
       cancel_callback); ``single`` (the default until 2026-12-15) spins a
       SingleThreadedExecutor and holds an accepted goal without blocking (it is
       executed, and ends CANCELED, once cancelled); ``lean`` is ``single`` on
       LeanExecutor; ``multi`` spins a
       MultiThreadedExecutor with a ReentrantCallbackGroup and an execute callback
       that waits in a pool thread for the cancel. ``multi`` adds 1-5 ms (p90) and
       tails of 10-400 ms of its own to the cancel dispatch on this VM (measured
       against timestamps inside an instrumented executor), so it measures the
       driver more than the executor.

    2. CPU at 100 Hz on generated 1000-node trees whose every node is ticked on
       every tick (checked from the per-node statuses on /diagnostics):
         repeat    ``repeat: {count: -1, child: sequence: [action(topic tick,
                   std_msgs/msg/Empty), then check "x > 0" / always_success /
                   set {y: "x + 1"} in turn]}``
         reactive  ``reactive_sequence: [the same leaves, wait 10^6 s]``
       and on a 4-node repeat tree (the fixed cost of ticking at 100 Hz).
       After a 3 s warm-up (counted from the first /tick message), CPU over the
       window = utime+stime delta of /proc/<pid>/stat / SC_CLK_TCK / wall seconds,
       as % of one core (all threads). The driver timestamps every /tick receipt:
       achieved rate and period error (receipt interval - 10 ms; p50 signed, p99 and
       max of |error|). From the executor's last /diagnostics: achieved_rate_hz,
       tick_ms_last, tick_ms_worst (since start), overruns.

    3. Memory: VmRSS (and VmHWM) of the executor from /proc/<pid>/status at the end
       of each CPU run.

Isolation: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and ROS_STATIC_PEERS removed, so no
traffic leaves this machine; ROS_DOMAIN_ID is the script's own (60 + pid % 30, or
--domain). All of a run's nodes live in the namespace /bt_bench_<pid>, so other ROS
processes on the same domain cannot mix into the samples; the script lists any it
sees. Children inherit os.environ whole. Every wait has a timeout; every child is
stopped (SIGINT, then SIGKILL after 10 s) in a finally block.

Run (from the repository root):
    python bench/bench_executor.py                 # full run, ~3 min on the 2-core dev VM
    python bench/bench_executor.py --quick         # smoke test, < 90 s
    python bench/bench_executor.py --json executor.jsonl --domain 77

The Markdown tables go to stdout, progress to stderr; ``--json`` appends one meta
record, one record per measurement (with every sample) and one summary record.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import random
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parent.parent
# $BT_ROS_BENCH_ROOT: the checkout whose bt_ros the in-process parts (--only calls) import,
# for a before/after in one session (the executables of the other parts: --executor).
sys.path.insert(0, os.environ.get("BT_ROS_BENCH_ROOT") or str(ROOT))
from bench_trees import generated_tree  # noqa: E402  bench/bench_trees.py: also ticked in-process

from machine import cpu_model  # noqa: E402  bench/machine.py, beside this script

# Targets of the brief.
TARGET_REACTION_P99_MS = 2.0
TARGET_CPU_PCT = 5.0  # a 1000-node tree at 100 Hz, all of it
TARGET_FIXED_CPU_PCT = 2.5  # the 4-node tree at 100 Hz, with 100.0 Hz achieved and no tick lost
TARGET_RSS_MIB = 90.0
PERIODIC_REFERENCE_MS = 50.0  # mean latency expected from 10 Hz ticking alone

#: Every node of a run (the executor and the driver's) lives in this namespace, so the
#: run's topics and action (estop_ok, work, tick) and its executor's /diagnostics
#: status (named by the executor's fully qualified name) cannot mix with those of
#: other ROS processes that happen to share the domain ID.
NAMESPACE = f"/bt_bench_{os.getpid()}"
EXECUTOR_NAME = f"{NAMESPACE}/bt_executor"
FIXED_DIAG_KEYS = {
    "tree_file", "loaded_at", "state", "root", "running", "last_result", "runs", "ticks", "early_ticks",
    "tick_rate_hz", "achieved_rate_hz", "tick_ms_last", "tick_ms_worst", "overruns", "refused", "error",
    "loading", "waiting", "clock",
}


class BenchError(RuntimeError):
    """A measurement could not be made (the message says which and why)."""


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------
# Environment: must be settled before rclpy is imported
# --------------------------------------------------------------------------------------
def setup_env(domain: int | None) -> dict[str, str]:
    notes = {}
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        if "ROS_AUTOMATIC_DISCOVERY_RANGE" in os.environ:
            notes["ROS_AUTOMATIC_DISCOVERY_RANGE"] = f"was {os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']!r}, forced to LOCALHOST"
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if os.environ.pop("ROS_STATIC_PEERS", None) is not None:
        notes["ROS_STATIC_PEERS"] = "removed (peers off localhost are never contacted)"
    os.environ["ROS_DOMAIN_ID"] = str(domain if domain is not None else 60 + os.getpid() % 30)
    return notes


def load_ros() -> None:
    """Import rclpy and the message types into module globals (after setup_env)."""
    global rclpy, ActionServer, CancelResponse, GoalResponse, MultiThreadedExecutor
    global SingleThreadedExecutor, ReentrantCallbackGroup, SignalHandlerOptions
    global Bool, Empty, DiagnosticArray, Fibonacci, GoalEvent, RCLError, await_or_execute
    import rclpy  # noqa: F811
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: F811
    from rclpy.action import ActionServer, CancelResponse, GoalResponse  # noqa: F811
    from rclpy.action.server import GoalEvent  # noqa: F811
    from rclpy.callback_groups import ReentrantCallbackGroup  # noqa: F811
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor, await_or_execute  # noqa: F811
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.signals import SignalHandlerOptions  # noqa: F811
    from std_msgs.msg import Bool, Empty  # noqa: F811
    from test_msgs.action import Fibonacci  # noqa: F811
    RCLError = rclpy_implementation.RCLError


# --------------------------------------------------------------------------------------
# The executor subprocess
# --------------------------------------------------------------------------------------
EXECUTOR_OVERRIDE: list[str] = []


def executor_command() -> str:
    if EXECUTOR_OVERRIDE:
        return EXECUTOR_OVERRIDE[0]
    sibling = Path(sys.executable).with_name("bt_executor")
    if sibling.exists():
        return str(sibling)
    found = shutil.which("bt_executor")
    if not found:
        raise BenchError("bt_executor not found next to this Python nor on PATH (pip install -e '.[ros]')")
    return found


def _param_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # always with a '.', so ROS reads a double
    return str(value)


CHILDREN: list[ExecutorProc] = []


#: The bt_executor `executor` parameter values to run, in rotation (from --executor-type);
#: the first is the one the targets are checked on.
EXECUTOR_TYPES = ["lean"]


class ExecutorProc:
    """One bt_executor subprocess with its log file; stop() is idempotent."""

    def __init__(self, label: str, tree_path: str, params: dict[str, Any], log_dir: str,
                 executor_type: str | None = None, namespace: str = NAMESPACE) -> None:
        self.label = label
        self.executor_type = executor_type or EXECUTOR_TYPES[0]
        self.namespace = namespace
        self.log_path = os.path.join(log_dir, f"executor-{label}-{self.executor_type}.log")
        self.args = [executor_command(), "--ros-args", "-r", f"__ns:={namespace}", "-p", f"tree_file:={tree_path}"]
        for key, value in {**params, "executor": self.executor_type}.items():
            self.args += ["-p", f"{key}:={_param_text(value)}"]
        self._log = open(self.log_path, "w", encoding="utf-8")
        self.proc = subprocess.Popen(self.args, stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, env=os.environ.copy())
        self.pid = self.proc.pid
        CHILDREN.append(self)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def check_alive(self) -> None:
        if not self.alive():
            raise BenchError(f"executor {self.label} exited with {self.proc.returncode}:\n{self.tail()}")

    def tail(self, lines: int = 15) -> str:
        try:
            self._log.flush()
            with open(self.log_path, encoding="utf-8", errors="replace") as f:
                return "".join(f.readlines()[-lines:])
        except OSError:
            return "(no log)"

    def cpu_seconds(self) -> float:
        """utime + stime of the whole process (all threads), in seconds."""
        with open(f"/proc/{self.pid}/stat", encoding="ascii") as f:
            text = f.read()
        fields = text[text.rindex(")") + 2:].split()  # fields from 3 (state) on
        utime, stime = int(fields[11]), int(fields[12])  # fields 14 and 15
        return (utime + stime) / os.sysconf("SC_CLK_TCK")

    def thread_ns(self) -> dict[int, int]:
        """CPU time of each thread in ns (/proc/<pid>/task/<tid>/schedstat, finer than stat's ticks)."""
        out: dict[int, int] = {}
        for tid in os.listdir(f"/proc/{self.pid}/task"):
            try:
                with open(f"/proc/{self.pid}/task/{tid}/schedstat", encoding="ascii") as f:
                    out[int(tid)] = int(f.read().split()[0])
            except (OSError, ValueError, IndexError):
                pass
        return out

    def status_kib(self, key: str) -> int:
        with open(f"/proc/{self.pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
        raise BenchError(f"{key} not in /proc/{self.pid}/status")

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                log(f"executor {self.label} ignored SIGINT for 10 s; killing it")
                self.proc.kill()
                try:
                    self.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    pass
        if not self._log.closed:
            self._log.close()
        if self in CHILDREN:
            CHILDREN.remove(self)
        return self.proc.returncode


class Spinner:
    """An rclpy executor spinning its nodes in a daemon thread."""

    def __init__(self, executor: Any, nodes: list[Any]) -> None:
        self.executor = executor
        for node in nodes:
            executor.add_node(node)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.executor.spin()
        except Exception as exc:  # noqa: BLE001 - shutdown races
            if rclpy.ok():
                log(f"spinner stopped: {exc!r}")

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)


def wait_for(predicate: Callable[[], Any], timeout: float, what: str, proc: ExecutorProc | None = None,
             step: float = 0.02) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if proc is not None:
            proc.check_alive()
        if time.monotonic() >= deadline:
            extra = f"\nexecutor log tail:\n{proc.tail()}" if proc is not None else ""
            raise BenchError(f"timed out after {timeout:g} s waiting for {what}{extra}")
        time.sleep(step)


def diag_values(msg: Any) -> dict[str, str] | None:
    for status in msg.status:
        if status.name == EXECUTOR_NAME:
            return {kv.key: kv.value for kv in status.values}
    return None


def pct(values: list[float], q: float) -> float:
    """Percentile by linear interpolation (q in 0..100)."""
    xs = sorted(values)
    if not xs:
        return float("nan")
    k = (len(xs) - 1) * q / 100.0
    lo = int(k)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


# --------------------------------------------------------------------------------------
# 1. Reaction latency
# --------------------------------------------------------------------------------------
REACTION_TREE = """\
root:
  retry:
    name: keep_going
    attempts: -1
    child:
      reactive_sequence:
        name: guarded
        children:
          - condition: {name: estop_ok, topic: estop_ok, type: std_msgs/msg/Bool, expr: "msg.data"}
          - action: {name: work, ros_action: work, type: test_msgs/action/Fibonacci, goal: {order: 1}, timeout: 600}
"""


@dataclass
class ReactionConfig:
    key: str
    tick_rate_hz: float
    early_ticks: bool

    @property
    def label(self) -> str:
        return f"({self.key}) {self.tick_rate_hz:g} Hz, early ticks {'on' if self.early_ticks else 'off'}"


REACTION_CONFIGS = [
    ReactionConfig("a", 10.0, True),
    ReactionConfig("b", 10.0, False),
    ReactionConfig("c", 100.0, True),
]


SERVER_MODES = ("single", "lean", "fast", "multi")


def quiet_cancel_server(*args: Any, **kwargs: Any) -> Any:
    """An rclpy ActionServer whose cancel path skips one cost of rclpy's own: Jazzy's
    ``_execute_cancel_request`` formats the whole request for a debug log line before
    it looks at the level (``'...'.format(cancel_request)``: the repr of the goal id's
    numpy array, 0.2-0.9 ms of the driver's CPU per cancel on the dev VM). The rest is
    what rclpy does: process the request, ask ``cancel_callback``, mark the goal
    CANCELING, send the response. A C++ server (Nav2's) pays none of this."""

    class QuietCancelServer(ActionServer):  # type: ignore[misc, valid-type]
        async def _execute_cancel_request(self, request_header_and_message: Any) -> None:
            header, request = request_header_and_message
            with self._lock:
                response = self._handle.process_cancel_request(
                    request, self._action_type.Impl.CancelGoalService.Response)
            kept = []
            for info in response.goals_canceling:
                goal_handle = self._goal_handles.get(bytes(info.goal_id.uuid))
                if goal_handle is None:
                    continue
                verdict = await await_or_execute(self._cancel_callback, goal_handle)
                if verdict != CancelResponse.ACCEPT:
                    continue
                try:
                    goal_handle._update_state(GoalEvent.CANCEL_GOAL)
                except RCLError:  # it finished in the meantime: not canceling
                    continue
                kept.append(info)
            response.goals_canceling = kept
            try:
                self._handle.send_cancel_response(header, response)
            except RCLError:
                pass  # the client went away

    return QuietCancelServer(*args, **kwargs)


class ReactionDriver:
    """estop_ok publisher, the 'work' Fibonacci action server and a /diagnostics probe.

    Designs of the action server, chosen with --server:
      * ``single``: a SingleThreadedExecutor. An accepted goal is held
        (``handle_accepted_callback`` does not execute it yet); the cancel callback
        stamps the time and triggers a guard condition, whose callback then executes
        the goal, which ends CANCELED at once. Nothing ever blocks the one thread.
      * ``lean``: the same on bt_ros's LeanExecutor (less dispatch time in the driver).
      * ``fast`` (default): ``lean`` with :func:`quiet_cancel_server`'s cancel path.
      * ``multi``: a MultiThreadedExecutor (4 threads) with a ReentrantCallbackGroup;
        the goal executes at once and its execute callback waits (in a pool thread)
        until cancel is requested.
    For the tree both are the same: the goal is accepted and runs until cancelled.
    """

    def __init__(self, mode: str = "single") -> None:
        if mode not in SERVER_MODES:
            raise ValueError(mode)
        self.mode = mode
        self.node = rclpy.create_node("bench_driver", namespace=NAMESPACE)
        group = ReentrantCallbackGroup() if mode == "multi" else None
        self.pub = self.node.create_publisher(Bool, "estop_ok", 10)
        self.lock = threading.Lock()
        self.started = threading.Event()
        self.cancelled = threading.Event()
        self.started_ns = 0
        self.cancel_ns: int | None = None
        self.current: bytes | None = None
        self.goal_events: dict[bytes, threading.Event] = {}
        self.held: list[Any] = []  # single: accepted goals not executed yet
        self.cancel_seen: set[bytes] = set()
        self.goals = 0
        self.stray_cancels = 0
        self.stopping = False
        self.diag: dict[str, str] | None = None
        extra = {} if mode == "multi" else {"handle_accepted_callback": self._accepted}
        self.server = (quiet_cancel_server if mode == "fast" else ActionServer)(
            self.node, Fibonacci, "work",
            execute_callback=self._execute if mode == "multi" else self._execute_held,
            goal_callback=lambda _goal: GoalResponse.ACCEPT,
            cancel_callback=self._cancel,
            callback_group=group,
            **extra,
        )
        self.finisher = self.node.create_guard_condition(self._finish_held, callback_group=group)
        #: monotonic_ns when the driver's executor found a cancel request ready (its wait
        #: returned with it): splits the cancel hop into DDS + wake-up and the dispatch.
        self.cancel_ready_ns: list[int] = []
        is_ready = self.server.is_ready

        def stamped_is_ready(wait_set: Any) -> bool:
            ready = is_ready(wait_set)
            if self.server._is_cancel_request_ready:
                self.cancel_ready_ns.append(time.monotonic_ns())
            return ready

        self.server.is_ready = stamped_is_ready  # type: ignore[method-assign]
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10, callback_group=group)
        if mode in ("lean", "fast"):
            from bt_ros.ros.spin import LeanExecutor

            executor = LeanExecutor()
        else:
            executor = MultiThreadedExecutor(num_threads=4) if mode == "multi" else SingleThreadedExecutor()
        self.spinner = Spinner(executor, [self.node])

    def _on_diag(self, msg: Any) -> None:
        values = diag_values(msg)
        if values is not None:
            self.diag = values

    def _goal_started(self, goal_handle: Any) -> bytes:
        now = time.monotonic_ns()
        gid = bytes(goal_handle.goal_id.uuid)
        with self.lock:
            self.current = gid
            self.started_ns = now
            self.goals += 1
        self.started.set()
        return gid

    # -- single: hold the accepted goal, execute it only once it is cancelled ----------
    def _accepted(self, goal_handle: Any) -> None:
        self._goal_started(goal_handle)
        with self.lock:
            self.held.append(goal_handle)

    def _finish_held(self) -> None:
        with self.lock:
            ready = [g for g in self.held if g.is_cancel_requested or self.stopping]
            self.held = [g for g in self.held if g not in ready]
            # A cancel accepted a moment ago whose goal is not CANCELING yet: look again.
            again = any(bytes(g.goal_id.uuid) in self.cancel_seen for g in self.held)
        for goal_handle in ready:
            goal_handle.execute()  # runs _execute_held, which ends the goal
        if again:
            self.finisher.trigger()

    def _execute_held(self, goal_handle: Any) -> Any:
        gid = bytes(goal_handle.goal_id.uuid)
        with self.lock:
            self.goal_events.pop(gid, None)
            self.cancel_seen.discard(gid)
        try:
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
            else:
                goal_handle.abort()
        except Exception:  # noqa: BLE001 - the handle may already be gone at shutdown
            pass
        return Fibonacci.Result()

    # -- multi: execute at once, wait in a pool thread for the cancel ---------------
    def _execute(self, goal_handle: Any) -> Any:
        event = threading.Event()
        gid = bytes(goal_handle.goal_id.uuid)
        with self.lock:
            self.goal_events[gid] = event
        self._goal_started(goal_handle)
        # The cancel callback sets the event; the goal turns CANCELING right after it returns.
        deadline = None
        while not self.stopping and not goal_handle.is_cancel_requested:
            if event.wait(0.05):
                deadline = deadline or time.monotonic() + 2.0
                if time.monotonic() > deadline:
                    break
                time.sleep(0.0005)
        return self._execute_held(goal_handle)

    def _cancel(self, goal_handle: Any) -> Any:
        now = time.monotonic_ns()
        gid = bytes(goal_handle.goal_id.uuid)
        with self.lock:
            if gid == self.current and self.cancel_ns is None:
                self.cancel_ns = now
                self.cancelled.set()
            else:
                self.stray_cancels += 1
            event = self.goal_events.get(gid)
            self.cancel_seen.add(gid)
        if event is not None:
            event.set()
        if self.mode != "multi":  # single, lean, fast: the held goal ends now
            self.finisher.trigger()
        return CancelResponse.ACCEPT

    def arm(self, timeout: float, proc: ExecutorProc) -> float:
        """Publish estop_ok=True at ~20 Hz until a new goal executes; returns ms from the first True."""
        with self.lock:
            self.current = None
            self.cancel_ns = None
        self.cancelled.clear()
        self.started.clear()
        first = time.monotonic_ns()
        deadline = time.monotonic() + timeout
        while True:
            self.pub.publish(Bool(data=True))
            if self.started.wait(0.05):
                break
            proc.check_alive()
            if time.monotonic() > deadline:
                raise BenchError(f"no goal executing {timeout:g} s after estop_ok=True\n{proc.tail()}")
        with self.lock:
            return (self.started_ns - first) / 1e6

    def trip(self, timeout: float) -> tuple[int, int | None]:
        """Publish estop_ok=False; (publish ns, cancel-callback ns or None if none came)."""
        t0 = time.monotonic_ns()
        self.pub.publish(Bool(data=False))
        if not self.cancelled.wait(timeout):
            return t0, None
        with self.lock:
            return t0, self.cancel_ns

    def close(self) -> None:
        self.stopping = True
        with self.lock:
            events = list(self.goal_events.values())
        for event in events:
            event.set()
        if self.mode != "multi":  # single, lean, fast: the held goal ends now
            self.finisher.trigger()
            time.sleep(0.05)
        self.spinner.close()
        try:
            self.server.destroy()
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()


# --------------------------------------------------------------------------------------
# 1b. The publish leaf's own cost, in a process of its own per checkout (--only publish)
# --------------------------------------------------------------------------------------
PUBLISH_TREE = """\
blackboard: {who: world, other: 0}
root:
  sequence:
    name: main
    children:
      - action: {name: empty, topic: b_empty, type: std_msgs/msg/Empty}
      - action: {name: pose, topic: b_pose, type: geometry_msgs/msg/PoseStamped,
                 msg: {header: {frame_id: map}, pose: {position: {x: 1.5, y: -2.0}, orientation: {w: 1.0}}}}
      - action: {name: say, topic: b_say, type: std_msgs/msg/String, msg: {data: "hello ${who}"}}
"""
#: (row, leaf, what is written to the blackboard before each publish).
PUBLISH_CASES = [
    ("Empty, constant", "main/empty", None),
    ("PoseStamped, constant fields", "main/pose", None),
    ("String `hello ${who}`, blackboard unchanged", "main/say", None),
    ("String `hello ${who}`, another key written before each", "main/say", "other"),
    ("String `hello ${who}`, `who` changed before each", "main/say", "who"),
]
PUBLISH_CODE = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from bt_ros.ros.executor import BtExecutor
from bt_ros.ros.spin import LeanExecutor
context = Context()
rclpy.init(context=context)
node = BtExecutor(context=context, namespace=sys.argv[3], parameter_overrides=[
    Parameter("tree_file", value=sys.argv[2]), Parameter("autostart", value=False)])
executor = LeanExecutor(context=context)
executor.add_node(node)
deadline = time.monotonic() + 20
while node.tree is None and time.monotonic() < deadline:
    executor.spin_once(timeout_sec=0.05)
tree = node.tree
bb = tree.blackboard
out = {}
for label, path, key in json.loads(sys.argv[4]):
    leaf = tree.by_path[path]
    values = ["world", "mars"] if key == "who" else list(range(2))
    n = int(sys.argv[5])
    for i in range(200):
        if key: bb.set(key, values[i % 2])
        leaf.on_start()
    write = 0.0
    if key:  # the write alone, to subtract
        t = time.thread_time()
        for i in range(n): bb.set(key, values[i % 2])
        write = time.thread_time() - t
    t = time.thread_time()
    if key:
        for i in range(n):
            bb.set(key, values[i % 2])
            leaf.on_start()
    else:
        for i in range(n):
            leaf.on_start()
    out[label] = (time.thread_time() - t - write) / n * 1e6
executor.shutdown()
node.destroy_node()
rclpy.shutdown(context=context)
print(json.dumps(out))
"""


def run_publish_leaf(checkouts: list[str], rounds: int, calls: int, tmp: str) -> list[dict[str, Any]]:
    """µs of the executor thread's CPU per publish-leaf activation (``on_start``: build or
    reuse the message, rclpy publish; no subscriber), for each checkout in turn, interleaved
    over ``rounds``; the blackboard write of a row is timed apart and subtracted."""
    tree_path = os.path.join(tmp, "publish.yaml")
    Path(tree_path).write_text(PUBLISH_TREE, encoding="utf-8")
    cases = json.dumps(PUBLISH_CASES)
    samples: dict[str, dict[str, list[float]]] = {c: {} for c in checkouts}
    for _round in range(rounds):
        for checkout in checkouts:
            done = subprocess.run([sys.executable, "-c", PUBLISH_CODE, checkout, tree_path, NAMESPACE + "/publish",
                                   cases, str(calls)], capture_output=True, text=True, timeout=120,
                                  env=os.environ.copy())
            if done.returncode != 0:
                raise BenchError(f"publish leaf in {checkout} exited with {done.returncode}:\n{done.stderr[-2000:]}")
            for label, us in json.loads(done.stdout.strip().splitlines()[-1]).items():
                samples[checkout].setdefault(label, []).append(us)
    return [{"kind": "publish_leaf", "checkout": c, "row": label, "us": statistics.median(xs), "samples_us": xs}
            for c in checkouts for label, xs in samples[c].items()]


def publish_table(rows: list[dict[str, Any]], checkouts: list[str]) -> list[str]:
    head = " | ".join(f"`{c}` µs" for c in checkouts)
    out = [f"| publish leaf | {head} |" + (" after / before |" if len(checkouts) == 2 else ""),
           "|---|" + "---|" * (len(checkouts) + (len(checkouts) == 2))]
    for label, _path, _key in PUBLISH_CASES:
        us = [next(r["us"] for r in rows if r["checkout"] == c and r["row"] == label) for c in checkouts]
        ratio = f" {us[0] / us[1]:.2f}× |" if len(us) == 2 else ""
        out.append(f"| {label} | " + " | ".join(f"{u:.1f}" for u in us) + " |" + ratio)
    return out


#: --peer: bare rclpy doing the reaction tree's job (bench/reaction_peer.py), the floor of the chain.
PEER = str(Path(__file__).resolve().with_name("reaction_peer.py"))


def is_peer(executable: str) -> bool:
    return Path(executable).name == "reaction_peer.py"


def run_reaction(cfg: ReactionConfig, reps: int, warmup_reps: int, tmp: str, server: str = "single",
                 executor_type: str | None = None) -> dict[str, Any]:
    executor_type = executor_type or EXECUTOR_TYPES[0]
    tree_path = os.path.join(tmp, "reaction.yaml")
    Path(tree_path).write_text(REACTION_TREE, encoding="utf-8")
    params = {"tick_rate_hz": cfg.tick_rate_hz, "early_ticks": cfg.early_ticks}
    log(f"reaction {cfg.label}, executor:={executor_type}: starting bt_executor, {warmup_reps} warm-up + {reps} repetitions")
    driver = ReactionDriver(server)
    proc = None
    try:
        proc = ExecutorProc(f"reaction-{cfg.key}", tree_path, params, tmp, executor_type)
        latencies: list[float] = []
        rearm: list[float] = []
        stamps: list[tuple[int, int | None]] = []  # (publish ns, cancel ns), CLOCK_MONOTONIC
        lost = 0
        started = time.monotonic()
        for i in range(warmup_reps + reps):
            first = i == 0
            arm_ms = driver.arm(timeout=30.0 if first else 10.0, proc=proc)
            time.sleep(random.uniform(0.030, 0.130))
            t0, t1 = driver.trip(timeout=5.0)
            if i < warmup_reps:
                continue
            rearm.append(arm_ms)
            stamps.append((t0, t1))
            if t1 is None:
                lost += 1
                log(f"  repetition {i - warmup_reps}: no cancel request within 5 s")
            else:
                latencies.append((t1 - t0) / 1e6)
        elapsed = time.monotonic() - started
        # One last /diagnostics (status_period 1 s) for the executor's own counters.
        diag: dict[str, str] = {}
        if not is_peer(executor_command()):  # the peer has no tree and no /diagnostics
            seen = driver.diag
            wait_for(lambda: driver.diag is not seen, 3.0, "a /diagnostics message", proc)
            diag = dict(driver.diag or {})
        rss_kib = proc.status_kib("VmRSS")
    finally:
        if proc is not None:
            proc.stop()
        driver.close()
    if not latencies:
        raise BenchError(f"reaction {cfg.label}: no latency sample")
    res = {
        "kind": "reaction", "config": cfg.key, "label": cfg.label, "executor_type": executor_type,
        "tick_rate_hz": cfg.tick_rate_hz,
        "early_ticks": cfg.early_ticks, "reps": reps, "lost": lost, "samples_ms": latencies,
        "p50_ms": pct(latencies, 50), "p90_ms": pct(latencies, 90), "p99_ms": pct(latencies, 99),
        "max_ms": max(latencies), "mean_ms": statistics.fmean(latencies), "min_ms": min(latencies),
        "stamps_ns": stamps, "rearm_ms": rearm, "rearm_p50_ms": pct(rearm, 50), "rearm_p99_ms": pct(rearm, 99),
        "executor_ticks": int(diag.get("ticks", "0")), "executor_early_ticks": int(diag.get("early_ticks", "0")),
        "executor_tick_ms_worst": float(diag.get("tick_ms_worst", "nan")),
        "server": server, "executable": executor_command(), "driver_ready_ns": driver.cancel_ready_ns,
        "stray_cancels": driver.stray_cancels, "goals": driver.goals, "rss_mib": rss_kib / 1024.0,
        "wall_s": elapsed,
    }
    log(f"  p50 {res['p50_ms']:.2f} / p90 {res['p90_ms']:.2f} / p99 {res['p99_ms']:.2f} / max "
        f"{res['max_ms']:.2f} ms, mean {res['mean_ms']:.2f} ms, lost {lost}, {elapsed:.1f} s")
    return res


# --------------------------------------------------------------------------------------
# 2 and 3. CPU, tick jitter and memory at 100 Hz
# --------------------------------------------------------------------------------------
CPU_SHAPES = ("repeat", "reactive")


class TickProbe:
    """Timestamps /tick receipts and keeps the executor's latest /diagnostics."""

    def __init__(self) -> None:
        self.node = rclpy.create_node("bench_probe", namespace=NAMESPACE)
        self.receipts: list[int] = []
        self.diag: dict[str, str] | None = None
        self.diag_ns = 0
        self.node.create_subscription(Empty, "tick", self._on_tick, 100)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.spinner = Spinner(SingleThreadedExecutor(), [self.node])

    def _on_tick(self, _msg: Any) -> None:
        self.receipts.append(time.monotonic_ns())

    def _on_diag(self, msg: Any) -> None:
        values = diag_values(msg)
        if values is not None:
            self.diag, self.diag_ns = values, time.monotonic_ns()

    def next_diag(self, after_ns: int, timeout: float, proc: ExecutorProc) -> tuple[int, dict[str, str]]:
        wait_for(lambda: self.diag_ns > after_ns, timeout, "a /diagnostics message", proc)
        return self.diag_ns, dict(self.diag or {})

    def close(self) -> None:
        self.spinner.close()
        self.node.destroy_node()


def run_cpu(label: str, n_nodes: int, shape: str, rate_hz: float, warmup_s: float, duration_s: float,
            tmp: str, executor_type: str | None = None) -> dict[str, Any]:
    from bt_ros.loader import load_file

    tree_path = os.path.join(tmp, f"cpu-{shape}-{n_nodes}.yaml")
    Path(tree_path).write_text(generated_tree(n_nodes, shape), encoding="utf-8")
    loaded = load_file(tree_path)  # checks the file here, and counts its nodes
    nodes = len(loaded.nodes)
    del loaded
    executor_type = executor_type or EXECUTOR_TYPES[0]
    log(f"cpu {label}, executor:={executor_type}: {nodes}-node tree at {rate_hz:g} Hz, warm-up {warmup_s:g} s, "
        f"window {duration_s:g} s")
    probe = TickProbe()
    proc = None
    try:
        proc = ExecutorProc(f"cpu-{shape}-{n_nodes}", tree_path, {"tick_rate_hz": rate_hz}, tmp, executor_type)
        wait_for(lambda: probe.receipts, 30.0, "the first /tick message", proc)
        time.sleep(warmup_s)
        proc.check_alive()
        _, diag0 = probe.next_diag(0, 3.0, proc)
        diag0_ns = probe.diag_ns
        n0 = len(probe.receipts)
        threads0 = proc.thread_ns()
        cpu0, wall0, self0 = proc.cpu_seconds(), time.monotonic(), time.process_time()
        end = wall0 + duration_s
        while time.monotonic() < end:
            time.sleep(min(0.2, max(0.0, end - time.monotonic())))
            proc.check_alive()
        cpu1, wall1, self1 = proc.cpu_seconds(), time.monotonic(), time.process_time()
        threads1 = proc.thread_ns()
        n1 = len(probe.receipts)
        rss_kib, hwm_kib = proc.status_kib("VmRSS"), proc.status_kib("VmHWM")
        threads = proc.status_kib("Threads")
        diag1_ns, diag1 = probe.next_diag(int(wall1 * 1e9), 3.0, proc)
    finally:
        if proc is not None:
            proc.stop()
        probe.close()

    wall = wall1 - wall0
    stamps = probe.receipts[n0:n1]
    periods = [(b - a) / 1e6 for a, b in zip(stamps, stamps[1:])]
    nominal = 1000.0 / rate_hz
    errors = [p - nominal for p in periods]
    abs_err = [abs(e) for e in errors]
    # Per-node statuses (node extras such as "forever.runs" are other keys with other values).
    node_statuses = {k: v for k, v in diag1.items() if k not in FIXED_DIAG_KEYS
                     and v.split(":")[0] in ("IDLE", "RUNNING", "SUCCESS", "FAILURE")}
    visited = sum(1 for v in node_statuses.values() if not v.startswith("IDLE"))
    diag_span = (diag1_ns - diag0_ns) / 1e9
    # Ticks lost: the /tick messages the span between the first and the last receipt
    # should hold at the nominal rate, minus those received (a late tick is not lost).
    span_ticks = round((stamps[-1] - stamps[0]) / 1e9 * rate_hz) + 1 if len(stamps) > 1 else 0
    res = {
        "kind": "cpu", "label": label, "executor_type": executor_type, "executable": executor_command(), "shape": shape,
        "main_thread_cpu_pct": 100.0 * (threads1.get(proc.pid, 0) - threads0.get(proc.pid, 0)) / 1e9 / wall,
        "other_threads_cpu_pct": 100.0 * sum(v - threads0.get(t, 0) for t, v in threads1.items() if t != proc.pid) / 1e9 / wall,
        "ticks_lost": max(0, span_ticks - len(stamps)), "nodes": nodes, "tick_rate_hz": rate_hz,
        "warmup_s": warmup_s, "window_s": wall,
        "cpu_pct": 100.0 * (cpu1 - cpu0) / wall, "driver_cpu_pct": 100.0 * (self1 - self0) / wall,
        "ticks_received": len(stamps),
        "achieved_hz_topic": (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9) if len(stamps) > 1 else 0.0,
        "period_err_p50_ms": pct(errors, 50), "period_abs_err_p99_ms": pct(abs_err, 99),
        "period_abs_err_max_ms": max(abs_err) if abs_err else float("nan"),
        "diag_achieved_rate_hz": float(diag1.get("achieved_rate_hz", "nan")),
        "diag_rate_over_window_hz": (int(diag1["ticks"]) - int(diag0["ticks"])) / diag_span if diag_span > 0 else float("nan"),
        "tick_ms_last": float(diag1.get("tick_ms_last", "nan")),
        "tick_ms_worst": float(diag1.get("tick_ms_worst", "nan")),
        "overruns_total": int(diag1.get("overruns", "0")),
        "overruns_window": int(diag1.get("overruns", "0")) - int(diag0.get("overruns", "0")),
        "ticks_total": int(diag1.get("ticks", "0")),
        "node_statuses": len(node_statuses), "nodes_not_idle": visited,
        "root_status": diag1.get("root", ""),
        "rss_mib": rss_kib / 1024.0, "hwm_mib": hwm_kib / 1024.0, "threads": threads,
    }
    if visited != nodes:
        log(f"  warning: {visited} of {nodes} nodes were not IDLE after the last tick")
    log(f"  CPU {res['cpu_pct']:.1f}% of a core, {res['achieved_hz_topic']:.2f} Hz on /tick, "
        f"tick_ms_last {res['tick_ms_last']:.3f}, RSS {res['rss_mib']:.1f} MiB")
    return res


# --------------------------------------------------------------------------------------
# 5. Work per tick that does not depend on the machine's load (in this process)
# --------------------------------------------------------------------------------------
def run_calls(n_nodes: int, ticks: int, tmp: str) -> list[dict[str, Any]]:
    """Python function calls (cProfile's count) and rcl waits per tick, for each executor
    type, on a BtExecutor in this process (its own context) at 100 Hz. Unlike CPU %, these
    counts do not move with the load other processes put on the machine."""
    import cProfile
    import pstats

    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from bt_ros.ros import executor as executor_module
    from bt_ros.ros.executor import BtExecutor
    from bt_ros.ros.spin import LeanExecutor

    # As make_executor builds it (an older checkout, on PYTHONPATH for a before/after, has no service_period).
    lean_options = {"service_period": executor_module.SERVICE_PERIOD} if hasattr(executor_module, "SERVICE_PERIOD") else {}

    tree_path = os.path.join(tmp, f"calls-{n_nodes}.yaml")
    Path(tree_path).write_text(generated_tree(n_nodes, "repeat"), encoding="utf-8")
    out = []
    for kind in EXECUTOR_TYPES:
        context = Context()
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = BtExecutor(context=context, namespace=NAMESPACE + "/calls", parameter_overrides=[
            Parameter("tree_file", value=tree_path), Parameter("tick_rate_hz", value=100.0)])
        if kind == "events":
            from rclpy.experimental import EventsExecutor
            executor: Any = EventsExecutor(context=context)
        else:
            executor = (LeanExecutor(context=context, **lean_options) if kind == "lean"
                        else SingleThreadedExecutor(context=context))
        executor.add_node(node)
        try:
            deadline = time.monotonic() + 60.0
            warm = node.state.stats.count + 20
            while node.state.stats.count < warm and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.2)
            profile = cProfile.Profile()
            first = node.state.stats.count
            profile.enable()
            while node.state.stats.count < first + ticks and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.2)
            profile.disable()
            done = node.state.stats.count - first
            stats = pstats.Stats(profile)
            waits = sum(v[1] for k, v in stats.stats.items()  # type: ignore[attr-defined]
                        if k[2] == "<built-in method rclpy._rclpy_pybind11.wait>")
            report_ms = periodic_report_ms(node, executor)
        finally:
            node.shutdown_tree(executor, grace=0.1)
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
            rclpy.shutdown(context=context)
        if done <= 0:
            raise BenchError(f"calls ({kind}): the executor did not tick")
        res = {"kind": "calls", "executor_type": kind, "nodes": n_nodes, "ticks": done,
               "calls_per_tick": stats.total_calls / done,  # type: ignore[attr-defined]
               "waits_per_tick": waits / done, "report_ms": report_ms}
        log(f"calls {n_nodes} nodes, executor:={kind}: {res['calls_per_tick']:.0f} Python calls and "
            f"{res['waits_per_tick']:.2f} rcl waits per tick")
        out.append(res)
    return out


def periodic_report_ms(node: Any, executor: Any, reports: int = 20) -> float:
    """Thread CPU of one status-timer report (what ``status_period`` costs), median of
    ``reports``, with a /diagnostics subscriber in this process (a report is not built
    for nobody)."""
    sub = node.create_subscription(DiagnosticArray, "/diagnostics", lambda _m: None, 10)
    try:
        deadline = time.monotonic() + 5.0
        while node._diag_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        times = []
        for _ in range(reports):
            started = time.thread_time_ns()
            node._on_status_timer()
            times.append((time.thread_time_ns() - started) / 1e6)
        return sorted(times)[len(times) // 2]
    finally:
        node.destroy_subscription(sub)


# --------------------------------------------------------------------------------------
# 4. Many robots: one executor per namespace, as separate processes
# --------------------------------------------------------------------------------------
def pss_kib(pid: int) -> int:
    """Proportional set size (shared pages split between the processes that map them)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup", encoding="ascii") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


class FleetProbe:
    """Timestamps the /tick messages of every robot's namespace."""

    def __init__(self, namespaces: list[str]) -> None:
        self.node = rclpy.create_node("bench_fleet_probe", namespace=NAMESPACE)
        self.receipts: dict[str, list[int]] = {ns: [] for ns in namespaces}
        for ns in namespaces:
            self.node.create_subscription(Empty, f"{ns}/tick", lambda _m, ns=ns: self.receipts[ns].append(
                time.monotonic_ns()), 100)
        self.spinner = Spinner(SingleThreadedExecutor(), [self.node])

    def close(self) -> None:
        self.spinner.close()
        self.node.destroy_node()


def _fleet_window(procs: list[ExecutorProc], probe: FleetProbe, warmup_s: float, duration_s: float,
                  rate_hz: float) -> dict[str, Any]:
    namespaces = [p.namespace for p in procs]
    for proc in procs:
        wait_for(lambda ns=proc.namespace: probe.receipts[ns], 120.0, f"the first /tick of {proc.namespace}", proc)
    time.sleep(warmup_s)
    counts0 = {ns: len(probe.receipts[ns]) for ns in namespaces}
    cpu0, wall0 = sum(p.cpu_seconds() for p in procs), time.monotonic()
    end = wall0 + duration_s
    while time.monotonic() < end:
        time.sleep(min(0.2, max(0.0, end - time.monotonic())))
        for proc in procs:
            proc.check_alive()
    cpu1, wall1 = sum(p.cpu_seconds() for p in procs), time.monotonic()
    rates, lost = [], 0
    for ns in namespaces:
        stamps = probe.receipts[ns][counts0[ns]:]
        if len(stamps) > 1:
            span = (stamps[-1] - stamps[0]) / 1e9
            rates.append((len(stamps) - 1) / span)
            lost += max(0, round(span * rate_hz) + 1 - len(stamps))
        else:
            rates.append(0.0)
    wall = wall1 - wall0
    return {
        "robots": len(procs), "window_s": wall, "cpu_pct": 100.0 * (cpu1 - cpu0) / wall,
        "rss_mib": sum(p.status_kib("VmRSS") for p in procs) / 1024.0,
        "pss_mib": sum(pss_kib(p.pid) for p in procs) / 1024.0,
        "min_hz": min(rates), "max_hz": max(rates), "ticks_lost": lost,
    }


def run_fleet(robots: int, n_nodes: int, rate_hz: float, warmup_s: float, duration_s: float, tmp: str,
              executor_type: str | None = None) -> dict[str, Any]:
    """One robot, then ``robots`` at once (each its own bt_executor process and namespace,
    the same generated tree): total CPU and memory of both, and what one more robot adds."""
    executor_type = executor_type or EXECUTOR_TYPES[0]
    tree_path = os.path.join(tmp, f"fleet-{n_nodes}.yaml")
    Path(tree_path).write_text(generated_tree(n_nodes, "repeat"), encoding="utf-8")
    namespaces = [f"{NAMESPACE}/robot_{i}" for i in range(robots)]
    log(f"fleet, executor:={executor_type}: 1 then {robots} executors, {n_nodes}-node tree at {rate_hz:g} Hz, "
        f"warm-up {warmup_s:g} s, window {duration_s:g} s")
    probe = FleetProbe(namespaces)
    procs: list[ExecutorProc] = []
    try:
        params = {"tick_rate_hz": rate_hz}
        procs.append(ExecutorProc("fleet-0", tree_path, params, tmp, executor_type, namespaces[0]))
        one = _fleet_window(procs, probe, warmup_s, duration_s, rate_hz)
        log(f"  1 robot: CPU {one['cpu_pct']:.1f}% of a core, PSS {one['pss_mib']:.1f} MiB, "
            f"RSS {one['rss_mib']:.1f} MiB, {one['min_hz']:.2f} Hz")
        for i in range(1, robots):
            procs.append(ExecutorProc(f"fleet-{i}", tree_path, params, tmp, executor_type, namespaces[i]))
        many = _fleet_window(procs, probe, warmup_s, duration_s, rate_hz)
        log(f"  {robots} robots: CPU {many['cpu_pct']:.1f}% of a core, PSS {many['pss_mib']:.1f} MiB, "
            f"RSS {many['rss_mib']:.1f} MiB, {many['min_hz']:.2f}..{many['max_hz']:.2f} Hz, {many['ticks_lost']} lost")
    finally:
        for proc in procs:
            proc.stop()
        probe.close()
    extra = max(1, robots - 1)
    return {
        "kind": "fleet", "executor_type": executor_type, "nodes": n_nodes, "tick_rate_hz": rate_hz,
        "one": one, "many": many,
        "per_more_robot": {key: (many[key] - one[key]) / extra for key in ("cpu_pct", "rss_mib", "pss_mib")},
    }


def foreign_nodes(wait_s: float = 1.5) -> list[str]:
    """ROS nodes of other processes visible on this domain (they share its DDS traffic)."""
    node = rclpy.create_node("bench_look", namespace=NAMESPACE)
    try:
        time.sleep(wait_s)  # discovery
        names = [f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()]
    finally:
        node.destroy_node()
    return sorted(n for n in names if not n.startswith(NAMESPACE + "/"))


# --------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------


def git_head() -> str:
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain"], capture_output=True,
                               text=True, timeout=10).stdout.strip()
        return head + (" (working tree modified)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine_info(env_notes: dict[str, str]) -> dict[str, Any]:
    from importlib import metadata

    def version(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "?"

    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            mem_gib = int(f.readline().split()[1]) / 1024 / 1024
    except (OSError, ValueError, IndexError):
        mem_gib = float("nan")
    return {
        "kind": "meta",
        "cpu": cpu_model(),
        "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "mem_gib": round(mem_gib, 1),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "kernel": platform.release(),
        "rclpy": version("ros_jazzy_rclpy"),
        "rmw": os.environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp (default)",
        "bt_ros_head": git_head(),
        "domain_id": os.environ["ROS_DOMAIN_ID"],
        "discovery_range": os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"],
        "loadavg_start": os.getloadavg(),
        "env_notes": env_notes,
        "started_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
    }


def _f(x: float, digits: int = 2) -> str:
    return "–" if x != x else f"{x:.{digits}f}"


def verdict(ok: bool) -> str:
    return "**PASS**" if ok else "**FAIL**"


def fleet_table(fleets: list[dict]) -> list[str]:
    out = ["", f"**4. Many robots**: one bt_executor process per namespace, the {fleets[0]['nodes']}-node repeat tree "
           f"at {fleets[0]['tick_rate_hz']:g} Hz each (window {fleets[0]['many']['window_s']:.0f} s after the warm-up)", "",
           "| executor | robots | CPU % of a core, all | CPU per robot | VmRSS sum MiB | PSS sum MiB | "
           "achieved Hz min / max | ticks lost |", "|---|---|---|---|---|---|---|---|"]
    for f in fleets:
        for w in (f["one"], f["many"]):
            out.append(f"| {f['executor_type']} | {w['robots']} | {w['cpu_pct']:.1f} | {w['cpu_pct'] / w['robots']:.2f} | "
                       f"{w['rss_mib']:.0f} | {w['pss_mib']:.0f} | {w['min_hz']:.2f} / {w['max_hz']:.2f} | "
                       f"{w['ticks_lost']} |")
        more = f["per_more_robot"]
        out.append(f"| {f['executor_type']} | one more robot | +{more['cpu_pct']:.2f} | | +{more['rss_mib']:.1f} | "
                   f"+{more['pss_mib']:.1f} | | |")
    return out


def peer_lines(reactions: list[dict]) -> list[str]:
    """Each executor row against the --peer row of the same configuration, executor type and
    server (the same driver and stamps, one run): what bt_ros adds to the chain's floor."""
    out = []
    for r in reactions:
        if is_peer(str(r.get("executable", ""))):
            continue
        peer = next((p for p in reactions if is_peer(str(p.get("executable", ""))) and p["config"] == r["config"]
                     and p["executor_type"] == r["executor_type"] and p["server"] == r["server"]), None)
        if peer is None:
            continue
        parts = [f"{q} {r[f'{q}_ms']:.2f} vs {peer[f'{q}_ms']:.2f} ms ({r[f'{q}_ms'] / peer[f'{q}_ms']:.2f}×)"
                 for q in ("p50", "p90", "p99")]
        out.append(f"- {r['label']}, {r['executor_type']}, --server {r['server']}, {r['executable']} against the "
                   f"bare-rclpy peer: {'; '.join(parts)}")
    return [""] + out if out else []


def report(meta: dict[str, Any], reactions: list[dict], cpus: list[dict], args: argparse.Namespace,
           wall_s: float, errors: list[str], fleets: list[dict] | None = None,
           callrows: list[dict] | None = None) -> tuple[str, dict[str, Any]]:
    out: list[str] = []
    out.append(f"Machine: {meta['cpu']} ({meta['cpus']} CPUs), {meta['mem_gib']} GiB, kernel {meta['kernel']} | "
               f"{meta['python']} | rclpy {meta['rclpy']}, {meta['rmw']} | bt_ros HEAD {meta['bt_ros_head']} | "
               f"ROS_DOMAIN_ID {meta['domain_id']}, discovery LOCALHOST | 1-min load avg at start / end "
               f"{meta['loadavg_start'][0]:.2f} / {os.getloadavg()[0]:.2f} | "
               f"other nodes on the domain: {len(meta.get('foreign_nodes', []))} | {'--quick' if args.quick else 'full run'}, {wall_s:.0f} s")
    summary: list[dict[str, Any]] = []
    if reactions:
        out.append("")
        out.append("**1. Reaction latency**: estop_ok=False published → cancel request at the action server "
                   f"(ms; {reactions[0]['reps'] if reactions else 0} repetitions per row after 3 warm-up ones)")
        out.append("")
        out.append("| config | executor | p50 | p90 | p99 | max | mean | lost | re-arm p50 / p99 | executor ticks (early) | "
                   "target | result |")
        out.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
        several = len({r.get("executable") for r in reactions}) > 1
        for r in reactions:
            who = f"{r['executor_type']}, --server {r['server']}" + (f", {r['executable']}" if several else "")
            if r["executor_type"] != EXECUTOR_TYPES[0] or r is not next(
                    x for x in reactions if x["config"] == r["config"] and x["executor_type"] == r["executor_type"]):
                target, result = "–", "–"
            elif r["config"] == "a":
                target = f"p99 < {TARGET_REACTION_P99_MS:g} ms"
                ok = r["p99_ms"] < TARGET_REACTION_P99_MS and r["lost"] == 0
                result = verdict(ok)
                summary.append({"target": f"reaction p99 < {TARGET_REACTION_P99_MS:g} ms (10 Hz, early ticks, "
                                          f"executor:={r['executor_type']})",
                                "measured": f"{r['p99_ms']:.2f} ms", "pass": ok})
            elif r["config"] == "b":
                target = f"reference: ~{PERIODIC_REFERENCE_MS:g} ms mean"
                ok = 0.7 * PERIODIC_REFERENCE_MS <= r["mean_ms"] <= 1.3 * PERIODIC_REFERENCE_MS
                result = "as expected" if ok else "differs"
            else:
                target, result = "–", "–"
            out.append(f"| {r['label']} | {who} | {_f(r['p50_ms'])} | {_f(r['p90_ms'])} | {_f(r['p99_ms'])} | "
                       f"{_f(r['max_ms'])} | {_f(r['mean_ms'])} | {r['lost']} | {_f(r['rearm_p50_ms'])} / "
                       f"{_f(r['rearm_p99_ms'])} | {r['executor_ticks']} ({r['executor_early_ticks']}) | "
                       f"{target} | {result} |")
        out.extend(peer_lines(reactions))
    if cpus:
        out.append("")
        out.append("**2–3. CPU, tick period and memory of the executor at 100 Hz** "
                   f"(window {cpus[0]['window_s']:.0f} s after a {cpus[0]['warmup_s']:g} s warm-up)" if cpus else
                   "**2–3. CPU and memory**: not measured")
        out.append("")
        out.append("| tree | executor | nodes visited / nodes | CPU % of a core (Python thread + the others) | "
                   "achieved Hz: /tick receipts / diag "
                   "achieved_rate_hz | ticks lost | period err p50 / abs p99 / abs max ms | tick_ms last / worst | "
                   "overruns window / total | VmRSS (VmHWM) MiB | driver CPU % |")
        out.append("|---|---|---|---|---|---|---|---|---|---|---|")
        several_exe = len({c.get("executable") for c in cpus}) > 1
        for c in cpus:
            who = c["executor_type"] + (f", {c['executable']}" if several_exe else "")
            out.append(f"| {c['label']} | {who} | {c['nodes_not_idle']} / {c['nodes']} | "
                       f"{_f(c['cpu_pct'], 1)} ({_f(c['main_thread_cpu_pct'], 2)} + {_f(c['other_threads_cpu_pct'], 2)}) | "
                       f"{_f(c['achieved_hz_topic'])} / {_f(c['diag_achieved_rate_hz'])} | "
                       f"{c['ticks_lost']} | "
                       f"{_f(c['period_err_p50_ms'], 3)} / {_f(c['period_abs_err_p99_ms'])} / {_f(c['period_abs_err_max_ms'])} | "
                       f"{_f(c['tick_ms_last'], 3)} / {_f(c['tick_ms_worst'], 3)} | "
                       f"{c['overruns_window']} / {c['overruns_total']} | {_f(c['rss_mib'], 1)} ({_f(c['hwm_mib'], 1)}) | "
                       f"{_f(c['driver_cpu_pct'], 1)} |")
    checked = [c for c in cpus if c["executor_type"] == EXECUTOR_TYPES[0]
               and c.get("executable") == cpus[0].get("executable")]  # the first --executor
    for c in checked:
        if c["nodes"] >= 100:
            summary.append({"target": f"CPU ≤ {TARGET_CPU_PCT:g}% of one core at 100 Hz ({c['label']}, "
                                      f"executor:={c['executor_type']})",
                            "measured": f"{c['cpu_pct']:.1f}%", "pass": c["cpu_pct"] <= TARGET_CPU_PCT})
        else:
            ok = (c["cpu_pct"] <= TARGET_FIXED_CPU_PCT and c["ticks_lost"] == 0
                  and round(c["achieved_hz_topic"], 1) == c["tick_rate_hz"])
            summary.append({"target": f"CPU ≤ {TARGET_FIXED_CPU_PCT:g}% of one core at 100 Hz, 100.0 Hz, no tick lost "
                                      f"({c['label']}, executor:={c['executor_type']})",
                            "measured": f"{c['cpu_pct']:.1f}%, {c['achieved_hz_topic']:.2f} Hz, "
                                        f"{c['ticks_lost']} lost", "pass": ok})
    for c in checked:
        summary.append({"target": f"VmRSS < {TARGET_RSS_MIB:g} MiB ({c['label']})",
                        "measured": f"{c['rss_mib']:.1f} MiB", "pass": c["rss_mib"] < TARGET_RSS_MIB})
    if fleets:
        out.extend(fleet_table(fleets))
    if callrows:
        out += ["", "**5. Work per tick, independent of load** (repeat tree at 100 Hz, BtExecutor in the "
                "benchmark's process; cProfile's count of Python function calls, and calls of rcl's wait)", "",
                "| tree nodes | executor | Python calls per tick | rcl waits per tick | ticks | "
                "status report (/diagnostics, ~/tree check), CPU ms |", "|---|---|---|---|---|---|"]
        out += [f"| {c['nodes']} | {c['executor_type']} | {c['calls_per_tick']:.0f} | {c['waits_per_tick']:.2f} | "
                f"{c['ticks']} | {_f(c.get('report_ms', float('nan')), 2)} |" for c in callrows]
    out.append("")
    out.append("**Targets**")
    out.append("")
    out.append("| target | measured | result |")
    out.append("|---|---|---|")
    for s in summary:
        out.append(f"| {s['target']} | {s['measured']} | {verdict(s['pass'])} |")
    for e in errors:
        out.append(f"| (not measured) {e.splitlines()[0]} | – | **FAIL** |")
    missed = [s["target"] for s in summary if not s["pass"]] + errors
    out.append("")
    if not summary and not errors:
        out.append("No target is checked in this part.")
    else:
        out.append("All targets met." if not missed else f"Missed: {'; '.join(m.splitlines()[0] for m in missed)}.")
    return "\n".join(out), {"kind": "summary", "targets": summary, "errors": errors, "wall_s": wall_s}


# --------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="30 repetitions, 5 s CPU windows (< 90 s)")
    ap.add_argument("--json", metavar="FILE", help="append JSON-lines records to FILE")
    ap.add_argument("--domain", type=int, help="ROS_DOMAIN_ID (default 60 + pid %% 30)")
    ap.add_argument("--reps", type=int, help="reaction repetitions per configuration (default 200, --quick 30)")
    ap.add_argument("--cpu-seconds", type=float, help="CPU window per tree (default 20, --quick 5)")
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds of ticking before the CPU window (3)")
    ap.add_argument("--nodes", type=int, default=1000, help="size of the generated CPU tree (1000)")
    ap.add_argument("--server", default="fast", metavar="MODE[,MODE...]",
                    help="design of the driver's action server: single, lean, fast, multi (see ReactionDriver; "
                    "default fast); a comma list runs every reaction row with each in turn")
    ap.add_argument("--only", choices=("reaction", "cpu", "fleet", "calls", "publish"),
                    help="run one part only; 'fleet' (many robots) and 'calls' (Python calls and rcl waits "
                    "per tick, in this process) run only when asked for")
    ap.add_argument("--configs", default="abc", help="reaction configurations to run (default abc)")
    ap.add_argument("--peer", action="store_true", help="reaction: after each row's executables, the same row "
                    "with bench/reaction_peer.py (bare rclpy, no tree: cancels in the subscription callback) "
                    "on the same executor type and driver, the floor of the chain")
    ap.add_argument("--before", metavar="CHECKOUT", help="--only publish: also measure this checkout "
                    "(e.g. a `git worktree add` of an older commit), interleaved with this one")
    ap.add_argument("--robots", type=int, default=10, help="--only fleet: executors at once (10)")
    ap.add_argument("--fleet-rate", type=float, default=10.0, help="--only fleet: tick rate of each (10 Hz)")
    ap.add_argument("--executor", metavar="PATH[,PATH...]", help="executable to run instead of the venv's "
                    "bt_executor (e.g. an instrumented wrapper; it gets the same --ros-args); a comma list runs "
                    "every reaction and CPU row with each in turn (e.g. an old checkout's; the targets are checked on the "
                    "first), the other parts with the first ($BT_ROS_BENCH_ROOT picks the checkout of --only calls)")
    ap.add_argument("--keep-logs", action="store_true", help="keep the executor logs and tree files")
    ap.add_argument("--executor-type", default="lean", metavar="TYPE[,TYPE...]",
                    help="bt_executor's `executor` parameter (lean, single, events); a comma list runs every "
                    "row on each in turn, interleaved, and checks the targets on the first (default lean)")
    ap.add_argument("--rounds", type=int, default=1, help="repeat the CPU rows this many times (interleaved)")
    args = ap.parse_args(argv)
    kinds = [k.strip() for k in args.executor_type.split(",") if k.strip()]
    if not kinds or any(k not in ("lean", "single", "events") for k in kinds):
        ap.error("--executor-type takes lean, single or events (comma-separated)")
    EXECUTOR_TYPES[:] = kinds
    args.servers = [m.strip() for m in args.server.split(",") if m.strip()]
    if not args.servers or any(m not in SERVER_MODES for m in args.servers):
        ap.error(f"--server takes {', '.join(SERVER_MODES)} (comma-separated)")
    if args.domain is not None and not 0 <= args.domain <= 101:
        ap.error("--domain must be 0..101")
    if args.reps is None:
        args.reps = 30 if args.quick else 200
    if args.cpu_seconds is None:
        args.cpu_seconds = 5.0 if args.quick else 20.0
    if args.nodes < 4:
        ap.error("--nodes must be at least 4")
    if not 2 <= args.robots <= 30:
        ap.error("--robots must be 2..30")
    return args


def main_publish(args: argparse.Namespace) -> int:
    checkouts = [str(ROOT)] + ([str(Path(args.before).resolve())] if args.before else [])
    tmp = tempfile.mkdtemp(prefix="bt_ros_bench_publish_")
    try:
        rows = run_publish_leaf(checkouts, max(args.rounds, 3), 5000, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"Python {platform.python_version()} | CPU: {cpu_model()} | {max(args.rounds, 3)} interleaved rounds × "
          "5000 activations, medians; thread CPU time per activation, blackboard write subtracted\n")
    print("\n".join(publish_table(rows, checkouts)))
    if args.json:
        with open(args.json, "a", encoding="utf-8") as f:
            for record in rows:
                f.write(json.dumps(record) + "\n")
    return 0


def _on_sigterm(signum: int, _frame: Any) -> None:
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    env_notes = setup_env(args.domain)
    if args.only == "publish":  # its own processes, one per checkout; no ROS in this one
        return main_publish(args)
    executables: list[str | None] = [e.strip() for e in (args.executor or "").split(",") if e.strip()] or [None]
    if executables[0]:
        EXECUTOR_OVERRIDE.append(executables[0])
    load_ros()
    signal.signal(signal.SIGTERM, _on_sigterm)
    meta = machine_info(env_notes)
    log(f"ROS_DOMAIN_ID={meta['domain_id']}, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, "
        f"bt_executor = {executor_command()}")
    tmp = tempfile.mkdtemp(prefix="bt_ros_bench_executor_")
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    meta["namespace"] = NAMESPACE
    meta["foreign_nodes"] = foreign_nodes()
    if meta["foreign_nodes"]:
        log(f"warning: {len(meta['foreign_nodes'])} ROS node(s) of other processes share ROS_DOMAIN_ID "
            f"{meta['domain_id']} ({', '.join(meta['foreign_nodes'][:5])}); this run's names are kept apart "
            f"under {NAMESPACE}, but their traffic shares the machine (use --domain N for a quiet domain)")
    started = time.monotonic()
    reactions: list[dict] = []
    cpus: list[dict] = []
    fleets: list[dict] = []
    callrows: list[dict] = []
    errors: list[str] = []
    ok = False
    try:
        if args.only in (None, "reaction"):
            for cfg in [c for c in REACTION_CONFIGS if c.key in args.configs]:
                # interleaved: each configuration runs on every type, server and executable in turn
                peer: list[str | None] = [PEER] if args.peer else []
                for kind, server, exe in [(k, m, e) for k in EXECUTOR_TYPES for m in args.servers
                                          for e in executables + peer]:
                    EXECUTOR_OVERRIDE[:] = [exe] if exe else []
                    try:
                        reactions.append(run_reaction(cfg, args.reps, 3, tmp, server, kind))
                    except BenchError as exc:
                        log(f"reaction {cfg.label} ({kind}, --server {server}) failed: {exc}")
                        errors.append(f"reaction {cfg.label} ({kind}, --server {server}): {exc}")
            EXECUTOR_OVERRIDE[:] = [executables[0]] if executables[0] else []
        if args.only in (None, "cpu"):
            runs = [(f"repeat root, {args.nodes} nodes", args.nodes, "repeat"),
                    (f"reactive root, {args.nodes} nodes", args.nodes, "reactive"),
                    ("repeat root, 4 nodes", 4, "repeat")]
            for _round in range(args.rounds):
                for label, n, shape in runs:
                    for kind, exe in [(k, e) for k in EXECUTOR_TYPES for e in executables]:
                        EXECUTOR_OVERRIDE[:] = [exe] if exe else []  # interleaved with the other executables
                        try:
                            cpus.append(run_cpu(label, n, shape, 100.0, args.warmup, args.cpu_seconds, tmp, kind))
                        except BenchError as exc:
                            log(f"cpu {label} ({kind}) failed: {exc}")
                            errors.append(f"cpu {label} ({kind}): {exc}")
        if args.only == "calls":
            for n in (4, args.nodes):
                try:
                    callrows.extend(run_calls(n, 300 if n < 100 else 100, tmp))
                except BenchError as exc:
                    errors.append(str(exc))
        if args.only == "fleet":
            for kind in EXECUTOR_TYPES:
                try:
                    fleets.append(run_fleet(args.robots, args.nodes, args.fleet_rate, args.warmup,
                                            args.cpu_seconds, tmp, kind))
                except BenchError as exc:
                    log(f"fleet ({kind}) failed: {exc}")
                    errors.append(f"fleet ({kind}): {exc}")
        wall = time.monotonic() - started
        text, summary = report(meta, reactions, cpus, args, wall, errors, fleets, callrows)
        print(text, flush=True)
        if args.json:
            with open(args.json, "a", encoding="utf-8") as f:
                for record in [meta, *reactions, *cpus, *fleets, *callrows, summary]:
                    f.write(json.dumps(record) + "\n")
        ok = not errors and all(s["pass"] for s in summary["targets"])
        log(f"done in {wall:.0f} s")
    finally:
        for child in list(CHILDREN):
            child.stop()
        if rclpy.ok():
            rclpy.shutdown()
        if args.keep_logs or errors:
            log(f"executor logs and trees kept in {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # children were stopped in main's finally block
        print("interrupted", file=sys.stderr)
        sys.exit(130)

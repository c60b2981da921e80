"""The ``bt_executor`` node: loads a tree file, ticks it on a ROS timer, reports on
/diagnostics and ~/tree, and swaps trees at run time.

Threading model: one SingleThreadedExecutor runs the tick timer and every ROS
callback (subscriptions, service responses, action results, parameter changes,
control services) on one thread, so the tree and its blackboard are never touched
concurrently and need no locks. No callback blocks: leaves start work and return,
and replies arrive as callbacks that at most request an early tick.

Phases, kept apart: *load* (parse and validate the file, import message types: no
ROS objects), *bind* (create publishers, subscriptions and clients: never blocks),
*run* (ticks). A tree that fails to load never replaces the running one.
"""
from __future__ import annotations

import heapq
import json
import sys
import time
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node as RosNode
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bt_ros.diagnostics import TreeLoadError
from bt_ros.loader import load_file
from bt_ros.node import Context
from bt_ros.ros.binding import RosBinding
from bt_ros.ros.process import StopOnSignal, close, spin_until_stopped, wants_help
from bt_ros.ros.status_report import ExecutorState, TickStats, diagnostic_values, headline, snapshot
from bt_ros.status import RUNNING, Status
from bt_ros.tree import Tree

ON_FINISH = ("stop", "restart")
#: Pending tick deadlines kept at most (stale ones of halted nodes only cost a tick).
MAX_DEADLINES = 10_000
#: Seconds after a swap before entities the new tree does not use are destroyed, so
#: the cancel requests the old tree just sent are on the wire first.
CLEANUP_DELAY = 2.0


def _describe(text: str, lo: float | None = None, hi: float | None = None, read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None and hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


def _summary(exc: TreeLoadError, limit: int = 5) -> str:
    lines = [str(d) for d in exc.errors[:limit]]
    more = len(exc.errors) - limit
    if more > 0:
        lines.append(f"... and {more} more")
    return f"{len(exc.errors)} error(s): " + " | ".join(lines)


class BtExecutor(RosNode):
    """A ROS node that runs one behavior tree at a time."""

    def __init__(self, node_name: str = "bt_executor", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p("tree_file", "", _describe("Tree file: a path, or package://PKG/path. Setting it at run time loads the new tree; an invalid one is refused and the old one keeps running."))
        p("tick_rate_hz", 10.0, _describe("Periodic tick rate.", 0.1, 1000.0))
        p("autostart", True, _describe("Start ticking as soon as the tree is loaded (else wait for ~/start)."))
        p("on_finish", "stop", _describe("When the root finishes: 'stop' keeps the final status and stops ticking; 'restart' starts a new run on the next tick."))
        p("status_period", 1.0, _describe("Longest gap between two /diagnostics messages, seconds.", 0.05, 60.0))
        p("early_ticks", True, _describe("Tick at once when a reply, result or message flips a condition, instead of waiting for the next period."))
        p("early_tick_min_interval", 0.002, _describe("Shortest gap between two ticks caused by early-tick requests, seconds (rate limit).", 0.0, 1.0))
        p("tree_topic_period", 0.1, _describe("Shortest gap between two ~/tree snapshots, seconds (published only on change).", 0.0, 10.0))
        p("diagnostics_node_statuses", True, _describe("List every node's status by path in the /diagnostics values."))
        p("executor", "single", _describe("rclpy executor: 'single' (SingleThreadedExecutor) or 'events' (rclpy.experimental.EventsExecutor, less CPU per callback; experimental in Jazzy). Read at start.", read_only=True))

        self._clock_ros = self.get_clock()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.binding = RosBinding(self, self.now_s, self.request_tick)
        self.tree: Tree | None = None
        self.pending: tuple[Tree, str] | None = None
        self.state = ExecutorState(
            name=self.get_fully_qualified_name(),
            tree_file="",
            running=False,
            tick_rate_hz=self._param("tick_rate_hz"),
            stats=TickStats(window_start=self.now_s()),
        )
        self._last_headline: tuple[Any, ...] = ()
        self._last_diag = 0.0
        self._early_wanted = False
        self._early_enabled = bool(self._param("early_ticks"))
        self._early_min = float(self._param("early_tick_min_interval"))
        self._tree_period = float(self._param("tree_topic_period"))
        if self._param("on_finish") not in ON_FINISH:
            self.get_logger().error(f"on_finish must be one of {', '.join(ON_FINISH)}, got {self._param('on_finish')!r}; using 'stop'")
            self.set_parameters([Parameter("on_finish", value="stop")])
        self._last_tick_wall = 0.0
        self._ticking = False
        self._last_tree_check = -1e9
        self._tree_signature: Any = None
        self._retry_timer: Any = None
        #: Clock times at which a node wants a tick (timers, timeouts), soonest first.
        self._deadlines: list[float] = []
        self._deadline_timer: Any = None
        self._deadline_armed_for: float | None = None
        self._cleanup_at: float | None = None
        self.shutdown_requested = False

        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
        self._tree_pub = self.create_publisher(String, "~/tree", latched)
        self.create_service(Trigger, "~/start", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_service(Trigger, "~/reload", self._srv_reload)
        self._tick_timer = self.create_timer(1.0 / self.state.tick_rate_hz, self._on_timer)
        self._status_timer = self.create_timer(self._param("status_period"), self._on_status_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        path = self._param("tree_file")
        if path:
            self._load_and_swap(path, initial=True)
        else:
            self.get_logger().error("no tree to run: set the tree_file parameter (--ros-args -p tree_file:=/path/tree.yaml)")
        self.publish_status(force=True)

    # -- small helpers --------------------------------------------------------------
    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value

    def now_s(self) -> float:
        """ROS time in seconds: the clock every leaf and decorator of the tree reads."""
        return self._clock_ros.now().nanoseconds * 1e-9

    # -- loading and swapping ---------------------------------------------------------
    def _load(self, path: str) -> Tree:
        tree = load_file(path)
        for warning in tree.warnings:
            self.get_logger().warning(str(warning))
        return tree

    def _load_and_swap(self, path: str, initial: bool = False) -> tuple[bool, str]:
        try:
            tree = self._load(path)
        except TreeLoadError as exc:
            reason = f"tree_file {path!r}: {_summary(exc)}"
            for d in exc.errors:
                self.get_logger().error(str(d))
            self.state.refused = reason
            if self.tree is not None:
                self.get_logger().error(f"refused the new tree; still running {self.state.tree_file}")
            self.publish_status(force=True)
            return False, reason
        if initial or self.tree is None:
            self._install(tree, path)
        else:
            self.pending = (tree, path)  # swapped at the next tick boundary
        return True, f"loaded {path} ({len(tree.nodes)} nodes)"

    def _install(self, tree: Tree, path: str) -> None:
        """Halt and unbind the old tree (its goals cancelled), bind the new one."""
        old = self.tree
        if old is not None:
            old.halt()
            old.unbind()
        self.binding.begin()
        tree.bind(Context(clock=self.now_s, blackboard=tree.blackboard, logger=self.get_logger(),
                          request_tick=self.request_tick, request_tick_at=self.request_tick_at,
                          ros=self.binding))
        self._cleanup_at = self.now_wall() + CLEANUP_DELAY
        self.tree = tree
        self.state.tree_file = path
        self.state.refused = ""
        self.state.last_result = ""
        self.state.stopped_by = ""
        self.state.running = bool(self._param("autostart")) if old is None else self.state.running or bool(self._param("autostart"))
        self.get_logger().info(f"loaded {path}: {len(tree.nodes)} nodes" + ("" if self.state.running else " (waiting for ~/start)"))
        self.publish_status(force=True)

    @staticmethod
    def now_wall() -> float:
        return time.monotonic()

    # -- ticking ------------------------------------------------------------------------
    def _on_timer(self) -> None:
        self._tick(early=False)

    def request_tick(self) -> None:
        """Ask for a tick as soon as the rate limit allows (from ROS callbacks).

        Called from a callback on the executor thread, it ticks right there when the rate
        limit allows (saving a round through the wait set); otherwise, or when a tick is
        in progress, a one-shot timer brings the tick as soon as the limit allows.
        """
        if not self._early_enabled:
            return
        wait = self._early_min - (self.now_wall() - self._last_tick_wall)
        if not self._ticking and wait <= 0:
            self._tick(early=True)
            return
        if self._early_wanted:
            return
        self._early_wanted = True
        # A one-shot steady-clock timer rather than a guard condition: the EventsExecutor
        # supports no guard conditions.
        self._retry_timer = self.create_timer(max(wait, 1e-4), self._on_retry_timer, clock=self._steady)

    def request_tick_at(self, when: float) -> None:
        """Ask for a tick at ROS time ``when`` (a wait ends, a timeout expires)."""
        if not self._early_enabled or len(self._deadlines) > MAX_DEADLINES:
            return
        heapq.heappush(self._deadlines, when)
        self._arm_deadline()

    def _arm_deadline(self) -> None:
        """Keep one timer, for the soonest deadline still ahead."""
        if not self._deadlines:
            return
        soonest = self._deadlines[0]
        if self._deadline_timer is not None:
            if self._deadline_armed_for is not None and self._deadline_armed_for <= soonest:
                return
            self.destroy_timer(self._deadline_timer)
        self._deadline_armed_for = soonest
        self._deadline_timer = self.create_timer(max(soonest - self.now_s(), 1e-4), self._on_deadline)

    def _on_deadline(self) -> None:
        if self._deadline_timer is not None:
            self.destroy_timer(self._deadline_timer)
        self._deadline_timer = self._deadline_armed_for = None
        now = self.now_s()
        due = False
        while self._deadlines and self._deadlines[0] <= now + 1e-6:
            heapq.heappop(self._deadlines)
            due = True
        if due:
            self.request_tick()
        self._arm_deadline()

    def _on_retry_timer(self) -> None:
        if self._retry_timer is not None:
            self.destroy_timer(self._retry_timer)
            self._retry_timer = None
        if self._early_wanted:
            self._early_wanted = False
            self._tick(early=True)

    def _tick(self, early: bool) -> None:
        if self._ticking:  # a callback fired inside a tick asked again: do it next
            self.request_tick()
            return
        self._early_wanted = False
        self._ticking = True
        try:
            if self.pending is not None:
                tree, path = self.pending
                self.pending = None
                self._install(tree, path)
            tree = self.tree
            if tree is None or not self.state.running:
                return
            self._last_tick_wall = self.now_wall()
            started = time.perf_counter()
            status = tree.tick()
            if status is not RUNNING:
                self._finished(tree, status)
            self.publish_status()
            # The whole callback counts (tick and status reports): that is what the period must hold.
            self.state.stats.record(time.perf_counter() - started, 1.0 / self.state.tick_rate_hz, early)
        finally:
            self._ticking = False

    def _finished(self, tree: Tree, status: Status) -> None:
        self.state.runs += 1
        if status is Status.FAILURE:
            cause = tree.failure()
            self.state.last_result = f"FAILURE at {cause[0]}: {cause[1]}" if cause else "FAILURE"
            self.get_logger().error(f"tree finished: {self.state.last_result}")
        else:
            self.state.last_result = "SUCCESS"
            self.get_logger().info("tree finished: SUCCESS")
        if self._param("on_finish") == "stop":
            self.state.running = False

    def halt(self, why: str) -> None:
        """Halt the tree (goals cancelled, requests withdrawn) and stop ticking."""
        if self.tree is not None:
            self.tree.halt()
        self.state.running = False
        self.state.stopped_by = why
        self.publish_status(force=True)

    # -- status -------------------------------------------------------------------------
    def _on_status_timer(self) -> None:
        now = self.now_s()
        self.state.stats.roll_window(now)
        if self._cleanup_at is not None and self.now_wall() >= self._cleanup_at:
            self._cleanup_at = None
            self.binding.retain_used()
        self.publish_status(force=True)

    def publish_status(self, force: bool = False) -> None:
        tree = self.tree
        level, message = headline(tree, self.state)
        key = (level, message, self.state.running)
        if force or key != self._last_headline:
            self._last_headline = key
            status = DiagnosticStatus(level=level, name=self.state.name, message=message, hardware_id=self.state.name)
            status.values = [KeyValue(key=k, value=v) for k, v in
                             diagnostic_values(tree, self.state, bool(self._param("diagnostics_node_statuses")))]
            array = DiagnosticArray(status=[status])
            array.header.stamp = self._clock_ros.now().to_msg()
            self._diag_pub.publish(array)
        self._publish_tree(force)

    def _publish_tree(self, force: bool) -> None:
        """Publish ~/tree when something a viewer would see changed, at most every period.

        A cheap signature (statuses, blackboard revision, executor state) decides; the
        JSON is built only when it moved, and not at all while nobody subscribes (the
        latched last snapshot still reaches late joiners, and the next check refreshes it).
        """
        now = self.now_wall()
        if not force:
            if now - self._last_tree_check < self._tree_period or self._tree_pub.get_subscription_count() == 0:
                return
        self._last_tree_check = now
        tree = self.tree
        statuses = None if tree is None else tree.statuses()
        signature = (
            id(tree), self.state.running, self.state.last_result, self.state.refused,
            None if tree is None else (tree.blackboard.revision, tuple(statuses.values())),  # type: ignore[union-attr]
        )
        if signature == self._tree_signature and not force:
            return
        self._tree_signature = signature
        doc = snapshot(tree, self.state, statuses)
        stats = self.state.stats
        doc["stats"] = {"ticks": stats.count, "achieved_rate_hz": round(stats.achieved_hz, 2),
                        "tick_ms_last": round(stats.last_ms, 3), "tick_ms_worst": round(stats.worst_ms, 3),
                        "overruns": stats.overruns, "early_ticks": stats.early}
        self._tree_pub.publish(String(data=json.dumps(doc, ensure_ascii=False)))

    # -- control services ---------------------------------------------------------------
    def _srv_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.tree is None:
            response.success, response.message = False, self.state.refused or "no tree loaded"
        elif self.state.running:
            response.success, response.message = True, "already running"
        else:
            self.state.running = True
            self.state.stopped_by = ""
            self.state.last_result = ""
            response.success, response.message = True, f"started {self.state.tree_file}"
            self.request_tick()
        self.publish_status(force=True)
        return response

    def _srv_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.tree is None:
            response.success, response.message = False, "no tree loaded"
            return response
        running = sum(1 for n in self.tree.nodes if n.status is RUNNING)
        self.halt("by ~/stop")
        response.success, response.message = True, f"stopped; halted {running} running node(s)"
        return response

    def _srv_reload(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        path = self._param("tree_file")
        if not path:
            response.success, response.message = False, "tree_file is not set"
            return response
        ok, message = self._load_and_swap(path)
        if ok and self.pending is not None and not self.state.running:
            tree, p = self.pending  # not ticking: nothing to wait for
            self.pending = None
            self._install(tree, p)
        response.success, response.message = ok, message
        return response

    # -- parameters -----------------------------------------------------------------------
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for param in params:
            name, value = param.name, param.value
            if name == "on_finish" and value not in ON_FINISH:
                return SetParametersResult(successful=False, reason=f"on_finish must be one of {', '.join(ON_FINISH)}, got {value!r}")
        for param in params:
            name, value = param.name, param.value
            if name == "tree_file":
                if not value:
                    return SetParametersResult(successful=False, reason="tree_file may not be empty")
                ok, message = self._load_and_swap(value)
                if not ok:
                    return SetParametersResult(successful=False, reason=message)
                if self.pending is not None and not self.state.running:
                    tree, p = self.pending
                    self.pending = None
                    self._install(tree, p)
            elif name == "tick_rate_hz":
                self.state.tick_rate_hz = float(value)
                self.destroy_timer(self._tick_timer)
                self._tick_timer = self.create_timer(1.0 / float(value), self._on_timer)
            elif name == "status_period":
                self.destroy_timer(self._status_timer)
                self._status_timer = self.create_timer(float(value), self._on_status_timer)
            elif name == "early_ticks":
                self._early_enabled = bool(value)
            elif name == "early_tick_min_interval":
                self._early_min = float(value)
            elif name == "tree_topic_period":
                self._tree_period = float(value)
        return SetParametersResult(successful=True)

    # -- shutdown ------------------------------------------------------------------------
    def shutdown_tree(self, executor: SingleThreadedExecutor, grace: float = 1.0) -> None:
        """Halt the tree, then keep spinning briefly so cancel requests go out and answers come in."""
        running = self.tree is not None and self.tree.root.status is RUNNING
        self.halt("shutting down")
        if running:
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
        if self.tree is not None:
            self.tree.unbind()
        self.binding.destroy_all()


USAGE = """usage: bt_executor --ros-args -p tree_file:=TREE.yaml [-p NAME:=VALUE ...] [--params-file FILE]

Runs a bt_ros behavior tree as a ROS 2 node (also: ros2 run bt_ros bt_executor ...).
TREE may be a path or package://PKG/path. Parameters (ros2 param describe shows each):
  tree_file, tick_rate_hz (10), autostart (true), on_finish (stop|restart), status_period (1.0),
  early_ticks (true), early_tick_min_interval (0.002), tree_topic_period (0.1),
  diagnostics_node_statuses (true), executor (single|events), use_sim_time
Publishes /diagnostics and ~/tree; services ~/start, ~/stop, ~/reload (std_srvs/Trigger).
Watch it with: ros2 topic echo /diagnostics, or bt_ros watch"""


def make_executor(node: BtExecutor) -> Any:
    """The executor the ``executor`` parameter names (both run every callback on one thread)."""
    kind = node.get_parameter("executor").value
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind != "single":
        node.get_logger().error(f"executor must be 'single' or 'events', got {kind!r}; using 'single'")
    return SingleThreadedExecutor()


def main(args: list[str] | None = None) -> int:
    """Console script ``bt_executor``: ``bt_executor --ros-args -p tree_file:=tree.yaml``."""
    argv = args if args is not None else sys.argv
    if wants_help(argv):
        print(USAGE)
        return 0
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = BtExecutor()
    executor = make_executor(node)
    executor.add_node(node)

    try:
        with StopOnSignal() as stop:
            spin_until_stopped(executor, stop)
            node.get_logger().info("shutting down: halting the tree")
            node.shutdown_tree(executor)
    finally:
        close(executor, node)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

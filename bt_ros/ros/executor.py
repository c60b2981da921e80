"""The ``bt_executor`` node: loads a tree file, ticks it on a ROS timer, reports on
/diagnostics and ~/tree, and swaps trees at run time.

Threading model: one executor thread runs the tick timer and every ROS callback
(subscriptions, service responses, action results, parameter changes, control
services), so the tree and its blackboard are never touched concurrently and need no
locks. No callback blocks: leaves start work and return, and replies arrive as
callbacks that at most request an early tick. The one exception to "one thread" is
loading a new tree file at run time: a worker thread parses and validates it (no ROS
objects), and the executor thread picks the result up and swaps it in at a tick
boundary (see :mod:`bt_ros.ros.tree_slot`).

When to tick is decided by :class:`bt_ros.scheduler.TickScheduler`; this node turns
its answers into timers. Nothing that happens inside a tick (a plugin raising, text
that cannot be encoded) reaches the executor's spin: the run ends with ERROR, the
tree is halted, and the node stays up.
"""
from __future__ import annotations

import copy
import json
import math
import os
import sys
import time
import traceback
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node as RosNode
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bt_ros.bounds import encodable
from bt_ros.node import Context, Node, mark_may_run
from bt_ros.ros.binding import RosBinding
from bt_ros.ros.diagnostics_wire import DiagnosticsEncoder
from bt_ros.ros.groot2 import PARAMETERS as GROOT2_PARAMETERS
from bt_ros.ros.groot2 import start_groot2
from bt_ros.ros.observers import Observers
from bt_ros.ros.periodic import Periodic
from bt_ros.ros.process import StopOnSignal, close, spin_until_stopped, wants_help
from bt_ros.ros.qos import latched_profile
from bt_ros.ros.recording_observer import PARAMETERS as RECORDING_PARAMETERS
from bt_ros.ros.recording_observer import start_recording
from bt_ros.ros.spin import LeanExecutor
from bt_ros.ros.status_report import (
    ExecutorState,
    RepeatFilter,
    TickStats,
    clock_text,
    diagnostic_values,
    headline,
    snapshot,
)
from bt_ros.ros.tree_slot import DEFAULT_TIMEOUT, Outcome, TreeSlot, default_allowed_dirs, shorten
from bt_ros.scheduler import TickScheduler
from bt_ros.status import FAILURE, RUNNING, SKIPPED, SUCCESS
from bt_ros.tree import Tree

ON_FINISH = ("stop", "restart")
EXECUTORS = ("lean", "single", "events")
#: Seconds after a swap before entities the new tree does not use are destroyed, so
#: the cancel requests the old tree just sent are on the wire first.
CLEANUP_DELAY = 2.0
#: How often the executor thread looks for the outcome of a load in flight (seconds).
LOAD_POLL_PERIOD = 0.02
#: With executor:=lean, the longest a request to one of the node's services (parameters,
#: ~/start, ~/stop, ~/reload) waits before the executor looks: services are then left
#: out of most waits at high tick rates (10 of the ~14 handles a wait holds).
SERVICE_PERIOD = 0.05
#: Seconds by which the status report of an early tick follows it (with ``executor:=lean``):
#: long enough for the cancel or goal request the tick sent to reach its server first.
REPORT_DELAY = 0.002
#: Errors of a refused tree written to the log (the rest are counted).
MAX_LOGGED_ERRORS = 50
#: With use_sim_time, ROS time standing still for this many tick periods (and at least
#: CLOCK_STALL_MIN_S seconds: /clock comes in steps) means nothing publishes /clock, or
#: the simulator is paused: nothing ticks, and /diagnostics says so.
CLOCK_STALL_PERIODS = 3
CLOCK_STALL_MIN_S = 1.0
#: Identical "tree finished" lines (on_finish:=restart with a tree that fails at once):
#: the first is logged, then at most one per this many seconds with the count.
REPEAT_LOG_INTERVAL = 10.0
#: /diagnostics KeyValue encodings kept for reuse, keyed by (key, value), beyond twice
#: the values of one report (rebuilding 1000 of them with safe_text cost ~10 ms).
KEY_VALUE_CACHE_SLACK = 256
#: While nobody watches ~/tree, its latched snapshot (what a late joiner such as
#: ``bt_ros list`` or ``watch --once`` reads first) is refreshed by the status timer when
#: a status or the executor's state changed, and for its tick stats at least this often
#: (rebuilding a 1000-node snapshot every status_period cost ~6 ms a second).
TREE_LATCH_REFRESH_S = 10.0


class ParameterError(ValueError):
    """A start-up parameter with a value the executor cannot run with (one line)."""


def safe_text(text: Any) -> str:
    """``text`` as a string every ROS message and log call can encode: lone surrogates
    and other unencodable code points become backslash escapes."""
    return encodable(text if isinstance(text, str) else str(text))


def _finite(value: Any) -> Any:
    """A JSON-ready document with NaN and infinities replaced by null (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def tree_json(doc: dict[str, Any]) -> str:
    """The ~/tree text: strict JSON (no NaN), encodable as UTF-8."""
    try:
        text = json.dumps(doc, ensure_ascii=False, allow_nan=False)
    except ValueError:
        text = json.dumps(_finite(doc), ensure_ascii=False, allow_nan=False)
    return safe_text(text)


class SafeLogger:
    """The logger trees get: messages are made encodable first (rclpy raises on a lone
    surrogate, which would end the tick of a ``log`` node with an exception)."""

    def __init__(self, logger: Any) -> None:
        self._log = logger

    # One rclpy call per level, each on its own line: rclpy keys a call site to one severity.
    def debug(self, message: Any, **kwargs: Any) -> Any:
        return self._log.debug(safe_text(message), **kwargs)

    def info(self, message: Any, **kwargs: Any) -> Any:
        return self._log.info(safe_text(message), **kwargs)

    def warning(self, message: Any, **kwargs: Any) -> Any:
        return self._log.warning(safe_text(message), **kwargs)

    warn = warning

    def error(self, message: Any, **kwargs: Any) -> Any:
        return self._log.error(safe_text(message), **kwargs)

    def fatal(self, message: Any, **kwargs: Any) -> Any:
        return self._log.fatal(safe_text(message), **kwargs)

    critical = fatal

    def __getattr__(self, name: str) -> Any:
        return getattr(self._log, name)


#: (name, default, description, (lo, hi) for numbers or choices for strings, read_only)
PARAMETERS: tuple[tuple[str, Any, str, Any, bool], ...] = (
    ("tree_file", "", "Tree file: a path, or package://PKG/path. Setting it at run time loads the new tree in the background "
     "(the old one keeps running); a tree that fails to load is refused, logged and reported on /diagnostics, and "
     "tree_file goes back to the running file.", None, False),
    ("allowed_tree_dirs", Parameter.Type.STRING_ARRAY, "Directories tree files and their includes may be read from. "
     "Default: the directory of the start-up tree_file and the share directories of installed packages; ['/'] allows "
     "any file. Read at start.", None, True),
    ("node_libraries", Parameter.Type.STRING_ARRAY, "Node library files (YAML) that map the custom node IDs of "
     "BehaviorTree.CPP .xml trees to bt_ros leaves, after the bundled ros_std library; inside allowed_tree_dirs. "
     "Read at start.", None, True),
    ("tick_rate_hz", 10.0, "Periodic tick rate.", (0.1, 1000.0), False),
    ("autostart", True, "Start ticking as soon as the tree is loaded (else wait for ~/start). After ~/stop the "
     "executor stays stopped: a reload or a new tree_file loads the tree but waits for ~/start.", None, False),
    ("on_finish", "stop", "When the root finishes: 'stop' keeps the final status and stops ticking; 'restart' starts "
     "a new run on the next tick.", ON_FINISH, False),
    ("status_period", 1.0, "Longest gap between two /diagnostics messages, seconds.", (0.05, 60.0), False),
    ("early_ticks", True, "Tick at once when a reply, result or message flips a condition, instead of waiting for the "
     "next period.", None, False),
    ("early_tick_min_interval", 0.002, "Shortest gap between two ticks caused by early-tick requests, seconds (rate "
     "limit).", (0.0, 1.0), False),
    ("tree_topic_period", 0.05, "Shortest gap between two ~/tree snapshots, seconds (published only on change).",
     (0.0, 10.0), False),
    ("diagnostics_node_statuses", True, "List every node's status by path in the /diagnostics values.", None, False),
    ("startup_timeout", 5.0, "Before the first tick of a new tree, wait up to this many seconds for the first message "
     "on every topic a condition reads (DDS discovery takes a moment); 0 disables.", (0.0, 3600.0), False),
    ("executor", "lean", "Executor: 'lean' (bt_ros.ros.spin.LeanExecutor: single-threaded, its wait set kept between "
     "wake-ups, the tick an alarm of its loop instead of an rcl timer unless use_sim_time, services looked at every "
     "50 ms), 'single' (rclpy's SingleThreadedExecutor) or 'events' (rclpy.experimental.EventsExecutor, "
     "experimental in Jazzy). Read at start.", EXECUTORS, True),
    *((name, default, text, limits, True) for name, default, text, limits in RECORDING_PARAMETERS),
    *((name, default, text, limits, True) for name, default, text, limits in GROOT2_PARAMETERS),
)
_DOUBLES = frozenset(name for name, default, *_ in PARAMETERS if isinstance(default, float))
_TYPE_WORDS = {bool: "true or false", float: "a number", str: "a string"}


def _descriptor(text: str, limits: Any, read_only: bool, array: bool) -> ParameterDescriptor:
    d = ParameterDescriptor(description=text, read_only=read_only)
    if isinstance(limits, tuple) and limits and isinstance(limits[0], float):
        d.floating_point_range = [FloatingPointRange(from_value=limits[0], to_value=limits[1], step=0.0)]
    elif isinstance(limits, tuple) and limits:
        d.additional_constraints = "one of: " + ", ".join(limits)
    if array:
        d.type = Parameter.Type.STRING_ARRAY.value
    return d


def _allowed(name: str, default: Any, limits: Any) -> str:
    """What a parameter accepts, in words (for one-line errors)."""
    if isinstance(limits, tuple) and limits and isinstance(limits[0], float):
        return f"a number from {limits[0]:g} to {limits[1]:g}"
    if isinstance(limits, tuple) and limits:
        return "one of " + ", ".join(limits)
    if default is Parameter.Type.STRING_ARRAY:
        return "a list of directories"
    return _TYPE_WORDS.get(type(default), type(default).__name__)


def _check_value(name: str, value: Any) -> str | None:
    """Why ``value`` is not acceptable for ``name`` (beyond rclpy's own type check)."""
    for pname, default, _text, limits, _ro in PARAMETERS:
        if pname != name:
            continue
        if isinstance(limits, tuple) and limits and isinstance(limits[0], float):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not limits[0] <= value <= limits[1]:
                return f"{name} must be {_allowed(name, default, limits)}, got {value!r}"
        elif isinstance(limits, tuple) and limits and value not in limits:
            return f"{name} must be {_allowed(name, default, limits)}, got {value!r}"
    return None


def _node_waits(owner: object) -> bool:
    """A deadline justifies a tick only while the node that asked is still RUNNING."""
    return getattr(owner, "status", RUNNING) is RUNNING


class BtExecutor(RosNode):
    """A ROS node that runs one behavior tree at a time."""

    def __init__(self, node_name: str = "bt_executor", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        # The steps, in order; the lifecycle node (lifecycle.py) runs the same steps from
        # its transitions: construction, configure, activate, deactivate, cleanup.
        self._declare_parameters()
        self._init_state()
        self._create_status()
        self._create_control()
        self._create_tree_topic()
        self._start_ticking()
        start_recording(self)
        start_groot2(self)
        self._load_start_tree()
        self.publish_status(force=True)

    # -- construction steps -------------------------------------------------------------
    def _init_state(self) -> None:
        """Plain state from the parameters (no ROS entities): clocks, scheduler, slot."""
        self._clock_ros = self.get_clock()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.binding = RosBinding(self, self.now_s, self.request_tick)
        self.scheduler = TickScheduler(
            steady=self.now_wall, tree_clock=self.now_s, period=1.0 / self._param("tick_rate_hz"),
            min_interval=float(self._param("early_tick_min_interval")), early_enabled=bool(self._param("early_ticks")),
            still_waiting=_node_waits)
        start_file = self._param("tree_file")
        self.allowed_dirs = list(self._param("allowed_tree_dirs") or default_allowed_dirs(start_file))
        self.slot = TreeSlot(self.allowed_dirs, DEFAULT_TIMEOUT)
        self.slot.node_libraries = tuple(self._param("node_libraries"))
        self.state = ExecutorState(
            name=self.get_fully_qualified_name(), tree_file="", running=False,
            tick_rate_hz=float(self._param("tick_rate_hz")), stats=TickStats(window_start=self.now_s()))
        self._log = SafeLogger(self.get_logger())
        #: Recording, Groot2 and other watchers of the running tree (see observers.py).
        self.observers = Observers(self._log)
        self._last_headline: tuple[Any, ...] = ()
        self._diag_wire = DiagnosticsEncoder(KEY_VALUE_CACHE_SLACK)
        #: During a status report: () or (tree, its statuses), walked once; else None.
        self._report_statuses: tuple[Any, ...] | None = None
        self._tree_period = float(self._param("tree_topic_period"))
        self._ticking = False
        self._last_tree_check = -1e9
        self._tree_signature: Any = None
        self._tree_published_at = -1e9
        #: Whether ~/tree had a subscriber at the last check, and the one-shot timer that
        #: publishes a change held back by tree_topic_period (only while watched).
        self._tree_watched = False
        self._tree_timer: Any = None
        self._retry_timer: Any = None
        self._deadline_timer: Any = None
        self._deadline_armed_for: float | None = None
        self._poll_timer: Any = None
        self._reverting: str | None = None
        self._cleanup_at: float | None = None
        #: Steady time the current tree first wanted to tick (start-up wait), or None;
        #: _waited: that wait is over for this tree.
        self._wait_since: float | None = None
        self._waited = self._wait_logged = False
        self._report_failed = False
        self.shutdown_requested = False
        self._finish_lines = RepeatFilter(REPEAT_LOG_INTERVAL)
        #: ROS time last seen by the clock check, and the steady time it was first seen.
        self._ros_seen, self._ros_seen_at = self.now_s(), self.now_wall()
        self._tree_pub: Any = None
        #: The tick and status timers (Periodic: alarms while a LeanExecutor spins the node).
        self._tick_timer: Periodic | None = None
        self._lean: LeanExecutor | None = None
        self._report_alarm: Any = None  # the pending report of an early tick (lean only)
        self._sim = bool(self.get_parameter("use_sim_time").value)

    def _create_status(self) -> None:
        """/diagnostics and the steady housekeeping timer."""
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # Status runs on the steady clock: with use_sim_time and no /clock, ROS time does not
        # move, and the node must still say so (the tick timer stays on ROS time).
        self._status_timer = Periodic(self, float(self._param("status_period")), self._on_status_timer,
                                      steady=self._steady, lean=self._lean)

    def _create_control(self) -> None:
        """~/start, ~/stop, ~/reload and the parameter callbacks (hot reload)."""
        self.create_service(Trigger, "~/start", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_service(Trigger, "~/reload", self._srv_reload)
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _create_tree_topic(self) -> None:
        self._tree_pub = self.create_publisher(String, "~/tree", latched_profile())

    def _start_ticking(self) -> None:
        if self._tick_timer is None:
            self._tick_timer = Periodic(self, self.scheduler.period, self._on_timer, lean=self._lean, sim=self._sim)

    def destroy_node(self) -> None:
        """Also the alarms (an rcl timer goes with its node; an alarm would go on calling)."""
        self._drop_report_alarm()
        for periodic in (self._tick_timer, getattr(self, "_status_timer", None)):
            if periodic is not None:
                periodic.destroy()
        super().destroy_node()

    def on_lean_executor(self, executor: LeanExecutor | None) -> None:
        """A LeanExecutor now spins this node (None: no longer): the tick and status
        timers become its alarms (see periodic.py)."""
        self._drop_report_alarm()  # made by the executor that goes
        self._lean = executor
        for periodic in (self._tick_timer, self._status_timer):
            if periodic is not None:
                periodic.use(executor)

    def _stop_ticking(self) -> None:
        """No timer ticks any more (the tree is left as it is: halt it first)."""
        if self._tick_timer is not None:
            self._tick_timer.destroy()
            self._tick_timer = None
        for name in ("_retry_timer", "_deadline_timer"):
            timer = getattr(self, name)
            if timer is not None:
                self.destroy_timer(timer)
                setattr(self, name, None)
        self._deadline_armed_for = None
        self.scheduler.forget_deadlines()

    def _load_start_tree(self) -> bool:
        """Load tree_file now (bounded); whether a tree is installed."""
        start_file = self._param("tree_file")
        if start_file:
            self._take(self.slot.load_now(start_file))
        else:
            self._log.error("no tree to run: set the tree_file parameter (--ros-args -p tree_file:=/path/tree.yaml)")
        return self.tree is not None

    def _drop_tree(self, linger: bool = False) -> None:
        """Unbind the tree and destroy every entity it used (shutdown, lifecycle cleanup).

        ``linger``: destroy them CLEANUP_DELAY later, as after a hot reload, so a goal
        acknowledged after the halt still gets its cancel (a cleanup right after a
        deactivate); shutdown destroys them at once, after its own grace spin.
        """
        self.slot.abandon_all()
        if self.tree is not None:
            self.tree.unbind()
        self.slot.tree, self.slot.path, self.slot.pending = None, "", None
        if self._poll_timer is not None:
            self.destroy_timer(self._poll_timer)
            self._poll_timer = None
        self.state.loading = ""
        if linger:
            self.binding.begin()  # the next tree uses nothing yet: the status timer destroys it all
            self._cleanup_at = self.now_wall() + CLEANUP_DELAY
        else:
            self.binding.destroy_all()

    # -- parameters ---------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        """Declare every parameter; a bad start-up value raises ParameterError (one line).

        An integer given for a number parameter (``-p tick_rate_hz:=100``) is taken as
        a double: rclpy would refuse it for a parameter declared with a double default.
        """
        overrides = self._parameter_overrides  # rclpy's start-up values (no public accessor)
        for name in _DOUBLES:
            given = overrides.get(name)
            if given is not None and given.type_ == Parameter.Type.INTEGER:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
        for name, default, text, limits, read_only in PARAMETERS:
            array = default is Parameter.Type.STRING_ARRAY
            try:
                self.declare_parameter(name, default, _descriptor(text, limits, read_only, array))
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                given = overrides.get(name)
                got = f", got {given.value!r}" if given is not None else ""
                raise ParameterError(f"{name} must be {_allowed(name, default, limits)}{got}") from exc
            problem = _check_value(name, self._param(name))
            if problem is not None:
                raise ParameterError(problem)
        dirs = self._param("allowed_tree_dirs") or []
        bad = [d for d in dirs if not os.path.isabs(d)]
        if bad:
            raise ParameterError(f"allowed_tree_dirs must list absolute directories, got {bad[0]!r}")

    def _param(self, name: str) -> Any:
        if name in ("allowed_tree_dirs", "node_libraries"):  # statically typed with no default: may be unset
            return self.get_parameter_or(name, Parameter(name, value=[])).value or []
        return self.get_parameter(name).value

    def _coerce_parameters(self, params: list[Parameter]) -> list[Parameter]:
        """Run-time integers for number parameters (``ros2 param set ... 100``) become doubles."""
        return [Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
                if p.name in _DOUBLES and p.type_ == Parameter.Type.INTEGER else p for p in params]

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for param in params:
            problem = _check_value(param.name, param.value)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
        for param in params:
            name, value = param.name, param.value
            if name == "tree_file":
                if self._reverting is not None and value == self._reverting:
                    continue  # we are putting back the running file after a refusal
                problem = self.slot.start(value)
                if problem is not None:
                    self._refused(value, [problem], problem, put_back=False)  # refusing keeps the old value
                    return SetParametersResult(successful=False, reason=problem)
                self._loading_started(value)
            elif name == "tick_rate_hz":
                self.state.tick_rate_hz = float(value)
                self.scheduler.period = 1.0 / float(value)
                if self._tick_timer is not None:  # None: not ticking (an inactive lifecycle node)
                    self._tick_timer.restart(self.scheduler.period)
            elif name == "status_period":
                self._status_timer.restart(float(value))
            elif name == "use_sim_time":
                self._sim = bool(value)
                if self._tick_timer is not None:
                    self._tick_timer.set_sim(self._sim)
            elif name == "early_ticks":
                self.scheduler.early_enabled = bool(value)
            elif name == "early_tick_min_interval":
                self.scheduler.min_interval = float(value)
            elif name == "tree_topic_period":
                self._tree_period = float(value)
        return SetParametersResult(successful=True)

    # -- small helpers --------------------------------------------------------------
    def now_s(self) -> float:
        """ROS time in seconds: the clock every leaf and decorator of the tree reads."""
        return self._clock_ros.now().nanoseconds * 1e-9

    @staticmethod
    def now_wall() -> float:
        return time.monotonic()

    @property
    def tree(self) -> Tree | None:
        return self.slot.tree

    @property
    def pending(self) -> tuple[Tree, str] | None:
        return self.slot.pending

    # -- loading and swapping ---------------------------------------------------------
    def _loading_started(self, path: str) -> None:
        self.state.loading = path
        if self._poll_timer is None:
            # A steady timer, not a guard condition: the EventsExecutor supports none.
            self._poll_timer = self.create_timer(LOAD_POLL_PERIOD, self._on_poll, clock=self._steady)
        self.publish_status(force=True)

    def _on_poll(self) -> None:
        outcome = self.slot.poll()
        if outcome is None:
            return
        if self.slot.loading is None and self._poll_timer is not None:
            self.destroy_timer(self._poll_timer)
            self._poll_timer = None
        self.state.loading = self.slot.loading or ""
        self._take(outcome)

    def _take(self, outcome: Outcome) -> None:
        """Act on a finished load: swap the tree in (now or at the next tick), or refuse it."""
        if outcome.tree is None:
            self._refused(outcome.path, outcome.errors, outcome.reason)
            return
        for warning in outcome.warnings:
            self._log.warning(warning)
        if self.tree is None or not self.state.running:
            self._install(outcome.tree, outcome.path)
        else:
            self.slot.pending = (outcome.tree, outcome.path)  # swapped at the next tick boundary
            self.request_tick()

    def _refused(self, path: str, errors: list[str], reason: str, put_back: bool = True) -> None:
        """Log and report a refused tree file; the running tree (if any) goes on."""
        for error in errors[:MAX_LOGGED_ERRORS]:
            self._log.error(shorten(error, 2000))
        if len(errors) > MAX_LOGGED_ERRORS:
            self._log.error(f"... and {len(errors) - MAX_LOGGED_ERRORS} more error(s)")
        self.state.refused, self.state.refused_file = reason, path
        if self.tree is not None:
            # Name the version still running: after a refused reload of the same file,
            # the file on disk is the refused one.
            # "still running" only when it ticks (a stopped or inactive node keeps its tree, idle).
            verb = "still running" if self.state.running else "keeping"
            self._log.error(f"refused the new tree from {path}; {verb} {self.state.tree_file} "
                            f"loaded at {clock_text(self.state.loaded_at)}")
            if put_back and self.slot.loading is None:
                self._show_tree_file(self.slot.path)  # so that ros2 param get tells the truth
        elif self.slot.loading is None:
            self._log.error("no tree loaded: set the tree_file parameter to load one")
        self.publish_status(force=True)

    def _show_tree_file(self, path: str) -> None:
        """Set the tree_file parameter to ``path`` without loading it again."""
        if self._param("tree_file") == path:
            return
        self._reverting = path
        try:
            self.set_parameters([Parameter("tree_file", value=path)])
        finally:
            self._reverting = None

    def _bind(self, tree: Tree) -> None:
        """Bind ``tree``: each node gets its own view of the context, whose
        ``request_tick_at`` names it, so its deadlines are its own (see scheduler)."""
        self.binding.begin()
        shared = Context(clock=self.now_s, blackboard=tree.blackboard, logger=self._log,
                         request_tick=self.request_tick, request_tick_at=self.request_tick_at, ros=self.binding)
        for node in tree.nodes:
            node.bind(self._node_context(shared, node))
        mark_may_run(tree.nodes)
        tree.ctx = shared

    def _node_context(self, shared: Context, node: Node) -> Context:
        ctx = copy.copy(shared)
        ctx.request_tick_at = lambda when: self.request_tick_at(when, node)
        return ctx

    def _install(self, tree: Tree, path: str) -> None:
        """Halt and unbind the old tree (its goals cancelled), bind the new one."""
        self.slot.pending = None
        self.scheduler.forget_deadlines()
        self.slot.install(tree, path, self._bind)
        self._cleanup_at = self.now_wall() + CLEANUP_DELAY
        self._wait_since, self._waited, self._wait_logged = None, False, False
        self._say(self._finish_lines.reset(self.now_wall()))
        st = self.state
        held = st.stopped_by == "by ~/stop"  # a person stopped the robot: a new tree must not move it
        st.tree_file, st.refused, st.refused_file, st.last_result, st.error, st.waiting = path, "", "", "", "", ""
        st.loaded_at = time.time()
        if not held:
            st.stopped_by = ""
        # autostart applies unless a person stopped the executor; a running one runs the new tree.
        st.running = not held and (st.running or self._autostart())
        if st.running:
            note = ""
        elif held:
            note = " (stopped by ~/stop: waiting for ~/start)"
        else:
            note = f" ({self._idle_note()})"
        self._log.info(f"loaded {path}: {len(tree.nodes)} nodes{note}")
        if self.observers:
            self.observers.notify("tree_installed", tree, path)
        if self.slot.loading is None:
            self._show_tree_file(path)
        self.publish_status(force=True)

    def _autostart(self) -> bool:
        """Whether a tree installed while nothing runs starts at once."""
        return bool(self._param("autostart"))

    def _idle_note(self) -> str:
        """What a tree installed without starting waits for (log line)."""
        return "waiting for ~/start"

    # -- ticking ------------------------------------------------------------------------
    def _on_timer(self) -> None:
        self._tick(early=False)

    def request_tick(self) -> None:
        """Ask for a tick as soon as the rate limit allows (from ROS callbacks).

        Called from a callback on the executor thread, it ticks right there when the rate
        limit allows (saving a round through the wait set); otherwise, or when a tick is
        in progress, the one retry timer brings the tick as soon as the limit allows.
        """
        wait = self.scheduler.request()
        if wait is None:
            return
        if wait == 0.0 and not self._ticking:
            self._tick(early=True)
            return
        self.scheduler.early_wanted = True
        self._arm_retry(max(wait, 1e-4))

    def _arm_retry(self, delay: float) -> None:
        # One one-shot steady timer at most (a guard condition would be cheaper, but the
        # EventsExecutor supports none). A pending one is kept: when it fires it looks
        # again at what the scheduler wants.
        if self._retry_timer is None:
            self._retry_timer = self.create_timer(delay, self._on_retry_timer, clock=self._steady)

    def _on_retry_timer(self) -> None:
        if self._retry_timer is not None:
            self.destroy_timer(self._retry_timer)
            self._retry_timer = None
        delay = self.scheduler.early_delay()
        if delay is None:
            return
        if delay > 0 or self._ticking:
            self._arm_retry(max(delay, 1e-4))
        else:
            self._tick(early=True)

    def request_tick_at(self, when: float, owner: object = None) -> None:
        """Ask for a tick at ROS time ``when`` (a wait ends, a timeout expires)."""
        self.scheduler.at(when, owner)
        self._arm_deadline()

    def _arm_deadline(self) -> None:
        """Keep one timer, for the soonest deadline still ahead."""
        soonest = self.scheduler.next_deadline()
        if soonest is None:
            return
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
        if self.scheduler.take_due():
            self.request_tick()
        self._arm_deadline()

    def _tick(self, early: bool) -> None:
        if self._ticking:  # a callback fired inside a tick asked again: do it next
            self.request_tick()
            return
        self._ticking = True
        try:
            if self._report_alarm is not None:  # the last early tick's report, before this tick
                self.publish_status()
            self.scheduler.ticked(early)
            if self.slot.pending is not None:
                self._install(*self.slot.pending)
            tree = self.slot.tree
            if tree is None or not self.state.running or (not self._waited and self._still_waiting_to_start()):
                return
            started = time.perf_counter()
            try:
                status = tree.tick()
                if status not in (RUNNING, SUCCESS, FAILURE, SKIPPED):
                    raise TypeError(f"the root returned {status!r} instead of a status")
            except Exception as exc:  # noqa: BLE001 - a tick must never take the node down
                self._tick_failed(tree, exc)
                status = tree.status
            else:
                if status is not RUNNING:
                    self._finished(tree, status)
            if self.observers:
                self.observers.notify("ticked", tree, status)
            # An early tick is a reaction (a cancel, a goal): its /diagnostics report goes
            # out REPORT_DELAY later (at the latest before the next tick), so that its write
            # and the CPU it takes do not compete with the delivery of what the tick sent
            # (bench/README.md). ~/tree goes out now: every tick's snapshot, with the
            # blackboard as the tick left it.
            self.publish_status(later=early)
            # The whole callback counts (tick and status reports): that is what the period must hold.
            self.state.stats.record(time.perf_counter() - started, self.scheduler.period, early)
        finally:
            self._ticking = False

    def _drop_report_alarm(self) -> None:
        alarm, self._report_alarm = self._report_alarm, None
        if alarm is not None and self._lean is not None:
            self._lean.cancel_alarm(alarm)

    def _still_waiting_to_start(self) -> bool:
        """Hold the first tick of a new tree until its condition topics have spoken
        (or ``startup_timeout`` has passed), so it does not fail on discovery latency."""
        if self._waited:
            return False
        timeout = float(self._param("startup_timeout"))
        silent = self.binding.awaiting_first_message() if timeout > 0 else []
        now = self.now_wall()
        if self._wait_since is None:
            self._wait_since = now
            if silent:
                self.scheduler.at(self.now_s() + timeout)
                self._arm_deadline()
        waited = now - self._wait_since
        if silent and waited < timeout:
            self.state.waiting = f"waiting for first message on {', '.join(silent)} ({waited:.1f} of {timeout:.1f} s)"
            if not self._wait_logged:
                self._wait_logged = True
                self._log.info(f"{self.state.waiting}; the tree starts when it arrives")
            self.publish_status()
            return True
        if silent:
            self._log.warning(f"no message on {', '.join(silent)} within startup_timeout {timeout:g} s; starting anyway")
        self.state.waiting = ""
        self._waited = True
        return False

    def _tick_failed(self, tree: Tree, exc: Exception) -> None:
        where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
        at = f" (at {os.path.basename(where[0].filename)}:{where[0].lineno})" if where else ""
        message = f"tick raised {type(exc).__name__}: {exc}{at}"
        self._log.error(f"{message}; halting the tree")
        try:
            tree.halt()
        except Exception as halt_exc:  # noqa: BLE001
            self._log.error(f"halting after the error raised {type(halt_exc).__name__}: {halt_exc}")
        self.state.runs += 1
        self.state.error = safe_text(message)
        self.state.last_result = f"ERROR: {self.state.error}"
        self.state.running = False
        self.publish_status(force=True)

    def _finished(self, tree: Tree, status: Any) -> None:
        self.state.runs += 1
        if status is FAILURE:
            cause = tree.failure()
            self.state.last_result = f"FAILURE at {cause[0]}: {cause[1]}" if cause else "FAILURE"
            level = "error"
        elif status is SKIPPED:  # the root's own precondition (_skipIf, _while) skipped it: nothing ran
            self.state.last_result = "SKIPPED"
            level = "info"
        else:
            self.state.last_result = "SUCCESS"
            level = "info"
        # on_finish:=restart with a tree that ends at once: one line per run would flood the log.
        self._say(self._finish_lines.offer(level, f"tree finished: {self.state.last_result}", self.now_wall()))
        if self._param("on_finish") == "stop":
            self.state.running = False

    def _say(self, lines: list[tuple[str, str]]) -> None:
        for level, text in lines:
            if level == "error":
                self._log.error(text)
            else:
                self._log.info(text)

    def halt(self, why: str) -> None:
        """Halt the tree (goals cancelled, requests withdrawn) and stop ticking."""
        try:
            if self.tree is not None:
                self.tree.halt()
                if self.observers:
                    self.observers.notify("halted", self.tree, why)
        finally:
            self.state.running = False
            self.state.stopped_by = why
            self.publish_status(force=True)

    # -- status -------------------------------------------------------------------------
    def _on_status_timer(self) -> None:
        """Steady-clock housekeeping: achieved rate, clock check, held-back log lines,
        entity cleanup, and the periodic /diagnostics."""
        self.state.stats.roll_window(self.now_s())
        now = self.now_wall()
        self._check_clock(now)
        self._say(self._finish_lines.flush(now))
        if self._cleanup_at is not None and now >= self._cleanup_at:
            self._cleanup_at = None
            self.binding.retain_used()
        # One walk of the tree's statuses for the whole report (/diagnostics, the ~/tree
        # check and snapshot): nothing ticks in between (1000 nodes: ~1.5 ms a walk).
        self._report_statuses = ()
        try:
            self.publish_status(force=True, tree_force=self._tree_refresh_due(now))
        finally:
            self._report_statuses = None

    def _statuses(self, tree: Tree) -> dict[str, Any]:
        """``tree.statuses()``, walked once per status report (see _on_status_timer)."""
        memo = self._report_statuses
        if memo and memo[0] is tree:
            return memo[1]
        statuses = tree.statuses()
        if memo is not None:
            self._report_statuses = (tree, statuses)
        return statuses

    def _check_clock(self, now: float) -> None:
        """With use_sim_time, notice ROS time standing still (no /clock yet, or a paused
        simulator): say so on /diagnostics, and once per stall in the log."""
        ros = self.now_s()
        still = now - self._ros_seen_at
        if ros != self._ros_seen:
            if self.state.clock_wait:
                self.state.clock_wait = ""
                self._log.info(f"ROS time moves again after {still:.0f} s; ticking")
            self._ros_seen, self._ros_seen_at = ros, now
            return
        sim = bool(self.get_parameter("use_sim_time").value)
        if not sim:
            self.state.clock_wait = ""
        elif still >= max(CLOCK_STALL_MIN_S, CLOCK_STALL_PERIODS * self.scheduler.period):
            why = f"no /clock received in {still:.0f} s" if ros == 0.0 else f"ROS time has not moved for {still:.0f} s"
            first = not self.state.clock_wait
            self.state.clock_wait = f"waiting for /clock (use_sim_time is true; {why})"
            if first:
                self._log.warning(f"{self.state.clock_wait}: the tree ticks on ROS time, so it waits")

    def publish_status(self, force: bool = False, tree_force: bool | None = None, later: bool = False) -> None:
        """Publish /diagnostics (on change, or ``force``; with ``later`` and a LeanExecutor
        REPORT_DELAY from now) and ~/tree (on change, or ``tree_force``, default ``force``);
        never raises (a plugin's details() or unencodable text must not stop the tree)."""
        try:
            if later and self._lean is not None:
                if self._report_alarm is None:
                    self._report_alarm = self._lean.add_alarm(1.0, self.publish_status, REPORT_DELAY)
            else:
                # This report covers a pending one (the alarm calls this method: once).
                if self._report_alarm is not None:
                    self._drop_report_alarm()
                self._publish_diagnostics(force)
            self._publish_tree(force if tree_force is None else tree_force)
            self._report_failed = False
        except Exception as exc:  # noqa: BLE001
            if not self._report_failed:  # once per streak, not at every tick
                self._report_failed = True
                self._log.error(f"status report failed: {type(exc).__name__}: {exc}")

    def _publish_diagnostics(self, force: bool) -> None:
        tree = self.tree
        level, message = self._headline(tree)
        key = (level, message, self.state.running)
        if not force and key == self._last_headline:
            return
        self._last_headline = key
        if self._diag_pub.get_subscription_count() == 0:
            return  # a volatile topic nobody reads: a subscriber that comes gets the next report
        # The CDR bytes of the DiagnosticArray, from cached KeyValue encodings (see
        # diagnostics_wire.py: converting 1000 KeyValues to C cost ~4 ms per report).
        name = self.state.name
        self._diag_pub.publish(self._diag_wire.encode(
            self._clock_ros.now().nanoseconds, level, name, message, name, self._diagnostic_values(tree)))

    def _headline(self, tree: Tree | None) -> tuple[bytes, str]:
        return headline(tree, self.state)

    def _diagnostic_values(self, tree: Tree | None) -> list[tuple[str, str]]:
        listed = bool(self._param("diagnostics_node_statuses"))
        return diagnostic_values(tree, self.state, listed, self._statuses(tree) if tree is not None and listed else None)

    def _on_tree_timer(self) -> None:
        if self._tree_timer is not None:
            self.destroy_timer(self._tree_timer)
            self._tree_timer = None
        self.publish_status()

    def _tree_refresh_due(self, now: float) -> bool:
        """Whether the status timer refreshes ~/tree: every time while watched, else see
        TREE_LATCH_REFRESH_S."""
        if self._tree_pub is None:
            return False
        if self._tree_pub.get_subscription_count() > 0 or now - self._tree_published_at >= TREE_LATCH_REFRESH_S:
            return True
        tree = self.tree
        return self._tree_signature_of(tree, None if tree is None else self._statuses(tree)) != self._tree_signature

    def _tree_signature_of(self, tree: Tree | None, statuses: dict[str, Any] | None) -> Any:
        """What a viewer of ~/tree sees change: statuses, blackboard revision, executor state."""
        st = self.state
        return (
            id(tree), st.running, st.last_result, st.refused, st.refused_file, st.loading, st.waiting, st.clock_wait,
            st.stopped_by, st.loaded_at,
            None if tree is None else (tree.blackboard.revision, tuple(statuses.values())),  # type: ignore[union-attr]
        )

    def _publish_tree(self, force: bool) -> None:
        """Publish ~/tree when something a viewer would see changed, at most every period.

        A cheap signature (statuses, blackboard revision, executor state) decides; the
        JSON is built only when it moved, and not at all while nobody subscribes (the
        latched last snapshot still reaches late joiners, and the next check refreshes it).
        """
        if self._tree_pub is None:  # not configured (lifecycle node)
            return
        now = self.now_wall()
        if not force:
            if now - self._last_tree_check < self._tree_period:
                if self._tree_watched and self._tree_timer is None:
                    # Someone watches: a change inside the period goes out as it ends, not at a later tick.
                    self._tree_timer = self.create_timer(self._last_tree_check + self._tree_period - now,
                                                         self._on_tree_timer, clock=self._steady)
                return
            self._tree_watched = self._tree_pub.get_subscription_count() > 0
            if not self._tree_watched:
                self._last_tree_check = now  # asked again after a period, not at every tick
                return
        self._last_tree_check = now
        tree = self.tree
        statuses = None if tree is None else self._statuses(tree)
        st = self.state
        signature = self._tree_signature_of(tree, statuses)
        if signature == self._tree_signature and not force:
            return
        self._tree_signature = signature
        doc = snapshot(tree, st, statuses)
        stats = st.stats
        doc["stats"] = {"ticks": stats.count, "achieved_rate_hz": round(stats.achieved_hz, 2),
                        "tick_ms_last": round(stats.last_ms, 3), "tick_ms_worst": round(stats.worst_ms, 3),
                        "overruns": stats.overruns, "early_ticks": stats.early}
        self._tree_pub.publish(String(data=tree_json(doc)))
        self._tree_published_at = now

    # -- control services ---------------------------------------------------------------
    def _srv_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.tree is None:
            response.success, response.message = False, safe_text(headline(None, self.state)[1])
        elif self.state.running:
            response.success, response.message = True, "already running"
        else:
            self._say(self._finish_lines.reset(self.now_wall()))
            self.state.running = True
            self.state.stopped_by = self.state.last_result = self.state.error = ""
            response.success, response.message = True, safe_text(f"started {self.state.tree_file}")
            self.request_tick()
        self.publish_status(force=True)
        return response

    def _srv_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.tree is None:
            response.success, response.message = False, "no tree loaded"
            return response
        running = sum(1 for n in self.tree.nodes if n.status is RUNNING)
        self._say(self._finish_lines.reset(self.now_wall()))
        self.halt("by ~/stop")
        response.success, response.message = True, f"stopped; halted {running} running node(s)"
        return response

    def _srv_reload(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Re-read tree_file in the background; the answer says the load started (or
        why it cannot), the outcome is on /diagnostics and in the log."""
        path = self._param("tree_file")
        if not path:
            response.success, response.message = False, "tree_file is not set"
            return response
        problem = self.slot.start(path)
        if problem is not None:
            self._refused(path, [problem], problem)
            response.success, response.message = False, safe_text(problem)
            return response
        self._loading_started(path)
        response.success, response.message = True, safe_text(f"loading {path}; the outcome is reported on /diagnostics")
        return response

    # -- shutdown ------------------------------------------------------------------------
    def spin_for(self, executor: Any, seconds: float) -> None:
        """Spin ``seconds`` (after a halt: cancel requests go out, answers come in)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                executor.spin_once(timeout_sec=0.05)
            except Exception as exc:  # noqa: BLE001 - keep sending the cancels
                self._log.error(f"while shutting down: {type(exc).__name__}: {exc}")

    def shutdown_tree(self, executor: Any, grace: float = 1.0) -> None:
        """Halt the tree, then keep spinning briefly so cancel requests go out and answers come in."""
        running = self.tree is not None and self.tree.root.status is RUNNING
        self.slot.abandon_all()  # a big load must not compete with the cancels for the GIL
        self._say(self._finish_lines.reset(self.now_wall()))  # repeats still held back
        try:
            self.halt("for shutdown")
            if running:
                self.spin_for(executor, grace)
        finally:
            if self.tree is not None:
                self.tree.unbind()
            self.binding.destroy_all()
            self.observers.notify("close")


USAGE = """usage: bt_executor --ros-args -p tree_file:=TREE.yaml [-p NAME:=VALUE ...] [--params-file FILE]

Runs a bt_ros behavior tree as a ROS 2 node (also: ros2 run bt_ros bt_executor ...).
TREE may be a path or package://PKG/path. Parameters (ros2 param describe shows each):
  tree_file (.yaml, or BehaviorTree.CPP v4 .xml), allowed_tree_dirs (start-up file's directory + package
  shares; ['/'] = any), node_libraries (node library files for .xml trees),
  tick_rate_hz (10), autostart (true), on_finish (stop|restart), status_period (1.0),
  early_ticks (true), early_tick_min_interval (0.002), tree_topic_period (0.05),
  diagnostics_node_statuses (true), startup_timeout (5.0), executor (lean|single|events), use_sim_time,
  record_file ('' = off), record_max_mb (100), record_max_age_s (0 = none), groot2_port (0 = off), groot2_host (127.0.0.1)
Publishes /diagnostics and ~/tree; services ~/start, ~/stop, ~/reload (std_srvs/Trigger).
Watch and control it with: bt_ros status / bt_ros watch / bt_ros stop|start|reload|load (or ros2 topic echo /diagnostics)"""


def make_executor(node: BtExecutor) -> Any:
    """The executor the ``executor`` parameter names (each runs every callback on one thread)."""
    kind = node.get_parameter("executor").value
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        return SingleThreadedExecutor()
    return LeanExecutor(service_period=SERVICE_PERIOD)


def _missing_params_file(argv: list[str]) -> str | None:
    """A ``--params-file`` that does not exist (rcl would fail with a two-line error)."""
    if "--ros-args" not in argv:
        return None
    ros = argv[argv.index("--ros-args") + 1:]
    for i, arg in enumerate(ros[:-1]):
        if arg == "--params-file" and not os.path.isfile(ros[i + 1]):
            return ros[i + 1]
    return None


def main(args: list[str] | None = None) -> int:
    """Console script ``bt_executor``: ``bt_executor --ros-args -p tree_file:=tree.yaml``.

    Exit status 0 after SIGINT/SIGTERM, 2 for bad arguments or parameters (one line on
    stderr). The tree is halted (goals cancelled) on every way out of the spin.
    """
    return run_node(args if args is not None else sys.argv, "bt_executor", USAGE, BtExecutor,
                    before_halt="shutting down: halting the tree")


def run_node(argv: list[str], program: str, usage: str, node_class: Any, stop_when: Any = None,
             before_halt: str | None = None, after_halt: str | None = None) -> int:
    """What ``bt_executor`` and ``bt_lifecycle_executor`` do: check the arguments (one line
    and exit 2 when bad), build the node, spin until a signal (or ``stop_when(stop, node)``
    says so), and halt the tree on every way out."""
    if wants_help(argv):
        print(usage)
        return 0
    missing = _missing_params_file(argv)
    if missing is not None:
        print(f"{program}: --params-file {missing}: no such file", file=sys.stderr)
        return 2
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl's RCLError: bad --ros-args
        print(f"{program}: bad ROS arguments: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    try:
        node = node_class()
    except ParameterError as exc:
        print(f"{program}: bad parameter: {exc}", file=sys.stderr)
        rclpy.shutdown()
        return 2
    executor = make_executor(node)
    executor.add_node(node)
    try:
        with StopOnSignal() as stop:
            try:
                spin_until_stopped(executor, stop if stop_when is None else stop_when(stop, node),
                                   on_error=_report_callback_error(node))
            finally:
                if before_halt:
                    node.get_logger().info(before_halt)
                node.shutdown_tree(executor)
                if after_halt:
                    node.get_logger().info(after_halt)
    finally:
        close(executor, node)
    return 0


def _report_callback_error(node: BtExecutor) -> Any:
    def report(exc: BaseException) -> None:
        node._log.error(f"a callback raised {type(exc).__name__}: {exc}")
    return report


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

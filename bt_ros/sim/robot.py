"""``bt_ros_sim``: a mobile manipulator that exists only in this process.

It offers what a real robot driver would, with standard interfaces only, so trees
written against it run unchanged on hardware that speaks the same topics:

* ``battery`` (sensor_msgs/BatteryState): drains while moving, charges when docked;
* ``odom`` (nav_msgs/Odometry) and ``goal_pose`` (geometry_msgs/PoseStamped: it drives there);
* ``object_detected`` (std_msgs/Bool): true while the robot is at the object;
* services (std_srvs/Trigger): ``move_to_object``, ``move_home``, ``dock``,
  ``gripper/open``, ``gripper/close``, ``check_pregrasp``. Motions take ``motion_time``
  seconds before they answer; a new motion preempts the one in progress (whose call
  then answers success=false), as a real base would.

Faults on demand, for showing recoveries: ``fail_grasp_every`` (every Nth close misses),
``pregrasp_miss_every`` (every Nth approach stops short of the pre-grasp pose),
``battery_drain_rate``, ``service_delay``.

Threading: a motion service answers only when its motion ends, so each call waits
(on an Event, with a deadline) in its own thread of a MultiThreadedExecutor, while the
physics timer runs in a group of its own; one lock guards the robot's state. (rclpy 7.1's
executor starves timers while a coroutine callback is pending, so waiting in coroutines
is not an option.) This is the simulator, not the executor: bt_executor never blocks.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from bt_ros.ros.process import StopOnSignal, close, spin_until_stopped, wants_help

PLACES = {"home": (0.0, 0.0), "object": (3.0, 1.0), "dock": (-1.0, 2.0)}


#: The longest a service call waits for its motion (wall seconds), so no call hangs.
MAX_WAIT = 120.0


@dataclass
class Motion:
    name: str
    start: tuple[float, float]
    goal: tuple[float, float]
    began: float
    duration: float
    finished: threading.Event = field(default_factory=threading.Event)
    completed: bool = False


#: (name, default, description, min, max): declared on the node and listed by --help.
PARAMETERS: tuple[tuple[str, float | int, str, float, float], ...] = (
    ("battery_initial", 1.0, "Charge at start, 0..1.", 0.0, 1.0),
    ("battery_drain_rate", 0.04, "Charge lost per second of motion.", 0.0, 10.0),
    ("battery_idle_drain", 0.002, "Charge lost per second standing still.", 0.0, 1.0),
    ("battery_charge_rate", 0.2, "Charge gained per second when docked.", 0.0, 10.0),
    ("motion_time", 1.5, "Seconds a motion service takes.", 0.0, 60.0),
    ("gripper_time", 0.3, "Seconds the gripper takes.", 0.0, 10.0),
    ("service_delay", 0.0, "Extra seconds before every service answers.", 0.0, 60.0),
    ("fail_grasp_every", 0, "Every Nth gripper/close misses the object (0: never).", 0, 1000),
    ("pregrasp_miss_every", 0, "Every Nth approach stops short of the pre-grasp pose (0: never).", 0, 1000),
    ("publish_rate", 20.0, "Battery/odom publish rate, Hz.", 0.1, 1000.0),
)


def _range(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]


class SimRobot(Node):
    """The simulated robot; every quantity advances on the node's (ROS) clock."""

    def __init__(self, name: str = "bt_ros_sim", **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        for param, default, description, lo, hi in PARAMETERS:
            rng = ({"integer_range": [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]}
                   if isinstance(default, int) else {"floating_point_range": _range(lo, hi)})
            self.declare_parameter(param, default, ParameterDescriptor(description=description, **rng))

        self.battery = float(self.p("battery_initial"))
        self.position = PLACES["home"]
        self.motion: Motion | None = None
        self.docked = False
        self.holding = False
        self.in_pregrasp = False
        #: Set by release(): no new motion starts, so every call answers promptly at shutdown.
        self.stopping = False
        self.approaches = 0
        self.grasps = 0
        #: (time, what) for tests and the demo summary.
        self.events: list[tuple[float, str]] = []
        self._last = self.now()
        self.lock = threading.RLock()
        services = ReentrantCallbackGroup()
        physics = MutuallyExclusiveCallbackGroup()

        self.battery_pub = self.create_publisher(BatteryState, "battery", 10)
        self.odom_pub = self.create_publisher(Odometry, "odom", 10)
        self.detected_pub = self.create_publisher(Bool, "object_detected", 10)
        self.events_pub = self.create_publisher(String, "sim/events", 50)
        self.create_subscription(PoseStamped, "goal_pose", self._on_goal_pose, 10, callback_group=physics)
        for service, handler in (
            ("move_to_object", self._move_to_object), ("move_home", self._move_home), ("dock", self._dock),
            ("gripper/open", self._gripper_open), ("gripper/close", self._gripper_close),
            ("check_pregrasp", self._check_pregrasp),
        ):
            self.create_service(Trigger, service, handler, callback_group=services)
        self.timer = self.create_timer(1.0 / float(self.p("publish_rate")), self._step, callback_group=physics)

    # -- plumbing -----------------------------------------------------------------------
    def p(self, name: str) -> Any:
        return self.get_parameter(name).value

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def log_event(self, what: str) -> None:
        self.events.append((self.now(), what))
        self.events_pub.publish(String(data=what))
        self.get_logger().info(what)

    # -- the world ------------------------------------------------------------------------
    def _step(self) -> None:
        with self.lock:
            now = self.now()
            dt, self._last = max(0.0, now - self._last), now
            motion = self.motion
            if motion is not None:
                frac = 1.0 if motion.duration <= 0 else min(1.0, (now - motion.began) / motion.duration)
                self.position = (motion.start[0] + frac * (motion.goal[0] - motion.start[0]),
                                 motion.start[1] + frac * (motion.goal[1] - motion.start[1]))
                self.battery = max(0.0, self.battery - dt * float(self.p("battery_drain_rate")))
                if frac >= 1.0:
                    self.motion = None
                    motion.completed = True
                    motion.finished.set()
            elif self.docked:
                self.battery = min(1.0, self.battery + dt * float(self.p("battery_charge_rate")))
            else:
                self.battery = max(0.0, self.battery - dt * float(self.p("battery_idle_drain")))
            self._publish(now)

    def _publish(self, now: float) -> None:
        b = BatteryState()
        b.header.stamp = self.get_clock().now().to_msg()
        b.percentage = float(self.battery)
        b.voltage = 11.0 + 1.6 * self.battery
        b.present = True
        b.power_supply_status = (BatteryState.POWER_SUPPLY_STATUS_CHARGING if self.docked and self.motion is None
                                 else BatteryState.POWER_SUPPLY_STATUS_DISCHARGING)
        self.battery_pub.publish(b)
        o = Odometry()
        o.header.stamp = b.header.stamp
        o.header.frame_id, o.child_frame_id = "odom", "base_link"
        o.pose.pose.position.x, o.pose.pose.position.y = self.position
        o.pose.pose.orientation.w = 1.0
        self.odom_pub.publish(o)
        self.detected_pub.publish(Bool(data=_near(self.position, PLACES["object"])))

    def _drive(self, name: str, goal: tuple[float, float]) -> bool:
        """Drive to ``goal`` and wait for it; False if another motion preempted this one."""
        with self.lock:
            if self.stopping:
                return False
            old = self.motion
            if old is not None and not old.finished.is_set():
                self.log_event(f"{old.name} preempted by {name}")
                old.finished.set()
            self.docked = False
            self.in_pregrasp = False
            motion = self.motion = Motion(name, self.position, goal, self.now(), float(self.p("motion_time")))
            self.log_event(f"{name} started (battery {self.battery:.0%})")
        motion.finished.wait(MAX_WAIT)
        with self.lock:
            if motion.completed:
                self.log_event(f"{name} done (battery {self.battery:.0%})")
            return motion.completed

    def _answer(self, response: Trigger.Response, ok: bool, message: str) -> Trigger.Response:
        delay = float(self.p("service_delay"))
        if delay > 0:
            time.sleep(delay)
        response.success, response.message = ok, message
        return response

    # -- services -------------------------------------------------------------------------
    def _move_to_object(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.battery <= 0.0:
            return self._answer(response, False, "battery empty")
        ok = self._drive("move_to_object", PLACES["object"])
        if ok:
            self.approaches += 1
            every = int(self.p("pregrasp_miss_every"))
            self.in_pregrasp = not (every > 0 and self.approaches % every == 0)
        return self._answer(response, ok, "at the object" if ok else "preempted")

    def _move_home(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok = self._drive("move_home", PLACES["home"])
        return self._answer(response, ok, "home" if ok else "preempted")

    def _dock(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok = self._drive("dock", PLACES["dock"])
        if ok:
            self.docked = True
            self.log_event("docked, charging")
        return self._answer(response, ok, "docked" if ok else "preempted")

    def _gripper_open(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        time.sleep(float(self.p("gripper_time")))
        if self.holding:
            self.log_event("object released")
        self.holding = False
        return self._answer(response, True, "open")

    def _gripper_close(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        time.sleep(float(self.p("gripper_time")))
        self.grasps += 1
        every = int(self.p("fail_grasp_every"))
        if not self.in_pregrasp or not _near(self.position, PLACES["object"]):
            self.log_event("grasp missed: not in the pre-grasp pose")
            return self._answer(response, False, "grasp failed: object not between the fingers")
        if every > 0 and self.grasps % every == 0:
            self.log_event("grasp slipped")
            return self._answer(response, False, "grasp failed: object slipped")
        self.holding = True
        self.log_event("object grasped")
        return self._answer(response, True, "holding the object")

    def _check_pregrasp(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok = self.in_pregrasp and _near(self.position, PLACES["object"])
        return self._answer(response, ok, "in the pre-grasp pose" if ok else "not in the pre-grasp pose")

    def release(self) -> None:
        """Let every service call still waiting for a motion answer, and start no new one (at shutdown)."""
        with self.lock:
            self.stopping = True
            if self.motion is not None:
                self.motion.finished.set()
                self.motion = None

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        """Start driving to the pose; the physics timer completes the motion."""
        with self.lock:
            if self.stopping:
                return
            old = self.motion
            if old is not None and not old.finished.is_set():
                self.log_event(f"{old.name} preempted by goal_pose")
                old.finished.set()
            self.docked = False
            self.motion = Motion("goal_pose", self.position, (msg.pose.position.x, msg.pose.position.y),
                                 self.now(), float(self.p("motion_time")))
            self.log_event("goal_pose started")


def _near(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return math.hypot(a[0] - b[0], a[1] - b[1]) < 0.05


def finish(executor: MultiThreadedExecutor, node: SimRobot, timeout: float = 3.0) -> list[BaseException]:
    """Stop the simulator without leaving work behind in the executor's worker threads.

    rclpy 7.1's ``MultiThreadedExecutor.shutdown`` does not wait for the callbacks it
    handed to its thread pool (its wait is skipped once the flag is set), then destroys
    its guard condition; a callback still queued or running then fails on a destroyed
    handle ("The following exception was never retrieved: cannot use Destroyable")
    when its task is garbage-collected. So: answer every waiting call, stop the
    physics timer, wait (bounded) until every submitted callback is done and collect
    what they raised, and only then shut the executor down and destroy the node.
    """
    node.release()
    node.destroy_timer(node.timer)
    # The executor's own list of submitted callbacks (rclpy has no public way to wait for them).
    submitted = list(getattr(executor, "_futures", []))
    deadline = time.monotonic() + timeout
    while any(not f.done() for f in submitted) and time.monotonic() < deadline:
        time.sleep(0.01)
    raised = [exc for f in submitted if f.done() and (exc := f.exception()) is not None]
    close(executor, node)
    return raised


USAGE = """usage: bt_ros_sim [--ros-args [-r __ns:=/NAMESPACE] [-p NAME:=VALUE ...]]

A simulated mobile manipulator (no physics engine, no GUI), for demos and tests:
it drives between home, an object and a dock, grasps, drains and charges a battery,
and fails on demand, behind the standard interfaces a real robot driver offers.

Publishes:  battery (sensor_msgs/BatteryState), odom (nav_msgs/Odometry),
            object_detected (std_msgs/Bool), sim/events (std_msgs/String)
Subscribes: goal_pose (geometry_msgs/PoseStamped: drives there)
Services (std_srvs/Trigger): move_to_object, move_home, dock, gripper/open,
            gripper/close, check_pregrasp (a motion answers when it ends; a new
            motion preempts the one in progress, which answers success=false)

Parameters (-p NAME:=VALUE):
{parameters}

Every name is relative: run a second robot in its own namespace with
  bt_ros_sim --ros-args -r __ns:=/robot1
and a tree's relative names follow it when bt_executor runs in the same namespace.
On a ROS install, 'ros2 param list /bt_ros_sim' lists the parameters of a running one."""


def usage() -> str:
    width = max(len(p[0]) for p in PARAMETERS)
    rows = [f"  {name:<{width}}  {description} (default {default!r})"
            for name, default, description, _, _ in PARAMETERS]
    return USAGE.format(parameters="\n".join(rows))


def main(args: list[str] | None = None) -> int:
    """Console script ``bt_ros_sim``: ``bt_ros_sim --ros-args -p battery_drain_rate:=0.1``."""
    argv = args if args is not None else sys.argv
    if wants_help(argv):
        print(usage())
        return 0
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = SimRobot()
    executor = MultiThreadedExecutor(num_threads=8)
    executor.add_node(node)
    try:
        with StopOnSignal() as stop:
            spin_until_stopped(executor, stop)
    finally:
        for exc in finish(executor, node):
            print(f"bt_ros_sim: a callback failed while stopping: {exc}", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

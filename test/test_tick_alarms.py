"""The executor's tick without an rcl timer: LeanExecutor alarms (bt_ros.ros.spin), the
node's Periodic (bt_ros.ros.periodic) and services waited on every service_period.

The alarm must keep an rcl timer's schedule (rate, fixed phase, missed periods skipped,
no burst), and a BtExecutor on a LeanExecutor must tick as it does on an rcl timer:
rate, rate changes, stop/start (lifecycle), simulated time (an rcl timer on ROS time
then), and back to rcl timers when it leaves the LeanExecutor.
"""
from __future__ import annotations

import os
import tempfile
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from bt_ros.ros.spin import NS, Alarm

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from bt_ros.ros.executor import BtExecutor  # noqa: E402
from bt_ros.ros.spin import LeanExecutor  # noqa: E402

from ros_helpers import LeanRig  # noqa: E402

FOREVER = "root: {repeat: {name: forever, count: -1, child: {always_success: {name: ok}}}}\n"


# -- the schedule, without ROS ------------------------------------------------------------
def test_alarm_advance_keeps_the_phase_and_skips_missed_periods() -> None:
    alarm = Alarm(0.01, lambda: None, first_ns=1_000)
    period = 10_000_000
    alarm.advance(now_ns=1_000 + 3_000_000)  # called 3 ms late: the next stays on the phase
    assert alarm.next_ns == 1_000 + period
    alarm.advance(now_ns=1_000 + period + 35_000_000)  # 35 ms late: skip, do not catch up
    assert alarm.next_ns == 1_000 + 5 * period
    alarm.advance(now_ns=1_000 + 5 * period)  # exactly on time
    assert alarm.next_ns == 1_000 + 6 * period
    alarm.advance(now_ns=1_000 + 7 * period)  # one whole period late: due at once, as rcl
    assert alarm.next_ns == 1_000 + 7 * period


# -- alarms of a LeanExecutor -------------------------------------------------------------
class Rig(LeanRig):
    def __init__(self, service_period: float = 0.0) -> None:
        super().__init__("alarm", service_period)

    def spin_for(self, seconds: float, step: float = 0.2) -> None:
        super().spin_for(seconds, step)


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def test_alarm_rate_and_no_call_before_its_time(rig: Rig) -> None:
    stamps: list[int] = []
    started = time.monotonic_ns()
    alarm = rig.executor.add_alarm(0.01, lambda: stamps.append(time.monotonic_ns()))
    rig.spin_for(0.5)
    assert list(rig.node.timers) == []  # no rcl timer behind it
    first = started + 10_000_000
    for i, stamp in enumerate(stamps):
        assert stamp >= first + i * 10_000_000 - 1_000_000  # never early (1 ms for clock reads)
    assert 35 <= len(stamps) <= 51, len(stamps)
    rig.executor.cancel_alarm(alarm)
    count = len(stamps)
    rig.spin_for(0.05)
    assert len(stamps) == count


def test_late_alarm_skips_the_periods_it_missed(rig: Rig) -> None:
    stamps: list[int] = []

    def slow() -> None:
        stamps.append(time.monotonic_ns())
        if len(stamps) == 1:
            time.sleep(0.035)

    rig.executor.add_alarm(0.01, slow)
    rig.spin_until(lambda: len(stamps) >= 4)
    # The late call (at 35 ms) stands for the periods missed; the next ones fall on the
    # phase (40, 50 ms), not three calls at once to catch up: call 4 comes more than a
    # period after call 2.
    assert stamps[1] - stamps[0] >= 35_000_000
    assert stamps[3] - stamps[1] >= 9_500_000, [s - stamps[0] for s in stamps]


def test_alarm_cancelled_by_another_due_in_the_same_wake_is_not_called(rig: Rig) -> None:
    calls: list[str] = []
    later: dict[str, Any] = {}

    def first() -> None:
        calls.append("first")
        rig.executor.cancel_alarm(later["second"])

    rig.executor.add_alarm(0.02, first, first_in_s=0.02)
    later["second"] = rig.executor.add_alarm(0.02, lambda: calls.append("second"), first_in_s=0.02)
    rig.spin_until(lambda: len(calls) >= 3)
    assert "second" not in calls


def test_alarm_added_from_another_thread_ends_a_long_wait(rig: Rig) -> None:
    calls: list[int] = []
    adder = threading.Timer(0.1, lambda: rig.executor.add_alarm(10.0, lambda: calls.append(1), first_in_s=0.0))
    started = time.monotonic()
    adder.start()
    try:
        while not calls and time.monotonic() - started < 3.0:
            rig.executor.spin_once(timeout_sec=2.0)
    finally:
        adder.cancel()
    assert calls and time.monotonic() - started < 1.5


def test_services_are_waited_on_every_service_period_and_answered() -> None:
    rig = Rig(service_period=0.05)
    try:
        rig.executor.add_alarm(0.01, lambda: None)
        rig.node.create_service(Trigger, "ping", lambda req, resp: (setattr(resp, "message", "pong"), resp)[1])
        client = rig.node.create_client(Trigger, "ping")
        rig.spin_until(client.service_is_ready)
        rig.spin_for(0.1)
        waits = rig.executor.service_waits
        rig.spin_for(0.5)
        # 50 waits at 100 Hz, the services in about one in five (every 50 ms).
        assert 5 <= rig.executor.service_waits - waits <= 16, rig.executor.service_waits - waits
        for _ in range(5):
            sent = time.monotonic()
            future = client.call_async(Trigger.Request())
            rig.spin_until(future.done, timeout=2.0)
            assert future.result().message == "pong"
            assert time.monotonic() - sent < 0.05 + 0.25  # the period, and room for a loaded machine
    finally:
        rig.close()


# -- the BtExecutor's tick ----------------------------------------------------------------
class Node:
    """A BtExecutor ticking FOREVER, in its own context, spun by ``executor``."""

    def __init__(self, executor: str = "lean", node_class: Any = BtExecutor, **params: Any) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        fd, self.path = tempfile.mkstemp(suffix=".yaml", prefix="bt_ros_alarm_")
        with os.fdopen(fd, "w") as f:
            f.write(FOREVER)
        overrides = [Parameter("tree_file", value=self.path), Parameter("tick_rate_hz", value=100.0)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.bt = node_class(f"bt_alarm_{time.monotonic_ns()}", parameter_overrides=overrides, context=self.context)
        self.executor: Any = (LeanExecutor(context=self.context, service_period=0.05) if executor == "lean"
                              else SingleThreadedExecutor(context=self.context))
        self.executor.add_node(self.bt)

    def ticks_in(self, seconds: float) -> int:
        self.spin(0.05)
        before = self.bt.state.stats.count
        self.spin(seconds)
        return self.bt.state.stats.count - before

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.2)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.bt.destroy_node()
        rclpy.shutdown(context=self.context)
        os.unlink(self.path)


def tick_timer_is_rcl(bt: BtExecutor) -> bool:
    periodic = bt._tick_timer
    assert periodic is not None
    return periodic.timer is not None and periodic.timer in list(bt.timers)


@pytest.mark.parametrize("executor", ["lean", "single"])
def test_tick_rate_and_a_rate_change_alarm_and_rcl_timer_alike(executor: str) -> None:
    n = Node(executor)
    try:
        assert tick_timer_is_rcl(n.bt) is (executor != "lean")
        assert (n.bt._status_timer.alarm is not None) is (executor == "lean")
        assert 75 <= n.ticks_in(1.0) <= 101
        assert n.bt.set_parameters([Parameter("tick_rate_hz", value=40.0)])[0].successful
        assert tick_timer_is_rcl(n.bt) is (executor != "lean")
        assert 30 <= n.ticks_in(1.0) <= 41
        assert n.bt.state.stats.overruns == 0
    finally:
        n.close()


def test_leaving_the_lean_executor_brings_the_rcl_timers_back() -> None:
    n = Node("lean")
    try:
        n.ticks_in(0.1)
        n.executor.remove_node(n.bt)
        assert tick_timer_is_rcl(n.bt) and n.bt._status_timer.timer is not None
        assert n.executor._alarms == ()
        single = SingleThreadedExecutor(context=n.context)
        single.add_node(n.bt)
        before = n.bt.state.stats.count
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            single.spin_once(timeout_sec=0.05)
        assert n.bt.state.stats.count - before >= 15
        single.shutdown(timeout_sec=1.0)
    finally:
        n.close()


def test_use_sim_time_ticks_on_an_rcl_timer_that_follows_clock() -> None:
    from rosgraph_msgs.msg import Clock

    n = Node("lean", use_sim_time=True)
    try:
        assert tick_timer_is_rcl(n.bt)
        assert n.ticks_in(0.3) == 0  # no /clock: ROS time stands still, nothing ticks
        clock = n.bt.create_publisher(Clock, "/clock", 10)
        sim = 1_000_000_000
        end = time.monotonic() + 3.0
        while n.bt.state.stats.count < 5 and time.monotonic() < end:
            sim += 20_000_000
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(sim, NS)
            clock.publish(msg)
            n.spin(0.02)
        assert n.bt.state.stats.count >= 5
        assert n.bt.set_parameters([Parameter("use_sim_time", value=False)])[0].successful
        assert not tick_timer_is_rcl(n.bt) and n.bt._tick_timer is not None and n.bt._tick_timer.alarm is not None
        assert n.ticks_in(0.3) >= 20
    finally:
        n.close()


def test_lifecycle_deactivate_stops_the_alarm_and_activate_starts_it() -> None:
    from bt_ros.ros.lifecycle import LifecycleBtExecutor

    n = Node("lean", node_class=LifecycleBtExecutor)
    try:
        assert n.bt._tick_timer is None and n.ticks_in(0.1) == 0
        n.bt.trigger_configure()
        n.bt.trigger_activate()
        assert n.bt._tick_timer is not None and n.bt._tick_timer.alarm is not None
        assert n.ticks_in(0.3) >= 20
        n.bt.trigger_deactivate()
        assert n.bt._tick_timer is None and len(n.executor._alarms) == 1  # the status alarm
        assert n.ticks_in(0.2) == 0
        n.bt.trigger_activate()
        assert n.ticks_in(0.3) >= 20
    finally:
        n.close()


def test_destroying_the_node_ends_its_alarms() -> None:
    n = Node("lean")
    try:
        n.ticks_in(0.1)
        assert len(n.executor._alarms) == 2
        count = n.bt.state.stats.count
        n.bt.destroy_node()
        assert n.executor._alarms == ()
        end = time.monotonic() + 0.2
        while time.monotonic() < end:
            n.executor.spin_once(timeout_sec=0.05)  # would raise from a tick of the destroyed node
        assert n.bt.state.stats.count == count
        # Leaving the executor after the node is gone brings no rcl timer back to it.
        n.executor.remove_node(n.bt)
        assert n.bt._tick_timer is not None and n.bt._tick_timer.timer is None and n.bt._tick_timer.alarm is None
    finally:
        n.executor.shutdown(timeout_sec=1.0)
        rclpy.shutdown(context=n.context)
        os.unlink(n.path)


def test_alarm_added_by_a_callback_needs_no_early_wake_up(rig: Rig) -> None:
    """An alarm added on the executor's own thread (by a callback) is seen by the next
    wait: no guard trigger for it, so that wait is not cut short (one wake-up, at the
    new alarm; a trigger would make it two)."""
    calls: list[str] = []
    first: dict[str, Any] = {}

    def once() -> None:
        calls.append("first")
        rig.executor.cancel_alarm(first["alarm"])
        rig.executor.add_alarm(10.0, lambda: calls.append("added"), first_in_s=0.04)

    first["alarm"] = rig.executor.add_alarm(0.01, once, first_in_s=0.0)
    rig.spin_until(lambda: "first" in calls)
    started, spins = time.monotonic(), 0
    while "added" not in calls and time.monotonic() - started < 2.0:
        rig.executor.spin_once(timeout_sec=0.19)
        spins += 1
    assert calls == ["first", "added"]
    assert spins == 1 and time.monotonic() - started >= 0.03, spins

"""LeanExecutor's wait on its wake-up file (bt_ros.ros.spin ``_WakeGuard``).

A wait whose only entities are the executor's own guard conditions (services left out
until their service_period is due) is a ``select`` on a file that every trigger of the
executor's guard makes readable, not an rcl wait. It must end for everything an rcl wait
ends for (a wake from another thread, a task, a new entity, shutdown, a signal) and must
never be used while anything else (subscription, timer, client, guard of a node, action)
could have work: those must still be dispatched at once.
"""
from __future__ import annotations

import gc
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.action import ActionClient  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from test_msgs.action import Fibonacci  # noqa: E402

from bt_ros.ros.spin import FAST_WAIT_MAX_NS, LeanExecutor  # noqa: E402

from ros_helpers import LeanRig  # noqa: E402


class Rig(LeanRig):
    """A node in its own context on a LeanExecutor; ``services``: with rclpy's parameter
    and type-description services (then waited on every ``service_period``)."""

    def __init__(self, services: bool = False, service_period: float = 0.05) -> None:
        super().__init__("wait_set", service_period, start_parameter_services=services,
                         parameter_overrides=[Parameter("start_type_description_service", value=services)])
        self.executor.spin_once(timeout_sec=0.0)  # the first wait builds the lists

    def timed_spin(self, timeout: float) -> float:
        """Seconds one spin_once took."""
        started = time.monotonic()
        self.executor.spin_once(timeout_sec=timeout)
        return time.monotonic() - started


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def settle(rig: Rig) -> None:
    """Spin until a wait is a select (the first after a rebuild looks at QoS events: rcl's)."""
    waits = rig.executor.fast_waits
    for _ in range(5):
        rig.executor.spin_once(timeout_sec=0.0)
        if rig.executor.fast_waits > waits:
            return
    raise AssertionError("no select")


def later(seconds: float, action: Callable[[], Any]) -> threading.Timer:
    timer = threading.Timer(seconds, action)
    timer.start()
    return timer


# -- when the file is waited on -------------------------------------------------------------
def test_guards_only_wait_is_a_select_and_times_out_on_time(rig: Rig) -> None:
    waits = rig.executor.fast_waits
    took = rig.timed_spin(0.05)
    assert rig.executor.fast_waits == waits + 1
    assert 0.045 <= took < 0.045 + 0.15  # the whole timeout, never early
    # Longer than FAST_WAIT_MAX_NS (a signal's delivery bound) or forever: an rcl wait.
    later(FAST_WAIT_MAX_NS / 1e9 + 0.05, rig.executor.wake)
    rig.timed_spin(FAST_WAIT_MAX_NS / 1e9 + 1.0)
    assert rig.executor.fast_waits == waits + 1


def test_services_are_in_an_rcl_wait_every_service_period_and_answered() -> None:
    rig = Rig(services=True)
    try:
        rig.executor.add_alarm(0.01, lambda: None)
        client = rig.node.create_client(Trigger, "ping")
        rig.node.create_service(Trigger, "ping", lambda req, resp: (setattr(resp, "message", "pong"), resp)[1])
        rig.spin_until(client.service_is_ready)
        # The client is an rcl entity with possible work: no select while it exists.
        fast = rig.executor.fast_waits
        future = client.call_async(Trigger.Request())
        rig.spin_until(future.done, timeout=2.0)
        assert future.result().message == "pong" and rig.executor.fast_waits == fast
        rig.node.destroy_client(client)
        end = time.monotonic() + 0.5
        fast, svc = rig.executor.fast_waits, rig.executor.service_waits
        while time.monotonic() < end:
            rig.executor.spin_once(timeout_sec=0.2)
        # 50 waits at 100 Hz: one in five with the services (an rcl wait), the rest selects.
        assert 4 <= rig.executor.service_waits - svc <= 16
        assert rig.executor.fast_waits - fast >= 15
        # A request from a node spun elsewhere is answered within service_period (and room for load).
        other = rclpy.create_node(f"asker_{time.monotonic_ns()}", context=rig.context)
        side = SingleThreadedExecutor(context=rig.context)
        side.add_node(other)
        spinner = threading.Thread(target=side.spin, daemon=True)
        spinner.start()
        try:
            asker = other.create_client(Trigger, "ping")
            rig.spin_until(asker.service_is_ready)
            for _ in range(3):
                sent = time.monotonic()
                asked = asker.call_async(Trigger.Request())
                rig.spin_until(asked.done, timeout=2.0)
                assert asked.result().message == "pong"
                assert time.monotonic() - sent < 0.05 + 0.25
        finally:
            side.shutdown(timeout_sec=1.0)
            spinner.join(timeout=2.0)
            other.destroy_node()
    finally:
        rig.close()


@pytest.mark.parametrize("entity", ["subscription", "timer", "guard", "action client"])
def test_no_select_while_an_entity_may_have_work(rig: Rig, entity: str) -> None:
    node = rig.node
    made: Any
    if entity == "subscription":
        made = node.create_subscription(String, "chatter", lambda m: None, 10)
    elif entity == "timer":
        made = node.create_timer(10.0, lambda: None)
    elif entity == "guard":
        made = node.create_guard_condition(lambda: None)
    else:
        made = ActionClient(node, Fibonacci, "fib")
    rig.executor.spin_once(timeout_sec=0.0)  # rebuild with it
    waits = rig.executor.fast_waits
    for _ in range(3):
        rig.executor.spin_once(timeout_sec=0.01)
    assert rig.executor.fast_waits == waits
    # Gone again: the waits are selects again.
    {"subscription": node.destroy_subscription, "timer": node.destroy_timer,
     "guard": node.destroy_guard_condition, "action client": lambda c: c.destroy()}[entity](made)
    for _ in range(3):
        rig.executor.spin_once(timeout_sec=0.01)
    assert rig.executor.fast_waits >= waits + 2


def test_a_message_is_dispatched_at_once_and_its_subscription_leaves_the_select(rig: Rig) -> None:
    got: list[float] = []
    pub = rig.node.create_publisher(String, "topic", 10)
    rig.node.create_subscription(String, "topic", lambda m: got.append(time.monotonic()), 10)
    rig.spin_until(lambda: pub.get_subscription_count() > 0)
    waits = rig.executor.fast_waits
    sent: list[float] = []
    timer = later(0.05, lambda: (sent.append(time.monotonic()), pub.publish(String(data="x"))))
    try:
        end = time.monotonic() + 1.0
        while not got and time.monotonic() < end:
            rig.executor.spin_once(timeout_sec=0.19)  # a select would sleep through the message
    finally:
        timer.cancel()
    assert got and got[0] - sent[0] < 0.1  # woke for the message, not at the timeout
    assert rig.executor.fast_waits == waits


# -- what ends a select ---------------------------------------------------------------------------
def test_wake_and_task_from_another_thread_end_the_select(rig: Rig) -> None:
    later(0.03, rig.executor.wake)
    waits = rig.executor.fast_waits
    assert rig.timed_spin(0.19) < 0.15
    assert rig.executor.fast_waits == waits + 1
    ran: list[str] = []
    later(0.03, lambda: rig.executor.create_task(lambda: ran.append("task")))
    deadline = time.monotonic() + 0.15
    while not ran and time.monotonic() < deadline:
        rig.executor.spin_once(timeout_sec=0.19)
    assert ran and time.monotonic() < deadline
    # The trigger was used up: the next select waits its whole timeout again.
    assert rig.timed_spin(0.05) >= 0.045


def test_entity_created_in_another_thread_joins_the_next_wait(rig: Rig) -> None:
    got: list[str] = []
    pub = rig.node.create_publisher(String, "late", 10)
    settle(rig)
    rebuilds = rig.executor.rebuilds
    later(0.03, lambda: rig.node.create_subscription(String, "late", lambda m: got.append(m.data), 10))
    assert rig.timed_spin(0.19) < 0.15  # rclpy's wake() for the new entity
    rig.executor.spin_once(timeout_sec=0.0)
    assert rig.executor.rebuilds == rebuilds + 1
    rig.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(String(data="hello"))
    rig.spin_until(lambda: got == ["hello"], timeout=2.0)


def test_shutdown_from_another_thread_ends_the_select(rig: Rig) -> None:
    later(0.03, lambda: rig.executor.shutdown(timeout_sec=0.0))
    assert rig.timed_spin(0.19) < 0.15


def test_context_shutdown_ends_the_select_with_external_shutdown(rig: Rig) -> None:
    later(0.03, lambda: rclpy.shutdown(context=rig.context))
    started = time.monotonic()
    with pytest.raises(ExternalShutdownException):
        rig.executor.spin_once(timeout_sec=0.19)
    assert time.monotonic() - started < 0.15


class Signalled(Exception):
    pass


def test_a_signal_handler_runs_during_the_select_and_its_error_ends_it(rig: Rig) -> None:
    def handler(signum: int, frame: Any) -> None:
        raise Signalled()

    previous = signal.signal(signal.SIGUSR1, handler)
    try:
        waits = rig.executor.fast_waits
        later(0.03, lambda: os.kill(os.getpid(), signal.SIGUSR1))
        started = time.monotonic()
        with pytest.raises(Signalled):
            rig.executor.spin_once(timeout_sec=0.19)
        assert time.monotonic() - started < 0.15 and rig.executor.fast_waits == waits + 1
    finally:
        signal.signal(signal.SIGUSR1, previous)
    rig.executor.spin_once(timeout_sec=0.01)  # and spinning goes on


# -- the same schedule either way --------------------------------------------------------------
def test_alarms_keep_their_schedule_with_select_and_with_rcl_waits(rig: Rig) -> None:
    """Differential: the same alarms, once with selects, once forced onto rcl waits."""
    def run(fast: bool) -> list[int]:
        stamps: list[int] = []
        alarm = rig.executor.add_alarm(0.01, lambda: stamps.append(time.monotonic_ns()))
        rig.executor.spin_once(timeout_sec=0.0)
        rig.executor._fast = rig.executor._fast_quick = fast
        first, waits = alarm.next_ns, rig.executor.fast_waits
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            rig.executor.spin_once(timeout_sec=0.2)
        rig.executor.cancel_alarm(alarm)
        assert (rig.executor.fast_waits > waits) is fast
        assert all(s >= first + i * 10_000_000 for i, s in enumerate(stamps[:1]))
        return [s - first for s in stamps]

    for fast in (True, False):
        offsets = run(fast)
        assert 12 <= len(offsets) <= 31, (fast, len(offsets))
        # Never early; each call at or after its slot of the fixed phase.
        slots = [0]
        for offset in offsets[1:]:
            slots.append(max(slots[-1] + 10_000_000, (offset // 10_000_000) * 10_000_000))
        assert all(o >= s for o, s in zip(offsets, slots)), (fast, offsets)
        rig.executor.wake()  # rebuild: the flags computed again
        rig.executor.spin_once(timeout_sec=0.0)


# -- the file's life ---------------------------------------------------------------------------
def test_the_wake_up_file_is_closed_with_the_executor() -> None:
    context = Context()
    rclpy.init(context=context)
    try:
        def open_fds() -> int:
            return len(os.listdir("/proc/self/fd"))

        gc.collect()
        before = open_fds()
        for _ in range(5):
            executor = LeanExecutor(context=context)
            executor.spin_once(timeout_sec=0.0)
            executor.shutdown(timeout_sec=0.0)
            executor.wake()  # after shutdown: no trigger, no error
        del executor
        gc.collect()
        assert open_fds() <= before
    finally:
        rclpy.shutdown(context=context)


def test_without_an_eventfd_every_wait_is_rcls(monkeypatch: pytest.MonkeyPatch) -> None:
    import bt_ros.ros.spin as spin

    def no_eventfd(*args: Any) -> int:
        raise OSError("no eventfd here")

    monkeypatch.setattr(spin.os, "eventfd", no_eventfd)
    rig = Rig()
    try:
        assert rig.executor._wake_guard.fd is None
        calls: list[int] = []
        rig.executor.add_alarm(0.01, lambda: calls.append(1))
        later(0.03, rig.executor.wake)
        assert rig.timed_spin(0.19) < 0.15  # the rcl guard alone ends the wait
        rig.spin_until(lambda: len(calls) >= 5, timeout=2.0)
        assert rig.executor.fast_waits == 0
    finally:
        rig.close()

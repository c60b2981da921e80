"""LeanExecutor (bt_ros.ros.spin) against real rclpy entities: it must behave like
rclpy's SingleThreadedExecutor (timers, subscriptions, services and clients, actions,
coroutine callbacks, tasks, QoS events, errors, shutdown) while building its wait set
only when an entity is added or removed."""
from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.action import ActionClient, ActionServer  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.task import Future  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from test_msgs.action import Fibonacci  # noqa: E402

from ros_helpers import LeanRig  # noqa: E402


class Rig(LeanRig):
    """One node in its own context, spun by a LeanExecutor."""


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def test_timer_keeps_its_rate_without_rebuilding_the_wait_set(rig: Rig) -> None:
    stamps: list[float] = []
    rig.node.create_timer(0.01, lambda: stamps.append(time.monotonic()))
    rig.spin_until(lambda: len(stamps) >= 2)
    built = rig.executor.rebuilds
    rig.spin_until(lambda: len(stamps) >= 42)
    assert rig.executor.rebuilds == built  # 40 wake-ups, one wait set
    span = stamps[-1] - stamps[-41]
    assert 0.3 < span < 1.0, span  # 40 periods of 10 ms, with room for a loaded machine


def test_entities_created_and_destroyed_in_callbacks(rig: Rig) -> None:
    fired: list[str] = []
    later: dict[str, Any] = {}

    def first() -> None:
        rig.node.destroy_timer(later["first"])
        fired.append("first")
        later["second"] = rig.node.create_timer(0.01, second)

    def second() -> None:
        fired.append("second")
        rig.node.destroy_timer(later["second"])

    def doomed() -> None:
        fired.append("doomed")

    # Both fall due in the same wait, the first (created first) before the other, which it
    # destroys: the other must not run (rclpy skips an entity destroyed meanwhile).
    later["first"] = rig.node.create_timer(0.02, lambda: (rig.node.destroy_timer(later["doomed"]), first()))
    later["doomed"] = rig.node.create_timer(0.02, doomed)
    rig.spin_until(lambda: "second" in fired)
    rig.spin_for(0.1)
    assert fired == ["first", "second"]
    assert list(rig.node.timers) == []


def test_subscription_service_client_and_done_callback(rig: Rig) -> None:
    got: list[str] = []
    rig.node.create_subscription(String, "chatter", lambda msg: got.append(msg.data), 10)
    pub = rig.node.create_publisher(String, "chatter", 10)
    rig.node.create_service(Trigger, "ping", lambda req, resp: (setattr(resp, "message", "pong"), resp)[1])
    client = rig.node.create_client(Trigger, "ping")
    rig.spin_until(lambda: pub.get_subscription_count() == 1 and client.service_is_ready())
    pub.publish(String(data="hello"))
    rig.spin_until(lambda: got == ["hello"])
    answers: list[str] = []
    future = client.call_async(Trigger.Request())
    future.add_done_callback(lambda f: answers.append(f.result().message))  # runs as an executor task
    rig.spin_until(lambda: answers == ["pong"])


def test_coroutine_callback_holds_its_group_until_it_ends(rig: Rig) -> None:
    gate: Future = Future()
    events: list[str] = []

    async def waits() -> None:
        events.append("started")
        await gate
        events.append("finished")

    timer = rig.node.create_timer(0.01, waits)  # default group: mutually exclusive
    other = rig.node.create_timer(0.01, lambda: events.append("other"))
    rig.spin_until(lambda: "started" in events)
    rig.node.destroy_timer(timer)
    rig.spin_for(0.1)
    assert "other" not in events  # same group, still executing the coroutine
    gate.set_result(None)
    rig.spin_until(lambda: "finished" in events and "other" in events)
    rig.node.destroy_timer(other)


def test_callback_exception_raised_from_spin_once_and_spinning_goes_on(rig: Rig) -> None:
    calls: list[int] = []

    def boom() -> None:
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("boom")

    rig.node.create_timer(0.01, boom)
    with pytest.raises(RuntimeError, match="boom"):
        rig.spin_until(lambda: False, timeout=2.0)
    rig.spin_until(lambda: len(calls) >= 3)


def test_create_task_runs_and_its_error_is_raised(rig: Rig) -> None:
    done: list[int] = []
    task = rig.executor.create_task(lambda: done.append(7))
    rig.spin_until(task.done)
    assert done == [7]
    bad = rig.executor.create_task(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        rig.spin_until(bad.done)


def test_action_goal_result_and_cancel(rig: Rig) -> None:
    def execute(goal_handle: Any) -> Any:
        goal_handle.succeed()
        result = Fibonacci.Result()
        result.sequence = [0, 1, goal_handle.request.order]
        return result

    server = ActionServer(rig.node, Fibonacci, "fib", execute)
    client = ActionClient(rig.node, Fibonacci, "fib")
    rig.spin_until(client.server_is_ready)
    goal = Fibonacci.Goal()
    goal.order = 5
    sent = client.send_goal_async(goal)
    handle = rig.spin_until(lambda: sent.done() and sent.result())
    assert handle.accepted
    result = handle.get_result_async()
    rig.spin_until(result.done)
    assert list(result.result().result.sequence) == [0, 1, 5]
    client.destroy()
    server.destroy()


def test_qos_event_reaches_its_callback(rig: Rig) -> None:
    """QoS events are looked at once a second (EVENT_CHECK_PERIOD), not lost."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    seen: list[Any] = []
    callbacks = SubscriptionEventCallbacks(incompatible_qos=seen.append)
    reliable = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    rig.node.create_subscription(String, "qos_clash", lambda _m: None, reliable, event_callbacks=callbacks)
    rig.node.create_publisher(String, "qos_clash", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    rig.spin_until(lambda: seen, timeout=5.0)


def test_shutdown_stops_and_releases(rig: Rig) -> None:
    ticks: list[int] = []
    rig.node.create_timer(0.01, lambda: ticks.append(1))
    rig.spin_until(lambda: ticks)
    assert rig.executor.shutdown(timeout_sec=1.0)
    before = len(ticks)
    rig.executor.spin_once(timeout_sec=0.05)  # a no-op after shutdown
    assert len(ticks) == before
    timer = rig.node.create_timer(1.0, lambda: None)
    rig.node.destroy_timer(timer)  # the executor holds no handle any more


def test_guard_condition_left_for_the_next_wait_is_not_lost(rig: Rig) -> None:
    """A callback that creates an entity makes the lists stale: what was ready after it
    runs after the next wait; a guard condition's trigger must survive that."""
    fired: list[str] = []
    made: list[Any] = []

    def makes_a_timer() -> None:
        fired.append("sub")
        made.append(rig.node.create_timer(10.0, lambda: None))  # stale: the rest waits a round

    rig.node.create_subscription(String, "poke", lambda _m: makes_a_timer(), 10)
    pub = rig.node.create_publisher(String, "poke", 10)
    gc = rig.node.create_guard_condition(lambda: fired.append("guard"))
    rig.spin_until(lambda: pub.get_subscription_count() == 1)
    pub.publish(String(data="x"))
    time.sleep(0.2)  # the message is in; the guard triggers before the one wait that sees both
    gc.trigger()
    rig.spin_until(lambda: "guard" in fired and "sub" in fired)
    rig.spin_for(0.05)
    assert sorted(fired) == ["guard", "sub"]


def test_work_in_progress_is_seen_from_another_thread(rig: Rig) -> None:
    """The executor's work count (what rclpy's shutdown is meant to wait on; rclpy 7.1's
    shutdown skips the wait) sees a callback in progress and its end, without a lock."""
    import threading

    state: list[str] = []

    def slow() -> None:
        state.append("started")
        time.sleep(0.3)
        state.append("finished")

    timer = rig.node.create_timer(0.01, slow)
    answers: list[bool] = []

    def watch() -> None:
        while "started" not in state:
            time.sleep(0.005)
        answers.append(rig.executor._work_tracker.wait(0.05))  # still running
        answers.append(rig.executor._work_tracker.wait(2.0))
        answers.append("finished" in state)

    watcher = threading.Thread(target=watch)
    watcher.start()
    rig.spin_until(lambda: "finished" in state)
    rig.node.destroy_timer(timer)
    watcher.join(timeout=5.0)
    assert answers == [False, True, True]

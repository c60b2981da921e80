"""The ROS side of bt_ros web without a browser: the feed follows a real executor (its
~/tree, /diagnostics), notices it appear and vanish, and the executor sends a change
held back by tree_topic_period as the period ends while someone watches."""
from __future__ import annotations

import json
import time

import pytest

pytest.importorskip("rclpy")

from std_msgs.msg import Int32, String  # noqa: E402

from bt_ros.ros.qos import latched_profile  # noqa: E402
from bt_ros.ros.web_feed import WebFeed  # noqa: E402
from bt_ros.web.hub import Hub  # noqa: E402

from ros_helpers import Peer, RosHarness  # noqa: E402

GATE = """
root:
  reactive_fallback:
    name: gatekeeper
    children:
      - condition: {name: gate, topic: gate, type: std_msgs/msg/Int32, expr: "msg.data % 2 == 1"}
      - wait: {name: hold, seconds: 1000}
"""


def until(predicate, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"{what} not within {timeout} s")


def test_feed_follows_an_executor_and_marks_it_gone_when_it_stops():
    name = "/web_feed_test/bt_executor"
    hub = Hub()
    feed = WebFeed(hub, None).start()
    client = hub.join(name)
    events: list[tuple[str, str, str]] = []
    h = RosHarness(GATE, namespace="/web_feed_test", on_finish="restart")

    def pulled(kind: str) -> list:
        if h.context.ok():
            h.spin(0.03)  # the executor runs in this thread, the feed in its own
        else:
            time.sleep(0.03)
        events.extend(client.take(0.0))
        return [json.loads(data) for k, who, data in events if k == kind and (kind == "fleet" or who == name)]

    def fleet() -> dict:
        found = pulled("fleet")
        return {f["name"]: f for f in found[-1]} if found else {}

    try:
        until(lambda: fleet().get(name, {}).get("status") == "RUNNING", 20, "the executor in the fleet")
        trees = pulled("tree")
        assert trees and trees[-1]["doc"]["root"]["path"] == "gatekeeper" and trees[-1]["received_at"] > 0
        diag = until(lambda: pulled("diag"), 5, "its /diagnostics")[-1]["values"]
        assert {"achieved_rate_hz", "tick_ms_worst", "overruns", "level"} <= set(diag)
    finally:
        h.close()
    try:
        gone = until(lambda: fleet().get(name, {}).get("present") is False and fleet()[name], 15, "it marked gone")
        assert gone["gone_at"] > 0
    finally:
        hub.leave(client)
        feed.close()


def test_a_change_held_back_by_the_period_goes_out_as_the_period_ends_while_watched():
    """No periodic tick for 10 s (tick_rate_hz 0.1) nor periodic report (status_period 60),
    tree_topic_period 1 s: of two changes 0.2 s apart, the second arrives about 1 s after
    the first, as the period ends, not at the next tick."""
    with RosHarness(GATE, tick_rate_hz=0.1, status_period=60.0, tree_topic_period=1.0, on_finish="restart") as h, \
            Peer("watcher") as peer:
        got: list[tuple[float, str]] = []
        peer.node.create_subscription(String, h.bt.get_fully_qualified_name() + "/tree",
                                      lambda m: got.append((time.monotonic(), json.loads(m.data)["status"])),
                                      latched_profile(depth=10))
        pub = h.peer.create_publisher(Int32, "gate", 10)

        def spin(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                h.spin(0.01)
                peer.executor.spin_once(timeout_sec=0.0)

        h.spin_until(lambda: h.bt._tree_pub.get_subscription_count() > 0, 10)  # the watcher is seen
        pub.publish(Int32(data=2))  # FAILURE: the fallback waits (RUNNING)
        end = time.monotonic() + 5
        while time.monotonic() < end and not (h.tree.root.status.name == "RUNNING" and got):
            spin(0.05)
        spin(1.3)  # more than a period since the last snapshot: the next change goes out at once
        got.clear()
        pub.publish(Int32(data=1))  # SUCCESS (early tick)
        spin(0.2)
        pub.publish(Int32(data=2))  # RUNNING again, inside the period: held back
        end = time.monotonic() + 3.0
        while time.monotonic() < end and [s for _, s in got][-1:] != ["RUNNING"]:
            spin(0.02)
        assert [s for _, s in got] == ["SUCCESS", "RUNNING"], got
        held = got[1][0] - got[0][0]
        assert 0.7 < held < 1.5, f"the held-back change arrived {held:.2f} s after the first (period 1 s)"

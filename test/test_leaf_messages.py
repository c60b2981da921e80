"""The publish leaf's message caching against real rclpy: a constant message is built
once and, from its second publish on, sent as its CDR bytes; a templated one is rebuilt
only when a blackboard key it reads changed. Every check compares what a real
subscriber receives (as messages and as raw bytes) with a message built afresh.
"""
from __future__ import annotations

import random

from rclpy.serialization import serialize_message
from std_msgs.msg import Int32MultiArray, String

from bt_ros.blackboard import Blackboard
from bt_ros.ros.interfaces import build_message
from bt_ros.ros.leaves import _Message
from bt_ros.status import SUCCESS
from bt_ros.templates import compile_value

from ros_helpers import RosHarness

DEPTH = 200  # subscriber and publisher queue: nothing is dropped in these bursts


def _publishing_tree(*leaves: str, blackboard: str = "{}") -> str:
    children = "\n".join(f"      - {leaf}" for leaf in leaves)
    return f"""
blackboard: {blackboard}
root:
  sequence:
    name: main
    children:
{children}
"""


def _ready(h: RosHarness, *topics: str) -> None:
    h.spin_until(lambda: all(h.bt.count_subscribers(t) >= 1 for t in topics), 5.0)


def _tick(h: RosHarness, times: int = 1) -> None:
    for _ in range(times):
        assert h.tree.tick() is SUCCESS


def test_a_constant_message_is_published_correctly_every_time_and_its_bytes_are_the_messages():
    tree = _publishing_tree(
        "action: {name: arr, topic: arr, type: std_msgs/msg/Int32MultiArray, "
        f"msg: {{data: [1, 2, 3], layout: {{data_offset: 7}}}}, qos: {{depth: {DEPTH}}}}}")
    with RosHarness(tree, autostart=False) as h:
        got: list = []
        raw: list = []
        h.peer.create_subscription(Int32MultiArray, "arr", got.append, DEPTH)
        h.peer.create_subscription(Int32MultiArray, "arr", raw.append, DEPTH, raw=True)
        _ready(h, "/arr")
        leaf = h.tree.by_path["main/arr"]
        _tick(h, 60)
        h.spin_until(lambda: len(got) == 60 and len(raw) == 60, 5.0)
        expected = Int32MultiArray(data=[1, 2, 3])
        expected.layout.data_offset = 7
        assert all(m == expected for m in got)
        # The first publish sent the message, the 59 others its cached bytes: all the same CDR.
        assert set(raw) == {serialize_message(expected)}
        assert leaf._raw == serialize_message(expected)
        # Nothing the publishes did changed the cached message.
        assert leaf.message.latest(h.tree.blackboard) == expected
        assert list(leaf.message.latest(h.tree.blackboard).data) == [1, 2, 3]


def test_a_templated_message_follows_every_blackboard_write_and_reaches_the_subscriber():
    tree = _publishing_tree(
        f"action: {{name: say, topic: say, type: std_msgs/msg/String, msg: {{data: 'hello ${{who}} #${{n}}'}}, "
        f"qos: {{depth: {DEPTH}}}}}",
        blackboard="{who: world, n: 0, other: 0}")
    with RosHarness(tree, autostart=False) as h:
        got: list = []
        raw: list = []
        h.peer.create_subscription(String, "say", got.append, DEPTH)
        h.peer.create_subscription(String, "say", raw.append, DEPTH, raw=True)
        _ready(h, "/say")
        bb = h.tree.blackboard
        leaf = h.tree.by_path["main/say"]
        expected = []
        for step in range(40):
            what = step % 4
            if what == 0:
                bb.set("n", bb.get("n") + 1)  # a key the message reads
            elif what == 1:
                bb.set("other", step)  # a key it does not read
            elif what == 2:
                bb.update({"who": random.choice(["world", "mars", "venus"])})
            # what == 3: nothing written between two publishes
            _tick(h)
            expected.append(f"hello {bb.get('who')} #{bb.get('n')}")
        bb.reset()  # back to the file's values
        _tick(h)
        expected.append("hello world #0")
        h.spin_until(lambda: len(got) == len(expected) and len(raw) == len(expected), 5.0)
        assert [m.data for m in got] == expected
        assert raw == [serialize_message(String(data=text)) for text in expected]
        assert leaf.message.latest(bb) == String(data="hello world #0")


def test_a_set_leaf_writing_a_key_the_message_reads_changes_the_next_message():
    tree = _publishing_tree(
        "set: {name: count, values: {n: 'n + 1'}}",
        f"action: {{name: say, topic: say, type: std_msgs/msg/String, msg: {{data: 'n=${{n}}'}}, qos: {{depth: {DEPTH}}}}}",
        f"action: {{name: same, topic: same, type: std_msgs/msg/String, msg: {{data: '${{who}}'}}, "
        f"qos: {{depth: {DEPTH}}}}}",
        blackboard="{n: 0, who: me}")
    with RosHarness(tree, autostart=False) as h:
        said: list = []
        same: list = []
        h.peer.create_subscription(String, "say", said.append, DEPTH)
        h.peer.create_subscription(String, "same", same.append, DEPTH)
        _ready(h, "/say", "/same")
        _tick(h, 25)
        h.spin_until(lambda: len(said) == 25 and len(same) == 25, 5.0)
        assert [m.data for m in said] == [f"n={i}" for i in range(1, 26)]
        assert {m.data for m in same} == {"me"}


def test_latest_equals_a_fresh_build_after_any_sequence_of_writes():
    """Differential, without ROS traffic: the cached path against building every time."""
    rng = random.Random(11)
    values = compile_value({"data": [1, "${a}", 3], "layout": {"data_offset": "${b}"}})
    message = _Message(Int32MultiArray, values)
    bb = Blackboard({"a": 1, "b": 2, "c": 3})
    builds = 0
    real_build = message.msg_type

    for _step in range(400):
        op = rng.randrange(7)
        key = rng.choice("abc")
        value = rng.choice([0, 1, 2, 5, 7])
        if op == 0:
            bb.set(key, value)
        elif op == 1:
            bb.update({key: value, rng.choice("abc"): rng.choice([0, 1])})
        elif op == 2:
            bb.reset()
        elif op == 3:  # a plugin writing the dict directly, then moving the revision (the contract)
            bb.data[key] = value
            bb.revision += 1
        # op 4..6: no write
        before = message._built_at
        got = message.latest(bb)
        builds += message._built_at != before
        fresh = build_message(real_build, values.render(bb.data))
        assert got == fresh
        assert list(got.data) == [1, bb.data["a"], 3] and got.layout.data_offset == bb.data["b"]
    assert 0 < builds < 400  # some publishes were served from the cache, some rebuilt


def test_a_rebuild_happens_exactly_when_a_key_the_fields_read_changes():
    values = compile_value({"data": "${a} and ${b}"})
    message = _Message(String, values)
    bb = Blackboard({"a": "x", "b": "y", "c": 0})
    first = message.latest(bb)
    assert first == String(data="x and y")
    bb.set("c", 1)  # a key the message does not read
    bb.set("a", "x")  # the value a key already holds: no change
    assert message.latest(bb) is first
    bb.update({"b": "z", "c": 2})
    second = message.latest(bb)
    assert second is not first and second == String(data="x and z")
    assert first == String(data="x and y")  # the earlier message was not reused and changed
    bb.revision += 1  # a write around the API may have changed any key
    third = message.latest(bb)
    assert third is not second and third == second
    bb.reset()
    assert message.latest(bb) == String(data="x and y")
    # With the blackboard's memo off, every activation builds a new message.
    off = Blackboard({"a": "x", "b": "y"})
    off.memo = False
    built = [message.latest(off) for _ in range(3)]
    assert len({id(m) for m in built}) == 3 and all(m == String(data="x and y") for m in built)


def test_a_failed_build_is_not_cached_and_the_leaf_recovers_when_the_key_appears():
    tree = _publishing_tree(
        f"action: {{name: say, topic: say, type: std_msgs/msg/String, msg: {{data: '${{late}}'}}, "
        f"qos: {{depth: {DEPTH}}}}}")
    with RosHarness(tree, autostart=False) as h:
        got: list = []
        h.peer.create_subscription(String, "say", got.append, DEPTH)
        _ready(h, "/say")
        leaf = h.tree.by_path["main/say"]
        for _ in range(3):
            h.tree.tick()
            assert "late" in leaf.reason
        h.tree.blackboard.set("late", "now here")
        _tick(h, 3)
        h.spin_until(lambda: len(got) == 3, 5.0)
        assert [m.data for m in got] == ["now here"] * 3

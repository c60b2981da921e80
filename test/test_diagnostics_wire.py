"""The /diagnostics bytes (bt_ros.ros.diagnostics_wire) against rclpy's own serialization
of the DiagnosticArray the executor used to build: same length, same message once
deserialized, for random texts (multi-byte UTF-8, NUL, lone surrogates) and every
alignment, with the cache warm and cold."""
from __future__ import annotations

import random

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from bt_ros.bounds import encodable  # noqa: E402
from bt_ros.ros.diagnostics_wire import DiagnosticsEncoder  # noqa: E402

PIECES = ["a", "bc", "é", "漢", "😀", " ", "\\", "\x00", "xxxxx", "\ud800", ":"]


def reference(stamp_ns: int, level: bytes, name: str, message: str, values: list[tuple[str, str]]) -> DiagnosticArray:
    """The message as the executor built it before (safe_text is bounds.encodable)."""
    status = DiagnosticStatus(level=level, name=encodable(name), message=encodable(message), hardware_id=encodable(name))
    status.values = [KeyValue(key=encodable(k), value=encodable(v)) for k, v in values]
    array = DiagnosticArray(status=[status])
    array.header.stamp.sec, array.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return array


def text(rnd: random.Random) -> str:
    return "".join(rnd.choice(PIECES) for _ in range(rnd.randint(0, 6)))


def test_bytes_decode_to_the_message_rclpy_would_have_sent() -> None:
    rnd = random.Random(11)
    encoder = DiagnosticsEncoder(cache_slack=8)  # small: the cache is cleared now and then
    pool = [(text(rnd), text(rnd)) for _ in range(40)]  # repeated pairs: cached, at other offsets
    for _ in range(600):
        values = [rnd.choice(pool) if rnd.random() < 0.7 else (text(rnd), text(rnd)) for _ in range(rnd.randint(0, 9))]
        level = bytes([rnd.randint(0, 3)])
        name, message = text(rnd), text(rnd)
        stamp = rnd.randint(0, 2**41)
        expected = serialize_message(reference(stamp, level, name, message, values))
        got = encoder.encode(stamp, level, name, message, name, values)
        assert len(got) == len(expected), (values, name, message)
        assert deserialize_message(got, DiagnosticArray) == deserialize_message(expected, DiagnosticArray), values


def test_a_thousand_node_report_and_its_repeat() -> None:
    values = [("tree_file", "/t.yaml"), ("ticks", "12345")]
    values += [(f"root/body/n{i}", ("SUCCESS", "RUNNING", "FAILURE: x > 0 is false")[i % 3]) for i in range(1000)]
    encoder = DiagnosticsEncoder()
    first = encoder.encode(7, b"\x00", "/bt_executor", "RUNNING: root", "/bt_executor", values)
    values[1] = ("ticks", "12346")  # the next report: one value changed, all else from the cache
    second = encoder.encode(8, b"\x00", "/bt_executor", "RUNNING: root", "/bt_executor", values)
    for data, stamp in ((first, 7), (second, 8)):
        msg = deserialize_message(data, DiagnosticArray)
        assert msg.header.stamp.nanosec == stamp
        pairs = [(kv.key, kv.value) for kv in msg.status[0].values]
        assert pairs[2:] == values[2:] and msg.status[0].message == "RUNNING: root"
    assert [kv.value for kv in deserialize_message(second, DiagnosticArray).status[0].values][1] == "12346"

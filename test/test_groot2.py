"""Groot2 protocol: bt_ros's publisher and BehaviorTree.CPP's own (behaviortreepy) get the
same questions about the same tree, and their answers must agree in form and values.

The client below is written from the protocol's description (groot2_protocol.h): a
6-byte request header (protocol 2, type letter, u32 id), replies that repeat it and add
a 16-byte tree UUID. Ports are free loopback ports picked at run time.
"""
from __future__ import annotations

import os
import socket
import struct
import tempfile
import time
import xml.etree.ElementTree as ET

import pytest

zmq = pytest.importorskip("zmq")
bt = pytest.importorskip("behaviortreepy")

from bt_ros import load_file  # noqa: E402
from bt_ros.ros.groot2 import Groot2Server  # noqa: E402

#: Runs into a long Sleep: after the first tick both engines wait there.
RUNNING_XML = """<root BTCPP_format="4" main_tree_to_execute="MainTree">
  <BehaviorTree ID="MainTree">
    <Sequence name="seq">
      <Script code="x:=3; s:='hi'; f:=1.5"/>
      <Fallback><AlwaysFailure/><AlwaysSuccess/></Fallback>
      <Sleep msec="60000"/>
    </Sequence>
  </BehaviorTree>
</root>
"""
#: Finishes in one tick.
DONE_XML = RUNNING_XML.replace('<Sleep msec="60000"/>', "")


def free_port() -> int:
    """A loopback port that is free, and whose next port is free too (the PUB socket)."""
    for _ in range(100):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port >= 65535:
            continue
        try:
            with socket.socket() as s:
                s.bind(("127.0.0.1", port + 1))
        except OSError:
            continue
        return port
    raise AssertionError("no free port pair")


class Client:
    """Groot2's side: REQ socket, one request at a time, every wait bounded."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.ctx = zmq.Context()
        self._connect()
        self.next_id = 1000

    def _connect(self) -> None:
        self.sock = self.ctx.socket(zmq.REQ)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.setsockopt(zmq.RCVTIMEO, 3000)
        self.sock.connect(f"tcp://127.0.0.1:{self.port}")

    def raw(self, parts: list[bytes]) -> list[bytes] | None:
        self.sock.send_multipart(parts)
        try:
            return self.sock.recv_multipart()
        except zmq.Again:  # a REQ socket that missed its reply must be replaced
            self.sock.close()
            self._connect()
            return None

    def ask(self, letter: str, *body: bytes) -> list[bytes]:
        self.next_id += 1
        header = struct.pack("<BBI", 2, ord(letter), self.next_id)
        reply = self.raw([header, *body])
        assert reply is not None, f"no reply to {letter!r}"
        if reply[0] != b"error":
            assert len(reply[0]) == 22 and reply[0][:6] == header, reply[0]
        return reply

    def close(self) -> None:
        self.sock.close()
        self.ctx.term()


def shape(xml: bytes) -> tuple:
    """The main tree as nested (ID, uid, children); bt_ros's own BtRos* IDs become '*'."""
    root = ET.fromstring(xml)
    main = root.find("BehaviorTree")
    assert main is not None and root.find("TreeNodesModel") is not None

    def walk(el: ET.Element) -> tuple:
        tag = "*" if el.tag.startswith("BtRos") else el.tag
        return (tag, int(el.attrib["_uid"]), tuple(walk(c) for c in el))

    (top,) = list(main)
    return walk(top)


def same_ids(bt_shape: tuple, ours: tuple) -> bool:
    tag_a, uid_a, kids_a = bt_shape
    tag_b, uid_b, kids_b = ours
    return (tag_b in ("*", tag_a) and uid_a == uid_b and len(kids_a) == len(kids_b)
            and all(same_ids(a, b) for a, b in zip(kids_a, kids_b)))


def uids_of(tree_shape: tuple) -> set[int]:
    out = {tree_shape[1]}
    for child in tree_shape[2]:
        out |= uids_of(child)
    return out


def statuses(buffer: bytes) -> dict[int, int]:
    assert len(buffer) % 3 == 0
    return {struct.unpack_from("<H", buffer, i)[0]: buffer[i + 2] for i in range(0, len(buffer), 3)}


def transitions(buffer: bytes) -> list[tuple[int, int, int]]:
    assert len(buffer) % 9 == 0
    return [(int.from_bytes(buffer[i:i + 6], "little"), *struct.unpack_from("<HB", buffer, i + 6))
            for i in range(0, len(buffer), 9)]


class BtcppSide:
    """BT.CPP's Groot2Publisher on a tree built by behaviortreepy."""

    def __init__(self, xml: str) -> None:
        self.factory = bt.BehaviorTreeFactory()
        self.tree = self.factory.create_tree_from_text(xml)
        self.port = free_port()
        self.publisher = bt.Groot2Publisher(self.tree, self.port)
        self.client = Client(self.port)

    def close(self) -> None:
        self.client.close()
        del self.publisher


class InProcessSide:
    """bt_ros's Groot2Server fed by the test as the executor feeds it (tree_installed, ticked)."""

    def __init__(self, xml: str, tmp: str) -> None:
        path = os.path.join(tmp, "tree.xml")
        with open(path, "w") as f:
            f.write(xml)
        self.tree = load_file(path)
        self.tree.bind()
        self.port = free_port()
        self.server = Groot2Server(self.port)
        self.server.tree_installed(self.tree, path)
        self.client = Client(self.port)

    def tick(self) -> None:
        status = self.tree.tick()
        self.server.ticked(self.tree, status)

    def close(self) -> None:
        self.client.close()
        self.server.close()


def check_same_errors(a: Client, b: Client) -> None:
    cases = [
        ([b"abc"], [b"error", b"wrong request header"]),
        ([struct.pack("<BBI", 2, ord("Z"), 7)], [b"error", b"Request not recognized"]),
        ([struct.pack("<BBI", 2, ord("B"), 8)], [b"error", b"must be 2 parts message"]),
        ([struct.pack("<BBI", 2, ord("R"), 9), b'{"uid": 999, "position": 0}'], [b"error", b"Node ID not found"]),
    ]
    for parts, expected in cases:
        assert a.raw(parts) == expected
        assert b.raw(parts) == expected
    for letter, body in (("D", [b"[]"]), ("A", [])):
        ra, rb = a.ask(letter), b.ask(letter)
        assert ra[1:] == rb[1:] == body


def test_executor_answers_as_btcpp_does_while_running(tmp_path):
    """A real bt_executor with groot2_port set, against BT.CPP after the same first tick."""
    from ros_helpers import ExecutorProcess

    ref = BtcppSide(RUNNING_XML)
    tree_path = tmp_path / "running.xml"
    tree_path.write_text(RUNNING_XML)
    port = free_port()
    proc = ExecutorProcess(str(tmp_path), str(tree_path), "-p", f"groot2_port:={port}")
    ours = Client(port)
    try:
        assert ref.tree.tick_once() == bt.NodeStatus.RUNNING
        deadline = time.monotonic() + 20
        ours.sock.setsockopt(zmq.RCVTIMEO, 500)
        while True:  # until the executor is up, has loaded the tree and waits in the Sleep
            reply = ours.raw([struct.pack("<BBI", 2, ord("S"), 1)])
            if reply is not None and reply[0] != b"error" and statuses(reply[1]).get(6) == 1:
                break
            assert time.monotonic() < deadline, proc.output()
            time.sleep(0.1)
        ours.sock.setsockopt(zmq.RCVTIMEO, 3000)

        # header: the request's 6 bytes back, then a tree id that stays the same
        ids = {ours.ask("S")[0][6:] for _ in range(2)} | {ours.ask("T")[0][6:]}
        assert len(ids) == 1 and ids != {bytes(16)}

        # FULLTREE: same structure, same uids, built-in IDs the same
        ref_shape, our_shape = shape(ref.client.ask("T")[1]), shape(ours.ask("T")[1])
        assert same_ids(ref_shape, our_shape), (ref_shape, our_shape)

        # STATUS: same layout (uid u16 + status u8 for every node of the XML) and the same values
        ref_status, our_status = statuses(ref.client.ask("S")[1]), statuses(ours.ask("S")[1])
        assert set(ref_status) == uids_of(ref_shape) == set(our_status)
        assert our_status == ref_status
        assert our_status == {1: 1, 2: 2, 3: 2, 4: 13, 5: 12, 6: 1}  # IDLE after FAILURE / SUCCESS: 13 / 12

        # BLACKBOARD: the same MessagePack bytes for the same values
        ref_bb, our_bb = ref.client.ask("B", b"MainTree")[1], ours.ask("B", b"MainTree")[1]
        assert our_bb == ref_bb
        assert ours.ask("B", b"NoSuchTree")[1] == ref.client.ask("B", b"NoSuchTree")[1] == b"\xc0"

        check_same_errors(ref.client, ours)
        # a breakpoint is refused with an error reply (it would block the executor's callbacks)
        hook = b'{"enabled": true, "uid": 6, "mode": 0, "once": false, "desired_status": "SUCCESS", "position": 0}'
        reply = ours.raw([struct.pack("<BBI", 2, ord("I"), 11), hook])
        assert reply is not None and reply[0] == b"error" and b"breakpoint" in reply[1]
        assert proc.proc.poll() is None
    finally:
        ours.close()
        ref.close()
        assert proc.stop() == 0, proc.output()


def test_finished_tree_and_recording_agree(tmp_path):
    """A tree that finishes in one tick: statuses all reset (10 + status), and the
    transitions recorded during the tick end in the same results for the same nodes."""
    ref = BtcppSide(DONE_XML)
    ours = InProcessSide(DONE_XML, str(tmp_path))
    try:
        for side in (ref.client, ours.client):
            started = int(side.ask("r", b"start")[1])
            assert abs(started / 1e6 - time.time()) < 5
        ref.tree.tick_once()
        ours.tick()
        ref_status, our_status = statuses(ref.client.ask("S")[1]), statuses(ours.client.ask("S")[1])
        assert our_status == ref_status == {1: 12, 2: 12, 3: 12, 4: 13, 5: 12}
        ref_tr, our_tr = transitions(ref.client.ask("t")[1]), transitions(ours.client.ask("t")[1])
        finished = {(uid, status) for _t, uid, status in ref_tr if status in (2, 3)}
        assert {(uid, status) for _t, uid, status in our_tr if status in (2, 3)} == finished
        last_ref = {uid: status for _t, uid, status in ref_tr}
        assert {uid: status for _t, uid, status in our_tr} == last_ref == dict.fromkeys(range(1, 6), 0)
        assert all(0 <= t < 5_000_000 for t, _u, _s in our_tr)
        assert transitions(ours.client.ask("t")[1]) == []  # taken: the buffer is emptied
        assert ours.client.ask("r", b"stop")[1:] == ref.client.ask("r", b"stop")[1:] == []
        ours.tick()
        assert transitions(ours.client.ask("t")[1]) == []
    finally:
        ours.close()
        ref.close()


def test_malformed_requests_never_stop_the_server(tmp_path):
    ours = InProcessSide(RUNNING_XML, str(tmp_path))
    try:
        first_id = ours.client.ask("T")[0][6:]
        bad = [
            [struct.pack("<BBI", 2, ord("I"), 1), b"{not json"],
            [struct.pack("<BBI", 2, ord("I"), 2), b"\xff\xfe"],
            [struct.pack("<BBI", 2, ord("U"), 3), b"[]"],
            [struct.pack("<BBI", 2, ord("B"), 4), b"\xff;\xfe"],
            [struct.pack("<BBI", 2, ord("S"), 5), b"x", b"y"],
            [b""],
        ]
        for parts in bad:
            reply = ours.client.raw(parts)
            assert reply is not None and reply[0] == b"error" and len(reply) == 2, (parts, reply)
        # a request over the size limit drops that peer; the server goes on for the next one
        ours.client.sock.setsockopt(zmq.RCVTIMEO, 500)
        assert ours.client.raw([struct.pack("<BBI", 2, ord("S"), 6), b"x" * 100_000]) is None
        assert statuses(ours.client.ask("S")[1]) == {1: 0, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0}
        # a reload is a new tree: a new tree id, so Groot2 asks for the new XML
        ours.server.tree_installed(load_file(_write(tmp_path, "done.xml", DONE_XML)), "done.xml")
        reply = ours.client.ask("T")
        assert reply[0][6:] != first_id and len(uids_of(shape(reply[1]))) == 5
    finally:
        ours.close()


def _write(tmp_path, name: str, text: str) -> str:
    path = os.path.join(str(tmp_path), name)
    with open(path, "w") as f:
        f.write(text)
    return path


def test_port_in_use_is_an_error_not_a_crash():
    with tempfile.TemporaryDirectory():
        port = free_port()
        first = Groot2Server(port)
        try:
            with pytest.raises(zmq.ZMQError):
                Groot2Server(port)
        finally:
            first.close()


def test_status_is_current_when_a_client_attaches_and_after_a_halt(tmp_path):
    """With no client the buffer is not rebuilt at each tick; the first STATUS rebuilds it,
    later ticks and halts keep it current (a halted RUNNING node: 11, IDLE after RUNNING)."""
    ours = InProcessSide(RUNNING_XML, str(tmp_path))
    try:
        ours.tick()
        assert not ours.server._published.board.wanted()
        assert statuses(ours.client.ask("S")[1]) == {1: 1, 2: 2, 3: 2, 4: 13, 5: 12, 6: 1}
        ours.tree.halt()
        ours.server.halted(ours.tree, "by ~/stop")
        assert statuses(ours.client.ask("S")[1]) == {1: 11, 2: 12, 3: 12, 4: 13, 5: 12, 6: 11}
    finally:
        ours.close()


def test_executor_refuses_unusable_groot2_parameters_and_runs_on():
    """A taken port or a bad address: one error, no Groot2, the tree still runs; a usable
    one: the observer is added and answers for the loaded tree (in-process executor)."""
    from ros_helpers import RosHarness

    tree = "root:\n  sequence:\n    children:\n      - always_success: {}\n"
    port = free_port()
    taken = Groot2Server(port)
    try:
        for params in ({"groot2_port": port}, {"groot2_port": free_port(), "groot2_host": "10.0.0.1; rm -rf"},
                       {"groot2_port": 65535}):
            with RosHarness(tree, on_finish="stop", **params) as h:
                assert not [o for o in h.bt.observers if isinstance(o, Groot2Server)], params
                h.spin_until(lambda: h.tree is not None and h.tree.tick_count > 0)
    finally:
        taken.close()
    port = free_port()
    with RosHarness(tree, groot2_port=port) as h:
        (server,) = [o for o in h.bt.observers if isinstance(o, Groot2Server)]
        h.spin_until(lambda: h.tree is not None and h.tree.tick_count > 0)
        client = Client(port)
        try:
            assert len(uids_of(shape(client.ask("T")[1]))) == 2
            assert statuses(client.ask("S")[1]) == {1: 12, 2: 12}
        finally:
            client.close()


def test_recording_goes_on_across_a_reload(tmp_path):
    ours = InProcessSide(DONE_XML, str(tmp_path))
    try:
        ours.client.ask("r", b"start")
        ours.tick()
        first = transitions(ours.client.ask("t")[1])
        reloaded = load_file(_write(tmp_path, "again.xml", DONE_XML))
        reloaded.bind()
        ours.server.tree_installed(reloaded, "again.xml")
        ours.tree = reloaded
        ours.tick()
        again = transitions(ours.client.ask("t")[1])
        assert sorted((u, s) for _t, u, s in again) == sorted((u, s) for _t, u, s in first)
        assert min(t for t, _u, _s in again) >= max(t for t, _u, _s in first)  # one clock
    finally:
        ours.close()


SUBTREE_XML = """<root BTCPP_format="4" main_tree_to_execute="MainTree">
  <BehaviorTree ID="MainTree">
    <Sequence name="seq">
      <Script code="x:=3"/>
      <SubTree ID="Sub" _autoremap="true"/>
      <Sleep msec="60000"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Fallback><AlwaysFailure/><Script code="y:=x+1"/></Fallback>
  </BehaviorTree>
</root>
"""


def test_subtree_uids_and_statuses_agree(tmp_path):
    """BT.CPP has a SubTree node where bt_ros inlines the subtree: the SubTree's uid is in
    the XML and in the status buffer (its child's status), and its child is reset under it."""
    ref = BtcppSide(SUBTREE_XML)
    ours = InProcessSide(SUBTREE_XML, str(tmp_path))
    try:
        ref.tree.tick_once()
        ours.tick()
        root = ET.fromstring(ours.client.ask("T")[1])
        ref_root = ET.fromstring(ref.client.ask("T")[1])
        uids = sorted(int(e.attrib["_uid"]) for e in root.iter() if "_uid" in e.attrib)
        assert uids == sorted(int(e.attrib["_uid"]) for e in ref_root.iter() if "_uid" in e.attrib)
        sub = list(root.iter("SubTree"))
        assert len(sub) == 1 and sub[0].attrib["_uid"] == next(ref_root.iter("SubTree")).attrib["_uid"]
        ref_status, our_status = statuses(ref.client.ask("S")[1]), statuses(ours.client.ask("S")[1])
        assert our_status == ref_status
        assert ref_status[int(sub[0].attrib["_uid"])] == 2  # the SubTree succeeded, its Fallback reset: 12
    finally:
        ours.close()
        ref.close()


def test_blackboard_encoding_matches_btcpp(tmp_path):
    """Integers of every width, floats (float32 when exact, else float64), str8: the same bytes."""
    xml = ('<root BTCPP_format="4" main_tree_to_execute="MainTree"><BehaviorTree ID="MainTree"><Sequence>'
           "<Script code=\"b:=300; c:=70000; e:=0.1; f:=-2.5; g:=5000000000; "
           "s:='a string that is longer than thirty-one bytes'\"/>"
           '<Sleep msec="60000"/></Sequence></BehaviorTree></root>')
    ref = BtcppSide(xml)
    ours = InProcessSide(xml, str(tmp_path))
    try:
        ref.tree.tick_once()
        ours.tick()
        theirs = ref.client.ask("B", b"MainTree")[1]
        assert ours.client.ask("B", b"MainTree")[1] == theirs
        assert b"\xcd\x01\x2c" in theirs and b"\xcb" in theirs and b"\xd9" in theirs  # uint16, float64, str8
    finally:
        ours.close()
        ref.close()


def test_msgpack_is_bounded():
    from bt_ros.ros.groot2 import TooLarge, msgpack

    assert msgpack([-1, -32, -33, -129, -40000]) == bytes.fromhex("95ff e0 d0df d1ff7f d2ffff63c0".replace(" ", ""))
    assert msgpack(float("inf")) == b"\xca\x7f\x80\x00\x00" and msgpack(1e300)[:1] == b"\xcb"
    big = ["x" * 1000] * 10000
    with pytest.raises(TooLarge):
        msgpack([big] * 10000)  # 100 GB if it were written out; refused after the first MBs
    deep: list = []
    for _ in range(100):
        deep = [deep]
    assert len(msgpack(deep)) < 300  # past 20 levels: text


def test_the_lifecycle_executor_serves_groot2_once_configured(tmp_path):
    """bt_lifecycle_executor takes groot2_port as bt_executor does: Groot2 sees the tree from configure on."""
    from lifecycle_msgs.msg import Transition
    from test_lifecycle import LifecycleProcess, Manager

    from ros_helpers import Peer

    tree_path = tmp_path / "running.xml"
    tree_path.write_text(RUNNING_XML)
    port = free_port()
    proc = LifecycleProcess(str(tmp_path), str(tree_path), "-p", f"groot2_port:={port}")
    ours = Client(port)
    try:
        with Peer("groot2_lifecycle_probe") as peer:
            manager = Manager(peer, "/bt_executor")
            assert manager.change(Transition.TRANSITION_CONFIGURE), proc.output()
            ours.sock.setsockopt(zmq.RCVTIMEO, 500)
            deadline = time.monotonic() + 10
            while True:
                reply = ours.raw([struct.pack("<BBI", 2, ord("T"), 1)])
                if reply is not None and reply[0] != b"error" and b"_uid" in reply[1]:
                    break
                assert time.monotonic() < deadline, proc.output()
            assert b'ID="MainTree"' in reply[1] and b"<Sleep" in reply[1]
    finally:
        ours.close()
        assert proc.stop() == 0, proc.output()

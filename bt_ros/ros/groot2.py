"""Groot2 attaches to bt_executor: BehaviorTree.CPP's Groot2Publisher protocol over ZeroMQ.

Written from the protocol as BT.CPP describes it (``loggers/groot2_protocol.h``,
``groot2_publisher.cpp``): a REP socket on ``groot2_port`` answers multipart requests,
a PUB socket on ``groot2_port + 1`` is where BT.CPP announces breakpoints.

- request part 0 (6 bytes): protocol id (u8, 2), request type (u8, an ASCII letter),
  unique id (u32, little-endian); a reply starts with the same 6 bytes and the tree's
  16-byte UUID (a new one at each tree (re)load, so Groot2 fetches the new tree);
- ``T`` FULLTREE: the tree as BT.CPP v4 XML with a ``_uid`` on every node;
- ``S`` STATUS: ``(uid u16, status u8)`` per node, BT.CPP's codes (IDLE 0, RUNNING 1,
  SUCCESS 2, FAILURE 3, SKIPPED 4, and 10 + s for a node reset to IDLE after s);
- ``B`` BLACKBOARD (part 1: tree names separated by ``;``): MessagePack of
  ``{tree name: {key: value}}``;
- ``r`` TOGGLE_RECORDING (``start``: reply the wall time in microseconds; ``stop``) and
  ``t`` GET_TRANSITIONS: 9 bytes each (6-byte time in µs since start, uid u16, status u8),
  the last 1000 kept;
- hooks: ``D`` dumps ``[]``, ``A``/``X`` succeed, ``R``/``U`` answer ``Node ID not found``
  (there never is a hook), ``I`` is refused with an error reply: a breakpoint stops the
  ticking thread in BT.CPP, and nothing may block bt_executor's callbacks;
- anything else, or a malformed request: the two-part error reply ``error``, text.

How bt_ros differs, and why: the status buffer is rebuilt after each tick from the nodes'
statuses (BT.CPP updates it on every status change, inside the tick), with BT.CPP's
convention applied (a node whose parent is not RUNNING, or a finished root, shows
``10 + status``); so transitions are per tick: a node that ran twice inside one tick with
the same result shows once. The buffer is rebuilt only while a client asks for it
(a STATUS request in the last 5 s, BT.CPP's heartbeat timeout) or records: then each
tick costs a walk of the tree (bench/bench_groot2.py); with no client, nothing. The
first STATUS after a pause rebuilds it in the socket thread (reading statuses only);
everything else the executor's thread hands over, finished, under a lock.

pyzmq is imported only when ``groot2_port`` is set. The server binds ``groot2_host``
(default ``127.0.0.1``; BT.CPP binds every interface, ``*``).
"""
from __future__ import annotations

import importlib
import json
import re
import struct
import threading
import time
import uuid
from collections import deque
from typing import Any, Callable

from bt_ros.node import Node
from bt_ros.status import IDLE, RUNNING, Status
from bt_ros.tree import Tree

__all__ = ["PARAMETERS", "Groot2Server", "StatusBoard", "TooLarge", "msgpack", "start_groot2"]

#: (name, default, description, limits) of the Groot2 parameters (all read-only).
PARAMETERS: tuple[tuple[str, Any, str, Any], ...] = (
    ("groot2_port", 0, "Serve BehaviorTree.CPP's Groot2 protocol (ZeroMQ REP on this port, PUB on the next one) so "
     "Groot2 can attach and monitor the running tree; 0 = off. Read at start.", None),
    ("groot2_host", "127.0.0.1", "Interface the Groot2 sockets bind: an IP address, or '*' for all interfaces (as "
     "BehaviorTree.CPP does; anyone who can reach the port sees the tree and its blackboard). Read at start.", None),
)

PROTOCOL_ID = 2
HEADER = struct.Struct("<BBI")
#: Largest request part accepted (Groot2's longest is a hook's JSON); longer ones drop the peer.
MAX_REQUEST = 64 * 1024
#: Largest reply (the blackboard dump); a larger one gets an error reply.
MAX_REPLY = 8 * 1024 * 1024
#: After a request, the status buffer is kept up to date for this long (BT.CPP's heartbeat
#: timeout); with no client, a tick costs one clock read.
ATTACHED_S = 5.0
#: Transitions kept for GET_TRANSITIONS, as BT.CPP.
MAX_TRANSITIONS = 1000
IDLE_FROM = 10
_LIVE_CODE = {status: int(status) for status in Status}
_IDLE_CODE = {status: IDLE_FROM + int(status) if status is not IDLE else 0 for status in Status}
_HOST = re.compile(r"^(\*|[0-9]{1,3}(\.[0-9]{1,3}){3}|[0-9A-Fa-f:]+|localhost)$")


# -- status buffer -----------------------------------------------------------------------
class StatusBoard:
    """What the STATUS and GET_TRANSITIONS requests read, computed in the ticking thread.

    One row per uid of the XML, parents before children; :meth:`update` walks them
    once and packs the buffer. ``wrappers`` (``{SubTree uid: path of the node it wraps}``)
    are the ``<SubTree>`` elements of the XML: bt_ros inlines subtrees, so such a uid
    has no node of its own; its row shows the wrapped node's status, as BT.CPP's
    SubTree node returns its child's, and the wrapped node is shown as its child.
    """

    def __init__(self, tree: Tree, uids: dict[str, int], wrappers: dict[int, str] | None = None) -> None:
        self.lock = threading.Lock()
        self.uid_of = {n.path: uids[n.path] for n in tree.nodes if n.path in uids}
        wrapper_of = {path: uid for uid, path in (wrappers or {}).items() if path in self.uid_of}
        parent_of: dict[int, tuple[Node, int]] = {}
        for node in tree.nodes:
            for i, child in enumerate(node.children):
                parent_of[id(child)] = (node, i)
        rows: list[tuple[int, Node, int, int, Any]] = []  # (uid, node, parent row, index in it, parent)
        row_of: dict[int, int] = {}
        for node in tree.nodes:
            if node.path not in self.uid_of:
                continue
            up = parent_of.get(id(node))
            while up is not None and up[0].path not in self.uid_of:  # an ancestor the XML leaves out
                up = parent_of.get(id(up[0]))
            parent = row_of[id(up[0])] if up is not None else -1
            index, pnode = (up[1], up[0]) if up is not None else (0, None)  # type: tuple[int, Any]
            if node.path in wrapper_of:  # the SubTree's row first, then the node under it
                rows.append((wrapper_of[node.path], node, parent, index, pnode))
                parent, index, pnode = len(rows) - 1, 0, _ONLY_CHILD
            rows.append((self.uid_of[node.path], node, parent, index, pnode))
            row_of[id(node)] = len(rows) - 1
        self._rows = rows
        self._codes = bytearray(len(rows))
        #: the STATUS reply being built: uid bytes fixed, every third byte a code
        self._packed = bytearray(b"".join(struct.pack("<HB", uid, 0) for uid, *_ in rows))
        self.buffer = bytes(self._packed)
        self.recording = False
        self.attached_until = 0.0
        self.first_us = 0
        self.transitions: deque[bytes] = deque(maxlen=MAX_TRANSITIONS)

    def wanted(self) -> bool:
        """Whether a client asked lately (or records): only then is the buffer kept up to date."""
        return self.recording or time.monotonic() < self.attached_until

    def touch(self) -> bool:
        """A request came (the socket thread): keep updating for :data:`ATTACHED_S`;
        returns whether the buffer was being kept up to date already."""
        was = self.wanted()
        self.attached_until = time.monotonic() + ATTACHED_S
        return was

    def update(self, now_us: int | None = None) -> None:
        """Recompute every node's code after a tick or a halt (BT.CPP's convention).

        The executor's thread calls it after each tick while :meth:`wanted`; the socket
        thread once, for the first STATUS request after a pause (reading the nodes'
        statuses only; a tick running meanwhile is seen whole by the next update)."""
        with self.lock:
            self._update(now_us)

    def _update(self, now_us: int | None) -> None:
        codes, packed, live_code, idle_code = self._codes, self._packed, _LIVE_CODE, _IDLE_CODE
        changed: list[tuple[int, int, int]] = []  # (uid, old code, new code)
        i = 0
        for uid, node, parent, index, pnode in self._rows:
            status = node.status
            if status is IDLE:
                old = codes[i]
                code = old if old == 0 or old >= IDLE_FROM else IDLE_FROM + old
            elif (status is RUNNING if pnode is None
                  else codes[parent] == 1 and pnode.child_active(index)):  # 1: RUNNING
                code = live_code[status]
            else:
                code = idle_code[status]
            if code != codes[i]:
                changed.append((uid, codes[i], code))
                codes[i] = code
                packed[3 * i + 2] = code
            i += 1
        if not changed:
            return
        self.buffer = bytes(self._packed)
        if self.recording:
            stamp = struct.pack("<Q", max((now_us if now_us is not None else _now_us()) - self.first_us, 0))[:6]
            for uid, old, code in changed:
                if code >= IDLE_FROM:  # it ended (code - 10) and was reset: both, as BT.CPP records them
                    if old != code - IDLE_FROM:
                        self.transitions.append(stamp + struct.pack("<HB", uid, code - IDLE_FROM))
                    code = 0
                self.transitions.append(stamp + struct.pack("<HB", uid, code))

    def toggle(self, start: bool) -> int:
        with self.lock:
            self.recording = start
            if start:
                self.first_us = _now_us()
                self.transitions.clear()
            return self.first_us

    def take_transitions(self) -> bytes:
        with self.lock:
            out = b"".join(self.transitions)
            self.transitions.clear()
            return out


class _OnlyChild:
    """The parent a SubTree's row stands for: its one child is always the active one."""

    @staticmethod
    def child_active(index: int) -> bool:
        return True


_ONLY_CHILD = _OnlyChild()


def _now_us() -> int:
    return time.time_ns() // 1000


# -- MessagePack (what nlohmann::json::to_msgpack writes) ----------------------------------
class TooLarge(ValueError):
    """The encoding would pass its size limit."""


def msgpack(value: Any, limit: int = MAX_REPLY) -> bytes:
    """``value`` (JSON-like; others as text) in MessagePack, each number in the smallest
    form nlohmann's encoder picks (a float that a float32 holds exactly is one).
    Bounded: nesting past 20 levels is written as text, containers keep their first
    10000 items, and :class:`TooLarge` is raised once the output passes ``limit`` bytes
    (a list holding the same big list many times must not cost memory to find out)."""
    out: list[bytes] = []
    size = 0

    def put(data: bytes) -> None:
        nonlocal size
        size += len(data)
        if size > limit:
            raise TooLarge(f"over {limit} bytes")
        out.append(data)

    def walk(v: Any, depth: int) -> None:
        if v is None:
            put(b"\xc0")
        elif isinstance(v, Status):
            put(_mp_str(v.name))
        elif v is True or v is False:
            put(b"\xc3" if v else b"\xc2")
        elif isinstance(v, int):
            put(_mp_int(v))
        elif isinstance(v, float):
            put(_mp_float(v))
        elif isinstance(v, str):
            put(_mp_str(v))
        elif depth > 20:
            put(_mp_str(repr(v)[:200]))
        elif isinstance(v, dict):
            items = list(v.items())[:10000]
            put(_mp_len(len(items), 0x80, b"\xde", b"\xdf"))
            for key, item in items:
                put(_mp_str(str(key)))
                walk(item, depth + 1)
        elif isinstance(v, (list, tuple)):
            seq = list(v[:10000])
            put(_mp_len(len(seq), 0x90, b"\xdc", b"\xdd"))
            for item in seq:
                walk(item, depth + 1)
        elif callable(getattr(v, "tolist", None)):  # array.array, numpy arrays (ROS sequences)
            walk(v.tolist(), depth + 1)
        elif callable(getattr(v, "get_fields_and_field_types", None)):  # ROS messages
            walk({name: getattr(v, name, None) for name in v.get_fields_and_field_types()}, depth + 1)
        else:
            put(_mp_str(repr(v)[:1000]))

    walk(value, 0)
    return b"".join(out)


def _mp_float(v: float) -> bytes:
    try:
        as32 = struct.pack(">f", v)
    except OverflowError:  # finite, beyond float32's range
        as32 = b""
    if as32 and struct.unpack(">f", as32)[0] == v:  # exact (inf too; NaN never equals itself)
        return b"\xca" + as32
    return b"\xcb" + struct.pack(">d", v)


def _mp_int(v: int) -> bytes:
    if 0 <= v <= 0x7F:
        return bytes([v])
    if -32 <= v < 0:
        return struct.pack("b", v)
    if v >= 0:
        for limit, tag, fmt in ((0xFF, 0xCC, ">B"), (0xFFFF, 0xCD, ">H"), (0xFFFFFFFF, 0xCE, ">I"),
                                (0xFFFFFFFFFFFFFFFF, 0xCF, ">Q")):
            if v <= limit:
                return bytes([tag]) + struct.pack(fmt, v)
        return _mp_str(str(v))
    for limit, tag, fmt in ((-0x80, 0xD0, ">b"), (-0x8000, 0xD1, ">h"), (-0x80000000, 0xD2, ">i"),
                            (-0x8000000000000000, 0xD3, ">q")):
        if v >= limit:
            return bytes([tag]) + struct.pack(fmt, v)
    return _mp_str(str(v))


def _mp_str(s: str) -> bytes:
    data = s.encode("utf-8", "replace")
    n = len(data)
    if n <= 31:
        return bytes([0xA0 | n]) + data
    if n <= 0xFF:
        return b"\xd9" + bytes([n]) + data
    if n <= 0xFFFF:
        return b"\xda" + struct.pack(">H", n) + data
    return b"\xdb" + struct.pack(">I", n) + data


def _mp_len(n: int, fix: int, tag16: bytes, tag32: bytes) -> bytes:
    if n <= 15:
        return bytes([fix | n])
    if n <= 0xFFFF:
        return tag16 + struct.pack(">H", n)
    return tag32 + struct.pack(">I", n)


# -- the server --------------------------------------------------------------------------
class _Published:
    """One installed tree as Groot2 sees it (swapped whole at each reload)."""

    def __init__(self, tree: Tree, xml: str, uids: dict[str, int]) -> None:
        self.tree = tree
        self.xml = xml.encode("utf-8")
        self.board = StatusBoard(tree, uids, _subtree_wrappers(xml, uids))
        self.tree_id = uuid.uuid4().bytes
        self.names = _tree_names(xml)


def _subtree_wrappers(xml: str, uids: dict[str, int]) -> dict[int, str]:
    """``{uid of a <SubTree>: path of the node its <BehaviorTree> holds}`` (instances are
    told apart by ``_fullpath``, as BT.CPP's metadata writes them). The XML is our own export."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(xml)
    except ET.ParseError:
        return {}
    path_of = {uid: path for path, uid in uids.items()}
    first_uid = {}
    for bt in root.iter("BehaviorTree"):
        children = list(bt)
        if children and "_uid" in children[0].attrib:
            first_uid[bt.get("_fullpath")] = children[0].get("_uid")
    out: dict[int, str] = {}
    for sub in root.iter("SubTree"):
        uid, inner = sub.get("_uid"), first_uid.get(sub.get("_fullpath"))
        if uid and inner and uid.isdigit() and inner.isdigit() and int(inner) in path_of and int(uid) not in path_of:
            out[int(uid)] = path_of[int(inner)]
    return out


def _tree_names(xml: str) -> set[str]:
    """The blackboard names Groot2 may ask for: the main tree's ID (bt_ros has one blackboard)."""
    found = re.search(r'<BehaviorTree\b[^>]*\bID="([^"]*)"', xml)
    return {found.group(1)} if found else set()


class Groot2Server:
    """The REP/PUB sockets and the thread that answers on them; an executor observer."""

    def __init__(self, port: int, host: str = "127.0.0.1", logger: Any = None,
                 tree_xml: Callable[[Tree], tuple[str, dict[str, int]]] | None = None) -> None:
        import zmq  # only when Groot2 is wanted: pyzmq is in the ``ros`` extra

        self._zmq = zmq
        self._log = logger
        self._tree_xml = tree_xml or default_tree_xml
        self._published: _Published | None = None
        self._ctx = zmq.Context()
        self._rep = self._ctx.socket(zmq.REP)
        self._pub = self._ctx.socket(zmq.PUB)
        for sock in (self._rep, self._pub):
            sock.setsockopt(zmq.LINGER, 0)
            sock.setsockopt(zmq.MAXMSGSIZE, MAX_REQUEST)
            sock.setsockopt(zmq.SNDTIMEO, 1000)
        try:
            self._rep.bind(f"tcp://{_bracket(host)}:{port}")
            self._pub.bind(f"tcp://{_bracket(host)}:{port + 1}")
        except zmq.ZMQError:
            self._rep.close()
            self._pub.close()
            self._ctx.term()
            raise
        self.port = port
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="groot2", daemon=True)
        self._thread.start()

    # -- observer hooks (the executor's thread) ---------------------------------------------
    def tree_installed(self, tree: Tree, path: str) -> None:
        old = self._published
        self._published = None  # until the new tree is ready: "no tree is loaded yet"
        try:
            xml, uids = self._tree_xml(tree)
            published = _Published(tree, xml, uids)
        except Exception as exc:  # noqa: BLE001 - the robot runs on; Groot2 just sees no tree
            if self._log is not None:
                self._log.error(f"groot2: cannot describe the tree ({type(exc).__name__}: {exc}); "
                                "Groot2 sees no tree until the next load")
            return
        if old is not None and old.board.recording:  # Groot2's recording goes on across a reload
            published.board.recording, published.board.first_us = True, old.board.first_us
        published.board.update()
        self._published = published

    def ticked(self, tree: Tree, status: Status) -> None:
        published = self._published
        if published is not None and published.tree is tree and published.board.wanted():
            published.board.update()

    def halted(self, tree: Tree, why: str) -> None:
        self.ticked(tree, IDLE)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._rep.close()
        self._pub.close()
        self._ctx.term()

    # -- the socket thread --------------------------------------------------------------------
    def _serve(self) -> None:
        zmq = self._zmq
        poller = zmq.Poller()
        poller.register(self._rep, zmq.POLLIN)
        while not self._stop.is_set():
            try:
                if not poller.poll(100):
                    continue
                parts = self._rep.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                continue
            except zmq.ZMQError as exc:
                if self._log is not None and not self._stop.is_set():
                    self._log.error(f"groot2: the server stopped: {exc}")
                break
            try:
                reply = self.answer(parts)
            except Exception as exc:  # noqa: BLE001 - a bad request must never stop the server
                reply = _error(f"bt_ros: malformed request ({type(exc).__name__}: {str(exc)[:200]})")
            try:
                self._rep.send_multipart(reply)
            except zmq.ZMQError as exc:
                if self._log is not None:
                    self._log.warning(f"groot2: reply not sent: {exc}")

    def answer(self, parts: list[bytes]) -> list[bytes]:
        """The reply to one request (also what the tests call without sockets)."""
        if not parts or len(parts[0]) != HEADER.size:
            return _error("wrong request header")
        if len(parts) > 2:
            return _error("must be 2 parts message")
        _protocol, kind, unique_id = HEADER.unpack(parts[0])
        published = self._published
        tree_id = published.tree_id if published is not None else bytes(16)
        head = HEADER.pack(PROTOCOL_ID, kind, unique_id) + tree_id
        letter = chr(kind)
        needs_body = letter in "BIRUr"
        if needs_body and len(parts) != 2:
            return _error("must be 2 parts message")
        body = parts[1] if len(parts) == 2 else b""
        if letter in "TSBrt":
            if published is None:
                return _error("bt_ros: no tree is loaded yet")
            return self._about_tree(letter, head, body, published)
        if letter == "D":
            return [head, b"[]"]
        if letter in "AX":
            return [head]
        if letter in "RU":
            _hook_json(body)
            return _error("Node ID not found")
        if letter == "I":
            _hook_json(body)
            return _error("bt_ros does not support breakpoints or node replacement: a breakpoint would stop "
                          "the executor's callbacks")
        return _error("Request not recognized")

    def _about_tree(self, letter: str, head: bytes, body: bytes, published: _Published) -> list[bytes]:
        board = published.board
        if letter == "T":
            return [head, published.xml]
        if letter == "S":
            if not board.touch():  # nobody asked lately: the buffer is as old as the last request
                board.update()
            with board.lock:
                return [head, board.buffer]
        if letter == "B":
            return self._blackboard(head, published, body)
        if letter == "r":
            if body == b"start":
                return [head, str(board.toggle(True)).encode()]
            if body == b"stop":
                board.toggle(False)
            return [head]
        return [head, board.take_transitions()]

    def _blackboard(self, head: bytes, published: _Published, body: bytes) -> list[bytes]:
        try:
            names = body.decode("utf-8").split(";")
        except UnicodeDecodeError:
            return _error("blackboard names must be UTF-8")
        wanted = [n for n in names if n in published.names]
        if not wanted:
            return [head, msgpack(None)]
        data = published.tree.blackboard.data.copy()  # dict.copy is atomic under the GIL
        try:
            payload = msgpack({name: dict(sorted(data.items(), key=lambda kv: str(kv[0]))) for name in wanted})
        except TooLarge:
            return _error(f"bt_ros: the blackboard dump would be over {MAX_REPLY} bytes")
        return [head, payload]


def _hook_json(body: bytes) -> Any:
    """Parse a hook's JSON (a malformed one gets its own error reply, never a crash)."""
    return json.loads(body.decode("utf-8"))


def _error(text: str) -> list[bytes]:
    return [b"error", text.encode("utf-8")]


def _bracket(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def default_tree_xml(tree: Tree) -> tuple[str, dict[str, int]]:
    """The tree as BT.CPP v4 XML with ``_uid`` attributes, and the uid of each node path."""
    try:  # bt_ros.btcpp.export: the full export (ports and all), as ``bt_ros convert`` writes it
        xml, uids = importlib.import_module("bt_ros.btcpp.export").tree_xml(tree, uids=True)
        return str(xml), dict(uids)
    except Exception:  # noqa: BLE001 - no exporter, or a tree it cannot write: show its shape
        from bt_ros.btcpp.groot_xml import tree_xml as shape_xml

        return shape_xml(tree)


def start_groot2(node: Any) -> Groot2Server | None:
    """Add a Groot2Server to ``node.observers`` when ``groot2_port`` is set and usable."""
    port = int(node.get_parameter("groot2_port").value or 0)
    if port == 0:
        return None
    log = node.get_logger()
    host = str(node.get_parameter("groot2_host").value or "")
    if not 1 <= port <= 65534:
        log.error(f"groot2_port must be from 1 to 65534 (it uses the next port too), got {port}; running without Groot2")
        return None
    if not _HOST.match(host):
        log.error(f"groot2_host must be an IP address, 'localhost' or '*', got {host[:80]!r}; running without Groot2")
        return None
    try:
        server = Groot2Server(port, "127.0.0.1" if host == "localhost" else host, log)
    except ImportError:
        log.error("groot2_port is set but pyzmq is not installed (pip install 'bt_ros[ros]'); running without Groot2")
        return None
    except Exception as exc:  # noqa: BLE001 - zmq.ZMQError: port taken, bad address
        log.error(f"groot2 refused: cannot bind {host}:{port}/{port + 1}: {exc}; running without Groot2")
        return None
    node.observers.add(server)
    if node.tree is not None:
        server.tree_installed(node.tree, "")
    log.info(f"Groot2 can attach on {host}:{port} (publisher on {port + 1})")
    return server

"""BehaviorTree.CPP's ``.btlog`` files (FileLogger2), written from a bt_ros recording.

Groot2 replays a run from a ``.btlog``: the ASCII magic ``BTCPP4-FileLogger2``, a
protocol byte (1), the tree's XML (its length as a little-endian int32 first) with a
``_uid`` on every node, the start time (int64, microseconds since the epoch), then one
9-byte record per status change: the time since the start in microseconds (the low 6
bytes of a little-endian uint64), the node's uid (uint16) and its new status (uint8:
IDLE 0, RUNNING 1, SUCCESS 2, FAILURE 3, SKIPPED 4). Layout as FileLogger2 writes it
(``loggers/bt_file_logger_v2.cpp``), written here from that description.

bt_ros writes one tree load of a recording (``bt_ros log rec.sqlite --btlog run.btlog``,
the last load unless ``--load N``): the tree's shape from the recording
(:func:`bt_ros.btcpp.groot_xml.structure_xml`), its transitions with their ROS times.
bt_ros records a halt as a change to IDLE, but not BT.CPP's resets of finished
children (see README "Semantics"), so a replay shows finished children as they ended.
"""
from __future__ import annotations

import os
import struct
import sys
from typing import BinaryIO, Iterable, NamedTuple, TextIO

__all__ = ["MAGIC", "Btlog", "BtlogError", "cmd_btlog", "from_recording", "read", "write"]

MAGIC = b"BTCPP4-FileLogger2"
PROTOCOL = 1
#: Largest tree XML a reader accepts (a header that says more is not a btlog).
MAX_XML = 64 * 1024 * 1024
#: Largest number of transitions a reader loads into memory.
MAX_TRANSITIONS = 20_000_000
STATUS_CODES = {"IDLE": 0, "RUNNING": 1, "SUCCESS": 2, "FAILURE": 3, "SKIPPED": 4}
_RECORD = struct.Struct("<HB")


class BtlogError(ValueError):
    """Not a ``.btlog``, or a damaged one (the message names the file and offset)."""


class Btlog(NamedTuple):
    xml: str
    first_us: int
    #: (microseconds since first_us, uid, status code)
    transitions: list[tuple[int, int, int]]
    #: bytes after the last whole record (a file still being written)
    trailing: int = 0


def write(out: BinaryIO, xml: str, first_us: int, transitions: Iterable[tuple[int, int, int]]) -> int:
    """Write a whole ``.btlog`` to ``out``; returns the number of transitions written."""
    data = xml.encode("utf-8")
    out.write(MAGIC + bytes([PROTOCOL]) + struct.pack("<i", len(data)) + data + struct.pack("<q", first_us))
    count = 0
    for t_us, uid, status in transitions:
        t_us = min(max(int(t_us), 0), (1 << 48) - 1)
        out.write(struct.pack("<Q", t_us)[:6] + _RECORD.pack(uid, status))
        count += 1
    return count


def read(path: str) -> Btlog:
    """Read ``path`` (bounded: a header claiming more than :data:`MAX_XML` is refused)."""
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            head = f.read(len(MAGIC) + 5)
            if len(head) < len(MAGIC) + 5 or not head.startswith(MAGIC):
                raise BtlogError(f"{path}: not a BehaviorTree.CPP .btlog (no {MAGIC.decode()} header)")
            if head[len(MAGIC)] != PROTOCOL:
                raise BtlogError(f"{path}: .btlog protocol {head[len(MAGIC)]}, this reader knows {PROTOCOL}")
            (length,) = struct.unpack("<i", head[len(MAGIC) + 1:])
            if not 0 <= length <= min(MAX_XML, size):
                raise BtlogError(f"{path}:{len(MAGIC) + 1}: tree XML length {length} is impossible")
            raw = f.read(length)
            stamp = f.read(8)
            if len(raw) != length or len(stamp) != 8:
                raise BtlogError(f"{path}: truncated header")
            body = f.read(MAX_TRANSITIONS * 9 + 9)
    except OSError as exc:
        raise BtlogError(f"{path}: {exc.strerror or exc}") from None
    try:
        xml = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BtlogError(f"{path}:{len(MAGIC) + 5 + exc.start}: tree XML is not UTF-8") from None
    whole = len(body) // 9
    if whole > MAX_TRANSITIONS:
        raise BtlogError(f"{path}: more than {MAX_TRANSITIONS} transitions")
    transitions = []
    for i in range(whole):
        rec = body[9 * i:9 * i + 9]
        uid, status = _RECORD.unpack_from(rec, 6)
        transitions.append((int.from_bytes(rec[:6], "little"), uid, status))
    return Btlog(xml, struct.unpack("<q", stamp)[0], transitions, len(body) - 9 * whole)


def from_recording(rec_path: str, out_path: str, load: int = -1) -> tuple[int, int]:
    """Write load number ``load`` (0-based, negative from the end) of a bt_ros recording
    as a ``.btlog``; returns (transitions written, loads in the recording)."""
    from bt_ros.btcpp.groot_xml import structure_xml
    from bt_ros.recording.reader import Recording

    with Recording.open(rec_path) as rec:
        runs = rec.runs()
        if not runs:
            raise BtlogError(f"{rec_path}: the recording holds no tree load")
        if not -len(runs) <= load < len(runs):
            raise BtlogError(f"{rec_path}: no load {load}: the recording holds {len(runs)} (0 to {len(runs) - 1})")
        index = load % len(runs)
        run = runs[index]
        end = runs[index + 1].t if index + 1 < len(runs) else None
        xml, uids = structure_xml(run.structure)

        def records() -> Iterable[tuple[int, int, int]]:
            for tr in rec.iter_transitions(run.t, end):
                if end is not None and tr.t >= end:
                    break
                uid = uids.get(tr.path)
                code = STATUS_CODES.get(tr.new)
                if uid is not None and code is not None:
                    yield round((tr.t - run.t) * 1e6), uid, code

        with open(out_path, "wb") as out:
            count = write(out, xml, round(run.t * 1e6), records())
    return count, len(runs)


def cmd_btlog(rec_path: str, out_path: str, load: int = -1, out: TextIO | None = None) -> int:
    """``bt_ros log REC --btlog OUT``: 0 written, 1 not a recording or no such load, 2 a bad OUT."""
    from bt_ros.recording.reader import RecordingError

    out = out or sys.stdout
    if not out_path.endswith(".btlog"):
        print(f"bt_ros log: --btlog {out_path}: the file name must end in .btlog (Groot2 opens those)", file=sys.stderr)
        return 2
    if os.path.exists(out_path) and os.path.exists(rec_path) and os.path.samefile(rec_path, out_path):
        print(f"bt_ros log: --btlog {out_path} is the recording itself; not overwritten", file=sys.stderr)
        return 2
    try:
        count, loads = from_recording(rec_path, out_path, load)
    except (BtlogError, RecordingError, OSError) as exc:
        print(f"bt_ros log: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {out_path}: load {load % loads} of {loads}, {count} transitions", file=out)
    return 0

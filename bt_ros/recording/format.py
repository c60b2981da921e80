"""The recording file: one SQLite database, its tables, and how a step's events are packed.

Why this layout: a one-hour recording at 100 Hz is 360,000 steps, and most trees
repeat the same few step patterns (a 1000-node loop does the same 1000 things every
tick), so a step row refers to a *pattern* (its events, packed, stored once) and
adds only its own time. Seeking reads the nearest keyframe (a full state written
every few thousand events) and replays the steps after it.

An event is one call on one node: ``code = 4 * node_index + status`` (the status the
call left the node in; the old status is what the previous event of that node left,
so it is not stored). Node indices are the tree's preorder (``Tree.nodes``, the order
of ``Tree.snapshot()``'s ``root``).
"""
from __future__ import annotations

import array
import json
import zlib
from typing import Any

#: ``meta.format``: what tells a recording from any other SQLite file.
FORMAT = "bt_ros-recording"
VERSION = 1
STATUS_NAMES = ("IDLE", "RUNNING", "SUCCESS", "FAILURE")
IDLE, RUNNING, SUCCESS, FAILURE = 0, 1, 2, 3

#: Step kinds: a tick of the tree, a halt from outside (~/stop, shutdown, error), a
#: resynchronisation after dropped steps (its pattern holds every node's status).
TICK, HALT, RESYNC = 0, 1, 2

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE loads (
    id INTEGER PRIMARY KEY, t REAL NOT NULL, tick INTEGER NOT NULL, tree_file TEXT NOT NULL,
    source TEXT NOT NULL, structure TEXT NOT NULL, blackboard TEXT NOT NULL);
CREATE TABLE patterns (id INTEGER PRIMARY KEY, events BLOB NOT NULL, reasons TEXT, flags INTEGER NOT NULL);
CREATE TABLE steps (
    id INTEGER PRIMARY KEY, load INTEGER NOT NULL, tick INTEGER NOT NULL, t REAL NOT NULL,
    kind INTEGER NOT NULL, pattern INTEGER NOT NULL, root INTEGER NOT NULL);
CREATE INDEX steps_t ON steps (t);
CREATE INDEX steps_finished ON steps (t) WHERE root >= 2;
CREATE TABLE notes (
    id INTEGER PRIMARY KEY, step INTEGER NOT NULL, t REAL NOT NULL, kind TEXT NOT NULL,
    key TEXT NOT NULL, value TEXT);
CREATE INDEX notes_step ON notes (step);
CREATE TABLE keyframes (
    load INTEGER NOT NULL, step INTEGER NOT NULL, t REAL NOT NULL, state BLOB NOT NULL, PRIMARY KEY (load, step));
"""

#: Note kinds: a blackboard key written or removed (value: JSON, or NULL when removed),
#: a node's extra_status changed (key: path, value: JSON object), a node's details text,
#: a state-machine transition (key: path, value: {"t","from","to","trigger"}), a count of
#: steps dropped because the writer fell behind, a halt's reason.
BLACKBOARD, EXTRA, DETAILS, STATE, DROPPED, HALTED = "blackboard", "extra", "details", "state", "dropped", "halted"


def flags(codes: Any) -> int:
    """Bit ``1 << s`` for every status ``s`` some event of ``codes`` left a node in: lets a
    search for the next FAILURE skip the patterns that hold none."""
    out = 0
    for s in (RUNNING, SUCCESS, FAILURE, IDLE):
        mask = 1 << s
        if any(code & 3 == s for code in codes):
            out |= mask
    return out


def pack(codes: list[int]) -> bytes:
    return array.array("I", codes).tobytes()


def unpack(blob: bytes) -> array.array:
    out = array.array("I")
    out.frombytes(blob)
    return out


def pack_state(state: dict[str, Any]) -> bytes:
    return zlib.compress(json.dumps(state, separators=(",", ":")).encode("utf-8"), 6)


def unpack_state(blob: bytes) -> dict[str, Any]:
    state: dict[str, Any] = json.loads(zlib.decompress(blob).decode("utf-8"))
    return state

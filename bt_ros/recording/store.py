"""Writing a recording: a background thread drains a bounded queue into SQLite.

The executor's thread only appends items to a deque (``put`` never waits and takes no
lock: a deque's append is atomic; when the queue is full the item is dropped and
counted, and the recorder follows up with a full resynchronisation and a "dropped"
note). The writer polls it (``POLL_PERIOD``), so the tick wakes nobody. The writer thread batches items into
one transaction per ``COMMIT_PERIOD``, keeps a :class:`~bt_ros.recording.mirror.Mirror`
of each tree to write keyframes, and rotates the file (FILE -> FILE.1, the older
FILE.1 deleted) when it passes half of ``max_mb`` or lasts ``max_age_s``, so the two
files together stay under ``max_mb``.
"""
from __future__ import annotations

import json
import logging
import os
import sqlite3
import stat
import threading
import time
from collections import deque
from typing import Any

from bt_ros.bounds import expanded_items
from bt_ros.recording.format import (
    BLACKBOARD,
    DROPPED,
    FORMAT,
    RESYNC,
    SCHEMA,
    VERSION,
    flags,
    pack,
    pack_state,
)
from bt_ros.recording.mirror import Mirror
from bt_ros.tree import _jsonable

#: Seconds between commits (what a crash can lose), and items at most per commit.
COMMIT_PERIOD = 0.5
COMMIT_ITEMS = 256
#: A keyframe after this many events or steps since the last one (bounds a seek's replay:
#: ~0.2 s of Python at most; a 1000-node tree that runs every node at 100 Hz gets one
#: every 2 s, a small tree every 5 s).
KEYFRAME_EVENTS = 200_000
KEYFRAME_STEPS = 500
#: Seconds the writer sleeps when the queue is empty.
POLL_PERIOD = 0.05
#: Items the queue holds before ``put`` drops (about 20 s of a 100 Hz tree).
QUEUE_SIZE = 2048
#: A blackboard value is recorded as JSON of at most this many characters / items.
MAX_VALUE_CHARS = 4096
MAX_VALUE_ITEMS = 2000
#: Bytes of step patterns remembered for de-duplication.
PATTERN_MEMORY = 16 * 1024 * 1024
MIN_MB = 0.1
#: Seconds a write waits for a file another process holds before recording stops.
LOCK_WAIT = 60.0


class StoreError(ValueError):
    """The recording cannot be written at that path (one line, names the path)."""


def check_path(path: str) -> str | None:
    """Why ``path`` cannot be a recording's file, or None (it will be created or replaced)."""
    if not path:
        return "no file given"
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        return f"{path}: directory {directory} does not exist"
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None if os.access(directory, os.W_OK) else f"{path}: directory {directory} is not writable"
    except OSError as exc:
        return f"{path}: {exc.strerror or exc}"
    if stat.S_ISLNK(st.st_mode):
        return f"{path}: is a symbolic link; give the file itself"
    if not stat.S_ISREG(st.st_mode):
        return f"{path}: exists and is not a regular file"
    if st.st_size and not _is_recording(path):
        return f"{path}: exists and is not a bt_ros recording; not overwriting it"
    return None


def _is_recording(path: str) -> bool:
    try:
        with open(path, "rb") as f:
            if f.read(16) != b"SQLite format 3\x00":
                return False
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            row = db.execute("SELECT value FROM meta WHERE key = 'format'").fetchone()
        finally:
            db.close()
        return row is not None and row[0] == FORMAT
    except (OSError, sqlite3.Error):
        return False


def json_value(value: Any) -> str:
    """A blackboard value as bounded JSON text."""
    if expanded_items(value, MAX_VALUE_ITEMS) is None:
        return json.dumps(f"<not recorded: more than {MAX_VALUE_ITEMS} items>")
    try:
        text = json.dumps(_jsonable(value), ensure_ascii=False, allow_nan=False, default=repr)
    except ValueError:
        text = json.dumps(repr(value))
    if len(text) > MAX_VALUE_CHARS:
        text = json.dumps(text[:MAX_VALUE_CHARS] + f"… ({len(text)} characters)")
    return text


class Store:
    """The writer of one recording file (and its rotations)."""

    def __init__(self, path: str, max_mb: float = 100.0, max_age_s: float = 0.0, meta: dict[str, str] | None = None,
                 logger: Any = None, queue_size: int = QUEUE_SIZE) -> None:
        problem = check_path(path)
        if problem is not None:
            raise StoreError(problem)
        self.path = path
        self.max_bytes = max(MIN_MB, float(max_mb)) * 1e6
        self.max_age_s = float(max_age_s)
        self.meta = dict(meta or {})
        self.log = logger if logger is not None else logging.getLogger("bt_ros.recording")
        self.queue: deque[Any] = deque()
        self.queue_size = queue_size
        self.dropped = 0  # items put() refused (counted in the executor's thread)
        self.failed = ""  # why the writer stopped, when it did
        self.rotations = 0
        if os.path.exists(path):
            os.replace(path, path + ".1")  # the previous run's recording is kept once
        self._db = self._create(path)
        self._mirrors: dict[int, Mirror] = {}
        self._load: tuple[int, Any] | None = None  # (load id, its load item)
        self._patterns: dict[tuple[bytes, Any], int] = {}
        self._pattern_bytes = 0
        self._since_key_events = self._since_key_steps = 0
        self._file_t0: float | None = None
        self._last_t = 0.0
        self._uncommitted = 0
        #: The file's size at the last commit, and about how many bytes were written since
        #: (so a file that grows fast is rotated before it passes its limit, not after).
        self._size = 0
        self._pending = 0
        self._last_pattern = 0
        self._thread = threading.Thread(target=self._run, name="bt_ros-recorder", daemon=True)
        self._thread.start()

    # -- the executor's side ------------------------------------------------------
    def put(self, item: tuple[Any, ...], wait: float = 0.0) -> bool:
        """Queue ``item``; False (and counted) when the queue is full or the writer stopped.
        ``wait`` > 0 only when closing: the tick never waits."""
        if self.failed:
            return False
        if len(self.queue) >= self.queue_size:
            deadline = time.monotonic() + wait
            while len(self.queue) >= self.queue_size and time.monotonic() < deadline and self._thread.is_alive():
                time.sleep(0.005)
            if len(self.queue) >= self.queue_size:
                self.dropped += 1
                return False
        self.queue.append(item)
        return True

    def close(self, timeout: float = 5.0) -> None:
        """Write what is queued, then close the file (bounded by ``timeout``)."""
        deadline = time.monotonic() + timeout
        self.queue.append(("close",))  # past the limit: the one item that is never dropped
        self._thread.join(max(0.0, deadline - time.monotonic()))
        if self._thread.is_alive():
            self.log.error(f"recording {self.path}: the writer did not finish within {timeout:g} s")

    # -- the writer thread --------------------------------------------------------
    def _create(self, path: str) -> sqlite3.Connection:
        # A reader holding the file (a long query) makes a commit wait, not fail: meanwhile
        # the queue fills and drops, the tick never waits.
        db = sqlite3.connect(path, check_same_thread=False, isolation_level=None, timeout=LOCK_WAIT)
        db.execute("PRAGMA synchronous = OFF")
        db.executescript(SCHEMA)
        meta = {**self.meta, "format": FORMAT, "version": str(VERSION), "created": f"{time.time():.3f}"}
        db.executemany("INSERT INTO meta (key, value) VALUES (?, ?)", sorted(meta.items()))
        db.execute("BEGIN")
        return db

    def _run(self) -> None:
        last_commit = time.monotonic()
        try:
            while True:
                try:
                    item = self.queue.popleft()
                except IndexError:
                    item = None
                    time.sleep(POLL_PERIOD)
                if item is not None and item[0] == "close":
                    break
                if item is not None:
                    self._write(item)
                    self._uncommitted += 1
                    time.sleep(0)  # let the executor's thread have the GIL between items
                now = time.monotonic()
                # Also after many items: the size limit is checked at commits.
                if (now - last_commit >= COMMIT_PERIOD or self._uncommitted >= COMMIT_ITEMS
                        or self._size + self._pending > self.max_bytes / 2):
                    self._commit()
                    last_commit = now
            self._commit()
            self._db.close()
        except Exception as exc:  # noqa: BLE001 - disk full, file removed: stop recording, keep the robot
            self.failed = f"{type(exc).__name__}: {exc}"
            self.log.error(f"recording {self.path} stopped: {self.failed}")
            try:
                self._db.close()
            except sqlite3.Error:
                pass
            self._drain()

    def _drain(self) -> None:
        self.queue.clear()

    def _commit(self) -> None:
        self._uncommitted = 0
        self._db.execute("COMMIT")
        self._size = os.path.getsize(self.path)
        self._pending = 0
        too_big = self._size > self.max_bytes / 2
        too_old = (self.max_age_s > 0 and self._file_t0 is not None and self._load is not None
                   and self._last_t - self._file_t0 > self.max_age_s)
        if too_big or too_old:
            self._rotate()
            self._size = os.path.getsize(self.path)
        self._db.execute("BEGIN")

    def _rotate(self) -> None:
        """FILE -> FILE.1; the new FILE starts with the current tree and its state."""
        self._db.close()
        os.replace(self.path, self.path + ".1")
        self.rotations += 1
        self._db = self._create(self.path)
        self._db.execute("COMMIT")
        self._patterns.clear()
        self._pattern_bytes = 0
        self._last_pattern = 0
        self._file_t0 = None
        current = self._load
        if current is not None:
            old_state = self._mirrors[current[0]].state()
            # In the new file the tree is in force from its first moment (it was loaded earlier).
            lid = self._insert_load((*current[1][:1], self._last_t, *current[1][2:]))
            self._mirrors[lid].restore(old_state)
            self._db.execute("INSERT INTO keyframes (load, step, t, state) VALUES (?, 0, ?, ?)",
                             (lid, self._last_t, pack_state(old_state)))

    def _insert_load(self, item: tuple[Any, ...]) -> int:
        _, t, tick, tree_file, source, structure, blackboard = item
        cur = self._db.execute(
            "INSERT INTO loads (t, tick, tree_file, source, structure, blackboard) VALUES (?, ?, ?, ?, ?, ?)",
            (t, tick, tree_file, source, json.dumps(structure, ensure_ascii=False, default=repr),
             json.dumps(blackboard, ensure_ascii=False, default=repr)))
        lid = int(cur.lastrowid or 0)
        self._mirrors = {lid: Mirror(structure, blackboard)}
        self._load = (lid, item)
        self._since_key_events = self._since_key_steps = 0
        if self._file_t0 is None:
            self._file_t0 = t
        self._last_t = t
        return lid

    def _write(self, item: tuple[Any, ...]) -> None:
        if item[0] == "load":
            item = (*item[:6], {k: json.loads(json_value(v)) for k, v in item[6].items()})
            self._insert_load(item)
            return
        if self._load is None:
            return
        _, t, tick, kind, codes, reasons, notes = item
        lid = self._load[0]
        mirror = self._mirrors[lid]
        blob = pack(codes)
        key = (blob, tuple(reasons) if reasons else None)
        pid = self._patterns.get(key)
        if pid is None:
            cur = self._db.execute("INSERT INTO patterns (events, reasons, flags) VALUES (?, ?, ?)",
                                   (blob, json.dumps(reasons, ensure_ascii=False) if reasons else None,
                                    flags(codes) if kind != RESYNC else 0))
            pid = int(cur.lastrowid or 0)
            if self._pattern_bytes > PATTERN_MEMORY:
                self._patterns.clear()
                self._pattern_bytes = 0
            self._patterns[key] = pid
            self._pattern_bytes += len(blob) + 64
        mirror.apply(tick, kind, codes, reasons)
        root = mirror.status[0] if mirror.status else 0
        cur = self._db.execute("INSERT INTO steps (load, tick, t, kind, pattern, root) VALUES (?, ?, ?, ?, ?, ?)",
                               (lid, tick, t, kind, pid, root))
        sid = int(cur.lastrowid or 0)
        self._pending += 48 + (len(blob) if pid > self._last_pattern else 0)
        self._last_pattern = max(self._last_pattern, pid)
        self._last_t = t
        if self._file_t0 is None:
            self._file_t0 = t
        for nkind, nkey, value in notes or ():
            text = json_value(value) if nkind == BLACKBOARD and value is not _REMOVED else (
                None if value is _REMOVED else json.dumps(value, ensure_ascii=False, default=repr))
            self._db.execute("INSERT INTO notes (step, t, kind, key, value) VALUES (?, ?, ?, ?, ?)",
                             (sid, t, nkind, nkey, text))
            self._pending += 40 + len(nkey) + (len(text) if text else 0)
            mirror.note(nkind, nkey, None if text is None else json.loads(text))
            if nkind == DROPPED:
                self.log.warning(f"recording {self.path}: {value} step(s) dropped (the writer fell behind); "
                                 "the recording resynchronised")
        self._since_key_events += len(codes)
        self._since_key_steps += 1
        if self._since_key_events >= KEYFRAME_EVENTS or self._since_key_steps >= KEYFRAME_STEPS:
            state = pack_state(mirror.state())
            self._db.execute("INSERT INTO keyframes (load, step, t, state) VALUES (?, ?, ?, ?)", (lid, sid, t, state))
            self._pending += len(state)
            self._since_key_events = self._since_key_steps = 0


class _Removed:
    """A blackboard key that was removed (its note's value is NULL)."""

    def __repr__(self) -> str:
        return "<removed>"


_REMOVED = _Removed()
REMOVED = _REMOVED

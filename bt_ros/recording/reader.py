"""Reading a recording: what ``bt_ros log``/``replay``/``watch --replay`` and the web page use.

Stable API (h7-web and the Groot2 bridge build on it)::

    rec = Recording.open(path)          # read-only; RecordingError for anything else
    rec.span() -> (t_first, t_last)     # ROS time, seconds (sim time under use_sim_time)
    rec.runs() -> [Load(t, tree_file, structure)]   # each (re)load; structure = ~/tree's "root" then
    rec.state_at(t) -> dict             # the ~/tree document as it was at t (same keys and shape)
    rec.transitions(t0, t1, status=None) -> [Transition(t, tick, path, old, new, reason)]
    rec.next_transition(t, status=None) / rec.prev_transition(t, status=None) -> Transition | None
    rec.root_strip(n_buckets) -> [(t, status)]      # the root's status over time, for a timeline
    rec.time_of_tick(k) -> t | None     # when tick k (a ~/tree document's "tick") ran
    rec.notes(kind) -> [(t, key, value)]            # "state": state-machine transitions, "dropped", ...
    rec.close()                         # also: with Recording.open(path) as rec: ...

Statuses are names ("RUNNING", "SUCCESS", "FAILURE", "IDLE"). A transition is one call
on a node that changed what it says: every tick of a node except one that left it
RUNNING, and every halt of a RUNNING node (new "IDLE"). ``old == new`` (SUCCESS ->
SUCCESS) is a fresh run that ended as the previous one did; ``reason`` is the node's
failure reason for a FAILURE. Times are the executor's ROS time of the tick.

Seeking costs one indexed lookup, one keyframe (written every few thousand events)
and the replay of the steps after it, so it does not grow with the recording's length.
"""
from __future__ import annotations

import json
import os
import sqlite3
from collections import OrderedDict
from typing import Any, Iterator, NamedTuple
from urllib.parse import quote

from bt_ros.recording.format import FORMAT, RUNNING, STATUS_NAMES, VERSION, unpack, unpack_state
from bt_ros.recording.mirror import Mirror

__all__ = ["Load", "Recording", "RecordingError", "Transition"]


class RecordingError(ValueError):
    """The file is missing, not a recording, or of a newer format (one line)."""


class Transition(NamedTuple):
    t: float
    tick: int
    path: str
    old: str
    new: str
    reason: str | None


class Load(NamedTuple):
    """A tree installed by the executor (start-up or hot reload)."""

    t: float
    tree_file: str
    structure: dict[str, Any]


#: Steps read per query while scanning forward or backward.
_BATCH = 2000


class Recording:
    """One recording file, opened read-only."""

    def __init__(self, path: str, db: sqlite3.Connection, meta: dict[str, str]) -> None:
        self.path = path
        self._db = db
        self.meta = meta
        self._patterns: OrderedDict[int, tuple[Any, list[str] | None]] = OrderedDict()
        self._loads: list[tuple[int, float, int, str, str, dict[str, Any], dict[str, Any]]] | None = None
        self._strips: dict[int, tuple[Any, list[tuple[float, str]]]] = {}

    # -- opening ------------------------------------------------------------------
    @classmethod
    def open(cls, path: str) -> Recording:
        """Open ``path`` read-only; RecordingError says why when it is not a recording."""
        if not os.path.exists(path):
            raise RecordingError(f"{path}: no such file")
        if not os.path.isfile(path):
            raise RecordingError(f"{path}: not a regular file")
        uri = "file:" + quote(os.path.abspath(path)) + "?mode=ro"
        db = None
        try:
            db = sqlite3.connect(uri, uri=True, check_same_thread=False)
            try:
                rows = db.execute("SELECT key, value FROM meta").fetchall()
            except sqlite3.OperationalError as exc:
                if "readonly" not in str(exc) and "read-only" not in str(exc):
                    raise
                # A writer killed mid-commit left a journal a read-only connection cannot
                # roll back: read the file as it is.
                db.close()
                db = sqlite3.connect(uri + "&immutable=1", uri=True, check_same_thread=False)
                rows = db.execute("SELECT key, value FROM meta").fetchall()
        except sqlite3.DatabaseError as exc:
            if db is not None:
                db.close()
            raise RecordingError(f"{path}: not a bt_ros recording ({exc})") from None
        meta = {str(k): str(v) for k, v in rows}
        if meta.get("format") != FORMAT:
            db.close()
            raise RecordingError(f"{path}: not a bt_ros recording (an SQLite file without format={FORMAT!r})")
        try:
            version = int(meta.get("version", "0"))
        except ValueError:
            version = 0
        if version != VERSION:
            db.close()
            raise RecordingError(f"{path}: recording format version {meta.get('version')!r}; "
                                 f"this bt_ros reads version {VERSION}")
        return cls(path, db, meta)

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- overview -----------------------------------------------------------------
    def span(self) -> tuple[float, float]:
        """(first, last) ROS time in the recording; (0.0, 0.0) when it is empty."""
        # One MIN or MAX per SELECT: SQLite answers those from the index; both in one scan the table.
        row = self._db.execute("SELECT (SELECT MIN(t) FROM steps), (SELECT MAX(t) FROM steps)").fetchone()
        loads = self._db.execute("SELECT (SELECT MIN(t) FROM loads), (SELECT MAX(t) FROM loads)").fetchone()
        times = [x for x in (*row, *loads) if x is not None]
        return (min(times), max(times)) if times else (0.0, 0.0)

    def _all_loads(self) -> list[tuple[int, float, int, str, str, dict[str, Any], dict[str, Any]]]:
        newest = self._db.execute("SELECT MAX(id) FROM loads").fetchone()[0]
        if self._loads is None or (self._loads[-1][0] if self._loads else None) != newest:  # a file still written
            self._loads = [(lid, t, tick, tree_file, source, json.loads(structure), json.loads(board))
                           for lid, t, tick, tree_file, source, structure, board in self._db.execute(
                               "SELECT id, t, tick, tree_file, source, structure, blackboard FROM loads ORDER BY id")]
        return self._loads

    def runs(self) -> list[Load]:
        """Every tree the executor installed, in order."""
        return [Load(t, tree_file, structure) for _lid, t, _tick, tree_file, _src, structure, _bb in self._all_loads()]

    def notes(self, kind: str, t0: float | None = None, t1: float | None = None) -> list[tuple[float, str, Any]]:
        """(t, key, value) of the notes of one kind (format.py): "state" for state-machine
        transitions, "dropped" for steps lost because the writer fell behind, ..."""
        lo, hi = -1e300 if t0 is None else t0, 1e300 if t1 is None else t1
        rows = self._db.execute("SELECT t, key, value FROM notes WHERE kind = ? AND t >= ? AND t <= ? ORDER BY id",
                                (kind, lo, hi))
        return [(t, key, None if value is None else json.loads(value)) for t, key, value in rows]

    def time_of_tick(self, tick: int) -> float | None:
        """ROS time of tick ``tick`` (the ``tick`` of a ~/tree document) of the last tree
        that had one, or None: ``state_at(time_of_tick(k))`` is the tree after tick k."""
        row = self._db.execute("SELECT t FROM steps WHERE tick = ? AND kind = 0 ORDER BY id DESC LIMIT 1",
                               (int(tick),)).fetchone()
        return None if row is None else float(row[0])

    # -- state --------------------------------------------------------------------
    def state_at(self, t: float) -> dict[str, Any]:
        """The ``~/tree`` document as it was at ROS time ``t`` (after the last step at or
        before ``t``); ``replay_t`` says which moment that is."""
        step = self._db.execute("SELECT id, load, t FROM steps WHERE t <= ? ORDER BY t DESC, id DESC LIMIT 1",
                                (t,)).fetchone()
        load = self._load_at(t, step)
        if load is None:
            return self._doc(None, None, t, None)
        mirror = self._mirror(load, step[0] if step is not None and step[1] == load[0] else None)
        return self._doc(load, mirror, t, step[2] if step is not None and step[1] == load[0] else load[1])

    def _load_at(self, t: float, step: Any) -> Any:
        """The load in force at ``t``: the step's, unless a later one was installed by ``t``."""
        best = None
        for load in self._all_loads():
            if load[1] <= t or (step is not None and load[0] <= step[1]):
                best = load
        return best

    def _mirror(self, load: Any, upto: int | None) -> Mirror:
        """The load's mirror after step ``upto`` (None: as installed)."""
        mirror = Mirror(load[5], load[6])
        # Keyframe 0 of a load is its state when the file was rotated in mid-run.
        row = self._db.execute("SELECT step, state FROM keyframes WHERE load = ? AND step <= ? ORDER BY step DESC "
                               "LIMIT 1", (load[0], upto or 0)).fetchone()
        start = -1
        if row is not None:
            mirror.restore(unpack_state(row[1]))
            start = row[0]
        if upto is None:
            return mirror
        for _sid, tick, _t, kind, codes, reasons, notes in self._steps(load[0], start, upto):
            mirror.apply(tick, kind, codes, reasons)
            for nkind, key, value in notes:
                mirror.note(nkind, key, value)
        return mirror

    def _pattern(self, pid: int) -> tuple[Any, list[str] | None]:
        found = self._patterns.get(pid)
        if found is not None:
            self._patterns.move_to_end(pid)
            return found
        row = self._db.execute("SELECT events, reasons FROM patterns WHERE id = ?", (pid,)).fetchone()
        found = (unpack(row[0]), json.loads(row[1]) if row[1] else None) if row else ((), None)
        self._patterns[pid] = found
        if len(self._patterns) > 4096:
            self._patterns.popitem(last=False)
        return found

    def _steps(self, load: int, after: int, upto: int | None) -> Iterator[tuple[int, int, float, int, Any, Any, list]]:
        """(id, tick, t, kind, codes, reasons, notes) of a load's steps in (after, upto]."""
        hi = upto if upto is not None else 1 << 62
        while True:
            rows = self._db.execute("SELECT id, tick, t, kind, pattern FROM steps WHERE load = ? AND id > ? AND id <= ? "
                                    "ORDER BY id LIMIT ?", (load, after, hi, _BATCH)).fetchall()
            if not rows:
                return
            notes: dict[int, list] = {}
            for sid, kind, key, value in self._db.execute(
                    "SELECT step, kind, key, value FROM notes WHERE step > ? AND step <= ? ORDER BY id",
                    (after, rows[-1][0])):
                notes.setdefault(sid, []).append((kind, key, None if value is None else json.loads(value)))
            for sid, tick, t, kind, pid in rows:
                codes, reasons = self._pattern(pid)
                yield sid, tick, t, kind, codes, reasons, notes.get(sid, [])
            after = rows[-1][0]

    def _doc(self, load: Any, mirror: Mirror | None, t: float, step_t: float | None) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "node": self.meta.get("node", ""), "tree_file": load[3] if load else "",
            "state": "replay", "last_result": "", "refused": "", "refused_file": "", "error": "", "loading": "",
            "stopped_by": "", "clock_wait": "", "loaded_at": None,
        }
        if load is not None and mirror is not None:
            doc["source"] = load[4]
            doc.update(mirror.doc())
        doc["replay"] = {"file": self.path, "t": t, "step_t": step_t}
        return doc

    # -- transitions ----------------------------------------------------------------
    def iter_transitions(self, t0: float | None = None, t1: float | None = None,
                         status: str | None = None) -> Iterator[Transition]:
        """Transitions with t0 <= t <= t1, in order (streamed: for long spans)."""
        want = _status_code(status)
        lo = -1e300 if t0 is None else t0
        hi = 1e300 if t1 is None else t1
        for load in self._all_loads():
            nxt = self._next_load(load)
            if nxt is not None and nxt[1] < lo:
                continue
            if load[1] > hi:
                break
            last = self._db.execute("SELECT id, load FROM steps WHERE t < ? ORDER BY t DESC, id DESC LIMIT 1",
                                    (lo,)).fetchone()
            before = last[0] if last is not None and last[1] == load[0] else None
            mirror = self._mirror(load, before)
            sink = _Collector(mirror.items, want)
            for _sid, tick, t, kind, codes, reasons, notes in self._steps(load[0], before or -1, None):
                if t > hi:
                    break
                sink.t, sink.tick = t, tick
                mirror.apply(tick, kind, codes, reasons, sink.seen)
                for nkind, key, value in notes:
                    mirror.note(nkind, key, value)
                if sink.out:
                    yield from sink.out
                    sink.out.clear()

    def transitions(self, t0: float, t1: float, status: str | None = None) -> list[Transition]:
        """Every transition with t0 <= t <= t1 (of nodes ending in ``status``, if given)."""
        return list(self.iter_transitions(t0, t1, status))

    def _next_load(self, load: Any) -> Any:
        loads = self._all_loads()
        i = loads.index(load)
        return loads[i + 1] if i + 1 < len(loads) else None

    def next_transition(self, t: float, status: str | None = None) -> Transition | None:
        """The first transition after ``t`` (ending in ``status``, if given), or None."""
        want = _status_code(status)
        if want is not None and want != RUNNING:
            # Every event ending in SUCCESS, FAILURE or IDLE is a transition: the patterns'
            # flags find the step at once.
            row = self._db.execute("SELECT s.t FROM steps s JOIN patterns p ON p.id = s.pattern WHERE s.t > ? "
                                   "AND (p.flags & ?) != 0 ORDER BY s.t, s.id LIMIT 1", (t, 1 << want)).fetchone()
            if row is None:
                return None
            found = self.transitions(row[0], row[0], status)
            return found[0] if found else None
        # RUNNING, or any: a node may start between long stretches of waiting, so replay
        # forward from t with one mirror (cheap per step) until one shows up.
        for tr in self.iter_transitions(t, None, status):
            if tr.t > t:
                return tr
        return None

    def prev_transition(self, t: float, status: str | None = None) -> Transition | None:
        """The last transition before ``t`` (ending in ``status``, if given), or None."""
        want = _status_code(status)
        if want is not None and want != RUNNING:
            row = self._db.execute("SELECT s.t FROM steps s JOIN patterns p ON p.id = s.pattern WHERE s.t < ? "
                                   "AND (p.flags & ?) != 0 ORDER BY s.t DESC, s.id DESC LIMIT 1",
                                   (t, 1 << want)).fetchone()
            if row is None:
                return None
            found = self.transitions(row[0], row[0], status)
            return found[-1] if found else None
        first = self.span()[0]
        width = 1.0
        while True:  # windows growing backwards: each costs one seek and its own length
            lo = t - width
            found = [tr for tr in self.iter_transitions(lo, t, status) if tr.t < t]
            if found:
                return found[-1]
            if lo <= first:
                return None
            width *= 8

    # -- timeline -------------------------------------------------------------------
    def root_strip(self, n_buckets: int) -> list[tuple[float, str]]:
        """The root's status in ``n_buckets`` equal slices of the span: FAILURE when it
        failed in the slice, else SUCCESS when it succeeded, else what it was last."""
        n = max(1, int(n_buckets))
        last = self._db.execute("SELECT MAX(id) FROM steps").fetchone()[0]
        cached = self._strips.get(n)
        if cached is not None and cached[0] == last:  # one scan per size while the file does not grow
            return list(cached[1])
        out = self._root_strip(n)
        self._strips[n] = (last, out)
        if len(self._strips) > 8:
            self._strips.pop(next(iter(self._strips)))
        return list(out)

    def _root_strip(self, n: int) -> list[tuple[float, str]]:
        # The steps where the root finished are few and have an index of their own
        # (steps_finished); the status at each slice's end is one index seek.
        t0, t1 = self.span()
        width = (t1 - t0) / n if t1 > t0 else 1.0
        failed: set[int] = set()
        succeeded: set[int] = set()
        for t, root in self._db.execute("SELECT t, root FROM steps WHERE root >= 2"):
            b = min(n - 1, max(0, int((t - t0) / width)))
            (failed if root == 3 else succeeded).add(b)
        out: list[tuple[float, str]] = []
        for b in range(n):
            end = t0 + (b + 1) * width if b < n - 1 else t1
            row = self._db.execute("SELECT root FROM steps WHERE t <= ? ORDER BY t DESC, id DESC LIMIT 1",
                                   (end,)).fetchone()
            current = STATUS_NAMES[row[0]] if row is not None else "IDLE"
            shown = "FAILURE" if b in failed else "SUCCESS" if b in succeeded else current
            out.append((t0 + b * width, shown))
        return out


class _Collector:
    """Turns a mirror's transitions into Transition tuples (with the step's time)."""

    def __init__(self, items: list[dict[str, Any]], want: int | None) -> None:
        self.items, self.want = items, want
        self.t, self.tick = 0.0, 0
        self.out: list[Transition] = []

    def seen(self, i: int, old: int, new: int, reason: str | None) -> None:
        if self.want is None or new == self.want:
            self.out.append(Transition(self.t, self.tick, self.items[i]["path"], STATUS_NAMES[old], STATUS_NAMES[new],
                                       reason))


def _status_code(status: str | None) -> int | None:
    if status is None:
        return None
    name = str(status).upper()
    if name not in STATUS_NAMES:
        raise ValueError(f"{status!r} is not a status (expected one of {', '.join(STATUS_NAMES)})")
    return STATUS_NAMES.index(name)

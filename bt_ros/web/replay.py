"""``bt_ros web --replay FILE``: the page's timeline asks these endpoints about a recording
(:mod:`bt_ros.recording.reader`), one question per request; nothing is pushed.

The reader's SQLite connection is shared by the server's request threads, so every
question holds one lock (each is one indexed lookup and a short replay of steps).
Query values are untrusted: times must be finite numbers, statuses one of the four.
"""
from __future__ import annotations

import math
import threading
from typing import Any, Callable

#: Cells of the root-status strip under the timeline.
STRIP_CELLS = 500
STATUSES = ("RUNNING", "SUCCESS", "FAILURE", "IDLE")


def _time(query: dict[str, str], key: str = "t") -> float:
    text = query.get(key)
    if text is None:
        raise ValueError(f"missing {key}=SECONDS")
    if len(text) > 40:
        raise ValueError(f"{key} must be a number of seconds")
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{key} must be a number of seconds") from None
    if not math.isfinite(value):
        raise ValueError(f"{key} must be a finite number of seconds")
    return value


def _status(query: dict[str, str]) -> str | None:
    status = query.get("status")
    if status is None or status == "":
        return None
    if status not in STATUSES:
        raise ValueError(f"status must be one of {', '.join(STATUSES)}")
    return status


def _transition(found: Any) -> dict[str, Any]:
    if found is None:
        return {"t": None}
    return {"t": found.t, "tick": found.tick, "path": found.path, "old": found.old, "new": found.new,
            "reason": found.reason}


class ReplayApi:
    """The replay endpoints over one open recording."""

    def __init__(self, recording: Any) -> None:
        self.recording = recording
        self._lock = threading.Lock()

    @classmethod
    def open(cls, path: str) -> ReplayApi:
        """Open ``path``; ValueError (the reader's RecordingError) says why it is not a recording."""
        from bt_ros.recording.reader import Recording

        return cls(Recording.open(path))

    def apis(self) -> dict[str, Callable[[dict[str, str]], Any]]:
        return {"replay/info": self.info, "replay/state": self.state, "replay/next": self.next,
                "replay/prev": self.prev}

    def info(self, query: dict[str, str]) -> dict[str, Any]:
        with self._lock:
            rec = self.recording
            t0, t1 = rec.span()
            return {
                "span": [t0, t1],
                "node": rec.meta.get("node", ""),
                "runs": [{"t": run.t, "tree_file": run.tree_file} for run in rec.runs()],
                "strip": [status for _t, status in rec.root_strip(STRIP_CELLS)],
            }

    def state(self, query: dict[str, str]) -> dict[str, Any]:
        t = _time(query)
        with self._lock:
            doc: dict[str, Any] = self.recording.state_at(t)
        return doc

    def next(self, query: dict[str, str]) -> dict[str, Any]:
        t, status = _time(query), _status(query)
        with self._lock:
            return _transition(self.recording.next_transition(t, status))

    def prev(self, query: dict[str, str]) -> dict[str, Any]:
        t, status = _time(query), _status(query)
        with self._lock:
            return _transition(self.recording.prev_transition(t, status))

    def close(self) -> None:
        with self._lock:
            self.recording.close()

"""The executor's recorder: ``record_file`` set means every run is written to that file.

The parameters are read once, at start, and are read-only: the file is a path every
participant on the DDS domain could otherwise point at any file the executor may
write. A path that cannot be used (its directory missing, a directory, a device, a
symbolic link, a file that is not a recording) is refused with one error line and the
executor runs on without recording. Times are ROS time (``node.now_s()``), so a
``use_sim_time`` run replays in simulated time.
"""
from __future__ import annotations

import sqlite3
from typing import Any

from bt_ros.recording.recorder import Recorder
from bt_ros.recording.store import Store, StoreError, check_path

#: (name, default, description, (lo, hi)) of the recording parameters (all read-only).
PARAMETERS: tuple[tuple[str, Any, str, Any], ...] = (
    ("record_file", "", "Record every run (each node's status transitions with ROS time and reason, the tree at "
     "each load, blackboard changes, state-machine transitions) into this SQLite file; '' = off. An existing "
     "recording there is kept as FILE.1. Read at start (read-only): the executor writes there.", None),
    ("record_max_mb", 100.0, "Size limit of the recording, MB: FILE is rotated to FILE.1 (the older FILE.1 deleted) "
     "when it passes half of this, so both stay under it. Read at start.", (0.1, 1e6)),
    ("record_max_age_s", 0.0, "Also rotate FILE when it spans more than this many seconds of ROS time; 0 = no "
     "age limit. Read at start.", (0.0, 1e9)),
)


def start_recording(node: Any) -> Recorder | None:
    """Add a Recorder to ``node.observers`` when ``record_file`` is set and usable."""
    path = str(node.get_parameter("record_file").value or "")
    if not path:
        return None
    log = node.get_logger()
    problem = check_path(path)
    if problem is not None:
        log.error(f"record_file refused: {problem}; running without recording")
        return None
    max_mb = float(node.get_parameter("record_max_mb").value)
    max_age = float(node.get_parameter("record_max_age_s").value)
    try:
        store = Store(path, max_mb=max_mb, max_age_s=max_age, logger=log,
                      meta={"node": node.get_fully_qualified_name(), "record_max_mb": f"{max_mb:g}"})
    except (StoreError, OSError, sqlite3.Error) as exc:
        log.error(f"record_file refused: {path}: {exc}; running without recording")
        return None
    recorder = Recorder(store, node.now_s, log)
    node.observers.add(recorder)
    log.info(f"recording every run to {path} (rotated at {max_mb / 2:g} MB; previous file: {path}.1)")
    return recorder

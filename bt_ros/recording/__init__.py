"""Recording every run of a tree, and reading it back (``bt_ros log``/``replay``,
``bt_ros watch --replay``, the web page's timeline). Pure: no rclpy.

``Recorder`` (the executor's observer) -> ``Store`` (a writer thread, SQLite) ->
``Recording`` (the reader API, see reader.py).
"""
from bt_ros.recording.reader import Load, Recording, RecordingError, Transition

__all__ = ["Load", "Recording", "RecordingError", "Transition"]

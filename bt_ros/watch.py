"""``bt_ros watch``: a live view of a running executor, drawn from its ``~/tree`` topic.

The view is rebuilt from the JSON snapshot alone (structure, statuses, reasons,
state-machine states, blackboard, tick statistics), so it works for any executor on
the network, over SSH, without access to its tree file. On a terminal it redraws in
place with colours; otherwise it prints a plain snapshot on every change.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time
from typing import Any, Callable, TextIO

from bt_ros.display import render_lines

#: Seconds ``bt_ros watch`` without NODE looks for executors before it picks one.
MIN_DISCOVERY = 3.5  # Fast DDS re-announces participants every ~3 s after its first burst
#: ...and until the list of executors has not changed for this long.
STABLE_DISCOVERY = 3.0

RESET, BOLD, DIM = "\x1b[0m", "\x1b[1m", "\x1b[2m"
COLOURS = {"RUNNING": "\x1b[33m", "SUCCESS": "\x1b[32m", "FAILURE": "\x1b[31m", "IDLE": "\x1b[90m"}


def render_snapshot(doc: dict[str, Any], colour: bool = False, width: int = 120, blackboard_lines: int = 12) -> str:
    """The whole view as text: header, tree, blackboard, statistics."""
    def paint(text: str, status: str, bold: bool = False) -> str:
        if not colour:
            return text
        return f"{BOLD if bold else ''}{COLOURS.get(status, '')}{text}{RESET}"

    running = set(doc.get("running") or [])
    on_path: set[str] = set()
    for path in running:  # highlight every node on the way to a running leaf
        parts = path.split("/")
        for i in range(1, len(parts) + 1):
            on_path.add("/".join(parts[:i]))

    status = doc.get("status", "IDLE")
    lines = [paint(f"{doc.get('node', '?')}  {status}", status, bold=True)
             + f"  {doc.get('state', '')}  tree: {doc.get('tree_file', '')}"]
    if doc.get("last_result"):
        lines.append(f"last run: {doc['last_result']}")
    if doc.get("refused"):
        lines.append(paint(f"refused a new tree: {doc['refused']}", "FAILURE"))
    lines.append("")

    if doc.get("root"):
        lines.extend(render_lines(doc["root"], width=width,
                                  paint=lambda text, item: paint(text, item.get("status", "IDLE"), item.get("path") in on_path)))
    else:
        lines.append("(no tree loaded)")

    board = doc.get("blackboard") or {}
    if board:
        lines.append("")
        lines.append("blackboard:")
        for i, (key, value) in enumerate(sorted(board.items())):
            if i >= blackboard_lines:
                lines.append(f"  ... {len(board) - blackboard_lines} more")
                break
            text = json.dumps(value, ensure_ascii=False)
            lines.append(f"  {key} = {text if len(text) < width - 8 else text[: width - 12] + '…'}")
    stats = doc.get("stats") or {}
    if stats:
        lines.append("")
        lines.append("ticks {ticks}  rate {achieved_rate_hz} Hz  last {tick_ms_last} ms  worst {tick_ms_worst} ms  "
                     "overruns {overruns}  early {early_ticks}".format(**{k: stats.get(k, "?") for k in (
                         "ticks", "achieved_rate_hz", "tick_ms_last", "tick_ms_worst", "overruns", "early_ticks")}))
    return "\n".join(lines)


class Screen:
    """Redraws in place on a terminal (alternate screen, no flicker); appends otherwise."""

    def __init__(self, out: TextIO = sys.stdout, live: bool | None = None) -> None:
        self.out = out
        self.live = out.isatty() if live is None else live
        if self.live:
            out.write("\x1b[?1049h\x1b[?25l")  # alternate screen, hide cursor
            out.flush()

    def show(self, doc: dict[str, Any], footer: list[str] | None = None) -> None:
        tail = ("\n\n" + "\n".join(footer)) if footer else ""
        if self.live:
            size = shutil.get_terminal_size((120, 40))
            text = render_snapshot(doc, colour=True, width=size.columns) + tail
            self.out.write("\x1b[H\x1b[2J" + text + "\n")
        else:
            self.out.write(render_snapshot(doc, colour=False) + tail + "\n\n")
        self.out.flush()

    def close(self) -> None:
        if self.live:
            self.out.write("\x1b[?25h\x1b[?1049l")
            self.out.flush()
            self.live = False


def find_executors(node: Any) -> list[str]:
    """Fully qualified names of nodes that publish a ``~/tree`` snapshot topic."""
    found = []
    for name, types in node.get_topic_names_and_types():
        if name.endswith("/tree") and "std_msgs/msg/String" in types:
            owner = name[: -len("/tree")] or "/"
            if any(True for _ in node.get_publishers_info_by_topic(name)):
                found.append(owner)
    return sorted(set(found))


def watch(target: str | None, once: bool = False, discovery_timeout: float = 3.0,
          out: TextIO = sys.stdout, live: bool | None = None,
          until: Callable[[dict[str, Any]], bool] | None = None, timeout: float | None = None) -> int:
    """Follow one executor's snapshots; returns an exit status."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String

    from bt_ros.ros.process import close
    from bt_ros.ros.qos import latched_profile

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"bt_ros_watch_{os.getpid()}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    screen: Screen | None = None
    try:
        if target is None:
            # Discovery trickles in (a new participant may learn of another only at its next
            # announcement, every ~3 s): look for at least MIN_DISCOVERY s, then until the
            # list has been stable for STABLE_DISCOVERY s, at most discovery_timeout s.
            started = time.monotonic()
            deadline = started + max(discovery_timeout, MIN_DISCOVERY)
            found: list[str] = []
            stable_since = started
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.1)
                now_found = find_executors(node)
                now = time.monotonic()
                if now_found != found:
                    found, stable_since = now_found, now
                elif found and now - started >= MIN_DISCOVERY and now - stable_since >= STABLE_DISCOVERY:
                    break
            if not found:
                print(f"no bt_executor found within {discovery_timeout:g} s (looked for */tree topics); "
                      "is one running on this ROS_DOMAIN_ID?", file=sys.stderr)
                return 1
            if len(found) > 1:
                print("several executors are running; name one:\n" + "\n".join(f"  bt_ros watch {f}" for f in found))
                return 2
            target = found[0]
        topic = target.rstrip("/") + "/tree"
        latest: list[dict[str, Any]] = []

        def on_msg(msg: String) -> None:
            try:
                latest.append(json.loads(msg.data))
            except ValueError:
                pass

        latched = latched_profile()
        node.create_subscription(String, topic, on_msg, latched)
        screen = Screen(out, live)
        end = None if timeout is None else time.monotonic() + timeout
        while end is None or time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
            if latest:
                doc = latest[-1]
                latest.clear()
                screen.show(doc)
                if once or (until is not None and until(doc)):
                    return 0
        return 0 if end is None else 3
    except KeyboardInterrupt:
        return 0
    finally:
        if screen is not None:
            screen.close()
        close(executor, node)

"""``bt_ros watch``: a live view of a running executor, drawn from its ``~/tree`` topic.

The view is rebuilt from the JSON snapshot alone (structure, statuses, reasons,
state-machine states, blackboard, tick statistics), so it works for any executor on
the network, over SSH, without access to its tree file. On a terminal it redraws in
place with colours; otherwise it prints a plain snapshot on every change.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from typing import Any, Callable, TextIO

from bt_ros.display import render_lines

#: Seconds without a snapshot before watch says what it waits for (discovery of a named
#: executor usually takes well under this).
WAITING_NOTE_AFTER = 1.5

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

    def note(self, lines: list[str]) -> None:
        """Say what the view is waiting for (on the screen when live, else on stderr)."""
        if self.live:
            self.out.write("\x1b[H\x1b[2J" + "\n".join(lines) + "\n")
            self.out.flush()
        else:
            print("\n".join(lines), file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.live:
            self.out.write("\x1b[?25h\x1b[?1049l")
            self.out.flush()
            self.live = False


def watch(target: str | None, once: bool = False, discovery_timeout: float = 3.0,
          out: TextIO = sys.stdout, live: bool | None = None,
          until: Callable[[dict[str, Any]], bool] | None = None, timeout: float | None = None) -> int:
    """Follow one executor's snapshots; returns an exit status.

    SIGINT and SIGTERM end it cleanly (exit 0) even when it was started with SIGINT
    ignored, as bash starts background jobs (``bt_ros watch &``).
    """
    from std_msgs.msg import String

    from bt_ros.control import Session, qualified, settle
    from bt_ros.ros.process import StopOnSignal
    from bt_ros.ros.qos import latched_profile

    screen: Screen | None = None
    with StopOnSignal() as stop, Session("bt_ros_watch") as session:
        try:
            if target is None:
                found = settle(session.executors, session.spin, discovery_timeout, stopped=lambda: stop.requested)
                if stop.requested:
                    return 0
                if not found:
                    print(f"no bt_executor found within {discovery_timeout:g} s (looked for */tree topics); "
                          "is one running on this ROS_DOMAIN_ID?", file=sys.stderr)
                    return 1
                if len(found) > 1:
                    print("several executors are running; name one:\n" + "\n".join(f"  bt_ros watch {f}" for f in found))
                    return 2
                target = found[0]
            target = qualified(target)
            topic = target.rstrip("/") + "/tree"
            latest: list[dict[str, Any]] = []

            def on_msg(msg: String) -> None:
                try:
                    latest.append(json.loads(msg.data))
                except ValueError:
                    pass

            session.node.create_subscription(String, topic, on_msg, latched_profile())
            screen = Screen(out, live)
            started = time.monotonic()
            end = None if timeout is None else started + timeout
            said: list[str] | None = None
            shown = False
            while not stop.requested and (end is None or time.monotonic() < end):
                session.spin(0.1)
                if latest:
                    doc = latest[-1]
                    latest.clear()
                    screen.show(doc)
                    shown = True
                    if once or (until is not None and until(doc)):
                        return 0
                elif not shown and time.monotonic() - started >= WAITING_NOTE_AFTER:
                    seen = session.executors()
                    note = [f"waiting for {topic}" + ("" if target in seen else " (no such executor seen yet)")]
                    if target not in seen and seen:
                        note.append(f"executors seen: {', '.join(seen)}")
                    if note != said:
                        said = note
                        screen.note(note)
            if stop.requested:
                return 0
            return 0 if end is None else 3
        except KeyboardInterrupt:
            return 0
        finally:
            if screen is not None:
                screen.close()

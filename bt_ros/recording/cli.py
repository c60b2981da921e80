"""``bt_ros log``, ``bt_ros replay`` and ``bt_ros watch --replay``: recordings read by people.

Times on the command line are seconds from the start of the recording (``--at 12.5``)
unless ``--absolute`` says they are ROS time; output shows both.
"""
from __future__ import annotations

import json
import os
import select
import statistics
import sys
import time
from collections import Counter
from typing import Any, TextIO

from bt_ros.recording.reader import Recording, RecordingError, Transition

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2
#: Distinct reasons listed per failing leaf, and finished runs listed per load, in ``bt_ros log``.
MAX_REASONS = 5
MAX_RUNS = 20


def _open(path: str, command: str) -> Recording | None:
    try:
        return Recording.open(path)
    except RecordingError as exc:
        print(f"bt_ros {command}: {exc}", file=sys.stderr)
        return None


def _when(t: float, t0: float) -> str:
    return f"+{t - t0:.3f} s"


# -- bt_ros log ---------------------------------------------------------------------
class Summary:
    """What ``bt_ros log`` prints, gathered in one pass over the transitions."""

    def __init__(self, leaves: set[str], root: str) -> None:
        self.leaves = leaves
        self.root = root
        self.failures: Counter[str] = Counter()
        self.reasons: dict[str, Counter[str]] = {}
        self.started: dict[str, float] = {}
        self.durations: dict[str, list[float]] = {}
        self.outcomes: dict[str, Counter[str]] = {}
        self.results: list[tuple[float, str]] = []
        self._last_cause: tuple[float, str, str] | None = None

    def add(self, tr: Transition) -> None:
        if tr.new == "FAILURE" and tr.reason and tr.path != self.root:
            self._last_cause = (tr.t, tr.path, tr.reason)
        if tr.path in self.leaves:
            if tr.new == "FAILURE":
                self.failures[tr.path] += 1
                self.reasons.setdefault(tr.path, Counter())[tr.reason or "(no reason given)"] += 1
            if tr.new == "RUNNING" and tr.old != "RUNNING":
                self.started[tr.path] = tr.t
            elif tr.old == "RUNNING" and tr.path in self.started:
                took = tr.t - self.started.pop(tr.path)
                if tr.new != "IDLE":  # a halted run did not finish: counted, not timed
                    self.durations.setdefault(tr.path, []).append(took)
                self.outcomes.setdefault(tr.path, Counter())["halted" if tr.new == "IDLE" else tr.new] += 1
        if tr.path == self.root and tr.new in ("SUCCESS", "FAILURE"):
            text = tr.new
            if tr.new == "FAILURE":
                cause = self._last_cause
                if cause is not None and cause[0] == tr.t:
                    text += f" at {cause[1]}: {cause[2]}"
            self.results.append((tr.t, text))


#: Leaf kinds that answer a question: their FAILURE is an answer, listed apart.
CONDITIONS = frozenset({"check", "condition"})


def _leaves(structure: dict[str, Any], out: set[str], conditions: set[str]) -> set[str]:
    stack = [structure]
    while stack:
        item = stack.pop()
        if item.get("children"):
            stack.extend(item["children"])
        elif item.get("path"):
            out.add(item["path"])
            if item.get("kind") in CONDITIONS:
                conditions.add(item["path"])
    return out


def cmd_log(path: str, out: TextIO | None = None) -> int:
    out = sys.stdout if out is None else out
    rec = _open(path, "log")
    if rec is None:
        return EXIT_FAILURE
    with rec:
        t0, t1 = rec.span()
        runs = rec.runs()
        w = out.write
        w(f"recording {path}: {rec.meta.get('node', '?')}, {t1 - t0:.1f} s of ROS time "
          f"({t0:.3f} .. {t1:.3f}), {len(runs)} tree load(s)\n")
        leaves: set[str] = set()
        conditions: set[str] = set()
        roots = set()
        for load in runs:
            _leaves(load.structure, leaves, conditions)
            roots.add(load.structure.get("path", ""))
        summary = Summary(leaves, next(iter(roots)) if len(roots) == 1 else "")
        results_by_load: list[list[tuple[float, str]]] = []
        for i, load in enumerate(runs):
            summary.root = load.structure.get("path", "")
            end = runs[i + 1].t if i + 1 < len(runs) else None
            before = len(summary.results)
            for tr in rec.iter_transitions(load.t, end if end is None else end - 1e-9):
                summary.add(tr)
            results_by_load.append(summary.results[before:])

        w("\nruns:\n")
        for load, results in zip(runs, results_by_load):
            w(f"  {_when(load.t, t0)}  loaded {load.tree_file}\n")
            if len(results) > MAX_RUNS:
                counts = Counter(text.split(" ", 1)[0] for _t, text in results)
                w(f"    {len(results)} runs finished: " + ", ".join(f"{n} {what}" for what, n in sorted(counts.items()))
                  + f"; the first and last {MAX_RUNS // 2}:\n")
                results = results[:MAX_RUNS // 2] + [(float("nan"), "...")] + results[-(MAX_RUNS // 2):]
            for t, text in results:
                w(f"    {_when(t, t0)}  {text}\n" if t == t else "    ...\n")
            if not results:
                w("    (did not finish)\n")

        for title, which in (("failed leaves", lambda p: p not in conditions),
                             ("conditions that answered FAILURE", lambda p: p in conditions)):
            failed = [(leaf, n) for leaf, n in summary.failures.most_common() if which(leaf)]
            w(f"\n{title}:\n")
            if not failed:
                w("  none\n")
            for leaf, count in failed:
                w(f"  {leaf}: {count} time{'s' if count != 1 else ''}\n")
                reasons = summary.reasons.get(leaf, Counter())
                for reason, n in reasons.most_common(MAX_REASONS):
                    w(f"    {n} x {reason}\n")
                if len(reasons) > MAX_REASONS:
                    w(f"    ... and {len(reasons) - MAX_REASONS} other reason(s)\n")

        w("\naction durations (leaves that ran over more than one tick; s: min / median / max):\n")
        if not summary.outcomes:
            w("  none\n")
        for leaf in sorted(summary.outcomes):
            times = summary.durations.get(leaf) or []
            outcomes = ", ".join(f"{n} {what}" for what, n in sorted(summary.outcomes[leaf].items()))
            timing = (f"{min(times):.3f} / {statistics.median(times):.3f} / {max(times):.3f}" if times
                      else "never finished")
            w(f"  {leaf}: {timing}  ({outcomes})\n")
        for leaf, since in sorted(summary.started.items()):
            w(f"  {leaf}: still running at the end (since {_when(since, t0)})\n")

        w("\nstate transitions:\n")
        states = rec.notes("state")
        if not states:
            w("  none\n")
        for t, machine, fired in states:
            w(f"  {_when(t, t0)}  {machine}: {fired.get('from')} -> {fired.get('to')} ({fired.get('trigger')})\n")
        dropped = rec.notes("dropped")
        if dropped:
            lost = sum(int(v or 0) for _t, _k, v in dropped)
            w(f"\nwarning: {lost} step(s) were dropped while recording (the writer fell behind); "
              "the transitions of those ticks are missing\n")
    return EXIT_OK


# -- bt_ros replay --------------------------------------------------------------------
def _moment(rec: Recording, at: float, absolute: bool) -> float:
    return at if absolute else rec.span()[0] + at


def cmd_replay(path: str, at: float, absolute: bool = False, as_json: bool = False, out: TextIO | None = None) -> int:
    from bt_ros.watch import render_snapshot

    out = sys.stdout if out is None else out

    rec = _open(path, "replay")
    if rec is None:
        return EXIT_FAILURE
    with rec:
        t0, t1 = rec.span()
        t = _moment(rec, at, absolute)
        doc = rec.state_at(t)
        if as_json:
            out.write(json.dumps(doc, ensure_ascii=False) + "\n")
            return EXIT_OK
        note = "" if t0 <= t <= t1 else f" (outside the recording: {t0:.3f} .. {t1:.3f})"
        out.write(f"replay of {path} at {_when(t, t0)} (ROS time {t:.3f}){note}\n")
        out.write(render_snapshot(doc, colour=False) + "\n")
    return EXIT_OK


# -- bt_ros watch --replay ------------------------------------------------------------
KEYS = "[space] play/pause  [n/p] next/previous transition  [f/b] next/previous FAILURE  [+/-] speed  [q] quit"
_STRIP = {"RUNNING": "\x1b[33m", "SUCCESS": "\x1b[32m", "FAILURE": "\x1b[31m", "IDLE": "\x1b[90m"}


class Player:
    """A time cursor over a recording: play at a speed, or jump to transitions."""

    def __init__(self, rec: Recording, start: float, speed: float) -> None:
        self.rec = rec
        self.t0, self.t1 = rec.span()
        self.t = start
        self.speed = speed
        self.playing = True
        self.note = ""

    def advance(self, seconds: float) -> None:
        if self.playing:
            self.t = min(self.t1, self.t + seconds * self.speed)
            if self.t >= self.t1:
                self.playing = False

    def key(self, key: str) -> bool:
        """Act on one key; False to quit."""
        if key in ("q", "\x03", "\x1b"):
            return False
        if key == " ":
            self.playing = not self.playing
            if self.playing and self.t >= self.t1:
                self.t = self.t0
        elif key in "nfpb" and key:
            status = "FAILURE" if key in "fb" else None
            forward = key in "nf"
            found = self.rec.next_transition(self.t, status) if forward else self.rec.prev_transition(self.t, status)
            self.playing = False
            if found is None:
                self.note = f"no {'next' if forward else 'previous'} {status or 'transition'}"
            else:
                self.t = found.t
                self.note = f"{found.path}: {found.old} -> {found.new}" + (f" ({found.reason})" if found.reason else "")
        elif key in "+=":
            self.speed = min(1000.0, self.speed * 2)
        elif key in "-_":
            self.speed = max(1 / 64, self.speed / 2)
        return True

    def footer(self, width: int, colour: bool) -> list[str]:
        strip = self.rec.root_strip(max(10, width - 2))
        span = max(self.t1 - self.t0, 1e-9)
        cursor = min(len(strip) - 1, int((self.t - self.t0) / span * len(strip)))
        cells = []
        for i, (_t, status) in enumerate(strip):
            mark = "|" if i == cursor else "█" if colour else status[0]
            cells.append(f"{_STRIP.get(status, '')}{mark}\x1b[0m" if colour else mark)
        state = "playing" if self.playing else "paused"
        lines = ["".join(cells),
                 f"replay {self.rec.path}  {_when(self.t, self.t0)} of {self.t1 - self.t0:.1f} s  "
                 f"(ROS time {self.t:.3f})  {state}  x{self.speed:g}"]
        if self.note:
            lines.append(self.note)
        lines.append(KEYS)
        return lines


def watch_replay(path: str, speed: float = 1.0, start: float | None = None, absolute: bool = False,
                 out: TextIO | None = None, live: bool | None = None, keys: TextIO | None = None) -> int:
    """Step through a recording in the terminal (keys, see KEYS); without a terminal,
    print every changed state while playing at ``speed`` to the end."""
    from bt_ros.watch import Screen

    out = sys.stdout if out is None else out
    rec = _open(path, "watch")
    if rec is None:
        return EXIT_FAILURE
    keys = sys.stdin if keys is None else keys
    interactive = (out.isatty() if live is None else live) and keys.isatty()
    t0, _t1 = rec.span()
    player = Player(rec, t0 if start is None else _moment(rec, start, absolute), speed)
    screen = Screen(out, interactive)
    restore = _cbreak(keys) if interactive else None
    last: Any = None
    try:
        previous = time.monotonic()
        while True:
            doc = rec.state_at(player.t)
            shown = {k: v for k, v in doc.items() if k != "replay"}
            if interactive:
                import shutil

                screen.show(doc, player.footer(shutil.get_terminal_size((120, 40)).columns, True))
            elif shown != last:
                screen.show(doc, [f"replay {path} at {_when(player.t, t0)} (ROS time {player.t:.3f})"])
            last = shown
            if not interactive and not player.playing:
                return EXIT_OK
            key = _read_key(keys, 0.1) if interactive else ""
            if not interactive:
                time.sleep(0.02)
            if key and not player.key(key):
                return EXIT_OK
            now = time.monotonic()
            player.advance(now - previous)
            previous = now
    except KeyboardInterrupt:
        return EXIT_OK
    finally:
        if restore is not None:
            restore()
        screen.close()
        rec.close()


def _cbreak(stream: TextIO) -> Any:
    """Keys without Enter; returns the function that restores the terminal."""
    import termios
    import tty

    fd = stream.fileno()
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    return lambda: termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def _read_key(stream: TextIO, timeout: float) -> str:
    ready, _, _ = select.select([stream], [], [], timeout)
    if not ready:
        return ""
    return os.read(stream.fileno(), 1).decode("utf-8", "replace")

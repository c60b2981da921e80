"""A tree's state rebuilt from its recorded structure and events, without the tree.

The writer keeps one (to write keyframes) and the reader builds one per seek. It
answers what the executor's ``~/tree`` would have said: the same document shape, so
``bt_ros.display``, ``bt_ros watch`` and the web page draw a replay unchanged.

Which children count as part of their parent's current activation (shown IDLE
otherwise, as ``Tree.statuses()`` does) is decided from the order of events, not from
the nodes' private counters: a child belongs to its parent's current (or last) run
when it was called after the parent last finished (before that run's end, for a
finished parent). A state machine shows only its current state's body, and only the
``when`` conditions it checked in its last tick. This agrees with ``Tree.statuses()``
for every built-in kind except ``sequence_with_memory`` resuming after a failure
(children it skipped show IDLE here, their old result there).
"""
from __future__ import annotations

from typing import Any, Callable

from bt_ros.recording.format import FAILURE, HALT, IDLE, RESYNC, RUNNING, STATUS_NAMES, SUCCESS


class Mirror:
    """Statuses, reasons, state-machine states and blackboard of one loaded tree."""

    def __init__(self, structure: dict[str, Any], blackboard: dict[str, Any]) -> None:
        self.structure = structure
        self.items: list[dict[str, Any]] = []
        self.parent: list[int] = []
        self.kids: list[list[int]] = []
        stack: list[tuple[dict[str, Any], int]] = [(structure, -1)]
        while stack:  # preorder, children in order: the index of Tree.nodes
            item, parent = stack.pop()
            i = len(self.items)
            self.items.append(item)
            self.parent.append(parent)
            self.kids.append([])
            if parent >= 0:
                self.kids[parent].append(i)
            for child in reversed(item.get("children") or ()):
                stack.append((child, i))
        self.index = {item.get("path", ""): i for i, item in enumerate(self.items)}
        #: Body child index -> state name, per state machine.
        self.bodies: dict[int, dict[int, str]] = {}
        for i, item in enumerate(self.items):
            if item.get("kind") == "state_machine":
                prefix = item.get("path", "") + "["
                self.bodies[i] = {c: self.items[c]["path"][len(prefix):-1] for c in self.kids[i]
                                  if self.items[c].get("path", "").startswith(prefix)
                                  and self.items[c]["path"].endswith("]")}
        n = len(self.items)
        self.status = [_code(item.get("status")) for item in self.items]
        self.wpos = [0] * n  # position of the node's last event
        self.wtick = [-1] * n  # tick of the node's last event
        self.fin0 = [0] * n  # positions of its last two finishing events (not RUNNING)
        self.fin1 = [0] * n
        self.reason: dict[int, str] = {i: item["reason"] for i, item in enumerate(self.items) if item.get("reason")}
        self.extra: dict[int, dict[str, Any]] = {i: item["extra"] for i, item in enumerate(self.items) if item.get("extra")}
        self.details: dict[int, str] = {}
        self.blackboard: dict[str, Any] = dict(blackboard)
        self.pos = 0
        self.tick = 0
        self.last_result = ""

    # -- changes ------------------------------------------------------------------
    def apply(self, tick: int, kind: int, codes: Any, reasons: list[str] | None,
              seen: Callable[[int, int, int, str | None], None] | None = None) -> None:
        """Apply one step; ``seen(index, old, new, reason)`` hears each transition
        (every call except one that left a RUNNING node RUNNING)."""
        status, wpos, wtick, fin0, fin1 = self.status, self.wpos, self.wtick, self.fin0, self.fin1
        n = len(status)
        self.tick = tick
        if kind == RESYNC:  # every node's status after steps were lost: status | 4 if shown
            # Positions as a tick would leave them: children before parents, and a child
            # its parent's run does not include before that run's start.
            start = self.pos + 1
            pos = start
            for i in range(min(n, len(codes)) - 1, -1, -1):
                code = codes[i]
                status[i] = code & 3
                if code & 4:
                    pos += 1
                    wpos[i], wtick[i] = pos, tick
                else:
                    wpos[i], wtick[i] = start, -1
                fin0[i] = start
                fin1[i] = start if code & 3 == RUNNING else wpos[i]
            self.pos = pos
            failures = iter(reasons or ())  # the reasons of the FAILURE nodes, in tree order
            for i in range(min(n, len(codes))):
                if status[i] == FAILURE:
                    reason = next(failures, None)
                    if reason:
                        self.reason[i] = reason
                    else:
                        self.reason.pop(i, None)
            self._note_result()
            return
        failures = iter(reasons or ())
        pos = self.pos
        if codes and max(codes) >> 2 >= n:  # not this tree's (a damaged file): keep what fits
            codes = [code for code in codes if code >> 2 < n]
        if seen is None:  # the writer's and a seek's loop: no transitions to report
            for code in codes:
                i = code >> 2
                new = code & 3
                pos += 1
                status[i] = new
                wpos[i] = pos
                wtick[i] = tick
                if new != RUNNING:
                    fin0[i] = fin1[i]
                    fin1[i] = pos
                    if new == FAILURE:
                        reason = next(failures, None)
                        if reason:
                            self.reason[i] = reason
                        else:
                            self.reason.pop(i, None)
        else:
            for code in codes:
                i = code >> 2
                new = code & 3
                pos += 1
                old = status[i]
                status[i] = new
                wpos[i] = pos
                wtick[i] = tick
                reason = None
                if new != RUNNING:
                    fin0[i] = fin1[i]
                    fin1[i] = pos
                    if new == FAILURE:
                        reason = next(failures, None)
                        if reason:
                            self.reason[i] = reason
                        else:
                            self.reason.pop(i, None)
                if not (new == RUNNING and old == RUNNING):
                    seen(i, old, new, reason)
        self.pos = pos
        # The root is called last in its tick: its result is worth working out only then.
        if codes and codes[-1] >> 2 == 0 and (kind != HALT or status[0] != IDLE):
            self._note_result()

    def _note_result(self) -> None:
        root = self.status[0] if self.status else IDLE
        if root == SUCCESS:
            self.last_result = "SUCCESS"
        elif root == FAILURE:
            cause = self.failure(self.display())
            self.last_result = f"FAILURE at {cause[0]}: {cause[1]}" if cause else "FAILURE"

    def note(self, kind: str, key: str, value: Any) -> None:
        """Apply one note (see format.py): blackboard, extra, details."""
        if kind == "blackboard":
            if value is None:
                self.blackboard.pop(key, None)
            else:
                self.blackboard[key] = value
        elif kind == "extra":
            i = self.index.get(key)
            if i is not None:
                if value:
                    self.extra[i] = value
                else:
                    self.extra.pop(i, None)
        elif kind == "details":
            i = self.index.get(key)
            if i is not None:
                self.details[i] = value

    # -- views --------------------------------------------------------------------
    def _active(self, p: int, c: int) -> bool:
        """Whether child ``c`` belongs to parent ``p``'s current (or last) run."""
        if self.status[p] == RUNNING:
            ok = self.wpos[c] > self.fin1[p]
        else:
            ok = self.fin0[p] < self.wpos[c] < self.fin1[p]
        bodies = self.bodies.get(p)
        if ok and bodies is not None:
            state = bodies.get(c)
            if state is None:  # a `when` condition: checked in the machine's last tick
                ok = self.wtick[c] == self.wtick[p]
            else:
                ok = state == (self.extra.get(p) or {}).get("state")
        return ok

    def display(self) -> list[int]:
        """Every node's status as ``Tree.statuses()`` shows it, by index."""
        out = [IDLE] * len(self.status)
        if not out:
            return out
        stack = [(0, True)]
        while stack:
            i, active = stack.pop()
            s = self.status[i] if active else IDLE
            out[i] = s
            for c in self.kids[i]:
                stack.append((c, s != IDLE and self._active(i, c)))
        return out

    def failure(self, shown: list[int]) -> tuple[str, str] | None:
        """(path, reason) of the node that made the run fail, as ``Tree.failure()``."""
        i = 0
        if not shown or shown[0] != FAILURE:
            return None
        while True:
            if self.reason.get(i):
                return self.items[i]["path"], self.reason[i]
            failed = [c for c in self.kids[i] if shown[c] == FAILURE]
            if not failed:
                return self.items[i]["path"], "failed"
            i = failed[-1]

    def running(self, shown: list[int]) -> list[str]:
        """Paths of the deepest RUNNING nodes, in tree order."""
        out: list[str] = []
        stack = [0] if shown and shown[0] == RUNNING else []
        while stack:
            i = stack.pop()
            running = [c for c in self.kids[i] if shown[c] == RUNNING]
            if running:
                stack.extend(reversed(running))
            else:
                out.append(self.items[i]["path"])
        return out

    def root_doc(self, shown: list[int] | None = None) -> dict[str, Any]:
        """The ``root`` of ``Tree.snapshot()``: structure with statuses, reasons, extras."""
        shown = self.display() if shown is None else shown

        def describe(i: int) -> dict[str, Any]:
            item = self.items[i]
            s = shown[i]
            out: dict[str, Any] = {"name": item.get("name"), "path": item.get("path"), "kind": item.get("kind"),
                                   "status": STATUS_NAMES[s]}
            details = self.details.get(i, item.get("details"))
            if details:
                out["details"] = details
            if s == FAILURE and self.reason.get(i):
                out["reason"] = self.reason[i]
            if self.extra.get(i):
                out["extra"] = self.extra[i]
            for key in ("transitions", "final"):
                if key in item:
                    out[key] = item[key]
            if self.kids[i]:
                out["children"] = [describe(c) for c in self.kids[i]]
            return out

        return describe(0) if self.items else {}

    def doc(self) -> dict[str, Any]:
        """The ``Tree.snapshot()`` part of a ``~/tree`` document, plus ``running``."""
        shown = self.display()
        return {"tick": self.tick, "status": STATUS_NAMES[shown[0]] if shown else "IDLE",
                "root": self.root_doc(shown), "blackboard": dict(self.blackboard),
                "running": self.running(shown), "last_result": self.last_result}

    # -- keyframes ----------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {"status": self.status, "wpos": self.wpos, "wtick": self.wtick, "fin0": self.fin0, "fin1": self.fin1,
                "reason": {str(k): v for k, v in self.reason.items()},
                "extra": {str(k): v for k, v in self.extra.items()},
                "details": {str(k): v for k, v in self.details.items()},
                "blackboard": self.blackboard, "pos": self.pos, "tick": self.tick, "last_result": self.last_result}

    def restore(self, state: dict[str, Any]) -> None:
        n = len(self.status)
        for key in ("status", "wpos", "wtick", "fin0", "fin1"):
            values = list(state[key])[:n]
            setattr(self, key, values + getattr(self, key)[len(values):])
        self.reason = {int(k): v for k, v in state["reason"].items()}
        self.extra = {int(k): v for k, v in state["extra"].items()}
        self.details = {int(k): v for k, v in state["details"].items()}
        self.blackboard = dict(state["blackboard"])
        self.pos, self.tick, self.last_result = int(state["pos"]), int(state["tick"]), str(state["last_result"])


def _code(name: Any) -> int:
    return STATUS_NAMES.index(name) if name in STATUS_NAMES else IDLE

"""The ROS side of ``bt_ros web``: one rclpy node, in its own context and thread, that
follows every executor's ``~/tree`` and ``/diagnostics`` and hands what changed to the
page's event streams (:class:`bt_ros.web.hub.Hub`).

Executors are found as ``bt_ros watch`` and ``bt_ros list`` find them (a publisher on a
``*/tree`` String topic); the graph is looked at every DISCOVERY_PERIOD seconds, so an
executor that appears is listed within about a second of DDS discovering it, and one
whose topic vanishes (it stopped, or DDS's lease ran out after a crash) is marked gone.
An executor whose /diagnostics went quiet for SILENT_AFTER seconds is marked silent.
Nothing here calls a service or blocks: the view is read-only.
"""
from __future__ import annotations

import json
import threading
import time
from typing import Any

from bt_ros.control import Session, qualified
from bt_ros.web.hub import Hub

#: Seconds between two looks at the ROS graph for executors that appeared or vanished.
DISCOVERY_PERIOD = 0.5
#: Seconds without a /diagnostics report (executors send one at least every status_period, 1 s by default).
SILENT_AFTER = 3.5
#: Executors followed at most (each costs one subscription); more are listed as not followed.
MAX_EXECUTORS = 64
#: A ~/tree snapshot larger than this is not passed on (the page says so).
MAX_SNAPSHOT_BYTES = 16 * 1024 * 1024
#: /diagnostics values kept per executor (the per-node statuses of a big tree are many).
STAT_KEYS = ("state", "root", "running", "last_result", "runs", "ticks", "early_ticks", "tick_rate_hz",
             "achieved_rate_hz", "tick_ms_last", "tick_ms_worst", "overruns", "refused", "error", "loading",
             "waiting", "clock", "tree_file", "loaded_at")


class Followed:
    """What the page knows of one executor."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.doc: dict[str, Any] | None = None
        self.doc_text = ""  # the snapshot as received (JSON), passed on as it is
        self.received_at = 0.0  # wall time of the last snapshot
        self.diag: dict[str, Any] = {}
        self.diag_at = 0.0  # monotonic time of the last /diagnostics report
        self.present = True
        self.gone_at: float | None = None  # wall time the topic vanished
        self.subscription: Any = None

    def summary(self, now: float) -> dict[str, Any]:
        doc = self.doc or {}
        silent = self.present and self.diag_at > 0 and now - self.diag_at > SILENT_AFTER
        return {
            "name": self.name,
            "status": doc.get("status") or self.diag.get("root") or "?",
            "state": doc.get("state") or self.diag.get("state") or "",
            "tree_file": doc.get("tree_file") or "",
            "present": self.present,
            "silent": silent,
            "gone_at": self.gone_at,
            "level": self.diag.get("level"),
            "message": self.diag.get("message", ""),
        }


class WebFeed:
    """Follows the executors named (or every one found) and publishes to ``hub``.

    ``start()`` spins the node in a daemon thread; ``close()`` stops it within a second.
    """

    def __init__(self, hub: Hub, targets: list[str] | None = None) -> None:
        self.hub = hub
        self.targets = [qualified(t) for t in targets] if targets else None
        self.session = Session("bt_ros_web")  # its own context, node and executor, as bt_ros's verbs use
        self.context, self.node, self.executor = self.session.context, self.session.node, self.session.executor
        self.lock = threading.Lock()
        self.followed: dict[str, Followed] = {}
        for name in self.targets or []:
            self.followed[name] = Followed(name)
            self.followed[name].present = False
        self._stop = threading.Event()
        self._silent: tuple[bool, ...] = ()  # which executors were silent at the last look (fleet changes)
        self._thread = threading.Thread(target=self._spin, name="bt_ros_web_feed", daemon=True)
        from diagnostic_msgs.msg import DiagnosticArray

        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.node.create_timer(DISCOVERY_PERIOD, self._discover)
        hub.snapshot_source = self.initial_events

    # -- thread -----------------------------------------------------------------------
    def start(self) -> WebFeed:
        self._thread.start()
        return self

    def _spin(self) -> None:
        self._discover()
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - the context was shut down under us
                if self._stop.is_set():
                    break
                raise

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.session.close(timeout=1.0)

    # -- what the page is sent --------------------------------------------------------
    def fleet(self) -> list[dict[str, Any]]:
        now = time.monotonic()
        with self.lock:
            return [f.summary(now) for f in sorted(self.followed.values(), key=lambda f: f.name)]

    def initial_events(self, executor: str | None) -> list[tuple[str, str, str]]:
        """What a page that just connected needs: the fleet, and the chosen executor's last snapshot."""
        events = [("fleet", "", json.dumps(self.fleet()))]
        with self.lock:
            f = self.followed.get(executor or "")
            if f is not None and f.doc_text:
                events.append(("tree", f.name, self._tree_event(f)))
            if f is not None and f.diag:
                events.append(("diag", f.name, json.dumps({"name": f.name, "values": f.diag})))
        return events

    @staticmethod
    def _tree_event(f: Followed) -> str:
        # The snapshot is passed on as received; only the envelope is built here.
        return f'{{"name": {json.dumps(f.name)}, "received_at": {f.received_at!r}, "doc": {f.doc_text}}}'

    def _fleet_changed(self) -> None:
        self.hub.publish("fleet", "", json.dumps(self.fleet()))

    # -- callbacks (the feed's thread) ---------------------------------------------------
    def _discover(self) -> None:
        from bt_ros.control import find_executors

        try:
            found = set(find_executors(self.node))
        except Exception:  # noqa: BLE001 - the graph query failed during shutdown
            return
        changed = False
        with self.lock:
            for name in sorted(found):
                if self.targets is not None and name not in self.targets:
                    continue
                f = self.followed.get(name)
                if f is None:
                    if len(self.followed) >= MAX_EXECUTORS:
                        continue
                    f = self.followed[name] = Followed(name)
                    f.present = False
                if not f.present or f.subscription is None:
                    f.present, f.gone_at = True, None
                    if f.subscription is None:
                        f.subscription = self._subscribe(name)
                    changed = True
            for f in self.followed.values():
                if f.present and f.name not in found:
                    f.present, f.gone_at = False, time.time()
                    changed = True
            now = time.monotonic()
            silent = tuple(f.summary(now)["silent"] for f in self.followed.values())
            if silent != self._silent:
                self._silent = silent
                changed = True
        if changed:
            self._fleet_changed()

    def _subscribe(self, name: str) -> Any:
        from std_msgs.msg import String

        from bt_ros.ros.qos import latched_profile

        def on_tree(msg: String) -> None:
            self._on_tree(name, msg.data)

        return self.node.create_subscription(String, name.rstrip("/") + "/tree", on_tree, latched_profile(depth=10))

    def _on_tree(self, name: str, text: str) -> None:
        if len(text) > MAX_SNAPSHOT_BYTES:
            doc: Any = {"node": name, "error": f"snapshot of {len(text)} bytes is larger than the view takes"}
            text = json.dumps(doc)
        else:
            try:
                doc = json.loads(text)
            except ValueError:
                return
            if not isinstance(doc, dict):
                return
        with self.lock:
            f = self.followed.get(name)
            if f is None:
                return
            before = (f.doc or {}).get("status"), (f.doc or {}).get("state"), (f.doc or {}).get("tree_file")
            f.doc, f.doc_text, f.received_at = doc, text, time.time()
            after = doc.get("status"), doc.get("state"), doc.get("tree_file")
            event = self._tree_event(f)
        self.hub.publish("tree", name, event)
        if before != after:
            self._fleet_changed()

    def _on_diagnostics(self, msg: Any) -> None:
        from bt_ros.control import level_name

        changed = False
        for status in msg.status:
            with self.lock:
                f = self.followed.get(status.name)
                if f is None:
                    continue
                values = {kv.key: kv.value for kv in status.values if kv.key in STAT_KEYS}
                values["level"] = level_name(status.level)
                values["message"] = status.message
                old_level = f.diag.get("level"), f.diag.get("message")
                was_silent = f.summary(time.monotonic())["silent"]
                f.diag, f.diag_at = values, time.monotonic()
                changed |= old_level != (values["level"], values["message"]) or was_silent
                event = json.dumps({"name": f.name, "values": values})
            self.hub.publish("diag", status.name, event)
        if changed:
            self._fleet_changed()

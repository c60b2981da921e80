"""``bt_ros list|status|start|stop|reload|load``: control running executors with rclpy alone.

The pip install has no ``ros2`` command (ros2cli is not on PyPI), so these verbs do what
``ros2 param set``, ``ros2 service call`` and ``ros2 topic echo /diagnostics`` would, for
the executor's own interface. Executors are found by their ``~/tree`` topics, as
``bt_ros watch`` finds them (the discovery here is shared with it). Every wait is
bounded; failures are one line on stderr with exit status 1 (the executor said no) or 2
(usage, nothing found, no answer in time).
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import Any

#: Seconds discovery without a named NODE looks for executors before it picks one...
MIN_DISCOVERY = 3.5  # Fast DDS re-announces participants every ~3 s after its first burst
#: ...and until the list of executors has not changed for this long (both capped by the timeout).
STABLE_DISCOVERY = 3.0
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
#: /diagnostics values that describe the executor (shown even when they read like a node status).
EXECUTOR_KEYS = ("tree_file", "state", "root", "running", "last_result", "runs", "ticks", "early_ticks",
                 "tick_rate_hz", "achieved_rate_hz", "tick_ms_last", "tick_ms_worst", "overruns",
                 "refused", "error", "loading", "waiting")
#: Values that change on every tick: ``status --follow`` prints a report only when something else changed.
COUNTERS = frozenset(("ticks", "early_ticks", "achieved_rate_hz", "tick_ms_last", "tick_ms_worst", "overruns", "runs"))
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
NODE_STATUSES = frozenset(("IDLE", "RUNNING", "SUCCESS", "FAILURE", "SKIPPED"))


class ControlError(Exception):
    """What went wrong, as one line for stderr, with the exit status to end with."""

    def __init__(self, message: str, code: int = EXIT_USAGE) -> None:
        super().__init__(message)
        self.code = code


def domain() -> str:
    """The ROS domain this process talks on (for messages that say where we looked)."""
    return os.environ.get("ROS_DOMAIN_ID") or "0"


def qualified(name: str) -> str:
    """``bt_executor`` and ``/bt_executor/`` both name ``/bt_executor``."""
    name = name.strip()
    return "/" + name.strip("/") if name.strip("/") else "/"


def find_executors(node: Any) -> list[str]:
    """Fully qualified names of nodes that publish a ``~/tree`` snapshot topic."""
    found = []
    for name, types in node.get_topic_names_and_types():
        if name.endswith("/tree") and "std_msgs/msg/String" in types:
            owner = name[: -len("/tree")] or "/"
            if any(True for _ in node.get_publishers_info_by_topic(name)):
                found.append(owner)
    return sorted(set(found))


def settle(look: Callable[[], list[str]], spin: Callable[[float], None], timeout: float,
           clock: Callable[[], float] = time.monotonic, stopped: Callable[[], bool] = lambda: False) -> list[str]:
    """The executors once discovery has settled, looking at most ``timeout`` seconds.

    Discovery trickles in (a new participant may learn of another only at its next
    announcement, every ~3 s): look for at least MIN_DISCOVERY s, then until the list
    has been stable for STABLE_DISCOVERY s, but never past ``timeout`` (nor once ``stopped()``).
    """
    started = clock()
    deadline = started + max(timeout, 0.0)
    found: list[str] = []
    stable_since = started
    while True:
        now_found = look()
        now = clock()
        if now_found != found:
            found, stable_since = now_found, now
        elif found and now - started >= MIN_DISCOVERY and now - stable_since >= STABLE_DISCOVERY:
            return found
        if now >= deadline or stopped():
            return found
        spin(min(0.1, deadline - now))


def missing(target: str, seen: list[str]) -> str:
    return f"no executor {target} on ROS domain {domain()} (seen: {', '.join(seen) or 'none'})"


def count_nodes(item: dict[str, Any] | None) -> int:
    """Nodes in a ``~/tree`` snapshot's ``root`` structure."""
    if not item:
        return 0
    return 1 + sum(count_nodes(child) for child in item.get("children") or [])


class Session:
    """One rclpy node in its own context, spun by the caller with deadlines."""

    def __init__(self, prefix: str = "bt_ros_control") -> None:
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"{prefix}_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        """Handle callbacks for up to ``seconds`` (one wait at most)."""
        self.executor.spin_once(timeout_sec=max(seconds, 0.0))

    def spin_until(self, predicate: Callable[[], Any], deadline: float) -> Any:
        """``predicate()``'s first true value, spinning until the monotonic ``deadline``; None if it never came."""
        while True:
            value = predicate()
            if value or time.monotonic() >= deadline:
                return value or None
            self.spin(min(0.05, deadline - time.monotonic()))

    def executors(self) -> list[str]:
        return find_executors(self.node)

    def discover(self, timeout: float) -> list[str]:
        return settle(self.executors, self.spin, timeout)

    def resolve(self, target: str | None, deadline: float) -> str:
        """The executor to talk to: ``target`` once it is seen, or the only one running."""
        if target is not None:
            name = qualified(target)
            if self.spin_until(lambda: name in self.executors(), deadline) is None:
                raise ControlError(missing(name, self.executors()))
            return name
        found = self.discover(deadline - time.monotonic())
        if not found:
            raise ControlError(f"no executor on ROS domain {domain()} (looked for */tree topics); "
                               "is a bt_executor running with this ROS_DOMAIN_ID?")
        if len(found) > 1:
            raise ControlError(f"{len(found)} executors on ROS domain {domain()}; name one: {', '.join(found)}")
        return found[0]

    def call(self, srv_type: Any, name: str, request: Any, deadline: float) -> Any:
        """Call service ``name`` and return its response, within ``deadline``."""
        client = self.node.create_client(srv_type, name)
        try:
            if self.spin_until(client.service_is_ready, deadline) is None:
                raise ControlError(f"no service {name} on ROS domain {domain()} within the timeout")
            future = client.call_async(request)
            if self.spin_until(future.done, deadline) is None:
                raise ControlError(f"{name} did not answer within the timeout")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def snapshots(self, executor: str) -> list[dict[str, Any]]:
        """Subscribe to ``executor``'s ``~/tree``; returns the list its snapshots are appended to, in order."""
        import json

        from std_msgs.msg import String

        from bt_ros.ros.qos import latched_profile

        docs: list[dict[str, Any]] = []

        def on_msg(msg: String) -> None:
            try:
                doc = json.loads(msg.data)
            except ValueError:
                return
            if isinstance(doc, dict):
                docs.append(doc)

        # Latched like the publisher, but deep enough that no snapshot between two spins is lost.
        self.node.create_subscription(String, executor.rstrip("/") + "/tree", on_msg, latched_profile(depth=100))
        return docs

    def diagnostics(self, executor: str | Callable[[], str | None]) -> list[Any]:
        """Subscribe to /diagnostics; returns the list the executor's DiagnosticStatus reports are appended to."""
        from diagnostic_msgs.msg import DiagnosticArray

        reports: list[Any] = []

        def on_msg(msg: DiagnosticArray) -> None:
            name = executor() if callable(executor) else executor
            reports.extend(s for s in msg.status if name is None or s.name == name)

        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_msg, 50)
        return reports

    def close(self, timeout: float = 2.0) -> None:
        self.executor.shutdown(timeout_sec=timeout)
        self.node.destroy_node()
        if self.context.ok():
            self._rclpy.shutdown(context=self.context)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# -- the verbs ------------------------------------------------------------------------
def list_executors(timeout: float = 10.0, out: Any = None) -> int:
    """Print every executor on the domain: name, root status, run state, tree file."""
    out = out or sys.stdout
    deadline = time.monotonic() + timeout
    with Session() as s:
        found = s.discover(timeout)
        if not found:
            print(f"no executor on ROS domain {domain()} (looked for */tree topics)", file=sys.stderr)
            return EXIT_FAILED
        docs = {name: s.snapshots(name) for name in found}
        s.spin_until(lambda: all(docs.values()), max(deadline, time.monotonic() + 1.0))
        width = max(len(name) for name in found)
        for name in found:
            doc = docs[name][-1] if docs[name] else None
            if doc is None:
                print(f"{name:<{width}}  ?        (no ~/tree snapshot yet)", file=out)
                continue
            status = doc.get("status") or "-"
            tree_file = doc.get("tree_file") or "(no tree loaded)"
            extra = "  refused a new tree" if doc.get("refused") else ""
            print(f"{name:<{width}}  {status:<8} {doc.get('state', '?'):<8} {tree_file}{extra}", file=out)
    return EXIT_OK


def level_name(level: Any) -> str:
    number = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
    return LEVELS.get(number, str(number))


def _node_status(key: str, value: str) -> bool:
    """A per-node value of the report (``path: RUNNING``), as opposed to the executor's own."""
    return key not in EXECUTOR_KEYS and (value in NODE_STATUSES or value.startswith("FAILURE: "))


def format_report(report: Any, every_value: bool = False) -> str:
    """A DiagnosticStatus as text: name, level and message, then the executor's values
    (every value with ``every_value``; else no empty ones and no per-node statuses)."""
    lines = [f"{report.name}  {level_name(report.level)}  {report.message}"]
    for kv in report.values:
        if every_value or (kv.value != "" and not _node_status(kv.key, kv.value)):
            lines.append(f"  {kv.key}: {kv.value}")
    return "\n".join(lines)


def _gist(report: Any) -> tuple[Any, ...]:
    """What ``--follow`` compares: everything but the per-tick counters."""
    return (level_name(report.level), report.message,
            tuple((kv.key, kv.value) for kv in report.values if kv.key not in COUNTERS))


def status(target: str | None, follow: bool = False, every_value: bool = False, timeout: float = 10.0,
           out: Any = None) -> int:
    """Print the executor's /diagnostics report once, or every changed report until a signal."""
    from bt_ros.ros.process import StopOnSignal

    out = out or sys.stdout
    deadline = time.monotonic() + timeout
    with StopOnSignal() as stop, Session() as s:
        chosen: list[str] = []
        reports = s.diagnostics(lambda: chosen[0] if chosen else None)
        chosen.append(s.resolve(target, deadline))
        name = chosen[0]
        # Reports that arrived before the name was known may be anyone's.
        if s.spin_until(lambda: any(r.name == name for r in reports), deadline) is None:
            raise ControlError(f"no /diagnostics report from {name} within {timeout:g} s")
        if not follow:
            print(format_report([r for r in reports if r.name == name][-1], every_value), file=out)
            return EXIT_OK
        last: tuple[Any, ...] | None = None
        while not stop.requested:
            mine = [r for r in reports if r.name == name]
            reports.clear()
            for report in mine:
                gist = _gist(report)
                if gist != last:
                    last = gist
                    print(time.strftime("%H:%M:%S ") + format_report(report, every_value) + "\n", file=out, flush=True)
            s.spin(0.1)
    return EXIT_OK


def trigger(verb: str, target: str | None, timeout: float = 10.0) -> int:
    """Call ``NODE/start`` or ``NODE/stop`` (std_srvs/Trigger) and print its answer."""
    from std_srvs.srv import Trigger

    deadline = time.monotonic() + timeout
    with Session() as s:
        name = s.resolve(target, deadline)
        response = s.call(Trigger, f"{name.rstrip('/')}/{verb}", Trigger.Request(), deadline)
    print(response.message, file=sys.stdout if response.success else sys.stderr)
    return EXIT_OK if response.success else EXIT_FAILED


def _outcome(docs: list[dict[str, Any]], start: int, path: str | None, node: str = "NODE") -> tuple[bool, str, str] | None:
    """(loaded?, what to print, path) once the snapshots after ``docs[start]`` show how the load ended.

    The executor publishes a snapshot with ``loading`` = the file as the load starts, then
    one with the tree installed (``tree_file`` = the file, nothing refused) or with
    ``refused`` = "tree_file 'FILE': ..." (and ``refused_file`` = FILE, where the executor
    reports it). A refusal left over from an earlier load of the same file, while the new
    tree waits for its tick boundary, reads the same: then a second such snapshot in a row
    must confirm it. Where the snapshot has ``loaded_at``, an install must change it.
    """
    stale: str | None = None
    stale_loaded_at: Any = None
    seen_loading = False
    candidate = False
    for doc in docs[start:]:
        loading = doc.get("loading") or ""
        if path is None and loading:
            path = loading
        if path is None:
            continue
        if loading == path:
            seen_loading, stale, candidate = True, doc.get("refused") or "", False
            stale_loaded_at = doc.get("loaded_at")
            continue
        if not seen_loading:
            continue
        refused = doc.get("refused") or ""
        if refused and (doc.get("refused_file") == path or refused.startswith(f"tree_file {path!r}:")):
            if refused != stale or candidate:
                return False, refused, path
            candidate = True
            continue
        candidate = False
        fresh = stale_loaded_at is None or doc.get("loaded_at") != stale_loaded_at  # a new install, if it says
        if doc.get("tree_file") == path and not refused and fresh:
            text = f"loaded {path} ({count_nodes(doc.get('root'))} nodes)"
            if doc.get("state") == "stopped":  # autostart off, or held after ~/stop: say how to run it
                by = f" {doc['stopped_by']}" if doc.get("stopped_by") else ""
                text += f"; stopped{by}: 'bt_ros start {node}' runs it"
            return True, text, path
    return None


def _await_load(s: Session, name: str, docs: list[dict[str, Any]], start: int, path: str | None, deadline: float,
                timeout: float) -> int:
    result = s.spin_until(lambda: _outcome(docs, start, path, name), deadline)
    if result is None:
        shown = path or "the tree file"
        raise ControlError(f"no outcome of loading {shown} within {timeout:g} s (still loading?)")
    loaded, text, _ = result
    print(text, file=sys.stdout if loaded else sys.stderr)
    return EXIT_OK if loaded else EXIT_FAILED


def _baseline(s: Session, name: str, deadline: float, timeout: float) -> list[dict[str, Any]]:
    docs = s.snapshots(name)
    if s.spin_until(lambda: docs, deadline) is None:
        raise ControlError(f"no ~/tree snapshot from {name} within {timeout:g} s")
    return docs


def reload(target: str | None, timeout: float = 10.0) -> int:
    """Call ``NODE/reload``, then wait for the reloaded tree to be installed or refused."""
    from std_srvs.srv import Trigger

    deadline = time.monotonic() + timeout
    with Session() as s:
        name = s.resolve(target, deadline)
        docs = _baseline(s, name, deadline, timeout)
        start = len(docs)
        response = s.call(Trigger, f"{name.rstrip('/')}/reload", Trigger.Request(), deadline)
        if not response.success:
            print(response.message, file=sys.stderr)
            return EXIT_FAILED
        print(response.message)
        return _await_load(s, name, docs, start, None, deadline, timeout)


def load(target: str | None, file: str, timeout: float = 10.0) -> int:
    """Set the executor's ``tree_file`` to ``file`` and wait until it is loaded or refused."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    path = file if file.startswith("package://") else os.path.abspath(file)
    deadline = time.monotonic() + timeout
    with Session() as s:
        name = s.resolve(target, deadline)
        docs = _baseline(s, name, deadline, timeout)
        start = len(docs)
        request = SetParameters.Request(parameters=[Parameter("tree_file", value=path).to_parameter_msg()])
        response = s.call(SetParameters, f"{name.rstrip('/')}/set_parameters", request, deadline)
        result = response.results[0] if response.results else None
        if result is None or not result.successful:
            print(result.reason if result is not None else f"{name} set no parameter", file=sys.stderr)
            return EXIT_FAILED
        return _await_load(s, name, docs, start, path, deadline, timeout)

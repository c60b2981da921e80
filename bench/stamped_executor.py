#!/usr/bin/env python
"""Split the reaction latency of bench_executor.py into its hops.

As a wrapper (``--executor``), it runs bt_executor with time stamps added
(``time.monotonic_ns()``, the clock the driver stamps with): on entry to the estop_ok
subscription callback, and on entry to and return from each goal cancel request the tree
sends (``cancel_goal_async``; the request leaves inside it). At exit it appends them as
one JSON line to ``$BT_ROS_STAMPS`` (default ``stamps.jsonl`` in the working directory).
``$BT_ROS_STAMPED_ROOT`` runs another checkout's bt_ros (default: this one), so one run
can interleave before and after (``--executor`` takes a comma list)::

    printf '#!/bin/sh\nBT_ROS_STAMPED_ROOT=/tmp/old exec python %s "$@"\n' "$PWD/bench/stamped_executor.py" > /tmp/old.sh
    chmod +x /tmp/old.sh
    python bench/bench_executor.py --only reaction --configs a \\
        --executor bench/stamped_executor.py,/tmp/old.sh --json r.jsonl
    python bench/stamped_executor.py --split r.jsonl stamps.jsonl

``--split`` pairs each repetition (driver's publish stamp t0, server's cancel stamp t1)
with the first cancel request in [t0, t1] and the first callback entry after t0, and
prints the percentiles of: publish -> the executor's callback (DDS hop and the
executor's wake-up), callback -> cancel request (the executor's own part: early tick and
halt), the cancel request's own call, and cancel request -> the server's cancel_callback
(DDS hop and the driver's dispatch), which the driver's own stamp (its wait set showed
the request) splits into the hop with the driver's wake-up and the driver's dispatch.
bench/reaction_peer.py (``bench_executor.py --peer``: bare rclpy, the floor) writes the same
stamps, so its rows split the same way.
"""
from __future__ import annotations

import atexit
import gc
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, os.environ.get("BT_ROS_STAMPED_ROOT") or str(Path(__file__).resolve().parent.parent))


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    k = (len(xs) - 1) * q / 100.0
    lo = int(k)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def split(results: str, stamps: str) -> None:
    runs = [json.loads(line) for line in Path(stamps).read_text(encoding="utf-8").splitlines() if line.strip()]
    rows = [r for r in (json.loads(line) for line in Path(results).read_text(encoding="utf-8").splitlines()
                        if line.strip()) if r.get("kind") == "reaction"]
    if len(runs) != len(rows):
        print(f"warning: {len(rows)} reaction rows but {len(runs)} stamp records (were all rows run through "
              "stamped_executor.py or reaction_peer.py, into an empty $BT_ROS_STAMPS?)", file=sys.stderr)
    for stamped, row in zip(runs, rows):  # both in the order the executors ran
        if ("peer" in stamped) != str(row.get("executable", "")).endswith("reaction_peer.py"):
            print("error: the stamp records do not pair with the reaction rows (a row without stamps?)",
                  file=sys.stderr)
            return
        hops: dict[str, list[float]] = {
            "publish -> executor's callback": [], "callback -> cancel request": [],
            "cancel request -> server's cancel_callback": [],
            "  of which: cancel_goal_async's own call (the request leaves inside it)": [],
            "  of which: cancel request -> driver's wait returns with it (DDS hop, driver's wake-up)": [],
            "  of which: driver's dispatch -> cancel_callback (rclpy ActionServer)": [],
            "  meanwhile: request sent -> the executor's callback returns (the rest of its tick)": [], "total": []}
        names = list(hops)
        ready = row.get("driver_ready_ns") or []
        for t0, t1 in row["stamps_ns"]:
            if t1 is None:
                continue
            cancel = next((c for c in stamped["cancels"] if t0 <= c <= t1), None)
            entry = next((s for s in stamped["subs"] if s >= t0), None)
            if cancel is None or entry is None or entry > cancel:
                continue
            for name, ms in zip(names[:3], ((entry - t0) / 1e6, (cancel - entry) / 1e6, (t1 - cancel) / 1e6)):
                hops[name].append(ms)
            hops["total"].append((t1 - t0) / 1e6)
            sent = next((s for s in stamped.get("sent", []) if cancel <= s), None)
            if sent is not None:
                hops[names[3]].append((sent - cancel) / 1e6)
                back = next((r for r in stamped.get("returns", []) if sent <= r), None)
                if back is not None:
                    hops[names[6]].append((back - sent) / 1e6)
            woke = next((w for w in ready if cancel <= w <= t1), None)
            if woke is not None:
                hops[names[4]].append((woke - cancel) / 1e6)
                hops[names[5]].append((t1 - woke) / 1e6)
        collected = [g for g in stamped.get("gcs", []) if g[1]]
        during = [(t0, t1) for t0, t1 in row["stamps_ns"] if t1 is not None
                  and any(g[0] < t1 and g[1] > t0 for g in collected)]
        print(f"{row['label']}, executor:={row.get('executor_type', '?')}, --server {row.get('server', '?')}, "
              f"{row.get('executable', '?')}: {len(hops['total'])} repetitions (ms); garbage collections in the "
              f"executor: {len(collected)}, during a repetition: {len(during)}"
              + (f" (those took {', '.join(f'{(t1 - t0) / 1e6:.2f}' for t0, t1 in during)} ms)" if during else ""))
        print("| hop | p50 | p90 | p99 | max |\n|---|---|---|---|---|")
        for name, xs in hops.items():
            if xs:
                print(f"| {name} | {_pct(xs, 50):.2f} | {_pct(xs, 90):.2f} | {_pct(xs, 99):.2f} | {max(xs):.2f} |")
        print()


def record_gc() -> list[list[int]]:
    """[start ns, end ns, generation] of every garbage collection from now on (the
    reaction's tails: did a collection run inside a slow repetition?)."""
    gcs: list[list[int]] = []

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            gcs.append([time.monotonic_ns(), 0, info["generation"]])
        elif gcs:
            gcs[-1][1] = time.monotonic_ns()

    gc.callbacks.append(on_gc)
    return gcs


def run() -> int:
    import rclpy.node
    from rclpy.action.client import ClientGoalHandle

    subs: list[int] = []
    cancels: list[int] = []
    sent: list[int] = []
    returns: list[int] = []  # the estop_ok callback returns (the early tick's rest is done)
    create_subscription = rclpy.node.Node.create_subscription
    cancel_goal_async = ClientGoalHandle.cancel_goal_async

    def stamped_subscription(self: Any, msg_type: Any, topic: str, callback: Any, *args: Any, **kwargs: Any) -> Any:
        if topic.endswith("estop_ok"):
            inner = callback

            def callback(msg: Any) -> Any:
                subs.append(time.monotonic_ns())
                try:
                    return inner(msg)
                finally:
                    returns.append(time.monotonic_ns())
        return create_subscription(self, msg_type, topic, callback, *args, **kwargs)

    def stamped_cancel(self: Any) -> Any:
        cancels.append(time.monotonic_ns())
        try:
            return cancel_goal_async(self)
        finally:
            sent.append(time.monotonic_ns())

    gcs = record_gc()
    rclpy.node.Node.create_subscription = stamped_subscription  # type: ignore[method-assign]
    ClientGoalHandle.cancel_goal_async = stamped_cancel  # type: ignore[method-assign]

    def dump() -> None:
        with open(os.environ.get("BT_ROS_STAMPS", "stamps.jsonl"), "a", encoding="utf-8") as f:
            f.write(json.dumps({"subs": subs, "cancels": cancels, "sent": sent, "returns": returns, "gcs": gcs}) + "\n")

    atexit.register(dump)
    from bt_ros.ros.executor import main

    return main()


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--split":
        split(sys.argv[2], sys.argv[3])
        sys.exit(0)
    sys.exit(run())

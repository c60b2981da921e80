"""In-process ``tree.tick()`` cost of bench_executor.py's generated trees (issue 11).

The trees are bench_executor's ``generated_tree()`` with its ``tick`` action leaf
(which needs ROS) replaced by ``always_success``: ``repeat -> sequence -> [check
"x > 0" / always_success / set {y: "x + 1"} in turn]`` and a ``reactive_sequence`` of
the same with a final ``wait``, blackboard ``{x: 1, y: 0}``, 4 and 1000 nodes. Three
blackboard loads per tree, written from outside the tree between ticks (as a ROS
condition's ``store`` or a plugin would):

- ``quiet``: nothing else writes the blackboard;
- ``other``: a key no expression reads (``z``) gets a new value before every tick;
- ``input``: ``x``, which every ``check`` and ``set`` reads, gets a new value before
  every tick (1, 2, 1, 2, ...), so nothing the tree computed last tick still holds.

CPU time (``time.thread_time``) of a loop of ticks, in µs per tick; every checkout
runs in its own worker process and, with ``--compare DIR`` (an older checkout, e.g.
``git worktree add /tmp/old <commit>``), the two are measured in turn, round by round,
so both see the same machine load. Reported: the median (and min) over the rounds and
the ratio this checkout / the other.

    python bench/bench_tick_mix.py                       # this checkout only
    python bench/bench_tick_mix.py --compare /tmp/old    # this / old, interleaved
    python bench/bench_tick_mix.py --rounds 7 --rep-s 0.2 --cases repeat-1000-quiet,reactive-1000-input
    python bench/bench_tick_mix.py --calls --compare /tmp/old   # function calls per tick instead
    python bench/bench_tick_mix.py --view running_leaves --compare /tmp/old   # a view instead

``--view running_leaves`` (the /diagnostics headline check the executor makes after every
tick) or ``--view statuses`` (a status report's walk) times that call on the tree as the
ticks left it (the load's writes and a tick between calls, untimed) instead of the tick.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import bench_trees  # bench/bench_trees.py, beside this script

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SHAPES = ("repeat", "reactive")
SIZES = (1000, 4)
LOADS = ("quiet", "other", "input")


def generated_tree(n_nodes: int, shape: str) -> str:
    """bench_executor's tree with its ROS ``tick`` leaf as ``always_success``."""
    return bench_trees.generated_tree(n_nodes, shape, bench_trees.PURE_TICK_LEAF)


# -- worker: one checkout, answers one JSON request per line ------------------------

def worker(checkout: str) -> None:
    sys.path.insert(0, checkout)
    import bt_ros
    from bt_ros.loader import load_string

    if os.path.dirname(os.path.abspath(bt_ros.__file__)) != os.path.join(os.path.abspath(checkout), "bt_ros"):
        raise SystemExit(f"imported bt_ros from {bt_ros.__file__}, not from {checkout}")
    trees: dict[str, Any] = {}
    for line in sys.stdin:
        request = json.loads(line)
        case, ticks = request["case"], request["ticks"]
        shape, size, load = case.split("-")
        tree = trees.get(case)
        if tree is None:
            tree = trees[case] = load_string(generated_tree(int(size), shape))
            tree.bind()
            for _ in range(3):
                tree.tick()
        board = tree.blackboard
        tick = tree.tick
        key = "x" if load == "input" else "z"
        view = request.get("view")
        if view:  # the view's CPU time, the tree as each tick leaves it
            fn, spent = getattr(tree, view), 0.0
            for i in range(ticks):
                if load != "quiet":
                    board.set(key, 1 + (i & 1))
                tick()
                started = time.thread_time()
                fn()
                spent += time.thread_time() - started
            print(json.dumps({"us": spent / ticks * 1e6, "status": tree.root.status.name}), flush=True)
            continue
        if request.get("calls"):  # function calls in one tick: a count the load does not change
            calls = _count_calls(tick, board, key if load != "quiet" else None)
            print(json.dumps({"python": calls["call"] - 1, "c": calls["c_call"] - 1}), flush=True)
            continue
        if load == "quiet":
            started = time.thread_time()
            for _ in range(ticks):
                tick()
        else:
            started = time.thread_time()
            for i in range(ticks):
                board.set(key, 1 + (i & 1))
                tick()
        elapsed = time.thread_time() - started
        print(json.dumps({"us": elapsed / ticks * 1e6, "status": tree.root.status.name}), flush=True)


def _count_calls(tick: Any, board: Any, key: str | None) -> dict[str, int]:
    """Python and C calls of one tick (after a write of ``key``, when given)."""
    calls = {"call": 0, "c_call": 0}

    def count(frame: Any, event: str, arg: Any) -> None:
        if event in calls:
            calls[event] += 1
    if key is not None:
        board.set(key, 3 - board.data[key] if board.data.get(key) in (1, 2) else 1)
    sys.setprofile(count)
    tick()
    sys.setprofile(None)
    return calls


class Worker:
    def __init__(self, checkout: str) -> None:
        self.checkout = checkout
        self.proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--worker", checkout],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )

    def ask(self, request: dict[str, Any]) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the worker for {self.checkout} stopped")
        answer: dict[str, Any] = json.loads(line)
        return answer

    def run(self, case: str, ticks: int, view: str | None = None) -> float:
        return float(self.ask({"case": case, "ticks": ticks, "view": view})["us"])

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--compare", metavar="DIR", help="an older checkout, measured in turn with this one")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--rep-s", type=float, default=0.1, help="CPU seconds per measurement (about)")
    parser.add_argument("--cases", help="comma-separated shape-size-load (default: all 12)")
    parser.add_argument("--calls", action="store_true",
                        help="print the Python and C function calls of one tick instead of timing")
    parser.add_argument("--view", choices=("running_leaves", "statuses"),
                        help="time this Tree view after each tick instead of the tick")
    parser.add_argument("--worker", metavar="DIR", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker)
        return
    cases = args.cases.split(",") if args.cases else [
        f"{shape}-{size}-{load}" for size in SIZES for shape in SHAPES for load in LOADS
    ]
    workers = [Worker(ROOT)] + ([Worker(os.path.abspath(args.compare))] if args.compare else [])
    if args.calls:
        try:
            print("| tree | load | " + " | ".join(
                f"{label} Python / C calls per tick" for label in ["this", "compare"][:len(workers)]) + " |")
            print("|---|---|" + "---|" * len(workers))
            for case in cases:
                cells = []
                for w in workers:
                    w.ask({"case": case, "ticks": 1, "calls": True})  # warm (first write, memos)
                    answer = w.ask({"case": case, "ticks": 1, "calls": True})
                    cells.append(f"{answer['python']:,} / {answer['c']:,}")
                shape, size, load = case.split("-")
                print(f"| {shape} {size} | {load} | " + " | ".join(cells) + " |")
        finally:
            for w in workers:
                w.close()
        return
    try:
        # calibrate on this checkout: ticks per measurement for about rep_s
        ticks = {}
        for case in cases:
            us = workers[0].run(case, 20, args.view)
            ticks[case] = max(20, int(args.rep_s / (us * 1e-6)))
        results: dict[str, list[list[float]]] = {case: [[] for _ in workers] for case in cases}
        for r in range(args.rounds):
            for case in cases:
                order = list(range(len(workers)))
                if r % 2:
                    order.reverse()  # alternate which checkout goes first
                for w in order:
                    results[case][w].append(workers[w].run(case, ticks[case], args.view))
            print(f"round {r + 1}/{args.rounds} done", file=sys.stderr)
    finally:
        for w in workers:
            w.close()
    print(f"Python {sys.version.split()[0]} | {args.rounds} rounds x ~{args.rep_s} s CPU, interleaved | "
          f"thread_time µs per {args.view + '()' if args.view else 'tick'}: median (min)")
    if args.compare:
        print(f"this: {ROOT}; compare: {os.path.abspath(args.compare)}\n")
        print("| tree | load | this µs/tick | compare µs/tick | this / compare |")
        print("|---|---|---|---|---|")
    else:
        print("\n| tree | load | µs/tick |")
        print("|---|---|---|")
    for case in cases:
        shape, size, load = case.split("-")
        cells = [f"{statistics.median(v):,.1f} ({min(v):,.1f})" for v in results[case]]
        row = f"| {shape} {size} | {load} | " + " | ".join(cells)
        if args.compare:
            ratio = statistics.median(results[case][0]) / statistics.median(results[case][1])
            row += f" | {ratio:.2f}×"
        print(row + " |")


if __name__ == "__main__":
    main()

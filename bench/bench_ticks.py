"""Tick throughput of bt_ros against py_trees 2.x and BehaviorTree.CPP (behaviortreepy).

What it measures
    The same trees are ticked, in one process, by
      * bt_ros       trees built by the real loader from generated YAML text
                     (``load_string(text)``, ``tree.bind()``, timed ``tree.tick()``);
      * py_trees     ``Sequence``/``Selector(memory=False)`` with ``Success``/``Failure``
                     leaves, timed both as ``root.tick_once()`` and as
                     ``BehaviourTree(root).tick()``;
      * BT.CPP       built-in ``Sequence``/``Fallback``/``AlwaysSuccess``/``AlwaysFailure``
                     from XML text through behaviortreepy, timed ``Tree.tick_once()``.
    Engines whose package is not installed are skipped with a note.

Shapes (every node is visited on every tick, and the root returns SUCCESS):
    flat      a sequence of N always-success leaves                       (N+1 nodes)
    selfail   a fallback of N-1 always-failure leaves, then one success   (N+1 nodes)
    balanced  depth 4, sequence on even levels and fallback on odd ones,
              branching ceil(N ** 0.25); leaf results are chosen so that no
              composite short-circuits                        (19/157/1259/11111 nodes)

Method
    For every (shape, N): build every engine's tree and verify it once (the root
    returns SUCCESS and the number of visited nodes equals the node count: bt_ros
    through ``Tree.traced``, py_trees through the nodes its tick generator yields
    or a tree visitor, BT.CPP by counting the nodes that leave IDLE in the
    ``StdCoutLogger`` output of one tick). Then calibrate each engine to about
    ``--rep-s`` seconds per repetition and run ``--reps`` interleaved rounds, each
    round timing one repetition of every engine (the starting engine rotates from
    round to round). Reported: the median time per tick, as ns per visited node and
    ticks/s, and the ratios of the medians. GC stays enabled; ``gc.collect()`` runs
    once before each (shape, N). The bt_ros load time is the median over a few
    ``load_string`` calls on the same text, in µs per node.

Run (from the repository root; bt_ros is imported from this checkout):
    python bench/bench_ticks.py                        # full run, ~80 s on the 2-core dev VM
    python bench/bench_ticks.py --quick                # smoke test, < 60 s
    python bench/bench_ticks.py --sizes 10,1000 --shapes flat --reps 5 --rep-s 0.1 \\
        --json ticks.jsonl

The Markdown table goes to stdout, progress to stderr; ``--json`` appends one
meta record and one record per (shape, N) to a JSON-lines file.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import re
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import bt_ros  # noqa: E402  (after the path fix so the checkout is used)
from bt_ros import SUCCESS, load_string  # noqa: E402

from machine import cpu_model  # noqa: E402  bench/machine.py, beside this script

try:
    import py_trees
except ImportError:  # pragma: no cover - depends on the environment
    py_trees = None
try:
    import behaviortreepy
except ImportError:  # pragma: no cover - depends on the environment
    behaviortreepy = None

SHAPES = ("flat", "selfail", "balanced")
DEFAULT_SIZES = (10, 100, 1000, 10000)
QUICK_SIZES = (10, 100, 1000)

# Engine keys, in table order.
BTROS, PT_ONCE, PT_TREE, BTCPP = "bt_ros", "py_trees_tick_once", "py_trees_tree_tick", "btcpp_tick_once"
ENGINE_LABELS = {
    BTROS: "bt_ros tree.tick()",
    PT_ONCE: "py_trees root.tick_once()",
    PT_TREE: "py_trees BehaviourTree.tick()",
    BTCPP: "BT.CPP Tree.tick_once()",
}

# --------------------------------------------------------------------------------------
# Engine-neutral tree description
# --------------------------------------------------------------------------------------
# A leaf is "ok" (always succeeds) or "fail" (always fails); a composite is
# ("seq" | "fb", [children]).
Spec = str | tuple[str, list["Spec"]]
OK, FAIL, SEQ, FB = "ok", "fail", "seq", "fb"


def flat_spec(n: int) -> Spec:
    return (SEQ, [OK] * n)


def selfail_spec(n: int) -> Spec:
    return (FB, [FAIL] * (n - 1) + [OK])


def balanced_spec(n: int, depth: int = 4) -> Spec:
    """Depth-``depth`` tree over ``n`` leaves in which no composite short-circuits.

    A sequence that must succeed gets only succeeding children; one that must fail
    fails in its last child. A fallback is the mirror image. So every child of
    every composite is ticked, and the root succeeds.
    """
    branching = 1
    while branching**depth < n:
        branching += 1

    def subtree(leaves: int, level: int, succeed: bool) -> Spec:
        if leaves == 1:
            return OK if succeed else FAIL
        k = min(branching, leaves)
        base, extra = divmod(leaves, k)
        sizes = [base + (i < extra) for i in range(k)]
        is_seq = level % 2 == 0
        # Every child but the last lets the composite go on (a sequence's succeed, a
        # fallback's fail); the last one returns what the composite must return.
        wants = [is_seq] * (k - 1) + [succeed]
        return (SEQ if is_seq else FB, [subtree(s, level + 1, w) for s, w in zip(sizes, wants)])

    return subtree(n, 0, True)


def make_spec(shape: str, n: int) -> Spec:
    return {"flat": flat_spec, "selfail": selfail_spec, "balanced": balanced_spec}[shape](n)


def spec_nodes(spec: Spec) -> int:
    if isinstance(spec, str):
        return 1
    return 1 + sum(spec_nodes(c) for c in spec[1])


def spec_result(spec: Spec) -> bool:
    """What a correct engine returns for ``spec`` (True = SUCCESS); checks the shapes."""
    if isinstance(spec, str):
        return spec == OK
    kind, children = spec
    results = [spec_result(c) for c in children]
    if kind == SEQ:
        assert all(results[:-1]), "a sequence child short-circuits"
        return all(results)
    assert not any(results[:-1]), "a fallback child short-circuits"
    return any(results)


# --------------------------------------------------------------------------------------
# Tree text for the loaders
# --------------------------------------------------------------------------------------
_YAML_KIND = {OK: "always_success", FAIL: "always_failure", SEQ: "sequence", FB: "fallback"}
_XML_TAG = {OK: "AlwaysSuccess", FAIL: "AlwaysFailure", SEQ: "Sequence", FB: "Fallback"}


def to_yaml(spec: Spec) -> str:
    """A bt_ros tree file (block style, as a person would write it)."""
    lines = ["root:"]

    def emit(node: Spec, indent: str, item: bool) -> None:
        lead = indent + ("- " if item else "")
        if isinstance(node, str):
            lines.append(f"{lead}{_YAML_KIND[node]}: {{}}")
            return
        kind, children = node
        lines.append(f"{lead}{_YAML_KIND[kind]}:")
        inner = indent + ("    " if item else "  ")
        for child in children:
            emit(child, inner, True)

    emit(spec, "  ", False)
    return "\n".join(lines) + "\n"


def to_xml(spec: Spec) -> str:
    """A BehaviorTree.CPP v4 document with one tree, ``Main``."""
    parts: list[str] = []

    def emit(node: Spec) -> None:
        if isinstance(node, str):
            parts.append(f"<{_XML_TAG[node]}/>")
            return
        kind, children = node
        parts.append(f"<{_XML_TAG[kind]}>")
        for child in children:
            emit(child)
        parts.append(f"</{_XML_TAG[kind]}>")

    emit(spec)
    body = "".join(parts)
    return (
        '<root BTCPP_format="4" main_tree_to_execute="Main">'
        f'<BehaviorTree ID="Main">{body}</BehaviorTree></root>'
    )


# --------------------------------------------------------------------------------------
# Engines: build, verify, return the callable to time
# --------------------------------------------------------------------------------------
@dataclass
class Engine:
    name: str
    tick: Callable[[], Any]
    visited: int
    keep: tuple[Any, ...] = ()  # objects that must stay alive while ``tick`` is used


@dataclass
class Built:
    engines: dict[str, Engine] = field(default_factory=dict)
    load_us: float | None = None  # bt_ros load_string, median µs for the whole tree


def build_bt_ros(spec: Spec, expected: int, load_budget_s: float) -> tuple[Engine, float]:
    text = to_yaml(spec)
    times: list[float] = []
    spent = 0.0
    tree = None
    while len(times) < 5 and (len(times) < 1 or spent < load_budget_s):
        t0 = time.perf_counter()
        tree = load_string(text)
        dt = time.perf_counter() - t0
        times.append(dt)
        spent += dt
    assert tree is not None
    tree.bind()

    visited = 0

    def count(_node: Any) -> None:
        nonlocal visited
        visited += 1

    with tree.traced(on_tick=count):
        status = tree.tick()
    if status is not SUCCESS:
        raise AssertionError(f"bt_ros returned {status!r}")
    if visited != len(tree.nodes) or visited != expected:
        raise AssertionError(f"bt_ros visited {visited} of {len(tree.nodes)} nodes (expected {expected})")
    if any("tick" in vars(n) for n in tree.nodes):
        raise AssertionError("Tree.traced left a traced tick behind")
    if tree.tick() is not SUCCESS:
        raise AssertionError("bt_ros: second tick did not return SUCCESS")
    return Engine(BTROS, tree.tick, visited, (tree,)), statistics.median(times) * 1e6


def _pytrees_root(spec: Spec) -> Any:
    counter = 0

    def make(node: Spec) -> Any:
        nonlocal counter
        counter += 1
        if node == OK:
            return py_trees.behaviours.Success(name=f"ok{counter}")
        if node == FAIL:
            return py_trees.behaviours.Failure(name=f"fail{counter}")
        kind, children = node
        cls = py_trees.composites.Sequence if kind == SEQ else py_trees.composites.Selector
        name = f"{kind}{counter}"
        return cls(name=name, memory=False, children=[make(c) for c in children])

    return make(spec)


def build_pytrees_once(spec: Spec, expected: int) -> Engine:
    root = _pytrees_root(spec)
    root.tick_once()  # the first tick differs (initialise); verify a steady-state one
    visited = len({id(b) for b in root.tick()})  # tick() yields every behaviour it ticked
    if root.status != py_trees.common.Status.SUCCESS:
        raise AssertionError(f"py_trees returned {root.status!r}")
    if visited != expected:
        raise AssertionError(f"py_trees (tick_once) visited {visited} nodes, expected {expected}")
    return Engine(PT_ONCE, root.tick_once, visited, (root,))


def build_pytrees_tree(spec: Spec, expected: int) -> Engine:
    class Recorder(py_trees.visitors.VisitorBase):
        """Records each behaviour the tree's tick passes to its visitors."""

        def __init__(self) -> None:
            super().__init__(full=False)
            self.ids: set[int] = set()

        def run(self, behaviour: Any) -> None:
            self.ids.add(id(behaviour))

    tree = py_trees.trees.BehaviourTree(_pytrees_root(spec))
    tree.tick()
    recorder = Recorder()
    tree.visitors.append(recorder)
    tree.tick()
    tree.visitors.remove(recorder)
    if tree.root.status != py_trees.common.Status.SUCCESS:
        raise AssertionError(f"py_trees BehaviourTree returned {tree.root.status!r}")
    if len(recorder.ids) != expected:
        raise AssertionError(f"py_trees (tree.tick) visited {len(recorder.ids)} nodes, expected {expected}")
    return Engine(PT_TREE, tree.tick, len(recorder.ids), (tree,))


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_LEAVES_IDLE = re.compile(r"\bIDLE -> (RUNNING|SUCCESS|FAILURE)\b")


def _btcpp_visited(tree: Any) -> tuple[Any, int]:
    """Tick once with a StdCoutLogger attached; count the nodes that left IDLE.

    The logger writes from C++ to file descriptor 1, so fd 1 is pointed at a
    temporary file for the duration.
    """
    sys.stdout.flush()
    with tempfile.TemporaryFile() as sink:
        saved = os.dup(1)
        os.dup2(sink.fileno(), 1)
        try:
            logger = behaviortreepy.StdCoutLogger(tree)
            status = tree.tick_once()
            logger.flush()
            logger.set_enabled(False)
            del logger
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        sink.seek(0)
        text = _ANSI.sub("", sink.read().decode("utf-8", "replace"))
    return status, len(_LEAVES_IDLE.findall(text))


def build_btcpp(spec: Spec, expected: int) -> Engine:
    factory = behaviortreepy.BehaviorTreeFactory()
    tree = factory.create_tree_from_text(to_xml(spec))
    want = behaviortreepy.NodeStatus.SUCCESS
    if tree.tick_once() != want:
        raise AssertionError("BT.CPP did not return SUCCESS")
    status, visited = _btcpp_visited(tree)
    if status != want:
        raise AssertionError(f"BT.CPP returned {status!r}")
    if visited != expected:
        raise AssertionError(f"BT.CPP visited {visited} nodes, expected {expected}")
    return Engine(BTCPP, tree.tick_once, visited, (factory, tree))


def build_all(spec: Spec, load_budget_s: float) -> Built:
    expected = spec_nodes(spec)
    if not spec_result(spec):
        raise AssertionError("shape generator: the root would not succeed")
    built = Built()
    engine, built.load_us = build_bt_ros(spec, expected, load_budget_s)
    built.engines[BTROS] = engine
    if py_trees is not None:
        built.engines[PT_ONCE] = build_pytrees_once(spec, expected)
        built.engines[PT_TREE] = build_pytrees_tree(spec, expected)
    if behaviortreepy is not None:
        built.engines[BTCPP] = build_btcpp(spec, expected)
    return built


# --------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------
def time_loop(fn: Callable[[], Any], iterations: int) -> int:
    """Nanoseconds for ``iterations`` calls of ``fn``."""
    rng = range(iterations)
    start = time.perf_counter_ns()
    for _ in rng:
        fn()
    return time.perf_counter_ns() - start


def calibrate(fn: Callable[[], Any], rep_s: float) -> int:
    """Iterations that take about ``rep_s`` seconds (doubling until >= rep_s / 4)."""
    iterations = 1
    while True:
        elapsed = time_loop(fn, iterations)
        if elapsed >= rep_s * 0.25e9 or iterations >= 1 << 26:
            return max(1, round(iterations * rep_s * 1e9 / max(elapsed, 1)))
        iterations *= 2


def measure(engines: dict[str, Engine], reps: int, rep_s: float) -> dict[str, list[float]]:
    """Interleaved rounds; returns ns per tick for every repetition of every engine."""
    names = list(engines)
    iterations = {n: calibrate(engines[n].tick, rep_s) for n in names}
    samples: dict[str, list[float]] = {n: [] for n in names}
    for r in range(reps):
        order = names[r % len(names):] + names[: r % len(names)]
        for n in order:
            samples[n].append(time_loop(engines[n].tick, iterations[n]) / iterations[n])
    return samples


# --------------------------------------------------------------------------------------
# Reporting
# --------------------------------------------------------------------------------------


def btcpp_version() -> str | None:
    """The BehaviorTree.CPP version bundled in behaviortreepy's extension (best effort)."""
    if behaviortreepy is None:
        return None
    folder = Path(behaviortreepy.__file__).parent
    for so in folder.glob("_behaviortreepy*.so"):
        try:
            match = re.search(rb"\x00(\d+\.\d+\.\d+)\x00", so.read_bytes())
        except OSError:
            return None
        return match.group(1).decode() if match else None
    return None


def versions() -> dict[str, Any]:
    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "bt_ros": bt_ros.__version__,
        "py_trees": py_trees.version.__version__ if py_trees is not None else None,
        "behaviortreepy": getattr(behaviortreepy, "__version__", "?") if behaviortreepy is not None else None,
        "btcpp": btcpp_version(),
        "gc_enabled": gc.isenabled(),
    }


def fmt_ns(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:,.0f}" if value >= 100 else f"{value:.1f}"


def fmt_rate(value: float) -> str:
    return f"{value:,.0f}" if value >= 100 else f"{value:.1f}"


def fmt_ratio(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}×" if value >= 10 else f"{value:.2f}×"


def summarise(shape: str, n: int, built: Built, samples: dict[str, list[float]]) -> dict[str, Any]:
    nodes = built.engines[BTROS].visited
    med = {k: statistics.median(v) for k, v in samples.items()}
    row: dict[str, Any] = {
        "shape": shape,
        "n": n,
        "nodes": nodes,
        "load_us_per_node": built.load_us / nodes if built.load_us is not None else None,
        "engines": {
            k: {
                "ns_per_tick_median": med[k],
                "ns_per_tick_min": min(v),
                "ns_per_tick_max": max(v),
                "ns_per_node": med[k] / nodes,
                "ticks_per_s": 1e9 / med[k],
                "samples_ns_per_tick": v,
            }
            for k, v in samples.items()
        },
    }
    row["speedup_vs_py_trees_tick_once"] = med[PT_ONCE] / med[BTROS] if PT_ONCE in med else None
    row["speedup_vs_py_trees_tree_tick"] = med[PT_TREE] / med[BTROS] if PT_TREE in med else None
    row["ratio_to_btcpp"] = med[BTROS] / med[BTCPP] if BTCPP in med else None
    return row


def markdown_table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| shape | N | nodes | bt_ros ns/node | bt_ros ticks/s | py_trees tick_once ns/node "
        "| py_trees tree.tick ns/node | BT.CPP ns/node | speed-up vs py_trees (tick_once / tree.tick) "
        "| bt_ros / BT.CPP | bt_ros load µs/node |"
    )
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for r in rows:
        e = r["engines"]
        speed = (
            f"{fmt_ratio(r['speedup_vs_py_trees_tick_once'])} / {fmt_ratio(r['speedup_vs_py_trees_tree_tick'])}"
            if r["speedup_vs_py_trees_tick_once"] is not None
            else "–"
        )
        load = r["load_us_per_node"]
        lines.append(
            f"| {r['shape']} | {r['n']} | {r['nodes']:,} | {_ns_cell(e, BTROS)} | {fmt_rate(e[BTROS]['ticks_per_s'])} "
            f"| {_ns_cell(e, PT_ONCE)} | {_ns_cell(e, PT_TREE)} | {_ns_cell(e, BTCPP)} | {speed} | {fmt_ratio(r['ratio_to_btcpp'])} "
            f"| {'–' if load is None else f'{load:.1f}'} |"
        )
    return "\n".join(lines)


def _ns_cell(engines: dict[str, Any], key: str) -> str:
    """One engine's ns/node cell of a row, "–" when that engine did not run."""
    return fmt_ns(engines[key]["ns_per_node"]) if key in engines else "–"


def target_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Targets: >= 10x faster than py_trees (tick_once) for N >= 100, within 2x of BT.CPP."""
    out: list[str] = []
    for r in rows:
        where = f"{r['shape']} N={r['n']}"
        s = r["speedup_vs_py_trees_tick_once"]
        if s is not None and r["n"] >= 100 and s < 10:
            out.append(f"MISS {where}: only {s:.1f}× faster than py_trees tick_once (target ≥ 10×)")
        b = r["ratio_to_btcpp"]
        if b is not None and b > 2:
            out.append(f"MISS {where}: {b:.2f}× the time of BT.CPP (target ≤ 2×)")
    return out


# --------------------------------------------------------------------------------------
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", help="comma-separated leaf counts (default 10,100,1000,10000)")
    ap.add_argument("--shapes", default=",".join(SHAPES), help="comma-separated: flat,selfail,balanced")
    ap.add_argument("--reps", type=int, help="interleaved rounds per (shape, N) (default 7)")
    ap.add_argument("--rep-s", type=float, help="seconds per repetition (default 0.2)")
    ap.add_argument("--json", metavar="FILE", help="append JSON lines (meta + one per row) to FILE")
    ap.add_argument("--quick", action="store_true", help="smoke test: sizes 10,100,1000, reps 3, rep-s 0.05")
    a = ap.parse_args(argv)
    sizes = a.sizes or ",".join(map(str, QUICK_SIZES if a.quick else DEFAULT_SIZES))
    a.sizes = [int(s) for s in sizes.split(",") if s.strip()]
    a.shapes = [s.strip() for s in a.shapes.split(",") if s.strip()]
    for s in a.shapes:
        if s not in SHAPES:
            ap.error(f"unknown shape {s!r} (choose from {', '.join(SHAPES)})")
    if any(n < 1 for n in a.sizes):
        ap.error("sizes must be >= 1")
    if a.reps is None:
        a.reps = 3 if a.quick else 7
    if a.rep_s is None:
        a.rep_s = 0.05 if a.quick else 0.2
    return a


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    meta = versions()
    meta.update(
        reps=args.reps, rep_s=args.rep_s, sizes=args.sizes, shapes=args.shapes,
        date=time.strftime("%Y-%m-%d %H:%M:%S"), argv=sys.argv[1:],
    )
    notes = []
    if py_trees is None:
        notes.append("py_trees not installed: its columns are skipped")
    if behaviortreepy is None:
        notes.append("behaviortreepy not installed: the BT.CPP column is skipped")

    jsonl = open(args.json, "a", encoding="utf-8") if args.json else None
    if jsonl:
        print(json.dumps({"meta": True, **meta}), file=jsonl, flush=True)

    rows: list[dict[str, Any]] = []
    started = time.perf_counter()
    for shape in args.shapes:
        for n in args.sizes:
            built = build_all(make_spec(shape, n), load_budget_s=2 * args.rep_s)
            gc.collect()
            samples = measure(built.engines, args.reps, args.rep_s)
            row = summarise(shape, n, built, samples)
            rows.append(row)
            if jsonl:
                print(json.dumps(row), file=jsonl, flush=True)
            spread = " ".join(
                f"{k}={statistics.median(v) / row['nodes']:.0f}ns"
                f"({min(v) / statistics.median(v):.2f}-{max(v) / statistics.median(v):.2f})"
                for k, v in samples.items()
            )
            print(f"[{time.perf_counter() - started:6.1f}s] {shape} N={n} nodes={row['nodes']}: {spread}",
                  file=sys.stderr, flush=True)
            del built, samples
    if jsonl:
        jsonl.close()

    print(
        f"Python {meta['implementation']} {meta['python']} | CPU: {meta['cpu']} ({meta['cores']} cores) | "
        f"bt_ros {meta['bt_ros']} | py_trees {meta['py_trees'] or 'missing'} | "
        f"behaviortreepy {meta['behaviortreepy'] or 'missing'} (BT.CPP {meta['btcpp'] or '?'}) | "
        f"reps {args.reps} × {args.rep_s} s, interleaved, medians | GC on"
    )
    for note in notes:
        print(f"Note: {note}.")
    print()
    print(markdown_table(rows))
    print()
    misses = target_lines(rows)
    checked = [name for name, mod in (("py_trees", py_trees), ("BT.CPP", behaviortreepy)) if mod is not None]
    verdict = (
        "not checked (no peer engine installed)." if not checked
        else f"all met ({', '.join(checked)} checked)." if not misses
        else f"{len(misses)} missed."
    )
    print("Targets (bt_ros ≥ 10× faster than py_trees tick_once for N ≥ 100; ≤ 2× the time of BT.CPP): "
          + verdict)
    for line in misses:
        print(f"- {line}")
    print(f"\n(total {time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

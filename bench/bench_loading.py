"""Load time of bt_ros tree files against BehaviorTree.CPP XML (behaviortreepy), same trees.

What it measures
    One tree spec is written twice: as a bt_ros YAML file (block style, leaves in flow
    style, as a person writes them) and as a BehaviorTree.CPP v4 XML document. Timed:
      * bt_ros   ``load_string(text)``: parsing, every check, building the nodes
                 (not ``bind()``);
      * BT.CPP   ``BehaviorTreeFactory().create_tree_from_text(xml)`` on one factory
                 that has the scripted leaf registered (registering is set-up, not load).
      * libyaml events   only pulling the YAML text's events from PyYAML's C parser:
                 the floor under any loader built on it (``--no-events`` leaves it out).
    With ``--compare DIR`` a second bt_ros checkout (e.g. an older commit, through
    ``git worktree add``) is timed in a worker subprocess, interleaved with the others,
    so before/after come from the same run.

Mixes (each a root sequence of blocks; a block is a sequence of groups; a group is a
sequence, fallback or parallel of 4 leaves, so 5 nodes):
    plain    leaves always_success / status_queue      (BT.CPP: AlwaysSuccess / a
             registered simple action)
    scripts  leaves set / check with expressions        (BT.CPP: Script / ScriptCondition)
    mixed    the four leaf kinds in turn
Every expression's text is different (it contains the leaf's number), and each timed
load starts with bt_ros's cache of compiled expressions empty, so no cache helps here;
``--same-exprs`` repeats a few texts instead, ``--warm`` keeps the cache between loads
(a reload of text that did not change).

Method
    Both trees are built and checked once (bt_ros: ``len(tree.nodes)`` equals the spec's
    node count and one tick returns SUCCESS; BT.CPP: one tick returns SUCCESS). Then
    ``--reps`` rounds; each round times one load per engine, the engine that starts
    rotating. ``gc.collect()`` runs before each timed load and the built tree is freed
    after the timer stops (freeing is not counted). GC stays on during the load, as in
    a real load. Times are CPU time of the loading process by default (``--clock wall``
    for elapsed time): on a shared machine elapsed time also counts other processes.
    Reported: median seconds per load, µs per node and the ratio
    bt_ros / BT.CPP (the target is at most 3 at 10,000 nodes).

Run (from the repository root; bt_ros is imported from this checkout):
    python bench/bench_loading.py                       # 1k and 10k nodes, 3 mixes, ~1 min
    python bench/bench_loading.py --sizes 10000 --mixes mixed --reps 7
    python bench/bench_loading.py --compare /tmp/load-old   # + an older checkout, same run
    python bench/bench_loading.py --profile mixed --sizes 10000   # cProfile of one load
    python bench/bench_loading.py --phases --sizes 10000          # read YAML / build / free, apart

The Markdown table goes to stdout, progress to stderr.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent

MIXES = ("plain", "scripts", "mixed")
LEAVES = {"plain": ("ok", "queue"), "scripts": ("set", "check"), "mixed": ("ok", "set", "queue", "check")}
COMPOSITES = ("sequence", "fallback", "parallel")
GROUPS_PER_BLOCK = 20
EVENTS = "libyaml events"
#: What a load's time is measured with: CPU time of this process (steady on a shared,
#: busy machine, where wall time also counts the time other processes ran) or wall time.
CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}
CLOCK = "cpu"
WARM = False  # --warm: keep compiled expressions from one load to the next


# --------------------------------------------------------------------------------------
# Tree text
# --------------------------------------------------------------------------------------
@dataclass
class TreeText:
    yaml: str
    xml: str
    nodes: int


def make_tree(mix: str, size: int, same_exprs: bool = False) -> TreeText:
    """About ``size`` nodes of ``mix``, as bt_ros YAML and BT.CPP XML (same structure)."""
    leaves = LEAVES[mix]
    groups = max(1, round((size - 2) / 5.2))  # 5 nodes a group, one block per 20 groups
    y = ["root:", "  sequence:", "    - set: {values: {x: '0'}}"]
    x = ['<root BTCPP_format="4" main_tree_to_execute="Main"><BehaviorTree ID="Main"><Sequence>',
         '<Script code="x := 0"/>']
    nodes = 2
    leaf_no = 0
    for g in range(groups):
        if g % GROUPS_PER_BLOCK == 0:
            if g:
                x.append("</Sequence>")
            y.append("    - sequence:")
            x.append("<Sequence>")
            nodes += 1
        comp = COMPOSITES[g % len(COMPOSITES)]
        if comp == "parallel":
            y.append("        - parallel:")
            y.append("            success_threshold: 4")
            y.append("            children:")
            x.append('<Parallel success_count="4" failure_count="1">')
            ind = "              - "
        else:
            y.append(f"        - {comp}:")
            x.append("<Sequence>" if comp == "sequence" else "<Fallback>")
            ind = "            - "
        nodes += 1
        for _ in range(4):
            kind = leaves[leaf_no % len(leaves)]
            n = 1 if same_exprs else leaf_no
            if kind == "ok":
                y.append(f"{ind}always_success: {{}}")
                x.append("<AlwaysSuccess/>")
            elif kind == "queue":
                y.append(f"{ind}status_queue: {{queue: [SUCCESS]}}")
                x.append("<Scripted/>")
            elif kind == "set":
                y.append(f"{ind}set: {{values: {{x: 'x + {n % 3}'}}}}")
                x.append(f'<Script code="x := x + {n % 3}"/>' if same_exprs else
                         f'<Script code="x := x + {n} - {n}"/>')
                if not same_exprs:  # distinct text, same value: x stays >= 0
                    y[-1] = f"{ind}set: {{values: {{x: 'x + {n} - {n}'}}}}"
            else:
                y.append(f"{ind}check: {{expr: 'x >= -{n} and x < {n} + 1000000'}}")
                x.append(f'<ScriptCondition code="x &gt;= -{n} &amp;&amp; x &lt; {n} + 1000000"/>')
            nodes += 1
            leaf_no += 1
        x.append({"parallel": "</Parallel>", "sequence": "</Sequence>", "fallback": "</Fallback>"}[comp])
    x.append("</Sequence></Sequence></BehaviorTree></root>")
    return TreeText("\n".join(y) + "\n", "".join(x), nodes)


# --------------------------------------------------------------------------------------
# Engines
# --------------------------------------------------------------------------------------
class BtRos:
    """bt_ros from this checkout (or from ``root`` in a worker process)."""

    def __init__(self) -> None:
        from bt_ros import expressions, load_string
        from bt_ros.loader import LoadLimits

        # compiled expressions are kept by text across loads (a reload of a changed file
        # compiles only what changed); each timed load starts cold unless --warm
        self.compiled = getattr(expressions, "_COMPILED", None)

        # the default 5 s deadline stays in force, only longer: a slow (older) checkout
        # on a busy machine must be timed, not refused
        limits = LoadLimits(timeout_s=300.0)
        self.load_string = lambda text: load_string(text, limits=limits)

    def check(self, tree: TreeText) -> None:
        from bt_ros import SUCCESS

        t = self.load_string(tree.yaml)
        assert len(t.nodes) == tree.nodes, (len(t.nodes), tree.nodes)
        t.bind()
        assert t.tick() is SUCCESS, "the bt_ros tree did not succeed"

    def time_load(self, text: str) -> float:
        if self.compiled is not None and not WARM:
            self.compiled.clear()
        gc.collect()
        start = CLOCKS[CLOCK]()
        tree = self.load_string(text)
        elapsed = CLOCKS[CLOCK]() - start
        del tree
        return elapsed


class YamlEvents:
    """Only pulling every event of the YAML text from libyaml (PyYAML's CParser): the
    floor under any loader built on it, since each event becomes a Python object."""

    def __init__(self) -> None:
        from yaml._yaml import CParser
        from yaml.events import StreamEndEvent

        self.parser, self.end = CParser, StreamEndEvent

    def check(self, tree: TreeText) -> None:
        self.time_load(tree.yaml)

    def time_load(self, text: str) -> float:
        gc.collect()
        start = CLOCKS[CLOCK]()
        get_event = self.parser(text).get_event
        end = self.end
        while type(get_event()) is not end:
            pass
        return CLOCKS[CLOCK]() - start


class BtCpp:
    def __init__(self) -> None:
        import behaviortreepy as btp

        self.btp = btp
        self.factory = btp.BehaviorTreeFactory()
        self.factory.register_simple_action("Scripted", lambda node: btp.NodeStatus.SUCCESS)

    def check(self, tree: TreeText) -> None:
        t = self.factory.create_tree_from_text(tree.xml)
        assert t.tick_once() == self.btp.NodeStatus.SUCCESS, "the BT.CPP tree did not succeed"

    def time_load(self, text: str) -> float:
        gc.collect()
        start = CLOCKS[CLOCK]()
        tree = self.factory.create_tree_from_text(text)
        elapsed = CLOCKS[CLOCK]() - start
        del tree
        return elapsed


class Worker:
    """bt_ros from another checkout, in a subprocess that loads on request."""

    def __init__(self, root: str) -> None:
        self.root = os.path.realpath(root)
        self.proc = subprocess.Popen(
            [sys.executable, str(HERE / "bench_loading.py"), "--clock", CLOCK, *(["--warm"] if WARM else []),
             "--worker", self.root],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=self.root)

    def _ask(self, request: dict[str, Any]) -> Any:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        reply = json.loads(self.proc.stdout.readline())
        if "error" in reply:
            raise RuntimeError(f"worker ({self.root}): {reply['error']}")
        return reply["value"]

    def check(self, tree: TreeText) -> None:
        self._ask({"op": "check", "yaml": tree.yaml, "nodes": tree.nodes})

    def time_load(self, text: str) -> float:
        return float(self._ask({"op": "load", "yaml": text}))

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=10)


def worker_main(root: str) -> None:
    sys.path.insert(0, root)
    engine = BtRos()
    for line in sys.stdin:
        request = json.loads(line)
        try:
            if request["op"] == "check":
                engine.check(TreeText(request["yaml"], "", request["nodes"]))
                value: Any = True
            else:
                value = engine.time_load(request["yaml"])
            reply: dict[str, Any] = {"value": value}
        except Exception as exc:  # noqa: BLE001 - reported to the parent
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()


# --------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------
def run_row(engines: dict[str, Any], tree: TreeText, reps: int) -> dict[str, list[float]]:
    texts = {name: (tree.xml if name == "BT.CPP" else tree.yaml) for name in engines}
    for engine in engines.values():
        engine.check(tree)
    names = list(engines)
    times: dict[str, list[float]] = {name: [] for name in names}
    for rep in range(reps):
        order = names[rep % len(names):] + names[:rep % len(names)]
        for name in order:
            times[name].append(engines[name].time_load(texts[name]))
    return times


def phases(mixes: list[str], sizes: list[int], reps: int, same_exprs: bool) -> None:
    """Where one bt_ros load's CPU time goes: reading the YAML, building (every check, the
    nodes, the Tree) and freeing the YAML data, each timed alone (median of ``reps``).

    "marks when asked" is not part of a load where all is well: the YAML's line/column
    marks are read lazily (yaml_source.LazyMarks), the first time an error or warning
    needs one; it is the cost of that first read (the text read again with every mark).
    """
    from bt_ros import expressions
    from bt_ros.loader import LoadLimits, _finish, _Loader, resolve_relative
    from bt_ros.registry import default_registry

    registry = default_registry()
    limits = LoadLimits(timeout_s=300.0)
    clock = CLOCKS[CLOCK]
    print("| mix | nodes | read YAML ms | build ms | free YAML ms | all ms | build µs/node | build calls/node "
          "| marks when asked ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for size in sizes:
        for mix in mixes:
            tree = make_tree(mix, size, same_exprs)
            rows = []
            for _ in range(reps):
                compiled = getattr(expressions, "_COMPILED", None)
                if compiled is not None and not WARM:
                    compiled.clear()
                gc.collect()
                gc.disable()  # as load_string does
                try:
                    loader = _Loader(registry, resolve_relative)
                    loader.set_limits(limits)
                    start = clock()
                    data = loader.parse_text(tree.yaml, "<string>")
                    read = clock()
                    built = _finish(loader, data, "<string>", (os.path.realpath("<string>"),))
                    done = clock()
                    del data
                    freed = clock()
                finally:
                    gc.enable()
                assert built is not None and len(built.nodes) == tree.nodes
                del built
                rows.append((read - start, done - read, freed - done))
            med = [statistics.median(r[i] for r in rows) for i in range(3)]
            # apart from the rounds above: the second read allocates as much again, which
            # would change what the next round's build finds in memory
            marks = [t for t in (_marks_time(_Loader(registry, resolve_relative), tree.yaml, clock)
                                 for _ in range(reps)) if t is not None]
            calls = _build_calls(tree, registry, limits, _Loader, _finish, resolve_relative)
            print(f"| {mix} | {tree.nodes:,} | {med[0] * 1e3:.1f} | {med[1] * 1e3:.1f} | {med[2] * 1e3:.1f} | "
                  f"{sum(med) * 1e3:.1f} | {med[1] * 1e6 / tree.nodes:.2f} | {calls / tree.nodes:.1f} | "
                  f"{f'{statistics.median(marks) * 1e3:.1f}' if marks else 'n/a'} |", flush=True)


def _marks_time(loader: Any, text: str, clock: Any) -> float | None:
    """The first read of a mark of freshly read data (None: this checkout reads marks eagerly)."""
    data = loader.parse_text(text, "<string>")
    try:
        object.__getattribute__(data, "key_marks")
        return None  # read with the data
    except AttributeError:
        pass
    gc.disable()
    try:
        start = clock()
        data.key_marks  # noqa: B018 - the first read is what is timed
        return clock() - start
    finally:
        gc.enable()


def _build_calls(tree: TreeText, registry: Any, limits: Any, loader_class: Any, finish: Any, resolve: Any) -> int:
    """Function calls (Python and C) the build makes, cold: a count no other process changes."""
    from bt_ros import expressions

    compiled = getattr(expressions, "_COMPILED", None)
    if compiled is not None and not WARM:
        compiled.clear()
    loader = loader_class(registry, resolve)
    loader.set_limits(limits)
    data = loader.parse_text(tree.yaml, "<string>")
    count = 0

    def counter(frame: Any, event: str, arg: Any) -> None:
        nonlocal count
        if event in ("call", "c_call"):
            count += 1

    sys.setprofile(counter)
    try:
        finish(loader, data, "<string>", (os.path.realpath("<string>"),))
    finally:
        sys.setprofile(None)
    return count


def profile(mix: str, size: int, same_exprs: bool) -> None:
    import cProfile
    import pstats

    tree = make_tree(mix, size, same_exprs)
    engine = BtRos()
    engine.check(tree)
    if engine.compiled is not None and not WARM:  # cold, like a timed load
        engine.compiled.clear()
    gc.collect()
    prof = cProfile.Profile()
    prof.enable()
    engine.load_string(tree.yaml)
    prof.disable()
    stats = pstats.Stats(prof, stream=sys.stdout)
    stats.sort_stats("tottime").print_stats(30)
    stats.sort_stats("cumulative").print_stats(30)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--sizes", default="1000,10000", help="approximate node counts (default 1000,10000)")
    parser.add_argument("--mixes", default=",".join(MIXES), help=f"comma list of {', '.join(MIXES)}")
    parser.add_argument("--reps", type=int, default=5, help="interleaved rounds (default 5)")
    parser.add_argument("--same-exprs", action="store_true", help="repeat one expression text instead of distinct ones")
    parser.add_argument("--compare", metavar="DIR", help="also time bt_ros from this checkout (worker process)")
    parser.add_argument("--no-btcpp", action="store_true", help="leave BehaviorTree.CPP out")
    parser.add_argument("--no-events", action="store_true", help="leave out the libyaml events floor")
    parser.add_argument("--profile", metavar="MIX", help="cProfile one bt_ros load of MIX at the largest size, then exit")
    parser.add_argument("--phases", action="store_true",
                        help="time bt_ros's parts alone (read YAML, build, free the YAML data), then exit")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu",
                        help="cpu: the process's CPU time (default; steady on a busy machine); wall: elapsed time")
    parser.add_argument("--warm", action="store_true",
                        help="keep compiled expressions from one load to the next (a reload of an unchanged text)")
    parser.add_argument("--worker", metavar="ROOT", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    global CLOCK, WARM
    CLOCK, WARM = args.clock, args.warm
    if args.worker:
        worker_main(args.worker)
        return 0
    sys.path.insert(0, str(HERE.parent))
    sizes = [int(s) for s in args.sizes.split(",") if s]
    mixes = [m for m in args.mixes.split(",") if m]
    for m in mixes:
        if m not in MIXES:
            parser.error(f"unknown mix {m!r}")
    if args.profile:
        profile(args.profile, max(sizes), args.same_exprs)
        return 0
    if args.phases:
        phases(mixes, sizes, args.reps, args.same_exprs)
        return 0

    import bt_ros

    sys.path.insert(0, str(HERE))
    from machine import cpu_model

    engines: dict[str, Any] = {"bt_ros": BtRos()}
    notes = []
    worker = None
    if args.compare:
        worker = Worker(args.compare)
        engines["bt_ros (compare)"] = worker
    if not args.no_events:
        try:
            engines[EVENTS] = YamlEvents()
        except ImportError:
            notes.append("PyYAML has no C parser here (libyaml): the events floor is left out")
    if not args.no_btcpp:
        try:
            engines["BT.CPP"] = BtCpp()
        except ImportError:
            notes.append("behaviortreepy is not installed (pip install .[bench]): BT.CPP left out")
    versions = f"bt_ros {getattr(bt_ros, '__version__', '?')}"
    try:
        from importlib.metadata import version

        versions += f" | behaviortreepy {version('behaviortreepy')}"
    except Exception:  # noqa: BLE001 - not installed
        pass
    print(f"Python {platform.python_implementation()} {platform.python_version()} | CPU: {cpu_model()} "
          f"({os.cpu_count()} cores) | {versions} | {args.reps} interleaved rounds, medians | {CLOCK} time | GC on"
          + (" | warm expression cache" if WARM else "")
          + (f" | compare: {args.compare}" if args.compare else "") + (" | same expressions" if args.same_exprs else ""))
    print()
    cols = list(engines)
    header = ["mix", "nodes"] + [f"{c} ms" for c in cols] + [f"{c} µs/node" for c in cols]
    if "BT.CPP" in engines:
        header += [f"{c} / BT.CPP" for c in cols if c != "BT.CPP"]
    if worker is not None:
        header.append("bt_ros / compare")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    worst: float | None = None
    try:
        for size in sizes:
            for mix in mixes:
                tree = make_tree(mix, size, args.same_exprs)
                times = run_row(engines, tree, args.reps)
                med = {c: statistics.median(v) for c, v in times.items()}
                print(f"{mix} {tree.nodes}: " + ", ".join(
                    f"{c} {min(v) * 1e3:.1f}-{max(v) * 1e3:.1f} ms" for c, v in times.items()), file=sys.stderr)
                row = [mix, f"{tree.nodes:,}"] + [f"{med[c] * 1e3:.1f}" for c in cols]
                row += [f"{med[c] * 1e6 / tree.nodes:.2f}" for c in cols]
                if "BT.CPP" in engines:
                    for c in cols:
                        if c != "BT.CPP":
                            row.append(f"{med[c] / med['BT.CPP']:.2f}×")
                    if size >= 10000:
                        ratio = med["bt_ros"] / med["BT.CPP"]
                        worst = ratio if worst is None else max(worst, ratio)
                if worker is not None:
                    row.append(f"{med['bt_ros'] / med['bt_ros (compare)']:.2f}×")
                print("| " + " | ".join(row) + " |", flush=True)
    finally:
        if worker is not None:
            worker.close()
    print()
    for note in notes:
        print(f"Note: {note}")
    if worst is not None:
        verdict = "met" if worst <= 3 else "NOT met"
        print(f"Target (bt_ros load ≤ 3× BT.CPP at ≥ 10,000 nodes): {verdict} (worst {worst:.2f}×)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

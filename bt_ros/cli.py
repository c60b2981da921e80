"""The ``bt_ros`` command: validate, show, draw and dry-run tree files without ROS; watch
and control running executors without the ``ros2`` CLI (list, status, start, stop,
reload, load)."""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from typing import Sequence

from bt_ros.clock import ManualClock, monotonic
from bt_ros.diagnostics import TreeLoadError
from bt_ros.display import render_dot, render_text, tick_record
from bt_ros.loader import LoadLimits, load_file
from bt_ros.node import Node
from bt_ros.status import FAILURE, RUNNING, SKIPPED, SUCCESS
from bt_ros.tree import Tree

EXIT_SUCCESS, EXIT_FAILURE, EXIT_USAGE, EXIT_RUNNING, EXIT_SKIPPED = 0, 1, 2, 3, 4


def _limits(libraries: Sequence[str] | None) -> LoadLimits:
    """Default limits, with the node libraries named by --library (for .xml trees)."""
    return LoadLimits(node_libraries=tuple(libraries or ()))


def _load(path: str, command: str, libraries: Sequence[str] | None = None) -> Tree | None:
    """The tree in ``path``, or None after saying on stderr why there is none to use."""
    try:
        tree = load_file(path, library=True, limits=_limits(libraries))
    except TreeLoadError as exc:
        for d in exc.errors + exc.warnings:
            print(d, file=sys.stderr)
        return None
    if tree is None:  # valid, but only subtrees for include: (what validate calls a library)
        print(f"{path}: a library of subtrees (for include:), with no 'root:' for 'bt_ros {command}' to use; "
              "include it from a tree file", file=sys.stderr)
        return None
    for d in tree.warnings:
        print(d, file=sys.stderr)
    return tree


def cmd_validate(args: argparse.Namespace) -> int:
    bad = 0
    for path in args.files:
        try:
            tree = load_file(path, library=True, limits=_limits(args.library))
        except TreeLoadError as exc:
            bad += 1
            for d in exc.errors + exc.warnings:
                print(d)
            n = len(exc.errors)
            print(f"{path}: INVALID ({n} error{'s' if n != 1 else ''})")
            continue
        if tree is None:
            print(f"{path}: OK (a library of subtrees, for include:)")
            continue
        for d in tree.warnings:
            print(d)
        ros = " (uses ROS leaves)" if tree.needs_ros() else ""
        n = len(tree.nodes)
        print(f"{path}: OK, {n} node{'s' if n != 1 else ''}{ros}")
    return EXIT_FAILURE if bad else EXIT_SUCCESS


def cmd_show(args: argparse.Namespace) -> int:
    tree = _load(args.file, args.command, args.library)
    if tree is None:
        return EXIT_FAILURE
    print(render_text(tree, unicode=not args.ascii))
    return EXIT_SUCCESS


def cmd_dot(args: argparse.Namespace) -> int:
    tree = _load(args.file, args.command, args.library)
    if tree is None:
        return EXIT_FAILURE
    sys.stdout.write(render_dot(tree))
    return EXIT_SUCCESS


def cmd_schema(args: argparse.Namespace) -> int:
    from bt_ros.registry import shipped_registry
    from bt_ros.schema import schema_text

    # The built-in and ROS kinds only: the shipped schema must not depend on installed plugins.
    text = schema_text(shipped_registry() if args.builtin else None)
    if args.output:
        try:
            with open(args.output, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as exc:
            print(f"bt_ros schema: cannot write {args.output}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_USAGE
    else:
        sys.stdout.write(text)
    return EXIT_SUCCESS


def cmd_tick(args: argparse.Namespace) -> int:
    tree = _load(args.file, args.command, args.library)
    if tree is None:
        return EXIT_FAILURE
    ros = tree.needs_ros()
    if ros:
        kinds = sorted({n.KIND for n in ros})
        print(
            f"{args.file}: this tree uses ROS leaves ({', '.join(kinds)}; first at {ros[0].path}); "
            "'bt_ros tick' runs trees without ROS only. Run it with the executor: "
            f"bt_executor --ros-args -p tree_file:={args.file}",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    manual = None if args.realtime else ManualClock()
    tree.bind(clock=monotonic if manual is None else manual, logger=logging.getLogger("bt_ros.tick"))
    ticked: list[str] = []
    halted: list[str] = []
    status = tree.status

    def on_tick(node: Node) -> None:
        ticked.append(node.path)

    def on_halt(node: Node) -> None:
        halted.append(node.path)

    with tree.traced(on_tick, on_halt):
        for i in range(1, args.ticks + 1):
            ticked.clear()
            halted.clear()
            status = tree.tick()
            if args.json:
                print(json.dumps(tick_record(tree, i, status, list(ticked), list(halted)), ensure_ascii=False), flush=True)
            else:
                running = ", ".join(n.path for n in tree.running_leaves())
                extra = f"  running: {running}" if running else ""
                if status is FAILURE:
                    cause = tree.failure()
                    if cause:
                        extra = f"  failed at {cause[0]}: {cause[1]}"
                print(f"tick {i}: {status.name}{extra}", flush=True)
            if status is not RUNNING:
                break
            if manual is None:
                time.sleep(args.period)
            else:
                manual.advance(args.period)
    if not args.json:
        print(render_text(tree, tree.statuses(), unicode=not args.ascii))
    if status is SUCCESS:
        return EXIT_SUCCESS
    if status is SKIPPED:
        return EXIT_SKIPPED
    return EXIT_FAILURE if status is FAILURE else EXIT_RUNNING


def cmd_demo(args: argparse.Namespace) -> int:
    from bt_ros.demo import run_demo

    return run_demo(headless=args.headless, speed=args.speed, timeout=args.timeout, tree=args.tree,
                    keep_logs=args.keep_logs, web=args.web)


def cmd_watch(args: argparse.Namespace) -> int:
    if args.replay:
        from bt_ros.recording.cli import watch_replay

        return watch_replay(args.replay, speed=args.speed, start=args.start, absolute=args.absolute)
    from bt_ros.watch import watch

    return watch(args.node, once=args.once, discovery_timeout=args.discovery_timeout)


def cmd_log(args: argparse.Namespace) -> int:
    if getattr(args, "btlog", None):
        from bt_ros.btcpp.btlog import cmd_btlog

        return cmd_btlog(args.file, args.btlog, args.load)
    from bt_ros.recording.cli import cmd_log as log

    return log(args.file)


def cmd_replay(args: argparse.Namespace) -> int:
    from bt_ros.recording.cli import cmd_replay as replay

    return replay(args.file, args.at, absolute=args.absolute, as_json=args.json)


def cmd_web(args: argparse.Namespace) -> int:
    from bt_ros.web.server import run_web

    return run_web(args.node or None, port=args.port, host=args.host, replay=args.replay)


def cmd_control(args: argparse.Namespace) -> int:
    """list, status, start, stop, reload, load: one line on stderr for anything that goes wrong."""
    from bt_ros import control

    try:
        if args.command == "list":
            return control.list_executors(timeout=args.timeout)
        if args.command == "status":
            return control.status(args.node, follow=args.follow, every_value=args.all, timeout=args.timeout)
        if args.command == "reload":
            return control.reload(args.node, timeout=args.timeout)
        if args.command == "load":
            return control.load(args.node, args.file, timeout=args.timeout)
        return control.trigger(args.command, args.node, timeout=args.timeout)
    except control.ControlError as exc:
        print(f"bt_ros {args.command}: {exc}", file=sys.stderr)
        return exc.code


def cmd_render(args: argparse.Namespace) -> int:
    import shutil
    import subprocess

    tree = _load(args.file, args.command, args.library)
    if tree is None:
        return EXIT_FAILURE
    fmt = os.path.splitext(args.output)[1].lstrip(".").lower()
    if fmt not in ("svg", "png", "pdf"):
        print(f"{args.output}: the output must end in .svg, .png or .pdf", file=sys.stderr)
        return EXIT_USAGE
    dot = shutil.which("dot")
    if dot is None:
        print("bt_ros render needs Graphviz's 'dot' program, which is not installed "
              "(Debian/Ubuntu: sudo apt install graphviz). 'bt_ros dot FILE' prints the DOT text without it.",
              file=sys.stderr)
        return EXIT_FAILURE
    done = subprocess.run([dot, f"-T{fmt}", "-o", args.output], input=render_dot(tree), text=True,
                          capture_output=True, timeout=60)
    if done.returncode != 0:
        print(f"dot failed: {done.stderr.strip()}", file=sys.stderr)
        return EXIT_FAILURE
    print(f"wrote {args.output}")
    return EXIT_SUCCESS


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bt_ros",
        description="Validate, show, draw and dry-run bt_ros behavior-tree files; watch and control running executors.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("validate", help="check tree files; exit 1 if any is invalid")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--library", action="append", default=[], metavar="FILE",
                   help="a node library for BehaviorTree.CPP .xml trees (custom node IDs -> bt_ros leaves); repeatable")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("show", help="print a tree as indented text (→ sequence, ? fallback, ⇒ parallel)")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--ascii", action="store_true", help="ASCII symbols only")
    p.add_argument("--library", action="append", default=[], metavar="FILE",
                   help="a node library for BehaviorTree.CPP .xml trees (custom node IDs -> bt_ros leaves); repeatable")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("dot", help="print a tree as Graphviz DOT")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--library", action="append", default=[], metavar="FILE",
                   help="a node library for BehaviorTree.CPP .xml trees (custom node IDs -> bt_ros leaves); repeatable")
    p.set_defaults(func=cmd_dot)

    p = sub.add_parser(
        "tick",
        help="run a tree that has no ROS leaves, on a simulated clock",
        description=(
            "Tick a tree (no ROS leaves) until its root finishes or N ticks pass. The clock "
            "advances --period seconds per tick without sleeping unless --realtime. Exit status: "
            "0 SUCCESS, 1 FAILURE or invalid file, 3 still RUNNING after N ticks, 4 SKIPPED (the root's _skipIf/_while)."
        ),
    )
    p.add_argument("file", metavar="FILE")
    p.add_argument("--ticks", type=_positive_int, default=100, metavar="N", help="at most N ticks (default 100)")
    p.add_argument("--period", type=_nonnegative_float, default=0.1, metavar="S", help="seconds per tick (default 0.1)")
    p.add_argument("--json", action="store_true", help="one JSON object per tick (see README)")
    p.add_argument("--realtime", action="store_true", help="sleep --period between ticks, use the wall clock")
    p.add_argument("--ascii", action="store_true", help="ASCII symbols only")
    p.add_argument("--library", action="append", default=[], metavar="FILE",
                   help="a node library for BehaviorTree.CPP .xml trees (custom node IDs -> bt_ros leaves); repeatable")
    p.set_defaults(func=cmd_tick)

    p = sub.add_parser("render", help="draw a tree as SVG/PNG/PDF with Graphviz")
    p.add_argument("file", metavar="FILE")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="tree.svg, tree.png or tree.pdf")
    p.add_argument("--library", action="append", default=[], metavar="FILE",
                   help="a node library for BehaviorTree.CPP .xml trees (custom node IDs -> bt_ros leaves); repeatable")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("convert", help="YAML tree -> BehaviorTree.CPP v4 XML (Groot2), or XML -> YAML",
                       description="Convert a tree between bt_ros YAML and BehaviorTree.CPP v4 XML (the input's "
                                   "extension decides). Exit 0 written, 1 the input does not load, 2 usage.")
    p.add_argument("file", metavar="IN")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="tree.xml or tree.yaml; - for stdout")
    p.add_argument("--library", action="append", default=[], metavar="FILE",
                   help="a node library for BehaviorTree.CPP .xml trees (custom node IDs -> bt_ros leaves); repeatable")
    p.set_defaults(func=lambda args: __import__("bt_ros.btcpp.export", fromlist=["cmd_convert"]).cmd_convert(args))

    p = sub.add_parser("demo", help="run the pick-and-place demo on the simulated robot")
    p.add_argument("--headless", action="store_true", help="status lines instead of the live view")
    p.add_argument("--speed", type=float, default=1.0, help="simulation speed-up (default 1)")
    p.add_argument("--timeout", type=float, default=180.0, help="give up after this many seconds")
    p.add_argument("--tree", default="package://bt_ros/trees/demo.yaml", help="the tree to run")
    p.add_argument("--keep-logs", action="store_true", help="keep the simulator's and executor's logs (says where)")
    p.add_argument("--web", action="store_true", help="also serve the live web view (bt_ros web) and print its address")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("watch", help="live view of a running executor (its ~/tree topic)")
    p.add_argument("node", nargs="?", metavar="NODE", help="executor node name, e.g. /bt_executor (default: the only one)")
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--discovery-timeout", type=float, default=8.0, metavar="S",
                   help="how long at most to look for executors when NODE is not given (default 8 s)")
    p.add_argument("--replay", metavar="FILE", help="step through a recording (bt_executor's record_file) instead")
    p.add_argument("--speed", type=_positive_float, default=1.0, help="--replay: playback speed (default 1)")
    p.add_argument("--from", dest="start", type=float, default=None, metavar="T",
                   help="--replay: start T seconds after the recording's start")
    p.add_argument("--absolute", action="store_true", help="--replay: T is ROS time, not seconds from the start")
    p.set_defaults(func=cmd_watch)

    p = sub.add_parser("log", help="summarise a recording: runs, failed leaves and reasons, action durations, "
                       "state transitions", description="Summarise a recording written by bt_executor's record_file.")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--btlog", metavar="OUT", help="instead, write one tree load of the recording as BehaviorTree.CPP's "
                   ".btlog (FileLogger2), which Groot2 replays")
    p.add_argument("--load", type=int, default=-1, metavar="N",
                   help="--btlog: which load (0 = first; default -1, the last)")
    p.set_defaults(func=cmd_log)

    p = sub.add_parser("replay", help="print the tree as it was at time T of a recording",
                       description="Print the tree of a recording as it was at T seconds after the recording's "
                       "start (or at ROS time T with --absolute), drawn as bt_ros watch draws it.")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--at", type=float, required=True, metavar="T", help="seconds from the start of the recording")
    p.add_argument("--absolute", action="store_true", help="T is ROS time (seconds), not seconds from the start")
    p.add_argument("--json", action="store_true", help="print the ~/tree JSON document instead")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("web", help="live view of running executors in the browser (or --replay a recording)",
                       description="Serve a page with the running executors' trees, live (Server-Sent Events), "
                       "or a recording's replay. Binds to 127.0.0.1 unless --host says otherwise; read-only.")
    p.add_argument("node", nargs="*", metavar="NODE", help="executors to show (default: every one found)")
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0 picks a free one)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--replay", metavar="FILE", help="show this recording with a timeline instead of live executors")
    p.set_defaults(func=cmd_web)

    def timeout_option(p: argparse.ArgumentParser) -> None:
        p.add_argument("--timeout", type=_positive_float, default=10.0, metavar="S",
                       help="give up after S seconds: finding the node, its answer, the load (default 10)")

    node_help = "executor node name, e.g. /bt_executor (default: the only one running)"
    p = sub.add_parser("list", help="list the executors on this ROS domain: name, root status, state, tree file",
                       description="List the executors on this ROS domain (found by their ~/tree topics; "
                       "discovery takes a few seconds). Exit 1 when there is none.")
    timeout_option(p)
    p.set_defaults(func=cmd_control)

    p = sub.add_parser("status", help="an executor's /diagnostics report (level, message, values)",
                       description="Print an executor's latest /diagnostics report: level, message and its values "
                       "(like ros2 topic echo /diagnostics, for one executor).")
    p.add_argument("node", nargs="?", metavar="NODE", help=node_help)
    p.add_argument("--follow", "-f", action="store_true", help="print each changed report until Ctrl-C")
    p.add_argument("--all", action="store_true", help="every value, node statuses included")
    timeout_option(p)
    p.set_defaults(func=cmd_control)

    for verb, text in (("start", "start (or resume) ticking: calls NODE/start"),
                       ("stop", "halt the tree (goals cancelled) and stop ticking: calls NODE/stop"),
                       ("reload", "re-read tree_file (after editing it) and wait for the outcome: calls NODE/reload")):
        p = sub.add_parser(verb, help=text, description=text + ". Exit 0 on success, 1 when the executor says no, "
                           "2 when it cannot be found or does not answer in time.")
        p.add_argument("node", nargs="?", metavar="NODE", help=node_help)
        timeout_option(p)
        p.set_defaults(func=cmd_control)

    p = sub.add_parser("load", help="load another tree file into a running executor and wait for the outcome",
                       description="Set NODE's tree_file parameter to FILE (made absolute) and wait until the tree "
                       "is loaded (exit 0: 'loaded FILE (N nodes)') or refused (exit 1, with the reason).")
    p.add_argument("node", nargs="?", metavar="NODE", help=node_help + "; may be left out with FILE alone")
    p.add_argument("file", metavar="FILE", help="tree file (a path, or package://PKG/path)")
    timeout_option(p)
    p.set_defaults(func=cmd_control)

    p = sub.add_parser("schema", help="print the JSON Schema of tree files (for editors)")
    p.add_argument("-o", "--output", metavar="FILE", help="write to FILE instead of stdout")
    p.add_argument("--builtin", action="store_true", help="built-in and ROS kinds only (no installed plugins)")
    p.set_defaults(func=cmd_schema)
    return parser


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError("must be at least 1")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError("must be a number > 0")
    return value


def _nonnegative_float(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError("must be a number >= 0")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="[%(levelname)s] %(message)s", stream=sys.stderr)
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. piped into head
        return EXIT_SUCCESS


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

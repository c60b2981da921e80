"""The executor's tree slot: which file may be loaded, loading it off the executor
thread, and swapping the loaded tree in.

Loading is the one unbounded thing an executor does on request (a huge file, an
include that is a FIFO nobody writes): it runs in a worker thread so the old tree
keeps ticking, reacting and cancelling meanwhile. Cheap checks (the name, the allowed
directories, that it is a regular file of sane size) are answered at once, so a bad
``tree_file`` is refused in the set_parameters reply. Only the executor thread touches
the trees; a worker only builds a new one and hands it over (:meth:`TreeSlot.poll`).
No ROS imports: the node wires the slot to its timers and parameters.
"""
from __future__ import annotations

import ctypes
import os
import stat
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from bt_ros.diagnostics import TreeLoadError
from bt_ros.loader import LoadLimits, load_file
from bt_ros.paths import PREFIX, PackagePathError, resolve_package_url
from bt_ros.tree import Tree
from bt_ros.tree_files import is_inside, path_problem
from bt_ros.yaml_source import MAX_BYTES

#: Largest tree file accepted (bytes): the loader's own limit, refused here before reading.
MAX_TREE_BYTES = MAX_BYTES
#: Loads that may be still running at once (superseded ones finish in the background).
MAX_WORKERS = 4
#: Seconds past the loader's own deadline after which a load is given up as stuck.
STUCK_GRACE = 2.0
DEFAULT_TIMEOUT = 5.0

@dataclass
class Outcome:
    """What one load produced: a tree, or the reasons it was refused."""

    path: str
    tree: Tree | None = None
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def reason(self) -> str:
        """One line for a set_parameters/service reply and /diagnostics."""
        shown = [shorten(e, 300) for e in self.errors[:5]]
        more = len(self.errors) - len(shown)
        tail = f" | ... and {more} more" if more > 0 else ""
        return f"tree_file {self.path!r}: {len(self.errors)} error(s): " + " | ".join(shown) + tail


def shorten(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters (an error that lists 10,000 state names)."""
    return text if len(text) <= limit else text[: limit - 20] + f"... ({len(text)} chars)"


def share_roots() -> list[str]:
    """The share/ directories ``package://`` URLs resolve into (ament prefixes, this
    Python environment, and the bt_ros checkout of an editable install)."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    roots = [os.path.join(p, "share") for p in prefixes]
    checkout = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if os.path.isfile(os.path.join(checkout, "package.xml")):
        roots.append(checkout)
    return list(dict.fromkeys(os.path.realpath(r) for r in roots if os.path.isdir(r)))


def default_allowed_dirs(start_file: str) -> list[str]:
    """The directory of the start-up tree file plus the package share directories."""
    dirs = []
    if start_file and not start_file.startswith(PREFIX) and not path_problem(start_file):
        dirs.append(os.path.dirname(os.path.realpath(start_file)))
    return list(dict.fromkeys(dirs + share_roots()))


def _within(real: str, dirs: Iterable[str]) -> bool:
    return any(is_inside(real, os.path.realpath(d)) for d in dirs)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_path(path: str, allowed_dirs: list[str] | None) -> str | None:
    """Why ``path`` cannot be loaded, found without reading it (None: try loading it).

    Only stat() is called: nothing here can block on a FIFO or read a large file.
    """
    if not path:
        return "the name is empty"
    if path_problem(path):
        return "the name holds control characters"
    target = path
    if path.startswith(PREFIX):
        try:
            target = resolve_package_url(path)
        except PackagePathError as exc:
            return f"file not found: {exc}"
    real = os.path.realpath(target)
    if allowed_dirs is not None and not _within(real, allowed_dirs):
        return f"outside allowed_tree_dirs ({', '.join(allowed_dirs) or 'none'})"
    try:
        info = os.stat(real)
    except FileNotFoundError:
        return "file not found"
    except OSError as exc:
        return f"cannot read it ({exc.strerror or type(exc).__name__})"
    if not stat.S_ISREG(info.st_mode):
        return f"{_kind(info.st_mode)}, not a regular file"
    if info.st_size > MAX_TREE_BYTES:
        return f"{info.st_size} bytes, more than the {MAX_TREE_BYTES} a tree file may have"
    return None


def load(path: str, allowed_dirs: list[str] | None, timeout_s: float, node_libraries: tuple[str, ...] = ()) -> Outcome:
    """Load one file; never raises (anything unexpected becomes a refusal naming it)."""
    limits = LoadLimits(allowed_dirs=None if allowed_dirs is None else tuple(allowed_dirs), timeout_s=timeout_s,
                        node_libraries=node_libraries)
    try:
        tree = load_file(path, limits=limits)
    except TreeLoadError as exc:
        return Outcome(path, errors=[str(d) for d in exc.errors] or ["refused"])
    except Exception as exc:  # noqa: BLE001 - a loader bug must refuse the tree, not kill the worker
        return Outcome(path, errors=[f"{path}: loading raised {type(exc).__name__}: {exc}"])
    if tree is None:
        return Outcome(path, errors=[f"{path}: no root: (a library file cannot be run)"])
    return Outcome(path, tree=tree, warnings=[str(w) for w in tree.warnings])


class _Job:
    def __init__(self, path: str, generation: int, allowed: list[str] | None, timeout_s: float,
                 node_libraries: tuple[str, ...] = ()) -> None:
        self.path, self.generation, self.node_libraries = path, generation, node_libraries
        self.started = time.monotonic()
        self.outcome: Outcome | None = None
        self.thread = threading.Thread(target=self._run, args=(allowed, timeout_s),
                                       name=f"bt_ros-load-{generation}", daemon=True)

    def _run(self, allowed: list[str] | None, timeout_s: float) -> None:
        try:
            with _responsive_gil():
                self.outcome = load(self.path, allowed, timeout_s, self.node_libraries)  # one reference assignment: atomic
        except Abandoned:
            pass

    def abandon(self) -> None:
        """Stop this load at its next Python instruction (a thread blocked in a system
        call, such as opening a FIFO, stops only when the call returns)."""
        ident = self.thread.ident
        if ident is not None and self.thread.is_alive():
            ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(ident), ctypes.py_object(Abandoned))


class Abandoned(BaseException):
    """Raised inside a load nobody waits for any more (superseded, given up, shutting
    down), so it stops taking CPU and the GIL from the executor thread. A
    BaseException, so the loader's own ``except Exception`` does not swallow it."""


#: GIL switch interval while a load runs: the executor thread waits at most this long
#: for the GIL after each call into rcl (CPython's default, 5 ms, made ticks and
#: shutdown crawl behind a big load).
LOADING_SWITCH_INTERVAL = 0.0005
_gil_lock = threading.Lock()
_gil_users = 0
_gil_saved = 0.005


@contextmanager
def _responsive_gil() -> Iterator[None]:
    global _gil_users, _gil_saved
    with _gil_lock:
        if _gil_users == 0:
            _gil_saved = sys.getswitchinterval()
            sys.setswitchinterval(min(_gil_saved, LOADING_SWITCH_INTERVAL))
        _gil_users += 1
    try:
        yield
    finally:
        with _gil_lock:
            _gil_users -= 1
            if _gil_users == 0:
                sys.setswitchinterval(_gil_saved)


class TreeSlot:
    """The running tree, the one waiting for the next tick boundary, and loads in flight."""

    def __init__(self, allowed_dirs: list[str] | None, timeout_s: float = DEFAULT_TIMEOUT) -> None:
        self.allowed_dirs = allowed_dirs
        self.timeout_s = timeout_s
        #: Node libraries for BehaviorTree.CPP .xml trees (the executor's node_libraries).
        self.node_libraries: tuple[str, ...] = ()
        self.tree: Tree | None = None
        self.path = ""
        #: Loaded and waiting for the next tick boundary to be swapped in.
        self.pending: tuple[Tree, str] | None = None
        self._job: _Job | None = None
        self._jobs: list[_Job] = []  # every worker still alive, superseded ones included
        self._generation = 0

    # -- loading -------------------------------------------------------------------
    def check(self, path: str) -> str | None:
        return check_path(path, self.allowed_dirs)

    def start(self, path: str) -> str | None:
        """Start loading ``path`` in a worker (superseding a load in flight); returns
        a refusal reason instead when the cheap checks or the worker limit say no."""
        problem = self.check(path)
        if problem is not None:
            return f"tree_file {path!r}: {problem}"
        self._jobs = [j for j in self._jobs if j.thread.is_alive()]
        if len(self._jobs) >= MAX_WORKERS:
            return f"tree_file {path!r}: {len(self._jobs)} earlier loads are still running; try again later"
        self._generation += 1
        job = _Job(path, self._generation, self.allowed_dirs, self.timeout_s, self.node_libraries)
        self._job = job
        self._jobs.append(job)
        job.thread.start()
        return None

    @property
    def loading(self) -> str | None:
        """The file being loaded (the newest request), if any."""
        return self._job.path if self._job is not None else None

    def poll(self) -> Outcome | None:
        """The outcome of the newest load once it is known (each outcome once)."""
        job = self._job
        if job is None:
            return None
        outcome = job.outcome
        if outcome is None:
            waited = time.monotonic() - job.started
            if waited <= self.timeout_s + STUCK_GRACE:
                return None
            job.abandon()
            outcome = Outcome(job.path, errors=[f"{job.path}: still loading after {waited:.1f} s (a file that never ends?); gave up"])
        self._job = None
        return outcome

    def load_now(self, path: str) -> Outcome:
        """Load synchronously, but bounded (start-up: nothing runs yet)."""
        problem = self.check(path)
        if problem is not None:
            return Outcome(path, errors=[f"{path}: {problem}"])
        if self.start(path) is not None:  # pragma: no cover - no worker runs at start-up
            return Outcome(path, errors=[f"{path}: could not start loading"])
        job = self._job
        assert job is not None
        job.thread.join(self.timeout_s + STUCK_GRACE)
        if job.outcome is None:
            job.started -= self.timeout_s + STUCK_GRACE + 1.0  # poll() gives up on it now
        outcome = self.poll()
        assert outcome is not None
        return outcome

    def abandon_all(self) -> None:
        """Stop every load still running (the node is shutting down)."""
        for job in self._jobs:
            job.abandon()
        self._job = None

    # -- swapping ------------------------------------------------------------------
    def install(self, tree: Tree, path: str, bind: Callable[[Tree], Any]) -> Tree | None:
        """Halt and unbind the running tree (its goals cancelled), bind ``tree``;
        returns the old tree."""
        old = self.tree
        if old is not None:
            try:
                old.halt()
            finally:
                old.unbind()
        bind(tree)
        self.tree, self.path = tree, path
        return old

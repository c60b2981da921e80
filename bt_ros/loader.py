"""Turns a YAML tree file into a :class:`~bt_ros.tree.Tree`, validating everything first.

The loader never stops at the first problem: it reports every error it can find,
each with file:line:column and the node's path, and builds a tree only when there
are none. Nothing here touches ROS; kinds that need ROS check their own fields
(message types, expressions) through the same :class:`~bt_ros.fields.Field` path.

File format (see README): optional ``blackboard:``, ``subtrees:``, ``include:``,
and a required ``root:``. A node is a mapping with exactly one key, its kind.

A node written the usual way with valid values is built on a fast path (per-kind tables
made once per load); every other node, and every problem, goes the general way, which
is what reports errors (see :meth:`_Loader.build`; ``FAST_PATH = False`` turns it off).
"""
from __future__ import annotations

import functools
import gc
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, TypeVar

from bt_ros.blackboard import refused as refused_value
from bt_ros.diagnostics import Diagnostic, TreeLoadError
from bt_ros.fields import ANY, BOOLEAN, INTEGER, MAPPING, NAME, NUMBER, STATUS, STATUS_LIST, STRING, Field, FieldError, check_key
from bt_ros.node import Node
from bt_ros.registry import Registry, default_registry
from bt_ros.spec import Category, ClassCheck, DirectCreate, NodeKind, Problem, no_problems, problems_of, writes_nothing
from bt_ros.suggest import did_you_mean
from bt_ros.tree import Tree
from bt_ros.tree_files import ReadProblem, is_inside, path_problem, read_text
from bt_ros.yaml_source import (
    NOWHERE,
    Budget,
    LoadTimeout,
    Mark,
    MarkedDict,
    MarkedList,
    NotATreeFile,
    YamlProblem,
    parse,
    plain,
    timeout_message,
)

TOP_LEVEL = ("blackboard", "subtrees", "include", "root")
#: Hard limits that keep loading bounded on hostile input.
MAX_NODES = 100_000
MAX_DEPTH = 200
MAX_INCLUDE_DEPTH = 32
#: Files one load may read (each file is read once however often it is included).
MAX_FILES = 1000
#: Where a problem about a whole file is reported (line 1: every diagnostic has a place).
_FILE_START = Mark(1, 1)
_BAD_NAME_CHARS = set("/[]\n\r\t")

Resolver = Callable[[str, str], str]
"""(path as written, directory of the including file) -> filesystem path."""


def resolve_relative(path: str, base_dir: str) -> str:
    """Default resolver: ``package://`` URLs, else paths relative to the naming file."""
    from bt_ros.paths import resolve

    return resolve(path, base_dir)


@dataclass(frozen=True)
class LoadLimits:
    """Where a load may read files from, and how long it may take.

    ``allowed_dirs``: None reads anywhere; else every file (the tree and each include,
    after ``os.path.realpath``) must be inside one of these directories.
    """

    allowed_dirs: tuple[str, ...] | None = None
    timeout_s: float = 5.0
    #: BehaviorTree.CPP node libraries for .xml trees (bt_ros.btcpp.library), after the bundled one.
    node_libraries: tuple[str, ...] = ()


_F = TypeVar("_F", bound=Callable[..., Any])


def _gc_paused(load: _F) -> _F:
    """Run a load with the cyclic garbage collector off, restoring it after.

    A load allocates many small containers that all stay alive; each collection
    then walks every one of them again (half of a large load's time was collections).
    Whatever a refused or finished load leaves behind is freed by reference counting,
    or by the next collection once the collector is back on.
    """
    @functools.wraps(load)
    def paused(*args: Any, **kwargs: Any) -> Any:
        was_on = gc.isenabled()
        gc.disable()
        try:
            return load(*args, **kwargs)
        finally:
            if was_on:
                gc.enable()
    return paused  # type: ignore[return-value]


class _MarkOf(tuple):
    """Where the value under ``key`` of a YAML container is, looked up when first needed.

    Why: the line scanner reads a file's marks only when one is asked for (issue 11,
    ``yaml_source.LazyMarks``), and a node built without a problem needs none; the
    loader hands this on instead of a mark wherever one is only for a message.
    (container, key), a tuple: made in C (``_mark_of``), thousands per load.
    """

    __slots__ = ()

    def get(self) -> Mark:
        container, key = self
        if type(container) is MarkedList:
            return container.item_mark(key)
        return container.value_mark(key)


class _KeyMarkOf(_MarkOf):
    """Where the key ``key`` of a YAML mapping is, looked up when first needed."""

    __slots__ = ()

    def get(self) -> Mark:
        container, key = self
        return container.key_mark(key)


_mark_of = tuple.__new__


def _resolved(mark: Mark | _MarkOf) -> Mark:
    return mark.get() if isinstance(mark, _MarkOf) else mark


class _OutOfTime(BaseException):
    """The load's deadline passed; unwinds the loader to report what it found so far.

    A BaseException, like KeyboardInterrupt, so that the ``except Exception`` guards
    around plugin code (a kind's parse/check/create) do not swallow it.
    """


@dataclass
class _Subtree:
    name: str
    body: Any
    mark: Mark | _MarkOf
    file: str
    broken: bool = False


@dataclass
class _Collected:
    """Everything gathered from one file and what it includes."""

    blackboard: dict[str, Any] = field(default_factory=dict)
    subtrees: dict[str, _Subtree] = field(default_factory=dict)


#: Field types whose values are plain data: never an expression that reads the blackboard.
_NAMELESS_TYPES = (STRING, NUMBER, INTEGER, BOOLEAN, STATUS, STATUS_LIST, MAPPING, ANY)
#: Entries of :attr:`_KindPlan.keys` that are not fields.
_NAME_KEY = object()
_STRUCTURE_KEY = object()
#: What the fast path returns when the general one must build the node instead.
_SLOW: Any = object()
_NO_NAMES: dict[int, str] = {}
_LEAF, _CONTROL = Category.LEAF, Category.CONTROL
_monotonic = time.monotonic
#: dict's own methods, called on MarkedDicts without an attribute lookup (MarkedDict has a
#: __getattr__, for its lazy marks, which makes every attribute of it slower to find).
_dict_items, _dict_get = dict.items, dict.get
#: Bodies that are one field's value (``wait: 2``, ``check: 'x > 1'``): what the YAML reader makes.
_SCALARS = (str, int, float, bool)
#: Whether :meth:`_Loader.build` may take its fast path (off: the general path only, for tests).
FAST_PATH = True


class _KindPlan:
    """One kind's tables for the loader's fast path, worked out once per load.

    ``keys`` maps every key a body of this kind may hold when all is well to a field's
    (argument, converter, does its value need plain(), may it read names) or to a marker
    (``name``, or the key that holds the children); any other key sends the node to the
    general path.
    """

    __slots__ = ("spec", "kind", "category", "keys", "required", "default_fields", "defaults", "check",
                 "writes", "construct", "bare", "needs_ros", "shorthand", "shorthand_given", "indexed", "trivial")

    def __init__(self, spec: NodeKind, kind: str) -> None:
        self.spec = spec
        self.kind = kind  # as written: an alias names its nodes kind_0, kind_1, ... too
        self.category = spec.category
        self.needs_ros = spec.needs_ros
        keys: dict[str, Any] = {"name": _NAME_KEY}
        if spec.category is Category.CONTROL:
            keys["children"] = _STRUCTURE_KEY
        elif spec.category is Category.DECORATOR:
            keys["child"] = _STRUCTURE_KEY
        for f in spec.fields:
            # a status list makes a new list of statuses from the marked list itself: no copy first
            needs_plain = not (type(f) is Field and f.type is STATUS_LIST)
            keys[f.name] = (f.argument or f.name, _converter(f), needs_plain,
                            not any(f.type is t for t in _NAMELESS_TYPES))
        self.keys = keys
        self.required = tuple(f.name for f in spec.fields if f.required)
        #: (field, argument, default) of each optional field with a default ...
        self.default_fields = tuple((f.name, f.argument or f.name, f.default) for f in spec.fields
                                    if not f.required and f.default is not None)
        #: ... and the values of a body that gives no field at all.
        self.defaults: dict[str, Any] = {}
        for _, argument, default in self.default_fields:
            self.defaults.setdefault(argument, default)
        #: The kind's check (None: it has none), the class's own when the spec wraps it.
        self.check = None if spec.check is no_problems else (
            spec.check.cls.check if type(spec.check) is ClassCheck else spec.check)
        self.writes = None if spec.writes is writes_nothing else spec.writes
        #: The class to call directly (a trusted class that keeps Node.create), else None.
        self.construct = spec.create.cls if type(spec.create) is DirectCreate else None
        #: Only the constructor to call: a bt_ros class that writes nothing, no ROS kind.
        self.bare = self.construct is not None and self.writes is None and not spec.needs_ros
        #: A bare leaf with nothing to convert or check when its body is empty (always_success: {}):
        #: its node is only ``construct(name)``, which _fast_children calls itself.
        self.trivial = (self.bare and spec.category is Category.LEAF and self.check is None
                        and not self.required and not self.defaults)
        self.shorthand = _shorthand(spec) if spec.category is Category.LEAF else None
        self.shorthand_given = (self.shorthand,)
        #: ``kind_0``, ``kind_1``, ...: default names of a control's children, made once.
        self.indexed: list[str] = []

    def indexed_name(self, index: int) -> str:
        """``kind_<index>``, the default name of a control's child, made once per index."""
        names = self.indexed
        if index < len(names):
            return names[index]
        names.extend(f"{self.kind}_{i}" for i in range(len(names), index + 1))
        return names[index]


def _plannable(spec: NodeKind) -> bool:
    """Whether the fast path may build this kind's nodes: not a structured kind, and a spec
    as the registry checks them (a registry subclass may hand out others)."""
    return (spec.parse is None and isinstance(spec.category, Category) and isinstance(spec.fields, tuple)
            and all(isinstance(f, Field) and f.name not in ("name", "children", "child") for f in spec.fields))


def _converter(f: Field) -> Callable[[Any], Any]:
    """The field's conversion: its type's alone when the Field adds no bound or choice."""
    if type(f) is Field and f.minimum is None and not f.special and not f.choices:
        return _statuses if f.type is STATUS_LIST else f.type.convert
    return f.convert


def _status_of() -> dict[str, Any]:
    """The statuses STATUS_LIST's own conversion gives for the usual spellings, asked once."""
    out = {}
    for text in ("RUNNING", "SUCCESS", "FAILURE", "running", "success", "failure"):
        try:
            out[text] = STATUS_LIST.convert([text])[0]
        except FieldError:  # pragma: no cover - a spelling fields.py refuses stays its to refuse
            pass
    return out


_STATUS_OF = _status_of()


def _statuses(value: Any) -> Any:
    """STATUS_LIST's conversion (``queue: [SUCCESS]``) without a Python call per status:
    a list of the usual spellings is looked up in C; anything else converts as always."""
    if type(value) is MarkedList or type(value) is list:
        try:
            return list(map(_STATUS_OF.__getitem__, value))
        except (KeyError, TypeError):  # another spelling, an unhashable item: the converter says
            pass
    return STATUS_LIST.convert(value)


class _Loader:
    def __init__(self, registry: Registry, resolve: Resolver) -> None:
        self.library = False
        self.registry = registry
        self.resolve = resolve
        self.problems: list[Diagnostic] = []
        self._seen: set[tuple[str, int, int, str]] = set()
        self.node_count = 0
        #: Names each expression reads: (names, the reading kind's locals, file, mark, path).
        self.reads: list[tuple[frozenset[str], frozenset[str], str, Mark | _MarkOf, str]] = []
        self.writes: set[str] = set()
        self.limits = LoadLimits()
        self.budget = Budget()
        self._allowed: tuple[str, ...] | None = None
        #: Each file's sections by realpath, collected once however often it is included.
        self._files: dict[str, _Collected] = {}
        self._files_read = 0
        #: Each kind's fields by name (by id of its spec, which the registry keeps alive).
        self._fields_of: dict[int, dict[str, Any]] = {}
        #: Each kind's fast-path plan by the key written (None: the general path builds it).
        self._plans: dict[str, _KindPlan | None] = {}
        #: "kind:" of every kind with a parse hook (see _reads_marks), once asked.
        self._structured: tuple[str, ...] | None = None
        self.fast = FAST_PATH

    # -- reporting ---------------------------------------------------------------
    def error(self, file: str, mark: Mark, message: str, path: str = "", severity: str = "error") -> None:
        key = (file, mark.line, mark.column, message)
        if key in self._seen:  # a subtree used twice reports its problems once
            return
        self._seen.add(key)
        self.problems.append(Diagnostic(file, mark.line, mark.column, message, path, severity))

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.problems if d.severity == "error"]

    # -- files ---------------------------------------------------------------------
    def set_limits(self, limits: LoadLimits) -> None:
        self.limits = limits
        # stop a little early: freeing what a big file built takes time too (0.2 s for 100k
        # YAML values here), and the whole load, refused or not, must end within the limit
        reserve = min(0.5, 0.1 * limits.timeout_s)
        self.budget = Budget(deadline=time.monotonic() + limits.timeout_s - reserve, timeout_s=limits.timeout_s)
        if limits.allowed_dirs is not None:
            self._allowed = tuple(os.path.realpath(d) for d in limits.allowed_dirs)

    def check_deadline(self, file: str, mark: Mark) -> None:
        """Called between files and for every node built: a load never runs unbounded."""
        if self.budget.deadline is not None and time.monotonic() > self.budget.deadline:
            self.error(file, mark if mark.line else _FILE_START, timeout_message(self.limits.timeout_s))
            raise _OutOfTime

    def refusal(self, path: str) -> str | None:
        """Why ``path`` may not be read at all (outside the allowed directories)."""
        if self._allowed is None:
            return None
        real = os.path.realpath(path)
        if any(is_inside(real, d) for d in self._allowed):
            return None
        return f"{path} is outside the directories trees may be read from (allowed_tree_dirs: {', '.join(self._allowed)})"

    def read_file(self, path: str, mark_in_parent: tuple[str, Mark] | None) -> Any:
        """Parse one file; problems with reading it are reported where it is named."""
        where = mark_in_parent or (path, _FILE_START)
        self.check_deadline(*where)
        refused = path_problem(path) or self.refusal(path)
        if refused:
            self.error(where[0], where[1], refused)
            return None
        self._files_read += 1
        if self._files_read > MAX_FILES:
            self.error(where[0], where[1], f"the tree reads more than {MAX_FILES} files (includes)")
            return None
        try:
            text = read_text(path)
        except ReadProblem as exc:
            if exc.mark is not None:
                self.error(path, exc.mark, exc.message)
            else:
                self.error(where[0], where[1], exc.message)
            return None
        return self.parse_text(text, path)

    def parse_text(self, text: str, file: str) -> Any:
        if file.lower().endswith(".xml"):  # BehaviorTree.CPP v4 XML: the same document, from bt_ros.btcpp
            from bt_ros.btcpp.importer import loader_document

            return loader_document(self, text, file)
        try:
            data, duplicates = parse(text, TOP_LEVEL, self.budget, marks=self._reads_marks(text))
        except NotATreeFile:
            self.error(file, _FILE_START, f"{file} is not a bt_ros tree file: a tree file is a mapping with 'root:' "
                                          "(and optionally blackboard, subtrees, include)")
            return None
        except LoadTimeout as exc:
            self.error(file, exc.mark, exc.message)
            raise _OutOfTime from None
        except YamlProblem as exc:
            self.error(file, exc.mark if exc.mark.line else _FILE_START, exc.message)
            return None
        for message, mark in duplicates:
            self.error(file, mark, message)
        return data

    def _reads_marks(self, text: str) -> bool:
        """Whether building the file will read its positions anyway: it names a kind with its
        own parse hook (state_machine), whose nodes the general path builds from marks. Then
        reading them lazily would read the text twice. (A kind it misses, quoted say, only
        costs that second read.)"""
        structured = self._structured
        if structured is None:
            registry = self.registry
            names = getattr(registry, "names", None)  # a registry-like object without it: none known
            structured = self._structured = tuple(
                f"{name}:" for name in (names() if callable(names) else ())
                if getattr(registry.get(name), "parse", None) is not None)
        return any(key in text for key in structured)

    def collect(self, data: Any, file: str, stack: tuple[str, ...], top: bool) -> tuple[_Collected, Any, Mark]:
        """Read the top-level sections of one file (and, recursively, its includes)."""
        out = _Collected()
        root_body: Any = None
        root_mark = NOWHERE
        if data is None:
            if top:
                self.error(file, _FILE_START, "the file is empty; it needs at least 'root:'")
            return out, None, NOWHERE
        if not isinstance(data, MarkedDict):
            self.error(file, getattr(data, "mark", Mark(1, 1)), "a tree file is a mapping with 'root:' (and optionally blackboard, subtrees, include)")
            return out, None, NOWHERE
        for key in data:
            if key not in TOP_LEVEL:
                self.error(file, data.key_mark(key), f"unknown top-level key {key!r}{_did_you_mean(key, TOP_LEVEL)}; expected one of {', '.join(TOP_LEVEL)}")
        for inc_path, inc_mark in self._include_list(data, file):
            sub = self._include(inc_path, inc_mark, file, stack)
            if sub is None:
                continue
            for key, value in sub.blackboard.items():
                out.blackboard.setdefault(key, value)
            for st in sub.subtrees.values():
                self._add_subtree(out, st, file, inc_mark)
        if "blackboard" in data:
            board = data["blackboard"]
            if board is None:
                pass
            elif not isinstance(board, MarkedDict):
                self.error(file, data.value_mark("blackboard"), "'blackboard' must be a mapping of key: initial value")
            else:
                for key, value in board.items():
                    try:
                        check_key(key)
                    except FieldError as exc:
                        self.error(file, board.key_mark(key), exc.message)
                        continue
                    bare = plain(value)
                    refusal = refused_value(key, bare)
                    if refusal is not None:  # over a bound the blackboard enforces (bt_ros.bounds)
                        self.error(file, board.value_mark(key), f"initial blackboard {refusal}")
                        continue
                    out.blackboard[key] = bare
        if "subtrees" in data:
            subs = data["subtrees"]
            if subs is None:
                pass
            elif not isinstance(subs, MarkedDict):
                self.error(file, data.value_mark("subtrees"), "'subtrees' must be a mapping of name: node")
            else:
                for name, body in subs.items():
                    problem = _name_problem(name)
                    if problem:
                        self.error(file, subs.key_mark(name), f"subtree name {problem}")
                        continue
                    self._add_subtree(out, _Subtree(name, body, _mark_of(_MarkOf, (subs, name)), file), file,
                                      _mark_of(_KeyMarkOf, (subs, name)))
        if "root" in data:
            root_body = data
            root_mark = NOWHERE  # data.key_mark("root"), read by _finish if it must say "no root node"
        elif top and not (self.library and out.subtrees):
            self.error(file, data.mark, "missing 'root:' (the node the tree starts from)")
        return out, root_body, root_mark

    def _include(self, inc_path: str, inc_mark: Mark, file: str, stack: tuple[str, ...]) -> _Collected | None:
        """The sections of one included file: read and collected once per load."""
        problem = path_problem(inc_path)
        if problem:
            self.error(file, inc_mark, f"include: {problem}")
            return None
        try:
            target = self.resolve(inc_path, os.path.dirname(os.path.abspath(file)))
            real = os.path.realpath(target)
        except Exception as exc:  # noqa: BLE001 - PackagePathError, or a custom resolver failing
            self.error(file, inc_mark, f"include: {exc}")
            return None
        if real in stack:
            chain = " -> ".join([*(os.path.basename(s) for s in stack), os.path.basename(real)])
            self.error(file, inc_mark, f"include cycle: {chain}")
            return None
        cached = self._files.get(real)
        if cached is not None:  # a diamond: b and c both include d
            return cached
        if len(stack) >= MAX_INCLUDE_DEPTH:
            self.error(file, inc_mark, f"includes nested deeper than {MAX_INCLUDE_DEPTH}")
            return None
        included = self.read_file(target, (file, inc_mark))
        if included is None:
            sub = _Collected()
        else:
            sub, _, _ = self.collect(included, target, (*stack, real), top=False)
        self._files[real] = sub
        return sub

    def _include_list(self, data: MarkedDict, file: str) -> list[tuple[str, Mark]]:
        if "include" not in data or data["include"] is None:
            return []
        inc = data["include"]
        if isinstance(inc, str):
            return [(inc, data.value_mark("include"))]
        if not isinstance(inc, MarkedList):
            self.error(file, data.value_mark("include"), "'include' must be a list of file paths")
            return []
        out = []
        for i, item in enumerate(inc):
            if isinstance(item, str) and item:
                out.append((item, inc.item_mark(i)))
            else:
                self.error(file, inc.item_mark(i), f"an include must be a file path, got {item!r}")
        return out

    def _add_subtree(self, out: _Collected, st: _Subtree, file: str, mark: Mark | _MarkOf) -> None:
        old = out.subtrees.get(st.name)
        if old is not None and old is not st:
            old_mark, st_mark = _resolved(old.mark), _resolved(st.mark)
            if (old.file, old_mark) != (st.file, st_mark):
                self.error(file, _resolved(mark), f"subtree {st.name!r} is defined twice ({old.file}:{old_mark.line} and {st.file}:{st_mark.line})")
                return
        out.subtrees[st.name] = st

    # -- nodes ---------------------------------------------------------------------
    def build(self, raw: Any, mark: Mark | _MarkOf, file: str, parent_path: str, index: int | None,
              subtrees: dict[str, _Subtree], expanding: tuple[str, ...], depth: int,
              default_name: str | None = None, exact_path: str | None = None) -> Node | None:
        """Build one node (and its children); None when it has errors (reported).

        ``exact_path`` replaces the usual parent/name path (state bodies: ``m[state]``).
        A node of a registered kind, in its kind's usual layout and with valid values, is
        built by :meth:`_build_fast`; every other node, and any with a problem, by
        :meth:`_build_general`, which reports every problem. ``mark`` may be a
        :class:`_MarkOf`, read only when a message or the general path needs it.
        """
        deadline = self.budget.deadline
        if deadline is not None and _monotonic() > deadline:
            self.check_deadline(file, _resolved(mark))  # reports the timeout and unwinds
        if depth > MAX_DEPTH:
            self.error(file, _resolved(mark), f"tree nested deeper than {MAX_DEPTH} levels", parent_path or "root")
            return None
        self.node_count += 1
        if self.node_count > MAX_NODES:
            if self.node_count == MAX_NODES + 1:
                self.error(file, _resolved(mark), f"tree has more than {MAX_NODES} nodes", parent_path or "root")
            return None
        if type(raw) is MarkedDict and len(raw) == 1:
            (kind, body), = _dict_items(raw)
            plan = self._plans.get(kind, _SLOW)
            if plan is _SLOW:
                plan = self._plan(kind)
            if plan is not None:
                node = self._build_fast(plan, raw, kind, body, file, parent_path, index, subtrees, expanding,
                                        depth, default_name, exact_path)
                if node is not _SLOW:
                    return node
            elif kind == "subtree" and self.fast:  # as the general path, which reads its mark first
                return self._subtree_use(body, _mark_of(_MarkOf, (raw, kind)), file, parent_path, index, subtrees,
                                         expanding, depth, default_name, exact_path)
        return self._build_general(raw, _resolved(mark), file, parent_path, index, subtrees, expanding, depth,
                                   default_name, exact_path)

    def _plan(self, kind: Any) -> _KindPlan | None:
        """The fast-path plan of the kind written ``kind`` (None: unknown, ``subtree``, or
        a structured kind, which the general path builds)."""
        spec = self.registry.get(kind) if isinstance(kind, str) else None
        plan = _KindPlan(spec, kind) if self.fast and spec is not None and _plannable(spec) else None
        self._plans[kind] = plan
        return plan

    def _build_fast(self, plan: _KindPlan, raw: MarkedDict, kind: str, body: Any, file: str,
                    parent_path: str, index: int | None, subtrees: dict[str, _Subtree],
                    expanding: tuple[str, ...], depth: int, default_name: str | None,
                    exact_path: str | None) -> Node | None:
        """:meth:`build` for a node whose body holds only its kind's keys, all valid.

        At the first thing that is not so it returns ``_SLOW`` before anything shows (an
        error, a read, a child built), and :meth:`_build_general` builds the node again
        and reports exactly what it always did. Errors found only once the children are
        built (two children named alike, a failing constructor) are reported here, with
        the general path's words.
        """
        category = plan.category
        options: MarkedDict | None = None
        kids: Any = ()
        shorthand: tuple[tuple[str, Any]] | None = None
        if category is _LEAF:
            if type(body) is MarkedDict:
                options = body
            elif type(body) in _SCALARS and plan.shorthand is not None:
                shorthand = ((plan.shorthand, body),)  # kind: value, as {field: value}
            elif body is not None:
                return _SLOW
        elif category is _CONTROL:
            if type(body) is MarkedList:
                kids = body
            elif type(body) is MarkedDict:
                options = body
                kids = _dict_get(body, "children")
                if type(kids) is not MarkedList:
                    return _SLOW
            else:
                return _SLOW
            if not kids:
                return _SLOW
        else:
            if type(body) is not MarkedDict or "child" not in body:
                return _SLOW
            options = body
            kids = None  # the one child under 'child:'
        if default_name:
            name = default_name
        elif index is None:
            name = kind
        else:
            indexed = plan.indexed
            name = indexed[index] if index < len(indexed) else plan.indexed_name(index)
        reads: list[tuple[frozenset[str], str]] | None = None
        if options or shorthand is not None:
            # the values the general path's _fields makes (converted, in the body's order, then
            # the defaults of the fields not given), or _SLOW at the first key that is not valid
            items: Any = _dict_items(options) if options else shorthand
            given: Any = options if options else plan.shorthand_given
            values = {}
            keys = plan.keys
            for key, raw_value in items:
                entry = keys.get(key)
                if entry is None:
                    return _SLOW  # an unknown key, or children under a leaf
                if entry is _STRUCTURE_KEY:
                    continue
                if entry is _NAME_KEY:
                    if type(raw_value) is not str or _name_problem(raw_value) is not None:
                        return _SLOW
                    name = raw_value
                    continue
                argument, convert, needs_plain, may_read = entry
                if needs_plain and isinstance(raw_value, (dict, list)):
                    raw_value = plain(raw_value)
                try:
                    value = convert(raw_value)
                except Exception:  # noqa: BLE001 - the general path converts it again and reports
                    return _SLOW
                values[argument] = value
                if may_read:
                    names = _names_of(value)
                    if names:
                        if reads is None:
                            reads = []
                        reads.append((names, key))
            for required in plan.required:
                if required not in given:
                    return _SLOW
            for field_name, argument, default in plan.default_fields:
                if field_name not in given:
                    values.setdefault(argument, default)
        elif plan.required:
            return _SLOW
        else:  # no options at all
            values = dict(plan.defaults) if plan.defaults else {}
        check = plan.check
        if check is not None:
            try:
                problems = check(values, 1 if kids is None else len(kids))
            except Exception:  # noqa: BLE001 - the general path checks again and reports
                return _SLOW
            if type(problems) is not list or problems:
                return _SLOW
        # -- from here on the node is built: nothing returns _SLOW any more
        path = exact_path or (f"{parent_path}/{name}" if parent_path else name)
        if reads is not None:
            locals_ = plan.spec.locals
            for names, key in reads:
                # where the value is (the shorthand: the body's own position), read if a warning needs it
                where = _mark_of(_MarkOf, (options, key) if options is not None else (raw, kind))
                self.reads.append((names, locals_, file, where, path))
        children: list[Node] = []
        if kids is None or kids:
            built = self._fast_children(body, kids, file, path, subtrees, expanding, depth)
            if built is None:
                return None
            children = built
        cls = plan.construct
        if plan.bare:  # a bt_ros class that writes nothing: only its constructor is left
            try:
                if category is _LEAF:  # no values (always_success: {}): a call without **{}
                    node = cls(name, **values) if values else cls(name)  # type: ignore[misc]
                elif category is _CONTROL:
                    node = cls(name, children, **values)  # type: ignore[call-arg,misc]
                else:
                    node = cls(name, children[0], **values)  # type: ignore[call-arg,misc]
            except Exception as exc:  # noqa: BLE001 - constructors must not crash loading
                self.error(file, raw.key_marks.get(kind, raw.mark), f"{kind} could not be created: {type(exc).__name__}: {exc}", path)
                return None
            node.path = path
            return node
        try:
            if cls is None:
                node = plan.spec.create(name, values, children)
            elif category is _LEAF:  # a bt_ros class: what Node.create would call
                node = cls(name, **values)
            elif category is _CONTROL:
                node = cls(name, children, **values)  # type: ignore[call-arg]
            else:
                node = cls(name, children[0], **values)  # type: ignore[call-arg]
            writes = None if plan.writes is None else plan.writes(values)
            if cls is None and not isinstance(node, Node):
                raise TypeError(f"create returned {type(node).__name__}, not a bt_ros Node")
        except Exception as exc:  # noqa: BLE001 - plugin constructors must not crash loading
            kmark = raw.key_marks.get(kind, raw.mark)
            self.error(file, kmark, f"{kind} could not be created: {type(exc).__name__}: {exc}", path)
            return None
        if plan.needs_ros and not node.NEEDS_ROS:  # Tree.needs_ros() asks the nodes
            node.NEEDS_ROS = True  # type: ignore[misc]  # this node only
        node.path = path
        if writes is not None:
            self.writes |= writes
        return node

    def _fast_children(self, body: Any, kids: Any, file: str, path: str, subtrees: dict[str, _Subtree],
                       expanding: tuple[str, ...], depth: int) -> list[Node] | None:
        """The children of a node on the fast path (None when one has errors, reported)."""
        if kids is None:  # a decorator's child
            child = self.build(body["child"], _mark_of(_MarkOf, (body, "child")), file, path, None, subtrees,
                               expanding, depth + 1)
            return None if child is None else [child]
        auto = _sibling_names(kids, subtrees) if subtrees else _NO_NAMES
        children: list[Node] = []
        seen: set[str] = set()
        ok = True
        build, build_fast, plans = self.build, self._build_fast, self._plans
        # build()'s steps inline for a child whose kind has a plan already (most children):
        # the same checks, in its order; a child that does not pass them all goes to build()
        child_depth = depth + 1
        inline = child_depth <= MAX_DEPTH
        deadline = self.budget.deadline
        append, seen_add = children.append, seen.add
        for i, child_raw in enumerate(kids):
            if inline and type(child_raw) is MarkedDict and len(child_raw) == 1:
                (kind, kind_body), = _dict_items(child_raw)
                plan = plans.get(kind)
                # the clock last, read once a node as build() reads it: a child that goes to
                # build() is timed there alone (one past the deadline is timed out there)
                if (plan is not None and self.node_count < MAX_NODES
                        and (deadline is None or _monotonic() <= deadline)):
                    self.node_count += 1
                    default = auto.get(i) if auto else None
                    if plan.trivial and (kind_body is None or (type(kind_body) is MarkedDict and not kind_body)):
                        # what _build_fast does for it, inline: the name, the constructor, the path
                        name = default
                        if not name:
                            indexed = plan.indexed
                            name = indexed[i] if i < len(indexed) else plan.indexed_name(i)
                        try:
                            child = plan.construct(name)  # type: ignore[misc]
                            child.path = f"{path}/{name}" if path else name
                        except Exception:  # noqa: BLE001 - _build_fast tries again and reports it
                            child = build_fast(plan, child_raw, kind, kind_body, file, path, i, subtrees,
                                               expanding, child_depth, default, None)
                    else:
                        child = build_fast(plan, child_raw, kind, kind_body, file, path, i, subtrees, expanding,
                                           child_depth, default, None)
                    if child is _SLOW:
                        child = self._build_general(child_raw, kids.item_mark(i), file, path, i, subtrees,
                                                    expanding, child_depth, default, None)
                else:
                    child = build(child_raw, _mark_of(_MarkOf, (kids, i)), file, path, i, subtrees, expanding,
                                  child_depth, auto.get(i) if auto else None)
            else:
                child = build(child_raw, _mark_of(_MarkOf, (kids, i)), file, path, i, subtrees, expanding,
                              child_depth, auto.get(i) if auto else None)
            if child is None:
                ok = False
                continue
            child_name = child.name
            if child_name in seen:
                self.error(file, kids.item_mark(i), f"two children of {path!r} are named {child_name!r}; sibling names must differ", path)
                ok = False
            seen_add(child_name)
            append(child)
        return children if ok else None

    def _build_general(self, raw: Any, mark: Mark, file: str, parent_path: str, index: int | None,
                       subtrees: dict[str, _Subtree], expanding: tuple[str, ...], depth: int,
                       default_name: str | None, exact_path: str | None) -> Node | None:
        """:meth:`build` for any node: every layout, every problem reported."""
        where = parent_path or "root"
        if not isinstance(raw, MarkedDict) or len(raw) != 1:
            self._bad_node_shape(raw, mark, file, where)
            return None
        kind, body = next(iter(raw.items()))
        kmark = raw.key_marks.get(kind, raw.mark)  # raw.key_mark(kind), raw.value_mark(kind), inline
        vmark = raw.value_marks.get(kind, kmark)
        if kind == "subtree":
            return self._subtree_use(body, vmark, file, parent_path, index, subtrees, expanding, depth,
                                     default_name, exact_path)
        spec = self.registry.get(kind) if isinstance(kind, str) else None
        if spec is None:
            hint = self.registry.suggest(kind)
            self.error(file, kmark, f"unknown node kind {kind!r}" + (f" (did you mean {hint!r}?)" if hint else ""), where)
            return None
        if spec.parse is not None:  # kinds with their own body layout (state_machine)
            if not isinstance(body, MarkedDict):
                self.error(file, vmark, f"{kind} takes a mapping", where)
                return None
            name = self._name(body, kind, index, file, where, default_name)
            path = exact_path or (f"{parent_path}/{name}" if parent_path else name)
            builder = NodeBuilder(self, file, path, subtrees, expanding, depth)
            try:
                node = spec.parse(builder, name, body, kmark)
                if node is not None and not isinstance(node, Node):
                    raise TypeError(f"parse returned {type(node).__name__}, not a bt_ros Node")
            except Exception as exc:  # noqa: BLE001
                self.error(file, kmark, f"{kind} could not be read: {type(exc).__name__}: {exc}", path)
                return None
            if node is not None:
                if spec.needs_ros and not node.NEEDS_ROS:
                    node.NEEDS_ROS = True  # type: ignore[misc]  # this node only
                node.path = path
            return node
        options, children_raw, child_marks = self._split_body(spec, kind, body, kmark, vmark, file, where)
        if options is None:
            return None
        name = self._name(options, kind, index, file, where, default_name)
        path = exact_path or (f"{parent_path}/{name}" if parent_path else name)
        values, ok = self._fields(spec, kind, options, file, path, kmark)
        if ok:  # combinations of fields, checked even when a child is broken
            try:
                problems = problems_of(spec.check(values, len(children_raw)))
            except Exception as exc:  # noqa: BLE001 - a plugin's check must not crash loading
                problems = [Problem(f"{kind} could not check its fields: {type(exc).__name__}: {exc}")]
            for problem in problems:
                if problem.field is not None:
                    where_ = _mark_inside(options, problem.field, problem.inner) if problem.field in options else kmark
                    self.error(file, where_, f"{problem.field!r}: {problem.message}", path)
                else:
                    self.error(file, kmark, problem.message, path)
                ok = False
        control = spec.category is Category.CONTROL
        auto = _sibling_names(children_raw, subtrees) if control else {}
        children: list[Node] = []
        names: dict[str, Mark] = {}
        for i, child_raw in enumerate(children_raw):
            cmark = child_marks[i]
            child = self.build(child_raw, cmark, file, path, i if control else None,
                               subtrees, expanding, depth + 1, default_name=auto.get(i))
            if child is None:
                ok = False
                continue
            if child.name in names:
                self.error(file, cmark, f"two children of {path!r} are named {child.name!r}; sibling names must differ", path)
                ok = False
            names[child.name] = cmark
            children.append(child)
        if not ok:
            return None
        try:
            node = spec.create(name, values, children)
            writes = spec.writes(values)
            if not isinstance(node, Node):
                raise TypeError(f"create returned {type(node).__name__}, not a bt_ros Node")
        except Exception as exc:  # noqa: BLE001 - plugin constructors must not crash loading
            self.error(file, kmark, f"{kind} could not be created: {type(exc).__name__}: {exc}", path)
            return None
        if spec.needs_ros and not node.NEEDS_ROS:  # Tree.needs_ros() asks the nodes
            node.NEEDS_ROS = True  # type: ignore[misc]  # this node only
        node.path = path
        self.writes |= writes
        return node

    def _bad_node_shape(self, raw: Any, mark: Mark, file: str, where: str) -> None:
        if isinstance(raw, MarkedDict) and raw:
            keys = ", ".join(repr(k) for k in raw)
            hint = ""
            if "name" in raw or "children" in raw or "child" in raw:
                hint = " (options such as name/children/child go inside the kind's mapping, indented under it)"
            self.error(file, raw.mark, f"a node is a mapping with exactly one key, its kind; this one has {keys}{hint}", where)
        elif isinstance(raw, str) and self.registry.get(raw):
            self.error(file, mark, f"{raw!r} must be written as a mapping: {{{raw}: ...}}", where)
        else:
            self.error(file, getattr(raw, "mark", mark), f"expected a node (a mapping with one key, its kind, e.g. {{sequence: [...]}}), got {_kind_of(raw)}", where)

    def _split_body(self, spec: NodeKind, kind: str, body: Any, kmark: Mark, vmark: Mark,
                    file: str, where: str) -> tuple[MarkedDict | None, list[Any], list[Mark]]:
        """Split a node's body into its options and its children's YAML."""
        category = spec.category
        if category is Category.CONTROL:
            if isinstance(body, MarkedList) and not body:
                self.error(file, vmark, f"{kind} needs a non-empty list of children", where)
                return None, [], []
            if isinstance(body, MarkedList):
                opts = MarkedDict()
                opts.mark = vmark
                return opts, list(body), [body.item_mark(i) for i in range(len(body))]
            if isinstance(body, MarkedDict):
                if "children" not in body:
                    self.error(file, kmark, f"{kind} needs 'children:' (a list of nodes), or write the list directly under {kind}:", where)
                    return None, [], []
                kids = body["children"]
                if not isinstance(kids, MarkedList) or not kids:
                    self.error(file, body.value_mark("children"), f"'children' of {kind} must be a non-empty list of nodes", where)
                    return None, [], []
                if "child" in body:
                    self.error(file, body.key_mark("child"), f"{kind} takes 'children', not 'child'", where)
                    return None, [], []
                opts = _without(body, "children")
                return opts, list(kids), [kids.item_mark(i) for i in range(len(kids))]
            self.error(file, vmark, f"{kind} takes a list of children, or a mapping with 'children:'", where)
            return None, [], []
        if isinstance(body, MarkedList) and not body:
            self.error(file, vmark, f"{kind} needs a non-empty list of children", where)
            return None, [], []
        if category is Category.DECORATOR:
            if not isinstance(body, MarkedDict):
                self.error(file, vmark, f"{kind} is a decorator: it takes a mapping with its options and 'child:' (exactly one node)", where)
                return None, [], []
            if "children" in body:
                kids = body["children"]
                count = len(kids) if isinstance(kids, list) else "a non-list of"
                self.error(file, body.key_mark("children"), f"{kind} is a decorator and takes exactly one child under 'child:', got 'children' with {count} entries", where)
                return None, [], []
            if "child" not in body:
                self.error(file, kmark, f"{kind} needs 'child:' (exactly one node)", where)
                return None, [], []
            return _without(body, "child"), [body["child"]], [body.value_mark("child")]
        # leaves
        if body is None:
            opts = MarkedDict()
            opts.mark = vmark
            return opts, [], []
        if isinstance(body, MarkedDict):
            for key in ("children", "child"):
                if key in body:
                    self.error(file, body.key_mark(key), f"{kind} is a leaf and takes no children", where)
                    return None, [], []
            return body, [], []
        shorthand = _shorthand(spec)
        if shorthand is not None and not isinstance(body, MarkedList):
            opts = MarkedDict()
            opts.mark = vmark
            opts[shorthand] = body
            opts.key_marks[shorthand] = vmark
            opts.value_marks[shorthand] = vmark
            return opts, [], []
        self.error(file, vmark, f"{kind} takes a mapping of its fields, got {_kind_of(body)}", where)
        return None, [], []

    def _name(self, options: MarkedDict, kind: str, index: int | None, file: str, where: str,
              default_name: str | None) -> str:
        fallback = default_name or (kind if index is None else f"{kind}_{index}")
        if "name" not in options:
            return fallback
        raw = options["name"]
        try:
            name = NAME.convert(raw)
        except FieldError as exc:
            self.error(file, options.value_mark("name"), f"'name': {exc.message}", where)
            return fallback
        problem = _name_problem(name)
        if problem:
            self.error(file, options.value_mark("name"), f"node name {problem}", where)
            return fallback
        return name

    def _fields(self, kind_spec: NodeKind, kind: str, options: MarkedDict, file: str, path: str,
                kmark: Mark) -> tuple[dict[str, Any], bool]:
        values: dict[str, Any] = {}
        ok = True
        by_name = self._fields_of.get(id(kind_spec))
        if by_name is None:
            by_name = self._fields_of[id(kind_spec)] = {f.name: f for f in kind_spec.fields}
        for key in options:
            if key == "name":
                continue
            spec = by_name.get(key)
            if spec is None:
                allowed = sorted(by_name) + ["name"]
                self.error(file, options.key_mark(key), f"{kind} has no field {key!r}{_did_you_mean(key, allowed)} (fields: {', '.join(allowed)})", path)
                ok = False
                continue
            try:
                value = spec.convert(plain(options[key]))
            except FieldError as exc:
                self.error(file, _column(options.value_mark(key), exc.column), f"{key!r}: {exc.message}", path)
                ok = False
                continue
            values[spec.argument or spec.name] = value
            names = _names_of(value)
            if names:
                self.reads.append((names, kind_spec.locals, file, options.value_mark(key), path))
        for spec in kind_spec.fields:
            if spec.required and spec.name not in options:
                self.error(file, kmark, f"{kind} needs {spec.name!r}" + (f" ({spec.doc})" if spec.doc else ""), path)
                ok = False
            elif spec.name not in options and spec.default is not None:
                values.setdefault(spec.argument or spec.name, spec.default)
        return values, ok

    def _subtree_use(self, body: Any, vmark: Mark | _MarkOf, file: str, parent_path: str,
                     index: int | None, subtrees: dict[str, _Subtree], expanding: tuple[str, ...],
                     depth: int, default_name: str | None = None, exact_path: str | None = None) -> Node | None:
        """A ``subtree:`` node (``vmark``: where its body is, read only for a message)."""
        where = parent_path or "root"
        name_override = None
        if isinstance(body, MarkedDict):
            unknown = [k for k in body if k not in ("tree", "name")]
            if unknown or "tree" not in body:
                self.error(file, _resolved(vmark), "subtree takes a name (subtree: NAME) or a mapping {tree: NAME, name: ...}", where)
                return None
            target = body["tree"]
            name_override = body.get("name")
            if name_override is not None and (not isinstance(name_override, str) or _name_problem(name_override)):
                self.error(file, body.value_mark("name"), f"invalid node name {name_override!r}", where)
                return None
        else:
            target = body
        if not isinstance(target, str):
            self.error(file, _resolved(vmark), f"subtree needs the name of a tree under 'subtrees:', got {_kind_of(target)}", where)
            return None
        st = subtrees.get(target)
        if st is None:
            known = sorted(subtrees)
            hint = _did_you_mean(target, known)
            listing = f" (defined: {', '.join(known)})" if known else " (this file defines no subtrees)"
            self.error(file, _resolved(vmark), f"unknown subtree {target!r}{hint}{listing}", where)
            return None
        if target in expanding:
            chain = " -> ".join([*expanding[expanding.index(target):], target])
            self.error(file, _resolved(vmark), f"subtree cycle: {chain}", where)
            return None
        if st.broken:
            return None
        display = name_override or default_name or target
        return self.build(st.body, st.mark, st.file, parent_path, index, subtrees,
                          (*expanding, target), depth + 1, default_name=display, exact_path=exact_path)

    def read_warnings(self, blackboard: dict[str, Any]) -> None:
        """Warn about names no blackboard value and no local of the reading kind provides.

        Each expression is checked against its own kind's locals (``msg`` exists in a
        ``condition``, not in a ``check``), not against the union of every kind's.
        """
        known = set(blackboard) | self.writes
        for names, locals_, file, mark, path in self.reads:
            if names <= known:  # the usual case: nothing to warn about
                continue
            for name in sorted(names - known - locals_):
                hint = _did_you_mean(name, known | locals_)
                self.error(file, _resolved(mark), f"reads {name!r}, which is not on the initial blackboard and no node writes it{hint}", path, "warning")


class NodeBuilder:
    """What a structured node kind's ``parse`` hook may use: build child nodes from YAML,
    convert fields, and report problems at positions in the file."""

    def __init__(self, loader: _Loader, file: str, path: str, subtrees: dict[str, _Subtree],
                 expanding: tuple[str, ...], depth: int) -> None:
        self._loader, self.file, self.path = loader, file, path
        self._subtrees, self._expanding, self._depth = subtrees, expanding, depth

    def error(self, mark: Mark, message: str) -> None:
        self._loader.error(self.file, mark, message, self.path)

    def warning(self, mark: Mark, message: str) -> None:
        self._loader.error(self.file, mark, message, self.path, "warning")

    def child(self, raw: Any, mark: Mark, default_name: str, exact_path: str | None = None) -> Node | None:
        """Build a node found inside this one's body (None when it had errors)."""
        return self._loader.build(raw, mark, self.file, self.path, None, self._subtrees, self._expanding,
                                  self._depth + 1, default_name=default_name, exact_path=exact_path)

    def convert(self, spec: Any, container: MarkedDict, key: str) -> tuple[bool, Any]:
        """Convert ``container[key]`` with a Field; (ok, value), errors reported."""
        try:
            return True, spec.convert(plain(container[key]))
        except FieldError as exc:
            self.error(_column(container.value_mark(key), exc.column), f"{key!r}: {exc.message}")
            return False, None

    def unknown_keys(self, container: MarkedDict, allowed: tuple[str, ...], what: str) -> bool:
        ok = True
        for key in container:
            if key not in allowed:
                self.error(container.key_mark(key), f"{what} has no key {key!r}{_did_you_mean(key, allowed)} (keys: {', '.join(allowed)})")
                ok = False
        return ok


@_gc_paused
def load_file(path: str, registry: Registry | None = None, resolve: Resolver | None = None,
              library: bool = False, limits: LoadLimits | None = None) -> Tree | None:
    """Load and validate a tree file; raises :class:`TreeLoadError` with every error.

    With ``library=True`` a file without ``root:`` (one meant to be included) is
    accepted: its subtrees are validated and None is returned. ``limits`` bounds
    where files may be read from and how long loading may take (5 s by default).
    Nothing but TreeLoadError escapes, whatever the file holds.
    """
    loader = _Loader(registry or default_registry(), resolve or resolve_relative)
    loader.library = library
    loader.set_limits(limits or LoadLimits())
    shown = _printable(path)
    try:
        problem = path_problem(path)
        if problem:
            raise TreeLoadError([Diagnostic(shown, 1, 1, f"tree file path: {problem}")])
        if path.startswith("package://"):
            from bt_ros.paths import PackagePathError, resolve_package_url

            try:
                path = resolve_package_url(path)
            except PackagePathError as exc:
                raise TreeLoadError([Diagnostic(path, 1, 1, str(exc))]) from None
        real = os.path.realpath(path)
        data = loader.read_file(path, None)
        return _finish(loader, data, path, (real,))
    except TreeLoadError:
        raise
    except _OutOfTime:
        raise TreeLoadError(loader.errors, _warnings(loader)) from None
    except Exception as exc:  # noqa: BLE001 - hostile input must never become a traceback
        raise _unexpected(loader, shown, exc) from None


@_gc_paused
def load_string(text: str, filename: str = "<string>", registry: Registry | None = None,
                resolve: Resolver | None = None, limits: LoadLimits | None = None) -> Tree:
    """Like :func:`load_file` for text; includes are relative to the working directory."""
    loader = _Loader(registry or default_registry(), resolve or resolve_relative)
    loader.set_limits(limits or LoadLimits())
    try:
        data = loader.parse_text(text, filename)
        tree = _finish(loader, data, filename, (os.path.realpath(filename),))
    except TreeLoadError:
        raise
    except _OutOfTime:
        raise TreeLoadError(loader.errors, _warnings(loader)) from None
    except Exception as exc:  # noqa: BLE001 - hostile input must never become a traceback
        raise _unexpected(loader, _printable(filename), exc) from None
    assert tree is not None  # library=False: _finish raises instead of returning None
    return tree


def _warnings(loader: _Loader) -> list[Diagnostic]:
    return [d for d in loader.problems if d.severity == "warning"]


def _unexpected(loader: _Loader, file: str, exc: BaseException) -> TreeLoadError:
    """A bug or an unforeseen input, reported as a diagnostic instead of a traceback."""
    if isinstance(exc, RecursionError):
        message = "the tree is nested too deeply to load"
    elif isinstance(exc, MemoryError):
        message = "the tree is too large to load (out of memory)"
    else:
        message = f"could not load the tree: {type(exc).__name__}: {str(exc)[:200]} (please report this)"
    return TreeLoadError([*loader.errors, Diagnostic(file, 1, 1, message)], _warnings(loader))


def _printable(path: str) -> str:
    """A path for messages, with control characters escaped (a NUL cannot be printed)."""
    return "".join(ch if ord(ch) >= 32 and ord(ch) != 127 else f"\\x{ord(ch):02x}" for ch in path)


def _finish(loader: _Loader, data: Any, file: str, stack: tuple[str, ...]) -> Tree | None:
    if data is None and loader.errors:
        raise TreeLoadError(loader.errors)
    collected, root_holder, root_mark = loader.collect(data, file, stack, top=True)
    # Validate every subtree definition once on its own, so unused ones are checked
    # too and a broken one is reported at its definition, not at every use.
    for st in collected.subtrees.values():
        before = len(loader.errors)
        loader.build(st.body, st.mark, st.file, "", None, collected.subtrees, (st.name,), 0, default_name=st.name)
        st.broken = len(loader.errors) > before
    root = None
    if isinstance(root_holder, MarkedDict):
        root = loader.build(root_holder["root"], _mark_of(_MarkOf, (root_holder, "root")), file, "", None,
                            collected.subtrees, (), 0)
    loader.read_warnings(collected.blackboard)
    errors = loader.errors
    warnings = [d for d in loader.problems if d.severity == "warning"]
    if root is None and not errors and loader.library and root_holder is None:
        return None  # a library file: its subtrees were all valid
    if errors or root is None:
        if not errors:
            if isinstance(root_holder, MarkedDict):
                root_mark = root_holder.key_mark("root")
            errors = [Diagnostic(file, root_mark.line, root_mark.column, "no root node")]
        raise TreeLoadError(errors, warnings)
    return Tree(root, collected.blackboard, source=file, warnings=warnings)


# -- helpers -----------------------------------------------------------------------
#: The one did-you-mean rule (bt_ros.suggest), under the name this module has used.
_did_you_mean = did_you_mean


def _name_problem(name: Any) -> str | None:
    if not isinstance(name, str) or not name.strip():
        return f"{name!r} must be a non-empty string"
    if _BAD_NAME_CHARS & set(name):
        return f"{name!r} may not contain '/', '[', ']' or line breaks (they separate status paths)"
    if len(name) > 100:
        return f"{name[:20]!r}... is longer than 100 characters"
    return None


def _without(body: MarkedDict, key: str) -> MarkedDict:
    out = MarkedDict()
    out.mark = body.mark
    for k, v in body.items():
        if k != key:
            out[k] = v
            out.key_marks[k] = body.key_mark(k)
            out.value_marks[k] = body.value_mark(k)
    return out


def _mark_inside(options: MarkedDict, field: str, inner: tuple) -> Mark:
    """The position of ``options[field][inner[0]][inner[1]]...``, as deep as it exists."""
    mark = options.value_mark(field)
    container: Any = options.get(field)
    for i, step in enumerate(inner):
        last = i == len(inner) - 1
        if isinstance(container, MarkedDict) and step in container:
            mark = container.key_mark(step) if last else container.value_mark(step)
            container = container[step]
        elif isinstance(container, MarkedList) and isinstance(step, int) and 0 <= step < len(container):
            mark = container.item_mark(step)
            container = container[step]
        else:
            break
    return mark


def _shorthand(spec: NodeKind) -> str | None:
    """A leaf with exactly one required field may be written ``kind: value``."""
    required = [f.name for f in spec.fields if f.required]
    return required[0] if len(required) == 1 else None


def _explicit_name(raw: Any) -> str | None:
    """The ``name:`` a node's YAML gives it, if any (``{kind: {name: ...}}``)."""
    if isinstance(raw, MarkedDict) and len(raw) == 1:
        body = next(iter(raw.values()))
        if isinstance(body, MarkedDict) and isinstance(body.get("name"), str):
            return body["name"]
    return None


def _sibling_names(children_raw: list[Any], subtrees: dict[str, _Subtree]) -> dict[int, str]:
    """Names for repeated unnamed uses of one subtree among siblings: pick, pick_2, pick_3.

    The first use keeps the subtree's name; each later one gets the next ``_N`` that
    no sibling's explicit ``name:`` takes. Uses whose subtree root names itself keep
    that name (and two of them are refused, like any two children named alike).
    """
    if not any(isinstance(raw, MarkedDict) and "subtree" in raw for raw in children_raw):
        return {}  # no use of a subtree among them: nothing to name (the common case)
    targets: list[tuple[int, str]] = []
    taken: set[str] = set()
    for i, raw in enumerate(children_raw):
        explicit = _explicit_name(raw)
        if explicit is not None:
            taken.add(explicit)
            continue
        if not (isinstance(raw, MarkedDict) and len(raw) == 1 and "subtree" in raw):
            continue
        body = raw["subtree"]
        target = body.get("tree") if isinstance(body, MarkedDict) else body
        st = subtrees.get(target) if isinstance(target, str) else None
        if st is not None and _explicit_name(st.body) is None:
            targets.append((i, target))  # type: ignore[arg-type]
    counts: dict[str, int] = {}
    for _, target in targets:
        counts[target] = counts.get(target, 0) + 1
    out: dict[int, str] = {}
    for i, target in targets:
        if counts[target] < 2 and target not in taken:
            continue
        name, n = target, 1
        while name in taken:
            n += 1
            name = f"{target}_{n}"
        taken.add(name)
        out[i] = name
    return out


def _column(mark: Mark, offset: int | None) -> Mark:
    """Point inside a one-line scalar when the problem's offset is known."""
    if offset is None or mark.style not in (None, "'", '"'):
        return mark
    return Mark(mark.line, mark.column + offset + (1 if mark.style else 0), mark.style)


def _names_of(value: Any) -> frozenset[str]:
    """The blackboard names a converted value reads (an expression's, a mapping's values')."""
    if value.__class__ is not dict:  # a plain dict has no .names: skip the failing lookup
        names = getattr(value, "names", None)
        if isinstance(names, frozenset):
            return names
        if not isinstance(value, dict):
            return _NO_READS
    out = _NO_READS
    for item in value.values():
        names = _names_of(item)
        if names:
            out = out | names if out else names
    return out


_NO_READS: frozenset[str] = frozenset()


def _kind_of(value: Any) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, MarkedDict):
        return "a mapping"
    if isinstance(value, MarkedList):
        return "a list"
    return f"{type(value).__name__} {value!r}"



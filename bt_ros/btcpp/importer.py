"""BehaviorTree.CPP v4 XML -> the tree document the YAML loader builds from a YAML file.

The result is made of :class:`~bt_ros.yaml_source.MarkedDict`/``MarkedList`` with marks
pointing into the XML, so :mod:`bt_ros.loader`'s one build-and-check path turns it into
a :class:`~bt_ros.tree.Tree` and every field error keeps its file:line:column. The
document is also what ``bt_ros convert tree.xml -o tree.yaml`` writes, so it stays a
readable bt_ros tree: ``subtrees:`` (one per ``<BehaviorTree>``), ``root: {subtree:
MAIN}``, and ``blackboard:`` for literal subtree remappings.

Blackboards. BT.CPP gives every SubTree its own blackboard, connected to its parent's
only through the ports of the ``<SubTree>`` element (``inner="{outer}"``, a literal, or
``_autoremap="true"``); bt_ros has one blackboard per tree. The import keeps BT.CPP's
meaning by renaming: in a subtree instance, a remapped key becomes the parent's key, an
autoremapped key keeps its name, and any other key is private to the instance
(``<Subtree>_<n>__<key>``); ``{@key}`` is the root blackboard's ``key``. An instance
whose keys all keep their names uses the subtree as defined; others get their own
renamed copy (``ID__2``). A literal remapping is an initial blackboard value of the
instance's private key.

API: :func:`xml_document` (path or text -> document, diagnostics) for tools, and
:func:`loader_document`, which :mod:`bt_ros.loader` calls for ``.xml`` files.
"""
from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from bt_ros.btcpp import mapping, native
from bt_ros.btcpp.library import EXPRESSION_FIELDS, Libraries, LibraryNode, load_libraries
from bt_ros.btcpp.xml_source import Element, XmlProblem, parse
from bt_ros.diagnostics import Diagnostic
from bt_ros.fields import FieldError, check_key
from bt_ros.suggest import did_you_mean
from bt_ros.yaml_source import Mark, MarkedDict, MarkedList, plain

#: Elements a <root> may hold.
ROOT_CHILDREN = ("BehaviorTree", "include", "TreeNodesModel")
MAX_INCLUDE_DEPTH = 32
#: Elements nested in one another, counting through SubTrees (the loader's bound on node depth).
MAX_NESTING = 200
#: Subtree instances one import may create (each is a renamed copy of a tree).
MAX_INSTANCES = 2_000
_MODEL_PORTS = {"input_port": "input", "output_port": "output", "inout_port": "inout"}

Report = Callable[[str, Mark, str, str], None]
"""(file, mark, message, severity)."""


@dataclass
class _Tree:
    element: Element
    file: str


@dataclass
class _ModelNode:
    category: str
    ports: dict[str, tuple[str, str | None]]  # name -> (direction, default)
    mark: Mark
    file: str


class _Scope:
    """How the keys of one tree instance name bt_ros blackboard keys."""

    def __init__(self, importer: _Import, parent: _Scope | None = None, remaps: dict[str, str] | None = None,
                 autoremap: bool = False, prefix: str = "") -> None:
        self.importer, self.parent = importer, parent
        self.remaps = remaps or {}
        self.autoremap, self.prefix = autoremap, prefix
        self.used: dict[str, str] = {}

    def resolve(self, key: str, file: str, mark: Mark) -> str | None:
        """The bt_ros key for BT.CPP key ``key`` here (None, reported, when it cannot be one)."""
        bare = key[1:] if key.startswith("@") else key
        try:
            check_key(bare)
        except FieldError:
            self.importer.report(file, mark, f"blackboard key {key!r} cannot be a bt_ros key (bt_ros keys are "
                                             "identifiers: letters, digits and _, not starting with a digit or _)")
            return None
        if key.startswith("@") or self.parent is None:
            name = bare
        elif key in self.remaps:
            name = self.remaps[key]
        elif self.autoremap:
            name = self.parent.resolve(key, file, mark) or key
        else:
            name = f"{self.prefix}__{key}"
        self.used[key] = name
        return name

    @property
    def identity(self) -> bool:
        return all(name == key.lstrip("@") for key, name in self.used.items())


@dataclass
class _Import:
    registry: Any
    report_fn: Report
    resolve_path: Callable[[str, str], str]
    refusal: Callable[[str], str | None]
    read: Callable[[str], str]
    libraries: Libraries
    deadline: float | None = None
    trees: dict[str, _Tree] = field(default_factory=dict)
    models: dict[str, _ModelNode] = field(default_factory=dict)
    subtrees: MarkedDict = field(default_factory=MarkedDict)
    blackboard: MarkedDict = field(default_factory=MarkedDict)
    instances: dict[tuple, str] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)
    files_seen: set[str] = field(default_factory=set)
    errors: int = 0
    capped: bool = False  # MAX_INSTANCES was reached
    timed_out: bool = False  # the deadline passed (reported once)
    depth: int = 0  # elements open now, through SubTrees
    too_deep: bool = False  # MAX_NESTING was passed (reported once)
    bodies: dict[str, Any] = field(default_factory=dict)  # definition name -> its root node
    renamed: dict[tuple[str, str], str] = field(default_factory=dict)  # (definition, instance name) -> copy
    used_as_written: set[str] = field(default_factory=set)  # trees some SubTree uses with their own keys

    def report(self, file: str, mark: Mark, message: str, severity: str = "error") -> None:
        if severity == "error":
            self.errors += 1
        self.report_fn(file, mark if mark.line else Mark(1, 1), message, severity)

    # -- files ---------------------------------------------------------------------
    def read_root(self, text: str, file: str) -> Element | None:
        try:
            root = parse(text, self.deadline)
        except XmlProblem as exc:
            self.report(file, exc.mark, exc.message)
            return None
        if root.tag != "root":
            self.report(file, root.mark, f"a BehaviorTree.CPP file starts with <root BTCPP_format=\"4\">, not <{root.tag}>")
            return None
        version = root.attrs.get("BTCPP_format")
        if version is None:
            self.report(file, root.mark, "<root> has no BTCPP_format; read as BehaviorTree.CPP v4 "
                                         "(write BTCPP_format=\"4\")", "warning")
        elif version.strip() != "4":
            self.report(file, root.value_mark("BTCPP_format"), "only BTCPP_format=\"4\" is supported (BehaviorTree.CPP "
                                                               "v3 files can be converted with Groot2 or BT.CPP's "
                                                               "convert script)")
            return None
        if root.has_text:  # BT.CPP ignores it too; say so rather than drop it silently (never quoted)
            self.report(file, root.mark, "text directly inside <root> is ignored (only elements count)", "warning")
        for attr in root.attrs:
            if attr not in ("BTCPP_format", "main_tree_to_execute"):
                self.report(file, root.name_mark(attr), f"<root> attribute {attr!r} is ignored"
                                                        f"{did_you_mean(attr, ('BTCPP_format', 'main_tree_to_execute'))}",
                            "warning")
        return root

    def collect(self, root: Element, file: str, stack: tuple[str, ...]) -> list[str]:
        """Register the trees and models of one file and its includes; its own tree IDs."""
        own: list[str] = []
        self.files_seen.add(os.path.realpath(file))
        for child in root.children:
            if child.tag == "BehaviorTree":
                tree_id = child.attrs.get("ID")
                if not tree_id:
                    self.report(file, child.mark, "<BehaviorTree> needs an ID")
                    continue
                old = self.trees.get(tree_id)
                if old is not None:
                    self.report(file, child.value_mark("ID"), f"BehaviorTree {tree_id!r} is defined twice "
                                                              f"({old.file}:{old.element.mark.line} and here)")
                    continue
                self.trees[tree_id] = _Tree(child, file)
                own.append(tree_id)
            elif child.tag == "include":
                self._include(child, file, stack)
            elif child.tag == "TreeNodesModel":
                self._model(child, file)
            else:
                self.report(file, child.mark, f"<root> may not hold <{child.tag}>{did_you_mean(child.tag, ROOT_CHILDREN)} "
                                              f"(it holds {', '.join(ROOT_CHILDREN)})")
        return own

    def _include(self, element: Element, file: str, stack: tuple[str, ...]) -> None:
        path = element.attrs.get("path")
        mark = element.value_mark("path")
        if not path:
            self.report(file, element.mark, "<include> needs a path")
            return
        package = element.attrs.get("ros_pkg")
        if package:
            path = f"package://{package}/{path.lstrip('/')}"
        try:
            target = self.resolve_path(path, os.path.dirname(os.path.abspath(file)))
        except Exception as exc:  # noqa: BLE001 - PackagePathError, or a custom resolver failing
            self.report(file, mark, f"include: {exc}")
            return
        real = os.path.realpath(target)
        if real in stack:
            chain = " -> ".join([*(os.path.basename(s) for s in stack), os.path.basename(real)])
            self.report(file, mark, f"include cycle: {chain}")
            return
        if real in self.files_seen:
            return  # a diamond: read once
        if len(stack) >= MAX_INCLUDE_DEPTH:
            self.report(file, mark, f"includes nested deeper than {MAX_INCLUDE_DEPTH}")
            return
        refused = self.refusal(target)
        if refused:
            self.report(file, mark, refused)
            return
        from bt_ros.tree_files import ReadProblem

        if not target.lower().endswith(".xml"):  # before reading: a file that is not a tree is never opened
            self.report(file, mark, "an <include> in a BehaviorTree.CPP file must name an .xml file (YAML "
                                    "trees include XML, not the other way round)")
            return
        try:
            text = self.read(target)
        except ReadProblem as exc:
            if exc.mark is not None:
                self.report(target, exc.mark, exc.message)
            else:
                self.report(file, mark, exc.message)
            return
        root = self.read_root(text, target)
        if root is not None:
            self.collect(root, target, (*stack, real))

    def _model(self, element: Element, file: str) -> None:
        for node in element.children:
            node_id = node.attrs.get("ID")
            if not node_id:
                self.report(file, node.mark, f"<{node.tag}> in <TreeNodesModel> needs an ID")
                continue
            ports: dict[str, tuple[str, str | None]] = {}
            for port in node.children:
                direction = _MODEL_PORTS.get(port.tag)
                name = port.attrs.get("name")
                if direction is None or not name:
                    if port.tag not in ("MetadataFields", "metadata"):
                        self.report(file, port.mark, f"<{port.tag}> in the model of {node_id!r}: expected "
                                                     "<input_port name=...>, <output_port> or <inout_port>")
                    continue
                ports[name] = (direction, port.attrs.get("default"))
            self.models[node_id] = _ModelNode(node.tag.lower(), ports, node.mark, file)

    def check_deadline(self, file: str, mark: Mark) -> bool:
        """False once the deadline has passed; said once, not again for every element left."""
        if self.timed_out:
            return False
        if self.deadline is not None and time.monotonic() > self.deadline:
            self.timed_out = True
            self.report(file, mark, "importing the XML took too long")
            return False
        return True

    # -- trees ---------------------------------------------------------------------
    def tree_body(self, tree_id: str, scope: _Scope, stack: tuple[str, ...]) -> Any:
        tree = self.trees[tree_id]
        element, file = tree.element, tree.file
        kids = [c for c in element.children]
        if len(kids) != 1:
            self.report(file, element.mark, f"BehaviorTree {tree_id!r} must hold exactly one node, "
                                            f"it holds {len(kids)}")
            return None
        raw, name = self.node(kids[0], file, scope, (*stack, tree_id))
        if raw is not None and name is not None:
            _set_name(raw, _clean_name(name), kids[0].mark)
            self._name_instance(raw, _clean_name(name))
        return raw

    def _name_instance(self, use: MarkedDict, name: str) -> None:
        """Give a subtree instance the name its parent chose (``_2`` for a second use among
        siblings), also when the tree's root has a name of its own (bt_ros has no node for the
        SubTree itself): that root is renamed in a copy."""
        body = use.get("subtree")
        if not isinstance(body, MarkedDict) or not isinstance(body.get("tree"), str):
            return
        definition = body["tree"]
        tree_raw = self.bodies.get(definition)
        inner = next(iter(tree_raw.values()), None) if tree_raw is not None else None
        if not isinstance(inner, MarkedDict) or inner.get("name") in (None, name):
            return
        renamed = self.renamed.get((definition, name))
        if renamed is None:
            renamed = f"{definition}__{name}"
            while renamed in self.trees or renamed in self.subtrees:
                renamed += "_"
            inner_copy = MarkedDict()
            inner_copy.mark = inner.mark
            for key, value in inner.items():
                _put(inner_copy, key, value, inner.key_mark(key), inner.value_mark(key))
            _put(inner_copy, "name", name, inner.key_mark("name"), inner.value_mark("name"))
            kind = next(iter(tree_raw))  # type: ignore[arg-type]
            copy = _node_of(kind, inner_copy, tree_raw.mark)  # type: ignore[union-attr]
            _put(self.subtrees, renamed, copy, use.mark, tree_raw.mark)  # type: ignore[union-attr]
            self.bodies[renamed] = copy
            self.renamed[(definition, name)] = renamed
        body["tree"] = renamed

    def node(self, el: Element, file: str, scope: _Scope, stack: tuple[str, ...]) -> tuple[MarkedDict | None, str | None]:
        """One element as a document node, and the name it asks for (None: the kind's default).

        Nesting is counted through SubTrees too (each file's own depth is bounded by the
        parser; a chain of SubTrees is not), so a deep chain is refused here, at its
        element, rather than by Python's recursion limit with no position."""
        self.depth += 1
        try:
            if self.depth > MAX_NESTING:
                if not self.too_deep:
                    self.too_deep = True
                    chain = " -> ".join([*stack[:3], "...", *stack[-2:]] if len(stack) > 6 else stack)
                    self.report(file, el.mark, f"the tree is nested deeper than {MAX_NESTING} levels, counting "
                                               f"through SubTrees ({chain})")
                return None, None
            if not self.check_deadline(file, el.mark):
                return None, None
            attrs = dict(el.attrs)
            node_id = el.tag
            if el.tag in mapping.ELEMENT_SPELLINGS:
                node_id = attrs.pop("ID", "")
                if not node_id:
                    self.report(file, el.mark, f"<{el.tag}> needs an ID (the node it is)")
                    return None, None
            if el.has_text:
                self.report(file, el.mark, f"<{el.tag}> holds text; BehaviorTree.CPP nodes take attributes and child elements")
            name = attrs.pop("name", None)
            for attr in mapping.COMMON_ATTRIBUTES:
                attrs.pop(attr, None)
            conditions = {a: attrs.pop(a) for a in list(attrs) if a in mapping.PRECONDITIONS or a in mapping.POSTCONDITIONS}
            raw, name = self._bare_node(node_id, el, attrs, name, file, scope, stack)
            if not conditions:
                return raw, name
            wrapper = self._pre_post(conditions, el, file, scope)
            if raw is None or wrapper is None:
                return None, None
            if name is not None:  # the node keeps its name; the wrapper takes it too (its path: name/name)
                _set_name(raw, _clean_name(name), el.mark)
            _put(wrapper, "child", raw, el.mark, el.mark)
            return _node_of("pre_post", wrapper, el.mark), name
        finally:  # one frame per level: a second method here cost the recursion limit 200 frames
            self.depth -= 1

    def _pre_post(self, conditions: dict[str, str], el: Element, file: str, scope: _Scope) -> MarkedDict | None:
        """BT.CPP's _skipIf ... _onHalted attributes as the fields of a pre_post decorator."""
        from bt_ros.btcpp.script import ScriptError, translate_condition, translate_script

        if self.registry.get("pre_post") is None:
            self.report(file, el.name_mark(next(iter(conditions))), "BT.CPP pre/post conditions are not supported "
                                                                    "(bt_ros has no 'pre_post' kind)")
            return None
        body = MarkedDict()
        body.mark = el.mark
        ok = True
        for attr, code in conditions.items():
            field_name = _PRE_POST_FIELDS[attr]
            mark = el.value_mark(attr)
            key = self._script_keys(scope, file, mark)
            try:
                if attr in mapping.PRECONDITIONS:
                    value: Any = translate_condition(code, key=key)
                else:
                    value = _steps(translate_script(code, key=key), mark)
            except ScriptError as exc:
                self.report(file, el.inside(attr, exc.offset),
                            f"{attr}: {exc.message} (in its script, at character {exc.offset + 1})")
                ok = False
                continue
            _put(body, field_name, value, el.name_mark(attr), mark)
        return body if ok else None

    def _script_keys(self, scope: _Scope, file: str, mark: Mark) -> Callable[[str], str]:
        def key(name: str) -> str:
            return scope.resolve(name, file, mark) or name.lstrip("@")

        return key

    def _bare_node(self, node_id: str, el: Element, attrs: dict[str, str], name: str | None, file: str,
                   scope: _Scope, stack: tuple[str, ...]) -> tuple[MarkedDict | None, str | None]:
        if node_id == "SubTree":  # named like bt_ros subtrees: the tree root's own name, else the SubTree's
            raw = self.subtree_use(el, attrs, file, scope, stack)
            tree = self.trees.get(el.attrs.get("ID", ""))
            own = tree.element.children[0].attrs.get("name") if tree is not None and tree.element.children else None
            return raw, own or name or el.attrs.get("ID")
        builtin = mapping.builtin(node_id)
        if builtin is not None:
            return self.builtin(builtin, el, attrs, file, scope, stack), name
        library = self.libraries.get(node_id)
        kind = native.native_kind(node_id, self.registry) if library is None else None
        if kind is not None:  # a bt_ros kind as bt_ros's export writes it (BtRosLog ...)
            return native.import_node(self, kind, el, attrs, file, scope, stack), name
        if library is not None:
            return self.custom(library, node_id, el, attrs, file, scope), name or node_id
        if node_id in self.trees:
            self.report(file, el.mark, f"{node_id!r} is a BehaviorTree: use it as <SubTree ID=\"{node_id}\"/>")
            return None, None
        library_file = self.libraries.broken.get(node_id)
        if library_file is not None:
            self.report(file, el.mark, f"node {node_id!r} comes from the node library {library_file}, whose entry for "
                                       "it has errors (reported there): fix the library")
            return None, None
        nav2 = mapping.NAV2_NODES.get(node_id)
        if nav2 is not None:
            self.report(file, el.mark, f"{node_id} is a Nav2 node (nav2_behavior_tree), not a BehaviorTree.CPP "
                                       f"built-in, and bt_ros has no kind for it: {nav2}")
            self.children(el, file, scope, stack)  # the rest of the branch is checked too: every problem at once
            return None, None
        known = [*mapping.BUILTINS, *self.libraries.nodes]
        self.report(file, el.mark, f"unknown node ID {node_id!r}{did_you_mean(node_id, known)}: neither a "
                                   "BehaviorTree.CPP built-in nor in a node library (map it in a library file: "
                                   "--library FILE, or the executor's node_libraries)")
        return None, None

    def attach_children(self, el: Element, file: str, scope: Any, stack: Any, body: MarkedDict, node_id: str,
                        category: str) -> bool | None:
        """Put a control's ``children`` or a decorator's ``child`` into ``body``: True when
        every child imported, False when one failed (or a leaf has child elements), None when
        the element itself is refused (no child, or a decorator with several)."""
        if category in ("control", "decorator"):
            if not el.children:
                self.report(file, el.mark, f"{node_id} needs {'children' if category == 'control' else 'a child'}")
                return None
            kids, kids_ok = self.children(el, file, scope, stack)
            if category == "decorator":
                if len(el.children) != 1:
                    self.report(file, el.mark, f"{node_id} is a decorator: it takes exactly one child, "
                                               f"it has {len(el.children)}")
                    return None
                if kids_ok:
                    _put(body, "child", kids[0], el.mark, el.children[0].mark)
            elif kids_ok:
                _put(body, "children", kids, el.mark, el.mark)
            return kids_ok
        if el.children:
            self.report(file, el.children[0].mark, f"{node_id} is a leaf and takes no child elements")
            return False
        return True

    def children(self, el: Element, file: str, scope: _Scope, stack: tuple[str, ...]) -> tuple[MarkedList, bool]:
        out = MarkedList()
        out.mark = el.mark
        ok = True
        taken: set[str] = set()
        for child in el.children:
            raw, name = self.node(child, file, scope, stack)
            if raw is None:
                ok = False
                continue
            if name is not None:
                base = _clean_name(name)
                if base != name:
                    self.report(file, child.value_mark("name") if "name" in child.attrs else child.mark,
                                f"node name {name!r} written as {base!r} ('/', '[', ']' and line breaks "
                                "separate bt_ros status paths)", "warning")
                unique, n = base, 1
                while unique in taken:
                    n += 1
                    unique = f"{base}_{n}"
                taken.add(unique)
                _set_name(raw, unique, child.mark)
                self._name_instance(raw, unique)
            out.append(raw)
            out.item_marks.append(child.mark)
        return out, ok

    def builtin(self, builtin: mapping.Builtin, el: Element, attrs: dict[str, str], file: str, scope: _Scope,
                stack: tuple[str, ...]) -> MarkedDict | None:
        node_id = builtin.node_id
        ok = self._check_ports(node_id, [p.name for p in builtin.ports], el, attrs, file)
        if builtin.kind is None:
            self.report(file, el.mark, f"{node_id} is not supported by bt_ros: {builtin.note.removeprefix('not supported: ')}")
            return None
        kind = builtin.kind
        if builtin.handled_by == "script" and node_id in ("Script", "ScriptCondition"):
            return self._script(node_id, el, attrs, file, scope) if ok else None
        special = None
        if node_id == "RunOnce" and ok:
            try:
                then_skip = mapping.to_field(mapping.Port("then_skip", convert="bool"), attrs.get("then_skip", "true"))
            except mapping.PortValueError as exc:
                self.report(file, el.value_mark("then_skip"), exc.message)
                return None
            if then_skip:
                return self._run_once_then_skip(el, file, scope, stack)
        if builtin.handled_by == "script" and self.registry.get(kind) is not None:  # Precondition, SwitchN
            special = (self._precondition(el, attrs, file, scope) if node_id == "Precondition"
                       else self._switch(builtin, el, attrs, file, scope))
            if special is None:
                return None
        elif builtin.handled_by not in (None, "set_blackboard") or self.registry.get(kind) is None:
            self.report(file, el.mark, f"{node_id} is not yet supported by bt_ros's import"
                                       + (f" (bt_ros has no {kind!r} kind yet)" if self.registry.get(kind) is None else ""))
            return None
        body = special if special is not None else MarkedDict()
        body.mark = el.mark
        for port in builtin.ports:
            if port.field is None:
                continue
            text = attrs.get(port.name, port.default)
            if text is None:
                self.report(file, el.mark, f"{node_id} needs port {port.name!r} ({port.doc})")
                ok = False
                continue
            try:
                value = mapping.to_field(port, text)
            except mapping.PortValueError as exc:
                self.report(file, el.inside(port.name, exc.offset) if port.name in attrs else el.mark,
                            exc.message)
                ok = False
                continue
            _put(body, port.field, value, el.name_mark(port.name) if port.name in attrs else el.mark,
                 el.value_mark(port.name) if port.name in attrs else el.mark)
        if builtin.handled_by == "set_blackboard":
            values = self._set_blackboard(el, attrs, file, scope)
            if values is None:
                return None
            _put(body, "values", values, el.mark, el.mark)
        attached = self.attach_children(el, file, scope, stack, body, node_id, builtin.category)
        if attached is None:
            return None
        ok = ok and attached
        spec = self.registry.get(kind)
        if ok and spec is not None and any(f.name == "btcpp" for f in spec.fields):
            _put(body, "btcpp", True, el.mark, el.mark)  # BehaviorTree.CPP's timing for trees written for it
        return _node_of(kind, body, el.mark) if ok else None

    def _script(self, node_id: str, el: Element, attrs: dict[str, str], file: str, scope: _Scope) -> MarkedDict | None:
        """Script -> script (or set, for one assignment); ScriptCondition -> check."""
        from bt_ros.btcpp.script import ScriptError, translate_condition, translate_script

        code = attrs.get("code")
        if code is None:
            self.report(file, el.mark, f"{node_id} needs port 'code' (a BT.CPP script)")
            return None
        mark = el.value_mark("code")
        ok = [True]

        def key(name: str) -> str:
            resolved = scope.resolve(name, file, mark)
            if resolved is None:
                ok[0] = False
            return resolved or name.lstrip("@")

        body = MarkedDict()
        body.mark = el.mark
        try:
            if node_id == "ScriptCondition":
                _put(body, "expr", translate_condition(code, key=key), el.name_mark("code"), mark)
                return _node_of("check", body, el.mark) if ok[0] else None
            assignments = translate_script(code, key=key)
        except ScriptError as exc:
            self.report(file, el.inside("code", exc.offset),
                        f"{node_id}: {exc.message} (in its code, at character {exc.offset + 1})")
            return None
        if not ok[0]:
            return None
        if not assignments:
            return _node_of("always_success", body, el.mark)
        if self.registry.get("script") is None:  # one assignment is a set; several need the script kind
            if len(assignments) > 1:
                self.report(file, mark, f"{node_id}: a script of several statements needs bt_ros's 'script' kind")
                return None
            values = MarkedDict()
            values.mark = mark
            _put(values, assignments[0][0], assignments[0][1], mark, mark)
            _put(body, "values", values, el.name_mark("code"), mark)
            return _node_of("set", body, el.mark)
        _put(body, "steps", _steps(assignments, mark), el.name_mark("code"), mark)
        return _node_of("script", body, el.mark)

    def _precondition(self, el: Element, attrs: dict[str, str], file: str, scope: _Scope) -> MarkedDict | None:
        """Precondition: its ``if`` is a BT.CPP script condition, ``else`` a status."""
        from bt_ros.btcpp.script import ScriptError, translate_condition

        code = attrs.get("if")
        if code is None:
            self.report(file, el.mark, "Precondition needs port 'if' (a BT.CPP script condition)")
            return None
        mark = el.value_mark("if")
        body = MarkedDict()
        body.mark = el.mark
        try:
            _put(body, "if", translate_condition(code, key=self._script_keys(scope, file, mark)), el.name_mark("if"), mark)
        except ScriptError as exc:
            self.report(file, el.inside("if", exc.offset),
                        f"Precondition: {exc.message} (in its 'if', at character {exc.offset + 1})")
            return None
        if "else" in attrs:
            try:
                status = mapping.to_field(mapping.Port("else", convert="status"), attrs["else"])
            except mapping.PortValueError as exc:
                self.report(file, el.value_mark("else"), exc.message)
                return None
            _put(body, "else", status, el.name_mark("else"), el.value_mark("else"))
        return body

    def _switch(self, builtin: mapping.Builtin, el: Element, attrs: dict[str, str], file: str,
                scope: _Scope) -> MarkedDict | None:
        """SwitchN: ``variable`` (a {key}, or a literal) and case_1..case_N (text, compared as BT.CPP does)."""
        body = MarkedDict()
        body.mark = el.mark
        ok = True
        for port in builtin.ports:
            if port.name not in attrs:
                self.report(file, el.mark, f"{builtin.node_id} needs port {port.name!r} ({port.doc})")
                ok = False
        if not ok:
            return None
        text = attrs["variable"]
        key = mapping.blackboard_key(text, "variable")
        if key is not None:
            variable = scope.resolve(key, file, el.value_mark("variable"))
            if variable is None:
                return None
        else:
            variable = repr(text)
        _put(body, "variable", variable, el.name_mark("variable"), el.value_mark("variable"))
        cases = MarkedList()
        cases.mark = el.mark
        for port in builtin.ports[1:]:
            cases.append(attrs[port.name])
            cases.item_marks.append(el.value_mark(port.name))
        _put(body, "cases", cases, el.mark, el.mark)
        return body

    def _run_once_then_skip(self, el: Element, file: str, scope: _Scope, stack: tuple[str, ...]) -> MarkedDict | None:
        """RunOnce with then_skip="true" (BT.CPP's default): the child's first run, then SKIPPED.

        bt_ros's run_once repeats the first result instead, so it is written as a pre_post
        around the child with a flag of its own: skipped once the child has finished."""
        if self.registry.get("pre_post") is None:
            self.report(file, el.mark, 'RunOnce with then_skip="true" needs bt_ros\'s pre_post kind; '
                                       'write then_skip="false" for run_once')
            return None
        if len(el.children) != 1:
            self.report(file, el.mark, f"RunOnce is a decorator: it takes exactly one child, it has {len(el.children)}")
            return None
        kids, ok = self.children(el, file, scope, stack)
        if not ok:
            return None
        self.counters["RunOnce"] = self.counters.get("RunOnce", 0) + 1
        flag = f"RunOnce_{self.counters['RunOnce']}__done"
        _put(self.blackboard, flag, False, el.mark, el.mark)
        body = MarkedDict()
        body.mark = el.mark
        _put(body, "skip_if", flag, el.mark, el.mark)
        done = MarkedDict()
        done.mark = el.mark
        _put(done, flag, "true", el.mark, el.mark)
        steps = MarkedList()
        steps.mark = el.mark
        steps.append(done)
        steps.item_marks.append(el.mark)
        _put(body, "post", steps, el.mark, el.mark)
        _put(body, "child", kids[0], el.mark, el.children[0].mark)
        return _node_of("pre_post", body, el.mark)

    def _check_ports(self, node_id: str, ports: list[str], el: Element, attrs: dict[str, str], file: str) -> bool:
        ok = True
        for attr in attrs:
            if attr not in ports:
                listing = f" (ports: {', '.join(ports)})" if ports else " (it has no ports)"
                self.report(file, el.name_mark(attr), f"{node_id} has no port {attr!r}{did_you_mean(attr, ports)}{listing}")
                ok = False
        return ok

    def _set_blackboard(self, el: Element, attrs: dict[str, str], file: str, scope: _Scope) -> MarkedDict | None:
        out_key = attrs.get("output_key")
        value = attrs.get("value")
        if out_key is None or value is None:
            self.report(file, el.mark, "SetBlackboard needs 'value' and 'output_key'")
            return None
        key = mapping.blackboard_key(out_key, "output_key") or out_key.strip()
        target = scope.resolve(key, file, el.value_mark("output_key"))
        source = mapping.blackboard_key(value, "value")
        if target is None:
            return None
        values = MarkedDict()
        values.mark = el.mark
        if source is not None:
            resolved = scope.resolve(source, file, el.value_mark("value"))
            if resolved is None:
                return None
            expression: Any = resolved
        else:
            literal = mapping.literal(value)
            expression = repr(literal) if isinstance(literal, str) else literal
        _put(values, target, expression, el.name_mark("output_key"), el.value_mark("value"))
        return values

    def custom(self, library: LibraryNode, node_id: str, el: Element, attrs: dict[str, str], file: str,
               scope: _Scope) -> MarkedDict | None:
        ok = self._check_ports(node_id, list(library.ports), el, attrs, file)
        model = self.models.get(node_id)
        if model is not None:
            for attr in attrs:
                if attr in library.ports and attr not in model.ports:
                    self.report(file, el.name_mark(attr), f"{node_id}: port {attr!r} is not in its <TreeNodesModel> "
                                                          f"entry ({model.file}:{model.mark.line})"
                                                          f"{did_you_mean(attr, model.ports)}")
                    ok = False
        if el.children:
            self.report(file, el.children[0].mark, f"{node_id} is a leaf and takes no child elements")
            ok = False
        spec = self.registry.get(library.kind)
        by_name = {f.name: f for f in spec.fields} if spec is not None else {}
        fields: dict[str, Any] = plain(library.fields)
        marks: dict[str, Mark] = {}
        store: dict[str, str] = {}
        placeholders: dict[str, str] = {}
        for port in library.ports.values():
            given = port.name in attrs
            text = attrs.get(port.name)
            if text is None and model is not None and port.name in model.ports:
                text = model.ports[port.name][1]
            if text is None:
                text = port.default
            if text is None:
                if port.required:
                    self.report(file, el.mark, f"{node_id} needs port {port.name!r}" + (f" ({port.doc})" if port.doc else ""))
                    ok = False
                continue
            mark = el.value_mark(port.name) if given else el.mark
            key = mapping.blackboard_key(text, port.name)
            if text.strip() in ("{}", "{ }"):
                self.report(file, mark, f"{node_id}: port {port.name!r} is remapped to nothing ({{}}); name a blackboard entry")
                ok = False
                continue
            resolved = scope.resolve(key, file, mark) if key is not None else None
            if key is not None and resolved is None:
                ok = False
                continue
            if port.direction == "output":
                if resolved is None:
                    self.report(file, mark, f"{node_id}: output port {port.name!r} needs a blackboard entry "
                                            f"({{key}}), got a literal")
                    ok = False
                    continue
                store[resolved] = port.target
            elif port.direction == "placeholder":
                placeholders[port.name] = resolved if resolved is not None else repr(_typed(text, port.type))
            else:
                path = port.target.split(".")
                if len(path) == 1:
                    if resolved is not None:
                        self.report(file, mark, f"{node_id}: port {port.name!r} fills {path[0]!r}, which bt_ros "
                                                "fixes when the tree is loaded: write a literal, not a {key}")
                        ok = False
                        continue
                    spec_field = by_name.get(path[0])
                    is_text = spec_field is not None and spec_field.type.name == "string"
                    fields[path[0]] = text if is_text else _typed(text, port.type)
                    marks[path[0]] = mark
                else:
                    if resolved is not None:
                        value: Any = "${" + resolved + "}"
                    else:  # a literal stays literal: BT.CPP would send "${x}" as it is written
                        value = _typed(text, port.type)
                        if isinstance(value, str):
                            value = value.replace("${", "$${")
                    container = fields.setdefault(path[0], {})
                    if not isinstance(container, dict):
                        self.report(file, mark, f"{node_id}: the library fixes {path[0]!r} to a value that is "
                                                f"not a mapping, so port {port.name!r} cannot fill it")
                        ok = False
                        continue
                    for step in path[1:-1]:
                        container = container.setdefault(step, {})
                    container[path[-1]] = value
                    marks.setdefault(path[0], mark)
        for name in EXPRESSION_FIELDS:
            if isinstance(fields.get(name), str):
                text = fields[name]
                for port_name, value in placeholders.items():
                    text = text.replace("{" + port_name + "}", value)
                fields[name] = text
        if store:
            merged = dict(fields.get("store") or {})
            merged.update(store)
            fields["store"] = merged
        if not ok:
            return None
        body = MarkedDict()
        body.mark = el.mark
        for key, value in fields.items():
            _put(body, key, value, el.mark, marks.get(key, el.mark))
        return _node_of(library.kind, body, el.mark)

    def subtree_use(self, el: Element, attrs: dict[str, str], file: str, scope: _Scope,
                    stack: tuple[str, ...]) -> MarkedDict | None:
        tree_id = attrs.pop("ID", None)
        if not tree_id:
            self.report(file, el.mark, "<SubTree> needs an ID (the BehaviorTree it runs)")
            return None
        if tree_id not in self.trees:
            known = sorted(self.trees)
            self.report(file, el.value_mark("ID"), f"unknown subtree {tree_id!r}{did_you_mean(tree_id, known)} "
                                                   f"(BehaviorTrees: {', '.join(known) or 'none'})")
            return None
        if tree_id in stack:
            chain = " -> ".join([*stack[stack.index(tree_id):], tree_id])
            self.report(file, el.value_mark("ID"), f"subtree cycle: {chain}")
            return None
        if el.children:
            self.report(file, el.children[0].mark, "<SubTree> takes no child elements")
            return None
        autoremap = False
        if "_autoremap" in attrs:
            try:
                autoremap = mapping.to_field(mapping.BUILTINS["SubTree"].ports[0], attrs.pop("_autoremap"))
            except mapping.PortValueError as exc:
                self.report(file, el.value_mark("_autoremap"), exc.message)
                return None
        model = self.models.get(tree_id)
        remaps: dict[str, str] = {}
        literals: list[tuple[str, Any, Mark]] = []
        ok = True
        for port, text in attrs.items():
            mark = el.value_mark(port)
            if port.startswith("_"):
                self.report(file, el.name_mark(port), f"<SubTree> has no attribute {port!r}"
                                                      f"{did_you_mean(port, ('_autoremap',))}")
                ok = False
                continue
            if model is not None and port not in model.ports:
                self.report(file, el.name_mark(port), f"subtree {tree_id!r} has no port {port!r} in its "
                                                      f"<TreeNodesModel>{did_you_mean(port, model.ports)}")
                ok = False
                continue
            if text.strip() in ("{}", "{ }", ""):
                self.report(file, mark, f"port {port!r} of subtree {tree_id!r} is remapped to nothing; write "
                                        "{key} (an entry of the parent) or a literal value")
                ok = False
                continue
            key = mapping.blackboard_key(text, port)
            if key is not None:
                resolved = scope.resolve(key, file, mark)
                if resolved is None:
                    ok = False
                    continue
                remaps[port] = resolved
            else:
                literals.append((port, mapping.literal(text), mark))
        if not ok:
            return None
        count = self.counters.get(tree_id, 0) + 1
        self.counters[tree_id] = count
        if sum(self.counters.values()) > MAX_INSTANCES:
            self.capped = True
            if sum(self.counters.values()) == MAX_INSTANCES + 1:
                self.report(file, el.mark, f"the tree uses more than {MAX_INSTANCES} subtree instances")
            return None
        prefix = re.sub(r"\W", "_", tree_id).lstrip("_0123456789") or "subtree"
        prefix = f"{prefix}_{count}"
        for port, value, mark in literals:  # the subtree's own entry, autoremapped or not (as BT.CPP)
            try:
                check_key(port)
            except FieldError:
                self.report(file, el.name_mark(port), f"port {port!r} cannot be a bt_ros blackboard key")
                return None
            remaps[port] = f"{prefix}__{port}"
            _put(self.blackboard, remaps[port], value, mark, mark)
        inner = _Scope(self, scope, remaps, autoremap, prefix)
        raw = self.tree_body(tree_id, inner, stack)
        if raw is None:
            return None
        for port in remaps:
            if port not in inner.used:
                self.report(file, el.name_mark(port), f"subtree {tree_id!r} never uses {port!r}; the remapping "
                                                      "does nothing", "warning")
        if inner.identity and not literals:
            definition = tree_id
            self.bodies.setdefault(tree_id, raw)
            self.used_as_written.add(tree_id)
        else:
            signature = (tree_id, tuple(sorted(inner.used.items())))
            found = self.instances.get(signature)
            if found is None:
                found = f"{tree_id}__{len(self.instances) + 2}"
                while found in self.trees or found in self.subtrees:
                    found += "_"
                self.instances[signature] = found
                _put(self.subtrees, found, raw, el.mark, self.trees[tree_id].element.mark)
                self.bodies[found] = raw
            definition = found
        body = MarkedDict()
        body.mark = el.mark
        _put(body, "tree", definition, el.mark, el.value_mark("ID"))
        return _node_of("subtree", body, el.mark)


# -- small helpers ---------------------------------------------------------------------
_PRE_POST_FIELDS = {"_failureIf": "failure_if", "_successIf": "success_if", "_skipIf": "skip_if", "_while": "while",
                    "_onSuccess": "on_success", "_onFailure": "on_failure", "_post": "post", "_onHalted": "on_halted"}


def _steps(assignments: list[tuple[str, str]], mark: Mark) -> MarkedList:
    """Script assignments as the ``steps`` of a script (or pre_post): [{key: expression}, ...]."""
    items = MarkedList()
    items.mark = mark
    for target, expression in assignments:
        item = MarkedDict()
        item.mark = mark
        _put(item, target, expression, mark, mark)
        items.append(item)
        items.item_marks.append(mark)
    return items


def _node_of(kind: str, body: MarkedDict, mark: Mark) -> MarkedDict:
    raw = MarkedDict()
    raw.mark = mark
    _put(raw, kind, body, mark, mark)
    return raw


def _put(container: MarkedDict, key: str, value: Any, key_mark: Mark, value_mark: Mark) -> None:
    container[key] = value
    container.key_marks[key] = key_mark
    container.value_marks[key] = value_mark


def _set_name(raw: MarkedDict, name: str, mark: Mark) -> None:
    body = next(iter(raw.values()))
    if isinstance(body, MarkedDict):
        _put(body, "name", name, mark, mark)


def _clean_name(name: str) -> str:
    cleaned = "".join("_" if ch in "/[]\n\r\t" else ch for ch in name).strip()
    return cleaned[:100] or "node"


def _typed(text: str, type_name: str) -> Any:
    """A port's literal text as the value its type asks for (BT.CPP converts by port type)."""
    kind = type_name.lower()
    if kind in ("string", "std::string"):
        return text
    if kind == "bool":
        stripped = text.strip().lower()
        if stripped in ("true", "1"):
            return True
        if stripped in ("false", "0"):
            return False
    return mapping.literal(text)




# -- entry points ------------------------------------------------------------------------
def _document(imp: _Import, text: str, file: str, top: bool, library: bool) -> MarkedDict | None:
    root = imp.read_root(text, file)
    if root is None:
        return None
    own = imp.collect(root, file, (os.path.realpath(file),))
    main = root.attrs.get("main_tree_to_execute")
    if main is not None and main not in imp.trees:
        imp.report(file, root.value_mark("main_tree_to_execute"),
                   f"main_tree_to_execute names {main!r}, which is no BehaviorTree{did_you_mean(main, imp.trees)} "
                   f"(BehaviorTrees: {', '.join(sorted(imp.trees)) or 'none'})")
        main = next(iter(imp.trees), None)  # a stand-in (the load fails), so no "missing root" follows
    elif main is None and top:
        if len(own) == 1:
            main = own[0]
        elif len(own) > 1 and not library:
            imp.report(file, root.mark, f"the file has {len(own)} BehaviorTrees ({', '.join(own)}) and no "
                                        "main_tree_to_execute: say which one runs")
            main = own[0]  # a stand-in (the load fails), so no "missing root" follows
        elif not own and not library:
            imp.report(file, root.mark, "the file has no <BehaviorTree>")
    # Each tree once as written (its keys as they are), so all are checked; the main tree first.
    # A tree its users already built as written is taken as built, and (top) one used only
    # through renamed instances needs no copy (its keys are no one's): walking every tree
    # again with all it uses made a chain of 64 SubTrees count 2080 instances.
    order = [main] if top and main in imp.trees else []
    for tree_id in [*order, *(t for t in imp.trees if t not in order)]:
        tree = imp.trees[tree_id]
        raw = imp.bodies.get(tree_id) if tree_id in imp.used_as_written else None
        if raw is None and top and tree_id != main and tree_id in imp.counters:
            continue
        if raw is None:
            raw = imp.tree_body(tree_id, _Scope(imp), ())
        if raw is None:  # its errors are reported; a stand-in keeps its uses from being "unknown"
            raw = _node_of("always_failure", MarkedDict(), tree.element.mark)
        _put(imp.subtrees, tree_id, raw, tree.element.value_mark("ID"), tree.element.mark)
    main_tree = imp.trees.get(main) if main is not None and top else None
    initial = native.import_blackboard(imp, main_tree.element, main_tree.file) if main_tree is not None else None
    for key, value in (initial or {}).items():  # the initial blackboard bt_ros's export wrote
        _put(imp.blackboard, key, native._marked(value, main_tree.element.mark),  # type: ignore[union-attr]
             main_tree.element.mark, main_tree.element.mark)  # type: ignore[union-attr]
    document = MarkedDict()
    document.mark = root.mark
    if imp.blackboard:
        _put(document, "blackboard", imp.blackboard, root.mark, root.mark)
    if imp.subtrees:
        ordered = MarkedDict()
        ordered.mark = root.mark
        for key in [*(t for t in imp.trees if t in imp.subtrees), *(k for k in imp.subtrees if k not in imp.trees)]:
            _put(ordered, key, imp.subtrees[key], imp.subtrees.key_mark(key), imp.subtrees.value_mark(key))
        _put(document, "subtrees", ordered, root.mark, root.mark)
    if main is not None and top:
        use = MarkedDict()
        use.mark = root.mark
        _put(use, "subtree", main, root.mark, root.value_mark("main_tree_to_execute"))
        _put(document, "root", use, root.mark, root.mark)
    return document


def loader_document(loader: Any, text: str, file: str) -> Any:
    """The document of an XML tree file for :mod:`bt_ros.loader` (problems reported to it)."""
    from bt_ros.tree_files import read_text

    def report(f: str, mark: Mark, message: str, severity: str) -> None:
        loader.error(f, mark, message, "", severity)

    top = loader._files_read <= 1  # the file load_file/load_string was given, not an include
    limits = loader.limits
    libraries = load_libraries(getattr(limits, "node_libraries", ()), lambda f, m, msg: report(f, m, msg, "error"),
                               loader.registry, read_text, loader.refusal)
    imp = _Import(loader.registry, report, loader.resolve, loader.refusal, read_text, libraries,
                  loader.budget.deadline)
    document = _document(imp, text, file, top, loader.library)
    if imp.capped or imp.timed_out:  # refused already: building thousands of subtree copies would only spend the deadline
        return None
    return document


def xml_document(source: str, filename: str | None = None, registry: Any = None,
                 node_libraries: tuple[str, ...] = ()) -> tuple[MarkedDict | None, list[Diagnostic]]:
    """An XML tree (a path, or the XML text itself) as a bt_ros tree document, and every
    problem found (errors and warnings). ``filename`` names text in messages and is the
    directory includes are relative to."""
    from bt_ros.paths import resolve
    from bt_ros.registry import default_registry
    from bt_ros.tree_files import ReadProblem, read_text

    problems: list[Diagnostic] = []
    seen: set[tuple] = set()

    def report(f: str, mark: Mark, message: str, severity: str) -> None:
        key = (f, mark.line, mark.column, message)
        if key not in seen:
            seen.add(key)
            problems.append(Diagnostic(f, mark.line, mark.column, message, "", severity))

    registry = registry or default_registry()
    if source.lstrip().startswith("<"):
        text, file = source, filename or "<string>"
    else:
        file = source
        try:
            text = read_text(source)
        except ReadProblem as exc:
            report(file, exc.mark or Mark(1, 1), exc.message, "error")
            return None, problems
    libraries = load_libraries(node_libraries, lambda f, m, msg: report(f, m, msg, "error"), registry, read_text)
    imp = _Import(registry, report, resolve, lambda _path: None, read_text, libraries, time.monotonic() + 5.0)
    return _document(imp, text, file, True, False), problems

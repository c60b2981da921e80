"""A bt_ros tree -> BehaviorTree.CPP v4 XML that Groot2 opens, and that loads back.

What is written
---------------
``<root BTCPP_format="4" main_tree_to_execute="...">``, one ``<BehaviorTree ID>`` per
subtree definition (subtrees stay subtrees: each use is ``<SubTree ID=... name=...
_autoremap="true"/>``, because a bt_ros tree has one blackboard and autoremapping is
how BT.CPP shares its blackboard with a subtree), and a ``<TreeNodesModel>`` declaring
every node that is not a BT.CPP built-in, with its ports and their descriptions.

A node whose kind has the same behaviour as a BT.CPP built-in is written as that
built-in (``sequence`` -> ``<Sequence>``, ``retry: {attempts: 3, btcpp: true}`` ->
``<RetryUntilSuccessful num_attempts="3">``, ``wait`` -> ``<Sleep msec>``), with the
port conversions of :mod:`bt_ros.btcpp.mapping`. ``check``, ``script``,
``precondition`` and ``pre_post`` become ``ScriptCondition``, ``Script``,
``Precondition`` and ``_skipIf``/``_onSuccess``/... attributes when their expressions
translate to BT.CPP script (:mod:`bt_ros.btcpp.script_out`), ``switch`` a ``SwitchN``
on a blackboard key with text cases. Everything else is a ``BtRos*`` node
(:mod:`bt_ros.btcpp.native`): ``log``, ``set``, ``status_queue``, the ROS leaves,
``guard``, a state machine, expressions outside the shared language, and
``repeat``/``retry``/``sequence_with_memory``/``precondition`` with bt_ros's own timing
(without ``btcpp: true``: BT.CPP's ``Repeat`` loops within one tick, bt_ros's on the
next, so writing ``<Repeat>`` would change what the tree does). The importer reads
``BtRos*`` IDs back with no library file. A leaf a node library describes is written as that
library's ID when the importer reads the element back to exactly the same fields. The
initial blackboard goes in the main tree's ``_bt_ros_blackboard`` attribute.

API: :func:`tree_xml` (text or uid-annotated text), :func:`convert` (the
``bt_ros convert`` command's work), :func:`yaml_text` (a document as YAML).
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from typing import Any

from bt_ros.btcpp import mapping, native
from bt_ros.diagnostics import Diagnostic, TreeLoadError
from bt_ros.yaml_source import plain

__all__ = ["ExportError", "convert", "tree_xml", "yaml_text"]


class ExportError(Exception):
    """The tree cannot be exported; ``diagnostics`` say where and why."""

    def __init__(self, diagnostics: list[Diagnostic]) -> None:
        super().__init__("\n".join(str(d) for d in diagnostics))
        self.diagnostics = diagnostics


@dataclass
class _El:
    """One XML element being written."""

    tag: str
    attrs: dict[str, str] = field(default_factory=dict)
    children: list[_El] = field(default_factory=list)
    text: str = ""
    paths: list[str] = field(default_factory=list)  # the bt_ros nodes it stands for (uids)


@dataclass
class _Source:
    """A tree's parts, with includes merged: what the export walks."""

    blackboard: dict[str, Any]
    subtrees: dict[str, Any]  # name -> loader._Subtree (body, mark, file)
    root: Any
    registry: Any
    file: str
    node_libraries: tuple[str, ...] = ()


# -- reading the tree --------------------------------------------------------------------
def _source(tree_or_document: Any, registry: Any = None, node_libraries: tuple[str, ...] = ()) -> _Source:
    """The parts of a tree file (path), a tree document (mapping) or a loaded Tree (its source file)."""
    from bt_ros.loader import LoadLimits, _Loader, load_file, load_string, resolve_relative
    from bt_ros.registry import default_registry
    from bt_ros.tree import Tree
    from bt_ros.yaml_source import MarkedDict

    registry = registry or default_registry()
    limits = LoadLimits(node_libraries=tuple(node_libraries))
    if isinstance(tree_or_document, Tree):
        tree_or_document = tree_or_document.source
    loader = _Loader(registry, resolve_relative)
    loader.set_limits(limits)
    if isinstance(tree_or_document, str):
        file = tree_or_document
        try:  # every error, positioned, before anything is written
            load_file(file, registry=registry, limits=limits)
        except TreeLoadError as exc:
            raise ExportError(exc.errors) from None
        data = loader.read_file(file, None)
    elif isinstance(tree_or_document, dict):
        file = "<document>"
        data = tree_or_document if isinstance(tree_or_document, MarkedDict) else native._marked(tree_or_document, None)
        try:
            load_string(json.dumps(plain(tree_or_document), default=str), file, registry=registry, limits=limits)
        except TreeLoadError as exc:
            raise ExportError(exc.errors) from None
    else:
        raise TypeError(f"tree_xml takes a tree file path, a tree document or a Tree, not {type(tree_or_document).__name__}")
    if isinstance(data, MarkedDict) and data.mark is None:
        from bt_ros.yaml_source import Mark

        data.mark = Mark(1, 1)
    collected, holder, _ = loader.collect(data, file, (os.path.realpath(file),), top=True)
    if loader.errors:
        raise ExportError(loader.errors)
    root = holder["root"] if holder is not None else None
    if root is None:
        raise ExportError([Diagnostic(file, 1, 1, "the tree has no root: to export")])
    return _Source(dict(collected.blackboard), dict(collected.subtrees), root, registry, file, tuple(node_libraries))


# -- writing -------------------------------------------------------------------------------
class _Writer:
    def __init__(self, src: _Source, uids: bool) -> None:
        self.src, self.uids = src, uids
        self.registry = src.registry
        self.models: dict[str, _El] = {}
        self.uid = 0
        self.paths: dict[str, int] = {}
        self.instances: list[tuple[str, str, _El]] = []  # (tree ID, instance path, its root element)
        self._libraries: Any = None
        self.flags_written: set[str] = set()  # RunOnce flags now in the XML as RunOnce
        self.flag_uses = _name_uses(src)
        self._imported: dict[tuple, Any] = {}

    @property
    def libraries(self) -> Any:
        """The node libraries of the load (the bundled one first), read once."""
        if self._libraries is None:
            from bt_ros.btcpp.library import load_libraries
            from bt_ros.tree_files import read_text

            self._libraries = load_libraries(self.src.node_libraries, lambda *_: None, self.registry, read_text)
        return self._libraries

    # names, as the loader gives them
    def name_of(self, raw: Any, index: int | None, default_name: str | None) -> tuple[str, bool]:
        """(the node's name, whether the XML must say it) for a non-subtree node."""
        kind, body = next(iter(raw.items()))
        explicit = body.get("name") if isinstance(body, dict) else None
        if isinstance(explicit, str):
            return explicit, True
        spec = self.registry.get(kind)
        canonical = spec.kind if spec is not None else kind
        fallback = default_name or (kind if index is None else f"{kind}_{index}")
        return fallback, default_name is not None or canonical != kind

    def node(self, raw: Any, path_parent: str, index: int | None, default_name: str | None = None,
             control_parent: bool = False) -> _El:
        kind, body = next(iter(raw.items()))
        if kind == "subtree":
            return self.subtree_use(body, path_parent, index, default_name)
        spec = self.registry.get(kind)
        name, say = self.name_of(raw, index, default_name)
        path = f"{path_parent}/{name}" if path_parent else name
        if kind == "pre_post":
            folded = self.fold(body, name, say, path)
            if folded is not None:
                return folded
        if spec.parse is not None:
            el = self.native(spec, {}, name, body)
        else:
            options, children = _split(spec, body)
            el = (self.builtin(spec, options, children) or self.library_node(spec, options)
                  or self.native(spec, options, name, None))
            auto = self.sibling_names(children) if spec.category.value == "control" else {}
            for i, child in enumerate(children):
                el.children.append(self.node(child, path, i if spec.category.value == "control" else None,
                                             auto.get(i)))
        if say:
            el.attrs = {"name": name, **el.attrs}
        if self.uids:
            self.number(el, path)
        return el

    def number(self, el: _El, path: str) -> None:
        """Remember the node path; uids are given afterwards, in BT.CPP's order (_renumber)."""
        el.paths.insert(0, path)

    def run_once(self, options: dict[str, Any], child: Any, name: str, say: bool, path: str) -> _El | None:
        """The import's form of BT.CPP's ``RunOnce`` (then_skip="true"): a pre_post skipped
        once a flag of its own (``RunOnce_N__done``, false at first) is set by its post."""
        flag = options.get("skip_if")
        if not (isinstance(flag, str) and _RUN_ONCE_FLAG.match(flag)
                and set(options) - {"name"} == {"skip_if", "post"} and plain(options["post"]) == [{flag: "true"}]
                and self.src.blackboard.get(flag) is False and self.flag_uses.get(flag, 0) == 1):
            return None
        el = _El("RunOnce", {"name": name} if say else {})
        el.children.append(self.node(child, path, None))
        self.flags_written.add(flag)
        if self.uids:
            self.number(el, path)
        return el

    def fold(self, body: Any, name: str, say: bool, path: str) -> _El | None:
        """A pre_post as BT.CPP's _skipIf/_onSuccess/... attributes of its child, when the
        scripts translate and the import gives the same paths back (both unnamed, or
        both named alike: the import names the wrapper like its element)."""
        from bt_ros.btcpp.script_out import condition_script, steps_script

        options, children = _split(self.registry.get("pre_post"), body)
        child = children[0]
        if not isinstance(child, dict) or "subtree" in child:
            return None
        run_once = self.run_once(options, child, name, say, path)
        if run_once is not None:
            return run_once
        child_name, child_say = self.name_of(child, None, None)
        explicit = isinstance(options.get("name"), str)
        if not ((not explicit and not say and not child_say) or (explicit and _explicit(child) and child_name == name)):
            return None
        attrs: dict[str, str] = {}
        for attr, field_name in _PRE_POST.items():
            if field_name not in options:
                continue
            value = options[field_name]
            text = condition_script(value) if attr in mapping.PRECONDITIONS else steps_script(plain(value))
            if text is None:
                return None
            attrs[attr] = text
        el = self.node(child, path, None)
        if any(a in el.attrs for a in attrs) or el.tag == "SubTree":
            return None
        el.attrs.update(attrs)
        if self.uids:
            el.paths.insert(0, path)
        return el

    def sibling_names(self, children: list[Any]) -> dict[int, str]:
        from bt_ros.loader import _sibling_names

        return _sibling_names(children, self.src.subtrees)

    def subtree_use(self, body: Any, path_parent: str, index: int | None, default_name: str | None) -> _El:
        target = body["tree"] if isinstance(body, dict) else body
        override = body.get("name") if isinstance(body, dict) else None
        display = override or default_name or target
        st = self.src.subtrees[target]
        own, _ = self.name_of(st.body, None, None) if _explicit(st.body) else (display, False)
        el = _El("SubTree", {"ID": target, "name": own, "_autoremap": "true"})
        if self.uids:
            inner = self.node(st.body, path_parent, index, default_name=display)
            el.attrs["_fullpath"] = f"{path_parent}/{own}" if path_parent else own
            el.children.append(inner)  # taken out again when the instances are written
        return el

    def builtin(self, spec: Any, options: dict[str, Any], children: list[Any]) -> _El | None:
        """The BT.CPP built-in with the same behaviour, or None."""
        kind = spec.kind
        scripted = self.scripted(spec, options)
        if scripted is not None or kind in ("check", "script", "precondition", "switch"):
            return scripted
        if kind == "set":
            return self.set_blackboard(options)
        node_id = mapping.KIND_TO_ID.get(kind)
        if node_id is None:
            return None
        builtin = mapping.BUILTINS[node_id]
        fields = {k: v for k, v in options.items() if k != "name"}
        if spec.field_named("btcpp") is not None:  # the import reads built-ins with BT.CPP's timing
            if fields.pop("btcpp", False) is not True:
                return None
        el = _El(node_id)
        by_field = {p.field: p for p in builtin.ports if p.field is not None}
        for key, value in fields.items():
            port = by_field.get(key)
            if port is None:
                return None
            text = mapping.to_port(port, value)
            if mapping.to_field(port, text) != value:  # e.g. 0.0005 s is no whole millisecond
                return None
            el.attrs[port.name] = text
        for port in builtin.ports:
            if port.field is not None and port.name not in el.attrs:
                if kind == "parallel":
                    el.attrs[port.name] = self._parallel_default(port.name, fields, len(children))
                elif port.default is None:
                    return None
        if kind == "run_once":
            el.attrs["then_skip"] = "false"  # bt_ros's run_once: later activations return the first result
        return el

    def library_node(self, spec: Any, options: dict[str, Any]) -> _El | None:
        """A leaf as the node-library ID it was imported from (``<TriggerService
        service_name="dock"/>``): the first library node whose ports, read back by the
        importer, give exactly this leaf's fields."""
        if spec.category.value != "leaf" or spec.parse is not None:
            return None
        fields = plain({k: v for k, v in options.items() if k != "name"})
        for node in self.libraries.nodes.values():
            if node.kind != spec.kind or not _fixed_fields_agree(node, fields):
                continue
            attrs = _library_attrs(node, fields)
            if attrs is None:
                continue
            key = (node.node_id, tuple(sorted(attrs.items())))
            if key not in self._imported:  # leaves alike but for their names are checked once
                self._imported[key] = _imports_as(self, node.node_id, attrs, spec.kind)
            if self._imported[key] == fields:
                self.library_model(node)
                return _El(node.node_id, attrs)
        return None

    def set_blackboard(self, options: dict[str, Any]) -> _El | None:
        """A set of one value as SetBlackboard (a literal, or ``{key}`` for a copy), when the
        import reads that element back as exactly this set."""
        fields = plain({k: v for k, v in options.items() if k != "name"})
        values = fields.get("values")
        if set(fields) != {"values"} or not isinstance(values, dict) or len(values) != 1:
            return None
        key, value = next(iter(values.items()))
        if isinstance(value, str) and value.isidentifier() and value not in ("true", "false", "null", "True", "False", "None"):
            text: str | None = "{" + value + "}"
        elif isinstance(value, str) and len(value) >= 2 and value[0] == value[-1] == "'":
            text = value[1:-1]
        else:
            text = _port_text(value)
        if text is None or not isinstance(key, str):
            return None
        attrs = {"value": text, "output_key": key}
        if _imports_as(self, "SetBlackboard", attrs, "set") != fields:
            return None
        return _El("SetBlackboard", attrs)

    def library_model(self, node: Any) -> None:
        if node.node_id in self.models:
            return
        el = _El("Condition" if node.category == "condition" else "Action", {"ID": node.node_id})
        for port in node.ports.values():
            attrs = {"name": port.name, "type": port.type or "std::string"}
            if port.default is not None:
                attrs["default"] = port.default
            tag = "output_port" if port.direction == "output" else "input_port"
            el.children.append(_El(tag, attrs, text=port.doc))
        if node.description:
            el.children.append(_El("MetadataFields", children=[_El("Metadata", {"description": node.description})]))
        self.models[node.node_id] = el

    @staticmethod
    def scripted(spec: Any, options: dict[str, Any]) -> _El | None:
        """check / script / precondition as ScriptCondition / Script / Precondition, when
        their expressions translate to BT.CPP script (bt_ros.btcpp.script_out)."""
        from bt_ros.btcpp.script_out import condition_script, steps_script

        fields = {k: v for k, v in options.items() if k != "name"}
        if spec.kind == "check" and set(fields) == {"expr"}:
            code = condition_script(fields["expr"])
            return _El("ScriptCondition", {"code": code}) if code is not None else None
        if spec.kind == "script" and set(fields) == {"steps"}:
            code = steps_script(plain(fields["steps"]))
            return _El("Script", {"code": code}) if code is not None else None
        if spec.kind == "precondition" and fields.get("btcpp") is True and set(fields) <= {"if", "else", "btcpp"}:
            code = condition_script(fields.get("if"))
            status = str(fields.get("else", "FAILURE")).upper()
            if code is None or status not in ("SUCCESS", "FAILURE", "RUNNING", "SKIPPED"):
                return None
            return _El("Precondition", {"if": code, "else": status})
        if spec.kind == "switch" and set(fields) == {"variable", "cases"}:
            variable, cases = fields["variable"], plain(fields["cases"])
            if not (isinstance(variable, str) and variable.isidentifier() and isinstance(cases, list)
                    and 2 <= len(cases) <= 6 and all(isinstance(c, str) for c in cases)):
                return None
            return _El(f"Switch{len(cases)}", {"variable": "{" + variable + "}",
                                               **{f"case_{i}": c for i, c in enumerate(cases, 1)}})
        return None

    @staticmethod
    def _parallel_default(port: str, fields: dict[str, Any], n: int) -> str:
        """bt_ros's defaults written out (BT.CPP's failure_count defaults to 1, bt_ros's to N-M+1)."""
        success = fields.get("success_threshold")
        if port == "success_count":
            return "-1" if success is None else str(success)
        m = n if success in (None, -1) else int(success)
        return str(n - m + 1)

    def native(self, spec: Any, options: dict[str, Any], name: str, structured: Any) -> _El:
        node_id = native.native_id(spec.kind)
        el = _El(node_id)
        if structured is not None:
            body = {k: v for k, v in structured.items() if k != "name"}
            el.attrs[native.BODY_PORT] = native.encode(body, None)
        else:
            by_name = {f.name: f for f in spec.fields}
            for key, value in options.items():
                if key == "name":
                    continue
                el.attrs[key] = native.encode(value, by_name[key].type.name)
        self.model(spec)
        return el

    def model(self, spec: Any) -> None:
        node_id = native.native_id(spec.kind)
        if node_id in self.models:
            return
        category = spec.category.value
        if spec.parse is not None or category == "leaf":
            tag = "Condition" if spec.kind in native.CONDITION_KINDS else "Action"
        else:
            tag = "Control" if category == "control" else "Decorator"
        el = _El(tag, {"ID": node_id})
        if spec.parse is not None:
            el.children.append(_El("input_port", {"name": native.BODY_PORT, "type": "std::string"},
                                   text=f"the {spec.kind} body as JSON (YAML flow syntax)"))
        for f in spec.fields:
            attrs = {"name": f.name, "type": "std::string" if f.type.name in native.TEXT_TYPES else "json"}
            if f.default is not None:
                attrs["default"] = native.encode(f.default, f.type.name)
            el.children.append(_El("input_port", attrs, text=f"{f.type.name}: {f.doc}" if f.doc else f.type.name))
        if spec.doc:
            el.children.append(_El("MetadataFields", children=[_El("Metadata", {"description": spec.doc})]))
        self.models[node_id] = el


def _port_text(value: Any) -> str | None:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, str)):
        return str(value)
    return None


def _fixed_fields_agree(node: Any, fields: dict[str, Any]) -> bool:
    """A cheap first test: the library's fixed fields that no port changes are the leaf's."""
    filled = {p.target.split(".")[0] for p in node.ports.values() if p.direction == "input"}
    if any(p.direction == "output" for p in node.ports.values()):
        filled.add("store")
    for key, value in node.fields.items():
        if key in filled or (isinstance(value, str) and "{" in value):
            continue
        if fields.get(key) != value:
            return False
    return True


def _library_attrs(node: Any, fields: dict[str, Any]) -> dict[str, str] | None:
    """Candidate attributes of library node ``node`` for a leaf with ``fields`` (checked by the caller)."""

    attrs: dict[str, str] = {}
    for port in node.ports.values():
        if port.direction == "output":
            store = fields.get("store") or {}
            keys = [k for k, v in store.items() if v == port.target] if isinstance(store, dict) else []
            if keys:
                attrs[port.name] = "{" + keys[0] + "}"
            continue
        if port.direction == "placeholder":
            for name in ("expr", "success"):
                template, actual = node.fields.get(name), fields.get(name)
                if not (isinstance(template, str) and isinstance(actual, str) and "{" + port.name + "}" in template):
                    continue
                pattern = re.escape(template)
                for other in node.ports:
                    group = f"(?P<{other}>.+?)" if other == port.name else ".+?"
                    pattern = pattern.replace(re.escape("{" + other + "}"), group, 1)
                match = re.fullmatch(pattern, actual)
                if match is None:
                    return None
                text = match.group(port.name)
                if text.isidentifier() and text not in ("true", "false", "True", "False", "None", "null"):
                    text = "{" + text + "}"
                elif len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
                    text = text[1:-1]
                attrs[port.name] = text
                break
            continue
        path = port.target.split(".")
        value: Any = fields
        for step in path:
            value = value.get(step) if isinstance(value, dict) else None
        if value is None:
            continue
        if len(path) > 1 and isinstance(value, str):
            inner = value[2:-1] if value.startswith("${") and value.endswith("}") else None
            if inner is not None and inner.isidentifier():
                attrs[port.name] = "{" + inner + "}"
                continue
            value = value.replace("$${", "${")
        text = _port_text(value)
        if text is None:
            return None
        attrs[port.name] = text
    return attrs


def _imports_as(writer: _Writer, node_id: str, attrs: dict[str, str], kind: str) -> dict[str, Any] | None:
    """The fields the importer gives ``<node_id attrs/>`` (None when it refuses it)."""
    from bt_ros.btcpp.importer import _document, _Import
    from bt_ros.paths import resolve
    from bt_ros.tree_files import read_text

    errors: list[str] = []

    def report(f: str, mark: Any, message: str, severity: str) -> None:
        if severity == "error":
            errors.append(message)

    element = _El("root", {"BTCPP_format": "4"}, [_El("BehaviorTree", {"ID": "T"}, [_El(node_id, attrs)])])
    imp = _Import(writer.registry, report, resolve, lambda _path: None, read_text, writer.libraries)
    document = _document(imp, _serialize(element, 0), "<library check>", True, False)
    if errors or document is None:
        return None
    raw = plain(document["subtrees"]["T"])
    body = raw.get(kind)
    if not isinstance(body, dict):
        return None
    return {k: v for k, v in body.items() if k != "name"}


_RUN_ONCE_FLAG = re.compile(r"^RunOnce_[0-9]+__done$")


def _name_uses(src: _Source) -> dict[str, int]:
    """How often each RunOnce-flag-like name appears anywhere in the tree's text."""
    text = json.dumps(plain([src.root, *(st.body for st in src.subtrees.values())]), default=str)
    counts: dict[str, int] = {}
    for match in re.finditer(r"RunOnce_[0-9]+__done", text):
        counts[match.group(0)] = counts.get(match.group(0), 0) + 1
    return {k: v // 2 for k, v in counts.items()}  # each RunOnce names its flag twice (skip_if, post)


#: BT.CPP's pre/post-condition attributes and the pre_post fields they are.
_PRE_POST = {"_failureIf": "failure_if", "_successIf": "success_if", "_skipIf": "skip_if", "_while": "while",
             "_onSuccess": "on_success", "_onFailure": "on_failure", "_post": "post", "_onHalted": "on_halted"}


def _explicit(raw: Any) -> bool:
    body = next(iter(raw.values())) if isinstance(raw, dict) and raw else None
    return isinstance(body, dict) and isinstance(body.get("name"), str)


def _split(spec: Any, body: Any) -> tuple[dict[str, Any], list[Any]]:
    """(options, children) of a node body in any of its shapes (as the loader reads them)."""
    category = spec.category.value
    if category == "control":
        if isinstance(body, list):
            return {}, list(body)
        return {k: v for k, v in body.items() if k != "children"}, list(body["children"])
    if category == "decorator":
        return {k: v for k, v in body.items() if k != "child"}, [body["child"]]
    if body is None:
        return {}, []
    if isinstance(body, dict):
        return dict(body), []
    required = [f.name for f in spec.fields if f.required]
    return {required[0]: body}, []




def _unused_id(wanted: str, taken: Any) -> str:
    name = wanted
    while name in taken:
        name += "_"
    return name


def tree_xml(tree_or_document: Any, uids: bool = False, registry: Any = None,
             node_libraries: tuple[str, ...] = ()) -> Any:
    """A tree as BehaviorTree.CPP v4 XML text.

    ``tree_or_document``: a tree file path (YAML or XML), a tree document (the mapping
    a tree file holds), or a loaded :class:`~bt_ros.tree.Tree` (its source file is read
    again). Raises :class:`ExportError` (positioned diagnostics) for a tree that does
    not load.

    ``uids=False``: the text (subtrees as ``<BehaviorTree>`` definitions, see the module
    docstring). ``uids=True``: ``(text, {node_path: uid})`` for Groot2, in the form
    BT.CPP's Groot2Publisher sends a tree (``WriteTreeToXML`` with metadata): every
    subtree *instance* is its own ``<BehaviorTree ID=... _fullpath=...>``, every element
    has ``_uid``, and uids are given as BT.CPP gives them when it builds a tree:
    depth-first, parent before children, a ``<SubTree>`` before the nodes of its tree,
    starting at 1 (checked against behaviortreepy: node.uid()). The mapping has every
    bt_ros node path that is an element (the root of a subtree instance included;
    the ``<SubTree>`` element itself, which has no bt_ros node, has the uid before its
    root's; a state machine's states are inside its one element).
    """
    from bt_ros.tree import Tree

    if isinstance(tree_or_document, Tree):
        return _tree_xml_of_tree(tree_or_document, uids, registry, node_libraries)
    src = _source(tree_or_document, registry, node_libraries)
    writer = _Writer(src, uids)
    main_id, main_el = _main(writer)
    root = _El("root", {"BTCPP_format": "4", "main_tree_to_execute": main_id})
    trees: list[_El] = []
    paths: dict[str, int] = {}
    if uids:
        counter = [0]
        _renumber(main_el, counter, paths)
        main_tree = _El("BehaviorTree", {"ID": main_id, "_fullpath": ""}, [main_el])
        trees.append(main_tree)
        _instances(main_el, trees)
    else:
        trees.append(_El("BehaviorTree", {"ID": main_id}, [main_el]))
        for name, st in src.subtrees.items():
            if name == main_id:
                continue
            trees.append(_El("BehaviorTree", {"ID": name}, [writer.node(st.body, "", None)]))
    blackboard = {k: v for k, v in src.blackboard.items() if k not in writer.flags_written}
    if blackboard:
        trees[0].attrs[native.BLACKBOARD_ATTRIBUTE] = native.encode(blackboard, None)
    root.children.extend(trees)
    model = _El("TreeNodesModel")
    model.children.extend(writer.models[k] for k in sorted(writer.models))
    root.children.append(model)
    text = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n" + _serialize(root, 0)
    return (text, paths) if uids else text


def _tree_xml_of_tree(tree: Any, uids: bool, registry: Any, node_libraries: tuple[str, ...]) -> Any:
    """A loaded Tree: its source file exported, when that file still gives this tree's
    node paths; else the running nodes themselves (subtrees inlined, no ports)."""
    source = tree.source
    if isinstance(source, str) and os.path.isfile(source):
        try:
            result = tree_xml(source, uids=True, registry=registry, node_libraries=node_libraries)
        except ExportError:
            result = None
        if result is not None and set(result[1]) <= set(tree.by_path) and tree.root.path in result[1]:
            return result if uids else tree_xml(source, registry=registry, node_libraries=node_libraries)
    models: dict[str, _El] = {}
    paths: dict[str, int] = {}
    counter = [0]

    def element(node: Any) -> _El:
        kind = node.KIND
        node_id = mapping.KIND_TO_ID.get(kind) if kind not in ("script", "precondition") else None
        if node_id is None or mapping.BUILTINS[node_id].ports:  # ports unknown here: not the built-in
            node_id = native.native_id(kind)
            if node_id not in models:
                category = getattr(node, "CATEGORY", "leaf")
                tag = ("Condition" if kind in native.CONDITION_KINDS else "Action") if category == "leaf" or \
                    not node.children else ("Control" if category == "control" else "Decorator")
                models[node_id] = _El(tag, {"ID": node_id})
        el = _El(node_id, {"name": node.name})
        if uids:
            counter[0] += 1
            el.attrs["_uid"] = str(counter[0])
            paths[node.path] = counter[0]
        for child in node.children:
            el.children.append(element(child))
        return el

    root = _El("root", {"BTCPP_format": "4", "main_tree_to_execute": "MainTree"})
    root.children.append(_El("BehaviorTree", {"ID": "MainTree", **({"_fullpath": ""} if uids else {})},
                             [element(tree.root)]))
    root.children.append(_El("TreeNodesModel", children=[models[k] for k in sorted(models)]))
    text = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n" + _serialize(root, 0)
    return (text, paths) if uids else text


def _main(writer: _Writer) -> tuple[str, _El]:
    """The main tree's ID and root element: ``root: {subtree: NAME}`` is tree NAME itself."""
    src = writer.src
    raw = src.root
    body = raw.get("subtree") if isinstance(raw, dict) and len(raw) == 1 else None
    target = body if isinstance(body, str) else body.get("tree") if isinstance(body, dict) else None
    if isinstance(target, str) and (not isinstance(body, dict) or "name" not in body):
        st = src.subtrees[target]
        return target, writer.node(st.body, "", None, default_name=target)
    main_id = _unused_id("MainTree", src.subtrees)
    return main_id, writer.node(raw, "", None, default_name=None if _explicit(raw) else _default_root_name(raw))


def _default_root_name(raw: Any) -> str:
    kind, _ = next(iter(raw.items()))
    return "subtree" if kind == "subtree" else kind


def _renumber(el: _El, counter: list[int], paths: dict[str, int]) -> None:
    counter[0] += 1
    el.attrs["_uid"] = str(counter[0])
    for path in el.paths:
        paths[path] = counter[0]
    for child in el.children:
        _renumber(child, counter, paths)


def _instances(el: _El, trees: list[_El]) -> None:
    """Move each subtree instance's nodes out of its <SubTree> into a <BehaviorTree> of its own."""
    for child in el.children:
        if child.tag == "SubTree" and child.children:
            inner = child.children.pop()
            trees.append(_El("BehaviorTree", {"ID": child.attrs["ID"], "_fullpath": child.attrs["_fullpath"]}, [inner]))
            _instances(inner, trees)
        else:
            _instances(child, trees)


_ESCAPES = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "\n": "&#10;", "\r": "&#13;", "\t": "&#9;"}


def _quote(text: str) -> str:
    return "".join(_ESCAPES.get(ch, ch) for ch in text)


def _attribute(text: str) -> str:
    """An attribute value with its quotes: JSON reads better in single quotes."""
    if '"' in text and "'" not in text:
        return "'" + "".join(_ESCAPES.get(ch, ch) if ch != '"' else ch for ch in text) + "'"
    return '"' + _quote(text) + '"'


def _serialize(el: _El, depth: int) -> str:
    pad = "  " * depth
    attrs = "".join(f" {k}={_attribute(v)}" for k, v in el.attrs.items())
    if el.text:
        return f"{pad}<{el.tag}{attrs}>{_quote(el.text)}</{el.tag}>\n"
    if not el.children:
        return f"{pad}<{el.tag}{attrs}/>\n"
    inner = "".join(_serialize(c, depth + 1) for c in el.children)
    return f"{pad}<{el.tag}{attrs}>\n{inner}{pad}</{el.tag}>\n"


# -- YAML, and the convert command -----------------------------------------------------------
def yaml_text(document: Any) -> str:
    """A tree document as readable YAML (block style, keys in their order)."""
    import yaml

    class _Dumper(yaml.SafeDumper):
        pass

    def _str(dumper: Any, value: str) -> Any:
        style = "|" if "\n" in value else None
        return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)

    _Dumper.add_representer(str, _str)
    return str(yaml.dump(_readable(document), Dumper=_Dumper, sort_keys=False, allow_unicode=True,
                         default_flow_style=False, width=100))


def _readable(value: Any) -> Any:
    """Plain data with ``name`` first and ``child``/``children`` last in every mapping."""
    if isinstance(value, dict):
        keys = sorted(value, key=lambda k: 0 if k == "name" else 2 if k in ("child", "children") else 1)
        return {k: _readable(value[k]) for k in keys}
    if isinstance(value, list):
        return [_readable(v) for v in value]
    return value


def convert(source: str, registry: Any = None, node_libraries: tuple[str, ...] = (),
            warnings: list[Diagnostic] | None = None) -> str:
    """``bt_ros convert``: a .yaml tree as XML, a .xml tree as YAML (ExportError with
    positioned diagnostics when the input does not load). The load's warnings, which
    ``bt_ros validate`` would print, are appended to ``warnings`` when given."""
    from bt_ros.loader import LoadLimits, load_file

    try:  # everything the load would refuse, refused here too
        loaded = load_file(source, registry=registry, limits=LoadLimits(node_libraries=tuple(node_libraries)))
    except TreeLoadError as exc:
        raise ExportError(exc.errors) from None
    if warnings is not None and loaded is not None:
        warnings.extend(loaded.warnings)
    if source.lower().endswith(".xml"):
        from bt_ros.btcpp.importer import xml_document

        document, problems = xml_document(source, registry=registry, node_libraries=tuple(node_libraries))
        errors = [d for d in problems if d.severity == "error"]
        if document is None or errors:
            raise ExportError(errors or [Diagnostic(source, 1, 1, "no tree in the file")])
        header = f"# converted from {os.path.basename(source)} by bt_ros convert\n"
        return header + yaml_text(document)
    return str(tree_xml(source, registry=registry, node_libraries=node_libraries))


def cmd_convert(args: Any) -> int:
    """``bt_ros convert IN -o OUT``: YAML -> BT.CPP XML, XML -> YAML (exit 0, 1 refused, 2 usage)."""
    import sys

    source, out = args.file, args.output
    if out != "-" and os.path.exists(out) and os.path.exists(source) and os.path.samefile(out, source):
        print(f"{out}: refusing to overwrite the input file", file=sys.stderr)
        return 2
    to_xml = not source.lower().endswith(".xml")
    wanted = (".xml",) if to_xml else (".yaml", ".yml")
    if out != "-" and not out.lower().endswith(wanted):
        print(f"{out}: bt_ros convert writes {'XML' if to_xml else 'YAML'} for {source}; name the output "
              f"{' or '.join('*' + w for w in wanted)} (or -o - for stdout)", file=sys.stderr)
        return 2
    warnings: list[Diagnostic] = []
    try:
        text = convert(source, node_libraries=tuple(getattr(args, "library", None) or ()), warnings=warnings)
    except ExportError as exc:
        for d in exc.diagnostics:
            print(d, file=sys.stderr)
        return 1
    for d in warnings:
        print(d, file=sys.stderr)
    if out == "-":
        sys.stdout.write(text)
        return 0
    try:
        with open(out, "w", encoding="utf-8") as handle:
            handle.write(text)
    except OSError as exc:
        print(f"{out}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"wrote {out}", file=sys.stderr)
    return 0

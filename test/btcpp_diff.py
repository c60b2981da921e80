"""Differential testing of bt_ros against BehaviorTree.CPP 4.8 (behaviortreepy).

One tree, two engines, compared tick by tick:

* :class:`N` is a tiny neutral tree model whose node ``kind`` is the BT.CPP node ID
  (``Sequence``, ``Parallel``, ``Q`` for a scripted leaf, ``SubTree`` ...);
  :func:`random_tree` builds one from a seed.
* :func:`to_xml` writes it as BT.CPP v4 XML (what BT.CPP gets, and what bt_ros's XML
  importer gets once it exists); :func:`to_yaml` writes the same tree as a bt_ros tree
  document (JSON, which is YAML flow syntax).
* :func:`run_btcpp`, :func:`run_bt_ros_yaml` and :func:`run_bt_ros_tree` run a *plan*
  (a list of ``"tick"`` / ``"halt"`` steps) and return one :class:`Step` per step:
  the root status, the scripted leaves ticked (in order), the scripted leaves halted
  (in order) and the blackboard keys the tree's scripts use.

Scripted leaves: ``Q`` with a script such as ``"R R S"`` returns those statuses one per
tick it receives, then its last one forever, and its position carries over across
activations, like bt_ros's ``status_queue``. The script is the node ID: in BT.CPP
``<Q_RRS name="a"/>`` is a StatefulActionNode registered through behaviortreepy (on_start
and on_running both take the next status, on_halted records the halt), ``<C_SF/>`` a
ConditionNode (S/F only, ticked every time: what BT.CPP trees put in condition places);
:func:`library` writes the node library that maps those IDs to ``status_queue`` leaves
for bt_ros's XML import.

Timers: BT.CPP's Timeout, Delay and Sleep run on wall time, bt_ros's on the clock it is
given (a ManualClock here, never advanced), so only deadlines that never expire in a
test (100 s) are used: what is compared is that they pass ticks (and, for Timeout,
halts) through, not when they fire. Sleep and Delay are in the corpus only, never
halted there (see :data:`RACY_AFTER_HALT`).

What is *not* compared, because it is a documented bt_ros choice (README "Semantics"):
the statuses of finished nodes (BT.CPP resets them to IDLE, bt_ros keeps the last
result); nothing else is normalized. bt_ros's own timing of repeat, retry,
sequence_with_memory and precondition is compared with BT.CPP on trees without them;
with ``btcpp: true`` (what the XML import sets) on every tree. What the generator stays
away from, because BT.CPP 4.8 itself misbehaves there, is named where it is avoided:
:data:`STALE_ACTIONS`, :data:`RACY_AFTER_HALT` (and ``_onHalted`` under a tree-wide
halt), :class:`BtcppRefused`.
"""
from __future__ import annotations

import json
import random
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any, Callable

from bt_ros import ManualClock, Tree, load_string

LETTERS = {"S": "SUCCESS", "F": "FAILURE", "R": "RUNNING"}
#: A deadline no test reaches (ms): timers are compared as pass-throughs only.
NEVER_MS = 100_000


@dataclass
class N:
    """A node: BT.CPP ``kind`` (node ID), ``name``, ``attrs`` (BT.CPP ports), children."""

    kind: str
    name: str
    children: list[N] = field(default_factory=list)
    attrs: dict[str, Any] = field(default_factory=dict)
    #: BT.CPP pre/post conditions (``_skipIf``: code ...), in attribute order.
    conds: dict[str, str] = field(default_factory=dict)

    def iterate(self):
        yield self
        for child in self.children:
            yield from child.iterate()


@dataclass
class Doc:
    """A whole tree: the main tree, named subtrees and the initial blackboard (ints)."""

    root: N
    subtrees: dict[str, N] = field(default_factory=dict)
    blackboard: dict[str, Any] = field(default_factory=dict)
    #: Blackboard keys compared after every step (default: the initial ones).
    watch: list[str] = field(default_factory=list)

    def watched(self) -> list[str]:
        return self.watch or list(self.blackboard)

    def nodes(self) -> list[N]:
        out = list(self.root.iterate())
        for sub in self.subtrees.values():
            out += list(sub.iterate())
        return out

    def leaves(self) -> list[N]:
        return [n for n in self.nodes() if n.kind == "Q"]


@dataclass
class Step:
    status: str
    ticked: list[str]
    halted: list[str]
    blackboard: dict[str, Any]

    def __str__(self) -> str:
        bb = f" bb={self.blackboard}" if self.blackboard else ""
        return f"{self.status:<8} ticked={' '.join(self.ticked) or '-'} halted={' '.join(self.halted) or '-'}{bb}"


# ---------------------------------------------------------------------------------
# Scripts: a tiny language rendered both as BT.CPP script and as bt_ros expression
# ---------------------------------------------------------------------------------

# The scripts used here are a small subset of BT.CPP's language whose bt_ros form is
# plain: ``key := expr`` / ``key = expr`` statements separated by ``;`` over names,
# integers, ``+ - *``, comparisons, parentheses, ``&&``, ``||`` and ``!``. (The full
# language is bt_ros.btcpp.script's business; the XML path of the tests goes through it.)

_STATEMENT = re.compile(r"^\s*([A-Za-z_]\w*)\s*:?=\s*(.+?)\s*$")
_SAFE = re.compile(r"^[\w\s()+\-*<>=!&|']*$")


class Unsupported(ValueError):
    """A tree this module cannot give bt_ros as YAML (the XML import is needed)."""


def expression_of(code: str) -> str:
    """A BT.CPP expression of the subset as a bt_ros expression."""
    if not _SAFE.match(code):
        raise Unsupported(f"script outside the test subset: {code!r}")
    text = code.replace("&&", " and ").replace("||", " or ")
    return re.sub(r"!(?!=)", " not ", text).strip()


def assignments_of(code: str) -> list[tuple[str, str]]:
    """``"n := n + 1; m = 2"`` -> ``[("n", "n + 1"), ("m", "2")]``."""
    out = []
    for statement in code.split(";"):
        if not statement.strip():
            continue
        match = _STATEMENT.match(statement)
        if match is None or match.group(2).startswith("="):
            raise Unsupported(f"script statement outside the test subset: {statement!r}")
        out.append((match.group(1), expression_of(match.group(2))))
    return out


# ---------------------------------------------------------------------------------
# BT.CPP XML
# ---------------------------------------------------------------------------------

def _xml_attr(value: Any) -> str:
    text = str(value).lower() if isinstance(value, bool) else str(value)
    return text.replace("&", "&amp;").replace("<", "&lt;").replace('"', "&quot;").replace(">", "&gt;")


def _xml_node(node: N, indent: int, out: list[str]) -> None:
    pad = "  " * indent
    kind = node.kind
    attrs = dict(node.attrs)
    if kind == "Q":
        tag = leaf_id(attrs.pop("script"), attrs.pop("sync", False))
    elif kind == "SubTree":
        tag = "SubTree"
        if "remap" in attrs:  # inner port = {outer key}
            attrs = {"ID": attrs["ID"], **{inner: "{" + outer + "}" for inner, outer in attrs["remap"].items()}}
        else:
            attrs = {"ID": attrs["ID"], "_autoremap": "true"}
    elif kind.startswith("Switch"):
        tag = kind
        attrs = {"variable": "{" + attrs["variable"] + "}",
                 **{f"case_{i + 1}": case for i, case in enumerate(attrs["cases"])}}
    else:
        tag = kind
    attrs.update(node.conds)
    text = " ".join([f'name="{node.name}"'] + [f'{k}="{_xml_attr(v)}"' for k, v in attrs.items()])
    if not node.children:
        out.append(f"{pad}<{tag} {text}/>")
        return
    out.append(f"{pad}<{tag} {text}>")
    for child in node.children:
        _xml_node(child, indent + 1, out)
    out.append(f"{pad}</{tag}>")


def to_xml(doc: Doc) -> str:
    """The tree as a BT.CPP v4 XML document (main tree ``Main``)."""
    out = ['<root BTCPP_format="4" main_tree_to_execute="Main">']
    trees = {"Main": doc.root, **doc.subtrees}
    for tree_id, root in trees.items():
        out.append(f'  <BehaviorTree ID="{tree_id}">')
        _xml_node(root, 2, out)
        out.append("  </BehaviorTree>")
    out.append("</root>")
    return "\n".join(out) + "\n"


def leaf_id(script: str, sync: bool = False) -> str:
    """The BT.CPP node ID of a scripted leaf: ``"R R S"`` -> ``Q_RRS`` (a stateful
    action); ``sync``: ``"S F"`` -> ``C_SF`` (a condition: ticked every time, never RUNNING)."""
    return ("C_" if sync else "Q_") + "".join(script.split())


def script_of(node_id: str) -> str | None:
    """``Q_RRS`` -> ``"R R S"``; None for any other ID."""
    body = node_id[2:] if node_id[:2] in ("Q_", "C_") else ""
    if node_id.startswith("C_") and "R" in body:
        return None
    return " ".join(body) if body and set(body) <= set(LETTERS) else None


def leaf_ids(doc: Doc, xml: str | None = None) -> set[str]:
    """The IDs of the tree's scripted leaves (also those only named in ``xml``)."""
    ids = {leaf_id(leaf.attrs["script"], leaf.attrs.get("sync", False)) for leaf in doc.leaves()}
    if xml is not None:
        ids |= set(re.findall(r"<([QC]_[RSF]+)\b", xml))
    return ids


def library(doc: Doc, xml: str | None = None) -> dict[str, Any]:
    """The node library (bt_ros.btcpp.library format) that makes each scripted leaf ID a
    ``status_queue``: ``{nodes: {Q_RRS: {kind: status_queue, queue: [RUNNING, ...]}}}``."""
    return {"nodes": {
        node_id: {"kind": "status_queue", "queue": [LETTERS[c] for c in node_id[2:]]}
        for node_id in sorted(leaf_ids(doc, xml))
    }}


# ---------------------------------------------------------------------------------
# bt_ros YAML
# ---------------------------------------------------------------------------------

def _has_kind(kind: str) -> bool:
    from bt_ros.registry import default_registry

    return default_registry().get(kind) is not None


#: BT.CPP's pre/post-condition attributes and bt_ros's ``pre_post`` fields.
CONDITIONS = {"_failureIf": "failure_if", "_successIf": "success_if", "_skipIf": "skip_if",
              "_while": "while"}
POST_SCRIPTS = {"_onSuccess": "on_success", "_onFailure": "on_failure", "_post": "post",
                "_onHalted": "on_halted"}


def _steps(code: str) -> list[dict[str, str]]:
    return [{key: expr} for key, expr in assignments_of(code)]


def _yaml_node(node: N, btcpp: bool) -> dict[str, Any]:
    inner = _yaml_plain(node, btcpp)
    if not node.conds:
        return inner
    wrapper: dict[str, Any] = {"name": f"{node.name}__pp"}
    for attr, code in node.conds.items():
        if attr in CONDITIONS:
            wrapper[CONDITIONS[attr]] = expression_of(code)
        else:
            wrapper[POST_SCRIPTS[attr]] = _steps(code)
    return {"pre_post": {**wrapper, "child": inner}}


def _yaml_plain(node: N, btcpp: bool) -> dict[str, Any]:
    kind, a, name = node.kind, node.attrs, node.name
    kids = [_yaml_node(c, btcpp) for c in node.children]
    timing = {"btcpp": True} if btcpp else {}
    simple = {
        "Sequence": "sequence",
        "ReactiveSequence": "reactive_sequence",
        "SequenceWithMemory": "sequence_with_memory",
        "Fallback": "fallback",
        "ReactiveFallback": "reactive_fallback",
    }
    if kind == "SequenceWithMemory":
        return {"sequence_with_memory": {"name": name, **timing, "children": kids}}
    if kind in simple:
        return {simple[kind]: {"name": name, "children": kids}}
    if kind in ("IfThenElse", "WhileDoElse"):
        return {"if_then_else" if kind == "IfThenElse" else "while_do_else": {"name": name, "children": kids}}
    if kind.startswith("Switch"):
        return {"switch": {"name": name, "variable": a["variable"], "cases": list(a["cases"]), "children": kids}}
    if kind == "Precondition":
        return {"precondition": {"name": name, "if": expression_of(a["if"]), "else": a["else"],
                                 **timing, "child": kids[0]}}
    if kind == "Parallel":
        return {"parallel": {"name": name, "success_threshold": a["success_count"],
                             "failure_threshold": a["failure_count"], "children": kids}}
    decorators = {"Inverter": "inverter", "ForceSuccess": "force_success",
                  "ForceFailure": "force_failure", "RunOnce": "run_once"}
    if kind in decorators:
        return {decorators[kind]: {"name": name, "child": kids[0]}}
    if kind == "Repeat":
        return {"repeat": {"name": name, "count": a["num_cycles"], **timing, "child": kids[0]}}
    if kind == "RetryUntilSuccessful":
        return {"retry": {"name": name, "attempts": a["num_attempts"], **timing, "child": kids[0]}}
    if kind == "KeepRunningUntilFailure":
        if _has_kind("keep_running_until_failure"):
            return {"keep_running_until_failure": {"name": name, "child": kids[0]}}
        return {"repeat": {"name": name, "count": -1, "child": kids[0]}}  # the same, without btcpp
    if kind == "Timeout":
        return {"timeout": {"name": name, "seconds": a["msec"] / 1000, "child": kids[0]}}
    if kind == "Delay":
        return {"delay": {"name": name, "seconds": a["delay_msec"] / 1000, "child": kids[0]}}
    if kind == "Sleep":
        return {"wait": {"name": name, "seconds": a["msec"] / 1000}}
    if kind == "AlwaysSuccess":
        return {"always_success": {"name": name}}
    if kind == "AlwaysFailure":
        return {"always_failure": {"name": name}}
    if kind == "Q":
        return {"status_queue": {"name": name, "queue": [LETTERS[c] for c in a["script"].split()]}}
    if kind == "Script" and _has_kind("script"):
        return {"script": {"name": name, "steps": _steps(a["code"])}}
    if kind == "Script":
        # one set per statement, in order: later statements see earlier results
        sets = [{"set": {"name": f"{name}_{i}", "values": {key: expr}}}
                for i, (key, expr) in enumerate(assignments_of(a["code"]))]
        if len(sets) == 1:
            sets[0]["set"]["name"] = name
            return sets[0]
        return {"sequence": {"name": name, "children": sets}}
    if kind == "ScriptCondition":
        return {"check": {"name": name, "expr": expression_of(a["code"])}}
    if kind == "SubTree":
        return {"subtree": {"tree": _remapped_id(a) if "remap" in a else a["ID"], "name": name}}
    raise ValueError(f"no bt_ros form for {kind}")


def _remapped_id(attrs: dict[str, Any]) -> str:
    return attrs["ID"] + "__" + "_".join(f"{k}_{v}" for k, v in sorted(attrs["remap"].items()))


def renamed(node: N, mapping: dict[str, str]) -> N:
    """A copy of a subtree body with its blackboard keys renamed (what a SubTree's
    ``inner="{outer}"`` ports mean, for a YAML tree with one blackboard)."""
    def text(code: str) -> str:
        return re.sub(r"\b[A-Za-z_]\w*\b", lambda m: mapping.get(m.group(0), m.group(0)), code)

    attrs = dict(node.attrs)
    if "code" in attrs:
        attrs["code"] = text(attrs["code"])
    if "if" in attrs:
        attrs["if"] = text(attrs["if"])
    if "variable" in attrs:
        attrs["variable"] = mapping.get(attrs["variable"], attrs["variable"])
    if "remap" in attrs:
        raise Unsupported("a remapped subtree inside a remapped subtree")
    return N(node.kind, node.name, [renamed(c, mapping) for c in node.children], attrs,
             {k: text(v) for k, v in node.conds.items()})


def to_yaml(doc: Doc, btcpp: bool = False) -> str:
    """The same tree as a bt_ros tree document (JSON: valid YAML); ``btcpp``: with
    BehaviorTree.CPP timing on every kind that has the option (what the XML importer sets)."""
    out: dict[str, Any] = {}
    if doc.blackboard:
        out["blackboard"] = dict(doc.blackboard)
    out["root"] = _yaml_node(doc.root, btcpp)
    subtrees = dict(doc.subtrees)
    for node in doc.nodes():
        if node.kind == "SubTree" and "remap" in node.attrs:
            subtrees[_remapped_id(node.attrs)] = renamed(doc.subtrees[node.attrs["ID"]], node.attrs["remap"])
    if subtrees:
        out["subtrees"] = {k: _yaml_node(v, btcpp) for k, v in subtrees.items()}
        for sub, body in zip(subtrees.values(), out["subtrees"].values()):
            if sub.kind != "Q":  # its root takes the name of each use (a leaf keeps its own)
                next(iter(body.values())).pop("name", None)
    return json.dumps(out, indent=1) + "\n"


# ---------------------------------------------------------------------------------
# Random trees
# ---------------------------------------------------------------------------------

#: The remapping of generated SubTrees with ports: inside, n is the parent's m and m its n.
SWAP = {"n": "m", "m": "n", "mode": "mode"}

CONTROLS = ("Sequence", "ReactiveSequence", "SequenceWithMemory", "Fallback", "ReactiveFallback", "Parallel")
DECORATORS = ("Inverter", "ForceSuccess", "ForceFailure", "Repeat", "RetryUntilSuccessful",
              "KeepRunningUntilFailure", "RunOnce", "Timeout")
KEYS = ("n", "m")


class _Gen:
    def __init__(self, rng: random.Random, scripts: bool, subtrees: bool, extra: bool = False) -> None:
        self.rng = rng
        self.extra = extra
        self.count = 0
        self.scripts = scripts
        self.subtrees_allowed = subtrees
        self.subtrees: dict[str, N] = {}

    def name(self, prefix: str) -> str:
        self.count += 1
        return f"{prefix}{self.count}"

    def leaf(self) -> N:
        r = self.rng.random()
        if self.scripts and r < 0.12:
            return N("Script", self.name("s"), attrs={"code": self.script()})
        if self.scripts and r < 0.22:
            return N("ScriptCondition", self.name("c"), attrs={"code": self.condition()})
        if r < 0.27:
            return N(self.rng.choice(["AlwaysSuccess", "AlwaysFailure"]), self.name("k"))
        length = self.rng.randint(1, 4)
        script = " ".join(self.rng.choice("SFRRS") for _ in range(length))
        return N("Q", self.name("a"), attrs={"script": script})

    def script(self) -> str:
        return "; ".join(
            f"{key} := {key} {self.rng.choice('+-*')} {self.rng.randint(1, 3)}"
            for key in (self.rng.choice(KEYS) for _ in range(self.rng.randint(1, 2))))

    def condition(self) -> str:
        code = f"{self.rng.choice(KEYS)} {self.rng.choice(['<', '>=', '==', '!='])} {self.rng.randint(0, 4)}"
        if self.rng.random() < 0.3:
            code = f"!({code}) || {self.rng.choice(KEYS)} > 1"
        return code

    def node(self, depth: int) -> N:
        node = self._node(depth)
        if self.extra and node.kind != "SubTree" and self.rng.random() < 0.15:
            for attr in self.rng.sample(sorted(CONDITIONS) + sorted(POST_SCRIPTS), self.rng.randint(1, 2)):
                if attr == "_onHalted" and node.kind != "Q":
                    continue  # see SKIPPED_BUT_RUNNING
                node.conds[attr] = self.condition() if attr in CONDITIONS else self.script()
        return node

    def _node(self, depth: int) -> N:
        rng = self.rng
        r = rng.random()
        if depth <= 0 or r < 0.3:
            return self.leaf()
        if self.subtrees_allowed and r < 0.36 and len(self.subtrees) < 2:
            tree_id = f"T{len(self.subtrees) + 1}"
            self.subtrees[tree_id] = N("AlwaysSuccess", "reserved")  # no nested use of itself
            root = self.node(depth - 1)
            if root.kind == "Q":  # reported by name: a subtree use would rename a bare leaf root
                root = N("Sequence", self.name("x"), [root])
            self.subtrees[tree_id] = root
            use = N("SubTree", self.name("t"), attrs={"ID": tree_id})
            if self.extra and rng.random() < 0.5 and not any(n.kind == "SubTree" for n in root.iterate()):
                use.attrs["remap"] = dict(SWAP)  # ports instead of _autoremap
            return use
        if self.extra and r < 0.42:
            kind = rng.choice(["IfThenElse", "WhileDoElse", "Switch2", "Switch3"])
            if kind.startswith("Switch"):
                cases = [str(c) for c in rng.sample(range(4), int(kind[-1]))]
                return N(kind, self.name("w"), [self.node(depth - 1) for _ in range(len(cases) + 1)],
                         {"variable": "mode", "cases": cases})
            children = [self.node(depth - 1) for _ in range(rng.randint(2, 3))]
            if children[0].kind == "Q":  # a condition in BT.CPP style: see STALE_ACTIONS
                children[0].attrs = {"script": " ".join(rng.choice("SF") for _ in range(3)), "sync": True}
            children[0].conds = {}
            return N(kind, self.name("i"), children)
        if self.extra and r < 0.46:
            return N("Precondition", self.name("q"), [self.node(depth - 1)],
                     {"if": self.condition(), "else": rng.choice(["FAILURE", "SUCCESS", "RUNNING"])})
        if r < 0.7:
            kind = rng.choice(CONTROLS)
            children = [self.node(depth - 1) for _ in range(rng.randint(1, 4))]
            node = N(kind, self.name("p" if kind == "Parallel" else "x"), children)
            if kind == "Parallel":
                n = len(children)
                m = rng.randint(1, n)
                f = rng.randint(1, n - m + 1)
                node.attrs = {"success_count": m - n - 1 if rng.random() < 0.15 else m,
                              "failure_count": f - n - 1 if rng.random() < 0.15 else f}
            return node
        kind = rng.choice(DECORATORS)
        node = N(kind, self.name("d"), [self.node(depth - 1)])
        if kind == "Repeat":
            node.attrs = {"num_cycles": rng.choice([1, 2, 3, -1])}
        elif kind == "RetryUntilSuccessful":
            node.attrs = {"num_attempts": rng.choice([1, 2, 3, -1])}
        elif kind == "RunOnce":
            node.attrs = {"then_skip": False}
        elif kind == "Timeout":
            node.attrs = {"msec": NEVER_MS}
        return node


def random_tree(seed: int, depth: int = 4, scripts: bool = True, subtrees: bool = True,
                extra: bool = False) -> Doc:
    """A reproducible random tree over the built-in nodes and scripted leaves; ``extra``:
    also IfThenElse, WhileDoElse, Switch2/3, Precondition and pre/post conditions."""
    gen = _Gen(random.Random(seed), scripts, subtrees, extra)
    root = gen.node(depth)
    bb: dict[str, Any] = {key: gen.rng.randint(0, 2) for key in KEYS} if scripts else {}
    if extra:
        bb["mode"] = str(gen.rng.randint(0, 3))  # BT.CPP's Switch reads a string
    return Doc(root, gen.subtrees, bb, [key for key in KEYS if key in bb])


#: BT.CPP 4.8's StatefulActionNode ticked again while its status is still SUCCESS or
#: FAILURE (its parent did not reset it) returns that status without running at all.
#: IfThenElse (two children, the condition failed) and WhileDoElse (the condition,
#: re-ticked while a branch runs) leave their condition so, so the generator puts a
#: condition leaf there (``C_...``: a ConditionNode, ticked every time), as BT.CPP trees do.
#: For the same reason BT.CPP skips the pre-conditions of such a condition child
#: (``_failureIf`` and the others are checked only on an IDLE node): the generator puts
#: none there.
STALE_ACTIONS = ("IfThenElse", "WhileDoElse")


#: BT.CPP 4.8's controls and decorators set themselves RUNNING when their tick starts;
#: one whose children are all SKIPPED returns SKIPPED but keeps that RUNNING status
#: (TreeNode::executeTick does not store SKIPPED), so its parent later halts it, which
#: runs its ``_onHalted`` script although it never ran. The generator puts ``_onHalted``
#: on leaves only.
SKIPPED_BUT_RUNNING = "_onHalted on a control or decorator"


#: BT.CPP 4.8's Sleep and Delay cancel their timer on halt, and the cancelled timer's
#: handler, run later on the timer thread, clears the flag of the *next* activation:
#: a Sleep restarted right after a halt (by the plan, a parallel or a reactive parent)
#: may succeed at once, a Delay fail. A race on wall time in BT.CPP, so the generator
#: uses neither, and a plan never halts a tree that holds one (the corpus's timers.xml
#: never halts them).
RACY_AFTER_HALT = ("Sleep", "Delay")
#: Nor a tree with ``_onHalted``: BT.CPP's Tree::haltTree() calls haltNode() on the root
#: and then on every node, so every ``_onHalted`` script runs, running or not, the
#: root's twice; bt_ros runs it once, for a node that was RUNNING (as BT.CPP does when a
#: parent halts a child). Halts from parents are compared.


def random_plan(seed: int, doc: Doc | None = None, ticks: int = 8) -> list[str]:
    """Mostly ticks, sometimes a halt of the whole tree in between."""
    rng = random.Random(seed * 7919 + 1)
    plan = ["tick"] * ticks
    racy = doc is not None and any(
        n.kind in RACY_AFTER_HALT or "_onHalted" in n.conds for n in doc.nodes())
    if rng.random() < 0.3 and not racy:
        plan.insert(rng.randint(1, ticks - 1), "halt")
    return plan


# ---------------------------------------------------------------------------------
# Runners
# ---------------------------------------------------------------------------------

def _btcpp_value(bb: Any, key: str) -> Any:
    if key not in bb.get_keys():
        return None
    try:
        return bb.get_double(key)
    except Exception:  # noqa: BLE001 - not a number: read it as text
        return bb.get_string(key)


class BtcppRefused(RuntimeError):
    """BehaviorTree.CPP itself throws on this tree (e.g. 4.8's WhileDoElse whose condition
    is SKIPPED tries to set itself IDLE): there is nothing to compare with."""


def run_btcpp(doc: Doc, plan: list[str], xml: str | None = None) -> list[Step]:
    """Run the plan on BehaviorTree.CPP (behaviortreepy) and record every step; ``xml``:
    the text to load instead of :func:`to_xml` of ``doc`` (its ``Q_`` IDs are registered)."""
    import behaviortreepy as btcpp

    status_of = {"S": btcpp.NodeStatus.SUCCESS, "F": btcpp.NodeStatus.FAILURE, "R": btcpp.NodeStatus.RUNNING}
    factory = btcpp.BehaviorTreeFactory()
    ticked: list[str] = []
    halted: list[str] = []
    position: dict[int, int] = {}  # by node uid: one queue per instance, as in bt_ros

    def register(node_id: str) -> None:
        script = list(node_id[2:])

        def step(node: Any) -> Any:
            ticked.append(node.name())
            uid = node.uid()
            i = position.get(uid, 0)
            position[uid] = i + 1
            return status_of[script[min(i, len(script) - 1)]]

        def halt(node: Any) -> None:
            halted.append(node.name())

        if node_id.startswith("C_"):
            factory.register_simple_condition(node_id, step)
        else:
            factory.register_simple_stateful_action(node_id, step, step, halt)

    for node_id in sorted(leaf_ids(doc, xml)):
        register(node_id)
    bb = btcpp.Blackboard.create()
    for key, value in doc.blackboard.items():
        if isinstance(value, str):
            bb.set_string(key, value)
        else:
            bb.set_int(key, value)
    tree = factory.create_tree_from_text(xml if xml is not None else to_xml(doc), bb)
    steps = []
    for action in plan:
        ticked.clear()
        halted.clear()
        if action == "halt":
            tree.halt_tree()
            status = "IDLE"
        else:
            try:
                status = tree.tick_exactly_once().name
            except RuntimeError as exc:  # BT.CPP's LogicError/RuntimeError
                raise BtcppRefused(f"BT.CPP 4.8 throws at step {len(steps) + 1}: {exc}") from None
        root_bb = tree.root_blackboard()
        values = {key: _btcpp_value(root_bb, key) for key in doc.watched()}
        steps.append(Step(status, list(ticked), list(halted), values))
    return steps


def run_bt_ros_tree(tree: Tree, doc: Doc, plan: list[str]) -> list[Step]:
    """Run the plan on a loaded bt_ros tree (from YAML or from the XML importer); the
    initial blackboard is the tree's, with ``doc.blackboard`` on top (BT.CPP gets it
    as the blackboard the tree is created with)."""
    if doc.blackboard:
        tree.blackboard.update(doc.blackboard)
    tree.bind(clock=ManualClock())
    queues = {id(n) for n in tree.nodes if n.KIND == "status_queue"}
    ticked: list[str] = []
    halted: list[str] = []

    def on_tick(node: Any) -> None:
        if id(node) in queues:
            ticked.append(node.name)

    def on_halt(node: Any) -> None:
        if id(node) in queues:
            halted.append(node.name)

    steps = []
    for action in plan:
        ticked.clear()
        halted.clear()
        with tree.traced(on_tick, on_halt):
            if action == "halt":
                tree.halt()
                status = "IDLE"
            else:
                status = tree.tick().name
        data = tree.blackboard.data
        values = {key: float(data[key]) if isinstance(data.get(key), (int, float))
                  and not isinstance(data.get(key), bool) else data.get(key) for key in doc.watched()}
        steps.append(Step(status, list(ticked), list(halted), values))
    return steps


#: Loads are bounded in wall time (5 s by default); a loaded CI machine must not fail a
#: comparison, so the tests allow more.
LOAD_TIMEOUT_S = 120.0


def limits(**kwargs: Any) -> Any:
    from bt_ros.loader import LoadLimits

    return LoadLimits(timeout_s=LOAD_TIMEOUT_S, **kwargs)


def run_bt_ros_yaml(doc: Doc, plan: list[str], btcpp: bool = True) -> list[Step]:
    tree = load_string(to_yaml(doc, btcpp), filename="<generated>", limits=limits())
    return run_bt_ros_tree(tree, doc, plan)


def run_bt_ros_default(doc: Doc, plan: list[str]) -> list[Step]:
    """bt_ros's own timing (no ``btcpp`` option)."""
    return run_bt_ros_yaml(doc, plan, btcpp=False)


def first_difference(a: list[Step], b: list[Step]) -> int | None:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return i
    return None if len(a) == len(b) else min(len(a), len(b))


def explain(doc: Doc, plan: list[str], ours: list[Step], theirs: list[Step]) -> str:
    """A readable report of both runs side by side, with the XML."""
    scripts = ", ".join(f"{n.name}: {n.attrs['script']}" for n in doc.leaves())
    lines = [to_xml(doc), f"scripts: {scripts}; blackboard: {doc.blackboard}", "step  action  bt_ros | BT.CPP"]
    for i, action in enumerate(plan):
        mark = "  " if ours[i] == theirs[i] else "!!"
        lines.append(f"{mark}{i + 1:>3} {action:<5} {ours[i]}")
        lines.append(f"{'':>11} {theirs[i]}")
    return "\n".join(lines)


def compare(doc: Doc, plan: list[str],
            bt_ros: Callable[[Doc, list[str]], list[Step]] = run_bt_ros_yaml) -> str | None:
    """None when both engines agree on every step, else the side-by-side report."""
    ours = bt_ros(doc, plan)
    theirs = run_btcpp(doc, plan)
    if first_difference(ours, theirs) is None:
        return None
    return explain(doc, plan, ours, theirs)


# ---------------------------------------------------------------------------------
# Hand-written XML (the corpus) into the model, for the YAML path
# ---------------------------------------------------------------------------------

_INT_PORTS = {"success_count", "failure_count", "num_cycles", "num_attempts", "msec", "delay_msec"}
_KNOWN = set(CONTROLS) | set(DECORATORS) | {"Delay",
    "AlwaysSuccess", "AlwaysFailure", "Sleep", "Script", "ScriptCondition", "SubTree",
    "IfThenElse", "WhileDoElse", "Precondition", *(f"Switch{n}" for n in range(2, 7))}
_PLAN = re.compile(r"<!--\s*plan:\s*([a-z\s]+?)\s*-->")


def plan_of(xml: str, default_ticks: int = 10) -> list[str]:
    """The plan a corpus file asks for in a ``<!-- plan: tick tick halt tick -->`` comment."""
    match = _PLAN.search(xml)
    plan = match.group(1).split() if match else ["tick"] * default_ticks
    if not set(plan) <= {"tick", "halt"}:
        raise ValueError(f"bad plan {plan}")
    return plan


def from_xml(xml: str) -> Doc:
    """A corpus file (trusted test data) as the model. Raises :class:`Unsupported` for
    what has no YAML form here (pre/post conditions, remapped subtree ports, other IDs):
    those files are compared through the XML importer only."""
    top = ET.fromstring(xml)
    trees = {bt.get("ID"): bt for bt in top.iter("BehaviorTree")}
    main = top.get("main_tree_to_execute") or next(iter(trees))
    counter = [0]
    watch: list[str] = []

    def convert(element: ET.Element) -> N:
        tag = element.tag
        counter[0] += 1
        name = element.get("name") or f"{tag.lower()}{counter[0]}"
        attrs: dict[str, Any] = {}
        conds: dict[str, str] = {}
        for key, value in element.attrib.items():
            if key == "name":
                continue
            if key in CONDITIONS or key in POST_SCRIPTS:
                conds[key] = value
                expression_of(value) if key in CONDITIONS else assignments_of(value)
                if key in POST_SCRIPTS:
                    watch.extend(k for k, _ in assignments_of(value) if k not in watch)
                continue
            if key.startswith("_") and not (tag == "SubTree" and key == "_autoremap"):
                raise Unsupported(f"{tag} {name}: {key} needs the XML importer")
            attrs[key] = int(value) if key in _INT_PORTS else value
        script = script_of(tag)
        if script is not None:
            return N("Q", name, attrs={"script": script, "sync": tag.startswith("C_")}, conds=conds)
        if tag not in _KNOWN:
            raise Unsupported(f"node ID {tag} needs the XML importer")
        if tag == "SubTree":
            if set(attrs) != {"ID", "_autoremap"} or attrs["_autoremap"] != "true":
                raise Unsupported(f"SubTree {name}: port remapping needs the XML importer")
        if tag == "RunOnce" and attrs.get("then_skip", "true") != "false":
            raise Unsupported("RunOnce then_skip=true has no bt_ros kind of its own (the importer writes a pre_post with a flag)")
        if tag == "Script":
            watch.extend(key for key, _ in assignments_of(attrs["code"]) if key not in watch)
        if tag == "ScriptCondition":
            expression_of(attrs["code"])
        if tag == "Parallel":
            attrs.setdefault("success_count", -1)
            attrs.setdefault("failure_count", 1)
        if tag.startswith("Switch"):
            variable = attrs.pop("variable")
            if not (variable.startswith("{") and variable.endswith("}")):
                raise Unsupported(f"Switch {name}: a literal variable")
            attrs = {"variable": variable[1:-1],
                     "cases": [attrs[f"case_{i}"] for i in range(1, int(tag[-1]) + 1)]}
        if tag == "Precondition":
            attrs.setdefault("else", "FAILURE")
        return N(tag, name, [convert(child) for child in element], attrs, conds)

    def tree(tree_id: str) -> N:
        children = list(trees[tree_id])
        if len(children) != 1:
            raise ValueError(f"BehaviorTree {tree_id} must have one root element")
        return convert(children[0])

    root = tree(main)
    subtrees = {tree_id: tree(tree_id) for tree_id in trees if tree_id != main}
    return Doc(root, subtrees, {}, watch)


@dataclass
class Case:
    """One corpus file: its XML, plan and watched keys, and the model when the YAML path
    can express it (else ``unsupported`` says why)."""

    path: str
    xml: str
    plan: list[str]
    doc: Doc
    unsupported: str | None = None


def corpus_case(path: str) -> Case:
    with open(path, encoding="utf-8") as f:
        xml = f.read()
    watch = list(dict.fromkeys(re.findall(r"([A-Za-z_]\w*)\s*:=", xml)))
    try:
        doc = from_xml(xml)
        doc.watch = watch
        reason = None
    except Unsupported as exc:
        doc, reason = Doc(N("AlwaysSuccess", "none"), watch=watch), str(exc)
    return Case(path, xml, plan_of(xml), doc, reason)


# ---------------------------------------------------------------------------------
# A longer sweep than the test suite's: python test/btcpp_diff.py --count 5000 [--xml]
# ---------------------------------------------------------------------------------

def run_bt_ros_xml(doc: Doc, plan: list[str]) -> list[Step]:
    """The XML path outside pytest: the same XML BT.CPP gets, through bt_ros's importer."""
    import os
    import tempfile

    from bt_ros import load_file

    xml = to_xml(doc)
    with tempfile.TemporaryDirectory() as tmp:
        tree_file, library_file = os.path.join(tmp, "tree.xml"), os.path.join(tmp, "queues.yaml")
        with open(tree_file, "w", encoding="utf-8") as f:
            f.write(xml)
        with open(library_file, "w", encoding="utf-8") as f:
            f.write(json.dumps(library(doc, xml)))
        tree = load_file(tree_file, limits=limits(node_libraries=(library_file,)))
    return run_bt_ros_tree(tree, doc, plan)


def sweep(start: int, count: int, xml: bool) -> int:
    """Compare ``count`` generated trees from seed ``start``; prints counts, returns the
    number of trees that differ."""
    paths: list[tuple[str, Callable[[Doc, list[str]], list[Step]]]] = [("yaml", run_bt_ros_yaml)]
    if xml:
        paths.append(("xml", run_bt_ros_xml))
    counts = dict.fromkeys(["trees", "steps", "leaf_ticks", "leaf_halts", "btcpp_throws"], 0)
    differ: list[str] = []
    for seed in range(start, start + count):
        doc = random_tree(seed, extra=True)
        plan = random_plan(seed, doc)
        try:
            theirs = run_btcpp(doc, plan)
        except BtcppRefused:
            counts["btcpp_throws"] += 1
            continue
        counts["trees"] += 1
        counts["steps"] += len(plan)
        counts["leaf_ticks"] += sum(len(s.ticked) for s in theirs)
        counts["leaf_halts"] += sum(len(s.halted) for s in theirs)
        for name, run in paths:
            if first_difference(run(doc, plan), theirs) is not None:
                differ.append(f"{name}:{seed}")
    print(" ".join(f"{k}={v}" for k, v in counts.items()), f"paths={'+'.join(p for p, _ in paths)}",
          f"differ={len(differ)}", " ".join(differ[:20]))
    return len(differ)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="bt_ros against BehaviorTree.CPP on generated trees")
    parser.add_argument("--start", type=int, default=100_000)
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--xml", action="store_true", help="also load the XML through bt_ros.btcpp")
    options = parser.parse_args()
    raise SystemExit(1 if sweep(options.start, options.count, options.xml) else 0)

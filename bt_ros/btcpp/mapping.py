"""The one table between BehaviorTree.CPP v4 built-in nodes and bt_ros kinds.

Import (XML -> bt_ros), export (bt_ros -> XML) and the differential tests all read
this module, so the correspondence, the port lists and the value conversions are
written once. It is data plus small pure functions; nothing here parses XML.

Data structure
--------------
``BUILTINS``: ``{BT.CPP node ID: Builtin}``. A :class:`Builtin` says

- ``category``: BT.CPP's node type (``control``, ``decorator``, ``action``,
  ``condition``, ``subtree``), as ``<TreeNodesModel>`` and Groot2 name it;
- ``kind``: the bt_ros kind it becomes (``None``: refused, see ``note``);
- ``ports``: BT.CPP's own port list, in BT.CPP's order (a :class:`Port` each: name,
  direction, BT.CPP type name, BT.CPP default, and the bt_ros field it fills with the
  conversion to apply: ``convert`` names one of :data:`CONVERSIONS`);
- ``handled_by``: ``None`` when the port -> field table says everything; else the
  name of the piece of code that maps it (``"script"`` for Script/ScriptCondition/
  Precondition and the Switch nodes, whose ports are BT.CPP script text translated by
  :mod:`bt_ros.btcpp.script`; ``"set_blackboard"``; ``"subtree"``).

``KIND_TO_ID``: ``{bt_ros kind: BT.CPP node ID}`` for kinds with one obvious BT.CPP
form (export). Kinds missing there (``guard``, ``check``, ``log``, ``state_machine``,
the ROS leaves ...) have no built-in BT.CPP equivalent; the exporter decides.

``PRECONDITIONS`` / ``POSTCONDITIONS``: the ``_``-attributes BT.CPP accepts on every
node. ``ELEMENT_SPELLINGS``: the generic element names (``<Action ID="X"/>``).

Conversions (``to_field`` / ``to_port``)
----------------------------------------
``ms`` (msec -> seconds), ``int`` (whole number), ``count`` (whole number, -1 =
forever: num_cycles -> count, num_attempts -> attempts), ``threshold`` (whole number,
-1 = all children: success_count/failure_count -> success_threshold/
failure_threshold, which bt_ros reads the same way), ``bool``, ``status``, ``text``.
A port written as a blackboard reference (``{key}``) cannot fill a bt_ros field that
is fixed at load time; :func:`to_field` refuses it (``PortValueError``).

This table only grows: names are never renamed, so the other helpers can rely on them.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

__all__ = [
    "BUILTINS",
    "CONVERSIONS",
    "ELEMENT_SPELLINGS",
    "KIND_TO_ID",
    "POSTCONDITIONS",
    "PRECONDITIONS",
    "Builtin",
    "Port",
    "PortValueError",
    "blackboard_key",
    "builtin",
    "literal",
    "to_field",
    "to_port",
]


@dataclass(frozen=True)
class Port:
    """One BT.CPP port of a built-in node, and the bt_ros field it fills (if any)."""

    name: str
    direction: str = "input"  # "input" | "output" | "inout" (BT.CPP's Input/Output/BidirectionalPort)
    type: str = "std::string"  # BT.CPP's type name, as <TreeNodesModel> writes it
    default: str | None = None  # BT.CPP's default, as written in XML; None: none (the port must be given)
    field: str | None = None  # the bt_ros field it fills; None: handled by code (see Builtin.handled_by)
    convert: str = "text"  # one of CONVERSIONS
    doc: str = ""

    @property
    def required(self) -> bool:
        """BT.CPP has no default for it: a tree that leaves it out cannot run there."""
        return self.default is None and self.direction == "input"


@dataclass(frozen=True)
class Builtin:
    """A BehaviorTree.CPP built-in node and what it is in bt_ros."""

    node_id: str
    category: str  # "control" | "decorator" | "action" | "condition" | "subtree"
    kind: str | None  # the bt_ros kind; None: no bt_ros form (refused, ``note`` says why)
    ports: tuple[Port, ...] = ()
    handled_by: str | None = None  # None: the ports table says it all
    note: str = ""  # differences in behaviour, or why it is refused

    def port(self, name: str) -> Port | None:
        for port in self.ports:
            if port.name == name:
                return port
        return None


_CONTROL, _DECORATOR, _ACTION, _CONDITION = "control", "decorator", "action", "condition"


def _switch(n: int) -> Builtin:
    return Builtin(
        f"Switch{n}", _CONTROL, "switch",
        (Port("variable", doc="the blackboard entry compared with the cases"),
         *(Port(f"case_{i}", doc="a value (or an enum name) the variable is compared with") for i in range(1, n + 1))),
        handled_by="script",
        note=f"{n} cases and a default child (the last one)",
    )


_BUILTIN_LIST: tuple[Builtin, ...] = (
    # -- controls ----------------------------------------------------------------
    Builtin("Sequence", _CONTROL, "sequence"),
    Builtin("ReactiveSequence", _CONTROL, "reactive_sequence"),
    Builtin("SequenceWithMemory", _CONTROL, "sequence_with_memory"),
    Builtin("Fallback", _CONTROL, "fallback"),
    Builtin("ReactiveFallback", _CONTROL, "reactive_fallback"),
    Builtin("Parallel", _CONTROL, "parallel", (
        Port("success_count", type="int", default="-1", field="success_threshold", convert="threshold",
             doc="children that must succeed (-1: all)"),
        Port("failure_count", type="int", default="1", field="failure_threshold", convert="threshold",
             doc="children whose failure fails the parallel (-1: all)"),
    ), note="BT.CPP's failure_count defaults to 1; the import always writes failure_threshold"),
    Builtin("ParallelAll", _CONTROL, None, (
        Port("max_failures", type="int", default="1"),
    ), note="not supported: bt_ros's parallel decides as soon as the outcome is certain; ParallelAll always waits for every child"),
    Builtin("IfThenElse", _CONTROL, "if_then_else"),
    Builtin("WhileDoElse", _CONTROL, "while_do_else"),
    *(_switch(n) for n in range(2, 7)),
    # -- decorators --------------------------------------------------------------
    Builtin("Inverter", _DECORATOR, "inverter"),
    Builtin("ForceSuccess", _DECORATOR, "force_success"),
    Builtin("ForceFailure", _DECORATOR, "force_failure"),
    Builtin("Repeat", _DECORATOR, "repeat", (
        Port("num_cycles", type="int", field="count", convert="count",
             doc="successful runs of the child (-1: forever)"),
    ), note="bt_ros starts each new run on the next tick (BT.CPP loops inside one tick)"),
    Builtin("RetryUntilSuccessful", _DECORATOR, "retry", (
        Port("num_attempts", type="int", field="attempts", convert="count",
             doc="runs of the child in all (-1: forever)"),
    ), note="bt_ros starts each new run on the next tick (BT.CPP loops inside one tick)"),
    Builtin("KeepRunningUntilFailure", _DECORATOR, "keep_running_until_failure"),
    Builtin("Timeout", _DECORATOR, "timeout", (
        Port("msec", type="unsigned int", field="seconds", convert="ms", doc="milliseconds"),
    )),
    Builtin("Delay", _DECORATOR, "delay", (
        Port("delay_msec", type="unsigned int", field="seconds", convert="ms", doc="milliseconds"),
    )),
    Builtin("RunOnce", _DECORATOR, "run_once", (
        Port("then_skip", type="bool", default="true",
             doc="true: later activations are SKIPPED; false: they return the first result"),
    ), note="then_skip=false is bt_ros's run_once (the first result again); then_skip=true (BT.CPP's "
            "default, SKIPPED after the first run) is imported as a pre_post around the child with a "
            "flag of its own"),
    Builtin("Precondition", _DECORATOR, "precondition", (
        Port("if", doc="a BT.CPP script condition"),
        Port("else", type="NodeStatus", default="FAILURE", doc="returned when the condition is false"),
    ), handled_by="script"),
    Builtin("LoopInt", _DECORATOR, None, (
        Port("queue", type="std::shared_ptr<std::deque<int>>"), Port("if_empty", type="NodeStatus", default="SUCCESS"),
        Port("value", direction="output", type="int"),
    ), note="not supported: bt_ros has no queue-popping loop"),
    Builtin("LoopDouble", _DECORATOR, None, (
        Port("queue", type="std::shared_ptr<std::deque<double>>"), Port("if_empty", type="NodeStatus", default="SUCCESS"),
        Port("value", direction="output", type="double"),
    ), note="not supported: bt_ros has no queue-popping loop"),
    Builtin("LoopString", _DECORATOR, None, (
        Port("queue", type="std::shared_ptr<std::deque<std::string>>"),
        Port("if_empty", type="NodeStatus", default="SUCCESS"), Port("value", direction="output"),
    ), note="not supported: bt_ros has no queue-popping loop"),
    Builtin("LoopBool", _DECORATOR, None, (
        Port("queue", type="std::shared_ptr<std::deque<bool>>"), Port("if_empty", type="NodeStatus", default="SUCCESS"),
        Port("value", direction="output", type="bool"),
    ), note="not supported: bt_ros has no queue-popping loop"),
    Builtin("SkipUnlessUpdated", _DECORATOR, None, (Port("entry"),),
            note="not supported: bt_ros's blackboard keeps no sequence numbers"),
    Builtin("WaitValueUpdate", _DECORATOR, None, (Port("entry"),),
            note="not supported: bt_ros's blackboard keeps no sequence numbers"),
    # -- leaves --------------------------------------------------------------------
    Builtin("AlwaysSuccess", _ACTION, "always_success"),
    Builtin("AlwaysFailure", _ACTION, "always_failure"),
    Builtin("Sleep", _ACTION, "wait", (
        Port("msec", type="unsigned int", field="seconds", convert="ms", doc="milliseconds"),
    )),
    Builtin("SetBlackboard", _ACTION, "set", (
        Port("value", doc="a literal, or {key} to copy another entry"),
        Port("output_key", direction="inout", doc="the entry written"),
    ), handled_by="set_blackboard"),
    Builtin("UnsetBlackboard", _ACTION, None, (Port("key"),),
            note="not supported: bt_ros has no way to remove a blackboard entry"),
    Builtin("Script", _ACTION, "script", (Port("code", doc="BT.CPP script statements"),), handled_by="script"),
    Builtin("ScriptCondition", _CONDITION, "check", (Port("code", doc="a BT.CPP script condition"),),
            handled_by="script"),
    Builtin("WasEntryUpdated", _CONDITION, None, (Port("entry"),),
            note="not supported: bt_ros's blackboard keeps no sequence numbers"),
    # -- subtrees ----------------------------------------------------------------
    Builtin("SubTree", "subtree", "subtree", (
        Port("_autoremap", type="bool", default="false",
             doc="entries of the subtree named like an entry of the parent are the parent's"),
    ), handled_by="subtree"),
)

BUILTINS: dict[str, Builtin] = {b.node_id: b for b in _BUILTIN_LIST}

#: bt_ros kind -> the BT.CPP node ID that writes it (export). Only unambiguous forms.
KIND_TO_ID: dict[str, str] = {
    "sequence": "Sequence",
    "reactive_sequence": "ReactiveSequence",
    "sequence_with_memory": "SequenceWithMemory",
    "fallback": "Fallback",
    "reactive_fallback": "ReactiveFallback",
    "parallel": "Parallel",
    "if_then_else": "IfThenElse",
    "while_do_else": "WhileDoElse",
    "inverter": "Inverter",
    "force_success": "ForceSuccess",
    "force_failure": "ForceFailure",
    "repeat": "Repeat",
    "retry": "RetryUntilSuccessful",
    "keep_running_until_failure": "KeepRunningUntilFailure",
    "timeout": "Timeout",
    "delay": "Delay",
    "run_once": "RunOnce",
    "precondition": "Precondition",
    "always_success": "AlwaysSuccess",
    "always_failure": "AlwaysFailure",
    "wait": "Sleep",
    "script": "Script",
}

#: Attributes BT.CPP accepts on every node before it is ticked (a BT.CPP script each).
PRECONDITIONS = ("_failureIf", "_successIf", "_skipIf", "_while")
#: Attributes run after the node finishes or is halted (BT.CPP script statements).
POSTCONDITIONS = ("_onSuccess", "_onFailure", "_post", "_onHalted")
#: Other attributes every node may have: its name, and the unique id Groot2 writes.
COMMON_ATTRIBUTES = ("name", "_uid", "_fullpath", "_description")

#: Nav2's own control and decorator nodes (nav2_behavior_tree plugins, not BehaviorTree.CPP
#: built-ins): bt_ros has no kind for them, so a Nav2 tree names them and gets, instead of
#: "unknown node ID", what the node does and the built-ins that come closest.
NAV2_NODES: dict[str, str] = {
    "PipelineSequence": "it re-ticks the children before the running one and keeps that one running; closest: "
                        "ReactiveSequence (which halts a later running child while an earlier one is RUNNING)",
    "RecoveryNode": "it ticks its first child and, after a failure, its second (the recovery) before trying again, "
                    "number_of_retries times; closest: <RetryUntilSuccessful num_attempts=\"N+1\"><Fallback>FIRST"
                    "<Sequence>RECOVERY<AlwaysFailure/></Sequence></Fallback></RetryUntilSuccessful> (it also "
                    "retries when the recovery fails)",
    "RoundRobin": "it moves on to the next child after each failure and remembers where it was; closest: a "
                  "Fallback of the children (which starts again from the first)",
    "NonblockingSequence": "closest: ReactiveSequence or Parallel with success_count=\"-1\"",
    "PersistentSequence": "closest: SequenceWithMemory",
    "PauseResumeController": "closest: a Switch on a blackboard key set by a Script",
    "RateController": "it ticks its child at most hz times a second and answers RUNNING in between; no built-in "
                      "throttles (bt_ros ticks the whole tree at tick_rate_hz): drop it, or wrap the child in "
                      "<Delay delay_msec=...> (a pause each time it starts)",
    "DistanceController": "it ticks its child each time the robot has moved a distance; map a condition on the "
                          "robot's pose in a node library, or drop it",
    "SpeedController": "it ticks its child at a rate scaled with the robot's speed; drop it, or use a fixed "
                       "tick_rate_hz",
    "GoalUpdater": "it replaces the goal with one received on a topic; map a topic condition in a node library "
                   "that writes the goal to the blackboard",
    "SingleTrigger": "closest: RunOnce",
    "GoalUpdatedController": "map a condition in a node library, or drop it",
    "PathLongerOnApproach": "map a condition in a node library, or drop it",
}
#: Generic element names that take the node ID from an ``ID`` attribute.
ELEMENT_SPELLINGS = {"Action": _ACTION, "Condition": _CONDITION, "Control": _CONTROL, "Decorator": _DECORATOR}

#: The conversions a Port may name.
CONVERSIONS = ("ms", "int", "count", "threshold", "bool", "status", "text")

_KEY = re.compile(r"^\{\s*([A-Za-z_@][A-Za-z0-9_.@]*|=)\s*\}$")
_INT = re.compile(r"^[+-]?[0-9]+$")
_FLOAT = re.compile(r"^[+-]?(?:[0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)(?:[eE][+-]?[0-9]+)?$")
_STATUSES = ("SUCCESS", "FAILURE", "RUNNING", "IDLE", "SKIPPED")


class PortValueError(ValueError):
    """A port's text cannot become its bt_ros field; ``offset`` is a column inside the text."""

    def __init__(self, message: str, offset: int = 0) -> None:
        super().__init__(message)
        self.message = message
        self.offset = offset


def builtin(node_id: str) -> Builtin | None:
    return BUILTINS.get(node_id)


def blackboard_key(text: str, port_name: str = "") -> str | None:
    """``"{key}"`` -> ``"key"`` (``"{=}"`` means the port's own name); else None (a literal)."""
    match = _KEY.match(text.strip())
    if match is None:
        return None
    key = match.group(1)
    return port_name if key == "=" else key


def literal(text: str) -> Any:
    """A port's literal text as the value BT.CPP would most likely read: int, float,
    bool (``true``/``false``), else the text itself."""
    stripped = text.strip()
    if _INT.match(stripped):
        return int(stripped)
    if _FLOAT.match(stripped):
        return float(stripped)
    if stripped in ("true", "false"):
        return stripped == "true"
    return text


def _whole(text: str, port: Port) -> int:
    stripped = text.strip()
    if not _INT.match(stripped) or len(stripped) > 20:
        raise PortValueError(f"{port.name}: expected a whole number, got {_shown(text)}")
    return int(stripped)


def to_field(port: Port, text: str) -> Any:
    """The bt_ros field value for a port's literal text; PortValueError when it has none."""
    if blackboard_key(text, port.name) is not None:
        raise PortValueError(
            f"{port.name}: a blackboard reference is not supported here; bt_ros fixes "
            f"{port.field or 'this value'} when the tree is loaded, write a literal")
    convert = port.convert
    if convert == "ms":
        value = _whole(text, port)
        if value < 0:
            raise PortValueError(f"{port.name}: milliseconds cannot be negative, got {value}")
        return value / 1000 if value % 1000 else value // 1000
    if convert in ("int", "count", "threshold"):
        return _whole(text, port)
    if convert == "bool":
        stripped = text.strip()
        if stripped.lower() in ("true", "1"):
            return True
        if stripped.lower() in ("false", "0"):
            return False
        raise PortValueError(f"{port.name}: expected true or false, got {_shown(text)}")
    if convert == "status":
        stripped = text.strip().upper()
        if stripped not in _STATUSES:
            raise PortValueError(f"{port.name}: expected one of {', '.join(_STATUSES)}, got {_shown(text)}")
        return stripped
    return text


def to_port(port: Port, value: Any) -> str:
    """The XML text of a bt_ros field value for ``port`` (the inverse of :func:`to_field`)."""
    convert = port.convert
    if convert == "ms":
        return str(int(round(float(value) * 1000)))
    if convert in ("int", "count", "threshold"):
        return str(int(value))
    if convert == "bool":
        return "true" if value else "false"
    if convert == "status":
        return str(getattr(value, "name", value)).upper()
    return str(value)


def _shown(text: str) -> str:
    """A port value for an error message: short, no control characters."""
    clean = "".join(ch if ch.isprintable() else "?" for ch in text[:40])
    return repr(clean + ("..." if len(text) > 40 else ""))

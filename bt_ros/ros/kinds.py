"""The ROS node kinds of tree files: ``action``, ``condition`` and ``wait_for``.

These specs are the *load* phase: they declare and check fields, import the
message types named in the file and check every message field against them, all
before any ROS object exists. ``create`` then returns the runtime leaf from
:mod:`bt_ros.ros.leaves`, which creates its publishers and clients only when bound.

The registry finds :data:`KINDS` through bt_ros's own ``ros`` entry point of the
``bt_ros.leaves`` group, exactly as it finds teams' plugins: the engine imports
nothing from :mod:`bt_ros.ros`. This module imports nothing from rclpy, so
``bt_ros validate`` checks ROS trees on a machine where only the message packages
are installed.
"""
from __future__ import annotations

import re
from typing import Any

from bt_ros.expressions import ExpressionError, compile_expression
from bt_ros.fields import EXPRESSION, MAPPING, NUMBER, STRING, Field, FieldError, FieldType, check_key
from bt_ros.node import Node
from bt_ros.ros.qos import QOS_SCHEMA, parse_qos
from bt_ros.spec import Category, NodeKind, Problem
from bt_ros.templates import compile_template, compile_value

_NAME_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def name_problem(name: str, what: str) -> str | None:
    """Why ``name`` is not a valid ROS topic/service/action name (relative or absolute)."""
    if not name:
        return f"{what} name is empty"
    body = name[1:] if name[0] in "/~" else name
    if name.startswith("~") and body.startswith("/"):
        body = body[1:]
    if name == "/" or body.endswith("/") or "//" in body:
        return f"{what} name {name!r} is not a valid ROS name (no empty parts, no trailing '/')"
    for token in body.split("/") if body else []:
        if not _NAME_TOKEN.match(token):
            return (f"{what} name {name!r} is not a valid ROS name: {token!r} must be letters, digits "
                    "and '_', not starting with a digit")
    return None


def _expression_map(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict) or not value:
        raise FieldError("expected a mapping of blackboard key: expression")
    out = {}
    for key, text in value.items():
        check_key(key)
        if not isinstance(text, str):
            raise FieldError(f"the value of {key!r} must be an expression (a string)")
        try:
            out[key] = compile_expression(text)
        except ExpressionError as exc:
            raise FieldError(f"{key!r}: {exc}") from None
    return out


def _qos(value: Any) -> tuple:
    try:
        return parse_qos(value)
    except ValueError as exc:
        raise FieldError(str(exc)) from None


EXPRESSION_MAP = FieldType("expression map", _expression_map, {"type": "object", "additionalProperties": {"type": "string"}})
QOS = FieldType("qos", _qos, QOS_SCHEMA)

TYPE = Field("type", STRING, "Interface type, e.g. std_msgs/msg/String, std_srvs/srv/Trigger, test_msgs/action/Fibonacci.", required=True)
TOPIC = Field("topic", STRING, "Topic to subscribe to.", required=True)
QOS_FIELD = Field("qos", QOS, "QoS: a preset (default, sensor_data, latched) or {depth, reliability, durability, history}.")


def _placeholders(value: Any, path: tuple, problems: list[tuple[tuple, str]]) -> Any:
    """Raw field values with run-time templates replaced by the compiled (non-constant)
    Template, which the interface checker skips; constant templates are rendered."""
    if isinstance(value, dict):
        return {k: _placeholders(v, (*path, k), problems) for k, v in value.items()}
    if isinstance(value, list):
        return [_placeholders(v, (*path, i), problems) for i, v in enumerate(value)]
    if isinstance(value, str) and "${" in value:
        try:
            template = compile_template(value)
        except ExpressionError as exc:
            problems.append((path, str(exc)))
            return None
        return template.render({}) if template.is_constant else template
    return value


def _check_message(field: str, raw: Any, msg_type: type, problems: list[Problem]) -> None:
    from bt_ros.ros.interfaces import InterfaceError, check_values

    if raw is None:
        return
    template_problems: list[tuple[tuple, str]] = []
    shaped = _placeholders(raw, (), template_problems)
    for path, message in template_problems:
        problems.append(Problem(message, field, path))
    try:
        check_values(msg_type, shaped)
    except InterfaceError as exc:
        problems.append(Problem(exc.message, field, tuple(exc.path)))


def _import(name: str, kind: str, problems: list[Problem]) -> Any:
    """The interface class (None when it cannot be imported, with the problem recorded)."""
    from bt_ros.ros.interfaces import InterfaceError, import_interface

    try:
        return import_interface(name, kind)
    except InterfaceError as exc:
        problems.append(Problem(exc.message, "type"))
        return None
    except ImportError as exc:  # the ROS message packages are not installed at all
        problems.append(Problem(f"cannot import ROS interfaces ({exc}); install ROS 2 or bt_ros[ros]", "type"))
        return None


def _check_name(values: dict[str, Any], field: str, what: str, problems: list[Problem]) -> None:
    name = values.get(field)
    if name is not None:
        problem = name_problem(name, what)
        if problem:
            problems.append(Problem(problem, field))


# -- action ---------------------------------------------------------------------------
_MODE_FIELDS = {
    "topic": {"topic", "type", "msg", "qos"},
    "service": {"service", "type", "request", "success", "store", "timeout", "wait_timeout"},
    "ros_action": {"ros_action", "type", "goal", "success", "store", "feedback", "timeout", "ack_timeout", "wait_timeout"},
}
_KIND_OF = {"topic": "msg", "service": "srv", "ros_action": "action"}


def _modes(values: dict[str, Any]) -> list[str]:
    return [m for m in ("topic", "service", "ros_action") if m in values]


def _check_action(values: dict[str, Any], n_children: int) -> list[Problem]:
    problems: list[Problem] = []
    modes = _modes(values)
    if len(modes) != 1:
        given = " and ".join(repr(m) for m in modes) if modes else "none"
        return [Problem(f"an action needs exactly one of 'topic', 'service' or 'ros_action' (got {given})")]
    mode = modes[0]
    for key in values:
        if key not in _MODE_FIELDS[mode]:
            problems.append(Problem(f"{key!r} does not apply to an action with {mode!r} "
                                    f"(fields: {', '.join(sorted(_MODE_FIELDS[mode]))})", key))
    _check_name(values, mode, {"topic": "topic", "service": "service", "ros_action": "action"}[mode], problems)
    found = _import(values["type"], _KIND_OF[mode], problems)
    if found is not None:
        if mode == "topic":
            _check_message("msg", values.get("msg"), found, problems)
        elif mode == "service":
            _check_message("request", values.get("request"), found.Request, problems)
        else:
            _check_message("goal", values.get("goal"), found.Goal, problems)
    return problems


def _create_action(name: str, values: dict[str, Any], children: list[Node]) -> Node:
    from bt_ros.ros import leaves
    from bt_ros.ros.interfaces import import_interface

    mode = _modes(values)[0]
    found = import_interface(values["type"], _KIND_OF[mode])
    payload = {"topic": "msg", "service": "request", "ros_action": "goal"}[mode]
    compiled = compile_value(values[payload]) if values.get(payload) is not None else None
    if mode == "topic":
        return leaves.TopicPublish(name, values["topic"], found, compiled, values.get("qos") or parse_qos(None))
    if mode == "service":
        return leaves.ServiceCall(name, values["service"], found, compiled, values.get("success"),
                                  values.get("store", {}), values.get("timeout", 30.0),
                                  values.get("wait_timeout", 5.0))
    return leaves.ActionGoal(name, values["ros_action"], found, compiled, values.get("success"),
                             values.get("store", {}), values.get("feedback", {}),
                             values.get("timeout", 600.0), values.get("ack_timeout", 5.0),
                             values.get("wait_timeout", 5.0))


def _stored(values: dict[str, Any]) -> set[str]:
    return set(values.get("store", {})) | set(values.get("feedback", {}))


# The defaults of timeout/ack_timeout/wait_timeout depend on the mode (and the fields
# do not apply to every mode), so they stay in the docs rather than in Field.default.
ACTION = NodeKind(
    kind="action",
    category=Category.LEAF,
    doc="Does something through ROS: publishes on a ``topic``, calls a ``service`` or sends a goal to a ``ros_action`` server.",
    needs_ros=True,
    locals=frozenset({"response", "result", "feedback", "status"}),
    fields=(
        Field("topic", STRING, "Publish one message on this topic."),
        Field("service", STRING, "Call this service."),
        Field("ros_action", STRING, "Send a goal to this action server."),
        TYPE,
        Field("msg", MAPPING, "Message fields (topic); ${key} takes a blackboard value."),
        Field("request", MAPPING, "Request fields (service); ${key} takes a blackboard value."),
        Field("goal", MAPPING, "Goal fields (ros_action); ${key} takes a blackboard value."),
        QOS_FIELD,
        Field("success", EXPRESSION, "When the call counts as SUCCESS: an expression over response (service) or result (ros_action)."),
        Field("store", EXPRESSION_MAP, "blackboard key: expression over response / result, written on completion."),
        Field("feedback", EXPRESSION_MAP, "blackboard key: expression over feedback, written on the tick after each feedback (ros_action)."),
        Field("timeout", NUMBER, "Seconds for the response (service, default 30) or the result (ros_action, default 600).", minimum=0),
        Field("ack_timeout", NUMBER, "Seconds for the server to accept or reject the goal (ros_action, default 5).", minimum=0),
        Field("wait_timeout", NUMBER, "Seconds to wait for the server to appear (default 5).", minimum=0),
    ),
    check=_check_action,
    create=_create_action,
    writes=_stored,
)


# -- condition, wait_for ------------------------------------------------------------
def _check_topic_kind(values: dict[str, Any], n_children: int) -> list[Problem]:
    problems: list[Problem] = []
    _check_name(values, "topic", "topic", problems)
    _import(values["type"], "msg", problems)
    return problems


def _create_condition(name: str, values: dict[str, Any], children: list[Node]) -> Node:
    from bt_ros.ros import leaves
    from bt_ros.ros.interfaces import import_interface

    return leaves.TopicCondition(name, values["topic"], import_interface(values["type"], "msg"),
                                 values["expr"], values.get("qos") or parse_qos(None), values.get("max_age"))


CONDITION = NodeKind(
    kind="condition",
    category=Category.LEAF,
    doc=("SUCCESS when ``expr`` holds over the latest message on ``topic`` (``msg``) and the "
         "blackboard; FAILURE before the first message, and when it is older than ``max_age``."),
    needs_ros=True,
    locals=frozenset({"msg"}),
    fields=(
        TOPIC,
        TYPE,
        Field("expr", EXPRESSION, "Condition over msg (the latest message) and the blackboard.", required=True),
        QOS_FIELD,
        Field("max_age", NUMBER, "FAILURE when the latest message arrived longer ago than this (seconds).", minimum=0),
    ),
    check=_check_topic_kind,
    create=_create_condition,
)


def _create_wait_for(name: str, values: dict[str, Any], children: list[Node]) -> Node:
    from bt_ros.ros import leaves
    from bt_ros.ros.interfaces import import_interface

    return leaves.WaitForTopic(name, values["topic"], import_interface(values["type"], "msg"),
                               values["expr"], values.get("qos") or parse_qos(None),
                               values["timeout"], values.get("store", {}))


def _wait_for_writes(values: dict[str, Any]) -> set[str]:
    return set(values.get("store", {}))


WAIT_FOR = NodeKind(
    kind="wait_for",
    category=Category.LEAF,
    doc=("RUNNING until a message arriving on ``topic`` after activation satisfies ``expr``; "
         "FAILURE after ``timeout``."),
    needs_ros=True,
    locals=frozenset({"msg"}),
    fields=(
        TOPIC,
        TYPE,
        Field("expr", EXPRESSION, "Condition over msg (each new message) and the blackboard.", required=True),
        QOS_FIELD,
        Field("timeout", NUMBER, "FAILURE after this many seconds.", minimum=0, default=60.0),
        Field("store", EXPRESSION_MAP, "blackboard key: expression over msg, written when it matches."),
    ),
    check=_check_topic_kind,
    create=_create_wait_for,
    writes=_wait_for_writes,
)

#: What bt_ros's ``ros`` entry point of ``bt_ros.leaves`` offers (see setup.py).
KINDS: tuple[NodeKind, ...] = (ACTION, CONDITION, WAIT_FOR)


def ros_classes() -> list[NodeKind]:
    """The ROS kinds (older name; they are specs now): for a registry without plugins."""
    return list(KINDS)

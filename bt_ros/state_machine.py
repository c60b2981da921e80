"""A finite-state machine as a node kind: the seed paper's hybrid of FSM and BT.

High-level modes (normal work, charging) are the machine's states; each state's body
is any node, so a machine can hold trees, a tree can hold a machine, and machines nest
(the seed's HFSM with a "Nominal" superstate). Transitions fire either on a condition
(``when:``, checked on every tick before the current state runs, whatever the robot is
doing) or on the result of the current state's body (``on: SUCCESS|FAILURE``).

```yaml
state_machine:
  name: robot
  initial: nominal
  states:
    nominal: {subtree: work}
    charging: {sequence: [...]}
  transitions:
    - {from: nominal, to: charging, when: {check: "battery < 0.2"}}
    - {from: charging, to: nominal, on: SUCCESS}
  final: {done: SUCCESS}
```
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from bt_ros.node import Control, Node
from bt_ros.spec import Category, NodeKind, first_paragraph
from bt_ros.status import FAILURE, RUNNING, SKIPPED, SUCCESS, Status, parse_status
from bt_ros.suggest import did_you_mean
from bt_ros.yaml_source import Mark, MarkedDict, MarkedList

if TYPE_CHECKING:
    from bt_ros.loader import NodeBuilder

ANY = "*"
#: How many transitions the machine remembers for status reports.
HISTORY = 10


@dataclass
class Transition:
    """One entry of ``transitions:`` after loading."""

    source: str  # a state name or "*"
    target: str
    when: Node | None = None
    on: Status | None = None

    def applies(self, state: str) -> bool:
        return self.source == state or (self.source == ANY and state != self.target)

    def label(self) -> str:
        if self.when is not None:
            return f"when {self.when.name}"
        return f"on {self.on.name}"  # type: ignore[union-attr]


@dataclass
class Fired:
    """A transition that happened, for logs and /diagnostics."""

    time: float
    source: str
    target: str
    trigger: str

    def __str__(self) -> str:
        return f"{self.source} -> {self.target} ({self.trigger}) at {self.time:.3f}"


class StateMachine(Control):
    """Runs the body of its current state; switches states on transitions.

    Each tick: the ``when`` transitions that apply to the current state are checked in
    priority order; the first whose condition succeeds halts the current body (its goals
    cancelled), enters the target state fresh and ticks it in the same tick. Otherwise
    the current body is ticked; when it finishes, the first ``on:`` transition matching
    its status fires. A body that finishes with no matching ``on:`` transition ends the
    machine with that status; entering a ``final`` state ends it with the final
    state's status. The machine is RUNNING otherwise.
    """

    KIND = "state_machine"

    def __init__(self, name: str, states: dict[str, Node], initial: str,
                 transitions: list[Transition], final: dict[str, Status]) -> None:
        whens = [t.when for t in transitions if t.when is not None]
        super().__init__(name, [*states.values(), *whens])
        self.states = states
        self.initial = initial
        self.transitions = transitions
        self.final = final
        self.current = initial
        self.history: deque[Fired] = deque(maxlen=HISTORY)
        self.transition_count = 0
        self._body_index = {name: i for i, name in enumerate(states)}
        self._checked: set[int] = set()
        # Transitions by source, so a tick looks at the current state's only (plus "*").
        self._from: dict[str, list[tuple[int, Transition]]] = {}
        self._from_any: list[tuple[int, Transition]] = []
        for i, t in enumerate(transitions):
            (self._from_any if t.source == ANY else self._from.setdefault(t.source, [])).append((i, t))
        self._applicable: dict[str, list[Transition]] = {}
        #: Transitions that may chain in one tick before the machine yields (bounds a tick).
        self._max_chain = len(states) + 1

    # -- running ------------------------------------------------------------------
    def tick(self) -> Status:
        if self.status is not RUNNING:
            self.current = self.initial
            self.reason = None
        self._checked = set()
        chained = 0
        while True:
            fired = self._check_when()
            if fired is not None:
                result = self._switch(fired, f"when {fired.when.path} succeeded")  # type: ignore[union-attr]
                if result is not None:
                    return result
            body = self.states[self.current]
            status = body.tick()
            if status is RUNNING or status is SKIPPED:  # a skipped body: the machine stays in the state
                self.status = RUNNING
                return RUNNING
            on = next((t for t in self._applicable_to(self.current) if t.on is status), None)
            if on is None:
                self.reason = f"state {self.current!r} ended with {status.name} and no transition handles it" if status is FAILURE else None
                self.status = status
                return status
            result = self._switch(on, f"{self.current} returned {status.name}")
            if result is not None:
                return result
            chained += 1
            if chained >= self._max_chain:  # let the next tick continue
                self.status = RUNNING
                return RUNNING

    def _applicable_to(self, state: str) -> list[Transition]:
        """The transitions that apply to ``state``, in priority (file) order; cached."""
        found = self._applicable.get(state)
        if found is None:
            merged = sorted([*self._from.get(state, ()), *self._from_any], key=lambda it: it[0])
            found = self._applicable[state] = [t for _, t in merged if t.applies(state)]
        return found

    def _check_when(self) -> Transition | None:
        for t in self._applicable_to(self.current):
            if t.when is None:
                continue
            self._checked.add(id(t.when))
            status = t.when.tick()
            if status is RUNNING:  # a condition must answer now; a runner never fires
                t.when.halt()
                continue
            if status is SUCCESS:
                return t
        return None

    def _switch(self, transition: Transition, trigger: str) -> Status | None:
        """Leave the current state for the transition's target; a status if that ends the machine."""
        old = self.current
        self.states[old].halt()
        target = transition.target
        now = self.ctx.clock()
        self.history.append(Fired(now, old, target, trigger))
        self.transition_count += 1
        self.ctx.logger.info(f"{self.path}: {old} -> {target} ({trigger})")
        self.current = target
        if target in self.final:
            result = self.final[target]
            self.reason = f"reached final state {target!r}" if result is FAILURE else None
            self.status = result
            return result
        return None

    # -- views ----------------------------------------------------------------------
    def child_active(self, index: int) -> bool:
        child = self.children[index]
        if index < len(self.states):
            return index == self._body_index.get(self.current, -1)
        return id(child) in self._checked

    def details(self) -> str:
        return f"in {self.current}"

    def extra_status(self) -> dict[str, str]:
        out = {"state": self.current, "transitions": str(self.transition_count)}
        if self.history:
            out["last_transitions"] = "; ".join(str(f) for f in reversed(self.history))
        return out

    # -- loading --------------------------------------------------------------------
    @classmethod
    def json_schema_body(cls) -> dict[str, Any]:
        ends = {"type": "string", "enum": ["SUCCESS", "FAILURE"]}
        transition = {
            "type": "object",
            "properties": {"from": {"type": "string"}, "to": {"type": "string"},
                           "when": {"$ref": "#/$defs/node"}, "on": ends},
            "required": ["from", "to"],
            "oneOf": [{"required": ["when"]}, {"required": ["on"]}],
            "additionalProperties": False,
        }
        return {
            "type": "object",
            "properties": {
                "name": {"type": "string"},
                "initial": {"type": "string", "description": "The state entered first (default: the first state)."},
                "states": {"type": "object", "minProperties": 1, "additionalProperties": {"$ref": "#/$defs/node"}},
                "transitions": {"type": "array", "items": transition},
                "final": {"type": "object", "additionalProperties": ends},
            },
            "required": ["states"],
            "additionalProperties": False,
        }

    @classmethod
    def parse(cls, b: NodeBuilder, name: str, body: MarkedDict, kmark: Mark) -> StateMachine | None:
        """Read the body of a ``state_machine:`` node (its spec's ``parse`` hook)."""
        ok = b.unknown_keys(body, ("name", "initial", "states", "transitions", "final"), "state_machine")
        states_raw = body.get("states")
        if not isinstance(states_raw, MarkedDict) or not states_raw:
            b.error(body.value_mark("states") if "states" in body else kmark,
                    "state_machine needs 'states:', a mapping of state name: node")
            return None
        final: dict[str, Status] = {}
        final_raw = body.get("final")
        if final_raw is not None:
            if not isinstance(final_raw, MarkedDict):
                b.error(body.value_mark("final"), "'final' must be a mapping of state name: SUCCESS or FAILURE")
                ok = False
            else:
                for state, status in final_raw.items():
                    try:
                        final[state] = parse_status(status, (SUCCESS, FAILURE))
                    except ValueError as exc:
                        b.error(final_raw.value_mark(state), f"final state {state!r}: {exc}")
                        ok = False
                    if state in states_raw:
                        b.error(final_raw.key_mark(state), f"final state {state!r} also has a body under 'states'; a final state only ends the machine")
                        ok = False
        states: dict[str, Node] = {}
        for state, raw in states_raw.items():
            problem = _state_name_problem(state)
            if problem:
                b.error(states_raw.key_mark(state), problem)
                ok = False
                continue
            node = b.child(raw, states_raw.value_mark(state), default_name=state, exact_path=f"{b.path}[{state}]")
            if node is None:
                ok = False
            else:
                states[state] = node
        known = set(states_raw) | set(final)
        initial = body.get("initial", next(iter(states_raw)))
        if initial not in states_raw:
            where = body.value_mark("initial") if "initial" in body else kmark
            b.error(where, f"unknown initial state {initial!r}{did_you_mean(initial, states_raw)} (states: {_listing(states_raw)})")
            ok = False
        transitions, good = cls._parse_transitions(b, body, known, final, kmark)
        ok = ok and good
        if not ok:
            return None
        # Unreachable states: a warning, since they may be kept for later edits.
        reachable = {initial} | {t.target for t in transitions}
        for state in states_raw:
            if state not in reachable:
                b.warning(states_raw.key_mark(state), f"state {state!r} is unreachable: it is not initial and no transition leads to it")
        return cls(name, states, initial, transitions, final)

    @classmethod
    def _parse_transitions(cls, b: NodeBuilder, body: MarkedDict, known: set, final: dict,
                           kmark: Mark) -> tuple[list[Transition], bool]:
        raw = body.get("transitions")
        if raw is None:
            return [], True
        if not isinstance(raw, MarkedList):
            b.error(body.value_mark("transitions"), "'transitions' must be a list of {from, to, when | on}")
            return [], False
        out: list[Transition] = []
        ok = True
        seen_on: dict[tuple[str, Status], int] = {}
        names: set[str] = set()
        for i, item in enumerate(raw):
            mark = raw.item_mark(i)
            if not isinstance(item, MarkedDict):
                b.error(mark, f"transition {i}: expected a mapping {{from, to, when | on}}")
                ok = False
                continue
            if not b.unknown_keys(item, ("from", "to", "when", "on"), f"transition {i}"):
                ok = False
                continue
            source, target = item.get("from"), item.get("to")
            for key, value in (("from", source), ("to", target)):
                if value is None:
                    b.error(mark, f"transition {i} needs '{key}:'")
                    ok = False
                elif value not in known and not (key == "from" and value == ANY):
                    b.error(item.value_mark(key), f"transition {i}: unknown state {value!r}{did_you_mean(value, known)} (states: {_listing(sorted(known))})")
                    ok = False
            if ("when" in item) == ("on" in item):
                b.error(mark, f"transition {i} needs exactly one of 'when:' (a condition node) or 'on:' (SUCCESS or FAILURE)")
                ok = False
                continue
            if source in final:
                b.error(item.value_mark("from"), f"transition {i} can never fire: {source!r} is a final state, which ends the machine")
                ok = False
            if not ok or source is None or target is None:
                continue
            if "on" in item:
                try:
                    on = parse_status(item["on"], (SUCCESS, FAILURE))
                except ValueError as exc:
                    b.error(item.value_mark("on"), f"transition {i}: 'on': {exc}")
                    ok = False
                    continue
                # The first earlier 'on' transition for the same status from this state or "*"
                # (two dict look-ups: a scan of every earlier one made big machines quadratic).
                shadow = [k for k in (seen_on.get((source, on)), seen_on.get((ANY, on))) if k is not None]
                if shadow:
                    b.error(mark, f"transition {i} can never fire: transition {min(shadow)} already handles {on.name} of {source!r}")
                    ok = False
                    continue
                seen_on.setdefault((source, on), i)
                out.append(Transition(source, target, on=on))
            else:
                if source == target:
                    b.error(mark, f"transition {i} can never settle: a 'when' transition from {source!r} to itself would restart it on every tick (use 'on:' to restart a state when it finishes)")
                    ok = False
                    continue
                label = f"{source}->{target}"
                node = b.child(item["when"], item.value_mark("when"), default_name=label)
                if node is None:
                    ok = False
                    continue
                if node.name in names:
                    b.error(item.value_mark("when"), f"two transition conditions are named {node.name!r}; give them distinct names")
                    ok = False
                    continue
                names.add(node.name)
                out.append(Transition(source, target, when=node))
        return out, ok


def _state_name_problem(name: Any) -> str | None:
    if not isinstance(name, str) or not name or any(c in name for c in "/[]*\n") or name.strip() != name:
        return f"state name {name!r} must be a non-empty string without '/', '[', ']', '*' or surrounding spaces"
    return None


KINDS: tuple[NodeKind, ...] = (
    NodeKind(
        kind=StateMachine.KIND,
        category=Category.CONTROL,
        doc=first_paragraph(StateMachine.__doc__),
        parse=StateMachine.parse,
        schema_body=StateMachine.json_schema_body,
        node_class=StateMachine,
    ),
)


#: How many state names an error message lists before it says how many more there are.
LISTED_STATES = 20


def _listing(names: Any) -> str:
    """The state names for an error message, at most LISTED_STATES of them (a machine of
    10,000 states would otherwise put 70 KB into one message, and on /diagnostics)."""
    shown = [str(n) for n in list(names)[:LISTED_STATES + 1]]
    if len(shown) <= LISTED_STATES:
        return ", ".join(shown)
    return ", ".join(shown[:LISTED_STATES]) + f", ... ({len(names)} in all)"

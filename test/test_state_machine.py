"""The state_machine node kind: modes as states, bodies as trees, transitions on
conditions (checked every tick, before the body) and on the body's result."""
from __future__ import annotations

import textwrap

import pytest

from bt_ros import FAILURE, IDLE, RUNNING, SUCCESS, ManualClock, TreeLoadError, load_string

BATTERY = """
blackboard: {battery: 1.0}
root:
  state_machine:
    name: robot
    initial: nominal
    states:
      nominal:
        sequence:
          - status_queue: {name: move, queue: [RUNNING, RUNNING, RUNNING, SUCCESS]}
          - always_success: {}
      charging:
        sequence:
          - status_queue: {name: dock, queue: [RUNNING, SUCCESS]}
          - set: {name: charge, values: {battery: "1.0"}}
    transitions:
      - {from: nominal, to: charging, when: {check: {name: battery_low, expr: "battery < 0.2"}}}
      - {from: charging, to: nominal, on: SUCCESS}
"""


class Run:
    def __init__(self, text: str, **blackboard):
        self.tree = load_string(textwrap.dedent(text), filename="sm.yaml")
        self.clock = ManualClock()
        self.tree.bind(clock=self.clock)
        self.tree.blackboard.update(blackboard)
        self.ticked: list[str] = []
        self.halted: list[str] = []

    def tick(self):
        self.ticked, self.halted = [], []
        with self.tree.traced(lambda n: self.ticked.append(n.path), lambda n: self.halted.append(n.path)):
            status = self.tree.tick()
        self.clock.advance(0.1)
        for node in self.tree.nodes:  # no RUNNING node under a parent that is not RUNNING
            if node.status is not RUNNING:
                assert all(d.status is not RUNNING for d in node.iterate()), node.path
        return status

    @property
    def machine(self):
        return self.tree.root

    def status(self, path):
        return self.tree.statuses()[path]


def test_body_paths_carry_the_state_in_brackets():
    run = Run(BATTERY)
    paths = [n.path for n in run.tree.nodes]
    assert "robot[nominal]/move" in paths and "robot[charging]/dock" in paths
    assert "robot/battery_low" in paths


def test_a_when_transition_interrupts_the_running_body_and_enters_the_new_state_in_the_same_tick():
    run = Run(BATTERY)
    #  tick | battery | state    | robot | move | dock
    #    1  |  1.0    | nominal  |  R    |  R   |  -
    #    2  |  0.1    | charging |  R    |  -   |  R     move halted, dock ticked the same tick
    assert run.tick() is RUNNING and run.machine.current == "nominal"
    assert run.ticked == ["robot", "robot/battery_low", "robot[nominal]", "robot[nominal]/move"]
    run.tree.blackboard.set("battery", 0.1)
    assert run.tick() is RUNNING
    assert run.machine.current == "charging"
    assert run.halted == ["robot[nominal]/move", "robot[nominal]"]
    assert run.ticked == ["robot", "robot/battery_low", "robot[charging]", "robot[charging]/dock"]
    assert run.status("robot[charging]/dock") is RUNNING
    assert run.status("robot[nominal]") is IDLE and run.status("robot[nominal]/move") is IDLE


def test_an_on_success_transition_returns_to_work_and_the_body_starts_fresh():
    run = Run(BATTERY)
    run.tick()
    run.tree.blackboard.set("battery", 0.1)
    run.tick()  # -> charging, dock RUNNING
    assert run.tick() is RUNNING  # dock SUCCESS, charge sets battery 1.0, -> nominal, move ticked
    assert run.machine.current == "nominal"
    assert run.tree.blackboard.data["battery"] == 1.0
    assert run.ticked[-2:] == ["robot[nominal]", "robot[nominal]/move"]
    history = [(f.source, f.target, f.trigger) for f in run.machine.history]
    assert history == [
        ("nominal", "charging", "when robot/battery_low succeeded"),
        ("charging", "nominal", "charging returned SUCCESS"),
    ]
    extra = run.machine.extra_status()
    assert extra["state"] == "nominal" and extra["transitions"] == "2"
    assert extra["last_transitions"].startswith("charging -> nominal (charging returned SUCCESS) at 0.200")


def test_a_body_that_finishes_with_no_matching_transition_ends_the_machine():
    run = Run(BATTERY)
    statuses = [run.tick() for _ in range(4)]
    assert statuses == [RUNNING, RUNNING, RUNNING, SUCCESS]  # nominal finished; no 'on' transition for it
    assert run.machine.current == "nominal"


def test_a_failing_state_without_a_transition_fails_the_machine_with_the_reason():
    run = Run("""
        root:
          state_machine:
            name: m
            states:
              only: {always_failure: {}}
    """)
    assert run.tick() is FAILURE
    assert run.tree.failure() == ("m", "state 'only' ended with FAILURE and no transition handles it")


def test_final_states_end_the_machine_with_their_status():
    run = Run("""
        root:
          state_machine:
            name: m
            initial: work
            states:
              work: {status_queue: {queue: [RUNNING, FAILURE]}}
              recover: {always_success: {}}
            transitions:
              - {from: work, to: recover, on: FAILURE}
              - {from: recover, to: done, on: SUCCESS}
            final: {done: SUCCESS}
    """)
    assert run.tick() is RUNNING
    assert run.tick() is SUCCESS  # work fails -> recover succeeds -> done, all in one tick
    assert run.machine.current == "done"
    assert [(f.source, f.target) for f in run.machine.history] == [("work", "recover"), ("recover", "done")]


def test_from_any_state_fires_in_every_state_but_its_target_and_priority_follows_the_list():
    run = Run("""
        blackboard: {estop: false, low: false}
        root:
          state_machine:
            name: m
            initial: a
            states:
              a: {status_queue: {queue: [RUNNING]}}
              b: {status_queue: {queue: [RUNNING]}}
              stopped: {status_queue: {queue: [RUNNING]}}
            transitions:
              - {from: "*", to: stopped, when: {check: {name: estop_on, expr: "estop"}}}
              - {from: a, to: b, when: {check: {name: go_b, expr: "low"}}}
    """)
    run.tick()
    run.tree.blackboard.update({"estop": True, "low": True})
    run.tick()
    assert run.machine.current == "stopped"  # the first matching transition wins
    assert "m/go_b" not in run.ticked  # not applicable any more once in 'stopped'
    run.tick()
    assert run.machine.current == "stopped" and len(run.machine.history) == 1  # '*' excludes its own target


def test_halting_the_machine_halts_the_current_body_and_reactivation_starts_at_initial():
    run = Run(BATTERY)
    run.tick()
    run.tree.blackboard.set("battery", 0.1)
    run.tick()
    run.halted = []
    with run.tree.traced(lambda n: None, lambda n: run.halted.append(n.path)):
        run.tree.halt()
    assert run.halted == ["robot[charging]/dock", "robot[charging]", "robot"]
    run.tree.blackboard.set("battery", 1.0)
    run.tick()
    assert run.machine.current == "nominal"


def test_a_machine_nests_inside_a_state_of_another_machine():
    run = Run("""
        blackboard: {battery: 1.0, holding: false}
        root:
          state_machine:
            name: robot
            initial: nominal
            states:
              nominal:
                state_machine:
                  initial: picking
                  states:
                    picking: {status_queue: {name: grasp, queue: [RUNNING, SUCCESS]}}
                    placing: {status_queue: {name: release, queue: [RUNNING, RUNNING, RUNNING]}}
                  transitions:
                    - {from: picking, to: placing, on: SUCCESS}
              charging: {status_queue: {name: charge, queue: [RUNNING]}}
            transitions:
              - {from: nominal, to: charging, when: {check: {name: low, expr: "battery < 0.2"}}}
    """)
    run.tick()
    run.tick()
    inner = run.tree.by_path["robot[nominal]"]
    assert inner.current == "placing"
    assert run.status("robot[nominal][placing]") is RUNNING  # the body is the 'release' leaf itself
    run.tree.blackboard.set("battery", 0.1)
    run.tick()
    assert run.machine.current == "charging"
    assert "robot[nominal][placing]" in run.halted and "robot[nominal]" in run.halted
    assert run.status("robot[charging]") is RUNNING


def test_transitions_that_chain_are_bounded_per_tick():
    run = Run("""
        root:
          state_machine:
            name: loop
            initial: a
            states:
              a: {always_success: {}}
              b: {always_success: {}}
            transitions:
              - {from: a, to: b, on: SUCCESS}
              - {from: b, to: a, on: SUCCESS}
    """)
    assert run.tick() is RUNNING  # a -> b -> a -> ... yields after len(states)+1 transitions
    assert run.machine.transition_count == 3


def test_bt_ros_tick_runs_a_machine_whose_conditions_are_blackboard_checks(tmp_path):
    import json
    import os
    import shutil
    import subprocess
    import sys
    path = tmp_path / "m.yaml"
    path.write_text(textwrap.dedent(BATTERY).replace("battery: 1.0}", "battery: 0.1}"))
    exe = shutil.which("bt_ros") or os.path.join(os.path.dirname(sys.executable), "bt_ros")
    out = subprocess.run([exe, "tick", str(path), "--json", "--ticks", "3"], capture_output=True, text=True, timeout=60)
    records = [json.loads(line) for line in out.stdout.splitlines()]
    assert records[0]["statuses"]["robot[charging]/dock"] == "RUNNING"
    assert "robot: nominal -> charging (when robot/battery_low succeeded)" in out.stderr


# -- load errors --------------------------------------------------------------------
def errors(text: str) -> list[str]:
    with pytest.raises(TreeLoadError) as info:
        load_string(textwrap.dedent(text), filename="sm.yaml")
    return [str(e) for e in info.value.errors]


MACHINE = """
root:
  state_machine:
    name: m
    initial: {initial}
    states:
      a: {{always_success: {{}}}}
      b: {{always_success: {{}}}}
    transitions:
{transitions}
"""


@pytest.mark.parametrize(
    "initial, transitions, problem",
    [
        ("c", "      - {from: a, to: b, on: SUCCESS}", "unknown initial state 'c'"),
        ("a", "      - {from: a, to: bb, on: SUCCESS}", "transition 0: unknown state 'bb' (did you mean 'b'?)"),
        ("a", "      - {from: x, to: b, on: SUCCESS}", "transition 0: unknown state 'x'"),
        ("a", "      - {from: a, to: b}", "needs exactly one of 'when:' (a condition node) or 'on:'"),
        ("a", "      - {from: a, to: b, on: SUCCESS, when: {check: 'true'}}", "needs exactly one of"),
        ("a", "      - {from: a, to: b, on: DONE}", "'on': 'DONE' is not a status"),
        ("a", "      - {from: a, to: b, on: SUCCESS}\n      - {from: a, to: a, on: SUCCESS}", "transition 1 can never fire: transition 0 already handles SUCCESS of 'a'"),
        ("a", "      - {from: a, to: a, when: {check: 'true'}}", "would restart it on every tick"),
        ("a", "      - {to: b, on: SUCCESS}", "transition 0 needs 'from:'"),
        ("a", "      - {from: a, to: b, on: SUCCESS, after: 2}", "transition 0 has no key 'after'"),
        ("a", "      - {from: a, to: b, when: {chek: 'true'}}", "unknown node kind 'chek'"),
    ],
)
def test_bad_machines_are_load_errors_with_positions(initial, transitions, problem):
    errs = errors(MACHINE.format(initial=initial, transitions=transitions))
    assert any(problem in e for e in errs), errs
    assert all(e.startswith("sm.yaml:") for e in errs)


def test_a_transition_from_a_final_state_can_never_fire():
    errs = errors("""
        root:
          state_machine:
            states: {a: {always_success: {}}}
            transitions:
              - {from: a, to: done, on: SUCCESS}
              - {from: done, to: a, on: SUCCESS}
            final: {done: SUCCESS}
    """)
    assert any("can never fire: 'done' is a final state" in e for e in errs), errs


def test_a_machine_needs_states():
    assert any("needs 'states:'" in e for e in errors("root: {state_machine: {initial: a}}"))


def test_an_unreachable_state_is_a_warning():
    tree = load_string(textwrap.dedent("""
        root:
          state_machine:
            states:
              a: {always_success: {}}
              lost: {always_success: {}}
    """), filename="sm.yaml")
    (warning,) = tree.warnings
    assert "state 'lost' is unreachable" in warning.message and warning.line == 6


def test_on_is_a_key_not_a_yaml_boolean():
    tree = load_string("root: {state_machine: {states: {a: {always_failure: {}}, b: {always_success: {}}}, transitions: [{from: a, to: b, on: FAILURE}]}}\n")
    tree.bind()
    assert tree.tick() is SUCCESS


def test_an_unknown_state_error_lists_at_most_20_states_of_a_big_machine():
    """A 10,000-state machine once put every state name (70 KB) into one error message,
    which the executor then published on /diagnostics."""
    states = "\n".join(f"      s{i}: {{always_success: {{}}}}" for i in range(10_000))
    text = (f"root:\n  state_machine:\n    initial: s0\n    states:\n{states}\n"
            "    transitions:\n      - {from: s0, to: nowhere, on: SUCCESS}\n")
    with pytest.raises(TreeLoadError) as info:
        load_string(text)
    (error,) = [str(e) for e in info.value.errors if "unknown state 'nowhere'" in str(e)]
    assert error.endswith(", ... (10000 in all))") and len(error) < 400

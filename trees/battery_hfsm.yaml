# The seed's hierarchical variant: the Nominal superstate holds a state machine of its
# own (fetch, deliver, decide). The battery transition is a property of the
# superstate, so it interrupts whichever inner state is active; the inner machine starts
# fresh at fetch after charging. Ends SUCCESS once `goal` objects (3) are picked.
include: [lib/pick_place.yaml]
root:
  state_machine:
    name: robot
    initial: starting
    states:
      starting: {subtree: robot_up}
      nominal:
        state_machine:
          name: work
          initial: fetch
          states:
            fetch:
              sequence:
                - action: {name: move_to_object, service: move_to_object, type: std_srvs/srv/Trigger, timeout: 30}
                - action: {name: close_gripper, service: gripper/close, type: std_srvs/srv/Trigger, timeout: 10}
            deliver:
              sequence:
                - action: {name: move_home, service: move_home, type: std_srvs/srv/Trigger, timeout: 30}
                - action: {name: open_gripper, service: gripper/open, type: std_srvs/srv/Trigger, timeout: 10}
                - set: {name: count, values: {picked: "picked + 1"}}
            decide: {check: {name: all_picked, expr: "picked >= goal"}}
          transitions:
            - {from: fetch, to: deliver, on: SUCCESS}
            - {from: deliver, to: decide, on: SUCCESS}
            - {from: decide, to: fetch, on: FAILURE}
            - {from: decide, to: finished, on: SUCCESS}
          final: {finished: SUCCESS}
      charging: {subtree: charge}
    transitions:
      - {from: starting, to: nominal, on: SUCCESS}
      - from: nominal
        to: charging
        when:
          condition: {name: battery_low, topic: battery, type: sensor_msgs/msg/BatteryState,
                      expr: "msg.percentage < 0.2"}
      - {from: charging, to: nominal, on: SUCCESS}
      - {from: nominal, to: done, on: SUCCESS}
    final: {done: SUCCESS}

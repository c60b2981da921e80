# The hybrid: a state machine switches modes (nominal work, charging); each mode is a
# behavior tree. The battery transition is checked on every tick, whatever the robot
# is doing. Ends SUCCESS once `goal` objects (3) are picked, charging as often as needed.
include: [lib/pick_place.yaml]
root:
  state_machine:
    name: robot
    initial: starting
    states:
      starting: {subtree: robot_up}
      nominal:
        reactive_fallback:
          - check: {name: all_picked, expr: "picked >= goal"}
          - repeat: {count: -1, child: {subtree: pick_one}}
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

# The bt_ros demo (`bt_ros demo`): pick and place three objects with the simulated robot.
# - a state machine switches between work and charging: the battery is watched on
#   every tick, so the robot goes to charge mid-mission, whatever it is doing;
# - before grasping, the pre-grasp pose is checked and corrected (the seed's Figure 9);
# - a slipped grasp is retried.
# Ends SUCCESS when the three objects are home (`bt_ros demo` then exits 0 with a summary).
include: [lib/pick_place.yaml]
blackboard: {picked: 0, goal: 3}
subtrees:
  grasp:
    sequence:
      - retry:
          name: ensure_pregrasp
          attempts: 3
          child:
            fallback:
              name: pregrasp
              children:
                - action: {name: in_pregrasp_pose, service: check_pregrasp, type: std_srvs/srv/Trigger}
                - sequence:
                    name: correct
                    children:
                      - action: {name: approach_again, service: move_to_object, type: std_srvs/srv/Trigger, timeout: 30}
                      - action: {name: recheck, service: check_pregrasp, type: std_srvs/srv/Trigger}
      - retry:
          name: grasp_retry
          attempts: 3
          child: {action: {name: close_gripper, service: gripper/close, type: std_srvs/srv/Trigger, timeout: 10}}
  pick_and_place:
    sequence:
      - log: "picking object ${picked + 1} of ${goal}"
      - action: {name: move_to_object, service: move_to_object, type: std_srvs/srv/Trigger, timeout: 30}
      - subtree: grasp
      - action: {name: move_home, service: move_home, type: std_srvs/srv/Trigger, timeout: 30}
      - action: {name: open_gripper, service: gripper/open, type: std_srvs/srv/Trigger, timeout: 10}
      - set: {name: count, values: {picked: "picked + 1"}}
root:
  state_machine:
    name: robot
    initial: starting
    states:
      starting: {subtree: robot_up}
      nominal:
        reactive_fallback:
          name: mission
          children:
            - check: {name: all_picked, expr: "picked >= goal"}
            - repeat: {name: next_object, count: -1, child: {subtree: pick_and_place}}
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

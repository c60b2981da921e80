# A pick-and-place mission that needs no ROS: grasping fails twice before it works,
# and the battery (a blackboard value here) is re-checked on every tick.
# Run it with:  bt_ros tick trees/examples/mission.yaml
blackboard:
  battery: 0.9
  picked: 0
subtrees:
  pick:
    sequence:
      - log: "moving to object ${picked + 1}"
      - wait: {name: move_to_object, seconds: 0.3}
      - retry:
          attempts: 3
          child: {status_queue: {name: grasp, queue: [FAILURE, FAILURE, SUCCESS], eventually: SUCCESS}}
      - wait: {name: move_home, seconds: 0.3}
      - set: {name: count, values: {picked: "picked + 1", battery: "battery - 0.2"}}
root:
  reactive_sequence:
    name: mission
    children:
      - check: {name: battery_ok, expr: "battery > 0.2"}
      - repeat:
          count: 3
          child: {subtree: pick}

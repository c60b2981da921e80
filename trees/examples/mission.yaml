# A pick-and-place mission that needs no ROS: three picks, each a move to the object, a
# grasp and a move home (0.3 s waits stand in for the motions). The first grasp fails
# twice before it works (the retry tries again; later grasps work at once), and the
# battery (a blackboard value here, 0.2 used per pick) is re-checked on every tick.
# Ends SUCCESS at tick 23 with 3 objects picked and the battery at 0.3:
#   bt_ros tick trees/examples/mission.yaml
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

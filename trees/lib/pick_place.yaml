# Building blocks shared by the battery examples (include: [lib/pick_place.yaml]).
# The robot's services are std_srvs/Trigger, as offered by bt_ros_sim.
blackboard: {picked: 0, goal: 3}
subtrees:
  # Conditions fail before the first message: wait until the robot publishes.
  robot_up:
    wait_for: {name: robot_up, topic: battery, type: sensor_msgs/msg/BatteryState, expr: "true", timeout: 30}
  # Pick one object and bring it home; counts it on the blackboard.
  pick_one:
    sequence:
      - action: {name: move_to_object, service: move_to_object, type: std_srvs/srv/Trigger, timeout: 30}
      - action: {name: close_gripper, service: gripper/close, type: std_srvs/srv/Trigger, timeout: 10}
      - action: {name: move_home, service: move_home, type: std_srvs/srv/Trigger, timeout: 30}
      - action: {name: open_gripper, service: gripper/open, type: std_srvs/srv/Trigger, timeout: 10}
      - set: {name: count, values: {picked: "picked + 1"}}
  # Go to the dock and stay until the battery is full.
  charge:
    sequence:
      - action: {name: dock, service: dock, type: std_srvs/srv/Trigger, timeout: 30}
      - wait_for: {name: charged, topic: battery, type: sensor_msgs/msg/BatteryState,
                   expr: "msg.percentage > 0.95", timeout: 600}
  battery_ok:
    condition: {name: battery_ok, topic: battery, type: sensor_msgs/msg/BatteryState,
                expr: "msg.percentage > 0.2", max_age: 5}

# The seed paper's pick example (its Figure 8): move to the object, close the
# gripper, return home. Each action is a std_srvs/Trigger service of the robot.
root:
  sequence:
    name: pick
    children:
      - action: {name: move_to_object, service: move_to_object, type: std_srvs/srv/Trigger, timeout: 20}
      - action: {name: close_gripper, service: gripper/close, type: std_srvs/srv/Trigger, timeout: 10}
      - action: {name: move_home, service: move_home, type: std_srvs/srv/Trigger, timeout: 20}

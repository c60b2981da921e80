# The seed paper's pick example (its Figure 8): move to the object, close the
# gripper, return home. Each action is a std_srvs/Trigger service of the robot.
# Ends SUCCESS at home with the object; FAILURE at the first action that fails, e.g.
# a grasp after an approach that stopped short of the pre-grasp pose.
root:
  sequence:
    name: pick
    children:
      - action: {name: move_to_object, service: move_to_object, type: std_srvs/srv/Trigger, timeout: 20}
      - action: {name: close_gripper, service: gripper/close, type: std_srvs/srv/Trigger, timeout: 10}
      - action: {name: move_home, service: move_home, type: std_srvs/srv/Trigger, timeout: 20}

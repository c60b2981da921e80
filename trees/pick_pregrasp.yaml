# The pick example with the seed's pre-grasp correction inserted (its Figure 9):
# before closing the gripper, make sure the hand is in the pre-grasp pose, and if
# it is not, approach again (up to three times). The rest of the tree is unchanged:
# this is the modularity the seed argues for. Ends SUCCESS at home with the object;
# FAILURE when three corrections did not reach the pose ("all 3 attempts failed").
subtrees:
  ensure_pregrasp:
    retry:
      attempts: 3
      child:
        fallback:
          name: pregrasp
          children:
            - action: {name: in_pregrasp_pose, service: check_pregrasp, type: std_srvs/srv/Trigger}
            - sequence:
                name: correct
                children:
                  - action: {name: approach_again, service: move_to_object, type: std_srvs/srv/Trigger, timeout: 20}
                  - action: {name: recheck, service: check_pregrasp, type: std_srvs/srv/Trigger}
root:
  sequence:
    name: pick
    children:
      - action: {name: move_to_object, service: move_to_object, type: std_srvs/srv/Trigger, timeout: 20}
      - subtree: ensure_pregrasp
      - action: {name: close_gripper, service: gripper/close, type: std_srvs/srv/Trigger, timeout: 10}
      - action: {name: move_home, service: move_home, type: std_srvs/srv/Trigger, timeout: 20}

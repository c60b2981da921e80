# Open a stuck door, then walk through it: a retry around a subtree, under a guard, in a
# reactive sequence (so the guard and the door are re-checked on every tick, also while
# the robot walks). The door gives at the second push; the subtree looks before it
# pushes, so re-checking an open door pushes nothing. The guard is a safety limit: never
# more than 3 pushes in all, whatever the retry says.
# Ends SUCCESS at tick 7, after 2 pushes and 0.5 s of walking (1 push failed):
#   bt_ros tick trees/examples/open_door.yaml
# A door that needs more pushes than the retry allows (pushes_needed: 3) ends FAILURE at
# tick 2: "all 2 attempts failed".
blackboard: {attempts: 0, door_open: false, pushes_needed: 2}
subtrees:
  open_door:
    fallback:
      - check: {name: already_open, expr: "door_open"}
      - sequence:
          name: push_door
          children:
            - set: {name: push, values: {attempts: "attempts + 1"}}
            - check: {name: gave_way, expr: "attempts >= pushes_needed"}
            - set: {name: opened, values: {door_open: true}}
root:
  reactive_sequence:
    name: main
    children:
      - guard:
          expr: "attempts < 3"
          child:
            retry:
              attempts: 2
              child: {subtree: open_door}
      - wait: {name: walk_through, seconds: 0.5}

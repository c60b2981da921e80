# The format example from the README: a guarded retry around a subtree.
blackboard: {attempts: 0, door_open: false}
subtrees:
  open_door:
    sequence:
      - check: {name: door_closed, expr: "not door_open"}
      - set: {name: push, values: {door_open: "true", attempts: "attempts + 1"}}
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
      - wait: {seconds: 0.5}

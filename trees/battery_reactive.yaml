# The same with reactive_sequence: the battery is re-checked on every tick, so a drop
# halts the pick at once (the move is withdrawn), the robot charges, and the pick
# starts again. Ends SUCCESS once `goal` objects (3) are picked.
include: [lib/pick_place.yaml]
root:
  sequence:
    name: main
    children:
      - subtree: robot_up
      - reactive_fallback:
          name: mission
          children:
            - check: {name: all_picked, expr: "picked >= goal"}
            - repeat:
                count: -1
                child:
                  reactive_sequence:
                    name: next_pick
                    children:
                      - fallback: [{subtree: battery_ok}, {subtree: charge}]
                      - subtree: pick_one

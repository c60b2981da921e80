# The seed's battery example, non-reactive: the battery is checked when each pick
# starts. A drop while the robot is moving is noticed only at the next start.
# Ends SUCCESS once `goal` objects (3) are picked.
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
                  sequence:
                    name: next_pick
                    children:
                      - fallback: [{subtree: battery_ok}, {subtree: charge}]
                      - subtree: pick_one

# A tree with a mistake on almost every line, to show what `bt_ros validate` reports:
# every problem at once, each with file:line:column and the node's path, and a
# suggestion where one is close. It does not load (exit status 1):
#   bt_ros validate trees/examples/bad.yaml
# The README's sample output is this file's, checked by test/test_readme.py.
blackboard: {attempts: 0, door_open: false}
subtrees:
  open_door:
    sequence:
      - check: {name: door_closed, expr: "not door_opn"}    # a name nothing writes: a warning
      - sett: {name: push, values: {door_open: true}}       # an unknown kind
root:
  sequence:
    name: main
    children:
      - guard:
          expr: "attempts <"                  # an unfinished expression
          child:
            retry:                            # 'attempts' is required
              child: {subtree: open_dor}      # an unknown subtree
      - parallel:
          success_threshold: 5                # more than its 2 children
          children: [{wait: 1}, {wait: 2}]
      - check: {name: safe, expr: "__import__('os').system('ls')"}   # only a few functions may be called
      - log: {name: report, message: "door open: ${door_open", levl: info}
      - always_success: {name: done}
      - wait: {name: done, seconds: 0.5}      # two siblings named alike

# A game NPC guard, by priority: engage an enemy it sees, else search while it
# hears a noise, else patrol. The reactive_fallback re-checks the higher
# priorities on every tick, so a noise halts the patrol at once and an enemy
# halts the search; the search is a reactive_sequence, so when the noise stops
# the guard goes back to its patrol. Engaging the enemy ends the mission (SUCCESS);
# a guard that never sees one patrols forever (RUNNING).
# The guard's abilities are std_srvs/Trigger services of the game.
root:
  reactive_fallback:
    name: guard
    children:
      - sequence:
          name: engage
          children:
            - condition: {name: enemy_visible, topic: enemy_visible, type: std_msgs/msg/Bool, expr: "msg.data"}
            - action: {name: attack, service: engage, type: std_srvs/srv/Trigger, timeout: 10}
      - reactive_sequence:
          name: search
          children:
            - condition: {name: noise_heard, topic: noise_heard, type: std_msgs/msg/Bool, expr: "msg.data"}
            - repeat:
                name: keep_searching
                count: -1
                child:
                  sequence:
                    name: look_around
                    children:
                      - action: {name: search_step, service: search, type: std_srvs/srv/Trigger, timeout: 10}
                      - wait: {name: listen, seconds: 0.2}
      - repeat:
          name: patrol
          count: -1
          child:
            sequence:
              name: patrol_round
              children:
                - action: {name: step, service: patrol_step, type: std_srvs/srv/Trigger, timeout: 10}
                - wait: {name: pause, seconds: 0.2}

# Exp. 2 (one-hot colour, 0.5 s steps, 25 steps per trial). Use with
#   launch_scripts/start_stack.sh --ros-args --params-file config/exp2.yaml
/**:
  ros__parameters:
    exp: 2
maze_sim:
  ros__parameters:
    step_mode: lockstep
    goal_side: random
    obstacle: absent
    seed: 0
    noise_moving: 0.01
    noise_still: 0.005
controller:
  ros__parameters:
    step_mode: lockstep
    kp: 0.85
    max_step: 0.5
agent:
  ros__parameters:
    policy: efe-glean
    pattern: cs-goal

# Exp. 3 (RGB colour, range sensors, obstacle; 0.2 s steps, 60 steps per trial). Use with
#   launch_scripts/start_stack.sh exp:=3 --ros-args --params-file config/exp3.yaml
/**:
  ros__parameters:
    exp: 3
maze_sim:
  ros__parameters:
    step_mode: lockstep
    goal_side: random
    obstacle: present
    seed: 0
    noise_moving: 0.01
    noise_still: 0.005
controller:
  ros__parameters:
    step_mode: lockstep
    kp: 0.85
    max_step: 0.2
agent:
  ros__parameters:
    policy: efe-glean
    pattern: cs-goal

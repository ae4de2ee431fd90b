# The ego's lane on highway-env's highway-v0 (longitudinal control only), for the shield's highway
# adapter (dfmpc.agents.highway, docs/highway.md).  The leader and the follower are the nearest
# vehicles ahead and behind in the ego's lane (highway-env's IDM vehicles, which also change lanes
# with MOBIL).  Positions are vehicle centres (all highway-env cars are 5 m long, so a centre gap is a
# front-bumper gap plus 5 m) relative to a frame that starts at the ego and moves 5 m/s slower than
# the ego's initial speed (the adapter's frame_lag); speeds are relative to the frame.  The double
# integrators are sampled as highway-env updates its vehicles (discretization: euler), one simulation
# step per 0.2 s policy step.
# V and the driving rows of O(t) are the q = 0.99 fit of
#   dfmpc calibrate --driver highway-env --controller nominal-mpc --episodes 40 --eval-episodes 0 \
#     --quantiles 0.99 --scenario docs/highway/calibrate/highway-base.yaml (this file with V = [-5, 3],
#     speeds [-10, 10], gap 25, speed difference 10)
# (observations of highway-env 1.12.2's IDM cars around an ego that tracks the frame, docs/highway.md);
# the target region and X_f are the design's (dfmpc check: all assumptions hold).
name: highway
kind: platoon
description: >-
  Ego between the nearest vehicles ahead and behind in its lane on highway-env's highway-v0, in a
  frame moving 5 m/s slower than the ego's initial speed; 0.2 s steps, highway-env's Euler update.
horizon: 12              # N [steps] (2.4 s)
episode_steps: 100       # [steps] (20 s: highway_config's duration)
nominal: min-norm
platoon:
  red_light: false
  discretization: euler  # p+ = p + dt v, v+ = v + dt a (highway-env's Vehicle.step)
  dt: 0.2                # [s]
  tau: 1.0               # time-to-collision constant [s]
  min_gap: 10.0          # centre to centre, to the leader and to the follower [m] (5 m between bumpers)
  min_ttc_gap: 8.0       # [m]
  max_speed: 10.0        # ego speed relative to the frame <= [m/s]
  min_speed: -15.0       # ego speed relative to the frame >= [m/s]
  accel: [-6.0, 4.0]     # ego input set U [m/s^2] (highway_config's acceleration_range)
  human_accel: [-7.695561, 3.659461]  # V for each human-driven vehicle [m/s^2] (fitted)
  target_time: null      # N
  driving:
    speed: [-7.79948, 3.689716]  # both human-driven vehicles, relative [m/s] (fitted)
    gap: 110.093703  # p_o1 - p_o2 >= [m] (fitted: mostly to the missing follower, 100 m behind)
    ttc_factor: 1.0
    max_speed_difference: 7.79948  # (fitted)
  target:                # from t = N on (Assumption 3 with X_f)
    leader_position_min: 22.0
    leader_speed: [-3.0, 10.0]
    follower_position_max: -22.0
    follower_speed: [-10.0, 3.0]
cost:
  Q: [[1.0, 0.0], [0.0, 1.0]]
  R: [[1.0]]
terminal:
  box: {lower: [-8.0, -3.0], upper: [8.0, 3.0]}
initial:
  x: [0.0, 5.0]
  o: [40.0, 3.0, -100.0, 0.0]

# Car following on a highway lane, for recorded traffic (the replay driver) and other drivers that
# are not fitted to the prediction sets.  The platoon of the paper's section 4 without the red
# light: positions and speeds are relative to a frame that moves with the traffic (the replay
# driver moves it at the recorded ego's initial speed), so the ego's target x = 0 is cruising at the
# frame's speed at its initial place.  The time step is the recordings' (CommonRoad's NGSIM US-101
# scenarios are sampled at 0.1 s and last 3-10 s).  Positions are front bumpers [m], speeds
# relative [m/s].  The sets were chosen so that `dfmpc check` passes (docs/replay.md).
name: car-following
kind: platoon
description: >-
  Ego between a leader and a follower on a highway lane, in a frame moving with the traffic (no
  red light); 0.1 s steps, for recorded trajectories.
horizon: 12              # N [steps] (1.2 s)
episode_steps: 30        # [steps] (3 s: the length of the shortest recorded US-101 scenario)
nominal: min-norm
platoon:
  red_light: false       # the frame moves with the traffic
  dt: 0.1                # [s]
  tau: 1.0               # time-to-collision constant [s]
  min_gap: 6.0           # front bumper to front bumper, to the leader and to the follower [m]
  min_ttc_gap: 5.0       # [m]
  max_speed: 6.0         # ego speed relative to the frame <= [m/s]
  min_speed: -15.0       # ego speed relative to the frame >= [m/s] (it may brake hard)
  accel: [-6.0, 4.0]     # ego input set U [m/s^2] (as the paper scenario)
  human_accel: [-3.0, 2.0]  # V for each human-driven vehicle [m/s^2]
  target_time: null      # N
  driving:
    speed: [-6.0, 6.0]   # both human-driven vehicles, relative [m/s]
    gap: 14.0            # p_o1 - p_o2 >= [m]
    ttc_factor: 1.0
    max_speed_difference: 6.0
  target:                # from t = N on (Assumption 3 with X_f)
    leader_position_min: 7.5
    leader_speed: [-0.5, 6.0]
    follower_position_max: -7.5
    follower_speed: [-6.0, 0.5]
cost:
  Q: [[1.0, 0.0], [0.0, 1.0]]
  R: [[1.0]]
terminal:
  box: {lower: [-1.0, -0.5], upper: [1.0, 0.5]}
initial:
  x: [0.0, 0.0]
  o: [15.0, 0.0, -15.0, 0.0]

# Five cars in one lane, two of them automated and controlled jointly (u in R^2), approaching the
# red light at p = 0.  The second automated car stops 25 m behind the first.  The rows, prediction
# sets and target region follow from the list by the rules of dfmpc.core.lane; the paper's values.
name: lane-5-two
kind: lane
description: >-
  Five cars front to back: two human-driven, two automated, one human-driven; the paper's values.
horizon: 12              # N [steps]
episode_steps: 30        # default episode length [steps]
lane:
  dt: 1.0                # [s]
  tau: 1.5               # time-to-collision constant [s]
  min_gap: 6.0           # between consecutive vehicles [m]
  min_ttc_gap: 5.0       # [m]
  accel: [-6.0, 4.0]     # automated vehicles' U [m/s^2]
  speed: [-0.05, 12.0]   # automated vehicles' speed rows [m/s]
  human_accel: [-2.0, 1.0]   # humans' V [m/s^2]
  human_speed: [0.0, 12.0]   # humans' speed range while driving [m/s]
  driving: {gap: 20.0, ttc_factor: 2.5, max_speed_difference: 4.0}
  target: {leader_position_min: 12.0, leader_speed: [0.0, 12.0], follower_position_max: -13.0, follower_speed: [0.0, 0.5]}
  vehicles:              # front to back; initial (p [m], v [m/s])
    - {role: human, initial: [-30.0, 8.0]}
    - {role: human, initial: [-45.5, 8.0]}
    - {role: automated, initial: [-60.0, 8.0]}
    - {role: automated, initial: [-75.5, 8.0]}
    - {role: human, initial: [-91.0, 8.0]}
cost:                    # per automated vehicle: l = x'Qx + u'Ru
  Q: [[1.0, 0.0], [0.0, 1.0]]
  R: [[1.0]]
terminal:                # per automated vehicle
  box: {lower: [-4.0, -2.0], upper: [4.0, 2.0]}

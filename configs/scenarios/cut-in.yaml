# The paper's platoon with a car in the next lane that may cut in between the automated car and its
# leader at an uncertain step in [2, 8], or not at all.  The car c drives between 6 and 14 m behind
# the leader (merged or not); once it has merged, the automated car keeps the paper's gap and
# time-to-collision rows to it.  Its merged indicator is an environment state (dfmpc.core.events): the
# automated car keeps room for the merge while one may happen, and the DFMPC's policy reacts once it
# is observed.  The red light ahead is the paper's: the automated car stops at p = 0.
name: cut-in
kind: lane
description: >-
  The paper's three cars and a car in the next lane that may cut in between the automated car and
  its leader at an uncertain step in [2, 8], or not at all.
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
  vehicles:              # front to back; initial (p [m], v [m/s]); lane 1 is the next lane
    - {role: human, initial: [-35.5, 8.0]}
    - {role: human, name: c, lane: 1, initial: [-44.0, 8.0]}
    - {role: automated, initial: [-60.0, 8.0]}
    - {role: human, initial: [-75.5, 8.0]}
  events:
    - {kind: cut_in, vehicle: c, window: [2, 8], band: [6.0, 14.0]}
cost:                    # per automated vehicle: l = x'Qx + u'Ru
  Q: [[1.0, 0.0], [0.0, 1.0]]
  R: [[1.0]]
terminal:                # per automated vehicle
  box: {lower: [-4.0, -2.0], upper: [4.0, 2.0]}

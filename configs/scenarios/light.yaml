# The paper's platoon at a light that turns green at an uncertain step.  The light at p = 0 is red
# at k = 0 and turns green at a step between 3 and 8 that the controller does not know.  The leader
# has just passed it; the automated car must wait behind the stop line while the light is red and
# then drive to its stop 30 m past the light; the follower is predicted to stay 13 m behind the line
# until step 8.  The light's indicator is an environment state (dfmpc.core.events): the DFMPC's
# policy reacts to it once it is observed.
name: light
kind: lane
description: >-
  The paper's three cars at a light that turns green at an uncertain step in [3, 8]; the automated
  car stops 30 m past it.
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
    - {role: human, initial: [5.0, 8.0]}
    - {role: automated, initial: [-40.0, 8.0], stop: 30.0}
    - {role: human, initial: [-75.5, 8.0]}
  events:
    - {kind: light, window: [3, 8], position: 0.0, hold_back: 13.0}
cost:                    # per automated vehicle: l = x'Qx + u'Ru
  Q: [[1.0, 0.0], [0.0, 1.0]]
  R: [[1.0]]
terminal:                # per automated vehicle
  box: {lower: [-4.0, -2.0], upper: [4.0, 2.0]}

name: paper-calibrated-q0.3
kind: platoon
description: paper with V and the driving rows of O(t) fitted to sumo:model=EIDM:sigma=0.0
  so that a share 0.3 of the observed steps lies inside (dfmpc calibrate).
horizon: 12
episode_steps: 30
nominal: min-norm
platoon:
  dt: 1.0
  tau: 1.5
  min_gap: 6.0
  min_ttc_gap: 5.0
  max_speed: 12.0
  min_speed: -0.05
  accel:
  - -6.0
  - 4.0
  human_accel:
  - 0.0
  - 0.51766
  target_time: null
  driving:
    speed:
    - 0.0
    - 11.999023
    gap: 30.0
    ttc_factor: 2.5
    max_speed_difference: 11.999642
  target:
    leader_position_min: 12.0
    leader_speed:
    - 0.0
    - 12.0
    follower_position_max: -13.0
    follower_speed:
    - 0.0
    - 0.5
cost:
  Q:
  - - 1.0
    - 0.0
  - - 0.0
    - 1.0
  R:
  - - 1.0
terminal:
  box:
    lower:
    - -4.0
    - -2.0
    upper:
    - 4.0
    - 2.0
initial:
  x:
  - -60.0
  - 8.0
  o:
  - -45.5
  - 8.0
  - -75.5
  - 8.0

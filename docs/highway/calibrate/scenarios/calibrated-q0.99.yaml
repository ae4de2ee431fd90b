name: highway-calibrated-q0.99
kind: platoon
description: highway with V and the driving rows of O(t) fitted to highway-env so
  that a share 0.99 of the observed steps lies inside (dfmpc calibrate).
horizon: 12
episode_steps: 100
nominal: min-norm
platoon:
  red_light: false
  discretization: euler
  dt: 0.2
  tau: 1.0
  min_gap: 10.0
  min_ttc_gap: 8.0
  max_speed: 10.0
  min_speed: -15.0
  accel:
  - -6.0
  - 4.0
  human_accel:
  - -7.695561
  - 3.659461
  target_time: null
  driving:
    speed:
    - -7.79948
    - 3.689716
    gap: 110.093703
    ttc_factor: 1.0
    max_speed_difference: 7.79948
  target:
    leader_position_min: 22.0
    leader_speed:
    - -3.0
    - 10.0
    follower_position_max: -22.0
    follower_speed:
    - -10.0
    - 3.0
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
    - -8.0
    - -3.0
    upper:
    - 8.0
    - 3.0
initial:
  x:
  - 0.0
  - 5.0
  o:
  - 40.0
  - 3.0
  - -100.0
  - 0.0

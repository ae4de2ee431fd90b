# The platoon of the paper's section 4 ("Simulation example") with the project defaults of
# docs/scenario.md for the numbers the paper leaves open.  Units in brackets.
name: paper
kind: platoon
description: >-
  Ego vehicle between a human-driven leader (vehicle 1) and follower (vehicle 2) approaching a
  red light; the project's defaults (docs/scenario.md).
horizon: 12              # N [steps]
episode_steps: 30        # default length of a dfmpc/Platoon-v0 episode [steps]
nominal: min-norm        # nominal environment trajectory: smallest-norm admissible inputs
platoon:
  dt: 1.0                # sampling time delta [s]                       (paper)
  tau: 1.5               # time-to-collision constant [s]                (paper)
  min_gap: 6.0           # distance to leader and to follower [m]       (paper)
  min_ttc_gap: 5.0       # gap left after tau at constant speeds [m]    (paper)
  max_speed: 12.0        # ego v_x <= [m/s]                             (paper)
  min_speed: -0.05       # ego v_x >= [m/s]                             (paper)
  accel: [-6.0, 4.0]     # ego input set U [m/s^2]    (project default; the paper gives none. [-3, 2] is feasible at k = 0 too)
  human_accel: [-2.0, 1.0]  # V for each human-driven vehicle [m/s^2]    (paper)
  target_time: null      # first step of the target region; null = N (paper)
  driving:               # O(t) for t <= N - 1
    speed: [0.0, 12.0]   # both human-driven vehicles [m/s]
    gap: 20.0            # p_o1 - p_o2 >= [m]   (project default; the paper's 12 m has no solution at k = 0, 16 m has)
    ttc_factor: 2.5      # (p_o1 - p_o2) + 2.5 tau (v_o1 - v_o2) >= gap   (paper)
    max_speed_difference: 4.0  # |v_o1 - v_o2| <= [m/s]   (project default, docs/scenario.md)
  target:                # O(t) for t >= N: Assumption 3 with X_f
    leader_position_min: 12.0    # p_o1 >= [m]
    leader_speed: [0.0, 12.0]    # [m/s]
    follower_position_max: -13.0 # p_o2 <= [m]
    follower_speed: [0.0, 0.5]   # [m/s]
cost:                    # l(x, u) = x'Qx + u'Ru
  Q: [[1.0, 0.0], [0.0, 1.0]]
  R: [[1.0]]
terminal:                # X_f: maximal invariant set of A + B kappa in this box, U and the target rows
  box: {lower: [-4.0, -2.0], upper: [4.0, 2.0]}   # |p| <= 4 [m], |v| <= 2 [m/s]
initial:
  x: [-60.0, 8.0]                  # (p_x [m], v_x [m/s])                   (paper)
  o: [-45.5, 8.0, -75.5, 8.0]      # (p_o1, v_o1, p_o2, v_o2) [m, m/s]      (paper)

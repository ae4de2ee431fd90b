# The comfort task on the paper's platoon (docs/tasks.md): dfmpc/Platoon-v0 under the reward
# "comfort" (the stage cost and 0.2 x squared jerk), PPO behind the certified shield and the residual
# SAC on the shield's shifted candidate, 3 seeds x 100k steps; the agents see u_(k-1)
# (observe_input).  Evaluated on held-out episodes behind the certified shield and without one, next
# to the DFMPC with its own weights, the DFMPC tuned for the task (R x 100 and an input-rate weight of
# 100: the best of R x 1, 10, 100 and R_rate 0, 10, 100 on 6 training episodes,
# benchmarks/task_baselines.py; 7 % below the clairvoyant on held-out episodes) and the clairvoyant.
# Run it with --jobs 2 --resume.
name: task-platoon-comfort
scenario: paper
reward: comfort
timesteps: 100000
curve_every: 5000
checkpoint_every: 5000
seeds: [0, 1, 2]
drivers: [uniform]
variants:               # trained in this order
  sac-residual:
    algo: sac
    shield: {enabled: true, beta: 1.0, learner_action: proposed}
    residual: {base: candidate, scale: 2.0}
    env: {options: {observe_input: true, randomize_initial_state: true}}
  ppo-shield:
    algo: ppo
    shield: {enabled: true, beta: 1.0, learner_action: proposed}
    env: {options: {observe_input: true, randomize_initial_state: true}}
evaluation:
  episodes: 30
  drivers: [uniform, adversarial]
  seed: 1000
  shield: [false, true]
  shield_mode: certified
  references: [dfmpc, "dfmpc:plan.cost.R=[[100.0]]:plan.cost.R_rate=[[100.0]]", task-clairvoyant]
  random_start: true

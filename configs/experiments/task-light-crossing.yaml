# The light-crossing task (docs/tasks.md): the uncertain light (dfmpc/UncertainLight-v0) under the
# reward "crossing" (-1 s per step before the stop line, 0.05 x squared jerk), PPO behind the
# certified shield and the residual SAC on the shield's shifted candidate, 3 seeds x 100k steps (SAC
# on its own actions, 57 steps/s here, is left to a longer run).  The agents see u_(k-1)
# (observe_input: the jerk term depends on it).  The final agents are evaluated on held-out episodes
# behind the certified shield and without one, next to the DFMPC with its own weights, the DFMPC
# tuned for the task (R x 10 and an input-rate weight of 100: the best of R x 1, 10, 100 and R_rate
# 0, 10, 100 on 6 training episodes, benchmarks/task_baselines.py) and the clairvoyant that plans
# each episode for the task's reward (planned drivers only).  Run it with --jobs 2 --resume (2k-step
# probe, 2 jobs on 2 cores: PPO 104 steps/s, SAC 57, the residual SAC 54; the full runs, 3 to 4
# processes at a time: the residual 42).
name: task-light-crossing
scenario: light
reward: crossing
timesteps: 100000
curve_every: 5000
checkpoint_every: 5000
seeds: [0, 1, 2]
drivers: [uniform]
variants:               # trained in this order
  # the action corrects the shield's shifted candidate (the DFMPC's input as the base would cost one
  # DFMPC solve per training step: 245 ms mean on this scenario)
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
  # the training's mode: the exact mode's projection costs 0.1-12 s a step on this scenario (PIQP
  # masters of 0.3 s, a rehearsal of 9 s per environment; full-throttle proposals, 2 busy cores)
  shield_mode: certified
  references: [dfmpc, "dfmpc:plan.cost.R=[[10.0]]:plan.cost.R_rate=[[100.0]]", task-clairvoyant]
  random_start: true

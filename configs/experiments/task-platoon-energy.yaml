# The energy task (docs/tasks.md): the paper's platoon (dfmpc/Platoon-v0) under the reward "energy"
# (the stage cost and 0.5 x the battery energy [Wh] of SUMO's Energy model, no recovery when
# braking), PPO behind the certified shield and the residual SAC on the shield's shifted candidate,
# 3 seeds x 100k steps.  The reward is a function of the state and the input: the observation stays
# (x, o, k).  The final agents are evaluated on held-out episodes behind the certified shield and
# without one, next to the DFMPC with its own weights, the DFMPC tuned for the task (R x 100: the best
# of R x 1, 10, 100 on 6 training episodes, benchmarks/task_baselines.py) and the clairvoyant that
# plans each episode for the task's reward (a local optimum by IPOPT; planned drivers only).  Run it
# with --jobs 2 --resume.
name: task-platoon-energy
scenario: paper
reward: energy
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
    env: {options: {randomize_initial_state: true}}
  ppo-shield:
    algo: ppo
    shield: {enabled: true, beta: 1.0, learner_action: proposed}
    env: {options: {randomize_initial_state: true}}
evaluation:
  episodes: 30
  drivers: [uniform, adversarial]
  seed: 1000
  shield: [false, true]
  shield_mode: certified
  references: [dfmpc, "dfmpc:plan.cost.R=[[100.0]]", task-clairvoyant]
  random_start: true

# The shielded variants of shielded-rl.yaml and the residual agent at 100k steps on 3 seeds, behind
# the certified shield (measured on 2 cores: PPO 116-125 steps/s, SAC 80-97, the residual SAC 36-65,
# 13-46 min of one core per run, docs/experiments/shielded-rl-100k/runs/*/uniform/seed*/run.json;
# run it with --jobs 2 --resume).  The final agents' interventions
# are evaluated with the exact shield, so that the figure does not depend on the training mode.
# The variants train in the order below (the residual agent before the shielded SAC).
name: shielded-rl-100k
timesteps: 100000
curve_every: 5000
checkpoint_every: 5000
seeds: [0, 1, 2]
drivers: [uniform]
variants:
  ppo-shield-beta: {algo: ppo, shield: {enabled: true, beta: 1.0}}
  # the action corrects the shield's shifted candidate (configs/train/sac-residual.yaml)
  sac-residual:
    algo: sac
    shield: {enabled: true, beta: 1.0, learner_action: proposed}
    residual: {base: candidate, scale: 2.0}
  sac-shield-proposed: {algo: sac, shield: {enabled: true, beta: 1.0, learner_action: proposed}}
evaluation:
  episodes: 100
  # the goals' driver; the other drivers are left to a later call (add them and run with --resume:
  # the episodes evaluated so far are kept)
  drivers: [uniform]
  seed: 1000
  shield: [false, true]
  shield_mode: exact
  references: [dfmpc, clairvoyant]
  random_start: true

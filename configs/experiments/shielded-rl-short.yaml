# A short grid (training behind the shield ran at 5.4-12.6 steps/s on 2 cores,
# docs/experiments/shielded-rl-short/runs/*/uniform/seed*/run.json, so one 100k-step shielded run
# takes 2-5 h of one core): 2048 steps per run, 3 seeds, 5 held-out evaluation episodes per driver.
# The goal budget is configs/experiments/shielded-rl.yaml.
name: shielded-rl-short
timesteps: 2048
curve_every: 256
seeds: [0, 1, 2]
drivers: [uniform]
variants:
  # behind the shield: PPO without and with the correction penalty beta |u_0 - a|
  ppo-shield: {algo: ppo, shield: {enabled: true, beta: 0.0}}
  ppo-shield-beta: {algo: ppo, shield: {enabled: true, beta: 1.0}}
  # SAC behind the shield: the proposal with the penalty, or the applied action in the buffer
  sac-shield-proposed: {algo: sac, shield: {enabled: true, beta: 1.0, learner_action: proposed}}
  sac-shield-applied: {algo: sac, shield: {enabled: true, beta: 0.0, learner_action: applied}}
  # baselines without the shield
  ppo: {algo: ppo, shield: {enabled: false}}
  ppo-cost: {algo: ppo, shield: {enabled: false}, env: {options: {unsafe_weight: 1.0}}}
  ppo-lagrangian: {algo: ppo, shield: {enabled: false}, lagrangian: {cost_limit: 0.0, lr: 0.05}}
  sac: {algo: sac, shield: {enabled: false}}
  sac-lagrangian: {algo: sac, shield: {enabled: false}, lagrangian: {cost_limit: 0.0, lr: 0.05}}
evaluation:
  episodes: 5
  drivers: [uniform, idm, adversarial]
  seed: 1000                 # held out: evaluation episode seeds, disjoint from the training seeds
  shield: [false, true]
  shield_unshielded_agents: false   # baselines trained without the shield are evaluated without it
  references: [dfmpc, clairvoyant]
  random_start: false        # as its committed results ran (from the scenario's fixed start)

# The last PPO goal (violations without the shield < 1 % of the steps at 100k): PPO behind the
# certified shield with a 5x larger correction penalty (beta = 5; shielded-rl-100k has beta = 1, at
# which the agents violate at 1.5-1.8 % of the steps without the shield), 3 seeds x 100k steps, the
# same evaluation as shielded-rl-100k (interventions with the exact shield).
name: shielded-rl-100k-beta5
timesteps: 100000
curve_every: 5000
checkpoint_every: 5000
seeds: [0, 1, 2]
drivers: [uniform]
variants:
  ppo-shield-beta5: {algo: ppo, shield: {enabled: true, beta: 5.0}}
evaluation:
  episodes: 100
  drivers: [uniform]
  seed: 1000
  shield: [false, true]
  shield_mode: exact
  references: [dfmpc, clairvoyant]
  random_start: true

# A tiny grid for tests and a first look (about a minute): PPO behind the shield, plain PPO and
# PPO-Lagrangian, 2 seeds, 512 steps each, 2 evaluation episodes per driver.
name: tiny
timesteps: 512
curve_every: 256
seeds: [0, 1]
drivers: [uniform]
variants:
  ppo-shield: {algo: ppo, shield: {enabled: true}, ppo: {n_steps: 128, batch_size: 64, n_epochs: 2}}
  ppo: {algo: ppo, shield: {enabled: false}, ppo: {n_steps: 128, batch_size: 64, n_epochs: 2}}
  ppo-lagrangian:
    algo: ppo
    shield: {enabled: false}
    lagrangian: {cost_limit: 0.0, lr: 0.05}
    ppo: {n_steps: 128, batch_size: 64, n_epochs: 2}
evaluation:
  episodes: 2
  drivers: [uniform, adversarial]
  seed: 1000
  shield: [false, true]
  references: [dfmpc]
  steps: 10

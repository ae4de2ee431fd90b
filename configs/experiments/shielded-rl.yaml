# The goal of the shielded-RL experiment (issue 15): PPO and SAC, 3 seeds, 100k steps behind the
# shield, the safe-RL baselines without it, 100 evaluation episodes per driver on held-out seeds.
# At the shield's measured 8-17 steps/s on a 2-core machine a 100k-step shielded run takes 2-3.5 h
# of one core; `dfmpc experiment shielded-rl --backend ray` spreads the runs over a cluster.
name: shielded-rl
timesteps: 100000
curve_every: 5000
seeds: [0, 1, 2]
drivers: [uniform]
variants:
  ppo-shield: {algo: ppo, shield: {enabled: true, beta: 0.0}}
  ppo-shield-beta: {algo: ppo, shield: {enabled: true, beta: 1.0}}
  sac-shield-proposed: {algo: sac, shield: {enabled: true, beta: 1.0, learner_action: proposed}}
  sac-shield-applied: {algo: sac, shield: {enabled: true, beta: 0.0, learner_action: applied}}
  ppo: {algo: ppo, shield: {enabled: false}}
  ppo-cost: {algo: ppo, shield: {enabled: false}, env: {options: {unsafe_weight: 1.0}}}
  ppo-lagrangian: {algo: ppo, shield: {enabled: false}, lagrangian: {cost_limit: 0.0, lr: 0.05}}
  sac: {algo: sac, shield: {enabled: false}}
  sac-cost: {algo: sac, shield: {enabled: false}, env: {options: {unsafe_weight: 1.0}}}
  sac-lagrangian: {algo: sac, shield: {enabled: false}, lagrangian: {cost_limit: 0.0, lr: 0.05}}
evaluation:
  episodes: 100
  drivers: [uniform, idm, adversarial]
  seed: 1000
  shield: [false, true]
  shield_unshielded_agents: true
  references: [dfmpc, clairvoyant]

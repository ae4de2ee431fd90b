# The shielded-RL grid of shielded-rl.yaml at the budget that fitted (issue 15): 20k steps per run
# instead of 100k.  Behind the shield training ran at 7.8 (PPO) and 11-12.5 (SAC) steps/s on the
# 2-core machine of the brief, so the 100k grid needs about 24 core-hours of training; this one
# took 5.7 (343.6 min summed over its 24 runs), and its evaluation about 2 h on 2 jobs (the half
# with every shielded agent took 83 min).  The runs
# that docs/experiments/shielded-rl/ evaluates were trained in stages of shielded-rl.yaml
# (--until 20000) and evaluated with this file:
#   dfmpc experiment shielded-rl-20k --out DIR --jobs 2 --resume
# Its runs can be trained on to 100k with shielded-rl.yaml (--resume, a larger --until).
name: shielded-rl-20k
timesteps: 20000
curve_every: 2500
checkpoint_every: 5000
seeds: [0, 1, 2]
drivers: [uniform]
variants:
  ppo-shield-beta: {algo: ppo, shield: {enabled: true, beta: 1.0}}
  sac-shield-proposed: {algo: sac, shield: {enabled: true, beta: 1.0, learner_action: proposed}}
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
  shield_unshielded_agents: false   # baselines trained without the shield are evaluated without it
  references: [dfmpc, clairvoyant]
  random_start: true         # each episode's initial state drawn from its seed (the fixed start repeats one idm episode)

# The goal of the shielded-RL experiment: PPO and SAC, 3 seeds, 100k steps behind the shield, the
# safe-RL baselines without it, 100 evaluation episodes per driver on held-out seeds.  Behind the
# shield training ran at 4.9-12.5 steps/s on a 2-core machine
# (docs/experiments/shielded-rl/runs/*/uniform/seed*/run.json), so a 100k-step run takes 2-6 h of
# one core: run it in stages, every run checkpointed and resumed,
#   dfmpc experiment shielded-rl --out DIR --jobs 2 --resume --until 10000   # then 20000, ...
# (or spread the runs over a cluster with --backend ray).  The shielded variants are the configs'
# defaults, chosen in docs/experiments/shielded-rl-short (beta = 1; SAC stores the proposal);
# that grid also has the alternatives (beta = 0, SAC storing the applied action).
name: shielded-rl
timesteps: 100000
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

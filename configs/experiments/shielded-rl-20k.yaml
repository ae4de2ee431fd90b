# The shielded-RL grid of shielded-rl.yaml at the budget that fitted (issue 15): 20k steps per run
# instead of 100k.  Behind the shield training runs at 7-15 steps/s on the 2-core machine of the
# brief, so the 100k grid needs about 30 core-hours; this one about 7.  The same runs, trained in
# stages of shielded-rl.yaml (--until 20000), are what docs/experiments/shielded-rl/ evaluates:
#   dfmpc experiment shielded-rl-20k --out DIR --jobs 2 --resume
# A 20k grid trained on with shielded-rl.yaml (--resume, a larger --until) keeps its checkpoints.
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

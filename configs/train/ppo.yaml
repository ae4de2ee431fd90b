# PPO behind the DFMPC shield on dfmpc/Platoon-v0.  Every SB3 hyperparameter is an explicit key.
algo: ppo
total_timesteps: 20000
seed: 0
n_envs: 1
vec_env: dummy          # dummy | subproc
device: cpu
torch_threads: 1
checkpoint_every: 5000  # steps between checkpoints/last.zip
policy: MlpPolicy
env:
  scenario: paper
  driver: uniform
  options: {}           # more dfmpc/Platoon-v0 keywords, e.g. {randomize_initial_state: true}
  observation_scale: [100.0, 10.0, 100.0, 10.0, 100.0, 10.0, 30.0]   # [m, m/s, m, m/s, m, m/s, steps]
shield:
  enabled: true
  mode: certified        # certified (every input certified, fast) | exact (minimal correction)
  # reward shaping - beta |u_0 - a| (0: off).  In docs/experiments/shielded-rl-short, beta 1 cut the
  # agent's own violation rate without the shield from 85 % to 34 % and its interventions from 88 %
  # to 54 % (stage cost behind the shield 1.9x the DFMPC's instead of 1.04x)
  beta: 1.0
  learner_action: proposed  # PPO learns from its own actions
ppo:
  learning_rate: 3.0e-4
  n_steps: 256
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  net_arch: [64, 64]

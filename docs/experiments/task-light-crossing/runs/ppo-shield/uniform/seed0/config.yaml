algo: ppo
total_timesteps: 100000
seed: 0
n_envs: 1
vec_env: dummy
device: cpu
torch_threads: 1
checkpoint_every: 5000
policy: MlpPolicy
env:
  scenario: light
  driver: uniform
  options:
    observe_input: true
    randomize_initial_state: true
    reward: crossing
  observation_scale:
  - 100.0
  - 10.0
  - 100.0
  - 10.0
  - 100.0
  - 10.0
  - 30.0
shield:
  enabled: true
  mode: certified
  beta: 1.0
  learner_action: proposed
ppo:
  learning_rate: 0.0003
  n_steps: 256
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  net_arch:
  - 64
  - 64
sac: null
td3: null
lagrangian: null
residual: null

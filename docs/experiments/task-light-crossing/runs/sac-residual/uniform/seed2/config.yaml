algo: sac
total_timesteps: 100000
seed: 2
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
ppo: null
sac:
  learning_rate: 0.0003
  buffer_size: 100000
  learning_starts: 100
  batch_size: 128
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  net_arch:
  - 64
  - 64
td3: null
lagrangian: null
residual:
  base: candidate
  scale: 2.0

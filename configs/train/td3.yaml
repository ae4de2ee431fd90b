# TD3 behind the DFMPC shield on dfmpc/Platoon-v0.  Every SB3 hyperparameter is an explicit key.
algo: td3
total_timesteps: 20000
seed: 0
n_envs: 1
vec_env: dummy
device: cpu
torch_threads: 1        # TD3 is ~5x slower with more threads on 2 cores
checkpoint_every: 5000
policy: MlpPolicy
env:
  scenario: paper
  driver: uniform
  options: {}
  observation_scale: [100.0, 10.0, 100.0, 10.0, 100.0, 10.0, 30.0]
shield:
  enabled: true
  mode: certified        # certified (every input certified, fast) | exact (minimal correction)
  # the proposal goes into the replay buffer with the correction penalty beta |u_0 - a|: the agent
  # learns to need the shield less (as for SAC (not measured for TD3)); "applied" stores u_0 instead
  beta: 1.0
  learner_action: proposed
td3:
  learning_rate: 1.0e-3
  buffer_size: 100000
  learning_starts: 100
  batch_size: 128
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  action_noise_sigma: 0.1
  net_arch: [64, 64]

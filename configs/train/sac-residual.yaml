# SAC residual agent: its action corrects the shield's shifted candidate (dfmpc.agents.residual),
# behind the DFMPC shield on dfmpc/Platoon-v0.  Every SB3 hyperparameter is an explicit key.
algo: sac
total_timesteps: 20000
seed: 0
n_envs: 1
vec_env: dummy
device: cpu
torch_threads: 1        # SAC is ~5x slower with more threads on 2 cores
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
  # learns to need the shield less (SAC in docs/experiments/shielded-rl-short: 12 % violations
  # without the shield against 97 % when storing u_0); "applied" stores u_0 instead
  beta: 1.0
  learner_action: proposed
sac:
  learning_rate: 3.0e-4
  buffer_size: 100000
  learning_starts: 100
  batch_size: 128
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  net_arch: [64, 64]
residual:
  base: candidate        # candidate (the shield's shifted candidate, no solve) | dfmpc (one DFMPC solve per step)
  scale: 2.0             # the correction at action 1 [m/s^2]

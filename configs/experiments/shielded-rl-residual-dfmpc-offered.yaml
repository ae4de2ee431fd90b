# The residual agent on the DFMPC's own input, trained behind the certified shield that the base
# offers its policy to (SafetyFilter.offer): the shield then never corrects the base itself, so the
# agent learns only from corrections of its own changes.  Otherwise as shielded-rl-residual-dfmpc
# (SAC, scale 0.5 m/s^2, beta 1, 30k steps), on 2 seeds: each step costs one DFMPC solve (measured
# on 2 jobs: 9.7-10.0 steps/s, 50-52 min of one core per run,
# docs/experiments/shielded-rl-residual-dfmpc-offered/runs/*/uniform/seed*/run.json; run it with
# --jobs 2 --resume).
name: shielded-rl-residual-dfmpc-offered
timesteps: 30000
curve_every: 5000
checkpoint_every: 5000
seeds: [0, 1]
drivers: [uniform]
variants:
  sac-residual-dfmpc:
    algo: sac
    shield: {enabled: true, beta: 1.0, learner_action: proposed}
    residual: {base: dfmpc, scale: 0.5}
evaluation:
  episodes: 100
  drivers: [uniform]
  seed: 1000
  shield: [false, true]
  shield_mode: exact
  references: [dfmpc, clairvoyant]
  random_start: true

# The residual agent on the DFMPC's own input (residual.base: dfmpc), 3 seeds.
# Its zero correction is the DFMPC itself (behind the exact shield, exactly the DFMPC's stage
# cost), so any gain the agent learns is a gain over the controller.  Each training step costs one
# DFMPC solve (measured on 2 jobs: 9.9-12.5 steps/s, 40-51 min of one core per 30k-step run,
# docs/experiments/shielded-rl-residual-dfmpc/runs/*/uniform/seed*/run.json; run it with --jobs 2
# --resume).  The correction's scale is small (0.5 m/s^2 at action 1): the base is
# already near the goal, and SAC's early exploration is scaled with it.
name: shielded-rl-residual-dfmpc
timesteps: 30000
curve_every: 5000
checkpoint_every: 5000
seeds: [0, 1, 2]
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

# The shielded-RL grid of shielded-rl.yaml at 20k steps per run instead of 100k.  Behind the shield
# training ran at 4.9-7.8 (PPO) and 11.3-12.5 (SAC) steps/s on a 2-core machine
# (docs/experiments/shielded-rl/runs/*/uniform/seed*/run.json), so the 100k grid needs about 28
# core-hours of training at these rates; this one took 5.7 (343.6 min summed over its 24 runs,
# docs/experiments/shielded-rl/experiment.json).  The runs
# that docs/experiments/shielded-rl/ evaluates were trained in stages of shielded-rl.yaml
# (--until 20000) and evaluated with this file:
#   dfmpc experiment shielded-rl-20k --out DIR --jobs 2 --resume
# Its runs can be trained on to 100k with shielded-rl.yaml (--resume, a larger --until).
# Everything else (variants, seeds, evaluation) is shielded-rl.yaml's.
extends: shielded-rl.yaml
name: shielded-rl-20k
timesteps: 20000

"""Layer 6 - the experiments the CLI runs: evaluation, reproduction of the paper, benchmarks, soak.

They use every layer below (agents, envs, controllers, the OCP, the set math); nothing below
imports them.  Results are written through :mod:`dfmpc.core.files`.
"""

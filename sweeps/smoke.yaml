# A sweep small enough to run on a laptop in a few minutes (docs/sweeps.md):
#   wipcart sweep sweeps/smoke.yaml --out runs/sweep_smoke
# Budgets here are far too small to learn anything; raise timesteps and episodes for results.
name: smoke
envs: [wipcart/PullCart-v1]
seeds: [0, 1]                 # training seeds of every learned method
episodes: 10                  # paired benchmark episodes per split
splits: [test, ood]
benchmark_seed: 0             # the harness's episode set (0 = the README's)
classical: [lqr_dob_ff]       # benchmarked once per env (deterministic: no training seed)
methods:
  - name: residual_ppo        # label in the leaderboard
    algo: ppo                 # a wipcart.agents.algorithms name
    base: lqr_dob_ff          # or none (pure RL)
    timesteps: 2048           # optional; default the training config's
    n_envs: 2                 # optional; default the training config's
    config: null              # optional training YAML, relative to this file (default: shipped)
    set: ["hyperparams.n_steps=64", "hyperparams.batch_size=64"]   # optional --set overrides

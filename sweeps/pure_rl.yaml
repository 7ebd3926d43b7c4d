# The README's pure-RL row: PPO alone (no baseline) with the residuals' budget (200 000
# decisions = 1.0 M env steps, as ARS's), 3 training seeds per cart scenario (docs/sweeps.md). On the 2-core development machine:
#   wipcart sweep sweeps/pure_rl.yaml --out runs/sweeps/pure_rl --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/pure_rl)
name: pure_rl
envs: [wipcart/PushCartRamp-v1, wipcart/PullCart-v1, wipcart/PushCartBump-v1]
seeds: [0, 1, 2]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr_dob_ff]
methods:
  - name: pure_rl
    algo: ppo
    base: none
    timesteps: 200000

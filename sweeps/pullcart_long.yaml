# Does a larger budget close PullCart's gap on the tuned base? The residual on
# lqr_dob_ff_tuned with 2.5x the README rows' budget (500 000 decisions = 2.5 M env steps;
# 407-429 s of training per seed on a fast day, 704-791 s on 2026-12-18), 5 training
# seeds (docs/sweeps.md).
# On the 2-core development machine:
#   wipcart sweep sweeps/pullcart_long.yaml --out runs/sweeps/pullcart_long --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/pullcart_long)
name: pullcart_long
envs: [wipcart/PullCart-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr_dob_ff, lqr_dob_ff_tuned]
methods:
  - name: residual_tuned_long
    algo: ars
    base: lqr_dob_ff_tuned
    timesteps: 500000

# Experiment: ARS residuals on the paper's controller for PushCartBump that keep acting while the
# detector's safe hold is active (hold_zero off; the held reference stays frozen), 5 training
# seeds, beside the shipped rule (hold_zero on, sweeps/residuals.yaml). docs/experiments/log.md,
# "Tried: a residual that keeps acting during the hold". On the 2-core development machine:
#   wipcart sweep sweeps/bump_hold.yaml --out runs/sweeps/bump_hold --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/bump_hold)
name: bump_hold
envs: [wipcart/PushCartBump-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test]
benchmark_seed: 0
classical: [lqr_dob_ff]
methods:
  - name: residual_hold
    algo: ars
    base: lqr_dob_ff
    set: ["hold_zero=false"]

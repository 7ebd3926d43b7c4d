# Experiment: the README rows' PushCartBump residuals (on lqr_dob_ff and on lqr_dob_ff_tuned,
# 200 000 decisions, 5 training seeds each) with every candidate of an ARS update scored on the
# same episodes (common_episodes; docs/experiments/log.md, "Common episodes for ARS"). On the 2-core
# development machine:
#   wipcart sweep sweeps/bump_crn.yaml --out runs/sweeps/bump_crn --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/bump_crn)
name: bump_crn
envs: [wipcart/PushCartBump-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr_dob_ff, lqr_dob_ff_tuned]
methods:
  - name: residual_crn
    algo: ars
    base: lqr_dob_ff
    set: ["common_episodes=true"]
  - name: residual_tuned_crn
    algo: ars
    base: lqr_dob_ff_tuned
    set: ["common_episodes=true"]

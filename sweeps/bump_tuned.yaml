# The residual on PushCartBump's re-tuned classical controller (lqr_dob_ff_tuned, trial 79
# since 2026-12-18), 5 training seeds, with the recipe of sweeps/residuals.yaml's
# residual_tuned rows, benchmarked beside the classical rows on the test and ood splits
# (docs/sweeps.md). Until sweeps/residuals.yaml is re-run whole, these are the README's
# residual_tuned PushCartBump rows. On the 2-core development machine:
#   wipcart sweep sweeps/bump_tuned.yaml --out runs/sweeps/bump_tuned --num-cpus 2   (leaderboard copied to docs/sweeps/bump_tuned)
name: bump_tuned
envs: [wipcart/PushCartBump-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr, lqr_dob_ff, lqr_dob_ff_2dof, lqr_dob_ff_tuned]
methods:
  - name: residual_tuned      # shipped as residual_tuned_pretrained
    algo: ars
    base: lqr_dob_ff_tuned

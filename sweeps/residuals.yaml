# The README's learned rows: ARS residuals on the paper's controller and on the tuned one,
# 5 training seeds on each cart scenario, benchmarked on the test and ood splits beside the
# classical rows (docs/sweeps.md). Every candidate of an ARS update is scored on the same
# episodes (common_episodes; docs/experiments/log.md, "Common episodes for ARS"), and the residual fades out
# as the base's torque nears the motor's limit (fade_above; README, "The fade near
# saturation"). On the 2-core development machine:
#   wipcart sweep sweeps/residuals.yaml --out runs/sweeps/residuals --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/residuals)
name: residuals
envs: [wipcart/PushCartRamp-v1, wipcart/PullCart-v1, wipcart/PushCartBump-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr, lqr_dob_ff, lqr_dob_ff_2dof, lqr_dob_ff_tuned]
methods:
  - name: residual            # shipped as residual_pretrained
    algo: ars
    base: lqr_dob_ff
    set: ["common_episodes=true", "fade_above=0.5"]
  - name: residual_tuned      # shipped as residual_tuned_pretrained
    algo: ars
    base: lqr_dob_ff_tuned
    set: ["common_episodes=true", "fade_above=0.5"]

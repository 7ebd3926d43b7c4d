# Experiment: the README rows' PushCartBump residuals (the `residuals` sweep's recipe: ARS,
# common episodes, the fade near saturation; on lqr_dob_ff and on lqr_dob_ff_tuned, 5 training
# seeds each) with the base detector's mistakes charged in training: detector_penalty 10 per
# false alarm and per missed bump, the env's fall penalty (docs/experiments/log.md, "Tried: charging
# the detector's mistakes"). On the 2-core development machine:
#   wipcart sweep sweeps/bump_detector.yaml --out runs/sweeps/bump_detector --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/bump_detector)
name: bump_detector
envs: [wipcart/PushCartBump-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr_dob_ff, lqr_dob_ff_tuned]
methods:
  - name: residual_detector
    algo: ars
    base: lqr_dob_ff
    set: ["common_episodes=true", "fade_above=0.5", "detector_penalty=10"]
  - name: residual_tuned_detector
    algo: ars
    base: lqr_dob_ff_tuned
    set: ["common_episodes=true", "fade_above=0.5", "detector_penalty=10"]

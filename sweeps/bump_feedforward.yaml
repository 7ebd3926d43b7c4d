# Experiment: the learned feedforward (sweeps/pullcart_feedforward_fade.yaml: the reference
# alone as input, its preview 0.2, 0.4 and 0.8 s ahead, common episodes, the fade near
# saturation) on the tuned PushCartBump controller, 5 training seeds: a residual that leaves
# the loop's feedback, and so its reaction to bumps, to the base (docs/experiments/log.md,
# "Tried: a learned feedforward on PushCartBump"). On the 2-core development machine:
#   wipcart sweep sweeps/bump_feedforward.yaml --out runs/sweeps/bump_feedforward --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/bump_feedforward)
name: bump_feedforward
envs: [wipcart/PushCartBump-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr_dob_ff, lqr_dob_ff_tuned]
methods:
  - name: residual_tuned_ff
    algo: ars
    base: lqr_dob_ff_tuned
    set: ["residual_inputs=reference", "preview_s=[0.2, 0.4, 0.8]", "common_episodes=true", "fade_above=0.5"]

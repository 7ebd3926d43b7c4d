# Experiment: the learned feedforward of sweeps/pullcart_feedforward.yaml with the fade near
# saturation of the residuals sweep (fade_above 0.5), 5 training seeds (docs/experiments/log.md,
# "The learned feedforward with the fade"). On the 2-core development machine:
#   wipcart sweep sweeps/pullcart_feedforward_fade.yaml --out runs/sweeps/pullcart_feedforward_fade --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/pullcart_feedforward_fade)
name: pullcart_feedforward_fade
envs: [wipcart/PullCart-v1]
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

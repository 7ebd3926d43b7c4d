# Experiment: a learned feedforward on the tuned PullCart controller. The residual sees the
# reference alone (residual_inputs: reference; its x, v, a and the preview 0.2, 0.4 and 0.8 s
# ahead, none of the state or the base's signals), so the loop's feedback stays the base's;
# every candidate of an ARS update is scored on the same episodes
# (common_episodes). 5 training seeds at the README rows' budget of 200 000 decisions
# (docs/experiments/log.md, "A learned feedforward"). Without the fade near saturation
# (fade_above) of the residuals sweep: with it, sweeps/pullcart_feedforward_fade.yaml. On the
# 2-core development machine:
#   wipcart sweep sweeps/pullcart_feedforward.yaml --out runs/sweeps/pullcart_feedforward --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/pullcart_feedforward)
name: pullcart_feedforward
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
    set: ["residual_inputs=reference", "preview_s=[0.2, 0.4, 0.8]", "common_episodes=true"]

# Experiment: the preview residual on the tuned PullCart controller, with every candidate of an
# ARS update scored on the same episodes (common_episodes; docs/experiments/log.md, "Common episodes for ARS").
# The recipe of sweeps/pullcart_preview.yaml (lqr_dob_ff_tuned base, preview 0.2, 0.4 and
# 0.8 s ahead, 5 training seeds) at 400 000 decisions instead of 500 000, to stay within the
# 10 minutes of training per seed on this machine. On the 2-core development machine:
#   wipcart sweep sweeps/pullcart_crn.yaml --out runs/sweeps/pullcart_crn --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/pullcart_crn)
name: pullcart_crn
envs: [wipcart/PullCart-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr_dob_ff, lqr_dob_ff_tuned]
methods:
  - name: residual_tuned_crn
    algo: ars
    base: lqr_dob_ff_tuned
    timesteps: 400000
    set: ["preview_s=[0.2, 0.4, 0.8]", "common_episodes=true"]

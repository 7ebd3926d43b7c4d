# Experiment: does seeing the reference ahead close PullCart's gap on the tuned base? The
# recipe of sweeps/pullcart_long.yaml (the residual on lqr_dob_ff_tuned, 500 000 decisions,
# 5 training seeds), with the reference's displacement 0.2, 0.4 and 0.8 s ahead in the
# residual's observation (preview_s; docs/experiments/log.md, "Tried: a preview of the reference"). The
# classical rows see no preview. On the 2-core development machine:
#   wipcart sweep sweeps/pullcart_preview.yaml --out runs/sweeps/pullcart_preview --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/pullcart_preview)
name: pullcart_preview
envs: [wipcart/PullCart-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr_dob_ff, lqr_dob_ff_tuned]
methods:
  - name: residual_tuned_preview
    algo: ars
    base: lqr_dob_ff_tuned
    timesteps: 500000
    set: ["preview_s=[0.2, 0.4, 0.8]"]

# Experiment: the README rows' PushCartBump residuals (the `residuals` sweep's recipe: ARS,
# common episodes, the fade near saturation; on lqr_dob_ff and on lqr_dob_ff_tuned, 5 training
# seeds each) with a penalty on the grip force above half the limit at which the cart is lost:
# grip_penalty 100 per env step at the limit (docs/experiments/log.md, "Tried: a grip-force
# penalty"). On the 2-core development machine:
#   wipcart sweep sweeps/bump_grip.yaml --out runs/sweeps/bump_grip --num-cpus 2   (leaderboard copied to docs/experiments/sweeps/bump_grip)
name: bump_grip
envs: [wipcart/PushCartBump-v1]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test, ood]
benchmark_seed: 0
classical: [lqr_dob_ff, lqr_dob_ff_tuned]
methods:
  - name: residual_grip
    algo: ars
    base: lqr_dob_ff
    set: ["common_episodes=true", "fade_above=0.5", "grip_penalty=100"]
  - name: residual_tuned_grip
    algo: ars
    base: lqr_dob_ff_tuned
    set: ["common_episodes=true", "fade_above=0.5", "grip_penalty=100"]

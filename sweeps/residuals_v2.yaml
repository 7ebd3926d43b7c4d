# The -v2 learned rows (issue 37): ARS residuals on the paper's controller (`residual`) and on
# the tuned one (`residual_tuned`), 5 training seeds on each cart scenario of -v2 (converged
# physics, real sensing), trained with the sensing drawn per episode over a range that covers
# the default and beyond (noise and offsets 0.5-2.5x the datasheet's, 1-3 periods of delay),
# so that a residual cannot learn a noiseless channel or one delay. Same recipe as
# sweeps/residuals.yaml otherwise. Every row is benchmarked again on the same test episodes
# at twice the noise with 2 extra periods of delay (`stress`: the leaderboard's last column).
# On the 2-core development machine:
#   wipcart sweep sweeps/residuals_v2.yaml --out runs/sweeps/residuals_v2 --num-cpus 2
name: residuals_v2
envs: [wipcart/PushCartRamp-v2, wipcart/PullCart-v2, wipcart/PushCartBump-v2]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test]
benchmark_seed: 0
classical: [lqr, lqr_dob_ff, lqr_dob_ff_2dof, lqr_dob_ff_tuned]
stress: {sensor_noise_scale: 2, action_delay_steps: 3}
methods:
  - name: residual            # shipped as residual_pretrained
    algo: ars
    base: lqr_dob_ff
    set:
      - "common_episodes=true"
      - "fade_above=0.5"
      - "env_kwargs={sensing_range: {sensor_noise_scale: [0.5, 2.5], action_delay_steps: [1, 3]}}"
  - name: residual_tuned      # shipped as residual_tuned_pretrained
    algo: ars
    base: lqr_dob_ff_tuned
    set:
      - "common_episodes=true"
      - "fade_above=0.5"
      - "env_kwargs={sensing_range: {sensor_noise_scale: [0.5, 2.5], action_delay_steps: [1, 3]}}"

# The -v2 learned rows (issue 37): ARS residuals on the paper's controller (`residual`) and on
# the tuned one (`residual_tuned`), 5 training seeds on each cart scenario of -v2 (converged
# physics, real sensing), trained with the sensing drawn per episode over a range that covers
# the default and beyond (noise and offsets 0.5-2.5x the datasheet's, 1-3 periods of delay;
# on the tuned base 0.5-2x and 1-2 periods, below), so that a residual cannot learn a
# noiseless channel or one delay. Same recipe as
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
  # On the tuned base the residual's recipe differs in two values, chosen on the learning
  # curves (train-split episodes) of two PullCart seeds (docs/learned.md, "-v2"): ARS's
  # steps are 4-5x smaller and the sensing range stops at twice the noise and 2 periods
  # of delay. With the residual's recipe the perturbed candidates lost 8-25 of return per
  # episode against the base's 0.6 and 3 periods of delay (3.5 dB of gain margin left)
  # dominated the updates: PullCart's learning curves rose above the base's.
  - name: residual_tuned      # shipped as residual_tuned_pretrained
    algo: ars
    base: lqr_dob_ff_tuned
    set:
      - "common_episodes=true"
      - "fade_above=0.5"
      - "env_kwargs={sensing_range: {sensor_noise_scale: [0.5, 2.0], action_delay_steps: [1, 2]}}"
      - "hyperparams.learning_rate=0.005"
      - "hyperparams.delta_std=0.01"

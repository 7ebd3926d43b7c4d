# The -v2 pure-RL row (issue 37): PPO alone (no baseline) with the residuals' budget (200 000
# decisions = 1.0 M env steps), 5 training seeds per cart scenario of -v2, trained with the
# sensing drawn per episode as sweeps/residuals_v2.yaml draws it; benchmarked on the test
# split and again at twice the noise with 2 extra periods of delay (`stress`).
# On the 2-core development machine:
#   wipcart sweep sweeps/pure_rl_v2.yaml --out runs/sweeps/pure_rl_v2 --num-cpus 2
name: pure_rl_v2
envs: [wipcart/PushCartRamp-v2, wipcart/PullCart-v2, wipcart/PushCartBump-v2]
seeds: [0, 1, 2, 3, 4]
episodes: 100
splits: [test]
benchmark_seed: 0
classical: [lqr_dob_ff]
stress: {sensor_noise_scale: 2, action_delay_steps: 3}
methods:
  - name: pure_rl             # shipped as pure_rl_pretrained
    algo: ppo
    base: none
    timesteps: 200000
    set: ["env_kwargs={sensing_range: {sensor_noise_scale: [0.5, 2.5], action_delay_steps: [1, 3]}}"]

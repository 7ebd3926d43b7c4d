# SAC for wipcart, rl-zoo style (see ppo.yaml for the layout and the CLI overrides).
# Smoke-tested; the shipped residuals are ARS and the pure-RL policies PPO (see docs/learned.md).
default:
  n_envs: 1
  n_timesteps: 150000         # decisions (x action_repeat env steps)
  residual_scale: 1.0
  include_signals: true
  action_repeat: 5
  env_kwargs: {}
  normalize: true            # observations only: SAC's entropy tuning wants raw reward scale
  checkpoint_freq: 25000
  eval_freq: 10000
  eval_episodes: 4
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [128, 128]
  hyperparams:
    learning_rate: 3.0e-4
    buffer_size: 300000
    learning_starts: 5000
    batch_size: 256
    tau: 0.005
    gamma: 0.99
    train_freq: 1
    gradient_steps: 1
    ent_coef: auto

# PPO for wipcart, rl-zoo style: "default" applies to every env id, a section per id
# overrides it (nested maps merge). Override from the CLI: --set hyperparams.learning_rate=1e-4
# Timesteps count agent decisions; with action_repeat 5 each is 5 env steps (50 ms).
default:
  n_envs: 8
  n_timesteps: 600000
  residual_scale: 1.0        # the residual can move the normalised torque over its whole range
  include_signals: true      # the learner sees the baseline's estimate, shift and action
  action_repeat: 5           # the residual is held 5 env steps; the baseline runs every step
  normalize: true            # VecNormalize (observations and rewards); stats saved beside the model
  checkpoint_freq: 50000     # decisions between checkpoints (resume continues from the last)
  eval_freq: 20000           # decisions between learning-curve evaluations
  eval_episodes: 4           # deterministic episodes per evaluation (train split, fixed seeds)
  env_kwargs: {}             # passed to gym.make (reward weights, sensor noise, ...)
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -2.0
  hyperparams:
    n_steps: 256             # x 8 envs = 2048 decisions (10240 env steps) per update
    batch_size: 512
    n_epochs: 10
    gamma: 0.99              # per decision: a 5 s horizon, the position loop's time scale
    gae_lambda: 0.95
    learning_rate: 3.0e-4
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
    use_sde: true            # smooth, state-dependent exploration (gSDE)
    sde_sample_freq: 4

# PPO for wipcart, rl-zoo style: "default" applies to every env id, a section per id
# overrides it (nested maps merge). Override from the CLI: --set hyperparams.learning_rate=1e-4
default:
  n_envs: 8
  n_timesteps: 1000000
  residual_scale: 0.3        # the residual moves the normalised torque by at most this
  include_signals: true      # the learner sees the baseline's estimate, shift and action
  normalize: true            # VecNormalize (observations and rewards); stats saved beside the model
  checkpoint_freq: 100000    # env steps between checkpoints (resume continues from the last)
  eval_freq: 50000           # env steps between learning-curve evaluations
  eval_episodes: 4           # deterministic episodes per evaluation (train split, fixed seeds)
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.0
  hyperparams:
    n_steps: 256
    batch_size: 512
    n_epochs: 10
    gamma: 0.99
    gae_lambda: 0.95
    learning_rate: 3.0e-4
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
wipcart/PushCartRamp-v0:
  n_timesteps: 2000000

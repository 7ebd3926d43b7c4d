# RecurrentPPO (sb3-contrib): an LSTM policy, memory to identify the cart's mass and
# friction online (the "more dynamic compensator" the paper's conclusion asks for). The
# layout and CLI overrides are those of ppo.yaml.
default:
  n_envs: 4
  n_timesteps: 200000        # decisions = 1.0 M env steps
  residual_scale: 1.0
  include_signals: true
  action_repeat: 5
  hold_zero: true
  residual_penalty: 0.0
  zero_init_actor: true      # step 0 is the baseline
  critic_warmup_steps: 8192  # the value function learns the baseline's returns first
  normalize: true
  checkpoint_freq: 20000
  eval_freq: 20000
  keep_best: true            # ship the learning curve's best policy, not the last update's
  eval_episodes: 4
  env_kwargs: {}
  policy: MlpLstmPolicy
  policy_kwargs:
    net_arch: [64, 64]
    lstm_hidden_size: 64
    log_std_init: -2.0
  hyperparams:
    n_steps: 256             # x 4 envs = 1024 decisions per update
    batch_size: 256
    n_epochs: 10
    gamma: 0.99
    gae_lambda: 0.95
    learning_rate: 3.0e-4
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5

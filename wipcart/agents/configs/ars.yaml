# ARS (augmented random search, Mania et al. 2018; sb3-contrib) with a linear policy:
# the residual is a linear function of the normalised observation and the baseline's
# signals, i.e. a learned correction of the baseline's gains and compensation. It starts
# at zero (zero_policy: step 0 is the baseline) and explores by perturbing the weights,
# never the torque. Timesteps count decisions (action_repeat env steps each).
default:
  n_envs: 1
  n_timesteps: 200000        # decisions = 1.0 M env steps, about 4 min on one core
  residual_scale: 1.0
  include_signals: true
  action_repeat: 5
  hold_zero: true            # the detector's safe hold is never undone by the residual
  residual_penalty: 0.0      # w a_res^2 per env step subtracted from the reward
  cost_penalty: 1.0          # subtracted on every env step with a safety event (info["cost"])
  normalize: true            # observations (running statistics, ARS V2); rewards raw
  checkpoint_freq: 20000     # decisions; ARS checkpoints between updates
  eval_freq: 20000
  keep_best: true            # ship the learning curve's best policy, not the last update's
  eval_episodes: 8          # the learning curve's fixed train-split episodes
  env_kwargs: {}
  policy: LinearPolicy
  policy_kwargs:
    with_bias: false
  hyperparams:
    n_delta: 8               # perturbation directions per update (2 episodes each)
    n_top: 4                 # the best directions the update uses
    learning_rate: 0.02
    delta_std: 0.05          # perturbation of the weights (normalised inputs)
    zero_policy: true
    n_eval_episodes: 2       # episodes per perturbation: the carts differ between episodes

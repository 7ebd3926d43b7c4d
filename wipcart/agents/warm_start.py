"""Start a residual at its base controller and keep it near it until the critic knows better.

What the residual-RL literature does to improve a good base controller (Silver et al.
2018; Johannink et al. 2019), as options of ``wipcart train`` (configs/*.yaml):

- ``zero_init_actor``: the actor's last layer starts at zero, so step 0 is the base
  controller exactly (ARS: its ``zero_policy``);
- ``critic_warmup_steps``: the actor is frozen for that many decisions while the critic
  (PPO's value function, SAC/TD3's Q functions) learns the base's returns ("burn-in");
- for SAC/TD3, the ``learning_starts`` decisions act with a zero residual plus Gaussian
  noise of ``warmup_noise_std`` instead of SB3's uniformly random actions, which on top
  of a base controller are full-scale random torque.

Low initial exploration is each algorithm's own setting (PPO's and SAC's
``policy_kwargs.log_std_init``, TD3's ``action_noise_std``, ARS's ``delta_std``); the
penalty on the residual's size is the wrapper's ``residual_penalty``
(:class:`wipcart.agents.wrapper.ResidualWrapper`).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback


def _actor_parameters(model: Any) -> list[torch.nn.Parameter]:
    policy = model.policy
    if hasattr(model, "actor") and model.actor is not None:  # SAC, TD3
        return list(model.actor.parameters())
    params = list(policy.action_net.parameters())
    for name in ("mlp_extractor.policy_net", "lstm_actor"):
        module = policy.get_submodule(name) if _has(policy, name) else None
        if module is not None:
            params += list(module.parameters())
    if isinstance(getattr(policy, "log_std", None), torch.nn.Parameter):
        params.append(policy.log_std)
    return params


def _has(module: torch.nn.Module, name: str) -> bool:
    try:
        module.get_submodule(name)
    except AttributeError:
        return False
    return True


def _last_linear(module: torch.nn.Module) -> torch.nn.Linear:
    layers = [m for m in module.modules() if isinstance(m, torch.nn.Linear)]
    return layers[-1]


def zero_last_actor_layer(model: Any) -> None:
    """Zero the weights and bias of the layer that outputs the action's mean."""
    if hasattr(model, "actor") and model.actor is not None:  # SAC, TD3
        layer = _last_linear(model.actor.mu)
    else:  # PPO, RecurrentPPO
        layer = model.policy.action_net
    with torch.no_grad():
        layer.weight.zero_()
        if layer.bias is not None:
            layer.bias.zero_()
    if getattr(model, "actor_target", None) is not None:
        model.actor_target.load_state_dict(model.actor.state_dict())


def set_actor_frozen(model: Any, frozen: bool) -> None:
    """Stop (or resume) the actor's gradient updates; the critic keeps learning."""
    for param in _actor_parameters(model):
        param.requires_grad_(not frozen)


class CriticWarmup(BaseCallback):
    """Keep the actor frozen until ``steps`` decisions have been made."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = int(steps)
        self.frozen = False

    def _on_training_start(self) -> None:
        self.frozen = self.model.num_timesteps < self.steps
        set_actor_frozen(self.model, self.frozen)

    def _on_step(self) -> bool:
        if self.frozen and self.model.num_timesteps >= self.steps:
            set_actor_frozen(self.model, False)
            self.frozen = False
        return True


@functools.cache
def with_zero_warmup(cls: type) -> type:
    """``cls`` (an SB3 off-policy algorithm) acting with a zero residual plus Gaussian noise
    of ``warmup_noise_std`` (normalised units) during its ``learning_starts`` decisions."""

    def _sample_action(
        self: Any, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        std = getattr(self, "warmup_noise_std", None)
        if std is None or self.num_timesteps >= learning_starts:
            return cls._sample_action(self, learning_starts, action_noise, n_envs)
        shape = (n_envs, *self.action_space.shape)
        # The action space's generator: SB3 seeds it, as it does for its random warm-up.
        noise = std * self.action_space.np_random.standard_normal(shape)
        scaled = np.clip(noise, -1.0, 1.0).astype(np.float32)
        return self.policy.unscale_action(scaled), scaled

    return type(cls.__name__, (cls,), {"_sample_action": _sample_action})

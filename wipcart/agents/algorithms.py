"""The learning algorithms ``wipcart train`` knows, by name, imported only when asked for.

Loading a saved policy needs the algorithm's class, not the training stack, so
this registry is all :mod:`wipcart.agents.policies` imports of training.
"""

from __future__ import annotations

import importlib
from typing import Any

from wipcart.core.checks import check_choice
from wipcart.core.errors import UsageError, install_hint

# name -> (module, class)
ALGOS: dict[str, tuple[str, str]] = {
    "ppo": ("stable_baselines3", "PPO"),
    "sac": ("stable_baselines3", "SAC"),
    "td3": ("stable_baselines3", "TD3"),
    "ars": ("sb3_contrib", "ARS"),  # augmented random search, linear policy (Mania et al.)
    "recurrent_ppo": ("sb3_contrib", "RecurrentPPO"),  # an LSTM policy: memory of the cart
}
# Learn from a replay buffer after every step; checkpoint anywhere. The others update
# between rollouts (ARS: between evaluations of its perturbations), checkpoint there.
OFF_POLICY = frozenset({"sac", "td3"})


class TrainConfigError(UsageError):
    """Bad env id, algorithm, baseline or configuration; raised before any training step."""


def algo_class(algo: str) -> Any:
    """The SB3 class of ``algo``; :class:`TrainConfigError` for an unknown name. Off-policy
    learners can warm up with a zero residual (:mod:`wipcart.agents.warm_start`)."""
    module, name = ALGOS[check_choice(algo, ALGOS, "algo", TrainConfigError)]
    try:
        cls = getattr(importlib.import_module(module), name)
    except ImportError as err:
        raise TrainConfigError(f"{algo} needs {module}: {install_hint('train')} ({err})") from err
    if algo in OFF_POLICY:
        from wipcart.agents.warm_start import with_zero_warmup

        return with_zero_warmup(cls)
    return cls

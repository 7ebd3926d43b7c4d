"""The learning algorithms ``wipcart train`` knows, by name, imported only when asked for.

Loading a saved policy needs the algorithm's class, not the training stack, so
this registry is all :mod:`wipcart.agents.policies` imports of training.
"""

from __future__ import annotations

import importlib
from typing import Any

from wipcart.core.checks import check_choice
from wipcart.core.errors import UsageError

# name -> (module, class)
ALGOS: dict[str, tuple[str, str]] = {
    "ppo": ("stable_baselines3", "PPO"),
    "sac": ("stable_baselines3", "SAC"),
    "td3": ("stable_baselines3", "TD3"),
}
OFF_POLICY = frozenset({"sac", "td3"})


class TrainConfigError(UsageError):
    """Bad env id, algorithm, baseline or configuration; raised before any training step."""


def algo_class(algo: str) -> Any:
    """The SB3 class of ``algo``; :class:`TrainConfigError` for an unknown name."""
    module, cls = ALGOS[check_choice(algo, ALGOS, "algo", TrainConfigError)]
    return getattr(importlib.import_module(module), cls)

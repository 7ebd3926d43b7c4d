"""wipcart: a wheeled inverted pendulum pushing and pulling a cart, as Gymnasium environments.

Importing ``wipcart`` registers the env ids ``wipcart/<Scenario>-v0`` (see
:data:`ENV_IDS`); ``gym.make("wipcart:wipcart/PushCartRamp-v0")`` works without
the import.
"""

from __future__ import annotations

import os
import sys

# MuJoCo picks its OpenGL backend when it is first imported; without a display
# the default (GLFW) cannot render, while EGL works headless with Mesa.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from importlib.metadata import PackageNotFoundError, version

import gymnasium as gym

from wipcart.envs.scenarios import SCENARIOS, default_max_episode_steps

try:
    __version__ = version("wipcart")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

ENV_IDS: tuple[str, ...] = tuple(s.env_id for s in SCENARIOS.values())


def _register() -> None:
    for scenario in SCENARIOS.values():
        if scenario.env_id in gym.registry:
            continue
        gym.register(
            id=scenario.env_id,
            entry_point="wipcart.envs.wipcart_env:WipCartEnv",
            max_episode_steps=default_max_episode_steps(scenario),
            kwargs={"scenario": scenario.name},
        )


_register()

__all__ = ["ENV_IDS", "__version__"]
